"""IK, Jacobian, FK and conditioning against independent references and each other."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from reference_model import legs as ref_legs

from hexview.constraints import feasible
from hexview.kinematics import (
    angles_from_rotation,
    condition_number,
    forward_kinematics,
    jacobian,
    leg_lengths,
    leg_vectors,
    rotation_from_angles,
)

SPAN = np.array([40, 40, 20, 8, 8, 25.0])  # mm, deg: a box around home, mostly feasible

pose_strategy = st.lists(st.floats(-1, 1, allow_nan=False), min_size=6, max_size=6).map(
    lambda v: np.array(v) * SPAN
)


@given(pose=pose_strategy)
@settings(max_examples=200, deadline=None)
def test_ik_matches_reference(classic, pose):
    ref = np.linalg.norm(ref_legs(classic.base_joints, classic.platform_joints,
                                  classic.home_z, pose), axis=1)
    np.testing.assert_allclose(leg_lengths(classic, pose), ref, rtol=0, atol=1e-10)
    np.testing.assert_allclose(
        leg_vectors(classic, pose),
        ref_legs(classic.base_joints, classic.platform_joints, classic.home_z, pose),
        atol=1e-10,
    )


@given(pose=pose_strategy)
@settings(max_examples=200, deadline=None)
def test_ik_fk_round_trip(classic, pose):
    if not feasible(classic, pose):
        return  # the round trip is promised for feasible poses
    fk = forward_kinematics(classic, leg_lengths(classic, pose))
    assert fk.converged and fk.same_branch
    assert fk.residual <= 1e-9
    np.testing.assert_allclose(fk.poses[:3], pose[:3], atol=1e-9)  # mm
    np.testing.assert_allclose(fk.poses[3:], pose[3:], atol=1e-9)  # deg


def test_fk_batch_round_trip_and_flags(classic):
    rng = np.random.default_rng(7)
    poses = rng.uniform(-1, 1, (5000, 6)) * SPAN
    poses = poses[feasible(classic, poses)]
    fk = forward_kinematics(classic, leg_lengths(classic, poses))
    assert fk.all_converged
    assert np.abs(fk.poses - poses).max() < 1e-9
    assert fk.iterations.max() <= 8
    # shapes follow the input's leading shape
    fk2 = forward_kinematics(classic, leg_lengths(classic, poses[:6].reshape(2, 3, 6)))
    assert fk2.poses.shape == (2, 3, 6) and fk2.converged.shape == (2, 3)


def test_fk_reports_failure_instead_of_a_wrong_answer(classic):
    # leg lengths no platform pose can have: one leg far longer than the others
    lengths = np.tile(classic.home_lengths, (3, 1))
    lengths[0, 0] += 400.0
    lengths[1] = 1.0  # all legs 1 mm: no assembly near home
    fk = forward_kinematics(classic, lengths, max_iter=25)
    assert not fk.converged[0] and not fk.converged[1]
    assert fk.converged[2]  # the home lengths still solve
    assert np.all(fk.residual[:2] > 1e-3)


def test_fk_seeded_from_previous_pose(classic):
    path = np.zeros((50, 6))
    path[:, 0] = np.linspace(0, 30, 50)
    path[:, 5] = np.linspace(0, 20, 50)
    lengths = leg_lengths(classic, path)
    seeds = np.vstack([np.zeros(6), path[:-1]])
    fk = forward_kinematics(classic, lengths, seed=seeds)
    assert fk.all_converged and np.abs(fk.poses - path).max() < 1e-9
    assert fk.iterations[1:].max() <= forward_kinematics(classic, lengths).iterations[1:].max()


@given(pose=pose_strategy)
@settings(max_examples=60, deadline=None)
def test_jacobian_matches_finite_differences(classic, pose):
    jac = jacobian(classic, pose)
    h = 1e-5
    fd = np.stack(
        [(leg_lengths(classic, pose + h * e) - leg_lengths(classic, pose - h * e)) / (2 * h)
         for e in np.eye(6)], axis=-1)
    np.testing.assert_allclose(jac, fd, atol=2e-7)


def test_rotation_convention_is_zyx():
    r = rotation_from_angles(np.array([10.0, 0, 0]))
    np.testing.assert_allclose(r @ [0, 1, 0], [0, np.cos(np.radians(10)), np.sin(np.radians(10))])
    angles = np.array([[12.0, -7.0, 33.0], [-40, 20, -170]])
    rz, ry, rx = (rotation_from_angles(np.array(v)) for v in
                  ([0, 0, 33.0], [0, -7.0, 0], [12.0, 0, 0]))
    np.testing.assert_allclose(rotation_from_angles(angles[0]), rz @ ry @ rx, atol=1e-15)
    np.testing.assert_allclose(angles_from_rotation(rotation_from_angles(angles)), angles)


def test_condition_number(classic):
    home = condition_number(classic, np.zeros(6))
    assert 1.0 <= home < 20.0
    # a unit change (mm -> m) of the geometry must not change the homogeneous measure
    scaled = classic.replace(base_joints=classic.base_joints / 1000,
                             platform_joints=classic.platform_joints / 1000,
                             home_z=classic.home_z / 1000, stroke=classic.stroke / 1000)
    np.testing.assert_allclose(condition_number(scaled, np.zeros(6)), home, rtol=1e-9)
    # a degenerate platform (all joints at the centre) is singular
    flat = classic.replace(platform_joints=np.zeros((6, 3)))
    assert condition_number(flat, np.zeros(6)) > 1e12


def test_pivot_pose_conversion(classic):
    from hexview.kinematics import pivot_pose_from_pose, pose_from_pivot_pose

    pivot = np.array([10.0, -5.0, 60.0])  # a tool point 60 mm above the platform plane
    rng = np.random.default_rng(11)
    tool_poses = rng.uniform(-1, 1, (50, 6)) * [10, 10, 5, 5, 5, 10]
    poses = pose_from_pivot_pose(tool_poses, pivot)
    np.testing.assert_allclose(pivot_pose_from_pose(poses, pivot), tool_poses, atol=1e-12)
    # the tool point moves by exactly (x, y, z), whatever the rotation
    for q, tq in zip(poses, tool_poses, strict=True):
        r = rotation_from_angles(q[3:])
        tool_at = q[:3] + np.array([0, 0, classic.home_z]) + r @ pivot
        np.testing.assert_allclose(tool_at - (np.array([0, 0, classic.home_z]) + pivot),
                                   tq[:3], atol=1e-12)
    # a pure rotation about the pivot keeps the pivot fixed but moves the platform origin
    spin = pose_from_pivot_pose(np.array([0, 0, 0, 0, 0, 30.0]), pivot)
    assert np.linalg.norm(spin[:3]) > 1.0
