"""Scenario ``micarosi_step_detection``: can the encoders tell a step 2 ms after its onset?

``micarosi_closed_loop_transient`` meets 0.01 deg at both steps of
``micarosi_disturbance`` when the stack is told the step 2 ms after its onset and adds a
planned torque transient.  The half that is missing is the detector: an estimate of the
step's wrench from the eight drum encoders, 2 ms after the onset.  A black-box predictor
(an ARX model of the encoders from their history and the commanded torques, fitted on
2.8 s of this loop without a step; an experiment outside this module) was too coarse for
it: its 2-step prediction error on the circle was 18--26 encoder counts RMS (up to 72),
while the push shows by 26 counts at 2 ms and the payload by 14 (measured with the
plant's earlier handling of drum reversals).  This scenario asks the
question for the best detector that knows only the identified friction, and so bounds
what such a detector can do.

**The predictor.**  It knows the robot's state exactly: at every control cycle it is a
copy of the simulated robot (``copy.deepcopy`` of the drive: platform, drums, cables,
the commands in the 2 ms dead time and the lag), but with the drivetrain friction a
controller identifies (:data:`scenarios.micarosi_disturbance.IDENTIFIED_FRICTION`: the
viscous and Coulomb levels; :meth:`cdpr.plant.Plant.drop_stiction`) and without any
step.  Fed the stack's own commands of the next cycles, it predicts the encoder readings
1..H ms ahead.  Its error on the circle without a step is the *floor*: what the unknown
stiction and Stribeck curve alone leave unpredicted.  A real detector also has to
estimate the state (the platform's pose and speed, the cable tensions), so its floor is
higher; this one is a lower bound.

**The estimate.**  The predictor gives the drums' angles (not rounded: a model predicts
the angle, the encoder rounds it).  After a step, the residual ``r_j`` (8,) (measured
minus predicted counts, ``j`` ms after the onset) is, to first order, ``S_j w``: ``S_j``
(8, 6) is the predictor's own response to a wrench step at that sample (forward
differences of 10 N / 10 N m), and the least-squares ``w_hat = S_j^+ r_j`` estimates the
wrench.  The floor's residuals, read the same way (with the map of their pose, taken
every :data:`MAP_EVERY` cycles), give the wrenches a detector would see without any
step; a threshold above the largest of them raises no false alarm over the window.

**Findings** (``cdpr scenario run micarosi_step_detection --json``, 20 s here; floor over
one lap of the circle from 5 s, steps at 8 s):

* where every drum slides (6--7 s, for one), the predictor is exact to the encoder's
  rounding: 0.29 counts RMS, the 1/sqrt(12) of a uniform rounding error;
* near the drums' reversals the stiction it does not know leaves up to 14 counts 2 ms
  ahead (3.2 counts RMS over the lap; 7 / 23 / 33 counts at 1 / 3 / 4 ms);
* 2 ms after the onset the estimate is 112 N along the push (error 15 N) and 61 N along
  the payload (error 16 N), while the floor's worst is 50 N: a fixed threshold separates
  both, the payload only by a factor 1.24; 3 ms after the onset by 6.1 and 3.2, and the
  errors have fallen to 4.0 and 5.0 N;
* the estimates' errors at 2 ms (15--16 N, mostly across the step) are the stiction
  too: the real drums that stick answer the step otherwise than the predictor's, which
  slide;
* the full estimate also reports a torque the steps do not have (2.3 N m for the push,
  2.5 N m for the payload at 2 ms; the floor's up to 7.0 N m): the force and torque
  columns of ``S_j`` overlap (smallest principal angle 47 deg), so the force's error
  leaks into the torque.  Told to the stack, such a torque turns the platform
  (:mod:`scenarios.detected_transient`: the push's full 2 ms estimate held and told, plus
  a transient planned on it, let through 0.40 deg, more than telling nothing).  Read
  force-only (the torque taken as zero, ``force_estimates``) the push is 109 N along
  (error 15 N) and the payload 53 N (error 14 N) over a floor of 40 N; the same chain
  with the push's force-only estimate let through 0.075 deg;
* so the black-box predictor's floor was its model's, not the encoders': a drum-cable
  model with the identified friction sees the steps in time.  A real detector still has
  to estimate the state this predictor is handed (pose, speed, tensions), and near the
  drums' reversals a model of their stiction would lower the floor's worst.

Metrics (``j`` in 1..4 ms): ``floor_counts_rms_{j}ms`` / ``floor_counts_max_{j}ms`` (the
floor over the window and the eight drums, counts), ``floor_force_max_{j}ms_N`` (the
largest force ``|w_hat[:3]|`` estimated from the floor), and per step (``push``, ``payload``
as in :data:`scenarios.step_transient.STEPS`): ``<name>_along_{j}ms_N`` (the estimated
force along the step's force), ``<name>_error_{j}ms_N`` (``|w_hat[:3] - w[:3]|``) and
``<name>_margin_{j}ms`` (``|w_hat[:3]|`` over ``floor_force_max``), ``<name>_torque_{j}ms_Nm``
(``|w_hat[3:]|``; the steps have none) and ``<name>_overlap_{j}ms_deg``
(:meth:`StepDetection.overlap_deg`); ``floor_torque_max_{j}ms_Nm``; the force-only
reading's ``floor_force_only_max_{j}ms_N`` and ``<name>_force_only_{along,error,margin}_*``.
``passed``: 2 ms after
the onset (:data:`scenarios.step_transient.KNOWN_AFTER_S`) both steps' margins exceed 1
and their estimates lie within half the step of it (a detector with a fixed threshold
would find them and know them to 50 %).
"""

