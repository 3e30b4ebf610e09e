"""Axis limits, constraint margins and forward kinematics on the bundled default geometry.

Run:  python examples/limits_default.py
"""

from __future__ import annotations

import numpy as np

import hexview as hv

geom = hv.default_geometry()
print(geom)

# Axis limits, moving one axis alone from home (accurate to 1e-4 mm / deg)
for name, lim in hv.axis_limits(geom).items():
    print(f"{name:>2}: {lim.min:9.4f} … {lim.max:9.4f} {lim.unit:3}  "
          f"(+ end: leg {lim.max_leg} {lim.max_constraint})")

# A batch of poses: leg lengths, margins and the binding constraint
poses = np.array([[0, 0, 0, 0, 0, 0], [20, -10, 5, 2, 1, 10], [0, 0, 30, 0, 0, 0.0]])
report = hv.evaluate_constraints(geom, poses)
for k, pose in enumerate(poses):
    print(pose, "->", report.describe(k))

# Forward kinematics from measured leg lengths, with convergence flags
lengths = hv.leg_lengths(geom, poses[:2])
fk = hv.forward_kinematics(geom, lengths)
print("FK converged:", fk.converged, "iterations:", fk.iterations,
      "max pose error:", np.abs(fk.poses - poses[:2]).max())
print("condition number:", hv.condition_number(geom, poses[:2]))
