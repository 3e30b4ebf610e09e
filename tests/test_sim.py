"""Simulated controller: servo figures vs the paper, effects with the right size, recordings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hexview.effects_file import EffectSpec, load_effects
from hexview.kinematics import leg_lengths
from hexview.recording import read_recording
from hexview.settle import analyze_settle
from hexview.sim import (
    PAPER_SETTLING,
    DynamicEffects,
    ServoParams,
    ServoSim,
    ideal_servo_response,
    leg_forces,
    parse_effects,
    pose_move,
    real_geometry,
    simulate_survey,
    simulate_tracking,
    write_result,
)

RATE = 2000.0


def scurve_legs(distance: float, dwell_s: float = 0.6, base: float = 300.0) -> np.ndarray:
    """The paper's max design profile (5.25 mm/s, 250 mm/s², 1250 mm/s³) on all six legs."""
    x = pose_move(np.zeros(6), np.array([distance, 0, 0, 0, 0, 0]), RATE)[:, 0]
    x = np.concatenate([np.zeros(20), x, np.full(int(dwell_s * RATE), distance)])
    return base + np.tile(x[:, None], (1, 6))


def figures(cmd: np.ndarray, meas: np.ndarray, window_um: float = 0.25):
    from hexview.recording import Recording

    t = np.arange(len(cmd)) / RATE
    data = {"t": t, **{f"cmd_{a}": np.zeros(len(t)) for a in ("x", "y", "z", "rx", "ry", "rz")}}
    data.update({f"cmd_L{i + 1}": cmd[:, i] for i in range(6)})
    data.update({f"meas_L{i + 1}": meas[:, i] for i in range(6)})
    rec = Recording(metadata={"kind": "tracking"}, columns=list(data), data=data)
    return analyze_settle(rec, window_um=window_um)


@pytest.mark.parametrize("distance", [2.0, -5.0])
def test_step_response_matches_paper(distance: float) -> None:
    cmd = scurve_legs(distance)
    sim = ServoSim(ServoParams())
    sim.reset(cmd[0])
    rep = figures(cmd, sim.step(cmd))
    s = rep.summary_legs
    assert len(rep.moves) == 1
    assert s["overshoot"]["value"] == pytest.approx(PAPER_SETTLING["overshoot_um"], rel=0.1)
    assert s["settling_time_s"]["value"] == pytest.approx(PAPER_SETTLING["settling_time_s"],
                                                          rel=0.1)
    # settled to within a count or two, far below the paper's repeatability
    assert s["steady_state_error"]["max"] < 0.1


def test_ideal_response_is_the_unquantized_sim_and_tracks() -> None:
    cmd = scurve_legs(1.0, dwell_s=0.3)
    ideal = ideal_servo_response(cmd, RATE)
    sim = ServoSim(ServoParams(resolution_mm=0.0))
    sim.reset(cmd[0])
    np.testing.assert_array_equal(sim.step(cmd), ideal)
    assert np.abs(ideal - cmd).max() < 5e-3  # µm-level following with feedforward
    # quantized: readings on the 50 nm grid
    q = ServoSim(ServoParams())
    q.reset(cmd[0])
    m = q.step(cmd)
    np.testing.assert_allclose(m / 5e-5, np.round(m / 5e-5), atol=1e-6)


def test_step_wise_equals_whole() -> None:
    cmd = scurve_legs(0.5, dwell_s=0.1)
    a = ServoSim(ServoParams(), DynamicEffects(backlash_mm=np.full(6, 0.002), resonance_hz=30))
    b = ServoSim(ServoParams(), DynamicEffects(backlash_mm=np.full(6, 0.002), resonance_hz=30))
    a.reset(cmd[0])
    b.reset(cmd[0])
    whole = a.step(cmd)
    parts = np.concatenate([b.step(cmd[k:k + 37]) for k in range(0, len(cmd), 37)])
    np.testing.assert_array_equal(whole, parts)


def test_servo_lag_adds_tau_times_velocity() -> None:
    cmd = scurve_legs(5.0)
    tau = 0.01
    sim = ServoSim(ServoParams(resolution_mm=0), DynamicEffects(lag_tau_s=tau))
    sim.reset(cmd[0])
    meas = sim.step(cmd)
    ideal = ideal_servo_response(cmd, RATE)
    v = np.gradient(cmd[:, 0], 1 / RATE)
    cruise = np.abs(v - 5.25) < 1e-9
    lag = (meas - ideal)[cruise, 0]
    assert cruise.sum() > 500
    np.testing.assert_allclose(lag[200:], -tau * 5.25, rtol=0.01)


