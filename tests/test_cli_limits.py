"""`hexview limits` end to end: JSON shape, --stroke, --paper, and one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from hexview.cli import main
from hexview.geometry import default_geometry
from hexview.limits import AXES, axis_limits


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hexview.cli", *args], capture_output=True,
                          text=True, timeout=120)


def test_limits_json_via_subprocess():
    out = run_cli("limits", "--json")
    assert out.returncode == 0, out.stderr
    data = json.loads(out.stdout)
    assert list(data) == list(AXES)
    ref = axis_limits(default_geometry())
    for name in AXES:
        assert data[name]["min"] == pytest.approx(ref[name].min, abs=1e-9)
        assert data[name]["max"] == pytest.approx(ref[name].max, abs=1e-9)
        assert data[name]["unit"] in ("mm", "deg")


def test_stroke_override_and_paper_mode(capsys):
    assert main(["limits", "--json", "--stroke", "12.5"]) == 0
    small = json.loads(capsys.readouterr().out)
    assert main(["limits", "--json"]) == 0
    full = json.loads(capsys.readouterr().out)
    assert small["z"]["max"] < full["z"]["max"] - 10
    assert main(["limits", "--json", "--paper"]) == 0
    paper = json.loads(capsys.readouterr().out)
    assert paper["x"]["max"] * 256 / 100 == pytest.approx(round(paper["x"]["max"] * 2.56))


def test_table_output(capsys):
    assert main(["limits"]) == 0
    text = capsys.readouterr().out
    for name in AXES:
        assert name in text
    assert "binds at max" in text


def test_bad_geometry_is_one_line_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("name='x'\n[base]\njoints=[[0,0,0]]\n")
    out = run_cli("limits", "--geometry", str(bad))
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    assert str(bad) in out.stderr and "'base.joints' must have 6 rows" in out.stderr
    out = run_cli("limits", "--stroke", "-3")
    assert out.returncode == 2 and "must be positive" in out.stderr


def test_user_error_is_one_line_under_python_m():
    # `python -m hexview.cli` runs the CLI as __main__: its UserError must still be caught
    out = run_cli("limits", "--pivot", "0,0")
    assert out.returncode == 2
    assert "Traceback" not in out.stderr and "--pivot needs X,Y,Z" in out.stderr
