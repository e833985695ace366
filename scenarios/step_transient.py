"""Scenario ``micarosi_step_transient``: how little a step may turn the MiCaRoSi, at best.

``micarosi_disturbance`` fails its orientation criterion at the steps (0.34 deg against
0.01 deg), and even told every wrench the moment it starts (``micarosi_disturbance_known``)
the thesis's stack lets 0.072 deg through.  This scenario asks the physical question
beneath: is there *any* sequence of motor torques that holds the platform within 0.01
deg of rotation after a step of the scenario's wrenches, on the same simulated robot
(elastic cables, drums, 2 ms torque dead time and 0.58 ms lag, encoder quantisation,
torque and tension limits), if the controller knows the step ``known_after`` s after
its onset?  If there is, the 0.01 deg is a property of the controller, not of the robot.

**Plant and step.**  :func:`step_transient` holds the start pose of the circle (4.33) at
rest with the stack's holding torques (as
:func:`scenarios.micarosi_disturbance.held_torque_rotation` does), lets ``start`` s pass
and then applies the step ``wrench`` (world frame, N and N m).  The rotation is the
angle between the platform's orientation and that of the same run without the step
(the held torques do not hold the pose exactly; the difference removes that drift).
The drivetrain friction is a parameter: the scenario plans on the viscous part of
``micarosi_disturbance``'s friction (the optimiser needs a plant that is smooth in the
torques; stiction's break-away is not) and replays the plan with the stiction on.

**Decision variables.**  The torque changes ``u[j, i]`` (N m) of motor ``i`` at the
``j``-th cycle from the first that knows the step (``H = horizon / T_c`` cycles), the
last one held to the end of the window (``horizon + tail`` s after that cycle).

**Method: successive linear programming** (Griffith & Stewart, Management Science
7 (1961); with a trust region, Fletcher & Sainz de la Maza, Math. Programming 43 (1989)).
At an iterate ``u`` the plant is run once; the sensitivities of the rotation vector
(``vee`` of the skew part of ``R R_calm^T``) and of the true cable tensions to every
``u[j, i]`` are forward differences of runs restarted from copies of the drive taken
at cycle ``j`` (``m H`` runs, each only as long as what follows ``j``).  The linear
programme (:func:`scipy.optimize.linprog`, HiGHS) minimises the peak ``s`` of every
rotation component over the window, subject to the tensions within the robot file's
limits, the motor torque within ``+-peak_torque`` and ``|u| <= max_torque_step``, within
the trust region ``|u - u_k| <= r``.  The candidate is run on the plant: accepted (and
``r`` doubled, up to ``2 max_torque_step / 3``) when its peak angle is smaller and its
tensions inside the limits, else ``r`` halves.  Every figure reported is thus
measured on the plant, not predicted by the linearisation: the result is an
achievable peak (an upper bound of the optimum).  The linearisation alone is not
enough: the optimum of a single LP on pulse responses at the start predicts 0.003 deg
and gives 0.22 deg on the plant (measured), because the drums swing far and the
open-loop plant is unstable.

**Findings** (``cdpr scenario run micarosi_step_transient --json``, 66 to 119 s): known
2 ms late, the push is held to 0.0037 deg and the payload to 0.0048 deg over the 62 ms
after the step (1.2 and 1.3 deg with the torques held), tensions inside 5--150 N: the
robot's mechanics allow the criterion. Replayed open loop with the stiction on, the same
torques give 0.068 and 0.11 deg: the dry friction (stiction 30 % above the Coulomb
level, break-away at rest, and the Coulomb torque turning round wherever the transient
reverses a drum) decides how the drums move, so a transient that meets 0.01 deg has to
be planned and corrected in the loop, from the drums' encoders, which the thesis's stack
does not do (:mod:`scenarios.closed_loop_transient` does so: 0.0068 and 0.0076 deg in the
loop).  Planned on the plant with stiction directly, the same method reached 0.005 to
0.010 deg for the push and 0.012 to 0.054 deg for the payload, depending on its first
trust radius and how fast the radius shrinks (measured, 10 to 30 programmes, with the
plant's earlier handling of drum reversals, which stopped every reversed drum: then the
replay gave 0.17 and 0.12 deg): a local method on a non-smooth plant.

**Why 2 ms.**  The step reaches the drums through the cables at once: with the torques
held, the push has moved the drums by up to 0, 14 and 81 encoder counts (of 2^20 per
turn) 1, 2 and 3 ms after its onset, against the same robot without it: seven drums at
2 ms, all eight from 3 ms (the payload: 0, 9 and 50 counts, seven drums at 2 ms, all
eight from 3 ms; full friction, :func:`encoder_signal`).  At a sixteenth of the plant's
step the push shows by 1 count at 1 ms (measured): the first sample after the onset
hardly sees it, the second resolves it to half a count in 14 (push) or 9 (payload).
``known_after`` = 2 ms is what an encoder-fed detector can know, not an idealisation of
it.

Metrics per wrench (``push``: the -100 N along x of 122 s, ``payload``: the -50 N of 55
s): ``<name>_orient_deg`` (the peak rotation over the window with the torques found,
viscous friction), ``<name>_held_orient_deg`` (the same window with the torques held),
``<name>_orient_with_stiction_deg`` (the torques found, replayed with the full
friction), ``<name>_min_tension_N`` / ``<name>_max_tension_N`` (with the torques found),
``<name>_max_torque_step_Nm``, ``<name>_encoder_counts_{1,2,3}ms``
(:func:`encoder_signal` with the full friction: how many encoder counts the step has
moved the drums by, 1, 2 and 3 ms after its onset, against the same robot without it).
``passed``: both peaks within 0.01 deg with the tensions inside the limits.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

import numpy as np
import numpy.typing as npt
from scipy.optimize import linprog

from cdpr.arguments import check_vector
from cdpr.config import RobotConfig
from cdpr.rotations import rpy_to_matrix, unskew
from cdpr.signals import AxisMode, Command
from cdpr.types import FloatArray
from controllers.stack import Stack
from drivers.base import Drive
from drivers.factory import make_drive, simulated_plant
from scenarios.micarosi_disturbance import EFFECTS, EVENTS, circle, controller_robot, gains
from scenarios.runner import ScenarioResult, register

#: The two steps of ``micarosi_disturbance`` this scenario holds off.
STEPS: dict[str, list[float]] = {"push": EVENTS[1]["wrench"], "payload": EVENTS[0]["wrench"]}
#: A detector that needs two samples (the step shows in the first after its onset).
KNOWN_AFTER_S = 0.002
#: ``micarosi_disturbance``'s drivetrain friction (stiction included), N m and rad/s at the motor.
SCENARIO_FRICTION = cast(dict[str, float], EFFECTS["friction"])


@dataclass(frozen=True)
class StepTransient:
    """Result of :func:`step_transient`.

    Attributes
    ----------
    torques : (H, m) motor torques (N m) from the first cycle that knows the step; the last
        row is held to the end of the window
    hold_torques : (m,) the holding torques (N m) before that cycle
    start_cycle : index (from the first read) of the cycle that first commands ``torques[0]``
    window_start_cycle : index of the sample at the step's onset, the window's first
    orient_deg : peak rotation (deg) over the window with ``torques`` (measured on the plant)
    held_orient_deg : the same with the holding torques kept
    min_tension_N, max_tension_N : true cable tensions over the window with ``torques``
    history : the peak (deg) after each accepted iterate, the start's (``initial``) first
    angles_deg, held_angles_deg : (n,) rotation (deg) per sample of the window (from the
        step's onset, one per control period) with ``torques`` and with the torques held
    """

    torques: FloatArray
    hold_torques: FloatArray
    start_cycle: int
    window_start_cycle: int
    orient_deg: float
    held_orient_deg: float
    min_tension_N: float
    max_tension_N: float
    history: list[float] = field(default_factory=list)
    angles_deg: FloatArray = field(default_factory=lambda: np.zeros(0))
    held_angles_deg: FloatArray = field(default_factory=lambda: np.zeros(0))


def _drive(
    robot: RobotConfig, wrench: list[float], start: float, pose: FloatArray, tensions: FloatArray,
    seed: int, friction: dict[str, float],
) -> Drive:  # fmt: skip
    """The simulated robot of ``micarosi_disturbance`` (its drivetrain friction replaced by
    ``friction``) at ``pose`` under ``tensions``, with a step of ``wrench`` from ``start``
    s on, started and active."""
    ev = {"events": [{"start": start, "end": start + 3600.0, "wrench": list(wrench)}]}
    eff = {**robot.effects, **EFFECTS, "friction": dict(friction), "external_wrench": ev}
    sim = robot.replace(effects=eff)
    drive = make_drive(sim, "sim", seed=seed, pose=pose, tensions=tensions)
    drive.start()
    drive.activate()
    return drive


def _advance(
    drive: Drive, k0: int, k1: int, torque: Callable[[int], FloatArray],
    snapshots: dict[int, Drive] | None = None, snap_from: int = 0,
) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """Run cycles ``k0 .. k1 - 1`` of ``drive``; the orientations (k1-k0, 3, 3) after each read
    and the true tensions (k1-k0, m).  ``snapshots`` gets a copy of the drive before the read
    of every cycle from ``snap_from`` on."""
    plant = simulated_plant(drive)
    m = plant.robot.m
    R, f = np.empty((k1 - k0, 3, 3)), np.empty((k1 - k0, m))
    for k in range(k0, k1):
        if snapshots is not None and k >= snap_from:
            snapshots[k] = copy.deepcopy(drive)
        drive.read()
        s = plant.state
        R[k - k0], f[k - k0] = rpy_to_matrix(s.pose[3:]), s.tension
        drive.write(Command.uniform(AxisMode.TORQUE, torque(k)))
    return R, f


def _rotation(R: FloatArray, R_calm: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Rotation vectors (n, 3) rad (small-angle: ``vee`` of the skew part) and angles (n,) deg
    of ``R R_calm^T`` per sample."""
    D = R @ np.swapaxes(R_calm, 1, 2)
    vec = np.array([unskew(0.5 * (d - d.T)) for d in D])
    ang = np.degrees(np.arccos(np.clip((np.trace(D, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)))
    return vec, ang


def periods(name: str, value: float, dt: float) -> int:
    """``value`` (s) in control periods ``dt``; ``ValueError`` naming ``name`` unless it is
    a whole number of them and >= 0."""
    n = value / dt
    if not (math.isfinite(n) and n >= -1e-9 and abs(n - round(n)) < 1e-6):
        raise ValueError(f"{name}: a multiple of the control period {dt} s and >= 0, got {value}")
    return int(round(n))


def _holding(robot: RobotConfig) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The start pose of the circle (6,), the stack's tensions (m,) N that hold it and the
    motor torques (m,) N m that give them."""
    pose = circle(0.0).pose
    holding = Stack(controller_robot(robot), gains(robot.sample_times.control))
    tensions = holding.hold_tensions(pose)
    return pose, tensions, holding.rho * tensions


class _Problem:
    """The plant of :func:`step_transient` before the step, the calm run and the window."""

    def __init__(
        self, robot: RobotConfig, wrench: list[float], known_after: float, horizon: float, tail: float,
        start: float, seed: int, friction: dict[str, float] | None,
    ) -> None:  # fmt: skip
        dt = robot.sample_times.control
        w = check_vector("wrench", wrench, 6)
        for name, val in (("horizon", horizon), ("tail", tail), ("start", start)):
            if not (math.isfinite(val) and val >= dt):
                raise ValueError(f"{name}: must be at least one control period ({dt} s), got {val}")
        for name, val in (("known_after", known_after), ("start", start)):
            periods(name, val, dt)
        delay = known_after / dt
        pose, tensions, self.tau0 = _holding(robot)
        self.m = robot.m
        self.k_step = int(round(start / dt))  # the sample at the onset (the step acts after it)
        self.first = self.k_step + int(round(delay))
        self.H = int(round(horizon / dt))
        self.end = self.first + self.H + int(round(tail / dt))
        fr = dict(SCENARIO_FRICTION if friction is None else friction)
        # the drive just before the step, and the calm run without it
        self.pre = _drive(robot, list(w), start, pose, tensions, seed, fr)
        _advance(self.pre, 0, self.k_step, self.schedule(None))
        calm = _drive(robot, [0.0] * 6, start, pose, tensions, seed, fr)
        _advance(calm, 0, self.k_step, self.schedule(None))
        self.R_calm, _ = _advance(calm, self.k_step, self.end, self.schedule(None))

    def schedule(self, u: FloatArray | None) -> Callable[[int], FloatArray]:
        """Torques per cycle: holding, plus ``u`` (H, m) from ``first`` on (the last row held)."""

        def torque(k: int) -> FloatArray:
            j = k - self.first
            return self.tau0 if (u is None or j < 0) else self.tau0 + u[min(j, self.H - 1)]

        return torque

    def trial(
        self, u: FloatArray | None, snaps: dict[int, Drive] | None = None
    ) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Rotation vectors (n, 3) rad, angles (n,) deg and true tensions (n, m) N over the window."""
        R, f = _advance(copy.deepcopy(self.pre), self.k_step, self.end, self.schedule(u), snaps, self.first)
        vec, ang = _rotation(R, self.R_calm)
        return vec, ang, f

    def changes(self, torques: npt.ArrayLike) -> FloatArray:
        """``torques`` (H, m) N m as changes from the holding torques; ``ValueError`` if malformed."""
        t = np.array(torques, dtype=float)
        if t.shape != (self.H, self.m) or not np.all(np.isfinite(t)):
            raise ValueError(
                f"torques: ({self.H}, {self.m}) finite motor torques (N m) expected, got shape {t.shape}"
            )
        return t - self.tau0


def replay_transient(
    robot: RobotConfig, wrench: list[float], torques: npt.ArrayLike, known_after: float = KNOWN_AFTER_S,
    tail: float = 0.04, start: float = 0.2, seed: int = 0, friction: dict[str, float] | None = None,
) -> tuple[FloatArray, FloatArray]:  # fmt: skip
    """Rotation (n,) deg and true tensions (n, m) N per sample of the window when the motor
    ``torques`` (H, m) N m answer a step of ``wrench`` ``known_after`` s late (the plant,
    the window and the arguments of :func:`step_transient`; the horizon is ``H`` cycles),
    e.g. ``StepTransient.torques`` replayed with another ``friction``."""
    shape = np.shape(torques)
    if len(shape) != 2 or shape[0] < 1 or shape[1] != robot.m:
        raise ValueError(f"torques: (H, {robot.m}) motor torques (N m) expected, got shape {shape}")
    H = shape[0]
    p = _Problem(robot, wrench, known_after, H * robot.sample_times.control, tail, start, seed, friction)
    _, ang, f = p.trial(p.changes(torques))
    return ang, f


def held_rotation(
    robot: RobotConfig, wrench: list[float], window: float, start: float = 0.2, seed: int = 0,
    friction: dict[str, float] | None = None,
) -> FloatArray:  # fmt: skip
    """Rotation (deg) per sample, from the onset of a step of ``wrench`` (6,) N, N m at
    ``start`` s to ``window`` s after it, while the motor torques stay at the holding
    torques (no controller answers); the plant and the arguments of :func:`step_transient`.
    The lower bound of what any controller lets through in the time its answer needs."""
    dt = robot.sample_times.control
    if not (math.isfinite(window) and window >= dt):
        raise ValueError(f"window: must be at least one control period ({dt} s), got {window}")
    p = _Problem(robot, wrench, 0.0, dt, window, start, seed, friction)  # 1 + window / dt samples
    _, ang, _ = p.trial(None)
    return ang


def encoder_signal(
    robot: RobotConfig, wrench: list[float], window: float, start: float = 0.2, seed: int = 0,
    friction: dict[str, float] | None = None,
) -> FloatArray:  # fmt: skip
    """What the motor encoders show of a step: per sample from its onset at ``start`` s to
    ``window`` s after it, the largest difference (in encoder counts) between the readings
    of the robot under the step of ``wrench`` (6,) N, N m and those of the same robot
    without it, the motor torques held at the holding torques in both (the plant and the
    arguments of :func:`held_rotation`).  The first sample with a difference is the
    earliest any encoder-fed detector can know of the step; the first entry (the onset's
    sample) is always 0.  In rad when the robot's encoders are not quantised."""
    dt = robot.sample_times.control
    if not (math.isfinite(window) and window >= dt):
        raise ValueError(f"window: must be at least one control period ({dt} s), got {window}")
    pose, tensions, tau0 = _holding(robot)
    fr = dict(SCENARIO_FRICTION if friction is None else friction)
    pushed = _drive(robot, list(wrench), start, pose, tensions, seed, fr)
    calm = _drive(robot, [0.0] * 6, start, pose, tensions, seed, fr)
    counts_per_rev = simulated_plant(pushed).params.sensors.counts_per_rev
    count = 2.0 * math.pi / counts_per_rev if counts_per_rev > 0 else 1.0  # rad per count
    whole = counts_per_rev > 0  # quantised readings differ by whole counts
    k_step, n = int(round(start / dt)), int(round(window / dt))
    hold = Command.uniform(AxisMode.TORQUE, tau0)
    out = np.empty(n + 1)
    for k in range(k_step + n + 1):
        a, b = pushed.read(), calm.read()
        if k >= k_step:
            c = float(np.abs(a.motor_angles - b.motor_angles).max()) / count
            out[k - k_step] = round(c) if whole else c
        pushed.write(hold)
        calm.write(hold)
    return out


def step_transient(
    robot: RobotConfig,
    wrench: list[float],
    known_after: float = KNOWN_AFTER_S,
    horizon: float = 0.02,
    tail: float = 0.04,
    max_torque_step: float = 3.0,
    iterations: int = 16,
    initial_trust: float = 1.0,
    difference_step: float = 1e-3,
    start: float = 0.2,
    seed: int = 0,
    friction: dict[str, float] | None = None,
    initial: npt.ArrayLike | None = None,
    progress: Callable[[int, float, float], None] | None = None,
) -> StepTransient:
    """The torque sequence that holds off a step of ``wrench`` (6,) N, N m best; see the
    module docstring for the plant, the variables and the method.

    ``known_after`` (s, a multiple of the control period, >= 0): from the cycle whose sample
    is the step's onset, how many seconds pass before a command may answer it; ``horizon``
    and ``tail`` (s): the free torques, and how long the last of them is held while the
    peak is still counted; ``max_torque_step`` (N m): bound of every torque change;
    ``iterations``: linear programmes solved at most; ``initial_trust`` (N m): the first
    trust radius; ``difference_step`` (N m): the torque step of the forward differences
    (the plant with viscous friction only is linear to 0.3 % at 0.1 N m, measured);
    ``start`` (s): the step's onset; ``seed`` seeds the plant's noise; ``friction``: the
    plant's ``effects.friction`` (``None``: that of ``micarosi_disturbance``, stiction
    included); ``initial``: (H, m) motor torques to start from (``StepTransient.torques``
    of an earlier run; ``None``: the holding torques);
    ``progress(iteration, peak_deg, trust_Nm)`` after each programme.
    """
    if not (math.isfinite(max_torque_step) and max_torque_step > 0):
        raise ValueError(f"max_torque_step: must be > 0 N m, got {max_torque_step}")
    if iterations < 1:
        raise ValueError(f"iterations: must be >= 1, got {iterations}")
    for name, val in (("initial_trust", initial_trust), ("difference_step", difference_step)):
        if not (math.isfinite(val) and val > 0):
            raise ValueError(f"{name}: must be > 0 N m, got {val}")
    p = _Problem(robot, wrench, known_after, horizon, tail, start, seed, friction)
    H, m, tau0, first, k_step = p.H, p.m, p.tau0, p.first, p.k_step
    nw = p.end - k_step  # samples in the window: k_step .. end - 1
    f_lo, f_hi = robot.tension.min, robot.tension.max
    t_peak = np.array([mo.peak_torque for mo in robot.motor_list])

    _, ang, f = p.trial(None)
    held_ang = ang
    held_peak = float(ang.max())
    u = np.zeros((H, m)) if initial is None else p.changes(initial)
    if initial is not None:
        _, ang, f = p.trial(u)
    peak, f_best, ang_best = float(ang.max()), f, ang
    history = [peak]
    lo = np.maximum(-t_peak - tau0, -max_torque_step)
    hi = np.minimum(t_peak - tau0, max_torque_step)
    trust = min(initial_trust, max_torque_step)
    eps = difference_step
    nv = H * m
    scale = 1e3 * np.degrees(1.0)  # rows in millidegrees keep the LP well scaled
    for it in range(iterations):
        snaps: dict[int, Drive] = {}
        vec, ang, f = p.trial(u, snaps)
        G = np.zeros((nw, 3, nv))
        GF = np.zeros((nw, m, nv))
        for j in range(H):
            k = first + j
            for i in range(m):
                du = u.copy()
                du[j, i] += eps  # the cycle first + j (the last row: to the end)
                R, ff = _advance(copy.deepcopy(snaps[k]), k, p.end, p.schedule(du))
                v, _ = _rotation(R, p.R_calm[k - k_step :])
                G[k - k_step :, :, j * m + i] = (v - vec[k - k_step :]) / eps
                GF[k - k_step :, :, j * m + i] = (ff - f[k - k_step :]) / eps
        rows = G.reshape(-1, nv) * scale
        y = vec.ravel() * scale
        FR = GF.reshape(-1, nv)
        one = np.ones((rows.shape[0], 1))
        zero = np.zeros((FR.shape[0], 1))
        A = np.vstack(
            [np.hstack([rows, -one]), np.hstack([-rows, -one]), np.hstack([-FR, zero]), np.hstack([FR, zero])]
        )
        b = np.concatenate([-y, y, f.ravel() - f_lo, f_hi - f.ravel()])
        uf = u.ravel()
        lo_f, hi_f = np.tile(lo, H), np.tile(hi, H)
        bounds = [
            (max(a, x - trust) - x, min(z, x + trust) - x) for a, z, x in zip(lo_f, hi_f, uf, strict=True)
        ]
        c = np.zeros(nv + 1)
        c[-1] = 1.0
        res = linprog(c, A_ub=A, b_ub=b, bounds=[*bounds, (0.0, None)], method="highs")
        if res.x is not None:
            cand = u + res.x[:nv].reshape(H, m)
            _, ang_c, f_c = p.trial(cand)
            ok = f_c.min() >= f_lo - 1e-6 and f_c.max() <= f_hi + 1e-6
            if ok and ang_c.max() < peak:
                u, peak, f_best, ang_best = cand, float(ang_c.max()), f_c, ang_c
                history.append(peak)
                trust = min(2.0 * trust, 2.0 * max_torque_step / 3.0)
            else:
                trust *= 0.5
        else:
            trust *= 0.5
        if progress is not None:
            progress(it, peak, trust)
        if trust < 1e-4:
            break
    return StepTransient(
        torques=tau0 + u, hold_torques=tau0, start_cycle=first, window_start_cycle=k_step,
        orient_deg=peak, held_orient_deg=held_peak,
        min_tension_N=float(f_best.min()), max_tension_N=float(f_best.max()), history=history,
        angles_deg=ang_best, held_angles_deg=held_ang,
    )  # fmt: skip


#: The drivetrain friction the plan is made on: the viscous part of ``micarosi_disturbance``'s.
PLANNING_FRICTION = {"viscous": SCENARIO_FRICTION["viscous"]}


@register(
    "micarosi_step_transient",
    "best torque transient against micarosi_disturbance's steps, known 2 ms late: is 0.01 deg physical?",
    "micarosi",
)
def run(robot: RobotConfig, seed: int = 0, out: Path | None = None) -> ScenarioResult:
    """Run :func:`step_transient` for the push and the payload of ``micarosi_disturbance``
    on the plant with :data:`PLANNING_FRICTION`, and replay each plan with the full
    friction (one more evaluation, no iteration); see the module docstring."""
    metrics: dict[str, float] = {"known_after_s": KNOWN_AFTER_S}
    dt = robot.sample_times.control
    results: dict[str, StepTransient] = {}
    replays: dict[str, FloatArray] = {}
    for name, wrench in STEPS.items():
        r = step_transient(robot, wrench, seed=seed, friction=PLANNING_FRICTION, iterations=12)
        results[name] = r
        stiction, _ = replay_transient(robot, wrench, r.torques, seed=seed)
        replays[name] = stiction
        metrics[f"{name}_orient_deg"] = r.orient_deg
        metrics[f"{name}_held_orient_deg"] = r.held_orient_deg
        metrics[f"{name}_orient_with_stiction_deg"] = float(stiction.max())
        metrics[f"{name}_min_tension_N"] = r.min_tension_N
        metrics[f"{name}_max_tension_N"] = r.max_tension_N
        metrics[f"{name}_max_torque_step_Nm"] = float(np.abs(r.torques - r.hold_torques).max())
        seen = encoder_signal(robot, wrench, 0.003, seed=seed)  # the scenario's full friction
        for ms in (1, 2, 3):
            metrics[f"{name}_encoder_counts_{ms}ms"] = float(seen[int(round(ms * 1e-3 / dt))])
    f_lo, f_hi = robot.tension.min - 1e-6, robot.tension.max + 1e-6
    passed = all(
        r.orient_deg <= 0.01 and r.min_tension_N >= f_lo and r.max_tension_N <= f_hi for r in results.values()
    )
    figures = [] if out is None else [str(_plot(results, replays, robot.sample_times.control, Path(out)))]
    return ScenarioResult(
        name="micarosi_step_transient", robot=robot.name, seed=seed, metrics=metrics, figures=figures,
        passed=passed,
        notes="passes when a torque sequence holds both steps within 0.01 deg (viscous friction), "
        "tensions inside the limits",
    )  # fmt: skip


def _plot(results: dict[str, StepTransient], replays: dict[str, FloatArray], dt: float, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(results), figsize=(11, 6), sharex=True, squeeze=False)
    for col, (name, r) in enumerate(results.items()):
        t_ms = np.arange(r.angles_deg.size) * dt * 1e3
        ax = axes[0, col]
        ax.semilogy(t_ms, np.maximum(r.held_angles_deg, 1e-6), label="torques held")
        ax.semilogy(t_ms, np.maximum(replays[name], 1e-6), label="planned torques, stiction on")
        ax.semilogy(t_ms, np.maximum(r.angles_deg, 1e-6), label="planned torques (viscous friction)")
        ax.axhline(0.01, color="r", ls="--", lw=1, label="0.01 deg")
        w = ", ".join(f"{v:g}" for v in STEPS[name])
        ax.set_title(f"{name}: step [{w}] N, N m; known after {KNOWN_AFTER_S * 1e3:.0f} ms", fontsize=9)
        ax.set_ylabel("rotation [deg]")
        ax.legend(fontsize=7)
        k0 = r.start_cycle - r.window_start_cycle
        steps = r.torques - r.hold_torques
        steps = np.vstack([steps, steps[-1:]])  # the last row held to the end of the window
        t_u = np.r_[k0 + np.arange(steps.shape[0] - 1), r.angles_deg.size - 1] * dt * 1e3
        axes[1, col].step(t_u, steps, where="post", lw=0.8)
        axes[1, col].set_ylabel("planned torque change [N m]")
        axes[1, col].set_xlabel("time after the step [ms]")
    fig.suptitle("MiCaRoSi: the best torque transient against micarosi_disturbance's steps")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "micarosi_step_transient.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
