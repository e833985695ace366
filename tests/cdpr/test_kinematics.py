"""Kinematics: IK (simplified and pulley models), Jacobians, structure matrix, FK."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from cdpr.config import load_robot
from cdpr.kinematics import (
    ForwardKinematics,
    SimplifiedKinematics,
    cable_lengths,
    fk_initial_guess,
    forward_kinematics,
    jacobian,
    model_difference,
    platform_points_world,
    pose_jacobian,
    pulley_geometry,
    structure_matrix,
)
from cdpr.rotations import matrix_to_rpy, rpy_to_matrix

MICAROSI = load_robot("micarosi")
CAD = load_robot("micarosi_cad")
SIM = load_robot("thesis_sim")


def random_poses(robot, n, seed, max_angle_deg=20.0):
    rng = np.random.default_rng(seed)
    lo, hi = np.array(robot.workspace.min), np.array(robot.workspace.max)
    pos = rng.uniform(lo, hi, size=(n, 3))
    ang = np.radians(rng.uniform(-max_angle_deg, max_angle_deg, size=(n, 3)))
    return np.hstack([pos, ang])


def rotate_pose(pose, dw):
    """Pose after rotating the platform by the world-frame rotation vector ``dw``."""
    R = Rotation.from_rotvec(dw).as_matrix() @ rpy_to_matrix(pose[3:])
    return np.concatenate([pose[:3], matrix_to_rpy(R)])


def twist_jacobian_fd(pose, robot, model, h=1e-6):
    J = np.zeros((robot.m, 6))
    for k in range(3):
        d = np.zeros(6)
        d[k] = h
        J[:, k] = (cable_lengths(pose + d, robot, model) - cable_lengths(pose - d, robot, model)) / (2 * h)
    for k in range(3):
        dw = np.zeros(3)
        dw[k] = h
        lp = cable_lengths(rotate_pose(pose, dw), robot, model)
        lm = cable_lengths(rotate_pose(pose, -dw), robot, model)
        J[:, 3 + k] = (lp - lm) / (2 * h)
    return J


# --- inverse kinematics ------------------------------------------------------------------
def test_simplified_lengths_are_distances_anchor_to_platform_point():
    poses = random_poses(MICAROSI, 50, 1)
    B = platform_points_world(poses, MICAROSI)
    expect = np.linalg.norm(MICAROSI.a[None] - B, axis=-1)
    np.testing.assert_allclose(cable_lengths(poses, MICAROSI), expect, rtol=0, atol=1e-15)
    # platform points are rigidly attached: pairwise distances do not depend on the pose
    d0 = np.linalg.norm(MICAROSI.b[:, None] - MICAROSI.b[None], axis=-1)
    d = np.linalg.norm(B[:, :, None] - B[:, None, :], axis=-1)
    np.testing.assert_allclose(d, np.broadcast_to(d0, d.shape), atol=1e-14)


def test_vectorised_and_single_pose_agree():
    poses = random_poses(MICAROSI, 20, 2)
    fast = SimplifiedKinematics(MICAROSI)
    for model in ("simplified", "extended"):
        L = cable_lengths(poses, MICAROSI, model)
        J = jacobian(poses, MICAROSI, model)
        for k, p in enumerate(poses):
            np.testing.assert_allclose(cable_lengths(p, MICAROSI, model), L[k], atol=1e-15)
            np.testing.assert_allclose(jacobian(p, MICAROSI, model), J[k], atol=1e-14)
    for p in poses:
        l, J = fast.lengths_jacobian(p)
        np.testing.assert_allclose(fast.lengths(p), cable_lengths(p, MICAROSI), atol=1e-14)
        np.testing.assert_allclose(l, cable_lengths(p, MICAROSI), atol=1e-14)
        np.testing.assert_allclose(J, jacobian(p, MICAROSI), atol=1e-14)
        lx, Jx = fast.lengths_pose_jacobian(p)
        np.testing.assert_allclose(Jx, pose_jacobian(p, MICAROSI), atol=1e-13)


def test_pulley_geometry_is_consistent():
    """C_i lies on the pulley circle, C_i B_i is tangent there, and l_f = |C_i B_i|."""
    poses = random_poses(CAD, 100, 3)
    g = pulley_geometry(poses, CAD)
    B = platform_points_world(poses, CAD)
    np.testing.assert_allclose(np.linalg.norm(g.contact_point - B, axis=-1), g.free_length, atol=1e-12)
    # centre of the swivelled pulley: a + r_C e_p, e_p = horizontal direction of B - a
    v = B - CAD.a[None]
    z = CAD.pulley_axes[None]
    perp = v - np.sum(v * z, axis=-1, keepdims=True) * z
    ep = perp / np.linalg.norm(perp, axis=-1, keepdims=True)
    M = CAD.a[None] + CAD.pulley_radii[None, :, None] * ep
    rc = np.broadcast_to(CAD.pulley_radii[None, :], g.free_length.shape)
    np.testing.assert_allclose(np.linalg.norm(g.contact_point - M, axis=-1), rc, atol=1e-12)
    radial = g.contact_point - M
    np.testing.assert_allclose(np.sum(radial * (B - g.contact_point), axis=-1), 0.0, atol=1e-12)
    # the anchor a_i (where the cable enters along the axis) is on the circle too
    np.testing.assert_allclose(np.linalg.norm(CAD.a[None] - M, axis=-1), rc, atol=1e-12)
    # the cable path over the pulley is never shorter than the straight line
    assert np.all(g.length >= cable_lengths(poses, CAD) - 1e-15)
    assert np.all((g.wrap_angle >= 0) & (g.wrap_angle <= np.pi))


def test_wrap_angle_matches_thesis_2_4_where_it_applies():
    poses = random_poses(CAD, 200, 4)
    g = pulley_geometry(poses, CAD)
    B = platform_points_world(poses, CAD)
    v = B - CAD.a[None]
    z = CAD.pulley_axes[None]
    bz = np.sum(v * z, axis=-1)
    bxy = np.linalg.norm(v - bz[..., None] * z, axis=-1)
    rc = CAD.pulley_radii[None, :]
    d = np.sqrt((bxy - rc) ** 2 + bz**2)  # (2.2)
    lf = np.sqrt(d**2 - rc**2)  # (2.3)
    beta = np.arccos(lf / d) + np.arccos(bz / d)  # (2.4)
    ok = bxy >= rc
    assert ok.mean() > 0.99
    np.testing.assert_allclose(g.free_length, lf, atol=1e-12)
    np.testing.assert_allclose(g.wrap_angle[ok], beta[ok], atol=1e-9)
    np.testing.assert_allclose(g.length, lf + beta * rc, atol=1e-9)  # (2.5)


def test_extended_model_tends_to_simplified_as_pulley_radius_vanishes():
    poses = random_poses(CAD, 100, 5)
    l = cable_lengths(poses, CAD)
    J = jacobian(poses, CAD)
    diffs, jdiffs = [], []
    for rc in (1e-2, 1e-3, 1e-4, 1e-5):
        r = CAD.with_pulley_radius(rc)
        diffs.append(np.abs(cable_lengths(poses, r, "extended") - l).max())
        jdiffs.append(np.abs(jacobian(poses, r, "extended") - J).max())
    diffs, jdiffs = np.array(diffs), np.array(jdiffs)
    # the difference is O(r_C): it shrinks tenfold with the radius
    np.testing.assert_allclose(diffs[1:] / diffs[:-1], 0.1, rtol=0.05)
    assert diffs[-1] < 1e-5 * np.pi and jdiffs[-1] < 1e-4
    assert np.all(np.diff(jdiffs) < 0)
    r0 = CAD.with_pulley_radius(0.0)
    np.testing.assert_allclose(cable_lengths(poses, r0, "extended"), l, atol=1e-14)
    np.testing.assert_allclose(jacobian(poses, r0, "extended"), J, atol=1e-13)


def test_model_difference_reproduces_section_4_2_2_magnitudes():
    """l - l_ext is negative (the pulley path is longer) and of millimetre size."""
    poses = random_poses(CAD, 200, 6, max_angle_deg=0)
    d = model_difference(poses, CAD)
    assert np.all(d <= 1e-15)
    assert 0.5e-3 < np.abs(d).max(axis=1).min() and np.abs(d).max() < 1e-2


# --- Jacobians ---------------------------------------------------------------------------
@pytest.mark.parametrize("model", ["simplified", "extended"])
@pytest.mark.parametrize("robot", [MICAROSI, CAD, SIM], ids=lambda r: r.name)
def test_jacobian_matches_central_finite_differences(model, robot):
    for pose in random_poses(robot, 25, 7):
        J = jacobian(pose, robot, model)
        np.testing.assert_allclose(J, twist_jacobian_fd(pose, robot, model), rtol=0, atol=1e-6)
        Jx = pose_jacobian(pose, robot, model)
        fd = np.zeros_like(Jx)
        for k in range(6):
            d = np.zeros(6)
            d[k] = 1e-6
            fd[:, k] = (cable_lengths(pose + d, robot, model) - cable_lengths(pose - d, robot, model)) / 2e-6
        np.testing.assert_allclose(Jx, fd, rtol=0, atol=1e-6)


@pytest.mark.parametrize("model", ["simplified", "extended"])
def test_structure_matrix_gives_the_wrench_of_the_cable_forces(model):
    """A f = -J^T f equals the sum of cable forces and their moments about the platform origin."""
    rng = np.random.default_rng(8)
    for pose in random_poses(CAD, 30, 8):
        f = rng.uniform(CAD.tension.min, CAD.tension.max, CAD.m)
        B = platform_points_world(pose, CAD)
        if model == "extended":
            towards = pulley_geometry(pose, CAD).contact_point
        else:
            towards = CAD.a
        u = (towards - B) / np.linalg.norm(towards - B, axis=1, keepdims=True)
        F = (f[:, None] * u).sum(axis=0)
        Mo = np.cross(B - pose[:3], f[:, None] * u).sum(axis=0)
        A = structure_matrix(pose, CAD, model)
        np.testing.assert_allclose(A @ f, np.concatenate([F, Mo]), rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(-jacobian(pose, CAD, model).T @ f, A @ f, atol=1e-12)


def test_virtual_work_of_the_structure_matrix():
    """Power of the cable wrench equals minus the sum of tension times reeling speed."""
    rng = np.random.default_rng(9)
    for pose in random_poses(MICAROSI, 20, 9):
        twist = rng.normal(size=6)
        f = rng.uniform(5, 100, MICAROSI.m)
        J = jacobian(pose, MICAROSI)
        ldot = J @ twist
        assert np.isclose((structure_matrix(pose, MICAROSI) @ f) @ twist, -f @ ldot, rtol=1e-12)


# --- forward kinematics ------------------------------------------------------------------
def test_fk_of_ik_is_identity_for_1000_random_poses_cold_start():
    poses = random_poses(MICAROSI, 1000, 10)
    L = cable_lengths(poses, MICAROSI)
    fk = ForwardKinematics(MICAROSI)
    worst = 0.0
    for pose, l in zip(poses, L, strict=True):
        fk.reset()
        res = fk.solve(l)
        assert res.converged, res
        worst = max(worst, np.abs(res.pose - pose).max())
    assert worst < 1e-9


def test_fk_warm_started_along_a_trajectory_is_exact():
    t = np.arange(2000) * 1e-3
    poses = np.column_stack(
        [0.2 * np.sin(3 * t), 0.15 * np.cos(2 * t), 0.85 + 0.2 * np.sin(t), 0.15 * np.sin(2.5 * t),
         0.1 * np.cos(3.5 * t), 0.25 * np.sin(1.5 * t)]
    )  # fmt: skip
    L = cable_lengths(poses, MICAROSI)
    fk = ForwardKinematics(MICAROSI)
    reasons = set()
    for pose, l in zip(poses, L, strict=True):
        res = fk.solve(l)
        assert res.converged
        assert np.abs(res.pose - pose).max() < 1e-9
        reasons.add(res.reason)
    assert "contraction" in reasons  # the chord path was exercised


@pytest.mark.parametrize("robot", [CAD, SIM], ids=lambda r: r.name)
def test_fk_extended_model_and_other_robots(robot):
    for model in ("simplified", "extended"):
        fk = ForwardKinematics(robot, model)
        for pose in random_poses(robot, 20, 11):
            fk.reset()
            res = fk.solve(cable_lengths(pose, robot, model))
            assert res.converged and np.abs(res.pose - pose).max() < 1e-9


def test_fk_reports_non_convergence_on_inconsistent_lengths():
    pose = np.array([0.1, -0.05, 0.8, 0.05, 0.02, -0.1])
    l = cable_lengths(pose, MICAROSI)
    fk = ForwardKinematics(MICAROSI)
    assert fk.solve(l).converged
    before = fk.last.copy()
    bad = l.copy()
    bad[3] += 0.05
    res = fk.solve(bad)
    assert not res.converged
    assert res.residual > 1e-3
    np.testing.assert_array_equal(fk.last, before)  # the warm start is not moved
    # impossible lengths (platform cannot reach every anchor this close) from a cold start
    res = forward_kinematics(np.full(MICAROSI.m, 0.05), MICAROSI)
    assert not res.converged and res.residual > 0.01


def test_fk_with_noisy_lengths_is_least_squares():
    rng = np.random.default_rng(12)
    pose = np.array([0.0, 0.1, 0.9, 0.0, 0.1, 0.2])
    l = cable_lengths(pose, MICAROSI) + rng.normal(0, 1e-5, MICAROSI.m)
    res = forward_kinematics(l, MICAROSI)
    assert res.converged and res.residual < 2e-5
    # at a least-squares minimum the gradient J^T Phi vanishes
    Jx = pose_jacobian(res.pose, MICAROSI)
    np.testing.assert_allclose(Jx.T @ res.residuals, 0.0, atol=1e-12)
    assert np.abs(res.pose - pose).max() < 1e-3


def test_fk_initial_guess_is_the_centre_of_the_box_2_16():
    pose = np.array([0.1, -0.1, 0.9, 0, 0, 0])
    l = cable_lengths(pose, MICAROSI)
    g = fk_initial_guess(l, MICAROSI)
    reach = l + np.linalg.norm(MICAROSI.b, axis=1)
    low = np.max(MICAROSI.a - reach[:, None], axis=0)
    high = np.min(MICAROSI.a + reach[:, None], axis=0)
    np.testing.assert_allclose(g[:3], (low + high) / 2)
    assert np.all(g[3:] == 0)
    assert np.all(low <= pose[:3]) and np.all(pose[:3] <= high)


def test_fk_rejects_bad_input():
    fk = ForwardKinematics(MICAROSI)
    with pytest.raises(ValueError, match=r"shape \(8,\)"):
        fk.solve(np.ones(7))
    with pytest.raises(ValueError, match="finite and > 0"):
        fk.solve(np.full(8, np.nan))
    with pytest.raises(ValueError, match="finite and > 0"):
        fk.solve(-np.ones(8))
    with pytest.raises(ValueError, match="x0"):
        fk.solve(np.ones(8), x0=[0, 0, 1])
    with pytest.raises(ValueError, match="model"):
        cable_lengths(np.zeros(6), MICAROSI, "bogus")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="pose"):
        cable_lengths(np.zeros(5), MICAROSI)


def test_warm_started_fk_at_rest_keeps_its_jacobian() -> None:
    """At rest every solve stops on a tiny first step: the kept pseudo-inverse must not be
    rebuilt each time (it was, once per cycle, when a refresh marked the contraction unknown)."""
    robot = load_robot("micarosi")
    fk = ForwardKinematics(robot)
    pose = np.array([0.05, -0.1, 0.85, 0.01, -0.02, 0.03])
    lengths = cable_lengths(pose, robot)
    calls = []
    orig = fk._refresh
    fk._refresh = lambda x, J=None: (calls.append(1), orig(x, J))[1]  # type: ignore[method-assign]
    for _ in range(50):
        res = fk.solve(lengths)
        assert res.converged
    assert len(calls) <= 2, len(calls)
    np.testing.assert_allclose(res.pose, pose, atol=1e-10)
