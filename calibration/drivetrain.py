"""Drivetrain identification, thesis §4.2.3: fit the winch model (4.30) and show where it fails.

Per axis ``i`` (motor side, the conventions of :mod:`cdpr.drivetrain`: the motor angle
``theta`` is positive winding in, the free length is ``L = L_0 - rho theta`` with
``rho = r_D / n``), the winch model (4.30) is linear in its parameters::

    tau - rho f = i_M theta_ddot + f_v theta_dot + f_s sign(theta_dot) + k_M theta + c

with the motor torque ``tau`` (N m), the cable force ``f`` (N), the inertia ``i_M``
(kg m^2), the viscous and Coulomb friction ``f_v`` (N m s/rad) and ``f_s`` (N m), the
motor stiffness ``k_M`` (N m/rad) and a torque offset ``c`` (N m: the stiffness about an
unknown zero angle, and any torque-sensor bias).  Equation (4.30) is written with ``-r_D
f`` on the left; the gear ratio enters through ``rho``.

**Signals.**  From a recording (:mod:`cdpr.recording`) ``theta = -(length - length[0]) /
rho`` (the encoder length is ``l_home - rho theta``), and ``theta_dot``, ``theta_ddot`` are
Savitzky--Golay derivatives (:func:`scipy.signal.savgol_filter`, default window 41 ms,
cubic); the torque and the force are smoothed with the same filter, so every term of the
regression sees the same (zero-phase) low-pass.  The ``velocity_i`` column is not used:
differentiating one signal keeps the regressors consistent.  Edges of half a window are
dropped.

**Fit.**  Ordinary least squares of the full model (4.30) and of its linear part (no
``sign`` term).  The residuals of smoothed, 1 kHz data are strongly autocorrelated, so the
standard errors are Newey--West (heteroscedasticity and autocorrelation consistent) with
a Bartlett window of two filter lengths, not the optimistic ``s^2 (X^T X)^-1``.

**Where it fails** (thesis §4.2.3: "no feasible parameter set could be found", because
the friction is non-linear and time-varying).  The result carries an ``evidence`` list of
:class:`Finding` s in plain language, each with the channel (``torque_i``), a statistic, the
threshold it crossed and the effects it suggests (identifiers of the discrepancy
workflow's library: ``viscous_friction``, ``coulomb_friction``, ``stribeck_friction``,
``cable_elasticity``, ``pulley_kinematics``, ``com_offset``, ``payload_mass``,
``anchor_error``, ``drum_radius``, ``actuation_delay``, ``imu_bias``).  The tests:

``velocity_reversal_jump``
    the linear model's residual jumps at the velocity reversals, in the direction of the
    new motion, consistently (median jump over the noise floor, and the fraction of
    reversals that agree): a friction level that flips with the direction.
``infeasible_parameter``
    a physical parameter of (4.30) is negative beyond three standard errors.
``stiction``
    the drum dwells at rest (a noticeable fraction of the time at reversals) while the
    net torque it holds varies far beyond the noise: break-away friction.
``speed_dependent_friction``
    after (4.30), the friction residual (residual times ``sign(theta_dot)``) is larger at
    low speeds than at high speeds: a Stribeck curve (or a velocity-weakening law).
``time_varying_friction``
    (4.30) fitted on consecutive time segments gives Coulomb (or viscous) levels that
    differ beyond their standard errors: wear, temperature, lubrication ((3.12)).
``unexplained_residual``
    the residual of (4.30) is several times the noise floor (the noise of the smoothed
    torque balance, from the high-pass part of the raw signals).

A viscous-only drivetrain gives none of them and recovers ``i_M`` and ``f_v`` to a few
per cent.  The parameters map back to the plant's effects with
:meth:`AxisFit.friction` (a :class:`cdpr.drivetrain.FrictionParams`).
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt
from scipy.signal import savgol_coeffs, savgol_filter
from scipy.stats import chi2

from cdpr.config import RobotConfig, RobotConfigError, load_robot, robot_from_dict
from cdpr.drivetrain import FrictionParams, sliding_friction
from cdpr.recording import Recording, RecordingError, read_recording
from cdpr.types import FloatArray

__all__ = [
    "EFFECT_NAMES",
    "PARAMETERS",
    "Finding",
    "AxisFit",
    "DrivetrainSignals",
    "DrivetrainIdentification",
    "drivetrain_signals",
    "fit_winch",
    "identify_drivetrain",
    "simulate_drivetrain_recording",
    "add_drivetrain_parser",
    "cmd_calibrate_drivetrain",
]

#: effect identifiers of the discrepancy workflow (``suggests`` uses only these)
EFFECT_NAMES = (
    "viscous_friction", "coulomb_friction", "stribeck_friction", "cable_elasticity",
    "pulley_kinematics", "com_offset", "payload_mass", "anchor_error", "drum_radius",
    "actuation_delay", "imu_bias",
)  # fmt: skip
#: parameters of (4.30) in the order of the regression (units: kg m^2, N m s/rad, N m, N m/rad, N m)
PARAMETERS = ("inertia", "viscous", "coulomb", "stiffness", "offset")
_UNITS = {
    "inertia": "kg m^2",
    "viscous": "N m s/rad",
    "coulomb": "N m",
    "stiffness": "N m/rad",
    "offset": "N m",
}
_PHYSICAL = ("inertia", "viscous", "coulomb", "stiffness")  # must be >= 0


@dataclass(frozen=True)
class Finding:
    """One plain-language piece of evidence of where (4.30) fails.

    Attributes
    ----------
    finding : the sentence, e.g. "torque_3 residual jumps by 0.21 N m at 17 of 18 velocity reversals"
    kind : machine-readable test name (see the module docstring)
    channel : the channel concerned, ``torque_i``
    statistic : the test statistic (its meaning is in ``details["statistic"]``)
    threshold : the value it had to exceed
    suggests : effect identifiers (:data:`EFFECT_NAMES`) that would explain it, most likely first
    details : numbers behind the sentence (SI units)
    """

    finding: str
    kind: str
    channel: str
    statistic: float
    threshold: float
    suggests: tuple[str, ...]
    details: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "finding": self.finding, "kind": self.kind, "channel": self.channel,
            "statistic": _jf(self.statistic), "threshold": _jf(self.threshold),
            "suggests": list(self.suggests), "details": _jsonable(self.details),
        }  # fmt: skip


def _jf(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _jsonable(v: Any) -> Any:
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if isinstance(v, list | tuple | np.ndarray):
        return [_jsonable(x) for x in v]
    if isinstance(v, float | np.floating):
        return _jf(float(v))
    if isinstance(v, np.integer):
        return int(v)
    return v


@dataclass(frozen=True)
class AxisFit:
    """The fit of (4.30) on one axis.

    Attributes
    ----------
    axis : axis index ``i``
    params, se : (4.30) parameters :data:`PARAMETERS` and their Newey--West standard errors
    linear_params, linear_se : the same without the Coulomb term (``coulomb`` absent)
    residual_rms, linear_residual_rms : RMS residual (N m) of (4.30) and of its linear part
    noise_floor : RMS (N m) that measurement noise alone leaves in the smoothed torque balance
    r2 : coefficient of determination of (4.30)
    n_samples : samples used
    nominal_inertia : ``i_M`` of the robot file (rotor + drum at the motor), kg m^2
    regressor_rms : RMS of each regressor (``theta_ddot``, ``theta_dot``, ``sign``, ``theta``, 1),
        so that ``abs(param) * regressor_rms`` is the torque (N m) a term contributes
    """

    axis: int
    params: dict[str, float]
    se: dict[str, float]
    linear_params: dict[str, float]
    linear_se: dict[str, float]
    residual_rms: float
    linear_residual_rms: float
    noise_floor: float
    r2: float
    n_samples: int
    nominal_inertia: float
    regressor_rms: dict[str, float] = field(default_factory=dict)

    def infeasible(self) -> list[str]:
        """Physical parameters of (4.30) that are negative beyond three standard errors *and*
        by more torque than the noise floor (``|param| * regressor_rms > noise_floor``): a
        statistically and practically significant sign error."""
        return [
            k
            for k in _PHYSICAL
            if self.params[k] < -3.0 * self.se[k]
            and -self.params[k] * self.regressor_rms.get(k, 1.0) > self.noise_floor
        ]

    @property
    def channel(self) -> str:
        """``torque_i``."""
        return f"torque_{self.axis}"

    @property
    def feasible(self) -> bool:
        """No physical parameter of (4.30) is significantly negative (:meth:`infeasible`)."""
        return not self.infeasible()

    def friction(self) -> FrictionParams:
        """The fitted friction as :class:`cdpr.drivetrain.FrictionParams` (negative values
        clipped to 0), usable as the plant's ``friction`` effect."""
        fv = max(self.params["viscous"], 0.0)
        fc = max(self.params["coulomb"], 0.0)
        return FrictionParams(viscous=fv, coulomb=fc, static=fc)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return _jsonable({
            "axis": self.axis, "channel": self.channel, "params": self.params, "se": self.se,
            "units": _UNITS, "linear_params": self.linear_params, "linear_se": self.linear_se,
            "residual_rms_Nm": self.residual_rms, "linear_residual_rms_Nm": self.linear_residual_rms,
            "noise_floor_Nm": self.noise_floor, "r2": self.r2, "n_samples": self.n_samples,
            "nominal_inertia_kgm2": self.nominal_inertia, "feasible": self.feasible,
            "infeasible": self.infeasible(), "regressor_rms": self.regressor_rms,
        })  # fmt: skip


