"""A beamline-style fly scan on a PI C-887: plan in the sample frame, run it hardware-timed from
the wave tables with a detector trigger every 50 ms, read the controller's data recorder and
diagnose the recording.

Run: ``.venv/bin/python examples/pi_wave_fly_scan.py`` — without ``--controller`` it starts the
loopback GCS mock of ``tests/`` (servo lag 2 ms) so it runs anywhere; with
``--controller pi://HOST:PORT`` it drives a real controller (check the unverified commands in
docs/controllers.md first, and keep a hand on the e-stop).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from hexview.controllers.pi import PIController
from hexview.controllers.pi_frames import UserFrame, pose_from_frame_pose
from hexview.controllers.pi_wave import TriggerPlan
from hexview.diagnose import diagnose
from hexview.geometry import build_classic_6_6
from hexview.trajectory import MotionLimits, certify, plan, trajectory_from_samples

ap = argparse.ArgumentParser()
ap.add_argument("--controller", help="pi://HOST:PORT (default: start the loopback mock)")
ap.add_argument("--out", type=Path, default=Path("fly_scan.csv"))
args = ap.parse_args()

geom = build_classic_6_6(107, 150, 10, 30, 270, 25)
sample = UserFrame("SAMPLE", (0.0, 0.0, 50.0, 10.0, 0.0, 0.0))  # 50 mm up, tilted 10° about x
# three 2 mm lines along the sample's x, stepping 0.5 mm in its y, in the sample frame
rows = [[0, 0, 0, 0, 0, 0]]
for k in range(3):
    rows += [[-1, 0.5 * k, 0, 0, 0, 0], [1, 0.5 * k, 0, 0, 0, 0]]
rows.append([0, 0, 0, 0, 0, 0])
q = plan(rows, MotionLimits(velocity=[2.0] * 6), dwell_s=0.02)
zero = trajectory_from_samples(q.t, pose_from_frame_pose(sample, q.poses))
vt = certify(geom, zero)
print(f"plan: {len(rows)} waypoints, {q.duration:.2f} s, feasible in ZERO: {vt.feasible}")

server = None
if args.controller is None:
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from gcs_server import GCSMockServer

    server = GCSMockServer(velocity=50.0, beamline_options={"servo_tau_s": 2e-3,
                                                            "noise_mm": 2e-5})
    host, port = server.host, server.port
else:
    host, _, port_s = args.controller.removeprefix("pi://").partition(":")
    port = int(port_s or 50000)
try:
    with PIController(geom, host, port, velocity=5.0, frame=sample) as pi:
        print(f"controller: {pi.describe()}, frame {pi.enabled_frame()}, table point "
              f"{pi.wave_timing()[0] * 1e3:g} ms, {pi.wave_capacity()} points per table")
        res = pi.stream_wave(vt, out=args.out, triggers=TriggerPlan(every=50, line=1))
        print(res.summary())
        print(f"{len(res.trigger_points)} trigger pulses armed; recording {args.out} "
              f"({res.rows} rows at {1 / res.sample_s:g} Hz)")
        pi.use_frame(None)
        print(f"ZERO-frame pose at the end: {np.round(pi.read_feedback().meas_pose, 6)}")
    if server is not None:
        fired = [p for _, p, level in server.beamline.trigger_log if level == 1]
        print(f"mock trigger log: {len(fired)} pulses, first at table points {fired[:4]}")
finally:
    if server is not None:
        server.close()
d = diagnose(args.out, geom).to_json()
for e in d["effects"]:
    print(f"diagnosis: {e['name']} {e['params']}")
print(f"fit: rms {d['fit']['rms_before'] * 1e3:.3g} µm → {d['fit']['rms_after'] * 1e3:.3g} µm")
