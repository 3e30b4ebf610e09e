"""Workspace benchmark: exact column method vs the paper's grid loop, live-cloud latency.

Run:  .venv/bin/python benchmarks/bench_workspace.py [--geometry FILE] [--step 0.5] [--repeat 5]

Prints medians (seconds) measured in this run and their ratios. Volume accuracy is judged
against the exact method at step/8 (midpoint errors fall like Δ², so that is far below either
method's error at Δ) and a 4 M-point Monte Carlo estimate.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from hexview import workspace as ws
from hexview.constraints import feasible
from hexview.geometry import build_classic_6_6, default_geometry, load_geometry


def _median(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--geometry")
    ap.add_argument("--step", type=float, default=0.5)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    if args.geometry:
        geom = load_geometry(args.geometry)
    else:
        try:
            geom = default_geometry()
        except Exception:  # bundled default not written yet
            geom = build_classic_6_6(107, 150, 10, 30, 270, 25)
    step = args.step
    print(f"geometry: {geom!r}, step {step} mm")

    # warm up the compiled kernels
    ws.translational_workspace(geom, step=4.0, max_points=10)
    ws.live_cloud(geom, n_points=1000)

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

    t_paper, paper = _median(lambda: ws.paper_grid_workspace(geom, step=step), 1)
    t_paper_box, paper_box = _median(
        lambda: ws.paper_grid_workspace(geom, step=step, bounds="box"), 1)
    t_grid, grid = _median(lambda: ws.translational_workspace(
        geom, step=step, method="grid", max_points=3000), max(1, args.repeat // 2))
    t_exact, exact = _median(lambda: ws.translational_workspace(
        geom, step=step, max_points=3000), args.repeat)
    rows = [("paper grid loop, axis-limit bounds", t_paper, paper.volume_mm3, None),
            ("paper grid loop, bounding box", t_paper_box, paper_box.volume_mm3, None),
            ("grid, compiled batch", t_grid, grid.volume_mm3, None),
            ("exact columns (+bounds, extent, 3000 pts)", t_exact, exact.volume_mm3,
             exact.volume_error_mm3)]
    print(f"\n{'method':45s} {'median s':>9s} {'volume mm³':>12s} {'err vs ref':>11s} "
          f"{'speed-up':>9s}")
    for name, t, v, bound in rows:
        extra = f"  (bound ±{bound:.0f})" if bound is not None else ""
        print(f"{name:45s} {t:9.4f} {v:12.1f} {v - ref:+11.1f} {t_paper / t:8.1f}x{extra}")

    print("\nlive_cloud, 100k points (median of", args.repeat, "runs):")
    for ori in [(0, 0, 0), (3, -2, 15), (-5, 4, -30)]:
        t, cloud = _median(lambda o=ori: ws.live_cloud(geom, o, n_points=100_000), args.repeat)
        print(f"  orientation {ori}: {t * 1e3:6.1f} ms, volume {cloud.volume_mm3:.0f} mm³")
    t, _ = _median(lambda: ws.live_cloud(geom, n_points=100_000, color_by="tilt"), 3)
    print(f"  colour by tilt (1500 exact samples, nearest neighbour): {t * 1e3:.0f} ms")
    t, mesh = _median(lambda: ws.boundary_mesh(geom, step=1.0), 1)
    print(f"boundary_mesh step 1 mm: {t:.2f} s, {len(mesh.faces)} faces, watertight "
          f"{mesh.is_watertight}, volume {mesh.volume:.0f} mm³")


if __name__ == "__main__":
    main()
