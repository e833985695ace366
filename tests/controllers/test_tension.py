"""Closed-form tension distribution (3.16)."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr.config import load_robot
from cdpr.kinematics import structure_matrix
from controllers.tension import Reference, closed_form

ROBOT = load_robot("micarosi")


def hover_wrench(robot):
    return np.array([0.0, 0.0, robot.platform.mass * robot.gravity, 0.0, 0.0, 0.0])


@pytest.mark.parametrize("ref", list(Reference))
def test_closed_form_produces_the_wrench_nearest_the_reference(ref):
    rng = np.random.default_rng(0)
    for _ in range(50):
        pose = np.concatenate([rng.uniform(-0.2, 0.2, 2), [rng.uniform(0.6, 1.1)], rng.uniform(-0.1, 0.1, 3)])
        A = structure_matrix(pose, ROBOT)
        w = hover_wrench(ROBOT) + rng.normal(0, 2, 6)
        res = closed_form(A, w, ROBOT.tension.min, ROBOT.tension.max, ref)
        np.testing.assert_allclose(A @ res.tensions, w, atol=1e-9)
        assert res.residual < 1e-9
        # the correction lies in the row space of A: it is orthogonal to the null space
        fm = {"lower": 5.0, "mean": 77.5, "upper": 150.0}[ref.value]
        N = np.linalg.svd(A)[2][6:]
        np.testing.assert_allclose(N @ (res.tensions - fm), 0.0, atol=1e-9)
        assert res.feasible == bool(
            np.all(res.tensions >= 5.0 - 1e-9) and np.all(res.tensions <= 150.0 + 1e-9)
        )


def test_infeasible_names_the_violated_cable():
    A = structure_matrix(np.array([0.0, 0.0, 0.85, 0, 0, 0]), ROBOT)
    w = np.array([0.0, 0.0, 5000.0, 0, 0, 0])  # far beyond what 8 x 150 N can lift
    res = closed_form(A, w, 5.0, 150.0)
    assert not res.feasible
    assert res.violation > 0
    k = res.violated_cable
    assert k is not None and (res.tensions[k] > 150.0 or res.tensions[k] < 5.0)
    assert np.isclose(max(res.tensions.max() - 150.0, 5.0 - res.tensions.min()), res.violation)


def test_bad_input_is_rejected():
    A = np.zeros((6, 8))
    with pytest.raises(ValueError, match="wrench"):
        closed_form(A, np.zeros(5), 1, 2)
    with pytest.raises(ValueError, match="f_min"):
        closed_form(A, np.zeros(6), 2, 1)
    with pytest.raises(ValueError, match="finite"):
        closed_form(A, np.full(6, np.nan), 1, 2)
    with pytest.raises(ValueError, match=r"shape \(6, m\)"):
        closed_form(np.zeros((5, 8)), np.zeros(6), 1, 2)


# --- the optimal and improved distributions against linear programming -------------------
from scipy.optimize import linprog  # noqa: E402

from controllers.tension import distribute, improved_closed_form, min_norm  # noqa: E402


def _lp_feasible(A, w, lo, hi):
    res = linprog(np.zeros(A.shape[1]), A_eq=A, b_eq=w, bounds=[(lo, hi)] * A.shape[1], method="highs")
    return res.status == 0


def _random_cases(n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        pose = np.concatenate(
            [rng.uniform(-0.45, 0.45, 2), [rng.uniform(0.4, 1.3)], rng.uniform(-0.3, 0.3, 3)]
        )
        A = structure_matrix(pose, ROBOT)
        w = hover_wrench(ROBOT) + rng.normal(0, 15, 6) * np.array([1, 1, 1, 0.2, 0.2, 0.2])
        yield A, w


def test_min_norm_is_feasible_exactly_when_linprog_is_on_1000_cases():
    lo, hi = ROBOT.tension.min, ROBOT.tension.max
    n_feas = n_infeas = 0
    for A, w in _random_cases(1000, 7):
        res = min_norm(A, w, lo, hi)
        lp = _lp_feasible(A, w, lo, hi)
        from cdpr.workspace import capacity_margin

        if abs(capacity_margin(A, w[None], lo, hi)) < 1e-6:
            continue  # the numerical band at the boundary
        assert res.feasible == lp
        if lp:
            n_feas += 1
            np.testing.assert_allclose(A @ res.tensions, w, rtol=1e-9, atol=1e-9 * np.abs(w).max())
            assert np.all(res.tensions >= lo - 1e-7) and np.all(res.tensions <= hi + 1e-7)
            # optimal: no feasible LP solution has a smaller 2-norm (check against a QP by SLSQP)
        else:
            n_infeas += 1
            assert res.violated_cable is not None
    assert n_feas > 300 and n_infeas > 50


def test_min_norm_is_the_smallest_feasible_solution():
    """Compared with a general-purpose constrained solver (trust-constr) on the same QP."""
    from scipy.optimize import Bounds, LinearConstraint, minimize

    lo, hi = ROBOT.tension.min, ROBOT.tension.max
    checked = 0
    for A, w in _random_cases(40, 8):
        res = min_norm(A, w, lo, hi)
        if not res.feasible:
            continue
        ref = minimize(lambda f: f @ f, res.tensions + 1.0, jac=lambda f: 2 * f, hess=lambda f: 2 * np.eye(8),
                       constraints=[LinearConstraint(A, w, w)], bounds=Bounds(lo, hi), method="trust-constr",
                       options={"gtol": 1e-12, "xtol": 1e-12, "maxiter": 2000})  # fmt: skip
        assert res.tensions @ res.tensions <= ref.fun * (1 + 1e-6) + 1e-6
        checked += 1
    assert checked > 20


def test_improved_closed_form_stays_feasible_where_the_closed_form_leaves_the_bounds():
    lo, hi = ROBOT.tension.min, ROBOT.tension.max
    rescued = 0
    for A, w in _random_cases(400, 9):
        cf = closed_form(A, w, lo, hi)
        icf = improved_closed_form(A, w, lo, hi)
        np.testing.assert_allclose(A @ icf.tensions, w, atol=1e-8)
        if icf.feasible:
            assert np.all(icf.tensions >= lo - 1e-9) and np.all(icf.tensions <= hi + 1e-9)
            assert _lp_feasible(A, w, lo, hi)
            rescued += not cf.feasible
        if cf.feasible:
            assert icf.feasible
    assert rescued > 5  # the improvement matters


def test_min_norm_is_continuous_along_a_smooth_trajectory():
    t = np.linspace(0, 4, 801)
    poses = np.column_stack([0.2 * np.sin(t), 0.15 * np.cos(1.3 * t), 0.85 + 0.1 * np.sin(0.7 * t),
                             0.1 * np.sin(t), 0.05 * np.cos(t), 0.2 * np.sin(0.5 * t)])  # fmt: skip
    A = structure_matrix(poses, ROBOT)
    W = np.tile(hover_wrench(ROBOT), (len(t), 1))
    F = np.array([r.tensions for r in distribute(A, W, 5.0, 150.0)])
    assert all(r.feasible for r in distribute(A[::50], W[::50], 5.0, 150.0))
    jumps = np.abs(np.diff(F, axis=0)).max(axis=1)
    # halving the step halves the largest jump: Lipschitz, no switching discontinuity
    F2 = np.array([r.tensions for r in distribute(A[::2], W[::2], 5.0, 150.0)])
    assert np.abs(np.diff(F2, axis=0)).max() < 2.5 * jumps.max()
    assert jumps.max() < 1.0  # N per 5 ms of this motion


def test_real_time_distributor_matches_the_improved_closed_form():
    from controllers.tension import RealTimeDistributor

    rt = RealTimeDistributor(ROBOT.tension.min, ROBOT.tension.max)
    for A, w in _random_cases(200, 10):
        ref = improved_closed_form(A, w, ROBOT.tension.min, ROBOT.tension.max)
        f, ok = rt(A, w)
        assert ok == ref.feasible
        np.testing.assert_allclose(f, ref.tensions, atol=1e-6)
        np.testing.assert_allclose(A @ f, w, atol=1e-8)
    A, w = next(iter(_random_cases(1, 11)))
    for bad in (np.full(6, np.nan), np.r_[np.zeros(5), np.inf]):  # never inside the limits
        f, ok = rt(A, bad)
        assert not ok and np.isnan(f).all()
    with pytest.raises(ValueError, match="f_min < f_max"):
        RealTimeDistributor(10.0, 5.0)
