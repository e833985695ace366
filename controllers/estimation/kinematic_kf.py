"""First stage of the dual estimator: a Kalman filter on the kinematic model driven by the
biased IMU and corrected by the forward kinematics of the encoders, thesis §3.4.1,
(3.44)--(3.55).

**State** (3.49), extended by the error of the held accelerometer sample::

    s = [r (3), nu (3), r_dot (3), nu_dot (3), b_a (3), b_g (3), e_a (3)]     (21)

position of the platform origin (m, ``K_W``), roll-pitch-yaw angles (rad), their rates
(m/s, rad/s -- Euler rates, the ``z2`` of (3.21)), the IMU bias ``[b_a, b_g]`` of the
accelerometer (m/s^2) and the gyroscope (rad/s) in the platform frame ``K_P``, and
``e_a`` (m/s^2, ``K_P``), the noise of the accelerometer sample being held (below).

**Prediction** (3.44), (3.46)--(3.47), (3.50).  The accelerometer measures the specific
force ``u = R^T (r_ddot + g e_z) + b_a + n_a`` in ``K_P``; the world acceleration that
drives the translational rows is ``a_w = R(nu) (u - b_a - e_a) - g e_z``.  At ``nu = 0``
and without gravity this is exactly (3.46)--(3.47) (``r_dot^+ = r_dot + T (u - b)``,
the "second row incorporates the bias", footnote 8); with orientation the specific force
is rotated into ``K_W`` and gravity removed, and the matrices are linearised at the
estimate ((2.79): ``d a_w / d nu`` couples an orientation error to the acceleration, the
familiar ``g * tilt`` term).  The position row uses the exact zero-order-hold
discretisation (2.81)--(2.82) (the ``T^2 / 2`` input term that (3.46)--(3.47) drop).

The thesis's state lists six *acceleration* biases and feeds the IMU in as six
accelerations.  A gyroscope measures the angular *rate*: the rotational rows are a
constant-rate model (white angular acceleration of spectral density ``q_alpha``), and the
gyro sample is a correction ``omega_m = E_nu(nu) nu_dot + b_g + n_g`` ((2.8) maps Euler
rates to body rates), so ``b_g`` is a rate bias.

**Multi-rate.**  The filter predicts at the control rate with the latest accelerometer
sample held (zero-order hold).  The noise of a held sample acts for every step of the
hold, so it is carried as the state ``e_a``: constant while the sample is held, reset to
zero mean with the accelerometer covariance when a new sample arrives.  Each sensor
corrects only when a new sample of it arrives (thesis below (3.62), iii).  The IMU noise
is correlated between accelerometer and gyroscope (§2.3.2): the gyro noise is written as
``Sigma_ga Sigma_aa^-1 e_a + n_perp``, so the correlation with the held sample is exact.

**Correction** (3.51)--(3.55) in the Joseph form (3.55), :func:`joseph_update`.  The
thesis corrects with the pose of the forward kinematics; its covariance is that of the
encoder noise mapped through the pseudo-inverse of the kinematic Jacobian
(:mod:`controllers.estimation.estimator`).

Deviation: (3.44) starts each prediction from the UKF's pose and velocity
(``x_{k-1|k-1,12}``).  Feeding the UKF's estimate back re-uses the encoder and IMU
samples both filters have already used and makes both covariances overconfident, so
this filter keeps its own pose and velocity; it is re-seeded from the UKF only when it
(re)starts, e.g. after an IMU dropout.
"""

from __future__ import annotations

import math

import numba
import numpy as np
import numpy.typing as npt

from cdpr.types import FloatArray

__all__ = ["N_KF", "KinematicKF", "joseph_update"]

N_KF = 21
_R, _NU, _V, _NUD, _BA, _BG, _EA = (slice(3 * i, 3 * i + 3) for i in range(7))
_H_POSE = np.hstack([np.eye(6), np.zeros((6, N_KF - 6))])


@numba.njit(cache=True)
def _chol(S: FloatArray) -> tuple[FloatArray, bool]:
    """Lower Cholesky factor of a symmetric matrix, and whether it is positive definite.

    Hand-written (as :func:`_cho_solve`) rather than ``np.linalg``: the matrices are
    small, and numba compiles loops in a fraction of the time of its LAPACK wrappers.
    """
    k = S.shape[0]
    L = np.zeros((k, k))
    for j in range(k):
        d = S[j, j]
        for q in range(j):
            d -= L[j, q] * L[j, q]
        if not d > 0.0:
            return L, False
        d = math.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, k):
            v = S[i, j]
            for q in range(j):
                v -= L[i, q] * L[j, q]
            L[i, j] = v / d
    return L, True


