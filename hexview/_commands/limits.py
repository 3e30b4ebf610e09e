"""``hexview limits``: axis limits of a geometry, as a table or JSON."""

from __future__ import annotations

import argparse

from hexview._commands.common import UserError, add_geometry_options, geometry_from_args, print_json


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "limits",
        help="axis limits along x, y, z, rx, ry, rz (moving one axis alone from home)",
        description="Limits along each pose axis, moving that axis alone from home, by "
        "bracketing and bisection. The default is accurate to 1e-4 mm/deg; --paper uses the "
        "paper's settings (one step of 100 mm / 80 deg, 8 halvings) to reproduce its Table 2.",
    )
    add_geometry_options(p)
    p.add_argument("--json", action="store_true", help="print JSON: {axis: {min, max, ...}}")
    p.add_argument("--paper", action="store_true", help="the paper's bracket and 8 halvings")
    p.add_argument("--pivot", metavar="X,Y,Z", help="rotate about this point (platform frame, "
                   "mm from the default pivot), like a controller's settable pivot")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hexview.limits import PAPER_SETTINGS, axis_limits, format_like_paper, limits_to_json

    geom = geometry_from_args(args)
    pivot = None
    if args.pivot:
        try:
            pivot = [float(v) for v in args.pivot.split(",")]
        except ValueError:
            pivot = []
        if len(pivot) != 3:
            raise UserError(f"--pivot needs X,Y,Z in mm, got {args.pivot!r}")
    try:
        limits = axis_limits(geom, pivot=pivot, **(PAPER_SETTINGS if args.paper else {}))
    except ValueError as exc:
        raise UserError(str(exc)) from None
    if args.json:
        print_json(limits_to_json(limits))
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{geom.name}: stroke ±{geom.stroke:g} mm, inclination ≤ "
                  f"{geom.max_inclination:g}°" + (" (paper settings)" if args.paper else ""))
    for col in ("axis", "min", "max", "unit", "binds at min", "binds at max"):
        table.add_column(col, justify="right" if col in ("min", "max") else "left")
    def fmt(v: float) -> str:
        return format_like_paper(v) if args.paper else f"{v:.4f}"

    for name, lim in limits.items():
        table.add_row(
            name, fmt(lim.min), fmt(lim.max), lim.unit,
            lim.binds("min"),
            lim.binds("max"),
        )
    Console().print(table)
    return 0
