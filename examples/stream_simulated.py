"""Plan a trajectory, validate it, stream it to the simulated controller and record it.

Run:  .venv/bin/python examples/stream_simulated.py [OUT.csv]

Then e.g. ``hexview diagnose OUT.csv`` (when available) or read it back with
:func:`hexview.recording.read_recording`. The same code streams to a PI controller by
replacing the adapter with ``PIController(geom, "HOST")`` (and ``realtime=True``).
"""

from __future__ import annotations

import sys

import numpy as np

from hexview.controllers import ControllerFault, SafetyLimits
from hexview.controllers.simulated import SimulatedController
from hexview.geometry import build_classic_6_6
from hexview.recording import read_recording
from hexview.trajectory import certify, plan


def main(out: str = "stream_simulated.csv") -> int:
    geom = build_classic_6_6(107, 150, 10, 30, 270, 25)  # or default_geometry()
    waypoints = [[0] * 6, [4.0, -3.0, 2.0, 0.0, 0.0, 0.0], [0, 0, 0, 1.0, -1.0, 2.0], [0] * 6]
    validated = certify(geom, plan(waypoints))
    print(validated.report.summary())

    ctl = SimulatedController(geom, limits=SafetyLimits(max_leg_speed=10.0),
                              external_metrology=True)
    with ctl:
        result = ctl.stream(validated, rate_hz=1000.0, out=out, realtime=False)
        print(result.summary())

        # The adapter re-checks every setpoint itself: a direct out-of-stroke command is
        # refused, latched, and blocks motion until reset().
        try:
            ctl.send_setpoint(np.array([0, 0, 40.0, 0, 0, 0]), t=100.0)
        except ControllerFault as exc:
            print("refused:", exc)
        print("state:", ctl.state.value)
        ctl.reset()
        print("after reset:", ctl.state.value)

    rec = read_recording(out)
    err_um = 1000 * np.abs(rec.meas_legs - rec.cmd_legs).max()
    print(f"{out}: {len(rec)} rows, largest |meas_L - cmd_L| = {err_um:.1f} µm")
    return 0 if result.completed else 1


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:2]))
