"""Benchmark: compute time of one step of the dual KF/UKF estimator (thesis §3.4).

Records the measurements of the ``ukf_estimation`` scenario (thesis_sim, 100 Hz cycle,
encoders and forces 20 Hz, IMU 10 Hz) and times, on the same samples in the same process:

* ``Estimator.update`` -- one full cycle: both stages, the forward kinematics on encoder
  cycles, the multi-rate bookkeeping;
* the UKF alone (prediction + correction with the bias-free IMU, n = 18): this module's
  compiled filter (:class:`controllers.estimation.PlatformUKF`) beside two baselines with
  the *same* compiled process and measurement functions per sigma point --
  filterpy's ``UnscentedKalmanFilter`` with ``MerweScaledSigmaPoints`` (when filterpy is
  installed; it is not a dependency of the project) and a plain numpy UKF.

Prints median and p99 in microseconds.  Budget: < 200 us per step (the filter should be
able to run at the MiCaRoSi's 1 kHz).  Timings on a shared machine vary; compare the
columns, not runs.

Measured on the project's 2-core machine, shared and loaded (where ``benchmarks/stack.py``
gave p99 1.1 ms against its 250 us target), two runs: ``Estimator.update`` at the thesis
rates median 100-130 us, p99 420-470 us (prediction-only cycles ~100 us, encoder + IMU
cycles ~290-390 us); every sensor every cycle median 290-440 us.  UKF step: this filter
110-150 us, numpy baseline 430-590 us, filterpy 720-1300 us.  filterpy misses the budget
by 4-7x (a Python loop over the 37 sigma points and per-call overhead), hence the
compiled filter.

Run: ``python benchmarks/estimation.py [--seconds S]``
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import numpy as np

from cdpr.config import load_robot
from cdpr.plant import Plant
from cdpr.signals import Measurement
from controllers.estimation import Estimator, PlatformUKF
from controllers.estimation.ukf import N_UKF, _imu_model, _propagate
from scenarios.ukf_estimation import (
    ENCODER_S,
    IMU_S,
    Feedforward,
    MultiRateSampler,
    scenario_robot,
    trajectory,
)


def _stats(ns: np.ndarray) -> str:
    us = ns / 1e3
    return f"median {np.median(us):7.1f} us   p99 {np.percentile(us, 99):7.1f} us   (n = {len(us)})"


def _time(fn: Callable[[int], object], n: int) -> np.ndarray:
    out = np.empty(n)
    for k in range(n):
        t0 = time.perf_counter_ns()
        fn(k)
        out[k] = time.perf_counter_ns() - t0
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    args = ap.parse_args()
    robot = scenario_robot(load_robot("thesis_sim"))

    def record(enc: float, imu: float) -> list[Measurement]:
        plant = Plant(robot, seed=0, pose=trajectory(0.0)[0], dt=1e-3)
        sampler = MultiRateSampler(plant, enc, imu)
        ff = Feedforward(robot, plant)
        out = []
        for _ in range(int(args.seconds / robot.sample_times.control)):
            out.append(sampler.read())
            plant.step(ff.torques(plant.t))
        return out

    meas = record(ENCODER_S, IMU_S)
    every = record(robot.sample_times.control, robot.sample_times.control)

    # 1) the full estimator cycle
    est = Estimator(robot, platform=robot.platform)
    for m in meas[:50]:  # warm-up (numba compiled, caches)
        est.update(m)
    est.reset()
    t_full = _time(lambda k: est.update(meas[k]), len(meas))
    snap = (est.ukf.x.copy(), est.ukf.P.copy())
    kinds = np.array([(bool(m.fresh.all()), m.imu is not None) for m in meas])
    print("Estimator.update, thesis rates (100 Hz cycle, encoders + forces 20 Hz, IMU 10 Hz)")
    print("    all cycles          ", _stats(t_full))
    print("    prediction only     ", _stats(t_full[~kinds[:, 0]]))
    print("    + encoders, forces  ", _stats(t_full[kinds[:, 0] & ~kinds[:, 1]]))
    print("    + encoders, IMU     ", _stats(t_full[kinds[:, 0] & kinds[:, 1]]))
    est.reset()
    print("Estimator.update, every sensor every cycle (as at 1 kHz on the MiCaRoSi)")
    print("    all cycles          ", _stats(_time(lambda k: est.update(every[k]), len(every))))

    # 2) the UKF step alone on a fixed input: prediction + IMU correction
    h = robot.sample_times.control
    f = meas[-1].forces
    assert f is not None
    y = meas[-10].imu if meas[-10].imu is not None else np.zeros(6)
    Ry = est.noise.imu_cov
    Q = est._process_q()
    mdl = est.model
    args_m = mdl._args()
    ours = PlatformUKF(mdl, est.ukf.w)

    def step_ours(_: int) -> None:
        ours.x, ours.P = snap[0].copy(), snap[1].copy()
        ours.predict(f, h, Q)
        ours.update_imu(y, Ry, f)

    def fx(x: np.ndarray, dt: float) -> np.ndarray:
        out = np.empty(N_UKF)
        out[:12] = _propagate(x[:12], f, x[12:], dt, *args_m)
        out[12:] = x[12:]
        return out

    def hx(x: np.ndarray) -> np.ndarray:
        return np.asarray(_imu_model(x[:12], f, x[12:], *args_m))

    w = est.ukf.w

    def step_numpy(_: int) -> None:
        x, P = snap[0].copy(), snap[1].copy()
        L = np.linalg.cholesky(P) * w.scale
        X = np.vstack([x, x + L.T, x - L.T])
        Y = np.array([fx(s, h) for s in X])
        xm = w.wm @ Y
        d = Y - xm
        P = (d.T * w.wc) @ d + Q
        L = np.linalg.cholesky(P) * w.scale
        X = np.vstack([xm, xm + L.T, xm - L.T])
        Z = np.array([hx(s) for s in X])
        zm = w.wm @ Z
        dz, dx = Z - zm, X - xm
        Pyy = (dz.T * w.wc) @ dz + Ry
        K = np.linalg.solve(Pyy, ((dx.T * w.wc) @ dz).T).T
        _ = xm + K @ (y - zm), P - K @ Pyy @ K.T

    n = 2000
    for fn in (step_ours, step_numpy):
        fn(0)
    print("UKF step, n = 18 (prediction + IMU correction)")
    print("    ours (compiled)     ", _stats(_time(step_ours, n)))
    print("    numpy baseline      ", _stats(_time(step_numpy, n)))
    try:
        from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
    except ImportError:
        print("    filterpy            not installed (pip install filterpy)")
        return
    pts = MerweScaledSigmaPoints(N_UKF, alpha=w.alpha, beta=w.beta, kappa=w.kappa)
    fp = UnscentedKalmanFilter(dim_x=N_UKF, dim_z=6, dt=h, hx=hx, fx=fx, points=pts)
    fp.Q, fp.R = Q, Ry

    def step_filterpy(_: int) -> None:
        fp.x, fp.P = snap[0].copy(), snap[1].copy()
        fp.predict()
        fp.update(y)

    step_filterpy(0)
    print("    filterpy            ", _stats(_time(step_filterpy, n)))


if __name__ == "__main__":
    main()
