"""Second stage of the dual estimator: an unscented Kalman filter on the platform dynamics,
thesis §3.4.2, (3.56)--(3.62), with the unscented transform of §2.5.

**Process model** (3.56) with the discretisation (3.59)--(3.62).  The state is
``xbar = [r, nu, r_dot, omega]`` (12): position of the platform frame origin (m, ``K_W``),
roll-pitch-yaw angles (rad), its velocity (m/s, ``K_W``) and the angular velocity (rad/s,
``K_W``) -- the state of (3.18).  Written as ``xbar_dot = A_c(xbar) xbar + B_c(xbar) w``
with the frozen-coefficient matrices

.. math::

    A_c = \\begin{bmatrix} 0 & T(\\nu) \\\\ 0 & D \\end{bmatrix},\\quad
    D = -M^{-1} C(x, \\dot x),\\qquad
    B_c = \\begin{bmatrix} 0 \\\\ M^{-1} \\end{bmatrix},\\qquad
    w = A(x) f + g_w(x) + e_w,

``T = blkdiag(I_3, E_w^{-1}(nu))`` (3.20), ``M`` and ``C`` the mass and Coriolis matrices
of :mod:`cdpr.dynamics` ((2.29)--(2.31) corrected there), ``A(x) f`` the cable wrench of
the measured tensions ``f`` (N) through the structure matrix (2.22) evaluated at each
sigma point, ``g_w`` the gravity wrench and ``e_w`` the error of the held force sample
(below).  ``A_d = sum_{j<=4} (A_c h)^j / j!`` and
``B_d = sum_{j=1}^{4} A_c^{j-1} h^j / j! B_c`` (``n_a = 4``).

Corrections to the thesis:

* (3.59) is printed ``I + A_c + A_c^2 h^2/2! + ...``: the linear term is ``A_c h``.
* (3.61) puts ``I`` in the upper right block; for a state with Euler angles the pose rate
  is ``T(nu)`` times the twist (3.18), which is what is used.
* (3.62) prints ``-M^{-1}``: with the cable wrench ``u = -J^T t`` on the right of (3.17)
  the input enters with ``+M^{-1}``.  (3.61)--(3.62) also omit gravity; the nominal model
  (3.17) has it, and it is part of ``w`` here.
* The block structure gives the series in closed form with 6x6 products only:
  ``A_c^j = [[0, T D^{j-1}], [0, D^j]]``.

**Held force sample.**  Cable forces arrive at the sensor rate (e.g. 20 Hz) and are held
between samples, so the noise of one sample acts for several filter steps: it is not
white at the filter rate.  The filter therefore carries the error of the held sample as a
wrench state ``e_w`` (6, N and N m, ``K_W``): constant while a sample is held, reset to
zero mean with covariance ``A Sigma_f A^T`` (``Sigma_f`` the force covariance) when a new
sample arrives.  The full UKF state is ``[xbar, e_w]`` (18).  This is exact for the noise
of held samples; unmodelled effects (the forces changing between samples, model errors)
are white accelerations of spectral density ``q`` (:func:`white_acceleration_q`).

**Unscented transform.**  The thesis's weights (2.99)--(2.101) are misprinted (``gamma``
defined by itself); the scaled unscented transform of Wan & van der Merwe (2000) is used:
``lambda = alpha^2 (n + kappa) - n``, ``W_0^m = lambda / (n + lambda)``,
``W_0^c = W_0^m + 1 - alpha^2 + beta``, ``W_i = 1 / (2 (n + lambda))``, sigma points
``x +- columns of sqrt((n + lambda) P)`` (Cholesky), (2.83)--(2.85).  The default
``alpha = 1, beta = 2, kappa = 0`` makes every covariance weight positive, so the
predicted covariance (2.90) is positive definite by construction.  Angles are averaged as
differences to the central sigma point (wrapped to ``(-pi, pi]``).

The sigma-point work is compiled with numba: the filter must run in well under a
millisecond (see ``benchmarks/estimation.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from cdpr.dynamics import PlatformLike, _body_kernel
from cdpr.types import FloatArray
from controllers.estimation.kinematic_kf import _cho_solve, _chol, joseph_update

__all__ = [
    "N_PLATFORM",
    "N_UKF",
    "UnscentedWeights",
    "PlatformModel",
    "PlatformUKF",
    "white_acceleration_q",
]

N_PLATFORM = 12  # [r, nu, r_dot, omega]
N_UKF = 18  # platform state and the held-force wrench error e_w
_TWO_PI = 2.0 * math.pi
_H_POSE = np.hstack([np.eye(6), np.zeros((6, N_UKF - 6))])


def _wrap(a: FloatArray) -> FloatArray:
    return np.asarray((a + math.pi) % _TWO_PI - math.pi, dtype=float)


@dataclass(frozen=True)
class UnscentedWeights:
    """Weights of the scaled unscented transform (Wan & van der Merwe 2000).

    The thesis's (2.99)--(2.101) define ``gamma_UKF`` in terms of itself; the standard
    form is used: ``lambda = alpha^2 (n + kappa) - n``, ``W_0^m = lambda / (n + lambda)``,
    ``W_0^c = W_0^m + 1 - alpha^2 + beta``, ``W_i^m = W_i^c = 1 / (2 (n + lambda))``.

    Attributes
    ----------
    n : state dimension
    alpha, beta, kappa : spread, prior-knowledge and secondary scaling parameters
    wm, wc : (2n+1,) mean and covariance weights
    scale : ``sqrt(n + lambda)``, the factor of the Cholesky columns (2.84)
    """

    n: int
    alpha: float
    beta: float
    kappa: float
    wm: FloatArray
    wc: FloatArray
    scale: float

    @classmethod
    def scaled(cls, n: int, alpha: float = 1.0, beta: float = 2.0, kappa: float = 0.0) -> UnscentedWeights:
        """The weights for dimension ``n``; raises ``ValueError`` for ``n + lambda <= 0``."""
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        if not (math.isfinite(alpha) and 0.0 < alpha <= 1.0):
            raise ValueError(f"alpha must be in (0, 1], got {alpha}")
        if not (math.isfinite(beta) and math.isfinite(kappa) and kappa >= 0.0):
            raise ValueError(f"beta must be finite and kappa >= 0, got {beta}, {kappa}")
        lam = alpha**2 * (n + kappa) - n
        if n + lam <= 0.0:
            raise ValueError(f"n + lambda = {n + lam} must be > 0")
        wm = np.full(2 * n + 1, 1.0 / (2.0 * (n + lam)))
        wc = wm.copy()
        wm[0] = lam / (n + lam)
        wc[0] = wm[0] + 1.0 - alpha**2 + beta
        return cls(n, alpha, beta, kappa, wm, wc, math.sqrt(n + lam))


def white_acceleration_q(psd: npt.ArrayLike, h: float, rate_map: FloatArray | None = None) -> FloatArray:
    """Discrete covariance (12, 12) of a white acceleration acting on ``[pose, rate]`` for ``h`` s.

    Per coordinate, a continuous white acceleration of spectral density ``q`` integrated
    twice over ``h`` gives ``q [[h^3/3, h^2/2], [h^2/2, h]]`` on (position, velocity).
    ``psd`` (6,) in (m/s^2)^2/Hz = m^2/s^3 for the linear and rad^2/s^3 for the angular
    coordinates.  ``rate_map`` (3, 3), if given, maps the angular rate noise into the
    angle rows (``E_w^{-1}`` for a twist state with Euler angles); identity otherwise.
    """
    q = np.asarray(psd, dtype=float)
    if q.shape != (6,) or not (q.min() >= 0.0 and q.max() < math.inf):
        raise ValueError(f"psd must be 6 finite values >= 0, got {np.asarray(psd).tolist()}")
    G = np.eye(6)
    if rate_map is not None:
        G[3:, 3:] = rate_map
    return np.asarray(_white_q(q, float(h), G))


# ---------------------------------------------------------------------------------------
# compiled model
# ---------------------------------------------------------------------------------------
@numba.njit(cache=True)
def _rot_into(x: FloatArray, R: FloatArray) -> None:
    """``R_wp`` (2.1) of the angles ``x[3:6]``, written into ``R`` (3, 3)."""
    cf, sf = math.cos(x[3]), math.sin(x[3])
    ct, st = math.cos(x[4]), math.sin(x[4])
    cp, sp = math.cos(x[5]), math.sin(x[5])
    R[0, 0], R[0, 1], R[0, 2] = cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf
    R[1, 0], R[1, 1], R[1, 2] = sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf
    R[2, 0], R[2, 1], R[2, 2] = -st, ct * sf, ct * cf


@numba.njit(cache=True)
def _rot(x: FloatArray) -> FloatArray:
    R = np.empty((3, 3))
    _rot_into(x, R)
    return R


@numba.njit(cache=True)
def _chol6(M: FloatArray, L: FloatArray) -> None:
    """Cholesky factor of the SPD 6x6 ``M`` into the lower triangle of ``L`` (diagonal
    included); the first row's upper part and ``L[0, 0]`` then hold ``1 / L[i, i]``:
    ``L[0, i] = 1 / L[i, i]`` for ``i >= 1`` and ``L[0, 0]`` its own reciprocal after the
    factorisation (read by :func:`_solve6` only)."""
    d0 = 0.0
    for j in range(6):
        d = M[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        d = math.sqrt(d)
        L[j, j] = d
        inv = 1.0 / d
        for i in range(j + 1, 6):
            v = M[i, j]
            for k in range(j):
                v -= L[i, k] * L[j, k]
            L[i, j] = v * inv
        if j == 0:
            d0 = inv
        else:
            L[0, j] = inv
    L[0, 0] = d0


@numba.njit(cache=True)
def _solve6(L: FloatArray, V: FloatArray, i_in: int, i_out: int) -> None:
    """``V[i_out] = M^{-1} V[i_in]`` with ``M = L L^T`` (rows of the scratch ``V``; distinct).

    ``L``'s upper triangle holds the reciprocals of its diagonal (see :func:`_chol6`).
    """
    for i in range(6):
        v = V[i_in, i]
        for k in range(i):
            v -= L[i, k] * V[i_out, k]
        V[i_out, i] = v * L[0, i] if i > 0 else v * L[0, 0]
    for i in range(5, -1, -1):
        v = V[i_out, i]
        for k in range(i + 1, 6):
            v -= L[k, i] * V[i_out, k]
        V[i_out, i] = v * L[0, i] if i > 0 else v * L[0, 0]


@numba.njit(cache=True)
def _dmul(L: FloatArray, C: FloatArray, V: FloatArray, i_in: int, i_out: int) -> None:
    """``V[i_out] = D V[i_in] = -M^{-1} (C V[i_in])`` (row 11 of ``V`` is scratch).

    ``C`` has no entries in its first three columns (the Coriolis terms act on omega)."""
    v3, v4, v5 = V[i_in, 3], V[i_in, 4], V[i_in, 5]
    for i in range(6):
        V[11, i] = -(C[i, 3] * v3 + C[i, 4] * v4 + C[i, 5] * v5)
    _solve6(L, V, 11, i_out)


@numba.njit(cache=True)
def _new_work() -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Scratch arrays of the model kernels: R, H (3, 3), M, L, C (6, 6), V (12, 6), cw (3,)."""
    return (np.empty((3, 3)), np.empty((3, 3)), np.empty((6, 6)), np.empty((6, 6)), np.zeros((6, 6)),
            np.empty((12, 6)), np.empty(3))  # fmt: skip


