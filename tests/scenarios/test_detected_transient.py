"""``micarosi_detected_transient``: the encoder estimate of a step told to the stack and a
transient planned on it (the whole question is ``cdpr scenario run
micarosi_detected_transient``)."""

from __future__ import annotations

import numpy as np
import pytest

from cdpr.config import load_robot
from scenarios.closed_loop_transient import _Loop
from scenarios.detected_transient import (
    BasisTransient,
    DetectedTransient,
    Reading,
    _plot,
    detected_transient,
    refined_telling,
)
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


def test_the_refining_detector_converges_on_the_step_through_the_stacks_reaction() -> None:
    """Gauss-Newton about each cycle's estimate, over every residual since the onset, while
    the stack acts on the previous estimates: within 3 N 5 ms after the onset, 0.5 N at
    12 ms (the 2 ms estimate is 17 N off: the stiction it does not know)."""
    w = np.asarray(STEPS["push"], dtype=float)
    r = refined_telling(ROBOT, STEPS["push"], refine_for=0.01, check=0.03)
    assert r.estimates.shape == (11, 6) and np.all(r.estimates[:, 3:] == 0.0)
    err = r.force_error_N()
    assert err[0] > 10.0 and err[3] < 3.0 and err[-1] < 0.5
    # told the true wrench from the same cycle: the loop of closed_loop_transient, to the bit
    exact = _Loop(ROBOT, w, KNOWN_AFTER_S, 8.0, 0.03, 0).run(None, 30).peak_deg
    assert r.exact_orient_deg == exact
    assert r.orient_trace_deg.shape == r.exact_trace_deg.shape == (30,)
    assert r.orient_deg == r.orient_trace_deg.max() and r.exact_orient_deg == r.exact_trace_deg.max()
    assert ROBOT.tension.min <= r.min_tension_N < r.max_tension_N <= ROBOT.tension.max


def test_a_transient_policy_sees_the_cycle_and_the_estimate_and_a_zero_one_changes_nothing(tmp_path) -> None:
    seen: list[tuple[int, float]] = []

    def zero(j: int, estimate: np.ndarray) -> np.ndarray:
        seen.append((j, float(estimate[0])))
        return np.zeros(ROBOT.m)

    kw = {"refine_for": 0.003, "check": 0.01}
    plain = refined_telling(ROBOT, STEPS["push"], **kw)
    policed = refined_telling(ROBOT, STEPS["push"], transient=zero, **kw)
    assert (policed.orient_deg, policed.exact_orient_deg) == (plain.orient_deg, plain.exact_orient_deg)
    np.testing.assert_array_equal(policed.estimates, plain.estimates)
    path = _plot({"push": policed}, {"push": plain}, ROBOT.sample_times.control, tmp_path / "fig")
    assert path == tmp_path / "fig" / "micarosi_detected_transient.png" and path.stat().st_size > 10_000
    js = [j for j, _ in seen]
    assert js == list(range(10)) * 2  # the refined run, then the exact one
    assert [e for _, e in seen[:4]] == plain.estimates[:4, 0].tolist()  # the estimate just told


def test_the_basis_transient_scales_each_axis_plan_by_the_estimate() -> None:
    rng = np.random.default_rng(3)
    torques = rng.normal(size=(3, 5, ROBOT.m))
    b = BasisTransient(np.array([-100.0, -100.0, -50.0]), torques)
    est = np.array([-50.0, 10.0, -50.0, 7.0, 7.0, 7.0])  # the torque is not read
    np.testing.assert_allclose(b(2, est), 0.5 * torques[0, 2] - 0.1 * torques[1, 2] + torques[2, 2])
    assert np.all(b(5, est) == 0.0)  # after the plans' horizon
    with pytest.raises(ValueError, match="along y alone"):
        bad = {"x": [-1.0, 0, 0, 0, 0, 0], "y": [1.0, 1.0, 0, 0, 0, 0], "z": [0, 0, 1.0, 0, 0, 0]}
        BasisTransient.plan(ROBOT, bad)  # checked before the x plan is made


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


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"known_after": 0.0}, "known_after"),
        ({"refine_for": -0.001}, "refine_for"),
        ({"check": 0.0}, "check"),
        ({"onset": 2.0}, "onset"),
        ({"wrench": [1.0, float("inf"), 0, 0, 0, 0]}, "wrench"),
    ],
)
def test_bad_refining_arguments_are_named(kwargs: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        refined_telling(ROBOT, **{"wrench": STEPS["push"], **kwargs})
