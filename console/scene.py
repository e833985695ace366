"""The 3D scene of the console: frame, anchors, pulleys, platform, cables, reference
ghost, trail, planned path and the wrench-feasible workspace surface.

The geometry is plain functions on arrays (:func:`cable_segments`,
:func:`pulley_rings`, :func:`tension_colors`, ...), computed with :mod:`cdpr.kinematics`
from the *published* pose, so what the operator sees is the model's cable geometry of
the estimate the controller uses.  :class:`RobotScene` owns the viser handles and sends

* once: the frame edges, anchors and their labels, the platform body and its points
  (children of the platform frame, in ``K_P``), the ghost body, and the workspace mesh
  (when it is ready);
* per rendered frame, only what changed: the platform and reference frame poses
  (position + quaternion), the cable segments and colours, the pulley rings (they
  swivel with the cables); the trail at most ``trail_hz``; the cable tension labels at
  most ``label_hz`` and only when the rounded value changes.

viser handles skip assignments of unchanged values themselves; :meth:`RobotScene.update`
additionally skips whole parts whose inputs did not change -- a pose counts as unchanged
while it stays within ``pose_tolerance`` (50 um, 50 urad) of the one last sent, so a
holding robot costs the browser no redraws -- and returns which parts it sent, which
the tests use.

Frames: everything is drawn in the world frame ``K_W`` of the robot file (z up), metres.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from cdpr.config import RobotConfig
from cdpr.kinematics import platform_points_world, pulley_geometry
from cdpr.rotations import rpy_to_matrix
from cdpr.telemetry import StateMessage
from cdpr.types import FloatArray

__all__ = [
    "TensionScale",
    "cable_segments",
    "pulley_rings",
    "tension_colors",
    "pose_wxyz",
    "frame_edges",
    "Trail",
    "RobotScene",
]

U8Array = npt.NDArray[np.uint8]

#: colours of the tension scale (RGB): low end, middle, high end of the safe band, alarm
LOW_RGB = np.array([40, 90, 220], dtype=float)
MID_RGB = np.array([40, 170, 90], dtype=float)
HIGH_RGB = np.array([235, 170, 20], dtype=float)
ALARM_RGB = np.array([230, 20, 20], dtype=float)
#: colours of the other parts
FRAME_RGB = (110, 110, 120)
PULLEY_RGB = (70, 70, 80)
TRAIL_RGB = np.array([255, 110, 0], dtype=float)
BACKGROUND_RGB = np.array([250, 250, 250], dtype=float)
PLANNED_RGB = (150, 60, 200)


@dataclass(frozen=True)
class TensionScale:
    """The cable colour scale, N.

    A tension inside ``[f_min + w, f_max - w]`` (``w = warn_fraction (f_max - f_min)``)
    is coloured continuously blue (``f_min + w``) -> green (middle) -> amber
    (``f_max - w``); within ``w`` of either limit, outside the limits (a cable going
    slack, or over ``f_max``) or not finite, it is red.
    """

    f_min: float
    f_max: float
    warn_fraction: float = 0.05

    @property
    def warn_band(self) -> float:
        """Width ``w`` of the red band at either limit, N."""
        return self.warn_fraction * (self.f_max - self.f_min)

    @property
    def safe_range(self) -> tuple[float, float]:
        """``(f_min + w, f_max - w)``: the tensions coloured blue to amber, N."""
        return self.f_min + self.warn_band, self.f_max - self.warn_band

    def legend_html(self) -> str:
        """An HTML colour bar of the scale with its limits, for the GUI panel."""
        lo, hi = self.safe_range

        def css(c: FloatArray) -> str:
            return f"rgb({int(c[0])},{int(c[1])},{int(c[2])})"

        w = 100.0 * self.warn_fraction
        grad = (
            f"linear-gradient(to right, {css(ALARM_RGB)} 0%, {css(ALARM_RGB)} {w:.1f}%, "
            f"{css(LOW_RGB)} {w:.1f}%, {css(MID_RGB)} 50%, {css(HIGH_RGB)} {100 - w:.1f}%, "
            f"{css(ALARM_RGB)} {100 - w:.1f}%, {css(ALARM_RGB)} 100%)"
        )
        return (
            '<div style="font-size:0.8em;padding:2px 0">'
            "<div>cable tension (red: near a limit, slack or over)</div>"
            f'<div style="height:10px;border-radius:3px;background:{grad}"></div>'
            '<div style="display:flex;justify-content:space-between">'
            f"<span>{self.f_min:g} N</span><span>{lo:.3g}</span><span>{hi:.4g}</span>"
            f"<span>{self.f_max:g} N</span></div></div>"
        )


def tension_colors(tensions: npt.ArrayLike, scale: TensionScale) -> U8Array:
    """RGB colours (m, 3) uint8 of the cable tensions ``tensions`` (m,) N on ``scale``
    (see :class:`TensionScale`)."""
    f = np.asarray(tensions, dtype=float)
    lo, hi = scale.safe_range
    s = np.clip((f - lo) / max(hi - lo, 1e-12), 0.0, 1.0)[:, None]
    first = LOW_RGB + (MID_RGB - LOW_RGB) * np.clip(2.0 * s, 0.0, 1.0)
    second = MID_RGB + (HIGH_RGB - MID_RGB) * np.clip(2.0 * s - 1.0, 0.0, 1.0)
    rgb = np.where(s <= 0.5, first, second)
    alarm = ~np.isfinite(f) | (f < lo) | (f > hi)
    rgb[alarm] = ALARM_RGB
    return np.rint(rgb).astype(np.uint8)


def _has_pulleys(robot: RobotConfig) -> bool:
    return bool(np.any(robot.pulley_radii > 0))


def cable_segments(pose: npt.ArrayLike, robot: RobotConfig) -> FloatArray:
    """The free cables as segments (m, 2, 3), m, in ``K_W``: from where each cable
    leaves the frame -- the pulley contact point ``C_i`` of the extended kinematics,
    thesis (2.2)--(2.5), or the anchor ``a_i`` when the robot has no pulleys -- to the
    platform point ``B_i = r + R_wp b_i``."""
    x = np.asarray(pose, dtype=float)
    B = platform_points_world(x, robot)
    start = pulley_geometry(x, robot).contact_point if _has_pulleys(robot) else robot.a
    return np.stack([start, B], axis=1)


def pulley_rings(pose: npt.ArrayLike, robot: RobotConfig, n: int = 16) -> FloatArray:
    """The pulleys as circles of ``n`` segments each, (m n, 2, 3), m, in ``K_W``.

    Pulley ``i`` swivels about its axis ``z_A`` towards its cable: its centre is
    ``M_i = a_i + r_C e_p`` with ``e_p`` the unit component of ``B_i - a_i`` across the
    axis (thesis Fig. 2.2), and it lies in the plane of ``e_p`` and ``z_A``."""
    x = np.asarray(pose, dtype=float)
    a, z, rc = robot.a, robot.pulley_axes, robot.pulley_radii
    v = platform_points_world(x, robot) - a
    vp = v - np.sum(v * z, axis=1, keepdims=True) * z
    norm = np.linalg.norm(vp, axis=1, keepdims=True)
    ep = np.divide(vp, norm, out=np.zeros_like(vp), where=norm > 1e-12)
    M = a + rc[:, None] * ep
    phi = np.linspace(0.0, 2.0 * np.pi, n + 1)
    ring = (
        M[:, None, :]
        + rc[:, None, None] * np.cos(phi)[None, :, None] * ep[:, None, :]
        + rc[:, None, None] * np.sin(phi)[None, :, None] * z[:, None, :]
    )  # (m, n + 1, 3)
    return np.stack([ring[:, :-1], ring[:, 1:]], axis=2).reshape(-1, 2, 3)


def pose_wxyz(pose: npt.ArrayLike) -> FloatArray:
    """The unit quaternion ``(w, x, y, z)`` of the orientation ``R_wp`` of ``pose``
    (roll-pitch-yaw, thesis (2.1)), with ``w >= 0``."""
    import viser.transforms as vtf

    q = np.asarray(vtf.SO3.from_matrix(rpy_to_matrix(np.asarray(pose, dtype=float)[3:6])).wxyz, dtype=float)
    return q if q[0] >= 0 else -q


def frame_edges(robot: RobotConfig) -> FloatArray:
    """The 12 edges (12, 2, 3) of the anchors' bounding box: the robot's frame, m."""
    lo, hi = robot.a.min(axis=0), robot.a.max(axis=0)
    c = np.array([[(hi if (k >> j) & 1 else lo)[j] for j in range(3)] for k in range(8)])
    edges = [(i, i | (1 << j)) for i in range(8) for j in range(3) if not (i >> j) & 1]
    return np.array([[c[i], c[k]] for i, k in edges])


class Trail:
    """The path the platform origin travelled: the last ``max_points`` positions at
    least ``min_step`` m apart, drawn as segments fading from the trail colour (newest)
    to the background (oldest)."""

    def __init__(self, max_points: int = 600, min_step: float = 1e-3) -> None:
        self.points: deque[FloatArray] = deque(maxlen=max_points)
        self.min_step = min_step
        self.version = 0

    def add(self, position: npt.ArrayLike) -> bool:
        """Append ``position`` (3,) m if it moved ``min_step`` from the last; whether it did."""
        p = np.asarray(position, dtype=float)
        if not np.all(np.isfinite(p)):
            return False
        if self.points and np.linalg.norm(p - self.points[-1]) < self.min_step:
            return False
        self.points.append(p.copy())
        self.version += 1
        return True

    def clear(self) -> None:
        """Forget the path."""
        self.points.clear()
        self.version += 1

    def segments(self) -> tuple[FloatArray, U8Array]:
        """Segments (k, 2, 3) m and their per-vertex colours (k, 2, 3) uint8; at least one
        (degenerate) segment so the handle always has data."""
        pts = np.array(self.points) if len(self.points) >= 2 else np.zeros((2, 3))
        seg = np.stack([pts[:-1], pts[1:]], axis=1)
        n = len(pts)
        age = np.linspace(1.0, 0.0, n)[:, None]  # 1: oldest, 0: newest
        fade = age**1.5
        rgb = TRAIL_RGB * (1 - fade) + BACKGROUND_RGB * fade
        col = np.rint(np.stack([rgb[:-1], rgb[1:]], axis=1)).astype(np.uint8)
        return seg, col


def _platform_box(robot: RobotConfig) -> tuple[FloatArray, FloatArray]:
    """Centre (3,) and dimensions (3,) in ``K_P`` of the box around the platform points, m."""
    lo, hi = robot.b.min(axis=0), robot.b.max(axis=0)
    return (lo + hi) / 2.0, np.maximum(hi - lo, 0.01)


class RobotScene:
    """The viser scene of one robot; :meth:`update` follows a state message.

    Parameters
    ----------
    server : the ``viser.ViserServer``
    robot : the robot file (from the service's ``GET /robot``)
    trail_hz, label_hz : most often the trail / the tension labels are resent, Hz
    pose_tolerance : a pose (or reference) that moved less than this in every coordinate
        (m, rad) since it was last sent is not resent -- a holding platform jitters by
        micrometres, far below a pixel, and would otherwise make the browser redraw
        every frame
    """

    def __init__(
        self,
        server: Any,
        robot: RobotConfig,
        *,
        trail_hz: float = 10.0,
        label_hz: float = 5.0,
        pose_tolerance: float = 5e-5,
    ) -> None:
        self.server = server
        self.pose_tolerance = pose_tolerance
        self.robot = robot
        self.scale = TensionScale(robot.tension.min, robot.tension.max)
        self.trail = Trail()
        self._trail_period = 1.0 / trail_hz
        self._label_period = 1.0 / label_hz
        self._trail_sent = (-1, -math.inf)  # (trail version, monotonic time)
        self._labels_sent = -math.inf
        self._last_pose: FloatArray | None = None
        self._last_ref: FloatArray | None = None
        self._last_tensions: FloatArray | None = None
        self.workspace: Any = None
        sc = server.scene
        m = robot.m
        sc.set_up_direction("+z")
        sc.configure_default_lights(
            enabled=True, cast_shadow=False
        )  # shadows cost a software renderer dearly
        span = float(np.max(robot.a.max(0) - robot.a.min(0)))
        centre = (robot.a.max(0) + robot.a.min(0)) / 2.0
        sc.add_grid(
            "/floor",
            width=1.6 * span,
            height=1.6 * span,
            cell_size=0.1,
            section_size=0.5,
            position=(float(centre[0]), float(centre[1]), float(robot.a[:, 2].min())),
        )
        sc.add_line_segments("/frame/edges", frame_edges(robot), FRAME_RGB, thickness=0.006)
        sc.add_point_cloud("/frame/anchors", robot.a, (20, 20, 30), point_size=0.03, point_shape="circle")
        for i in range(m):
            sc.add_label(f"/frame/anchor_labels/{i + 1}", f"a{i + 1}", position=tuple(robot.a[i]))
        pose0 = np.r_[centre[0], centre[1], (robot.workspace.min[2] + robot.workspace.max[2]) / 2, 0, 0, 0]
        self.has_pulleys = _has_pulleys(robot)
        self.pulleys = sc.add_line_segments(
            "/frame/pulleys",
            pulley_rings(pose0, robot),
            PULLEY_RGB,
            thickness=0.004,
            visible=self.has_pulleys,
        )
        # the platform: a frame with axes; body and points are children, in K_P, sent once
        box_c, box_d = _platform_box(robot)
        self.platform = sc.add_frame("/platform", axes_length=0.15, axes_radius=0.006)
        sc.add_box(
            "/platform/body",
            color=(120, 160, 200),
            dimensions=tuple(box_d),
            position=tuple(box_c),
            opacity=0.3,
            cast_shadow=False,
            receive_shadow=False,
        )
        sc.add_point_cloud("/platform/points", robot.b, (20, 20, 30), point_size=0.025, point_shape="circle")
        # the reference pose as a ghost
        self.reference = sc.add_frame("/reference", axes_length=0.1, axes_radius=0.003, origin_radius=0.006)
        sc.add_box(
            "/reference/ghost",
            color=(180, 180, 190),
            dimensions=tuple(box_d),
            position=tuple(box_c),
            opacity=0.18,
            cast_shadow=False,
            receive_shadow=False,
        )
        seg = cable_segments(pose0, robot)
        self.cables = sc.add_line_segments(
            "/cables",
            seg,
            np.repeat(tension_colors(np.full(m, np.nan), self.scale)[:, None], 2, 1),
            thickness=3.0,
            thickness_units="screen",
        )
        self.labels = [
            sc.add_label(f"/cable_labels/{i + 1}", "", position=tuple(seg[i].mean(0)), visible=False)
            for i in range(m)
        ]
        self._label_text = [""] * m
        tseg, tcol = self.trail.segments()
        self.trail_handle = sc.add_line_segments(
            "/trail", tseg, tcol, thickness=5.0, thickness_units="screen"
        )
        self.planned = sc.add_line_segments(
            "/planned",
            np.zeros((1, 2, 3)),
            PLANNED_RGB,
            thickness=1.5,
            thickness_units="screen",
            visible=False,
        )
        self.planned_points = sc.add_point_cloud(
            "/planned_points",
            np.zeros((1, 3)),
            PLANNED_RGB,
            point_size=0.02,
            point_shape="diamond",
            visible=False,
        )
        self.show_labels = True

    # -- per state ------------------------------------------------------------------------
    def update(self, state: StateMessage, now: float | None = None) -> set[str]:
        """Follow ``state``; returns the names of the parts that were sent (empty when
        nothing changed): ``platform``, ``reference``, ``cables``, ``colors``,
        ``pulleys``, ``trail``, ``labels``."""
        now = time.monotonic() if now is None else now
        sent: set[str] = set()
        pose = np.asarray(state.pose, dtype=float)
        ref = np.asarray(state.reference, dtype=float)
        f = np.asarray(state.tensions, dtype=float)
        pose_ok = pose.shape == (6,) and bool(np.all(np.isfinite(pose)))
        if pose_ok and (self._last_pose is None or self._moved(pose, self._last_pose)):
            self._last_pose = pose.copy()
            self.platform.position = tuple(pose[:3])
            self.platform.wxyz = tuple(pose_wxyz(pose))
            self.cables.points = cable_segments(pose, self.robot)
            if self.has_pulleys:
                self.pulleys.points = pulley_rings(pose, self.robot)
                sent.add("pulleys")
            self.trail.add(pose[:3])
            sent |= {"platform", "cables"}
        if (
            ref.shape == (6,)
            and np.all(np.isfinite(ref))
            and (self._last_ref is None or self._moved(ref, self._last_ref))
        ):
            self._last_ref = ref.copy()
            self.reference.position = tuple(ref[:3])
            self.reference.wxyz = tuple(pose_wxyz(ref))
            sent.add("reference")
        if f.shape == (self.robot.m,) and (
            self._last_tensions is None or not np.array_equal(f, self._last_tensions, equal_nan=True)
        ):
            self._last_tensions = f.copy()
            col = tension_colors(f, self.scale)
            self.cables.colors = np.repeat(col[:, None], 2, axis=1)
            sent.add("colors")
        version, t_sent = self._trail_sent
        if self.trail.version != version and now - t_sent >= self._trail_period:
            self.trail_handle.points, self.trail_handle.colors = self.trail.segments()
            self._trail_sent = (self.trail.version, now)
            sent.add("trail")
        if now - self._labels_sent >= self._label_period and self._last_pose is not None:
            self._labels_sent = now
            if self._send_labels(f):
                sent.add("labels")
        return sent

    def _moved(self, pose: FloatArray, last: FloatArray) -> bool:
        return bool(np.max(np.abs(pose - last)) > self.pose_tolerance)

    def _send_labels(self, f: FloatArray) -> bool:
        changed = False
        seg = cable_segments(self._last_pose, self.robot) if self._last_pose is not None else None
        for i, h in enumerate(self.labels):
            h.visible = self.show_labels
            if not self.show_labels or seg is None:
                continue
            text = f"{i + 1}: {f[i]:.0f} N" if i < len(f) and np.isfinite(f[i]) else f"{i + 1}: ?"
            if text != self._label_text[i]:
                self._label_text[i] = text
                h.text = text
                changed = True
            h.position = tuple(seg[i].mean(0))
        return changed

    # -- things sent on demand ------------------------------------------------------------
    def set_planned(self, poses: npt.ArrayLike | None, knots: npt.ArrayLike | None = None) -> None:
        """Show the planned path through ``poses`` (N, >= 3) m (their positions), with
        ``knots`` (k, >= 3) marked (the waypoints); ``None`` hides it."""
        if poses is None:
            self.planned.visible = False
            self.planned_points.visible = False
            return
        p = np.asarray(poses, dtype=float)[:, :3]
        if len(p) < 2:
            p = np.vstack([p, p])
        self.planned.points = np.stack([p[:-1], p[1:]], axis=1)
        self.planned.visible = True
        if knots is not None:
            k = np.asarray(knots, dtype=float)[:, :3]
            self.planned_points.points = k
            self.planned_points.visible = True
        else:
            self.planned_points.visible = False

    def set_workspace(self, vertices: npt.ArrayLike, faces: npt.ArrayLike, visible: bool = True) -> None:
        """Add the workspace surface mesh (once; a second call replaces it)."""
        if self.workspace is not None:
            self.workspace.remove()
        self.workspace = self.server.scene.add_mesh_simple(
            "/workspace",
            np.asarray(vertices, dtype=np.float32),
            np.asarray(faces, dtype=np.uint32),
            color=(230, 90, 90),
            opacity=0.22,
            side="double",
            cast_shadow=False,
            receive_shadow=False,
            visible=visible,
        )

    def set_workspace_visible(self, visible: bool) -> None:
        """Show or hide the workspace surface (sends only the visibility flag)."""
        if self.workspace is not None:
            self.workspace.visible = visible
