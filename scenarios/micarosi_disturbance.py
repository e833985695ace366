"""Scenario ``micarosi_disturbance``: thesis §4.2.6 reproduced in simulation.

The MiCaRoSi follows the circle (4.33) (``omega = 0.5`` rad/s, z = 0.85 m, zero
orientation) in direct torque mode with encoder-only feedback (forward kinematics and
the differentiator inside :class:`controllers.stack.Stack`), while the simulated robot
is richer than the controller's model: elastic cables, drivetrain friction with
stiction, actuation delay and lag, encoder quantisation.  External wrenches at the
thesis's times (§4.2.6), applied as steps (the harshest reading of the text):

* 55--61 s: the 5 kg payload, ``zeta = [0, 0, -50 N, 0, 0, 0]`` (192 % of the platform mass);
* 122--127 s: ``zeta = [-100 N, 0, 0, 0, 0, 0]`` (384 %; the thesis prints "162 s and
  127 s", read as 122 s);
* 143--155 s: ``zeta = [+100 N, 0, 0, 0, 0, 0]``.

Actuation: (4.31) (6 ms dead time, 0.58 ms lag) was identified from length set-point to
length in position mode, so it contains the drive's position loop.  In torque mode only
the field bus and the current loop are in the path: 2 ms dead time (assumed: one
EtherCAT cycle to the drive and one back) and the same 0.58 ms lag.  With the 6 ms on the
torque path the loop diverges (measured; the thesis ran it on the real drives).

Controller: the thesis's stack (FK -> differentiator -> ASTSMC + feed-forward -> closed
form) with five additions the elastic, torque-driven robot needs, each a
:class:`~controllers.stack.StackGains` / :class:`~controllers.smc.ASTSMCGains` field
with its reason in its docstring: axial (drum-mode) damping, the drum inertia in the
torque (``i / rho^2`` = 0.39 kg per cable, which the platform model lacks), the elastic
stretch correction of the encoder lengths (with the feed-forward tensions, so that it
does not lag along the circle), a boundary layer of the super-twisting law
(``delta`` = 0.04 m/s translation, 0.1 rad/s rotation) and the drivetrain friction at
the reference speed (the identified viscous and Coulomb levels,
:data:`IDENTIFIED_FRICTION`). Gains are stiffer than §4.2.6's (``epsilon = 0.3``,
``Omega = 21.213``): with those the 100 N steps (38 m/s^2 on the 2.6 kg platform) push
the platform 0.4 m (measured), because ``Lambda1`` and the integral ``w`` rise too
slowly; here ``epsilon = 0.75`` (Table 3.3), ``Omega = 5000``, ``Lambda = 20 / 30`` 1/s
and ``Lambda1`` floors 30 / 80 (translation / rotation). The rotational floor is a
factor 3 below the loop's limit (240 still holds, 320 oscillates at 0.4 deg; measured on
a 4 s excerpt). The encoders are homed at the start pose under the tensions the stack
holds it with.

Metrics, from the true (simulated) pose: ``max_pos_error_m`` and ``max_orient_error_deg``
after the initial convergence (t >= 5 s), ``rms_pos_error_m``, ``convergence_time_s``
(after which the error of the first 5 s stays below 0.01 m), ``min_tension_N`` and
``max_tension_N`` (true plant tensions, whole run); ``max_orient_error_fk_deg`` is the
error of the pose the controller measures (FK of the encoders), which is what the
thesis could plot (Fig. 4.46); ``max_pos_error_between_events_m`` and
``max_orient_error_between_events_deg`` leave out the second after each start and end
of an event (so they include the loaded circle during a push); ``..._no_event_...``
leave out every event and the 3 s after it: the tracking accuracy on the circle.  Thesis: within +-0.01 m and
+-0.001 deg, converged in < 0.5 s.

Away from the events the circle is held within 0.0076 deg and 0.10 mm (160 s, measured;
0.019 deg between the events, under the -100 N push).  It was 0.0123 deg with the
stretch correction on the plain low-passed tensions: in some laps the filter's lag (up
to 1.7 N on one cable, against the true tensions) read as 0.009 deg of yaw in the
forward kinematics, and the stack held that pose.  The forward kinematics' yaw is the
measurement's weak part (0.002-0.003 deg RMS against the true yaw, from sub-newton errors
of the tensions the stretch correction uses), yet a better one is not simply better:
handed the true orientation instead (a perfect orientation sensor), this stack held the
circle only within 0.089 deg (4 s, measured), because the platform's swing on the elastic
cables, which the drum-side encoders do not see, is then inside its feedback with the
2.6 ms torque path.

Why the orientation stays above 0.01 deg at the events (measured: 0.34 deg peak at the
payload step, 0.15-0.31 deg at the push steps, 0.0116 deg RMS): the drums are in the
platform's dynamics. With ``i / rho^2 = 0.39 kg`` per cable the effective mass ``M + J^T
diag(i / rho^2) J`` is far from block-diagonal on the MiCaRoSi (its platform points sit
+-0.11 m above and below the origin), so a force through the origin also turns the
platform: the 100 N step along x accelerates it by (7.1, 4.5, 12.9) rad/s^2 at the start
of the circle (``(M + J^T M_d J)^{-1} F``), and a step of cable tension can only reach
the platform through the drum-on-cable mode (~60 Hz). The bound: the scenario
``micarosi_disturbance_known`` tells the stack every wrench the moment it starts (an
ideal disturbance observer; the cancelling torques still take the 2 ms torque path): it
keeps the position within 1.0 mm and still turns the platform by up to 0.072 deg at a
step (measured; 0.19 deg with the plain low-passed stretch tensions and the plant's
earlier handling of drum reversals), so no estimate of
the pushes fed to this stack reaches 0.01 deg. The time scale is the reason: with the
torques held, the -100 N step alone turns the platform by 0.0012 deg after 3 ms, 0.013
deg after 6 ms and 0.049 deg after 10 ms (the 50 N payload: 0.0015 / 0.016 / 0.056 deg;
:func:`held_torque_rotation`), so the cancelling tensions must be on the platform within
about 5 ms of the start, while this stack's answer takes the sample (up to 1 ms), the
2.6 ms torque path and then the drum-on-cable mode (a quarter period ~4 ms) to arrive.
Meeting 0.01 deg at a step takes a controller that plans the drums' torque transients,
beyond the thesis's stack; the robot allows it: the scenario ``micarosi_step_transient``
(:mod:`scenarios.step_transient`) plans such transients on this simulated robot and,
knowing the step 2 ms after its onset, holds the push to 0.0037 deg and the payload to
0.0048 deg (with the drivetrain's viscous friction), and ``micarosi_closed_loop_transient``
(:mod:`scenarios.closed_loop_transient`) does it in the loop, stiction on: this stack
told the step 2 ms late plus a planned 20 ms torque transient holds the push to 0.0068
deg and the payload to 0.0076 deg; ``micarosi_step_detection`` (:mod:`scenarios.step_detection`)
shows that a drum-cable model with the identified friction, handed the robot's state,
finds both steps in the encoders 2 ms after their onset, and ``micarosi_detected_transient``
(:mod:`scenarios.detected_transient`) closes the chain: that detector refined every cycle,
told to this stack, plus per-axis transients scaled by it, holds the push to 0.012 deg and
the payload to 0.013 deg, and ``micarosi_disturbance_observed`` puts a real-time
disturbance observer into this scenario's loop (a Kalman filter on the drum-cable model,
:mod:`controllers.wrench_kalman`, 0.1 ms a cycle): it finds the steps within 3 ms with no
false alarm and, told to this stack, lowers the peaks from 0.34 to 0.14 deg and from 8.9
to 1.5 mm (telling the wrench without a planned transient, whose bound is the 0.072 deg of
``micarosi_disturbance_known``), and ``micarosi_disturbance_planned`` adds, at each declared
step, a torque transient planned on the observer's model linearised where the robot is, as a
QP with tension bounds (:mod:`controllers.transient_plan`), the stack handed the
measurement less the plan's prediction while it acts, the drums' Coulomb friction
cancelled where the transient reverses them, steps declared 3 samples after their onset
and re-planned on the estimate refined at each of the 4 samples after (the observer's
model replayed with the step), the told force then following the observer's estimate
within 200 ms: over sixteen runs of the same robot (platform masses within 4e-5 of each
other: ``cdpr sweep micarosi_disturbance_planned --random
robot.platform.mass=2.5999:2.6001 --samples 16``) the peak's median was 0.0125 deg, its
range 0.0103-0.0185 deg, one to four of the six edges over 0.01 deg, 1.0 mm at most (a
plan takes 0.03-0.07 s, a re-plan 3-7 ms, not yet real time), 0.0063 deg away from the
edges (with one linear refit a sample after the declaration: median 0.0195 deg).  What is left is
the estimate's error: ``micarosi_disturbance_planned_true`` replaces each declared
step's force by the true step, at the same sample, and peaks at 0.0104 deg,
every edge 6-7 ms after it as the plans predict (0.0093 and 0.0085 deg with the plans'
torque weight 2 or 1 per N m: within the criterion), where with the detector's estimates
(the payload's 2.3 N off after its refit) the peaks over 0.01 deg come 20-40 ms after
the edge, the stack's answer to a step it was not told.  With pushes that rise
over 0.5 s (cosine ramps) the events stay at 0.03-0.07 deg (measured on 10 s excerpts,
with the plain low-passed stretch tensions and the plant's earlier handling of drum
reversals).  The criterion is kept as the issue states it, so the scenario reports
``passed: false`` on orientation.

The encoders simulated here resolve 2^20 counts per revolution; the MiCaRoSi's motors
(AM8033-0E21, OCT feedback) resolve 18 bit (:data:`MOTOR_COUNTS_PER_REV`).  Away from the
steps this does not matter (0.0063 deg at either), but the step estimates are what the
planned loop lacks, and with the motors' resolution ``micarosi_disturbance_planned_18bit``
peaks at a median 0.027 deg over sixteen runs of the same robot, 0.011-0.061 deg, two to
six of the edges over 0.01 deg (2^20: 0.0125, 0.0103-0.0185 deg), where this scenario's
figures, and those of the studies built on it, were measured at 2^20."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from cdpr.config import RobotConfig
from cdpr.signals import AxisMode
from cdpr.types import FloatArray
from controllers.smc import ASTSMCGains
from controllers.stack import Stack, StackGains, TrajectoryPoint
from controllers.transient_plan import StepTransientPlanner, TransientPlan
from controllers.wrench_kalman import (
    ModelWrenchObserver,
    WrenchKalmanNoise,
    WrenchStepDetector,
    scheduled_observer,
)
from drivers.base import Drive
from drivers.factory import DriveSpec, make_drive, simulated_plant
from scenarios.runner import ScenarioResult, register

DURATION_S = 160.0
OMEGA = 0.5
EVENTS: list[dict[str, Any]] = [
    {"start": 55.0, "end": 61.0, "wrench": [0.0, 0.0, -50.0, 0.0, 0.0, 0.0]},
    {"start": 122.0, "end": 127.0, "wrench": [-100.0, 0.0, 0.0, 0.0, 0.0, 0.0]},
    {"start": 143.0, "end": 155.0, "wrench": [100.0, 0.0, 0.0, 0.0, 0.0, 0.0]},
]
LAG = 0.00057665  # thesis (4.31)
TORQUE_DEAD_TIME = 0.002  # torque mode: the field bus both ways (module docstring)
EFFECTS = {
    "cable_elasticity": {},
    # small servo drivetrain (torques at the motor, N m): assumed values of the order of the
    # AM8033's no-load friction; stiction 30 % above Coulomb (NOTES.md, Armstrong et al.)
    "friction": {"viscous": 2e-5, "coulomb": 0.01, "static": 0.013, "stribeck_velocity": 0.5},
    "actuation": {"dead_time": 0.006, "lag": LAG, "torque_dead_time": TORQUE_DEAD_TIME, "torque_lag": LAG},
    # 4 times finer than the motors' own feedback (MOTOR_COUNTS_PER_REV):
    # micarosi_disturbance_planned_18bit runs with that
    "encoder": {"counts_per_rev": 2**20},
    "external_wrench": {"events": EVENTS},
}

#: The resolution of the MiCaRoSi's motor encoders (counts per revolution): the AM8033-0E21's
#: feedback digit 2 is Beckhoff's OCT multi-turn encoder, 18 bit per revolution (Beckhoff
#: AM8000 type key and feedback table).  :data:`EFFECTS` simulates 2^20, four times finer:
#: this scenario's figures and those of the studies built on it were measured with that;
#: ``micarosi_disturbance_planned_18bit`` runs the planned loop with the motors' own.
MOTOR_COUNTS_PER_REV = 2**18


#: What the controller is told of the drivetrains' friction (robot file ``effects.friction``,
#: motor side): the viscous and Coulomb levels of :data:`EFFECTS`, as a fit of the winch
#: model (4.30) (:mod:`calibration.drivetrain`, ``cdpr diagnose``) recovers them; the
#: stiction and the Stribeck curve stay unknown to it.
IDENTIFIED_FRICTION = {"viscous": 2e-5, "coulomb": 0.01}


def controller_robot(robot: RobotConfig) -> RobotConfig:
    """The robot file the stack gets: the nominal one plus :data:`IDENTIFIED_FRICTION`."""
    return robot.replace(effects={**robot.effects, "friction": dict(IDENTIFIED_FRICTION)})


def gains(dt: float) -> StackGains:
    """The stack's parameters for this scenario (see the module docstring)."""
    trans, rot = np.array([1.0, 1, 1, 0, 0, 0]), np.array([0.0, 0, 0, 1, 1, 1])
    return StackGains(
        astsmc=ASTSMCGains(
            sample_time=dt, epsilon=0.75, omega=np.full(6, 5000.0),
            lam=20.0 * trans + 30.0 * rot, lambda1_min=30.0 * trans + 80.0 * rot,
            boundary_layer=0.04 * trans + 0.1 * rot,
        ),
        axial_damping=250.0, drum_inertia=True, stretch_compensation=True, stretch_feedforward=True,
        friction_feedforward=True,
    )  # fmt: skip


