"""`hexview limits --controller`: the controller's own validity check along each axis, no motion,
compared with hexview's model, and the limits recording that `hexview diagnose` reads."""

from __future__ import annotations

import json

import numpy as np
import pytest
from gcs_server import GCSMockServer
from symetrie_server import SymetrieEmulator

from hexview.cli import main
from hexview.constraints import feasible
from hexview.diagnose import diagnose
from hexview.geometry import default_geometry, save_geometry
from hexview.limits import AXES, axis_limits
from hexview.recording import read_recording

TOL = 3e-3  # bisection to 1e-3 on both sides


def _limits_cli(capsys, url: str, *extra: str) -> dict:
    assert main(["limits", "--controller", url, "--json", *extra]) == 0
    return json.loads(capsys.readouterr().out)


def test_symetrie_valid_ptp_limits_agree_with_hexview(capsys, tmp_path):
    geom = default_geometry()
    ref = axis_limits(geom)
    with SymetrieEmulator(geom) as emu:
        out = tmp_path / "sym_limits.csv"
        data = _limits_cli(capsys, f"sym://{emu.host}:{emu.port}", "--out", str(out))
        assert emu.moves == 0 and not any(s.endswith("C_MOVE_PTP") for s in emu.lines())
        assert emu.valid_queries > 12
    for a in AXES:
        assert data[a]["controller_max"] == pytest.approx(ref[a].max, abs=TOL)
        assert data[a]["controller_min"] == pytest.approx(ref[a].min, abs=TOL)
        assert data[a]["hexview_max"] == pytest.approx(ref[a].max, abs=1e-9)
    rec = read_recording(out)
    assert rec.kind == "limits" and len(rec) == 12
    assert rec.metadata["controller"].startswith("sym://")
    diag = diagnose(rec)
    assert not diag.to_json()["mismatch"]["detected"], diag.to_json()["mismatch"]


def test_pi_vmo_limits_agree_with_hexview(capsys):
    pytest.importorskip("pipython")
    from hexview.controllers.pi import pose_from_pi

    geom = default_geometry()
    ref = axis_limits(geom)
    # the mock's own workspace check: hexview's model of the same geometry, in PI's axes
    accept = lambda target: bool(feasible(geom, pose_from_pi(np.array(target))))  # noqa: E731
    with GCSMockServer(travel=(500.0,) * 3 + (90.0,) * 3, accept_target=accept) as server:
        data = _limits_cli(capsys, f"pi://{server.host}:{server.port}")
        cmds = server.commands()
        assert not any(c.startswith("MOV ") for c in cmds)
        assert sum(c.startswith("VMO?") for c in cmds) > 12
    for a in AXES:
        assert data[a]["controller_max"] == pytest.approx(ref[a].max, abs=TOL)
        assert data[a]["controller_min"] == pytest.approx(ref[a].min, abs=TOL)


def test_a_different_controller_geometry_shows_in_diagnose(capsys, tmp_path):
    geom = default_geometry()
    path = save_geometry(geom, tmp_path / "ours.toml")
    with SymetrieEmulator(geom.replace(stroke=20.0)) as emu:  # the controller's is shorter
        out = tmp_path / "lim.csv"
        _limits_cli(capsys, f"sym://{emu.host}:{emu.port}", "--geometry", str(path),
                    "--out", str(out))
    rec = read_recording(out)
    assert rec.metadata["geometry"] == "ours.toml" and rec.metadata["stroke"] == "25"
    res = diagnose(rec).to_json()
    assert res["mismatch"]["detected"]
    names = [e["name"] for e in res["effects"]]
    assert names and names[0] == "stroke", names
    assert res["effects"][0]["params"]["stroke_mm"] == pytest.approx(20.0, abs=0.05)


def test_controllers_without_a_workspace_check_are_refused(capsys):
    assert main(["limits", "--controller", "sim://"]) == 2
    assert "no workspace check" in capsys.readouterr().err
    assert main(["limits", "--out", "x.csv"]) == 2
