"""The control stack of thesis Chapter 3: the one object the real-time loop calls.

Per cycle (thesis Fig. 3.31, §4.2.6)::

    Measurement --FK (warm-started, 2.14)--> pose --differentiator (3.29)--> z1, z2, z2_dot
                --ASTSMC + feed-forward (3.30)-(3.35)--> wrench u
                --tension distribution (improved closed form, §3.2)--> tensions f
                --> torques tau = (r_D / n) f            (torque mode; (4.32) is the drive's unit)
                 or virtual lengths (3.1)                (position mode)
                [+ adaptive static-friction torque (3.14), (3.15) per drive, position mode]

Nothing raises inside :meth:`Stack.update`: it returns a :class:`StackOutput` whose
``status`` says what went wrong (forward kinematics did not converge, no feasible
tensions); the command then holds the last good tensions so that a supervisor can
decide.  Gains are one validated :class:`StackGains` object, swapped between cycles by
:meth:`Stack.set_gains` (they take effect at the next :meth:`update`).
"""

from __future__ import annotations

import enum
import math
import threading
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from cdpr.arguments import check_vector
from cdpr.config import RobotConfig
from cdpr.drivetrain import friction_params_from_effect, stribeck_levels
from cdpr.dynamics import feedforward_wrench
from cdpr.kinematics import ForwardKinematics, SimplifiedKinematics
from cdpr.rotations import euler_rates_to_world_rates
from cdpr.signals import AxisMode, Command, Measurement
from cdpr.types import FloatArray
from controllers.differentiator import LevantDifferentiator
from controllers.estimation import Estimator
from controllers.friction import (
    AdaptiveFrictionCompensation,
    FrictionCompensationGains,
    tension_length_offset,
)
from controllers.handover import HandoverLock
from controllers.smc import AdaptiveSuperTwisting, ASTSMCGains
from controllers.tension import RealTimeDistributor, Reference

__all__ = [
    "OutputMode", "StackGains", "TrajectoryPoint", "StackOutput", "Stack", "TaskController",
    "check_gains_for",
]  # fmt: skip


class TaskController(Protocol):
    """A task-space controller the stack can use instead of its ASTSMC (e.g. the terminal
    SMC baseline): ``update(xbar, z1_d, z2_d, z2d_dot, dt)`` returning an object with a
    ``wrench`` (6,) attribute (and optionally the sliding variable ``s``)."""

    def update(
        self, xbar: FloatArray, z1_d: FloatArray, z2_d: FloatArray, z2d_dot: FloatArray, dt: float
    ) -> Any: ...


class OutputMode(enum.Enum):
    """What the stack commands the drives."""

    TORQUE = "torque"  # motor torques from the tensions
    POSITION = "position"  # virtual cable lengths (3.1)-(3.3) with the torques as feed-forward


