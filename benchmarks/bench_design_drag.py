"""Benchmark: a base-radius drag in the Design panel, server side (no browser).

Run:  python benchmarks/bench_design_drag.py [--seconds 5] [--rate 20] [--points 100000]

Sends base-radius requests the way the slider does (``DesignPanel.request_params``) at
``--rate`` Hz for ``--seconds``, sweeping the slider's whole range (start → min → max →
start), then reports how many geometries were applied (the rest were coalesced), how long one
apply and one metrics pass took, and the delay from the last request to the last value being
applied (scene rebuilt) and to its metrics (volume, condition numbers) being shown.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from hexview.viewer import HexapodViewer
from hexview.viewer._panels.design import SLIDER_SPECS


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rate", type=float, default=20.0)
    ap.add_argument("--points", type=int, default=100_000, help="live cloud points")
    args = ap.parse_args()

    app = HexapodViewer(port=0, hdri=False, cloud_points=args.points)
    panel = app.panels["DesignPanel"]
    app.wait_idle(60)
    _, lo, hi, _ = SLIDER_SPECS["base_radius"]
    start = panel.params_from_sliders()
    r0 = round(start.base_radius, 2)
    n = int(round(args.seconds * args.rate))
    u = np.linspace(0.0, 1.0, n)
    # triangle: r0 → lo (first quarter) → hi (middle half) → r0 (last quarter)
    radii = np.interp(u, [0.0, 0.25, 0.75, 1.0], [r0, lo, hi, r0]).round(2)
    applied0, durations = panel.applied_count, []
    t_next = time.monotonic()
    for r in radii:
        panel.request_params(start.replace(base_radius=float(r)), control="base_radius")
        t_next += 1.0 / args.rate
        time.sleep(max(0.0, t_next - time.monotonic()))
    t_last = time.time()
    panel._apply_worker.wait_idle(30)
    t_applied = panel.applied_at
    app.wait_idle(60)
    t_metrics = time.time()
    ok = panel.history.current.params is not None and \
        panel.history.current.params.base_radius == float(radii[-1])
    durations = panel._apply_worker.last_duration
    print(f"{n} requests at {args.rate:g} Hz over {args.seconds:g} s (base radius {lo:g}–{hi:g} "
          f"mm), {panel.applied_count - applied0} geometries applied, "
          f"{panel._apply_worker.runs} apply runs in all")
    print(f"last value {radii[-1]:g} mm applied: {ok}; applied {t_applied - t_last:+.3f} s after "
          f"the last request; metrics shown {t_metrics - t_last:+.3f} s after it")
    print(f"last apply {1e3 * durations:.1f} ms; metrics pass {panel.metrics_ms:.1f} ms; "
          f"median frame {statistics.median(app.render_ms):.1f} ms")
    app.stop()


if __name__ == "__main__":
    main()
