"""Trajectories: timed waypoints and sampled motions as smooth, validated references.

A :class:`Trajectory` is what the real-time loop follows: ``sample(t)`` returns the
desired :class:`~controllers.stack.TrajectoryPoint` ``(pose, velocity, acceleration)``
at ``t`` seconds after the start, with

* pose ``[x, y, z, roll, pitch, yaw]``: the platform origin ``r`` in ``K_W`` (m) and the
  roll-pitch-yaw angles ``nu`` of thesis (2.1) (rad);
* velocity ``[r_dot (m/s), nu_dot (rad/s)]`` and acceleration
  ``[r_ddot (m/s^2), nu_ddot (rad/s^2)]``: time derivatives of those coordinates
  (Euler-angle rates, not the angular velocity: the ``z2_d``, ``z2d_dot`` of (3.35)).

Representation
--------------
Every trajectory is a **piecewise quintic polynomial** in each of the six coordinates,
stored as precomputed coefficients per segment between knots ``t_0 < ... < t_{n-1}``
and built as a *quintic Hermite* interpolant from the pose, velocity and acceleration
at the knots.  Adjacent segments share the knot values, so position, velocity and
acceleration are continuous everywhere (C^2); sampling is a segment look-up and one
(3, 6) x (6, 6) product.  The knot derivatives come from:

``from_waypoints(..., style="smooth")`` (default)
    the clamped **quintic interpolating spline** through the waypoints with zero
    velocity and acceleration at the first and last waypoint (scipy
    ``make_interp_spline(k=5)``).  It passes the interior waypoints without stopping,
    is C^4, and among all C^3 interpolants with those end conditions it minimises the
    integrated squared jerk ``int |x'''|^2 dt`` (the variational property of odd-degree
    splines, de Boor, *A Practical Guide to Splines*, ch. XIV): a minimum-jerk spline.
    Like every interpolating spline it can overshoot between unevenly spaced
    waypoints; the validation checks the whole path, not only the waypoints.
``from_waypoints(..., style="stop")``
    rest-to-rest minimum-jerk segments ``10 s^3 - 15 s^4 + 6 s^5`` (Flash & Hogan 1985):
    zero velocity and acceleration at every waypoint, straight lines in pose space.
``from_samples``
    the velocities and accelerations given with the samples, or, where missing, the
    derivatives of the not-a-knot quintic spline through the samples (cubic for 4-5
    samples, linear for 2-3).  A quintic Hermite with the spline's own knot
    derivatives *is* that spline, so nothing is lost.  Noisy samples (a recording)
    give noisy accelerations; the acceleration limits will say so.

Before ``t_0`` the trajectory holds the first pose at rest and after the last knot the
last pose at rest.  Waypoint trajectories start and end at rest, so this is seamless;
a sampled trajectory may start or end in motion (the circle (4.33) does): the reference
then steps from and to rest, which the validation bounds (``Limits.max_step_speed``,
``max_step_rate``).  Angles are interpolated as given, componentwise: give continuous
angles (no jump from +pi to -pi); pitch must stay away from +-pi/2 (thesis, below (3.25)).

Validation
----------
:func:`validate` (run by the constructors unless ``validate=False``) samples the
trajectory at every knot and every ``Limits.check_interval`` seconds and checks, all
samples at once (vectorised kinematics, dynamics and capacity margin): finite values,
time, the platform origin inside the robot's workspace box, linear speed, angular rate
``|omega|``, cable speeds ``|J xdot|``, linear and angular acceleration, and that the
**feed-forward wrench** of the nominal platform (thesis (3.35): gravity plus inertia of
the motion at that sample) lies inside the available wrench set with at least
``Limits.min_capacity_margin`` to spare.  The capacity margin of
:func:`cdpr.workspace.capacity_margin` (hyperplane shifting) is exact for the zonotope
``{A f : f_min <= f <= f_max}``: a margin ``>= 0`` means a tension distribution inside
``[f_min, f_max]`` exists for that wrench, ``< 0`` that none does.  That is the
tension-feasibility check; the margin above zero is headroom for the feedback
controller.  A sample whose margin is too small is reported as

* ``"workspace"`` when even the platform *at rest* at that pose (gravity alone) lacks
  the margin: the pose is outside the wrench-feasible workspace;
* ``"tension"`` when the pose is fine at rest but the motion's inertia needs a wrench
  the cables cannot produce (a cable above ``f_max`` or slack below ``f_min``; the
  message gives the tensions the closed-form distribution (3.16) would need).

The knots (waypoints, samples) are checked first, so a bad waypoint is named as such;
then the path between them.  Within each, the **earliest** offending sample is
reported, with the first failing check at that sample in the order: finite, box,
speed, angular rate, step from/to rest, cable speed, acceleration, angular
acceleration, wrench.  A rejection is
a :class:`TrajectoryError` naming the sample, its time, the limit and the values.
"""

from __future__ import annotations

import bisect
import dataclasses
import math
import time as _time
from dataclasses import dataclass
from typing import Annotated, Any, Literal

import numpy as np
import numpy.typing as npt
from pydantic import BaseModel, ConfigDict, Field, model_validator
from scipy.interpolate import make_interp_spline

from cdpr.config import RobotConfig
from cdpr.dynamics import PlatformParams
from cdpr.kinematics import structure_matrix
from cdpr.rotations import euler_rates_to_world_rates, euler_rates_to_world_rates_dot, rpy_to_matrix
from cdpr.types import FloatArray
from cdpr.workspace import capacity_margin
from controllers.stack import TrajectoryPoint
from controllers.tension import closed_form

__all__ = [
    "TrajectoryError",
    "Limits",
    "ValidationReport",
    "Trajectory",
    "TrajectoryRequest",
    "validate",
    "feedforward_wrenches",
]

Style = Literal["smooth", "stop"]
LimitName = Literal["shape", "finite", "time", "start", "workspace", "velocity", "acceleration", "tension"]

_MAX_CHECK_SAMPLES = 1_000_000  # validation memory bound: ~1 GB of structure matrices above this
_REL_TOL = 1e-9  # values this close to a limit pass (round-off of the spline)