def circle(t: float) -> TrajectoryPoint:
    """Thesis (4.33) with its first two derivatives (scalar ``math``: a third of numpy's
    time on one instant, the same values)."""
    a = OMEGA * t - math.pi / 2
    c, s = math.cos(a), math.sin(a)
    pose = np.array([0.15 + 0.15 * c, -0.145 + 0.15 + 0.15 * s, 0.85, 0, 0, 0])
    vel = np.array([-0.15 * OMEGA * s, 0.15 * OMEGA * c, 0, 0, 0, 0])
    acc = np.array([-0.15 * OMEGA**2 * c, -0.15 * OMEGA**2 * s, 0, 0, 0, 0])
    return TrajectoryPoint(pose, vel, acc)


def circle_poses(t: FloatArray) -> FloatArray:
    """The poses (N, 6) of :func:`circle` at the times ``t`` (N,) s, vectorised."""
    a = OMEGA * t - np.pi / 2
    out = np.zeros((t.shape[0], 6))
    out[:, 0], out[:, 1], out[:, 2] = 0.15 + 0.15 * np.cos(a), -0.145 + 0.15 + 0.15 * np.sin(a), 0.85
    return out


def circle_loop(robot: RobotConfig, event: dict[str, Any], seed: int) -> tuple[Drive, Stack]:
    """This scenario's stack and simulated drive at the circle's start, homed and
    enabled, the plant with :data:`EFFECTS` and the ``external_wrench`` effect ``event``
    (``{"events": [...]}``): the loop the step studies (:mod:`scenarios.step_transient`
    and after it) run from."""
    sim = robot.replace(effects={**robot.effects, **EFFECTS, "external_wrench": event})
    stack = Stack(controller_robot(robot), gains(robot.sample_times.control))
    pose = circle(0.0).pose
    stack.reset(pose)
    drive = make_drive(sim, "sim", seed=seed, pose=pose, tensions=stack.home_tensions)
    drive.start()
    drive.activate()
    return drive, stack


