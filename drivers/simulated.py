"""The simulated drive: :class:`cdpr.plant.Plant` behind the :class:`~drivers.base.Drive` interface.

:class:`SimulatedDrive` owns a plant and plays the part of the servo drives of the
MiCaRoSi (thesis §3.1): per axis a cyclic synchronous position, velocity or torque mode
(:class:`~drivers.base.AxisMode`) and, in the position and velocity modes, the drives'
own low-level cascade position -> velocity -> torque (thesis §3.1, Figure 4.23).

**Simulated time.**  Every :meth:`SimulatedDrive.read` advances the plant by one control
period ``T_c = robot.sample_times.control`` and returns the sample at its end -- except
the first read after :meth:`~SimulatedDrive.start`, which returns the initial sample at
``t = 0``.  The drive's clock is ``t = k T_c`` after ``k`` advancing reads.  During the
period the cascade runs at the plant's internal step ``plant.dt`` (one
``plant.step(torque, duration=plant.dt)`` per internal step, torques held over it).
The drive chooses that step no longer than ``cascade_period`` (default 125 us, the
velocity-loop cycle of a Beckhoff AX5000/AX8000 servo drive) and dividing ``T_c``: the
velocity loop is tuned for the drum plus the reflected platform, and when a cable goes
slack its drum runs free with a ~8x smaller inertia, i.e. a ~8x higher loop crossover,
which a 1 kHz loop would not survive but an 8 kHz loop does.

**Cascade** (per axis, motor side, :class:`CascadeGains`)::

    theta_sp = (l_home - l_sp) / rho_nominal                   position set-point, rad
    omega_sp = kp (theta_sp - theta) [+ d theta_sp / dt]       position loop (P), rad/s
    tau      = kv (e + 1/ti int e dt) + tau_ff,  e = omega_sp - omega    velocity loop (PI)

The position set-point is interpolated linearly over the control period (as a CiA 402
drive interpolates cyclic set-points), ``omega_sp`` is limited to the motor's rated
speed and the integrator stops while the torque saturates (anti-windup).  In velocity
mode ``omega_sp = -v_sp / rho_nominal`` directly; in torque mode the set-point is the
motor torque and the cascade is bypassed.  ``Command.feedforward`` (N m) is added to the
cascade output in the position and velocity modes (0x60B2).  The cascade's feedback is
the plant's encoder (quantised and noisy per the ``encoder`` effect) and motor speed.

**Holding.**  Until the first command after :meth:`~SimulatedDrive.activate`, and
whenever the drive is ``inactive`` or in ``fault``, every axis holds: position mode at
the lengths it had when the hold began, with ``plant.hold_torques`` as feed-forward.
This stands in for the holding brakes of the real motors (the plant has no brake
model): nothing falls, the platform stays where it is.

**Actuation** (effect ``actuation: {dead_time, lag, torque_dead_time, torque_lag}``,
thesis (4.31)).  The set-points and feed-forward torques pass through a command
channel per axis (a row of a :class:`cdpr.plant.CommandChannelBank`: dead time and
first-order lag, stepped at ``T_c``), so a command reaches the cascade delayed and
lagged.  The channel advances once per control period with the latest
accepted command (the cyclic process data: equivalent to "at each write" when the loop
writes once per cycle, and still right when it skips or repeats a write).  The
identified dead time (4.31) includes the one control period between a write and the
sample that can first show it, which the cyclic exchange of the simulation already
has, so the channel delays by ``round(dead_time / T_c) - 1`` periods and the measured
lengths respond ``round(dead_time / T_c)`` periods after the write.  Modes switch
without delay: when a command changes an axis's mode, that axis's channel restarts
from the present state expressed in the new mode (measured length, measured cable speed
or applied torque), and the velocity integrator is set so that the torque is
continuous; the new set-point then arrives with the usual delay.  (4.31) was identified
from length set-point to length in *position* mode, so it includes the drive's position
loop; the torque path (CST) passes only the field bus and the current loop, and has
its own ``torque_dead_time`` and ``torque_lag`` (default: the same as the position path).

**Faults** (:class:`Fault`, :meth:`SimulatedDrive.inject`).  A fault is active for the
samples with ``start <= t < start + duration``; plant-side faults act from the start of
the control period ending with the first such sample.  Kinds:

``stale``              the axis repeats its previous sample, ``fresh[axis] = False``
``dropped``            the whole read repeats the previous measurement (same ``t``, all
                       ``fresh = False``, no IMU sample); the plant keeps running
``frozen_encoder``     the reported angle and length of the axis stay at their value at
                       the fault's start (speed 0), ``fresh`` stays ``True``: silent
``encoder_spike``      one sample with ``magnitude`` m added to the axis length (and the
                       matching angle), at the first sample at or after ``start``
``slack_cable``        ``plant.pay_out(axis, magnitude)`` once at ``start``
``broken_cable``       ``plant.break_cable(axis)`` at ``start`` (permanent)
``torque_saturation``  ``plant.set_torque_limit(axis, magnitude)``; restored at the end

Sensor faults (``frozen_encoder``, ``encoder_spike``) corrupt what is *reported*; the
drive's own cascade keeps its feedback (a fault in the reporting path, so a frozen
reading does not run the motor away).  Every fault's begin and end is a health event;
``health().axis_ok`` is ``False`` only for what a real drive would notice itself
(``stale``, ``dropped`` on all axes, ``torque_saturation``), so the other faults stay
silent there.  An injected fault does not change the lifecycle state.

**Lifecycle** (:mod:`drivers.base`).  ``read()`` raises :class:`RuntimeError` in
``configured`` (nothing measures yet) and ``stopped``; in ``inactive``, ``active`` and
``fault`` it never raises.  A plant error or a non-finite measurement puts the drive in
``fault`` with a health event; there the simulation is frozen (its state is not to be
trusted) and ``read()`` repeats the last good measurement with ``fresh = False`` until
:meth:`~SimulatedDrive.reset_fault` returns to ``inactive``.  Invalid transitions
(e.g. ``activate()`` while ``configured``) raise :class:`RuntimeError`; ``stop()`` works
from every state.

The drive is deterministic for a given seed: the only randomness is the plant's.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from typing import Literal, get_args

import numba
import numpy as np
import numpy.typing as npt

from cdpr.arguments import all_finite
from cdpr.config import RobotConfig
from cdpr.plant import CommandChannelBank, Plant, PlantMeasurement, PlantParams
from cdpr.types import FloatArray
from drivers.base import AxisMode, Command, Drive, Health, Lifecycle, Measurement, WriteStatus

__all__ = ["CascadeGains", "Fault", "FaultKind", "SimulatedDrive"]

FaultKind = Literal[
    "stale",
    "dropped",
    "frozen_encoder",
    "encoder_spike",
    "slack_cable",
    "broken_cable",
    "torque_saturation",
]
_FAULT_KINDS: tuple[str, ...] = get_args(FaultKind)
_EPS_T = 1e-9  # s, tolerance of the fault clock

# what a real drive notices itself (health().axis_ok); the others are silent there
_DETECTED = {"stale", "dropped", "torque_saturation"}


def _axis_array(val: npt.ArrayLike, name: str) -> FloatArray:
    arr = np.array(val, dtype=float).reshape(-1)
    if arr.size == 0 or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"CascadeGains.{name} must be finite and > 0, got {val!r}")
    arr.setflags(write=False)
    return arr


@dataclass(frozen=True, eq=False)
class CascadeGains:
    """Gains of the low-level cascade of one drive per axis (thesis §3.1).

    Each field is a scalar (all axes) or an ``(m,)`` array; they are stored as read-only
    1-D arrays.

    Attributes
    ----------
    kp : position-loop proportional gain, 1/s (velocity set-point rad/s per rad of error)
    kv : velocity-loop proportional gain, N m s/rad (torque per rad/s of speed error)
    ti : velocity-loop integral time, s (``tau = kv (e + 1/ti int e dt)``)
    velocity_feedforward : add the derivative of the position set-point to the velocity
        set-point in position mode (faster tracking; a set-point step then asks for a
        one-period speed burst, limited to the rated speed)
    """

    kp: FloatArray
    kv: FloatArray
    ti: FloatArray
    velocity_feedforward: bool = True

    def __post_init__(self) -> None:
        for name in ("kp", "kv", "ti"):
            object.__setattr__(self, name, _axis_array(getattr(self, name), name))

    @classmethod
    def for_robot(
        cls,
        robot_or_params: RobotConfig | PlantParams,
        bandwidth_hz: float = 100.0,
        *,
        position_ratio: float = 0.2,
        integral_ratio: float = 20.0,
        velocity_feedforward: bool = True,
    ) -> CascadeGains:
        """Gains from the drivetrain inertia and the platform mass reflected on one axis.

        The velocity loop sees the inertia ``J_eff = J_M + rho^2 m_P`` per axis (kg m^2):
        the motor and drum inertia at the motor ``J_M`` plus the whole platform mass
        ``m_P`` reflected through the nominal drum radius over gear ratio ``rho`` (m/rad),
        an upper bound of what one axis has to move (the platform is shared by all
        cables).  With ``omega_v = 2 pi bandwidth_hz`` the PI velocity loop gets

        * ``kv = J_eff omega_v`` (N m s/rad): open-loop crossover ``omega_v`` on ``J_eff``;
        * ``ti = integral_ratio / omega_v`` (s): the PI corner a factor ``integral_ratio``
          below the crossover;

        and the proportional position loop ``kp = position_ratio * omega_v`` (1/s), a
        bandwidth ``position_ratio`` (default 1/5) of the velocity loop's.  The default
        ``integral_ratio = 20`` gives ``ti = 4 / kp``: below ``sqrt(kp / ti)`` the
        cascade's dynamic stiffness ``kv (1 + 1/(ti s)) (s + kp)`` acts as a *negative*
        damper on the cable, and with elastic cables a corner at ``omega_v / 4`` (``ti = 0.8
        / kp``) let a ~21 Hz platform mode grow slowly; ``ti >= 4 / kp`` keeps that corner
        at ~10 Hz where the modes are damped.  Velocity feed-forward is on by default: the
        P position loop alone would lag by ``1 / kp`` (8 ms at 100 Hz), with it the
        position response is close to the identified lag of (4.31).  On a smaller
        true inertia (a slack cable, a lighter platform share) the velocity loop is only
        faster: a PI on an inertia keeps its phase above -180 deg, and the cascade
        period of :class:`SimulatedDrive` keeps the sampling lag small up to ~8x the
        design crossover.  Velocity-loop bandwidths of 100--150 Hz are typical for these
        servo drives.

        Parameters
        ----------
        robot_or_params : the robot (its nominal drums, motors and ``controller_platform``
            are used) or plant parameters (``rho_nominal``, ``inertia_motor``, ``mass``)
        bandwidth_hz : velocity-loop bandwidth, Hz
        position_ratio : position-loop bandwidth over velocity-loop bandwidth
        integral_ratio : ``omega_v ti``
        velocity_feedforward : see the class docstring
        """
        for name, v in (
            ("bandwidth_hz", bandwidth_hz),
            ("position_ratio", position_ratio),
            ("integral_ratio", integral_ratio),
        ):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")
        if isinstance(robot_or_params, PlantParams):
            rho = np.asarray(robot_or_params.rho_nominal, dtype=float)
            jm = np.asarray(robot_or_params.inertia_motor, dtype=float)
            mass = float(robot_or_params.mass)
        else:
            r = robot_or_params
            pairs = list(zip(r.drum_list, r.motor_list, strict=True))
            rho = np.array([d.radius / mo.gear_ratio for d, mo in pairs])
            jm = np.array([mo.rotor_inertia + d.inertia / mo.gear_ratio**2 for d, mo in pairs])
            mass = float(r.controller_platform.mass)
        j_eff = jm + rho**2 * mass
        omega_v = 2.0 * math.pi * bandwidth_hz
        return cls(
            kp=np.full(rho.shape, position_ratio * omega_v),
            kv=j_eff * omega_v,
            ti=np.full(rho.shape, integral_ratio / omega_v),
            velocity_feedforward=velocity_feedforward,
        )


@dataclass(frozen=True)
class Fault:
    """A fault to inject into a :class:`SimulatedDrive` (see the module docstring).

    Attributes
    ----------
    kind : one of :data:`FaultKind`
    axis : the affected axis (``0 <= axis < m``); ignored (may be ``None``) for ``dropped``
    start : drive time at which the fault begins, s
    duration : how long it lasts, s, or ``None`` for ever; ignored by the one-shot kinds
        ``encoder_spike`` (one sample), ``slack_cable`` and ``broken_cable``
    magnitude : ``encoder_spike``: length offset, m; ``slack_cable``: paid-out length, m
        (> 0); ``torque_saturation``: torque limit, N m (>= 0); unused otherwise
    """

    kind: FaultKind
    axis: int | None = None
    start: float = 0.0
    duration: float | None = None
    magnitude: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in _FAULT_KINDS:
            raise ValueError(f"unknown fault kind {self.kind!r} (known: {', '.join(_FAULT_KINDS)})")
        if self.kind != "dropped" and (self.axis is None or int(self.axis) != self.axis or self.axis < 0):
            raise ValueError(f"fault {self.kind!r} needs an axis >= 0, got {self.axis!r}")
        if not (math.isfinite(self.start) and self.start >= 0):
            raise ValueError(f"fault start must be finite and >= 0, got {self.start}")
        if self.duration is not None and not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"fault duration must be None or finite and > 0, got {self.duration}")
        if not math.isfinite(self.magnitude):
            raise ValueError("fault magnitude must be finite")
        if self.kind == "slack_cable" and not self.magnitude > 0:
            raise ValueError("slack_cable needs magnitude > 0 (paid-out length, m)")
        if self.kind == "torque_saturation" and not self.magnitude >= 0:
            raise ValueError("torque_saturation needs magnitude >= 0 (torque limit, N m)")

    def describe(self) -> str:
        """Short text for health events."""
        where = "all axes" if self.kind == "dropped" else f"axis {self.axis}"
        extra = (
            f", magnitude {self.magnitude:g}"
            if self.kind in ("encoder_spike", "slack_cable", "torque_saturation")
            else ""
        )
        return f"{self.kind} on {where}{extra}"


class _FaultRecord:
    """Bookkeeping of one injected fault."""

    __slots__ = ("fault", "begun", "ended", "saved", "frozen_angle", "frozen_length")

    def __init__(self, fault: Fault) -> None:
        self.fault = fault
        self.begun = False
        self.ended = False
        self.saved = 0.0  # torque limit before a torque_saturation
        self.frozen_angle: float | None = None
        self.frozen_length: float | None = None

    @property
    def active(self) -> bool:
        return self.begun and not self.ended


class SimulatedDrive(Drive):
    """``m`` simulated servo axes driving a :class:`cdpr.plant.Plant`; see the module docstring.

    Parameters
    ----------
    robot : the robot; ``robot.effects`` configures the plant and the ``actuation`` channel
    seed : seed of the plant's random generator (noise, random geometry errors)
    gains : cascade gains; default :meth:`CascadeGains.for_robot` of the plant's parameters
    pose : (6,) start pose of the plant, ``[r m, roll-pitch-yaw rad]`` (default: centre)
    tensions : (m,) start tensions of the plant, N (default: an equilibrium)
    dt : internal plant step, s; must divide the control period.  Default: the plant's
        own choice, refined to at most ``cascade_period``
    cascade_period : longest internal step (cascade cycle) the drive accepts by default, s

    Attributes
    ----------
    plant : the simulated robot (its ``state`` is the truth, for tests and figures)
    m : number of axes
    gains : the cascade gains in use
    """

    def __init__(
        self,
        robot: RobotConfig,
        *,
        seed: int = 0,
        gains: CascadeGains | None = None,
        pose: npt.ArrayLike | None = None,
        tensions: npt.ArrayLike | None = None,
        dt: float | None = None,
        cascade_period: float = 1.25e-4,
    ) -> None:
        if not (math.isfinite(cascade_period) and cascade_period > 0):
            raise ValueError(f"cascade_period must be > 0, got {cascade_period}")
        self.robot = robot
        self.m = robot.m
        self._Tc = float(robot.sample_times.control)
        plant = Plant(robot, seed=seed, pose=pose, tensions=tensions, dt=dt)
        self._natural_dt = plant.dt  # the plant's own step: enough while no cascade runs
        if dt is None and plant.dt > cascade_period * (1.0 + 1e-9):
            n = math.ceil(self._Tc / cascade_period - 1e-9)
            plant = Plant(robot, seed=seed, pose=pose, tensions=tensions, dt=self._Tc / n)
        self.plant = plant
        self._n_sub = int(round(self._Tc / plant.dt))
        if self._n_sub < 1 or abs(self._n_sub * plant.dt - self._Tc) > 1e-9 * self._Tc:
            raise ValueError(f"the plant step {plant.dt} s must divide the control period {self._Tc} s")
        p = plant.params
        m = self.m
        self.gains = gains if gains is not None else CascadeGains.for_robot(p)
        g = self.gains
        try:
            self._kp = np.broadcast_to(g.kp, (m,)).copy()
            self._kv = np.broadcast_to(g.kv, (m,)).copy()
            self._ti = np.broadcast_to(g.ti, (m,)).copy()
        except ValueError:
            raise ValueError(f"gains must be scalars or ({m},) arrays") from None
        self._rho = p.rho_nominal.copy()
        self._home = plant.home_lengths.copy()
        self._limit = p.torque_limit.copy()  # the cascade's view of the current limits (anti-windup)
        # no rated speed in the robot file: the velocity loop is not limited
        self._omega_max = np.array(
            [math.inf if mo.rated_speed is None else mo.rated_speed for mo in robot.motor_list]
        )

        act = robot.effects.get("actuation") or {}
        self._dead_time = float(act.get("dead_time", 0.0))
        self._lag = float(act.get("lag", 0.0))
        # the torque path (CST) has its own timing; (4.31) was identified in position mode
        self._dead_time_trq = float(act.get("torque_dead_time", self._dead_time))
        self._lag_trq = float(act.get("torque_lag", self._lag))
        for key, val in (
            ("dead_time", self._dead_time),
            ("lag", self._lag),
            ("torque_dead_time", self._dead_time_trq),
            ("torque_lag", self._lag_trq),
        ):
            if not (math.isfinite(val) and val >= 0.0):
                raise ValueError(f"effects.actuation.{key}: must be finite and >= 0 s, got {val}")
        # one period of the identified dead time is the write -> sample exchange itself
        self._chan_dead = max(0, int(round(self._dead_time / self._Tc)) - 1) * self._Tc
        self._chan_dead_trq = max(0, int(round(self._dead_time_trq / self._Tc)) - 1) * self._Tc
        self._passthrough = max(self._chan_dead, self._lag, self._chan_dead_trq, self._lag_trq) == 0.0

        self._state = Lifecycle.CONFIGURED
        self._k = 0  # advancing reads since start
        self._first = True
        self._last: Measurement | None = None
        self._prepared: Measurement | None = None  # the next read's sample (prepare)
        self._events: deque[str] = deque(maxlen=1000)
        self._faults: list[_FaultRecord] = []
        self._axis_ok = np.ones(m, dtype=bool)

        # cascade state
        self._theta = np.zeros(m)  # encoder angles seen by the cascade, rad
        self._omega = np.zeros(m)  # motor speeds, rad/s
        self._tau = np.zeros(m)  # applied torques (before the plant's saturation), N m
        self._integ = np.zeros(m)  # velocity-loop integral part, N m
        self._modes = np.full(m, int(AxisMode.POSITION))
        self._cmd_sp = np.zeros(m)  # latest accepted set-points (channel input)
        self._cmd_ff = np.zeros(m)
        self._sp = np.zeros(m)  # channel output: set-points acting now
        self._ff = np.zeros(m)
        self._theta_sp_prev = np.zeros(m)  # position set-point at the end of the last period, rad
        # the axes' command channels (set-point, feed-forward), one row per axis
        capacity = max(int(round(d / self._Tc)) for d in (self._chan_dead, self._chan_dead_trq))
        self._chan = CommandChannelBank(m, 2, self._Tc, capacity)
        self._chan_in = np.zeros((m, 2))
        self._hold_here()

    # -- lifecycle ------------------------------------------------------------------------
    @property
    def state(self) -> Lifecycle:
        """Current lifecycle state."""
        return self._state

    @property
    def t(self) -> float:
        """The drive's clock, s: time of the latest sample."""
        return self._k * self._Tc

    def start(self) -> None:
        """``configured`` -> ``inactive``: the axes hold, measurements flow."""
        self._require(Lifecycle.CONFIGURED, "start")
        self._state = Lifecycle.INACTIVE
        self._first = True
        self._prepared = None
        self._hold_here()

    def activate(self) -> None:
        """``inactive`` -> ``active``: commands flow; until the first, the axes hold."""
        self._require(Lifecycle.INACTIVE, "activate")
        self._state = Lifecycle.ACTIVE
        self._hold_here()

    def deactivate(self) -> None:
        """``active`` -> ``inactive``: the axes hold where they are, commands are refused."""
        self._require(Lifecycle.ACTIVE, "deactivate")
        self._state = Lifecycle.INACTIVE
        self._hold_here()

    def reset_fault(self) -> None:
        """``fault`` -> ``inactive``: the axes hold where they are, the simulation resumes."""
        self._require(Lifecycle.FAULT, "reset_fault")
        self._state = Lifecycle.INACTIVE
        self._event("fault reset")
        self._hold_here()

    def stop(self) -> None:
        """Power down (-> ``stopped``, final); works from every state."""
        if self._state is not Lifecycle.STOPPED:
            self._event("stopped")
        self._state = Lifecycle.STOPPED

    def _require(self, state: Lifecycle, what: str) -> None:
        if self._state is not state:
            raise RuntimeError(f"{what}() needs the drive {state.value}, it is {self._state.value}")

    # -- faults ---------------------------------------------------------------------------
    def inject(self, fault: Fault) -> None:
        """Schedule ``fault`` (see the module docstring); raises on a bad axis or when stopped."""
        if self._state is Lifecycle.STOPPED:
            raise RuntimeError("inject() on a stopped drive")
        if fault.kind != "dropped" and not (fault.axis is not None and 0 <= fault.axis < self.m):
            raise ValueError(f"fault axis must be in [0, {self.m}), got {fault.axis}")
        self._faults.append(_FaultRecord(fault))

    def _event(self, text: str) -> None:
        self._events.append(f"t={self.t:.4f} s: {text}")

    def _update_faults(self, t: float) -> None:
        """Begin and end faults for the sample at ``t``; plant-side faults act now."""
        plant = self.plant
        for rec in self._faults:
            f = rec.fault
            if rec.ended:
                continue
            if not rec.begun and t >= f.start - _EPS_T:
                rec.begun = True
                self._event(f"fault begins: {f.describe()}")
                ax = -1 if f.axis is None else int(f.axis)
                if f.kind == "slack_cable":
                    plant.pay_out(ax, f.magnitude)
                elif f.kind == "broken_cable":
                    plant.break_cable(ax)
                elif f.kind == "torque_saturation":
                    rec.saved = float(self._limit[ax])
                    plant.set_torque_limit(ax, f.magnitude)
                    self._limit[ax] = f.magnitude
                if f.kind in ("slack_cable", "broken_cable"):
                    rec.ended = True  # one-shot: the plant carries the consequences
                continue
            if rec.begun and f.kind == "encoder_spike":
                self._end(rec)  # one sample only
            elif rec.begun and f.duration is not None and t >= f.start + f.duration - _EPS_T:
                self._end(rec)

    def _end(self, rec: _FaultRecord) -> None:
        rec.ended = True
        f = rec.fault
        self._event(f"fault ends: {f.describe()}")
        if f.kind == "torque_saturation" and f.axis is not None:
            self.plant.set_torque_limit(int(f.axis), rec.saved)
            self._limit[int(f.axis)] = rec.saved

    def _apply_sensor_faults(self, meas: Measurement) -> Measurement:
        active = [r for r in self._faults if r.active]
        self._axis_ok[:] = True
        if not active:
            return meas
        prev = self._last
        lengths = meas.lengths.copy()
        angles = meas.motor_angles.copy()
        vel = meas.velocities.copy()
        torques = meas.torques.copy()
        forces = None if meas.forces is None else meas.forces.copy()
        fresh = meas.fresh.copy()
        dropped = False
        stale: list[int] = []
        for rec in active:
            f = rec.fault
            ax = -1 if f.axis is None else int(f.axis)
            if f.kind in _DETECTED:
                if f.kind == "dropped":
                    self._axis_ok[:] = False
                else:
                    self._axis_ok[ax] = False
            if f.kind == "frozen_encoder":
                if rec.frozen_angle is None or rec.frozen_length is None:
                    rec.frozen_angle, rec.frozen_length = float(angles[ax]), float(lengths[ax])
                angles[ax], lengths[ax], vel[ax] = rec.frozen_angle, rec.frozen_length, 0.0
            elif f.kind == "encoder_spike":
                lengths[ax] += f.magnitude
                angles[ax] -= f.magnitude / self._rho[ax]
            elif f.kind == "stale":
                stale.append(ax)
            elif f.kind == "dropped":
                dropped = True
        if prev is not None:
            if dropped:
                return Measurement(
                    t=prev.t,
                    lengths=prev.lengths.copy(),
                    velocities=prev.velocities.copy(),
                    torques=prev.torques.copy(),
                    motor_angles=prev.motor_angles.copy(),
                    forces=None if prev.forces is None else prev.forces.copy(),
                    imu=None,
                    fresh=np.zeros(self.m, dtype=bool),
                )
            for ax in stale:
                lengths[ax], angles[ax] = prev.lengths[ax], prev.motor_angles[ax]
                vel[ax], torques[ax] = prev.velocities[ax], prev.torques[ax]
                if forces is not None and prev.forces is not None:
                    forces[ax] = prev.forces[ax]
                fresh[ax] = False
        return Measurement(
            t=meas.t,
            lengths=lengths,
            velocities=vel,
            torques=torques,
            motor_angles=angles,
            forces=forces,
            imu=meas.imu,
            fresh=fresh,
        )

    # -- real-time path -------------------------------------------------------------------
    def read(self) -> Measurement:
        """Advance the simulation by one control period and return the sample at its end.

        The first read after :meth:`start` returns the initial sample (``t = 0``).  Raises
        :class:`RuntimeError` in ``configured`` and ``stopped``; never raises otherwise.
        """
        if self._state in (Lifecycle.CONFIGURED, Lifecycle.STOPPED):
            raise RuntimeError(f"read() while {self._state.value}: the drive is not measuring")
        prepared, self._prepared = self._prepared, None
        return prepared if prepared is not None else self._sample()

    def prepare(self) -> None:
        """Simulate the next control period now; the next :meth:`read` returns its sample.

        The period from this cycle's write to the next read is the robot's physics: on a
        real robot it happens outside the controller's computer, under the command just
        written.  The real-time loop calls this after its write, in the time left before
        the next deadline, so the plant's integration (100-150 us on the MiCaRoSi) is not
        on the path from measurement to command.  Lifecycle calls made in between (e.g. a
        deactivate at the next cycle boundary) act from the next period on, as on
        hardware; a fault injected in between begins one period later.  No-op unless
        ``inactive`` or ``active``, or when a sample is already prepared.
        """
        if self._prepared is None and self._state in (Lifecycle.INACTIVE, Lifecycle.ACTIVE):
            self._prepared = self._sample()

    def _sample(self) -> Measurement:
        """Advance by one period (not for the first sample) and measure; never raises."""
        if self._state is Lifecycle.FAULT:
            return self._repeat_last()
        advance = not self._first
        try:
            t = self.t + (self._Tc if advance else 0.0)
            if advance:
                self._k += 1
            self._update_faults(t)
            if advance:
                self._advance()
            pm = self.plant.measure()
            self._theta, self._omega = pm.motor_angle, pm.motor_velocity
            meas = self._measurement(pm, t)
        except Exception as exc:  # the real-time path never raises: report and hold
            self._to_fault(f"plant error: {type(exc).__name__}: {exc}")
            return self._repeat_last()
        self._first = False
        if meas is None:
            self._to_fault("non-finite measurement")
            return self._repeat_last()
        meas = self._apply_sensor_faults(meas)
        self._last = meas
        return meas

    def write(self, command: Command) -> WriteStatus:
        """Accept set-points for the next control period (only while ``active``).

        ``REFUSED`` unless ``active``; ``INVALID`` (nothing applied) for a command that
        :meth:`~drivers.base.Command.problem` rejects.  The command acts from the next
        :meth:`read` on, through the actuation channel.
        """
        if self._state is not Lifecycle.ACTIVE:
            return WriteStatus.REFUSED
        try:
            if command.problem(self.m) is not None:
                return WriteStatus.INVALID
            sp = np.asarray(command.setpoints, dtype=float).copy()
            ff = (
                np.zeros(self.m)
                if command.feedforward is None
                else np.asarray(command.feedforward, dtype=float).copy()
            )
            modes = np.array([int(md) for md in command.modes])
        except Exception:
            return WriteStatus.INVALID
        for i in np.nonzero(modes != self._modes)[0]:
            self._switch_mode(int(i), int(modes[i]), float(ff[i]))
        self._cmd_sp = sp
        self._cmd_ff = ff
        return WriteStatus.OK

    def health(self) -> Health:
        """Current health and the events since the previous call (newest last)."""
        events = tuple(self._events)
        self._events.clear()
        faulty = self._state is Lifecycle.FAULT
        axis_ok = np.zeros(self.m, dtype=bool) if faulty else self._axis_ok.copy()
        ok = (not faulty) and bool(axis_ok.all()) and self._state is not Lifecycle.STOPPED
        return Health(ok=ok, state=self._state, axis_ok=axis_ok, events=events)

    # -- internals ------------------------------------------------------------------------
    def _measurement(self, pm: PlantMeasurement, t: float) -> Measurement | None:
        arrays = [pm.motor_angle, pm.motor_velocity, pm.motor_torque, pm.cable_length]
        if pm.cable_force is not None:
            arrays.append(pm.cable_force)
        if pm.imu is not None:
            arrays.append(pm.imu)
        if not all(all_finite(a) for a in arrays):  # compiled: 0.3 us each
            return None
        return Measurement(
            t=t,
            lengths=pm.cable_length.copy(),
            velocities=-self._rho * pm.motor_velocity,
            torques=pm.motor_torque.copy(),
            motor_angles=pm.motor_angle.copy(),
            forces=None if pm.cable_force is None else pm.cable_force.copy(),
            imu=None if pm.imu is None else pm.imu.copy(),
            fresh=np.ones(self.m, dtype=bool),
        )

    def _repeat_last(self) -> Measurement:
        prev = self._last
        m = self.m
        if prev is None:
            nan = np.full(m, np.nan)
            return Measurement(
                t=self.t,
                lengths=nan,
                velocities=nan.copy(),
                torques=nan.copy(),
                motor_angles=nan.copy(),
                fresh=np.zeros(m, dtype=bool),
            )
        return Measurement(
            t=prev.t,
            lengths=prev.lengths.copy(),
            velocities=prev.velocities.copy(),
            torques=prev.torques.copy(),
            motor_angles=prev.motor_angles.copy(),
            forces=None if prev.forces is None else prev.forces.copy(),
            imu=None,
            fresh=np.zeros(m, dtype=bool),
        )

    def _to_fault(self, reason: str) -> None:
        self._state = Lifecycle.FAULT
        self._event(f"drive fault: {reason}")

    def _reset_channel(self, i: int, sp: float, ff: float, mode: int) -> None:
        """Axis ``i``'s command channel restarts at ``(sp, ff)`` with ``mode``'s parameters."""
        if mode == int(AxisMode.TORQUE):
            self._chan.reset(i, self._chan_dead_trq, self._lag_trq, [sp, ff])
        else:
            self._chan.reset(i, self._chan_dead, self._lag, [sp, ff])

    def _hold_here(self) -> None:
        """Every axis holds its present length (position mode) with the hold torques."""
        m = self.m
        theta = self._theta.copy()
        lengths = self._home - self._rho * theta
        ff = self.plant.hold_torques.copy()
        # bumpless: the velocity integrator takes what the torque had beyond the feed-forward
        was_torque = self._modes == int(AxisMode.TORQUE)
        self._integ = np.where(was_torque, self._tau - ff, self._integ)
        self._modes = np.full(m, int(AxisMode.POSITION))
        self._cmd_sp, self._cmd_ff = lengths.copy(), ff.copy()
        self._sp, self._ff = lengths.copy(), ff.copy()
        self._theta_sp_prev = theta
        pos = int(AxisMode.POSITION)
        for i in range(m):
            self._reset_channel(i, float(lengths[i]), float(ff[i]), pos)

    def _switch_mode(self, i: int, mode: int, ff_new: float) -> None:
        """Axis ``i`` changes mode now; its channel restarts from the present state."""
        old = int(self._modes[i])
        if mode == int(AxisMode.POSITION):
            sp0 = float(self._home[i] - self._rho[i] * self._theta[i])
            self._theta_sp_prev[i] = self._theta[i]
        elif mode == int(AxisMode.VELOCITY):
            sp0 = float(-self._rho[i] * self._omega[i])
        else:
            sp0 = float(self._tau[i])
        if mode == int(AxisMode.TORQUE):
            ff0 = 0.0
        elif old == int(AxisMode.TORQUE):
            ff0 = ff_new
            self._integ[i] = self._tau[i] - ff_new
        else:
            ff0 = float(self._ff[i])
        self._modes[i] = mode
        self._sp[i], self._ff[i] = sp0, ff0
        self._reset_channel(i, sp0, ff0, mode)

    def _advance(self) -> None:
        """One control period: the channel, then the cascade at every internal step."""
        m = self.m
        if self._passthrough:  # no actuation effect: pass through
            self._sp, self._ff = self._cmd_sp.copy(), self._cmd_ff.copy()
        else:
            u = self._chan_in
            u[:, 0], u[:, 1] = self._cmd_sp, self._cmd_ff
            out = self._chan(u)
            self._sp[:], self._ff[:] = out[:, 0], out[:, 1]
        modes = self._modes
        trq = modes == int(AxisMode.TORQUE)
        plant = self.plant
        if trq.all():
            # no cascade to run: the plant integrates the whole period in one call
            self._tau = self._sp.copy()
            plant.step(self._tau, duration=self._Tc, internal_step=self._natural_dt)
            return
        pos = modes == int(AxisMode.POSITION)
        cas = ~trq
        theta_sp = np.where(pos, (self._home - self._sp) / self._rho, 0.0)
        theta_prev = np.where(pos, self._theta_sp_prev, 0.0)
        w_ff = (theta_sp - theta_prev) / self._Tc if self.gains.velocity_feedforward else np.zeros(m)
        w_vel = -self._sp / self._rho
        ff = np.where(cas, self._ff, 0.0)
        n = self._n_sub
        h = plant.dt
        ki_h = self._kv / self._ti * h
        integ = self._integ.copy()  # updated in place by the kernel
        for j in range(n):
            tau = _cascade_step(
                (j + 1) / n, theta_prev, theta_sp, w_ff, w_vel, self._theta, self._omega, pos, trq,
                self._kp, self._kv, ki_h, integ, ff, self._sp, self._limit, self._omega_max,
            )  # fmt: skip
            self._tau = tau
            plant.step_internal(tau)
            if j < n - 1:  # the last step's feedback is the sample read() takes
                self._theta, self._omega = plant.motor_feedback()
        self._integ = integ
        self._theta_sp_prev = np.where(pos, theta_sp, self._theta_sp_prev)


