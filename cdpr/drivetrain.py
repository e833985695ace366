"""Drivetrains: winch dynamics and friction laws, thesis §3.2.1, (3.7)--(3.10), (4.30).

One drivetrain is a servo motor turning a drum (directly or through a gear of ratio
``n`` = motor turns per drum turn) on which the cable winds.  Coordinates are on the
**motor side**: the motor angle ``theta`` (rad) is positive when the cable is **wound
in** (the cable shortens), so the free cable length is ``L = L_0 - (r_D / n) theta``.
With the inertia ``i_M`` of rotor and drum at the motor, the motor torque ``tau`` and
the cable tension ``f``, the winch model (4.30) / (3.8) reads

.. math:: i_M \\ddot\\theta = \\tau - \\frac{r_D}{n} f - \\tau_f(\\dot\\theta, t) - k_M \\theta ,

where ``tau_f`` is the friction torque and ``k_M`` the motor stiffness of (4.30).

Friction is a sum of composable pieces, all torques at the motor (N m):

* viscous ``b * omega``;
* Coulomb ``tau_c sign(omega)``;
* Stribeck: the sliding friction falls from the break-away level ``tau_s`` to ``tau_c``
  as ``tau_c + (tau_s - tau_c) exp(-|omega / omega_s|^delta)``;
* stiction with the break-away logic of ``sign*`` (3.7): at rest the friction balances
  the other torques up to ``tau_s`` and the drum stays still; once they exceed
  ``tau_s`` the drum breaks away and slides (Karnopp's model with a velocity window
  ``omega_eps`` for time-stepping);
* time-varying parameters (abrasion and lubrication, thesis (3.12)): piecewise-constant
  levels from a schedule, plus a linear drift.

:class:`Winch` integrates one or more such drivetrains on their own (a motor on a test
bench, or the drivetrain model (3.8)--(3.10) of the friction study of §3.2.1); inside the
robot the simulated plant (:mod:`cdpr.plant`) couples them to the platform with the same
friction kernels.  The low-level cascade of §3.1 and the command response (4.31) are in
:mod:`drivers.simulated` (the drive owns them, as on the real robot).

The scalar kernels are compiled with numba so the simulated plant calls the same code
as the rest of the toolkit (one implementation of each law).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np
import numpy.typing as npt

from cdpr.types import FloatArray

__all__ = [
    "FrictionParams",
    "friction_params_from_effect",
    "sliding_friction",
    "stribeck_level",
    "stribeck_levels",
    "sign_star",
    "schedule_levels",
    "winch_acceleration",
    "Winch",
]


@dataclass(frozen=True)
class FrictionParams:
    """Friction of one or more drivetrains (torques at the motor, N m; speeds rad/s).

    Attributes
    ----------
    viscous : viscous coefficient ``b`` in N m s/rad
    coulomb : sliding (Coulomb) level ``tau_c`` in N m
    static : break-away level ``tau_s >= tau_c`` in N m (stiction); equal to ``coulomb``
        when there is no stiction
    stribeck_velocity : ``omega_s`` in rad/s (0: no Stribeck curve, the level drops from
        ``tau_s`` to ``tau_c`` as soon as the drum slides)
    stribeck_exponent : ``delta`` (-), 2 for the Gaussian Stribeck curve
    stiction_velocity : Karnopp window ``omega_eps`` in rad/s below which a drum whose
        driving torque stays under ``tau_s`` is held at rest
    schedule_times : (k,) start times in s of the levels below (thesis (3.12))
    schedule_coulomb, schedule_static : (k,) ``tau_c`` and ``tau_s`` from each start time
    drift : relative change of ``tau_c`` and ``tau_s`` per second (abrasion), 1/s
    """

    viscous: float = 0.0
    coulomb: float = 0.0
    static: float = 0.0
    stribeck_velocity: float = 0.0
    stribeck_exponent: float = 2.0
    stiction_velocity: float = 1e-3
    schedule_times: tuple[float, ...] = ()
    schedule_coulomb: tuple[float, ...] = ()
    schedule_static: tuple[float, ...] = ()
    drift: float = 0.0

    def __post_init__(self) -> None:
        vals = {
            "viscous": self.viscous,
            "coulomb": self.coulomb,
            "static": self.static,
            "stribeck_velocity": self.stribeck_velocity,
            "stiction_velocity": self.stiction_velocity,
        }
        for k, v in vals.items():
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"friction.{k}: must be finite and >= 0, got {v}")
        if self.static < self.coulomb:
            raise ValueError(f"friction.static: must be >= coulomb ({self.coulomb}), got {self.static}")
        if not (math.isfinite(self.stribeck_exponent) and self.stribeck_exponent > 0):
            raise ValueError("friction.stribeck_exponent: must be > 0")
        n = len(self.schedule_times)
        if len(self.schedule_coulomb) != n or len(self.schedule_static) != n:
            raise ValueError("friction.schedule: times, coulomb and static must have equal length")
        if any(b <= a for a, b in zip(self.schedule_times, self.schedule_times[1:], strict=False)):
            raise ValueError("friction.schedule: times must increase")
        for c, s in zip(self.schedule_coulomb, self.schedule_static, strict=True):
            if not (0 <= c <= s and math.isfinite(s)):
                raise ValueError("friction.schedule: need 0 <= coulomb <= static at every entry")
        if not math.isfinite(self.drift):
            raise ValueError("friction.drift: must be finite")

    def arrays(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Schedule as arrays ``(times, coulomb, static)`` including the base level at -inf."""
        t = np.concatenate([[-np.inf], np.asarray(self.schedule_times, dtype=float)])
        c = np.concatenate([[self.coulomb], np.asarray(self.schedule_coulomb, dtype=float)])
        s = np.concatenate([[self.static], np.asarray(self.schedule_static, dtype=float)])
        return t, c, s