def _peak(a: np.ndarray) -> float:
    """Largest value of ``a``; NaN when it is empty (a run that diverged before 5 s)."""
    return float(a.max()) if a.size else math.nan


def _angle_deg(rpy: np.ndarray) -> np.ndarray:
    """Rotation angle (deg) of the roll-pitch-yaw rows ``rpy`` (N, 3) away from identity."""
    cf, sf = np.cos(rpy[:, 0]), np.sin(rpy[:, 0])
    ct, st = np.cos(rpy[:, 1]), np.sin(rpy[:, 1])
    cp, sp = np.cos(rpy[:, 2]), np.sin(rpy[:, 2])
    trace = cp * ct + (sp * st * sf + cp * cf) + ct * cf  # trace of (2.1)
    return np.degrees(np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0)))


def known_wrench(t: float, events: list[dict[str, Any]] | None = None) -> np.ndarray:
    """The external wrench of ``events`` (default :data:`EVENTS`) acting at time ``t`` (s),
    (6,) N and N m."""
    w = np.zeros(6)
    for e in EVENTS if events is None else events:
        if e["start"] <= t < e["end"]:
            w += np.asarray(e["wrench"], dtype=float)
    return w


@register("micarosi_disturbance", "thesis §4.2.6 in simulation: circle under payload and pushes", "micarosi")
def run(
    robot: RobotConfig, seed: int = 0, out: Path | None = None, drive: str | DriveSpec | None = None
) -> ScenarioResult:
    """Run the scenario through the drive ``drive`` names (``None``: the robot file's
    choice, :func:`drivers.factory.make_drive`); see the module docstring."""
    return _run(robot, seed, out, drive, known=False)


