"""The wrench-feasible workspace surface the console draws, computed once per robot.

:func:`workspace_surface` evaluates :func:`cdpr.workspace.workspace_grid` (capacity
margin by hyperplane shifting, gravity plus the default extra-wrench box, zero
orientation) on an ``n^3`` grid over the robot's workspace box and extracts the
``margin = 0`` boundary with :func:`cdpr.workspace.surface_mesh` (marching cubes).
The result is cached on disk under a key made of the robot file's content and the grid
size, so a console that restarts (or a second console on the same robot) loads it
instead of recomputing; the scene sends the mesh to the browser once.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from cdpr.config import RobotConfig
from cdpr.types import FloatArray

__all__ = ["Surface", "workspace_surface", "default_cache_dir", "CACHE_VERSION"]

#: bump when the computation changes, so old cache files are not reused
CACHE_VERSION = 1


@dataclass(frozen=True)
class Surface:
    """A workspace boundary mesh.

    Attributes
    ----------
    vertices : (V, 3) m, in ``K_W``
    faces : (F, 3) vertex indices, outward normals
    volume_m3 : volume of the feasible region, m^3
    grid : points per axis of the evaluation grid
    cached : whether it was loaded from the cache rather than computed
    """

    vertices: FloatArray
    faces: npt.NDArray[np.int64]
    volume_m3: float
    grid: int
    cached: bool = False


def default_cache_dir() -> Path:
    """``$CDPR_CACHE_DIR``, else ``$XDG_CACHE_HOME/cdpr``, else ``~/.cache/cdpr``."""
    env = os.environ.get("CDPR_CACHE_DIR")
    if env:
        return Path(env)
    return Path(os.environ.get("XDG_CACHE_HOME", Path.home() / ".cache")) / "cdpr"


def _key(robot: RobotConfig, grid: int) -> str:
    h = hashlib.sha256(robot.model_dump_json().encode())
    h.update(f"|grid={grid}|v={CACHE_VERSION}".encode())
    return h.hexdigest()[:20]


def workspace_surface(robot: RobotConfig, grid: int = 20, cache_dir: Path | None = None) -> Surface | None:
    """The workspace surface of ``robot`` on a ``grid^3`` grid, from the cache when
    there (``cache_dir``, default :func:`default_cache_dir`); ``None`` when the
    workspace is empty.  An unwritable cache directory only costs the caching."""
    from cdpr.workspace import mesh_volume, surface_mesh, workspace_grid

    d = default_cache_dir() if cache_dir is None else Path(cache_dir)
    path = d / f"workspace-{robot.name}-{_key(robot, grid)}.npz"
    try:
        with np.load(path) as z:
            if z["faces"].size == 0:
                return None
            return Surface(z["vertices"], z["faces"].astype(np.int64), float(z["volume"]), grid, cached=True)
    except (OSError, KeyError, ValueError):
        pass
    res = workspace_grid(robot, grid)
    try:
        verts, faces = surface_mesh(res.margin, res.axes)
        vol = mesh_volume(verts, faces)
    except ValueError:  # empty workspace
        verts, faces, vol = np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), 0.0
    try:
        d.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(".tmp.npz")
        np.savez_compressed(tmp, vertices=verts, faces=faces, volume=vol)
        tmp.replace(path)
    except OSError:
        pass
    if faces.size == 0:
        return None
    return Surface(verts, faces, vol, grid, cached=False)