@dataclass(frozen=True)
class StackGains:
    """Every tunable of the stack, validated as one object.

    Attributes
    ----------
    astsmc : gains of the adaptive super-twisting controller
    differentiator_L : Lipschitz constant ``L`` of the differentiator (3.29), per task
        coordinate or one value.  The thesis's 15 (§4.2.6) is too low for the simulated
        MiCaRoSi: the differentiator's lag then lets a ~10 Hz oscillation of the
        ASTSMC loop grow (measured with the rigid-cable plant and the simulated drive);
        100 gives 1.1e-5 m error on the circle (4.33), 1000 2.1e-5 m, 1e4 1.4e-4 m.
    tension_reference : reference of the closed-form distribution (Remark 3.1)
    output : :class:`OutputMode`
    fk_residual_tol : RMS length residual (m) up to which the forward kinematics counts as
        converged.  Encoders measure the *unstretched* cable: with elastic cables the
        lengths disagree with any rigid pose by the differences of the elastic stretch
        (~0.1-0.5 mm on the MiCaRoSi), so the FK's own 0.1 mm default would reject
        every sample; 1 mm still rejects a slipped or broken cable.
    axial_damping : N s/m per cable: in torque mode, ``rho c (l_dot_drum - J xdot)`` is added
        to each torque -- it damps the drum-on-elastic-cable mode (tension responds to
        torque as an undamped oscillator ``sqrt(k rho^2 / i)``, ~60 Hz on the MiCaRoSi)
        by opposing the difference between the speed the drum pays out and the speed the
        platform needs.  0 (off) is the thesis's stack.
    drum_inertia : torque mode: add the torque that accelerates the drums with the
        commanded motion, ``tau = rho f - (i / rho) J a`` (winch (3.8)/(4.30) solved for
        the torque, ``a`` the controller's acceleration, ``i`` rotor + drum at the motor).
        The platform model of the controller has no drums; on the MiCaRoSi each drum
        weighs ``i / rho^2 = 0.39 kg`` at its cable (15 % of the platform per cable), and
        without this term ``J^T diag(i / rho^2) J`` couples translation into rotation.
        The ``J_dot xdot`` part of the cable acceleration is left out (``|xdot|^2 / l``,
        5e-3 m/s^2 on the circle (4.33)).  ``False`` is the thesis's stack.
    stretch_compensation : correct the encoder lengths for the elastic stretch before the
        forward kinematics (:meth:`Stack.stretched_lengths`), with the commanded tensions
        low-passed by ``stretch_filter``.  Encoders measure the unstretched cable; without
        the correction the pose is off by the differences of the stretch (0.1-0.2 deg on
        the MiCaRoSi along the circle (4.33)).  The filter keeps only the quasi-static stretch:
        with the raw commanded tensions the correction closes a fast positive loop (more
        pull, more stretch, a pose further away) and the stack diverged (measured).
    stretch_filter : time constant of that low-pass, s.
    stretch_feedforward : take the lag out of that filter along a trajectory: the
        correction uses the tensions of this cycle's feed-forward wrench (3.35) (the
        nominal model at the reference acceleration, less a known external wrench),
        distributed like the command, plus the low-passed rest of the commanded tensions
        (the feedback part, where the fast loop is).  A first-order low-pass lags a
        tension that changes at ``f_dot`` by ``T f_dot``: on the MiCaRoSi circle (4.33)
        up to 1.7 N with ``T`` = 0.1 s, whose stretch the forward kinematics reads as
        0.009 deg of yaw (measured against the true tensions).  With it the rotation
        away from events falls from 0.0123 to 0.0076 deg (``micarosi_disturbance``,
        160 s).  Filtering the whole tension with a ramp-following (second-order, type 2)
        filter instead diverged at 20 and 30 ms and held 0.0065 deg at 50 ms (49 s
        without events, measured): too close to the fast loop.  When the feed-forward
        tensions leave the limits, or the controller gives no feed-forward, the cycle
        falls back to the plain low-pass.
    friction_feedforward : torque mode: add the drivetrains' friction at the reference
        speed, ``tau += -(f_v w + tau_f(w) tanh(w / omega_w))`` per drum, ``w = l_dot /
        rho`` (``l_dot = J v_ref`` the cable speed the reference asks for, positive paying
        out; ``f_v`` (N m s/rad) the viscous friction of the robot file's
        ``effects.friction`` at the motor, which ``cdpr diagnose`` writes when it
        identifies it; ``omega_w`` = ``friction_width``).  The level is the robot file's
        sliding law (:func:`cdpr.drivetrain.sliding_friction`): ``tau_f = tau_c`` (Coulomb,
        N m), or with a Stribeck curve (``static`` ``tau_s > tau_c`` and
        ``stribeck_velocity`` ``omega_s > 0``) ``tau_c + (tau_s - tau_c) exp(-(|w| /
        omega_s)^delta)``.  Told the MiCaRoSi's stiction (0.013 N m, 0.5 rad/s) beside
        its Coulomb level, the stack of ``micarosi_disturbance`` keeps the same tracking
        without load (0.0122 deg vs 0.0123 deg; 0.019 vs 0.024 deg during the pushes):
        that scenario tells it the Coulomb level only.  A feed-forward, so it
        cannot fight the task-space loop as the adaptive compensation did in torque mode
        (see ``friction``).  Why: at the drums' reversals the Coulomb level flips; the
        ASTSMC answers only after the error shows (0.021 deg of rotation on the MiCaRoSi
        circle with 0.01 N m, 0.0075 deg with this term; 0.010 / 0.012 deg with ``tau_c``
        30 % high / low; measured on 8 s excerpts).  ``False`` is the
        thesis's stack; ``True`` needs ``effects.friction`` in the robot file.
    friction_width : ``omega_w``, rad/s at the motor, of the ``tanh`` that replaces
        ``sign`` in ``friction_feedforward`` (0.03 rad/s: 0.6 mm/s of cable on the
        MiCaRoSi; 0.1 and 0.3 gave 0.009 and 0.013 deg in the measurement above).
    friction : gains of the adaptive static-friction compensation of thesis §3.2.1
        ((3.11)'s adaptive term with the modified signum (3.14) and the law (3.15)) per
        drivetrain, or ``None`` (off, the default).  It acts in position mode only, as
        in the thesis, where each drive closes its own length loop (the PID and
        inverse-model parts of (3.11) are the drive's): the length error it adapts on is
        the virtual length (3.1) minus the encoder length, and its torque
        ``k_c_hat sign*`` (along the paid-out length) is added to the feed-forward torque
        (the thesis shifts the length set-point by (3.4) instead, for drives without a
        torque feed-forward).  In torque mode the ASTSMC's own adaptation takes the
        friction; a per-cable compensation beside it fought the task-space loop
        (measured on the simulated MiCaRoSi with Coulomb friction on the circle (4.33):
        twice the tracking error at ``lambda1 = 1``, divergence from ``lambda1 = 5``).
        The estimate is bounded by ``kc_max`` and never above 10 % of the smallest motor
        standstill torque, so a mistuned ``lambda1`` cannot wind the drums up.
    """

    astsmc: ASTSMCGains = field(default_factory=ASTSMCGains)
    differentiator_L: float | tuple[float, ...] = 100.0
    tension_reference: Reference = Reference.MEAN
    output: OutputMode = OutputMode.TORQUE
    fk_residual_tol: float = 1e-3
    axial_damping: float = 0.0
    drum_inertia: bool = False
    stretch_compensation: bool = False
    stretch_filter: float = 0.1
    stretch_feedforward: bool = False
    friction_feedforward: bool = False
    friction_width: float = 0.03
    friction: FrictionCompensationGains | None = None

    def __post_init__(self) -> None:
        L = np.asarray(self.differentiator_L, dtype=float)
        if not (L.ndim == 0 or L.shape == (6,)) or not np.all(np.isfinite(L)) or np.any(L <= 0):
            raise ValueError(
                f"differentiator_L: must be > 0, one value or six, got {self.differentiator_L!r}"
            )
        object.__setattr__(self, "tension_reference", Reference(self.tension_reference))
        object.__setattr__(self, "output", OutputMode(self.output))
        if not isinstance(self.astsmc, ASTSMCGains):
            raise ValueError("astsmc: must be ASTSMCGains")
        if not (math.isfinite(self.axial_damping) and self.axial_damping >= 0):
            raise ValueError(f"axial_damping: must be >= 0, got {self.axial_damping}")
        if not (math.isfinite(self.fk_residual_tol) and self.fk_residual_tol > 0):
            raise ValueError(f"fk_residual_tol: must be > 0, got {self.fk_residual_tol}")
        if not (math.isfinite(self.stretch_filter) and self.stretch_filter > 0):
            raise ValueError(f"stretch_filter: must be > 0 s, got {self.stretch_filter}")
        if not (math.isfinite(self.friction_width) and self.friction_width > 0):
            raise ValueError(f"friction_width: must be > 0 rad/s, got {self.friction_width}")
        if self.friction is not None and not isinstance(self.friction, FrictionCompensationGains):
            raise ValueError("friction: must be FrictionCompensationGains or None")


