"""Benchmark: compute time of the Kalman wrench observer per control cycle on the MiCaRoSi.

``micarosi_disturbance_observed`` runs, every 1 ms cycle beside the stack, the
:class:`controllers.wrench_kalman.ModelWrenchObserver`: a correction (the scheduled gain
times the encoders' innovation, put into the model's state) and a prediction (the
model -- the simulated robot of the controller's robot file -- stepped one period with
the commands through the torque path).  This times both on the circle (4.33) under the
stack, beside the stack's own cycle (the baseline, measured in the same loop), and the
linear :class:`~controllers.wrench_kalman.WrenchKalmanFilter` alone (two matrix-vector
products), median and p99, and prints what share of the 1 ms period the observer takes.
The refining step detector of ``benchmarks/detector.py`` took 3.9-12.6 ms per cycle.

With ``--planned`` the detector is ``micarosi_disturbance_planned``'s (refits at each of
the 4 samples after a declaration, each replaying the observer's model from the onset:
:meth:`~controllers.wrench_kalman.ModelWrenchObserver.replay`, the observer keeping its
last cycles for it) and -100 N pushes switch on and off every 0.25 s, so that steps are
declared and refitted; the cycles with a refit are also timed apart.  Measured here (the
machine's times vary by half between runs; the ratios to the stack's cycle less): the
observer's correction and the detector 0.72-0.74 of the stack's median cycle plain,
0.83-0.99 with the planned detector (its kept cycles), a cycle with a refit 13 times it
(1.6-1.8 ms; 15-17 times while the trial replays kept their cycles too).

Run: ``python benchmarks/wrench_observer.py [--cycles N] [--planned]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cdpr.config import load_robot
from controllers.wrench_kalman import WrenchStepDetector
from scenarios.micarosi_disturbance import (
    PLANNED_REFINE,
    PLANNED_REPLAY,
    PLANNED_SHORTEST,
    PLANNED_TRACKING,
    circle,
    circle_loop,
    circle_observer,
)


def _stats(ns: list[int]) -> tuple[float, float]:
    a = np.asarray(ns, dtype=float) / 1e3
    return float(np.median(a)), float(np.percentile(a, 99))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=5000, help="timed cycles (after 1 s of warm-up)")
    ap.add_argument("--planned", action="store_true", help="micarosi_disturbance_planned's detector, pushes")
    args = ap.parse_args()
    if args.cycles < 10:
        raise SystemExit("--cycles: must be >= 10")
    robot = load_robot("micarosi")
    dt = robot.sample_times.control
    events = []
    if args.planned:  # -100 N on for 0.25 s, off for 0.25 s, from 1.1 s
        n_push = int((1.0 + args.cycles * dt) / 0.5) + 1
        push = [-100.0, 0.0, 0.0, 0.0, 0.0, 0.0]
        events = [{"start": 1.1 + 0.5 * j, "end": 1.35 + 0.5 * j, "wrench": push} for j in range(n_push)]
    drive, stack = circle_loop(robot, {"events": events}, seed=0)
    t0 = time.perf_counter()
    observer = circle_observer(robot, stack)
    print(
        f"observer designed at {len(observer.filters)} poses in {time.perf_counter() - t0:.1f} s", flush=True
    )
    kf = observer.filters[0]
    if args.planned:
        planned = {"refine": PLANNED_REFINE, "replay": PLANNED_REPLAY, "tracking": PLANNED_TRACKING}
        detector = WrenchStepDetector(observer, shortest=PLANNED_SHORTEST, **planned)
    else:
        detector = WrenchStepDetector(observer)
    t_refit: list[int] = []
    warm = int(round(1.0 / dt))
    t_corr, t_pred, t_stack, t_lin = [], [], [], []
    for k in range(warm + args.cycles):
        meas = drive.read()
        refits = len(detector.refined)
        a = time.perf_counter_ns()
        observer.correct(meas.motor_angles)
        told = detector()
        b = time.perf_counter_ns()
        if args.planned and k * dt < 1.0:
            told = None  # the drives' switch to torque mode is not in the model (OBSERVER_FROM_S)
        o = stack.update(meas, circle(k * dt), told)
        c = time.perf_counter_ns()
        drive.write(o.command)
        d = time.perf_counter_ns()
        observer.predict(o.command.setpoints)
        e = time.perf_counter_ns()
        kf.correct(np.zeros(8))
        kf.predict(np.zeros(8))
        f = time.perf_counter_ns()
        if k >= warm and len(detector.refined) > refits:
            t_refit.append(b - a)
        elif k >= warm:
            t_corr.append(b - a)
            t_pred.append(e - d)
            t_stack.append(c - b)
            t_lin.append(f - e)
    total = [x + y for x, y in zip(t_corr, t_pred, strict=True)]
    base_med, base_p99 = _stats(t_stack)
    print(f"{'per cycle (us)':<38s} {'median':>8s} {'p99':>8s} {'/ stack median':>15s}")
    for name, ts in (
        ("observer correct + step detector", t_corr),
        *([("the same, cycles with a refit", t_refit)] if t_refit else []),
        ("observer predict (model step)", t_pred),
        ("observer total", total),
        ("linear filter alone", t_lin),
        ("stack (baseline)", t_stack),
    ):
        med, p99 = _stats(ts)
        print(f"{name:<38s} {med:8.1f} {p99:8.1f} {med / base_med:15.2f}")
    med, p99 = _stats(total)
    period_us = dt * 1e6
    share = f"median {med / period_us:.1%}, p99 {p99 / period_us:.1%}"
    print(f"observer share of the {dt * 1e3:g} ms period: {share}")
    if args.planned:
        print(f"declared {len(detector.steps)} steps, {len(t_refit)} refit cycles timed")


if __name__ == "__main__":
    main()
