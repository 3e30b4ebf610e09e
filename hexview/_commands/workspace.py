"""``hexview workspace``: translational workspace volume, extent and exports."""

from __future__ import annotations

import argparse
import sys

from hexview._commands.common import add_geometry_options, geometry_from_args, print_json


def _three(text: str) -> tuple[float, float, float]:
    try:
        vals = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--orientation: not numbers: {text!r}") from None
    if len(vals) != 3:
        raise argparse.ArgumentTypeError(f"--orientation needs RX,RY,RZ (3 values), got {text!r}")
    return vals  # type: ignore[return-value]


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "workspace",
        help="translational workspace at a fixed orientation: volume, extent, exports",
        description="Map the translational workspace at a fixed orientation. --method exact "
        "(default) solves each vertical column in closed form (spherical shells and cones) and "
        "integrates the interval lengths, with a rigorous volume error bound; --method grid is "
        "the paper's regular-grid classification. --out writes a point cloud (.ply/.csv/.npz, "
        "downsampled to --max-points, coloured by the normalised margin) or the boundary mesh "
        "(.glb/.stl).",
    )
    add_geometry_options(p)
    p.add_argument("--step", type=float, default=0.5, metavar="MM", help="grid step Δ (0.5)")
    p.add_argument("--orientation", type=_three, default=(0.0, 0.0, 0.0), metavar="RX,RY,RZ",
                   help="fixed orientation in degrees (default 0,0,0)")
    p.add_argument("--method", choices=("exact", "grid"), default="exact")
    p.add_argument("--bounds", choices=("box", "axis"), default="box",
                   help="grid method: bounding box (default) or the paper's axis-limit bounds")
    p.add_argument("--out", metavar="FILE", help="write .ply/.csv/.npz cloud or .glb/.stl mesh")
    p.add_argument("--max-points", type=int, default=3000, metavar="N",
                   help="points in the exported cloud (default 3000, as in the paper)")
    p.add_argument("--color-by", choices=("margin", "tilt"), default="margin",
                   help="value exported with the cloud (tilt: max tilt in any direction, deg)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from hexview._commands.common import UserError

    if not args.step > 0:
        raise UserError(f"--step must be positive, got {args.step:g}")
    if args.max_points <= 0:
        raise UserError(f"--max-points must be positive, got {args.max_points}")
    out = Path(args.out) if args.out else None
    if out is not None and out.suffix.lower() not in (".ply", ".csv", ".npz", ".glb", ".stl"):
        raise UserError(f"--out {out}: unknown format {out.suffix!r}; "
                        "use .ply, .csv, .npz (cloud) or .glb, .stl (mesh)")
    geom = geometry_from_args(args)

    from hexview.workspace import translational_workspace

    with _progress(args.method == "grid") as progress:
        wmap = translational_workspace(geom, args.orientation, args.step, args.method,
                                       bounds=args.bounds, max_points=args.max_points,
                                       progress=progress)
    result = wmap.to_json()
    result["geometry"] = geom.source
    if out is not None:
        result["out"] = _export(geom, wmap, out, args)
    if args.json:
        print_json(result)
        return 0
    _print_table(geom, result)
    return 0


def _export(geom, wmap, out, args) -> str:
    from hexview.export import export_cloud, export_mesh

    if out.suffix.lower() in (".glb", ".stl"):
        from hexview.workspace import boundary_mesh

        mesh = boundary_mesh(geom, wmap.orientation, step=max(args.step, 1.0))
        export_mesh(out, mesh)
        return str(out)
    pts = wmap.points
    if args.color_by == "tilt":
        from hexview.workspace import max_tilt

        values = max_tilt(geom, pts, rz=wmap.orientation[2])
    else:
        import numpy as np

        from hexview.constraints import min_normalized_margin

        poses = np.concatenate([pts, np.broadcast_to(np.array(wmap.orientation), pts.shape)], 1)
        values = min_normalized_margin(geom, poses)
    export_cloud(out, pts, values)
    return str(out)


class _progress:
    """A rich progress bar for the grid method, only when stderr is a terminal."""

    def __init__(self, wanted: bool) -> None:
        self.bar = None
        if wanted and sys.stderr.isatty():
            from rich.console import Console
            from rich.progress import Progress

            self.bar = Progress(console=Console(stderr=True), transient=True)

    def __enter__(self):
        if self.bar is None:
            return None
        self.bar.start()
        task = self.bar.add_task("grid", total=None)

        def update(done: int, total: int) -> None:
            self.bar.update(task, completed=done, total=total)

        return update

    def __exit__(self, *exc) -> None:
        if self.bar is not None:
            self.bar.stop()


def _print_table(geom, r: dict) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"{geom.name}: workspace at orientation {tuple(r['orientation_deg'])}°, "
                  f"{r['method']} method, Δ = {r['step_mm']:g} mm")
    table.add_column("quantity")
    table.add_column("value", justify="right")
    err = r["volume_error_mm3"]
    table.add_row("volume", f"{r['volume_mm3']:.1f} mm³" + (f" ± {err:.1f}" if err else ""))
    for axis, (lo, hi) in r["extent"].items():
        table.add_row(f"extent {axis}", f"{lo:.3f} … {hi:.3f} mm")
    if r.get("collisions"):
        table.add_row("without collisions", f"{r['volume_without_collisions_mm3']:.1f} mm³")
        table.add_row("collisions", r["collisions"])
    table.add_row("grid points", f"{r['grid_points']}")
    table.add_row("seconds", f"{r['seconds']:.3f}")
    if r.get("out"):
        table.add_row("written", r["out"])
    Console().print(table)
