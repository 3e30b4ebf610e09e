"""Jog the simulated controller from Python: a target inside, one outside (clamped), a stop.

    python examples/jog_simulated.py
"""

import time

import hexview as hv
from hexview.controllers.simulated import SimulatedController
from hexview.jog import JogLoop

geom = hv.default_geometry()
ctl = SimulatedController(geom)
ctl.connect()
with JogLoop(ctl, rate_hz=50.0) as loop:
    for target in ([5, 0, 2, 0, 0, 0], [70, 0, 2, 0, 0, 0]):
        res = loop.set_target(target)
        print(f"target {target}: {res.describe()}")
        while loop.jogger.moving:
            time.sleep(0.05)
        time.sleep(0.3)  # let the servo settle
        print("  commanded", loop.jogger.pose.round(4), " measured", loop.measured.round(4))
print(f"{loop.sent} setpoints sent, {loop.refused} refused, fault: {ctl.fault}")
