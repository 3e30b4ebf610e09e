"""The Symétrie Alpha+ adapter against the loopback gpascii emulator (tests/symetrie_server.py)."""

from __future__ import annotations

import numpy as np
import pytest
from controller_support import before_send, wait_until
from symetrie_server import SymetrieEmulator

from hexview.controllers import ControllerFault, ControllerState, FaultKind, connect_url
from hexview.controllers._frames import object_in_user, pose_from_object_in_user
from hexview.controllers.symetrie import SymetrieController, decode_validation
from hexview.kinematics import leg_lengths
from hexview.recording import read_recording

USER = np.array([1.0, -2.0, 30.0, 0.5, -1.0, 20.0])
OBJECT = np.array([0.0, 5.0, 12.0, 2.0, 0.0, -10.0])


@pytest.fixture()
def emu(classic):
    with SymetrieEmulator(classic, speed=(200.0, 100.0)) as e:
        yield e


@pytest.fixture()
def sym(classic, emu):
    ctl = SymetrieController(classic, emu.host, emu.port, timeout=1.0)
    ctl.connect()
    yield ctl
    ctl.disconnect()


def test_frame_mapping_round_trips_and_matches_an_independent_implementation(classic):
    emu = SymetrieEmulator.__new__(SymetrieEmulator)  # only its frame maths, no sockets
    emu.user_cs, emu.object_cs = USER, OBJECT
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.uniform(-20, 20, (30, 3)), rng.uniform(-15, 15, (30, 3))])
    values = object_in_user(poses, USER, OBJECT)
    np.testing.assert_allclose(pose_from_object_in_user(values, USER, OBJECT), poses, atol=1e-9)
    for p, v in zip(poses, values, strict=True):
        np.testing.assert_allclose(emu.user_from_machine(p), v, atol=1e-9)  # hexview -> sym
        np.testing.assert_allclose(emu.machine_from_user(v), p, atol=1e-9)  # sym -> hexview
    # identity frames: the controller's numbers are hexview's pose (same rotation order)
    np.testing.assert_allclose(object_in_user(poses, np.zeros(6), np.zeros(6)), poses, atol=1e-9)
    # a pure user-frame offset shifts translations only
    shifted = object_in_user(np.zeros(6), np.array([0, 0, 30.0, 0, 0, 0]), np.zeros(6))
    np.testing.assert_allclose(shifted, [0, 0, -30.0, 0, 0, 0], atol=1e-12)


def test_validation_bits_decoded():
    assert decode_validation(0) == []
    assert decode_validation(0b11000) == ["actuator limits", "joint limits"]
    assert decode_validation(1) == ["factory workspace limits"]


def test_connect_reads_frames_version_and_turns_control_on(classic, emu):
    ctl = SymetrieController(classic, emu.host, emu.port, user_frame=USER, object_frame=OBJECT,
                             speed=(80.0, 40.0))
    with ctl:
        assert ctl.state is ControllerState.READY
        assert ctl.version.startswith("Alpha+ 3.2")
        np.testing.assert_allclose(ctl.user_frame, USER)
        np.testing.assert_allclose(emu.object_cs, OBJECT)
        assert emu.speed == [80.0, 40.0] and emu.control_on
        assert ctl.legs_mode == "absolute"
        assert ctl.describe().startswith(f"sym://{emu.host}:{emu.port}")
        lines = emu.lines()
        assert any(s.endswith("c_cmd=C_CFG_CS") and s.startswith("c_cfg=1") for s in lines)


def test_connect_failure_and_bad_password_are_clear_errors(classic, emu):
    with pytest.raises(ConnectionError, match="cannot connect"):
        SymetrieController(classic, "127.0.0.1", 1).connect()
    with pytest.raises(ConnectionError, match="login refused"):
        SymetrieController(classic, emu.host, emu.port, login=("root", "wrong")).connect()


def test_move_and_readbacks_in_both_frames(classic, emu):
    with SymetrieController(classic, emu.host, emu.port, user_frame=USER,
                            object_frame=OBJECT) as ctl:
        pose = np.array([0.3, -0.2, 0.1, 0.05, -0.04, 0.1])
        ctl.send_setpoint(pose, 0.0)
        assert wait_until(lambda: not emu.moving)
        # the move went out in the user/object frames, the machine ends at hexview's pose
        move = [s for s in emu.lines() if s.endswith("C_MOVE_PTP")][-1]
        sent = [float(v.split("=")[1]) for v in move.split()[1:7]]
        np.testing.assert_allclose(sent, emu.user_from_machine(pose), atol=1e-8)
        assert np.abs(np.array(sent) - pose).max() > 1.0  # the frames really differ
        np.testing.assert_allclose(emu.pos, pose, atol=1e-8)
        np.testing.assert_allclose(ctl.read_feedback().meas_pose, pose, atol=1e-8)  # s_mtp
        np.testing.assert_allclose(ctl.user_pose(), pose, atol=1e-8)  # s_uto, converted back


def test_single_move_feedback(sym, emu, classic):
    pose = np.array([0.2, -0.1, 0.05, 0.05, -0.02, 0.1])
    sym.send_setpoint(pose, 0.0)
    assert wait_until(lambda: not emu.moving)
    fb = sym.read_feedback()
    np.testing.assert_allclose(fb.meas_pose, pose, atol=1e-9)
    np.testing.assert_allclose(fb.meas_legs, leg_lengths(classic, pose), atol=1e-9)
    assert fb.on_target
    np.testing.assert_allclose(sym.user_pose(), pose, atol=1e-9)
    assert any(s.endswith("c_cmd=C_MOVE_PTP") and s.startswith("c_par(0)=0 ")
               for s in emu.lines())


