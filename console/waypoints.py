"""The waypoint editor's text format, the planned-path preview, and the circle (4.33).

The editor holds one point per line::

    # t [s], x, y, z [m], roll, pitch, yaw [deg]
    0.0, 0.00, 0.00, 0.85, 0, 0, 0
    2.0, 0.05, 0.00, 0.85, 0, 0, 5

(commas or spaces; ``#`` starts a comment).  Angles are in degrees at the UI and go to
the service in radians.  :func:`parse_points` only checks the *format* (seven finite
numbers per line) and names the offending line; everything else -- times increasing,
the workspace, speeds, tensions along the whole path -- is the service's validation of
``POST /trajectories``, which the console shows verbatim when it refuses.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from cdpr.types import FloatArray

__all__ = [
    "EditorError",
    "parse_points",
    "format_points",
    "trajectory_request",
    "preview_path",
    "circle_points",
    "HEADER",
]

HEADER = "# t [s], x, y, z [m], roll, pitch, yaw [deg]"
_SPLIT = re.compile(r"[,\s;]+")


class EditorError(ValueError):
    """The editor text is not a list of points; the message names the line."""


def parse_points(text: str) -> tuple[FloatArray, FloatArray]:
    """Times (N,) s and poses (N, 6) m/rad of the editor ``text`` (angles given in deg).

    Raises :class:`EditorError` naming the first bad line."""
    times: list[float] = []
    poses: list[list[float]] = []
    for no, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        toks = [t for t in _SPLIT.split(line) if t]
        try:
            vals = [float(t) for t in toks]
        except ValueError:
            raise EditorError(f"line {no}: not numbers: {raw.strip()!r}") from None
        if len(vals) != 7:
            raise EditorError(
                f"line {no}: expected 7 numbers (t, x, y, z, roll, pitch, yaw), got {len(vals)}"
            )
        if not all(math.isfinite(v) for v in vals):
            raise EditorError(f"line {no}: numbers must be finite")
        times.append(vals[0])
        poses.append([*vals[1:4], *(math.radians(v) for v in vals[4:7])])
    if not times:
        raise EditorError("no points: one line per point, t, x, y, z, roll, pitch, yaw")
    return np.array(times), np.array(poses)


def format_points(times: npt.ArrayLike, poses: npt.ArrayLike, header: bool = True) -> str:
    """Editor text of ``times`` (N,) s and ``poses`` (N, 6) m/rad (angles shown in deg)."""
    t = np.atleast_1d(np.asarray(times, dtype=float))
    p = np.atleast_2d(np.asarray(poses, dtype=float))
    lines = [HEADER] if header else []
    for ti, pi in zip(t, p, strict=True):
        deg = np.degrees(pi[3:6])
        lines.append(
            f"{ti:.3f}, {pi[0]:.4f}, {pi[1]:.4f}, {pi[2]:.4f}, {deg[0]:.3f}, {deg[1]:.3f}, {deg[2]:.3f}"
        )
    return "\n".join(lines)


def trajectory_request(
    text: str, kind: str = "waypoints", style: str = "smooth", name: str | None = None
) -> dict[str, Any]:
    """The ``POST /trajectories`` body of the editor ``text``: ``kind`` ``waypoints``
    (with ``style`` ``smooth`` or ``stop``) or ``samples``."""
    if kind not in ("waypoints", "samples"):
        raise EditorError(f"kind must be 'waypoints' or 'samples', got {kind!r}")
    t, p = parse_points(text)
    body: dict[str, Any] = {"kind": kind, "times": t.tolist(), "poses": p.tolist()}
    if kind == "waypoints":
        if style not in ("smooth", "stop"):
            raise EditorError(f"style must be 'smooth' or 'stop', got {style!r}")
        body["style"] = style
    if name:
        body["name"] = name[:64]
    return body


def preview_path(
    poses: npt.ArrayLike, kind: str = "waypoints", style: str = "smooth", per_segment: int = 12
) -> FloatArray:
    """Positions (K, 3) m to draw for the planned path through ``poses`` (N, 6).

    ``samples`` and ``stop`` waypoints: the polyline (the service moves straight between
    stop waypoints).  ``smooth`` waypoints: a uniform Catmull-Rom curve through them --
    a preview: the service's minimum-jerk quintic spline passes the same points and can
    differ slightly between them."""
    p = np.atleast_2d(np.asarray(poses, dtype=float))[:, :3]
    if len(p) < 3 or kind == "samples" or style == "stop":
        return p
    ext = np.vstack([2 * p[0] - p[1], p, 2 * p[-1] - p[-2]])
    s = np.linspace(0.0, 1.0, per_segment, endpoint=False)[:, None]
    out = []
    for i in range(1, len(ext) - 2):
        p0, p1, p2, p3 = ext[i - 1], ext[i], ext[i + 1], ext[i + 2]
        out.append(
            0.5
            * (
                (2 * p1)
                + (-p0 + p2) * s
                + (2 * p0 - 5 * p1 + 4 * p2 - p3) * s**2
                + (-p0 + 3 * p1 - 3 * p2 + p3) * s**3
            )
        )
    out.append(p[-1:])
    return np.vstack(out)


def circle_points(
    start: Sequence[float], radius: float = 0.15, omega: float = 0.5, turns: float = 1.0, dt: float = 0.05
) -> tuple[FloatArray, FloatArray]:
    """Samples of the circle of thesis (4.33) starting at the pose ``start`` (6,).

    .. math:: x = x_0 + r \\cos a, \\quad y = y_0 + r + r \\sin a, \\quad a = \\omega t - \\pi/2

    (the thesis: ``r = 0.15`` m, ``omega = 0.5`` rad/s, about the point 0.15 m in +y
    from the start), height and orientation held.  Returns times (N,) s and poses (N, 6)."""
    x0 = np.asarray(start, dtype=float)
    if x0.shape != (6,) or not np.all(np.isfinite(x0)):
        raise EditorError("circle: the start pose must be 6 finite numbers")
    if not (radius > 0 and omega > 0 and turns > 0 and dt > 0):
        raise EditorError("circle: radius, omega, turns and dt must be > 0")
    T = 2.0 * math.pi * turns / omega
    t = np.arange(0.0, T + 0.5 * dt, dt)
    a = omega * t - math.pi / 2
    poses = np.tile(x0, (len(t), 1))
    poses[:, 0] = x0[0] + radius * np.cos(a)
    poses[:, 1] = x0[1] + radius + radius * np.sin(a)
    return t, poses
