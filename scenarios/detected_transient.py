"""Scenario ``micarosi_detected_transient``: the step found in the encoders, then answered.

``micarosi_closed_loop_transient`` holds both steps of ``micarosi_disturbance`` within
0.01 deg when the stack is told the *true* wrench 2 ms after the onset and adds a
planned torque transient; ``micarosi_step_detection`` estimates the wrench from the
drum encoders 2 ms after the onset, to 14--16 N.  This scenario joins the two and asks
what the controller gets when it acts on the estimate instead of the truth.

**The chain.**  For each step: :func:`scenarios.step_detection.step_detection` (the
exact-state predictor with the identified friction) estimates the wrench from the
residuals ``known_after`` s after the onset, in one of two readings: ``full``, the
least-squares wrench ``S_j^+ r_j``, or ``force``, the force alone with the torque taken
as zero (``S_j[:, :3]^+ r_j``; both steps are forces through the platform origin).  From
that cycle on the stack is told the estimate (held constant), and
:func:`scenarios.closed_loop_transient.closed_loop_transient` plans the transient on
the loop whose plant feels the estimate (the controller's belief), then runs the plan
on the true plant.  ``told`` is the true loop told the estimate without a transient.
The reference figures (peak over 1 s from the onset at 8 s): the stack told nothing
lets the push through by 0.24 deg and the payload by 0.22 deg (``_Loop`` told zero;
measured with the plant's earlier handling of drum reversals); told the true wrench 2 ms
late, 0.079 and 0.086 deg; plus the transient, 0.0068 and 0.0076 deg (``cdpr scenario
run micarosi_closed_loop_transient``).

**The refining detector** (:func:`refined_telling`).  Held, the 2 ms estimate's 14--16 N
error stays.  Instead, every cycle from then on the detector takes a Gauss-Newton step on
the force that best explains *all* the readings since the onset (the exact-state
predictor fed the commands actually sent, linearised about the last estimate) and the
stack is told the new estimate.  The linearisation point matters: about zero, as
:mod:`scenarios.step_detection` reads the first samples, the stack's own reaction to the
estimates (tensions for a push that the no-step hypothesis does not have) moves the drums
far from the no-step run, and the estimate fell from 100 N at 3 ms to 58 N at 4 ms
(measured with the plant's earlier handling of drum reversals).  The transient follows
the estimate through :class:`BasisTransient`: plans made beforehand for one force per axis
(:data:`BASIS_FORCES`), scaled by each cycle's estimate.

**Findings** (``cdpr scenario run micarosi_detected_transient --json``, 95--150 s here with
two worker processes; peak over 1 s from the onset at 8 s):

=========  ===============  ==============  ==========  ===========
step       estimate         force error     told        plus plan
=========  ===============  ==============  ==========  ===========
push       2 ms, full       15 N, 2.3 N m   0.362 deg   0.403 deg
push       2 ms, force      15 N            0.125 deg   0.075 deg
push       refined          4.2 / 0.6 N     0.083 deg   0.012 deg
payload    2 ms, full       16 N, 2.5 N m   0.405 deg   0.537 deg
payload    2 ms, force      14 N            0.095 deg   0.066 deg
payload    refined          5.9 / 1.6 N     0.087 deg   0.013 deg
=========  ===============  ==============  ==========  ===========

(refined: the error 3 / 5 ms after the onset, 0.04--0.2 N from 10 ms; "plus plan" for
the 2 ms estimates is a plan made on the estimate, for the refined one the basis.)

* the full reading's torque, which the steps do not have, makes it worse than telling
  the stack nothing (0.24 and 0.22 deg): told 2.3--2.5 N m, the stack turns the platform;
* the force reading told is nearly as good as the true wrench told (0.125 and 0.095
  against 0.079 and 0.086 deg), but a transient planned on it does not survive its
  error: it holds the belief within 0.0055 / 0.0073 deg, the true plant at 0.075 / 0.066;
* refined every cycle the estimate is within 4.2 N of the push and 5.9 N of the payload
  3 ms after the onset and the told figures are the truth's (0.083 / 0.087 deg); with the
  basis the steps stay within 0.012 / 0.013 deg, against 0.0068 / 0.0076 for the basis
  told the true wrench.  What is left is the first milliseconds' estimate, fed through
  the basis: its cross-axis errors call up the y plan for a force that is not there; with
  no y plan the same chain held 0.013 / 0.029 deg, and dropping components under 20 N
  0.021 / 0.028 deg (both measured, not in this module, with the plant's earlier
  handling of drum reversals, when the refined chain held 0.022 / 0.043 deg).  A basis
  weighted by the estimate's confidence, or an estimator of the state as well (this one
  is handed it), is the next step;
* superposition holds only roughly (see :class:`BasisTransient`), and the basis is
  planned at this pose: a real-time controller needs it per pose (or a model-predictive
  controller on the drum and cable model).

Metrics per step (``push``, ``payload``) and 2 ms reading (``full``, ``force``):
``<step>_<reading>_orient_deg`` (peak roll/pitch/yaw error over 1 s, the plan on the
true plant), ``..._told_orient_deg`` (the estimate told, no transient),
``..._window_orient_deg`` (the plan's peak on the belief), ``..._max_pos_error_m``,
``..._min_tension_N`` / ``..._max_tension_N`` (true loop, with the plan),
``..._force_error_N`` (``|w_hat[:3] - w[:3]|``), ``..._torque_Nm`` (``|w_hat[3:]|``; the
steps have none); of the refining detector: ``<step>_refined_told_orient_deg``,
``<step>_refined_orient_deg`` (with the basis), ``<step>_exact_basis_orient_deg`` (the
basis on the true wrench), ``<step>_refined_force_error_{2,3,5,10,20}ms_N`` and the
tensions; ``basis_{x,y,z}_max_torque_Nm``.  ``passed``: with the refining detector and
the basis both steps stay within the 0.01 deg of ``micarosi_disturbance``, tensions
inside the limits.
"""

