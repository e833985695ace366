"""Pieces of ``micarosi_disturbance`` that carry its argument (the 160 s runs themselves are
``cdpr scenario run micarosi_disturbance`` / ``micarosi_disturbance_known``)."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr.config import load_robot
from controllers.wrench_kalman import WrenchStepDetector
from drivers.factory import simulated_plant
from scenarios.micarosi_disturbance import (
    EVENTS,
    MOTOR_COUNTS_PER_REV,
    OBSERVER_FROM_S,
    PLANNED_REFINE,
    _angle_deg,
    _run,
    _true_step,
    circle,
    circle_loop,
    circle_observer,
    held_torque_rotation,
    known_wrench,
)

ROBOT = load_robot("micarosi")


def test_a_push_through_the_origin_turns_the_platform_before_any_torque_answers():
    """With the torques held, the -100 N step along x turns the MiCaRoSi (drums and elastic
    cables couple translation into rotation): hardly at all within the 2.6 ms torque path,
    past 0.01 deg within 10 ms; growing in between.  No wrench, no rotation (to 1e-5 deg:
    the zero step's run parts from the one without by 1.2e-6 deg at one sample, with the
    plant's old and new handling of a drum reversing inside a step alike; measured)."""
    early, mid, late = held_torque_rotation(ROBOT, EVENTS[1]["wrench"], (0.002, 0.006, 0.010))
    assert early < 1e-3 < mid < late and late > 0.01
    assert max(held_torque_rotation(ROBOT, [0.0] * 6, (0.002, 0.005, 0.010))) < 1e-5


def test_known_wrench_follows_the_event_table():
    np.testing.assert_array_equal(known_wrench(54.999), np.zeros(6))
    np.testing.assert_array_equal(known_wrench(55.0), [0, 0, -50, 0, 0, 0])
    np.testing.assert_array_equal(known_wrench(130.0), np.zeros(6))
    np.testing.assert_array_equal(known_wrench(150.0), [100, 0, 0, 0, 0, 0])
    assert known_wrench(154.9999)[0] == pytest.approx(100.0) and known_wrench(155.0)[0] == 0.0


def _push_run(tell: bool) -> tuple[float, list[int]]:
    """The scenario's loop with a -100 N push at 2 s: the peak rotation (deg) over the 0.5 s
    after it, and the cycles at which the step detector declared steps, observer on."""
    dt = ROBOT.sample_times.control
    drive, stack = circle_loop(
        ROBOT, {"events": [{"start": 2.0, "end": 9.0, "wrench": [-100.0, 0, 0, 0, 0, 0]}]}, 0
    )
    obs, plant = circle_observer(ROBOT, stack), simulated_plant(drive)
    det = WrenchStepDetector(obs)
    first, peak = int(round(OBSERVER_FROM_S / dt)), 0.0
    for k in range(2500):
        meas = drive.read()
        obs.correct(meas.motor_angles)
        told = det() if k >= first else None
        o = stack.update(meas, circle(k * dt), told if tell else None)
        drive.write(o.command)
        obs.predict(o.command.setpoints)
        if k >= 2000:
            peak = max(peak, float(_angle_deg(plant.state.pose[None, 3:])[0]))
    return peak, [first + c for c, _, _ in det.steps]


def test_the_observer_told_through_its_step_detector_cuts_what_a_push_turns():
    """``micarosi_disturbance_observed`` in a 2.5 s excerpt: the push is declared once, 2 or
    3 ms after its onset (the sample at cycle 2000 is the last before it), and told, the
    stack lets the platform turn by well under half of what it turns untold (0.118 against
    0.243 deg, measured)."""
    untold, declared = _push_run(tell=False)
    told, declared_told = _push_run(tell=True)
    assert len(declared) == 1 and 2002 <= declared[0] <= 2003 and declared_told == declared
    assert told < 0.5 * untold


def test_planned_transients_cut_what_an_observed_push_turns():
    """``micarosi_disturbance_planned``'s loop in a 2.6 s excerpt with the -100 N push at 2 s,
    against ``micarosi_disturbance_observed``'s: the push is declared once (3 samples after
    its onset), one plan is made and solved and re-planned on each of the
    :data:`PLANNED_REFINE` refits that follow (the observer's model replayed with the
    step), and over the second after the onset the platform turns by less than a tenth as
    much (0.0099 against 0.118 deg, measured: within the criterion's 0.01 deg at this
    step), the true tensions inside the limits.  The pose the stack is handed (the
    measurement less the plan's prediction) stays as quiet: 0.0063 deg at most; handed the
    force told in the same cycle, whose stretch the stack's compensation takes in only a
    cycle later (:meth:`TransientPlan.measurement`), it jumped to 0.072 deg (measured).
    With the declared force replaced by the true step (``micarosi_disturbance_planned_true``)
    the peak comes 6 ms after the onset and is lower, 0.0071 deg; with the detector's
    estimate it came 30 ms after, the stack's answer to the estimate's error (measured)."""
    events = [{"start": 2.0, "end": 9.0, "wrench": [-100.0, 0, 0, 0, 0, 0]}]
    runs = {
        name: _run(ROBOT, 0, None, None, known=False, observed=True, planned=name != "observed",
                   events=events, duration=2.6, true_steps=name == "true").metrics
        for name in ("observed", "planned", "true")
    }  # fmt: skip
    planned, observed, true = runs["planned"], runs["observed"], runs["true"]
    assert planned["plans"] == 1 and planned["plans_not_solved"] == 0
    assert planned["replans"] == PLANNED_REFINE
    assert planned["declared_steps"] == 1 and planned["false_alarms"] == 0
    assert planned["detected_after_ms"] == 3
    assert planned["event0_start_orient_deg"] < 0.1 * observed["event0_start_orient_deg"]
    assert planned["max_orient_error_fk_deg"] < 0.01
    assert ROBOT.tension.min <= planned["min_tension_N"] and planned["max_tension_N"] <= ROBOT.tension.max
    assert true["plans"] == 1 and true["replans"] == 0 and true["declared_steps"] == 1
    assert true["event0_start_peak_after_ms"] <= 10.0
    assert true["event0_start_orient_deg"] < min(0.008, planned["event0_start_orient_deg"])


def test_the_planned_loop_finds_a_push_in_the_motors_own_18_bit_encoders():
    """The planned excerpt with the encoders (and the observer's quantisation) at the
    motors' 18 bit instead of 2^20: the detector's floor is an angle (the model's
    mismatch), not a count, so the push is still declared once, within 3 samples, planned
    and re-planned on each refit, and the platform turns by 0.0135 deg (measured; 0.0099
    at 2^20: each quantum is four times the angle; 0.028 deg with one linear refit).  With
    the floor as 5 counts of the encoder, as it was, nothing was declared and the push
    turned it by 0.225 deg (measured)."""
    events = [{"start": 2.0, "end": 9.0, "wrench": [-100.0, 0, 0, 0, 0, 0]}]
    m = _run(ROBOT, 0, None, None, known=False, observed=True, planned=True, events=events, duration=2.6,
             counts_per_rev=MOTOR_COUNTS_PER_REV).metrics  # fmt: skip
    assert m["declared_steps"] == 1 and m["false_alarms"] == 0 and m["detected_after_ms"] <= 3
    assert m["plans"] == 1 and m["plans_not_solved"] == 0 and m["replans"] == PLANNED_REFINE
    assert m["event0_start_orient_deg"] < 0.03
    assert ROBOT.tension.min <= m["min_tension_N"] and m["max_tension_N"] <= ROBOT.tension.max


def test_the_true_step_is_counted_from_the_true_onset():
    """``micarosi_disturbance_planned_true``'s replacement force: declared a sample short of
    the onset (2 where the sample of cycle 2000 was the last before the push at 2 s), the
    true step is still the whole push, from its true onset; the payload's end, 4 samples
    back, reads +50 N; a declaration with no edge within the detector's window is no step."""
    T = np.arange(70000) * 1e-3
    push = [{"start": 2.0, "end": 9.0, "wrench": [-100.0, 0, 0, 0, 0, 0]}]
    for declared in (2, 3, 4):
        L, f = _true_step(T, 2003, push, declared, 4)
        assert L == 3
        np.testing.assert_allclose(f, [-100.0, 0, 0])
    L, f = _true_step(T, 61004, EVENTS, 3, 4)
    assert L == 4
    np.testing.assert_allclose(f, [0, 0, 50.0])
    L, f = _true_step(T, 30000, EVENTS, 3, 4)
    assert L == 3
    np.testing.assert_array_equal(f, np.zeros(3))
