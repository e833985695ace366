"""The wrench-feasible workspace by hyperplane shifting, with a signed capacity margin.

At a pose the cables with tensions ``f_min <= f <= f_max`` produce the *available
wrench set* ``AWS = {A f}`` (``A`` the (6, m) structure matrix), a zonotope.  A pose is
wrench-feasible for a *required wrench set* (a box or a polytope given by its vertices)
when that set lies inside the AWS (thesis §1, §4.2.2, reference [60]).

**Hyperplane shifting** (Bouchard, Gosselin & Moore 2010; Gouttefarde & Krut 2010).
Every facet of the zonotope is parallel to ``n - 1 = 5`` linearly independent columns
of ``A``.  For such a combination ``S`` the unit normal ``c`` is orthogonal to those
columns (computed here as the generalised cross product: cofactors of the 6x5 matrix),
and the zonotope lies between two parallel hyperplanes

.. math::

    c^T A f_{min} + \\sum_{j \\notin S} \\min(0, c^T a_j)\\,\\Delta f_j \\;\\le\\; c^T w
    \\;\\le\\; c^T A f_{min} + \\sum_{j \\notin S} \\max(0, c^T a_j)\\,\\Delta f_j

with ``Delta f = f_max - f_min``: the hyperplanes through the origin are *shifted* by
the extreme contributions of the other columns.  The AWS is the intersection of these
slabs over all combinations.  The **capacity margin** of a required set is the
smallest signed distance (N for force-dominated facets; the normals mix N and N m, so
the margin is in the wrench units of the facet) from any of its vertices to any facet:
positive inside (that much wrench is left before a cable reaches a limit in some
direction), negative outside, zero on the boundary.  Inside it is the distance to the
boundary of the AWS and Lipschitz in the pose; outside it is a negative indicator that
can vary steeply near poses where five cable wrenches become linearly dependent (a
nearly degenerate facet normal swings quickly there).

``A`` mixes forces (N) and moments (N m); the distances are taken in that mixed space
as in the references.  Combinations whose 5 columns are linearly dependent define no
facet and are skipped.
"""

from __future__ import annotations

import functools
import itertools
import math
import time
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from cdpr.config import RobotConfig
from cdpr.kinematics import Model, structure_matrix
from cdpr.rotations import rpy_to_matrix
from cdpr.types import FloatArray

__all__ = [
    "CapacityMarginCheck",
    "WrenchSet",
    "WorkspaceResult",
    "gravity_wrench_set",
    "capacity_margin",
    "pose_margins",
    "workspace_grid",
    "surface_mesh",
    "mesh_volume",
    "write_obj",
]


