"""``micarosi_step_detection``: the exact-state encoder predictor's floor and its estimate of
the steps (the whole lap is ``cdpr scenario run micarosi_step_detection``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdpr.config import load_robot
from scenarios.runner import get
from scenarios.step_detection import StepDetection, _plot, step_detection
from scenarios.step_transient import STEPS

ROBOT = load_robot("micarosi")


@pytest.fixture(scope="module")
def sliding() -> StepDetection:
    """6-7 s of the circle, where every drum slides: the identified friction is the whole of it."""
    return step_detection(ROBOT, floor_from=6.0, window=1.0, horizon=0.003)


def test_where_the_drums_slide_the_predictor_is_exact_to_the_encoders_rounding(
    sliding: StepDetection,
) -> None:
    assert sliding.floor.shape == (997, 3, ROBOT.m)
    np.testing.assert_allclose(sliding.times[[0, -1]], [6.0, 6.996])
    # measured (whole counts) minus predicted (the model's angle): a uniform rounding error
    assert np.abs(sliding.floor).max() < 1.1
    rms = np.sqrt(np.mean(sliding.floor**2, axis=(0, 2)))
    np.testing.assert_allclose(rms, 1 / math.sqrt(12), rtol=0.05)
    assert sliding.floor_force_max()[1] < 5.0  # N, 2 ms ahead


def test_the_steps_are_estimated_from_the_residuals_2_ms_after_the_onset(sliding: StepDetection) -> None:
    for name, w in STEPS.items():
        force = float(np.linalg.norm(w[:3]))
        r = np.abs(sliding.residuals[name]).max(axis=1)
        assert r[0] < 10 < r[1] < r[2]  # counts: the step reaches the drums through the cables
        along, error = sliding.along(name), sliding.error(name)
        assert 0.9 * force < along[1] < 1.3 * force and error[1] < 0.5 * force  # the scenario's criterion
        assert abs(along[2] - force) < 0.15 * force  # 3 ms: within 15 % along the step
        assert sliding.margin(name)[1] > 10  # far above the sliding floor
        # read force-only (the torque taken as zero, as it is): no torque to tell the
        # stack, and 3 ms after the onset within 10 % along the step, nearer along it than
        # the full and as near overall (the payload's 5.8 against 5.0 N, the push's 2.1
        # against 4.0 N; measured)
        only = sliding.force_estimates[name]
        assert np.all(only[:, 3:] == 0.0)
        assert abs(sliding.along(name, force_only=True)[2] - force) < 0.1 * force
        assert abs(sliding.along(name, force_only=True)[2] - force) < abs(along[2] - force)
        assert sliding.error(name, force_only=True)[2] < 0.15 * force
        assert sliding.margin(name, force_only=True)[1] > 10
    # a step the other way is estimated the other way, as large
    opposite = step_detection(
        ROBOT, {"pull": [100.0, 0, 0, 0, 0, 0]}, floor_from=6.0, window=0.01, horizon=0.003
    )
    assert opposite.along("pull")[2] == pytest.approx(sliding.along("push")[2], rel=0.1)
    assert opposite.estimates["pull"][2, 0] > 0 > sliding.estimates["push"][2, 0]


def test_the_encoders_see_a_torque_through_the_force_columns_too(sliding: StepDetection) -> None:
    """The full estimate's torque, which the steps do not have, is its force/torque overlap:
    the columns of ``S_j`` are not orthogonal, so the force's error leaks into it."""
    for name in STEPS:
        force_sv, torque_sv = sliding.singular_values(name)
        assert np.all(np.diff(force_sv[:, 0]) > 0)  # the step shows more with every sample
        overlap = sliding.overlap_deg(name)
        assert np.all((20.0 < overlap) & (overlap < 80.0))
        assert np.linalg.norm(sliding.estimates[name][1, 3:]) > 1.0  # N m, of none


def test_near_the_drums_reversals_stiction_raises_the_floor() -> None:
    r = step_detection(ROBOT, floor_from=7.6, window=0.4, horizon=0.002)
    assert np.abs(r.floor[:, 1]).max() > 5  # counts, 2 ms ahead: far beyond the rounding
    assert r.floor_force_max()[1] > 20  # N


def test_bad_arguments_are_named() -> None:
    for kwargs, match in (
        ({"horizon": 0.0025}, "horizon"),
        ({"horizon": 0.0}, "horizon"),
        ({"onset": 3.0}, "onset"),
        ({"floor_from": 4.0}, "floor_from"),
        ({"window": 0.003}, "window"),
        ({"window": math.nan}, "window"),
        ({"steps": {"torque only": [0.0, 0, 0, 1.0, 0, 0]}}, "torque only"),
        ({"steps": {"short": [1.0, 2.0]}}, "short"),
    ):
        with pytest.raises(ValueError, match=match):
            step_detection(ROBOT, **kwargs)  # type: ignore[arg-type]


def test_scenario_is_registered_and_plots(sliding: StepDetection, tmp_path) -> None:
    assert get("micarosi_step_detection").default_robot == "micarosi"
    path = _plot(sliding, ROBOT.sample_times.control, tmp_path / "fig")
    assert path == tmp_path / "fig" / "micarosi_step_detection.png" and path.stat().st_size > 10_000