def friction_params_from_effect(effect: dict[str, Any] | None) -> FrictionParams:
    """Build :class:`FrictionParams` from the ``friction`` entry of ``RobotConfig.effects``.

    Keys: ``viscous``, ``coulomb``, ``static``, ``stribeck_velocity``,
    ``stribeck_exponent``, ``stiction_velocity``, ``drift`` and ``schedule``: a list of
    ``[t_start, coulomb, static]`` rows.  ``static`` defaults to ``coulomb``.
    """
    if not effect:
        return FrictionParams()
    known = {
        "viscous", "coulomb", "static", "stribeck_velocity", "stribeck_exponent",
        "stiction_velocity", "drift", "schedule",
    }  # fmt: skip
    unknown = set(effect) - known
    if unknown:
        raise ValueError(f"effects.friction: unknown keys {sorted(unknown)} (known: {sorted(known)})")
    sched = effect.get("schedule", []) or []
    try:
        rows = [tuple(float(v) for v in row) for row in sched]
    except (TypeError, ValueError):
        raise ValueError("effects.friction.schedule: rows must be [t_start, coulomb, static]") from None
    if any(len(r) != 3 for r in rows):
        raise ValueError("effects.friction.schedule: rows must be [t_start, coulomb, static]")
    coulomb = float(effect.get("coulomb", 0.0))
    return FrictionParams(
        viscous=float(effect.get("viscous", 0.0)),
        coulomb=coulomb,
        static=float(effect.get("static", coulomb)),
        stribeck_velocity=float(effect.get("stribeck_velocity", 0.0)),
        stribeck_exponent=float(effect.get("stribeck_exponent", 2.0)),
        stiction_velocity=float(effect.get("stiction_velocity", 1e-3)),
        schedule_times=tuple(r[0] for r in rows),
        schedule_coulomb=tuple(r[1] for r in rows),
        schedule_static=tuple(r[2] for r in rows),
        drift=float(effect.get("drift", 0.0)),
    )


