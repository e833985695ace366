"""The safety supervisor: checks every command before it is written, decides the safe state.

Checks, in this order, each cycle (the first violation wins and names itself):

=====================  ==============================================  =========
check                  violated when                                   action
=====================  ==============================================  =========
``estop``              an e-stop was requested (REST, zenoh, console)  ``stop``
``drive``              the drive reports ``health.ok = False``          ``stop``
``nonfinite``          a set-point, feed-forward or tension is NaN/inf  ``stop``
``estimator``          the stack could not estimate the pose (FK did    ``stop``
                       not converge) for ``estimator_cycles`` cycles,
                       or the FK residual exceeds ``max_fk_residual``
                       (inconsistent encoders: frozen, slipped, broken)
``tension``            a commanded tension leaves [f_min, f_max], or    ``hold``
                       no feasible distribution exists
``workspace``          the pose leaves the workspace box, or the        ``hold``
                       capacity margin of the gravity wrench (checked
                       every ``margin_every`` cycles, see below) is <= 0
``velocity``           the estimated speed exceeds the limit            ``hold``
``tracking``           the pose is further than ``max_tracking_error``  ``hold``
                       from the reference
``overrun``            ``overrun_burst`` deadline overruns within the   ``hold``
                       last 1000 cycles
=====================  ==============================================  =========

Safe states:

``hold``
    the trajectory is dropped and the stack holds the present pose (the last good pose
    estimate) with tensions from the distribution, inside [f_min, f_max]: the platform
    stays where it is, under control.  Used when the controller and the drives are
    healthy and the *motion* is the problem.
``stop``
    a controlled stop: the command is not written; the drives are deactivated, which on
    the simulated drive (and a CiA 402 drive's quick stop) holds the axes at their
    present lengths with the holding torques.  Used when the controller's own inputs or
    outputs cannot be trusted (drive fault, no pose, NaN) or on e-stop.

A ``hold`` whose own command violates a check escalates to ``stop``.

The capacity margin is the one expensive check (a compiled kernel over all facets,
60-140 us on the MiCaRoSi against ~5 us for the rest).  Alone it computes inside
:meth:`Supervisor.check` every ``margin_every`` cycles.  The real-time loop sets
``defer_margin`` and instead calls :meth:`Supervisor.update_margin` after the cycle's
write, in the time left before the next deadline; the next check acts on the result.
That keeps the margin out of the cycle's compute time (it made every tenth cycle
~140 us longer and was a third of the overruns) at the cost of one cycle of delay.  When
the loop finds no spare time for ``2 * margin_every`` cycles, the check computes it
inline again, so the margin is never older than ``3 * margin_every`` cycles.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from cdpr.config import RobotConfig
from cdpr.kinematics import SimplifiedKinematics
from cdpr.signals import Command
from cdpr.types import FloatArray
from cdpr.workspace import CapacityMarginCheck, gravity_wrench_set

__all__ = ["Action", "Violation", "SupervisorLimits", "Supervisor"]

_sum, _min, _max = np.add.reduce, np.minimum.reduce, np.maximum.reduce


class Action(enum.Enum):
    """What the loop does about a violation."""

    HOLD = "hold"
    STOP = "stop"


@dataclass(frozen=True)
class Violation:
    """A failed check: ``check`` (its name in the table), ``action`` and the reason in words."""

    check: str
    action: Action
    reason: str


@dataclass(frozen=True)
class SupervisorLimits:
    """Thresholds of the checks (SI units).

    ``max_speed`` m/s and ``max_rate`` rad/s of the estimated platform motion;
    ``max_tracking_error`` m; ``estimator_cycles`` consecutive cycles without a pose;
    ``overrun_burst`` overruns within the last 1000 cycles; ``margin_every`` cycles
    between two capacity-margin checks (123 us each on the MiCaRoSi);
    ``max_fk_residual`` m, the RMS length residual of the forward kinematics above which
    the encoders count as inconsistent (rigid cables: ~1e-9 m; elastic cables without the
    stack's stretch correction reach 0.1-0.5 mm, so raise it there).
    """

    max_speed: float = 1.0
    max_rate: float = 2.0
    max_tracking_error: float = 0.05
    estimator_cycles: int = 3
    overrun_burst: int = 20
    margin_every: int = 10
    max_fk_residual: float = 5e-4

    def __post_init__(self) -> None:
        for name in ("max_speed", "max_rate", "max_tracking_error", "max_fk_residual"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be > 0, got {v}")
        for name in ("estimator_cycles", "overrun_burst", "margin_every"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: must be >= 1")


class Supervisor:
    """Checks one cycle's command; see the module docstring."""

    def __init__(self, robot: RobotConfig, limits: SupervisorLimits | None = None) -> None:
        self.robot = robot
        self.limits = limits or SupervisorLimits()
        self._lo_hi = (
            tuple(float(v) for v in robot.workspace.min),
            tuple(float(v) for v in robot.workspace.max),
        )
        self._wset = gravity_wrench_set(robot)
        self._margin = CapacityMarginCheck(self._wset, robot.m, robot.tension.min, robot.tension.max)
        self._kin = SimplifiedKinematics(robot)
        self._cycle = 0
        self._no_pose = 0
        self._overruns: deque[int] = deque()
        self.last_margin = math.inf
        self.defer_margin = False  # see the module docstring
        self._margin_cycle = 0  # the check's cycle count at the last margin
        self._margin_new = False  # a margin not yet acted on by a check
        self._margin_pose: FloatArray | None = None  # the pose the next margin is for
        self._margin_at = np.full(6, np.nan)  # the pose of the last margin

    def margin_due(self) -> bool:
        """Whether the capacity margin of the last checked pose is due (``margin_every``)."""
        return self._margin_pose is not None and self._cycle - self._margin_cycle >= self.limits.margin_every

    def update_margin(self) -> float:
        """Compute the capacity margin (N) of the pose of the last :meth:`check` that got
        to the workspace test; the next :meth:`check` acts on it.  ``A = -J^T`` (2.22).

        Call it before the next cycle's pose estimate is computed: the pose array is the
        stack's, held by reference.
        """
        pose = self._margin_pose
        if pose is None:
            raise RuntimeError("no pose checked yet: the margin needs a pose")
        _, J = self._kin.lengths_jacobian(pose)
        self.last_margin = self._margin(-J.T)
        self._margin_at = pose.copy()
        self._margin_cycle = self._cycle
        self._margin_new = True
        return self.last_margin

    def reset(self) -> None:
        """Forget the counters (after a fault reset)."""
        self._no_pose = 0
        self._overruns.clear()
        self._margin_new = False
        self._margin_pose = None

    def check(
        self,
        command: Command,
        tensions: FloatArray,
        status: str,
        pose: FloatArray,
        rate: FloatArray,
        reference: FloatArray,
        drive_ok: bool,
        overrun: bool,
        estop: bool,
        drive_reason: str = "",
        residual: float = 0.0,
    ) -> Violation | None:
        """The first violated check of this cycle, or ``None``.

        ``pose``/``rate`` are the stack's estimate (m, rad; m/s, rad/s Euler rates),
        ``reference`` the reference pose, ``status`` the stack's status.
        """
        self._cycle += 1
        lim = self.limits
        if overrun:
            self._overruns.append(self._cycle)
        while self._overruns and self._overruns[0] <= self._cycle - 1000:
            self._overruns.popleft()
        if estop:
            return Violation("estop", Action.STOP, "e-stop requested")
        if not drive_ok:
            return Violation("drive", Action.STOP, f"drive fault: {drive_reason or 'health not ok'}")
        # a finite sum means finite entries (one reduction instead of an element-wise test;
        # the ufunc's own reduce: np.sum's wrapper costs twice as much at this size)
        total = float(_sum(command.setpoints)) + float(_sum(tensions))
        if command.feedforward is not None:
            total += float(_sum(command.feedforward))
        if not math.isfinite(total):
            return Violation("nonfinite", Action.STOP, "non-finite value in the command or the tensions")
        if status == "fk_not_converged" or not math.isfinite(float(_sum(pose))):
            self._no_pose += 1
            if self._no_pose >= lim.estimator_cycles:
                return Violation(
                    "estimator", Action.STOP,
                    f"no pose estimate for {self._no_pose} cycles (forward kinematics did not converge)",
                )  # fmt: skip
            return None  # the stack holds its last tensions meanwhile
        self._no_pose = 0
        if residual > lim.max_fk_residual:
            return Violation(
                "estimator", Action.STOP,
                f"forward-kinematics residual {residual * 1e3:.2f} mm above "
                f"{lim.max_fk_residual * 1e3:.2f} mm: the encoder lengths are inconsistent "
                "(frozen, slipped or broken cable/encoder)",
            )  # fmt: skip
        f_lo, f_hi = self.robot.tension.min, self.robot.tension.max
        if status == "tension_infeasible":
            return Violation("tension", Action.HOLD, "no tension distribution inside the limits exists")
        if float(_min(tensions)) < f_lo - 1e-6 or float(_max(tensions)) > f_hi + 1e-6:
            k = int(np.argmax(np.maximum(f_lo - tensions, tensions - f_hi)))
            return Violation(
                "tension",
                Action.HOLD,
                f"cable {k + 1} tension {tensions[k]:.1f} N outside [{f_lo}, {f_hi}] N",
            )
        # the rest on Python floats: a numpy scalar per element costs more than the lists
        x, y, z = pose[:3].tolist()
        (lx, ly, lz), (hx, hy, hz) = self._lo_hi
        if not (lx <= x <= hx and ly <= y <= hy and lz <= z <= hz):
            return Violation(
                "workspace",
                Action.HOLD,
                f"position {[round(x, 3), round(y, 3), round(z, 3)]} m outside the box",
            )
        self._margin_pose = pose
        age = self._cycle - self._margin_cycle
        if age >= lim.margin_every and (not self.defer_margin or age >= 3 * lim.margin_every):
            self.update_margin()
        if self._margin_new:
            self._margin_new = False
            if not self.last_margin > 0:
                return Violation(
                    "workspace", Action.HOLD,
                    f"capacity margin {self.last_margin:.2f} N at {np.round(self._margin_at, 3).tolist()}: "
                    "outside the wrench-feasible workspace",
                )  # fmt: skip
        vx, vy, vz, wa, wb, wc = rate.tolist()
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if speed > lim.max_speed:
            return Violation("velocity", Action.HOLD, f"speed {speed:.3f} m/s above {lim.max_speed} m/s")
        wrate = max(abs(wa), abs(wb), abs(wc))
        if wrate > lim.max_rate:
            return Violation(
                "velocity", Action.HOLD, f"angular rate {wrate:.3f} rad/s above {lim.max_rate} rad/s"
            )
        rx, ry, rz = reference[:3].tolist()
        err = math.sqrt((rx - x) ** 2 + (ry - y) ** 2 + (rz - z) ** 2)
        if err > lim.max_tracking_error:
            return Violation(
                "tracking", Action.HOLD,
                f"tracking error {err * 1e3:.1f} mm above {lim.max_tracking_error * 1e3:.0f} mm",
            )  # fmt: skip
        if len(self._overruns) >= lim.overrun_burst:
            n = len(self._overruns)
            self._overruns.clear()
            return Violation("overrun", Action.HOLD, f"{n} deadline overruns within 1000 cycles")
        return None
