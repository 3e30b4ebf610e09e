"""``hexview compare``: two geometries side by side (limits, volume, worst condition number)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "compare",
        help="two geometries side by side: axis limits, workspace volume, worst condition number",
        description="Compare geometry A with geometry B: single-axis limits from home, the "
        "translational workspace volume at home orientation (exact method) and the worst "
        "Jacobian condition number over that workspace, and how much of the workspace is "
        "reachable by A only, by B only and by both.",
    )
    p.add_argument("a", type=Path, metavar="A.toml", help="geometry A")
    p.add_argument("b", type=Path, metavar="B.toml", help="geometry B")
    p.add_argument("--json", action="store_true",
                   help='print JSON: {"a": {"name", "limits", "volume_mm3", "condition_max", '
                   '…}, "b": {…}, "difference": {…}}')
    p.add_argument("--step", type=float, default=0.5, metavar="MM",
                   help="column spacing of the volume computations (default 0.5 mm)")
    p.add_argument("--align", choices=("base", "home"), default="base",
                   help="for the A only / B only / both split: 'base' puts both hexapods on "
                   "the same base frame (default), 'home' lays their home poses on top of "
                   "each other")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from hexview._commands.common import UserError, print_json
    from hexview.compare import compare, compare_to_json, table_rows
    from hexview.geometry import load_geometry

    if not args.step > 0:
        raise UserError(f"--step must be positive, got {args.step:g}")
    a, b = load_geometry(args.a), load_geometry(args.b)
    sa, sb, diff = compare(a, b, step=args.step, align=args.align)
    if args.json:
        print_json(compare_to_json(sa, sb, diff))
        return 0
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"A = {sa.name}, B = {sb.name}")
    for col in ("", "A", "B", "B − A"):
        table.add_column(col, justify="left" if not col else "right")
    for row in table_rows(sa, sb):
        table.add_row(*row)
    console = Console()
    console.print(table)
    console.print(
        f"workspace at home orientation, {args.align}-aligned: A only "
        f"{diff.a_only_mm3 / 1e3:.1f} cm³, B only {diff.b_only_mm3 / 1e3:.1f} cm³, both "
        f"{diff.both_mm3 / 1e3:.1f} cm³ (volumes ±{sa.volume_error_mm3 / 1e3:.1f} / "
        f"±{sb.volume_error_mm3 / 1e3:.1f} cm³; condition number over {sa.n_points} points)")
    return 0
