"""The planned torque transient (controllers/transient_plan.py) on the MiCaRoSi's circle: a
-100 N push at 2 s, told to the stack 2 ms after its onset, with and without the plan."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from cdpr.config import load_robot
from cdpr.signals import Measurement
from controllers.transient_plan import StepTransientPlanner, TransientPlan, TransientWeights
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
        seen = meas if plan is None else plan.measurement(meas, k, PUSH)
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
    assert plan.torques.shape == (20, ROBOT.m) and 0.1 < np.abs(plan.torques).max() <= 3.0
    # the step and the stack's static answer alone would take a cable below it (why the bound)
    assert plan.tensions.max() < ROBOT.tension.max


def test_the_linearised_robot_predicts_the_rotation_of_the_first_milliseconds(runs):
    """Until the stack's feedback could act on anything the plan did not foresee, the plan's
    prediction (a deviation) is what the robot does from where it was at the onset sample:
    within 25 % plus 2e-4 deg over the first 7 ms, while the step and the plan move it by up
    to 0.005 deg (the circle's own rotation, 5e-4 deg here, changes little in that time);
    by 10 ms what the plan did not foresee has grown to 0.002 deg (measured), which the
    stack's feedback is left to take out."""
    plan = runs["planned"]["plan"]
    assert isinstance(plan, TransientPlan)
    early = runs["planned"]["early"]
    true = np.degrees(early[1:11] - early[0])  # samples ONSET + 1 .. ONSET + 10
    pred = np.degrees(plan.rotation[:10])
    err = np.linalg.norm(true - pred, axis=1)
    assert np.linalg.norm(pred, axis=1).max() > 0.004  # a prediction that says something
    assert np.all(err[:7] <= 0.25 * np.linalg.norm(pred[:7], axis=1) + 2e-4), (true, pred)
    assert err.max() < 0.003


def test_the_planned_transient_cuts_what_the_push_turns(runs):
    """Told the true force 2 ms late, the stack alone lets the push turn the platform by
    0.069 deg; with the plan, 0.027 deg (measured), tensions inside the robot file's limits."""
    told, planned = runs["told"]["peak"], runs["planned"]["peak"]
    assert planned < 0.5 * told and planned < 0.035, (told, planned)
    assert runs["planned"]["low"] >= ROBOT.tension.min


def _plan(m: int = 2) -> TransientPlan:
    K = 4
    return TransientPlan(
        onset=10, samples=2, force=np.array([1.0, 0, 0]), torques=np.ones((2, m)),
        motion=np.arange(K * 2 * m, dtype=float).reshape(K, 2 * m) * 1e-3,
        rotation=np.zeros((K, 3)), tensions=np.full((K, m), 50.0),
        sensitivity=np.array([[1.0, 0, 0], [-1.0, 0, 0]]), rho=np.array([0.02, 0.02]), compliance=1e-4,
        status="solved", plan_s=0.0,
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
