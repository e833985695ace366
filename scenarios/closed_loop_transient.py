"""Scenario ``micarosi_closed_loop_transient``: the step answered in the loop, stiction on.

:mod:`scenarios.step_transient` plans a torque transient that holds a step of
``micarosi_disturbance`` within 0.01 deg, open loop from the holding torques and on the
viscous friction only; replayed with the stiction on, the same torques let 0.068 and
0.11 deg through.  This scenario asks the question for the loop the robot actually
runs: the scenario's stack tracking the circle (4.33) on the simulated robot with its
full drivetrain friction (stiction and Stribeck curve, which the stack is not told),
told the step ``known_after`` s after its onset (from then on
``Stack.update(external_wrench=...)``), plus a torque transient ``u`` (H, m) N m added
to the stack's motor torques over the ``H = horizon / T_c`` cycles from that one.
What is the smallest rotation such a transient leaves, the stack's feedback acting on
it all the while?

**Method: Gauss-Newton on the closed loop.**  At an iterate ``u`` the loop (drive and
stack, copied from a snapshot at the first cycle that knows the step) runs over the
``window`` after it; the residual stacks the platform's roll-pitch-yaw (rad; zero is
the reference) and, weighted by 0.02 rad/m, its position error; its sensitivities to
every ``u[j, i]`` are forward differences of runs restarted from the same snapshot
(``m H`` runs).  The step solves the damped least-squares problem (``damping`` on
``|du|^2``), and is tried whole, halved and quartered, clipped to
``+-max_torque_step``; a candidate is accepted when its peak angle over the window is
smaller and the true tensions stay inside the robot file's limits.  The iteration ends
after ``iterations`` steps or the first that finds no better candidate.  Every figure is
measured on the loop, not predicted.  The path is sensitive to rounding (the plant is
not smooth in the torques, and the damping small): the same iteration with the
sensitivity matrix stored transposed, which changes only the last bits of ``G^T G``,
stalled at 0.0121 and 0.0227 deg after 6 and 5 steps (measured with the plant's earlier
handling of drum reversals, :func:`cdpr.plant._reversed_speed`).  The figures below are
thus transients that exist, found by a local method, not an optimum.

**Findings** (``cdpr scenario run micarosi_closed_loop_transient --json``, 150 s here with
two worker processes, 20 closed-loop iterations of 160 runs): told 2 ms
late, the stack alone lets the push through by 0.079 deg and the payload by 0.086 deg
over the second after the onset (steps at 8 s on the circle); with the transient found,
0.0068 and 0.0076 deg, the largest added torque 0.95 and 1.5 N m, tensions 20--140 N.
So the criterion of ``micarosi_disturbance`` is met at both steps, in the loop and
with the stiction, by a controller that knows the step 2 ms late (what the encoders
allow, :func:`scenarios.step_transient.encoder_signal`) and plans the drums' torques
over 20 ms.  The plan takes minutes here: what is left for a real-time controller is to
estimate the step from the encoders and to have the transient ready (precomputed per
pose, or a model-predictive controller on the drum and cable model).
"""

from __future__ import annotations

import copy
import math
import multiprocessing
import os
import pickle
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cdpr.arguments import check_vector
from cdpr.config import RobotConfig
from cdpr.signals import AxisMode, Command
from cdpr.types import FloatArray
from controllers.stack import Stack
from drivers.base import Drive
from drivers.factory import simulated_plant
from scenarios.micarosi_disturbance import _angle_deg, circle, circle_loop
from scenarios.runner import ScenarioResult, register
from scenarios.step_transient import KNOWN_AFTER_S, STEPS, periods

#: Weight of the position error against the rotation in the residual, rad/m (1 mm counts
#: as 0.0011 deg).
POSITION_WEIGHT = 0.02