def test_validate_asks_the_controller(sym, emu):
    assert sym.validate(np.zeros(6)) == (0, [])
    bits, names = sym.validate(np.array([0, 0, 60.0, 0, 0, 0]))  # far beyond the stroke
    assert bits & 8 and "actuator limits" in names
    assert sym.move_possible(np.array([10.0, 0, 0, 0, 0, 0]))
    lo, hi = sym.workspace_limits(0)
    assert lo[0] == -200 and hi[5] == 90
    sym.set_workspace_limits(2, [-5] * 6, [5] * 6)
    bits, names = sym.validate(np.array([6.0, 0, 0, 0, 0, 0]))
    assert names == ["user workspace limits"]


def test_setpoint_refused_by_the_controller_before_it_moves(classic, small_vt):
    other = classic.replace(stroke=0.5)  # the controller's own model is much tighter
    with SymetrieEmulator(other, speed=(200.0, 100.0)) as emu:
        ctl = SymetrieController(classic, emu.host, emu.port)
        ctl.connect()
        try:
            res = ctl.stream(small_vt, rate_hz=20.0, realtime=False)
            assert not res.completed
            f = res.fault
            assert f.kind is FaultKind.SETPOINT_LIMIT and "C_VALID_PTP" in f.message
            assert "actuator limits" in f.detail["limits"]
            moves = [s for s in emu.lines() if s.endswith("C_MOVE_PTP")]
            assert len(moves) == res.sent  # the refused setpoint never became a move
            assert ctl.state is ControllerState.FAULT
        finally:
            ctl.disconnect()


def test_stream_records_every_setpoint(sym, emu, small_vt, tmp_path):
    out = tmp_path / "rec.csv"
    res = sym.stream(small_vt, rate_hz=20.0, out=out, realtime=False)
    assert res.completed, res.summary()
    rec = read_recording(out)
    assert len(rec) == res.sent == res.rows
    assert rec.metadata["controller"].startswith("sym://")
    moves = [s for s in emu.lines() if s.endswith("C_MOVE_PTP")]
    valid = [s for s in emu.lines() if s.endswith("C_VALID_PTP")]
    assert len(moves) == len(valid) == res.sent
    assert np.nanmax(np.abs(rec.meas_legs - rec.cmd_legs)) < 0.5
    assert wait_until(lambda: not emu.moving)
    np.testing.assert_allclose(sym.read_feedback().meas_pose, np.zeros(6), atol=1e-9)


def test_dropped_connection_mid_stream_stops_and_leaves_a_recording(classic, small_vt,
                                                                    tmp_path):
    with SymetrieEmulator(classic, speed=(200.0, 100.0), drop_after_moves=10) as emu:
        ctl = SymetrieController(classic, emu.host, emu.port, timeout=2.0)
        ctl.connect()
        out = tmp_path / "drop.csv"
        res = ctl.stream(small_vt, rate_hz=20.0, out=out, realtime=False)
        try:
            assert not res.completed and res.sent == 9
            assert res.fault.kind is FaultKind.CONNECTION_LOST
            assert res.fault.stopped and emu.connections == 2
            assert any(s == "c_cmd=C_STOP" for c, s in emu.log if c == 2)
            rec = read_recording(out)
            assert len(rec) == 10 and rec.data["event"][-1] == "fault:connection_lost"
            with pytest.raises(ControllerFault):
                ctl.send_setpoint(ctl.last_setpoint, 10.0)
            ctl.reset()
            assert ctl.state is ControllerState.READY
        finally:
            ctl.disconnect()


def test_controller_fault_mid_stream_latches_and_clears_on_reset(sym, emu, small_vt):
    before_send(sym, 5, lambda: emu.raise_fault(26))
    res = sym.stream(small_vt, rate_hz=20.0, realtime=False)
    assert not res.completed
    assert res.fault.kind is FaultKind.CONTROLLER_ERROR
    assert "error" in res.fault.message
    sym.reset()
    assert emu.error == 0 and "c_cmd=C_CLEARERROR" in emu.lines()


def test_home_and_stop(sym, emu):
    sym.send_setpoint(np.array([0.3, 0, 0, 0, 0, 0]), 0.0)
    assert wait_until(lambda: not emu.moving)
    sym.home(timeout=5.0)
    np.testing.assert_allclose(emu.pos, np.zeros(6), atol=1e-12)
    sym.stop()
    assert "c_cmd=C_STOP" in emu.lines() and "c_cmd=C_HOME" in emu.lines()
    assert sym.state is ControllerState.READY
    sym.control(False)
    assert not emu.control_on
    with pytest.raises(ControllerFault, match="control on"):
        sym.send_setpoint(np.zeros(6), 1.0)
    sym.reset()
    sym.control(True)
    sym.send_setpoint(np.zeros(6), 2.0)


def test_url_scheme(classic):
    ctl = connect_url("sym://10.0.0.5", classic)
    assert isinstance(ctl, SymetrieController) and ctl.port == 23
    assert connect_url("sym://h:2323", classic).port == 2323
    with pytest.raises(ValueError, match="port"):
        connect_url("sym://h:x", classic)