def test_backlash_half_width_opposite_to_motion() -> None:
    w = 0.004
    ramp = np.linspace(0, 1.0, 4000)  # slow: 0.5 mm/s
    leg = np.concatenate([ramp, ramp[::-1]])
    cmd = 300 + np.tile(leg[:, None], (1, 6))
    sim = ServoSim(ServoParams(resolution_mm=0), DynamicEffects(backlash_mm=[w, 0, 0, 0, 0, 0]))
    sim.reset(cmd[0])
    err = sim.step(cmd) - cmd
    assert err[3000, 0] == pytest.approx(-w / 2, abs=2e-4)  # moving out: lags by w/2
    assert err[7000, 0] == pytest.approx(+w / 2, abs=2e-4)  # moving in: lags the other way
    assert abs(err[3000, 1]) < 2e-4


def test_resonance_frequency_shows_in_meas() -> None:
    cmd = scurve_legs(2.0, dwell_s=1.0)
    sim = ServoSim(ServoParams(resolution_mm=0),
                   DynamicEffects(resonance_hz=40.0, resonance_zeta=0.01))
    sim.reset(cmd[0])
    d = (sim.step(cmd) - ideal_servo_response(cmd, RATE))[:, 0]
    tail = d[-1800:]
    spec = np.abs(np.fft.rfft(tail * np.hanning(len(tail)), 8 * len(tail)))
    f = np.fft.rfftfreq(8 * len(tail), 1 / RATE)[np.argmax(spec)]
    assert f == pytest.approx(40.0, abs=1.0)
    assert np.abs(tail).max() > 0.1e-3  # visible: > 0.1 µm


def test_parse_effects_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="unknown parameter"):
        parse_effects([EffectSpec("backlash", {"L7": 0.1})])
    with pytest.raises(ValueError, match="missing parameter"):
        parse_effects([EffectSpec("servo_lag", {})])
    with pytest.raises(ValueError, match="unknown"):
        parse_effects([EffectSpec("warp_drive", {})])
    dyn, st, ignored = parse_effects([EffectSpec("joint_mount_tilt", {"tilt_deg": 3.0}),
                                      EffectSpec("joint_position", {"base2_dz": 0.1})])
    assert ignored == ["joint_mount_tilt"] and st.base_shift[1, 2] == 0.1


def test_leg_forces_statics(classic) -> None:
    f = leg_forces(classic, np.zeros((1, 6)), 10.0)[0]
    # compression, all equal by symmetry, vertical components carry the weight
    assert (f < 0).all() and np.ptp(f) < 1e-9
    u = (np.array([0, 0, classic.home_z]) + classic.platform_joints - classic.base_joints)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    assert (-f * u[:, 2]).sum() == pytest.approx(10.0 * 9.80665, rel=1e-9)
    # offset centre of mass loads the legs on that side more
    g = leg_forces(classic, np.zeros((1, 6)), 10.0, (80.0, 0, 0))[0]
    near = classic.platform_joints[:, 0] > 0
    assert g[near].mean() < g[~near].mean()


SURVEY = np.array([[1, 2, 0, 0, 0, 0], [0, 0, 3, 0.5, 0, 0], [-2, 1, -1, 0, 0.3, 1],
                   [3, -2, 2, -0.4, 0.2, -1]], float)


def test_survey_static_effects_have_right_size(classic) -> None:
    eff = [EffectSpec("leg_offset", {"L2": 0.010}),
           EffectSpec("leg_scale", {"L5": 200.0}),
           EffectSpec("compliance", {"stiffness_N_per_um": 10.0})]
    r = simulate_survey(classic, SURVEY, eff, payload_kg=20.0, dwell_s=0.4)
    resid = leg_lengths(classic, r.ext_pose) - r.meas_legs  # C2 residual, leg space, mm
    f = leg_forces(classic, SURVEY, 20.0)
    expect = f / 10.0 * 1e-3
    expect[:, 1] += 0.010
    expect[:, 4] += 200e-6 * (r.meas_legs[:, 4] - classic.home_lengths[4])
    np.testing.assert_allclose(resid, expect, atol=0.25e-3)  # 0.25 µm: noise + quantization
    assert r.metadata["kind"] == "survey" and r.metadata["payload_kg"] == "20"


