"""Tests for controllers.wrench_kalman: the torque path, the Kalman wrench estimate on the
linear model and on the simulated MiCaRoSi, the model-based observer along the circle,
and the step detector that decides what the stack is told."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from cdpr.config import load_robot
from cdpr.linearisation import PeriodModel, linearise_period
from cdpr.plant import CommandChannel, Plant
from cdpr.signals import AxisMode, Command
from controllers.stack import Stack
from controllers.wrench_kalman import (
    ModelWrenchObserver,
    WrenchKalmanFilter,
    WrenchKalmanNoise,
    WrenchStepDetector,
    dead_periods,
    torque_path,
)
from drivers.factory import make_drive
from scenarios.micarosi_disturbance import (
    EFFECTS,
    LAG,
    TORQUE_DEAD_TIME,
    circle,
    circle_loop,
    circle_observer,
    controller_robot,
    gains,
)

ROBOT = load_robot("micarosi")
DT = ROBOT.sample_times.control


@pytest.fixture(scope="module")
def start() -> tuple[np.ndarray, np.ndarray, PeriodModel]:
    """The circle's start pose, the stack's tensions there and the robot linearised there."""
    stack = Stack(controller_robot(ROBOT), gains(DT))
    pose = circle(0.0).pose
    stack.reset(pose)
    smooth = ROBOT.replace(effects={"cable_elasticity": {}, "friction": {"viscous": 2e-5}})
    model = linearise_period(Plant(smooth, pose=pose, tensions=stack.home_tensions))
    return pose, stack.home_tensions, model


def kalman(model: PeriodModel, noise: WrenchKalmanNoise | None = None) -> WrenchKalmanFilter:
    return WrenchKalmanFilter(model, dead_periods(TORQUE_DEAD_TIME, DT), LAG, noise)


def test_dead_periods_leave_out_the_exchange_period() -> None:
    assert dead_periods(0.002, 0.001) == 1
    assert dead_periods(0.006, 0.001) == 5
    assert dead_periods(0.0, 0.001) == 0
    with pytest.raises(ValueError, match="dead_time must be >= 0"):
        dead_periods(-0.001, 0.001)


@pytest.mark.parametrize("dead", [0, 1, 3])
def test_torque_path_delays_and_lags_like_the_drives_channel(dead: int) -> None:
    """The applied-torque rows of the augmented model equal a CommandChannel fed the same
    commands, and the plant rows integrate what was applied (A = I, B = I here)."""
    m, n = 2, 16
    B = np.zeros((n, m))
    B[:m] = np.eye(m)
    model = PeriodModel(
        A=np.eye(n), B=B, E=np.zeros((n, 6)), C_tension=np.zeros((m, n)), drift=np.zeros(n),
        torque=np.zeros(m), tension=np.zeros(m), period=0.001,
    )  # fmt: skip
    F, G, _ = torque_path(model, dead, LAG)
    chan = CommandChannel(m, 0.001, dead_time=dead * 0.001, lag=LAG)
    X = np.zeros(F.shape[0])
    total = np.zeros(m)
    rng = np.random.default_rng(0)
    for _ in range(12):
        u = rng.standard_normal(m)
        X = F @ X + G @ u
        applied = chan(u)
        total += applied
        np.testing.assert_allclose(X[n : n + m], applied, rtol=0, atol=1e-14)
        np.testing.assert_allclose(X[:m], total, rtol=0, atol=1e-13)
    with pytest.raises(ValueError, match="dead must be >= 0"):
        torque_path(model, -1, LAG)


def test_filter_recovers_a_wrench_step_on_its_own_model(
    start: tuple[np.ndarray, np.ndarray, PeriodModel],
) -> None:
    """The linear model driven by a 40 N step, encoders quantised: the estimate converges to
    the step within a few periods, unbiased, its spread inside the filter's own sigma
    (which is wider: it assumes the wrench walks by ``wrench_force`` every period)."""
    _, _, model = start
    kf = kalman(model)
    q = 2 * math.pi / 2**20
    F, G, Ea = torque_path(model, dead_periods(TORQUE_DEAD_TIME, DT), LAG)
    X = np.zeros(F.shape[0])
    w = np.array([0.0, 40.0, 0.0, 0.0, 0.0, 0.0])
    errs = []
    for k in range(60):
        y = np.round(X[model.angle_rows] / q) * q
        est = kf.correct(y)
        errs.append(est - (w if k > 10 else 0.0))
        kf.predict(np.zeros(model.m))
        X = F @ X + Ea @ (w if k >= 10 else np.zeros(6))
    late = np.array(errs[20:])[:, :3]
    assert np.abs(late.mean(axis=0)).max() < 1.0
    assert np.all(np.sqrt((late**2).mean(axis=0)) < kf.wrench_std[:3])
    assert np.abs(late).max() < 3 * kf.wrench_std[:3].max()
    assert np.all(kf.wrench_std[:3] > 1.0) and np.all(kf.wrench_std[:3] < 20.0)  # N: a real, finite spread


def _held(start: tuple[np.ndarray, np.ndarray, PeriodModel], wrench: list[float]) -> np.ndarray:
    """Estimates per cycle from the linear filter on the full simulated robot (stiction,
    quantised encoders, 2 ms torque path) held at the circle's start by its holding
    torques, a step of ``wrench`` at 0.2 s."""
    pose, tensions, model = start
    ev = {"events": [{"start": 0.2, "end": 10.0, "wrench": wrench}]}
    drive = make_drive(
        ROBOT.replace(effects={**EFFECTS, "external_wrench": ev}), "sim", seed=0, pose=pose, tensions=tensions
    )
    drive.start()
    drive.activate()
    drive.read()  # the drives hold one period before the torque mode (their torque history)
    kf = kalman(model)
    theta0 = drive.read().motor_angles.copy()
    hold = Command.uniform(AxisMode.TORQUE, model.torque)
    out = []
    for _ in range(230):
        out.append(kf.correct(drive.read().motor_angles - theta0))
        drive.write(hold)
        kf.predict(np.zeros(model.m))
    return np.array(out)


def test_push_and_payload_are_estimated_within_milliseconds_on_the_simulated_robot(
    start: tuple[np.ndarray, np.ndarray, PeriodModel],
) -> None:
    first = 200  # the first sample after the onset at 0.2 s (the step shows in it)
    push = _held(start, [-100.0, 0, 0, 0, 0, 0])
    assert np.abs(push[:first]).max() < 1.0  # nothing before the step
    assert push[first, 0] < -10.0  # it shows in the first sample
    assert abs(push[first + 1, 0] + 100.0) < 15.0  # 2 ms after the onset
    assert abs(push[first + 9, 0] + 100.0) < 5.0  # 10 ms
    assert np.abs(push[first + 1 : first + 10, 1:3]).max() < 6.0  # little along y and z
    payload = _held(start, [0.0, 0, -50.0, 0, 0, 0])
    assert abs(payload[first + 1, 2] + 50.0) < 10.0
    assert abs(payload[first + 9, 2] + 50.0) < 5.0
    assert np.abs(payload[first + 1 : first + 10, :2]).max() < 8.0


def test_model_observer_follows_the_circle_and_finds_a_push() -> None:
    """On the circle under the stack (not told), the observer's estimate stays near zero
    through the drums' reversals, and finds a -100 N push 2 s in within 10 ms."""
    drive, stack = circle_loop(
        ROBOT, {"events": [{"start": 2.0, "end": 9.0, "wrench": [-100.0, 0, 0, 0, 0, 0]}]}, 0
    )
    obs = circle_observer(ROBOT, stack)
    est = []
    for k in range(2100):
        meas = drive.read()
        est.append(obs.correct(meas.motor_angles))
        o = stack.update(meas, circle(k * DT))
        drive.write(o.command)
        obs.predict(o.command.setpoints)
    e = np.array(est)
    floor = np.linalg.norm(e[1000:2000, :3], axis=1)
    assert floor.max() < 20.0 and np.median(floor) < 6.0
    assert abs(e[2009, 0] + 100.0) < 10.0 and np.abs(e[2009, 1:3]).max() < 10.0
    assert abs(e[2099, 0] + 100.0) < 5.0
    assert obs.active in range(len(obs.filters))