from __future__ import annotations

import collections
import copy
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.linalg import subspace_angles

from cdpr.config import RobotConfig
from cdpr.signals import Command
from cdpr.types import FloatArray
from controllers.stack import Stack
from drivers.base import Drive
from drivers.factory import simulated_plant
from scenarios.micarosi_disturbance import OMEGA, circle, circle_loop
from scenarios.runner import ScenarioResult, register
from scenarios.step_transient import KNOWN_AFTER_S, STEPS

#: One lap of the circle (4.33), s: the floor's default window.
LAP_S = 2.0 * math.pi / OMEGA
#: Cycles between the wrench maps ``S_j`` the floor's residuals are read with (10 ms; every 100
#: left maps 0.1 s stale near the drums' reversals, where the response changes fastest).
MAP_EVERY = 10
#: Size of the unit steps of the sensitivity's forward differences, N and N m.
UNIT_WRENCH = 10.0


@dataclass(frozen=True)
class StepDetection:
    """Result of :func:`step_detection` (counts: encoder counts, or rad without quantisation).

    Attributes
    ----------
    times : (n,) s, the sample each floor prediction starts from
    floor : (n, H, m) counts, measured minus predicted readings 1..H cycles ahead, no step
    floor_wrench : (n, H, 6) N, N m: ``S_j^+`` applied to the floor, ``S_j`` (m, 6) the
        predictor's response to a wrench step (world frame, about the platform origin),
        counts per N (N m), taken every :data:`MAP_EVERY` cycles
    residuals : per step, (H, m) counts: measured minus predicted after the onset
    estimates : per step, (H, 6) N, N m: ``S_j^+ r_j``
    wrenches : per step, the true (6,) wrench
    maps : per step, (H, m, 6): ``S_j`` at the onset, with the step's commands
    floor_force_wrench, force_estimates : as ``floor_wrench`` and ``estimates``, read
        force-only: ``S_j[:, :3]^+`` with the torque taken as zero (its last three are 0)

    The methods take ``force_only=True`` for the force-only reading.
    """

    times: FloatArray
    floor: FloatArray
    floor_wrench: FloatArray
    residuals: dict[str, FloatArray]
    estimates: dict[str, FloatArray]
    wrenches: dict[str, FloatArray]
    maps: dict[str, FloatArray]
    floor_force_wrench: FloatArray
    force_estimates: dict[str, FloatArray]

    def _estimate(self, name: str, force_only: bool) -> FloatArray:
        return (self.force_estimates if force_only else self.estimates)[name]

    def floor_force_max(self, force_only: bool = False) -> FloatArray:
        """(H,) N: the largest force ``|w_hat[:3]|`` the floor gives at each horizon."""
        fw = self.floor_force_wrench if force_only else self.floor_wrench
        return np.asarray(np.linalg.norm(fw[:, :, :3], axis=2).max(axis=0))

    def margin(self, name: str, force_only: bool = False) -> FloatArray:
        """(H,): the step's estimated force over the floor's largest, per horizon (inf
        where the floor gives none)."""
        est = np.linalg.norm(self._estimate(name, force_only)[:, :3], axis=1)
        with np.errstate(divide="ignore"):
            return np.asarray(est / self.floor_force_max(force_only))

    def along(self, name: str, force_only: bool = False) -> FloatArray:
        """(H,) N: the estimated force along the step's force."""
        f = self.wrenches[name][:3]
        return np.asarray(self._estimate(name, force_only)[:, :3] @ (f / np.linalg.norm(f)))

    def error(self, name: str, force_only: bool = False) -> FloatArray:
        """(H,) N: ``|w_hat[:3] - w[:3]|`` per horizon."""
        est = self._estimate(name, force_only)[:, :3]
        return np.asarray(np.linalg.norm(est - self.wrenches[name][:3], axis=1))

    def floor_torque_max(self) -> FloatArray:
        """(H,) N m: the largest torque ``|w_hat[3:]|`` the floor gives at each horizon."""
        return np.asarray(np.linalg.norm(self.floor_wrench[:, :, 3:], axis=2).max(axis=0))

    def singular_values(self, name: str) -> tuple[FloatArray, FloatArray]:
        """(H, 3), (H, 3): the singular values of the force and of the torque columns of
        ``S_j`` at the step's onset, counts per N and per N m: how strongly the encoders
        see each."""
        S = self.maps[name]
        sv = [
            np.asarray(np.linalg.svd(S[:, :, c], compute_uv=False), dtype=float)
            for c in (slice(0, 3), slice(3, 6))
        ]
        return sv[0], sv[1]

    def overlap_deg(self, name: str) -> FloatArray:
        """(H,) deg: the smallest principal angle between the force and the torque columns
        of ``S_j`` at the onset (90: the encoders tell a force from a torque; small: a
        joint estimate trades the one's error into the other)."""
        S = self.maps[name]
        return np.array([np.degrees(subspace_angles(Sj[:, :3], Sj[:, 3:]).min()) for Sj in S])


