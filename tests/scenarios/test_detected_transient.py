"""``micarosi_detected_transient``: the encoder estimate of a step told to the stack and a
transient planned on it (the whole question is ``cdpr scenario run
micarosi_detected_transient``)."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr.config import load_robot
from scenarios.closed_loop_transient import _Loop
from scenarios.detected_transient import DetectedTransient, Reading, detected_transient
from scenarios.step_transient import KNOWN_AFTER_S, STEPS

ROBOT = load_robot("micarosi")
SHORT = {"horizon": 0.004, "window": 0.012, "check": 0.03, "iterations": 1}


@pytest.fixture(scope="module")
def push() -> dict[str, DetectedTransient]:
    readings: tuple[Reading, ...] = ("full", "force")
    return {reading: detected_transient(ROBOT, STEPS["push"], reading, **SHORT) for reading in readings}


def test_the_force_reading_tells_no_torque_and_turns_the_platform_less_than_the_full(
    push: dict[str, DetectedTransient],
) -> None:
    full, force = push["full"], push["force"]
    assert np.all(force.estimate[3:] == 0.0) and np.linalg.norm(full.estimate[3:]) > 1.0  # N m, of none
    for d in (full, force):  # 2 ms after the onset: the push's sign and size, to 25 %
        assert d.estimate[0] < 0 and d.force_error_N < 0.25 * 100.0
    # the full estimate's torque, told to the stack, turns the platform: more than the
    # exact push told would, and more than the force-only estimate told
    w = np.asarray(STEPS["push"], dtype=float)
    exact = _Loop(ROBOT, w, KNOWN_AFTER_S, 8.0, 0.03, 0).run(None, 30).peak_deg
    assert full.transient.told_orient_deg > force.transient.told_orient_deg
    assert full.transient.told_orient_deg > exact
    # the plan is measured on the true plant: replayed there it gives the reported peak
    true = _Loop(ROBOT, w, KNOWN_AFTER_S, 8.0, 0.03, 0, told=force.estimate)
    assert true.run(force.transient.torques, 30).peak_deg == force.transient.orient_deg


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"reading": "torque"}, "reading"),
        ({"known_after": 0.0}, "known_after"),
        ({"known_after": 0.0015}, "known_after"),
        ({"wrench": [1.0, 2.0]}, "wrench"),
    ],
)
def test_bad_arguments_are_named(kwargs: dict, match: str) -> None:
    args = {"wrench": STEPS["push"], **SHORT, **kwargs}
    with pytest.raises(ValueError, match=match):
        detected_transient(ROBOT, **args)
