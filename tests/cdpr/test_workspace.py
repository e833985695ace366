"""Wrench-feasible workspace: hyperplane shifting against linear programming, the mesh."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from scipy.optimize import linprog

from cdpr.config import load_robot
from cdpr.kinematics import structure_matrix
from cdpr.workspace import (
    CapacityMarginCheck,
    WrenchSet,
    capacity_margin,
    gravity_wrench_set,
    mesh_volume,
    pose_margins,
    surface_mesh,
    workspace_grid,
    write_obj,
)

ROBOT = load_robot("micarosi")
FMIN, FMAX = ROBOT.tension.min, ROBOT.tension.max


def lp_slack(A, w, fmin, fmax):
    """Largest t with A f = w and fmin + t <= f <= fmax - t (> 0: strictly feasible)."""
    m = A.shape[1]
    c = np.zeros(m + 1)
    c[-1] = -1.0
    A_eq = np.hstack([A, np.zeros((6, 1))])
    A_ub = np.vstack([np.hstack([-np.eye(m), np.ones((m, 1))]), np.hstack([np.eye(m), np.ones((m, 1))])])
    b_ub = np.concatenate([-np.full(m, fmin), np.full(m, fmax)])
    res = linprog(c, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=w, bounds=[(None, None)] * (m + 1), method="highs")
    if res.status == 2:  # infeasible even with t unbounded below: w outside the span
        return -np.inf
    assert res.status == 0, res.message
    return -res.fun


def random_poses(n, seed, angle=0.35):
    rng = np.random.default_rng(seed)
    lo, hi = np.array(ROBOT.workspace.min) - 0.15, np.array(ROBOT.workspace.max) + 0.15
    return np.hstack([rng.uniform(lo, hi, (n, 3)), rng.uniform(-angle, angle, (n, 3))])


def test_margin_sign_agrees_with_linprog_on_2000_poses():
    poses = random_poses(2000, 0)
    A = structure_matrix(poses, ROBOT)
    W = np.stack([gravity_wrench_set(ROBOT, p[3:], margin=np.zeros(6)).vertices for p in poses])
    margin = capacity_margin(A, W, FMIN, FMAX)
    inside = outside = 0
    for k in range(len(poses)):
        if abs(margin[k]) < 1e-6:
            continue
        t = lp_slack(A[k], W[k, 0], FMIN, FMAX)
        assert (t > 0) == (margin[k] > 0), (k, margin[k], t)
        inside += margin[k] > 0
        outside += margin[k] < 0
    assert inside > 200 and outside > 200  # both answers are exercised


def test_prepared_margin_check_equals_capacity_margin_and_rejects_bad_sets():
    """The supervisor's per-cycle check is the same margin, pose by pose."""
    wset = gravity_wrench_set(ROBOT)
    check = CapacityMarginCheck(wset, ROBOT.m, FMIN, FMAX)
    poses = random_poses(300, 3)
    A = structure_matrix(poses, ROBOT)
    ref = capacity_margin(A, wset, FMIN, FMAX)
    got = np.array([check(A[k]) for k in range(len(poses))])
    np.testing.assert_array_equal(got, ref)
    assert (ref > 0).any() and (ref < 0).any()
    with pytest.raises(ValueError, match="finite"):
        CapacityMarginCheck(np.full((4, 6), np.nan), ROBOT.m, FMIN, FMAX)
    with pytest.raises(ValueError, match="f_min < f_max"):
        CapacityMarginCheck(wset, ROBOT.m, 10.0, 5.0)


def test_box_of_wrenches_agrees_with_linprog_vertex_by_vertex():
    poses = random_poses(40, 1, angle=0.2)
    A = structure_matrix(poses, ROBOT)
    for k, pose in enumerate(poses):
        ws = gravity_wrench_set(ROBOT, pose[3:])
        assert ws.vertices.shape == (64, 6)
        mg = capacity_margin(A[k], ws, FMIN, FMAX)
        if abs(mg) < 1e-6:
            continue
        lp_ok = all(lp_slack(A[k], w, FMIN, FMAX) > 0 for w in ws.vertices)
        assert lp_ok == (mg > 0)


def test_zonotope_of_the_identity_is_the_tension_box():
    """With A = I the available set is the box [f_min, f_max]^6: margins are exact distances."""
    A = np.eye(6)
    mid = np.full(6, 0.5 * (FMIN + FMAX))
    assert np.isclose(capacity_margin(A, mid[None], FMIN, FMAX), 0.5 * (FMAX - FMIN))
    w = mid.copy()
    w[2] = FMAX + 3.0
    assert np.isclose(capacity_margin(A, w[None], FMIN, FMAX), -3.0)
    w[2] = FMIN + 1.0
    assert np.isclose(capacity_margin(A, w[None], FMIN, FMAX), 1.0)
    # a box of wrenches: the margin is set by its worst corner
    ws = WrenchSet.box(mid, [10.0, 0, 0, 0, 0, 0])
    assert np.isclose(capacity_margin(A, ws, FMIN, FMAX), 0.5 * (FMAX - FMIN) - 10.0)