@register(
    "micarosi_disturbance_known",
    "micarosi_disturbance with every push told to the stack: the bound for any observer feeding it",
    "micarosi",
)
def run_known(
    robot: RobotConfig, seed: int = 0, out: Path | None = None, drive: str | DriveSpec | None = None
) -> ScenarioResult:
    """:func:`run` with the external wrench of each event handed to the stack from the cycle
    whose sample is the first inside the event (``Stack.update(external_wrench=...)``): what
    an ideal disturbance observer could give.  The same metrics and criterion, and
    ``held_torque_orient_deg_{3,6,10}ms``: how far the -100 N step alone turns the platform
    3, 6 and 10 ms after its start while no torque has answered yet
    (:func:`held_torque_rotation`; the torque path alone takes 2.6 ms)."""
    res = _run(robot, seed, out, drive, known=True)
    turned = held_torque_rotation(robot, EVENTS[1]["wrench"], (0.003, 0.006, 0.010))
    for after, deg in zip((3, 6, 10), turned, strict=True):
        res.metrics[f"held_torque_orient_deg_{after}ms"] = deg
    return res


@register(
    "micarosi_disturbance_observed",
    "micarosi_disturbance with a Kalman wrench observer on the drum-cable model telling the stack",
    "micarosi",
)
def run_observed(
    robot: RobotConfig, seed: int = 0, out: Path | None = None, drive: str | DriveSpec | None = None
) -> ScenarioResult:
    """:func:`run` with the stack told what :func:`circle_observer` estimates from the
    encoders, through a :class:`~controllers.wrench_kalman.WrenchStepDetector` (steps found
    by a likelihood-ratio test on the innovations and told at once, the rest followed
    slowly): a real-time disturbance observer in the loop, instead of the ideal one of
    ``micarosi_disturbance_known``.  The same metrics and criterion, and
    ``observer_floor_N`` (the largest estimated force from 1 s on outside the events and
    the 0.2 s after each), ``declared_steps``, ``false_alarms`` (steps declared more than
    20 ms after any start or end of an event), ``detected_after_ms`` (the longest time from
    an event's start or end to its step's declaration).  Measured: 0.140 deg and 1.5 mm at
    most (0.336 deg and 8.9 mm told nothing, 0.072 deg and 1.0 mm told every wrench at its
    onset), the six steps declared 2-3 ms after their onsets, no false alarm, the floor
    11.2 N (12.4 N before the plant's orientation difference was computed from the
    quaternions, which moved the observer's gains by rounding).  Telling the Kalman
    estimate itself (low-passed, while it stayed above 30 N) gave 0.206 deg: it takes 5 ms
    and more to follow a step (measured with the plant's earlier handling of drum
    reversals)."""
    return _run(robot, seed, out, drive, known=False, observed=True)


@register(
    "micarosi_disturbance_planned",
    "micarosi_disturbance_observed plus a torque transient planned on the linearised robot per declared step",
    "micarosi",
)
def run_planned(
    robot: RobotConfig, seed: int = 0, out: Path | None = None, drive: str | DriveSpec | None = None
) -> ScenarioResult:
    """:func:`run_observed` plus, at each step the detector declares, a
    :class:`~controllers.transient_plan.TransientPlan` (:class:`StepTransientPlanner`: the
    observer's model at the declaring sample linearised, the 40-period torque transient that
    minimises the rotation with every tension kept 5 N inside the limits, and the stack
    handed the measurement less the plan's prediction while it acts).  The same metrics,
    plus ``plans``, ``plan_s_max`` and ``replan_s_max`` (the longest planning and
    re-planning, wall time; the simulated loop waits for them), ``plan_max_torque_Nm``,
    ``plans_not_solved`` (no transient then) and
    ``plans_without_margin`` (only the limits themselves kept), ``plans_superseded`` (plans a
    later declaration cut short: the new plan, made where the robot then is, replaces the
    one acting; none here, the events are seconds apart); steps are declared 3 samples
    after their onset (:data:`PLANNED_SHORTEST`).  ``max_orient_error_fk_deg`` is here the
    pose the stack is handed (the measurement less the plan's prediction), not the forward
    kinematics of the encoders.  Each declared step is estimated again at each of the
    :data:`PLANNED_REFINE` samples after its declaration, the observer's model replayed with
    it (:data:`PLANNED_REPLAY`), and re-planned on (``replans``).
    ``event{i}_{start,end}_peak_after_ms`` say when after each edge its peak came.
    Measured: 0.0164 deg and 1.0 mm at most (0.140 deg and 1.5 mm observed without plans),
    the six edges at 0.0127, 0.0164 (payload on, off), 0.0076, 0.0069 (-100 N), 0.0085,
    0.0082 deg (+100 N; observed: 0.140, 0.107, 0.050, 0.107, 0.091, 0.084), the payload's
    peaks 26 and 27 ms after its edges, six plans and 24 re-plans, no false alarm, tensions
    9.5-145 N, 0.0063 deg away from the edges, 56-76 s here.  Single runs are draws: the
    estimates' quantisation errors come out anew with any change of the arithmetic or the
    robot, however small.  Over sixteen runs whose platform masses differed by at most 4e-5
    of it (``cdpr sweep micarosi_disturbance_planned --random
    robot.platform.mass=2.5999:2.6001 --samples 16``, about 8 min on two workers) the peak's
    median was 0.0125 deg, its mean 0.0133 deg, 0.0103-0.0185 deg, one to four edges over
    0.01 deg per run, no false alarm, tensions 9.1-146 N (with one linear refit, as until
    this design: median 0.0195, 0.0118-0.0286 deg, two to five edges over 0.01 deg).  The
    peaks 20-40 ms after an edge are the stack's answer to the estimate's error: with the
    true steps (:func:`run_planned_true`) every edge peaks 6-7 ms after it, at 0.0104 deg
    at most."""
    return _run(robot, seed, out, drive, known=False, observed=True, planned=True)


