"""Benchmark the simulator: servo core (6 legs at 2 kHz), external-pose FK, CSV writing.

Run: ``.venv/bin/python benchmarks/bench_sim.py [--seconds 3600]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

from hexview.geometry import build_classic_6_6
from hexview.kinematics import leg_lengths
from hexview.sim import DynamicEffects, ServoParams, ServoSim, simulate_tracking, write_result


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=3600.0, help="simulated time for the core")
    args = ap.parse_args()
    geom = build_classic_6_6(107, 150, 10, 30, 270, 25)
    rate = 2000.0
    n = int(args.seconds * rate)
    t = np.arange(n) / rate
    poses = np.zeros((n, 6))
    poses[:, 0] = 3.0 * np.sin(2 * np.pi * 0.05 * t)
    poses[:, 5] = 0.5 * np.sin(2 * np.pi * 0.03 * t)
    t0 = time.perf_counter()
    cmd = leg_lengths(geom, poses)
    t_ik = time.perf_counter() - t0
    sim = ServoSim(ServoParams(), DynamicEffects(backlash_mm=np.full(6, 0.002),
                                                 resonance_hz=20, lag_tau_s=0.002))
    sim.reset(cmd[0])
    sim.step(cmd[:10])  # compile / load cache
    sim.reset(cmd[0])
    t0 = time.perf_counter()
    for k in range(0, n, 2000 * 60):  # one-minute blocks
        sim.step(cmd[k:k + 2000 * 60])
    t_servo = time.perf_counter() - t0
    print(f"IK {n} samples: {t_ik:.2f} s")
    print(f"servo core, {args.seconds:g} s simulated ({n} ticks x 6 legs, backlash+resonance+lag): "
          f"{t_servo:.2f} s wall, {args.seconds / t_servo:.0f}x real time")
    m = 120_000  # one minute with ext on every sample
    t0 = time.perf_counter()
    res = simulate_tracking(geom, t[:m], poses[:m])
    t_full = time.perf_counter() - t0
    print(f"simulate_tracking 60 s with ext (FK) on every sample: {t_full:.2f} s wall")
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        p = write_result(Path(d) / "rec.csv", res)
        t_w = time.perf_counter() - t0
        print(f"write 60 s recording ({m} rows, {p.stat().st_size / 1e6:.1f} MB): {t_w:.2f} s")


if __name__ == "__main__":
    main()
