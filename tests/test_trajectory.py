"""Trajectory planning, sampling, validation, files and the ``plan`` command."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hexview.geometry import build_classic_6_6, save_geometry
from hexview.trajectory import (
    InfeasibleTrajectoryError,
    MotionLimits,
    ValidatedTrajectory,
    ValidationLimits,
    WaypointError,
    certify,
    load_trajectory_csv,
    load_waypoints_csv,
    plan,
    save_trajectory_csv,
    save_waypoints_csv,
    validate,
    validate_samples,
)

GEOM = build_classic_6_6(107, 150, 10, 30, 270, 25)
FAST = MotionLimits(velocity=(40, 30, 20, 4, 3, 5), acceleration=(400, 300, 200, 40, 30, 50),
                    jerk=(4000, 3000, 2000, 400, 300, 500))
#: leg limits that the FAST pose limits stay within
FAST_LEGS = ValidationLimits(leg_velocity=100.0, leg_acceleration=2000.0)
WAYPOINTS = np.array([
    [0, 0, 0, 0, 0, 0],
    [5, -3, 2, 0.5, 0, -1],
    [5, -3, 2, 0.5, 0, -1],  # duplicate: zero-length segment
    [-4, 6, -3, -0.5, 1, 0.8],
    [0, 0, 0, 0, 0, 0],
], dtype=float)


def _check_limits(traj, lim: MotionLimits, rel: float = 1e-9) -> None:
    v, a, j = (np.array(x) for x in (lim.velocity, lim.acceleration, lim.jerk))
    assert (np.abs(traj.velocities) <= v * (1 + rel)).all()
    assert (np.abs(traj.accelerations) <= a * (1 + rel)).all()
    assert (np.abs(traj.jerks) <= j * (1 + rel)).all()
    # independent of the analytic derivatives: differences of the sampled poses
    dt = 1.0 / traj.rate_hz
    fv = np.diff(traj.poses, axis=0) / dt
    assert (np.abs(fv) <= v * (1 + 1e-6)).all()
    fa = np.diff(traj.poses, 2, axis=0) / dt**2
    assert (np.abs(fa) <= a * (1 + 1e-6) + 1e-6).all()
    fj = np.diff(traj.poses, 3, axis=0) / dt**3
    assert (np.abs(fj) <= j * (1 + 1e-3) + 1e-2).all()


@pytest.mark.parametrize("through", [False, True])
def test_sampled_derivatives_within_limits(through: bool) -> None:
    from hexview.patterns import circle

    wps = WAYPOINTS if not through else circle(3.0, n=41, plane=("x", "rz"))
    traj = plan(wps, FAST, pass_through=through)
    _check_limits(traj, FAST)
    # the analytic velocity is the derivative of the sampled positions
    dt = 1.0 / traj.rate_hz
    central = (traj.poses[2:] - traj.poses[:-2]) / (2 * dt)
    assert np.abs(central - traj.velocities[1:-1]).max() < 1e-3
    # velocity and acceleration are continuous (no jumps bigger than one jerk step)
    jmax = np.array(FAST.jerk)
    assert (np.abs(np.diff(traj.accelerations, axis=0)) <= jmax * dt * (1 + 1e-6)).all()


def test_default_limits_are_the_papers_profile() -> None:
    lim = MotionLimits()
    assert lim.velocity[:3] == (5.25,) * 3
    assert lim.acceleration[:3] == (250.0,) * 3
    assert lim.jerk[:3] == (1250.0,) * 3
    traj = plan([[0] * 6, [10, 0, 0, 0, 0, 0]])
    assert traj.rate_hz == 2000.0
    assert np.abs(traj.velocities[:, 0]).max() == pytest.approx(5.25, rel=1e-9)


def test_waypoints_hit_exactly_on_samples() -> None:
    traj = plan(WAYPOINTS, FAST, rate_hz=2000.0)
    idx = traj.waypoint_indices
    assert np.array_equal(traj.poses[idx], WAYPOINTS)  # bit-exact
    assert idx[0] == 0 and idx[-1] == len(traj) - 1
    assert idx[1] == idx[2]  # the duplicate waypoint is the same sample
    assert np.array_equal(traj.t, np.arange(len(traj)) / 2000.0)
    assert np.abs(traj.velocities[idx]).max() < 1e-9  # stops
    assert np.abs(traj.accelerations[idx]).max() < 1e-6


def test_stop_segments_are_straight_lines() -> None:
    traj = plan(WAYPOINTS, FAST)
    idx = traj.waypoint_indices
    for k in range(len(idx) - 1):
        a, b = WAYPOINTS[k], WAYPOINTS[k + 1]
        seg = traj.poses[idx[k]:idx[k + 1] + 1]
        d = b - a
        if not d.any():
            continue
        s = (seg - a) @ d / (d @ d)
        assert np.abs(seg - (a + s[:, None] * d)).max() < 1e-9
        assert s.min() > -1e-12 and s.max() < 1 + 1e-12  # no overshoot


def test_pass_through_is_faster_and_continuous() -> None:
    from hexview.patterns import circle

    path = circle(4.0, n=61)
    stop = plan(path, FAST)
    through = plan(path, FAST, pass_through=True)
    assert through.duration < 0.7 * stop.duration
    assert np.array_equal(through.poses[through.waypoint_indices], path)
    mid = through.waypoint_indices[30]
    assert np.linalg.norm(through.velocities[mid]) > 1.0  # does not stop there
    r = np.hypot(through.poses[:, 0], through.poses[:, 1])
    assert np.abs(r - 4.0).max() < 0.05


def _brute_first_violation(geom, poses):
    """Independent per-sample evaluation (plain Python loop, explicit rotation matrices)."""
    lmin, lmax = geom.length_min, geom.length_max
    for n, (x, y, z, a, b, c) in enumerate(poses):
        a, b, c = np.radians([a, b, c])
        rx = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
        ry = np.array([[np.cos(b), 0, np.sin(b)], [0, 1, 0], [-np.sin(b), 0, np.cos(b)]])
        rz = np.array([[np.cos(c), -np.sin(c), 0], [np.sin(c), np.cos(c), 0], [0, 0, 1]])
        rot = rz @ ry @ rx
        found = []
        for i in range(6):
            leg = np.array([x, y, geom.home_z + z]) + rot @ geom.platform_joints[i] \
                - geom.base_joints[i]
            length = np.linalg.norm(leg)
            ang = np.degrees(np.arccos(leg[2] / length))
            margins = {"stroke_low": (length - lmin[i], geom.stroke),
                       "stroke_high": (lmax[i] - length, geom.stroke),
                       "base_inclination": (geom.max_inclination - ang, geom.max_inclination),
                       "platform_inclination": (geom.max_inclination - ang,
                                                geom.max_inclination)}
            for name, (m, scale) in margins.items():
                if m < 0:
                    found.append((m / scale, i + 1, name, m))
        if found:
            _, leg, name, m = min(found)
            return n, leg, name, m
    return None


def test_waypoint_outside_workspace_refused_like_brute_force() -> None:
    wps = np.array([[0, 0, 0, 0, 0, 0], [55, 0, -10, 0, 0, 0.0], [3, 0, 0, 0, 0, 0]])
    lim = MotionLimits(velocity=(20, 20, 20, 20, 20, 20), acceleration=(400,) * 6,
                       jerk=(4000,) * 6)
    traj = plan(wps, lim)
    vt = certify(GEOM, traj, ValidationLimits(leg_velocity=1e6, leg_acceleration=1e9))
    assert not vt.feasible
    brute = _brute_first_violation(GEOM, traj.poses)
    assert brute is not None
    n, leg, name, margin = brute
    fv = vt.report.first_violation
    assert fv.index == n and fv.t == pytest.approx(n / 2000.0, abs=1e-12)
    assert fv.leg == leg and fv.constraint == name
    assert fv.margin == pytest.approx(margin, abs=1e-9)
    assert fv.t < traj.waypoint_times[1]  # fails on the way to the bad waypoint
    iv = vt.report.intervals
    assert len(iv) == 1 and iv[0].index_start == n
    assert iv[0].t_start < traj.waypoint_times[1] < iv[0].t_end
    with pytest.raises(InfeasibleTrajectoryError, match=name):
        vt.require_feasible()


def test_validated_trajectory_is_structural() -> None:
    traj = plan(WAYPOINTS, FAST)
    vt = certify(GEOM, traj, FAST_LEGS)
    assert vt.feasible and vt.require_feasible(GEOM) is vt
    with pytest.raises(TypeError):
        ValidatedTrajectory(traj, GEOM, "x", vt.report)
    with pytest.raises(ValueError):
        traj.poses[0, 0] = 1.0  # read-only: what was validated is what is streamed
    other = GEOM.replace(stroke=5.0)
    assert not vt.matches(other)
    with pytest.raises(InfeasibleTrajectoryError, match="geometry"):
        vt.require_feasible(other)
    np.testing.assert_allclose(vt.legs[0], GEOM.home_lengths, atol=1e-12)


def test_leg_derivatives_analytic_match_finite_differences() -> None:
    from hexview.kinematics import leg_lengths

    rate = 20000.0
    t = np.arange(0, 1.0, 1 / rate)
    amp = np.array([3.0, -2.0, 1.5, 2.0, -1.0, 3.0])
    w = np.array([2.0, 3.0, 1.0, 2.5, 4.0, 1.5])
    ph = np.array([0.1, 0.7, 1.3, 0.2, 0.9, 2.0])
    arg = w * t[:, None] + ph
    poses = amp * np.sin(arg)
    vel = amp * w * np.cos(arg)
    acc = -amp * w**2 * np.sin(arg)
    rep = validate_samples(GEOM, t, poses, vel, acc, leg_velocity_limit=1e6,
                           leg_acceleration_limit=1e9)
    legs = leg_lengths(GEOM, poses)
    np.testing.assert_allclose(rep.leg_lengths, legs, atol=1e-12)
    fd_v = np.gradient(legs, t, axis=0)
    fd_a = np.gradient(fd_v, t, axis=0)
    assert np.abs(fd_v - rep.leg_velocities)[2:-2].max() < 1e-5
    assert np.abs(fd_a - rep.leg_accelerations)[4:-4].max() < 1e-3
    assert np.abs(rep.leg_accelerations).max() > 1.0  # not trivially zero
    # same samples without derivatives: finite differences inside
    rep_fd = validate_samples(GEOM, t, poses, leg_velocity_limit=1e6,
                              leg_acceleration_limit=1e9)
    assert rep_fd.derivatives == "finite-difference"
    assert np.abs(rep_fd.leg_velocities - rep.leg_velocities)[2:-2].max() < 1e-4


def test_leg_velocity_violation_intervals() -> None:
    wps = [[0] * 6, [8, 0, 0, 0, 0, 0], [8, 0, 0, 0, 0, 0.1], [0] * 6]
    traj = plan(wps, FAST)
    rep = validate(GEOM, traj, ValidationLimits(leg_velocity=12.0))
    assert not rep.feasible
    assert len(rep.intervals) == 2  # out and back, not the tiny rotation
    peak = np.abs(rep.leg_velocities).max(axis=1)
    bad = peak > 12.0
    assert np.array_equal(rep.violating, bad)
    for iv in rep.intervals:
        assert iv.constraints == ("leg_velocity",)
        assert bad[iv.index_start:iv.index_end + 1].all()
        assert not bad[iv.index_start - 1] and not bad[iv.index_end + 1]
        assert iv.worst.margin == pytest.approx(12.0 - peak[iv.index_start:iv.index_end + 1].max())
    assert rep.first_violation.constraint == "leg_velocity"
    assert rep.first_violation.index == int(np.argmax(bad))


def test_trajectory_csv_round_trip(tmp_path) -> None:
    traj = plan(WAYPOINTS, FAST)
    vt = certify(GEOM, traj, FAST_LEGS)
    path = save_trajectory_csv(tmp_path / "traj.csv", vt)
    back = load_trajectory_csv(path)
    assert np.array_equal(back.poses, traj.poses) and np.array_equal(back.t, traj.t)
    # waypoints on the same sample (the duplicate) are marked once
    assert np.array_equal(back.waypoint_indices, np.unique(traj.waypoint_indices))
    assert back.rate_hz == 2000.0 and back.derivatives == "finite-difference"
    vt2 = ValidatedTrajectory.from_csv(GEOM, path, FAST_LEGS)
    assert vt2.feasible
    assert np.abs(vt2.report.leg_velocities - vt.report.leg_velocities).max() < 1e-3
    # a file whose commanded legs do not match this geometry's IK is refused
    text = path.read_text().splitlines()
    head = next(i for i, line in enumerate(text) if line.startswith("t,"))
    cells = text[head + 50].split(",")
    cells[9] = repr(float(cells[9]) + 0.01)  # cmd_L3
    text[head + 50] = ",".join(cells)
    path.write_text("\n".join(text) + "\n")
    vt3 = ValidatedTrajectory.from_csv(GEOM, path, FAST_LEGS)
    fv = vt3.report.first_violation
    assert not vt3.feasible and fv.constraint == "cmd_legs" and fv.leg == 3
    assert fv.index == 49


def test_waypoint_csv_errors_name_file_line_field(tmp_path) -> None:
    p = save_waypoints_csv(tmp_path / "w.csv", WAYPOINTS, pass_through=[0, 1, 0, 1, 0])
    w, through = load_waypoints_csv(p)
    assert np.array_equal(w, WAYPOINTS) and through.tolist() == [0, 1, 0, 1, 0]
    bad = tmp_path / "bad.csv"
    bad.write_text("# c\nx,y,z,rx,ry,rz\n0,0,0,0,0,0\n1,2,abc,0,0,0\n")
    with pytest.raises(WaypointError, match=r"bad\.csv: line 4, column 'z'"):
        load_waypoints_csv(bad)
    bad.write_text("x,y,z,rx,ry\n0,0,0,0,0\n")
    with pytest.raises(WaypointError, match="line 1.*rz"):
        load_waypoints_csv(bad)
    bad.write_text("x,y,z,rx,ry,rz\n0,0,0,0,0\n")
    with pytest.raises(WaypointError, match="line 2: 5 fields"):
        load_waypoints_csv(bad)


def test_plan_command(tmp_path, capsys) -> None:
    from hexview.cli import main

    geo = save_geometry(GEOM, tmp_path / "g.toml")
    ok = save_waypoints_csv(tmp_path / "ok.csv", WAYPOINTS[:2])
    rc = main(["plan", str(ok), "--geometry", str(geo),
               "--json", str(tmp_path / "ok.json"), "--out", str(tmp_path / "ok.traj.csv")])
    assert rc == 0
    rep = json.loads((tmp_path / "ok.json").read_text())
    assert rep["feasible"] is True and rep["first_violation"] is None
    assert rep["samples"] == len(load_trajectory_csv(tmp_path / "ok.traj.csv"))
    bad = save_waypoints_csv(tmp_path / "bad.csv", [[0] * 6, [0, 0, 40, 0, 0, 0]])
    rc = main(["plan", str(bad), "--geometry", str(geo), "--json", str(tmp_path / "bad.json")])
    assert rc == 1
    rep = json.loads((tmp_path / "bad.json").read_text())
    assert rep["feasible"] is False
    assert set(rep["first_violation"]) >= {"t", "leg", "constraint", "margin"}
    assert rep["first_violation"]["constraint"] == "stroke_high"
    assert (tmp_path / "bad.traj.csv").exists()  # written for an infeasible plan too
    assert main(["plan", str(tmp_path / "missing.csv"), "--geometry", str(geo)]) == 2
    assert "missing.csv" in capsys.readouterr().err


def test_dwell_holds_at_every_stop_waypoint():
    from hexview.trajectory import plan

    w = np.array([[0, 0, 0, 0, 0, 0], [2.0, 1, 0, 0, 0, 0], [0, 0, 0.5, 0, 0, 0.2]])
    plain = plan(w)
    held = plan(w, dwell_s=0.25)
    n_hold = 500  # 0.25 s at 2 kHz
    assert len(held.t) == len(plain.t) + 2 * n_hold  # after waypoints 2 and 3
    for k, i in enumerate(held.waypoint_indices):
        np.testing.assert_array_equal(held.poses[i], w[k])
    i2 = held.waypoint_indices[1]
    hold = held.poses[i2:i2 + n_hold + 1]
    np.testing.assert_array_equal(hold, np.broadcast_to(w[1], hold.shape))
    assert np.all(held.velocities[i2:i2 + n_hold + 1] == 0)
    # the next segment is the same motion, only later
    i3 = held.waypoint_indices[2]
    np.testing.assert_allclose(held.poses[i2 + n_hold:i3 + 1],
                               plain.poses[plain.waypoint_indices[1]:plain.waypoint_indices[2] + 1],
                               atol=1e-12)
    with pytest.raises(ValueError, match="dwell_s"):
        plan(w, dwell_s=-1)