@register(
    "micarosi_disturbance_planned_true",
    "micarosi_disturbance_planned with each declared step's force replaced by the true step",
    "micarosi",
)
def run_planned_true(
    robot: RobotConfig, seed: int = 0, out: Path | None = None, drive: str | DriveSpec | None = None
) -> ScenarioResult:
    """:func:`run_planned` with the force of each step the detector declares replaced by
    the true step (:meth:`~controllers.wrench_kalman.WrenchStepDetector.replace_step`; no
    refit then), at the same sample: the bound of the planned transient with an exact
    estimate 3 samples after the onset, as ``micarosi_disturbance_known`` is the stack's
    with an ideal observer.  The same metrics.  Measured: 0.0104 deg and 1.0 mm at most,
    the six edges at 0.0104, 0.0096 (payload on, off), 0.0061, 0.0072 (-100 N), 0.0074,
    0.0063 deg (+100 N), each peak 6-7 ms after its edge, where the plans predict theirs
    (the payload's 0.0102 deg), tensions 10.0-145 N, 45 s here (the same over runs whose
    arithmetic differed by rounding: 0.0104 deg each time); with the plans' torque
    weight 2 or 1 per N m (:class:`~controllers.transient_plan.TransientWeights`, default
    5) 0.0093 and 0.0085 deg, the whole run within the criterion (with the detector's
    estimates, weights below 5 made the pushes worse)."""
    return _run(robot, seed, out, drive, known=False, observed=True, planned=True, true_steps=True)


@register(
    "micarosi_disturbance_planned_18bit",
    "micarosi_disturbance_planned with the motors' own encoder resolution, 18 bit (the others simulate 20)",
    "micarosi",
)
def run_planned_18bit(
    robot: RobotConfig, seed: int = 0, out: Path | None = None, drive: str | DriveSpec | None = None
) -> ScenarioResult:
    """:func:`run_planned` with the simulated encoders, and the observer's quantisation
    noise, at :data:`MOTOR_COUNTS_PER_REV` (18 bit, the AM8033-0E21's feedback) instead of
    :data:`EFFECTS`'s 2^20.  The same metrics.  Measured: 0.0175 deg and 1.0 mm at most
    (2^20: 0.0164 deg), the six edges at 0.0114, 0.0152 (payload on, off), 0.0074, 0.0175
    (-100 N), 0.0163, 0.0120 deg (+100 N), the six steps declared 3 ms after their onset
    with no false alarm, tensions 10.0-145 N, 0.0085 deg away from the edges, 70 s here.
    Each quantum is four times the angle, and the detector's estimates err the more
    (:class:`~controllers.wrench_kalman.WrenchStepDetector`: 0.4 N per axis of quantisation
    at 2^20).  With the true steps at 18 bit (``_run(..., true_steps=True,
    counts_per_rev=2**18)``) 0.0104 deg, as at 2^20 (0.0174 deg in a run where the
    payload's end was declared only 4 samples after it).  The run's peak is a draw of the
    estimates' quantisation errors as much as the design's: over sixteen runs whose
    platform masses differed by at most 4e-5 of it (``cdpr sweep
    micarosi_disturbance_planned_18bit --random robot.platform.mass=2.5999:2.6001
    --samples 16``) its median was 0.027 deg, 0.011-0.061 deg, two to six edges over 0.01
    deg, no false alarm, tensions 8.9-146 N (2^20: 0.0125 deg).  At 18 bit the replayed
    refits (:data:`PLANNED_REPLAY`) make no difference: with the linear ones the median was
    0.022 deg and the mean 0.0297 deg against the replay's 0.0296, the replay lower in 7 of
    the 16 (Wilcoxon signed-rank test: p = 0.78; at 2^20 p = 0.16 for its gain); with one
    linear refit a sample after the declaration, as designed before, the median over eight
    of them was 0.040 deg (all measured)."""
    return _run(
        robot, seed, out, drive, known=False, observed=True, planned=True, counts_per_rev=MOTOR_COUNTS_PER_REV
    )


#: The fewest samples after an onset at which ``micarosi_disturbance_planned`` declares a
#: step.  A plan follows the declared force, errors included, so it pays to wait: declared
#: at 2 samples the -100 N push read (-104.7, -17.0, -3.0) N and the plan turned the platform
#: by 0.170 deg; at 3 samples (-103.3, 1.4, 2.8) N and 0.018 deg; over the whole run the
#: peak fell from 0.170 to 0.038 deg (measured, the QP then solved to 1e-6, with the plant's
#: earlier handling of drum reversals).  (On the linearised robot a step known 3 ms late
#: allows 0.013 deg, 2 ms late 0.008 deg: an exact 2 ms estimate would be better.)
PLANNED_SHORTEST = 3

#: Samples after a declaration at which ``micarosi_disturbance_planned``'s detector estimates
#: the step again (:class:`WrenchStepDetector`'s ``refine``) and the transient is re-planned
#: on it (:meth:`StepTransientPlanner.plan` with ``previous``).  Over sixteen robots of the
#: sweep in :func:`run_planned` (platform masses within 4e-5; the linear refits) the mean
#: peak fell from 0.0197 deg at 1 to 0.0152 deg at 4 (median 0.0195 to 0.0159, lower in 11
#: of the 16 runs); at the motors' 18 bit over eight of them from 0.0447 to 0.0247 deg
#: (median 0.040 to 0.018, lower in 7 of 8; all measured).
PLANNED_REFINE = 4