@dataclass(frozen=True)
class ClosedLoopTransient:
    """Result of :func:`closed_loop_transient`.

    Attributes
    ----------
    torques : (H, m) motor torques (N m) added to the stack's from the first cycle that
        knows the step
    orient_deg : peak rotation (deg) over ``check`` s from that cycle, with ``torques``
    told_orient_deg : the same with the stack told the step and no transient
    window_orient_deg : peak rotation over the optimisation window, with ``torques``
    max_pos_error_m : largest position error over ``check`` s, with ``torques``
    min_tension_N, max_tension_N : true cable tensions over ``check`` s, with ``torques``
    history : the window's peak (deg) after each accepted iterate, the start's first
    """

    torques: FloatArray
    orient_deg: float
    told_orient_deg: float
    window_orient_deg: float
    max_pos_error_m: float
    min_tension_N: float
    max_tension_N: float
    history: list[float] = field(default_factory=list)


@dataclass(frozen=True)
class _Run:
    rpy: FloatArray  # (n, 3) rad
    pos: FloatArray  # (n, 3) m, true position minus the reference
    f_min: float
    f_max: float

    @property
    def residual(self) -> FloatArray:
        return np.concatenate([self.rpy.ravel(), POSITION_WEIGHT * self.pos.ravel()])

    @property
    def peak_deg(self) -> float:
        return float(_angle_deg(self.rpy).max())


class _Loop:
    """The stack and the drive at the first cycle that knows the step, and runs from there."""

    def __init__(
        self, robot: RobotConfig, wrench: FloatArray, known_after: float, onset: float, check: float,
        seed: int, told: FloatArray | None = None,
    ) -> None:  # fmt: skip
        """The plant feels ``wrench`` from the onset's sample; the stack is told ``told``
        (``wrench`` when None) from the first cycle that knows the step."""
        dt = robot.sample_times.control
        self.dt, self.wrench = dt, wrench
        self.told = wrench if told is None else told
        ev = {"events": [{"start": onset, "end": onset + check + 1.0, "wrench": wrench.tolist()}]}
        drive, stack = circle_loop(robot, ev, seed)
        self.k0 = int(round(onset / dt)) + int(round(known_after / dt))
        for k in range(self.k0):  # the circle, the step acting from the onset's sample on
            drive.write(stack.update(drive.read(), circle(k * dt)).command)
        self.snapshot: tuple[Drive, Stack] = (drive, stack)

    def run(self, u: FloatArray | None, n: int) -> _Run:
        """``n`` cycles from the snapshot, the stack told the step, ``u`` (H, m) added."""
        drive, stack = copy.deepcopy(self.snapshot)
        plant = simulated_plant(drive)
        rpy, pos = np.empty((n, 3)), np.empty((n, 3))
        f_min, f_max = math.inf, -math.inf
        for j in range(n):
            k = self.k0 + j
            o = stack.update(drive.read(), circle(k * self.dt), self.told)
            tau = np.asarray(o.command.setpoints, dtype=float)
            if u is not None and j < u.shape[0]:
                tau = tau + u[j]
            drive.write(Command.uniform(AxisMode.TORQUE, tau))
            s = plant.state
            rpy[j], pos[j] = s.pose[3:], s.pose[:3] - circle((k + 1) * self.dt).pose[:3]
            f_min, f_max = min(f_min, float(s.tension.min())), max(f_max, float(s.tension.max()))
        return _Run(rpy, pos, f_min, f_max)


_WORKER_LOOP: _Loop | None = None  # a pool worker's copy of the loop (see _init_worker)


def _init_worker(blob: bytes) -> None:
    global _WORKER_LOOP
    _WORKER_LOOP = pickle.loads(blob)


def _worker_residual(task: tuple[FloatArray, int]) -> FloatArray:
    """The residual of one run in a pool worker: ``task`` is ``(u, n)``."""
    assert _WORKER_LOOP is not None, "the worker was not initialised with the loop"
    u, n = task
    return _WORKER_LOOP.run(u, n).residual


def default_workers() -> int:
    """Worker processes for the sensitivities: the CPUs this process may use, at most 4."""
    return max(1, min(4, len(os.sched_getaffinity(0))))


