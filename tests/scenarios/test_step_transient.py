"""``micarosi_step_transient``: the torque transient found against a step, replayed on a fresh
plant (the 2 x 40 s scenario itself is ``cdpr scenario run micarosi_step_transient``)."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr.config import load_robot
from cdpr.rotations import rpy_to_matrix
from cdpr.signals import AxisMode, Command
from controllers.stack import Stack
from drivers.factory import make_drive, simulated_plant
from scenarios.micarosi_disturbance import EFFECTS, circle, controller_robot, gains
from scenarios.step_transient import (
    PLANNING_FRICTION,
    STEPS,
    StepTransient,
    _plot,
    encoder_signal,
    held_rotation,
    replay_transient,
    step_transient,
)

ROBOT = load_robot("micarosi")
START = 0.2


def _replay(
    wrench: list[float], hold: np.ndarray, torques: np.ndarray, first: int, n: int, friction: dict
) -> tuple:
    """Rotation (deg) of the platform against the same run without the step, and the true
    tensions, with ``torques`` from cycle ``first`` on (the last row held), written out here
    independently of the optimiser."""
    pose = circle(0.0).pose
    tensions = Stack(controller_robot(ROBOT), gains(1e-3)).hold_tensions(pose)
    np.testing.assert_allclose(tensions * ROBOT.drums.radius, hold, rtol=1e-12)
    runs = []
    for w in ([0.0] * 6, wrench):
        ev = {"events": [{"start": START, "end": START + 10.0, "wrench": w}]}
        eff = {**ROBOT.effects, **EFFECTS, "friction": friction, "external_wrench": ev}
        sim = ROBOT.replace(effects=eff)
        drive = make_drive(sim, "sim", seed=0, pose=pose, tensions=tensions)
        plant = simulated_plant(drive)
        drive.start()
        drive.activate()
        R, f = [], []
        for k in range(n):
            drive.read()
            R.append(rpy_to_matrix(plant.state.pose[3:]))
            f.append(plant.state.tension.copy())
            j = k - first
            tau = hold if (w == [0.0] * 6 or j < 0) else torques[min(j, len(torques) - 1)]
            drive.write(Command.uniform(AxisMode.TORQUE, tau))
        drive.stop()
        runs.append((np.array(R), np.array(f)))
    (Rc, _), (Rp, fp) = runs
    D = Rp @ np.swapaxes(Rc, 1, 2)
    ang = np.degrees(np.arccos(np.clip((np.trace(D, axis1=1, axis2=2) - 1) / 2, -1, 1)))
    return ang, fp


@pytest.fixture(scope="module")
def short_plan() -> StepTransient:
    """A short budget (10 ms of free torques, 20 ms more counted, 3 programmes) against the
    push, on the plant with viscous friction."""
    return step_transient(
        ROBOT, STEPS["push"], horizon=0.01, tail=0.02, iterations=3, start=START, friction=PLANNING_FRICTION
    )


def test_a_planned_torque_transient_holds_off_the_push_that_held_torques_let_through(
    short_plan: StepTransient,
) -> None:
    """A short budget (10 ms of free torques, 20 ms more counted, 3 programmes) on the plant
    with viscous friction: the -100 N push known 2 ms late turns the held platform by about
    0.4 deg in that window; the sequence found keeps it within 0.01 deg, the tensions and
    torques inside the limits, and replayed on a fresh plant (written out here) it gives
    exactly the figures reported.  With the stiction on, the same torques do worse."""
    r = short_plan
    assert r.torques.shape == (10, ROBOT.m)
    assert r.start_cycle == int(round(START / 1e-3)) + 2
    assert r.held_orient_deg > 0.3
    assert r.orient_deg < 0.01
    assert r.history[0] == r.held_orient_deg and r.history[-1] == r.orient_deg
    assert all(b < a for a, b in zip(r.history, r.history[1:], strict=False))
    assert ROBOT.tension.min <= r.min_tension_N and r.max_tension_N <= ROBOT.tension.max
    peak = [mo.peak_torque for mo in ROBOT.motor_list]
    assert np.all(np.abs(r.torques) <= peak) and np.abs(r.torques - r.hold_torques).max() <= 3.0 + 1e-9

    n = r.start_cycle + 10 + 20
    k0 = int(round(START / 1e-3))
    ang, f = _replay(STEPS["push"], r.hold_torques, r.torques, r.start_cycle, n, PLANNING_FRICTION)
    assert ang[k0:].max() == pytest.approx(r.orient_deg, rel=1e-9)
    assert f[k0:].min() == pytest.approx(r.min_tension_N, rel=1e-9)
    held, _ = _replay(
        STEPS["push"], r.hold_torques, r.hold_torques[None, :], r.start_cycle, n, PLANNING_FRICTION
    )
    assert held[k0:].max() == pytest.approx(r.held_orient_deg, rel=1e-9)
    np.testing.assert_allclose(r.angles_deg, ang[k0:], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(r.held_angles_deg, held[k0:], rtol=1e-9, atol=1e-12)
    assert r.window_start_cycle == k0
    again, f_again = replay_transient(
        ROBOT, STEPS["push"], r.torques, tail=0.02, start=START, friction=PLANNING_FRICTION
    )
    np.testing.assert_allclose(again, r.angles_deg, rtol=1e-9, atol=1e-12)
    assert f_again.min() == pytest.approx(r.min_tension_N, rel=1e-9)

    rough, _ = replay_transient(ROBOT, STEPS["push"], r.torques, tail=0.02, start=START)
    ang_rough, _ = _replay(STEPS["push"], r.hold_torques, r.torques, r.start_cycle, n, EFFECTS["friction"])
    np.testing.assert_allclose(rough, ang_rough[k0:], rtol=1e-9, atol=1e-12)
    assert rough.max() > r.orient_deg


def test_the_figure_shows_both_steps(short_plan: StepTransient, tmp_path) -> None:
    from PIL import Image

    replays = {name: short_plan.angles_deg * 2.0 for name in ("push", "payload")}
    path = _plot({"push": short_plan, "payload": short_plan}, replays, 1e-3, tmp_path / "fig")
    assert path == tmp_path / "fig" / "micarosi_step_transient.png"
    with Image.open(path) as im:
        assert im.size == (1100, 600)
        px = np.asarray(im.convert("RGB"))[:290].reshape(-1, 3).astype(int)  # the rotation panels
    # the three rotation curves in matplotlib's first three colours: held, stiction, planned
    for rgb in ((31, 119, 180), (255, 127, 14), (44, 160, 44)):
        assert (np.abs(px - rgb).sum(axis=1) < 30).sum() > 200, rgb


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"wrench": [0.0, np.nan, 0, 0, 0, 0]}, "wrench"),
        ({"wrench": [1.0, 2.0]}, "wrench"),
        ({"known_after": 0.0015}, "known_after"),
        ({"known_after": -0.001}, "known_after"),
        ({"horizon": 0.0}, "horizon"),
        ({"start": 0.2005}, "start"),
        ({"max_torque_step": -1.0}, "max_torque_step"),
        ({"iterations": 0}, "iterations"),
        ({"difference_step": float("inf")}, "difference_step"),
        ({"initial": np.zeros((3, 8))}, "torques"),
    ],
)
def test_bad_arguments_are_named(kwargs: dict, match: str) -> None:
    args = {"wrench": STEPS["push"], **kwargs}
    with pytest.raises(ValueError, match=match):
        step_transient(ROBOT, **args)


def test_a_replay_needs_one_row_of_torques_per_cycle_and_every_motor():
    with pytest.raises(ValueError, match="torques"):
        replay_transient(ROBOT, STEPS["push"], np.zeros((5, 7)))
    with pytest.raises(ValueError, match="torques"):
        replay_transient(ROBOT, STEPS["push"], np.full((5, 8), np.nan))


def test_the_held_rotation_needs_a_window_of_a_period_at_least():
    with pytest.raises(ValueError, match="window"):
        held_rotation(ROBOT, STEPS["push"], 0.0)
    assert held_rotation(ROBOT, STEPS["push"], 0.001).shape == (2,)  # the onset and one period


def test_a_held_push_turns_the_platform_from_nothing_at_the_onset_ever_more():
    angles = held_rotation(ROBOT, STEPS["push"], 0.006)
    assert angles[0] == 0.0 and np.all(np.diff(angles) > 0.0)
    assert 0.005 < angles[-1] < 0.05  # deg after 6 ms: the lower bound the scenario quotes


def test_the_encoders_show_a_push_from_the_second_sample_after_its_onset_and_nothing_without_one():
    """The information a detector has: the drums' readings part from those of the robot
    without the step by ever more counts, 0--1 at the first sample after the onset (0 at
    the plant's step, 1 at a sixteenth of it), 14 at the second (measured)."""
    seen = encoder_signal(ROBOT, STEPS["push"], 0.003)
    assert seen[0] == 0.0 and seen[1] <= 1.0 and np.all(np.diff(seen[1:]) > 0.0)
    assert seen[2] >= 10.0  # two samples resolve the step to better than a tenth
    np.testing.assert_array_equal(encoder_signal(ROBOT, [0.0] * 6, 0.003), 0.0)
    with pytest.raises(ValueError, match="window"):
        encoder_signal(ROBOT, STEPS["push"], 0.0)