#: Whether ``micarosi_disturbance_planned``'s refits replay the observer's model from the onset
#: (:class:`WrenchStepDetector`'s ``replay``, :meth:`ModelWrenchObserver.replay`) instead of
#: fitting the linear signature.  The step reverses drums, whose Coulomb friction the
#: signature lacks: at the payload's removal (61 s) the linear refits were 2.0--5.0 N off
#: along x in each of eight runs, in one of them still 2.6 N off with the simulated robot's
#: stiction removed and its encoders at 2^30 counts (0.1 N with no Coulomb friction
#: either), replayed 0.3 N (measured).  The stiction stays unknown to the model, and not
#: every step's refit is better (:class:`WrenchStepDetector`), but over the same sixteen
#: robots, refine 4, the peak's mean fell from 0.0152 to 0.0133 deg (median 0.0159 to
#: 0.0125, lower in 11 of 16, the lowest 0.0103 deg; measured).
PLANNED_REPLAY = True

#: How fast ``micarosi_disturbance_planned``'s told force follows the observer's estimate
#: between declared steps (:class:`WrenchStepDetector`'s ``tracking``, per cycle: 200 ms).
#: Its re-plans refine each step, and the estimate wanders by several newtons under a push:
#: at the detector's default 0.05 the orientation away from the edges was 0.010-0.012 deg,
#: at 0.005 0.0063 deg (measured over whole runs).
PLANNED_TRACKING = 0.005

#: The drives' torque path as the controller knows it: dead time and lag (s), module docstring.
TORQUE_PATH = (TORQUE_DEAD_TIME, LAG)
#: Poses along the circle the observer's gains are designed at (22.5 deg apart, <= 0.06 m).
OBSERVER_POSES = 16
#: The observer's noise: an unmodelled motor torque of 3 mN m per period (a third of the
#: Coulomb level).  1 and 2 mN m give the same peaks here (0.211 and 0.215 deg) with a higher
#: floor (21 and 15 N against 11.5 N), telling the low-passed estimate; with 1 mN m told
#: unfiltered, the loop lost its stability in the +100 N push (all measured).
OBSERVER_NOISE = WrenchKalmanNoise(motor_torque=3e-3)
#: The observer's estimate is told to the stack from this time on (s): before it, the drives'
#: switch from holding to torque mode (its first period's torque) is not in the model.
OBSERVER_FROM_S = 1.0


def circle_observer(
    robot: RobotConfig, stack: Stack, noise: WrenchKalmanNoise = OBSERVER_NOISE
) -> ModelWrenchObserver:
    """The wrench observer of ``micarosi_disturbance_observed`` for the controller of
    ``robot`` (:func:`controller_robot`): gains at :data:`OBSERVER_POSES` poses of the circle
    under ``stack``'s holding tensions and ``noise``, the model homed with the encoders at
    the circle's start under ``stack.home_tensions`` (:meth:`Stack.reset`)."""
    period = 2.0 * math.pi / OMEGA
    poses = [circle(j * period / OBSERVER_POSES).pose for j in range(OBSERVER_POSES)]
    tensions = [stack.home_tensions] + [stack.hold_tensions(p) for p in poses[1:]]
    return scheduled_observer(controller_robot(robot), poses, tensions, 0, *TORQUE_PATH, noise)


def held_torque_rotation(
    robot: RobotConfig, wrench: list[float], after: tuple[float, ...], start: float = 0.2
) -> list[float]:
    """Rotation (deg) by which a step of ``wrench`` (6,) N, N m turns the simulated robot
    ``after`` s after its start while the motor torques stay at the holding torques of the
    start pose of the circle (no controller answers): the angle between the platform's
    orientations with and without the step, the same plant (this scenario's effects)
    and seed otherwise.  The lower bound of what any controller lets through in the time
    its answer needs to reach the platform.
    """
    # the plant machinery is step_transient's, which builds on this module: imported here
    from scenarios.step_transient import held_rotation

    dt = robot.sample_times.control
    angles = held_rotation(robot, wrench, max(after), start)  # one per period from the onset
    return [float(angles[int(round(a / dt))]) for a in after]


