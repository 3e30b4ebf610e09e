"""plan → simulate → convert in both formats; chunked simulation equals the in-memory one."""

from __future__ import annotations

import numpy as np
import pytest

from hexview.cli import main
from hexview.effects_file import EffectSpec
from hexview.geometry import default_geometry
from hexview.recording import read_recording
from hexview.sim import record_tracking
from hexview.trajectory import load_trajectory_csv

WAYPOINTS = "x,y,z,rx,ry,rz\n0,0,0,0,0,0\n3,-2,1,0.3,-0.2,0.5\n-2,2,-1,-0.2,0.3,-0.4\n0,0,0,0,0,0\n"
REL = 2.0 ** -43


def _same(a, b, rtol: float, atol: float = 0.0) -> None:
    assert a.columns == b.columns and len(a) == len(b)
    for c in a.columns:
        np.testing.assert_allclose(b.data[c], a.data[c], rtol=rtol, atol=atol)


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    d = tmp_path_factory.mktemp("pipe")
    (d / "wp.csv").write_text(WAYPOINTS)
    (d / "eff.toml").write_text('[[effect]]\nname = "backlash"\nparams = { L2 = 0.002 }\n')
    for fmt in ("csv", "parquet"):
        assert main(["plan", str(d / "wp.csv"), "--out", str(d / f"traj.{fmt}")]) == 0
        assert main(["simulate", str(d / f"traj.{fmt}"), "--out", str(d / f"rec.{fmt}"),
                     "--ext-every", "10", "--effects", str(d / "eff.toml"), "--seed", "3"]) == 0
    return d


def test_plan_and_simulate_write_the_same_data_in_both_formats(runs):
    _same(read_recording(runs / "traj.csv"), read_recording(runs / "traj.parquet"), REL)
    csv, pq_ = read_recording(runs / "rec.csv"), read_recording(runs / "rec.parquet")
    assert csv.metadata == pq_.metadata and csv.kind == "tracking"
    # the trajectories differ by the Parquet rounding (1e-13 relative), the simulated
    # external poses then by up to the forward kinematics' tolerance (1e-10 mm)
    _same(csv, pq_, 1e-11, atol=1e-9)
    assert np.isfinite(csv.ext_pose[::10]).all() and np.isnan(csv.ext_pose[1::10]).all()
    assert (runs / "rec.parquet").stat().st_size * 3 < (runs / "rec.csv").stat().st_size


def test_convert_both_ways_keeps_columns_metadata_and_values(runs, capsys):
    assert main(["convert", str(runs / "rec.parquet"), str(runs / "back.csv")]) == 0
    assert "rows" in capsys.readouterr().out
    assert main(["convert", str(runs / "rec.csv"), str(runs / "again.pq")]) == 0
    src = read_recording(runs / "rec.parquet")
    back = read_recording(runs / "back.csv")
    assert back.metadata == src.metadata
    _same(src, back, 1e-11)
    _same(read_recording(runs / "rec.csv"), read_recording(runs / "again.pq"), REL)
    assert main(["convert", str(runs / "rec.csv"), str(runs / "x.txt")]) == 2


def test_chunked_simulation_equals_the_whole_arrays(tmp_path):
    geom = default_geometry()
    (tmp_path / "wp.csv").write_text(WAYPOINTS)
    assert main(["plan", str(tmp_path / "wp.csv"), "--out", str(tmp_path / "t.csv")]) == 0
    traj = load_trajectory_csv(tmp_path / "t.csv")
    effects = [EffectSpec("servo_lag", {"tau_s": 0.003}), EffectSpec("backlash", {"L4": 0.002})]
    opts = dict(seed=5, ext_every=7, dwell_s=0.3, block_rows=500)
    record_tracking(tmp_path / "whole.csv", geom, traj.t, traj.poses, effects, **opts)
    pieces = [(traj.t[k:k + 777], traj.poses[k:k + 777]) for k in range(0, len(traj), 777)]
    record_tracking(tmp_path / "chunked.csv", geom, traj.t[[0, -1]], None, effects,
                    chunks=pieces, **opts)
    assert (tmp_path / "whole.csv").read_text() == (tmp_path / "chunked.csv").read_text()
