"""Streaming a certified trajectory file (bounded memory): equals the in-memory stream, refuses
a file changed after certification, refuses an infeasible chunk before anything is sent."""

from __future__ import annotations

import os

import numpy as np
import pytest

from hexview.controllers import FaultKind, SafetyLimits, resample
from hexview.controllers._chunked import resample_chunks, resampled_count
from hexview.controllers.simulated import SimulatedController
from hexview.geometry import save_geometry
from hexview.recording import read_recording
from hexview.trajectory import (
    CertifiedFile,
    InfeasibleTrajectoryError,
    MotionLimits,
    TrajectoryFileChangedError,
    ValidationLimits,
    certify,
    certify_file,
    load_trajectory_csv,
    plan,
    save_trajectory_csv,
    validate,
)
from hexview.trajectory.streaming import iter_trajectory_chunks

WAYPOINTS = [[0] * 6, [2.0, -1.5, 0.8, 0.3, -0.2, 0.5], [-1.0, 1.0, -0.5, -0.2, 0.3, -0.4],
             [0] * 6]
CHUNK = 251  # awkward: many cuts, none on the stream's grid


@pytest.fixture(scope="module")
def files(tmp_path_factory, classic):
    d = tmp_path_factory.mktemp("stream_file")
    vt = certify(classic, plan(WAYPOINTS))
    assert vt.feasible and len(vt.trajectory) > 8 * CHUNK
    return d, {s: save_trajectory_csv(d / f"traj{s}", vt) for s in (".csv", ".parquet")}


def _stream(geom, what, out, rate_hz, limits=None):
    ctl = SimulatedController(geom, limits=limits, external_metrology=True)
    ctl.connect()
    try:
        return ctl, ctl.stream(what, rate_hz=rate_hz, out=out, realtime=False)
    finally:
        ctl.disconnect()


def test_resample_chunks_equals_resample_bit_for_bit(classic):
    traj = plan(WAYPOINTS)
    t, poses = traj.t, traj.poses
    for rate in (1000.0, 333.3, 7.0):  # on the samples' grid, off it, coarse
        tt, pp = resample(t, poses, rate)
        for size in (1, 2, CHUNK):
            cuts = range(0, len(t), size)
            parts = list(resample_chunks(((t[a:a + size], poses[a:a + size]) for a in cuts),
                                         rate, t[0], t[-1]))
            np.testing.assert_array_equal(np.concatenate([p[0] for p in parts]), tt)
            np.testing.assert_array_equal(np.concatenate([p[1] for p in parts]), pp)
        assert resampled_count(t[0], t[-1], rate) == len(tt)


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_chunked_stream_records_the_same_rows_as_the_in_memory_stream(files, classic, suffix,
                                                                      tmp_path):
    _, paths = files
    path = paths[suffix]
    cert = certify_file(classic, path, chunk_rows=CHUNK)
    whole = load_trajectory_csv(path)
    ref = validate(classic, whole)
    assert cert.feasible and cert.samples == ref.samples and len(cert.chunk_digests) > 8
    assert cert.report.closest == ref.closest and cert.report.intervals == ref.intervals
    np.testing.assert_array_equal(cert.first_pose, whole.poses[0])
    rate = 333.3  # off the samples' grid: interpolation across every chunk cut
    _, a = _stream(classic, certify(classic, whole), tmp_path / f"mem{suffix}", rate)
    ctl, b = _stream(classic, cert, tmp_path / f"file{suffix}", rate)
    assert a.completed and b.completed and a.sent == b.sent == b.planned == b.rows
    ra, rb = read_recording(tmp_path / f"mem{suffix}"), read_recording(tmp_path / f"file{suffix}")
    assert ra.columns == rb.columns
    for c in ra.columns:
        if c != "t_sent":  # the wall clock
            np.testing.assert_array_equal(rb.data[c], ra.data[c], err_msg=c)
    assert len(ctl.ticks_per_setpoint) == b.sent


def test_the_adapter_rechecks_a_certified_file(classic, tmp_path):
    """The validator allowed 50 mm/s; the adapter's own 2 mm/s limit stops the stream."""
    fast = certify(classic, plan([[0] * 6, [3.0, 0, 0, 0, 0, 0]], MotionLimits(velocity=20.0)),
                   ValidationLimits(leg_velocity=50.0))
    path = save_trajectory_csv(tmp_path / "fast.parquet", fast)
    cert = certify_file(classic, path, ValidationLimits(leg_velocity=50.0), chunk_rows=CHUNK)
    assert cert.feasible
    _, res = _stream(classic, cert, tmp_path / "r.csv", 500.0, SafetyLimits(max_leg_speed=2.0))
    assert not res.completed and res.fault.kind is FaultKind.LEG_VELOCITY and res.fault.stopped
    assert read_recording(tmp_path / "r.csv").data["event"][-1] == "fault:leg_velocity"


def test_a_certified_file_is_made_only_by_certify_file(files, classic):
    _, paths = files
    cert = certify_file(classic, paths[".csv"], chunk_rows=CHUNK)
    with pytest.raises(TypeError, match="certify_file"):
        CertifiedFile(*[getattr(cert, f) for f in CertifiedFile.__dataclass_fields__
                        if f != "_token"])