def _run(
    robot: RobotConfig, seed: int, out: Path | None, drive: str | DriveSpec | None, known: bool,
    observed: bool = False, planned: bool = False, events: list[dict[str, Any]] | None = None,
    duration: float = DURATION_S, true_steps: bool = False, counts_per_rev: int | None = None,
) -> ScenarioResult:  # fmt: skip
    """The scenario's loop; ``events`` and ``duration`` (s) replace :data:`EVENTS` and
    :data:`DURATION_S` (an excerpt, for the tests); ``true_steps`` replaces each declared
    step's force by the true step (:func:`run_planned_true`); ``counts_per_rev`` replaces
    the simulated encoders' resolution of :data:`EFFECTS`, in the observer's noise too."""
    events = EVENTS if events is None else events
    effects = {**robot.effects, **EFFECTS, "external_wrench": {"events": events}}
    noise = OBSERVER_NOISE
    if counts_per_rev is not None:
        effects["encoder"] = {"counts_per_rev": counts_per_rev}
        noise = replace(noise, counts_per_rev=counts_per_rev)
    sim_robot = robot.replace(effects=effects)
    dt = robot.sample_times.control
    start = circle(0.0)
    # the controller knows the nominal robot file and the identified friction levels only
    stack = Stack(controller_robot(robot), gains(dt))
    stack.reset(start.pose)  # homed at the start pose under the stack's holding tensions
    drv = make_drive(sim_robot, drive, seed=seed, pose=start.pose, tensions=stack.home_tensions)
    plant = simulated_plant(drv)
    n = int(round(duration / dt))
    T = np.arange(n) * dt
    true_pose, fk_pose = np.empty((n, 6)), np.empty((n, 6))
    fmin, fmax = np.full(n, np.inf), np.full(n, -np.inf)
    statuses: set[str] = set()
    observer = circle_observer(robot, stack, noise) if observed else None
    detector = None
    if observer is not None:
        planned_detector: dict[str, Any] = {
            "shortest": PLANNED_SHORTEST, "refine": 0 if true_steps else PLANNED_REFINE,
            "replay": PLANNED_REPLAY and not true_steps, "tracking": PLANNED_TRACKING,
        }  # fmt: skip
        detector = WrenchStepDetector(observer, **(planned_detector if planned else {"shortest": 2}))
    estimate = np.zeros((n if observed else 0, 6))
    planner = StepTransientPlanner(stack, *TORQUE_PATH) if planned else None
    plans: list[TransientPlan] = []
    superseded = replans = 0  # plans a later declaration cut short; re-plans on refined estimates
    plan_s: list[float] = []  # the plans' times (a re-plan replaces its plan in plans)
    replan_s: list[float] = []  # the re-plans' times
    told_ring: dict[int, np.ndarray] = {}  # the force told at recent cycles
    told_level = told_before = np.zeros(6)
    drv.start()
    drv.activate()
    try:
        for k in range(n):
            meas = drv.read()
            tell = known_wrench(T[k], events) if known else None
            if observer is not None and detector is not None:
                estimate[k] = observer.correct(meas.motor_angles)
                declared, refined = len(detector.steps), len(detector.refined)
                tell = detector() if T[k] >= OBSERVER_FROM_S else None
                if planner is not None:
                    told_ring[k] = told_level
                    told_ring.pop(k - detector.longest - 1, None)
                    if len(detector.steps) > declared:  # a new plan supersedes one still acting
                        superseded += bool(plans and plans[-1].active(k))
                        _, L, f = detector.steps[-1]
                        if true_steps:
                            L, f = _true_step(T, k, events, L, detector.longest)
                            tell = detector.replace_step(f)
                        told_before = told_ring[k - L]
                        pose = circle(T[k]).pose
                        plans.append(planner.plan(observer.plant, observer.torque, pose, f, L, k - L))
                        plan_s.append(plans[-1].plan_s)
                    elif len(detector.refined) > refined and plans and plans[-1].active(k):
                        _, L, f = detector.refined[-1]  # the same step, estimated again: re-planned
                        last = plans[-1]  # its linearisation is reused: model and pose not read
                        plans[-1] = planner.plan(
                            observer.plant, observer.torque, circle(T[k]).pose, f, L, last.onset, last
                        )
                        replan_s.append(plans[-1].plan_s)
                        replans += 1
            plan = plans[-1] if plans and plans[-1].active(k) else None
            if plan is not None and tell is not None:
                # told_level is still the last cycle's: what the stack's stretch compensation has taken in
                seen = plan.measurement(meas, k, (told_level - told_before)[:3])
                o = stack.update(seen, circle(T[k]), tell)
            else:
                o = stack.update(meas, circle(T[k]), tell)
            if tell is not None:
                told_level = tell
            statuses.add(o.status)
            command = o.command
            if plans:
                command = replace(command, setpoints=command.setpoints + plans[-1].torque(k))
            drv.write(command)
            if observer is not None:
                if any(md is not AxisMode.TORQUE for md in command.modes):
                    raise RuntimeError("the wrench observer needs torque commands (StackGains.output torque)")
                observer.predict(command.setpoints)
            s = plant.state
            true_pose[k], fk_pose[k] = s.pose, o.pose
            fmin[k], fmax[k] = s.tension.min(), s.tension.max()
            if not math.isfinite(fmax[k]) or fmax[k] > 10.0 * robot.tension.max:
                break  # diverged: the metrics show it, no need to simulate on
    finally:
        drv.stop()
    n_run = k + 1
    T, true_pose, fk_pose, fmin, fmax = (
        T[:n_run],
        true_pose[:n_run],
        fk_pose[:n_run],
        fmin[:n_run],
        fmax[:n_run],
    )
    estimate = estimate[:n_run]
    ref = circle_poses(T + dt)  # the pose after each cycle's command
    pos_err = np.linalg.norm(true_pose[:, :3] - ref[:, :3], axis=1)
    rot_err = _angle_deg(true_pose[:, 3:])
    rot_err_fk = _angle_deg(fk_pose[:, 3:])
    settled = T >= min(5.0, 0.5 * duration)
    calm = settled.copy()  # away from the events: a second after each start and end left out
    free = settled.copy()  # no event acting, nor in the 3 s after one
    for e in events:
        for edge in (e["start"], e["end"]):
            calm &= ~((T >= edge) & (T < edge + 1.0))
        free &= ~((T >= e["start"]) & (T < e["end"] + 3.0))
    early = np.nonzero((pos_err >= 0.01) & (T < 5.0))[0]
    conv = float(T[early[-1]] + dt) if early.size else 0.0
    metrics = {
        "max_pos_error_m": _peak(pos_err[settled]),
        "max_orient_error_deg": _peak(rot_err[settled]),
        "max_orient_error_fk_deg": _peak(rot_err_fk[settled]),
        "max_pos_error_between_events_m": _peak(pos_err[calm]),
        "max_orient_error_between_events_deg": _peak(rot_err[calm]),
        "max_pos_error_no_event_m": _peak(pos_err[free]),
        "max_orient_error_no_event_deg": _peak(rot_err[free]),
        "rms_pos_error_m": float(np.sqrt(np.mean(pos_err[settled] ** 2))),
        "rms_orient_error_deg": float(np.sqrt(np.mean(rot_err[settled] ** 2))),
        "convergence_time_s": conv,
        "min_tension_N": float(fmin.min()),
        "max_tension_N": float(fmax.max()),
        "simulated_s": float(n_run * dt),
        "cycles_not_ok": float(len(statuses - {"ok"})),
    }
    for i, e in enumerate(events):  # the peak over the second after each edge, and when
        for edge, name in ((e["start"], "start"), (e["end"], "end")):
            after = (T >= edge) & (T < edge + 1.0)
            metrics[f"event{i}_{name}_orient_deg"] = _peak(rot_err[after])
            at = T[after][np.argmax(rot_err[after])] - edge if after.any() else math.nan
            metrics[f"event{i}_{name}_peak_after_ms"] = round(float(at) * 1e3, 6)
    if detector is not None:
        first = int(round(OBSERVER_FROM_S / dt))  # the detector's first call
        declared_at = [T[first + c] for c, _, _ in detector.steps]
        metrics.update(_observer_metrics(T, estimate, declared_at, events))
    if planner is not None:
        metrics["plans"] = float(len(plans))
        metrics["plan_s_max"] = max(plan_s, default=0.0)
        metrics["replan_s_max"] = max(replan_s, default=0.0)
        metrics["replans"] = float(replans)
        metrics["plan_max_torque_Nm"] = max((float(np.abs(p.torques).max()) for p in plans), default=0.0)
        metrics["plans_not_solved"] = float(sum(not p.status.startswith("solved") for p in plans))
        metrics["plans_without_margin"] = float(sum(p.status.endswith("margin") for p in plans))
        metrics["plans_superseded"] = float(superseded)
    passed = (
        n_run == n
        and metrics["max_pos_error_m"] <= 0.01
        and metrics["max_orient_error_deg"] <= 0.01
        and metrics["min_tension_N"] >= robot.tension.min - 1e-6
        and metrics["max_tension_N"] <= robot.tension.max + 1e-6
    )
    variant = "_known" if known else "_planned" if planned else "_observed" if observed else ""
    variant += "_true" if true_steps else ""
    variant += f"_{round(math.log2(counts_per_rev))}bit" if counts_per_rev is not None else ""
    name = "micarosi_disturbance" + variant
    figures: list[str] = []
    if out is not None:
        figures.append(str(_plot(T, pos_err, rot_err, Path(out), name, events)))
    return ScenarioResult(
        name=name, robot=robot.name, seed=seed, metrics=metrics, figures=figures,
        passed=passed,
        notes="passes within 0.01 m and 0.01 deg (true pose) after 5 s with true tensions inside the limits",
    )  # fmt: skip