from __future__ import annotations

import copy
import math
import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from cdpr.arguments import check_vector
from cdpr.config import RobotConfig
from cdpr.signals import AxisMode, Command
from cdpr.types import FloatArray
from drivers.base import Drive
from drivers.factory import simulated_plant
from scenarios.closed_loop_transient import ClosedLoopTransient, closed_loop_transient, default_workers
from scenarios.micarosi_disturbance import _angle_deg, circle, circle_loop
from scenarios.runner import ScenarioResult, register
from scenarios.step_detection import _counts, _maps, _predict, per_count_of, step_detection
from scenarios.step_transient import KNOWN_AFTER_S, STEPS, periods

Reading = Literal["full", "force"]
READINGS: tuple[Reading, ...] = ("full", "force")


def _detector_periods(known_after: float, dt: float) -> int:
    """``known_after`` (s) in control periods ``dt``: a multiple, at least one (the step
    shows in the readings from the first sample after its onset)."""
    j = periods("known_after", known_after, dt)
    if j < 1:
        raise ValueError(f"known_after: a detector needs at least one sample after the onset ({dt} s), got 0")
    return j


@dataclass(frozen=True)
class DetectedTransient:
    """Result of :func:`detected_transient`.

    Attributes
    ----------
    wrench : (6,) N, N m, the true step
    estimate : (6,) N, N m, the detector's estimate ``known_after`` s after the onset
    reading : ``"full"`` or ``"force"`` (torque taken as zero)
    transient : the plan on the estimate, measured on the true plant
    """

    wrench: FloatArray
    estimate: FloatArray
    reading: Reading
    transient: ClosedLoopTransient

    @property
    def force_error_N(self) -> float:
        """N: ``|w_hat[:3] - w[:3]|``."""
        return float(np.linalg.norm(self.estimate[:3] - self.wrench[:3]))


