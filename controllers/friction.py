"""Adaptive friction compensation and virtual cable lengths, thesis §3.2 and §3.2.1.

**Composite controller (3.11)** for one drivetrain per axis, in the length coordinate
``l`` of the winch model (3.8) (``l = (r_D / n) theta``; for a drive on a cable it is
the paid-out cable length, m)::

    u = f^-1(l_d, l_d', l_d'') + k_p e + k_d e' + k_i int e dt + k_c_hat sign*(...)

with ``e = l_d - l`` and the nominal inverse model ``f^-1 = (i_n l'' + f_v,n l' +
k_M,n l) / r_D`` of (3.8).  The static-friction estimate follows the adaptation law
(3.15), ``k_c_hat' = lambda_1 sign* (e' + lambda_2 e)``, integrated by explicit Euler
and kept ``>= 0`` (a friction level cannot be negative; the projection is ours, the
thesis does not say).  ``sign*`` is the modified signum (3.14) of the *measured* speed:
``+1`` / ``-1`` when the drive moves faster than ``epsilon_FC`` (Table 3.1's 0.001,
read as the velocity below which "``l_dot = 0``" holds in sampled data), and at rest
the ratio of the driving effort to the estimated break-away level, clipped to
``[-1, 1]`` (the third case of (3.7)), which is 0 when there is no driving effort.
The adaptation direction of (3.15) is the sign of the motion times the filtered error:
a drive that lags behind a forward motion raises the estimate.

**Virtual lengths (3.1)--(3.6)** for drives in position mode, which take lengths, not
torques: a length offset that the drive's cascade turns into the wanted torque.

* ``delta_TD`` (3.1): the tension ``f`` of the distribution needs the cable shorter than
  the geometric length by its elastic stretch, ``L = l E S / (E S + f)`` (a cable of
  free length ``L`` pulled to ``l`` carries ``E S (l - L) / L = f``), so
  ``delta_TD = L - l = -l f / (E S + f)``.
* ``delta_FC`` (3.4): the friction torque ``u_FC = k_c_hat sign*`` (acting along the
  cable length: positive pays out) is produced by the cascade's proportional path if
  the length set-point moves by ``delta_FC = rho u_FC / (K_p K_v)`` (``K_p`` position gain
  1/s, ``K_v`` velocity gain N m s/rad: torque per radian of position error
  ``K_p K_v``).  For a position-mode drive only the adaptive term is needed (the drive
  closes the PID loop itself): :meth:`AdaptiveFrictionCompensation.compensation`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cdpr.drivetrain import sign_star
from cdpr.types import FloatArray

__all__ = [
    "FrictionCompensationGains",
    "DrivetrainModel",
    "FCOutput",
    "AdaptiveFrictionCompensation",
    "tension_length_offset",
    "friction_length_offset",
]


def _positive(name: str, v: float, *, zero_ok: bool = False) -> float:
    x = float(v)
    if not math.isfinite(x) or x < 0 or (x == 0 and not zero_ok):
        raise ValueError(f"{name}: must be finite and {'>= 0' if zero_ok else '> 0'}, got {v!r}")
    return x


@dataclass(frozen=True)
class FrictionCompensationGains:
    """Gains of (3.11) and (3.15); defaults are thesis Table 3.1.

    Attributes
    ----------
    lambda1, lambda2 : adaptation gain ``lambda_FC,1`` (N m per (m/s) per s) and the
        error weight ``lambda_FC,2`` (1/s) of (3.15): 50 and 45
    kp, kd, ki : PID gains of (3.11) on the length error (N m/m, N m s/m, N m/(m s)):
        156.74, 3.08, 500
    epsilon : speed below which a drive counts as at rest in ``sign*`` (3.14), m/s: 0.001
    kc_init : initial estimate ``k_c_hat`` (N m), 0
    kc_max : upper bound of the estimate (N m); ``inf`` for none
    """

    lambda1: float = 50.0
    lambda2: float = 45.0
    kp: float = 156.74
    kd: float = 3.08
    ki: float = 500.0
    epsilon: float = 0.001
    kc_init: float = 0.0
    kc_max: float = math.inf

    def __post_init__(self) -> None:
        for name in ("lambda1", "lambda2", "kp", "kd", "ki", "epsilon", "kc_init"):
            object.__setattr__(self, name, _positive(name, getattr(self, name), zero_ok=True))
        if not (self.kc_max > 0 and not math.isnan(self.kc_max)):
            raise ValueError(f"kc_max: must be > 0, got {self.kc_max!r}")
        if self.kc_init > self.kc_max:
            raise ValueError(f"kc_init: must be <= kc_max ({self.kc_max}), got {self.kc_init}")


@dataclass(frozen=True)
class DrivetrainModel:
    """The controller's nominal drivetrain (3.8): ``i_n`` (kg m^2), ``f_v,n`` (N m s/rad),
    ``k_M,n`` (N m/rad) at the motor and ``rho = r_D / n`` (m; 1 for the angle
    coordinate of §3.2.1).  Table 3.1: 0.12, 0.002, 0.1."""

    inertia: float = 0.12
    viscous: float = 0.002
    stiffness: float = 0.1
    rho: float = 1.0

    def __post_init__(self) -> None:
        _positive("inertia", self.inertia)
        _positive("viscous", self.viscous, zero_ok=True)
        _positive("stiffness", self.stiffness, zero_ok=True)
        _positive("rho", self.rho)

    def inverse(self, l: FloatArray, l_dot: FloatArray, l_ddot: FloatArray) -> FloatArray:
        """``f^-1``: motor torque (N m) for the motion ``l, l_dot, l_ddot`` (m, m/s, m/s^2)
        of (3.8) without friction: ``(i l'' + f_v l' + k_M l) / rho``."""
        r = self.rho
        return np.asarray(
            (self.inertia * l_ddot + self.viscous * l_dot + self.stiffness * l) / r, dtype=float
        )


@dataclass(frozen=True)
class FCOutput:
    """One cycle of :class:`AdaptiveFrictionCompensation` (arrays (m,), N m unless noted).

    ``torque`` = ``feedforward + pid + compensation`` of (3.11); ``kc`` the estimate
    ``k_c_hat`` used in this cycle; ``sign`` the ``sign*`` value; ``error`` ``l_d - l`` (m).
    """

    torque: FloatArray
    feedforward: FloatArray
    pid: FloatArray
    compensation: FloatArray
    kc: FloatArray
    sign: FloatArray
    error: FloatArray


class AdaptiveFrictionCompensation:
    """The composite controller (3.11) with the adaptive static friction (3.14), (3.15).

    Parameters
    ----------
    model : nominal drivetrain for the feed-forward ``f^-1``
    gains : :class:`FrictionCompensationGains` (Table 3.1)
    m : number of axes
    compensate : ``False`` drops the adaptive term (PID + feed-forward only, the thesis's
        comparison run); the estimate is then not adapted either
    """

    def __init__(
        self,
        model: DrivetrainModel | None = None,
        gains: FrictionCompensationGains | None = None,
        m: int = 1,
        compensate: bool = True,
    ) -> None:
        if m < 1:
            raise ValueError(f"m: need at least one axis, got {m}")
        self.model = model or DrivetrainModel()
        self.gains = gains or FrictionCompensationGains()
        self.m = m
        self.compensate = compensate
        self.reset()

    def reset(self) -> None:
        """Integral and estimate back to their initial values."""
        self._integral = np.zeros(self.m)
        self._kc = np.full(self.m, self.gains.kc_init)

    @property
    def kc(self) -> FloatArray:
        """Current static-friction estimate ``k_c_hat`` (m,), N m."""
        return self._kc.copy()

    def _vec(self, name: str, v: npt.ArrayLike) -> FloatArray:
        a = np.broadcast_to(np.asarray(v, dtype=float), (self.m,))
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: must be finite, got {np.asarray(v).tolist()}")
        return a

    def sign(self, l_dot: FloatArray, effort: FloatArray) -> FloatArray:
        """``sign*`` (3.14) of the measured speed ``l_dot`` (m/s) with the dead band
        ``epsilon``; at rest the ratio of ``effort`` (N m) to the estimate, clipped."""
        v = np.where(np.abs(l_dot) > self.gains.epsilon, l_dot, 0.0)
        return sign_star(v, effort, self._kc)

    def update(
        self,
        l_des: npt.ArrayLike,
        l_dot_des: npt.ArrayLike,
        l_ddot_des: npt.ArrayLike,
        l: npt.ArrayLike,
        l_dot: npt.ArrayLike,
        dt: float,
    ) -> FCOutput:
        """One control cycle: desired motion and measured ``l``, ``l_dot`` (m, m/s) in,
        motor torque (3.11) out; advances the integral and (3.15) by ``dt`` s."""
        dt = _positive("dt", dt)
        ld, ldd, lddd = (self._vec(n, v) for n, v in (("l_des", l_des), ("l_dot_des", l_dot_des),
                                                      ("l_ddot_des", l_ddot_des)))  # fmt: skip
        x, xd = self._vec("l", l), self._vec("l_dot", l_dot)
        g = self.gains
        e, ed = ld - x, ldd - xd
        u_ff = self.model.inverse(ld, ldd, lddd)
        u_pid = g.kp * e + g.kd * ed + g.ki * self._integral
        self._integral = self._integral + dt * e
        u_fc, kc, s = self._adapt(e, ed, xd, u_ff + u_pid, dt)
        return FCOutput(u_ff + u_pid + u_fc, u_ff, u_pid, u_fc, kc, s, e)

    def compensation(
        self,
        l_des: npt.ArrayLike,
        l_dot_des: npt.ArrayLike,
        l: npt.ArrayLike,
        l_dot: npt.ArrayLike,
        effort: npt.ArrayLike,
        dt: float,
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """The adaptive term alone, for drives that close the position loop themselves:
        ``(u_FC, k_c_hat, sign*)`` (N m along the length coordinate, N m, -), with the
        driving ``effort`` (N m, same direction) for ``sign*`` at rest; adapts (3.15)."""
        dt = _positive("dt", dt)
        x, xd = self._vec("l", l), self._vec("l_dot", l_dot)
        e, ed = self._vec("l_des", l_des) - x, self._vec("l_dot_des", l_dot_des) - xd
        return self._adapt(e, ed, xd, self._vec("effort", effort), dt)

    def _adapt(
        self, e: FloatArray, ed: FloatArray, xd: FloatArray, effort: FloatArray, dt: float
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        kc = self._kc.copy()
        if not self.compensate:
            z = np.zeros(self.m)
            return z, kc, z
        g = self.gains
        s = self.sign(xd, effort)
        # (3.15), explicit Euler, projected onto [0, kc_max]
        self._kc = np.clip(kc + dt * g.lambda1 * s * (ed + g.lambda2 * e), 0.0, g.kc_max)
        return kc * s, kc, s


def tension_length_offset(
    tension: npt.ArrayLike, length: npt.ArrayLike, axial_stiffness: float
) -> FloatArray:
    """``delta_TD`` of (3.1) in m: ``-l f / (E S + f)``, the free length change that makes a
    cable pulled to ``length`` (m) carry ``tension`` (N); ``axial_stiffness`` = ``E S`` (N)."""
    f = np.asarray(tension, dtype=float)
    l = np.asarray(length, dtype=float)
    ea = _positive("axial_stiffness", axial_stiffness)
    if np.any(f <= -ea):
        raise ValueError("tension: must be > -E S")
    return np.asarray(-l * f / (ea + f), dtype=float)


def friction_length_offset(
    torque: npt.ArrayLike, rho: npt.ArrayLike, position_gain: npt.ArrayLike, velocity_gain: npt.ArrayLike
) -> FloatArray:
    """``delta_FC`` of (3.4) in m for a position-mode drive with a P (position, ``K_p`` 1/s)
    -- PI (velocity, ``K_v`` N m s/rad) cascade: ``rho u / (K_p K_v)``, the set-point shift
    whose proportional action is the torque ``u`` (N m, acting along the cable length:
    positive pays out, so the length set-point grows)."""
    u = np.asarray(torque, dtype=float)
    k = np.asarray(position_gain, dtype=float) * np.asarray(velocity_gain, dtype=float)
    if np.any(~np.isfinite(k)) or np.any(k <= 0):
        raise ValueError("position_gain and velocity_gain: must be finite and > 0")
    return np.asarray(np.asarray(rho, dtype=float) * u / k, dtype=float)
