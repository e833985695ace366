"""The discrepancy workflow ``cdpr diagnose``: find where model and measurement disagree,
name the missing effect, add it, show the gap shrink.

Steps (:func:`diagnose`):

*replay*
    :func:`calibration.replay.replay`: residual groups ``torque`` (inverse dynamics,
    (2.28) with the winch model (4.30)), ``length`` (kinematics (2.5)/(2.7) at the
    motion-capture pose), ``imu`` and ``command`` (command response (4.31)), measured
    minus model, at a decimated rate, with a white-noise floor per channel.
*localise*
    :mod:`calibration.diagnose_report` (:func:`calibration.diagnose_report.localise`):
    per channel RMS against the floor, windowed RMS and change points, spectrum and
    input--residual coherence, residual by operating condition, whiteness and
    cross-correlation tests, and sentences that say where.
*name*
    Every candidate of :mod:`calibration.effects` is fitted to the residuals of the
    training segments (bounded linear least squares on noise-normalised residuals, a
    grid and :func:`scipy.optimize.least_squares` for its nonlinear parameters), on a
    local process pool.  The data are split into whole segments (2 s by default): every
    third segment is held out.  Candidates are ranked by the held-out reduction of the
    normalised squared residual; the best is accepted when it is *significant*: it lowers
    the held-out residual of the groups it touches by at least ``min_gain``, its
    likelihood-ratio test against the current model (with the effective sample size of
    the correlated residuals) has ``p < alpha``, its BIC is lower, and it is the best
    candidate in at least half of the bootstrap resamples of the training segments.
    Then pairs: the accepted effect plus each of the next candidates, fitted jointly,
    and so on up to ``max_effects``.  No accepted effect: "no significant discrepancy".
*add*
    The robot file with the accepted effects and fitted parameters
    (:func:`calibration.effects.apply_effects`) is written (``robot.yaml``, with 95 %
    confidence intervals as comments) and the recording is replayed against it: the
    held-out gap (RMS per channel, and overall as the RMS of the floor-normalised
    residuals) before and after.
*report*
    ``report.md`` and ``report.html`` with figures (:mod:`calibration.diagnose_report`),
    and with ``--json`` one object on stdout: ``effects`` (ordered, each ``name``,
    ``params``, ``ci95``), ``gap_before``, ``gap_after``, ``verdict``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy import stats
from scipy.optimize import least_squares, lsq_linear

from calibration.effects import CANDIDATES, EFFECT_NAMES, Candidate, apply_effects, candidate
from calibration.replay import ReplayData, replay, robot_of
from cdpr.config import RobotConfig
from cdpr.recording import Recording, RecordingError, read_recording
from cdpr.types import FloatArray

__all__ = [
    "Diagnosis",
    "diagnose",
    "diagnose_file",
    "gap",
    "add_parser",
    "main",
    "NO_DISCREPANCY",
]

NO_DISCREPANCY = "no significant discrepancy"
Progress = Callable[[str, float], None]


# ======================================================================================
# sufficient statistics of a linear model on whole segments
# ======================================================================================
@dataclass
class _Terms:
    """Design of a set of candidates: per group regressors (N, ch, K) and fixed part (N, ch)."""

    X: dict[str, FloatArray]
    F: dict[str, FloatArray]
    K: int
    slices: list[slice]


def _terms(d: ReplayData, parts: Sequence[tuple[Candidate, tuple[float, ...]]]) -> _Terms:
    X: dict[str, FloatArray] = {}
    F: dict[str, FloatArray] = {}
    ks = []
    designs = []
    cache: dict[tuple[str, tuple[float, ...]], Any] = d.extras.setdefault("design_cache", {})
    for cand, nl in parts:
        key = (cand.name, tuple(float(v) for v in nl))
        if key not in cache:
            if len(cache) > 64:  # grids visit many values once: keep the memory bounded
                cache.clear()
            cache[key] = cand.design(d, nl)
        Xc, Fc = cache[key]
        k = next(iter(Xc.values())).shape[2] if Xc else 0
        ks.append(k)
        designs.append((Xc, Fc))
    K = int(sum(ks))
    slices, off = [], 0
    for k in ks:
        slices.append(slice(off, off + k))
        off += k
    for g in d.groups:
        n, ch = d.residuals[g].shape
        cols: list[FloatArray] = []
        fixed = np.zeros((n, ch))
        for (Xc, Fc), k in zip(designs, ks, strict=True):
            cols.append(Xc[g] if g in Xc else np.zeros((n, ch, k)))
            if g in Fc:
                fixed = fixed + Fc[g]
        X[g] = np.concatenate(cols, axis=2) if cols else np.zeros((n, ch, 0))
        F[g] = fixed
    return _Terms(X, F, K, slices)


@dataclass
class _Stats:
    """Per-segment, per-group normal equations of ``y - F = X theta`` (noise-normalised)."""

    G: FloatArray  # (S, ng, K, K)
    b: FloatArray  # (S, ng, K)
    c: FloatArray  # (S, ng)   sum (y - F)^2
    n: FloatArray  # (S, ng)   number of values
    groups: list[str]


def _stats(d: ReplayData, terms: _Terms) -> _Stats:
    seg = d.segment
    S = int(seg.max()) + 1
    groups = d.groups
    K = terms.K
    G = np.zeros((S, len(groups), K, K))
    b = np.zeros((S, len(groups), K))
    c = np.zeros((S, len(groups)))
    nn = np.zeros((S, len(groups)))
    for j, g in enumerate(groups):
        w = 1.0 / d.floor[g]
        y = (d.residuals[g] - terms.F[g]) * w
        X = terms.X[g] * w[None, :, None]
        for s in range(S):
            mk = seg == s
            if not mk.any():
                continue
            Xs, ys = X[mk], y[mk]
            G[s, j] = np.einsum("nck,ncl->kl", Xs, Xs)
            b[s, j] = np.einsum("nck,nc->k", Xs, ys)
            c[s, j] = float(np.sum(ys**2))
            nn[s, j] = ys.size
    return _Stats(G, b, c, nn, groups)


def _solve(st: _Stats, segs: FloatArray, lo: FloatArray, hi: FloatArray) -> FloatArray:
    """Bounded least squares on the segments ``segs`` (with repetition: bootstrap weights)."""
    w = np.bincount(segs.astype(int), minlength=st.G.shape[0]).astype(float)
    G = np.einsum("s,sgkl->kl", w, st.G)
    b = np.einsum("s,sgk->k", w, st.b)
    K = G.shape[0]
    if K == 0:
        return np.zeros(0)
    scale = np.sqrt(np.maximum(np.diag(G), 1e-300))
    Gs = G / np.outer(scale, scale) + 1e-10 * np.eye(K)
    bs = b / scale
    try:
        Lc = np.linalg.cholesky(Gs)
    except np.linalg.LinAlgError:
        Gs = Gs + 1e-6 * np.eye(K)
        Lc = np.linalg.cholesky(Gs)
    z = np.linalg.solve(Lc, bs)
    res = lsq_linear(Lc.T, z, bounds=(lo * scale, hi * scale), method="bvls" if K <= 40 else "trf")
    return np.asarray(res.x / scale, dtype=float)


def _sse(st: _Stats, segs: FloatArray, theta: FloatArray) -> FloatArray:
    """Per-group sum of squared normalised residuals (ng,) on ``segs``."""
    w = np.bincount(segs.astype(int), minlength=st.G.shape[0]).astype(float)
    c = np.einsum("s,sg->g", w, st.c)
    if theta.size == 0:
        return np.asarray(c, dtype=float)
    b = np.einsum("s,sgk->gk", w, st.b)
    G = np.einsum("s,sgkl->gkl", w, st.G)
    out = c - 2 * b @ theta + np.einsum("k,gkl,l->g", theta, G, theta)
    return np.asarray(np.maximum(out, 0.0), dtype=float)


def _count(st: _Stats, segs: FloatArray) -> FloatArray:
    w = np.bincount(segs.astype(int), minlength=st.G.shape[0]).astype(float)
    return np.asarray(np.einsum("s,sg->g", w, st.n), dtype=float)


# ======================================================================================
# fitting candidates
# ======================================================================================
_WORKER: dict[str, Any] = {}


def _init_worker(d: ReplayData, train: FloatArray, test: FloatArray) -> None:
    _WORKER["ctx"] = (d, train, test)


def _bounds(
    d: ReplayData, parts: Sequence[tuple[Candidate, tuple[float, ...]]]
) -> tuple[FloatArray, FloatArray]:
    lo, hi = [], []
    for cand, _ in parts:
        a, b = cand.bounds(d)
        lo.append(a)
        hi.append(b)
    return (np.concatenate(lo) if lo else np.zeros(0)), (np.concatenate(hi) if hi else np.zeros(0))


def _fit_parts(
    d: ReplayData, train: FloatArray, test: FloatArray, parts: Sequence[tuple[Candidate, tuple[float, ...]]]
) -> tuple[FloatArray, FloatArray, FloatArray, _Stats]:
    terms = _terms(d, parts)
    st = _stats(d, terms)
    lo, hi = _bounds(d, parts)
    theta = _solve(st, train, lo, hi)
    return theta, _sse(st, train, theta), _sse(st, test, theta), st


def _fit_with_grid(
    d: ReplayData,
    train: FloatArray,
    test: FloatArray,
    name: str,
    others: Sequence[tuple[Candidate, tuple[float, ...]]] = (),
) -> tuple[tuple[float, ...], FloatArray, FloatArray, FloatArray]:
    """Grid search (coarse, then fine) of candidate ``name``'s nonlinear parameters, jointly
    with the fixed-nl ``others``; then a continuous refinement with ``least_squares`` for
    the continuous nonlinear parameters.  Returns (nl, theta, sse_train, sse_test)."""
    cand = candidate(name)
    best: tuple[float, tuple[float, ...], FloatArray, FloatArray, FloatArray] | None = None
    grid = cand.grid(d)
    for stage in (0, 1):
        for nl in grid:
            theta, s_tr, s_te, _ = _fit_parts(d, train, test, [*others, (cand, nl)])
            tot = float(s_tr.sum())
            if best is None or tot < best[0]:
                best = (tot, nl, theta, s_tr, s_te)
        if stage == 0 and best is not None:
            grid = cand.refine_grid(d, best[1])
            if not grid:
                break
    assert best is not None
    _, nl, theta, s_tr, s_te = best
    if name in ("stribeck_friction", "pulley_kinematics"):
        nl, theta, s_tr, s_te = _refine_continuous(d, train, test, cand, others, nl, theta)
    return nl, theta, s_tr, s_te


def _refine_continuous(
    d: ReplayData,
    train: FloatArray,
    test: FloatArray,
    cand: Candidate,
    others: Sequence[tuple[Candidate, tuple[float, ...]]],
    nl: tuple[float, ...],
    theta: FloatArray,
) -> tuple[tuple[float, ...], FloatArray, FloatArray, FloatArray]:
    """``least_squares`` over the log of one nonlinear parameter (the linear ones
    eliminated by bounded linear least squares: variable projection)."""
    cache: dict[float, tuple[FloatArray, FloatArray, FloatArray]] = {}

    def f(z: FloatArray) -> FloatArray:
        v = float(np.exp(z[0]))
        if v not in cache:
            th, s_tr, s_te, _ = _fit_parts(d, train, test, [*others, (cand, (v, *nl[1:]))])
            cache[v] = (th, s_tr, s_te)
        return np.sqrt(np.array([cache[v][1].sum()]))

    z0 = np.array([math.log(nl[0])])
    try:
        res = least_squares(f, z0, bounds=(z0 - 0.5, z0 + 0.5), diff_step=1e-3, max_nfev=12)
        v = float(np.exp(res.x[0]))
        f(res.x)
        th, s_tr, s_te = cache[v]
        if s_tr.sum() <= f(z0)[0] ** 2:
            return (v, *nl[1:]), th, s_tr, s_te
    except (ValueError, np.linalg.LinAlgError):
        pass  # the refinement failed: the grid's value stands
    th, s_tr, s_te = cache[float(np.exp(z0[0]))]
    return nl, th, s_tr, s_te


def _single_task(name: str) -> tuple[str, tuple[float, ...], FloatArray, FloatArray, FloatArray]:
    d, train, test = _WORKER["ctx"]
    nl, theta, s_tr, s_te = _fit_with_grid(d, train, test, name)
    return name, nl, theta, s_tr, s_te


def _n_eff_factor(d: ReplayData) -> float:
    """Samples per independent sample of the residuals (integrated autocorrelation time)."""
    taus = []
    for g in d.groups:
        r = d.residuals[g] / d.floor[g]
        r = r - r.mean(axis=0)
        for c in range(r.shape[1]):
            x = r[:, c]
            v = float(x @ x)
            if v <= 0:
                continue
            tau = 1.0
            for k in range(1, min(200, x.size // 4)):
                rho = float(x[:-k] @ x[k:]) / v
                if rho < 0.05:
                    break
                tau += 2 * rho
            taus.append(tau)
    return float(np.median(taus)) if taus else 1.0


# ======================================================================================
# the workflow
# ======================================================================================
@dataclass
class Diagnosis:
    """Everything :func:`diagnose` found; :meth:`to_json` is the ``--json`` object."""

    verdict: str
    effects: list[dict[str, Any]]
    ranking: list[dict[str, Any]]
    gap_before: dict[str, float]
    gap_after: dict[str, float]
    where: list[str]
    localisation: dict[str, Any]
    robot: RobotConfig
    fitted_robot: RobotConfig
    before: ReplayData
    after: ReplayData
    test_segments: FloatArray
    timings: dict[str, float]
    rms_before: dict[str, float] = field(default_factory=dict)
    rms_after: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """``{"effects", "gap_before", "gap_after", "verdict"}`` plus ``ranking`` and ``where``."""
        return {
            "effects": self.effects,
            "gap_before": self.gap_before,
            "gap_after": self.gap_after,
            "verdict": self.verdict,
            "ranking": self.ranking,
            "where": self.where,
        }


def gap(d: ReplayData, test: FloatArray, floors: dict[str, FloatArray] | None = None) -> dict[str, float]:
    """The model--measurement gap on the held-out segments ``test``.

    Per channel (SI units): the residual RMS in excess of the white-noise floor,
    ``sqrt(max(rms^2 - floor^2, 0))`` -- the part of the disagreement a better model could
    remove (noise never goes away).  ``overall``: the RMS over all channels of that
    excess divided by the floor (dimensionless).  ``floors`` default to ``d``'s own; pass
    the nominal replay's floors to compare two replays on one scale.
    """
    mk = np.isin(d.segment, test)
    out: dict[str, float] = {}
    norm = []
    fl = floors or d.floor
    for g in d.groups:
        r = d.residuals[g][mk]
        rms = np.sqrt(np.mean(r**2, axis=0))
        ex = np.sqrt(np.maximum(rms**2 - fl[g] ** 2, 0.0))
        for name, v in zip(d.channel_names(g), ex, strict=True):
            out[name] = float(v)
        norm.append((ex / fl[g]) ** 2)
    out["overall"] = float(np.sqrt(np.mean(np.concatenate(norm)))) if norm else 0.0
    return out


def rms_table(d: ReplayData, test: FloatArray) -> dict[str, float]:
    """Plain held-out residual RMS per channel (SI units)."""
    mk = np.isin(d.segment, test)
    out: dict[str, float] = {}
    for g in d.groups:
        rms = np.sqrt(np.mean(d.residuals[g][mk] ** 2, axis=0))
        out.update({name: float(v) for name, v in zip(d.channel_names(g), rms, strict=True)})
    return out


def _ci(
    d: ReplayData,
    fit_parts: Sequence[tuple[Candidate, tuple[float, ...]]],
    theta: FloatArray,
    st: _Stats,
    train: FloatArray,
    sse: float,
    n: float,
    tau: float,
) -> list[dict[str, Any]]:
    """95 % confidence half-widths per effect (delta method on the linear parameters, with
    the residual variance and the effective sample size ``n / tau``)."""
    w = np.bincount(train.astype(int), minlength=st.G.shape[0]).astype(float)
    G = np.einsum("s,sgkl->kl", w, st.G)
    K = G.shape[0]
    out: list[dict[str, Any]] = []
    s2 = sse / max(1.0, n - K) * tau
    cov = s2 * np.linalg.pinv(G) if K else np.zeros((0, 0))
    off = 0
    z = 1.959964
    for cand, nl in fit_parts:
        k = cand.n_linear(d) if cand.linear else 0
        th = theta[off : off + k]
        C = cov[off : off + k, off : off + k]
        names, Jp = cand.param_jacobian(th, nl)
        ci: dict[str, Any] = {}
        if names:
            var = np.einsum("ik,kl,il->i", Jp, C, Jp)
            half = z * np.sqrt(np.maximum(var, 0.0))
            flat = {nm: float(h) for nm, h in zip(names, half, strict=True)}
            ci = _unflatten(flat)
        out.append(ci)
        off += k
    return out


def _intervals(params: dict[str, Any], half: dict[str, Any]) -> dict[str, Any]:
    """``{name: [low, high]}`` (element-wise for vectors) from values and half-widths; a
    parameter without a half-width (a grid value at the grid's resolution) gets none."""
    out: dict[str, Any] = {}
    for key, val in params.items():
        if key not in half:
            continue
        v = np.asarray(val, dtype=float)
        h = np.asarray(half[key], dtype=float).reshape(v.shape) if np.size(half[key]) == v.size else None
        if h is None:
            continue
        lo, hi = v - h, v + h
        out[key] = [float(lo), float(hi)] if v.ndim == 0 else np.stack([lo, hi], axis=-1).tolist()
    return out


def _unflatten(flat: dict[str, float]) -> dict[str, Any]:
    """``{"com_offset[0]": v, ...}`` -> ``{"com_offset": [v, ...]}`` (nested for [i][j])."""
    out: dict[str, Any] = {}
    for key, v in flat.items():
        if "[" not in key:
            out[key] = v
            continue
        base = key[: key.index("[")]
        idx = [int(s) for s in key[key.index("[") + 1 : -1].split("][")]
        if len(idx) == 1:
            out.setdefault(base, []).append(v)
        else:
            lst = out.setdefault(base, [])
            while len(lst) <= idx[0]:
                lst.append([])
            lst[idx[0]].append(v)
    return out


def _progress_factory(enabled: bool) -> tuple[Progress, Callable[[], None]]:
    if not enabled:
        return (lambda _s, _f: None), (lambda: None)
    from rich.console import Console
    from rich.progress import BarColumn, TextColumn, TimeElapsedColumn
    from rich.progress import Progress as RichProgress

    prog = RichProgress(
        TextColumn("[bold]diagnose[/bold] {task.description}"), BarColumn(), TimeElapsedColumn(),
        transient=False, console=Console(stderr=True),
    )  # fmt: skip
    prog.start()
    task = prog.add_task("replay", total=1.0)

    def update(desc: str, frac: float) -> None:
        prog.update(task, description=desc, completed=frac)

    return update, prog.stop


def diagnose(
    rec: Recording,
    robot: RobotConfig | str | None = None,
    *,
    out: str | Path | None = None,
    workers: int = 2,
    progress: bool = False,
    rate_hz: float = 200.0,
    segment_s: float = 2.0,
    min_gain: float = 0.05,
    alpha: float = 1e-3,
    max_effects: int = 3,
    n_bootstrap: int = 30,
    top: int = 4,
    seed: int = 0,
) -> Diagnosis:
    """Run the workflow on a recording (see the module docstring).

    Parameters
    ----------
    rec : the recording
    robot : the model (default: the recording's own robot file)
    out : directory for ``report.md``, ``report.html``, figures and ``robot.yaml`` (None: none)
    workers : processes of the candidate-fitting pool (1: in this process)
    progress : show a progress bar on stderr
    rate_hz, segment_s : analysis rate (Hz) and hold-out segment length (s)
    min_gain : least held-out relative reduction of the touched groups' squared residual
    alpha : significance level of the likelihood-ratio test
    max_effects : most effects named
    n_bootstrap : bootstrap resamples of the training segments
    top : candidates carried into the pair fits and the re-simulation check
    seed : seeds the bootstrap
    """
    timings: dict[str, float] = {}
    t0 = time.perf_counter()
    update, stop = _progress_factory(progress)
    try:
        model = robot_of(rec, robot)
        update("replay", 0.02)
        d = replay(rec, model, rate_hz=rate_hz, segment_s=segment_s)
        timings["replay_s"] = time.perf_counter() - t0
        S = int(d.segment.max()) + 1
        if S < 3:
            raise RecordingError(f"recording too short: {S} segments of {segment_s} s (need >= 3)")
        all_segs = np.arange(S)
        test = all_segs[all_segs % 3 == 2]
        train = all_segs[all_segs % 3 != 2]
        update("localise", 0.08)
        from calibration.diagnose_report import localise

        loc = localise(d)
        timings["localise_s"] = time.perf_counter() - t0 - timings["replay_s"]
        tau = _n_eff_factor(d)

        # -- name: single candidates on the pool ----------------------------------------
        names = [n for n in EFFECT_NAMES if CANDIDATES[n].available(d)]
        update("fit candidates", 0.12)
        singles: dict[str, tuple[tuple[float, ...], FloatArray, FloatArray, FloatArray]] = {}
        t1 = time.perf_counter()
        if workers > 1:
            order = sorted(
                names, key=lambda n: n not in ("actuation_delay", "pulley_kinematics", "stribeck_friction")
            )
            with ProcessPoolExecutor(
                max_workers=workers, initializer=_init_worker, initargs=(d, train, test)
            ) as ex:
                for k, (name, nl, th, s_tr, s_te) in enumerate(ex.map(_single_task, order)):
                    singles[name] = (nl, th, s_tr, s_te)
                    update(f"fit candidates ({k + 1}/{len(order)})", 0.12 + 0.5 * (k + 1) / len(order))
        else:
            for k, name in enumerate(names):
                singles[name] = _fit_with_grid(d, train, test, name)
                update(f"fit candidates ({k + 1}/{len(names)})", 0.12 + 0.5 * (k + 1) / len(names))
        timings["fit_s"] = time.perf_counter() - t1

        groups = d.groups
        base_terms = _terms(d, [])
        base_st = _stats(d, base_terms)
        base_tr = _sse(base_st, train, np.zeros(0))
        base_te = _sse(base_st, test, np.zeros(0))
        n_tr = float(_count(base_st, train).sum())
        rng = np.random.default_rng(seed)

        def touched(name_list: Sequence[str]) -> npt.NDArray[np.bool_]:
            return np.array([any(g in candidate(nm).groups for nm in name_list) for g in groups])

        ranking: list[dict[str, Any]] = []
        for name in names:
            nl, th, s_tr, s_te = singles[name]
            mk = touched([name])
            k = candidate(name).n_linear(d) * bool(candidate(name).linear) + len(candidate(name).nonlinear)
            gain = float((base_te - s_te).sum())
            rel = float((base_te[mk] - s_te[mk]).sum() / max(base_te[mk].sum(), 1e-300))
            lr = (n_tr / tau) * math.log(max(base_tr.sum(), 1e-300) / max(s_tr.sum(), 1e-300))
            ranking.append({
                "name": name, "held_out_gain": gain, "held_out_rel_gain": rel, "lr": lr, "k": k,
                "p_value": float(stats.chi2.sf(max(lr, 0.0), max(k, 1))),
                "delta_bic": -lr + k * math.log(n_tr / tau),
                "params": candidate(name).params(th, nl),
            })  # fmt: skip
        ranking.sort(key=lambda r: -r["held_out_gain"])
        te_of = {name: float(singles[name][3][touched([name])].sum()) for name in names}
        ranking = _parsimony(ranking, te_of)

        # -- forward selection with pairs ------------------------------------------------
        update("select (pairs, bootstrap)", 0.65)
        accepted: list[tuple[Candidate, tuple[float, ...]]] = []
        cur_tr, cur_te = base_tr, base_te
        cur_theta = np.zeros(0)
        evidence: dict[str, dict[str, float]] = {}
        pool_names = [r["name"] for r in ranking]
        for _step in range(max_effects):
            options: list[
                tuple[float, str, tuple[float, ...], FloatArray, FloatArray, FloatArray, list[Any]]
            ] = []
            # first step: the best singles; later steps: every remaining candidate, fitted
            # jointly with the accepted ones (a weak effect can hide behind a strong one)
            names_step = pool_names[:top] if not accepted else _screen(d, train, test, pool_names, accepted,
                                                                        singles, cur_te, top)  # fmt: skip
            for name in names_step:
                if any(c.name == name for c, _ in accepted):
                    continue
                if name == "coulomb_friction" and any(c.name == "stribeck_friction" for c, _ in accepted):
                    continue  # the Stribeck curve contains a Coulomb level
                # nested: a Stribeck curve replaces an accepted Coulomb level
                base = [
                    p
                    for p in accepted
                    if not (name == "stribeck_friction" and p[0].name == "coulomb_friction")
                ]
                if accepted:
                    nl, th, s_tr, s_te = _fit_with_grid(d, train, test, name, base)
                else:
                    nl, th, s_tr, s_te = singles[name]
                options.append((float((cur_te - s_te).sum()), name, nl, th, s_tr, s_te, base))
            if not options:
                break
            options.sort(key=lambda o: -o[0])
            if not accepted:
                order = [r["name"] for r in ranking]
                options.sort(key=lambda o: order.index(o[1]) if o[1] in order else len(order))
            gain, name, nl, th, s_tr, s_te, base = options[0]
            cand = candidate(name)
            k_new = (cand.n_linear(d) if cand.linear else 0) + len(cand.nonlinear)
            if len(base) < len(accepted):
                k_new -= 1
            mk = touched([name])
            rel = float((cur_te[mk] - s_te[mk]).sum() / max(cur_te[mk].sum(), 1e-300))
            lr = (n_tr / tau) * math.log(max(cur_tr.sum(), 1e-300) / max(s_tr.sum(), 1e-300))
            p = float(stats.chi2.sf(max(lr, 0.0), max(k_new, 1)))
            dbic = -lr + max(k_new, 1) * math.log(n_tr / tau)
            # bootstrap inclusion: resample training segments, is this still the best option?
            parts_opts = {o[1]: [*o[6], (candidate(o[1]), o[2])] for o in options[: min(4, len(options))]}
            st_opts = {nm: _stats(d, _terms(d, pp)) for nm, pp in parts_opts.items()}
            bnd = {nm: _bounds(d, pp) for nm, pp in parts_opts.items()}
            wins = 0
            for _b in range(n_bootstrap):
                bs = rng.choice(train, size=train.size, replace=True)
                vals = {nm: _sse(stt, test, _solve(stt, bs, *bnd[nm])) for nm, stt in st_opts.items()}
                best_nm = min(vals, key=lambda k: float(vals[k].sum()))
                small = NESTED.get(best_nm)
                if small is not None and small in vals:
                    tg = touched([small])  # parsimony, as in the ranking
                    if float(vals[best_nm][tg].sum()) > (1.0 - NESTED_GAIN) * float(vals[small][tg].sum()):
                        best_nm = small
                wins += best_nm == name
            inclusion = wins / max(1, n_bootstrap)
            need = NESTED_GAIN if len(base) < len(accepted) else min_gain
            ok = rel >= need and p < alpha and dbic < 0 and inclusion >= 0.5
            evidence[name] = {
                "held_out_rel_gain": rel, "lr": lr, "p_value": p, "delta_bic": dbic,
                "bootstrap_inclusion": inclusion, "accepted": float(ok),
            }  # fmt: skip
            if not ok:
                break
            accepted = [*base, (cand, nl)]
            cur_tr, cur_te, cur_theta = s_tr, s_te, th
            # the already-accepted nonlinear parameters stay; refit them with the new one
            accepted = _refit_nonlinear(d, train, test, accepted)
            cur_theta, cur_tr, cur_te, _ = _fit_parts(d, train, test, accepted)
        timings["select_s"] = time.perf_counter() - t0 - sum(timings.values())

        # -- add: parameters, CI, robot file, re-simulation --------------------------------
        update("re-simulate", 0.8)
        effects_out: list[dict[str, Any]] = []
        fitted_robot = model
        if accepted:
            st_acc = _stats(d, _terms(d, accepted))
            cis = _ci(d, accepted, cur_theta, st_acc, train, float(cur_tr.sum()), n_tr, tau)
            off = 0
            fitted = []
            for (cand, nl), ci in zip(accepted, cis, strict=True):
                k = cand.n_linear(d) if cand.linear else 0
                params = cand.params(cur_theta[off : off + k], nl)
                off += k
                ci = _nl_ci(d, train, test, accepted, cand, nl, ci, cur_tr, tau)
                effects_out.append(
                    {
                        "name": cand.name,
                        "params": params,
                        "ci95": _intervals(params, ci),
                        "evidence": evidence[cand.name],
                    }
                )
                fitted.append((cand.name, params))
            fitted_robot = apply_effects(model, fitted)
        eps = None
        for cand, nl in accepted:
            if cand.name == "coulomb_friction":
                eps = nl[0]
            elif cand.name == "stribeck_friction":
                eps = nl[1]
        after = (
            replay(rec, fitted_robot, rate_hz=rate_hz, segment_s=segment_s, sign_eps=eps) if accepted else d
        )
        g_before = gap(d, test, d.floor)
        g_after = gap(after, test, d.floor)
        timings["resimulate_s"] = time.perf_counter() - t0 - sum(timings.values())
        if not accepted:
            verdict = NO_DISCREPANCY
        else:
            verdict = "discrepancy explained by " + ", ".join(c.name for c, _ in accepted)
        for r in ranking:
            r["evidence"] = evidence.get(r["name"], {})
        diag = Diagnosis(
            verdict=verdict, effects=effects_out, ranking=ranking, gap_before=g_before, gap_after=g_after,
            where=loc["sentences"], localisation=loc, robot=model, fitted_robot=fitted_robot, before=d,
            after=after, test_segments=test, timings=timings, rms_before=rms_table(d, test),
            rms_after=rms_table(after, test),
        )  # fmt: skip
        if out is not None:
            update("report", 0.9)
            from calibration.diagnose_report import write_report

            write_report(diag, Path(out))
        timings["total_s"] = time.perf_counter() - t0
        update("done", 1.0)
        return diag
    finally:
        stop()


def _screen(
    d: ReplayData,
    train: FloatArray,
    test: FloatArray,
    names: Sequence[str],
    accepted: Sequence[tuple[Candidate, tuple[float, ...]]],
    singles: dict[str, tuple[tuple[float, ...], FloatArray, FloatArray, FloatArray]],
    cur_te: FloatArray,
    top: int,
) -> list[str]:
    """The ``top`` remaining candidates by held-out gain when fitted jointly with the
    accepted ones at their single-fit grid values (a quick screen before the grid fits)."""
    scored = []
    done = {c.name for c, _ in accepted}
    for name in names:
        if name in done or name not in singles:
            continue
        base = [p for p in accepted if not (name == "stribeck_friction" and p[0].name == "coulomb_friction")]
        _, _, s_te, _ = _fit_parts(d, train, test, [*base, (candidate(name), singles[name][0])])
        scored.append((float((cur_te - s_te).sum()), name))
    scored.sort(key=lambda v: -v[0])
    return [n for _, n in scored[:top]]


NESTED = {"stribeck_friction": "coulomb_friction"}  # the first contains the second
NESTED_GAIN = 0.25  # least held-out reduction for the larger of two nested candidates


def _parsimony(ranking: list[dict[str, Any]], sse_test: dict[str, float]) -> list[dict[str, Any]]:
    """Rank a candidate that contains a simpler one (:data:`NESTED`) below it unless it
    lowers the simpler one's held-out residual (of the groups they touch) by at least
    :data:`NESTED_GAIN`."""
    min_gain = NESTED_GAIN
    out = list(ranking)
    for big, small in NESTED.items():
        names = [r["name"] for r in out]
        if big not in names or small not in names:
            continue
        i, j = names.index(big), names.index(small)
        if i < j and sse_test[big] > (1.0 - min_gain) * sse_test[small]:
            item = out.pop(i)
            out.insert(j, item)
    return out


def _refit_nonlinear(
    d: ReplayData, train: FloatArray, test: FloatArray, parts: list[tuple[Candidate, tuple[float, ...]]]
) -> list[tuple[Candidate, tuple[float, ...]]]:
    """One pass of coordinate descent over the grid parameters of each accepted effect."""
    if len(parts) < 2:
        return parts
    out = list(parts)
    for i, (cand, _nl) in enumerate(out):
        if not cand.nonlinear:
            continue
        others = [p for j, p in enumerate(out) if j != i]
        nl, _, _, _ = _fit_with_grid(d, train, test, cand.name, others)
        out[i] = (cand, nl)
    return out


def _nl_ci(
    d: ReplayData,
    train: FloatArray,
    test: FloatArray,
    parts: list[tuple[Candidate, tuple[float, ...]]],
    cand: Candidate,
    nl: tuple[float, ...],
    ci: dict[str, Any],
    sse_tr: FloatArray,
    tau: float,
) -> dict[str, Any]:
    """95 % intervals of the nonlinear parameters from the profile likelihood: the values
    whose (effective) likelihood-ratio against the best stays below chi2(1, 0.95)."""
    if not cand.nonlinear:
        return ci
    names = {"stribeck_friction": ["stribeck_velocity"], "pulley_kinematics": ["pulley_radius"],
             "coulomb_friction": [], "actuation_delay": ["dead_time"]}.get(cand.name, [])  # fmt: skip
    if not names:
        return ci
    others = [p for p in parts if p[0].name != cand.name]
    n_tr = float(sum(d.residuals[g].size for g in d.groups)) * train.size / (int(d.segment.max()) + 1)
    best = float(sse_tr.sum())
    crit = stats.chi2.ppf(0.95, 1)
    v0 = nl[0]
    factors = np.geomspace(0.8, 1.25, 21) if cand.name != "actuation_delay" else None
    if factors is None:
        vals = [v0 + k * d.raw_dt for k in range(-10, 11) if v0 + k * d.raw_dt > 0]
    else:
        vals = list(v0 * factors)
    inside = []
    for v in vals:
        nlv = (v,) + tuple(nl[1:])
        _, s_tr, _, _ = _fit_parts(d, train, test, [*others, (cand, nlv)])
        lr = (n_tr / tau) * math.log(max(float(s_tr.sum()), 1e-300) / max(best, 1e-300))
        if lr <= crit:
            inside.append(v)
    out = dict(ci)
    if inside:
        # at least the profile grid's resolution (a value between grid points cannot be excluded)
        step = d.raw_dt if factors is None else v0 * float(factors[1] / factors[0] - 1.0)
        out[names[0]] = float(max(abs(max(inside) - v0), abs(v0 - min(inside)), step))
    return out


# ======================================================================================
# command line
# ======================================================================================
def diagnose_file(
    path: str | Path, robot: str | None = None, out: str | Path | None = None, **kw: Any
) -> Diagnosis:
    """:func:`diagnose` on a recording file (``.cdpr`` directory, ``.parquet`` or ``.csv``)."""
    rec = read_recording(path)
    return diagnose(rec, robot, out=out, **kw)


def add_parser(sub: Any) -> argparse.ArgumentParser:
    """Add the ``diagnose`` subcommand to an ``argparse`` sub-parser collection."""
    p: argparse.ArgumentParser = sub.add_parser(
        "diagnose",
        help="find where a recording and the model disagree, name the missing effect, add it",
        description="The discrepancy workflow: replay a recording against the robot model, localise the "
        "residuals, name the missing physical effect(s) from a library, fit them, write the robot file with "
        "them and show the held-out gap before and after.",
    )
    p.add_argument("recording", nargs="?", help="recording (.cdpr directory, .parquet or .csv)")
    p.add_argument("--robot", help="robot file or preset (default: the one stored in the recording)")
    p.add_argument("--out", help="directory for report.md, report.html, figures and robot.yaml")
    p.add_argument("--json", action="store_true", help="print one JSON object with the result")
    p.add_argument(
        "--demo",
        metavar="EFFECT",
        help=f"simulate a recording with EFFECT hidden ({', '.join(EFFECT_NAMES)}, or 'none'), diagnose it",
    )
    p.add_argument("--seed", type=int, default=0, help="demo seed")
    p.add_argument("--duration", type=float, default=20.0, help="demo recording length, s")
    p.add_argument("--workers", type=int, default=2, help="processes for candidate fitting")
    p.set_defaults(func=run_cli)
    return p


def run_cli(args: argparse.Namespace, con: Any = None) -> int:
    """Entry point of ``cdpr diagnose`` (``args.func(args, console)`` as the ``cdpr`` command
    calls it; ``con`` is unused: the result goes to stdout, errors to stderr).  Exit code 0,
    or 2 for bad input (a message naming the problem on stderr)."""
    demo: dict[str, Any] | None = None
    try:
        if args.demo:
            from calibration.diagnose_demo import demo_recording, demo_robot, hidden_truth

            if args.recording:
                raise RecordingError("give either a RECORDING or --demo EFFECT, not both")
            rec = demo_recording(args.demo, seed=args.seed, duration=args.duration,
                                 out=None if args.out is None else Path(args.out))  # fmt: skip
            truth = {} if args.demo == "none" else hidden_truth(args.demo, demo_robot(0.002), args.seed)[1]
            demo = {"hidden": args.demo, "truth": truth}
        else:
            if not args.recording:
                raise RecordingError("no RECORDING given (or use --demo EFFECT)")
            rec = read_recording(args.recording)
        diag = diagnose(
            rec, args.robot, out=args.out, workers=args.workers, progress=sys.stderr.isatty() or not args.json
        )
    except (RecordingError, KeyError, ValueError, FileNotFoundError) as exc:
        msg = exc.args[0] if isinstance(exc, KeyError) and exc.args else str(exc)
        print(f"cdpr diagnose: error: {msg}", file=sys.stderr)
        return 2
    if args.json:
        obj = diag.to_json()
        if demo is not None:
            obj["demo"] = demo
        print(json.dumps(obj, default=_json_default))
    else:
        if demo is not None:
            truth_text = json.dumps(demo["truth"], default=_json_default)
            print(f"demo: hidden in the plant: {demo['hidden']} {truth_text}")
        print(diag.verdict)
        for line in diag.where:
            print(f"  where: {line}")
        for e in diag.effects:
            print(f"  {e['name']}: {json.dumps(e['params'], default=_json_default)}")
        print(f"  held-out gap overall: {diag.gap_before['overall']:.3g} -> {diag.gap_after['overall']:.3g}")
        if args.out:
            print(f"  report: {Path(args.out) / 'report.md'}")
    return 0


def _json_default(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, np.generic):
        return o.item()
    raise TypeError(type(o).__name__)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m calibration.diagnose ...`` (the same as ``cdpr diagnose ...``)."""
    parser = argparse.ArgumentParser(prog="cdpr")
    sub = parser.add_subparsers(dest="command", required=True)
    add_parser(sub)
    args = parser.parse_args(["diagnose", *(argv if argv is not None else sys.argv[1:])])
    return int(args.func(args, None))


if __name__ == "__main__":
    raise SystemExit(main())