@dataclass(frozen=True)
class DrivetrainSignals:
    """Smoothed drivetrain signals, (N, m) arrays on the motor side.

    ``t`` (N,) s; ``theta`` rad (0 at the first sample), ``omega`` rad/s, ``alpha`` rad/s^2;
    ``torque`` N m and ``force`` N smoothed; ``drive`` the raw ``tau - rho f`` (N m) and
    ``drive_smooth`` its smoothed value; ``rho`` (m,) m/rad; ``smoothing_gain`` the RMS gain
    of the smoothing filter on white noise; ``window`` its length in samples.
    """

    t: FloatArray
    theta: FloatArray
    omega: FloatArray
    alpha: FloatArray
    torque: FloatArray
    force: FloatArray
    drive: FloatArray
    drive_smooth: FloatArray
    rho: FloatArray
    smoothing_gain: float
    window: int


def _rho(robot: RobotConfig) -> FloatArray:
    return np.array(
        [d.radius / mo.gear_ratio for d, mo in zip(robot.drum_list, robot.motor_list, strict=True)]
    )


def drivetrain_signals(
    rec: Recording,
    robot: RobotConfig,
    *,
    window_s: float = 0.041,
    polyorder: int = 3,
    torque_alignment: float | None = None,
) -> DrivetrainSignals:
    """Motor angle, its smoothed derivatives, torque and force from a recording.

    Needs the columns ``t``, ``length_i``, ``torque_i`` and ``force_i`` (cable force);
    ``t`` must be uniformly sampled (within 1 %).  ``torque_alignment`` (in samples) says
    which instant the torque of row ``k`` belongs to, ``t_k + torque_alignment h``: 0 for a
    torque measured at the sample instant, -0.5 for the torque held over the period that
    ends at the sample (a zero-order-hold command read back, as the simulated drive and
    :func:`simulate_drivetrain_recording` report it).  Default: the recording's metadata key
    ``torque_alignment``, else 0.  A half-sample misalignment shows up as a spurious
    delay (a few per cent of inertia and a Coulomb-like bias), so it matters.  Raises
    :class:`ValueError` naming what is missing or wrong.
    """
    m = rec.m
    if m != robot.m:
        raise ValueError(f"recording has {m} axes but robot {robot.name} has {robot.m} cables")
    if "force_0" not in rec.data:
        raise ValueError(
            "recording has no cable force (force_i columns): the winch model (4.30) balances the "
            "motor torque against r_D f; record with a force sensor"
        )
    t = rec.t
    if t.size < 10:
        raise ValueError(f"recording has {t.size} samples; need at least 10")
    dt = np.diff(t)
    h = float(np.median(dt))
    if not (h > 0) or np.max(np.abs(dt - h)) > 0.01 * h:
        raise ValueError(
            f"t: not uniformly sampled (steps from {dt.min():.3g} to {dt.max():.3g} s); "
            "resample the recording to a fixed rate first"
        )
    length = np.asarray(rec.axis("length"), dtype=float)
    tau = np.asarray(rec.axis("torque"), dtype=float)
    f = np.asarray(rec.axis("force"), dtype=float)
    for name, arr in (("length", length), ("torque", tau), ("force", f)):
        bad = np.argwhere(~np.isfinite(arr))
        if bad.size:
            r, c = (int(v) for v in bad[0])
            raise ValueError(f"{name}_{c}: non-finite value at row {r} (t = {t[r]:.4f} s)")
    shift = (
        float(rec.meta.get("torque_alignment", 0.0)) if torque_alignment is None else float(torque_alignment)
    )
    if not (math.isfinite(shift) and abs(shift) <= 5):
        raise ValueError(f"torque_alignment: must be a finite number of samples in [-5, 5], got {shift}")
    if shift != 0.0:
        tau = np.column_stack([np.interp(t, t + shift * h, tau[:, i]) for i in range(m)])
    win = int(round(window_s / h)) | 1
    win = max(win, polyorder + 2 + (polyorder + 2 + 1) % 2)
    if win >= t.size:
        raise ValueError(f"recording of {t.size} samples is shorter than the smoothing window ({win})")
    rho = _rho(robot)
    theta = -(length - length[0]) / rho
    sg: dict[str, Any] = {"window_length": win, "polyorder": polyorder, "axis": 0}
    th_s = savgol_filter(theta, **sg)
    om = savgol_filter(theta, deriv=1, delta=h, **sg)
    al = savgol_filter(theta, deriv=2, delta=h, **sg)
    tau_s = savgol_filter(tau, **sg)
    f_s = savgol_filter(f, **sg)
    drive = tau - rho * f
    gain = float(np.linalg.norm(savgol_coeffs(win, polyorder)))
    return DrivetrainSignals(
        t=t, theta=th_s, omega=om, alpha=al, torque=tau_s, force=f_s, drive=drive,
        drive_smooth=tau_s - rho * f_s, rho=rho, smoothing_gain=gain, window=win,
    )  # fmt: skip