@numba.njit(cache=True)
def _cho_solve(L: FloatArray, B: FloatArray) -> FloatArray:
    """``S^{-1} B`` for ``S = L L^T`` and ``B`` (k, r)."""
    k, r = B.shape
    X = np.empty((k, r))
    for c in range(r):
        for i in range(k):
            v = B[i, c]
            for q in range(i):
                v -= L[i, q] * X[q, c]
            X[i, c] = v / L[i, i]
        for i in range(k - 1, -1, -1):
            v = X[i, c]
            for q in range(i + 1, k):
                v -= L[q, i] * X[q, c]
            X[i, c] = v / L[i, i]
    return X


@numba.njit(cache=True)
def _joseph(
    x: FloatArray, P: FloatArray, H: FloatArray, y: FloatArray, R: FloatArray, gate: float
) -> tuple[FloatArray, FloatArray, float, int]:
    """Compiled :func:`joseph_update`; the last value is 0 (done), 1 (gated) or 2 (S not SPD)."""
    PHt = P @ H.T
    S = H @ PHt + R
    L, ok = _chol(0.5 * (S + S.T))
    if not ok:
        return x, P, math.inf, 2
    Siy = _cho_solve(L, y.reshape((-1, 1))).ravel()  # contiguous, for the BLAS dot
    nis = float(y @ Siy)
    if not nis <= gate:
        return x, P, nis, 1
    Kt = _cho_solve(L, np.ascontiguousarray(PHt.T))  # K^T = S^-1 H P
    K = np.ascontiguousarray(Kt.T)
    xn = x + K @ y
    IKH = np.eye(P.shape[0]) - K @ H
    Pn = IKH @ P @ IKH.T + K @ R @ Kt
    return xn, 0.5 * (Pn + Pn.T), nis, 0


def joseph_update(
    x: FloatArray, P: FloatArray, H: FloatArray, innovation: FloatArray, R: FloatArray, gate: float = math.inf
) -> tuple[FloatArray, FloatArray, float] | None:
    """Kalman correction (3.51)--(3.54) with the Joseph-form covariance (3.55).

    .. math::

        S = R + H P H^T,\\quad K = P H^T S^{-1},\\quad x^+ = x + K \\tilde y,\\quad
        P^+ = (I - K H) P (I - K H)^T + K R K^T

    ``innovation`` is ``z - h(x)`` (the caller wraps angles).  Returns ``(x, P, nis)``
    with the normalised innovation squared ``y^T S^{-1} y``; when ``nis > gate`` the
    returned state and covariance are the inputs (the measurement is rejected).  Returns
    ``None`` when ``S`` is not positive definite.  The Joseph form keeps ``P`` symmetric
    positive semi-definite for any gain, which the short form (2.75) does not in floating
    point.
    """
    xn, Pn, nis, code = _joseph(
        np.ascontiguousarray(x, dtype=float), np.ascontiguousarray(P, dtype=float),
        np.ascontiguousarray(H, dtype=float), np.ascontiguousarray(innovation, dtype=float),
        np.ascontiguousarray(R, dtype=float), float(gate),
    )  # fmt: skip
    if code == 2:
        return None
    return xn, Pn, nis


