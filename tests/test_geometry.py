"""Geometry files: load/save round trip, the builder, the bundled default, and clear errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hexview.geometry import (
    GeometryError,
    build_classic_6_6,
    default_geometry,
    geometry_to_toml,
    load_geometry,
    save_geometry,
)

GOOD = """\
name = "t"
[base]
joints = [[96.97, 45.22, 0], [87.65, 61.37, 0], [-87.65, 61.37, 0], [-96.97, 45.22, 0],
          [-9.33, -106.59, 0], [9.33, -106.59, 0]]
[platform]
joints = [[144.89, -38.82, 0], [38.82, 144.89, 0], [-38.82, 144.89, 0], [-144.89, -38.82, 0],
          [-106.07, -106.07, 0], [106.07, -106.07, 0]]
home_z = 270.0
[legs]
stroke = 25.0
[joint_limits]
max_inclination = 30.0
"""


def write(tmp_path: Path, text: str, name: str = "g.toml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_load_good_file(tmp_path):
    g = load_geometry(write(tmp_path, GOOD))
    assert g.name == "t" and g.stroke == 25.0 and g.home_z == 270.0
    assert g.base_joints.shape == (6, 3)
    np.testing.assert_allclose(g.home_lengths, 286.81, atol=0.01)


def test_round_trip(tmp_path):
    g = build_classic_6_6(110, 140, 12, 25, 300, 20, max_inclination=35)
    g = g.replace(home_offset=np.array([0.1, -0.2, 0, 0, 0.05, 0]))
    g2 = load_geometry(save_geometry(g, tmp_path / "rt.toml"))
    np.testing.assert_array_equal(g.base_joints, g2.base_joints)
    np.testing.assert_array_equal(g.platform_joints, g2.platform_joints)
    np.testing.assert_array_equal(g.home_offset, g2.home_offset)
    assert (g.home_z, g.stroke, g.max_inclination) == (g2.home_z, g2.stroke, g2.max_inclination)
    assert geometry_to_toml(g) == geometry_to_toml(g2)


def test_builder_is_symmetric_under_120_degrees():
    g = build_classic_6_6(107, 150, 10, 30, 270, 25)
    c, s = np.cos(np.radians(120)), np.sin(np.radians(120))
    r = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    np.testing.assert_allclose(np.roll(g.base_joints, -2, axis=0), g.base_joints @ r.T, atol=1e-9)
    np.testing.assert_allclose(
        np.roll(g.platform_joints, -2, axis=0), g.platform_joints @ r.T, atol=1e-9
    )
    # all legs equally long at home for the symmetric layout
    np.testing.assert_allclose(g.home_lengths, g.home_lengths[0], rtol=1e-12)


def test_bundled_default_loads_and_is_labelled():
    g = default_geometry()
    assert g.stroke == 25.0 and g.max_inclination == 30.0
    text = Path(g.source).read_text()
    assert "fitted to the paper's Table 2, not CMM data" in text


BAD_CASES = [
    # (replace this, with this, expected words in the message)
    ("joints = [[96.97, 45.22, 0], [87.65", "joints = [[87.65", "'base.joints' must have 6 rows"),
    ("home_z = 270.0", "home_z = nan", "'platform.home_z' is not finite"),
    ("stroke = 25.0", "stroke = -5.0", "'legs.stroke' must be positive"),
    ("stroke = 25.0", "", "missing key 'legs.stroke'"),
    ("[144.89, -38.82, 0]", "[144.89, -38.82]", "'platform.joints' row 1 must have 3 numbers"),
    ("[144.89, -38.82, 0]", "[144.89, nan, 0]", "'platform.joints' row 1 is not finite"),
    ("[144.89, -38.82, 0]", '[144.89, "a", 0]', "'platform.joints' row 1 holds a non-number"),
    ("max_inclination = 30.0", "max_inclination = 15.0", "home pose is infeasible"),
    ("home_z = 270.0", "home_z = 0.0", "home pose"),
    ("[[144.89, -38.82, 0], [38.82, 144.89, 0], [-38.82, 144.89, 0], [-144.89, -38.82, 0],\n"
     "          [-106.07, -106.07, 0], [106.07, -106.07, 0]]",
     "[[0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]]", "singular"),
    ("name = \"t\"", "name = ", "not valid TOML"),
]


@pytest.mark.parametrize("old,new,words", BAD_CASES)
def test_bad_file_gives_clear_error(tmp_path, old, new, words):
    assert old in GOOD
    path = write(tmp_path, GOOD.replace(old, new, 1))
    with pytest.raises(GeometryError) as exc:
        load_geometry(path)
    msg = str(exc.value)
    assert str(path) in msg
    assert words in msg


def test_missing_file(tmp_path):
    with pytest.raises(GeometryError, match="cannot read"):
        load_geometry(tmp_path / "nope.toml")
