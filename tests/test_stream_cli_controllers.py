"""`hexview stream --controller sym://… | acs://…` end to end against the loopback emulators:
completes, refuses an infeasible trajectory before anything is sent, and survives a dropped
connection with a readable recording."""

from __future__ import annotations

import numpy as np
import pytest
from acs_server import ACSEmulator
from symetrie_server import SymetrieEmulator

from hexview.cli import main
from hexview.geometry import save_geometry
from hexview.recording import read_recording
from hexview.trajectory import certify, plan, save_trajectory_csv


@pytest.fixture(scope="module")
def files(tmp_path_factory, classic):
    d = tmp_path_factory.mktemp("stream_cli")
    save_geometry(classic, d / "g.toml")
    vt = certify(classic, plan([[0] * 6, [1.5, -1.0, 0.5, 0.3, -0.2, 0.5], [0] * 6]))
    save_trajectory_csv(d / "traj.csv", vt)
    bad = certify(classic, plan([[0] * 6, [0, 0, 40.0, 0, 0, 0]]))
    assert not bad.feasible
    save_trajectory_csv(d / "bad.csv", bad)
    return d


def _stream(d, url, *extra):
    return main(["stream", str(d / "traj.csv"), "--geometry", str(d / "g.toml"),
                 "--controller", url, *extra])


@pytest.mark.parametrize("kind", ["sym", "acs"])
def test_stream_completes_refuses_and_survives_a_drop(kind, files, classic, capsys):
    d = files
    make = {"sym": lambda **kw: SymetrieEmulator(classic, speed=(200.0, 100.0), **kw),
            "acs": lambda **kw: ACSEmulator(classic, **kw)}[kind]
    sends = {"sym": lambda e: [s for s in e.lines() if s.endswith("C_MOVE_PTP")],
             "acs": lambda e: [s for s in e.lines() if s.startswith(("POINT", "PTP"))]}[kind]
    rate = {"sym": "20", "acs": "500"}[kind]
    with make() as emu:
        url = f"{kind}://127.0.0.1:{emu.port}"
        out = d / f"{kind}.csv"
        rc = _stream(d, url, "--rate", rate, "--velocity", "50", "--out", str(out))
        assert rc == 0, capsys.readouterr().err
        assert "completed" in capsys.readouterr().out
        rec = read_recording(out)
        assert rec.metadata["controller"].startswith(f"{kind}://127.0.0.1")
        assert len(sends(emu)) == len(rec)
        # the measured legs lie on the way between two recent setpoints: Symétrie on the move
        # to the one just sent, ACS behind by the path's lead (0.25 s, more after a late host)
        lag = {"sym": 1, "acs": int(0.6 * float(rate))}[kind]
        rows = np.nonzero(np.isfinite(rec.meas_legs).all(axis=1))[0]
        assert rows.size > 5
        cmd, tol = rec.cmd_legs, 0.01
        for k in rows[rows > 0]:
            a, b = cmd[max(0, k - lag - 1): k], cmd[max(1, k - lag): k + 1]
            inside = ((np.minimum(a, b) - tol <= rec.meas_legs[k])
                      & (rec.meas_legs[k] <= np.maximum(a, b) + tol)).all(axis=1)
            assert inside.any(), (k, rec.meas_legs[k], cmd[k - 1], cmd[k])
        n_before = len(sends(emu))
        rc = main(["stream", str(d / "bad.csv"), "--geometry", str(d / "g.toml"),
                   "--controller", url])
        assert rc == 2 and "validation failed" in capsys.readouterr().err
        assert len(sends(emu)) == n_before  # nothing reached the controller
    drop = {"sym": {"drop_after_moves": 8}, "acs": {"drop_after_points": 100}}[kind]
    with make(**drop) as emu:
        out = d / f"{kind}_drop.csv"
        rc = _stream(d, f"{kind}://127.0.0.1:{emu.port}", "--rate", rate, "--out", str(out),
                     "--timeout", "2")
        err = capsys.readouterr().err
        assert rc == 1 and "connection_lost" in err and "Traceback" not in err
        rec = read_recording(out)
        assert rec.data["event"][-1] == "fault:connection_lost" and not rec.truncated
        assert emu.connections == 2  # the stop went out on a fresh connection
