"""Time scaling of planned segments for the leg limits (hexview plan without --strict)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import hexview as hv
from hexview.cli import main
from hexview.trajectory import (
    ValidationLimits,
    load_waypoints_csv,
    plan,
    plan_within_leg_limits,
    save_waypoints_csv,
    validate,
)

GEOM = hv.default_geometry()
RANDOM300 = Path(__file__).resolve().parent.parent / "examples/data/waypoints_random300.csv"


def test_random_300_waypoints_plan_feasibly_with_the_defaults():
    w, _ = load_waypoints_csv(RANDOM300)
    assert w.shape == (300, 6)
    sp = plan_within_leg_limits(GEOM, w)
    assert sp.report.feasible
    assert len(sp.slowed) > 0  # the unscaled plan is not feasible (see the strict test)
    traj = sp.trajectory
    # independent check: leg lengths of the sampled poses, differenced over the samples
    legs = hv.leg_lengths(GEOM, traj.poses)
    speed = np.abs(np.diff(legs, axis=0)) / np.diff(traj.t)[:, None]
    assert speed.max() <= 10.0
    np.testing.assert_array_equal(traj.poses[traj.waypoint_indices], w)
    for s in sp.segments:
        assert s.peak_leg_velocity <= 10.0 and s.peak_leg_acceleration <= 500.0
        assert s.peak_leg_jerk <= sp.leg_jerk_limit
        assert s.slowdown >= 1.0 - 1e-9


def test_scaling_is_a_time_scaling_of_the_same_path():
    w = np.array([[0, 0, 0, 0, 0, 0], [8, -8, 8, -1.5, -1.5, 1.5]], float)
    base = plan(w)
    slow = plan(w, segment_scales=[0.5])
    assert slow.duration == pytest.approx(2 * base.duration, abs=2 / base.rate_hz)
    # same path: the slow trajectory at time 2t is the fast one at t
    t = base.t[::50]
    x_slow = np.interp(2 * t, slow.t, slow.poses[:, 0])
    np.testing.assert_allclose(x_slow, base.poses[::50, 0], atol=2e-3)
    rb, rs = validate(GEOM, base), validate(GEOM, slow)
    assert rs.peak_leg_velocity == pytest.approx(0.5 * rb.peak_leg_velocity, rel=5e-3)
    assert rs.peak_leg_acceleration == pytest.approx(0.25 * rb.peak_leg_acceleration, rel=2e-2)


def test_cli_scales_by_default_and_strict_refuses(tmp_path, capsys):
    w, _ = load_waypoints_csv(RANDOM300)
    path = save_waypoints_csv(tmp_path / "w.csv", w[:12])
    assert not validate(GEOM, plan(w[:12]), ValidationLimits()).feasible
    rc = main(["plan", str(path), "--out", str(tmp_path / "t.csv"), "--json",
               str(tmp_path / "r.json")])
    out = capsys.readouterr().out
    assert rc == 0 and "time scaling:" in out and "slower (leg_velocity)" in out
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["feasible"] and rep["time_scaling"]["segments_slowed"] >= 1
    rc = main(["plan", str(path), "--strict", "--out", str(tmp_path / "s.csv")])
    out = capsys.readouterr().out
    assert rc == 1 and "leg_velocity" in out and "time scaling" not in out