@numba.njit(cache=True)
def _terms(
    x: FloatArray,
    f: FloatArray,
    ew: FloatArray,
    a: FloatArray,
    b: FloatArray,
    mass: float,
    Ic: FloatArray,
    com: FloatArray,
    g: float,
    R: FloatArray,
    H: FloatArray,
    M: FloatArray,
    L: FloatArray,
    C: FloatArray,
    V: FloatArray,
    cw: FloatArray,
) -> None:
    """At the state ``x``: ``R``, the inertia ``H`` about the origin, ``M`` and its Cholesky
    factor ``L``, the Coriolis matrix ``C``, the world CoM offset ``cw`` and the wrench
    ``w = A(x) f + g_w + e_w`` into ``V[10]`` (into the given arrays)."""
    w = V[10]
    _rot_into(x, R)
    for k in range(6):
        w[k] = ew[k]
    for i in range(a.shape[0]):
        rb0 = R[0, 0] * b[i, 0] + R[0, 1] * b[i, 1] + R[0, 2] * b[i, 2]
        rb1 = R[1, 0] * b[i, 0] + R[1, 1] * b[i, 1] + R[1, 2] * b[i, 2]
        rb2 = R[2, 0] * b[i, 0] + R[2, 1] * b[i, 1] + R[2, 2] * b[i, 2]
        v0, v1, v2 = a[i, 0] - x[0] - rb0, a[i, 1] - x[1] - rb1, a[i, 2] - x[2] - rb2
        inv = 1.0 / math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        u0, u1, u2 = v0 * inv, v1 * inv, v2 * inv  # unit vector towards the anchor
        fi = f[i]
        w[0] += fi * u0
        w[1] += fi * u1
        w[2] += fi * u2
        w[3] += fi * (rb1 * u2 - rb2 * u1)
        w[4] += fi * (rb2 * u0 - rb0 * u2)
        w[5] += fi * (rb0 * u1 - rb1 * u0)
    _body_kernel(R, mass, Ic, com, M, cw, H)
    mg = mass * g
    w[2] -= mg
    w[3] -= mg * cw[1]
    w[4] += mg * cw[0]
    om0, om1, om2 = x[9], x[10], x[11]
    # Coriolis matrix C = [[0, -m S(omega x c_w)], [0, S(omega) H]] (cdpr.dynamics.coriolis_matrix)
    oc0 = om1 * cw[2] - om2 * cw[1]
    oc1 = om2 * cw[0] - om0 * cw[2]
    oc2 = om0 * cw[1] - om1 * cw[0]
    C[0, 4], C[0, 5] = mass * oc2, -mass * oc1
    C[1, 3], C[1, 5] = -mass * oc2, mass * oc0
    C[2, 3], C[2, 4] = mass * oc1, -mass * oc0
    for j in range(3):
        C[3, 3 + j] = om1 * H[2, j] - om2 * H[1, j]
        C[4, 3 + j] = om2 * H[0, j] - om0 * H[2, j]
        C[5, 3 + j] = om0 * H[1, j] - om1 * H[0, j]
    _chol6(M, L)


