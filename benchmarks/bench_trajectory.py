"""Benchmarks for hexview.trajectory (run: .venv/bin/python benchmarks/bench_trajectory.py).

1. validate one hour at 2 kHz (7.2 M samples, analytic pose derivatives) — target ≤ 2 s —
   against a naive per-sample Python loop (timed on a slice, scaled to the same count).
2. sampling a planned 10 s trajectory at 2 kHz: vectorized piecewise-polynomial evaluation vs
   ruckig ``at_time`` per sample (into a preallocated array).
Medians of repeated runs; the machine's load is printed because it is shared.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from hexview.geometry import build_classic_6_6, default_geometry
from hexview.trajectory import MotionLimits, plan, validate_samples


def _geom():
    try:
        return default_geometry()
    except Exception:  # bundled file not there yet
        return build_classic_6_6(107, 150, 10, 30, 270, 25)


def _median(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _naive_validate(geom, poses, vel, vlim):
    """Per-sample Python loop: IK, stroke, inclination and leg velocity via the Jacobian."""
    from hexview.kinematics import jacobian

    lmin, lmax = geom.length_min, geom.length_max
    bad = 0
    for n in range(len(poses)):
        x, y, z, a, b, c = poses[n]
        a, b, c = np.radians([a, b, c])
        ca, sa, cb, sb, cc, sc = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(c), np.sin(c)
        rot = np.array([[cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa],
                        [sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa],
                        [-sb, cb * sa, cb * ca]])
        legs = np.array([x, y, geom.home_z + z]) + geom.platform_joints @ rot.T - geom.base_joints
        length = np.linalg.norm(legs, axis=1)
        incl = np.degrees(np.arccos(legs[:, 2] / length))
        ldot = jacobian(geom, poses[n]) @ vel[n]
        bad += bool(((length < lmin) | (length > lmax) | (incl > geom.max_inclination)
                     | (np.abs(ldot) > vlim)).any())
    return bad


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", type=float, default=1.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    geom = _geom()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; geometry {geom.name}")

    n = int(args.hours * 3600 * 2000)
    t = np.arange(n) / 2000.0
    amp = np.array([5.0, 4.0, 3.0, 1.0, 1.0, 2.0])
    w = 2 * np.pi / np.array([60.0, 45.0, 30.0, 50.0, 70.0, 90.0])
    arg = w * t[:, None]
    poses = amp * np.sin(arg)
    vel = amp * w * np.cos(arg)
    acc = -amp * w**2 * np.sin(arg)
    del arg
    validate_samples(geom, t[:1000], poses[:1000], vel[:1000], acc[:1000])  # JIT warm-up
    rep = None

    def run():
        nonlocal rep
        rep = validate_samples(geom, t, poses, vel, acc)

    c0 = os.times()
    tv = _median(run, args.repeat)
    c1 = os.times()
    cpu = (c1.user - c0.user + c1.system - c0.system) / args.repeat
    m = 3000
    tn = _median(lambda: _naive_validate(geom, poses[:m], vel[:m], 10.0), 1) * n / m
    print(f"validate {n:,} samples ({args.hours:g} h at 2 kHz): median {tv:.3f} s "
          f"({tv / n * 1e9:.0f} ns/sample; CPU time {cpu:.3f} s per run), "
          f"feasible={rep.feasible}; naive per-sample loop "
          f"≈ {tn:.0f} s (from {m} samples) → {tn / tv:.0f}× faster")

    # sampling a planned trajectory
    from ruckig import InputParameter, Ruckig, Synchronization, Trajectory

    lim = MotionLimits()
    wps = np.array([[0, 0, 0, 0, 0, 0], [20, 10, 5, 2, 1, 3], [0, 0, 0, 0, 0, 0]], float)
    traj = plan(wps, lim)
    tp = _median(lambda: plan(wps, lim), max(3, args.repeat))
    otg, inp, tr = Ruckig(6), InputParameter(6), Trajectory(6)
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = (list(x) for x in (
        lim.velocity, lim.acceleration, lim.jerk))
    inp.synchronization = Synchronization.Phase

    def naive():
        out = np.empty((len(traj), 6))
        k = 0
        for s in range(len(wps) - 1):
            inp.current_position, inp.target_position = wps[s].tolist(), wps[s + 1].tolist()
            otg.calculate(inp, tr)
            for tt in np.arange(0, tr.duration, 1 / 2000.0):
                if k < len(out):
                    out[k] = tr.at_time(tt)[0]
                    k += 1
        return out

    tnaive = _median(naive, 1)
    print(f"plan + sample {traj.duration:.2f} s at 2 kHz ({len(traj):,} samples, p/v/a/j): "
          f"median {tp * 1e3:.1f} ms; ruckig at_time loop (positions only) "
          f"{tnaive * 1e3:.1f} ms → {tnaive / tp:.1f}× faster")


if __name__ == "__main__":
    main()
