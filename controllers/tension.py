"""Tension distribution: cable forces that produce a wrench, thesis §3.2.

The cables must produce the wrench ``w`` (N, N m; world frame, about the platform
origin) with tensions inside ``[f_min, f_max]``: ``A f = w`` with the structure matrix
``A = -J^T`` (6, m) of :func:`cdpr.kinematics.structure_matrix`.  For ``m > 6`` the
solutions form an (m - 6)-dimensional family; a distribution picks one.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numba
import numpy as np
import numpy.typing as npt

from cdpr.arguments import all_finite, all_within
from cdpr.types import FloatArray
from cdpr.workspace import capacity_margin

__all__ = [
    "Reference",
    "TensionResult",
    "closed_form",
    "improved_closed_form",
    "min_norm",
    "distribute",
    "RealTimeDistributor",
]


class Reference(enum.Enum):
    """Reference tension ``f_m`` of the closed-form method (thesis Remark 3.1)."""

    LOWER = "lower"  # f_min: the least tension that is still feasible
    MEAN = "mean"  # (f_min + f_max) / 2: the most margin to both limits
    UPPER = "upper"  # f_max


@dataclass(frozen=True)
class TensionResult:
    """Result of a tension distribution.

    Attributes
    ----------
    tensions : (m,) cable forces in N (the unconstrained answer when infeasible)
    feasible : all tensions inside ``[f_min, f_max]`` (to ``tol``)
    violation : largest excursion beyond a limit in N (0 when feasible)
    violated_cable : index of the cable with that excursion, or ``None``
    residual : ``|A f - w|_inf`` (N, N m)
    """

    tensions: FloatArray
    feasible: bool
    violation: float
    violated_cable: int | None
    residual: float


def _check(
    A: npt.ArrayLike, wrench: npt.ArrayLike, f_min: float, f_max: float
) -> tuple[FloatArray, FloatArray]:
    A = np.asarray(A, dtype=float)
    w = np.asarray(wrench, dtype=float)
    if A.ndim != 2 or A.shape[0] != 6:
        raise ValueError(f"A must have shape (6, m), got {A.shape}")
    if w.shape != (6,):
        raise ValueError(f"wrench must have shape (6,), got {w.shape}")
    if not (np.all(np.isfinite(A)) and np.all(np.isfinite(w))):
        raise ValueError("A and wrench must be finite")
    if not (0 <= f_min < f_max and math.isfinite(f_max)):
        raise ValueError(f"need 0 <= f_min < f_max, got {f_min}, {f_max}")
    return A, w


def _reference(ref: Reference | str, f_min: float, f_max: float) -> float:
    r = Reference(ref)
    return {Reference.LOWER: f_min, Reference.MEAN: 0.5 * (f_min + f_max), Reference.UPPER: f_max}[r]


def _result(
    A: FloatArray, w: FloatArray, f: FloatArray, f_min: float, f_max: float, tol: float
) -> TensionResult:
    m = A.shape[1]
    over = np.concatenate([f_min - f, f - f_max])
    k = int(np.argmax(over))
    violation = max(0.0, float(over[k]))
    feasible = violation <= tol
    return TensionResult(
        tensions=f,
        feasible=feasible,
        violation=violation,
        violated_cable=None if feasible else k % m,
        residual=float(np.abs(A @ f - w).max()),
    )


def closed_form(
    A: npt.ArrayLike,
    wrench: npt.ArrayLike,
    f_min: float,
    f_max: float,
    reference: Reference | str = Reference.MEAN,
    tol: float = 1e-9,
) -> TensionResult:
    """Closed-form force distribution, thesis (3.16); Pott, Bruckmann & Mikelsons 2009.

    .. math:: f = f_m + A^+ (w - A f_m), \\qquad A^+ = A^T (A A^T)^{-1}

    the solution of ``A f = w`` nearest to the reference ``f_m`` (Euclidean norm).
    (3.16) is printed with the thesis's ``J`` and the sign convention ``w = -J^T f``:
    ``f = f_m - J (J^T J)^{-1} (w + J^T f_m)``, the same expression.

    Parameters
    ----------
    A : (6, m) structure matrix
    wrench : (6,) wrench the cables must produce, N and N m
    f_min, f_max : tension limits in N
    reference : which ``f_m`` (:class:`Reference`)
    """
    A, w = _check(A, wrench, f_min, f_max)
    f_ref = np.full(A.shape[1], _reference(reference, f_min, f_max))
    f = f_ref + np.linalg.lstsq(A, w - A @ f_ref, rcond=None)[0]
    return _result(A, w, f, f_min, f_max, tol)


def improved_closed_form(
    A: npt.ArrayLike,
    wrench: npt.ArrayLike,
    f_min: float,
    f_max: float,
    reference: Reference | str = Reference.MEAN,
    tol: float = 1e-9,
) -> TensionResult:
    """Improved closed-form distribution (Pott 2013): stay feasible where (3.16) leaves the bounds.

    Solve (3.16); while a tension leaves its bounds, fix the cable with the largest
    excursion at the bound it crossed, move its contribution to the wrench
    (``w <- w - a_k f_k``) and solve the closed form again for the remaining cables, until
    all are inside or fewer than six cables are left (then the result is infeasible:
    the last closed-form answer, with the violated cable named).
    """
    A, w = _check(A, wrench, f_min, f_max)
    m = A.shape[1]
    fm = _reference(reference, f_min, f_max)
    f = np.full(m, fm)
    free = np.ones(m, dtype=bool)
    w_left = w.copy()
    while True:
        idx = np.nonzero(free)[0]
        Af = A[:, idx]
        f_ref = np.full(len(idx), fm)
        f_free = f_ref + np.linalg.lstsq(Af, w_left - Af @ f_ref, rcond=None)[0]
        f[idx] = f_free
        over = np.maximum(f_min - f_free, f_free - f_max)
        k = int(np.argmax(over))
        if over[k] <= tol or len(idx) <= 6:
            break
        j = idx[k]
        f[j] = f_min if f_free[k] < f_min else f_max
        free[j] = False
        w_left = w_left - A[:, j] * f[j]
    return _result(A, w, f, f_min, f_max, tol)


def min_norm(
    A: npt.ArrayLike,
    wrench: npt.ArrayLike,
    f_min: float,
    f_max: float,
    reference: Reference | str | None = None,
    tol: float = 1e-9,
) -> TensionResult:
    """Optimal distribution: ``min ||f - f_ref||_2`` s.t. ``A f = w``, ``f_min <= f <= f_max``.

    The optimisation form of thesis §3.2 (``f_ref = 0`` by default: minimal tensions in
    the 2-norm; a :class:`Reference` shifts the target).  With ``f = f_p + N z`` (``f_p``
    the least-norm solution, ``N`` an orthonormal basis of the null space of ``A``) the
    problem is the point of a convex polytope in ``z`` (dimension ``m - 6``) nearest to
    ``z_0 = N^T (f_ref - f_p)``.  For ``m - 6 <= 2`` (the 8-cable robots) it is solved
    **exactly**: the nearest point is ``z_0`` itself, the projection of ``z_0`` on one
    bound, or a vertex where two bounds meet -- all candidates are enumerated and the
    nearest feasible one taken (no iterations, no tolerances to tune; measured faster
    here than calling a general QP solver for a 2-variable problem).  Larger ``m`` falls
    back to SLSQP.  Feasibility is decided by the capacity margin of
    :func:`cdpr.workspace.capacity_margin` (the workspace's routine), so the two never
    disagree away from the boundary.
    """
    A, w = _check(A, wrench, f_min, f_max)
    m = A.shape[1]
    fr = np.zeros(m) if reference is None else np.full(m, _reference(reference, f_min, f_max))
    U, S, Vt = np.linalg.svd(A)
    rank = int(np.sum(S > 1e-12 * S[0]))
    f_p = Vt[:rank].T @ ((U[:, :rank].T @ w) / S[:rank])
    N = Vt[rank:].T  # (m, r) orthonormal null space
    r = N.shape[1]
    lo, hi = f_min - f_p, f_max - f_p  # bounds on N z
    z0 = N.T @ (fr - f_p)
    spans = rank == 6 and m >= 6
    if spans and capacity_margin(A, w[None], f_min, f_max) < -tol * max(1.0, f_max):
        # no tension inside the bounds produces w: report the least-violating answer
        res = improved_closed_form(A, w, f_min, f_max, Reference.MEAN, tol)
        return TensionResult(
            res.tensions, False, max(res.violation, tol * 10), res.violated_cable, res.residual
        )
    if r == 0:
        return _result(A, w, f_p, f_min, f_max, tol)
    if r <= 2:
        z = _nearest_in_polytope(N, lo, hi, z0, tol)
        if z is None:  # inside the margin's numerical band: take the clipped closed form
            return improved_closed_form(A, w, f_min, f_max, Reference.MEAN, tol)
        return _result(A, w, f_p + N @ z, f_min, f_max, tol)
    from scipy.optimize import minimize

    cons = [{"type": "ineq", "fun": lambda z: N @ z - lo, "jac": lambda z: N},
            {"type": "ineq", "fun": lambda z: hi - N @ z, "jac": lambda z: -N}]  # fmt: skip
    sol = minimize(lambda z: float((z - z0) @ (z - z0)), np.zeros(r), jac=lambda z: 2 * (z - z0),
                   constraints=cons, method="SLSQP", options={"ftol": 1e-12, "maxiter": 200})  # fmt: skip
    return _result(A, w, f_p + N @ sol.x, f_min, f_max, tol)


def _nearest_in_polytope(
    N: FloatArray, lo: FloatArray, hi: FloatArray, z0: FloatArray, tol: float
) -> FloatArray | None:
    """Point of ``{z : lo <= N z <= hi}`` nearest to ``z0`` for ``z`` of dimension 1 or 2.

    Candidates, all at once: ``z0``, its projection on every bound, and (in 2-D) every
    intersection of two bounds (Cramer's rule); the nearest feasible candidate is the
    answer (the nearest point of a convex polygon is one of them).  ``None`` if none is
    feasible.
    """
    G = np.vstack([N, -N])  # G z <= h
    h = np.concatenate([hi, -lo])
    slack = tol * max(1.0, float(np.abs(h).max()))
    gg = np.einsum("ij,ij->i", G, G)
    use = gg > 1e-24
    proj = z0[None, :] - ((G[use] @ z0 - h[use]) / gg[use])[:, None] * G[use]
    cands = [z0[None, :], proj]
    if N.shape[1] == 2:
        I, J = _PAIRS.get(len(G)) or _pairs(len(G))
        det = G[I, 0] * G[J, 1] - G[I, 1] * G[J, 0]
        good = np.abs(det) > 1e-14 * np.maximum(1.0, gg[I] * gg[J])
        I, J, det = I[good], J[good], det[good]
        zx = (h[I] * G[J, 1] - h[J] * G[I, 1]) / det
        zy = (G[I, 0] * h[J] - G[J, 0] * h[I]) / det
        cands.append(np.column_stack([zx, zy]))
    Z = np.vstack(cands)
    feasible = np.all(Z @ G.T <= h + slack, axis=1)
    if not feasible.any():
        return None
    d = np.einsum("ij,ij->i", Z - z0, Z - z0)
    d[~feasible] = np.inf
    out: FloatArray = Z[int(np.argmin(d))]
    return out


_PAIRS: dict[int, tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]] = {}


def _pairs(n: int) -> tuple[npt.NDArray[np.int64], npt.NDArray[np.int64]]:
    iu = np.triu_indices(n, 1)
    _PAIRS[n] = (iu[0].astype(np.int64), iu[1].astype(np.int64))
    return _PAIRS[n]


def distribute(
    A: npt.ArrayLike,
    wrenches: npt.ArrayLike,
    f_min: float,
    f_max: float,
    method: str = "min_norm",
    reference: Reference | str | None = None,
) -> list[TensionResult]:
    """Tension distribution for many poses: ``A`` (N, 6, m), ``wrenches`` (N, 6).

    ``method`` is ``closed_form``, ``improved_closed_form`` or ``min_norm``.
    """
    Aa = np.asarray(A, dtype=float)
    W = np.asarray(wrenches, dtype=float)
    if Aa.ndim != 3 or W.shape != (Aa.shape[0], 6):
        raise ValueError(f"need A (N, 6, m) and wrenches (N, 6), got {Aa.shape} and {W.shape}")
    methods = ("closed_form", "improved_closed_form", "min_norm")
    if method not in methods:
        raise ValueError(f"method must be one of {methods}, got {method!r}")
    out: list[TensionResult] = []
    for a, w in zip(Aa, W, strict=True):
        if method == "min_norm":
            out.append(min_norm(a, w, f_min, f_max, reference))
        else:
            fn = closed_form if method == "closed_form" else improved_closed_form
            out.append(fn(a, w, f_min, f_max, Reference.MEAN if reference is None else reference))
    return out


@numba.njit(cache=True)
def _icf_kernel(
    A: FloatArray, w: FloatArray, f_min: float, f_max: float, fm: float, tol: float
) -> FloatArray:
    """Improved closed form for one pose (compiled): see :func:`improved_closed_form`."""
    n, m = A.shape
    f = np.full(m, fm)
    free = np.ones(m, dtype=np.bool_)
    wl = w.copy()
    nfree = m
    while True:
        # f_free = f_ref + A_f^T (A_f A_f^T)^-1 (wl - A_f f_ref)
        G = np.zeros((n, n))
        r = wl.copy()
        for j in range(m):
            if free[j]:
                for a in range(n):
                    r[a] -= A[a, j] * fm
                    for b in range(n):
                        G[a, b] += A[a, j] * A[b, j]
        y = np.linalg.solve(G, r)
        worst = -1
        worst_over = tol
        for j in range(m):
            if free[j]:
                fj = fm
                for a in range(n):
                    fj += A[a, j] * y[a]
                f[j] = fj
                over = max(f_min - fj, fj - f_max)
                if over > worst_over:
                    worst, worst_over = j, over
        if worst < 0 or nfree <= n:
            return f
        f[worst] = f_min if f[worst] < f_min else f_max
        free[worst] = False
        nfree -= 1
        for a in range(n):
            wl[a] -= A[a, worst] * f[worst]


class RealTimeDistributor:
    """Improved closed-form distribution for the 1 kHz cycle (compiled kernel, one pose).

    The same answer as :func:`improved_closed_form` (with :class:`Reference` ``reference``)
    in a few microseconds; returns the tensions (m,) in N and whether they are inside the
    limits.  Use :func:`min_norm` where the optimal (minimal 2-norm) distribution matters
    more than the cycle time.
    """

    def __init__(self, f_min: float, f_max: float, reference: Reference | str = Reference.MEAN,
                 tol: float = 1e-9) -> None:  # fmt: skip
        if not (0 <= f_min < f_max and math.isfinite(f_max)):
            raise ValueError(f"need 0 <= f_min < f_max, got {f_min}, {f_max}")
        self.f_min, self.f_max, self.tol = float(f_min), float(f_max), float(tol)
        self.reference = Reference(reference)
        self._fm = _reference(self.reference, f_min, f_max)

    def __call__(self, A: FloatArray, wrench: FloatArray) -> tuple[FloatArray, bool]:
        """Tensions for structure matrix ``A`` (6, m) and wrench (6,); unchecked fast path.

        A wrench that is not finite gives NaN tensions and ``False`` (not a solver error)."""
        if not all_finite(wrench):
            return np.full(A.shape[1], math.nan), False
        f = _icf_kernel(A, wrench, self.f_min, self.f_max, self._fm, self.tol)
        ok = all_within(f, self.f_min - self.tol, self.f_max + self.tol)
        return f, ok
