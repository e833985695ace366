"""Benchmark: compute time of one cycle of the refining step detector on the MiCaRoSi.

:func:`scenarios.detected_transient.refined_telling` takes, every control cycle after a
step's onset, one Gauss-Newton step on the force that explains the drum encoders'
readings since the onset: four runs of the exact-state predictor (a deep copy of the
simulated drive stepped over those ``j`` cycles) and a least-squares solve.  This times
that step for ``j`` = 2, 5, 10 and 20 ms of readings (median and p99), beside one
predictor run over the same cycles in the same process (the baseline: the step costs
about four of them), and prints the share of the 1 ms control period.  A detector that
is to run in the loop needs the step well under 1 ms: this one, in Python on a deep
copy of the plant, does not get there.

Run: ``python benchmarks/detector.py [--repeats N]``
"""

from __future__ import annotations

import argparse
import copy
import time

import numpy as np

from cdpr.config import load_robot
from scenarios.detected_transient import _gauss_newton
from scenarios.micarosi_disturbance import circle, circle_loop
from scenarios.step_detection import _counts, _predict, per_count_of
from scenarios.step_transient import STEPS


def _stats(ns: list[int]) -> tuple[float, float]:
    a = np.asarray(ns, dtype=float) / 1e3
    return float(np.median(a)), float(np.percentile(a, 99))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=30, help="timed runs per horizon")
    ap.add_argument("--onset", type=float, default=8.0, help="s on the circle (4.33)")
    args = ap.parse_args()
    if args.repeats < 1:
        raise SystemExit("--repeats: must be >= 1")
    robot = load_robot("micarosi")
    dt = robot.sample_times.control
    k0, J = int(round(args.onset / dt)), 20
    event = {"events": [{"start": args.onset, "end": args.onset + 1.0, "wrench": STEPS["push"]}]}
    print(f"the circle to the push at {args.onset:g} s ...", flush=True)
    drive, stack = circle_loop(robot, event, seed=0)
    for k in range(k0):
        drive.write(stack.update(drive.read(), circle(k * dt)).command)
    per_count = per_count_of(drive)
    snapshot = copy.deepcopy(drive)
    cmds, seen = [], []
    for j in range(J + 1):  # the stack not told: the commands and readings after the onset
        meas = drive.read()
        if j >= 1:
            seen.append(_counts(meas.motor_angles, per_count))
        cmds.append(stack.update(meas, circle((k0 + j) * dt)).command)
        drive.write(cmds[-1])
    print(f"{'readings':>9s} {'GN step median':>15s} {'p99':>9s} {'predictor median':>17s} {'ratio':>6s} "
          f"{'control periods':>18s}")  # fmt: skip
    for j in (2, 5, 10, 20):
        step_ns, pred_ns = [], []
        est = np.zeros(6)
        for _ in range(args.repeats):
            t0 = time.perf_counter_ns()
            _predict(snapshot, cmds[:j], est, per_count)
            pred_ns.append(time.perf_counter_ns() - t0)
            t0 = time.perf_counter_ns()
            _gauss_newton(snapshot, cmds[:j], np.asarray(seen[:j]), est, per_count, 1)
            step_ns.append(time.perf_counter_ns() - t0)
        med, p99 = _stats(step_ns)
        base, _ = _stats(pred_ns)
        periods = med * 1e-6 / dt
        print(f"{j:6d} ms {med:12.0f} us {p99:6.0f} us {base:14.0f} us {med / base:6.2f} {periods:12.1f}")


if __name__ == "__main__":
    main()
