"""The console's scene follows the published state: cable endpoints are the kinematics of
the pose, colours follow the tensions, unchanged states send nothing (a real viser
server on a free port, no browser)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cdpr.config import load_robot
from cdpr.kinematics import platform_points_world, pulley_geometry
from cdpr.rotations import rpy_to_matrix
from cdpr.telemetry import StateMessage
from console.scene import (
    ALARM_RGB,
    RobotScene,
    TensionScale,
    Trail,
    cable_segments,
    frame_edges,
    pose_wxyz,
    pulley_rings,
    tension_colors,
)

ROBOT = load_robot("micarosi")
F_MIN, F_MAX = ROBOT.tension.min, ROBOT.tension.max
SCALE = TensionScale(F_MIN, F_MAX)


def _state(
    pose: list[float], tensions: list[float] | None = None, seq: int = 1, ref: list[float] | None = None
) -> StateMessage:
    return StateMessage(
        robot=ROBOT.name,
        seq=seq,
        t=0.001 * seq,
        lifecycle="active",
        mode="torque",
        status="ok",
        pose=list(pose),
        rate=[0.0] * 6,
        reference=list(ref if ref is not None else pose),
        tensions=list(tensions if tensions is not None else [60.0] * ROBOT.m),
        lengths=[1.0] * ROBOT.m,
        pos_error=0.0,
        orient_error=0.0,
        lambda1=[10.0] * 6,
    )


@pytest.fixture(scope="module")
def server() -> Iterator[Any]:
    import contextlib
    import io

    import viser

    with contextlib.redirect_stdout(io.StringIO()):
        s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield s
    with contextlib.redirect_stdout(io.StringIO()):
        s.stop()


@pytest.fixture()
def scene(server: Any, monkeypatch: pytest.MonkeyPatch) -> RobotScene:
    return RobotScene(server, ROBOT)


class _Counter:
    """Counts the scene messages viser queues (what would go to the browsers)."""

    def __init__(self, server: Any, monkeypatch: pytest.MonkeyPatch) -> None:
        self.messages: list[Any] = []
        api = server.scene
        orig = api._queue_scene_message

        def spy(msg: Any) -> None:
            self.messages.append(msg)
            orig(msg)

        monkeypatch.setattr(api, "_queue_scene_message", spy)


POSE = [0.05, -0.03, 0.9, 0.04, -0.03, 0.1]


def test_cable_endpoints_are_the_kinematics_of_the_published_pose(scene: RobotScene) -> None:
    scene.update(_state(POSE), now=0.0)
    pts = np.asarray(scene.cables.points, dtype=float)
    g = pulley_geometry(np.array(POSE), ROBOT)
    B = platform_points_world(np.array(POSE), ROBOT)
    assert pts.shape == (ROBOT.m, 2, 3)
    np.testing.assert_allclose(pts[:, 0], g.contact_point, atol=1e-5)  # float32 on the wire
    np.testing.assert_allclose(pts[:, 1], B, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(pts[:, 1] - pts[:, 0], axis=1), g.free_length, atol=2e-5)
    # the platform frame carries the pose: its rotation is R_wp of (2.1)
    np.testing.assert_allclose(scene.platform.position, POSE[:3], atol=1e-12)
    import viser.transforms as vtf

    R = vtf.SO3(np.asarray(scene.platform.wxyz)).as_matrix()
    np.testing.assert_allclose(R, rpy_to_matrix(POSE[3:]), atol=1e-9)
    # and the platform points drawn in K_P land on B_i
    np.testing.assert_allclose(R @ ROBOT.b.T + np.asarray(POSE[:3])[:, None], B.T, atol=1e-9)


def test_a_new_pose_moves_the_cables_and_the_reference_ghost_separately(scene: RobotScene) -> None:
    ref = [0.1, 0.0, 0.85, 0.0, 0.0, 0.2]
    scene.update(_state(POSE, ref=ref), now=0.0)
    np.testing.assert_allclose(scene.reference.position, ref[:3])
    np.testing.assert_allclose(scene.reference.wxyz, pose_wxyz(ref), atol=1e-12)
    p2 = [0.0, 0.1, 0.8, 0.0, 0.0, 0.0]
    sent = scene.update(_state(p2, ref=ref, seq=2), now=0.1)
    assert {"platform", "cables"} <= sent and "reference" not in sent
    np.testing.assert_allclose(
        np.asarray(scene.cables.points)[:, 1], platform_points_world(np.array(p2), ROBOT), atol=1e-5
    )


def test_unchanged_state_sends_nothing_and_a_tension_change_only_the_colours(
    server: Any, scene: RobotScene, monkeypatch: pytest.MonkeyPatch
) -> None:
    scene.update(_state(POSE), now=0.0)
    spy = _Counter(server, monkeypatch)
    assert scene.update(_state(POSE, seq=2), now=0.01) == set()
    # a jitter far below a pixel is not resent either
    jitter = [v + 1e-6 for v in POSE]
    assert scene.update(_state(jitter, seq=3), now=0.02) == set()
    assert spy.messages == []
    f = [60.0] * ROBOT.m
    f[2] = 140.0
    assert scene.update(_state(jitter, f, seq=4), now=0.03) == {"colors"}
    assert len(spy.messages) == 1
    # labels are resent at most at label_hz and only when their rounded text changes
    sent = scene.update(_state(jitter, f, seq=5), now=1.0)
    assert sent == {"labels"}
    assert scene.update(_state(jitter, f, seq=6), now=2.0) == set()


def test_colours_follow_the_tensions() -> None:
    lo, hi = SCALE.safe_range
    f = np.linspace(lo + 0.1, hi - 0.1, 40)
    c = tension_colors(f, SCALE).astype(int)
    assert not np.any(np.all(c == ALARM_RGB.astype(int), axis=1))  # no alarm inside the safe band
    # low tensions are blue, the middle green, high amber: blue falls, red rises monotonically
    assert np.all(np.diff(c[:, 2]) <= 0) and np.all(np.diff(c[:, 0]) >= 0)
    assert c[0, 2] > c[0, 0] and c[-1, 0] > c[-1, 2]
    mid = tension_colors([0.5 * (F_MIN + F_MAX)], SCALE)[0].astype(int)
    assert mid[1] > mid[0] and mid[1] > mid[2]  # green
    # red near either limit, when slack, over the limit or unknown
    alarm = tension_colors([F_MIN - 1.0, F_MIN + 0.5, F_MAX - 0.5, F_MAX + 3.0, np.nan], SCALE)
    assert np.all(alarm == ALARM_RGB.astype(np.uint8))


def test_scene_cable_colours_are_the_tension_colours(scene: RobotScene) -> None:
    f = list(np.linspace(F_MIN - 2.0, F_MAX + 2.0, ROBOT.m))
    scene.update(_state(POSE, f), now=0.0)
    col = np.asarray(scene.cables.colors)
    assert col.shape == (ROBOT.m, 2, 3)
    np.testing.assert_array_equal(col[:, 0], tension_colors(f, SCALE))
    np.testing.assert_array_equal(col[:, 1], col[:, 0])
    assert np.all(col[0, 0] == ALARM_RGB) and np.all(col[-1, 0] == ALARM_RGB)  # slack, and over f_max


def test_a_non_finite_pose_keeps_the_last_geometry(scene: RobotScene) -> None:
    scene.update(_state(POSE), now=0.0)
    before = np.asarray(scene.cables.points).copy()
    sent = scene.update(_state([float("nan")] * 6, seq=2), now=0.1)
    assert "cables" not in sent and "platform" not in sent
    np.testing.assert_array_equal(np.asarray(scene.cables.points), before)


@settings(max_examples=40, deadline=None)
@given(
    x=st.floats(-0.3, 0.3),
    y=st.floats(-0.3, 0.3),
    z=st.floats(0.5, 1.2),
    r=st.floats(-0.2, 0.2),
    p=st.floats(-0.2, 0.2),
    w=st.floats(-0.3, 0.3),
)
def test_pulley_rings_pass_through_the_contact_points(
    x: float, y: float, z: float, r: float, p: float, w: float
) -> None:
    pose = np.array([x, y, z, r, p, w])
    rings = pulley_rings(pose, ROBOT, n=16).reshape(ROBOT.m, 16, 2, 3)
    seg = cable_segments(pose, ROBOT)
    rc = ROBOT.pulley_radii
    centre = rings[:, :, 0].mean(axis=1)
    # every ring point is r_C from its centre, the anchor a_i lies on the ring (the cable
    # enters there), and the contact point C_i does too
    np.testing.assert_allclose(
        np.linalg.norm(rings[:, :, 0] - centre[:, None], axis=2), np.repeat(rc[:, None], 16, 1), atol=1e-9
    )
    np.testing.assert_allclose(np.linalg.norm(ROBOT.a - centre, axis=1), rc, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(seg[:, 0] - centre, axis=1), rc, atol=1e-9)
    # the free cable is tangent to its pulley: (C - M) . (B - C) = 0
    tang = np.einsum("ij,ij->i", seg[:, 0] - centre, seg[:, 1] - seg[:, 0])
    np.testing.assert_allclose(tang, 0.0, atol=1e-9)


def test_frame_edges_span_the_anchors() -> None:
    e = frame_edges(ROBOT)
    assert e.shape == (12, 2, 3)
    lens = np.linalg.norm(e[:, 1] - e[:, 0], axis=1)
    span = ROBOT.a.max(0) - ROBOT.a.min(0)
    assert sorted(np.round(lens, 9)) == sorted(np.round(np.repeat(span, 4), 9))


def test_trail_keeps_steps_and_fades_to_the_background() -> None:
    tr = Trail(max_points=5, min_step=1e-3)
    assert tr.add([0, 0, 0]) and not tr.add([0, 0, 5e-4]) and tr.add([0, 0, 2e-3])
    for k in range(10):
        tr.add([0.01 * k, 0, 0])
    seg, col = tr.segments()
    assert seg.shape == (4, 2, 3) and len(tr.points) == 5
    np.testing.assert_allclose(seg[-1, 1], [0.09, 0, 0])
    bright = col.astype(int).sum(axis=2)
    assert bright[0, 0] > bright[-1, 1]  # oldest nearest the (light) background


def test_workspace_mesh_is_sent_once_and_the_toggle_only_flips_visibility(
    server: Any, scene: RobotScene, monkeypatch: pytest.MonkeyPatch
) -> None:
    verts = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]])
    spy = _Counter(server, monkeypatch)
    scene.set_workspace(verts, faces, visible=False)
    n_mesh = len(spy.messages)
    assert n_mesh >= 1
    for v in (True, False, True, True):
        scene.set_workspace_visible(v)
    kinds = [type(m).__name__ for m in spy.messages[n_mesh:]]
    assert kinds == ["SetSceneNodeVisibilityMessage"] * 3, kinds
    scene.update(_state(POSE), now=0.0)
    assert not any("Mesh" in type(m).__name__ for m in spy.messages[n_mesh:])