def _counts(angles: FloatArray, per_count: float) -> FloatArray:
    """Encoder angles (rad) in whole counts of ``per_count`` rad, or in rad for 0 (not quantised)."""
    return np.round(angles / per_count) if per_count > 0.0 else angles


def _predict(snapshot: Drive, commands: list[Command], wrench: FloatArray, per_count: float) -> FloatArray:
    """(H, m) readings (counts) the predictor expects 1..H cycles after ``snapshot`` (a drive
    before its read), fed ``commands`` (H,), under the external wrench ``wrench`` (6,): the
    model's drum angles, not quantised (a model predicts the angle; the encoder rounds it)."""
    drive = copy.deepcopy(snapshot)
    plant = simulated_plant(drive)
    plant.drop_stiction()
    out = np.empty((len(commands), plant.params.m))
    drive.read()  # the snapshot's sample; the wrench comes on at its time
    plant.set_event_wrench(0, wrench)
    for i, command in enumerate(commands):
        drive.write(command)
        drive.read()
        angles = plant.state.motor_angle
        out[i] = angles / per_count if per_count > 0.0 else angles
    return out


def _maps(
    snapshot: Drive, commands: list[Command], base: FloatArray, per_count: float,
    about: FloatArray | None = None, columns: int = 6,
) -> FloatArray:  # fmt: skip
    """(H, m, columns): the predictor's response ``S_j``, counts per N (N m), to a wrench
    step at ``snapshot``, fed ``commands``: forward differences of :data:`UNIT_WRENCH`
    about the wrench ``about`` (6,) (zero when None), whose prediction is ``base`` (H, m);
    the first ``columns`` components (3: the force alone)."""
    H, m = base.shape
    at = np.zeros(6) if about is None else about
    S = np.empty((H, m, columns))
    for c in range(columns):
        probe = at.copy()
        probe[c] += UNIT_WRENCH
        S[:, :, c] = (_predict(snapshot, commands, probe, per_count) - base) / UNIT_WRENCH
    return S


