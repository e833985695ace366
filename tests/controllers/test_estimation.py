"""The filters of the dual estimator (thesis §3.4) on their own: unscented transform, Joseph
form, the discretised platform model (3.59)--(3.62), and Monte-Carlo consistency (NEES)
against truths drawn from each filter's own model with multi-rate, held, correlated samples."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from cdpr.config import load_robot
from cdpr.dynamics import PlatformParams, forward_dynamics, platform_rhs
from cdpr.rotations import euler_rates_to_body_rates, rpy_to_matrix
from controllers.estimation import (
    KinematicKF,
    PlatformModel,
    PlatformUKF,
    UnscentedWeights,
    joseph_update,
    white_acceleration_q,
)

ROBOT = load_robot("thesis_sim")
H = 0.01  # control period of the thesis's simulation, s
MODEL = PlatformModel(ROBOT.a, ROBOT.b, ROBOT.platform, ROBOT.gravity)
HOLD = np.array([0.0, 0.0, 5.0, 0.0, 0.0, 0.0])


def _hold_tensions(pose=HOLD):
    A = MODEL.structure_matrix(pose)
    w = np.r_[0.0, 0.0, ROBOT.platform.mass * ROBOT.gravity, 0.0, 0.0, 0.0]
    f0 = np.full(ROBOT.m, 200.0)
    return f0 + np.linalg.lstsq(A, w - A @ f0, rcond=None)[0]


def _corr_cov(std, rho):
    std = np.asarray(std, dtype=float)
    C = (1 - rho) * np.eye(len(std)) + rho
    return std[:, None] * C * std[None, :]


# --- unscented transform and Joseph form ---------------------------------------------------
def test_scaled_weights_follow_wan_van_der_merwe():
    w = UnscentedWeights.scaled(4, alpha=0.5, beta=2.0, kappa=1.0)
    lam = 0.25 * 5 - 4
    assert w.wm[0] == pytest.approx(lam / (4 + lam))
    assert w.wc[0] == pytest.approx(lam / (4 + lam) + 1 - 0.25 + 2)
    assert np.allclose(w.wm[1:], 1 / (2 * (4 + lam)))
    assert w.wm.sum() == pytest.approx(1.0)
    assert w.scale == pytest.approx(math.sqrt(4 + lam))
    with pytest.raises(ValueError):
        UnscentedWeights.scaled(4, alpha=0.0)


def test_unscented_transform_is_exact_for_a_linear_map():
    rng = np.random.default_rng(1)
    n = 5
    A = rng.normal(size=(3, n))
    L = rng.normal(size=(n, n))
    P = L @ L.T + np.eye(n)
    x = rng.normal(size=n)
    w = UnscentedWeights.scaled(n)
    S = np.linalg.cholesky(P) * w.scale
    X = np.vstack([x, x + S.T, x - S.T])
    Y = X @ A.T
    m = w.wm @ Y
    d = Y - m
    assert np.allclose(m, A @ x)
    assert np.allclose((d.T * w.wc) @ d, A @ P @ A.T)


def test_joseph_update_matches_the_optimal_update_and_stays_symmetric():
    rng = np.random.default_rng(2)
    L = rng.normal(size=(6, 6))
    P = L @ L.T + 0.1 * np.eye(6)
    Hm = rng.normal(size=(2, 6))
    R = np.diag([0.3, 0.2])
    x, y = rng.normal(size=6), rng.normal(size=2)
    xn, Pn, nis = joseph_update(x, P, Hm, y, R)
    S = Hm @ P @ Hm.T + R
    K = P @ Hm.T @ np.linalg.inv(S)
    assert np.allclose(xn, x + K @ y)
    assert np.allclose(Pn, P - K @ S @ K.T)
    assert np.array_equal(Pn, Pn.T)
    assert nis == pytest.approx(y @ np.linalg.solve(S, y))
    # gated: state untouched; a singular S: None
    xg, Pg, nisg = joseph_update(x, P, Hm, 1e3 * y, R, gate=10.0)
    assert nisg > 10.0 and xg is x and Pg is P
    assert joseph_update(x, np.zeros((6, 6)), Hm, y, np.zeros((2, 2))) is None


# --- the platform model ------------------------------------------------------------------
def test_discretised_model_matches_rk4_of_the_nominal_dynamics():
    """(3.56) with A_d, B_d of (3.59)-(3.62) against RK4 of (3.18), CoM off the origin."""
    rob = ROBOT.replace(platform={"mass": 40.0, "inertia": [40.0, 30.0, 50.0], "com": [0.02, -0.01, 0.05]})
    mdl = PlatformModel(rob.a, rob.b, rob.platform, rob.gravity)
    P = PlatformParams.from_robot(rob)
    x = np.r_[0.1, 0.2, 5.0, 0.1, -0.05, 0.2, 0.1, -0.1, 0.2, 0.3, -0.2, 0.1]
    f = np.linspace(100.0, 300.0, 8)
    u = mdl.structure_matrix(x[:6]) @ f

    def rk4(xx, h):
        k1 = platform_rhs(0, xx, u, P)
        k2 = platform_rhs(0, xx + h / 2 * k1, u, P)
        k3 = platform_rhs(0, xx + h / 2 * k2, u, P)
        k4 = platform_rhs(0, xx + h * k3, u, P)
        return xx + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    # the cable wrench is frozen over the step in both; what remains is O(h^2) of the
    # frozen coefficients (Euler-angle map, Coriolis matrix): 1e-5 at 10 ms, 1e-7 at 1 ms
    assert np.abs(mdl.propagate(x, f, H) - rk4(x, H)).max() < 3e-5
    assert np.abs(mdl.propagate(x, f, 1e-3) - rk4(x, 1e-3)).max() < 3e-7
    acc = forward_dynamics(x[3:6], x[6:], u, rob.platform, rob.gravity)
    assert np.allclose(mdl.twist_dot(x, f), acc)
    Rm = rpy_to_matrix(x[3:6])
    imu = mdl.imu(x, f)
    assert np.allclose(imu[:3], Rm.T @ (acc[:3] + [0, 0, rob.gravity]))
    assert np.allclose(imu[3:], Rm.T @ x[9:12])


# --- Monte-Carlo consistency -------------------------------------------------------------
def _anees_check(nees: np.ndarray, n: int) -> tuple[float, float]:
    """Fraction of time steps whose run-average NEES lies in the two-sided 95 % chi-square
    interval for ``runs * n`` degrees of freedom, and the time-mean of the average NEES / n."""
    runs = nees.shape[0]
    lo, hi = chi2.ppf([0.025, 0.975], runs * n) / runs
    avg = nees.mean(axis=0)
    return float(np.mean((avg >= lo) & (avg <= hi))), float(avg.mean() / n)


def _nees(e: np.ndarray, P: np.ndarray) -> float:
    return float(e @ np.linalg.solve(P, e))


def test_ukf_nees_is_consistent_with_the_state_dimension():
    """Truth: the UKF's own process model with white noise Q; forces 20 Hz held, IMU 10 Hz
    (correlated noise), poses 20 Hz.  The NEES of the 12 platform states averages to 12."""
    rng = np.random.default_rng(7)
    runs, steps = 30, 300
    # small model noise, so that the held force samples dominate the prediction error
    psd = np.array([1e-4, 1e-4, 1e-4, 2e-5, 2e-5, 2e-5])
    Q12 = white_acceleration_q(psd, H)
    Q = np.zeros((18, 18))
    Q[:12, :12] = Q12
    cQ = np.linalg.cholesky(Q12)
    f_cov = _corr_cov(np.full(8, 2.0), 0.2)
    imu_cov = _corr_cov([0.1, 0.1, 0.1, 0.01, 0.01, 0.01], 0.1)
    R_pose = np.diag([1e-3, 1e-3, 1e-3, 3e-3, 3e-3, 3e-3]) ** 2
    cf, ci, cp = (np.linalg.cholesky(c) for c in (f_cov, imu_cov, R_pose))
    P0 = np.diag([2e-3] * 3 + [4e-3] * 3 + [0.02] * 3 + [0.01] * 3) ** 2
    f_hold = _hold_tensions()
    nees = np.zeros((runs, steps))
    for r in range(runs):
        x = np.r_[HOLD, np.zeros(6)]
        ukf = PlatformUKF(MODEL)
        ukf.reset(x + np.linalg.cholesky(P0) @ rng.standard_normal(12), P0, np.eye(6))
        f_true = f_hold.copy()
        f_meas = f_true + cf @ rng.standard_normal(8)
        ukf.new_force_sample(MODEL.wrench_covariance(ukf.x[:6], f_cov))
        for k in range(steps):
            # truth over the step with the true (held) tensions, then its samples
            x = MODEL.propagate(x, f_true, H) + cQ @ rng.standard_normal(12)
            ukf.predict(f_meas, H, Q)
            if (k + 1) % 5 == 0:  # 20 Hz: a new tension (piecewise constant) and its sample
                f_true = f_hold + 30.0 * np.sin(0.7 * (k + 1) * H + np.arange(8))
                f_meas = f_true + cf @ rng.standard_normal(8)
                ukf.new_force_sample(MODEL.wrench_covariance(ukf.x[:6], f_cov))
            if (k + 1) % 10 == 0:  # 10 Hz IMU
                y = MODEL.imu(x, f_true) + ci @ rng.standard_normal(6)
                ukf.update_imu(y, imu_cov, f_meas)
            if (k + 1) % 5 == 0:
                ukf.update_pose(x[:6] + cp @ rng.standard_normal(6), R_pose)
            e = ukf.x[:12] - x
            e[3:6] = (e[3:6] + np.pi) % (2 * np.pi) - np.pi
            nees[r, k] = _nees(e, ukf.P[:12, :12])
    frac, ratio = _anees_check(nees[:, 20:], 12)
    assert 0.9 < ratio < 1.1, ratio
    assert frac > 0.8, frac


def test_kinematic_kf_nees_is_consistent_with_the_state_dimension():
    """Truth: stage 1's kinematic model -- specific force constant in K_P over each 10 Hz
    IMU hold, white accelerations, constant IMU bias; correlated accelerometer/gyro noise;
    FK poses at 20 Hz.  The NEES of all 21 states (incl. the held-sample error) averages to 21."""
    rng = np.random.default_rng(11)
    runs, steps = 30, 400
    g = ROBOT.gravity
    qa, qal = np.full(3, 5e-3), np.full(3, 1e-3)
    imu_cov = _corr_cov([0.1, 0.1, 0.1, 0.01, 0.01, 0.01], 0.2)
    ci = np.linalg.cholesky(imu_cov)
    R_pose = np.diag([2e-3] * 3 + [5e-3] * 3) ** 2
    cp = np.linalg.cholesky(R_pose)
    bias = np.array([0.5, -0.5, 1.0, 0.0, 0.0, 0.0])
    Qw = np.array([[H**3 / 3, H**2 / 2], [H**2 / 2, H]])
    cq = np.linalg.cholesky(Qw)
    P0 = np.diag([2e-3] * 3 + [5e-3] * 3 + [0.02] * 3 + [0.01] * 3)
    Pb0 = np.diag([1.0] * 3 + [0.05] * 3) ** 2
    nees = np.zeros((runs, steps))
    for r in range(runs):
        # true state: r, nu, r_dot, nu_dot; specific force s (K_P) of the current hold
        pose = HOLD.copy()
        rate = np.zeros(6)
        kf = KinematicKF(g, qa, qal, 0.0)
        pose0 = pose + np.diag(P0)[:6] * rng.standard_normal(6)  # P0: standard deviations
        rate0 = rate + np.diag(P0)[6:] * rng.standard_normal(6)
        b0 = bias + np.sqrt(np.diag(Pb0)) * rng.standard_normal(6)
        kf.reset(pose0, rate0, P0**2, b0, Pb0, imu_cov[:3, :3])
        s = rpy_to_matrix(pose[3:]).T @ np.array([0, 0, g]) + 0.3 * rng.standard_normal(3)
        n_imu = ci @ rng.standard_normal(6)
        kf.update_gyro(euler_rates_to_body_rates(pose[3:]) @ rate[3:] + bias[3:] + n_imu[3:], imu_cov)
        u = s + bias[:3] + n_imu[:3]
        for k in range(steps):
            a_w = rpy_to_matrix(pose[3:]) @ s - np.array([0, 0, g])
            kf.predict(u, H)
            for i in range(3):  # truth: white accelerations on top of the held specific force
                wr, wn = cq @ rng.standard_normal(2), cq @ rng.standard_normal(2)
                pose[i] += H * rate[i] + H**2 / 2 * a_w[i] + math.sqrt(qa[i]) * wr[0]
                rate[i] += H * a_w[i] + math.sqrt(qa[i]) * wr[1]
                pose[3 + i] += H * rate[3 + i] + math.sqrt(qal[i]) * wn[0]
                rate[3 + i] += math.sqrt(qal[i]) * wn[1]
            if (k + 1) % 10 == 0:  # 10 Hz: a new hold, its correlated IMU sample
                s = rpy_to_matrix(pose[3:]).T @ np.array([0, 0, g]) + 0.3 * rng.standard_normal(3)
                n_imu = ci @ rng.standard_normal(6)
                u = s + bias[:3] + n_imu[:3]
                kf.new_accel_sample(imu_cov[:3, :3])
                kf.update_gyro(euler_rates_to_body_rates(pose[3:]) @ rate[3:] + bias[3:] + n_imu[3:], imu_cov)
            if (k + 1) % 5 == 0:
                kf.update_pose(pose + cp @ rng.standard_normal(6), R_pose)
            truth = np.concatenate([pose, rate, bias, n_imu[:3]])
            e = kf.x - truth
            e[3:6] = (e[3:6] + np.pi) % (2 * np.pi) - np.pi
            nees[r, k] = _nees(e, kf.P)
    frac, ratio = _anees_check(nees[:, 20:], 21)
    assert 0.9 < ratio < 1.1, ratio
    assert frac > 0.8, frac