def closed_loop_transient(
    robot: RobotConfig,
    wrench: list[float],
    known_after: float = KNOWN_AFTER_S,
    horizon: float = 0.02,
    window: float = 0.08,
    check: float = 1.0,
    onset: float = 8.0,
    iterations: int = 14,
    damping: float = 1e-8,
    difference_step: float = 1e-3,
    max_torque_step: float = 3.0,
    seed: int = 0,
    workers: int = 1,
    progress: Callable[[int, float], None] | None = None,
    estimate: list[float] | None = None,
) -> ClosedLoopTransient:
    """The torque transient that, added to the stack's torques, holds off a step of
    ``wrench`` (6,) N, N m best; see the module docstring for the loop and the method.

    ``estimate`` (6,) N, N m: what the controller believes the step to be (a detector's
    estimate, e.g. :func:`scenarios.step_detection.step_detection`'s).  When given, the
    stack is told ``estimate`` instead of ``wrench``, and the transient is planned on a
    loop whose plant feels ``estimate`` (the controller's belief; its friction and state
    are still the true ones), then measured on the loop whose plant feels ``wrench``:
    ``orient_deg``, ``told_orient_deg``, ``max_pos_error_m`` and the tensions are the
    true loop's, ``window_orient_deg`` and ``history`` the belief's.

    ``known_after`` (s, a multiple of the control period, >= 0): from the onset's sample
    to the first cycle told the step; ``horizon`` (s): the transient's length;
    ``window`` (s, >= ``horizon``): the span the optimisation looks at; ``check`` (s, >=
    ``window``): the span the reported peaks are taken over; ``onset`` (s, >= 5, after the
    initial convergence as in ``micarosi_disturbance``'s metrics): when the step comes on
    the circle; ``damping``: weight of ``|du|^2`` in each step (> 0);
    ``difference_step`` (N m) of the forward differences; ``max_torque_step`` (N m): bound
    of every added torque; ``workers``: processes that run the ``m H`` sensitivity runs
    of a step (each gets a pickled copy of the loop once; the same figures as one
    process, to the bit); ``progress(iteration, window_peak_deg)`` after each step.
    """
    dt = robot.sample_times.control
    w = check_vector("wrench", wrench, 6)
    w_hat = None if estimate is None else check_vector("estimate", estimate, 6)
    periods("known_after", known_after, dt)
    for name, val, least in (("horizon", horizon, dt), ("window", window, horizon), ("check", check, window),
                             ("onset", onset, 5.0)):  # fmt: skip
        if not (math.isfinite(val) and val >= least):
            raise ValueError(f"{name}: must be at least {least} s, got {val}")
    if iterations < 1:
        raise ValueError(f"iterations: must be >= 1, got {iterations}")
    for name, val in (("difference_step", difference_step), ("max_torque_step", max_torque_step)):
        if not (math.isfinite(val) and val > 0):
            raise ValueError(f"{name}: must be > 0 N m, got {val}")
    if workers < 1:
        raise ValueError(f"workers: must be >= 1, got {workers}")
    if not (math.isfinite(damping) and damping > 0):
        raise ValueError(f"damping: must be finite and > 0 (it keeps each step regular), got {damping}")
    loop = _Loop(robot, w, known_after, onset, check, seed, told=w_hat)
    belief = loop if w_hat is None else _Loop(robot, w_hat, known_after, onset, check, seed)
    m, H, nw = robot.m, int(round(horizon / dt)), int(round(window / dt))
    # spawned, not forked: the caller may have threads (a test runner, a service)
    pool = (
        multiprocessing.get_context("spawn").Pool(workers, _init_worker, (pickle.dumps(belief),))
        if workers > 1
        else None
    )
    try:
        u, best, history = _optimise(belief, robot, m, H, nw, iterations, damping, difference_step,
                                     max_torque_step, pool, progress)  # fmt: skip
    finally:
        if pool is not None:
            pool.terminate()
            pool.join()
    n_check = int(round(check / dt))
    told, final = loop.run(None, n_check), loop.run(u, n_check)
    return ClosedLoopTransient(
        torques=u, orient_deg=final.peak_deg, told_orient_deg=told.peak_deg, window_orient_deg=best,
        max_pos_error_m=float(np.linalg.norm(final.pos, axis=1).max()),
        min_tension_N=final.f_min, max_tension_N=final.f_max, history=history,
    )  # fmt: skip