@numba.njit(cache=True)
def _cascade_step(
    frac: float, theta_prev: FloatArray, theta_sp: FloatArray, w_ff: FloatArray,
    w_vel: FloatArray, theta: FloatArray, omega: FloatArray, pos: npt.NDArray[np.bool_],
    trq: npt.NDArray[np.bool_], kp: FloatArray, kv: FloatArray, ki_h: FloatArray,
    integ: FloatArray, ff: FloatArray, sp: FloatArray, limit: FloatArray, omega_max: FloatArray,
) -> FloatArray:  # fmt: skip
    """One internal step of the drives' cascade: the motor torques (N m), ``integ`` updated.

    Position axes follow the set-point ramped linearly from ``theta_prev`` to
    ``theta_sp`` (rad, ``frac`` of the way) with ``kp`` (1/s) and the velocity
    feed-forward ``w_ff`` (rad/s); velocity axes take ``w_vel`` (rad/s); both are limited
    to ``omega_max``.  The PI velocity loop (``kv`` N m s/rad, integral gain
    ``ki_h = kv h / Ti`` per step) adds the feed-forward torque ``ff``; its integrator
    stops growing while the torque is at ``limit`` (anti-windup).  Torque axes pass ``sp``.
    """
    m = theta.shape[0]
    tau = np.empty(m)
    for i in range(m):
        th_sp = theta_prev[i] + (theta_sp[i] - theta_prev[i]) * frac
        w_sp = kp[i] * (th_sp - theta[i]) + w_ff[i] if pos[i] else w_vel[i]
        if w_sp > omega_max[i]:  # as np.clip: a NaN passes (and faults the plant step)
            w_sp = omega_max[i]
        elif w_sp < -omega_max[i]:
            w_sp = -omega_max[i]
        e = w_sp - omega[i]
        tau_c = kv[i] * e + integ[i] + ff[i]
        tau[i] = sp[i] if trq[i] else tau_c
        grow = ki_h[i] * e
        windup = (tau_c >= limit[i] and grow > 0.0) or (tau_c <= -limit[i] and grow < 0.0)
        if not trq[i] and not windup:
            integ[i] += grow
    return tau
