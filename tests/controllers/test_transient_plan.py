"""The planned torque transient (controllers/transient_plan.py) on the MiCaRoSi's circle: a
-100 N push at 2 s, told to the stack 2 ms after its onset, with and without the plan."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from cdpr.config import load_robot
from cdpr.signals import Measurement
from controllers.transient_plan import (
    StepTransientPlanner,
    TransientPlan,
    TransientWeights,
    _Programme,
    coulomb_deviation,
)
from drivers.factory import simulated_plant
from scenarios.micarosi_disturbance import TORQUE_PATH, _angle_deg, circle, circle_loop, circle_observer

ROBOT = load_robot("micarosi")
PUSH = np.array([-100.0, 0.0, 0.0])
ONSET, L = 2000, 2  # the sample of cycle 2000 is the last before the push


def _push(planned: bool) -> dict[str, object]:
    """The scenario's loop with the push told (the true force) at cycle ONSET + L, the
    observer's model taking it in there; with ``planned`` the transient added and the stack
    handed the measurement less the plan's prediction.  Returns the peak rotation (deg) and
    lowest tension (N) over the 0.3 s after the onset, the plan, and the true rotation
    vectors (rad) at the samples ONSET .. ONSET + 12."""
    dt = ROBOT.sample_times.control
    drive, stack = circle_loop(
        ROBOT, {"events": [{"start": ONSET * dt, "end": 9.0, "wrench": [*PUSH, 0, 0, 0]}]}, 0
    )
    obs, plant = circle_observer(ROBOT, stack), simulated_plant(drive)
    planner = StepTransientPlanner(stack, *TORQUE_PATH)
    plan: TransientPlan | None = None
    tell = np.concatenate([PUSH, np.zeros(3)])
    peak, low, early = 0.0, math.inf, []
    for k in range(ONSET + 300):
        meas = drive.read()
        if ONSET <= k <= ONSET + 12:
            early.append(plant.state.pose[3:].copy())  # the sample of cycle k
        obs.correct(meas.motor_angles)
        told = None
        if k >= ONSET + L:
            told = tell
            if k == ONSET + L:
                obs.jump(PUSH, L)
                if planned:
                    plan = planner.plan(obs.plant, obs.torque, circle(k * dt).pose, PUSH, L, ONSET)
        # the stack's stretch compensation takes a told force in a cycle later
        seen = meas if plan is None else plan.measurement(meas, k, PUSH if k > ONSET + L else np.zeros(3))
        o = stack.update(seen, circle(k * dt), told)
        command = o.command
        if plan is not None:
            command = replace(command, setpoints=command.setpoints + plan.torque(k))
        drive.write(command)
        obs.predict(command.setpoints)
        if k >= ONSET:
            s = plant.state
            peak = max(peak, float(_angle_deg(s.pose[None, 3:])[0]))
            low = min(low, float(s.tension.min()))
    return {"peak": peak, "low": low, "plan": plan, "early": np.array(early), "f_min": planner.f_min}


@pytest.fixture(scope="module")
def runs() -> dict[str, dict[str, object]]:
    return {"told": _push(False), "planned": _push(True)}


def test_the_plan_keeps_every_predicted_tension_above_the_bound_and_is_solved(runs):
    plan = runs["planned"]["plan"]
    assert isinstance(plan, TransientPlan) and plan.status == "solved"
    assert plan.tensions.min() >= runs["planned"]["f_min"] - 0.05  # the QP's tolerance
    assert plan.torques.shape == (plan.motion.shape[0] - L, ROBOT.m)  # the friction's to the end
    H = TransientWeights().horizon  # the planned torques; after them the friction's cancellation
    assert 0.1 < np.abs(plan.torques[:H]).max() <= 3.0 and np.abs(plan.torques[H:]).max() < 0.03
    # the step and the stack's static answer alone would take a cable below it (why the bound)
    assert plan.tensions.max() < ROBOT.tension.max


def test_the_linearised_robot_predicts_the_rotation_of_the_first_milliseconds(runs):
    """Until the stack's feedback could act on anything the plan did not foresee, the plan's
    prediction (a deviation) is what the robot does from where it was at the onset sample:
    within 25 % plus 2e-4 deg over the first 7 ms, while the step and the plan move it by up
    to 0.0034 deg (the circle's own rotation, 5e-4 deg here, changes little in that time);
    what the plan did not foresee stays below 0.0007 deg over the first 10 ms (measured),
    which the stack's feedback is left to take out."""
    plan = runs["planned"]["plan"]
    assert isinstance(plan, TransientPlan)
    early = runs["planned"]["early"]
    true = np.degrees(early[1:11] - early[0])  # samples ONSET + 1 .. ONSET + 10
    pred = np.degrees(plan.rotation[:10])
    err = np.linalg.norm(true - pred, axis=1)
    assert np.linalg.norm(pred, axis=1).max() > 0.003  # a prediction that says something
    assert np.all(err[:7] <= 0.25 * np.linalg.norm(pred[:7], axis=1) + 2e-4), (true, pred)
    assert err.max() < 0.0015


def test_the_planned_transient_holds_the_push_within_the_criterion(runs):
    """Told the true force 2 ms late, the stack alone lets the push turn the platform by
    0.083 deg over the 0.3 s after its onset; with the plan, 0.0039 deg (measured): within
    ``micarosi_disturbance``'s 0.01 deg, tensions inside the robot file's limits."""
    told, planned = runs["told"]["peak"], runs["planned"]["peak"]
    assert planned < 0.01 < told, (told, planned)
    assert runs["planned"]["low"] >= ROBOT.tension.min


def _plan(m: int = 2) -> TransientPlan:
    K = 4
    return TransientPlan(
        onset=10, samples=2, force=np.array([1.0, 0, 0]), torques=np.ones((2, m)), sent=np.zeros((2, m)),
        motion=np.arange(K * 2 * m, dtype=float).reshape(K, 2 * m) * 1e-3,
        rotation=np.zeros((K, 3)), tensions=np.full((K, m), 50.0), told=np.zeros((K, 3)),
        sensitivity=np.array([[1.0, 0, 0], [-1.0, 0, 0]]), rho=np.array([0.02, 0.02]), compliance=1e-4,
        friction=np.zeros((K, m)), fade=0, status="solved", plan_s=0.0,
    )  # fmt: skip


def test_the_measurement_handed_to_the_stack_is_less_what_the_plan_predicts():
    plan = _plan()
    meas = Measurement(
        t=0.0, lengths=np.array([1.0, 2.0]), velocities=np.zeros(2), torques=np.zeros(2),
        motor_angles=np.array([0.5, 0.5]),
    )  # fmt: skip
    rho, c = plan.rho, plan.compliance
    assert plan.measurement(meas, 10, np.zeros(3)) is meas  # the onset's own sample
    assert plan.measurement(meas, 15, np.zeros(3)) is meas  # past the prediction
    seen = plan.measurement(meas, 12, np.array([10.0, 0, 0]))  # q = 1
    theta, omega = plan.motion[1, :2], plan.motion[1, 2:]
    l0 = meas.lengths + rho * theta
    np.testing.assert_allclose(seen.lengths, l0 - l0 * c * np.array([10.0, -10.0]), rtol=1e-12)
    np.testing.assert_allclose(seen.velocities, rho * omega, rtol=1e-12)
    np.testing.assert_allclose(seen.motor_angles, meas.motor_angles - theta, rtol=1e-12)
    np.testing.assert_array_equal(plan.torque(12), np.ones(2))
    np.testing.assert_array_equal(plan.torque(14), np.zeros(2))
    assert plan.active(11) and not plan.active(10) and not plan.active(15)


def test_coulomb_deviation_is_the_time_share_of_the_reversed_friction():
    tau_c = 0.01
    nom = np.array([1.0, -2.0, 0.5])
    dev = np.array([[-2.0, 0.0, 0.0], [-2.0, 4.0, 0.0], [0.0, 4.0, -1.0]])  # speeds after each period
    d = coulomb_deviation(nom, dev, tau_c)
    # drum 0: 1 -> -1 in period 0 (half of it reversed), reversed through period 1, back at 1
    # in period 2 (1 -> -1 -> 1: half); drum 1: -2 -> -2 -> 2 (period 1, half) -> 2; drum 2:
    # 0.5 -> 0.5 -> 0.5 -> -0.5 (period 2, half).  A reversal from + adds +2 tau_c (the
    # friction on a motor is -tau_c sign(omega)); the onset's deviation is 0
    np.testing.assert_allclose(
        d, tau_c * np.array([[1.0, 0, 0], [2.0, -1.0, 0], [1.0, -2.0, 1.0]]), atol=1e-15
    )
    assert np.all(coulomb_deviation(nom, np.zeros((4, 3)), tau_c) == 0.0)


def test_the_plan_predicts_the_robot_for_25_ms_with_the_drums_coulomb_friction():
    """Open loop (the stack's commands of a run without the push replayed, plus the static
    answer and the plan, nothing fed back), the robot must move as the plan predicts.  The
    transient reverses drums (their speeds swing by up to 10 rad/s about 1--3 rad/s), and
    each reversal turns the sliding friction round: the plan includes the reversals before
    its first torque arrives and cancels those after, and the robot stays within 0.0022 deg
    of the prediction over 25 ms (measured; most of it yaw, growing steadily from ~10 ms,
    likely drum 0: it is at its reversal on the circle here, at rest under stiction in the
    run without the push, which the plan does not model).  The plan on the viscous model
    alone, without either, was off by 0.016 deg."""
    dt = ROBOT.sample_times.control
    drive, stack = circle_loop(ROBOT, {"events": []}, 0)
    plant = simulated_plant(drive)
    base, rot0 = [], []
    for k in range(ONSET + 30):
        meas = drive.read()
        rot0.append(plant.state.pose[3:].copy())
        o = stack.update(meas, circle(k * dt), None)
        drive.write(o.command)
        base.append(o.command)
    drive, stack = circle_loop(
        ROBOT, {"events": [{"start": ONSET * dt, "end": 9.0, "wrench": [*PUSH, 0, 0, 0]}]}, 0
    )
    obs, plant = circle_observer(ROBOT, stack), simulated_plant(drive)
    planner = StepTransientPlanner(stack, *TORQUE_PATH)
    plan: TransientPlan | None = None
    err, pred = [], []
    for k in range(ONSET + 27):
        meas = drive.read()
        obs.correct(meas.motor_angles)
        if plan is not None:
            q = k - ONSET - 1
            err.append(np.degrees(np.linalg.norm(plant.state.pose[3:] - rot0[k] - plan.rotation[q])))
            pred.append(np.degrees(np.linalg.norm(plan.rotation[q])))
        if k < ONSET + L:
            command = stack.update(meas, circle(k * dt), None).command
        else:
            if k == ONSET + L:
                obs.jump(PUSH, L)
                plan = planner.plan(obs.plant, obs.torque, circle(k * dt).pose, PUSH, L, ONSET)
            assert plan is not None
            static = stack.rho * (plan.sensitivity @ PUSH)
            command = replace(base[k], setpoints=base[k].setpoints + static + plan.torque(k))
        drive.write(command)
        obs.predict(command.setpoints)
    assert (
        plan is not None and np.abs(plan.friction).max() > 0.5 * 2 * obs.plant.coulomb_level
    )  # drums reverse
    assert max(pred) > 0.003, pred  # a prediction that says something
    assert max(err) < 0.004, err


def test_a_re_plan_on_the_same_estimate_keeps_the_plan():
    """Re-planned one sample later on the same force (what a refined estimate that agrees
    gives), the plan stays what it was: the first torque, sent, is kept, the rest is the
    same programme over a window one period longer.  The torques agree within 0.7 % of the
    largest, the predicted rotation within 1e-5 deg of a 0.0048 deg peak and the
    tensions within 0.3 N (measured); on a force 10 N off along y the re-plan moves the
    torques by a third of the largest and the tensions by 27 N.  A re-plan of a re-plan
    keeps what both earlier plans sent (``sent``) and stays the plan too.  A re-plan needs
    the planner's own last plan of that onset, at fewer samples."""
    drive, stack = circle_loop(ROBOT, {"events": []}, 0)
    obs = circle_observer(ROBOT, stack)
    planner = StepTransientPlanner(stack, *TORQUE_PATH)
    pose = circle(0.0).pose
    first = planner.plan(obs.plant, obs.torque, pose, PUSH, L, 0)
    again = planner.plan(obs.plant, obs.torque, pose, PUSH, L + 1, 0, first)
    np.testing.assert_array_equal(again.told[:L], first.told[:L])
    np.testing.assert_array_equal(again.told[L:], np.broadcast_to(PUSH, again.told[L:].shape))
    H = planner.weights.horizon
    scale = np.abs(first.torques[:H]).max()
    assert np.abs(again.torques[: H - 5] - first.torques[1 : H - 4]).max() < 0.02 * scale
    n = first.rotation.shape[0]
    assert np.degrees(np.abs(again.rotation[:n] - first.rotation).max()) < 1e-4
    assert np.abs(again.tensions[:n] - first.tensions).max() < 1.0
    third = planner.plan(obs.plant, obs.torque, pose, PUSH, L + 2, 0, again)
    assert not first.sent.any() and first.sent.shape == (L, ROBOT.m)
    np.testing.assert_array_equal(third.sent[L], first.torques[0])  # sent by the first plan
    np.testing.assert_array_equal(third.sent[L + 1], again.torques[0])  # and by the re-plan
    assert np.abs(third.torques[: H - 5] - first.torques[2 : H - 3]).max() < 0.02 * scale
    assert np.degrees(np.abs(third.rotation[:n] - first.rotation).max()) < 1e-4
    other = planner.plan(obs.plant, obs.torque, pose, PUSH + [0.0, 10.0, 0.0], L + 1, 0, first)
    assert np.abs(other.torques[: H - 1] - first.torques[1:H]).max() > 0.2 * scale
    assert np.abs(other.tensions[:n] - first.tensions).max() > 15.0
    with pytest.raises(ValueError, match="fewer"):
        planner.plan(obs.plant, obs.torque, pose, PUSH, L, 0, first)  # not later
    with pytest.raises(ValueError, match="same onset"):
        planner.plan(obs.plant, obs.torque, pose, PUSH, L + 1, 5, first)
    with pytest.raises(ValueError, match="last"):
        StepTransientPlanner(stack, *TORQUE_PATH).plan(obs.plant, obs.torque, pose, PUSH, L + 1, 0, first)


def test_a_re_plan_on_the_kept_workspace_finds_the_fresh_optimum():
    """A re-plan solves on the first plan's DAQP workspace, its setup (most of the QP's
    time) kept and its active set the warm start: on a force 10 N off along y, which moves
    the active tension rows, it finds what a workspace set up afresh finds, to 1e-9 of the
    largest torque, and the first plan's programme is the re-plan's."""
    drive, stack = circle_loop(ROBOT, {"events": []}, 0)
    obs = circle_observer(ROBOT, stack)
    pose = circle(0.0).pose
    off = PUSH + [0.0, 10.0, 0.0]
    kept = StepTransientPlanner(stack, *TORQUE_PATH)
    first = kept.plan(obs.plant, obs.torque, pose, PUSH, L, 0)
    assert kept._last is not None
    programme = kept._last[1].programme
    warm = kept.plan(obs.plant, obs.torque, pose, off, L + 1, 0, first)
    assert kept._last[1].programme is programme and programme is not None and programme.solver is not None
    fresh = StepTransientPlanner(stack, *TORQUE_PATH)
    first_again = fresh.plan(obs.plant, obs.torque, pose, PUSH, L, 0)
    assert fresh._last is not None and fresh._last[1].programme is not None
    fresh._last[1].programme.solver = None  # set up again for the re-plan
    cold = fresh.plan(obs.plant, obs.torque, pose, off, L + 1, 0, first_again)
    assert warm.status == cold.status == "solved"
    np.testing.assert_allclose(warm.torques, cold.torques, rtol=0, atol=1e-9 * np.abs(cold.torques).max())


def test_bad_weights_and_steps_are_refused():
    with pytest.raises(ValueError, match="rotation"):
        TransientWeights(rotation=math.nan)
    with pytest.raises(ValueError, match="horizon"):
        TransientWeights(horizon=0)
    with pytest.raises(ValueError, match="strict convexity"):
        TransientWeights(torque=0.0)
    drive, stack = circle_loop(ROBOT, {"events": []}, 0)
    planner = StepTransientPlanner(stack, *TORQUE_PATH)
    model = simulated_plant(drive)
    with pytest.raises(ValueError, match="force"):
        planner.plan(model, model.hold_torques, circle(0.0).pose, [1.0, math.nan, 0.0], 2, 0)
    with pytest.raises(ValueError, match="samples"):
        planner.plan(model, model.hold_torques, circle(0.0).pose, [1.0, 0.0, 0.0], 0, 0)


def test_a_robot_at_rest_under_dry_friction_is_planned_for_too():
    """At the circle's start the drums are at rest under the identified Coulomb friction,
    which would hold them against any small torque change (a linearisation with it gave
    B = 0 and a plan of nothing, measured); linearised with the viscous part only, the plan
    acts and holds every cable at the bound where the push alone would take it below."""
    drive, stack = circle_loop(ROBOT, {"events": []}, 0)
    obs = circle_observer(ROBOT, stack)
    planner = StepTransientPlanner(stack, *TORQUE_PATH)
    plan = planner.plan(obs.plant, obs.torque, circle(0.0).pose, PUSH, L, 0)
    assert plan.status == "solved" and np.abs(plan.torques).max() > 0.1
    assert plan.tensions.min() >= planner.f_min - 0.05
    assert np.isclose(plan.tensions.min(), planner.f_min, atol=0.1)  # the bound is what holds it


def test_a_workspace_whose_setup_failed_is_set_up_again():
    """DAQP refuses a setup whose bounds cross (``lo > hi``) and its workspace then cannot be
    updated: the failed setup is reported as not solved (NaN torques, DAQP's flag) and the
    next call sets up afresh, so a plan tried with the margin, then without, still solves."""
    Hq, Cr = np.eye(2), np.array([[1.0, 1.0]])
    prog = _Programme(cols=np.zeros((1, 1, 2)), Psi=np.zeros((1, 2)), Hq=Hq, reach=np.ones(1, bool), Cr=Cr)
    q = np.array([-1.0, -2.0])
    x, flag = StepTransientPlanner._solve(prog, q, np.array([1.0, 1.0, -1.0]), np.array([-1.0, -1.0, 1.0]))
    assert flag < 0 and np.isnan(x).all() and prog.solver is None
    x, flag = StepTransientPlanner._solve(prog, q, np.array([5.0, 5.0, 1.0]), np.array([-5.0, -5.0, -1.0]))
    # min x^2 / 2 - x1 - 2 x2 with x1 + x2 <= 1: x = (0, 1)
    assert flag == 1 and prog.solver is not None
    np.testing.assert_allclose(x, [0.0, 1.0], atol=1e-9)
    x, flag = StepTransientPlanner._solve(prog, q, np.array([5.0, 5.0, 10.0]), np.array([-5.0, -5.0, -10.0]))
    np.testing.assert_allclose(x, [1.0, 2.0], atol=1e-9)  # updated on the workspace: unconstrained