def detected_transient(
    robot: RobotConfig,
    wrench: list[float],
    reading: Reading = "force",
    known_after: float = KNOWN_AFTER_S,
    onset: float = 8.0,
    seed: int = 0,
    workers: int = 1,
    progress: Callable[[int, float], None] | None = None,
    **transient: Any,
) -> DetectedTransient:
    """Estimate the step ``wrench`` (6,) N, N m coming on at ``onset`` s from the encoder
    residuals ``known_after`` s later (``reading``), tell the stack the estimate from
    then on and plan a transient on it (``transient``: ``horizon``, ``window``, ``check``,
    ``iterations`` ... of :func:`closed_loop_transient`); see the module docstring."""
    w = check_vector("wrench", wrench, 6)
    if reading not in READINGS:
        raise ValueError(f"reading: must be one of {READINGS}, got {reading!r}")
    dt = robot.sample_times.control
    j = _detector_periods(known_after, dt)
    # the floor is not needed: its shortest window, at its earliest start
    det = step_detection(
        robot, {"step": w.tolist()}, onset=onset, floor_from=5.0, window=2 * known_after, horizon=known_after,
        seed=seed,
    )  # fmt: skip
    est = (det.force_estimates if reading == "force" else det.estimates)["step"][j - 1].copy()
    r = closed_loop_transient(
        robot, w.tolist(), known_after=known_after, onset=onset, seed=seed, workers=workers,
        progress=progress, estimate=est.tolist(), **transient,
    )  # fmt: skip
    return DetectedTransient(w, est, reading, r)


@dataclass(frozen=True)
class RefinedTelling:
    """Result of :func:`refined_telling`.

    Attributes
    ----------
    wrench : (6,) N, N m, the true step
    estimates : (n, 6) N, N m, the estimate told at each cycle from the first that knows
        the step (torque zero; the last held after ``refine_for``)
    orient_deg : peak rotation (deg) over ``check`` s from that cycle
    exact_orient_deg : the same with the stack told the true wrench from that cycle
    min_tension_N, max_tension_N : true cable tensions over ``check`` s
    orient_trace_deg, exact_trace_deg : (n_check,) deg, the rotation at each cycle of the
        two runs from that cycle
    """

    wrench: FloatArray
    estimates: FloatArray
    orient_deg: float
    exact_orient_deg: float
    min_tension_N: float
    max_tension_N: float
    orient_trace_deg: FloatArray
    exact_trace_deg: FloatArray

    def force_error_N(self) -> FloatArray:
        """(n,) N: ``|w_hat[:3] - w[:3]|`` of each told estimate."""
        return np.asarray(np.linalg.norm(self.estimates[:, :3] - self.wrench[:3], axis=1))


#: Gauss-Newton steps per cycle of the refining detector.
GN_STEPS = 1


def _gauss_newton(
    snapshot: Drive, commands: list[Command], seen: FloatArray, start: FloatArray, per_count: float,
    steps: int,
) -> FloatArray:  # fmt: skip
    """The force-only wrench (6,) that best explains the readings ``seen`` (j, m) counts
    since the onset (``snapshot``, the drive at the onset's sample, fed ``commands``):
    ``steps`` Gauss-Newton steps from ``start``, each linearised about its iterate (the
    predictor's response to a force is not linear: the drums' Coulomb friction turns with
    their speed, and the stack's reaction to an estimate moves them far from the
    no-step run)."""
    est = start.copy()
    for _ in range(steps):
        base = _predict(snapshot, commands, est, per_count)
        S = _maps(snapshot, commands, base, per_count, about=est, columns=3).reshape(-1, 3)
        est[:3] += np.linalg.lstsq(S, (seen - base).ravel(), rcond=None)[0]
    return est


