"""Benchmark: batch IK and FK against per-pose Python loops in the paper's style.

Run:  python benchmarks/bench_core.py [--quick]

Everything is measured in the same run on one core (the kernels are single-threaded);
each figure is the median of several repeats. Ratios are hexview / paper-style loop.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402
from scipy.optimize import least_squares  # noqa: E402

from hexview import default_geometry, forward_kinematics, leg_lengths  # noqa: E402
from hexview.constraints import feasible  # noqa: E402


def median_time(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def paper_rotation(a: float, b: float, c: float) -> np.ndarray:
    rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
    rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
    return rz @ ry @ rx


def paper_ik(geom, pose) -> np.ndarray:
    """The paper's Eq. (5)-(6) per pose: l_i = T + R p_i - b_i, L_i = |l_i|."""
    t = np.array([pose[0], pose[1], geom.home_z + pose[2]])
    r = paper_rotation(*np.radians(pose[3:]))
    return np.array([np.linalg.norm(t + r @ geom.platform_joints[i] - geom.base_joints[i])
                     for i in range(6)])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    geom = default_geometry()
    rng = np.random.default_rng(0)
    n_batch = 200_000 if args.quick else 2_000_000
    n_loop = 2_000 if args.quick else 10_000
    poses = rng.uniform(-1, 1, (n_batch, 6)) * [40, 40, 18, 6, 6, 20]
    leg_lengths(geom, poses[:10])  # compile / load the cached kernel outside the timing

    t_batch = median_time(lambda: leg_lengths(geom, poses), 5)
    t_loop = median_time(lambda: [paper_ik(geom, p) for p in poses[:n_loop]], 3)
    ik_rate, loop_rate = n_batch / t_batch, n_loop / t_loop
    print(f"IK   hexview batch : {ik_rate / 1e6:8.2f} M poses/s  ({n_batch} poses)")
    print(f"IK   paper loop    : {loop_rate / 1e3:8.2f} k poses/s  ({n_loop} poses)")
    print(f"IK   ratio         : {ik_rate / loop_rate:8.0f} x")

    ok = feasible(geom, poses)
    fk_poses = poses[ok][: n_batch // 4]
    lengths = leg_lengths(geom, fk_poses)
    forward_kinematics(geom, lengths[:10])
    res = forward_kinematics(geom, lengths, tol=1e-9)
    t_fk = median_time(lambda: forward_kinematics(geom, lengths, tol=1e-9), 5)
    n_conv = int(res.converged.sum())
    fk_rate = n_conv / t_fk

    n_fk_loop = 200 if args.quick else 1000

    def loop_fk() -> None:
        for L in lengths[:n_fk_loop]:
            least_squares(lambda q, L=L: paper_ik(geom, q) - L, np.zeros(6), xtol=1e-15,
                          ftol=1e-15, gtol=1e-15)

    t_fk_loop = median_time(loop_fk, 3)
    fk_loop_rate = n_fk_loop / t_fk_loop
    err = np.abs(res.poses - fk_poses).max()
    print(f"FK   hexview batch : {fk_rate / 1e3:8.1f} k converged solves/s "
          f"({n_conv}/{len(lengths)} converged at 1e-9 mm, max pose error {err:.1e})")
    print(f"FK   per-pose scipy least_squares loop: {fk_loop_rate:8.1f} solves/s")
    print(f"FK   ratio         : {fk_rate / fk_loop_rate:8.0f} x")


if __name__ == "__main__":
    main()
