"""The dual KF/UKF estimator on the simulated plant (thesis §3.4): covariances over a long
run, convergence with noise-free sensors, an IMU dropout, bad inputs, and the stack's use
without IMU and force sensors."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pytest

from cdpr.config import load_robot
from cdpr.plant import Plant
from cdpr.signals import Measurement
from controllers.estimation import Estimator
from drivers.simulated import SimulatedDrive
from scenarios.ukf_estimation import (
    CONTROL_S,
    ENCODER_S,
    IMU_BIAS,
    IMU_S,
    Feedforward,
    MultiRateSampler,
    scenario_robot,
    simulate,
    trajectory,
)

ROBOT = load_robot("thesis_sim")
BIAS = np.array(IMU_BIAS)


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _errors(sim):
    pos = np.linalg.norm(sim["pose"][:, :3] - sim["true_pose"][:, :3], axis=1)
    rot = np.abs(_wrap(sim["pose"][:, 3:] - sim["true_pose"][:, 3:])).max(axis=1)
    vel = np.linalg.norm(sim["twist"] - sim["true_twist"], axis=1)
    bias = np.abs(sim["bias"] - BIAS)
    return pos, rot, vel, bias


def test_covariances_stay_symmetric_positive_definite_over_60_s():
    rob = scenario_robot(ROBOT)
    plant = Plant(rob, seed=3, pose=trajectory(0.0)[0], dt=1e-3)
    sampler = MultiRateSampler(plant, ENCODER_S, IMU_S)
    ff = Feedforward(rob, plant)
    est = Estimator(rob, platform=rob.platform)
    worst_asym, worst_eig, statuses, pos_err = 0.0, math.inf, Counter(), []
    for _ in range(int(60.0 / CONTROL_S)):
        e = est.update(sampler.read())
        statuses[e.status] += 1
        for P in (est.ukf.P, est.kf.P, e.covariance):
            worst_asym = max(worst_asym, float(np.abs(P - P.T).max() / np.abs(P).max()))
            worst_eig = min(worst_eig, float(np.linalg.eigvalsh(P).min()))
        pos_err.append(np.linalg.norm(e.pose[:3] - plant.state.pose[:3]))
        plant.step(ff.torques(plant.t))
    assert worst_asym < 1e-12
    assert worst_eig > 0.0
    assert set(statuses) == {"ok"}
    # and the estimate does not drift: the last 10 s as good as the first minute
    pos_err = np.array(pos_err)
    assert np.sqrt(np.mean(pos_err[-1000:] ** 2)) < 2.5e-3
    assert np.abs(e.imu_bias - BIAS).max() < 0.05


def test_noise_free_sensors_at_the_control_rate_converge_to_the_truth():
    sim = simulate(ROBOT, 0, 4.0, noise=False, encoder_period=CONTROL_S, imu_period=CONTROL_S)
    pos, rot, vel, bias = _errors(sim)
    late = sim["t"] >= 2.0
    assert pos[late].max() < 1e-6  # m
    assert rot[late].max() < 1e-6  # rad
    assert vel[late].max() < 1e-4  # m/s, rad/s
    assert bias[late].max() < 5e-3  # m/s^2, rad/s (from 1 m/s^2 unknown at the start)
    assert bias[0].max() > 0.5


def test_noise_free_multi_rate_sensors_converge_to_the_truth():
    """20 Hz encoders and forces, 10 Hz IMU: what remains is the holding of samples."""
    sim = simulate(ROBOT, 0, 5.0, noise=False)
    pos, rot, vel, bias = _errors(sim)
    late = sim["t"] >= 2.0
    assert pos[late].max() < 2e-4
    assert rot[late].max() < 2e-4
    assert vel[late].max() < 1e-2
    assert bias[late].max() < 0.05


def test_imu_dropout_degrades_gracefully_and_recovers():
    sim = simulate(ROBOT, 1, 11.0, imu_dropout=[(5.0, 7.0)])
    t = sim["t"]
    pos, _, _, bias = _errors(sim)
    before, during, after = (t >= 2.0) & (t < 5.0), (t >= 5.4) & (t < 7.0), (t >= 8.0)
    status = sim["status"]
    assert sim["healthy"].all()  # encoders and dynamics carry the estimate
    assert set(status[during]) == {"no_imu"}
    assert set(status[before]) == {"ok"} and set(status[after]) == {"ok"}
    rms = lambda v: float(np.sqrt(np.mean(v**2)))  # noqa: E731
    assert rms(pos[during]) < 1.5 * rms(pos[before])
    assert rms(pos[after]) < 1.2 * rms(pos[before])
    # the bias is held (within its tolerance) and re-estimated afterwards
    tol = np.maximum(0.1 * np.abs(BIAS), 0.05)
    assert np.all(bias[during | after] <= tol)
    # without the gyro the orientation and angular rate are less certain (the filter knows
    # it); with the IMU back, as certain as before
    for sl in (slice(3, 6), slice(9, 12)):
        var = sim["cov"][:, sl, sl].trace(axis1=1, axis2=2)
        assert var[during].mean() > 1.3 * var[before].mean()
        assert var[after].mean() < 1.1 * var[before].mean()


def _measurement(m, t, lengths, fresh=True, forces=None, imu=None):
    return Measurement(
        t=t, lengths=lengths, velocities=np.zeros(m), torques=np.full(m, 20.0), motor_angles=np.zeros(m),
        forces=forces, imu=imu, fresh=np.full(m, fresh),
    )  # fmt: skip


def test_bad_inputs_give_errors_or_unhealthy_estimates_never_garbage():
    rob = scenario_robot(ROBOT, noise=False)
    plant = Plant(rob, seed=0, pose=trajectory(0.0)[0], dt=1e-3)
    sampler = MultiRateSampler(plant, CONTROL_S, CONTROL_S)
    est = Estimator(rob, platform=rob.platform)
    m = rob.m
    good = sampler.read()
    with pytest.raises(ValueError, match="lengths"):
        est.update(_measurement(m, 0.0, np.ones(m - 1)))
    with pytest.raises(ValueError, match="imu"):
        est.update(_measurement(m, 0.0, good.lengths, imu=np.zeros(3)))
    # before a pose: unhealthy, NaN (never a made-up pose)
    e = est.update(_measurement(m, 0.0, np.full(m, np.nan)))
    assert not e.healthy and e.status == "initialising" and np.isnan(e.pose).all()
    assert "invalid_lengths" in e.warnings
    e = est.update(good)
    assert e.healthy and np.allclose(e.pose, plant.state.pose, atol=1e-6)
    ff = Feedforward(rob, plant)
    for _ in range(100):  # converge
        plant.step(ff.torques(plant.t))
        e = est.update(sampler.read())
    assert e.status == "ok" and not e.warnings
    plant.step(ff.torques(plant.t))
    # NaN samples are skipped and named; the estimate stays finite
    bad = sampler.read()
    nan_imu = np.full(6, np.nan)
    e = est.update(_measurement(m, bad.t, np.full(m, np.nan), forces=bad.forces, imu=nan_imu))
    assert {"invalid_lengths", "invalid_imu"} <= set(e.warnings)
    assert e.healthy and np.all(np.isfinite(e.pose)) and np.all(np.isfinite(e.covariance))
    # encoder spikes are rejected, the estimate undisturbed: 5 cm on one cable leaves the
    # lengths inconsistent with any pose; 1.5 mm fits a pose, but one the filter cannot
    # believe (its normalised innovation is far beyond the gate)
    for spike, warning in ((0.05, "fk_not_converged"), (1.5e-3, "pose_rejected")):
        plant.step(ff.torques(plant.t))
        meas = sampler.read()
        lengths = meas.lengths.copy()
        lengths[2] += spike
        e = est.update(_measurement(m, meas.t, lengths, forces=meas.forces, imu=meas.imu))
        assert warning in e.warnings
        assert e.healthy and np.linalg.norm(e.pose[:3] - plant.state.pose[:3]) < 1e-4
    # encoders gone for longer than the timeout: unhealthy
    t = meas.t
    for _ in range(int(est.settings.encoder_timeout_s / CONTROL_S) + 2):
        plant.step(ff.torques(plant.t))
        t += CONTROL_S
        e = est.update(_measurement(m, t, good.lengths, fresh=False, forces=good.forces))
    assert not e.healthy and e.status == "encoders_lost"


def test_estimator_runs_on_the_simulated_drive_without_imu_or_force_sensors():
    """What the stack sees at 1 kHz: every axis every cycle, tensions from the torques."""
    robot = load_robot("micarosi")
    drive = SimulatedDrive(robot)
    drive.start()
    drive.activate()
    est = Estimator(robot)
    statuses = Counter()
    for _ in range(300):
        e = est.update(drive.read())
        statuses[e.status] += 1
    assert statuses["no_imu"] == 300 and e.healthy
    st = drive.plant.state
    assert np.abs(e.pose - st.pose).max() < 1e-4
    assert np.abs(e.rate).max() < 1e-3  # holding still
    # z2 are Euler rates of the twist (what the stack's differentiator would give)
    assert e.rate.shape == (6,) and e.pose.shape == (6,)