@numba.njit(cache=True)
def schedule_levels(
    t: float, times: FloatArray, coulomb: FloatArray, static: FloatArray, drift: float
) -> tuple[float, float]:
    """Coulomb and break-away levels at time ``t`` (s) from a piecewise-constant schedule.

    ``times[0]`` is ``-inf`` (the base level); the last entry with ``times[k] <= t`` holds.
    A linear drift multiplies both by ``max(0, 1 + drift * t)`` (abrasion).
    """
    k = 0
    for j in range(times.shape[0]):
        if times[j] <= t:
            k = j
    scale = max(0.0, 1.0 + drift * t)
    return coulomb[k] * scale, static[k] * scale


@numba.njit(cache=True)
def sliding_friction(
    omega: float, viscous: float, tau_c: float, tau_s: float, omega_s: float, delta: float
) -> float:
    """Friction torque (N m) opposing a sliding speed ``omega`` (rad/s), ``omega != 0``.

    ``b omega + sign(omega) (tau_c + (tau_s - tau_c) exp(-|omega/omega_s|^delta))``
    (Stribeck; with ``omega_s = 0`` the level is ``tau_c``: Coulomb plus viscous).
    """
    if omega == 0.0:
        return 0.0
    return viscous * omega + math.copysign(stribeck_level(omega, tau_c, tau_s, omega_s, delta), omega)


@numba.njit(cache=True)
def stribeck_level(omega: float, tau_c: float, tau_s: float, omega_s: float, delta: float) -> float:
    """The sliding-friction level (N m) at the speed ``omega`` (rad/s, either sign):
    ``tau_c + (tau_s - tau_c) exp(-|omega/omega_s|^delta)``, or ``tau_c`` without a Stribeck
    curve (``omega_s = 0`` or ``tau_s <= tau_c``).  The magnitude in :func:`sliding_friction`."""
    if omega_s > 0.0 and tau_s > tau_c:
        return tau_c + (tau_s - tau_c) * math.exp(-((abs(omega) / omega_s) ** delta))
    return tau_c


@numba.njit(cache=True)
def stribeck_levels(
    omega: FloatArray, tau_c: float, tau_s: float, omega_s: float, delta: float
) -> FloatArray:
    """:func:`stribeck_level` of every speed of ``omega`` (n,) rad/s, (n,) N m."""
    out = np.empty(omega.shape[0])
    for i in range(omega.shape[0]):
        out[i] = stribeck_level(omega[i], tau_c, tau_s, omega_s, delta)
    return out


def sign_star(l_dot: npt.ArrayLike, f: npt.ArrayLike, k_c: npt.ArrayLike) -> FloatArray:
    """The modified signum ``sign*`` of thesis (3.7), element-wise.

    ``+1`` when moving forward (``l_dot > 0``) or at rest with the driving force above
    the break-away level (``f > k_c``), ``-1`` symmetrically, and ``f / k_c`` at rest
    below it -- so that the friction ``k_c sign*`` balances the driving force exactly
    and the drum does not move.  (The third case of (3.7) is printed as
    ``l_dot = 0 or f < k_c``; the consistent reading, used here, is ``l_dot = 0 and
    |f| <= k_c``.)  ``k_c = 0`` gives ``sign(l_dot)``.
    """
    v = np.asarray(l_dot, dtype=float)
    ff = np.asarray(f, dtype=float)
    k = np.asarray(k_c, dtype=float)
    v, ff, k = np.broadcast_arrays(v, ff, k)
    out = np.sign(v).astype(float)
    rest = v == 0
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(k > 0, ff / np.where(k > 0, k, 1.0), 0.0)
    out = np.where(rest, np.clip(ratio, -1.0, 1.0), out)
    return out


