"""Diagnosis by channels: static effects through the external pose, a term no name covers.

Run:  .venv/bin/python examples/diagnose_channels.py

1. Plans examples/data/waypoints_diagnose.csv, simulates it with a 12 µm leg-3 homing error and
   3 ppm of thermal growth (the external pose on every 10th sample), and diagnoses it blind:
   both effects come back from the ``ext`` channel, with their parameters.
2. Simulates a tracking run in which leg i's encoder follows leg j's acceleration (a structural
   cross-coupling no named effect describes): it comes back as ``unmodelled`` with the legs,
   the covariate and the physics the signature suggests.
"""

from __future__ import annotations

from pathlib import Path

from hexview.diagnose import diagnose
from hexview.diagnose.injection import draw_case, run_case
from hexview.effects_file import load_effects
from hexview.geometry import default_geometry
from hexview.recording import Recording
from hexview.sim import simulate_tracking
from hexview.trajectory import load_waypoints_csv, plan

data = Path(__file__).parent / "data"
geom = default_geometry()
waypoints, _ = load_waypoints_csv(data / "waypoints_diagnose.csv")
traj = plan(waypoints, dwell_s=1.0)
effects = load_effects(data / "effects_offset_thermal.toml")
res = simulate_tracking(geom, traj.t, traj.poses, effects, seed=1, ext_every=10)
cols = res.columns()
d = diagnose(Recording(metadata={k: str(v) for k, v in res.metadata.items()},
                       columns=list(cols), data=cols), geom)
for f in d.effects:
    print(f"{f.name:14s} channel {f.extra.get('channel')}: legs {f.legs} {f.params}")
print(f"held-out leg-space RMS {d.fit['heldout_rms_before'] * 1e3:.3f} µm → "
      f"{d.fit['heldout_rms_after'] * 1e3:.3f} µm")

case = draw_case("unmodelled", "cross_coupling", 6)
o = run_case(geom, case, keep=True)
i, j, _ = case.sim_kw["coupling"]
print(f"\ninjected: leg {i}'s encoder follows leg {j}'s acceleration")
for e in o.diagnosis.to_json()["effects"]:
    print(f"found: {e['name']} on legs {e['legs']}, channel {e['channel']}, covariate "
          f"{e['covariate']}\n  {e['explanation']}")
print(f"held-out gain {o.heldout_gain:.1f}×")