@numba.njit(cache=True)
def _propagate_into(
    x: FloatArray,
    f: FloatArray,
    ew: FloatArray,
    h: float,
    a: FloatArray,
    b: FloatArray,
    mass: float,
    Ic: FloatArray,
    com: FloatArray,
    g: float,
    R: FloatArray,
    H: FloatArray,
    M: FloatArray,
    L: FloatArray,
    C: FloatArray,
    V: FloatArray,
    cw: FloatArray,
    out: FloatArray,
) -> None:
    """One step (3.56) with ``A_d``, ``B_d`` of (3.59)--(3.60), ``n_a = 4`` (module doc).

    With ``D = -M^{-1} C`` the series act on vectors, ``D v = -M^{-1} (C v)``::

        pose^+  = pose + T (phi1 twist + psi1 Bw),   twist^+ = phi0 twist + phi1 Bw
        phi0 = sum_{j=0}^{4} D^j h^j / j!,  phi1 = sum_{j=1}^{4} D^{j-1} h^j / j!,
        psi1 = sum_{j=2}^{4} D^{j-2} h^j / j!,  Bw = M^{-1} w
    """
    _terms(x, f, ew, a, b, mass, Ic, com, g, R, H, M, L, C, V, cw)
    # V rows: 0 twist, 1-4 D^j twist, 5 Bw, 6-8 D^j Bw, 9 pose increment, 10 w, 11 scratch
    for k in range(6):
        V[0, k] = x[6 + k]
    for j in range(4):
        _dmul(L, C, V, j, j + 1)
    _solve6(L, V, 10, 5)
    for j in range(3):
        _dmul(L, C, V, 5 + j, 6 + j)
    h2, h3, h4 = h * h / 2.0, h * h * h / 6.0, h * h * h * h / 24.0
    for k in range(6):
        V[9, k] = (
            h * V[0, k]
            + h2 * V[1, k]
            + h3 * V[2, k]
            + h4 * V[3, k]
            + h2 * V[5, k]
            + h3 * V[6, k]
            + h4 * V[7, k]
        )
        out[6 + k] = (V[0, k] + h * V[1, k] + h2 * V[2, k] + h3 * V[3, k] + h4 * V[4, k]) + (
            h * V[5, k] + h2 * V[6, k] + h3 * V[7, k] + h4 * V[8, k]
        )
    dp = V[9]
    # T = blkdiag(I, E_w^{-1}(nu)) of (3.20)
    ct, st = math.cos(x[4]), math.sin(x[4])
    cp, sp = math.cos(x[5]), math.sin(x[5])
    out[0], out[1], out[2] = x[0] + dp[0], x[1] + dp[1], x[2] + dp[2]
    e = (cp * dp[3] + sp * dp[4]) / ct
    out[3] = x[3] + e
    out[4] = x[4] - sp * dp[3] + cp * dp[4]
    out[5] = x[5] + e * st + dp[5]


