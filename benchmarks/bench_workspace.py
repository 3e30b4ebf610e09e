"""Workspace benchmark: exact column method vs the paper's grid loop, live-cloud latency.

Run:  .venv/bin/python benchmarks/bench_workspace.py [--geometry FILE] [--step 0.5] [--repeat 7]
                                                    [--paper-repeat 3] [--skip-slow]
      .venv/bin/python benchmarks/bench_workspace.py --geometries [FILE ...]

``--geometries`` runs only the per-geometry comparison (one table row per geometry, default:
every TOML in ``benchmarks/geometries/``: +z axes, constant tilted axes, joint-mount tilts of
6° and 20° towards each leg's home direction, base axes splayed 45° with θ = 50°).

Every time is a median over repeats *in this run* (wall clock, ``time.perf_counter``) with the
median CPU time of the process (``time.process_time``) beside it; ratios compare methods timed
in the same run. All kernels are single-threaded numba (no ``parallel=True``/``prange``), so
CPU ≈ wall unless the machine is overloaded. Each row says which outputs the timed call
computes. Volume accuracy is judged against the exact method at step/8 (midpoint errors fall
like Δ², far below either method's error at Δ) and a 4 M-point Monte Carlo estimate.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import statistics
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from hexview import workspace as ws
from hexview.constraints import feasible
from hexview.geometry import Geometry, build_classic_6_6, default_geometry, load_geometry


def _median(fn: Callable[[], object], repeat: int) -> tuple[float, float, object]:
    """Median wall and CPU seconds of ``repeat`` calls, and the last result."""
    walls, cpus, out = [], [], None
    for _ in range(max(1, repeat)):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus), out


def _geometry(path: str | None) -> Geometry:
    if path:
        return load_geometry(path)
    try:
        return default_geometry()
    except Exception:  # bundled default not written yet
        return build_classic_6_6(107, 150, 10, 30, 270, 25)


def _cli_json(path: str | None, step: float) -> dict:
    """``hexview workspace --step STEP --json`` in-process; its printed JSON."""
    from hexview.cli import main

    argv = ["workspace", "--step", f"{step:g}", "--json"]
    if path:
        argv[1:1] = ["--geometry", path]
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(argv) == 0
    return json.loads(buf.getvalue())


GEOMETRIES = Path(__file__).with_name("geometries")


def _monte_carlo(geom: Geometry, n: int, seed: int = 0) -> tuple[float, float]:
    """Monte Carlo volume of the home-orientation workspace in its bounding box, and 1σ."""
    box = ws.bounding_box(geom)
    rng = np.random.default_rng(seed)
    frac, done = 0.0, 0
    while done < n:  # in chunks, to bound memory
        k = min(1_000_000, n - done)
        p = rng.uniform(box[:, 0], box[:, 1], (k, 3))
        frac += float(feasible(geom, np.c_[p, np.zeros((k, 3))]).sum())
        done += k
    frac /= n
    vbox = float(np.prod(box[:, 1] - box[:, 0]))
    return frac * vbox, float(np.sqrt(frac * (1 - frac) / n)) * vbox


def compare_geometries(paths: list[str], step: float, repeat: int, paper_repeat: int,
                       n_mc: int = 4_000_000) -> None:
    """One row per geometry file: the paper loop (axis-limit bounds, as in the paper, and the
    bounding box) against the exact method's volume-plus-points path, its full output and the
    CLI's own ``seconds``, all timed in this run (medians; wall and CPU), and every volume
    against a dense Monte Carlo estimate."""
    print(f"step {step} mm; times: median wall s (median CPU s); paper loop median of "
          f"{paper_repeat}, exact rows median of {repeat}; MC {n_mc:,} points")
    head = (f"{'geometry':22s} {'paper axis':>16s} {'paper box':>16s} {'exact vol+pts':>16s} "
            f"{'exact full':>16s} {'CLI --json':>8s} {'full/axis':>9s} {'full/box':>8s} "
            f"{'CLI/axis':>8s} {'vol+pts/axis':>12s}  {'exact vs MC':>11s} {'MC 1σ':>6s} "
            f"{'paper axis vs MC':>16s} {'paper box vs MC':>15s} {'bound':>7s}")
    print(head)
    for path in paths:
        geom = load_geometry(path)
        ws.translational_workspace(geom, step=4.0, max_points=10)  # warm up
        _cli_json(path, 4.0)
        ta, ca, pa = _median(lambda g=geom: ws.paper_grid_workspace(g, step=step), paper_repeat)
        tb, cb, pb = _median(lambda g=geom: ws.paper_grid_workspace(g, step=step, bounds="box"),
                             1)
        tv, cv, _ = _median(lambda g=geom: ws.translational_workspace(
            g, step=step, max_points=3000, error_bound=False, exact_extents=False), repeat)
        tf, cf, full = _median(lambda g=geom: ws.translational_workspace(
            g, step=step, max_points=3000), repeat)
        t_cli = statistics.median(_cli_json(path, step)["seconds"] for _ in range(repeat))
        mc, se = _monte_carlo(geom, n_mc)
        v = full.volume_mm3

        def pct(x: float, mc: float = mc) -> str:
            return f"{100 * (x - mc) / mc:+.3f} %"

        print(f"{Path(path).stem:22s} {ta:7.3f} ({ca:6.3f}) {tb:7.3f} ({cb:6.3f}) "
              f"{tv:7.4f} ({cv:6.4f}) {tf:7.4f} ({cf:6.4f}) {t_cli:8.4f} {ta / tf:8.0f}x "
              f"{tb / tf:7.0f}x {ta / t_cli:7.0f}x {ta / tv:11.0f}x  {pct(v):>11s} "
              f"{100 * se / mc:5.3f}% {pct(pa.volume_mm3):>16s} {pct(pb.volume_mm3):>15s} "
              f"±{100 * full.volume_error_mm3 / v:4.2f}%", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--geometries", nargs="*", metavar="FILE",
                    help="per-geometry comparison only (default files: benchmarks/geometries/)")
    ap.add_argument("--geometry")
    ap.add_argument("--step", type=float, default=0.5)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--paper-repeat", type=int, default=3)
    ap.add_argument("--skip-slow", action="store_true",
                    help="skip the compiled-batch grid and the boundary mesh")
    args = ap.parse_args()
    if args.geometries is not None:
        paths = args.geometries or sorted(str(p) for p in GEOMETRIES.glob("*.toml"))
        compare_geometries(paths, args.step, args.repeat, args.paper_repeat)
        return
    geom = _geometry(args.geometry)
    step, rep = args.step, args.repeat
    print(f"geometry: {geom!r}, step {step} mm")
    print("threads: all kernels single-threaded numba (no prange); CPU = time.process_time")

    # warm up the compiled kernels
    ws.translational_workspace(geom, step=4.0, max_points=10)
    ws.live_cloud(geom, n_points=1000)
    ws.live_cloud(geom, n_points=3000, color_by="tilt", tilt_samples=300)
    _cli_json(args.geometry, 4.0)

    ref = ws.translational_workspace(geom, step=step / 8, max_points=10).volume_mm3
    box = ws.bounding_box(geom)
    rng = np.random.default_rng(0)
    n_mc = 4_000_000
    p = rng.uniform(box[:, 0], box[:, 1], (n_mc, 3))
    frac = feasible(geom, np.c_[p, np.zeros((n_mc, 3))]).mean()
    vbox = float(np.prod(box[:, 1] - box[:, 0]))
    mc, mc_se = frac * vbox, np.sqrt(frac * (1 - frac) / n_mc) * vbox
    print(f"reference volume (exact, step {step / 8:g}): {ref:.1f} mm³; "
          f"Monte Carlo: {mc:.1f} ± {mc_se:.1f} mm³")

    def exact(**kw):
        return lambda: ws.translational_workspace(geom, step=step, max_points=3000, **kw)

    rows = []
    t, c, paper = _median(lambda: ws.paper_grid_workspace(geom, step=step), args.paper_repeat)
    rows.append(("paper grid loop, axis-limit bounds", "volume, grid points, extents", t, c,
                 paper.volume_mm3, None))
    t_paper = t
    t, c, m = _median(lambda: ws.paper_grid_workspace(geom, step=step, bounds="box"), 1)
    rows.append(("paper grid loop, bounding box", "volume, grid points, extents", t, c,
                 m.volume_mm3, None))
    if not args.skip_slow:
        t, c, m = _median(lambda: ws.translational_workspace(
            geom, step=step, method="grid", max_points=3000), 1)
        rows.append(("grid, compiled batch", "volume, grid points, extents, 3000 pts", t, c,
                     m.volume_mm3, None))
    t, c, m = _median(exact(error_bound=False, exact_extents=False), rep)
    rows.append(("exact columns: volume + points", "volume, z extent, grid count, 3000 pts",
                 t, c, m.volume_mm3, None))
    t, c, m = _median(exact(exact_extents=False), rep)
    rows.append(("exact columns: + rigorous bound (fused)", "... + volume bounds", t, c,
                 m.volume_mm3, m.volume_error_mm3))
    t, c, m = _median(exact(), rep)
    rows.append(("exact columns: full (API/CLI default)", "... + bounds + exact x/y extents",
                 t, c, m.volume_mm3, m.volume_error_mm3))
    print(f"\n{'method':40s} {'computes':40s} {'median s':>9s} {'cpu s':>8s} "
          f"{'volume mm³':>11s} {'err vs ref':>10s} {'speed-up':>9s}")
    for name, what, t, c, v, bound in rows:
        extra = f"  (bound ±{bound:.0f})" if bound is not None else ""
        print(f"{name:40s} {what:40s} {t:9.4f} {c:8.4f} {v:11.1f} {v - ref:+10.1f} "
              f"{t_paper / t:8.1f}x{extra}")
    print(f"grid error vs ref at Δ={step:g}: {abs(paper.volume_mm3 - ref):.1f} mm³; "
          f"exact: {abs(m.volume_mm3 - ref):.1f} mm³")

    # the done criterion: the CLI's own reported seconds, same run as the paper loop
    cli = [_cli_json(args.geometry, step) for _ in range(rep)]
    t_cli = statistics.median(r["seconds"] for r in cli)
    v_cli = cli[-1]["volume_mm3"]
    print(f"\n`hexview workspace --step {step:g} --json`: seconds (its own, median of {rep}) "
          f"{t_cli:.4f}, {t_paper / t_cli:.0f}x the paper loop; volume {v_cli:.1f} mm³, "
          f"{100 * (v_cli - mc) / mc:+.3f} % vs Monte Carlo (±{100 * mc_se / mc:.3f} % 1σ); "
          f"prints bound ±{cli[-1]['volume_error_mm3']:.0f} and exact extents (included)")

    # a fresh process, as a user runs it: the first call also loads the cached numba kernels
    exe = Path(sys.executable).with_name("hexview")
    cold = []
    for _ in range(3):
        argv = [str(exe), "workspace", "--step", f"{step:g}", "--json"]
        if args.geometry:
            argv[2:2] = ["--geometry", args.geometry]
        out = subprocess.run(argv, capture_output=True, text=True, check=True).stdout
        cold.append(json.loads(out)["seconds"])
    t_cold = statistics.median(cold)
    print(f"  same, fresh process (first call loads the cached kernels), median of 3: "
          f"{t_cold:.4f} s, {t_paper / t_cold:.0f}x the paper loop")

    print(f"\nlive_cloud, 100k points (median of {rep} runs; wall / cpu):")
    for ori in [(0, 0, 0), (3, -2, 15), (-4, 3, -8), (2, 2, -20), (6, 0, 0)]:
        t, c, cloud = _median(lambda o=ori: ws.live_cloud(geom, o, n_points=100_000), rep)
        print(f"  orientation {str(ori):14s}: {t * 1e3:6.1f} ms / {c * 1e3:6.1f} ms cpu, "
              f"{len(cloud.points)} pts, volume {cloud.volume_mm3:.0f} mm³")
    t, c, _ = _median(lambda: ws.sample_uniform(geom, (3, -2, 15), 100_000), rep)
    print(f"  (for comparison: sample_uniform i.i.d. rejection, 100k, (3,-2,15), no colours: "
          f"{t * 1e3:.1f} ms / {c * 1e3:.1f} ms cpu)")
    t, c, _ = _median(lambda: ws.live_cloud(geom, n_points=100_000, color_by="tilt"), rep)
    print(f"  colour by tilt (~1500 exact max_tilt samples, nearest of 27 voxels): "
          f"{t * 1e3:.0f} ms / {c * 1e3:.0f} ms cpu")
    if not args.skip_slow:
        t, c, mesh = _median(lambda: ws.boundary_mesh(geom, step=1.0), 1)
        print(f"boundary_mesh step 1 mm: {t:.2f} s, {len(mesh.faces)} faces, watertight "
              f"{mesh.is_watertight}, volume {mesh.volume:.0f} mm³")


if __name__ == "__main__":
    main()
