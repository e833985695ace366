"""Kinematic calibration: anchor points, platform points and length offsets, thesis §4.2.1.

Data: ``N`` platform poses from a motion-capture system, ``x_j = [r_j, nu_j]`` (position of
the marker-body frame origin in ``K_W`` in m, roll-pitch-yaw of :mod:`cdpr.rotations` in
rad), and the ``m`` encoder cable lengths ``rho_ij`` (m) read at the same instants.

Model (the simplified kinematics (2.6)--(2.7), as the thesis calibrates with)::

    rho_ij = || a_i - r_j - R(nu_j) b_i || + delta_i  + noise

with the anchor point ``a_i`` (``K_W``, m), the platform point ``b_i`` (``K_P``, m) and the
encoder length offset ``delta_i`` (m): a drive reports ``l_home - (r_D/n) theta``, so a home
length computed from a wrong geometry shifts every reading of that cable by a constant.
The parameters of cable ``i`` are ``phi_i = [a_i, b_i, delta_i]`` (7 values, in this order,
named ``a_i.x, a_i.y, a_i.z, b_i.x, b_i.y, b_i.z, offset_i`` with the cable index
``i = 0 .. m-1`` of the robot file and the recording columns).  The Jacobian of all lengths
with respect to all parameters (4.26) is block diagonal (cable ``i``'s length depends on
``phi_i`` only: the ``blkdiag`` of (4.27)).

**Errors in variables** (``refine_poses=True``, the default).  The thesis's regression takes
the motion-capture poses as exact; then their noise (0.5 mm per marker, §4.2) goes straight
into the lengths and limits the anchors to a few millimetres from 50 poses (the offsets
make it worse: a pseudo-range problem seen from each anchor through a narrow cone).  With
8 cables for 6 degrees of freedom the encoders pin each pose far better than the cameras
do, so the true poses ``x_j`` are estimated too, tied to the measured ones by their
standard deviations: the weighted residuals are ``(rho_ij - l_i(x_j)) / s_l`` and
``(x_meas,j - x_j) / w`` (``w`` = ``pose_std`` per axis, ``angle_std`` per angle).  The
poses are eliminated from the normal equations per pose (a 6x6 Schur complement each), so
the step costs a ``7 m`` square solve whatever ``N``.  ``refine_poses=False`` is the plain
regression of the thesis (and then separates per cable).

Two estimators:

``gauss-newton``
    the regression (4.23)--(4.25): linearise at ``phi_k``, ``Delta y = Xi_k Delta phi``, and
    step by the damped pseudo-inverse of the footnote to (4.25),
    ``Delta phi = (Xi^T Xi + eps I)^-1 Xi^T Delta y`` with ``eps = damping * tr(.)/p`` on the
    reduced (pose-eliminated) system (``damping << 1``; it only matters along directions
    the poses do not excite, where it keeps the nominal value).  A step that increases the
    residual is halved (at most 30 times); iteration stops when the step is below ``xtol``.
``bounded``
    the box-constrained least-squares form (4.28)--(4.29).  (4.28) is printed as
    ``sum_j rho_ij - ||a_i - r - R b_i||^2``; the intended (and implemented) objective is
    the sum of squared length residuals ``sum_j (rho_ij - ||a_i - r_j - R_j b_i|| -
    delta_i)^2`` (weighted, plus the pose terms above), minimised over the box (4.29)
    ``a_i in [a_lo, a_hi]``, ``b_i in [b_lo, b_hi]`` (and ``delta_i`` in its own box) with
    :func:`scipy.optimize.least_squares` (trust-region reflective) on the geometry alone,
    the poses projected out (variable projection: for every trial geometry the optimal
    poses, Kaufman's projected Jacobian).  Default box: nominal +- ``anchor_margin``,
    ``platform_margin``, ``offset_margin``.

**Standard errors.**  ``cov(phi) = s^2 S^-1`` at the solution, with ``S`` the information
of the geometry after eliminating the poses (the Schur complement; ``Xi^T Xi / s_l^2``
without refinement) and the variance of unit weight ``s^2 = RSS / (N m - 7 m)`` (per
cable, ``RSS_i / (N - 7)``, without refinement), so only the ratios of the given noise
levels matter.  Computed from the eigen-decomposition of the column-scaled ``S``;
parameters in a direction the poses do not excite get an infinite standard error.

**Identifiability.**  The information ``S`` is scaled to unit diagonal (the parameters
share the unit m, but this makes the test independent of how much each is excited) and
decomposed; a relative singular value (square root of the relative eigenvalue) below
``rcond`` is a direction the poses do not excite at all, and every parameter with more
than 30 % of its unit vector in that subspace is named (a basis-free test).  A parameter
whose standard error exceeds ``max_se`` (m) is reported as weakly identified (noise-limited:
e.g. orientation noise is all that tells ``a_i`` from ``b_i`` when the platform only
translates).  Each issue becomes an
:class:`IdentifiabilityIssue` in the result and one :class:`IdentifiabilityWarning`.

Typical unexcited sets: pure translations (``R = I`` in every pose) leave ``a_i - b_i``
only, so ``a_i + d, b_i + d`` is unobservable (3 directions per cable); poses all at one
point leave one combination per cable; motion along one axis also couples the offset with
the other coordinates.

**Gauge and what is fixed.**  The poses are given in the robot frame ``K_W`` (the
motion-capture frame is registered to it), and ``b_i`` are expressed in the marker-body
frame that the motion capture tracks, which *is* ``K_P`` here.  Then a rigid motion of all
``a_i`` and ``b_i`` together changes the lengths and is identifiable; were the
motion-capture frame free (unregistered), its 6 pose parameters would be a gauge freedom
of the ``a_i`` (and those of the body frame of the ``b_i``) and one would have to fix them.
The refined poses do not reopen that freedom: their prior ties them to the motion-capture
frame (a common rigid motion of poses and anchors would change every ``x_meas - x``).
Nothing is fixed by default; ``estimate_offsets=False`` fixes ``delta_i = 0`` (encoders
homed on a calibrated fixture).  The offsets couple with each ``a_i`` along the mean cable
direction (moving ``a_i`` along the cable and changing ``delta_i`` by the same amount is
invisible to first order for a single pose): only the change of cable direction across the
poses separates them, so spread the poses.

The corrected robot is :meth:`KinematicCalibration.robot`; the offsets are encoder-homing
data, not part of a :class:`~cdpr.config.RobotConfig`, and are reported only (subtract them
from the measured lengths).

``cdpr calibrate kinematic RECORDING --robot ROBOT`` is the command line (:func:`add_parser`).
"""

from __future__ import annotations

import argparse
import json
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from scipy.optimize import least_squares

from cdpr.config import RobotConfig, RobotConfigError, load_robot
from cdpr.kinematics import cable_lengths
from cdpr.recording import Recording, RecordingError, read_recording
from cdpr.rotations import euler_rates_to_world_rates, matrix_to_rpy, rpy_to_matrix
from cdpr.types import FloatArray