@numba.njit(cache=True)
def _predict(
    x: FloatArray, P: FloatArray, acc: FloatArray, h: float, g: float, qa: FloatArray, qal: FloatArray,
    qb: FloatArray,
) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """Compiled prediction of :meth:`KinematicKF.predict` (see there)."""
    cf, sf = math.cos(x[3]), math.sin(x[3])
    ct, st = math.cos(x[4]), math.sin(x[4])
    cp, sp = math.cos(x[5]), math.sin(x[5])
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf
    R[1, 0], R[1, 1], R[1, 2] = sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf
    R[2, 0], R[2, 1], R[2, 2] = -st, ct * sf, ct * cf
    dR = np.empty((3, 3, 3))  # d R / d (phi, theta, psi)
    dR[0, 0, 0], dR[0, 0, 1], dR[0, 0, 2] = 0.0, cp * st * cf + sp * sf, -cp * st * sf + sp * cf
    dR[0, 1, 0], dR[0, 1, 1], dR[0, 1, 2] = 0.0, sp * st * cf - cp * sf, -sp * st * sf - cp * cf
    dR[0, 2, 0], dR[0, 2, 1], dR[0, 2, 2] = 0.0, ct * cf, -ct * sf
    dR[1, 0, 0], dR[1, 0, 1], dR[1, 0, 2] = -cp * st, cp * ct * sf, cp * ct * cf
    dR[1, 1, 0], dR[1, 1, 1], dR[1, 1, 2] = -sp * st, sp * ct * sf, sp * ct * cf
    dR[1, 2, 0], dR[1, 2, 1], dR[1, 2, 2] = -ct, -st * sf, -st * cf
    for j in range(3):
        dR[2, 0, j] = -R[1, j]
        dR[2, 1, j] = R[0, j]
        dR[2, 2, j] = 0.0
    s = np.empty(3)
    for i in range(3):
        s[i] = acc[i] - x[12 + i] - x[18 + i]
    a_w = R @ s
    a_w[2] -= g
    h2 = 0.5 * h * h
    xn = x.copy()
    F = np.eye(21)
    for i in range(3):
        xn[i] += h * x[6 + i] + h2 * a_w[i]
        xn[6 + i] += h * a_w[i]
        xn[3 + i] += h * x[9 + i]
        F[i, 6 + i] = h
        F[3 + i, 9 + i] = h
        for k in range(3):
            G = dR[k, i, 0] * s[0] + dR[k, i, 1] * s[1] + dR[k, i, 2] * s[2]  # d a_w,i / d nu_k
            F[i, 3 + k] = h2 * G
            F[6 + i, 3 + k] = h * G
            F[i, 12 + k] = F[i, 18 + k] = -h2 * R[i, k]
            F[6 + i, 12 + k] = F[6 + i, 18 + k] = -h * R[i, k]
    Pn = F @ P @ F.T
    q3, q2 = h**3 / 3.0, h**2 / 2.0
    for i in range(3):
        Pn[i, i] += q3 * qa[i]
        Pn[i, 6 + i] += q2 * qa[i]
        Pn[6 + i, i] += q2 * qa[i]
        Pn[6 + i, 6 + i] += h * qa[i]
        Pn[3 + i, 3 + i] += q3 * qal[i]
        Pn[3 + i, 9 + i] += q2 * qal[i]
        Pn[9 + i, 3 + i] += q2 * qal[i]
        Pn[9 + i, 9 + i] += h * qal[i]
    for i in range(6):
        Pn[12 + i, 12 + i] += h * qb[i]
    return xn, 0.5 * (Pn + Pn.T)


def _vec(name: str, v: npt.ArrayLike, n: int) -> FloatArray:
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{name}: must be {n} finite values >= 0, got {np.asarray(v).tolist()}")
    return a