def winch_acceleration(
    theta: npt.ArrayLike,
    omega: npt.ArrayLike,
    torque: npt.ArrayLike,
    tension: npt.ArrayLike,
    *,
    inertia: npt.ArrayLike,
    drum_radius: npt.ArrayLike,
    gear_ratio: npt.ArrayLike = 1.0,
    stiffness: npt.ArrayLike = 0.0,
    friction: FrictionParams | None = None,
    t: float = 0.0,
) -> FloatArray:
    """Motor acceleration (rad/s^2) of winches in motion, thesis (4.30) / (3.8).

    ``i_M theta_ddot = tau - (r_D/n) f - tau_f(omega) - k_M theta`` for sliding drums
    (``omega != 0``); at ``omega = 0`` the stiction logic of :func:`sign_star` decides:
    a drum whose net driving torque stays under the break-away level has zero
    acceleration.  Arrays broadcast; units: rad, rad/s, N m, N, kg m^2, m.
    """
    fp = friction or FrictionParams()
    th, w, tau, f = (np.asarray(v, dtype=float) for v in (theta, omega, torque, tension))
    J = np.asarray(inertia, dtype=float)
    r = np.asarray(drum_radius, dtype=float) / np.asarray(gear_ratio, dtype=float)
    drive = tau - r * f - np.asarray(stiffness, dtype=float) * th
    times, cs, ss = fp.arrays()
    tau_c, tau_s = schedule_levels(float(t), times, cs, ss, fp.drift)
    w_b, drive_b = np.broadcast_arrays(w, drive)
    fr = np.empty(w_b.shape)
    for idx in np.ndindex(w_b.shape):
        wi = float(w_b[idx])
        if wi == 0.0:
            di = float(drive_b[idx])
            fr[idx] = di if abs(di) <= tau_s else math.copysign(tau_s, di)
        else:
            fr[idx] = sliding_friction(
                wi, fp.viscous, tau_c, tau_s, fp.stribeck_velocity, fp.stribeck_exponent
            )
    out: FloatArray = (drive_b - fr) / J
    return out


@numba.njit(cache=True)
def _winch_steps(
    theta: FloatArray,
    omega: FloatArray,
    stuck: npt.NDArray[np.bool_],
    tau: FloatArray,
    tension: FloatArray,
    rho: FloatArray,
    inertia: FloatArray,
    stiffness: FloatArray,
    viscous: float,
    omega_s: float,
    delta: float,
    omega_eps: float,
    times: FloatArray,
    cs: FloatArray,
    ss: FloatArray,
    drift: float,
    t0: float,
    h: float,
    n: int,
    fric_out: FloatArray,
) -> None:
    """``n`` semi-implicit Euler steps of ``h`` of (4.30) with stick--slip (in place).

    A stuck drum stays at rest while its net driving torque is within the break-away
    level ``tau_s`` (the friction balances it, ``sign*`` (3.7)); beyond it, it breaks away
    against the level ``tau_s``.  A sliding drum whose speed crosses zero (or falls inside
    the Karnopp window ``omega_eps``) in a step stops there and the next step decides.
    ``fric_out`` gets the friction torque of the last step.
    """
    for k in range(n):
        t = t0 + k * h
        tau_c, tau_s = schedule_levels(t, times, cs, ss, drift)
        for i in range(theta.shape[0]):
            drive = tau[i] - rho[i] * tension[i] - stiffness[i] * theta[i]
            w = omega[i]
            if stuck[i]:
                if abs(drive) <= tau_s:
                    fric_out[i] = drive
                    continue
                fr = math.copysign(tau_s, drive)
                w_new = h * (drive - fr) / inertia[i]
                stuck[i] = False
            else:
                fr = sliding_friction(w, viscous, tau_c, tau_s, omega_s, delta)
                w_new = w + h * (drive - fr) / inertia[i]
                crossed = w != 0.0 and w_new * w < 0.0 and tau_s > 0.0
                if crossed or (abs(w_new) < omega_eps and abs(drive) <= tau_s and tau_s > 0.0):
                    w_new = 0.0
                    stuck[i] = True
            fric_out[i] = fr
            omega[i] = w_new
            theta[i] += h * w_new


