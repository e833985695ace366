"""Benchmark: compute time of one planned torque transient on the MiCaRoSi.

``micarosi_disturbance_planned`` plans, at each step its detector declares, a
:class:`controllers.transient_plan.TransientPlan`: the observer's model linearised where
the robot is (:func:`cdpr.linearisation.linearise_period`, 84 periods of the model), the
responses over the plan's horizon and the QP with the tension bounds (DAQP).  This runs the
circle (4.33) under the scenario's stack with the observer following it and, every
``--every`` cycles, plans the answer to a -100 N push declared 3 samples after its onset
from a copy of the observer that takes it in (:meth:`ModelWrenchObserver.jump`; the push
is not applied), re-plans it a sample later on a force 3 N off (as on the detector's
refined estimate: the first plan's linearisation, programme and QP workspace reused), and
times the whole plan and the re-plan beside the plan's linearisation alone (the baseline,
measured on the same model in the same run) and the stack's own cycle; median and p99,
and how many 1 ms control periods a plan takes.

Run: ``python benchmarks/transient_plan.py [--plans N] [--every K]``
"""

from __future__ import annotations

import argparse
import copy
import time

import numpy as np

from cdpr.config import load_robot
from cdpr.linearisation import linearise_period
from controllers.transient_plan import StepTransientPlanner
from scenarios.micarosi_disturbance import TORQUE_PATH, circle, circle_loop, circle_observer


def _stats(seconds: list[float]) -> tuple[float, float]:
    a = np.asarray(seconds, dtype=float) * 1e3
    return float(np.median(a)), float(np.percentile(a, 99))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plans", type=int, default=40, help="plans timed along the circle")
    ap.add_argument("--every", type=int, default=100, help="control cycles between two plans")
    args = ap.parse_args()
    if args.plans < 2 or args.every < 1:
        raise SystemExit("--plans must be >= 2 and --every >= 1")
    robot = load_robot("micarosi")
    dt = robot.sample_times.control
    drive, stack = circle_loop(robot, {"events": []}, seed=0)
    observer = circle_observer(robot, stack)
    planner = StepTransientPlanner(stack, *TORQUE_PATH)
    push = np.array([-100.0, 0.0, 0.0])
    warm = int(round(1.0 / dt))
    t_plan: list[float] = []
    t_replan: list[float] = []
    t_lin: list[float] = []
    t_stack: list[float] = []
    statuses: dict[str, int] = {}
    k = 0
    print(f"planning {args.plans} transients along the circle, one every {args.every} cycles", flush=True)
    while len(t_plan) < args.plans:
        meas = drive.read()
        observer.correct(meas.motor_angles)
        a = time.perf_counter()
        o = stack.update(meas, circle(k * dt), None)
        t_stack.append(time.perf_counter() - a)
        drive.write(o.command)
        if k >= warm and (k - warm) % args.every == 0:
            seen = copy.deepcopy(observer)  # as if it had just declared the push: taken in
            seen.jump(push, 3)
            a = time.perf_counter()
            plan = planner.plan(seen.plant, seen.torque, circle(k * dt).pose, push, 3, k - 3)
            t_plan.append(time.perf_counter() - a)
            statuses[plan.status] = statuses.get(plan.status, 0) + 1
            a = time.perf_counter()
            planner.plan(seen.plant, seen.torque, circle(k * dt).pose, push + [0.0, 3.0, 0.0], 4, k - 3, plan)
            t_replan.append(time.perf_counter() - a)
            smooth = copy.deepcopy(seen.plant)
            smooth.drop_dry_friction()
            a = time.perf_counter()
            linearise_period(smooth, seen.torque)
            t_lin.append(time.perf_counter() - a)
        observer.predict(o.command.setpoints)
        k += 1
    plan_med, plan_p99 = _stats(t_plan)
    lin_med, lin_p99 = _stats(t_lin)
    re_med, re_p99 = _stats(t_replan)
    st_med, st_p99 = _stats(t_stack[warm:])
    print(f"{'(ms)':<36s} {'median':>8s} {'p99':>8s} {'/ linearisation':>16s}")
    print(f"{'whole plan':<36s} {plan_med:8.2f} {plan_p99:8.2f} {plan_med / lin_med:16.2f}")
    print(f"{'re-plan, a sample later':<36s} {re_med:8.2f} {re_p99:8.2f} {re_med / lin_med:16.2f}")
    print(f"{'linearisation alone (baseline)':<36s} {lin_med:8.2f} {lin_p99:8.2f} {1.0:16.2f}")
    print(f"{'stack cycle':<36s} {st_med:8.3f} {st_p99:8.3f} {st_med / lin_med:16.4f}")
    n_med, n_p99 = plan_med / (dt * 1e3), plan_p99 / (dt * 1e3)
    print(f"a plan takes {n_med:.0f} control periods (median), {n_p99:.0f} (p99)")
    print("QP status: " + ", ".join(f"{s} {n}" for s, n in sorted(statuses.items())))


if __name__ == "__main__":
    main()