def check_gains_for(robot: RobotConfig, gains: StackGains) -> None:
    """``ValueError`` when ``gains`` ask for something ``robot`` does not model: the friction
    feed-forward without ``effects.friction`` in the robot file."""
    if gains.friction_feedforward and "friction" not in robot.effects:
        raise ValueError(
            f"friction_feedforward: robot '{robot.name}' has no effects.friction to take the "
            "drivetrain friction from (identify it, e.g. with cdpr diagnose, or leave it off)"
        )


@dataclass(frozen=True)
class TrajectoryPoint:
    """Desired motion at one instant: ``z1_d = [r, nu]`` (m, rad), ``z2_d`` its rate
    (m/s, rad/s, Euler rates) and ``z2d_dot`` its acceleration."""

    pose: FloatArray
    velocity: FloatArray = field(default_factory=lambda: np.zeros(6))
    acceleration: FloatArray = field(default_factory=lambda: np.zeros(6))

    def __post_init__(self) -> None:
        for name in ("pose", "velocity", "acceleration"):
            v = np.asarray(getattr(self, name), dtype=float)
            # a finite sum means finite entries: one reduction on the 1 kHz path (the
            # element-wise test only when the sum is not finite, e.g. an overflow)
            if v.shape != (6,) or (not math.isfinite(float(v.sum())) and not np.isfinite(v).all()):
                raise ValueError(
                    f"{name}: must be a finite (6,) array, got {np.asarray(getattr(self, name)).tolist()}"
                )
            object.__setattr__(self, name, v)

    @classmethod
    def hold(cls, pose: npt.ArrayLike) -> TrajectoryPoint:
        """Stand still at ``pose``."""
        return cls(np.asarray(pose, dtype=float))