class Winch:
    """One or more drivetrains on their own, thesis (4.30) / (3.8)--(3.10).

    ``i_M theta_ddot = tau - (r_D/n) f - tau_f - k_M theta`` per drivetrain (motor side:
    ``theta`` rad, positive winding in; ``tau`` motor torque N m; ``f`` a cable tension
    acting on the drum, N, 0 for a detached motor), with the friction ``tau_f`` of
    :class:`FrictionParams` including stiction and the time schedule (3.12).  Fixed-step
    semi-implicit Euler at ``h`` (default 0.1 ms), stick--slip as described in
    :func:`_winch_steps`.  The length coordinate of (3.8) is ``l = (r_D / n) theta``
    (:attr:`length`): with ``drum_radius = 1`` it is the motor angle, as in the friction
    study of §3.2.1 whose Table 3.1 gives no drum.

    Parameters
    ----------
    inertia : rotor + drum inertia at the motor, kg m^2 (one value or one per drivetrain)
    friction : friction of every drivetrain (torques at the motor)
    stiffness : motor stiffness ``k_M``, N m/rad
    drum_radius, gear_ratio : ``r_D`` (m) and ``n``; ``rho = r_D / n``
    m : number of drivetrains
    step : integration step ``h``, s
    """

    def __init__(
        self,
        inertia: npt.ArrayLike,
        friction: FrictionParams | None = None,
        *,
        stiffness: npt.ArrayLike = 0.0,
        drum_radius: npt.ArrayLike = 1.0,
        gear_ratio: npt.ArrayLike = 1.0,
        m: int = 1,
        step: float = 1e-4,
    ) -> None:
        def vec(name: str, v: npt.ArrayLike, positive: bool) -> FloatArray:
            a = np.broadcast_to(np.asarray(v, dtype=float), (m,)).copy()
            ok = np.all(np.isfinite(a)) and (np.all(a > 0) if positive else np.all(a >= 0))
            if not ok:
                raise ValueError(
                    f"{name}: must be finite and {'> 0' if positive else '>= 0'}, got {a.tolist()}"
                )
            return a

        if m < 1:
            raise ValueError(f"m: need at least one drivetrain, got {m}")
        if not (math.isfinite(step) and step > 0):
            raise ValueError(f"step: must be > 0 s, got {step}")
        self.m = m
        self.inertia = vec("inertia", inertia, True)
        self.stiffness = vec("stiffness", stiffness, False)
        self.rho = vec("drum_radius", drum_radius, True) / vec("gear_ratio", gear_ratio, True)
        self.friction = friction or FrictionParams()
        self.h = float(step)
        self._sched = self.friction.arrays()
        self.t = 0.0
        self.theta = np.zeros(m)
        self.omega = np.zeros(m)
        self.friction_torque = np.zeros(m)
        self._stuck = np.full(m, self.friction.static > 0.0)

    @property
    def length(self) -> FloatArray:
        """``l = rho theta`` (m,), the coordinate of (3.8)."""
        return self.rho * self.theta

    @property
    def speed(self) -> FloatArray:
        """``l_dot = rho omega`` (m,)."""
        return self.rho * self.omega

    def step(self, torque: npt.ArrayLike, duration: float, tension: npt.ArrayLike = 0.0) -> None:
        """Advance ``duration`` s (a whole number of steps ``h``, at least one) under the
        motor torques (m,) N m and cable tensions (m,) N held constant."""
        tau = np.broadcast_to(np.asarray(torque, dtype=float), (self.m,)).copy()
        f = np.broadcast_to(np.asarray(tension, dtype=float), (self.m,)).copy()
        if not (np.all(np.isfinite(tau)) and np.all(np.isfinite(f))):
            raise ValueError("torque and tension must be finite")
        n = max(1, int(round(duration / self.h)))
        fp = self.friction
        times, cs, ss = self._sched
        _winch_steps(
            self.theta, self.omega, self._stuck, tau, f, self.rho, self.inertia, self.stiffness,
            fp.viscous, fp.stribeck_velocity, fp.stribeck_exponent, fp.stiction_velocity,
            times, cs, ss, fp.drift, self.t, self.h, n, self.friction_torque,
        )  # fmt: skip
        self.t += n * self.h