@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_a_file_rewritten_after_certification_is_refused(classic, tmp_path, suffix):
    path = save_trajectory_csv(tmp_path / f"t{suffix}", certify(classic, plan(WAYPOINTS)))
    cert = certify_file(classic, path, chunk_rows=CHUNK)
    other = certify(classic, plan([[0] * 6, [0.5, 0, 0, 0, 0, 0], [0] * 6]))  # also feasible
    save_trajectory_csv(path, other)
    ctl = SimulatedController(classic)
    ctl.connect()
    with pytest.raises(TrajectoryFileChangedError, match="changed after certification"):
        ctl.stream(cert, rate_hz=1000.0, realtime=False)
    assert ctl.sim.ticks == 0 and len(ctl.ticks_per_setpoint) == 0  # nothing was sent


def _edit_in_place_keeping_size_and_mtime(path, data_row: int) -> None:
    """Change the last digit of ``cmd_x`` in one data row; restore the mtime."""
    st = os.stat(path)
    lines = path.read_text().splitlines(keepends=True)
    row = next(i for i, s in enumerate(lines) if s.startswith("t,")) + 1 + data_row
    cells = lines[row].split(",")
    x = cells[1]
    digit = next(i for i in range(len(x) - 1, -1, -1) if x[i].isdigit())
    cells[1] = x[:digit] + str((int(x[digit]) + 1) % 10) + x[digit + 1:]
    lines[row] = ",".join(cells)
    path.write_text("".join(lines))
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert (os.stat(path).st_size, os.stat(path).st_mtime_ns) == (st.st_size, st.st_mtime_ns)


def test_a_file_changed_in_place_with_its_mtime_restored_stops_before_the_changed_chunk(
        classic, tmp_path):
    """Same size, same mtime: the digests catch it, at the first changed chunk, before any of
    its setpoints is sent; the recording ends with the fault."""
    path = save_trajectory_csv(tmp_path / "t.csv", certify(classic, plan(WAYPOINTS)))
    cert = certify_file(classic, path, chunk_rows=CHUNK)
    starts = [ch[5] for ch in iter_trajectory_chunks(path, CHUNK)]
    _edit_in_place_keeping_size_and_mtime(path, 5 * CHUNK + 10)  # in the sixth chunk
    out = tmp_path / "rec.csv"
    ctl, res = _stream(classic, cert, out, 1000.0)
    assert not res.completed and res.fault.kind is FaultKind.SOURCE_ERROR and res.fault.stopped
    assert "differ from the certified file" in res.fault.message
    changed = int(np.searchsorted(starts, 5 * CHUNK + 10, side="right")) - 1
    t_cut = load_trajectory_csv(path).t[starts[changed] - 1]  # the last good chunk's end
    rec = read_recording(out)
    assert rec.data["event"][-1] == "fault:source_error" and len(rec) == res.sent + 1
    assert 0 < res.sent < res.planned and rec.t[-1] <= t_cut
    assert res.sent == np.count_nonzero(np.arange(res.planned) / 1000.0 <= t_cut + 1e-12)


def test_a_first_chunk_changed_in_place_is_refused_before_the_stream_starts(classic, tmp_path):
    path = save_trajectory_csv(tmp_path / "t.csv", certify(classic, plan(WAYPOINTS)))
    cert = certify_file(classic, path, chunk_rows=CHUNK)
    _edit_in_place_keeping_size_and_mtime(path, 100)
    ctl = SimulatedController(classic)
    ctl.connect()
    with pytest.raises(TrajectoryFileChangedError, match="samples 0..[0-9]+ differ"):
        ctl.stream(cert, rate_hz=1000.0, realtime=False)
    assert ctl.sim.ticks == 0 and len(ctl.ticks_per_setpoint) == 0 and ctl.fault is None


def test_an_infeasible_chunk_is_refused_before_anything_is_sent(classic, tmp_path, capsys):
    from hexview.cli import main

    bad = certify(classic, plan(WAYPOINTS[:-1] + [[0, 0, 40.0, 0, 0, 0]]))
    path = save_trajectory_csv(tmp_path / "bad.parquet", bad)
    ref = validate(classic, load_trajectory_csv(path))  # the file's (rounded) values
    assert not ref.feasible and ref.first_violation.index > 5 * CHUNK  # in a late chunk
    cert = certify_file(classic, path, chunk_rows=CHUNK)
    assert not cert.feasible
    assert cert.report.first_violation == ref.first_violation
    assert cert.report.intervals == ref.intervals
    ctl = SimulatedController(classic)
    ctl.connect()
    with pytest.raises(InfeasibleTrajectoryError, match="infeasible"):
        ctl.stream(cert, rate_hz=1000.0, realtime=False)
    assert ctl.sim.ticks == 0 and len(ctl.ticks_per_setpoint) == 0
    save_geometry(classic, tmp_path / "g.toml")
    rc = main(["stream", str(path), "--geometry", str(tmp_path / "g.toml")])
    err = capsys.readouterr().err
    assert rc == 2 and "not streamed, validation failed" in err
    assert ref.first_violation.describe() in err


def test_has_trigger_marks_reads_only_the_trigger_column(classic, tmp_path):
    from hexview.trajectory.triggers import has_trigger_marks, trigger_times

    vt = certify(classic, plan(WAYPOINTS))
    n = len(vt.trajectory)
    marks = np.full(n, np.nan)
    marks[n - 3] = 1.0  # one mark, near the end
    for suffix in (".csv", ".parquet"):
        plain = save_trajectory_csv(tmp_path / f"plain{suffix}", vt)
        empty = save_trajectory_csv(tmp_path / f"empty{suffix}", vt,
                                    columns={"trigger": np.full(n, np.nan)})
        marked = save_trajectory_csv(tmp_path / f"marked{suffix}", vt,
                                     columns={"trigger": marks})
        assert not has_trigger_marks(plain) and not has_trigger_marks(empty)
        assert has_trigger_marks(marked) and trigger_times(marked).size == 1