class KinematicKF:
    """The Kalman filter of (3.44)--(3.55) on the state ``s`` (21) of the module docstring.

    Parameters
    ----------
    g : gravitational acceleration along ``-z`` of ``K_W``, m/s^2
    accel_psd : (3,) spectral density of the unmodelled linear acceleration (m^2/s^3):
        what the held accelerometer sample misses while the acceleration changes
    angular_psd : (3,) spectral density of the angular acceleration of the constant-rate
        rotational model, rad^2/s^3
    bias_psd : (6,) random-walk densities of ``[b_a, b_g]``, (m/s^2)^2/s and (rad/s)^2/s

    Attributes
    ----------
    x : (21,) state; P : (21, 21) covariance
    """

    def __init__(
        self,
        g: float,
        accel_psd: npt.ArrayLike = 0.05,
        angular_psd: npt.ArrayLike = 0.01,
        bias_psd: npt.ArrayLike = 1e-6,
    ) -> None:
        self.g = float(g)
        self.q_a = _vec("accel_psd", accel_psd, 3)
        self.q_al = _vec("angular_psd", angular_psd, 3)
        self.q_b = _vec("bias_psd", bias_psd, 6)
        self.x = np.zeros(N_KF)
        self.P = np.eye(N_KF)
        self._imu_cov: FloatArray | None = None
        self._H_gyro = np.zeros((3, N_KF))
        self._R_gyro = np.eye(3)

    @property
    def bias(self) -> FloatArray:
        """``[b_a, b_g]`` (6,): accelerometer (m/s^2) and gyro (rad/s) bias, ``K_P``."""
        return self.x[12:18].copy()

    @property
    def bias_cov(self) -> FloatArray:
        """Covariance (6, 6) of :attr:`bias`."""
        return self.P[12:18, 12:18].copy()

    def reset(
        self,
        pose: FloatArray,
        rate: FloatArray,
        P_pose_rate: FloatArray,
        bias: FloatArray,
        P_bias: FloatArray,
        accel_cov: FloatArray,
    ) -> None:
        """Start at ``pose`` (6,), Euler ``rate`` (6,) with covariance (12, 12), bias (6,)
        with covariance (6, 6), and a fresh accelerometer sample of covariance (3, 3)."""
        self.x = np.zeros(N_KF)
        self.x[:6], self.x[6:12], self.x[12:18] = pose, rate, bias
        self.P = np.zeros((N_KF, N_KF))
        self.P[:12, :12] = P_pose_rate
        self.P[12:18, 12:18] = P_bias
        self.P[18:, 18:] = accel_cov

    def predict(self, accel: FloatArray, h: float) -> None:
        """Prediction (3.44), (3.50) over ``h`` s with the held accelerometer sample (3,), m/s^2."""
        self.x, self.P = _predict(
            self.x,
            self.P,
            np.ascontiguousarray(accel, dtype=float),
            float(h),
            self.g,
            self.q_a,
            self.q_al,
            self.q_b,
        )

    def new_accel_sample(self, accel_cov: FloatArray) -> None:
        """A new accelerometer sample replaces the held one: ``e_a`` restarts (mean 0, cov (3, 3))."""
        self.x[18:] = 0.0
        self.P[18:, :] = 0.0
        self.P[:, 18:] = 0.0
        self.P[18:, 18:] = accel_cov

    def update_gyro(self, omega: FloatArray, imu_cov: FloatArray) -> float:
        """Correction with a gyro sample ``omega`` (3,) rad/s, ``K_P``; ``imu_cov`` (6, 6) is the
        covariance of the whole IMU sample ``[accelerometer, gyro]``.  Call after
        :meth:`new_accel_sample` of the same sample.  Returns the NIS (inf if rejected)."""
        x = self.x
        if self._imu_cov is not imu_cov:  # the split of the IMU noise, once per covariance
            S_aa, S_ga, S_gg = imu_cov[:3, :3], imu_cov[3:, :3], imu_cov[3:, 3:]
            Kga = np.linalg.solve(S_aa, S_ga.T).T  # Sigma_ga Sigma_aa^-1
            Rp = S_gg - Kga @ S_ga.T
            self._H_gyro = np.zeros((3, N_KF))
            self._H_gyro[:, 15:18] = np.eye(3)
            self._H_gyro[:, 18:21] = Kga
            self._R_gyro = 0.5 * (Rp + Rp.T)
            self._imu_cov = imu_cov
        cf, sf = math.cos(x[3]), math.sin(x[3])
        ct, st = math.cos(x[4]), math.sin(x[4])
        H = self._H_gyro
        H[0, 9], H[0, 10], H[0, 11] = 1.0, 0.0, -st  # E_nu of (2.8)
        H[1, 9], H[1, 10], H[1, 11] = 0.0, cf, sf * ct
        H[2, 9], H[2, 10], H[2, 11] = 0.0, -sf, cf * ct
        res = joseph_update(x, self.P, H, omega - H @ x, self._R_gyro)
        if res is None:
            return math.inf
        self.x, self.P, nis = res
        return nis

    def update_pose(self, pose: FloatArray, R: FloatArray, gate: float = math.inf) -> tuple[bool, float]:
        """Correction (3.51)--(3.55) with the forward-kinematics pose (6,) of covariance (6, 6)."""
        innov = pose - self.x[:6]
        innov[3:] = (innov[3:] + math.pi) % (2 * math.pi) - math.pi
        res = joseph_update(self.x, self.P, _H_POSE, innov, R, gate)
        if res is None:
            return False, math.inf
        x, P, nis = res
        if nis > gate:
            return False, nis
        x[3:6] = (x[3:6] + math.pi) % (2 * math.pi) - math.pi
        self.x, self.P = x, P
        return True, nis
