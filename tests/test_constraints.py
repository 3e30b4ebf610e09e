"""Constraint margins against a brute-force per-pose check."""

from __future__ import annotations

import math

import numpy as np
from reference_model import is_feasible, legs

from hexview.constraints import CONSTRAINTS, evaluate_constraints, feasible


def brute_margins(geom, pose):
    ls = legs(geom.base_joints, geom.platform_joints, geom.home_z, pose)
    out = []
    for i, v in enumerate(ls):
        length = float(np.linalg.norm(v))
        incl = math.degrees(math.acos(min(1.0, v[2] / length)))
        out.append([length - geom.length_min[i], geom.length_max[i] - length,
                    geom.max_inclination - incl, geom.max_inclination - incl])
    return np.array(out)


def test_margins_match_brute_force(classic):
    rng = np.random.default_rng(3)
    poses = rng.uniform(-1, 1, (400, 6)) * [40, 40, 18, 6, 6, 20]
    rep = evaluate_constraints(classic, poses)
    for k in range(len(poses)):
        np.testing.assert_allclose(rep.margins[k], brute_margins(classic, poses[k]), atol=1e-9)
        ref_ok = is_feasible(classic.base_joints, classic.platform_joints, classic.home_z,
                             classic.stroke, classic.max_inclination, poses[k])
        assert rep.feasible[k] == ref_ok
    assert 50 < rep.feasible.sum() < 350  # the sample straddles the boundary
    np.testing.assert_array_equal(feasible(classic, poses), rep.feasible)


def test_binding_constraint_is_the_violated_one(classic):
    stroke_pose = np.array([0, 0, 30.0, 0, 0, 0])  # straight up past the stroke
    rep = evaluate_constraints(classic, stroke_pose)
    assert not rep.feasible[0]
    assert CONSTRAINTS[rep.binding_constraint[0]] == "stroke_high"
    assert "longer than its maximum length" in rep.describe(0)
    home = evaluate_constraints(classic, np.zeros(6))
    assert home.feasible[0] and home.describe(0).startswith("feasible")


def test_home_offset_moves_the_stroke_window(classic):
    offset = np.array([0, 0, 2.0, 0, 0, 0])
    g = classic.replace(home_offset=offset)
    rep0 = evaluate_constraints(classic, np.zeros(6))
    rep1 = evaluate_constraints(g, np.zeros(6))
    np.testing.assert_allclose(rep1.margins[0, 2, 0] - rep0.margins[0, 2, 0], -2.0)
    np.testing.assert_allclose(rep1.margins[0, 2, 1] - rep0.margins[0, 2, 1], 2.0)


def test_platform_axes_move_with_the_platform(classic):
    # platform axes given in the platform frame (+z) are rotated with it; at home nothing changes
    g = classic.replace(platform_axes=np.tile([0, 0, 1.0], (6, 1)))
    np.testing.assert_allclose(evaluate_constraints(g, np.zeros(6)).margins,
                               evaluate_constraints(classic, np.zeros(6)).margins)
    tilted = np.array([0, 0, 0, 10.0, 0, 0])
    a = evaluate_constraints(g, tilted).platform_inclination
    b = evaluate_constraints(classic, tilted).platform_inclination
    assert np.abs(a - b).max() > 1.0