@numba.njit(cache=True)
def _imu_into(
    x: FloatArray,
    f: FloatArray,
    ew: FloatArray,
    a: FloatArray,
    b: FloatArray,
    mass: float,
    Ic: FloatArray,
    com: FloatArray,
    g: float,
    R: FloatArray,
    H: FloatArray,
    M: FloatArray,
    L: FloatArray,
    C: FloatArray,
    V: FloatArray,
    cw: FloatArray,
    y: FloatArray,
) -> None:
    """Bias-free IMU at the platform origin (6,): ``[R^T (r_ddot + g e_z), R^T omega]``."""
    _terms(x, f, ew, a, b, mass, Ic, com, g, R, H, M, L, C, V, cw)
    for i in range(6):
        s = 0.0
        for k in range(6):
            s += C[i, k] * x[6 + k]
        V[0, i] = V[10, i] - s
    _solve6(L, V, 0, 1)
    acc = V[1]
    acc[2] += g
    for i in range(3):
        y[i] = R[0, i] * acc[0] + R[1, i] * acc[1] + R[2, i] * acc[2]
        y[3 + i] = R[0, i] * x[9] + R[1, i] * x[10] + R[2, i] * x[11]


@numba.njit(cache=True)
def _propagate(
    x: FloatArray, f: FloatArray, ew: FloatArray, h: float, a: FloatArray, b: FloatArray, mass: float,
    Ic: FloatArray, com: FloatArray, g: float,
) -> FloatArray:  # fmt: skip
    """:func:`_propagate_into` with its own scratch arrays (12,)."""
    R, H, M, L, C, V, cw = _new_work()
    out = np.empty(12)
    _propagate_into(x, f, ew, h, a, b, mass, Ic, com, g, R, H, M, L, C, V, cw, out)
    return out