def refined_telling(
    robot: RobotConfig,
    wrench: list[float],
    known_after: float = KNOWN_AFTER_S,
    refine_for: float = 0.02,
    onset: float = 8.0,
    check: float = 1.0,
    seed: int = 0,
    transient: Callable[[int, FloatArray], FloatArray] | None = None,
) -> RefinedTelling:
    """The stack told, every cycle, the detector's latest force-only estimate of the step
    ``wrench`` (6,) N, N m that comes on at ``onset`` s: from ``known_after`` s after the
    onset to ``known_after + refine_for`` s, :data:`GN_STEPS` Gauss-Newton steps from the
    last estimate on the force that best explains *all* readings since the onset (the
    exact-state predictor of :mod:`scenarios.step_detection`, fed the commands actually
    sent, the stack's reaction to the estimates included), then held.  ``transient(j,
    estimate)`` (m,) N m, when given, is added to the stack's motor torques ``j`` cycles
    after the first told one (a :class:`BasisTransient`, say).  Measured over ``check`` s
    on the true plant, beside the same loop told the true wrench from the same cycle."""
    w = check_vector("wrench", wrench, 6)
    dt = robot.sample_times.control
    j0 = _detector_periods(known_after, dt)
    j1 = j0 + periods("refine_for", refine_for, dt)
    n = periods("check", check, dt)
    if n < 1:
        raise ValueError(f"check: must be at least one control period ({dt} s), got {check}")
    if not (math.isfinite(onset) and onset >= 5.0):
        raise ValueError(f"onset: must be after the initial convergence (5 s), got {onset}")
    k0 = int(round(onset / dt))
    ev = {"events": [{"start": onset, "end": onset + known_after + check + 1.0, "wrench": w.tolist()}]}
    drive, stack = circle_loop(robot, ev, seed)
    for k in range(k0):  # the circle to the onset's sample (the step acts from it on)
        drive.write(stack.update(drive.read(), circle(k * dt)).command)
    per_count = per_count_of(drive)
    at_onset = copy.deepcopy(drive), copy.deepcopy(stack)
    told: list[FloatArray] = []
    traces: list[FloatArray] = []
    bounds: list[tuple[float, float]] = []
    for exact in (False, True):
        d, st = copy.deepcopy(at_onset)
        plant = simulated_plant(d)
        cmds: list[Command] = []
        seen: list[FloatArray] = []
        est = np.zeros(6)
        trace, f_min, f_max = np.empty(n), math.inf, -math.inf
        for j in range(j0 + n):
            meas = d.read()
            if j >= 1:
                seen.append(_counts(meas.motor_angles, per_count))
            if j0 <= j <= j1:
                if exact:
                    est = w
                else:
                    est = _gauss_newton(at_onset[0], cmds, np.asarray(seen), est, per_count, GN_STEPS)
                    told.append(est)
            cmd = st.update(meas, circle((k0 + j) * dt), est if j >= j0 else None).command
            if transient is not None and j >= j0:
                tau = np.asarray(cmd.setpoints, dtype=float) + transient(j - j0, est)
                cmd = Command.uniform(AxisMode.TORQUE, tau)
            cmds.append(cmd)
            d.write(cmd)
            if j >= j0:
                s = plant.state
                trace[j - j0] = float(_angle_deg(s.pose[3:].reshape(1, 3))[0])
                f_min, f_max = min(f_min, float(s.tension.min())), max(f_max, float(s.tension.max()))
        traces.append(trace)
        bounds.append((f_min, f_max))
    return RefinedTelling(w, np.asarray(told), float(traces[0].max()), float(traces[1].max()), *bounds[0],
                          traces[0], traces[1])  # fmt: skip


