"""Benchmark: a base-radius drag in the Design panel, server side or in headless chromium.

Run:  python benchmarks/bench_design_drag.py [--seconds 5] [--rate 20] [--points 100000]
      python benchmarks/bench_design_drag.py --browser --points 8000 [--runs 3]

Both sweep the slider's whole range (start → min → max → start) at ``--rate`` events/s for
``--seconds``.

- Server side (default): sends the values the way the slider does
  (``DesignPanel.request_params``) and reports how many were previewed and how many applied in
  full (the rest were coalesced), and the delay from the last request to the last value being
  applied (scene, limits, ranges) and to its metrics (volume, condition numbers) being shown.
- ``--browser``: drags the slider's thumb with the mouse in headless chromium (Playwright, as
  the browser tests do; one ``mouse.move`` per 1/rate s, fewer when the browser answers more
  slowly). Reports the moves, what reached the server, and, measured in the page (once per
  animation frame), the delay from the last move to

  * *drawn*: a frame shows the last value's hexapod (its preview or its full apply);
  * *fully recomputed*: a frame shows the last value applied and the Design panel's limits of
    that geometry (``axis_limits``, as ``hexview limits`` prints them) after the recompute.

  With ``--runs N`` it repeats the drag N times in one viewer and browser and prints medians.
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import sys
import time
from pathlib import Path

import numpy as np

from hexview.viewer import HexapodViewer
from hexview.viewer._panels.design import SLIDER_SPECS

RADIUS = SLIDER_SPECS["base_radius"][0]


def load() -> str:
    return " ".join(Path("/proc/loadavg").read_text().split()[:3]) if \
        Path("/proc/loadavg").exists() else f"{os.getloadavg()[0]:.2f}"


def server_side(args: argparse.Namespace) -> None:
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
    applied0, previews0 = panel.applied_count, panel.preview_count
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
    print(f"{n} requests at {args.rate:g} Hz over {args.seconds:g} s (base radius {lo:g}–{hi:g} "
          f"mm, {args.points} cloud points, load {load()}): "
          f"{panel.preview_count - previews0} previewed, "
          f"{panel.applied_count - applied0} applied in full")
    print(f"last value {radii[-1]:g} mm applied: {ok}; applied {t_applied - t_last:+.3f} s after "
          f"the last request; metrics shown {t_metrics - t_last:+.3f} s after it")
    print(f"metrics pass {panel.metrics_ms:.1f} ms; median frame "
          f"{statistics.median(app.render_ms):.1f} ms")
    app.stop()


def browser_drag(page, panel, app, seconds: float, rate: float) -> dict:
    """One drag of the base-radius thumb; the delays, measured in the page."""
    from browser_support import drawn_at, slider_number_box

    from hexview.design import geometry_from_params
    from hexview.limits import AXES, axis_limits

    label = page.locator("label").filter(has_text=re.compile(f"^{re.escape(RADIUS)}$")).first
    root = page.locator(f'[id="{label.get_attribute("for")}"]')
    root.scroll_into_view_if_needed()
    track, tb = root.bounding_box(), root.locator("[role=slider]").first.bounding_box()
    x0, y = tb["x"] + tb["width"] / 2, tb["y"] + tb["height"] / 2
    left, right = track["x"] + 1, track["x"] + track["width"] - 1
    q = seconds / 4

    def x_at(t: float) -> float:  # start → left end → right end → start
        if t < q:
            return x0 + (left - x0) * t / q
        if t < 3 * q:
            return left + (right - left) * (t - q) / (2 * q)
        return right + (x0 - right) * min(1.0, (t - 3 * q) / q)

    def counts() -> tuple[int, ...]:  # (getattr: the script also runs against older viewers)
        return tuple(getattr(panel, k, 0) for k in ("requests", "preview_count",
                                                    "applied_count", "pauses"))

    before = counts()
    page.mouse.move(x0, y)
    page.mouse.down()
    moves, t0 = [], time.monotonic()
    t_next = t0
    while (t := time.monotonic() - t0) < seconds:
        a = time.monotonic()
        page.mouse.move(x_at(t), y)
        moves.append(time.monotonic() - a)
        t_next += 1.0 / rate
        time.sleep(max(0.0, t_next - time.monotonic()))
    page.mouse.move(x0, y)
    t_last = time.time()  # mouse.move returns once the browser handled the event
    page.mouse.up()
    final = float(slider_number_box(page, RADIUS).input_value())
    key = f"base_radius={final:.10g}"
    t_drawn = drawn_at(page, [key], 60)
    lim = axis_limits(geometry_from_params(panel.params_from_sliders().replace(
        base_radius=final)))
    texts = [f"applied: build_classic_6_6({key},"] + \
        [f"{v:.4f}" for a in AXES for v in (lim[a].min, lim[a].max)]
    t_full = drawn_at(page, texts, 60)
    app.wait_idle(60)
    srv = {k: getattr(panel, a, None) for k, a in (
        ("request", "last_request_at"), ("preview", "previewed_at"), ("apply", "applied_at"))}
    after = counts()
    n = [b - a for a, b in zip(before, after, strict=True)]
    return {"moves": len(moves) + 1, "move_ms": 1e3 * statistics.median(moves),
            "events": n[0], "previews": n[1], "applies": n[2], "pauses": n[3], "final": final,
            "drawn": None if t_drawn is None else t_drawn - t_last,
            "full": None if t_full is None else t_full - t_last,
            "server": {k: None if v is None else v - t_last for k, v in srv.items()}}


def browser_side(args: argparse.Namespace) -> None:
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
    from browser_support import BrowserSession, scene_pixels, wait_until

    app = HexapodViewer(port=0, hdri=False, cloud_points=args.points)
    panel = app.panels["DesignPanel"]
    runs = []
    with BrowserSession() as session:
        page = session.open(app.url, wait_client=lambda: len(app.server.get_clients()))
        wait_until(lambda: np.ptp(scene_pixels(page), axis=(0, 1)).max() > 100, 60,
                   "the first rendered frame", interval=0.3)
        app.wait_idle(60)
        for i in range(args.runs):
            time.sleep(2.0)
            r = browser_drag(page, panel, app, args.seconds, args.rate)
            runs.append(r)
            print(f"run {i + 1} (load {load()}): {r['moves']} mouse moves in {args.seconds:g} s "
                  f"(median {r['move_ms']:.0f} ms each), {r['events']} slider events reached "
                  f"the server, {r['previews']} previewed, {r['applies']} applied in full "
                  f"({r['pauses']} pauses ≥ settle time); last value {r['final']:g} mm drawn "
                  f"{r['drawn']:+.3f} s, fully recomputed {r['full']:+.3f} s after the last "
                  "event; on the server: last event "
                  + ", ".join(f"{k} {v:+.3f} s" for k, v in r["server"].items()
                              if v is not None), flush=True)
    app.stop()
    med = {k: statistics.median(r[k] for r in runs) for k in ("drawn", "full", "moves")}
    print(f"median over {len(runs)} runs ({args.points} cloud points, 1280×720, load "
          f"{load()}): {med['moves']:g} moves, last value drawn {med['drawn']:+.3f} s and fully "
          f"recomputed {med['full']:+.3f} s after the last event")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--rate", type=float, default=20.0)
    ap.add_argument("--points", type=int, default=100_000, help="live cloud points")
    ap.add_argument("--browser", action="store_true", help="drag in headless chromium")
    ap.add_argument("--runs", type=int, default=3, help="drags (--browser)")
    args = ap.parse_args()
    (browser_side if args.browser else server_side)(args)


if __name__ == "__main__":
    main()
