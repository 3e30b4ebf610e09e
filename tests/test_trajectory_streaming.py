"""Chunked planning, validation and reading of trajectories equal the in-memory path."""

from __future__ import annotations

import numpy as np
import pytest

from hexview.geometry import default_geometry
from hexview.recording import read_recording
from hexview.trajectory import (
    ValidationLimits,
    certify,
    load_trajectory_csv,
    plan,
    plan_chain,
    save_trajectory_csv,
    validate,
)
from hexview.trajectory.streaming import iter_trajectory_chunks, plan_to_file, validate_file

WAYPOINTS = np.array([[0, 0, 0, 0, 0, 0], [4, -3, 2, 0.5, -0.4, 1.0], [-5, 2, -3, -0.6, 0.3, -1],
                      [1, 5, 1, 0.2, 0.6, 0.4], [0, 0, 0, 0, 0, 0]], dtype=float)


def _same_report(a, b) -> None:
    assert a.feasible == b.feasible and a.samples == b.samples
    assert a.duration_s == pytest.approx(b.duration_s, abs=1e-12)
    assert a.first_violation == b.first_violation
    assert a.intervals == b.intervals
    assert a.closest == b.closest
    assert a.peak_leg_velocity == b.peak_leg_velocity
    assert a.peak_leg_acceleration == b.peak_leg_acceleration


@pytest.mark.parametrize("leg_velocity", [10.0, 1.2])  # feasible; violating across many cuts
@pytest.mark.parametrize("suffix", [".csv", ".parquet"])
def test_plan_to_file_equals_plan_certify_save(tmp_path, suffix, leg_velocity):
    geom = default_geometry()
    limits = ValidationLimits(leg_velocity=leg_velocity)
    vt = certify(geom, plan(WAYPOINTS, pass_through=[0, 1, 0, 1, 0]), limits)
    ref = tmp_path / "ref.csv"
    save_trajectory_csv(ref, vt)
    chain = plan_chain(WAYPOINTS, pass_through=[0, 1, 0, 1, 0])
    out = tmp_path / f"chunked{suffix}"
    calls = []
    rep = plan_to_file(geom, chain, out, limits, chunk_rows=997,
                       progress=lambda d, n: calls.append((d, n)))
    _same_report(rep, vt.report)
    assert leg_velocity == 10.0 or len(rep.intervals) > 2
    total = chain.samples * (2 if suffix == ".csv" else 1)  # CSV: validate, then write
    assert calls[-1] == (total, total)
    a, b = read_recording(ref), read_recording(out)
    assert a.metadata == b.metadata and a.columns == b.columns
    for c in a.columns:
        if suffix == ".csv":
            np.testing.assert_array_equal(b.data[c], a.data[c])
        else:
            np.testing.assert_allclose(b.data[c], a.data[c], rtol=2.0 ** -43, atol=0)


def test_chunked_trajectory_reader_and_validation_equal_the_whole_file(tmp_path):
    geom = default_geometry()
    vt = certify(geom, plan(WAYPOINTS))
    path = save_trajectory_csv(tmp_path / "traj.csv", vt)
    whole = load_trajectory_csv(path)
    parts = list(iter_trajectory_chunks(path, chunk_rows=1_001))
    assert len(parts) > 3
    for k, arr in enumerate((whole.t, whole.poses, whole.velocities, whole.accelerations,
                             whole.cmd_legs)):
        np.testing.assert_array_equal(np.concatenate([p[k] for p in parts]), arr)
    assert [p[5] for p in parts] == list(np.cumsum([0] + [len(p[0]) for p in parts[:-1]]))
    limits = ValidationLimits(leg_acceleration=30.0)
    _same_report(validate_file(geom, path, limits, chunk_rows=1_001),
                 validate(geom, whole, limits))
