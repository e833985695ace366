"""``micarosi_closed_loop_transient``: a torque transient added to the stack's torques in
the loop, on the plant with the full friction (the scenario itself, two steps planned
over 20 ms each, is ``cdpr scenario run micarosi_closed_loop_transient``)."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr.config import load_robot
from scenarios.closed_loop_transient import _Loop, closed_loop_transient
from scenarios.step_transient import KNOWN_AFTER_S, STEPS

ROBOT = load_robot("micarosi")
SHORT = {"horizon": 0.004, "window": 0.012, "check": 0.03, "onset": 8.0}


def test_a_planned_transient_lowers_the_rotation_the_loop_lets_through_and_replays_exactly():
    r = closed_loop_transient(ROBOT, STEPS["push"], iterations=2, **SHORT)
    assert r.torques.shape == (4, ROBOT.m)
    assert len(r.history) >= 2 and np.all(np.diff(r.history) < 0)  # accepted steps only lower it
    loop = _Loop(ROBOT, np.asarray(STEPS["push"], dtype=float), KNOWN_AFTER_S, 8.0, 0.03, 0)
    told = loop.run(None, 12)
    assert r.window_orient_deg < told.peak_deg
    # measured on the loop: the reported torques give the reported peak again, to the bit
    assert loop.run(r.torques, 12).peak_deg == r.window_orient_deg
    assert r.told_orient_deg >= told.peak_deg > 1e-3  # the push turns the platform at once
    assert ROBOT.tension.min <= r.min_tension_N < r.max_tension_N <= ROBOT.tension.max


def test_worker_processes_give_the_same_plan_to_the_bit():
    """The sensitivities run in two spawned processes, each on a pickled copy of the loop."""
    one = closed_loop_transient(ROBOT, STEPS["payload"], iterations=1, **SHORT)
    two = closed_loop_transient(ROBOT, STEPS["payload"], iterations=1, workers=2, **SHORT)
    np.testing.assert_array_equal(two.torques, one.torques)
    assert two.history == one.history and two.orient_deg == one.orient_deg


def test_a_wrong_estimate_is_planned_on_the_belief_and_measured_on_the_true_plant():
    """The stack is told a detector's estimate; the transient is planned on the loop whose
    plant feels the estimate, and what the result reports comes from the true loop."""
    push = np.asarray(STEPS["push"], dtype=float)
    guess = 0.6 * push
    r = closed_loop_transient(ROBOT, STEPS["push"], iterations=1, estimate=guess.tolist(), **SHORT)
    belief = _Loop(ROBOT, guess, KNOWN_AFTER_S, 8.0, 0.03, 0)
    true = _Loop(ROBOT, push, KNOWN_AFTER_S, 8.0, 0.03, 0, told=guess)
    assert belief.run(r.torques, 12).peak_deg == r.window_orient_deg  # planned on the belief
    n = 30
    assert true.run(r.torques, n).peak_deg == r.orient_deg  # measured on the truth
    assert true.run(None, n).peak_deg == r.told_orient_deg
    # a push told as 60 % of itself lets more through than the exact one told
    exact = _Loop(ROBOT, push, KNOWN_AFTER_S, 8.0, 0.03, 0).run(None, n).peak_deg
    assert r.told_orient_deg > exact
    # an estimate equal to the wrench is the same plan as none, to the bit
    same = closed_loop_transient(ROBOT, STEPS["payload"], iterations=1, estimate=STEPS["payload"], **SHORT)
    none = closed_loop_transient(ROBOT, STEPS["payload"], iterations=1, **SHORT)
    np.testing.assert_array_equal(same.torques, none.torques)
    assert (same.orient_deg, same.told_orient_deg) == (none.orient_deg, none.told_orient_deg)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"wrench": [1.0, 2.0]}, "wrench"),
        ({"estimate": [1.0, float("nan"), 0, 0, 0, 0]}, "estimate"),
        ({"known_after": 0.0015}, "known_after"),
        ({"horizon": 0.0}, "horizon"),
        ({"window": 0.002}, "window"),
        ({"check": 0.01}, "check"),
        ({"onset": 4.0}, "onset"),
        ({"iterations": 0}, "iterations"),
        ({"damping": 0.0}, "damping"),
        ({"difference_step": 0.0}, "difference_step"),
        ({"max_torque_step": float("nan")}, "max_torque_step"),
        ({"workers": 0}, "workers"),
    ],
)
def test_bad_arguments_are_named(kwargs: dict, match: str) -> None:
    args = {"wrench": STEPS["push"], **SHORT, **kwargs}
    with pytest.raises(ValueError, match=match):
        closed_loop_transient(ROBOT, **args)
