"""Stream timing of the Symétrie and ACS adapters against their loopback emulators, each
emulator in its own process (so the GIL of the client does not stall it).

Run: ``.venv/bin/python benchmarks/bench_controllers.py [--seconds 5]``.

Prints, per controller and rate: setpoints sent, the largest lateness of a send against the
schedule, the longest send + feedback cycle, and for ACS the emulator's path-buffer underruns
(intervals in which the controller had no point to consume).
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import sys
from pathlib import Path

TESTS = Path(__file__).resolve().parents[1] / "tests"


def _serve(kind: str, conn) -> None:  # noqa: ANN001 - a Pipe end
    sys.path.insert(0, str(TESTS))
    from hexview.geometry import default_geometry

    geom = default_geometry()
    if kind == "sym":
        from symetrie_server import SymetrieEmulator

        emu = SymetrieEmulator(geom, speed=(200.0, 100.0))
    else:
        from acs_server import ACSEmulator

        emu = ACSEmulator(geom)
    conn.send(emu.port)
    conn.recv()  # "report"
    conn.send({"underruns": getattr(emu, "underruns", 0)})
    emu.close()


def _run(kind: str, rate: float, vt, lead_s: float, **opts) -> dict:  # noqa: ANN001
    from hexview.controllers import connect_url
    from hexview.geometry import default_geometry

    parent, child = mp.Pipe()
    proc = mp.Process(target=_serve, args=(kind, child), daemon=True)
    proc.start()
    port = parent.recv()
    extra = {"lead_s": lead_s} if kind == "acs" else {}
    ctl = connect_url(f"{kind}://127.0.0.1:{port}", default_geometry(), velocity=50.0, **extra)
    ctl.connect()
    try:
        res = ctl.stream(vt, rate_hz=rate, realtime=True, **opts)
    finally:
        ctl.disconnect()
    parent.send("report")
    stats = parent.recv()
    proc.join(timeout=5)
    return {"completed": res.completed, "sent": res.sent, "late_ms": res.max_late_s * 1e3,
            "cycle_ms": res.max_cycle_s * 1e3, "summary": res.summary(), **stats}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=5.0, help="trajectory duration, s")
    ap.add_argument("--lead", type=float, default=0.25, help="ACS path lead, s (default 0.25)")
    args = ap.parse_args()
    from hexview.geometry import default_geometry
    from hexview.trajectory import certify, plan

    amp = 4.0
    n = max(2, int(args.seconds / 1.2))
    wps = [[0.0] * 6] + [[amp * (-1) ** k, 0, 0, 0.5 * (-1) ** k, 0, 0] for k in range(n)]
    vt = certify(default_geometry(), plan(wps + [[0.0] * 6]))
    print(f"trajectory: {vt.trajectory.duration:.2f} s, peak leg speed "
          f"{vt.report.peak_leg_velocity:.2f} mm/s")
    for kind, rate, opts in (("sym", 10.0, {}), ("sym", 20.0, {}),
                             ("acs", 500.0, {"feedback_every": 10}),
                             ("acs", 1000.0, {"feedback_every": 20}),
                             ("acs", 2000.0, {"feedback_every": 40})):
        r = _run(kind, rate, vt, args.lead, **opts)
        extra = f", underruns {r['underruns']}" if kind == "acs" else ""
        print(f"{kind} {rate:6g} Hz: {r['sent']:6d} setpoints, completed {r['completed']}, "
              f"max late {r['late_ms']:7.2f} ms, max cycle {r['cycle_ms']:6.2f} ms{extra}")
        if not r["completed"]:
            print(f"    {r['summary']}")


if __name__ == "__main__":
    main()