def _optimise(
    loop: _Loop, robot: RobotConfig, m: int, H: int, nw: int, iterations: int, damping: float,
    difference_step: float, max_torque_step: float,
    pool: multiprocessing.pool.Pool | None, progress: Callable[[int, float], None] | None,
) -> tuple[FloatArray, float, list[float]]:  # fmt: skip
    """The Gauss-Newton iteration of :func:`closed_loop_transient` on ``loop``: the
    transient (H, m) N m, its peak over the window (deg) and the accepted peaks."""
    f_lo, f_hi = robot.tension.min - 1e-6, robot.tension.max + 1e-6
    u = np.zeros((H, m))
    cur = loop.run(u, nw)
    best = cur.peak_deg
    history = [best]
    for it in range(iterations):
        y = cur.residual
        tasks = []
        for j in range(H):
            for i in range(m):
                du = u.copy()
                du[j, i] += difference_step
                tasks.append((du, nw))
        if pool is None:
            residuals = [loop.run(du, n).residual for du, n in tasks]
        else:
            residuals = pool.map(_worker_residual, tasks)
        # column j m + i: u[j, i]; C order as filled column by column: G^T G's rounding, and
        # with it the path of the iteration, depends on the layout (see the module docstring)
        G = np.ascontiguousarray((np.array(residuals).T - y[:, None]) / difference_step)
        step = -np.linalg.solve(G.T @ G + damping * np.eye(H * m), G.T @ y).reshape(H, m)
        accepted = False
        for scale in (1.0, 0.5, 0.25):
            cand = np.clip(u + scale * step, -max_torque_step, max_torque_step)
            r = loop.run(cand, nw)
            if r.peak_deg < best and r.f_min >= f_lo and r.f_max <= f_hi:
                u, cur, best, accepted = cand, r, r.peak_deg, True
                history.append(best)
                break
        if progress is not None:
            progress(it, best)
        if not accepted:
            break
    return u, best, history


@register(
    "micarosi_closed_loop_transient",
    "the stack told micarosi_disturbance's steps 2 ms late, plus a planned torque transient, stiction on",
    "micarosi",
)
def run(robot: RobotConfig, seed: int = 0, out: Path | None = None) -> ScenarioResult:
    """Run :func:`closed_loop_transient` for the push and the payload; see the module
    docstring (a few minutes: each iteration is ``m H`` = 160 closed-loop runs; progress
    on stderr).  ``out`` is not used (no figure)."""
    metrics: dict[str, float] = {"known_after_s": KNOWN_AFTER_S}
    results: dict[str, ClosedLoopTransient] = {}
    for name, wrench in STEPS.items():

        def say(it: int, peak: float, name: str = name) -> None:  # minutes of work: progress on stderr
            print(f"  {name}: iteration {it + 1}, {peak:.4f} deg in the window", file=sys.stderr, flush=True)

        r = closed_loop_transient(robot, wrench, seed=seed, workers=default_workers(), progress=say)
        results[name] = r
        metrics[f"{name}_orient_deg"] = r.orient_deg
        metrics[f"{name}_told_orient_deg"] = r.told_orient_deg
        metrics[f"{name}_window_orient_deg"] = r.window_orient_deg
        metrics[f"{name}_max_pos_error_m"] = r.max_pos_error_m
        metrics[f"{name}_min_tension_N"] = r.min_tension_N
        metrics[f"{name}_max_tension_N"] = r.max_tension_N
        metrics[f"{name}_max_torque_step_Nm"] = float(np.abs(r.torques).max())
        metrics[f"{name}_iterations"] = float(len(r.history) - 1)
    f_lo, f_hi = robot.tension.min - 1e-6, robot.tension.max + 1e-6
    passed = all(
        r.orient_deg <= 0.01 and r.min_tension_N >= f_lo and r.max_tension_N <= f_hi for r in results.values()
    )
    return ScenarioResult(
        name="micarosi_closed_loop_transient", robot=robot.name, seed=seed, metrics=metrics, figures=[],
        passed=passed,
        notes="passes when the stack plus a torque transient holds both steps within 0.01 deg over 1 s "
        "(full friction), tensions inside the limits",
    )  # fmt: skip