__all__ = [
    "Method",
    "IdentifiabilityWarning",
    "IdentifiabilityIssue",
    "KinematicCalibration",
    "parameter_names",
    "model_lengths",
    "length_jacobian",
    "calibrate_kinematics",
    "calibration_data_from_recording",
    "perturbed_robot",
    "mocap_pose",
    "simulate_calibration_data",
    "add_parser",
    "cmd_calibrate_kinematic",
]

Method = Literal["gauss-newton", "bounded"]
_METHODS = ("gauss-newton", "bounded")
_P = 7  # parameters per cable: a (3), b (3), offset
_COMPONENTS = ("x", "y", "z")


class IdentifiabilityWarning(UserWarning):
    """The calibration poses do not excite some parameters; the message names them."""


def parameter_names(m: int) -> list[str]:
    """Names of the ``7 m`` parameters in the order of the result's vectors:
    ``a_i.x, a_i.y, a_i.z, b_i.x, b_i.y, b_i.z, offset_i`` for ``i = 0 .. m-1``."""
    names: list[str] = []
    for i in range(m):
        names += [f"a_{i}.{c}" for c in _COMPONENTS]
        names += [f"b_{i}.{c}" for c in _COMPONENTS]
        names.append(f"offset_{i}")
    return names


@dataclass(frozen=True)
class IdentifiabilityIssue:
    """Parameters that the poses do not (or hardly) excite.

    Attributes
    ----------
    cables : the cable indices ``i`` (0-based) concerned
    parameters : names of the parameters concerned (:func:`parameter_names`)
    kind : ``"unidentifiable"`` (a direction with relative singular value below ``rcond``:
        the data say nothing about it) or ``"weak"`` (standard error above ``max_se``)
    singular_value : the relative singular value (square root of the relative eigenvalue of
        the column-scaled information matrix) of the direction involved
    standard_error : the largest standard error among ``parameters`` in m (inf when
        unidentifiable)
    """

    cables: tuple[int, ...]
    parameters: tuple[str, ...]
    kind: Literal["unidentifiable", "weak"]
    singular_value: float
    standard_error: float

    def message(self) -> str:
        """One plain-language sentence."""
        names = ", ".join(self.parameters)
        which = "cable" + ("s " if len(self.cables) > 1 else " ") + ", ".join(map(str, self.cables))
        if self.kind == "unidentifiable":
            return (
                f"{which}: the poses do not excite {names} (relative singular value "
                f"{self.singular_value:.1e} of the scaled Jacobian): they keep their nominal values "
                f"and are not calibrated; add poses with more rotation and spread"
            )
        return (
            f"{which}: {names} weakly identified (standard error up to "
            f"{self.standard_error * 1e3:.3g} mm, relative singular value {self.singular_value:.1e}); "
            f"the poses hardly excite them"
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "cables": list(self.cables),
            "parameters": list(self.parameters),
            "kind": self.kind,
            "singular_value": self.singular_value,
            "standard_error_m": _json_float(self.standard_error),
            "message": self.message(),
        }


