"""Inverse and forward kinematics, and the Jacobian (structure matrix).

Conventions (see :mod:`cdpr.types`): a pose is ``x = [r, nu]`` with the platform
origin ``r`` in ``K_W`` (m) and roll-pitch-yaw ``nu`` (rad, thesis (2.1)); a twist is
``[r_dot, omega]`` with ``omega`` the angular velocity in world coordinates.  The
cable vector of the simplified model points from the platform to the frame,
thesis (2.6): ``l_i n_i = a_i - R_wp b_i - r``.

Two models:

``"simplified"``
    point anchors, ``l_i = ||a_i - r - R_wp b_i||`` (2.6)--(2.7).
``"extended"``
    swivelling pulleys of radius ``r_C`` at the anchors, (2.2)--(2.5): the cable
    enters pulley ``i`` at ``a_i`` along its swivel axis, wraps by ``beta_i`` and leaves at
    the contact point ``C_i``; ``l_i = l_f,i + beta_i r_C``.

The Jacobian ``J`` (m, 6) maps twists to cable speeds, ``l_dot = J [r_dot; omega]``
(2.12)--(2.13); row ``i`` is ``[-n_i^T, -(R_wp b_i x n_i)^T]`` with ``n_i`` the unit
vector along the free cable from the platform point towards the frame (towards ``C_i``
in the extended model -- the change of wrap angle and the motion of the contact point
cancel to first order, so the extended row has the same form).  The cable wrench on
the platform for tensions ``f >= 0`` is ``w = -J^T f = A f`` with the structure
matrix ``A = -J^T`` (6, m), thesis (2.22).

Every function accepts one pose ``(6,)`` or a stack ``(N, 6)`` and returns results
with the leading ``N`` axis accordingly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numba
import numpy as np
import numpy.typing as npt

from cdpr.arguments import all_within
from cdpr.config import RobotConfig
from cdpr.rotations import euler_rates_to_world_rates, rpy_to_matrix
from cdpr.types import FloatArray

__all__ = [
    "Model",
    "PulleyGeometry",
    "FKResult",
    "ForwardKinematics",
    "platform_points_world",
    "cable_vectors",
    "cable_lengths",
    "pulley_geometry",
    "jacobian",
    "structure_matrix",
    "pose_jacobian",
    "SimplifiedKinematics",
    "fk_initial_guess",
    "forward_kinematics",
]

Model = Literal["simplified", "extended"]
_MODELS = ("simplified", "extended")


def _check_model(model: str) -> None:
    if model not in _MODELS:
        raise ValueError(f"model must be one of {_MODELS}, got {model!r}")


def _as_poses(pose: npt.ArrayLike) -> tuple[FloatArray, bool]:
    x = np.asarray(pose, dtype=float)
    if x.shape[-1:] != (6,) or x.ndim > 2:
        raise ValueError(f"pose must have shape (6,) or (N, 6), got {x.shape}")
    single = x.ndim == 1
    return (x[None, :] if single else x), single


def platform_points_world(pose: npt.ArrayLike, robot: RobotConfig) -> FloatArray:
    """Platform points ``B_i = r + R_wp b_i`` in ``K_W``, (m, 3) or (N, m, 3), m."""
    x, single = _as_poses(pose)
    R = rpy_to_matrix(x[:, 3:])
    B = x[:, None, :3] + np.einsum("nij,mj->nmi", R, robot.b)
    return B[0] if single else B


def cable_vectors(pose: npt.ArrayLike, robot: RobotConfig) -> FloatArray:
    """Simplified-model cable vectors ``l_i n_i = a_i - r - R_wp b_i`` (2.6), (m, 3) or (N, m, 3)."""
    x, single = _as_poses(pose)
    v = robot.a[None] - platform_points_world(x, robot)
    return v[0] if single else v


@dataclass(frozen=True)
class PulleyGeometry:
    """Geometry of the cables over swivelling pulleys, thesis (2.2)--(2.5).

    Arrays have shape (N, m) or (N, m, 3); a single pose drops the leading axis.

    Attributes
    ----------
    free_length : free cable length ``l_f`` from contact point ``C_i`` to ``B_i``, m (2.3)
    wrap_angle : wrap angle ``beta`` around the pulley, rad (2.4)
    pan_angle : swivel angle ``gamma`` about the pulley axis, rad, measured from an
        arbitrary reference direction orthogonal to the axis
    length : total length ``l_f + beta r_C`` from the anchor ``a_i`` to ``B_i``, m (2.5)
    contact_point : ``C_i`` in ``K_W``, m
    unit : unit vector ``n_i`` from ``B_i`` towards ``C_i``
    """

    free_length: FloatArray
    wrap_angle: FloatArray
    pan_angle: FloatArray
    length: FloatArray
    contact_point: FloatArray
    unit: FloatArray


def _pulley_basis(axes: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Two unit vectors (m, 3) completing each swivel axis to a right-handed frame."""
    ref = np.where(np.abs(axes[:, 0:1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    ex = ref - np.sum(ref * axes, axis=1, keepdims=True) * axes
    ex /= np.linalg.norm(ex, axis=1, keepdims=True)
    ey = np.cross(axes, ex)
    return ex, ey


def pulley_geometry(pose: npt.ArrayLike, robot: RobotConfig) -> PulleyGeometry:
    """Extended inverse kinematics with swivelling pulleys, thesis (2.2)--(2.5).

    In the swivel plane of pulley ``i`` (spanned by the pan direction ``e_p`` and the
    axis ``z_A``), the pulley centre is ``M_i = a_i + r_C e_p``; with ``b_xy`` and ``b_z``
    the components of ``B_i - a_i`` across and along the axis,
    ``d = sqrt((b_xy - r_C)^2 + b_z^2)`` (2.2), ``l_f = sqrt(d^2 - r_C^2)`` (2.3) and

    .. math:: \\beta = \\pi - \\operatorname{atan2}(b_z, b_{xy} - r_C) - \\arccos(r_C / d),

    which equals (2.4), ``arccos(l_f/d) + arccos(b_z/d)``, whenever ``b_xy >= r_C`` and
    stays correct when the platform point passes inside the pulley radius.
    Requires ``d > r_C`` (the platform point outside the pulley).
    """
    x, single = _as_poses(pose)
    B = platform_points_world(x, robot)  # (N, m, 3)
    v = B - robot.a[None]  # from anchor to platform point
    z = robot.pulley_axes  # (m, 3)
    ex, ey = _pulley_basis(z)
    rc = robot.pulley_radii[None, :]  # (1, m)
    bz = np.einsum("nmi,mi->nm", v, z)
    vx = np.einsum("nmi,mi->nm", v, ex)
    vy = np.einsum("nmi,mi->nm", v, ey)
    bxy = np.hypot(vx, vy)
    gamma = np.arctan2(vy, vx)
    safe = np.where(bxy > 0, bxy, 1.0)
    ep = np.where(
        (bxy > 0)[..., None],
        (vx / safe)[..., None] * ex[None] + (vy / safe)[..., None] * ey[None],
        ex[None],
    )
    d = np.hypot(bxy - rc, bz)
    lf = np.sqrt(np.maximum(d * d - rc * rc, 0.0))
    ratio = np.divide(rc, d, out=np.zeros_like(d), where=d > 0)
    alpha_b = np.arctan2(bz, bxy - rc)
    beta = np.where(rc > 0, np.pi - alpha_b - np.arccos(np.clip(ratio, -1.0, 1.0)), 0.0)
    phi_c = np.pi - beta  # angle of C_i about M_i in the (e_p, z_A) plane
    C = (
        robot.a[None]
        + (rc * (1.0 + np.cos(phi_c)))[..., None] * ep
        + (rc * np.sin(phi_c))[..., None] * z[None]
    )
    u = C - B
    unit = u / np.linalg.norm(u, axis=-1, keepdims=True)
    length = lf + beta * rc
    g = PulleyGeometry(lf, beta, gamma, length, C, unit)
    if single:
        g = PulleyGeometry(*(np.asarray(f)[0] for f in (lf, beta, gamma, length, C, unit)))
    return g


def cable_lengths(pose: npt.ArrayLike, robot: RobotConfig, model: Model = "simplified") -> FloatArray:
    """Cable lengths (m,) or (N, m) in m: (2.7) simplified or (2.5) extended."""
    _check_model(model)
    if model == "extended":
        return pulley_geometry(pose, robot).length
    return np.linalg.norm(cable_vectors(pose, robot), axis=-1)


def jacobian(pose: npt.ArrayLike, robot: RobotConfig, model: Model = "simplified") -> FloatArray:
    """Jacobian ``J`` (m, 6) or (N, m, 6): ``l_dot = J @ [r_dot, omega]``, thesis (2.12)--(2.13)."""
    _check_model(model)
    x, single = _as_poses(pose)
    Rb = np.einsum("nij,mj->nmi", rpy_to_matrix(x[:, 3:]), robot.b)
    if model == "extended":
        n = pulley_geometry(x, robot).unit
    else:
        v = robot.a[None] - x[:, None, :3] - Rb
        n = v / np.linalg.norm(v, axis=-1, keepdims=True)
    J = np.concatenate([-n, -np.cross(Rb, n)], axis=-1)
    return J[0] if single else J


def structure_matrix(pose: npt.ArrayLike, robot: RobotConfig, model: Model = "simplified") -> FloatArray:
    """Structure matrix ``A = -J^T`` (6, m) or (N, 6, m): the cable wrench is ``w = A f``.

    ``w`` is the force (N) and the moment about the platform origin (N m), in ``K_W``,
    exerted on the platform by tensions ``f`` (N), thesis (2.22).
    """
    J = jacobian(pose, robot, model)
    return -np.swapaxes(J, -1, -2)


def pose_jacobian(pose: npt.ArrayLike, robot: RobotConfig, model: Model = "simplified") -> FloatArray:
    """Derivative of the cable lengths with respect to the pose coordinates ``[r, nu]``.

    ``dl/dx = J @ blkdiag(I, E_w(nu))`` (m, 6) or (N, m, 6), with ``E_w`` of (2.9); this
    is the ``J_FK`` of the forward kinematics (2.15).
    """
    x, single = _as_poses(pose)
    J = jacobian(x, robot, model)
    Jx = J.copy()
    Jx[..., 3:] = J[..., 3:] @ euler_rates_to_world_rates(x[:, 3:])
    return Jx[0] if single else Jx


def _trig(x: FloatArray) -> tuple[float, float, float, float, float, float]:
    """``cos, sin`` of roll, pitch, yaw of pose ``x``: ``(cf, sf, ct, st, cp, sp)``."""
    f, t, p = float(x[3]), float(x[4]), float(x[5])
    return math.cos(f), math.sin(f), math.cos(t), math.sin(t), math.cos(p), math.sin(p)


def _rpy_rows(
    cf: float, sf: float, ct: float, st: float, cp: float, sp: float
) -> tuple[tuple[float, float, float], tuple[float, float, float], tuple[float, float, float]]:
    """The rows of ``R_wp`` (2.1) from the cosines and sines of the angles."""
    return (
        (cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf),
        (sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf),
        (-st, ct * sf, ct * cf),
    )


@numba.njit(cache=True)
def _lengths_kernel(
    x: FloatArray, a: FloatArray, b: FloatArray, l: FloatArray, J: FloatArray, jac: bool
) -> None:
    """Compiled (2.7) and (2.13) for one pose: lengths into ``l`` (m,), and ``J`` (m, 6)
    when ``jac``; ``a``, ``b`` (m, 3).  The 1 kHz path's version of
    :meth:`SimplifiedKinematics.lengths_jacobian` (one call instead of ~10 numpy calls)."""
    cf, sf = math.cos(x[3]), math.sin(x[3])
    ct, st = math.cos(x[4]), math.sin(x[4])
    cp, sp = math.cos(x[5]), math.sin(x[5])
    r00, r01, r02 = cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf
    r10, r11, r12 = sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf
    r20, r21, r22 = -st, ct * sf, ct * cf
    for i in range(a.shape[0]):
        b0, b1, b2 = b[i, 0], b[i, 1], b[i, 2]
        q0 = r00 * b0 + r01 * b1 + r02 * b2
        q1 = r10 * b0 + r11 * b1 + r12 * b2
        q2 = r20 * b0 + r21 * b1 + r22 * b2
        v0, v1, v2 = a[i, 0] - x[0] - q0, a[i, 1] - x[1] - q1, a[i, 2] - x[2] - q2
        li = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
        l[i] = li
        if jac:
            n0, n1, n2 = v0 / li, v1 / li, v2 / li
            J[i, 0], J[i, 1], J[i, 2] = -n0, -n1, -n2
            J[i, 3] = q2 * n1 - q1 * n2
            J[i, 4] = q0 * n2 - q2 * n0
            J[i, 5] = q1 * n0 - q0 * n1


@numba.njit(cache=True)
def _chord_kernel(
    x: FloatArray,
    lmeas: FloatArray,
    Jp: FloatArray,
    a: FloatArray,
    b: FloatArray,
    max_iter: int,
    step_tol: float,
    contraction: float,
    pose_tol: float,
    phi: FloatArray,
    rho: float,
) -> tuple[int, int, float]:
    """Compiled Newton--chord loop of :meth:`ForwardKinematics._chord` (simplified model).

    Updates ``x`` (6,) in place and writes the residual ``l(x) - l_meas`` of the last
    evaluation into ``phi``.  Returns ``(iterations, code, rho)`` with code 0 = fall back
    to full steps, 1 = step below ``step_tol``, 2 = contraction stop, 3 = non-finite;
    ``rho`` is the last measured contraction (the given one if none was measured).
    """
    m = lmeas.shape[0]
    l = np.empty(m)
    J = np.empty((1, 6))
    c = Jp @ lmeas
    step_prev = math.inf
    it = 0
    while True:
        _lengths_kernel(x, a, b, l, J, False)
        for i in range(m):
            phi[i] = l[i] - lmeas[i]
        if it >= max_iter:
            return it, 0, rho
        step2 = 0.0
        h = Jp @ l - c
        for k in range(6):
            step2 += h[k] * h[k]
        step = math.sqrt(step2)
        if not step < math.inf:
            return it, 3, rho
        it += 1
        for k in range(6):
            x[k] -= h[k]
        if step < step_tol:
            return it, 1, rho
        if step_prev < math.inf:
            rho = step / step_prev
            if rho > contraction:
                return it, 0, rho
            if rho / (1.0 - rho) * step < pose_tol:
                return it, 2, rho
        step_prev = step


_CHORD_REASONS = ("", "step", "contraction", "non_finite")


class SimplifiedKinematics:
    """Single-pose simplified kinematics (2.6), (2.7), (2.13) for the 1 kHz path.

    The same quantities as :func:`cable_lengths`, :func:`jacobian` and
    :func:`pose_jacobian` for one pose, with the robot's arrays laid out once and the
    rotation and its derivatives built from scalars: the vectorised functions pay
    numpy's per-call overhead on every small array, this class keeps it to a few calls.
    """

    def __init__(self, robot: RobotConfig) -> None:
        self.robot = robot
        self.m = robot.m
        self._a = np.ascontiguousarray(robot.a.T)  # (3, m)
        self._bh = np.vstack([robot.b.T, np.ones(self.m)])  # (4, m) homogeneous b
        self._b = np.ascontiguousarray(robot.b.T)  # (3, m)
        self._aT = np.ascontiguousarray(robot.a)  # (m, 3)
        self._bhT = np.ascontiguousarray(self._bh.T)  # (m, 4)
        self._TT = np.empty((4, 3))
        self._bT = np.ascontiguousarray(robot.b)  # (m, 3)

    def lengths(self, x: FloatArray) -> FloatArray:
        """Cable lengths (m,) in m at pose ``x`` (6,), (2.7)."""
        R0, R1, R2 = _rpy_rows(*_trig(x))
        # [R^T; r^T] (4, 3) so that [b 1] @ it = (R b + r)^T
        self._TT.reshape(-1)[:] = (
            R0[0], R1[0], R2[0], R0[1], R1[1], R2[1], R0[2], R1[2], R2[2], x[0], x[1], x[2]
        )  # fmt: skip
        v = self._aT - self._bhT @ self._TT  # a - r - R b, (m, 3)
        v *= v
        return np.sqrt(v.sum(axis=1))

    def lengths_jacobian(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Cable lengths (m,) and the Jacobian ``J`` (m, 6) of (2.13) at pose ``x``
        (compiled: :func:`_lengths_kernel`)."""
        l = np.empty(self.m)
        J = np.empty((self.m, 6))
        _lengths_kernel(np.asarray(x, dtype=float), self._aT, self._bT, l, J, True)
        return l, J

    def lengths_pose_jacobian(self, x: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Cable lengths (m,) and ``dl/dx`` (m, 6) with respect to ``[r, nu]`` at pose ``x``."""
        cf, sf, ct, st, cp, sp = _trig(x)
        R0, R1, R2 = _rpy_rows(cf, sf, ct, st, cp, sp)
        # rows 0-2: R of (2.1); rows 3-11: dR/dphi, dR/dtheta, dR/dpsi (dR/dpsi row 1 = R row 0)
        Q = np.array(
            (
                R0,
                R1,
                R2,
                (0.0, cp * st * cf + sp * sf, -cp * st * sf + sp * cf),
                (0.0, sp * st * cf - cp * sf, -sp * st * sf - cp * cf),
                (0.0, ct * cf, -ct * sf),
                (-cp * st, cp * ct * sf, cp * ct * cf),
                (-sp * st, sp * ct * sf, sp * ct * cf),
                (-ct, -st * sf, -st * cf),
                (-sp * ct, -sp * st * sf - cp * cf, -sp * st * cf + cp * sf),
                R0,
                (0.0, 0.0, 0.0),
            )
        )
        P = Q @ self._b  # (12, m): R b and its three derivatives
        v = self._a - x[:3, None] - P[0:3]
        l = np.sqrt((v * v).sum(axis=0))
        n = v / l
        J = np.empty((self.m, 6))
        J[:, 0:3] = -n.T
        # d l / d nu_k = -n . (dR/dnu_k b)
        J[:, 3:6] = -(n[None, :, :] * P[3:12].reshape(3, 3, self.m)).sum(axis=1).T
        return l, J


def fk_initial_guess(lengths: npt.ArrayLike, robot: RobotConfig) -> FloatArray:
    """The box initial guess of thesis (2.16) for the forward kinematics, pose (6,).

    Cable ``i`` confines the platform origin to the cube of half-width
    ``l_i + ||b_i||`` about ``a_i``; the guess is the centre of the intersection of all
    cubes, with zero orientation.
    """
    l = np.asarray(lengths, dtype=float)
    reach = (l + np.linalg.norm(robot.b, axis=1))[:, None]
    low = np.max(robot.a - reach, axis=0)
    high = np.min(robot.a + reach, axis=0)
    return np.concatenate([(low + high) / 2.0, np.zeros(3)])


# --- forward kinematics ------------------------------------------------------------------
class FKResult(NamedTuple):
    """Outcome of a forward-kinematics solve.

    Attributes
    ----------
    pose : (6,) the pose found (the last iterate when not converged)
    converged : whether the iteration met its stopping rule with an RMS length residual
        below the tolerance; ``False`` means the lengths are inconsistent with the
        robot or the solve failed, and ``pose`` must not be used
    iterations : iterations taken (chord and Levenberg--Marquardt steps)
    residual : RMS of ``l(pose) - l_measured`` in m
    residuals : (m,) the length residuals ``l(pose) - l_measured`` in m
    reason : why the iteration stopped: ``exact``, ``step``, ``contraction``,
        ``no_descent``, ``max_iter`` or ``non_finite``
    """

    pose: FloatArray
    converged: bool
    iterations: int
    residual: float
    residuals: FloatArray
    reason: str

    @property
    def max_residual(self) -> float:
        """Largest absolute length residual in m."""
        return float(np.abs(self.residuals).max())

    def to_dict(self) -> dict[str, object]:
        """JSON-ready form."""
        return {
            "pose": self.pose.tolist(),
            "iterations": self.iterations,
            "residual": self.residual,
            "max_residual": self.max_residual,
            "converged": self.converged,
            "reason": self.reason,
        }


@dataclass
class ForwardKinematics:
    """Damped Levenberg--Marquardt forward kinematics, thesis (2.14)--(2.16).

    Solves ``min_x ||l(x) - l_meas||^2`` over the pose ``x = [r, nu]`` with steps

    .. math:: (J_{FK}^T J_{FK} + \\lambda I) h = -J_{FK}^T \\Phi, \\quad x_{k+1} = x_k + h

    where ``Phi = l(x_k) - l_meas`` and ``J_FK = dl/dx`` (:func:`pose_jacobian`).  (2.15) as
    printed, ``[J J^T + eps I] h = J^T Phi``, has mismatched dimensions for m > 6 and the
    wrong sign; the standard normal equations above are implemented.  The damping
    ``lambda`` adapts (Levenberg--Marquardt): it shrinks after a step that lowers the
    cost and grows after one that does not.

    **Start.** From ``x0`` when given, else from the previous solution (warm start, the
    thesis's alternative below (2.16)) -- extrapolated from the previous solutions
    (``extrapolate = 2``: quadratic through the last three, 1: linear, 0: none), which at
    a fixed rate removes the velocity and acceleration terms of the change between
    cycles -- else from the box guess (2.16).

    **Warm start: Newton--chord steps.** At a 1 kHz rate the pose moves by well under a
    millimetre per cycle, so a warm start first takes chord steps
    ``h = -J_ref^+ Phi(x)`` with the pseudo-inverse ``J_ref^+ = (J^T J)^{-1} J^T`` kept from
    the pose where the Jacobian was last formed.  Each chord step costs one length
    evaluation instead of a Jacobian and a 6x6 solve, and contracts the error by a
    factor that grows with ``|x - x_ref|``.  When the contraction is worse than
    ``chord_contraction`` the solver falls back to full Levenberg--Marquardt steps from
    where it is, and the Jacobian is refreshed at the solution whenever the measured
    contraction exceeds ``refresh_contraction``.  For consistent lengths both
    paths reach the same pose to machine precision; for noisy lengths the chord fixed
    point ``J_ref^T Phi = 0`` differs from the least-squares pose by second-order
    terms (``|x - x_ref|`` times the residual).

    **Stop.** When the largest length residual is below ``exact_tol`` (an exact
    solution), when the step is below ``step_tol``, when the chord's estimated remaining
    error is below ``pose_tol`` (m or rad; see :meth:`_chord`), when no damping gives a
    descent, or after ``max_iter`` iterations.  ``residual`` is evaluated at the last
    evaluation, which for the ``contraction`` stop is one (small) step before the pose:
    it is then an upper estimate.  The result is ``converged`` only if the RMS residual
    is below ``residual_tol``: inconsistent lengths give ``converged=False`` and the
    warm-start pose is not updated.

    Create one instance per robot and call :meth:`solve` each cycle; it holds the
    warm-start pose and preallocated arrays.
    """

    robot: RobotConfig
    model: Model = "simplified"
    max_iter: int = 50
    residual_tol: float = 1e-4
    exact_tol: float = 1e-11
    step_tol: float = 1e-12
    lambda_init: float = 1e-9
    chord_contraction: float = 0.05
    pose_tol: float = 1e-11
    refresh_contraction: float = 0.02
    extrapolate: int = 2
    last: FloatArray | None = field(default=None, init=False)

    def __post_init__(self) -> None:
        _check_model(self.model)
        self._m = self.robot.m
        self._fast = SimplifiedKinematics(self.robot) if self.model == "simplified" else None
        self._eye = np.eye(6)
        self._Jpinv: FloatArray | None = None  # (6, m) at the last Jacobian refresh
        self._history: list[FloatArray] = []  # previous warm-start solutions, newest first
        self._rho = 1.0  # contraction of the last chord solve (1: unknown)
        if self.extrapolate not in (0, 1, 2):
            raise ValueError(f"extrapolate must be 0, 1 or 2, got {self.extrapolate}")
        self._exact2 = self.exact_tol**2

    def reset(self) -> None:
        """Forget the warm-start pose and the kept Jacobian."""
        self.last = None
        self._history = []
        self._Jpinv = None
        self._rho = 1.0

    # -- model evaluations ------------------------------------------------------------
    def _residual(self, x: FloatArray, lmeas: FloatArray) -> FloatArray:
        """``Phi = l(x) - l_meas`` (m,), m."""
        if self._fast is None:
            return cable_lengths(x, self.robot, self.model) - lmeas
        return self._fast.lengths(x) - lmeas

    def _residual_jacobian(self, x: FloatArray, lmeas: FloatArray) -> tuple[FloatArray, FloatArray]:
        """``Phi`` (m,) and ``J_FK = dl/dx`` (m, 6) at pose ``x``."""
        if self._fast is None:
            return self._residual(x, lmeas), pose_jacobian(x, self.robot, self.model)
        l, Jx = self._fast.lengths_pose_jacobian(x)
        return l - lmeas, Jx

    def _refresh(self, x: FloatArray, J: FloatArray | None = None) -> None:
        if J is None:
            J = self._residual_jacobian(x, np.zeros(self._m))[1]
        self._Jpinv = np.asarray(np.linalg.solve(J.T @ J, J.T), dtype=float)
        # a fresh Jacobian: no slow contraction seen with it yet (1.0 here made every solve
        # that stopped on a tiny step, e.g. at rest, refresh again: measured 1 refresh/cycle)
        self._rho = 0.0

    # -- solving ----------------------------------------------------------------------
    def solve(self, lengths: npt.ArrayLike, x0: npt.ArrayLike | None = None) -> FKResult:
        """Pose for measured cable lengths (m,) in m.  See the class docstring."""
        lmeas = np.asarray(lengths, dtype=float)
        if lmeas.shape != (self._m,):
            raise ValueError(f"lengths must have shape ({self._m},), got {lmeas.shape}")
        if not all_within(lmeas, math.ulp(0.0), math.inf):  # > 0, and catches NaN
            raise ValueError(f"lengths must be finite and > 0, got {lmeas.tolist()}")
        if x0 is not None:
            x = np.array(x0, dtype=float)
            if x.shape != (6,) or not np.all(np.isfinite(x)):
                raise ValueError(f"x0 must be a finite pose of shape (6,), got {x0!r}")
            self._Jpinv = None
        elif self.last is not None:
            hist = self._history
            if self.extrapolate == 2 and len(hist) >= 3:
                x = 3.0 * (hist[0] - hist[1]) + hist[2]
            elif self.extrapolate >= 1 and len(hist) >= 2:
                x = 2.0 * hist[0] - hist[1]
            else:
                x = self.last.copy()
        else:
            x = fk_initial_guess(lmeas, self.robot)
        it = 0
        reason = ""
        phi = np.empty(0)
        if self._Jpinv is not None:
            x, phi, it, reason = self._chord(x, lmeas)
        if not reason:
            x, phi, it, reason = self._levenberg_marquardt(x, lmeas, it)
            if not math.isfinite(float(x @ x)):
                reason = "non_finite"
        elif self._rho > self.refresh_contraction:
            self._refresh(x)
        cost = float(phi @ phi)
        rms = math.sqrt(cost / self._m) if math.isfinite(cost) else math.inf
        converged = reason in ("exact", "step", "contraction", "no_descent") and rms <= self.residual_tol
        if converged:
            self.last = x.copy()
            self._history = [self.last, *self._history[:2]] if x0 is None else [self.last]
        else:
            self._Jpinv = None
            self._history = []
        return FKResult(
            pose=x,
            converged=converged,
            iterations=it,
            residual=rms,
            residuals=phi,
            reason=reason,
        )

    def _chord(self, x: FloatArray, lmeas: FloatArray) -> tuple[FloatArray, FloatArray, int, str]:
        """Newton--chord steps with the kept pseudo-inverse; reason '' means fall back.

        The iteration converges linearly with contraction ``rho = |h_k| / |h_{k-1}|``;
        after a step ``h`` the remaining error is about ``rho / (1 - rho) |h|`` (the usual
        test of simplified-Newton iterations, e.g. Hairer & Wanner, Solving ODEs II,
        §IV.8), so the solver stops as soon as that estimate is below ``pose_tol``.  The
        contraction is measured in every solve (at least two steps), never carried over
        from an earlier one: it grows as the pose moves away from where the Jacobian was
        formed.
        """
        Jp = self._Jpinv
        assert Jp is not None
        if self._fast is not None:
            xs = np.array(x, dtype=float)
            phi = np.empty(self._m)
            fast = self._fast
            it, code, rho = _chord_kernel(
                xs, lmeas, Jp, fast._aT, fast._bT, self.max_iter, self.step_tol,
                self.chord_contraction, self.pose_tol, phi, self._rho,
            )  # fmt: skip
            self._rho = rho
            return xs, phi, it, _CHORD_REASONS[code]
        lengths = self._lengths_general
        c = Jp @ lmeas  # h = J^+ (l(x) - l_meas) = J^+ l(x) - c
        step_prev = math.inf
        it = 0
        while True:
            l = lengths(x)
            if it >= self.max_iter:
                return x, l - lmeas, it, ""
            h = Jp @ l - c
            step = math.sqrt(float(h @ h))
            if not step < math.inf:  # NaN or inf: nothing sensible can follow
                return x, l - lmeas, it, "non_finite"
            it += 1
            x = x - h
            if step < self.step_tol:
                return x, l - lmeas, it, "step"
            if step_prev < math.inf:
                rho = step / step_prev
                self._rho = rho
                if rho > self.chord_contraction:
                    return x, l - lmeas, it, ""  # contraction too weak: full steps from here
                if rho / (1.0 - rho) * step < self.pose_tol:
                    return x, l - lmeas, it, "contraction"
            step_prev = step

    def _lengths_general(self, x: FloatArray) -> FloatArray:
        return cable_lengths(x, self.robot, self.model)

    def _levenberg_marquardt(
        self, x: FloatArray, lmeas: FloatArray, it: int
    ) -> tuple[FloatArray, FloatArray, int, str]:
        phi, J = self._residual_jacobian(x, lmeas)
        cost = float(phi @ phi)
        lam = self.lambda_init
        eye = self._eye
        reason = "max_iter"
        while it < self.max_iter:
            if float(np.abs(phi).max()) < self.exact_tol:
                reason = "exact"
                break
            it += 1
            JtJ = J.T @ J
            g = J.T @ phi
            scale = max(float(JtJ.diagonal().max()), 1e-300)
            accepted = False
            while lam < 1e12:
                h = np.linalg.solve(JtJ + (lam * scale) * eye, -g)
                xn = x + h
                phin, Jn = self._residual_jacobian(xn, lmeas)
                costn = float(phin @ phin)
                if costn < cost or not math.isfinite(cost):
                    accepted = True
                    break
                lam *= 10.0
            if not accepted:
                reason = "no_descent"
                break
            x, phi, J, cost = xn, phin, Jn, costn
            lam = max(lam * 0.1, 1e-15)
            if float(np.abs(h).max()) < self.step_tol:
                reason = "step"
                break
        if math.isfinite(cost):
            self._refresh(x, J)
        return x, phi, it, reason


def forward_kinematics(
    lengths: npt.ArrayLike,
    robot: RobotConfig,
    x0: npt.ArrayLike | None = None,
    model: Model = "simplified",
    **options: float,
) -> FKResult:
    """One-shot forward kinematics (see :class:`ForwardKinematics` for the method and options)."""
    return ForwardKinematics(robot, model, **options).solve(lengths, x0)  # type: ignore[arg-type]


def position_grid(robot: RobotConfig, n: int) -> FloatArray:
    """Platform-origin positions on an ``n x n x n`` grid over ``robot.workspace``, (n^3, 3), m."""
    if n < 2:
        raise ValueError(f"grid size must be >= 2, got {n}")
    axes = [np.linspace(lo, hi, n) for lo, hi in zip(robot.workspace.min, robot.workspace.max, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def model_difference(poses: npt.ArrayLike, robot: RobotConfig) -> FloatArray:
    """``d_kin = l - l_ext``: simplified minus extended cable lengths, (N, m) in m (thesis §4.2.2)."""
    x, single = _as_poses(poses)
    d = cable_lengths(x, robot, "simplified") - cable_lengths(x, robot, "extended")
    return d[0] if single else d