def _ols_hac(X: FloatArray, y: FloatArray, lag: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """OLS estimate, Newey--West standard errors (Bartlett window ``lag``) and residual."""
    scale = np.linalg.norm(X, axis=0)
    scale = np.where(scale > 0, scale, 1.0)
    Xs = X / scale
    beta_s, *_ = np.linalg.lstsq(Xs, y, rcond=None)
    e = y - Xs @ beta_s
    XtX_inv = np.linalg.pinv(Xs.T @ Xs)
    Z = Xs * e[:, None]
    S = Z.T @ Z
    for l in range(1, min(lag, len(y) - 1) + 1):
        G = Z[l:].T @ Z[:-l]
        S += (1.0 - l / (lag + 1.0)) * (G + G.T)
    cov = XtX_inv @ S @ XtX_inv
    se = np.sqrt(np.clip(np.diag(cov), 0.0, None)) / scale
    return beta_s / scale, se, e


def fit_winch(
    theta: npt.ArrayLike,
    omega: npt.ArrayLike,
    alpha: npt.ArrayLike,
    drive: npt.ArrayLike,
    *,
    coulomb: bool = True,
    lag: int = 80,
) -> tuple[dict[str, float], dict[str, float], FloatArray]:
    """Least-squares fit of (4.30) on one axis: ``drive = tau - rho f`` (N m) against the
    motor angle (rad), speed (rad/s) and acceleration (rad/s^2).

    Returns ``(params, standard errors, residual)`` with the keys of :data:`PARAMETERS`
    (without ``coulomb`` when ``coulomb=False``); Newey--West errors with window ``lag``.
    """
    th, om, al, y = (np.asarray(v, dtype=float).reshape(-1) for v in (theta, omega, alpha, drive))
    cols = [al, om] + ([np.sign(om)] if coulomb else []) + [th, np.ones_like(th)]
    names = ["inertia", "viscous"] + (["coulomb"] if coulomb else []) + ["stiffness", "offset"]
    beta, se, e = _ols_hac(np.column_stack(cols), y, lag)
    return dict(zip(names, map(float, beta), strict=True)), dict(zip(names, map(float, se), strict=True)), e


def _predict(params: dict[str, float], theta: FloatArray, omega: FloatArray, alpha: FloatArray) -> FloatArray:
    """``tau - rho f`` that (4.30) predicts, friction through :func:`cdpr.drivetrain.sliding_friction`."""
    fc = params.get("coulomb", 0.0)
    fr = np.array([sliding_friction(float(w), params["viscous"], fc, fc, 0.0, 2.0) for w in omega])
    out: FloatArray = params["inertia"] * alpha + fr + params["stiffness"] * theta + params["offset"]
    return out


@dataclass(frozen=True)
class DrivetrainIdentification:
    """Result of :func:`identify_drivetrain`: one :class:`AxisFit` per axis and the evidence.

    ``evidence`` is the list the discrepancy workflow consumes (:meth:`evidence_dicts`).
    """

    axes: tuple[AxisFit, ...]
    evidence: tuple[Finding, ...]
    robot: str
    duration: float

    @property
    def feasible(self) -> bool:
        """Every axis has a physically feasible parameter set."""
        return all(a.feasible for a in self.axes)

    def evidence_dicts(self) -> list[dict[str, Any]]:
        """The evidence as plain dicts (``finding``, ``kind``, ``channel``, ``statistic``, ...)."""
        return [f.to_dict() for f in self.evidence]

    def findings(self, kind: str | None = None, channel: str | None = None) -> list[Finding]:
        """The findings of one kind and/or channel."""
        return [
            f
            for f in self.evidence
            if (kind is None or f.kind == kind) and (channel is None or f.channel == channel)
        ]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form."""
        return {
            "robot": self.robot, "duration_s": self.duration, "feasible": self.feasible,
            "axes": [a.to_dict() for a in self.axes], "evidence": self.evidence_dicts(),
        }  # fmt: skip


def _reversals(omega: FloatArray, thr: float) -> list[tuple[int, int, int]]:
    """Velocity reversals ``(end of the last run, start of the next run, new direction)``:
    consecutive runs with ``|omega| > thr`` of opposite sign."""
    s = np.where(omega > thr, 1, np.where(omega < -thr, -1, 0))
    idx = np.flatnonzero(s != 0)
    out: list[tuple[int, int, int]] = []
    if idx.size < 2:
        return out
    change = np.flatnonzero(s[idx[1:]] != s[idx[:-1]])
    for k in change:
        out.append((int(idx[k]), int(idx[k + 1]), int(s[idx[k + 1]])))
    return out


def _segment_fits(
    sig_th: FloatArray, om: FloatArray, al: FloatArray, y: FloatArray, t: FloatArray, segments: int, lag: int
) -> list[tuple[float, float, dict[str, float], dict[str, float]]]:
    n = y.size
    edges = np.linspace(0, n, segments + 1).astype(int)
    out = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        if b - a < 20 * lag // 4 + 10:
            continue
        p, se, _ = fit_winch(sig_th[a:b], om[a:b], al[a:b], y[a:b], lag=lag)
        out.append((float(t[a]), float(t[b - 1]), p, se))
    return out


def identify_drivetrain(
    rec: Recording,
    robot: RobotConfig,
    *,
    axes: Sequence[int] | None = None,
    window_s: float = 0.041,
    polyorder: int = 3,
    segments: int = 6,
    rest_fraction: float = 0.02,
    torque_alignment: float | None = None,
) -> DrivetrainIdentification:
    """Fit (4.30) on every axis of a recording and collect the evidence of where it fails.

    Parameters
    ----------
    rec : a recording with ``length_i``, ``torque_i`` and ``force_i`` (:mod:`cdpr.recording`)
    robot : the robot (drum radii, gear ratios, nominal inertias)
    axes : the axes to fit (default all)
    window_s, polyorder : Savitzky--Golay smoothing window (s) and order
    segments : number of consecutive time segments for the time-variation test
    rest_fraction : fraction of the time at rest above which stiction is tested
    torque_alignment : instant of the torque samples, see :func:`drivetrain_signals`

    Raises :class:`ValueError` for a recording that lacks the needed channels.
    """
    sig = drivetrain_signals(
        rec, robot, window_s=window_s, polyorder=polyorder, torque_alignment=torque_alignment
    )
    m = robot.m
    ax = list(range(m)) if axes is None else [int(a) for a in axes]
    for a in ax:
        if not 0 <= a < m:
            raise ValueError(f"axes: {a} is not an axis of {robot.name} (0..{m - 1})")
    cut = slice(sig.window // 2, sig.t.size - sig.window // 2)
    lag = 2 * sig.window
    fits: list[AxisFit] = []
    evidence: list[Finding] = []
    jm = np.array(
        [
            mo.rotor_inertia + d.inertia / mo.gear_ratio**2
            for d, mo in zip(robot.drum_list, robot.motor_list, strict=True)
        ]
    )
    t = sig.t[cut]
    for i in ax:
        th, om, al = sig.theta[cut, i], sig.omega[cut, i], sig.alpha[cut, i]
        y = sig.drive_smooth[cut, i]
        raw = sig.drive[cut, i]
        # noise of the raw balance from its high-pass part, then through the smoothing filter
        hp = raw - y
        noise_raw = 1.4826 * float(np.median(np.abs(hp - np.median(hp))))
        floor = max(noise_raw * sig.smoothing_gain, 1e-12)
        p, se, e = fit_winch(th, om, al, y, lag=lag)
        pl, sel, el = fit_winch(th, om, al, y, coulomb=False, lag=lag)
        res = y - _predict(p, th, om, al)
        var_y = float(np.var(y))
        fit = AxisFit(
            axis=i, params=p, se=se, linear_params=pl, linear_se=sel,
            residual_rms=float(np.sqrt(np.mean(res**2))), linear_residual_rms=float(np.sqrt(np.mean(el**2))),
            noise_floor=floor, r2=1.0 - float(np.var(res)) / var_y if var_y > 0 else float("nan"),
            n_samples=int(y.size), nominal_inertia=float(jm[i]),
            regressor_rms={k: float(np.sqrt(np.mean(v**2))) for k, v in (
                ("inertia", al), ("viscous", om), ("coulomb", np.sign(om)), ("stiffness", th),
                ("offset", np.ones_like(th)))},
        )  # fmt: skip
        fits.append(fit)
        evidence += _evidence(fit, t, th, om, al, y, res, el, lag, segments, rest_fraction)
    duration = float(sig.t[-1] - sig.t[0])
    return DrivetrainIdentification(tuple(fits), tuple(evidence), robot.name, duration)


def _evidence(
    fit: AxisFit,
    t: FloatArray,
    th: FloatArray,
    om: FloatArray,
    al: FloatArray,
    y: FloatArray,
    res: FloatArray,
    res_lin: FloatArray,
    lag: int,
    segments: int,
    rest_fraction: float,
) -> list[Finding]:
    ch = fit.channel
    floor = fit.noise_floor
    out: list[Finding] = []
    w_max = float(np.max(np.abs(om))) if om.size else 0.0
    # 1. jumps of the linear model's residual at velocity reversals
    thr = 0.05 * w_max
    revs = _reversals(om, thr)
    half = max(lag // 2, 5)
    jumps = []
    for end, start, direction in revs:
        before = res_lin[max(0, end - half) : end + 1]
        after = res_lin[start : start + half]
        if before.size >= 3 and after.size >= 3:
            jumps.append(direction * (float(np.mean(after)) - float(np.mean(before))))
    if len(jumps) >= 3:
        j = np.asarray(jumps)
        med = float(np.median(j))
        agree = float(np.mean(j > 0))
        stat = med / floor
        if stat > 5.0 and agree >= 0.8:
            out.append(Finding(
                f"{ch} residual of the linear drivetrain model jumps by {med:.3g} N m (median) at "
                f"{int(np.sum(j > 0))} of {j.size} velocity reversals, always in the direction of the new "
                f"motion: a friction level that flips with the direction",
                "velocity_reversal_jump", ch, stat, 5.0, ("coulomb_friction", "stribeck_friction"),
                {"statistic": "median jump / noise floor", "median_jump_Nm": med, "reversals": j.size,
                 "agreeing_fraction": agree, "noise_floor_Nm": floor,
                 "coulomb_estimate_Nm": fit.params["coulomb"], "coulomb_se_Nm": fit.se["coulomb"]},
            ))  # fmt: skip
    # 2. physically infeasible parameters of (4.30)
    suggest = {
        "inertia": ("actuation_delay", "cable_elasticity"),
        "viscous": ("stribeck_friction", "coulomb_friction"),
        "coulomb": ("stribeck_friction",),
        "stiffness": ("cable_elasticity", "pulley_kinematics"),
    }
    for k in _PHYSICAL:
        v, s = fit.params[k], fit.se[k]
        z = -v / s if s > 0 else (math.inf if v < 0 else 0.0)
        if k in fit.infeasible():
            out.append(Finding(
                f"{ch}: the fitted {k} of (4.30) is negative ({v:.3g} {_UNITS[k]}, {z:.1f} standard errors "
                f"below 0): no physically feasible parameter set explains this axis",
                "infeasible_parameter", ch, z, 3.0, suggest[k],
                {"statistic": "-estimate / standard error", "parameter": k, "estimate": v, "se": s},
            ))  # fmt: skip
    # 3. stiction: dwelling at rest with a varying holding torque
    rest = np.abs(om) < max(0.002 * w_max, 1e-3)
    frac = float(np.mean(rest))
    if frac > rest_fraction and np.sum(rest) > 20 and np.any(~rest):
        held = (
            y[rest]
            - fit.params["stiffness"] * th[rest]
            - fit.params["offset"]
            - fit.params["inertia"] * al[rest]
        )
        spread = float(np.std(held))
        stat = spread / floor
        if stat > 5.0:
            out.append(Finding(
                f"{ch}: the drum stays at rest {100 * frac:.1f} % of the time (at the reversals) while the "
                f"torque it holds varies by {spread:.3g} N m (std), {stat:.0f} times the noise: break-away "
                f"friction (stiction) that sign(theta_dot) cannot represent",
                "stiction", ch, stat, 5.0, ("coulomb_friction", "stribeck_friction"),
                {"statistic": "std of held torque at rest / noise floor", "rest_fraction": frac,
                 "held_torque_std_Nm": spread, "held_torque_max_Nm": float(np.max(np.abs(held)))},
            ))  # fmt: skip
    # 4. speed dependence of the friction left after (4.30)
    moving = np.abs(om) > thr
    if np.sum(moving) > 10 * lag:
        speed = np.abs(om[moving])
        fr = (res * np.sign(om))[moving]
        q = np.quantile(speed, [0.0, 0.2, 0.8, 1.0])
        low = fr[speed <= q[1]]
        high = fr[speed >= q[2]]
        # independent samples: about one per filter window
        n_eff_l = max(low.size / lag, 1.0)
        n_eff_h = max(high.size / lag, 1.0)
        diff = float(np.mean(low) - np.mean(high))
        se_d = math.sqrt(np.var(low) / n_eff_l + np.var(high) / n_eff_h + 1e-300)
        stat = diff / se_d
        if stat > 4.0 and diff > 3.0 * floor:
            out.append(Finding(
                f"{ch}: after (4.30) the friction is {diff:.3g} N m higher at low speed (|theta_dot| < "
                f"{q[1]:.3g} rad/s) than at high speed (> {q[2]:.3g} rad/s): friction falls with speed "
                f"(Stribeck), which a constant Coulomb level cannot follow",
                "speed_dependent_friction", ch, stat, 4.0, ("stribeck_friction", "coulomb_friction"),
                {"statistic": "(low - high speed friction residual) / standard error", "difference_Nm": diff,
                 "low_speed_rad_s": float(q[1]), "high_speed_rad_s": float(q[2])},
            ))  # fmt: skip
    # 5. time variation: (4.30) per segment
    segs = _segment_fits(th, om, al, y, t, segments, lag)
    if len(segs) >= 3:
        for k in ("coulomb", "viscous"):
            vals = np.array([sg[2][k] for sg in segs])
            sv = np.array([sg[3][k] for sg in segs])
            w = 1.0 / np.maximum(sv, 1e-300) ** 2
            mean = float(np.sum(w * vals) / np.sum(w))
            x2 = float(np.sum(w * (vals - mean) ** 2))
            dof = len(segs) - 1
            pval = float(chi2.sf(x2, dof))
            scale = max(abs(mean), float(np.max(np.abs(vals))), 1e-12)
            rel = float((vals.max() - vals.min()) / scale)
            if pval < 1e-4 and rel > 0.2 and float(np.max(np.abs(vals))) > 2.0 * floor:
                slope = float(np.polyfit([0.5 * (a + b) for a, b, _, _ in segs], vals, 1)[0])
                out.append(Finding(
                    f"{ch}: the {k} friction of (4.30) changes over time, from {vals.min():.3g} to "
                    f"{vals.max():.3g} {_UNITS[k]} between {len(segs)} consecutive segments "
                    f"(chi^2 = {x2:.0f} on {dof} degrees of freedom): time-varying friction that constant "
                    "parameters cannot fit",
                    "time_varying_friction", ch, x2, float(chi2.isf(1e-4, dof)),
                    ("coulomb_friction", "stribeck_friction") if k == "coulomb"
                    else ("viscous_friction",),
                    {"statistic": "chi^2 of the segment estimates", "parameter": k, "p_value": pval,
                     "segment_start_s": [a for a, _, _, _ in segs], "values": vals.tolist(),
                     "se": sv.tolist(), "trend_per_s": slope},
                ))  # fmt: skip
    # 6. what is left
    ratio = fit.residual_rms / floor
    if ratio > 3.0:
        sug: list[str] = []
        for f in out:
            sug += [e for e in f.suggests if e not in sug]
        out.append(Finding(
            f"{ch}: the residual of (4.30) is {fit.residual_rms:.3g} N m RMS, {ratio:.1f} times the noise "
            f"floor ({floor:.2g} N m): the model leaves structure unexplained",
            "unexplained_residual", ch, ratio, 3.0,
            tuple(sug) or ("stribeck_friction", "actuation_delay", "cable_elasticity"),
            {"statistic": "residual RMS / noise floor", "residual_rms_Nm": fit.residual_rms,
             "noise_floor_Nm": floor, "r2": fit.r2},
        ))  # fmt: skip
    return out


# --- simulated recordings ---------------------------------------------------------------------------
def simulate_drivetrain_recording(
    robot: RobotConfig,
    friction: dict[str, Any],
    *,
    duration: float = 20.0,
    seed: int = 0,
    amplitude: float = 1.0,
    force_noise: float = 0.05,
    encoder_noise: float = 2e-5,
) -> Recording:
    """A recording of the simulated robot (:class:`cdpr.plant.Plant`) moving under a joint-space
    PD controller with the ``friction`` effect (keys of
    :func:`cdpr.drivetrain.friction_params_from_effect`), force sensors (``force_noise`` N)
    and encoder noise (``encoder_noise`` rad).

    The platform follows a smooth multi-sine about the workspace centre (x, y, z up to
    8, 6, 5 cm and yaw 0.1 rad times ``amplitude``, ramped in over 1 s), so every cable
    reverses many times; the motors get the hold torques plus ``kp (theta_ref - theta) -
    kd omega`` with the angle references of the nominal inverse kinematics (2.7), at the
    robot's control period.  Torque-mode rows of the recording format; ``torque_i`` is the
    torque read back (the one applied over the period ending at the sample), so the
    metadata says ``torque_alignment: -0.5`` (:func:`drivetrain_signals`).
    """
    from cdpr.kinematics import cable_lengths
    from cdpr.plant import Plant

    effects = dict(robot.effects)
    effects["friction"] = dict(friction)
    effects["force_sensor"] = {"noise_std": force_noise}
    effects["encoder"] = {"noise_std": encoder_noise}
    r = robot.replace(effects=effects)
    plant = Plant(r, seed=seed)
    m = r.m
    h = r.sample_times.control
    n = int(round(duration / h))
    x0 = plant.pose0
    rho = plant.params.rho_nominal
    l0 = cable_lengths(x0, r)
    tt = np.arange(n + 1) * h
    env = np.clip(tt / 1.0, 0.0, 1.0)
    env = env * env * (3.0 - 2.0 * env) * amplitude
    ref = np.tile(x0, (n + 1, 1))
    ref[:, 0] += env * 0.08 * np.sin(2 * np.pi * 0.7 * tt)
    ref[:, 1] += env * 0.06 * np.sin(2 * np.pi * 1.1 * tt + 0.5)
    ref[:, 2] += env * 0.05 * np.sin(2 * np.pi * 0.9 * tt + 1.0)
    ref[:, 5] += env * 0.1 * np.sin(2 * np.pi * 0.5 * tt)
    th_ref = (l0 - cable_lengths(ref, r)) / rho
    kp, kd = 8.0, 0.1
    cols: dict[str, list[npt.NDArray[np.float64]]] = {
        k: [] for k in ("length", "velocity", "torque", "force", "setpoint")
    }
    times = []
    hold = plant.hold_torques
    for k in range(n):
        meas = plant.measure()
        tau = hold + kp * (th_ref[k + 1] - meas.motor_angle) - kd * meas.motor_velocity
        times.append(meas.t)
        cols["length"].append(meas.cable_length)
        cols["velocity"].append(-rho * meas.motor_velocity)
        cols["torque"].append(meas.motor_torque)  # read back: held over the period ending now
        cols["setpoint"].append(tau)
        assert meas.cable_force is not None
        cols["force"].append(meas.cable_force)
        plant.step(tau)
    data: dict[str, np.ndarray] = {"t": np.asarray(times)}
    arrs = {k: np.asarray(v) for k, v in cols.items()}
    for i in range(m):
        data[f"mode_{i}"] = np.full(n, 3, dtype=np.int8)
        data[f"setpoint_{i}"] = arrs["setpoint"][:, i]
        data[f"feedforward_{i}"] = np.zeros(n)
        for name in ("length", "velocity", "torque", "force"):
            data[f"{name}_{i}"] = arrs[name][:, i]
    meta = {
        "format": "cdpr-recording", "version": 1, "m": m, "sample_rate_hz": 1.0 / h,
        "control_mode": "torque", "notes": f"simulated drivetrain identification run, friction {friction}",
        "channels": ["force"], "robot": robot.model_dump(), "torque_alignment": -0.5,
    }  # fmt: skip
    return Recording(data, meta)


# --- command line -------------------------------------------------------------------------------------
_DEMOS: dict[str, dict[str, Any]] = {
    "viscous": {"viscous": 0.002},
    "coulomb": {"viscous": 0.002, "coulomb": 0.08, "static": 0.12, "stiction_velocity": 0.05},
    "drift": {"viscous": 0.002, "coulomb": 0.05, "schedule": [[10.0, 0.12, 0.12]]},
}


def add_drivetrain_parser(csub: Any) -> None:
    """Add ``drivetrain`` to the subparsers of ``cdpr calibrate``."""
    pd = csub.add_parser(
        "drivetrain",
        help="fit the winch model (4.30) per axis and report where it fails (thesis §4.2.3)",
        description="Linear regression of tau - r_D f on the motor angle, speed and acceleration "
        "(Savitzky-Golay derivatives of the encoder lengths) with Newey-West standard errors; the "
        "evidence list says where (4.30) fails (reversal jumps, stiction, Stribeck, time variation).",
    )
    pd.add_argument(
        "recording", nargs="?", default=None, help="recording (.cdpr, .parquet, .csv) with force_i"
    )
    pd.add_argument("--robot", default=None, help="robot: preset or YAML (default: the recording's)")
    pd.add_argument("--axes", default=None, help="comma-separated axes (default all)")
    pd.add_argument("--window", type=float, default=0.041, help="smoothing window in s")
    pd.add_argument("--demo", choices=sorted(_DEMOS), default=None, help="simulate a run with this friction")
    pd.add_argument("--seed", type=int, default=0)
    pd.add_argument("--json", action="store_true", help="print one JSON object")
    pd.set_defaults(func=cmd_calibrate_drivetrain)


def cmd_calibrate_drivetrain(args: argparse.Namespace, con: Any) -> int:
    """``cdpr calibrate drivetrain``: exit code 0 when (4.30) is feasible and explains every axis,
    1 when there is evidence against it, 2 for bad input."""
    from rich.console import Console
    from rich.markup import escape

    try:
        if args.demo is not None:
            robot = load_robot(args.robot or "micarosi")
            rec = simulate_drivetrain_recording(robot, _DEMOS[args.demo], seed=args.seed)
        else:
            if args.recording is None:
                raise ValueError("give a RECORDING (or --demo viscous|coulomb|drift)")
            rec = read_recording(args.recording)
            if args.robot is not None:
                robot = load_robot(args.robot)
            elif rec.meta.get("robot"):
                robot = robot_from_dict(dict(rec.meta["robot"]), f"recording {args.recording}")
            else:
                raise ValueError("the recording names no robot: give --robot")
        axes = None if args.axes is None else [int(a) for a in args.axes.split(",") if a.strip()]
        res = identify_drivetrain(rec, robot, axes=axes, window_s=args.window)
    except (ValueError, RecordingError, RobotConfigError, OSError) as e:
        Console(stderr=True).print(f"[bold red]error:[/] {escape(str(e))}", markup=True, highlight=False)
        return 2
    if args.json:
        print(json.dumps(res.to_dict()))
    else:
        from rich.table import Table

        t = Table(title=f"drivetrain identification (4.30) of {res.robot}, {res.duration:.1f} s")
        for c in (
            "axis",
            "i_M [kg m^2]",
            "f_v [N m s/rad]",
            "f_s [N m]",
            "k_M [N m/rad]",
            "rms/noise",
            "feasible",
        ):
            t.add_column(c, justify="right")
        for a in res.axes:
            cells = [f"{a.params[k]:.4g} +- {a.se[k]:.2g}" for k in _PHYSICAL]
            t.add_row(
                str(a.axis), *cells, f"{a.residual_rms / a.noise_floor:.1f}", "yes" if a.feasible else "NO"
            )
        con.print(t)
        for f in res.evidence:
            con.print(f"[yellow]{f.kind}[/] {escape(f.finding)}  -> {', '.join(f.suggests)}")
        if not res.evidence:
            con.print("no evidence against (4.30): the winch model explains the recording")
    return 0 if res.feasible and not res.evidence else 1
