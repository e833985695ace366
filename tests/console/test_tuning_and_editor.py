"""Slider <-> ``PUT /gains`` mapping and the waypoint editor's format (no service)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from console.tuning import SLIDERS, ShownValues, apply_slider, mu, same_gains, slider_range, slider_values
from console.waypoints import (
    EditorError,
    circle_points,
    format_points,
    parse_points,
    preview_path,
    trajectory_request,
)

GAINS = {
    "lam": [10.0, 11.0, 12.0, 20.0, 20.0, 20.0],
    "lambda1_min": [10.0, 10.0, 10.0, 4.0, 4.0, 4.0],
    "epsilon": 0.75,
    "mu_scale": 1.0,
    "omega": [21.2] * 6,
    "eta": [1.0] * 6,
    "boundary_layer": [0.0] * 6,
    "differentiator_L": 100.0,
    "axial_damping": 0.0,
    "tension_reference": "mean",
    "drum_inertia": False,
    "stretch_compensation": False,
    "friction_feedforward": False,
    "friction_compensation": False,
    "friction_lambda1": 50.0,
    "friction_lambda2": 45.0,
}


def test_every_tunable_field_of_the_service_has_a_slider() -> None:
    from server.api import GainsModel  # the test may look at the service; the console may not

    # dropdown, checkboxes
    switches = {
        "tension_reference", "drum_inertia", "stretch_compensation", "friction_feedforward",
        "friction_compensation",
    }  # fmt: skip
    assert {s.field for s in SLIDERS} == set(GainsModel.model_fields) - switches
    for s in SLIDERS:
        assert 0 <= s.lo < s.hi and s.step > 0
        if s.axes is not None:
            assert s.axes in ((0, 3), (3, 6))
        # every slider position is one the service accepts
        info = GainsModel.model_fields[s.field]
        for bound in info.metadata:
            if hasattr(bound, "gt"):
                assert s.lo > bound.gt
            if hasattr(bound, "le"):
                assert s.hi <= bound.le


def test_a_field_the_service_lacks_has_no_slider_value() -> None:
    old = {k: v for k, v in GAINS.items() if k != "mu_scale"}
    assert "mu_scale" not in slider_values(old) and "epsilon" in slider_values(old)


def test_slider_values_show_the_group_mean_and_a_move_sets_the_whole_group() -> None:
    v = slider_values(GAINS)
    assert v["lam.trans"] == pytest.approx(11.0) and v["lam.rot"] == pytest.approx(20.0)
    assert v["epsilon"] == 0.75
    g = apply_slider(GAINS, "lam.trans", 15.5)
    assert g["lam"] == [15.5, 15.5, 15.5, 20.0, 20.0, 20.0]
    assert GAINS["lam"][0] == 10.0  # the input is not modified
    assert {k: g[k] for k in g if k != "lam"} == {k: GAINS[k] for k in GAINS if k != "lam"}
    g = apply_slider(g, "axial_damping", 250.0)
    assert g["axial_damping"] == 250.0 and isinstance(g["axial_damping"], float)
    with pytest.raises(KeyError):
        apply_slider(GAINS, "mu", 1.0)


@settings(max_examples=50, deadline=None)
@given(st.sampled_from([s.key for s in SLIDERS]), st.floats(0.01, 1e4))
def test_apply_then_read_back_gives_the_slider_value(key: str, value: float) -> None:
    assert slider_values(apply_slider(GAINS, key, value))[key] == pytest.approx(value)


def test_same_gains_and_the_slider_range_widening() -> None:
    assert same_gains(GAINS, dict(GAINS))
    assert not same_gains(GAINS, apply_slider(GAINS, "eta.rot", 2.0))
    assert not same_gains(GAINS, {**GAINS, "tension_reference": "upper"})
    assert not same_gains(GAINS, None) and same_gains(None, None)
    spec = next(s for s in SLIDERS if s.key == "omega.trans")
    assert slider_range(spec, 5e4) == (spec.lo, 5e4)
    assert slider_range(spec, 50.0) == (spec.lo, spec.hi)


def test_mu_is_four_lambda1_te() -> None:
    assert mu([10.0, 4.0], 0.001) == pytest.approx([0.04, 0.016])  # thesis (3.34)
    assert mu([10.0], 0.001, scale=2.5) == pytest.approx([0.1])


def test_editor_parses_degrees_to_radians_and_names_bad_lines() -> None:
    text = "# t, x, y, z, r, p, y\n0, 0, 0, 0.85, 0, 0, 0\n\n2.5 0.05 0 0.85 0 0 90  # comment\n"
    t, p = parse_points(text)
    np.testing.assert_allclose(t, [0.0, 2.5])
    np.testing.assert_allclose(p[1], [0.05, 0, 0.85, 0, 0, math.pi / 2])
    with pytest.raises(EditorError, match="line 2: expected 7 numbers"):
        parse_points("0,0,0,0.85,0,0,0\n1,0,0,0.85,0,0")
    with pytest.raises(EditorError, match="line 1: not numbers"):
        parse_points("0, a, 0, 0.85, 0, 0, 0")
    with pytest.raises(EditorError, match="line 1: numbers must be finite"):
        parse_points("0, nan, 0, 0.85, 0, 0, 0")
    with pytest.raises(EditorError, match="no points"):
        parse_points("# nothing\n")


def test_format_and_parse_round_trip_and_the_request_body() -> None:
    t = np.array([0.0, 1.5, 4.0])
    p = np.array([[0, 0, 0.85, 0, 0, 0], [0.05, 0.01, 0.9, 0.1, 0, -0.05], [0, 0, 0.85, 0, 0, 0]])
    t2, p2 = parse_points(format_points(t, p))
    np.testing.assert_allclose(t2, t)
    np.testing.assert_allclose(p2, p, atol=1e-4)
    body = trajectory_request(format_points(t, p), "waypoints", "stop", "step")
    assert body["kind"] == "waypoints" and body["style"] == "stop" and body["name"] == "step"
    assert len(body["poses"]) == 3 and all(len(q) == 6 for q in body["poses"])
    samples = trajectory_request(format_points(t, p), "samples")
    assert "style" not in samples  # the service refuses style with samples
    with pytest.raises(EditorError, match="style"):
        trajectory_request(format_points(t, p), "waypoints", "wiggly")


def test_preview_passes_through_the_waypoints() -> None:
    p = np.array(
        [[0, 0, 0.85, 0, 0, 0], [0.1, 0, 0.85, 0, 0, 0], [0.1, 0.1, 0.9, 0, 0, 0], [0, 0.1, 0.85, 0, 0, 0]]
    )
    path = preview_path(p, "waypoints", "smooth", per_segment=10)
    for q in p[:, :3]:
        assert np.min(np.linalg.norm(path - q, axis=1)) < 1e-12
    np.testing.assert_allclose(preview_path(p, "waypoints", "stop"), p[:, :3])


def test_circle_starts_at_the_pose_and_is_the_thesis_circle() -> None:
    start = [0.02, -0.01, 0.85, 0.0, 0.01, 0.0]
    t, p = circle_points(start, radius=0.15, omega=0.5)
    np.testing.assert_allclose(p[0], start, atol=1e-12)
    centre = np.array([start[0], start[1] + 0.15])
    np.testing.assert_allclose(np.linalg.norm(p[:, :2] - centre, axis=1), 0.15, atol=1e-12)
    assert t[-1] == pytest.approx(2 * math.pi / 0.5, abs=0.05)
    np.testing.assert_allclose(p[:, 2:], np.tile(start[2:], (len(t), 1)))
    with pytest.raises(EditorError):
        circle_points([0.0] * 5)


def test_showing_the_applied_gains_keeps_a_move_whose_callback_has_not_run() -> None:
    """Two quick steps of a slider (10 -> 10.5 -> 11): the first is applied and shown back
    while the browser's second value is already on the control but its callback has not
    read it yet; showing 10.5 must not overwrite 11, and once the callback has recorded 11
    the service's values are shown again."""
    handle = SimpleNamespace(value=10.0)
    shown = ShownValues()
    assert shown.show(handle, "lam_trans", 10.0) and handle.value == 10.0
    handle.value = 10.5  # first step: viser sets the value, then the callback runs
    shown.record("lam_trans", 10.5)
    handle.value = 11.0  # second step arrives; its callback is still queued
    assert not shown.show(handle, "lam_trans", 10.5)  # the first step's echo
    assert handle.value == 11.0
    shown.record("lam_trans", 11.0)  # the second callback
    assert shown.show(handle, "lam_trans", 11.0) and handle.value == 11.0
    assert shown.show(handle, "lam_trans", 12.0) and handle.value == 12.0  # the service's own change
    other = SimpleNamespace(value="mean")
    assert shown.show(other, "tension_reference", "upper") and other.value == "upper"  # keys apart