def _true_step(
    T: np.ndarray, k: int, events: list[dict[str, Any]], declared: int, longest: int
) -> tuple[int, FloatArray]:
    """The true onset (samples) and force step (3,) N for a step declared at cycle ``k``
    ``declared`` samples after the onset it found: the latest edge of ``events`` at most
    ``longest`` samples back, the sample of cycle ``k - L`` the last before it (a wrench
    starting at ``T[j]`` first shows in the sample of cycle ``j + 1``).  The detector's own
    onset can be a sample short; the true step counted from it would then be zero.  No
    edge that recent (a false alarm): the declared onset and no step."""
    dt = float(T[1] - T[0])
    edges = [edge for e in events for edge in (e["start"], e["end"]) if edge <= T[k] + 1e-9]
    if edges:
        j = int(round(max(edges) / dt))
        if 0 < k - j <= longest:
            return k - j, (known_wrench(T[k], events) - known_wrench(T[j] - 0.5 * dt, events))[:3]
    return declared, np.zeros(3)


def _observer_metrics(
    T: np.ndarray, estimate: np.ndarray, declared: list[float], events: list[dict[str, Any]]
) -> dict[str, float]:
    """``observer_floor_N``, ``false_alarms``, ``detected_after_ms`` and ``declared_steps`` of
    :func:`run_observed`; ``declared`` are the times (s) of the detector's steps."""
    quiet = T >= OBSERVER_FROM_S
    for e in events:
        quiet &= ~((T >= e["start"]) & (T < e["end"] + 0.2))
    edges = [edge for e in events for edge in (e["start"], e["end"]) if edge <= T[-1]]
    late, false = [], 0
    for t in declared:
        near = [t - edge for edge in edges if 0.0 <= t - edge < 0.02]
        false += not near
    for edge in edges:
        after = [t - edge for t in declared if 0.0 <= t - edge < 0.02]
        late.append(round(min(after) * 1e3, 6) if after else math.inf)
    return {
        "observer_floor_N": _peak(np.linalg.norm(estimate[quiet, :3], axis=1)),
        "false_alarms": float(false),
        "detected_after_ms": float(max(late)),
        "declared_steps": float(len(declared)),
    }


def _plot(
    T: np.ndarray, pos_err: np.ndarray, rot_err: np.ndarray, out: Path, name: str,
    events: list[dict[str, Any]],
) -> Path:  # fmt: skip
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 1, figsize=(10, 6), sharex=True)
    ax[0].plot(T, pos_err * 1e3)
    ax[0].axhline(10.0, color="r", ls="--", lw=1)
    ax[0].set_ylabel("position error [mm]")
    ax[1].plot(T, rot_err)
    ax[1].set_ylabel("orientation error [deg]")
    ax[1].set_xlabel("time [s]")
    for e in events:
        for a in ax:
            a.axvspan(e["start"], min(e["end"], T[-1]), color="0.85")
    variants = {
        "known": "\nevery wrench told to the controller",
        "observed": "\nthe wrench observer telling the controller",
        "planned": "\nthe wrench observer telling the controller, a torque transient planned per step",
    }
    told = next((v for k, v in variants.items() if name.endswith(k)), "")
    edges = ", ".join(f"{e['start']:g}-{e['end']:g} s" for e in events)
    fig.suptitle(f"MiCaRoSi on the circle (4.33), external wrenches {edges}{told}")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"{name}.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