def test_joint_position_and_thermal(classic) -> None:
    eff = [EffectSpec("joint_position", {"platform3_dx": 0.05, "base1_dz": -0.03}),
           EffectSpec("thermal_drift", {"strain": 20e-6, "tau_s": 1.0})]
    r = simulate_survey(classic, SURVEY, eff, dwell_s=0.4, ext_noise=(0.0, 0.0))
    _, st, _ = parse_effects(eff)
    real = real_geometry(classic, st)
    growth = 20e-6 * (1 - np.exp(-r.t))
    # the real geometry closes the loop with the thermally grown leg lengths
    lr = leg_lengths(real, r.real_pose)
    np.testing.assert_allclose(lr, r.meas_legs * (1 + growth[:, None]), atol=0.05e-3)
    # the nominal model does not: the joint shift shows on legs 1 and 3
    resid = leg_lengths(classic, r.real_pose) - r.meas_legs * (1 + growth[:, None])
    assert np.abs(resid[:, [0, 2]]).max() > 0.01 and np.abs(resid[:, 3]).max() < 5e-4


def test_tracking_reproducible_and_recording(classic, tmp_path) -> None:
    m = pose_move(np.zeros(6), np.array([1.0, 0, 0.5, 0, 0, 0.1]), RATE)
    pp = np.concatenate([m, np.repeat(m[-1:], 600, 0)])
    t = np.arange(len(pp)) / RATE
    eff = [EffectSpec("backlash", {"L3": 0.003})]
    a = simulate_tracking(classic, t, pp, eff, seed=7)
    b = simulate_tracking(classic, t, pp, eff, seed=7)
    c = simulate_tracking(classic, t, pp, eff, seed=8)
    np.testing.assert_array_equal(a.ext_pose, b.ext_pose)
    assert not np.array_equal(a.ext_pose, c.ext_pose)
    np.testing.assert_array_equal(a.meas_legs, c.meas_legs)  # no encoder noise by default
    np.testing.assert_allclose(a.cmd_legs, leg_lengths(classic, pp))
    out = write_result(tmp_path / "rec.csv", a, geometry_path=tmp_path / "g.toml")
    rec = read_recording(out)
    assert rec.kind == "tracking" and rec.rate_hz == 2000 and rec.metadata["geometry"] == "g.toml"
    assert "effect" not in out.read_text().split("\nt,")[0]  # no ground truth in the file
    np.testing.assert_allclose(rec.meas_legs, a.meas_legs, atol=1e-9)
    np.testing.assert_allclose(rec.ext_pose, a.ext_pose, atol=1e-9)
    assert math.isclose(rec.t[-1], t[-1])


def test_cli_simulate_and_settle(classic, tmp_path) -> None:
    from hexview.cli import main
    from hexview.effects_file import save_effects
    from hexview.geometry import save_geometry
    from hexview.recording import CMD_POSE, write_recording

    save_geometry(classic, tmp_path / "g.toml")
    m = pose_move(np.zeros(6), np.array([2.0, 0, 0, 0, 0, 0]), RATE)
    pp = np.concatenate([np.zeros((40, 6)), m, np.repeat(m[-1:], 800, 0)])
    t = np.arange(len(pp)) / RATE
    write_recording(tmp_path / "traj.csv", {"t": t, **{c: pp[:, i] for i, c in
                                                      enumerate(CMD_POSE)}})
    save_effects([EffectSpec("leg_offset", {"L1": 0.01})], tmp_path / "eff.toml")
    rc = main(["simulate", str(tmp_path / "traj.csv"), "--geometry", str(tmp_path / "g.toml"),
               "--effects", str(tmp_path / "eff.toml"), "--seed", "3", "--out",
               str(tmp_path / "rec.csv"), "--truth", str(tmp_path / "truth.toml"),
               "--dwell", "0.1"])
    assert rc == 0
    assert load_effects(tmp_path / "truth.toml")[0].params == {"L1": 0.01}
    rec = read_recording(tmp_path / "rec.csv")
    assert rec.metadata["seed"] == "3" and len(rec) == len(t) + 200
    rc = main(["settle", str(tmp_path / "rec.csv"), "--json", str(tmp_path / "s.json"),
               "--plot", str(tmp_path / "s.png")])
    import json

    js = json.loads((tmp_path / "s.json").read_text())
    assert rc == 0 and js["n_moves"] == 1 and (tmp_path / "s.png").stat().st_size > 1000
    assert js["summary"]["legs"]["overshoot"]["value"] < 3.0
    # infeasible trajectory: refused
    bad = pp.copy()
    bad[:, 2] += 60.0
    write_recording(tmp_path / "bad.csv", {"t": t, **{c: bad[:, i] for i, c in
                                                     enumerate(CMD_POSE)}})
    assert main(["simulate", str(tmp_path / "bad.csv"), "--geometry", str(tmp_path / "g.toml"),
                 "--out", str(tmp_path / "x.csv")]) == 2