def _json_float(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


@dataclass(frozen=True)
class KinematicCalibration:
    """Result of :func:`calibrate_kinematics` (SI units: m; frames as in the module docstring).

    Attributes
    ----------
    method : ``"gauss-newton"`` or ``"bounded"``
    nominal : the robot the calibration started from
    anchors, platform_points : (m, 3) estimated ``a_i`` (``K_W``) and ``b_i`` (``K_P``)
    offsets : (m,) estimated encoder length offsets ``delta_i`` (measured minus geometric length)
    anchors_se, platform_points_se, offsets_se : standard errors of the above (inf: not excited)
    covariance : (m, 7, 7) parameter covariance per cable, order of :func:`parameter_names`
    sigma : (m,) residual standard deviation ``s_i`` per cable, m
    residual_rms_before, residual_rms : (m,) RMS length residual at the nominal and the
        estimated parameters (nominal offsets 0), m
    condition : (m,) condition number of each cable's scaled Jacobian
    iterations : Gauss--Newton iterations (largest over the cables) or function evaluations
    converged : every cable met the stopping tolerance
    at_bounds : parameter names that ended on their box (bounded method)
    identifiability : the :class:`IdentifiabilityIssue` found
    n_poses : number of poses used
    estimate_offsets : whether the offsets were estimated (else fixed at 0)
    refine_poses : whether the poses were estimated too (errors in variables)
    poses : (N, 6) the poses the lengths were fitted at: the refined poses, or the measured
        ones without refinement
    pose_correction_rms : (6,) RMS of refined minus measured pose per component (m, rad)
    """

    method: str
    nominal: RobotConfig
    anchors: FloatArray
    platform_points: FloatArray
    offsets: FloatArray
    anchors_se: FloatArray
    platform_points_se: FloatArray
    offsets_se: FloatArray
    covariance: FloatArray
    sigma: FloatArray
    residual_rms_before: FloatArray
    residual_rms: FloatArray
    condition: FloatArray
    iterations: int
    converged: bool
    n_poses: int
    estimate_offsets: bool
    refine_poses: bool
    poses: FloatArray
    pose_correction_rms: FloatArray
    at_bounds: tuple[str, ...] = ()
    identifiability: tuple[IdentifiabilityIssue, ...] = field(default_factory=tuple)

    @property
    def m(self) -> int:
        """Number of cables."""
        return int(self.anchors.shape[0])

    @property
    def identifiable(self) -> bool:
        """No parameter was found unexcited or weakly identified."""
        return not self.identifiability

    @property
    def parameters(self) -> FloatArray:
        """All ``7 m`` parameters as one vector in the order of :func:`parameter_names`."""
        return np.column_stack([self.anchors, self.platform_points, self.offsets]).reshape(-1)

    @property
    def standard_errors(self) -> FloatArray:
        """Standard errors of :attr:`parameters` (m; inf where the poses do not excite)."""
        return np.column_stack([self.anchors_se, self.platform_points_se, self.offsets_se]).reshape(-1)

    def unexcited_parameters(self) -> list[str]:
        """Names of every parameter in an identifiability issue."""
        out: list[str] = []
        for iss in self.identifiability:
            out += [n for n in iss.parameters if n not in out]
        return out

    def robot(self, name: str | None = None) -> RobotConfig:
        """The nominal robot with the estimated anchors and platform points (validated).

        The offsets are not part of a robot file; see :attr:`offsets`.
        """
        r = self.nominal.replace(
            anchors=self.anchors.tolist(),
            platform_points=self.platform_points.tolist(),
            source=(self.nominal.source + "; " if self.nominal.source else "")
            + f"kinematic calibration ({self.method}, {self.n_poses} poses, thesis §4.2.1)",
        )
        return r if name is None else r.replace(name=name)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary (m)."""

        def arr(a: FloatArray) -> list[Any]:
            return [_json_float(float(v)) if np.ndim(v) == 0 else arr(v) for v in a]

        return {
            "method": self.method,
            "robot": self.nominal.name,
            "n_poses": self.n_poses,
            "estimate_offsets": self.estimate_offsets,
            "refine_poses": self.refine_poses,
            "pose_correction_rms": arr(self.pose_correction_rms),
            "anchors_m": arr(self.anchors),
            "anchors_se_m": arr(self.anchors_se),
            "platform_points_m": arr(self.platform_points),
            "platform_points_se_m": arr(self.platform_points_se),
            "offsets_m": arr(self.offsets),
            "offsets_se_m": arr(self.offsets_se),
            "anchor_change_m": arr(np.linalg.norm(self.anchors - self.nominal.a, axis=1)),
            "platform_point_change_m": arr(np.linalg.norm(self.platform_points - self.nominal.b, axis=1)),
            "residual_rms_before_m": arr(self.residual_rms_before),
            "residual_rms_m": arr(self.residual_rms),
            "sigma_m": arr(self.sigma),
            "condition": arr(self.condition),
            "iterations": self.iterations,
            "converged": self.converged,
            "at_bounds": list(self.at_bounds),
            "identifiable": self.identifiable,
            "identifiability": [i.to_dict() for i in self.identifiability],
        }


# --- the model ---------------------------------------------------------------------------------
def _check_inputs(
    robot: RobotConfig, poses: npt.ArrayLike, lengths: npt.ArrayLike
) -> tuple[FloatArray, FloatArray]:
    x = np.asarray(poses, dtype=float)
    y = np.asarray(lengths, dtype=float)
    m = robot.m
    if x.ndim != 2 or x.shape[1] != 6:
        raise ValueError(
            f"poses: expected shape (N, 6) [x, y, z, roll, pitch, yaw] in m and rad, got {x.shape}"
        )
    if y.ndim != 2 or y.shape[1] != m:
        raise ValueError(
            f"lengths: expected shape (N, {m}) (one column per cable of {robot.name}), got {y.shape}"
        )
    if y.shape[0] != x.shape[0]:
        raise ValueError(f"poses has {x.shape[0]} rows but lengths has {y.shape[0]}: one pose per sample")
    for name, arr in (("poses", x), ("lengths", y)):
        bad = np.argwhere(~np.isfinite(arr))
        if bad.size:
            r, c = (int(v) for v in bad[0])
            raise ValueError(
                f"{name}: non-finite value {arr[r, c]} at row {r}, column {c} "
                f"({bad.shape[0]} non-finite entries in all); drop or repair those samples"
            )
    if np.any(y <= 0):
        r, c = (int(v) for v in np.argwhere(y <= 0)[0])
        raise ValueError(f"lengths: cable lengths must be > 0 m, got {y[r, c]} at row {r}, column {c}")
    return x, y


def _geometry(poses: FloatArray, a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Lengths (N, m), unit vectors ``u`` (N, m, 3) along ``a - r - R b`` and ``R b`` (N, m, 3)."""
    R = rpy_to_matrix(poses[:, 3:])
    Rb = np.einsum("nij,mj->nmi", R, b)
    v = a[None] - poses[:, None, :3] - Rb
    l = np.linalg.norm(v, axis=-1)
    return l, v / l[..., None], Rb


def model_lengths(
    poses: npt.ArrayLike, anchors: npt.ArrayLike, platform_points: npt.ArrayLike, offsets: npt.ArrayLike = 0.0
) -> FloatArray:
    """Modelled encoder lengths ``||a_i - r_j - R_j b_i|| + delta_i`` (N, m), m, thesis (2.7).

    ``poses`` (N, 6) in ``K_W`` (m, rad), ``anchors`` (m, 3) ``K_W``, ``platform_points``
    (m, 3) ``K_P``, ``offsets`` (m,) or scalar, m.  Equal to
    :func:`cdpr.kinematics.cable_lengths` (simplified) plus the offsets.
    """
    x = np.atleast_2d(np.asarray(poses, dtype=float))
    l, _, _ = _geometry(x, np.asarray(anchors, dtype=float), np.asarray(platform_points, dtype=float))
    out: FloatArray = l + np.asarray(offsets, dtype=float)
    return out


def length_jacobian(
    poses: npt.ArrayLike, anchors: npt.ArrayLike, platform_points: npt.ArrayLike
) -> FloatArray:
    """Per-cable blocks of the regression matrix (4.26), (m, N, 7).

    Row ``j`` of block ``i`` is ``d rho_ij / d [a_i, b_i, delta_i] = [u^T, -(R_j^T u)^T, 1]``
    with ``u`` the unit vector along ``a_i - r_j - R_j b_i``.
    """
    x = np.atleast_2d(np.asarray(poses, dtype=float))
    G, _, _ = _jacobians(x, np.asarray(anchors, dtype=float), np.asarray(platform_points, dtype=float))
    out: FloatArray = np.ascontiguousarray(G.transpose(1, 0, 2))
    return out


def _jacobians(poses: FloatArray, a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``d l / d [a, b, delta]`` (N, m, 7), ``d l / d x`` (N, m, 6) and the lengths (N, m).

    The pose derivative is the inverse-kinematics Jacobian (2.12)--(2.13) with the
    world angular velocity mapped to roll-pitch-yaw rates, ``omega = E(nu) nu_dot`` (2.9).
    """
    R = rpy_to_matrix(poses[:, 3:])
    Rb = np.einsum("nij,mj->nmi", R, b)
    v = a[None] - poses[:, None, :3] - Rb
    l = np.linalg.norm(v, axis=-1)
    u = v / l[..., None]
    db = -np.einsum("nji,nmj->nmi", R, u)  # -(R^T u)
    G = np.concatenate([u, db, np.ones(u.shape[:2] + (1,))], axis=-1)
    E = euler_rates_to_world_rates(poses[:, 3:])
    dl_dw = -np.cross(Rb, u)
    F = np.concatenate([-u, np.einsum("nmk,nkj->nmj", dl_dw, E)], axis=-1)
    return G, F, l


class _Problem:
    """The weighted least-squares problem in the unknowns ``[phi_free (m p), x (N, 6)]``.

    Residuals: ``e_L = (rho - l(x, phi)) / s_l`` (N, m) and, with pose refinement
    (errors in variables), ``e_x = (x_meas - x) / w`` (N, 6) with ``w`` the motion-capture
    standard deviations of position and angles.
    """

    def __init__(
        self,
        poses: FloatArray,
        rho: FloatArray,
        start: FloatArray,
        free: npt.NDArray[np.bool_],
        refine: bool,
        pose_std: float,
        angle_std: float,
        length_std: float,
    ) -> None:
        self.xm = poses
        self.rho = rho
        self.start = start  # (m, 7), holds the fixed values
        self.free = free
        self.pf = int(free.sum())
        self.m = rho.shape[1]
        self.N = poses.shape[0]
        self.refine = refine
        self.w = np.array([pose_std] * 3 + [angle_std] * 3)
        self.sl = length_std
        self.P = self.m * self.pf

    def split(self, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
        phi = self.start.copy()
        phi[:, self.free] = theta[: self.P].reshape(self.m, self.pf)
        x = theta[self.P :].reshape(self.N, 6) if self.refine else self.xm
        return phi, x

    def theta0(self, phi: FloatArray) -> FloatArray:
        parts = [phi[:, self.free].reshape(-1)]
        if self.refine:
            parts.append(self.xm.reshape(-1))
        return np.concatenate(parts)

    def residual(self, theta: FloatArray) -> FloatArray:
        phi, x = self.split(theta)
        eL = (self.rho - model_lengths(x, phi[:, 0:3], phi[:, 3:6], phi[:, 6])) / self.sl
        if not self.refine:
            return eL.reshape(-1)
        return np.concatenate([eL.reshape(-1), ((self.xm - x) / self.w).reshape(-1)])

    def blocks(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """Weighted Jacobian pieces: ``g = dl/dphi_free / s_l`` (N, m, p), ``f = dl/dx / s_l``
        (N, m, 6), the residuals ``e_L`` (N, m), ``e_x`` (N, 6) and the lengths."""
        phi, x = self.split(theta)
        G, F, l = _jacobians(x, phi[:, 0:3], phi[:, 3:6])
        eL = (self.rho - l - phi[None, :, 6]) / self.sl
        ex = (self.xm - x) / self.w if self.refine else np.zeros((self.N, 6))
        return G[:, :, self.free] / self.sl, F / self.sl, eL, ex, l

    def fixed_pose_jacobian(self, theta: FloatArray) -> FloatArray:
        """Jacobian (N m, P) of :meth:`residual` without pose refinement."""
        g, _, _, _, _ = self.blocks(theta)
        J = np.zeros((self.N, self.m, self.P))
        for i in range(self.m):
            J[:, i, i * self.pf : (i + 1) * self.pf] = -g[:, i]
        return J.reshape(-1, self.P)

    def pose_fit(self, phi: FloatArray, x0: FloatArray, iterations: int = 20) -> FloatArray:
        """The poses (N, 6) that minimise ``||e_L||^2 + ||e_x||^2`` for fixed ``phi``: one small
        Gauss--Newton problem per pose (6 unknowns, ``m`` lengths and 6 pose readings), batched."""
        x = x0.copy()
        W2 = np.diag(1.0 / self.w**2)[None]
        for _ in range(iterations):
            _, F, l = _jacobians(x, phi[:, 0:3], phi[:, 3:6])
            f = F / self.sl
            eL = (self.rho - l - phi[None, :, 6]) / self.sl
            ex = (self.xm - x) / self.w
            H = np.einsum("nma,nmb->nab", f, f) + W2
            g = np.einsum("nma,nm->na", f, eL) + ex / self.w
            dx = np.linalg.solve(H, g[..., None])[..., 0]
            x = x + dx
            if float(np.max(np.abs(dx))) < 1e-13:
                break
        return x

    def projected(self, phi_free: FloatArray, x0: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Variable projection: residual and Jacobian in ``phi`` alone, the poses at their
        optimum (Kaufman's form: the geometry Jacobian projected off the pose Jacobian).
        Returns ``(residual (N (m + 6),), jacobian (N (m + 6), P), poses (N, 6))``."""
        phi = self.start.copy()
        phi[:, self.free] = phi_free.reshape(self.m, self.pf)
        x = self.pose_fit(phi, x0)
        G, F, l = _jacobians(x, phi[:, 0:3], phi[:, 3:6])
        N, m, pf = self.N, self.m, self.pf
        eL = (self.rho - l - phi[None, :, 6]) / self.sl
        ex = (self.xm - x) / self.w
        # per pose j the residual rows [e_L (m); e_x (6)] and their Jacobians
        Jx = np.concatenate([-F / self.sl, np.broadcast_to(-np.diag(1.0 / self.w), (N, 6, 6))], axis=1)
        Jp = np.zeros((N, m + 6, self.P))
        g = -G[:, :, self.free] / self.sl  # (N, m, pf)
        for i in range(m):
            Jp[:, i, i * pf : (i + 1) * pf] = g[:, i]
        K = np.linalg.inv(np.einsum("nra,nrb->nab", Jx, Jx))
        KT = K @ np.einsum("nsb,nsp->nbp", Jx, Jp)  # (N, 6, P)
        Jp = Jp - Jx @ KT
        r = np.concatenate([eL, ex], axis=1)
        return r.reshape(-1), Jp.reshape(-1, self.P), x

    def normal(self, theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """Reduced normal equations of the Gauss--Newton step (4.25) with the poses eliminated.

        Returns the Schur complement ``S`` (P, P) (the information of ``phi`` after the poses),
        its right-hand side, the pose blocks' inverses ``K`` (N, 6, 6), the couplings ``C``
        (N, P, 6) and the pose right-hand sides (N, 6).
        """
        g, f, eL, ex, _ = self.blocks(theta)
        N, m, pf = self.N, self.m, self.pf
        Hgg = np.einsum("nmp,nmq->mpq", g, g)  # (m, p, p)
        bg = np.einsum("nmp,nm->mp", g, eL).reshape(-1)
        S = np.zeros((self.P, self.P))
        for i in range(m):
            sl = slice(i * pf, (i + 1) * pf)
            S[sl, sl] = Hgg[i]
        if not self.refine:
            return S, bg, np.zeros((N, 6, 6)), np.zeros((N, self.P, 6)), np.zeros((N, 6))
        C = np.einsum("nmp,nma->nmpa", g, f).reshape(N, self.P, 6)
        Hxx = np.einsum("nma,nmb->nab", f, f) + np.diag(1.0 / self.w**2)[None]
        bx = np.einsum("nma,nm->na", f, eL) + ex / self.w
        K = np.linalg.inv(Hxx)
        CK = np.einsum("npa,nab->npb", C, K)
        S = S - np.einsum("npb,nqb->pq", CK, C)
        rhs = bg - np.einsum("npb,nb->p", CK, bx)
        return S, rhs, K, C, bx

    def step(self, theta: FloatArray, damping: float) -> FloatArray:
        """The damped Gauss--Newton step: ``eps = damping tr(S)/P`` on the reduced system."""
        S, rhs, K, C, bx = self.normal(theta)
        eps = damping * float(np.trace(S)) / S.shape[0]
        dg = np.linalg.solve(S + eps * np.eye(S.shape[0]), rhs)
        if not self.refine:
            return dg
        dx = np.einsum("nab,nb->na", K, bx - np.einsum("npa,p->na", C, dg))
        return np.concatenate([dg, dx.reshape(-1)])


def _gauss_newton(
    prob: _Problem, theta: FloatArray, damping: float, max_iterations: int, xtol: float
) -> tuple[FloatArray, int, bool]:
    """Damped Gauss--Newton (4.23)--(4.25) with step halving; returns the solution."""
    r = prob.residual(theta)
    cost = float(r @ r)
    for it in range(1, max_iterations + 1):
        step = prob.step(theta, damping)
        t = 1.0
        for _ in range(30):
            cand = theta + t * step
            r_new = prob.residual(cand)
            cost_new = float(r_new @ r_new)
            if np.isfinite(cost_new) and cost_new <= cost * (1.0 + 1e-12):
                break
            t *= 0.5
        else:
            return theta, it, True  # no descent along the step: a (local) minimum
        theta = cand
        small = float(np.max(np.abs(t * step[: prob.P]))) < xtol
        done = small or cost - cost_new <= 1e-14 * max(cost, 1e-300)
        cost = cost_new
        if done:
            return theta, it, True
    return theta, max_iterations, False


def _uncertainty(
    prob: _Problem, theta: FloatArray, rcond: float, max_se: float
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, list[IdentifiabilityIssue]]:
    """Covariance (P, P), standard errors (m, 7), per-cable sigma and condition, and issues."""
    S, _, _, _, _ = prob.normal(theta)
    _, _, eL, ex, _ = prob.blocks(theta)
    m, pf, N = prob.m, prob.pf, prob.N
    names_all = parameter_names(m)
    free_idx = np.flatnonzero(prob.free)
    names = [names_all[_P * i + int(k)] for i in range(m) for k in free_idx]
    if prob.refine:
        dof = N * m - prob.P
        s2 = np.full(m, float((eL**2).sum() + (ex**2).sum()) / dof) if dof > 0 else np.full(m, np.nan)
    else:
        dof = N - pf
        s2 = (eL**2).sum(axis=0) / dof if dof > 0 else np.full(m, np.nan)
    scale_s = np.repeat(np.sqrt(s2), pf)  # per parameter: sigma of unit weight of its cable
    d = np.sqrt(np.clip(np.diag(S), 0.0, None))
    zero = d <= 1e-12 * max(1.0, float(d.max(initial=0.0)))
    dd = np.where(zero, 1.0, d)
    Ss = S / np.outer(dd, dd)
    lam, V = np.linalg.eigh(Ss)
    lam = np.clip(lam, 0.0, None)
    lam_max = float(lam.max(initial=0.0))
    s_rel = np.sqrt(lam / lam_max) if lam_max > 0 else np.zeros_like(lam)
    good = s_rel > rcond
    inv = np.where(good, 1.0 / np.where(good, lam, 1.0), 0.0)
    cov_scaled = (V * inv) @ V.T
    cov = cov_scaled / np.outer(dd, dd) * np.outer(scale_s, scale_s)
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    issues: list[IdentifiabilityIssue] = []
    # share of each parameter in the unexcited subspace (independent of the basis chosen in it)
    null_share = np.sqrt(np.sum(V[:, ~good] ** 2, axis=1))
    unexcited = (null_share > 0.3) | zero
    se[unexcited] = np.inf
    flagged = {int(q) for q in np.flatnonzero(unexcited)}
    s_null = float(s_rel[~good].min()) if np.any(~good) else 0.0
    for i in range(m):
        members = [q for q in range(i * pf, (i + 1) * pf) if q in flagged]
        if members:
            issues.append(
                IdentifiabilityIssue((i,), tuple(names[q] for q in members), "unidentifiable", s_null, np.inf)
            )
    for i in range(m):
        weak = [
            q
            for q in range(i * pf, (i + 1) * pf)
            if q not in flagged and np.isfinite(se[q]) and se[q] > max_se
        ]
        if weak:
            # relative information left for the parameter once the others are estimated
            cond_info = [1.0 / max(float(cov_scaled[q, q]) * lam_max, 1e-300) for q in weak]
            issues.append(IdentifiabilityIssue(
                (i,), tuple(names[q] for q in weak), "weak", float(np.sqrt(min(cond_info))),
                float(max(se[q] for q in weak)),
            ))  # fmt: skip
    se_full = np.zeros((m, _P))
    se_full[:, prob.free] = se.reshape(m, pf)
    cond = np.empty(m)
    for i in range(m):
        sl = slice(i * pf, (i + 1) * pf)
        w = np.clip(np.linalg.eigvalsh(Ss[sl, sl]), 0.0, None)
        cond[i] = math.sqrt(w.max() / w.min()) if w.min() > 0 else math.inf
    return cov, se_full, np.sqrt(s2) * prob.sl, cond, issues


def _default_bounds(
    robot: RobotConfig, anchor_margin: float, platform_margin: float, offset_margin: float
) -> tuple[FloatArray, FloatArray]:
    nominal = np.column_stack([robot.a, robot.b, np.zeros(robot.m)])
    margin = np.array([anchor_margin] * 3 + [platform_margin] * 3 + [offset_margin])
    return nominal - margin, nominal + margin


def calibrate_kinematics(
    robot: RobotConfig,
    poses: npt.ArrayLike,
    lengths: npt.ArrayLike,
    *,
    method: Method = "gauss-newton",
    estimate_offsets: bool = True,
    refine_poses: bool = True,
    pose_std: float = 3e-4,
    angle_std: float = 1.5e-3,
    length_std: float = 1e-5,
    damping: float = 1e-9,
    max_iterations: int = 50,
    xtol: float = 1e-10,
    bounds: tuple[npt.ArrayLike, npt.ArrayLike] | None = None,
    anchor_margin: float = 0.05,
    platform_margin: float = 0.05,
    offset_margin: float = 0.1,
    rcond: float = 1e-6,
    max_se: float = 5e-3,
    warn: bool = True,
) -> KinematicCalibration:
    """Estimate ``a_i``, ``b_i`` and the length offsets ``delta_i``, thesis §4.2.1.

    Parameters
    ----------
    robot : the nominal robot (start values, and the robot the result corrects)
    poses : (N, 6) motion-capture poses ``[r m, roll-pitch-yaw rad]`` of ``K_P`` in ``K_W``
    lengths : (N, m) encoder cable lengths, m
    method : ``"gauss-newton"`` (4.23)--(4.27) or ``"bounded"`` (4.28)--(4.29)
    estimate_offsets : estimate ``delta_i``; ``False`` fixes them at 0
    refine_poses : errors in variables (default): the true poses are unknowns too, tied to
        the measured ones with the standard deviations ``pose_std`` (m, per axis) and
        ``angle_std`` (rad, per angle) and to the lengths with ``length_std`` (m).  ``False``
        takes the poses as exact, the plain regression of the thesis, which is limited by
        the motion-capture noise (a few mm from 50 poses at 0.5 mm); with 8 cables for 6
        degrees of freedom the encoders fix each pose far better than the cameras do.
    pose_std, angle_std, length_std : noise of the data; only their ratios shape the
        estimate, the overall scale is estimated from the residuals
    damping : relative damping ``eps`` of the pseudo-inverse (footnote to (4.25))
    max_iterations, xtol : Gauss--Newton stopping rule (iterations; largest step in m)
    bounds : ``(lower, upper)``, each (m, 7) in the parameter order ``[a_i, b_i, delta_i]``
        (m), for ``"bounded"``; default the nominal values +- the margins below
    anchor_margin, platform_margin, offset_margin : half widths of the default box, m
    rcond : relative singular value of the scaled information below which a direction
        counts as not excited at all
    max_se : standard error (m) above which a parameter counts as weakly identified
    warn : emit an :class:`IdentifiabilityWarning` per issue (they are in the result anyway)

    Returns
    -------
    KinematicCalibration

    Raises
    ------
    ValueError
        for wrong shapes, non-finite or non-positive data, too few poses, an unknown
        method or an empty box, naming the offending input.
    """
    if method not in _METHODS:
        raise ValueError(f"method: must be one of {_METHODS}, got {method!r}")
    x, y = _check_inputs(robot, poses, lengths)
    m = robot.m
    n = x.shape[0]
    free = np.ones(_P, dtype=bool)
    free[6] = estimate_offsets
    p = int(free.sum())
    if n <= p:
        raise ValueError(
            f"poses: {n} poses cannot determine {p} parameters per cable with a residual variance; "
            f"need at least {p + 1} (better 50 or more, spread over the workspace and rotated)"
        )
    for name, v in (("damping", damping), ("xtol", xtol), ("rcond", rcond), ("max_se", max_se)):
        if not (math.isfinite(v) and v >= 0):
            raise ValueError(f"{name}: must be finite and >= 0, got {v}")
    for name, v in (("pose_std", pose_std), ("angle_std", angle_std), ("length_std", length_std)):
        if not (math.isfinite(v) and v > 0):
            raise ValueError(f"{name}: must be finite and > 0, got {v}")
    if max_iterations < 1:
        raise ValueError(f"max_iterations: must be >= 1, got {max_iterations}")
    nominal = np.column_stack([robot.a, robot.b, np.zeros(m)])
    prob = _Problem(x, y, nominal, free, refine_poses, pose_std, angle_std, length_std)
    theta0 = prob.theta0(nominal)
    at_bounds: tuple[str, ...] = ()
    if method == "gauss-newton":
        theta, iters, ok = _gauss_newton(prob, theta0, damping, max_iterations, xtol)
    else:
        if bounds is None:
            lo, hi = _default_bounds(robot, anchor_margin, platform_margin, offset_margin)
        else:
            try:
                lo, hi = (np.broadcast_to(np.asarray(v, dtype=float), (m, _P)).copy() for v in bounds)
            except ValueError:
                raise ValueError(f"bounds: expected (lower, upper), each of shape ({m}, {_P})") from None
        bad = (hi <= lo) | ~np.isfinite(lo) | ~np.isfinite(hi)
        bad[:, 6] &= estimate_offsets
        if np.any(bad):
            k = int(np.flatnonzero(bad.reshape(-1))[0])
            raise ValueError(f"bounds: need finite lower < upper, violated for {parameter_names(m)[k]}")
        lo_t = lo[:, free].reshape(-1)
        hi_t = hi[:, free].reshape(-1)
        span = hi_t - lo_t
        start = np.clip(theta0[: prob.P], lo_t + 1e-9 * span, hi_t - 1e-9 * span)
        poses_now = [x.copy()]
        cache: dict[bytes, tuple[FloatArray, FloatArray]] = {}

        def projected(q: FloatArray) -> tuple[FloatArray, FloatArray]:
            key = q.tobytes()
            if key not in cache:
                cache.clear()
                r, J, xs = prob.projected(q, poses_now[0])
                poses_now[0] = xs
                cache[key] = (r, J)
            return cache[key]

        def fun(q: FloatArray) -> FloatArray:
            return projected(q)[0] if refine_poses else prob.residual(q)

        def jac(q: FloatArray) -> FloatArray:
            return projected(q)[1] if refine_poses else prob.fixed_pose_jacobian(q)

        sol = least_squares(
            fun, start, jac=jac, bounds=(lo_t, hi_t), method="trf", x_scale="jac",
            xtol=1e-12, ftol=1e-12, gtol=1e-10, max_nfev=max(50, 4 * max_iterations),
        )  # fmt: skip
        theta = sol.x
        if refine_poses:
            phi_b = nominal.copy()
            phi_b[:, free] = sol.x.reshape(m, p)
            theta = np.concatenate([sol.x, prob.pose_fit(phi_b, poses_now[0]).reshape(-1)])
        iters, ok = int(sol.nfev), bool(sol.success)
        names_free = [parameter_names(m)[_P * i + int(k)] for i in range(m) for k in np.flatnonzero(free)]
        at_bounds = tuple(names_free[q] for q in np.flatnonzero(sol.active_mask != 0))
    phi, x_hat = prob.split(theta)
    cov, se, sigma, cond, issues = _uncertainty(prob, theta, rcond, max_se)
    l_fit = model_lengths(x_hat, phi[:, 0:3], phi[:, 3:6], phi[:, 6])
    before = np.sqrt(np.mean((y - model_lengths(x, robot.a, robot.b)) ** 2, axis=0))
    cov_blocks = np.zeros((m, _P, _P))
    for i in range(m):
        sl = slice(i * p, (i + 1) * p)
        cov_blocks[i][np.ix_(free, free)] = cov[sl, sl]
    if warn:
        for iss in issues:
            warnings.warn(iss.message(), IdentifiabilityWarning, stacklevel=2)
    return KinematicCalibration(
        method=method,
        nominal=robot,
        anchors=phi[:, 0:3],
        platform_points=phi[:, 3:6],
        offsets=phi[:, 6],
        anchors_se=se[:, 0:3],
        platform_points_se=se[:, 3:6],
        offsets_se=se[:, 6],
        covariance=cov_blocks,
        sigma=sigma,
        residual_rms_before=before,
        residual_rms=np.sqrt(np.mean((y - l_fit) ** 2, axis=0)),
        condition=cond,
        iterations=iters,
        converged=ok,
        n_poses=n,
        estimate_offsets=estimate_offsets,
        refine_poses=refine_poses,
        poses=x_hat.copy(),
        pose_correction_rms=np.sqrt(np.mean((x_hat - x) ** 2, axis=0)),
        at_bounds=at_bounds,
        identifiability=tuple(issues),
    )


# --- data ------------------------------------------------------------------------------------------
def calibration_data_from_recording(
    rec: Recording, max_samples: int | None = 2000, *, pose_channel: str = "mocap"
) -> tuple[FloatArray, FloatArray]:
    """Poses (N, 6) and encoder lengths (N, m) from a recording's ``mocap_0..5`` and
    ``length_i`` columns (:mod:`cdpr.recording`), thinned evenly to at most ``max_samples``
    rows.  Rows with a non-finite pose or length (a marker dropout) are left out.

    Raises :class:`ValueError` when the recording has no ``pose_channel`` or no usable row.
    """
    poses = rec.six(pose_channel)
    if poses is None:
        raise ValueError(
            f"recording has no motion-capture pose (columns {pose_channel}_0..5); kinematic calibration "
            "needs poses measured independently of the cable lengths"
        )
    lengths = np.asarray(rec.axis("length"), dtype=float)
    ok = np.all(np.isfinite(poses), axis=1) & np.all(np.isfinite(lengths), axis=1)
    if not np.any(ok):
        raise ValueError(f"recording: no row with a finite {pose_channel} pose and finite lengths")
    poses, lengths = poses[ok], lengths[ok]
    if max_samples is not None and poses.shape[0] > max_samples:
        idx = np.unique(np.linspace(0, poses.shape[0] - 1, max_samples).round().astype(int))
        poses, lengths = poses[idx], lengths[idx]
    return poses, lengths


def _read_plain_csv(path: Path) -> tuple[FloatArray, FloatArray]:
    """A CSV with a header of ``mocap_0..5`` (or ``x,y,z,roll,pitch,yaw``) and ``length_i``."""
    lines = [ln.strip() for ln in path.read_text(encoding="utf-8").splitlines()]
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    if len(lines) < 2:
        raise ValueError(f"{path}: need a header row and data rows")
    names = [c.strip() for c in lines[0].split(",")]
    try:
        table = np.array([[float(c) for c in ln.split(",")] for ln in lines[1:]], dtype=float)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    if table.ndim != 2 or table.shape[1] != len(names):
        raise ValueError(f"{path}: every data row must have {len(names)} values")
    col = {n: k for k, n in enumerate(names)}
    pose_cols = [f"mocap_{k}" for k in range(6)]
    if not all(c in col for c in pose_cols):
        pose_cols = ["x", "y", "z", "roll", "pitch", "yaw"]
    missing = [c for c in pose_cols if c not in col]
    if missing:
        raise ValueError(f"{path}: missing pose column '{missing[0]}' (mocap_0..5 or x,y,z,roll,pitch,yaw)")
    m = sum(1 for n in names if n.startswith("length_"))
    if m == 0 or any(f"length_{i}" not in col for i in range(m)):
        raise ValueError(f"{path}: need columns length_0 .. length_(m-1)")
    return table[:, [col[c] for c in pose_cols]], table[:, [col[f"length_{i}"] for i in range(m)]]


def perturbed_robot(
    robot: RobotConfig, anchor_std: float = 0.01, platform_std: float = 0.005, seed: int = 0
) -> RobotConfig:
    """A copy of ``robot`` with Gaussian errors (std in m) on every ``a_i`` and ``b_i``:
    the "true" robot of a simulated calibration (what the nominal file gets wrong)."""
    rng = np.random.default_rng(seed)
    a = robot.a + rng.normal(0.0, anchor_std, robot.a.shape)
    b = robot.b + rng.normal(0.0, platform_std, robot.b.shape)
    return robot.replace(anchors=a.tolist(), platform_points=b.tolist(), name=f"{robot.name}_true")


# a five-marker body on top of the platform (K_P, m): an asymmetric layout, as a
# motion-capture system needs to tell the markers apart (the thesis's MiCaRoSi carries five)
_MARKERS = np.array(
    [[0.20, 0.0, 0.13], [0.07, 0.19, 0.15], [-0.17, 0.10, 0.13], [-0.13, -0.15, 0.17], [0.09, -0.18, 0.14]]
)


def mocap_pose(markers_world: npt.ArrayLike, markers_body: npt.ArrayLike = _MARKERS) -> FloatArray:
    """Pose ``[r, roll-pitch-yaw]`` (6,) or (N, 6) of a marker body from its measured markers.

    ``markers_world`` (k, 3) or (N, k, 3) in ``K_W`` (m), ``markers_body`` (k, 3) in ``K_P``:
    the least-squares rigid fit (Kabsch/Umeyama, SVD of the cross-covariance), as a
    motion-capture system computes a body pose.
    """
    W = np.asarray(markers_world, dtype=float)
    single = W.ndim == 2
    W = W[None] if single else W
    B = np.asarray(markers_body, dtype=float)
    cw = W.mean(axis=1)
    cb = B.mean(axis=0)
    H = np.einsum("ki,nkj->nij", B - cb, W - cw[:, None])  # sum_k (b_k - cb)(w_k - cw)^T
    U, _, Vt = np.linalg.svd(H)
    det = np.sign(np.linalg.det(np.einsum("nji,nkj->nik", Vt, U)))
    D = np.zeros_like(H)
    D[:, 0, 0] = 1.0
    D[:, 1, 1] = 1.0
    D[:, 2, 2] = det
    R = np.einsum("nji,njk,nlk->nil", Vt, D, U)  # V D U^T
    r = cw - np.einsum("nij,j->ni", R, cb)
    out = np.column_stack([r, matrix_to_rpy(R)])
    return out[0] if single else out


def simulate_calibration_data(
    true_robot: RobotConfig,
    nominal_robot: RobotConfig,
    n_poses: int = 50,
    *,
    seed: int = 0,
    marker_noise: float = 5e-4,
    length_noise: float = 1e-5,
    max_angle: float = 0.35,
    home: npt.ArrayLike | None = None,
    markers: npt.ArrayLike = _MARKERS,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Motion-capture poses and encoder lengths of a robot whose geometry differs from the file.

    Poses are drawn uniformly in ``nominal_robot.workspace`` with roll, pitch and yaw
    uniform in ``+- max_angle`` rad.  The motion capture sees the ``markers`` (k, 3) (``K_P``,
    m; default five on top of the platform) with Gaussian noise ``marker_noise`` (m, per
    axis and marker: 0.5 mm is the thesis's Vicon accuracy, §4.2) and fits the body pose
    (:func:`mocap_pose`): about 0.3 mm per axis and 1.5 mrad per angle for the default.
    The encoders are homed at ``home`` (default: the workspace centre, level) with the
    *nominal* geometry, as the simulated drive does (:class:`cdpr.plant.Plant`): a reading is
    ``l_true(x) + l_nom(home) - l_true(home)`` plus Gaussian noise ``length_noise`` (m), so
    the true offsets are ``delta = l_nom(home) - l_true(home)``.  Lengths from
    :func:`cdpr.kinematics.cable_lengths` (simplified) of ``true_robot``.

    Returns ``(measured poses (N, 6), measured lengths (N, m), true offsets (m,), true
    poses (N, 6))``.
    """
    if n_poses < 1:
        raise ValueError(f"n_poses: must be >= 1, got {n_poses}")
    rng = np.random.default_rng(seed)
    ws = nominal_robot.workspace
    lo, hi = np.array(ws.min), np.array(ws.max)
    pos = lo + (hi - lo) * rng.random((n_poses, 3))
    ang = rng.uniform(-max_angle, max_angle, (n_poses, 3))
    x_true = np.column_stack([pos, ang])
    h = np.concatenate([(lo + hi) / 2, np.zeros(3)]) if home is None else np.asarray(home, dtype=float)
    delta = cable_lengths(h, nominal_robot) - cable_lengths(h, true_robot)
    lengths = cable_lengths(x_true, true_robot) + delta
    lengths = lengths + rng.normal(0.0, length_noise, lengths.shape)
    mk = np.asarray(markers, dtype=float)
    seen = x_true[:, None, :3] + np.einsum("nij,kj->nki", rpy_to_matrix(ang), mk)
    seen = seen + rng.normal(0.0, marker_noise, seen.shape)
    return mocap_pose(seen, mk), lengths, delta, x_true


# --- command line ----------------------------------------------------------------------------------
def add_parser(sub: Any) -> None:
    """Add ``calibrate`` (``kinematic``, ``drivetrain``) to the ``cdpr`` command's subparsers."""
    pc = sub.add_parser(
        "calibrate",
        help="kinematic calibration (mocap poses + encoder lengths) and drivetrain identification",
    )
    csub = pc.add_subparsers(dest="calibrate_command", required=True)
    pk = csub.add_parser(
        "kinematic",
        help="anchor points, platform points and length offsets from mocap poses (thesis §4.2.1)",
        description="Estimate a_i, b_i and the encoder length offsets from a recording (or CSV) with "
        "motion-capture poses (mocap_0..5) and encoder lengths (length_i), by damped Gauss-Newton "
        "(4.23)-(4.27) or bounded least squares (4.28)-(4.29); standard errors and identifiability "
        "warnings; --out writes the corrected robot file.  --demo simulates a perturbed robot instead.",
    )
    pk.add_argument("recording", nargs="?", default=None, help="recording (.cdpr, .parquet) or CSV")
    pk.add_argument("--robot", default=None, help="nominal robot: preset or YAML (default: the recording's)")
    pk.add_argument("--method", choices=_METHODS, default="gauss-newton")
    pk.add_argument("--no-offsets", action="store_true", help="fix the length offsets at 0")
    pk.add_argument("--max-samples", type=int, default=2000, help="thin the recording to this many rows")
    pk.add_argument("--margin", type=float, default=0.05, help="half width of the bounded box, m")
    pk.add_argument("--out", default=None, help="write the corrected robot YAML here")
    pk.add_argument("--demo", action="store_true", help="calibrate simulated data of a perturbed robot")
    pk.add_argument("--poses", type=int, default=50, help="--demo: number of poses")
    pk.add_argument("--seed", type=int, default=0, help="--demo: seed")
    pk.add_argument("--json", action="store_true", help="print one JSON object")
    pk.set_defaults(func=cmd_calibrate_kinematic)

    from calibration.drivetrain import add_drivetrain_parser

    add_drivetrain_parser(csub)


def _error(text: str) -> int:
    from rich.console import Console
    from rich.markup import escape

    Console(stderr=True).print(f"[bold red]error:[/] {escape(text)}", markup=True, highlight=False)
    return 2


def _load_for(args: argparse.Namespace) -> tuple[RobotConfig, FloatArray, FloatArray, RobotConfig | None]:
    """Nominal robot, poses, lengths and (demo only) the true robot."""
    if args.demo:
        nominal = load_robot(args.robot or "micarosi")
        true = perturbed_robot(nominal, seed=args.seed)
        poses, lengths, _, _ = simulate_calibration_data(true, nominal, args.poses, seed=args.seed + 1)
        return nominal, poses, lengths, true
    if args.recording is None:
        raise ValueError("give a RECORDING (or --demo)")
    path = Path(args.recording)
    try:
        rec = read_recording(path)
        poses, lengths = calibration_data_from_recording(rec, args.max_samples)
        robot_name = args.robot
        if robot_name is None:
            meta_robot = rec.meta.get("robot") or {}
            if not meta_robot:
                raise ValueError("the recording names no robot: give --robot")
            from cdpr.config import robot_from_dict

            return robot_from_dict(dict(meta_robot), f"recording {path}"), poses, lengths, None
        return load_robot(robot_name), poses, lengths, None
    except RecordingError:
        if path.suffix != ".csv":
            raise
        poses, lengths = _read_plain_csv(path)
        if args.robot is None:
            raise ValueError("a plain CSV names no robot: give --robot") from None
        return load_robot(args.robot), poses, lengths, None


def cmd_calibrate_kinematic(args: argparse.Namespace, con: Any) -> int:
    """``cdpr calibrate kinematic``: exit code 0 on success, 1 when the fit did not converge
    or left parameters unexcited, 2 for bad input."""
    try:
        robot, poses, lengths, true = _load_for(args)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", IdentifiabilityWarning)
            res = calibrate_kinematics(
                robot, poses, lengths, method=args.method, estimate_offsets=not args.no_offsets,
                anchor_margin=args.margin, platform_margin=args.margin, offset_margin=2 * args.margin,
            )  # fmt: skip
    except (ValueError, RecordingError, RobotConfigError, OSError) as e:
        return _error(str(e))
    d = res.to_dict()
    if true is not None:
        ea = np.linalg.norm(res.anchors - true.a, axis=1)
        eb = np.linalg.norm(res.platform_points - true.b, axis=1)
        d["demo"] = {
            "anchor_error_before_m": np.linalg.norm(robot.a - true.a, axis=1).tolist(),
            "anchor_error_m": ea.tolist(),
            "platform_point_error_before_m": np.linalg.norm(robot.b - true.b, axis=1).tolist(),
            "platform_point_error_m": eb.tolist(),
        }
    if args.out:
        out = Path(args.out)
        import yaml

        out.write_text(yaml.safe_dump(res.robot().model_dump(), sort_keys=False))
        d["out"] = str(out)
    if args.json:
        print(json.dumps(d))
    else:
        _print_table(res, con, d.get("demo"))
        if args.out:
            con.print(f"corrected robot written to {args.out}")
    return 0 if res.converged and res.identifiable else 1


def _print_table(res: KinematicCalibration, con: Any, demo: dict[str, Any] | None) -> None:
    from rich.table import Table

    t = Table(title=f"kinematic calibration of {res.nominal.name} ({res.method}, {res.n_poses} poses)")
    for c in ("cable", "a_i [m]", "+- [mm]", "b_i [m]", "+- [mm]", "offset [mm]", "rms before/after [mm]"):
        t.add_column(c, justify="right")
    if demo:
        t.add_column("error a/b vs truth [mm]", justify="right")
    for i in range(res.m):

        def fmt(v: FloatArray) -> str:
            return ", ".join(f"{x:.4f}" for x in v)

        def fse(v: FloatArray) -> str:
            return ", ".join("inf" if not math.isfinite(x) else f"{x * 1e3:.2f}" for x in v)

        row = [
            str(i), fmt(res.anchors[i]), fse(res.anchors_se[i]), fmt(res.platform_points[i]),
            fse(res.platform_points_se[i]),
            f"{res.offsets[i] * 1e3:.2f} +- {res.offsets_se[i] * 1e3:.2f}",
            f"{res.residual_rms_before[i] * 1e3:.2f} / {res.residual_rms[i] * 1e3:.3f}",
        ]  # fmt: skip
        if demo:
            ea, eb = demo["anchor_error_m"][i], demo["platform_point_error_m"][i]
            row.append(f"{ea * 1e3:.2f} / {eb * 1e3:.2f}")
        t.add_row(*row)
    con.print(t)
    for iss in res.identifiability:
        con.print(f"[yellow]identifiability:[/] {iss.message()}")
    if not res.converged:
        con.print("[red]the fit did not converge[/]")


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``calibrate`` on its own (``python -m calibration.kinematic kinematic --demo``)."""
    from rich.console import Console

    p = argparse.ArgumentParser(prog="cdpr")
    sub = p.add_subparsers(dest="command", required=True)
    add_parser(sub)
    args = p.parse_args(["calibrate", *(argv or [])])
    return int(args.func(args, Console()))


if __name__ == "__main__":
    import sys

    sys.exit(main(sys.argv[1:]))