def test_bad_samples_and_commands(start: tuple[np.ndarray, np.ndarray, PeriodModel]) -> None:
    kf = kalman(start[2])
    kf.correct(np.full(8, 1e-5))
    before = kf.wrench
    assert np.abs(before).max() > 0.0
    assert np.array_equal(kf.correct(np.full(8, math.nan)), before)  # skipped, as a stale sample
    with pytest.raises(ValueError, match=r"angles must be \(8,\)"):
        kf.correct([0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="command must be a finite"):
        kf.predict(np.full(8, math.inf))
    kf.reset()
    assert not kf.wrench.any()
    with pytest.raises(ValueError, match="motor_torque"):
        WrenchKalmanNoise(motor_torque=0.0)
    with pytest.raises(ValueError, match="encoder"):
        WrenchKalmanNoise(encoder=math.nan)


def _quiet_circle(cycles: int, kept: int) -> tuple[ModelWrenchObserver, np.ndarray]:
    """The observer on the circle under the stack (no wrench), keeping ``kept`` cycles, stopped
    after the correction of the last of ``cycles``; and the innovations (cycles, m) it had."""
    drive, stack = circle_loop(ROBOT, {"events": []}, 0)
    obs = circle_observer(ROBOT, stack)
    obs.keep_history(kept)
    nus = []
    for k in range(cycles):
        meas = drive.read()
        obs.correct(meas.motor_angles)
        nus.append(obs.innovation.copy())
        if k < cycles - 1:
            o = stack.update(meas, circle(k * DT))
            drive.write(o.command)
            obs.predict(o.command.setpoints)
    return obs, np.array(nus)


def test_a_replay_repeats_the_observer_and_takes_a_step_in_from_its_onset() -> None:
    """``replay`` runs the model again over the kept cycles: with no step it gives the same
    innovations to the bit and leaves the observer as it was; with a step its innovations
    differ from the step-free ones by the linear signature's ``-S f`` within 2 %
    (1.2 % measured: the signature is the design pose's, the model moves on the circle);
    committed, the observer keeps the replayed state, and the onset's cycle stays as it was,
    so a second replay over the same samples with the same step gives the same innovations."""
    obs, nus = _quiet_circle(300, 5)
    w0, pose0 = obs.wrench, obs.plant.state.pose.copy()
    np.testing.assert_array_equal(obs.replay(5, np.zeros(3)), nus[-5:])
    np.testing.assert_array_equal(obs.wrench, w0)
    np.testing.assert_array_equal(obs.plant.state.pose, pose0)
    S = obs.signature(3)[0]
    quiet = obs.replay(3, np.zeros(3))
    for f in ([-100.0, 0.0, 0.0], [0.0, 0.0, -50.0], [30.0, -20.0, 10.0]):
        moved = obs.replay(3, np.array(f)) - quiet
        assert np.linalg.norm(moved + S @ f) < 0.02 * np.linalg.norm(S @ f)
    f = np.array([-100.0, 0.0, 0.0])
    committed = obs.replay(3, f, commit=True)
    assert obs.wrench[0] < -10.0  # the step taken in (corrected since: no push was there)
    assert not np.array_equal(obs.plant.state.pose, pose0)
    np.testing.assert_array_equal(obs.replay(3, f), committed)
    np.testing.assert_array_equal(obs.replay(3, np.zeros(3)), quiet)


def test_a_replay_refuses_what_it_cannot_run() -> None:
    """Without kept cycles, beyond them, with a force that is not a finite (3,) vector, or
    after the cycle's command is in, ``replay`` refuses and names why."""
    obs, _ = _quiet_circle(4, 3)
    with pytest.raises(ValueError, match="3 cycles kept"):
        obs.replay(4, np.zeros(3))
    with pytest.raises(ValueError, match="within 1"):
        obs.replay(0, np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        obs.replay(2, [math.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        obs.replay(2, [1.0, 0.0])
    obs.predict(obs.torque)
    with pytest.raises(ValueError, match="between correct and predict"):
        obs.replay(2, np.zeros(3))
    with pytest.raises(ValueError, match="cycles must be >= 0"):
        obs.keep_history(-1)
    obs.keep_history(0)
    with pytest.raises(ValueError, match="0 cycles kept"):
        obs.replay(1, np.zeros(3))


def _twin_refits(force: np.ndarray, replay: bool) -> WrenchStepDetector:
    """The detector (refine 4) on samples of a twin of its own observer's model, at rest at
    the circle's start under the holding torques, with a step of ``force`` (3,) N from
    cycle 10: the model and the truth differ by the step alone."""
    stack = Stack(controller_robot(ROBOT), gains(DT))
    stack.reset(circle(0.0).pose)
    obs = circle_observer(ROBOT, stack)
    det = WrenchStepDetector(obs, refractory=20, refine=4, replay=replay, shortest=3)
    truth = copy.deepcopy(obs)
    hold = obs.plant.hold_torques.copy()
    for k in range(20):
        if k == 10:
            truth._w[:3] += force  # the step acts from the period before sample 10
            truth._pending[:3] += force
        truth.correct(np.full(ROBOT.m, math.nan))  # no correction: only the step's own effect
        angles = truth.plant.position_and_angles[1].copy()
        truth.predict(hold)
        obs.correct(angles)
        det()
        obs.predict(hold)
    return det


def test_replayed_refits_take_the_drums_coulomb_friction_in() -> None:
    """A -100 N push on the platform at rest sets the drums moving against their Coulomb
    friction, which the linear signature lacks: on samples of the observer's own model
    with the step, the linear refits stay 4.1 N off (measured), the replayed ones
    (``replay=True``) find the step to the newton's thousandth, the same declaration
    before them."""
    force = np.array([-100.0, 0.0, 0.0])
    linear, replayed = _twin_refits(force, False), _twin_refits(force, True)
    assert [s[:2] for s in linear.steps] == [s[:2] for s in replayed.steps] == [(12, 3)]
    assert len(linear.refined) == len(replayed.refined) == 4
    assert np.linalg.norm(linear.refined[-1][2] - force) > 2.0
    for _, _, f in replayed.refined:
        assert np.linalg.norm(f - force) < 1e-3
    with pytest.raises(ValueError, match="refine > 0"):
        WrenchStepDetector(replayed.observer, replay=True)


def test_step_detector_re_estimates_a_declared_step_on_the_samples_since(start) -> None:
    """With ``refine=1`` the step is fitted again one sample after its declaration, on the
    innovations it was declared on and the one since (with the declared force's signature
    added back, which the jump took in).  A declaration thrown off by a disturbance of the
    second sample (15 N along y in the signature's terms) is corrected by a third sample
    that is the true step's: the refit is the least-squares force of the three, nearer the
    truth, and the observer and the told force take the difference in."""
    drive, stack = circle_loop(ROBOT, {"events": []}, 0)
    obs = circle_observer(ROBOT, stack)
    det = WrenchStepDetector(obs, refractory=10, refine=1)
    sig = obs.signature(3)[0]
    force = np.array([-100.0, 5.0, -10.0])
    nus = [sig[0] @ force, sig[1] @ (force + [0.0, 15.0, 0.0])]
    det()
    for nu in nus:
        obs.innovation = nu
        det()
    assert len(det.steps) == 1 and det.refined == []
    _, samples, declared = det.steps[0]
    assert samples == 2 and np.linalg.norm(declared - force) > 3.0
    obs.innovation = sig[2] @ (force - declared)  # what the filter sees after the jump
    w_before = obs.wrench
    told = det()
    assert len(det.refined) == 1 and det.refined[0][1] == 3
    refit = det.refined[0][2]
    expected = np.linalg.lstsq(sig.reshape(-1, 3), np.concatenate([*nus, sig[2] @ force]), rcond=None)[0]
    np.testing.assert_allclose(refit, expected, atol=1e-6)
    assert np.linalg.norm(refit - force) < 0.7 * np.linalg.norm(declared - force)
    _, _, dw = obs.signature(3)
    np.testing.assert_allclose(obs.wrench - w_before, dw[2] @ (refit - declared), atol=1e-9)
    assert abs(told[1] - declared[1]) > 0.5 * abs(refit[1] - declared[1])  # told moves with it


def test_step_detector_re_estimates_at_each_sample_up_to_refine(start) -> None:
    """With ``refine=2`` the declared step is fitted again one and two samples after its
    declaration, each time on every innovation since the onset with the signature of the
    force the observer had taken in when it came added back: the second refit is the
    least-squares force of all four samples, and the observer has taken in exactly the
    declared step and the two refits' differences; no third refit follows."""
    drive, stack = circle_loop(ROBOT, {"events": []}, 0)
    obs = circle_observer(ROBOT, stack)
    det = WrenchStepDetector(obs, refractory=10, refine=2)
    sig = obs.signature(4)[0]
    force = np.array([-100.0, 5.0, -10.0])
    nus = [sig[0] @ force, sig[1] @ (force + [0.0, 15.0, 0.0])]  # the second sample disturbed
    det()
    w_before = obs.wrench
    for nu in nus:
        obs.innovation = nu
        det()
    _, samples, declared = det.steps[0]
    assert samples == 2
    obs.innovation = sig[2] @ (force - declared)  # what the filter sees after the jump
    before = det()
    first = det.refined[0][2]
    obs.innovation = sig[3] @ (force - first)  # and after the first refit's jump
    told = det()
    assert [r[1] for r in det.refined] == [3, 4]
    second = det.refined[1][2]
    rows = np.concatenate([*nus, sig[2] @ force, sig[3] @ force])
    np.testing.assert_allclose(second, np.linalg.lstsq(sig.reshape(-1, 3), rows, rcond=None)[0], atol=1e-6)
    assert np.linalg.norm(second - force) < np.linalg.norm(first - force) < np.linalg.norm(declared - force)
    _, _, dw = obs.signature(4)
    taken = dw[1] @ declared + dw[2] @ (first - declared) + dw[3] @ (second - first)
    np.testing.assert_allclose(obs.wrench - w_before, taken, atol=1e-9)
    level = before[:3] + (second - first)  # told at once, then followed by ``tracking`` as ever
    target = obs.wrench[:3] if np.linalg.norm(obs.wrench[:3]) >= det.deadband else np.zeros(3)
    np.testing.assert_allclose(told[:3], level + det.tracking * (target - level), atol=1e-9)
    obs.innovation = sig[0] @ force
    det()
    assert len(det.refined) == 2 and len(det.steps) == 1


def test_step_detector_takes_a_better_force_in_for_its_last_step(start) -> None:
    """``replace_step`` swaps the last declared step's force for one from a better source
    (a force sensor; in simulation the true step): the observer takes the difference in as
    a jump from the onset, the told force moves by it at once, a refit still due is dropped;
    with no step declared, or a force that is not a finite (3,) vector, it refuses."""
    drive, stack = circle_loop(ROBOT, {"events": []}, 0)
    obs = circle_observer(ROBOT, stack)
    det = WrenchStepDetector(obs, refractory=10, refine=1)
    with pytest.raises(ValueError, match="no step"):
        det.replace_step([1.0, 0.0, 0.0])
    sig = obs.signature(3)[0]
    force = np.array([-100.0, 5.0, -10.0])
    det()
    for j in range(2):
        obs.innovation = sig[j] @ (force + [0.0, 15.0, 0.0])
        told = det()
    _, L, declared = det.steps[0]
    w_before = obs.wrench
    now = det.replace_step(force)
    _, _, dw = obs.signature(L)
    np.testing.assert_allclose(obs.wrench - w_before, dw[L - 1] @ (force - declared), atol=1e-9)
    np.testing.assert_allclose(now[:3] - told[:3], force - declared, atol=1e-9)
    assert not now[3:].any()
    np.testing.assert_array_equal(det.steps[0][2], declared)  # the detector's own estimate kept
    obs.innovation = np.zeros(ROBOT.m)
    det()
    assert det.refined == []  # the refit was dropped
    with pytest.raises(ValueError, match="finite"):
        det.replace_step([math.nan, 0.0, 0.0])
    with pytest.raises(ValueError, match="finite"):
        det.replace_step([1.0, 0.0])


def test_step_detector_declares_a_step_from_its_signature(start) -> None:
    """Innovations that are exactly a 100 N step's signature: declared two samples after the
    onset with that force (the least-squares fit of the likelihood-ratio test is exact),
    the told force jumps by it, the observer takes it in; a 10 N step is not declared, nor
    a second step within the refractory cycles."""
    drive, stack = circle_loop(ROBOT, {"events": []}, 0)
    obs = circle_observer(ROBOT, stack)
    det = WrenchStepDetector(obs, refractory=10)
    sig = obs.signature(2)[0]
    quiet = det()
    assert not quiet.any()
    force = np.array([-100.0, 5.0, -10.0])
    w_before = obs.wrench
    told = None
    for j in range(2):
        obs.innovation = sig[j] @ force
        told = det()
    assert len(det.steps) == 1
    cycle, samples, found = det.steps[0]
    assert (cycle, samples) == (2, 2)
    np.testing.assert_allclose(found, force, atol=1e-6)
    assert told is not None and told[0] < -95.0 and not told[3:].any()
    assert np.linalg.norm(obs.wrench[:3] - w_before[:3] - force) < 0.5 * np.linalg.norm(force)  # taken in
    for _ in range(3):  # within the refractory cycles: not declared again
        obs.innovation = sig[0] @ force
        det()
    assert len(det.steps) == 1
    small = WrenchStepDetector(obs)
    for j in range(2):
        obs.innovation = sig[j] @ np.array([10.0, 0.0, 0.0])
        small()
    assert small.steps == []
    with pytest.raises(ValueError, match="shortest <= longest"):
        WrenchStepDetector(obs, shortest=3, longest=2)
    with pytest.raises(ValueError, match="refine"):
        WrenchStepDetector(obs, refine=200)
    with pytest.raises(ValueError, match="refine"):
        WrenchStepDetector(obs, refine=-1)
    with pytest.raises(ValueError, match="refine"):
        WrenchStepDetector(obs, refractory=0, refine=1)
    assert WrenchStepDetector(obs, refractory=0).refine == 0  # no refractory, no re-estimate: fine
    with pytest.raises(ValueError, match="statistic"):
        WrenchStepDetector(obs, statistic=math.nan)
    with pytest.raises(ValueError, match="force must be a finite"):
        obs.jump([1.0, 2.0], 2)
