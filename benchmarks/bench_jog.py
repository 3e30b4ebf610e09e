"""Jog benchmarks: latency from a typed target to the first setpoint sent, and the time to
recompute the conditional ranges (feasible interval of each axis given the other five).

    python benchmarks/bench_jog.py [--quick]

Latency is measured through the viewer's own path: a pose-slider change (what the number box
sends) → the jog panel → the clamp → the committed, checked trajectory → the jog loop's next
cycle → ``send_setpoint`` on the simulated controller, at the default 50 Hz jog rate (so up to
one 20 ms cycle of waiting is part of it).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import hexview as hv
from hexview.jog import conditional_ranges


def bench_ranges(n: int) -> None:
    geom = hv.default_geometry()
    rng = np.random.default_rng(0)
    scale = np.array([30, 30, 12, 4, 4, 12.0])
    poses = [p for p in rng.uniform(-0.5, 0.5, (n, 6)) * scale]
    conditional_ranges(geom, poses[0])  # JIT warm-up
    ms = []
    for p in poses:
        t0 = time.perf_counter()
        conditional_ranges(geom, p)
        ms.append(1e3 * (time.perf_counter() - t0))
    print(f"conditional ranges (6 axes, both ends): median {np.median(ms):.2f} ms, "
          f"p90 {np.percentile(ms, 90):.2f} ms per pose ({n} poses; goal ≤ 5 ms)")


def bench_latency(n: int) -> None:
    from hexview.viewer import HexapodViewer

    app = HexapodViewer(port=0, hdri=False, cloud_points=2000)
    try:
        cp, jp, pp = (app.panels[k] for k in ("ControllerPanel", "JogPanel", "PosePanel"))
        cp.connect("sim://")
        cp.wait_idle()
        loop = jp.start_jog()
        lat = []
        for k in range(n):
            x = 2.0 * ((k % 2) * 2 - 1)
            t0 = time.perf_counter()
            pp.sliders["x"].value = x  # what a typed number box does on the server
            while loop.first_sent_at is None:
                time.sleep(0.0005)
            lat.append(1e3 * (loop.first_sent_at - t0))
            while loop.jogger.moving:
                time.sleep(0.01)
        print(f"jog latency number box → first setpoint sent: median {np.median(lat):.1f} ms, "
              f"max {np.max(lat):.1f} ms ({n} targets at {loop.rate_hz:g} Hz)")
        jp.stop_jog()
    finally:
        app.stop()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args()
    bench_ranges(50 if args.quick else 500)
    bench_latency(4 if args.quick else 12)


if __name__ == "__main__":
    main()