#: The basis of :class:`BasisTransient` the scenario plans: one force per axis (N, world
#: frame), the push's and the payload's sizes along their axes; 50 N along y (100 N there
#: slackens a cable within 20 ms of the onset, told or not, so no plan keeps the limits).
BASIS_FORCES: dict[str, list[float]] = {
    "x": [-100.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    "y": [0.0, -50.0, 0.0, 0.0, 0.0, 0.0],
    "z": [0.0, 0.0, -50.0, 0.0, 0.0, 0.0],
}


@dataclass(frozen=True)
class BasisTransient:
    """A transient for any force, from plans made beforehand for one force per axis:
    ``u_j(w_hat) = sum_i (w_hat_i / f_i) u_i[j]`` (m,) N m, ``u_i`` (H, m) the plan of
    :func:`closed_loop_transient` for the force ``f_i`` along axis ``i`` at this pose.
    Superposition is an approximation (the drums' friction is not linear): the x plan
    for -100 N scaled to -80 / -120 / +100 N held those pushes, told exactly, within
    0.0076 / 0.014 / 0.016 deg (0.061 / 0.092 / 0.075 deg told without it; measured with
    the plant's earlier handling of drum reversals).
    Called each cycle with the latest estimate, the transient follows it as it refines."""

    forces: FloatArray  # (3,) N, the planned force along x, y and z
    torques: FloatArray  # (3, H, m) N m, their plans

    @classmethod
    def plan(
        cls, robot: RobotConfig, forces: Mapping[str, list[float]] = BASIS_FORCES, seed: int = 0,
        workers: int = 1, progress: Callable[[str, int, float], None] | None = None, **transient: Any,
    ) -> BasisTransient:  # fmt: skip
        """Plan the basis with :func:`closed_loop_transient` (``transient``: its settings)."""
        ws = [check_vector(f"forces[{axis!r}]", forces[axis], 6) for axis in "xyz"]
        for i, (axis, w) in enumerate(zip("xyz", ws, strict=True)):  # all checked before any plan
            if w[i] == 0.0 or np.any(np.delete(w, i) != 0.0):
                raise ValueError(f"forces[{axis!r}]: need a force along {axis} alone, got {w.tolist()}")
        u = []
        for axis, w in zip("xyz", ws, strict=True):
            say = None if progress is None else (lambda it, peak, axis=axis: progress(axis, it, peak))
            plan = closed_loop_transient(
                robot, w.tolist(), seed=seed, workers=workers, progress=say, **transient
            )
            u.append(plan.torques)
        f = np.array([w[i] for i, w in enumerate(ws)])
        return cls(f, np.stack(u))

    def __call__(self, j: int, estimate: FloatArray) -> FloatArray:
        """(m,) N m: the transient's torques ``j`` cycles after its start for ``estimate`` (6,)."""
        if j >= self.torques.shape[1]:
            return np.zeros(self.torques.shape[2])
        return np.asarray((estimate[:3] / self.forces) @ self.torques[:, j])


@register(
    "micarosi_detected_transient",
    "micarosi_disturbance's steps estimated from the encoders 2 ms late, told, plus a planned transient",
    "micarosi",
)
def run(robot: RobotConfig, seed: int = 0, out: Path | None = None) -> ScenarioResult:
    """Run :func:`detected_transient` for the push and the payload in both readings, plan
    the basis and run :func:`refined_telling` with it; see the module docstring (minutes:
    seven plans of :func:`closed_loop_transient`; progress on stderr); with ``out``, the
    figure ``micarosi_detected_transient.png`` of the refined estimates and rotations."""
    metrics: dict[str, float] = {"known_after_s": KNOWN_AFTER_S}
    results: dict[tuple[str, str], DetectedTransient] = {}
    for name, wrench in STEPS.items():
        for reading in READINGS:
            tag = f"{name}_{reading}"

            def say(it: int, peak: float, tag: str = tag) -> None:  # minutes of work: progress on stderr
                print(f"  {tag}: iteration {it + 1}, {peak:.4f} deg in the window", file=sys.stderr,
                      flush=True)  # fmt: skip

            d = detected_transient(robot, wrench, reading, seed=seed, workers=default_workers(), progress=say)
            results[name, reading] = d
            r = d.transient
            metrics[f"{tag}_orient_deg"] = r.orient_deg
            metrics[f"{tag}_told_orient_deg"] = r.told_orient_deg
            metrics[f"{tag}_window_orient_deg"] = r.window_orient_deg
            metrics[f"{tag}_max_pos_error_m"] = r.max_pos_error_m
            metrics[f"{tag}_min_tension_N"] = r.min_tension_N
            metrics[f"{tag}_max_tension_N"] = r.max_tension_N
            metrics[f"{tag}_force_error_N"] = d.force_error_N
            metrics[f"{tag}_torque_Nm"] = float(np.linalg.norm(d.estimate[3:]))

    def say_basis(axis: str, it: int, peak: float) -> None:
        print(
            f"  basis {axis}: iteration {it + 1}, {peak:.4f} deg in the window", file=sys.stderr, flush=True
        )

    basis = BasisTransient.plan(robot, seed=seed, workers=default_workers(), progress=say_basis)
    for i, axis in enumerate("xyz"):
        metrics[f"basis_{axis}_max_torque_Nm"] = float(np.abs(basis.torques[i]).max())
    refined: dict[str, RefinedTelling] = {}
    told_runs: dict[str, RefinedTelling] = {}
    for name, wrench in STEPS.items():
        print(f"  {name}: the refining detector, told and with the basis", file=sys.stderr, flush=True)
        told = told_runs[name] = refined_telling(robot, wrench, seed=seed)
        rt = refined[name] = refined_telling(robot, wrench, seed=seed, transient=basis)
        metrics[f"{name}_refined_told_orient_deg"] = told.orient_deg
        metrics[f"{name}_refined_orient_deg"] = rt.orient_deg
        metrics[f"{name}_exact_basis_orient_deg"] = rt.exact_orient_deg
        metrics[f"{name}_refined_min_tension_N"] = rt.min_tension_N
        metrics[f"{name}_refined_max_tension_N"] = rt.max_tension_N
        err = rt.force_error_N()
        first = round(KNOWN_AFTER_S / robot.sample_times.control)
        for ms in (2, 3, 5, 10, 20):
            metrics[f"{name}_refined_force_error_{ms}ms_N"] = float(
                err[round(ms * 1e-3 / robot.sample_times.control) - first]
            )
    figures = [] if out is None else [str(_plot(refined, told_runs, robot.sample_times.control, Path(out)))]
    f_lo, f_hi = robot.tension.min - 1e-6, robot.tension.max + 1e-6
    passed = all(t.orient_deg <= 0.01 and t.min_tension_N >= f_lo and t.max_tension_N <= f_hi
                 for t in refined.values())  # fmt: skip
    return ScenarioResult(
        name="micarosi_detected_transient", robot=robot.name, seed=seed, metrics=metrics, figures=figures,
        passed=passed,
        notes="passes when, acting on the refining detector's estimate from 2 ms after the onset, the stack "
        "plus the basis transient holds both steps within 0.01 deg over 1 s, tensions inside the limits",
    )  # fmt: skip


def _plot(refined: dict[str, RefinedTelling], told: dict[str, RefinedTelling], dt: float, out: Path) -> Path:
    """The refining detector's estimate and the rotation it lets through, per step."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(refined), figsize=(5.2 * len(refined), 7.0), squeeze=False)
    for c, (name, r) in enumerate(refined.items()):
        a, b = axes[0, c], axes[1, c]
        ms = (np.arange(r.estimates.shape[0]) + round(KNOWN_AFTER_S / dt)) * dt * 1e3
        for i, axis in enumerate("xyz"):
            a.plot(ms, r.estimates[:, i], "o-", ms=3, color=f"C{i}", label=f"estimate {axis}")
            a.axhline(r.wrench[i], lw=0.8, ls="--", color=f"C{i}")
        a.set_xlabel("time after the onset [ms]")
        a.set_ylabel("force told to the stack [N]")
        a.set_title(f"{name}: refining detector (dashed: the true step)", fontsize=9)
        a.legend(fontsize=7)
        n = min(300, r.orient_trace_deg.size)
        t = (np.arange(n) + round(KNOWN_AFTER_S / dt) + 1) * dt * 1e3
        b.plot(t, told[name].orient_trace_deg[:n], color="0.5", label="refined estimate told")
        b.plot(t, r.orient_trace_deg[:n], color="C3", label="told, plus the basis transient")
        b.plot(t, r.exact_trace_deg[:n], color="C2", ls=":", label="true wrench told, plus the basis")
        b.axhline(0.01, lw=0.8, ls="--", color="k", label="0.01 deg")
        b.set_xlabel("time after the onset [ms]")
        b.set_ylabel("platform rotation [deg]")
        b.legend(fontsize=7)
    fig.suptitle("MiCaRoSi: micarosi_disturbance's steps found in the encoders and answered")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "micarosi_detected_transient.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