@dataclass(frozen=True)
class WrenchSet:
    """A required wrench set as the vertices of a polytope, (K, 6) in N and N m.

    The wrenches are those the *cables* must produce (world frame, about the platform
    origin): for a platform at rest that is minus the gravity wrench plus any external
    wrench to resist.
    """

    vertices: FloatArray

    def __post_init__(self) -> None:
        v = np.asarray(self.vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 6 or v.shape[0] < 1:
            raise ValueError(f"wrench set vertices must have shape (K, 6), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ValueError("wrench set vertices must be finite")
        object.__setattr__(self, "vertices", v)

    @classmethod
    def box(cls, center: npt.ArrayLike, half_widths: npt.ArrayLike) -> WrenchSet:
        """The box ``center +- half_widths`` (its 2^k corners, k = number of non-zero widths)."""
        c = np.asarray(center, dtype=float).reshape(6)
        h = np.asarray(half_widths, dtype=float).reshape(6)
        if np.any(h < 0) or not np.all(np.isfinite(h)):
            raise ValueError(f"half widths must be finite and >= 0, got {h.tolist()}")
        axes = np.nonzero(h > 0)[0]
        if len(axes) == 0:
            return cls(c[None].copy())
        corners = np.array(list(itertools.product((-1.0, 1.0), repeat=len(axes)))).reshape(-1, len(axes))
        v = np.tile(c, (len(corners), 1))
        v[:, axes] += corners * h[axes]
        return cls(v)


def gravity_wrench_set(
    robot: RobotConfig,
    orientation: npt.ArrayLike = (0.0, 0.0, 0.0),
    margin: npt.ArrayLike | None = None,
) -> WrenchSet:
    """The cables hold the (nominal) platform against gravity, plus a box of extra wrenches.

    ``margin`` (6,) are the half widths in N and N m; default: 10 % of the platform weight
    on every force axis and that force times the platform radius (largest ``|b_i|``) on
    every moment axis.
    """
    plat = robot.controller_platform
    weight = plat.mass * robot.gravity
    cw = rpy_to_matrix(np.asarray(orientation, dtype=float)) @ plat.com_vector
    fg = np.array([0.0, 0.0, -weight])
    center = -np.concatenate([fg, np.cross(cw, fg)])
    if margin is None:
        radius = float(np.linalg.norm(robot.b, axis=1).max())
        margin = [0.1 * weight] * 3 + [0.1 * weight * radius] * 3
    return WrenchSet.box(center, margin)


@numba.njit(cache=True)
def _det(M: FloatArray) -> float:
    """Determinant of a small square matrix by Gaussian elimination with partial pivoting
    (``M`` is overwritten)."""
    n = M.shape[0]
    d = 1.0
    for j in range(n):
        p = j
        for i in range(j + 1, n):
            if abs(M[i, j]) > abs(M[p, j]):
                p = i
        if M[p, j] == 0.0:
            return 0.0
        if p != j:
            for k in range(n):
                M[j, k], M[p, k] = M[p, k], M[j, k]
            d = -d
        d *= M[j, j]
        for i in range(j + 1, n):
            r = M[i, j] / M[j, j]
            for k in range(j, n):
                M[i, k] -= r * M[j, k]
    return d


@numba.njit(cache=True)
def _margins(
    A: FloatArray, W: FloatArray, f_min: float, f_max: float, combos: npt.NDArray[np.int64]
) -> FloatArray:
    """Capacity margins (N,) for structure matrices (N, 6, m) and vertices (N or 1, K, 6)."""
    N, n, m = A.shape
    K = W.shape[1]
    C = combos.shape[0]
    df = f_max - f_min
    out = np.empty(N)
    B = np.empty((n - 1, n - 1))
    c = np.empty(n)
    for p in range(N):
        wp = W[p] if W.shape[0] > 1 else W[0]
        scale = 0.0
        for i in range(n):
            for j in range(m):
                scale = max(scale, abs(A[p, i, j]))
        best = np.inf
        any_valid = False
        for q in range(C):
            # generalised cross product of the 5 columns: c_k = (-1)^k det(rows != k)
            for k in range(n):
                r = 0
                for i in range(n):
                    if i == k:
                        continue
                    for jj in range(n - 1):
                        B[r, jj] = A[p, i, combos[q, jj]]
                    r += 1
                c[k] = (-1.0 if k % 2 else 1.0) * _det(B)
            norm = 0.0
            for k in range(n):
                norm += c[k] * c[k]
            norm = math.sqrt(norm)
            if not norm > 1e-10 * scale ** (n - 1):
                continue  # dependent columns: no facet
            any_valid = True
            base = 0.0
            hi = 0.0
            lo = 0.0
            for j in range(m):
                ca = 0.0
                for k in range(n):
                    ca += c[k] * A[p, k, j]
                ca /= norm
                base += f_min * ca
                member = False
                for jj in range(n - 1):
                    if combos[q, jj] == j:
                        member = True
                if not member:
                    if ca > 0.0:
                        hi += df * ca
                    else:
                        lo += df * ca
            for v in range(K):
                cw = 0.0
                for k in range(n):
                    cw += c[k] * wp[v, k]
                cw /= norm
                d = min(base + hi - cw, cw - (base + lo))
                if d < best:
                    best = d
        out[p] = best if any_valid else -np.inf
    return out


def capacity_margin(
    A: npt.ArrayLike, wrenches: WrenchSet | npt.ArrayLike, f_min: float, f_max: float
) -> FloatArray:
    """Signed capacity margin of required wrenches for structure matrices ``A``.

    Parameters
    ----------
    A : (6, m) or (N, 6, m) structure matrices, ``w = A f``
    wrenches : a :class:`WrenchSet`, or (K, 6) vertices shared by all poses, or (N, K, 6)
    f_min, f_max : tension limits in N

    Returns
    -------
    float or (N,) array: the smallest signed distance from a required vertex to a facet of
    the available wrench set; ``> 0`` feasible, ``< 0`` not.  ``-inf`` where the columns
    of ``A`` do not span the wrench space (no facet exists: the set is flat).  Compiled
    with numba: one pass per pose without the large temporaries of an array version.
    """
    Aa = np.asarray(A, dtype=float)
    single = Aa.ndim == 2
    if single:
        Aa = Aa[None]
    if Aa.ndim != 3 or Aa.shape[1] != 6:
        raise ValueError(f"A must have shape (6, m) or (N, 6, m), got {np.shape(A)}")
    N, n, m = Aa.shape
    if m < n:
        raise ValueError(f"the wrench-feasible workspace needs m >= 6 cables, got {m}")
    if not (0 <= f_min < f_max and math.isfinite(f_max)):
        raise ValueError(f"need 0 <= f_min < f_max, got {f_min}, {f_max}")
    W = wrenches.vertices if isinstance(wrenches, WrenchSet) else np.asarray(wrenches, dtype=float)
    if W.ndim == 2:
        W = W[None]
    if W.ndim != 3 or W.shape[0] not in (1, N) or W.shape[-1] != 6:
        raise ValueError(f"wrenches must have shape (K, 6) or ({N}, K, 6), got {W.shape}")
    if not (np.all(np.isfinite(Aa)) and np.all(np.isfinite(W))):
        raise ValueError("A and the wrenches must be finite")
    out = _margins(
        np.ascontiguousarray(Aa), np.ascontiguousarray(W), float(f_min), float(f_max), _combos(m, n)
    )
    return out[0] if single else out


@functools.lru_cache(maxsize=16)
def _combos(m: int, n: int) -> npt.NDArray[np.int64]:
    """The ``(n-1)``-subsets of the ``m`` cables that span the facets (read-only)."""
    combos = np.array(list(itertools.combinations(range(m), n - 1)), dtype=np.int64)
    combos.setflags(write=False)
    return combos


class CapacityMarginCheck:
    """:func:`capacity_margin` of one fixed wrench set, for one pose per call, checked once.

    For the supervisor's per-cycle test: the wrench vertices, the tension limits and the
    facet combinations are validated and laid out at construction, so a call is the
    compiled kernel alone (about 60 us on the MiCaRoSi instead of 135 us).
    """

    def __init__(self, wrenches: WrenchSet | npt.ArrayLike, m: int, f_min: float, f_max: float) -> None:
        W = wrenches.vertices if isinstance(wrenches, WrenchSet) else np.asarray(wrenches, dtype=float)
        if W.ndim != 2 or W.shape[1] != 6 or not np.all(np.isfinite(W)):
            raise ValueError(f"wrenches must be finite (K, 6) vertices, got shape {W.shape}")
        if m < 6:
            raise ValueError(f"the wrench-feasible workspace needs m >= 6 cables, got {m}")
        if not (0 <= f_min < f_max and math.isfinite(f_max)):
            raise ValueError(f"need 0 <= f_min < f_max, got {f_min}, {f_max}")
        self._W = np.ascontiguousarray(W[None])
        self._combos = _combos(m, 6)
        self._lo, self._hi = float(f_min), float(f_max)
        self._A = np.empty((1, 6, m))

    def __call__(self, A: FloatArray) -> float:
        """Signed capacity margin (N) of structure matrix ``A`` (6, m); ``-inf`` if flat
        (non-finite entries give a non-finite or negative margin, never a positive one)."""
        self._A[0] = A
        return float(_margins(self._A, self._W, self._lo, self._hi, self._combos)[0])


def pose_margins(
    poses: npt.ArrayLike,
    robot: RobotConfig,
    wrenches: WrenchSet | None = None,
    model: Model = "simplified",
    chunk: int = 1024,
) -> FloatArray:
    """Capacity margins (N,) of poses (N, 6); ``wrenches`` default :func:`gravity_wrench_set`
    at each pose's orientation."""
    x = np.atleast_2d(np.asarray(poses, dtype=float))
    if x.shape[-1] != 6:
        raise ValueError(f"poses must have shape (N, 6), got {x.shape}")
    out = np.empty(len(x))
    for s in range(0, len(x), chunk):
        xs = x[s : s + chunk]
        A = structure_matrix(xs, robot, model)
        if wrenches is None:
            W = np.stack([gravity_wrench_set(robot, p[3:]).vertices for p in xs])
        else:
            W = wrenches.vertices
        out[s : s + chunk] = capacity_margin(A, W, robot.tension.min, robot.tension.max)
    return out


@dataclass(frozen=True)
class WorkspaceResult:
    """Workspace over a position grid.

    Attributes
    ----------
    axes : three (n,) grids of x, y, z in m
    margin : (nx, ny, nz) capacity margin at each position (the minimum over the
        orientation samples for an orientation range)
    feasible_fraction : share of grid points with a positive margin
    volume_m3 : volume of the feasible region inside the grid box (from the closed
        marching-cubes surface; the grid-count estimate where no surface exists)
    poses : number of poses evaluated (positions x orientations)
    seconds : wall time of the evaluation
    orientations : (k, 3) the orientations evaluated, rad
    """

    axes: tuple[FloatArray, FloatArray, FloatArray]
    margin: FloatArray
    feasible_fraction: float
    volume_m3: float
    poses: int
    seconds: float
    orientations: FloatArray

    def to_dict(self) -> dict[str, object]:
        """JSON-ready summary."""
        lo = [float(a[0]) for a in self.axes]
        hi = [float(a[-1]) for a in self.axes]
        return {
            "volume_m3": self.volume_m3,
            "feasible_fraction": self.feasible_fraction,
            "poses": self.poses,
            "seconds": self.seconds,
            "grid": [len(a) for a in self.axes],
            "box_min_m": lo,
            "box_max_m": hi,
            "orientations": len(self.orientations),
            "min_margin": float(self.margin.min()),
            "max_margin": float(self.margin.max()),
        }


def workspace_grid(
    robot: RobotConfig,
    n: int = 20,
    *,
    orientation: npt.ArrayLike = (0.0, 0.0, 0.0),
    orientation_range: npt.ArrayLike | None = None,
    orientation_samples: int = 3,
    margin: npt.ArrayLike | None = None,
    box: tuple[npt.ArrayLike, npt.ArrayLike] | None = None,
    model: Model = "simplified",
) -> WorkspaceResult:
    """The wrench-feasible workspace over an ``n x n x n`` grid of positions.

    ``orientation`` (3,) rad is the fixed orientation; with ``orientation_range`` (3,) rad
    the pose must be feasible for every orientation in ``orientation +- range``, checked on
    ``orientation_samples`` points per axis including the corners (a sampled test: the
    margin is continuous, but a dip between samples can be missed).  ``margin`` are the
    half widths of the extra required wrenches (:func:`gravity_wrench_set`); ``box`` the
    position bounds (default ``robot.workspace``).
    """
    if n < 2:
        raise ValueError(f"grid size must be >= 2, got {n}")
    lo, hi = (robot.workspace.min, robot.workspace.max) if box is None else box
    lo_a, hi_a = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    axes: tuple[FloatArray, FloatArray, FloatArray] = (
        np.linspace(lo_a[0], hi_a[0], n),
        np.linspace(lo_a[1], hi_a[1], n),
        np.linspace(lo_a[2], hi_a[2], n),
    )
    nu0 = np.asarray(orientation, dtype=float)
    if orientation_range is None:
        oris = nu0[None]
    else:
        rng = np.asarray(orientation_range, dtype=float)
        if rng.shape != (3,) or np.any(rng < 0):
            raise ValueError("orientation_range must be three non-negative half widths in rad")
        if orientation_samples < 2:
            raise ValueError("orientation_samples must be >= 2")
        ticks = [np.linspace(-r, r, orientation_samples) if r > 0 else np.zeros(1) for r in rng]
        oris = nu0 + np.stack(np.meshgrid(*ticks, indexing="ij"), axis=-1).reshape(-1, 3)
    t0 = time.perf_counter()
    pos = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    marg = np.full(len(pos), np.inf)
    for nu in oris:
        W = gravity_wrench_set(robot, nu, margin)
        poses = np.hstack([pos, np.tile(nu, (len(pos), 1))])
        marg = np.minimum(marg, pose_margins(poses, robot, W, model))
    seconds = time.perf_counter() - t0
    field = marg.reshape(n, n, n)
    frac = float(np.mean(field > 0))
    try:
        verts, faces = surface_mesh(field, axes)
        vol = mesh_volume(verts, faces)
    except ValueError:  # no feasible point
        vol = 0.0
    return WorkspaceResult(axes, field, frac, vol, len(pos) * len(oris), seconds, oris)


def surface_mesh(
    margin: FloatArray, axes: tuple[FloatArray, FloatArray, FloatArray]
) -> tuple[FloatArray, npt.NDArray[np.int64]]:
    """Boundary of the feasible region (margin = 0) as triangles, by marching cubes.

    The field is padded with an infeasible layer so the surface closes at the grid box.
    Returns vertices (V, 3) in m and faces (F, 3) with outward normals.
    Raises ``ValueError`` when the field has no zero crossing.
    """
    from skimage.measure import marching_cubes

    f = np.nan_to_num(np.asarray(margin, dtype=float), neginf=-1e9, posinf=1e9)
    if not f.max() > 0:
        raise ValueError("no feasible point: the workspace is empty")
    # an overwhelmingly infeasible layer: the surface closes at the grid box itself
    pad = np.pad(f, 1, mode="constant", constant_values=-1e9 * (abs(f).max() + 1.0))
    spacing = tuple(float(a[1] - a[0]) for a in axes)
    verts, faces, _normals, _ = marching_cubes(pad, level=0.0, spacing=spacing)
    origin = np.array([a[0] - (a[1] - a[0]) for a in axes])
    verts = verts + origin
    faces = faces.astype(np.int64)
    if mesh_volume(verts, faces) < 0:  # orient the normals out of the feasible region
        faces = faces[:, ::-1]
    return verts, faces


def mesh_volume(verts: FloatArray, faces: npt.NDArray[np.int64]) -> float:
    """Volume enclosed by a closed triangle mesh (divergence theorem), m^3."""
    a, b, c = verts[faces[:, 0]], verts[faces[:, 1]], verts[faces[:, 2]]
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)


def write_obj(path: str, verts: FloatArray, faces: npt.NDArray[np.int64], comment: str = "") -> None:
    """Write a Wavefront OBJ mesh (vertices in m)."""
    with open(path, "w", encoding="ascii") as fh:
        fh.write("# wrench-feasible workspace boundary, units: m\n")
        if comment:
            fh.write(f"# {comment}\n")
        np.savetxt(fh, verts, fmt="v %.6f %.6f %.6f")
        np.savetxt(fh, faces + 1, fmt="f %d %d %d")
