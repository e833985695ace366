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

Run: ``python benchmarks/wrench_observer.py [--cycles N]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cdpr.config import load_robot
from controllers.wrench_kalman import WrenchStepDetector
from scenarios.micarosi_disturbance import circle, circle_loop, circle_observer


def _stats(ns: list[int]) -> tuple[float, float]:
    a = np.asarray(ns, dtype=float) / 1e3
    return float(np.median(a)), float(np.percentile(a, 99))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=5000, help="timed cycles (after 1 s of warm-up)")
    args = ap.parse_args()
    if args.cycles < 10:
        raise SystemExit("--cycles: must be >= 10")
    robot = load_robot("micarosi")
    dt = robot.sample_times.control
    drive, stack = circle_loop(robot, {"events": []}, seed=0)
    t0 = time.perf_counter()
    observer = circle_observer(robot, stack)
    print(
        f"observer designed at {len(observer.filters)} poses in {time.perf_counter() - t0:.1f} s", flush=True
    )
    kf = observer.filters[0]
    detector = WrenchStepDetector(observer)
    warm = int(round(1.0 / dt))
    t_corr, t_pred, t_stack, t_lin = [], [], [], []
    for k in range(warm + args.cycles):
        meas = drive.read()
        a = time.perf_counter_ns()
        observer.correct(meas.motor_angles)
        told = detector()
        b = time.perf_counter_ns()
        o = stack.update(meas, circle(k * dt), told)
        c = time.perf_counter_ns()
        drive.write(o.command)
        d = time.perf_counter_ns()
        observer.predict(o.command.setpoints)
        e = time.perf_counter_ns()
        kf.correct(np.zeros(8))
        kf.predict(np.zeros(8))
        f = time.perf_counter_ns()
        if k >= warm:
            t_corr.append(b - a)
            t_stack.append(c - b)
            t_pred.append(e - d)
            t_lin.append(f - e)
    total = [x + y for x, y in zip(t_corr, t_pred, strict=True)]
    base_med, base_p99 = _stats(t_stack)
    print(f"{'per cycle (us)':<38s} {'median':>8s} {'p99':>8s} {'/ stack median':>15s}")
    for name, ts in (
        ("observer correct + step detector", t_corr),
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


if __name__ == "__main__":
    main()
