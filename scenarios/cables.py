"""Cable scenarios: resonances (§4.1, Table 4.1), decay (§4.1), damping injection (§3.5.2), winding (§3.5.3).

All four run on the single 14 mm steel cable of the Cablerobot Simulator, preset
``crs_cable`` (free length and linear density documented there): the cable runs from
the pulley exit ``a_0`` to the point ``b_0`` clamped to the ground (the fixed platform at
the centre of its workspace box).

``cable_resonance``
    The first four in-plane resonances under the pretensions C1 2600 N, C2 4500 N, C3
    7700 N, by the finite-element model's modal analysis (40 points,
    :func:`cdpr.cables.modal.modal_analysis`) and as the peaks of ``|K_zz(omega)|`` of the
    dynamic stiffness matrix (:class:`cdpr.cables.dsm.SaggingCable`), beside the
    power-spectral-density peaks measured in §4.1 (Table 4.1).  Relative errors are
    ``(model - measured) / measured`` (Table 4.1 prints ``(measured - model)/measured``).
    Table 4.1 prints 7.17 Hz for the second mode under C2, although the relative errors it
    prints beside it (-6.58 % for 10.4 Hz, -5.98 % for 9.78 Hz) imply 9.2--9.8 Hz: the
    printed value is reported as it stands.  Passes when the first mode of both models is
    within 10 % of the measurement under C2 and C3 and every mode rises from C1 to C3.
``cable_decay``
    §4.1 experiment one: the cable at 4500 N, then a step of +1000 N.  The tension step is
    the winch winding in the unstretched length that makes 5500 N; the step also deflects
    the pulley mount by 2 mm out of the cable's plane (assumed: the frame's compliance --
    §4.1 reports frame parts vibrating audibly -- and what excites the out-of-plane decay
    the thesis measured, which a symmetric cable model would not show).  Damping (2.35)
    with the identified ratios ``zeta_x, zeta_y, zeta_z = 0.0095, 0.0044, 0.0028`` along
    the cable frame (out-of-plane, longitudinal, in-plane) at each family's fundamental
    after the step; the logarithmic decrement (4.2)--(4.7) of marker five (5/8 of the way
    from the ground; assumed: the seven markers at eighths of the length) must recover
    each within 10 %.  Longitudinal: 1 s at 20 us steps; lateral: 15 s at 1 ms steps.
``cable_damping``
    §3.5.2: a cable of 10 elements at 4500 N (assumed: §3.5.2 gives no tension; C2's
    taut cable), the §4.1 damping, external step forces of 500 N downwards (assumed: the
    thesis gives neither size nor direction) on element 5 during 0.4--2.9 s, 5.15--6.15 s
    and 10.3--11.3 s, uncontrolled and with the damping injection of the three cases
    C1, C2, C3 (:class:`cdpr.cables.port_hamiltonian.DampingInjection`).  Gains: the
    collocated dampers on element 2 are Krenk's optimum for the fundamental,
    ``c = sqrt(T mu) L / (pi a)`` laterally and ``sqrt(EA mu) L / (pi a)`` along the cable
    (``a`` the damper's distance from the pulley; Krenk, "Vibrations of a taut cable with
    an external damper", J. Appl. Mech. 67, 2000); C3 damps every element
    mass-proportionally with ``zeta = 1/sqrt(2)`` at each family's fundamental.
    ``ke_reduction``: the largest reduction of the summed kinetic energy (moving mean
    over one period of the fundamental) relative to the uncontrolled cable, where the
    uncontrolled energy exceeds 1e-3 of its peak.  Thesis (Figs. 3.26, 3.27): 92.53 % (C1),
    63.82 % (C2).  Passes when C1 >= 0.90, C2 >= 0.60, C3 >= C1.
``cable_winding``
    The cable as a hoist: the drum at ``a_0`` (radius and inertia of the preset), the
    500 kg end effector of the preset hanging below with the §4.1 free length, the drum
    position-controlled to reel in 2 m in 3 s, hold 1 s, reel out again in 3 s and hold.
    Points reaching the drum are frozen (3.115) and their mass joins the drum (3.117).
    ``energy_balance_rel_error``: the largest ``|E - E_0 - W_motor + dissipated +
    capture losses|`` over the largest ``|W_motor|``.  Passes when <= 1e-3.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from scipy.ndimage import uniform_filter1d

from cdpr.cables.damping import log_decrement
from cdpr.cables.dsm import SaggingCable
from cdpr.cables.fem import FemCable, StepLoad
from cdpr.cables.modal import modal_analysis
from cdpr.cables.port_hamiltonian import DampingInjection, PortHamiltonianCable, WindingCable
from cdpr.config import RobotConfig
from cdpr.types import FloatArray
from scenarios.runner import ScenarioResult, register

CONDITIONS = {"C1": 2600.0, "C2": 4500.0, "C3": 7700.0}  # §4.1 pretensions, N
# Table 4.1, Hz
MEASURED_HZ = {
    "C1": [3.49, 6.98, 11.99, 15.98],
    "C2": [5.18, 7.17, 15.32, 21.19],
    "C3": [6.55, 13.02, 19.6, 24.72],
}
THESIS_DSM_HZ = {
    "C1": [4.40, 7.43, 11.17, 14.86],
    "C2": [5.06, 10.4, 14.67, 19.55],
    "C3": [6.44, 12.79, 19.19, 25.58],
}
THESIS_FEM_HZ = {
    "C1": [3.68, 9.43, 10.30, 12.95],
    "C2": [4.84, 9.78, 13.55, 17.04],
    "C3": [6.33, 12.33, 17.72, 22.29],
}
ZETA_41 = (0.0095, 0.0044, 0.0028)  # §4.1: x (out-of-plane), y (longitudinal), z (in-plane)
AXES = ("x", "y", "z")
FAMILIES = ("out-of-plane", "longitudinal", "in-plane")


def _ends(robot: RobotConfig) -> tuple[FloatArray, FloatArray]:
    """Pulley exit ``a_0`` and the clamped cable end ``b_0`` (platform at its workspace centre), m."""
    centre = (np.array(robot.workspace.min) + np.array(robot.workspace.max)) / 2.0
    return robot.a[0].copy(), centre + robot.b[0]


def _mpl() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


# ======================================================================================
# cable_resonance
# ======================================================================================
@register(
    "cable_resonance",
    "first four cable resonances by FEM and DSM vs measured (thesis Table 4.1)",
    "crs_cable",
)
def run_resonance(robot: RobotConfig, seed: int = 0, out: Path | None = None) -> ScenarioResult:
    """Run the scenario; see the module docstring."""
    a, b = _ends(robot)
    fem: dict[str, list[float]] = {}
    fem_oop: dict[str, list[float]] = {}
    dsm: dict[str, list[float]] = {}
    lam2: dict[str, float] = {}
    valid: dict[str, bool] = {}
    curves: dict[str, tuple[FloatArray, FloatArray]] = {}
    for cond, T in CONDITIONS.items():
        cable, x = FemCable.from_config(robot.cable, a, b, 40, T, gravity=robot.gravity)
        modes = modal_analysis(cable, x)
        fem[cond] = [float(f) for f in modes.family("in-plane", 4)]
        fem_oop[cond] = [float(f) for f in modes.family("out-of-plane", 4)]
        Tm = float(cable.tensions(x).mean())
        sc = SaggingCable.between(a, b, EA=cable.EA, mu=cable.mu, tension=Tm, gravity=robot.gravity)
        dsm[cond] = [float(f) for f in sc.resonances(4)]
        v = sc.validity()
        lam2[cond], valid[cond] = v.lambda2, v.valid
        f = np.linspace(0.2, 30.0, 6000)
        curves[cond] = (f, np.abs(sc.stiffness(2 * np.pi * f, 0.002)[:, 2, 2]))

    def rel(model: dict[str, list[float]]) -> dict[str, list[float]]:
        return {c: [(m - e) / e for m, e in zip(model[c], MEASURED_HZ[c], strict=True)] for c in CONDITIONS}

    fem_err, dsm_err = rel(fem), rel(dsm)
    first_ok = all(abs(err[c][0]) <= 0.10 for err in (fem_err, dsm_err) for c in ("C2", "C3"))
    rising = all(model["C1"][k] < model["C2"][k] < model["C3"][k] for model in (fem, dsm) for k in range(4))
    metrics: dict[str, Any] = {
        "fem_hz": fem,
        "dsm_hz": dsm,
        "measured_hz": MEASURED_HZ,
        "fem_rel_error": fem_err,
        "dsm_rel_error": dsm_err,
        "fem_out_of_plane_hz": fem_oop,
        "thesis_fem_hz": THESIS_FEM_HZ,
        "thesis_dsm_hz": THESIS_DSM_HZ,
        "irvine_lambda2": lam2,
        "dsm_valid": valid,
        "pretension_N": CONDITIONS,
        "free_length_m": float(np.linalg.norm(b - a)),
        "first_mode_within_10pct_C2_C3": first_ok,
        "all_modes_rise_C1_to_C3": rising,
    }
    figures = [] if out is None else [str(_plot_resonance(fem, dsm, curves, Path(out)))]
    return ScenarioResult(
        name="cable_resonance", robot=robot.name, seed=seed, metrics=metrics, figures=figures,
        passed=first_ok and rising,
        notes="passes when the first in-plane mode of FEM and DSM is within 10 % of Table 4.1 under C2 "
        "and C3 and every mode rises from C1 to C3",
    )  # fmt: skip


def _plot_resonance(
    fem: dict[str, list[float]],
    dsm: dict[str, list[float]],
    curves: dict[str, tuple[FloatArray, FloatArray]],
    out: Path,
) -> Path:
    plt = _mpl()
    fig, ax = plt.subplots(1, 2, figsize=(13, 5.2))
    colours = {"C1": "tab:blue", "C2": "tab:orange", "C3": "tab:green"}
    modes = np.arange(1, 5)
    for i, c in enumerate(CONDITIONS):
        off = (i - 1) * 0.22
        col = colours[c]
        ax[0].plot(modes + off, MEASURED_HZ[c], "s", color=col, ms=8, label=f"{c} measured (PSD)")
        ax[0].plot(modes + off, fem[c], "o", mfc="none", color=col, ms=8, label=f"{c} FEM")
        ax[0].plot(modes + off, dsm[c], "x", color=col, ms=8, label=f"{c} DSM")
        ax[0].plot(modes + off, THESIS_DSM_HZ[c], "+", color="0.5", ms=7)
        f, k = curves[c]
        ax[1].semilogy(f, k, color=col, lw=1, label=f"{c} {CONDITIONS[c]:.0f} N")
        for fr in dsm[c]:
            ax[1].axvline(fr, color=col, lw=0.5, ls=":")
    ax[0].set_xticks(modes)
    ax[0].set_xlabel("mode")
    ax[0].set_ylabel("resonance frequency [Hz]")
    ax[0].set_title("Table 4.1: measured, FEM (40 points), DSM (grey +: thesis DSM)")
    ax[0].legend(fontsize=7, ncol=3)
    ax[1].set_xlabel("frequency [Hz]")
    ax[1].set_ylabel("|K_zz| [N/m]")
    ax[1].set_title("in-plane dynamic stiffness (cf. Figs. 4.14-4.16), zeta = 0.002")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "cable_resonance.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ======================================================================================
# cable_decay
# ======================================================================================
DECAY_PRETENSION_N = 4500.0
DECAY_STEP_N = 1000.0
PULLEY_YIELD_M = 0.002  # assumed, out of the cable's plane (x_C)
MARKER_FROM_A = 3.0 / 8.0  # marker five of seven at eighths from the ground end


@register(
    "cable_decay",
    "log-decrement damping ratios recovered from a simulated 1000 N step (thesis §4.1)",
    "crs_cable",
)
def run_decay(robot: RobotConfig, seed: int = 0, out: Path | None = None) -> ScenarioResult:
    """Run the scenario; see the module docstring."""
    a, b = _ends(robot)
    n = 30
    c0, x0 = FemCable.from_config(robot.cable, a, b, n, DECAY_PRETENSION_N, gravity=robot.gravity)
    R = c0.frame
    a1 = a + R.T @ np.array([PULLEY_YIELD_M, 0.0, 0.0])
    c1, x1 = FemCable.from_config(
        robot.cable, a1, b, n, DECAY_PRETENSION_N + DECAY_STEP_N, gravity=robot.gravity
    )
    cable = c1.with_modal_damping(ZETA_41, x1)
    modes = modal_analysis(cable, x1)
    f_fam = {ax: modes.fundamental(fam) for ax, fam in zip(AXES, FAMILIES, strict=True)}
    v0 = np.zeros_like(x0)

    def marker(tr_x: FloatArray) -> FloatArray:
        s = cable.material_fraction
        j = int(np.searchsorted(s, MARKER_FROM_A)) - 1
        w = (MARKER_FROM_A - s[j]) / (s[j + 1] - s[j])
        pos = (1 - w) * tr_x[:, j] + w * tr_x[:, j + 1]
        eq = (1 - w) * x1[j] + w * x1[j + 1]
        out_: FloatArray = (pos - eq) @ R.T  # deflection in K_C
        return out_

    runs = {"y": (2e-5, 1.0, 2), "xz": (1e-3, 15.0, 1)}  # (h s, duration s, record every)
    sig: dict[str, tuple[FloatArray, float]] = {}
    for key, (h, dur, rec) in runs.items():
        tr = cable.simulate(x0, v0, dur, h, ends=lambda t: (a1, b), record_every=rec)
        d = marker(tr.x)
        for k, ax in enumerate(AXES):
            if ax in key:
                sig[ax] = (d[:, k], h * rec)
    est: dict[str, float] = {}
    amp: dict[str, float] = {}
    estimates = {}
    for ax in AXES:
        s, dt = sig[ax]
        f = f_fam[ax]
        e = log_decrement(s, dt, band=(0.9 * f, 1.1 * f), frequency_hz=f)
        estimates[ax] = (e, s, dt)
        est[ax] = e.zeta
        amp[ax] = float(np.abs(s).max())
    true = dict(zip(AXES, ZETA_41, strict=True))
    err = {ax: (est[ax] - true[ax]) / true[ax] for ax in AXES}
    metrics: dict[str, Any] = {
        "zeta_true": true,
        "zeta_estimated": est,
        "zeta_rel_error": err,
        "fundamental_hz": f_fam,
        "marker_amplitude_m": amp,
        "pretension_N": DECAY_PRETENSION_N,
        "step_N": DECAY_STEP_N,
    }
    figures = [] if out is None else [str(_plot_decay(estimates, f_fam, Path(out)))]
    return ScenarioResult(
        name="cable_decay", robot=robot.name, seed=seed, metrics=metrics, figures=figures,
        passed=all(abs(e) <= 0.10 for e in err.values()),
        notes="passes when the log decrement (4.2)-(4.7) of marker five recovers each damping ratio "
        "within 10 %",
    )  # fmt: skip


def _plot_decay(estimates: dict[str, Any], f_fam: dict[str, float], out: Path) -> Path:
    plt = _mpl()
    fig, ax = plt.subplots(3, 1, figsize=(10, 8.5))
    names = {"x": "out-of-plane x_C", "y": "longitudinal y_C", "z": "in-plane z_C"}
    for i, axn in enumerate(AXES):
        e, s, dt = estimates[axn]
        t = np.arange(s.shape[0]) * dt
        ax[i].plot(t, 1e3 * (s - s.mean()), lw=0.6, color="tab:blue", label="marker five (raw)")
        env = e.peak_values[0] * np.exp(-e.decay_rate * (t - e.peak_times[0]))
        ax[i].plot(t, 1e3 * env, color="tab:red", lw=1.2, label=f"exp(-zeta omega t), zeta = {e.zeta:.4f}")
        ax[i].plot(e.peak_times, 1e3 * e.peak_values, ".", color="tab:red", ms=3)
        ax[i].set_ylabel(f"{names[axn]} [mm]")
        ax[i].set_title(
            f"{names[axn]}: fundamental {f_fam[axn]:.2f} Hz (band-passed +-10 % for the peaks)", fontsize=9
        )
        ax[i].legend(fontsize=8, loc="upper right")
    ax[-1].set_xlabel("time after the step [s]")
    fig.suptitle("decay after a 1000 N step on 4500 N (cf. Fig. 4.2)")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "cable_decay.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ======================================================================================
# cable_damping
# ======================================================================================
DAMPING_TENSION_N = 4500.0
DAMPING_FORCE_N = 500.0
DAMPING_INTERVALS = ((0.4, 2.9), (5.15, 6.15), (10.3, 11.3))
DAMPING_DURATION_S = 12.0
THESIS_KE_REDUCTION = {"C1": 0.9253, "C2": 0.6382}


@register("cable_damping", "damping injection C1/C2/C3 on a 10-element PH cable (thesis §3.5.2)", "crs_cable")
def run_damping(robot: RobotConfig, seed: int = 0, out: Path | None = None) -> ScenarioResult:
    """Run the scenario; see the module docstring."""
    a, b = _ends(robot)
    cable, x = FemCable.from_config(robot.cable, a, b, 10, DAMPING_TENSION_N, gravity=robot.gravity)
    cable = cable.with_modal_damping(ZETA_41, x)
    modes = modal_analysis(cable, x)
    om = 2 * np.pi * np.array([modes.fundamental(f) for f in FAMILIES])
    f1 = float(min(om[0], om[2]) / (2 * np.pi))
    ph = PortHamiltonianCable(cable, a, b)
    L = float(np.linalg.norm(b - a))
    a_d = float(cable.rest[0])  # the damper on element 2 sits one segment from the pulley
    c_lat = math.sqrt(DAMPING_TENSION_N * cable.mu) * L / (math.pi * a_d)
    c_lon = math.sqrt(cable.EA * cable.mu) * L / (math.pi * a_d)
    ctrls: dict[str, DampingInjection | None] = {
        "uncontrolled": None,
        "C1": DampingInjection.c1(ph, [c_lat, c_lon, c_lat]),
        "C2": DampingInjection.c2(ph, c_lon),
        "C3": DampingInjection.c3(ph, np.outer(ph.m, 2.0 / math.sqrt(2.0) * om)),
    }
    F = (0.0, 0.0, -DAMPING_FORCE_N)
    loads = [StepLoad(4, F, t0, t1) for t0, t1 in DAMPING_INTERVALS]  # element 5 = index 4
    s0 = ph.state(x, np.zeros_like(x))
    ke: dict[str, FloatArray] = {}
    t = np.zeros(0)
    balance = 0.0
    h_max = 0.0
    for name, ctrl in ctrls.items():
        tr = ph.simulate(s0, DAMPING_DURATION_S, 1e-4, controller=ctrl, loads=loads, record_every=5)
        ke[name] = tr.kinetic
        t = tr.t
        balance = max(balance, float(np.abs(tr.balance).max()))
        if ctrl is not None:
            h_max = max(h_max, float(np.max(np.diff(tr.H + tr.dissipated - tr.external_work))))
    dt = float(t[1] - t[0])
    win = max(1, int(round(1.0 / f1 / dt)))
    ku = uniform_filter1d(ke["uncontrolled"], win)
    mask = ku > 1e-3 * ku.max()
    red: dict[str, float] = {}
    red_t: dict[str, float] = {}
    red_int: dict[str, float] = {}
    smooth: dict[str, FloatArray] = {"uncontrolled": ku}
    for name in ("C1", "C2", "C3"):
        kc = np.maximum(uniform_filter1d(ke[name], win), 0.0)
        smooth[name] = kc
        r = np.where(mask, 1.0 - kc / np.maximum(ku, 1e-300), -np.inf)
        i = int(np.argmax(r))
        red[name], red_t[name] = float(r[i]), float(t[i])
        red_int[name] = float(1.0 - np.trapezoid(ke[name], t) / np.trapezoid(ke["uncontrolled"], t))
    metrics: dict[str, Any] = {
        "ke_reduction": red,
        "ke_reduction_time_s": red_t,
        "ke_integral_reduction": red_int,
        "thesis_ke_reduction": THESIS_KE_REDUCTION,
        "gains_Ns_per_m": {"lateral_element2": c_lat, "longitudinal_element2": c_lon},
        "energy_balance_max_J": balance,
        "max_controlled_energy_increase_J": h_max,
        "pretension_N": DAMPING_TENSION_N,
        "force_N": DAMPING_FORCE_N,
    }
    passed = red["C1"] >= 0.90 and red["C2"] >= 0.60 and red["C3"] >= red["C1"]
    figures = [] if out is None else [str(_plot_damping(t, ke, smooth, red, red_t, Path(out)))]
    return ScenarioResult(
        name="cable_damping", robot=robot.name, seed=seed, metrics=metrics, figures=figures, passed=passed,
        notes="passes when ke_reduction is >= 0.90 for C1, >= 0.60 for C2 and C3 >= C1 "
        "(thesis 92.53 %, 63.82 %)",
    )  # fmt: skip


def _plot_damping(
    t: FloatArray,
    ke: dict[str, FloatArray],
    smooth: dict[str, FloatArray],
    red: dict[str, float],
    red_t: dict[str, float],
    out: Path,
) -> Path:
    plt = _mpl()
    fig, ax = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    for i, name in enumerate(("C1", "C2", "C3")):
        ax[i].semilogy(t, np.maximum(ke["uncontrolled"], 1e-12), color="tab:red", lw=0.5, alpha=0.5)
        ax[i].semilogy(
            t, np.maximum(smooth["uncontrolled"], 1e-12), color="tab:red", lw=1.2, label="uncontrolled"
        )
        ax[i].semilogy(t, np.maximum(ke[name], 1e-12), color="tab:green", lw=0.5, alpha=0.5)
        ax[i].semilogy(
            t, np.maximum(smooth[name], 1e-12), color="tab:green", lw=1.2, label=f"controlled {name}"
        )
        ax[i].axvline(red_t[name], color="k", lw=0.6, ls=":")
        for t0, t1 in DAMPING_INTERVALS:
            ax[i].axvspan(t0, t1, color="0.9", zorder=0)
        ax[i].set_ylabel("sum of kinetic energies [J]")
        ax[i].set_ylim(1e-9, None)
        ax[i].set_title(
            f"{name}: largest reduction {100 * red[name]:.2f} % at {red_t[name]:.2f} s", fontsize=9
        )
        ax[i].legend(fontsize=8, loc="lower right")
    ax[-1].set_xlabel("time [s]")
    fig.suptitle("damping injection on one cable (cf. Figs. 3.26-3.28); grey: external force on element 5")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "cable_damping.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ======================================================================================
# cable_winding
# ======================================================================================
REEL_M = 2.0
REEL_S = 3.0
HOLD_S = 1.0


def _reel(t: float, stroke: float) -> tuple[float, float, float]:
    """Drum angle reference (rad), rate, acceleration: cosine ramps in, hold, out, hold."""

    def ramp(tt: float) -> tuple[float, float, float]:
        w = math.pi / REEL_S
        return (
            0.5 * stroke * (1 - math.cos(w * tt)),
            0.5 * stroke * w * math.sin(w * tt),
            0.5 * stroke * w * w * math.cos(w * tt),
        )

    if t < REEL_S:
        return ramp(t)
    if t < REEL_S + HOLD_S:
        return stroke, 0.0, 0.0
    if t < 2 * REEL_S + HOLD_S:
        p, v, acc = ramp(t - REEL_S - HOLD_S)
        return stroke - p, -v, -acc
    return 0.0, 0.0, 0.0


@register(
    "cable_winding",
    "a hoist cable reeled in and out: wound elements move to the drum (thesis §3.5.3)",
    "crs_cable",
)
def run_winding(robot: RobotConfig, seed: int = 0, out: Path | None = None) -> ScenarioResult:
    """Run the scenario; see the module docstring."""
    a, b = _ends(robot)
    L0 = float(np.linalg.norm(b - a))
    drum, motor = robot.drum_list[0], robot.motor_list[0]
    r = drum.radius / motor.gear_ratio  # cable metres per motor radian
    J = motor.rotor_inertia + drum.inertia / motor.gear_ratio**2
    mp = robot.platform.mass
    EA, mu = robot.cable.axial_stiffness, robot.cable.linear_density
    n, wound0, alpha = 16, 2, 0.3
    ls = L0 / (n - wound0)
    w_b = math.sqrt(EA / (L0 * mp))  # payload bounce, rad/s
    c_ax = 2.0 * robot.cable.damping_ratio * EA / w_b
    # the stiffest local mode: a point between the drum segment (>= alpha l_s) and a full one
    w_max = math.sqrt(EA * (1.0 + 1.0 / alpha) / (mu * ls * ls))
    h = min(1e-3, 1.5 / w_max)
    g = robot.gravity
    wc = WindingCable(
        a, (0.0, 0.0, -1.0), n, ls, wound=wound0, EA=EA, mu=mu, drum_radius=r, drum_inertia=J,
        payload=mp, gravity=(0.0, 0.0, -g), axial_damping=c_ax, alpha=alpha,
    )  # fmt: skip
    wc.v[-1] = (0.05, 0.0, 0.0)  # a small sideways swing of the payload
    stroke = REEL_M / r
    w_c = 30.0  # rad/s, position loop of the drum
    t_weight = (mp + 0.5 * mu * ls) * g + mu * ls * (n - wound0 - 1) * g
    consistent = [True]
    nstep = [0]

    def torque(cab: WindingCable) -> float:
        th, om, al = _reel(cab.t, stroke)
        Je = cab.drum_inertia + r * r * mp
        nstep[0] += 1
        if nstep[0] % 200 == 0:
            act = np.diag(cab.activation_matrix())[::3] > 0.5
            consistent[0] &= bool(np.array_equal(act, np.arange(cab.n) >= cab.wound))
        return r * t_weight + Je * (al + w_c * w_c * (th - cab.theta) + 2.0 * w_c * (om - cab.omega))

    duration = 2 * REEL_S + 2 * HOLD_S
    tr = wc.simulate(duration, h, torque, record_every=10)
    wmax = float(np.abs(tr.motor_work).max())
    rel = float(np.abs(tr.balance).max() / wmax)
    metrics: dict[str, Any] = {
        "energy_balance_rel_error": rel,
        "elements_wound_max": int(tr.wound.max()),
        "elements_wound_start": int(tr.wound[0]),
        "winding_events": int(wc.events),
        "motor_work_max_J": wmax,
        "capture_loss_J": float(tr.capture_loss[-1]),
        "lumping_max_J": float(np.abs(tr.lumping).max()),
        "dissipated_J": float(tr.dissipated[-1]),
        "integrator_residual_rel": float(np.abs(tr.integrator_residual).max() / wmax),
        "free_length_min_m": float(tr.free_length.min()),
        "free_length_start_m": float(tr.free_length[0]),
        "tension_drum_max_N": float(tr.tension_drum.max()),
        "activation_matches_3_115": bool(consistent[0]),
        "step_s": h,
    }
    figures = [] if out is None else [str(_plot_winding(tr, Path(out)))]
    return ScenarioResult(
        name="cable_winding", robot=robot.name, seed=seed, metrics=metrics, figures=figures,
        passed=rel <= 1e-3 and consistent[0] and int(tr.wound.max()) > wound0,
        notes="passes when the energy ledger closes within 1e-3 of the motor work, points were wound, and "
        "the activation matrix (3.115) matches the wound set",
    )  # fmt: skip


def _plot_winding(tr: Any, out: Path) -> Path:
    plt = _mpl()
    fig, ax = plt.subplots(3, 1, figsize=(10, 8.5), sharex=True)
    ax[0].plot(tr.t, tr.free_length, label="free length L_f [m]")
    ax0b = ax[0].twinx()
    ax0b.step(tr.t, tr.wound, where="post", color="tab:orange", label="points on the drum")
    ax0b.set_ylabel("points on the drum", color="tab:orange")
    ax[0].set_ylabel("free length [m]")
    ax[0].legend(loc="lower left", fontsize=8)
    ax[1].plot(tr.t, tr.tension_drum / 1e3, lw=0.8)
    ax[1].set_ylabel("tension at the drum [kN]")
    ax[2].plot(tr.t, tr.energy - tr.energy[0], label="E - E_0")
    ax[2].plot(tr.t, tr.motor_work, "--", label="motor work")
    ax[2].plot(tr.t, 1e3 * tr.balance, label="ledger residual x 1000")
    ax[2].set_ylabel("energy [J]")
    ax[2].set_xlabel("time [s]")
    ax[2].legend(fontsize=8)
    fig.suptitle("hoist: reeling in and out, wound points move to the drum (3.115)-(3.118)")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "cable_winding.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