@dataclass(frozen=True)
class StackOutput:
    """One cycle's result.

    Attributes
    ----------
    command : what to write to the drives
    status : ``ok``, ``fk_not_converged`` or ``tension_infeasible`` (the command then holds
        the last good tensions)
    pose : (6,) pose from the forward kinematics (m, rad)
    z1, z2 : (6,) differentiator estimates of the pose and its rate
    wrench : (6,) commanded cable wrench (N, N m)
    tensions : (m,) commanded tensions (N)
    sigma, lambda1 : (6,) sliding variable and adapted gain of the ASTSMC
    residual : RMS length residual of the forward kinematics, m (NaN with an estimator):
        how far the measured lengths are from any rigid pose -- a frozen, slipped or
        broken encoder shows here first
    friction_kc : (m,) static-friction estimates ``k_c_hat`` (N m) of the friction
        compensation, or ``None`` when it is off
    """

    command: Command
    status: str
    pose: FloatArray
    z1: FloatArray
    z2: FloatArray
    wrench: FloatArray
    tensions: FloatArray
    sigma: FloatArray
    lambda1: FloatArray
    residual: float = math.nan
    friction_kc: FloatArray | None = None


class Stack(HandoverLock):
    """The control stack; see the module docstring.

    Parameters
    ----------
    robot : the robot description (nominal model: ``robot.controller_platform``, the
        simplified kinematics, the nominal drum radii)
    gains : :class:`StackGains`; default thesis values (``T_e`` = the control period)
    controller : optional :class:`TaskController` replacing the ASTSMC (the baseline for
        comparisons); the differentiator, the distribution and the output stay the same
    estimator : optional :class:`controllers.estimation.Estimator` (dual KF/UKF, thesis
        §3.4) replacing forward kinematics + differentiator as the source of the pose and
        its rate; an unhealthy estimate holds the last tensions (status ``estimator_...``)
    """

    def __init__(
        self,
        robot: RobotConfig,
        gains: StackGains | None = None,
        controller: TaskController | None = None,
        estimator: Estimator | None = None,
    ) -> None:
        self.robot = robot
        self.dt = float(robot.sample_times.control)
        self._gains = gains or StackGains(astsmc=ASTSMCGains(sample_time=self.dt))
        self._pending: StackGains | None = None
        self._lock = threading.Lock()
        # at most 10 iterations: a consistent warm-started solve needs 2-3; more means the
        # lengths are inconsistent (a frozen or slipped encoder) and the cycle must not stall
        self.fk = ForwardKinematics(robot, residual_tol=self._gains.fk_residual_tol, max_iter=10)
        self.kin = SimplifiedKinematics(robot)
        self.rho = np.array(
            [d.radius / mo.gear_ratio for d, mo in zip(robot.drum_list, robot.motor_list, strict=True)]
        )
        # open-loop stretch of the cables for the virtual lengths: L / (E S) per cable
        self._compliance = 1.0 / robot.cable.axial_stiffness
        # rotor + drum inertia at the motor over rho: torque per cable acceleration (kg m)
        self._drum = (
            np.array(
                [
                    mo.rotor_inertia + d.inertia / mo.gear_ratio**2
                    for d, mo in zip(robot.drum_list, robot.motor_list, strict=True)
                ]
            )
            / self.rho
        )
        self.home_tensions = np.full(robot.m, robot.tension.min)
        # the encoder lengths minus the free lengths (the stretch at homing), m; from the
        # homing pose (reset) or, without one, from the first sample
        self._home_stretch: FloatArray | None = None
        self._kc_cap = 0.1 * min(mo.standstill_torque for mo in robot.motor_list)  # N m
        # the drivetrains' friction as the robot file models it (identified: cdpr diagnose)
        self._drive_friction = (
            friction_params_from_effect(robot.effects["friction"]) if "friction" in robot.effects else None
        )
        if self._drive_friction is not None:  # compiled now, not in the first cycle that asks
            stribeck_levels(np.zeros(robot.m), 0.0, 0.0, 0.0, 2.0)
        check_gains_for(robot, self._gains)
        self._external = controller
        self.estimator = estimator
        self._build()

    def _build(self) -> None:
        g = self._gains
        self.diff = self._differentiator(g)
        self.ctrl = AdaptiveSuperTwisting.from_robot(self.robot, g.astsmc)
        if self._external is not None and hasattr(self._external, "reset"):
            self._external.reset()
        self.td = RealTimeDistributor(self.robot.tension.min, self.robot.tension.max, g.tension_reference)
        self._last_f: FloatArray | None = None
        self._f_lp = self.home_tensions.copy()
        self._f_fb = np.zeros(self.robot.m)  # low-passed feedback part of the tensions, N
        self._started = False
        self.fc = self._friction(g.friction)

    def _friction(self, fg: FrictionCompensationGains | None) -> AdaptiveFrictionCompensation | None:
        if fg is None:
            return None
        from dataclasses import replace

        capped = replace(fg, kc_max=min(fg.kc_max, self._kc_cap), kc_init=min(fg.kc_init, self._kc_cap))
        return AdaptiveFrictionCompensation(gains=capped, m=self.robot.m)

    def _differentiator(self, g: StackGains) -> LevantDifferentiator:
        L = np.broadcast_to(np.asarray(g.differentiator_L, dtype=float), (6,))
        return LevantDifferentiator(order=2, L=L, dt=self.dt, channels=6)

    @property
    def gains(self) -> StackGains:
        """The gains in use."""
        return self._gains

    def set_gains(self, gains: StackGains) -> None:
        """Swap the gains at the next :meth:`update` (thread-safe; never half-applied)."""
        if not isinstance(gains, StackGains):
            raise ValueError(f"gains: expected StackGains, got {type(gains).__name__}")
        check_gains_for(self.robot, gains)
        with self._lock:
            self._pending = gains

    def _apply_pending(self) -> None:
        with self._lock:
            new, self._pending = self._pending, None
        if new is None:
            return
        old = self._gains
        self._gains = new
        if new.astsmc != old.astsmc:
            self.ctrl.set_gains(new.astsmc)
        if new.differentiator_L != old.differentiator_L:
            state = self.diff.state
            self.diff = self._differentiator(new)
            if state is not None:
                self.diff.reset(state[0], state[1:])
        self.fk.residual_tol = new.fk_residual_tol
        if new.tension_reference != old.tension_reference:
            self.td = RealTimeDistributor(
                self.robot.tension.min, self.robot.tension.max, new.tension_reference
            )
        if new.friction != old.friction:
            kc = None if self.fc is None else self.fc.kc
            self.fc = self._friction(new.friction)
            if self.fc is not None and kc is not None:  # retuned: the estimate carries over
                self.fc._kc = np.minimum(kc, self.fc.gains.kc_max)

    def reset(self, pose: npt.ArrayLike | None = None, home_tensions: npt.ArrayLike | None = None) -> None:
        """Forget the estimates and the controller state; warm-start FK at ``pose`` if given.

        ``home_tensions`` (m,) N are the tensions under which the encoders were homed (the
        reference of the stretch compensation).  Default: the tensions this stack
        distributes to hold ``pose`` at rest (:meth:`hold_tensions`), i.e. the robot was
        homed standing at ``pose`` under this stack.
        """
        self.fk.reset()
        if pose is not None:
            self.fk.last = np.asarray(pose, dtype=float).copy()
        if self.estimator is not None:
            self.estimator.reset(pose)
        if home_tensions is not None:
            self.home_tensions = check_vector("home_tensions", home_tensions, self.robot.m)
        elif pose is not None:
            self.home_tensions = self.hold_tensions(pose)
        self._home_stretch = None
        if pose is not None:
            self._home_stretch = self._stretch(self.kin.lengths(np.asarray(pose, dtype=float)))
        self._build()

    def _stretch(self, l_home: FloatArray) -> FloatArray:
        """Elastic stretch (m,) m of cables of stretched length ``l_home`` under the home
        tensions: ``s = l f / (E S + f)`` (Hooke's law on the free length ``l - s``)."""
        f = self.home_tensions
        return l_home * f / (1.0 / self._compliance + f)

    def stretched_lengths(self, lengths: npt.ArrayLike, tensions: npt.ArrayLike) -> FloatArray:
        """The cable lengths (m,) m that encoder lengths ``lengths`` (m,) m correspond to
        under the tensions ``tensions`` (m,) N.

        The drives are homed at a pose where they read the geometric (stretched) length
        ``l_h`` under the home tensions ``f_h`` (:meth:`reset`), so an encoder length is
        the free length plus the stretch at homing, ``l_enc = L + s_h`` with
        ``s_h = l_h f_h / (E S + f_h)``.  Hooke's law on the free length gives the
        stretched length ``l = L (1 + f / (E S)) = (l_enc - s_h)(1 + f / (E S))``.  Without a
        homing pose the first sample's lengths stand for ``l_h``.  The first-order form
        ``l_enc (1 + (f - f_h) / (E S))`` misses ``f_h (L - L_h) / (E S)``: 0.15 mm on a
        MiCaRoSi cable homed under 60 N and now 0.2 m longer, 0.02 deg of yaw on the
        circle (4.33) (measured).
        """
        m = self.robot.m
        return self._stretched(check_vector("lengths", lengths, m), check_vector("tensions", tensions, m))

    def _stretched(self, l_enc: FloatArray, f: FloatArray) -> FloatArray:
        if self._home_stretch is None:
            self._home_stretch = self._stretch(l_enc)
        out: FloatArray = (l_enc - self._home_stretch) * (1.0 + f * self._compliance)
        return out

    def hold_tensions(self, pose: npt.ArrayLike) -> FloatArray:
        """Tensions (m,) N this stack commands to hold ``pose`` at rest: the distribution of
        the nominal gravity wrench (feed-forward (3.35) with zero motion)."""
        x = check_vector("pose", pose, 6)
        _, J = self.kin.lengths_jacobian(x)
        w = feedforward_wrench(
            np.concatenate([x, np.zeros(6)]), np.zeros(6), self.ctrl.params.platform, self.ctrl.params.g
        )
        f, ok = self.td(-J.T, w)
        if not ok:
            raise ValueError(f"pose {np.round(x, 4).tolist()}: no feasible tensions hold it at rest")
        return f

    def update(
        self,
        measurement: Measurement,
        reference: TrajectoryPoint,
        external_wrench: FloatArray | None = None,
    ) -> StackOutput:
        """One control cycle: measurement and desired motion in, drive command out.

        ``external_wrench`` (6,) is a wrench on the platform the controller knows (N, N m;
        ``K_W``, moment about the platform origin): a disturbance observer's estimate, a
        measured push, a known payload.  The cables are asked to cancel it: it is
        subtracted from the controller's wrench before the tension distribution, so the
        lumped perturbation the ASTSMC has to reject is only what is left of it.
        """
        self._apply_pending()
        g = self._gains
        lengths = measurement.lengths
        if g.stretch_compensation:
            lengths = self._stretched(lengths, self._f_lp)  # 1 kHz path: no re-validation
        if self.estimator is not None:
            se = self.estimator.update(measurement)
            if not se.healthy:
                return self._hold(f"estimator_{se.status}", se.pose)
            pose, z1, z2 = se.pose, se.pose, se.rate
            residual = math.nan
        else:
            res = self.fk.solve(lengths)
            if not res.converged:
                return self._hold("fk_not_converged", res.pose)
            pose = res.pose
            residual = res.residual
            if not self._started:
                self.diff.reset(pose)
                self._started = True
            est = self.diff.update(pose).value  # rows: pose, rate, acceleration
            z1, z2 = est[0], est[1]
        E = euler_rates_to_world_rates(z1[3:])  # Euler rates -> angular velocity, once per cycle
        omega = E @ z2[3:]
        xbar = np.concatenate([pose, z2[:3], omega])
        if self._external is None:
            e = reference.pose - z1
            e[3:] = (e[3:] + math.pi) % (2 * math.pi) - math.pi
            out = self.ctrl.update_errors(xbar, e, reference.velocity - z2, reference.acceleration, self.dt)
            wrench, sigma, lam1, acc = out.wrench, out.sigma, out.lambda1, out.acceleration
            w_ff: FloatArray | None = out.feedforward
        else:
            o = self._external.update(
                xbar, reference.pose, reference.velocity, reference.acceleration, self.dt
            )
            wrench, sigma, lam1 = o.wrench, getattr(o, "s", np.full(6, math.nan)), np.full(6, math.nan)
            acc = np.asarray(getattr(o, "acceleration", reference.acceleration), dtype=float)
            w_ff = getattr(o, "feedforward", None)
        if external_wrench is not None:
            external_wrench = check_vector("external_wrench", external_wrench, 6)
            wrench = wrench - external_wrench
        _, J = self.kin.lengths_jacobian(pose)
        A = -J.T  # structure matrix (6, m), once: both distributions below use it
        f, ok = self.td(A, wrench)
        if not ok:
            hold = self._hold("tension_infeasible", pose)
            return StackOutput(
                hold.command, hold.status, pose, z1, z2, wrench, hold.tensions, sigma, lam1, residual
            )
        self._last_f = f
        if g.stretch_compensation:
            alpha = self.dt / (g.stretch_filter + self.dt)
            f_ff = None
            if g.stretch_feedforward and w_ff is not None:
                if external_wrench is not None:
                    w_ff = w_ff - external_wrench
                f_ff, ok_ff = self.td(A, w_ff)
                if not ok_ff:
                    f_ff = None
            if f_ff is None:
                self._f_lp += alpha * (f - self._f_lp)
            else:  # lag-free along the trajectory: only the feedback part is low-passed
                self._f_fb += alpha * ((f - f_ff) - self._f_fb)
                self._f_lp = f_ff + self._f_fb
        tau = self.rho * f
        c = g.axial_damping
        if c > 0.0:
            tau = tau + self.rho * c * (measurement.velocities - J @ xbar[6:])
        feedforward_friction = (
            g.output is OutputMode.TORQUE and g.friction_feedforward and self._drive_friction is not None
        )
        if g.drum_inertia:
            a_w = np.concatenate([acc[:3], E @ acc[3:]])
            tau = tau - self._drum * (J @ a_w)
        kc = None
        if g.output is OutputMode.TORQUE:
            if feedforward_friction:
                fr = self._drive_friction
                assert fr is not None
                v = reference.velocity
                w_pay = (J @ np.concatenate([v[:3], E @ v[3:]])) / self.rho  # motor speed paying out, rad/s
                level = stribeck_levels(
                    w_pay, fr.coulomb, fr.static, fr.stribeck_velocity, fr.stribeck_exponent
                )
                # the friction opposes the motion; a positive motor torque winds in
                tau = tau - (fr.viscous * w_pay + level * np.tanh(w_pay / g.friction_width))
            cmd = Command.uniform(AxisMode.TORQUE, tau)
        else:
            # (3.1): the desired lengths of the reference, shortened by the stretch the
            # tension needs (open loop, from E S) beyond the stretch at homing, with the
            # torques as feed-forward
            ref_pose = np.asarray(reference.pose, dtype=float)
            l_ref = self.kin.lengths(ref_pose)
            ea = self.robot.cable.axial_stiffness
            virt = (
                l_ref
                + tension_length_offset(f, l_ref, ea)
                - tension_length_offset(self.home_tensions, l_ref, ea)
            )
            if self.fc is not None:
                _, J_ref = self.kin.lengths_jacobian(ref_pose)
                v = np.asarray(reference.velocity, dtype=float)
                v_w = np.concatenate([v[:3], euler_rates_to_world_rates(ref_pose[3:]) @ v[3:]])
                # no driving effort is known at rest (no force sensing): sign* is 0 there
                u_fc, kc, _ = self.fc.compensation(
                    virt, J_ref @ v_w, measurement.lengths, measurement.velocities, 0.0, self.dt
                )
                tau = tau - u_fc  # u_fc pays out; a positive motor torque winds in
            cmd = Command.uniform(AxisMode.POSITION, virt, tau)
        return StackOutput(cmd, "ok", pose, z1, z2, wrench, f, sigma, lam1, residual, kc)

    def _hold(self, status: str, pose: FloatArray) -> StackOutput:
        f = self._last_f if self._last_f is not None else np.full(self.robot.m, self.robot.tension.min)
        cmd = Command.uniform(AxisMode.TORQUE, self.rho * f)
        z = np.full(6, math.nan)
        return StackOutput(cmd, status, pose, z, z, z, f.copy(), z, z)