def per_count_of(drive: Drive) -> float:
    """rad per encoder count of the simulated ``drive``'s drums (0: readings not quantised)."""
    cpr = simulated_plant(drive).params.sensors.counts_per_rev
    return 2.0 * math.pi / cpr if cpr > 0 else 0.0


def _inverses(S: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The least-squares readers of the residuals through the maps ``S`` (H, m, 6): the
    full one (H, 6, m), ``S_j^+``, and the force-only one (H, 6, m), ``[S_j[:, :3]^+; 0]``
    (the torque taken as zero)."""
    full = np.asarray(np.linalg.pinv(S), dtype=float)
    force = np.zeros_like(full)
    force[:, :3] = np.linalg.pinv(S[:, :, :3])
    return full, force


def step_detection(
    robot: RobotConfig,
    steps: Mapping[str, list[float]] = STEPS,
    onset: float = 8.0,
    floor_from: float = 5.0,
    window: float = LAP_S,
    horizon: float = 0.004,
    seed: int = 0,
    progress: Callable[[str], None] | None = None,
) -> StepDetection:
    """The floor of the exact-state predictor over ``window`` s from ``floor_from`` s (on
    the circle (4.33) of ``micarosi_disturbance``, its stack and plant, no step) and its
    estimate of each of ``steps`` (name -> (6,) wrench, N and N m) coming on at ``onset``
    s, ``1..horizon / T_c`` cycles after it; see the module docstring."""
    dt = robot.sample_times.control
    H = int(round(horizon / dt))
    if H < 1 or abs(H * dt - horizon) > 1e-9:
        raise ValueError(f"horizon: must be a positive multiple of the control period {dt} s, got {horizon}")
    if not (math.isfinite(onset) and onset >= 5.0):
        raise ValueError(f"onset: must be after the initial convergence (5 s), got {onset}")
    if not (math.isfinite(floor_from) and floor_from >= 5.0):
        raise ValueError(f"floor_from: must be after the initial convergence (5 s), got {floor_from}")
    k0, first = int(round(onset / dt)), int(round(floor_from / dt))
    n = (
        int(round(window / dt)) - H if math.isfinite(window) else 0
    )  # predictions whose readings all fall in it
    if n < 1:
        raise ValueError(f"window: must hold more than one horizon ({horizon} s), got {window}")
    wrenches = {name: np.asarray(w, dtype=float) for name, w in steps.items()}
    for name, w in wrenches.items():
        if w.shape != (6,) or not np.all(np.isfinite(w)) or not np.any(w[:3]):
            raise ValueError(f"steps[{name!r}]: need a finite (6,) wrench with a force, got {steps[name]!r}")
    # one event over the whole run, without a wrench: a copy given one (Plant.set_event_wrench)
    # feels it as a step at the copy's time
    end = max(onset, floor_from + window) + 1.0
    event = {"events": [{"start": 0.0, "end": end, "wrench": [0.0] * 6}]}
    drive, stack = circle_loop(robot, event, seed)
    per_count = per_count_of(drive)
    zero = np.zeros(6)
    m = robot.m
    pending: collections.deque[tuple[int, Drive]] = collections.deque()
    readings: dict[int, FloatArray] = {}
    commands: dict[int, Command] = {}
    floor = np.empty((n, H, m))
    floor_wrench, floor_force_wrench = np.empty((n, H, 6)), np.empty((n, H, 6))
    pinv = force_pinv = np.empty((H, 6, m))
    at_onset: tuple[Drive, Stack] | None = None
    if progress is not None:
        progress(f"the circle, predicting {H} ms ahead from {first * dt:g} s to {(first + n + H) * dt:g} s")
    for k in range(max(first + n + H, k0 + 1)):
        if k == k0:
            at_onset = (copy.deepcopy(drive), copy.deepcopy(stack))
        if first <= k < first + n:
            pending.append((k, copy.deepcopy(drive)))
        meas = drive.read()
        readings[k] = _counts(meas.motor_angles, per_count)
        commands[k] = stack.update(meas, circle(k * dt)).command
        drive.write(commands[k])
        if pending and pending[0][0] + H == k:  # its H readings are in
            s, snap = pending.popleft()
            seen = np.array([readings[s + i] for i in range(1, H + 1)])
            cmds = [commands[s + i] for i in range(H)]
            predicted = _predict(snap, cmds, zero, per_count)
            floor[s - first] = seen - predicted
            if (s - first) % MAP_EVERY == 0:  # the map at this pose, for the block from here
                pinv, force_pinv = _inverses(_maps(snap, cmds, predicted, per_count))
            floor_wrench[s - first] = np.einsum("hcm,hm->hc", pinv, floor[s - first])
            floor_force_wrench[s - first] = np.einsum("hcm,hm->hc", force_pinv, floor[s - first])
            del readings[s], commands[s]
    assert at_onset is not None and not pending
    residuals: dict[str, FloatArray] = {}
    estimates: dict[str, FloatArray] = {}
    force_estimates: dict[str, FloatArray] = {}
    maps: dict[str, FloatArray] = {}
    for name, w in wrenches.items():
        d, st = copy.deepcopy(at_onset)
        cmds, seen = [], np.empty((H, m))
        for j in range(H + 1):
            meas = d.read()
            if j == 0:  # the onset's sample, the last without the step
                simulated_plant(d).set_event_wrench(0, w)
            else:
                seen[j - 1] = _counts(meas.motor_angles, per_count)
            if j < H:
                cmds.append(st.update(meas, circle((k0 + j) * dt)).command)
                d.write(cmds[-1])
        base = _predict(at_onset[0], cmds, zero, per_count)
        residuals[name] = seen - base
        maps[name] = _maps(at_onset[0], cmds, base, per_count)  # with this step's commands
        pinv, force_pinv = _inverses(maps[name])
        estimates[name] = np.einsum("hcm,hm->hc", pinv, residuals[name])
        force_estimates[name] = np.einsum("hcm,hm->hc", force_pinv, residuals[name])
    times = np.asarray((first + np.arange(n)) * dt, dtype=float)
    return StepDetection(times, floor, floor_wrench, residuals, estimates, wrenches, maps, floor_force_wrench,
                         force_estimates)  # fmt: skip


@register(
    "micarosi_step_detection",
    "how well an exact-state encoder predictor (identified friction) finds micarosi_disturbance's steps",
    "micarosi",
)
def run(robot: RobotConfig, seed: int = 0, out: Path | None = None) -> ScenarioResult:
    """Run :func:`step_detection` for the push and the payload; see the module docstring."""
    r = step_detection(robot, seed=seed, progress=lambda s: print(f"  {s}", flush=True))
    dt = robot.sample_times.control
    metrics: dict[str, float] = {
        "known_after_s": KNOWN_AFTER_S,
        "window_s": float(r.times[-1] - r.times[0] + dt),
    }
    H = r.floor.shape[1]
    floor_max = r.floor_force_max()
    for j in range(H):
        ms = f"{round((j + 1) * dt * 1e3):d}ms"
        metrics[f"floor_counts_rms_{ms}"] = float(np.sqrt(np.mean(r.floor[:, j] ** 2)))
        metrics[f"floor_counts_max_{ms}"] = float(np.abs(r.floor[:, j]).max())
        metrics[f"floor_force_max_{ms}_N"] = float(floor_max[j])
        metrics[f"floor_torque_max_{ms}_Nm"] = float(r.floor_torque_max()[j])
        metrics[f"floor_force_only_max_{ms}_N"] = float(r.floor_force_max(force_only=True)[j])
        for name in r.wrenches:
            metrics[f"{name}_along_{ms}_N"] = float(r.along(name)[j])
            metrics[f"{name}_error_{ms}_N"] = float(r.error(name)[j])
            metrics[f"{name}_margin_{ms}"] = float(r.margin(name)[j])
            metrics[f"{name}_torque_{ms}_Nm"] = float(np.linalg.norm(r.estimates[name][j, 3:]))
            metrics[f"{name}_force_only_along_{ms}_N"] = float(r.along(name, force_only=True)[j])
            metrics[f"{name}_force_only_error_{ms}_N"] = float(r.error(name, force_only=True)[j])
            metrics[f"{name}_force_only_margin_{ms}"] = float(r.margin(name, force_only=True)[j])
            metrics[f"{name}_overlap_{ms}_deg"] = float(r.overlap_deg(name)[j])
    j = int(round(KNOWN_AFTER_S / dt)) - 1
    passed = all(
        r.margin(name)[j] > 1.0 and r.error(name)[j] <= 0.5 * float(np.linalg.norm(w[:3]))
        for name, w in r.wrenches.items()
    )
    figures = [] if out is None else [str(_plot(r, dt, Path(out)))]
    return ScenarioResult(
        name="micarosi_step_detection", robot=robot.name, seed=seed, metrics=metrics, figures=figures,
        passed=passed,
        notes="passes when, 2 ms after the onset, an exact-state predictor with the identified friction "
        "finds both steps above its floor's largest force and knows them to 50 %",
    )  # fmt: skip


def _plot(r: StepDetection, dt: float, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    H = r.floor.shape[1]
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 4.2))
    j = int(round(KNOWN_AFTER_S / dt)) - 1
    force = np.linalg.norm(r.floor_wrench[:, j, :3], axis=1)
    a.plot(r.times, force, lw=0.6, color="0.4", label="no step (the floor)")
    for name in r.wrenches:
        est = float(np.linalg.norm(r.estimates[name][j, :3]))
        a.axhline(est, lw=1.2, ls="--", color="C1" if name == "push" else "C2", label=f"{name} step")
    a.set_xlabel("time of the prediction's start [s]")
    a.set_ylabel(f"estimated force |w_hat| {j + 1} ms ahead [N]")
    a.set_title("least-squares force from the encoder residuals", fontsize=9)
    a.legend(fontsize=7)
    ms = np.arange(1, H + 1) * dt * 1e3
    b.semilogy(ms, np.sqrt(np.mean(r.floor**2, axis=(0, 2))), "o-", color="0.4", label="floor, RMS")
    b.semilogy(ms, np.abs(r.floor).max(axis=(0, 2)), "s:", color="0.4", label="floor, max")
    for name in r.residuals:
        b.semilogy(ms, np.abs(r.residuals[name]).max(axis=1), "^-", label=f"{name} step, max residual")
    b.set_xlabel("prediction horizon [ms]")
    b.set_ylabel("measured minus predicted [encoder counts]")
    b.set_title("exact-state predictor with the identified friction", fontsize=9)
    b.legend(fontsize=7)
    fig.suptitle("MiCaRoSi: what the encoders tell of micarosi_disturbance's steps")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "micarosi_step_detection.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