def test_margin_is_zero_on_the_boundary_and_continuous():
    """Along a line from a feasible to an infeasible pose the margin changes sign where
    linear programming does, and it changes smoothly (bounded slope)."""
    a = np.array([0.0, 0.0, 0.85, 0, 0, 0])
    b = np.array([0.9, 0.0, 0.85, 0, 0, 0])
    s = np.linspace(0, 1, 401)
    line = a + s[:, None] * (b - a)
    mg = pose_margins(line, ROBOT)
    assert mg[0] > 0 > mg[-1] and np.all(np.isfinite(mg))
    # continuity on the feasible side and across the boundary: refining the sampling
    # fourfold shrinks the largest jump fourfold (a Lipschitz function, no step)
    near = s <= s[np.nonzero(mg < -1.0)[0][0]]
    s4 = np.linspace(0, s[near][-1], 4 * near.sum() - 3)
    mg4 = pose_margins(a + s4[:, None] * (b - a), ROBOT)
    jump, jump4 = np.abs(np.diff(mg[near])).max(), np.abs(np.diff(mg4)).max()
    assert jump4 < 0.3 * jump
    k = int(np.nonzero(np.diff(np.sign(mg)))[0][0])
    lo, hi = line[k], line[k + 1]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if pose_margins(mid[None], ROBOT)[0] > 0:
            lo = mid
        else:
            hi = mid
    x0 = 0.5 * (lo + hi)
    A = structure_matrix(x0, ROBOT)
    ws = gravity_wrench_set(ROBOT)
    d = np.array([1e-4, 0, 0, 0, 0, 0])
    inner = all(lp_slack(structure_matrix(x0 - d, ROBOT), w, FMIN, FMAX) > 0 for w in ws.vertices)
    outer = all(lp_slack(structure_matrix(x0 + d, ROBOT), w, FMIN, FMAX) > 0 for w in ws.vertices)
    assert inner and not outer
    assert abs(capacity_margin(A, ws, FMIN, FMAX)) < 1e-6


def test_the_circle_of_4_33_lies_in_the_workspace():
    t = np.linspace(0.0, 2 * np.pi / 0.5, 400)
    wt = 0.5 * t - np.pi / 2
    circle = np.column_stack(
        [
            0.15 + 0.15 * np.cos(wt),
            -0.145 + 0.15 + 0.15 * np.sin(wt),
            np.full_like(t, 0.85),
            np.zeros((len(t), 3)),
        ]
    )
    assert pose_margins(circle, ROBOT).min() > 0


def test_orientation_range_only_shrinks_the_workspace():
    fixed = workspace_grid(ROBOT, 8)
    ranged = workspace_grid(ROBOT, 8, orientation_range=np.radians([5, 5, 5]))
    assert np.all(ranged.margin <= fixed.margin + 1e-12)
    assert 0 < ranged.feasible_fraction < fixed.feasible_fraction < 1
    assert ranged.poses == 8**3 * 27


def test_surface_mesh_volume_of_a_sphere(tmp_path):
    ax = np.linspace(-1, 1, 41)
    X, Y, Z = np.meshgrid(ax, ax, ax, indexing="ij")
    field = 0.7 - np.sqrt(X**2 + Y**2 + Z**2)
    v, f = surface_mesh(field, (ax, ax, ax))
    assert np.isclose(mesh_volume(v, f), 4 / 3 * np.pi * 0.7**3, rtol=0.02)
    assert np.allclose(np.linalg.norm(v, axis=1), 0.7, atol=0.01)
    path = tmp_path / "s.obj"
    write_obj(str(path), v, f)
    lines = path.read_text().splitlines()
    assert sum(line.startswith("v ") for line in lines) == len(v)
    assert sum(line.startswith("f ") for line in lines) == len(f)
    # a sphere cut by the box closes at the box faces: the volume is the box's
    full = surface_mesh(np.ones_like(field), (ax, ax, ax))
    assert np.isclose(mesh_volume(*full), 8.0, rtol=0.05)


def test_bad_input_is_rejected():
    with pytest.raises(ValueError, match="m >= 6"):
        capacity_margin(np.ones((6, 4)), np.zeros((1, 6)), 1, 2)
    with pytest.raises(ValueError, match=r"shape \(K, 6\)"):
        WrenchSet(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="f_min < f_max"):
        capacity_margin(np.eye(6), np.zeros((1, 6)), 2, 1)
    with pytest.raises(ValueError, match="finite"):
        capacity_margin(np.full((6, 8), np.nan), np.zeros((1, 6)), 1, 2)
    with pytest.raises(ValueError, match="grid size"):
        workspace_grid(ROBOT, 1)


def test_cdpr_workspace_command(tmp_path):
    out = subprocess.run(
        [sys.executable, "-m", "server.cli", "workspace", "--robot", "micarosi", "--grid", "10",
         "--json", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    d = json.loads(out.stdout.strip().splitlines()[-1])
    for key in ("volume_m3", "feasible_fraction", "poses", "seconds"):
        assert key in d
    assert d["poses"] == 1000 and 0 < d["feasible_fraction"] < 1 and d["volume_m3"] > 0
    assert (tmp_path / "workspace.obj").exists() and (tmp_path / "workspace.png").exists()
    bad = subprocess.run(
        [sys.executable, "-m", "server.cli", "workspace", "--robot", "crs_cable"],
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2 and "needs >= 6 cables" in bad.stderr
