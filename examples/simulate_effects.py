"""Simulate a few moves with injected effects, then look at what each data stream shows.

Run: ``.venv/bin/python examples/simulate_effects.py`` (writes into ./sim_example/).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from hexview.effects_file import EffectSpec, save_effects
from hexview.geometry import build_classic_6_6, save_geometry
from hexview.kinematics import leg_lengths
from hexview.recording import read_recording
from hexview.settle import analyze_settle
from hexview.sim import (
    ideal_servo_response,
    pose_move,
    record_tracking,
    simulate_survey,
    write_result,
)

out = Path("sim_example")
out.mkdir(exist_ok=True)
geom = build_classic_6_6(107, 150, 10, 30, 270, 25)
save_geometry(geom, out / "geometry.toml")
effects = [
    EffectSpec("backlash", {"L3": 0.004}),            # 4 µm play on leg 3
    EffectSpec("servo_lag", {"tau_s": 0.002}),        # 2 ms extra following lag
    EffectSpec("leg_offset", {"L1": 0.010}),          # leg 1 really 10 µm longer
    EffectSpec("compliance", {"stiffness_N_per_um": 20.0}),
]
save_effects(effects, out / "truth.toml", comment="ground truth")

# tracking: out and back along x, then a tilt
rate, segs, cur = 2000.0, [np.zeros((200, 6))], np.zeros(6)
for tgt in ([3, 0, 0, 0, 0, 0], [-3, 0, 0, 0, 0, 0], [0, 0, 0, 0.5, 0, 0], [0, 0, 0, 0, 0, 0]):
    m = pose_move(cur, np.array(tgt, float), rate)[1:]
    segs += [m, np.repeat(m[-1:], 800, axis=0)]
    cur = m[-1]
poses = np.concatenate(segs)
t = np.arange(len(poses)) / rate
rec_path = record_tracking(out / "track.csv", geom, t, poses, effects, seed=1, payload_kg=10,
                           geometry_path=out / "geometry.toml")
rec = read_recording(rec_path)
c1 = rec.meas_legs - ideal_servo_response(rec.cmd_legs, rate)  # C1: servo residual
print("C1 residual (meas − ideal servo), µm, max |.| per leg:",
      np.round(np.abs(c1).max(axis=0) * 1e3, 2))
rep = analyze_settle(rec)
s = rep.summary_legs
print(f"settle: {len(rep.moves)} moves, worst overshoot {s['overshoot']['value']:.2f} µm "
      f"({s['overshoot']['channel']}), worst settling {s['settling_time_s']['value']} s")

# survey: static effects show only against the external pose (C2)
rng = np.random.default_rng(0)
targets = np.column_stack([rng.uniform(-3, 3, (12, 3)), rng.uniform(-0.5, 0.5, (12, 3))])
sv = simulate_survey(geom, targets, effects, payload_kg=10, seed=2)
write_result(out / "survey.csv", sv, geometry_path=out / "geometry.toml")
c2 = leg_lengths(geom, sv.ext_pose) - sv.meas_legs
print("C2 residual IK(nominal, ext) − meas, µm, mean per leg:", np.round(c2.mean(0) * 1e3, 2))
