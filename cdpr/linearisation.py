"""The simulated robot over one control period, linearised about its present state.

For a :class:`cdpr.plant.Plant` in a state ``y`` with motor torques ``tau`` held over the
period ``T``, the map from the state at the start of the period to the state at its end
is, for small deviations,

``dx_{k+1} = A dx_k + B dtau_k + E w_k``

with ``dx`` the state's deviation in the minimal coordinates of
:meth:`cdpr.plant.Plant.deviation` (position, world rotation vector, linear and angular
velocity, motor angles and speeds: ``n = 12 + 2m``), ``dtau`` (m,) the change of the
motor torques (N m) and ``w`` (6,) an external wrench (N, N m, world frame, about the
platform origin) held over the period.  ``A``, ``B`` and ``E`` are central differences of
the plant's own integrator (one period of :meth:`Plant.step` per column and sign), so
they contain everything the plant integrates -- platform dynamics (2.28), the elastic
cables, the drums (4.30) and their viscous friction -- discretised exactly as it is
simulated, without a hand-derived Jacobian to keep in step with it.  ``C_tension`` (m, n)
is the derivative of the cable tensions (N) with respect to the state at the start of a
period (the elastic cable law: stretch and stretch rate).

These are the Jacobians ``A_k = df/dx``, ``B_k = df/du`` of the extended Kalman filter,
thesis (2.77)--(2.80), taken of the discrete map itself, so that the conversion of a
continuous-time model (2.81) is not needed: the plant's RK4 steps are the discretisation.

The map is smooth only where the plant is: Coulomb friction and stiction switch at zero
motor speed, so linearise a plant whose drivetrain friction is viscous (a copy with its
friction replaced) or whose drums all slide, and treat the rest as disturbance.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cdpr.plant import Plant
from cdpr.types import FloatArray

#: Central-difference steps: state (its SI units), motor torque (N m), wrench (N, N m).
#: The state step sits where rounding (``1e-16 |y| / eps``) and the curvature of the map
#: (``eps^2``) are both below 1e-8 of the derivative for the MiCaRoSi.
EPS_STATE, EPS_TORQUE, EPS_WRENCH = 1e-7, 1e-4, 1e-2


@dataclass(frozen=True)
class PeriodModel:
    """The plant's one-period map linearised about ``(state, torque)``; see the module docstring.

    Attributes
    ----------
    A : (n, n) state transition over the period, minimal coordinates
    B : (n, m) response to a change of the motor torques (N m) held over the period
    E : (n, 6) response to an external wrench (N, N m, world frame) held over the period
    C_tension : (m, n) tension (N) per unit deviation of the state at the period's start
    drift : (n,) where the unperturbed period ends relative to where it started (zero at
        a static equilibrium under ``torque``)
    torque : (m,) the motor torques (N m) linearised about
    tension : (m,) the cable tensions (N) at the state linearised about
    period : the period T (s)
    """

    A: FloatArray
    B: FloatArray
    E: FloatArray
    C_tension: FloatArray
    drift: FloatArray
    torque: FloatArray
    tension: FloatArray
    period: float

    @property
    def m(self) -> int:
        """Number of cables (and motors)."""
        return int(self.B.shape[1])

    @property
    def n(self) -> int:
        """Length of the minimal state, ``12 + 2 m``."""
        return int(self.A.shape[0])

    @property
    def angle_rows(self) -> slice:
        """The rows of the motor angles in the minimal state (what encoders measure)."""
        return slice(12, 12 + self.m)

    def predict(
        self, dx: npt.ArrayLike, dtau: npt.ArrayLike | None = None, wrench: npt.ArrayLike | None = None
    ) -> FloatArray:
        """The deviation (n,) at the period's end from the deviation ``dx`` (n,) at its start,
        the torque change ``dtau`` (m,) N m and the wrench ``wrench`` (6,) (both default 0),
        relative to the end of the unperturbed period."""
        out: FloatArray = self.A @ np.asarray(dx, dtype=float)
        if dtau is not None:
            out = out + self.B @ np.asarray(dtau, dtype=float)
        if wrench is not None:
            out = out + self.E @ np.asarray(wrench, dtype=float)
        return out


def linearise_period(
    plant: Plant,
    torque: npt.ArrayLike | None = None,
    period: float | None = None,
    internal_step: float | None = None,
) -> PeriodModel:
    """Linearise ``plant``'s map over one ``period`` (default: the control period) with the
    motor torques ``torque`` (m,) N m held (default: :attr:`Plant.hold_torques`), about its
    present state; ``internal_step`` (s) is the integration step (default ``plant.dt``).

    ``plant`` is not changed: every difference runs on a copy.  Costs ``2 (n + m + 6)``
    periods of the plant (84 for the MiCaRoSi, about 0.035 s here).  Raises ``ValueError`` for
    finite-element cables (no minimal coordinates) or a malformed ``torque``.
    """
    m = plant.params.m
    n = plant.minimal_dimension
    tau = plant.hold_torques if torque is None else np.asarray(torque, dtype=float)
    if tau.shape != (m,) or not np.all(np.isfinite(tau)):
        raise ValueError(f"torque must be a finite ({m},) array of motor torques (N m), got {torque!r}")
    T = plant.robot.sample_times.control if period is None else float(period)
    h = plant.dt if internal_step is None else float(internal_step)
    if not (T > 0 and math.isfinite(T) and h > 0 and math.isfinite(h)):
        raise ValueError(f"period and internal_step must be > 0, got {period} and {internal_step}")
    base = copy.deepcopy(plant)
    base.displace(np.zeros(n))  # the tensions of the state itself, not of the last step's end
    base.deviation(base)  # raises for finite-element cables before any run

    def end(
        dx: FloatArray | None = None, dtau: FloatArray | None = None, w: FloatArray | None = None
    ) -> Plant:
        p = base.probe_copy()
        if dx is not None:
            p.displace(dx)
        if w is not None:
            p.add_wrench(w)
        p.step(tau if dtau is None else tau + dtau, duration=T, internal_step=h)
        return p

    nominal = end()

    def tension_at(dx: FloatArray) -> FloatArray:
        p = base.probe_copy()
        p.displace(dx)
        return p.state.tension

    A = _central(lambda e: end(dx=e).deviation(nominal), n, EPS_STATE)
    B = _central(lambda e: end(dtau=e).deviation(nominal), m, EPS_TORQUE)
    E = _central(lambda e: end(w=e).deviation(nominal), 6, EPS_WRENCH)
    C = _central(tension_at, n, EPS_STATE)
    return PeriodModel(
        A=A, B=B, E=E, C_tension=C, drift=nominal.deviation(base), torque=tau.copy(),
        tension=base.state.tension, period=T,
    )  # fmt: skip


def _central(f: Callable[[FloatArray], FloatArray], size: int, eps: float) -> FloatArray:
    """Central differences of ``f`` at 0: the columns ``(f(eps e_j) - f(-eps e_j)) / (2 eps)``."""
    cols = []
    for j in range(size):
        e = np.zeros(size)
        e[j] = eps
        cols.append((f(e) - f(-e)) / (2.0 * eps))
    return np.column_stack(cols)
