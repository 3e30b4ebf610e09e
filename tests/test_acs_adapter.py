"""The ACS SPiiPlus adapter (host IK, six leg axes) against the loopback emulator
(tests/acs_server.py)."""

from __future__ import annotations

import numpy as np
import pytest
from acs_server import ACSEmulator
from controller_support import before_send, wait_until

from hexview.controllers import ControllerFault, ControllerState, FaultKind, connect_url
from hexview.controllers.acs import ACSController
from hexview.kinematics import leg_lengths
from hexview.recording import read_recording


@pytest.fixture()
def emu(classic):
    with ACSEmulator(classic) as e:
        yield e


@pytest.fixture()
def acs(classic, emu):
    ctl = ACSController(classic, emu.host, emu.port, velocity=50.0)
    ctl.connect()
    yield ctl
    ctl.disconnect()


def test_connect_enables_axes_and_reads_limits(acs, emu):
    assert acs.state is ControllerState.READY
    assert emu.enabled[:6].all() and not emu.enabled[6:].any()
    np.testing.assert_allclose(acs.soft_max, 25.0)
    assert "emulator" in acs.describe() and acs.describe().startswith("acs://")
    assert "ENABLE (0,1,2,3,4,5)" in emu.lines()


def test_direct_setpoint_is_a_ptp_of_host_ik(acs, emu, classic):
    pose = np.array([0.2, -0.1, 0.1, 0.05, 0.0, 0.1])
    acs.send_setpoint(pose, 0.0)
    line = [s for s in emu.lines() if s.startswith("PTP")][-1]
    sent = np.array([float(v) for v in line.split(",", 6)[-1].split(",")])
    np.testing.assert_allclose(sent, leg_lengths(classic, pose) - classic.home_lengths,
                               atol=1e-9)
    assert wait_until(lambda: not emu.moving and np.abs(emu.fpos - emu.rpos).max() < 1e-9)
    fb = acs.read_feedback()
    np.testing.assert_allclose(fb.meas_legs, leg_lengths(classic, pose), atol=1e-8)
    np.testing.assert_allclose(fb.meas_pose, pose, atol=1e-7)  # host FK
    assert fb.on_target


def test_stream_is_one_segmented_path_with_errors_recorded(acs, emu, small_vt, tmp_path,
                                                           classic):
    out = tmp_path / "rec.csv"
    res = acs.stream(small_vt, rate_hz=500.0, out=out, realtime=False, feedback_every=10)
    assert res.completed, res.summary()
    lines = emu.lines()
    assert sum(s.startswith("PATH/wt (0,1,2,3,4,5), 2") for s in lines) == 1
    assert sum(s.startswith("POINT") for s in lines) == res.sent
    assert lines.index("GO (0,1,2,3,4,5)") > lines.index(
        [s for s in lines if s.startswith("POINT")][acs.lead_points - 1])
    assert "ENDS (0,1,2,3,4,5)" in lines
    rec = read_recording(out)
    assert len(rec) == res.sent and rec.metadata["controller"].startswith("acs://")
    assert wait_until(lambda: not emu.moving)
    # the emulator's servo ended on the trajectory's end (home)
    assert wait_until(lambda: np.abs(emu.pose()).max() < 1e-6)  # its servo still settles
    np.testing.assert_allclose(emu.pose(), np.zeros(6), atol=1e-6)
    pe = acs.following_errors()
    assert np.abs(pe).max() < 1e-6


def test_out_of_limit_setpoint_refused_before_the_wire(classic):
    with ACSEmulator(classic, soft_limit=0.05) as emu:
        ctl = ACSController(classic, emu.host, emu.port)
        with ctl:
            with pytest.raises(ControllerFault) as err:
                ctl.send_setpoint(np.array([0, 0, 0.3, 0, 0, 0]), 0.0)
            assert err.value.fault.kind is FaultKind.SETPOINT_LIMIT
            assert "SLLIMIT/SRLIMIT" in err.value.fault.message
            assert not any(s.startswith("PTP") for s in emu.lines())
            assert "KILL (0,1,2,3,4,5)" in emu.lines()


def test_dropped_connection_mid_stream(classic, small_vt, tmp_path):
    with ACSEmulator(classic, drop_after_points=100) as emu:
        ctl = ACSController(classic, emu.host, emu.port, timeout=2.0)
        ctl.connect()
        out = tmp_path / "drop.csv"
        try:
            res = ctl.stream(small_vt, rate_hz=500.0, out=out, realtime=False)
            assert not res.completed and res.sent == 99
            assert res.fault.kind is FaultKind.CONNECTION_LOST and res.fault.stopped
            assert emu.connections == 2
            assert any(s == "KILL (0,1,2,3,4,5)" for c, s in emu.log if c == 2)
            assert not emu.moving
            rec = read_recording(out)
            assert len(rec) == 100 and rec.data["event"][-1] == "fault:connection_lost"
            with pytest.raises(ControllerFault):
                ctl.send_setpoint(ctl.last_setpoint, 10.0)
        finally:
            ctl.disconnect()


def test_axis_fault_stops_the_stream_and_clears_on_reset(acs, emu, small_vt):
    undo = before_send(acs, 50, lambda: emu.raise_fault(2, bit=12))
    res = acs.stream(small_vt, rate_hz=500.0, realtime=False)
    assert not res.completed and res.fault.kind is FaultKind.CONTROLLER_ERROR
    assert "leg 3" in res.fault.message and "#PE" in res.fault.message
    undo()
    acs.reset()
    assert emu.fault[2] == 0 and emu.enabled[2]
    assert "FCLEAR (0,1,2,3,4,5)" in emu.lines()


def test_halt_home_and_data_collection(acs, emu, classic, tmp_path):
    pose = np.array([0.3, 0, 0, 0, 0, 0])
    emu.vel[:] = 1.0  # a slow move (0.2 s) that the 0.6 s collection sees from start to end
    acs.collect(samples=300, period_ms=2.0)
    acs.send_setpoint(pose, 0.0)
    assert wait_until(lambda: emu._dc is None)
    data = acs.collected()
    assert data["meas_L1"].shape == (300,) and np.isfinite(data["cmd_L3"]).all()
    # the collection saw the move: the reference leads the feedback, both end at the target
    target = leg_lengths(classic, pose)
    np.testing.assert_allclose([data[f"cmd_L{k + 1}"][-1] for k in range(6)], target,
                               atol=1e-6)
    assert np.abs(data["cmd_L1"] - data["meas_L1"]).max() > 1e-4  # a servo lag while moving
    pos = acs.leg_positions()
    np.testing.assert_allclose(pos["reference"], target, atol=1e-9)
    rec = read_recording(acs.write_collection(tmp_path / "dc.csv", 2.0))
    assert rec.kind == "tracking" and len(rec) == 300 and rec.rate_hz == 500
    np.testing.assert_allclose(rec.cmd_pose[-1], pose, atol=1e-7)
    acs.home(timeout=5.0)
    assert np.abs(emu.rpos[:6]).max() < 1e-12
    acs.stop()
    assert "HALT (0,1,2,3,4,5)" in emu.lines()


def test_url_scheme(classic):
    ctl = connect_url("acs://10.0.0.100", classic)
    assert isinstance(ctl, ACSController) and ctl.port == 701
    with pytest.raises(ValueError, match="six axes"):
        ACSController(classic, "h", axes=(0, 1))
