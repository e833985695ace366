"""Scenario ``micarosi_detected_transient``: the step found in the encoders, then answered.

``micarosi_closed_loop_transient`` holds both steps of ``micarosi_disturbance`` within
0.01 deg when the stack is told the *true* wrench 2 ms after the onset and adds a
planned torque transient; ``micarosi_step_detection`` estimates the wrench from the
drum encoders 2 ms after the onset, to 15--25 N.  This scenario joins the two and asks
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
lets the push through by 0.24 deg and the payload by 0.22 deg (``_Loop`` told zero);
told the true wrench 2 ms late, 0.078 and 0.084 deg; plus the transient, 0.0076 and
0.0093 deg (``cdpr scenario run micarosi_closed_loop_transient``).

**Findings** (``cdpr scenario run micarosi_detected_transient --json``, 60 s here with
two worker processes; peak over 1 s from the onset at 8 s):

=========  ==========  ============  ==========  ===========
step       reading     force error   told        plus plan
=========  ==========  ============  ==========  ===========
push       full        25 N, 3.7 Nm  0.717 deg   0.733 deg
push       force       17 N          0.112 deg   0.086 deg
payload    full        20 N, 2.2 Nm  0.345 deg   0.361 deg
payload    force       21 N          0.102 deg   0.102 deg
=========  ==========  ============  ==========  ===========

* the full reading's torque, which the steps do not have, makes it worse than telling
  the stack nothing (0.24 and 0.22 deg): told 3.7 N m, the stack turns the platform;
* the force reading told is nearly as good as the true wrench told (0.112 and 0.102
  against 0.078 and 0.084 deg): a 17--21 N error in a 50--100 N step costs little to a
  controller that is told;
* the transient does not survive the estimate's error: planned on the belief it holds
  the belief within 0.010 / 0.014 deg, but on the true plant it gains 0.026 deg for the
  push and nothing for the payload.  The 0.01 deg needs the transient planned on a
  wrench known to a few newtons, so an estimate refined in the cycles after the onset
  and a transient re-planned with it (a model-predictive controller), not a plan made
  once on the 2 ms estimate.

Metrics per step (``push``, ``payload``) and reading (``full``, ``force``):
``<step>_<reading>_orient_deg`` (peak roll/pitch/yaw error over 1 s, the plan on the
true plant), ``..._told_orient_deg`` (the estimate told, no transient),
``..._window_orient_deg`` (the plan's peak on the belief), ``..._max_pos_error_m``,
``..._min_tension_N`` / ``..._max_tension_N`` (true loop, with the plan),
``..._force_error_N`` (``|w_hat[:3] - w[:3]|``), ``..._torque_Nm`` (``|w_hat[3:]|``; the
steps have none).  ``passed``: with the force reading both steps stay within the
0.01 deg of ``micarosi_disturbance``, tensions inside the limits.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from cdpr.arguments import check_vector
from cdpr.config import RobotConfig
from cdpr.types import FloatArray
from scenarios.closed_loop_transient import ClosedLoopTransient, closed_loop_transient, default_workers
from scenarios.runner import ScenarioResult, register
from scenarios.step_detection import step_detection
from scenarios.step_transient import KNOWN_AFTER_S, STEPS, periods

Reading = Literal["full", "force"]
READINGS: tuple[Reading, ...] = ("full", "force")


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
    j = periods("known_after", known_after, dt)
    if j < 1:
        raise ValueError(f"known_after: a detector needs at least one sample after the onset ({dt} s), got 0")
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


@register(
    "micarosi_detected_transient",
    "micarosi_disturbance's steps estimated from the encoders 2 ms late, told, plus a planned transient",
    "micarosi",
)
def run(robot: RobotConfig, seed: int = 0, out: Path | None = None) -> ScenarioResult:
    """Run :func:`detected_transient` for the push and the payload in both readings; see
    the module docstring (minutes: four plans of :func:`closed_loop_transient`; progress
    on stderr).  ``out`` is not used (no figure)."""
    metrics: dict[str, float] = {"known_after_s": KNOWN_AFTER_S}
    results: dict[tuple[str, str], DetectedTransient] = {}
    steps: Mapping[str, list[float]] = STEPS
    for name, wrench in steps.items():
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
    f_lo, f_hi = robot.tension.min - 1e-6, robot.tension.max + 1e-6
    force = [d.transient for (_, reading), d in results.items() if reading == "force"]
    passed = all(t.orient_deg <= 0.01 and t.min_tension_N >= f_lo and t.max_tension_N <= f_hi for t in force)
    return ScenarioResult(
        name="micarosi_detected_transient", robot=robot.name, seed=seed, metrics=metrics, figures=[],
        passed=passed,
        notes="passes when, acting on the force-only estimate 2 ms after the onset, the stack plus a planned "
        "transient holds both steps within 0.01 deg over 1 s, tensions inside the limits",
    )  # fmt: skip
