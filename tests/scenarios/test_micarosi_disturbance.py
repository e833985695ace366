"""Pieces of ``micarosi_disturbance`` that carry its argument (the 160 s runs themselves are
``cdpr scenario run micarosi_disturbance`` / ``micarosi_disturbance_known``)."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr.config import load_robot
from scenarios.micarosi_disturbance import EVENTS, held_torque_rotation, known_wrench

ROBOT = load_robot("micarosi")


def test_a_push_through_the_origin_turns_the_platform_before_any_torque_answers():
    """With the torques held, the -100 N step along x turns the MiCaRoSi (drums and elastic
    cables couple translation into rotation): hardly at all within the 2.6 ms torque path,
    past 0.01 deg within 10 ms; growing in between.  No wrench, no rotation."""
    early, mid, late = held_torque_rotation(ROBOT, EVENTS[1]["wrench"], (0.002, 0.006, 0.010))
    assert early < 1e-3 < mid < late and late > 0.01
    assert held_torque_rotation(ROBOT, [0.0] * 6, (0.002, 0.010)) == [0.0, 0.0]


def test_known_wrench_follows_the_event_table():
    np.testing.assert_array_equal(known_wrench(54.999), np.zeros(6))
    np.testing.assert_array_equal(known_wrench(55.0), [0, 0, -50, 0, 0, 0])
    np.testing.assert_array_equal(known_wrench(130.0), np.zeros(6))
    np.testing.assert_array_equal(known_wrench(150.0), [100, 0, 0, 0, 0, 0])
    assert known_wrench(154.9999)[0] == pytest.approx(100.0) and known_wrench(155.0)[0] == 0.0
