"""Benchmark the viewer's XY/XZ/YZ projections: exact map + slices + three drawn images.

Run: ``.venv/bin/python benchmarks/bench_projections.py [--n 20]``. Prints the median and the
worst wall time and CPU time of one regeneration (what the Projections panel does after each
pose change), at orientations spread over ±3° tilt and ±8° rz.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import hexview as hv
from hexview.limits import axis_limits
from hexview.viewer import _projections as pj


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20, help="regenerations to time")
    args = ap.parse_args()
    geom = hv.default_geometry()
    limits = axis_limits(geom)
    canvases = {p: pj.ProjectionCanvas() for p in pj.PLANES}
    path = np.column_stack([np.linspace(-20, 20, 1500), np.zeros(1500),
                            np.linspace(-5, 5, 1500), np.zeros((1500, 3))])
    rng = np.random.default_rng(0)

    def once(pose: np.ndarray) -> tuple[float, float, float]:
        c0, t0 = time.process_time(), time.perf_counter()
        proj = pj.compute_projections(geom, pose, path=path, path_bad=np.zeros(1500, bool),
                                      waypoints=path[[0, -1]], limits=limits)
        for name, view in proj.views.items():
            pj.figure_image(canvases[name].update(view, proj.orientation))
        return 1e3 * (time.perf_counter() - t0), 1e3 * (time.process_time() - c0), \
            proj.compute_ms

    once(np.zeros(6))  # compile the exact kernels, load fonts
    rows = []
    for _ in range(args.n):
        pose = np.concatenate([rng.uniform(-10, 10, 3), rng.uniform(-3, 3, 2),
                               rng.uniform(-8, 8, 1)])
        rows.append(once(pose))
    wall, cpu, comp = np.array(rows).T
    print(f"projections regeneration ({args.n} poses, load average "
          f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    print(f"  wall : median {np.median(wall):6.1f} ms, max {wall.max():6.1f} ms")
    print(f"  CPU  : median {np.median(cpu):6.1f} ms, max {cpu.max():6.1f} ms")
    print(f"  of which exact map + slices (wall): median {np.median(comp):6.1f} ms")


if __name__ == "__main__":
    main()