# --- errors ------------------------------------------------------------------------------
class TrajectoryError(ValueError):
    """A trajectory is rejected; the message says where, which limit and by how much.

    Attributes
    ----------
    limit : str
        What was violated: ``"shape"``, ``"finite"``, ``"time"``, ``"start"``,
        ``"workspace"``, ``"velocity"``, ``"acceleration"`` or ``"tension"``.
    index : int or None
        The first offending item: a waypoint or sample index of the input (``item`` is
        ``"waypoint"`` or ``"sample"``), or the index into the validation grid
        (``item`` is ``"check sample"``: knots plus every ``check_interval``).
    time : float or None
        Trajectory time of that item in s.
    item : str
        What ``index`` counts (see above; ``"trajectory"`` when it concerns the whole).
    value, bound : float or None
        The offending value and the limit it broke, in the units of the message.
    pose : list of float or None
        The pose at the offending sample ``[x, y, z (m), roll, pitch, yaw (rad)]``.
    """

    def __init__(
        self,
        message: str,
        *,
        limit: str,
        index: int | None = None,
        time: float | None = None,
        item: str = "sample",
        value: float | None = None,
        bound: float | None = None,
        pose: list[float] | None = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.limit = limit
        self.index = index
        self.time = time
        self.item = item
        self.value = value
        self.bound = bound
        self.pose = pose

    def __reduce__(self) -> tuple[Any, ...]:  # picklable (keyword-only arguments)
        return (_rebuild_error, (self.message, self.to_dict()))

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (for a 422 response body)."""
        return {
            "message": self.message,
            "limit": self.limit,
            "index": self.index,
            "time": self.time,
            "item": self.item,
            "value": self.value,
            "bound": self.bound,
            "pose": self.pose,
        }


def _rebuild_error(message: str, d: dict[str, Any]) -> TrajectoryError:
    kw = {k: v for k, v in d.items() if k != "message"}
    return TrajectoryError(message, **kw)


def _fmt_pose(p: FloatArray) -> str:
    return "[" + ", ".join(f"{v:.4g}" for v in p) + "]"


def _where(item: str, index: int | None, t: float | None, between: str = "") -> str:
    s = item if index is None else f"{item} {index}"
    if t is not None:
        s += f" at t = {t:.3f} s"
    return s + between


# --- limits ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Limits:
    """Motion limits a trajectory must respect (SI units).

    Attributes
    ----------
    max_linear_speed : float
        Largest ``|r_dot|`` of the platform origin in m/s.
    max_angular_rate : float
        Largest ``|omega|`` in rad/s, ``omega = E_w(nu) nu_dot`` the angular velocity
        in ``K_W`` (thesis (2.9)).
    max_linear_acceleration : float
        Largest ``|r_ddot|`` in m/s^2.
    max_angular_acceleration : float
        Largest ``|omega_dot|`` in rad/s^2.
    max_cable_speed : float
        Largest ``|l_dot_i| = |(J xdot)_i|`` of any cable in m/s (``inf``: unchecked).
    min_capacity_margin : float
        Least capacity margin (N, wrench units of :func:`cdpr.workspace.capacity_margin`)
        of the feed-forward wrench at every sample; ``0`` only asks for a feasible
        tension distribution.
    max_step_speed, max_step_rate : float
        Largest linear speed (m/s) and angular rate (rad/s) at the first and last knot,
        where the reference steps from and to rest (sampled trajectories may start or
        end in motion).
    max_duration : float
        Longest accepted trajectory in s (validation time grows with it).
    check_interval : float
        Spacing of the validation samples in s (in addition to every knot).
    """

    max_linear_speed: float
    max_angular_rate: float
    max_linear_acceleration: float
    max_angular_acceleration: float
    max_cable_speed: float = math.inf
    min_capacity_margin: float = 0.0
    max_step_speed: float = 0.1
    max_step_rate: float = 0.2
    max_duration: float = 600.0
    check_interval: float = 0.01

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, int | float) or math.isnan(v):
                raise ValueError(f"Limits.{f.name}: must be a number, got {v!r}")
            if f.name in ("min_capacity_margin", "max_step_speed", "max_step_rate"):
                if not (v >= 0 and math.isfinite(v)):
                    raise ValueError(f"Limits.{f.name}: must be finite and >= 0, got {v}")
            elif f.name == "check_interval":
                if not (v > 0 and math.isfinite(v)):
                    raise ValueError(f"Limits.check_interval: must be finite and > 0 s, got {v}")
            elif not v > 0:
                raise ValueError(f"Limits.{f.name}: must be > 0 (inf: unlimited), got {v}")
            object.__setattr__(self, f.name, float(v))

    @classmethod
    def for_robot(cls, robot: RobotConfig, speed_fraction: float = 0.5) -> Limits:
        """Default limits for a robot, derived from its drives and platform.

        * cable speed: ``speed_fraction`` (default 50 %) of the slowest axis's rated
          motor speed at the drum, ``rated_speed / gear_ratio * r_D`` (MiCaRoSi:
          314.16 rad/s x 19.575 mm = 6.15 m/s, so 3.07 m/s); 1 m/s at the drum is
          assumed for motors without a rated speed.
        * linear speed ``v = v_cable / 2`` and angular rate ``w = v_cable / (2 rho)``,
          ``rho = max |b_i|`` the platform radius: every cable speed is at most
          ``|r_dot| + rho |omega| <= v_cable`` (``|n_i| = 1``, ``|R b_i x n_i| <= rho``),
          so any motion within both stays within the cable-speed budget
          (MiCaRoSi: 1.54 m/s, 5.76 rad/s).
        * linear acceleration 1 g and angular acceleration ``g / rho`` (1 g at the
          platform rim); MiCaRoSi: 9.81 m/s^2, 36.7 rad/s^2.  The drives would allow
          far more; the cable tensions are checked separately, and a reference much
          above 1 g is rarely what an operator meant for a motion simulator.
        * capacity margin 10 % of the nominal platform weight (MiCaRoSi: 2.55 N): the
          feed-forward wrench keeps that distance to every facet of the available wrench
          set, headroom for the feedback controller and model errors (the size of the
          +-10 % box of :func:`cdpr.workspace.gravity_wrench_set`).
        * steps from/to rest 0.1 m/s and 0.2 rad/s; 600 s at most; checks every 10 ms.

        Parameters
        ----------
        robot : RobotConfig
            The robot (its drums, motors, platform points and nominal platform).
        speed_fraction : float
            Fraction of the rated cable speed allowed, in (0, 1].
        """
        if not 0 < speed_fraction <= 1:
            raise ValueError(f"speed_fraction: must be in (0, 1], got {speed_fraction}")
        speeds = []
        for drum, motor in zip(robot.drum_list, robot.motor_list, strict=True):
            if motor.rated_speed is None:
                speeds.append(1.0)
            else:
                speeds.append(motor.rated_speed / motor.gear_ratio * drum.radius)
        v_cable = speed_fraction * min(speeds)
        rho = max(float(np.linalg.norm(robot.b, axis=1).max()), 1e-3)
        g = robot.gravity if robot.gravity > 0 else 9.81
        weight = robot.controller_platform.mass * g
        return cls(
            max_linear_speed=v_cable / 2,
            max_angular_rate=v_cable / (2 * rho),
            max_linear_acceleration=g,
            max_angular_acceleration=g / rho,
            max_cable_speed=v_cable,
            min_capacity_margin=0.1 * weight,
        )

    def to_dict(self) -> dict[str, float]:
        """The fields as a dict (an unlimited value is ``inf``, which strict JSON lacks)."""
        return dataclasses.asdict(self)


@dataclass(frozen=True)
class ValidationReport:
    """What the validation measured along an accepted trajectory.

    Attributes
    ----------
    samples : int
        Number of validation samples (knots plus the check grid).
    exact_samples : int
        How many of them needed the exact capacity margin (the others were settled by
        the certified bound, see :func:`validate`).
    elapsed : float
        Wall time of the validation in s.
    min_capacity_margin, min_margin_time : float
        A lower bound on the capacity margin (N) of the feed-forward wrench along the
        path (exact with ``validate(..., exact=True)``) and the time (s) where it occurs.
    peak_linear_speed (m/s), peak_angular_rate (rad/s), peak_cable_speed (m/s),
    peak_linear_acceleration (m/s^2), peak_angular_acceleration (rad/s^2) : float
        Largest values along the path.
    """

    samples: int
    exact_samples: int
    elapsed: float
    min_capacity_margin: float
    min_margin_time: float
    peak_linear_speed: float
    peak_angular_rate: float
    peak_cable_speed: float
    peak_linear_acceleration: float
    peak_angular_acceleration: float

    def to_dict(self) -> dict[str, float | int]:
        """JSON-ready."""
        return dataclasses.asdict(self)


# --- the vectorised inverse nominal model (3.35) ----------------------------------------------
def feedforward_wrenches(
    poses: npt.ArrayLike, velocities: npt.ArrayLike, accelerations: npt.ArrayLike, robot: RobotConfig
) -> FloatArray:
    """Feed-forward cable wrenches ``u_FF`` (N, 6) of the nominal platform, thesis (3.35).

    Vectorised form of :func:`cdpr.dynamics.feedforward_wrench` over ``N`` samples:
    ``omega = E_w nu_dot`` (2.9), ``omega_dot = E_w nu_ddot + E_w_dot nu_dot`` and
    ``u = M(nu) [r_ddot, omega_dot] + C xdot - g_w`` (2.28) at the platform origin with
    ``c_w = R c``, ``H = I_w + m S(c_w) S(c_w)^T``.

    Parameters
    ----------
    poses : (N, 6)
        ``[r (m), nu (rad)]`` in ``K_W``.
    velocities, accelerations : (N, 6)
        ``[r_dot (m/s), nu_dot (rad/s)]`` and ``[r_ddot (m/s^2), nu_ddot (rad/s^2)]``.
    robot : RobotConfig
        Its ``controller_platform`` (``PlatformParams.from_robot(robot, nominal=True)``)
        and gravity are used.

    Returns
    -------
    (N, 6)
        Force (N) and moment about the platform origin (N m) the cables must produce,
        in ``K_W``.
    """
    x = np.atleast_2d(np.asarray(poses, dtype=float))
    xd = np.atleast_2d(np.asarray(velocities, dtype=float))
    xdd = np.atleast_2d(np.asarray(accelerations, dtype=float))
    params = PlatformParams.from_robot(robot, nominal=True)
    omega, omega_dot = _world_rates(x, xd, xdd)
    return _feedforward(x, xdd[:, :3], omega, omega_dot, params)


def _world_rates(x: FloatArray, xd: FloatArray, xdd: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Angular velocity and acceleration in ``K_W`` (N, 3) from Euler rates (2.9)."""
    nu, nud = x[:, 3:], xd[:, 3:]
    Ew = euler_rates_to_world_rates(nu)
    Ed = euler_rates_to_world_rates_dot(nu, nud)
    omega = np.einsum("nij,nj->ni", Ew, nud)
    omega_dot = np.einsum("nij,nj->ni", Ew, xdd[:, 3:]) + np.einsum("nij,nj->ni", Ed, nud)
    return omega, omega_dot


def _feedforward(
    x: FloatArray, rdd: FloatArray, omega: FloatArray, omega_dot: FloatArray, params: PlatformParams
) -> FloatArray:
    p = params.platform
    m = float(p.mass)
    R = rpy_to_matrix(x[:, 3:])
    cw = np.einsum("nij,j->ni", R, np.asarray(p.com_vector, dtype=float))
    Iw = np.einsum("nij,jk,nlk->nil", R, np.asarray(p.inertia_matrix, dtype=float), R)
    H = Iw + m * (np.einsum("ni,ni->n", cw, cw)[:, None, None] * np.eye(3) - cw[:, :, None] * cw[:, None, :])
    mg = m * params.g
    u = np.empty((len(x), 6))
    u[:, :3] = m * (rdd + np.cross(omega_dot, cw) + np.cross(omega, np.cross(omega, cw)))
    u[:, 2] += mg
    Hw = np.einsum("nij,nj->ni", H, omega)
    u[:, 3:] = m * np.cross(cw, rdd) + np.einsum("nij,nj->ni", H, omega_dot) + np.cross(omega, Hw)
    u[:, 3] += mg * cw[:, 1]
    u[:, 4] -= mg * cw[:, 0]
    return u


# --- polynomial pieces -----------------------------------------------------------------------
def _quintic_hermite(t: FloatArray, p: FloatArray, v: FloatArray, a: FloatArray) -> FloatArray:
    """Coefficients (n-1, 6 powers, 6 coordinates) of the quintic Hermite segments.

    Segment ``k`` in the local time ``s = t - t_k`` in ``[0, h]`` matches ``p, v, a`` at
    both ends: ``c0 = p0, c1 = v0, c2 = a0 / 2`` and ``c3..c5`` from the end conditions.
    """
    h = np.diff(t)[:, None]
    p0, p1, v0, v1, a0, a1 = p[:-1], p[1:], v[:-1], v[1:], a[:-1], a[1:]
    dp = p1 - p0
    C = np.empty((len(h), 6, p.shape[1]))
    C[:, 0] = p0
    C[:, 1] = v0
    C[:, 2] = 0.5 * a0
    C[:, 3] = (20 * dp - (8 * v1 + 12 * v0) * h - (3 * a0 - a1) * h**2) / (2 * h**3)
    C[:, 4] = (-30 * dp + (14 * v1 + 16 * v0) * h + (3 * a0 - 2 * a1) * h**2) / (2 * h**4)
    C[:, 5] = (12 * dp - 6 * (v1 + v0) * h - (a0 - a1) * h**2) / (2 * h**5)
    return C


def _spline_derivatives(t: FloatArray, y: FloatArray, orders: tuple[int, ...]) -> list[FloatArray]:
    """Derivatives at the knots of the not-a-knot spline of odd degree <= 5 through ``y``."""
    n = len(t)
    k = 5 if n >= 6 else 3 if n >= 4 else 1
    spl = make_interp_spline(t, y, k=k, axis=0)
    return [np.asarray(spl(t, nu), dtype=float) for nu in orders]


_POINT_FIELDS = tuple(f.name for f in dataclasses.fields(TrajectoryPoint))
_FAST_POINT = _POINT_FIELDS == ("pose", "velocity", "acceleration")


def _point(pose: FloatArray, vel: FloatArray, acc: FloatArray) -> TrajectoryPoint:
    """A :class:`TrajectoryPoint` without its per-call checks (~25 us): the values come from
    a validated trajectory.  Falls back to the checked constructor if its fields change."""
    if not _FAST_POINT:
        return TrajectoryPoint(pose, vel, acc)
    pt = object.__new__(TrajectoryPoint)
    object.__setattr__(pt, "pose", pose)
    object.__setattr__(pt, "velocity", vel)
    object.__setattr__(pt, "acceleration", acc)
    return pt


# --- input checks --------------------------------------------------------------------------
def _as_series(times: Any, poses: Any, item: str, min_count: int) -> tuple[FloatArray, FloatArray]:
    """Times (n,) and poses (n, 6) as float arrays; ``shape``, ``finite``, ``time`` errors."""
    try:
        t = np.asarray(times, dtype=float)
        P = np.asarray(poses, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TrajectoryError(
            f"times and poses must be numbers (a list of times, a list of 6-vectors): {exc}",
            limit="shape",
            item="trajectory",
        ) from None
    if t.ndim != 1:
        raise TrajectoryError(
            f"times must be a flat list, got shape {t.shape}", limit="shape", item="trajectory"
        )
    if P.ndim != 2 or P.shape[1] != 6:
        raise TrajectoryError(
            f"poses must be a list of [x, y, z, roll, pitch, yaw], got shape {P.shape}",
            limit="shape",
            item="trajectory",
        )
    if len(t) != len(P):
        raise TrajectoryError(
            f"{len(t)} times but {len(P)} poses: give one time per {item}", limit="shape", item="trajectory"
        )
    if len(t) < min_count:
        raise TrajectoryError(
            f"need at least {min_count} {item}s, got {len(t)}"
            + (" (use Trajectory.hold to stand still)" if item == "waypoint" else ""),
            limit="shape",
            item="trajectory",
        )
    _check_finite(P, t, item, "pose")
    bad = np.nonzero(~np.isfinite(t))[0]
    if len(bad):
        k = int(bad[0])
        raise TrajectoryError(
            f"{item} {k}: time is {t[k]}, not a finite number", limit="finite", index=k, item=item
        )
    if t[0] < 0:
        raise TrajectoryError(
            f"{_where(item, 0, float(t[0]))}: times must start at t >= 0 s",
            limit="time",
            index=0,
            time=float(t[0]),
            item=item,
            value=float(t[0]),
            bound=0.0,
        )
    dec = np.nonzero(np.diff(t) <= 0)[0]
    if len(dec):
        k = int(dec[0]) + 1
        raise TrajectoryError(
            f"{_where(item, k, float(t[k]))}: time does not increase (the previous {item} is at "
            f"t = {t[k - 1]:.3f} s); times must be strictly increasing",
            limit="time",
            index=k,
            time=float(t[k]),
            item=item,
            value=float(t[k]),
            bound=float(t[k - 1]),
        )
    return t, P


def _check_finite(X: FloatArray, times: FloatArray, item: str, what: str) -> None:
    bad = np.nonzero(~np.all(np.isfinite(X), axis=1))[0]
    if len(bad):
        k = int(bad[0])
        tk = float(times[k]) if math.isfinite(times[k]) else None
        raise TrajectoryError(
            f"{_where(item, k, tk)}: {what} {X[k].tolist()} is not finite (NaN or inf)",
            limit="finite",
            index=k,
            time=tk,
            item=item,
        )


def _as_derivative(X: Any, n: int, t: FloatArray, name: str, singular: str) -> FloatArray:
    try:
        D = np.asarray(X, dtype=float)
    except (TypeError, ValueError) as exc:
        raise TrajectoryError(f"{name} must be numbers: {exc}", limit="shape", item="trajectory") from None
    if D.shape != (n, 6):
        raise TrajectoryError(
            f"{name} must have one 6-vector per sample, shape ({n}, 6), got {D.shape}",
            limit="shape",
            item="trajectory",
        )
    _check_finite(D, t, "sample", singular)
    return D


# --- the trajectory --------------------------------------------------------------------------
class Trajectory:
    """A C^2 reference ``t -> (pose, velocity, acceleration)``: piecewise quintic polynomials.

    Build with :meth:`from_waypoints`, :meth:`from_samples`, :meth:`hold` or
    :meth:`from_dict`; the constructors validate (:func:`validate`) unless
    ``validate=False``.  Instances are immutable in use, picklable (plain numpy arrays and
    floats; the robot is not kept) and cheap to sample.

    Attributes
    ----------
    kind : str
        ``"waypoints"``, ``"samples"`` or ``"hold"``.
    style : str or None
        ``"smooth"`` or ``"stop"`` for waypoints.
    name : str or None
        Optional label.
    knot_times : (n,) array
        Times of the waypoints or samples in s (``knot_times[0] >= 0``).
    duration : float
        Time of the last knot in s: after it the trajectory holds ``end_pose``.
    start_pose, end_pose : (6,) arrays
        First and last pose (m, rad).
    validation : ValidationReport or None
        The report of the constructor's validation (``None`` with ``validate=False``).
    """

    def __init__(
        self,
        times: FloatArray,
        poses: FloatArray,
        velocities: FloatArray,
        accelerations: FloatArray,
        *,
        kind: str,
        style: str | None = None,
        name: str | None = None,
        given: dict[str, Any] | None = None,
    ) -> None:
        """Internal: use the ``from_*`` constructors.  Knot data (n,), (n, 6) x 3, checked."""
        self.kind = kind
        self.style = style
        self.name = name
        self.knot_times = np.array(times, dtype=float)
        self._knot_pose = np.array(poses, dtype=float)
        self._knot_vel = np.array(velocities, dtype=float)
        self._knot_acc = np.array(accelerations, dtype=float)
        self._given = given or {}
        self._coef = (
            _quintic_hermite(self.knot_times, self._knot_pose, self._knot_vel, self._knot_acc)
            if len(self.knot_times) > 1
            else np.zeros((0, 6, 6))
        )
        self._breaks: list[float] = [float(v) for v in self.knot_times]
        self._nseg = len(self._breaks) - 1
        self._t0 = self._breaks[0]
        self.duration = self._breaks[-1]
        self.start_pose = self._knot_pose[0].copy()
        self.end_pose = self._knot_pose[-1].copy()
        self.validation: ValidationReport | None = None

    # --- construction -----------------------------------------------------------------
    @classmethod
    def from_waypoints(
        cls,
        times: npt.ArrayLike,
        poses: npt.ArrayLike,
        robot: RobotConfig | None,
        limits: Limits | None = None,
        *,
        style: Style = "smooth",
        name: str | None = None,
        validate: bool = True,
        start_pose: npt.ArrayLike | None = None,
    ) -> Trajectory:
        """A trajectory through timed waypoints, at rest at the first and the last.

        Parameters
        ----------
        times : (n,)
            Times of the waypoints in s, strictly increasing, ``times[0] >= 0`` (the
            trajectory holds the first waypoint until then).
        poses : (n, 6)
            Waypoints ``[x, y, z (m), roll, pitch, yaw (rad)]`` in ``K_W``, n >= 2.
        robot : RobotConfig or None
            The robot to validate against (may be ``None`` only with ``validate=False``).
        limits : Limits, optional
            Default ``Limits.for_robot(robot)``.
        style : {"smooth", "stop"}
            ``"smooth"``: the minimum-jerk quintic spline through the waypoints (moves
            through them); ``"stop"``: rest-to-rest minimum-jerk segments (stops at each).
        name : str, optional
            A label.
        validate : bool
            Run :func:`validate` (raises :class:`TrajectoryError`).
        start_pose : (6,), optional
            The robot's present pose, passed on to :func:`validate`.
        """
        if style not in ("smooth", "stop"):
            raise TrajectoryError(
                f"style must be 'smooth' or 'stop', got {style!r}", limit="shape", item="trajectory"
            )
        t, P = _as_series(times, poses, "waypoint", 2)
        if style == "stop":
            V = np.zeros_like(P)
            Acc = np.zeros_like(P)
        else:
            z = np.zeros(6)
            spl = make_interp_spline(t, P, k=5, bc_type=([(1, z), (2, z)], [(1, z), (2, z)]), axis=0)
            V = np.asarray(spl(t, 1), dtype=float)
            Acc = np.asarray(spl(t, 2), dtype=float)
            V[[0, -1]] = 0.0
            Acc[[0, -1]] = 0.0
        traj = cls(t, P, V, Acc, kind="waypoints", style=style, name=name)
        return traj._validated(validate, robot, limits, start_pose)

    @classmethod
    def from_samples(
        cls,
        times: npt.ArrayLike,
        poses: npt.ArrayLike,
        robot: RobotConfig | None,
        velocities: npt.ArrayLike | None = None,
        accelerations: npt.ArrayLike | None = None,
        limits: Limits | None = None,
        *,
        name: str | None = None,
        validate: bool = True,
        start_pose: npt.ArrayLike | None = None,
    ) -> Trajectory:
        """A sampled trajectory (e.g. from a file), interpolated C^2 through the samples.

        Parameters
        ----------
        times : (n,)
            Sample times in s, strictly increasing, ``times[0] >= 0``; n >= 2.
        poses : (n, 6)
            ``[x, y, z (m), roll, pitch, yaw (rad)]`` in ``K_W``.
        robot : RobotConfig or None
            The robot to validate against (``None`` only with ``validate=False``).
        velocities, accelerations : (n, 6), optional
            ``[r_dot (m/s), nu_dot (rad/s)]`` and ``[r_ddot, nu_ddot]`` at the samples;
            missing ones are the derivatives of the not-a-knot quintic spline through the
            poses (accelerations: through the velocities, when only those are given).
        limits : Limits, optional
            Default ``Limits.for_robot(robot)``.
        name, validate, start_pose
            As in :meth:`from_waypoints`.
        """
        t, P = _as_series(times, poses, "sample", 2)
        n = len(t)
        V = None if velocities is None else _as_derivative(velocities, n, t, "velocities", "velocity")
        Acc = (
            None
            if accelerations is None
            else _as_derivative(accelerations, n, t, "accelerations", "acceleration")
        )
        given = {
            "velocities": None if V is None else V.tolist(),
            "accelerations": None if Acc is None else Acc.tolist(),
        }
        if V is None and Acc is None:
            V, Acc = _spline_derivatives(t, P, (1, 2))
        elif V is None:
            (V,) = _spline_derivatives(t, P, (1,))
        elif Acc is None:
            (Acc,) = _spline_derivatives(t, V, (1,))
        assert V is not None and Acc is not None
        traj = cls(t, P, V, Acc, kind="samples", name=name, given=given)
        return traj._validated(validate, robot, limits, start_pose)

    @classmethod
    def hold(
        cls,
        pose: npt.ArrayLike,
        robot: RobotConfig | None,
        duration: float = 0.0,
        limits: Limits | None = None,
        *,
        name: str | None = None,
        validate: bool = True,
    ) -> Trajectory:
        """Stand still at ``pose`` (6,) (m, rad) for ``duration`` s (and after it)."""
        p = np.asarray(pose, dtype=float).reshape(-1)
        if p.shape != (6,):
            raise TrajectoryError(
                f"pose must be a 6-vector, got shape {p.shape}", limit="shape", item="trajectory"
            )
        d = float(duration)
        if not (math.isfinite(d) and d >= 0):
            raise TrajectoryError(
                f"duration must be finite and >= 0 s, got {d}", limit="time", item="trajectory"
            )
        _check_finite(p[None], np.zeros(1), "sample", "pose")
        t = np.array([0.0, d]) if d > 0 else np.array([0.0])
        P = np.tile(p, (len(t), 1))
        Z = np.zeros_like(P)
        traj = cls(t, P, Z, Z, kind="hold", name=name)
        return traj._validated(validate, robot, limits, None)

    def _validated(
        self,
        run: bool,
        robot: RobotConfig | None,
        limits: Limits | None,
        start_pose: npt.ArrayLike | None,
    ) -> Trajectory:
        if run:
            if robot is None:
                raise TypeError("a robot is needed to validate the trajectory (or pass validate=False)")
            self.validation = validate(self, robot, limits, start_pose=start_pose)
        return self

    # --- sampling (the 1 kHz path: no checks, no allocation beyond the result) ------------
    def sample(self, t: float) -> TrajectoryPoint:
        """The reference at time ``t`` (s): pose (m, rad), Euler-rate velocity, acceleration.

        Before ``knot_times[0]`` the start pose at rest, after ``duration`` the end pose at
        rest.  About 8 us (a segment bisection and one (3, 6) @ (6, 6) product).
        """
        t = float(t)
        if self._t0 <= t <= self.duration and self._nseg:
            br = self._breaks
            k = bisect.bisect_right(br, t) - 1
            if k >= self._nseg:
                k = self._nseg - 1
            s = t - br[k]
            s2 = s * s
            s3 = s2 * s
            P = np.array(
                [
                    [1.0, s, s2, s3, s2 * s2, s3 * s2],
                    [0.0, 1.0, 2.0 * s, 3.0 * s2, 4.0 * s3, 5.0 * s2 * s2],
                    [0.0, 0.0, 2.0, 6.0 * s, 12.0 * s2, 20.0 * s3],
                ]
            )
            out = P @ self._coef[k]
            return _point(out[0], out[1], out[2])
        if t != t:
            raise ValueError("trajectory time is NaN")
        p = self.start_pose if t < self._t0 else self.end_pose
        return _point(p.copy(), np.zeros(6), np.zeros(6))

    def sample_many(self, times: npt.ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Vectorised :meth:`sample`: poses, velocities, accelerations, each (N, 6)."""
        t = np.asarray(times, dtype=float).reshape(-1)
        if not np.all(np.isfinite(t)):
            raise ValueError("trajectory times must be finite")
        N = len(t)
        pose = np.empty((N, 6))
        vel = np.zeros((N, 6))
        acc = np.zeros((N, 6))
        before = t < self._t0
        after = t > self.duration
        pose[before] = self.start_pose
        pose[after] = self.end_pose
        inside = ~(before | after)
        if self._nseg == 0:
            pose[inside] = self.start_pose
            return pose, vel, acc
        ti = t[inside]
        k = np.clip(np.searchsorted(self.knot_times, ti, side="right") - 1, 0, self._nseg - 1)
        s = ti - self.knot_times[k]
        C = self._coef[k]  # (M, 6, 6)
        pw = s[:, None] ** np.arange(6)  # 1, s, ..., s^5
        zero = np.zeros_like(s)[:, None]
        d1 = np.hstack([zero, pw[:, :5] * np.arange(1, 6)])
        d2 = np.hstack([zero, zero, pw[:, :4] * np.array([2.0, 6.0, 12.0, 20.0])])
        pose[inside] = np.einsum("mp,mpd->md", pw, C)
        vel[inside] = np.einsum("mp,mpd->md", d1, C)
        acc[inside] = np.einsum("mp,mpd->md", d2, C)
        return pose, vel, acc

    def knot_index(self, t: float) -> int:
        """Index of the knot that starts the segment containing ``t`` (s)."""
        return max(0, min(bisect.bisect_right(self._breaks, float(t)) - 1, max(self._nseg - 1, 0)))

    # --- description -------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description: what it was built from (``from_dict`` rebuilds it exactly).

        Keys: ``version`` (1), ``kind``, ``name``, ``duration`` (s), ``times`` (s),
        ``poses`` (m, rad), and ``style`` (waypoints), ``velocities`` and
        ``accelerations`` (samples: as given, ``None`` when interpolated).
        """
        d: dict[str, Any] = {
            "version": 1,
            "kind": self.kind,
            "name": self.name,
            "duration": self.duration,
            "times": self.knot_times.tolist(),
            "poses": self._knot_pose.tolist(),
        }
        if self.kind == "waypoints":
            d["style"] = self.style
        elif self.kind == "samples":
            d["velocities"] = self._given.get("velocities")
            d["accelerations"] = self._given.get("accelerations")
        if self.validation is not None:
            d["validation"] = self.validation.to_dict()
        return d

    @classmethod
    def from_dict(
        cls,
        data: dict[str, Any],
        robot: RobotConfig | None = None,
        limits: Limits | None = None,
        *,
        validate: bool | None = None,
    ) -> Trajectory:
        """Rebuild a trajectory from :meth:`to_dict` (validated when a robot is given).

        ``validate`` defaults to ``robot is not None``.
        """
        run = robot is not None if validate is None else validate
        kind = data.get("kind")
        name = data.get("name")
        if kind == "waypoints":
            return cls.from_waypoints(
                data["times"], data["poses"], robot, limits, style=data.get("style", "smooth"),
                name=name, validate=run,
            )  # fmt: skip
        if kind == "samples":
            return cls.from_samples(
                data["times"], data["poses"], robot, data.get("velocities"), data.get("accelerations"),
                limits, name=name, validate=run,
            )  # fmt: skip
        if kind == "hold":
            return cls.hold(
                data["poses"][0], robot, float(data["times"][-1]), limits, name=name, validate=run
            )
        raise TrajectoryError(
            f"kind must be 'waypoints', 'samples' or 'hold', got {kind!r}", limit="shape", item="trajectory"
        )

    def __repr__(self) -> str:
        style = f", style={self.style!r}" if self.style else ""
        name = f", name={self.name!r}" if self.name else ""
        return (
            f"Trajectory(kind={self.kind!r}{style}, knots={len(self._breaks)}, "
            f"duration={self.duration:.3f} s{name})"
        )


# --- validation --------------------------------------------------------------------------------
def _check_grid(traj: Trajectory, dt: float) -> tuple[FloatArray, npt.NDArray[np.int64]]:
    """Validation times: every knot and every ``dt`` from the first knot; knot positions in it."""
    t0, T = float(traj.knot_times[0]), traj.duration
    n = int(math.floor((T - t0) / dt + 1e-9)) + 1
    if n + len(traj.knot_times) > _MAX_CHECK_SAMPLES:
        raise TrajectoryError(
            f"validating {T - t0:.1f} s every {dt} s needs {n} samples, more than {_MAX_CHECK_SAMPLES}; "
            "increase Limits.check_interval",
            limit="time",
            item="trajectory",
        )
    grid = np.union1d(t0 + dt * np.arange(n), traj.knot_times)
    grid = grid[grid <= T]
    return grid, np.searchsorted(grid, traj.knot_times).astype(np.int64)


def _margin_bound(A: FloatArray, W: FloatArray, f_min: float, f_max: float) -> FloatArray:
    """Certified lower bounds (N,) on the capacity margins of wrenches ``W`` (N, 6).

    The closed-form distribution (3.16) ``f = f_m + A^T (A A^T)^{-1} (w - A f_m)``, ``f_m``
    the mean tension, produces ``w`` exactly.  If its slack to both limits is ``s >= 0``
    for every cable, any wrench ``w + dw`` with ``|dw| <= s sigma_min(A)`` is produced by
    ``f + A^+ dw`` (``|A^+ dw|_inf <= |dw| / sigma_min <= s``), still inside the limits:
    the ball of that radius lies in the available wrench set, so every facet is at least
    that far from ``w`` and the capacity margin is ``>= s sigma_min(A)``.  ``-inf`` where
    the closed form leaves the limits or ``A`` is rank deficient (no bound: use the exact
    margin).  Typically 30-60 % of the exact margin.
    """
    G = A @ np.swapaxes(A, 1, 2)  # (N, 6, 6)
    sig2 = np.linalg.eigvalsh(G)[:, 0]
    out = np.full(len(A), -np.inf)
    scale = np.max(np.abs(G), axis=(1, 2))
    ok = sig2 > 1e-12 * scale
    if not np.any(ok):
        return out
    fm = 0.5 * (f_min + f_max)
    Ao = A[ok]
    y = np.linalg.solve(G[ok], (W[ok] - fm * Ao.sum(axis=2))[..., None])[..., 0]
    f = fm + np.einsum("nim,ni->nm", Ao, y)
    slack = np.minimum(f - f_min, f_max - f).min(axis=1)
    out[ok] = np.where(slack >= 0, slack * np.sqrt(sig2[ok]), -np.inf)
    return out


def _wrap(a: FloatArray) -> FloatArray:
    return np.asarray((a + np.pi) % (2 * np.pi) - np.pi, dtype=float)


def validate(
    trajectory: Trajectory,
    robot: RobotConfig,
    limits: Limits | None = None,
    start_pose: npt.ArrayLike | None = None,
    position_tolerance: float = 0.01,
    angle_tolerance: float = 0.02,
    exact: bool = False,
) -> ValidationReport:
    """Check a trajectory before anything moves; raise :class:`TrajectoryError` on the first
    offending sample (see the module docstring for what is checked and in which order).

    Parameters
    ----------
    trajectory : Trajectory
        The trajectory.
    robot : RobotConfig
        Workspace box, structure matrices (simplified kinematics (2.6)--(2.13)), tension
        limits ``[f_min, f_max]`` and the nominal platform for the feed-forward (3.35).
    limits : Limits, optional
        Default ``Limits.for_robot(robot)``.
    start_pose : (6,), optional
        The robot's present pose (m, rad): the trajectory must start within
        ``position_tolerance`` (m, distance of the origin) and ``angle_tolerance`` (rad,
        each angle, wrapped) of it, else limit ``"start"``.
    position_tolerance : float
        m.
    angle_tolerance : float
        rad.
    exact : bool
        Compute the exact capacity margin at every sample instead of settling most
        samples with the cheap certified bound of :func:`_margin_bound` (the verdict is
        the same; only ``min_capacity_margin`` of the report becomes exact).

    Returns
    -------
    ValidationReport
        Number of samples, time taken, smallest capacity margin and peak values.

    Notes
    -----
    Cost: the exact :func:`cdpr.workspace.capacity_margin` takes about 120 us per pose
    for 8 cables (56 facet normals from 5x5 determinants), 0.7 s for a 60 s trajectory at
    10 ms.  Most samples are therefore settled by a certified lower bound (a closed-form
    tension distribution's slack times the smallest singular value of ``A``, ~6 us per
    sample, :func:`_margin_bound`); only samples where that bound is below
    ``Limits.min_capacity_margin`` go through the exact routine.
    """
    t_start = _time.perf_counter()
    lim = Limits.for_robot(robot) if limits is None else limits
    traj = trajectory
    item = "waypoint" if traj.kind == "waypoints" else "sample"
    knots = traj.knot_times
    if traj.duration - float(knots[0]) > lim.max_duration:
        raise TrajectoryError(
            f"the trajectory lasts {traj.duration:.1f} s, longer than the limit {lim.max_duration:.1f} s",
            limit="time",
            item="trajectory",
            value=traj.duration,
            bound=lim.max_duration,
        )
    # --- start ------------------------------------------------------------------------
    if start_pose is not None:
        sp = np.asarray(start_pose, dtype=float).reshape(-1)
        if sp.shape != (6,) or not np.all(np.isfinite(sp)):
            raise TrajectoryError(
                f"start pose must be a finite 6-vector, got {sp.tolist()}", limit="shape", item="trajectory"
            )
        p0 = traj.start_pose
        dpos = float(np.linalg.norm(p0[:3] - sp[:3]))
        dang = float(np.abs(_wrap(p0[3:] - sp[3:])).max())
        if dpos > position_tolerance or dang > angle_tolerance:
            raise TrajectoryError(
                f"{_where(item, 0, float(knots[0]))}: the trajectory starts at {_fmt_pose(p0)}, "
                f"{dpos:.4g} m and {dang:.4g} rad from the robot's present pose {_fmt_pose(sp)} "
                f"(tolerances {position_tolerance:g} m, {angle_tolerance:g} rad); move there first",
                limit="start",
                index=0,
                time=float(knots[0]),
                item=item,
                value=dpos if dpos > position_tolerance else dang,
                bound=position_tolerance if dpos > position_tolerance else angle_tolerance,
                pose=p0.tolist(),
            )
    # --- all samples at once ----------------------------------------------------------------
    grid, knot_at = _check_grid(traj, lim.check_interval)
    X, Xd, Xdd = traj.sample_many(grid)
    finite = (
        np.all(np.isfinite(X), axis=1) & np.all(np.isfinite(Xd), axis=1) & np.all(np.isfinite(Xdd), axis=1)
    )
    omega, omega_dot = _world_rates(X, Xd, Xdd)
    speed = np.linalg.norm(Xd[:, :3], axis=1)
    rate = np.linalg.norm(omega, axis=1)
    lin_acc = np.linalg.norm(Xdd[:, :3], axis=1)
    ang_acc = np.linalg.norm(omega_dot, axis=1)
    lo, hi = np.asarray(robot.workspace.min), np.asarray(robot.workspace.max)
    box_excess = np.max(np.maximum(lo - X[:, :3], X[:, :3] - hi), axis=1)
    A = structure_matrix(X, robot)  # (N, 6, m), w = A f (2.22)
    twist = np.concatenate([Xd[:, :3], omega], axis=1)
    cable_speed = np.abs(np.einsum("nim,ni->nm", A, twist))  # |J xdot|, J = -A^T
    okA = finite & np.all(np.isfinite(A), axis=(1, 2))
    params = PlatformParams.from_robot(robot, nominal=True)
    W = _feedforward(X, Xdd[:, :3], omega, omega_dot, params)
    f_min, f_max = robot.tension.min, robot.tension.max

    def over(v: FloatArray, bound: float) -> npt.NDArray[np.bool_]:
        return np.asarray(v > bound * (1 + _REL_TOL) + 1e-12)

    # cheap checks, in priority order; rows: samples
    step = np.zeros(len(grid), dtype=bool)
    step_rate = np.zeros(len(grid), dtype=bool)
    for j in (0, len(grid) - 1):
        step[j] = speed[j] > lim.max_step_speed * (1 + _REL_TOL) + 1e-12
        step_rate[j] = rate[j] > lim.max_step_rate * (1 + _REL_TOL) + 1e-12
    cheap = np.stack(
        [
            ~finite,
            finite & (box_excess > 1e-12),
            finite & over(speed, lim.max_linear_speed),
            finite & over(rate, lim.max_angular_rate),
            finite & step,
            finite & step_rate,
            finite & over(cable_speed.max(axis=1), lim.max_cable_speed),
            finite & over(lin_acc, lim.max_linear_acceleration),
            finite & over(ang_acc, lim.max_angular_acceleration),
        ]
    )
    any_cheap: npt.NDArray[np.bool_] = np.asarray(cheap.any(axis=0))
    margins = np.full(len(grid), np.nan)

    exact_count = [0]

    def compute_margins(idx: npt.NDArray[np.int64]) -> None:
        # margins[j]: the exact capacity margin, or a certified lower bound >= the required one
        todo = idx[np.isnan(margins[idx])]
        good = todo[okA[todo]]
        margins[todo[~okA[todo]]] = -np.inf
        if not exact and len(good):
            bound = _margin_bound(A[good], W[good], f_min, f_max)
            sure = bound >= lim.min_capacity_margin
            margins[good[sure]] = bound[sure]
            good = good[~sure]
        if len(good):
            margins[good] = capacity_margin(A[good], W[good][:, None, :], f_min, f_max)
            exact_count[0] += len(good)

    def first_bad(idx: npt.NDArray[np.int64]) -> int | None:
        bad = any_cheap[idx] | (margins[idx] < lim.min_capacity_margin)
        hits = np.nonzero(bad)[0]
        return int(hits[0]) if len(hits) else None

    ctx = _Ctx(grid, X, speed, rate, lin_acc, ang_acc, cable_speed, margins, W, A, cheap, lim, robot, params)
    # knots first (named as waypoints/samples), then the path up to its first cheap violation
    compute_margins(knot_at)
    kb = first_bad(knot_at)
    if kb is not None:
        _raise(ctx, int(knot_at[kb]), kb, item, "")
    all_idx = np.arange(len(grid), dtype=np.int64)
    cheap_hits = np.nonzero(any_cheap)[0]
    upto = int(cheap_hits[0]) + 1 if len(cheap_hits) else len(grid)
    compute_margins(all_idx[:upto])
    pb = first_bad(all_idx[:upto])
    if pb is not None:
        k = traj.knot_index(float(grid[pb]))
        between = f" (between {item}s {k} and {k + 1})" if traj._nseg else ""
        _raise(ctx, pb, pb, "check sample", between)
    jm = int(np.argmin(margins))
    return ValidationReport(
        samples=len(grid),
        exact_samples=exact_count[0],
        elapsed=_time.perf_counter() - t_start,
        min_capacity_margin=float(margins[jm]),
        min_margin_time=float(grid[jm]),
        peak_linear_speed=float(speed.max()),
        peak_angular_rate=float(rate.max()),
        peak_cable_speed=float(cable_speed.max()),
        peak_linear_acceleration=float(lin_acc.max()),
        peak_angular_acceleration=float(ang_acc.max()),
    )


@dataclass
class _Ctx:
    """The per-sample quantities of :func:`validate`, for the error message."""

    grid: FloatArray  # (N,) s
    X: FloatArray  # (N, 6) poses
    speed: FloatArray  # (N,) m/s
    rate: FloatArray  # (N,) rad/s
    lin_acc: FloatArray  # (N,) m/s^2
    ang_acc: FloatArray  # (N,) rad/s^2
    cable_speed: FloatArray  # (N, m) m/s
    margins: FloatArray  # (N,) N, NaN where not computed
    W: FloatArray  # (N, 6) feed-forward wrenches
    A: FloatArray  # (N, 6, m) structure matrices
    cheap: npt.NDArray[np.bool_]  # (checks, N)
    lim: Limits
    robot: RobotConfig
    params: PlatformParams


def _raise(c: _Ctx, j: int, index: int, item: str, between: str) -> None:
    """Raise the :class:`TrajectoryError` for grid sample ``j`` (reported as ``item index``)."""
    t = float(c.grid[j])
    x = c.X[j]
    where = _where(item, index, t, between)
    at = f" at pose {_fmt_pose(x)}"
    lim = c.lim
    kw: dict[str, Any] = {"index": index, "time": t, "item": item, "pose": x.tolist()}
    checks = np.nonzero(c.cheap[:, j])[0]
    code = int(checks[0]) if len(checks) else -1
    if code == 0:
        raise TrajectoryError(f"{where}: the trajectory is not finite there{at}", limit="finite", **kw)
    if code == 1:
        lo, hi = c.robot.workspace.min, c.robot.workspace.max
        axis = int(np.argmax(np.maximum(np.asarray(lo) - x[:3], x[:3] - np.asarray(hi))))
        name = "xyz"[axis]
        side = (
            f"below the box minimum {lo[axis]:g} m"
            if x[axis] < lo[axis]
            else f"above the box maximum {hi[axis]:g} m"
        )
        raise TrajectoryError(
            f"{where}: outside the workspace box ({name} = {x[axis]:.4g} m is {side}){at}",
            limit="workspace",
            value=float(x[axis]),
            bound=float(lo[axis] if x[axis] < lo[axis] else hi[axis]),
            **kw,
        )
    if code in (2, 3, 4, 5, 6):
        if code == 2:
            v, b, what, unit = c.speed[j], lim.max_linear_speed, "linear speed", "m/s"
        elif code == 3:
            v, b, what, unit = c.rate[j], lim.max_angular_rate, "angular rate", "rad/s"
        elif code == 4:
            v, b, unit = c.speed[j], lim.max_step_speed, "m/s"
            what = "speed at the " + ("start" if j == 0 else "end") + " (the reference steps from/to rest)"
        elif code == 5:
            v, b, unit = c.rate[j], lim.max_step_rate, "rad/s"
            what = (
                "angular rate at the "
                + ("start" if j == 0 else "end")
                + " (the reference steps from/to rest)"
            )
        else:
            i = int(np.argmax(c.cable_speed[j]))
            v, b, what, unit = c.cable_speed[j, i], lim.max_cable_speed, f"speed of cable index {i}", "m/s"
        raise TrajectoryError(
            f"{where}: {what} {v:.4g} {unit} exceeds the limit {b:.4g} {unit}{at}",
            limit="velocity",
            value=float(v),
            bound=float(b),
            **kw,
        )
    if code in (7, 8):
        v, b, what, unit = (
            (c.lin_acc[j], lim.max_linear_acceleration, "linear acceleration", "m/s^2")
            if code == 7
            else (c.ang_acc[j], lim.max_angular_acceleration, "angular acceleration", "rad/s^2")
        )
        raise TrajectoryError(
            f"{where}: {what} {v:.4g} {unit} exceeds the limit {b:.4g} {unit}{at}",
            limit="acceleration",
            value=float(v),
            bound=float(b),
            **kw,
        )
    # the wrench: outside the static wrench-feasible workspace, or infeasible only in motion
    f_min, f_max = c.robot.tension.min, c.robot.tension.max
    margin = float(c.margins[j])
    need = lim.min_capacity_margin
    A = c.A[j]
    if not np.all(np.isfinite(A)):
        raise TrajectoryError(
            f"{where}: outside the wrench-feasible workspace (degenerate cable geometry){at}",
            limit="workspace",
            **kw,
        )
    zero = np.zeros((1, 3))
    w_rest = _feedforward(x[None], zero, zero, zero, c.params)[0]
    rest = float(capacity_margin(A, w_rest[None], f_min, f_max))
    if rest < need:
        raise TrajectoryError(
            f"{where}: outside the wrench-feasible workspace (capacity margin {rest:.3g} N at rest, "
            f"{margin:.3g} N in the motion; at least {need:.3g} N required with tensions in "
            f"[{f_min:g}, {f_max:g}] N){at}",
            limit="workspace",
            value=margin,
            bound=need,
            **kw,
        )
    w = c.W[j]
    if margin >= 0:
        detail = "tensions inside the limits exist, but with less margin than required for the controller"
    else:
        f = closed_form(A, w, f_min, f_max).tensions
        detail = (
            f"no tensions inside the limits produce it; the closed-form distribution (3.16) "
            f"would need {f.min():.4g} to {f.max():.4g} N"
        )
    raise TrajectoryError(
        f"{where}: not tension-feasible: the motion needs the cable wrench {_fmt_pose(w)} (N, N m), "
        f"capacity margin {margin:.3g} N (at rest {rest:.3g} N; at least {need:.3g} N required); "
        f"{detail}{at}",
        limit="tension",
        value=margin,
        bound=need,
        **kw,
    )


# --- the REST request ------------------------------------------------------------------------
_MAX_POINTS = 100_000
Vector6 = Annotated[list[float], Field(min_length=6, max_length=6)]


class TrajectoryRequest(BaseModel):
    """A trajectory upload (JSON) for the REST API; :meth:`build` makes the :class:`Trajectory`.

    Strict: numbers must be JSON numbers (no strings), no unknown keys.  Units: times in s,
    poses ``[x, y, z (m), roll, pitch, yaw (rad)]`` in ``K_W``, velocities
    ``[m/s, rad/s (Euler rates)]``, accelerations ``[m/s^2, rad/s^2]``.  At most 100 000
    points.  Non-finite numbers are rejected by :meth:`build` naming the sample.
    """

    model_config = ConfigDict(extra="forbid", strict=True)

    kind: Literal["waypoints", "samples"]
    times: list[float] = Field(min_length=1, max_length=_MAX_POINTS, description="s, strictly increasing")
    poses: list[Vector6] = Field(
        min_length=1, max_length=_MAX_POINTS, description="[x, y, z (m), roll, pitch, yaw (rad)]"
    )
    velocities: list[Vector6] | None = Field(default=None, max_length=_MAX_POINTS, description="samples only")
    accelerations: list[Vector6] | None = Field(
        default=None, max_length=_MAX_POINTS, description="samples only"
    )
    style: Style = Field(default="smooth", description="waypoints only: 'smooth' (through) or 'stop'")
    name: str | None = Field(default=None, max_length=64)

    @model_validator(mode="after")
    def _kind_fields(self) -> TrajectoryRequest:
        if self.kind == "waypoints" and (self.velocities is not None or self.accelerations is not None):
            raise ValueError("velocities and accelerations are only accepted with kind 'samples'")
        if self.kind == "samples" and "style" in self.model_fields_set:
            raise ValueError("style is only accepted with kind 'waypoints'")
        return self

    def build(
        self, robot: RobotConfig, limits: Limits | None = None, start_pose: npt.ArrayLike | None = None
    ) -> Trajectory:
        """The validated :class:`Trajectory`; raises :class:`TrajectoryError` on rejection."""
        if self.kind == "waypoints":
            return Trajectory.from_waypoints(
                self.times, self.poses, robot, limits, style=self.style, name=self.name, start_pose=start_pose
            )
        return Trajectory.from_samples(
            self.times, self.poses, robot, self.velocities, self.accelerations, limits,
            name=self.name, start_pose=start_pose,
        )  # fmt: skip