@numba.njit(cache=True)
def _imu_model(
    x: FloatArray, f: FloatArray, ew: FloatArray, a: FloatArray, b: FloatArray, mass: float,
    Ic: FloatArray, com: FloatArray, g: float,
) -> FloatArray:  # fmt: skip
    """:func:`_imu_into` with its own scratch arrays (6,)."""
    R, H, M, L, C, V, cw = _new_work()
    y = np.empty(6)
    _imu_into(x, f, ew, a, b, mass, Ic, com, g, R, H, M, L, C, V, cw, y)
    return y


@numba.njit(cache=True)
def _structure(pose: FloatArray, a: FloatArray, b: FloatArray) -> FloatArray:
    """Structure matrix ``A = -J^T`` (6, m) of (2.22) at ``pose``, simplified kinematics."""
    x = np.zeros(12)
    x[:6] = pose[:6]
    R = _rot(x)
    m = a.shape[0]
    A = np.empty((6, m))
    for i in range(m):
        rb0 = R[0, 0] * b[i, 0] + R[0, 1] * b[i, 1] + R[0, 2] * b[i, 2]
        rb1 = R[1, 0] * b[i, 0] + R[1, 1] * b[i, 1] + R[1, 2] * b[i, 2]
        rb2 = R[2, 0] * b[i, 0] + R[2, 1] * b[i, 1] + R[2, 2] * b[i, 2]
        v0, v1, v2 = a[i, 0] - x[0] - rb0, a[i, 1] - x[1] - rb1, a[i, 2] - x[2] - rb2
        inv = 1.0 / math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        u0, u1, u2 = v0 * inv, v1 * inv, v2 * inv
        A[0, i], A[1, i], A[2, i] = u0, u1, u2
        A[3, i] = rb1 * u2 - rb2 * u1
        A[4, i] = rb2 * u0 - rb0 * u2
        A[5, i] = rb0 * u1 - rb1 * u0
    return A


@numba.njit(cache=True)
def _wrench_cov(pose: FloatArray, a: FloatArray, b: FloatArray, f_cov: FloatArray) -> FloatArray:
    A = _structure(pose, a, b)
    W = A @ f_cov @ A.T
    return 0.5 * (W + W.T) + 1e-9 * np.eye(6)


@numba.njit(cache=True)
def _white_q(q: FloatArray, h: float, G: FloatArray) -> FloatArray:
    """Compiled :func:`white_acceleration_q` with the (6, 6) rate map ``G``."""
    Q = np.zeros((12, 12))
    Gq = G * q  # G diag(q)
    GqG = Gq @ G.T
    for i in range(6):
        for j in range(6):
            Q[i, j] = h**3 / 3.0 * GqG[i, j]
            Q[i, 6 + j] = h**2 / 2.0 * Gq[i, j]
            Q[6 + j, i] = Q[i, 6 + j]
        Q[6 + i, 6 + i] = h * q[i]
    return Q


