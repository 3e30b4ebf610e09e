"""Axis limits: the paper's settings, the accurate default, symmetry, and an independent check."""

from __future__ import annotations

import numpy as np
import pytest
from reference_model import axis_limit

from hexview.constraints import feasible
from hexview.geometry import build_classic_6_6, default_geometry
from hexview.limits import AXES, PAPER_SETTINGS, axis_limits


@pytest.mark.parametrize("stroke", [12.5, 25.0, 37.5])
def test_default_geometry_limits_match_independent_model(stroke):
    g = default_geometry().replace(stroke=stroke)
    lims = axis_limits(g)
    for a, name in enumerate(AXES):
        for sign, got in ((+1, lims[name].max), (-1, lims[name].min)):
            ref = axis_limit(g.base_joints, g.platform_joints, g.home_z, g.stroke,
                             g.max_inclination, a, sign)
            assert got == pytest.approx(ref, abs=0.002), (name, sign)


def test_random_geometry_limits_match_independent_model():
    g = build_classic_6_6(95, 130, 22, 14, 240, 18, max_inclination=35, pattern_rotation=10)
    lims = axis_limits(g)
    for a, name in enumerate(AXES):
        ref = axis_limit(g.base_joints, g.platform_joints, g.home_z, g.stroke,
                         g.max_inclination, a, +1)
        assert lims[name].max == pytest.approx(ref, abs=0.002), name


def test_limits_are_feasible_and_tight(classic):
    lims = axis_limits(classic)
    for a, name in enumerate(AXES):
        for sign, val in ((+1, lims[name].max), (-1, lims[name].min)):
            inside, outside = np.zeros(6), np.zeros(6)
            inside[a] = val
            outside[a] = val + sign * 1e-4
            assert feasible(classic, inside)
            assert not feasible(classic, outside)


def test_symmetric_geometry_gives_symmetric_limits(classic):
    lims = axis_limits(classic)
    # the 3-fold layout is mirror-symmetric about the y-z plane: x and ry are symmetric
    # (x -> -x) and so is rz; y, z, rx need not be.
    for name in ("x", "ry", "rz"):
        assert lims[name].min == pytest.approx(-lims[name].max, abs=1e-6), name
        assert lims[name].min_constraint == lims[name].max_constraint


def test_paper_settings_land_on_the_papers_grid(classic):
    lims = axis_limits(classic, **PAPER_SETTINGS)
    for name, lim in lims.items():
        quantum = 100 / 256 if name in ("x", "y", "z") else 80 / 256
        for v in (lim.min, lim.max):
            assert abs(v / quantum - round(v / quantum)) < 1e-9, (name, v)
    accurate = axis_limits(classic)
    for name in AXES:
        quantum = 100 / 256 if name in ("x", "y", "z") else 80 / 256
        # the paper's procedure keeps the last feasible end: within one quantum below
        assert 0 <= accurate[name].max - lims[name].max < quantum


def test_unbounded_axis_reports_bracket():
    g = build_classic_6_6(107, 150, 10, 30, 270, 25, max_inclination=89)
    lims = axis_limits(g, bracket=(1000.0, 5.0))
    assert not lims["rz"].max_bounded and lims["rz"].max == pytest.approx(5.0)
    assert lims["rz"].max_constraint == "none"


def test_limits_from_another_start_pose(classic):
    origin = np.array([10.0, 0, 0, 0, 0, 0])
    lims = axis_limits(classic, origin=origin)
    home = axis_limits(classic)
    assert lims["x"].max == pytest.approx(home["x"].max, abs=1e-6)
    assert lims["x"].min == pytest.approx(home["x"].min, abs=1e-6)
    with pytest.raises(ValueError, match="infeasible"):
        axis_limits(classic, origin=np.array([0, 0, 100.0, 0, 0, 0]))


def test_limits_about_another_pivot(classic):
    from hexview.kinematics import pose_from_pivot_pose

    same = axis_limits(classic, pivot=np.zeros(3))
    home = axis_limits(classic)
    for name in AXES:
        assert same[name].max == pytest.approx(home[name].max, abs=1e-9)
    pivot = np.array([0.0, 0.0, -150.0])
    lims = axis_limits(classic, pivot=pivot)
    # translations do not depend on the pivot; rotations do
    assert lims["x"].max == pytest.approx(home["x"].max, abs=1e-6)
    assert abs(lims["rx"].max - home["rx"].max) > 0.5
    for a, name in enumerate(AXES[3:], start=3):
        inside, outside = np.zeros(6), np.zeros(6)
        inside[a], outside[a] = lims[name].max, lims[name].max + 1e-4
        assert feasible(classic, pose_from_pivot_pose(inside, pivot))
        assert not feasible(classic, pose_from_pivot_pose(outside, pivot))