@numba.njit(cache=True)
def _sigma(xa: FloatArray, P: FloatArray, scale: float) -> FloatArray:
    n = xa.shape[0]
    L, ok = _chol(P)
    if not ok:
        X = np.full((2 * n + 1, n), np.nan)  # the caller sees a non-finite covariance
        return X
    X = np.empty((2 * n + 1, n))
    X[0] = xa
    for i in range(n):
        for k in range(n):
            d = scale * L[k, i]
            X[1 + i, k] = xa[k] + d
            X[1 + n + i, k] = xa[k] - d
    return X


@numba.njit(cache=True)
def _angle_mean(Y: FloatArray, wm: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Weighted mean of the rows of ``Y`` (columns 3:6 angles) and the deviations from it."""
    n = Y.shape[1]
    ref = Y[0].copy()
    dev = Y - ref
    for j in range(Y.shape[0]):
        for k in range(3, 6):
            dev[j, k] = (dev[j, k] + math.pi) % (2.0 * math.pi) - math.pi
    mean = ref + wm @ dev
    for j in range(Y.shape[0]):
        for k in range(n):
            dev[j, k] -= mean[k] - ref[k]
    for k in range(3, 6):
        mean[k] = (mean[k] + math.pi) % (2.0 * math.pi) - math.pi
    return mean, dev


@numba.njit(cache=True)
def _ukf_predict(
    xa: FloatArray,
    P: FloatArray,
    Q: FloatArray,
    f: FloatArray,
    h: float,
    wm: FloatArray,
    wc: FloatArray,
    scale: float,
    a: FloatArray,
    b: FloatArray,
    mass: float,
    Ic: FloatArray,
    com: FloatArray,
    g: float,
) -> tuple[FloatArray, FloatArray]:
    """Prediction (2.87)--(2.90) of the augmented state ``[xbar, e_w]`` (18)."""
    X = _sigma(xa, P, scale)
    Y = np.empty_like(X)
    R, H, M, L, C, V, cw = _new_work()
    for j in range(X.shape[0]):
        _propagate_into(
            X[j, 0:12], f, X[j, 12:18], h, a, b, mass, Ic, com, g, R, H, M, L, C, V, cw, Y[j, 0:12]
        )
        Y[j, 12:18] = X[j, 12:18]
    mean, dev = _angle_mean(Y, wm)
    Pn = (dev.T * wc) @ dev + Q
    Pn = 0.5 * (Pn + Pn.T)
    return mean, Pn


@numba.njit(cache=True)
def _ukf_update_imu(
    xa: FloatArray,
    P: FloatArray,
    y: FloatArray,
    Ry: FloatArray,
    f: FloatArray,
    wm: FloatArray,
    wc: FloatArray,
    scale: float,
    a: FloatArray,
    b: FloatArray,
    mass: float,
    Ic: FloatArray,
    com: FloatArray,
    g: float,
) -> tuple[FloatArray, FloatArray, float]:
    """Correction (2.91)--(2.98) with the bias-free IMU ``y`` (6,); returns x, P and the NIS."""
    X = _sigma(xa, P, scale)
    m = X.shape[0]
    Yg = np.empty((m, 6))
    R, H, M, L, C, V, cw = _new_work()
    for j in range(m):
        _imu_into(X[j, 0:12], f, X[j, 12:18], a, b, mass, Ic, com, g, R, H, M, L, C, V, cw, Yg[j])
    yhat = wm @ Yg
    dY = Yg - yhat
    dX = X - xa
    for j in range(m):
        for k in range(3, 6):
            dX[j, k] = (dX[j, k] + math.pi) % (2.0 * math.pi) - math.pi
    Pyy = (dY.T * wc) @ dY + Ry
    Pxy = (dX.T * wc) @ dY
    L, ok = _chol(0.5 * (Pyy + Pyy.T))
    if not ok:
        return xa + np.nan, P + np.nan, math.inf
    K = np.ascontiguousarray(_cho_solve(L, np.ascontiguousarray(Pxy.T)).T)  # Pxy Pyy^-1
    nu = y - yhat
    xn = xa + K @ nu
    Pn = P - K @ Pyy @ K.T
    Pn = 0.5 * (Pn + Pn.T)
    nis = float(nu @ _cho_solve(L, nu.reshape((-1, 1))).ravel())  # contiguous, for the BLAS dot
    return xn, Pn, nis


# ---------------------------------------------------------------------------------------
# public classes
# ---------------------------------------------------------------------------------------
class PlatformModel:
    """The nominal platform model of the UKF for one robot: geometry and rigid body.

    Parameters
    ----------
    anchors : (m, 3) frame anchor points ``a_i`` (m, ``K_W``)
    platform_points : (m, 3) platform points ``b_i`` (m, ``K_P``)
    platform : mass (kg), inertia about the CoM in ``K_P`` (kg m^2), CoM in ``K_P`` (m)
    g : gravitational acceleration along ``-z`` of ``K_W``, m/s^2

    Simplified kinematics (2.6)--(2.7): the cable leaves from the anchor point.
    """

    def __init__(
        self, anchors: npt.ArrayLike, platform_points: npt.ArrayLike, platform: PlatformLike, g: float
    ) -> None:
        self.a = np.ascontiguousarray(anchors, dtype=float)
        self.b = np.ascontiguousarray(platform_points, dtype=float)
        if self.a.ndim != 2 or self.a.shape[1] != 3 or self.b.shape != self.a.shape:
            raise ValueError(
                f"anchors and platform points must be (m, 3), got {self.a.shape}, {self.b.shape}"
            )
        self.m = self.a.shape[0]
        self.mass = float(platform.mass)
        self.Ic = np.ascontiguousarray(platform.inertia_matrix, dtype=float)
        self.com = np.ascontiguousarray(platform.com_vector, dtype=float)
        self.g = float(g)
        if not (math.isfinite(self.mass) and self.mass > 0 and math.isfinite(self.g)):
            raise ValueError("platform mass must be > 0 and g finite")

    def _args(self) -> tuple[FloatArray, FloatArray, float, FloatArray, FloatArray, float]:
        return self.a, self.b, self.mass, self.Ic, self.com, self.g

    def propagate(
        self,
        xbar: npt.ArrayLike,
        tensions: npt.ArrayLike,
        h: float,
        wrench_error: npt.ArrayLike | None = None,
    ) -> FloatArray:
        """``xbar`` (12,) after ``h`` s under the cable ``tensions`` (m,) N held: (3.56), (3.59)--(3.62).

        ``wrench_error`` (6,) is added to the cable wrench (N, N m, ``K_W``).
        """
        x = np.ascontiguousarray(xbar, dtype=float)
        f = np.ascontiguousarray(tensions, dtype=float)
        ew = np.zeros(6) if wrench_error is None else np.ascontiguousarray(wrench_error, dtype=float)
        return np.asarray(_propagate(x, f, ew, float(h), *self._args()))

    def imu(
        self, xbar: npt.ArrayLike, tensions: npt.ArrayLike, wrench_error: npt.ArrayLike | None = None
    ) -> FloatArray:
        """Bias-free IMU reading (6,) at the platform origin: specific force (m/s^2) and
        angular rate (rad/s), both in ``K_P``, for the state ``xbar`` and ``tensions``."""
        x = np.ascontiguousarray(xbar, dtype=float)
        f = np.ascontiguousarray(tensions, dtype=float)
        ew = np.zeros(6) if wrench_error is None else np.ascontiguousarray(wrench_error, dtype=float)
        return np.asarray(_imu_model(x, f, ew, *self._args()))

    def structure_matrix(self, pose: FloatArray) -> FloatArray:
        """``A = -J^T`` (6, m) at ``pose`` (2.22), simplified kinematics."""
        return np.asarray(_structure(np.ascontiguousarray(pose, dtype=float), self.a, self.b))

    def wrench_covariance(self, pose: FloatArray, force_cov: FloatArray) -> FloatArray:
        """``A Sigma_f A^T`` (6, 6): covariance of the cable wrench for force noise ``force_cov``
        (m, m) at ``pose`` (plus 1e-9 on the diagonal)."""
        return np.asarray(_wrench_cov(np.ascontiguousarray(pose, dtype=float), self.a, self.b, force_cov))

    def twist_dot(self, xbar: FloatArray, tensions: FloatArray) -> FloatArray:
        """``[r_ddot, omega_dot]`` (6,) of the model, (2.28)."""
        x = np.ascontiguousarray(xbar, dtype=float)
        R, H, M, L, C, V, cw = _new_work()
        _terms(
            x, np.ascontiguousarray(tensions, dtype=float), np.zeros(6), *self._args(), R, H, M, L, C, V, cw
        )
        return np.asarray(np.linalg.solve(M, V[10] - C @ x[6:12]))


class PlatformUKF:
    """The UKF of (3.56)--(3.62) on the augmented state ``[xbar, e_w]`` (see the module doc).

    Parameters
    ----------
    model : the nominal platform model
    weights : unscented-transform weights for n = 18 (default ``alpha = 1, beta = 2, kappa = 0``)

    Attributes
    ----------
    x : (18,) state ``[r, nu, r_dot, omega, e_w]`` (m, rad, m/s, rad/s, N / N m)
    P : (18, 18) its covariance

    The methods are the real-time path: they check no arguments, and raise
    ``numpy.linalg.LinAlgError`` (state unchanged) when a covariance has lost positive
    definiteness or the result is not finite.
    """

    def __init__(self, model: PlatformModel, weights: UnscentedWeights | None = None) -> None:
        self.model = model
        self.w = weights or UnscentedWeights.scaled(N_UKF)
        if self.w.n != N_UKF:
            raise ValueError(f"weights must be for n = {N_UKF}, got {self.w.n}")
        self.x = np.zeros(N_UKF)
        self.P = np.eye(N_UKF)

    def reset(self, xbar: FloatArray, P_xbar: FloatArray, wrench_cov: FloatArray) -> None:
        """Start from ``xbar`` (12,) with covariance (12, 12) and a fresh force sample."""
        self.x = np.zeros(N_UKF)
        self.x[:12] = xbar
        self.P = np.zeros((N_UKF, N_UKF))
        self.P[:12, :12] = P_xbar
        self.P[12:, 12:] = wrench_cov

    def new_force_sample(self, wrench_cov: FloatArray) -> None:
        """A new force sample replaces the held one: ``e_w`` restarts, mean 0, covariance (6, 6)."""
        self.x[12:] = 0.0
        self.P[12:, :] = 0.0
        self.P[:, 12:] = 0.0
        self.P[12:, 12:] = wrench_cov

    def predict(self, tensions: FloatArray, h: float, Q: FloatArray) -> None:
        """Prediction over ``h`` s with the held ``tensions`` (m,) and process noise ``Q`` (18, 18)."""
        x, P = _ukf_predict(
            self.x, self.P, Q, np.ascontiguousarray(tensions, dtype=float), float(h),
            self.w.wm, self.w.wc, self.w.scale, *self.model._args(),
        )  # fmt: skip
        self._accept(x, P)

    def update_imu(self, y: FloatArray, R: FloatArray, tensions: FloatArray) -> float:
        """Correction with a bias-free IMU sample ``y`` (6,) of covariance ``R`` (6, 6); returns the NIS."""
        x, P, nis = _ukf_update_imu(
            self.x, self.P, np.ascontiguousarray(y, dtype=float), np.ascontiguousarray(R, dtype=float),
            np.ascontiguousarray(tensions, dtype=float), self.w.wm, self.w.wc, self.w.scale,
            *self.model._args(),
        )  # fmt: skip
        self._accept(x, P)
        return float(nis)

    def _accept(self, x: FloatArray, P: FloatArray) -> None:
        if not (math.isfinite(float(x @ x)) and math.isfinite(float(P.sum()))):
            raise np.linalg.LinAlgError("UKF: covariance not positive definite or state not finite")
        self.x, self.P = x, P

    def update_pose(self, pose: FloatArray, R: FloatArray, gate: float = math.inf) -> tuple[bool, float]:
        """Linear correction with a measured pose (6,) of covariance ``R`` (6, 6), Joseph form (3.55).

        The pose is linear in the state, so no sigma points are needed (thesis, below
        Table 2.2).  Rejected (state unchanged) when the NIS exceeds ``gate``; returns
        ``(accepted, nis)``.
        """
        innov = np.asarray(pose, dtype=float) - self.x[:6]
        innov[3:] = _wrap(innov[3:])
        res = joseph_update(self.x, self.P, _H_POSE, innov, R, gate)
        if res is None:
            return False, math.inf
        x, P, nis = res
        if nis > gate:
            return False, nis
        x[3:6] = _wrap(x[3:6])
        self.x, self.P = x, P
        return True, nis
