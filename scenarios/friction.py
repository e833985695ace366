"""Friction scenarios of thesis §3.2.1 and §4.2: compensation in simulation, the
friction bench of §4.2.5 and the detached motor in direct torque mode (4.17)--(4.20).

``friction_compensation`` -- §3.2.1.  One drivetrain of the model (3.8)--(3.10) with the
parameters of Table 3.1 (``i_M`` 0.12 kg m^2, ``f_v`` 0.002, ``k_M`` 0.1; no drum is given,
so the coordinate ``l`` is the motor angle, :class:`cdpr.drivetrain.Winch` with
``r_D = 1``) and the changing static friction (3.12): 8 N m up to 10.5 s (the printed
"``t <= 0.5 s``" leaves 0.5--10.5 s undefined; read as 10.5 s), 12 N m up to 18 s, 2 N m
after.  The controller (:class:`controllers.friction.AdaptiveFrictionCompensation`,
Table 3.1 gains, 1 kHz) uses Table 3.1's drivetrain for its feed-forward and knows
nothing of the static friction, which the adaptive term learns (the thesis calls the
parameters "imprecisely known" without numbers; with the nominal inertia and viscous
friction 10 % / 20 % low, ``mae_ratio_slow`` becomes 0.28 / 0.41: the 1.6 Hz sine's
inertial feed-forward error then dominates).  The trajectory (3.13): a ramp up and
down (0--10 s), ``sin 5 (t - 10)`` (10--16.28 s) and ``sin 10 (t - 16.28)`` (16.28--25 s).
The same run without the adaptive term (PID + feed-forward).  Metrics: ``mae_ratio_ramp`` (0--10 s),
``mae_ratio_fast`` (10--16.28 s), ``mae_ratio_slow`` (16.28--25 s), each the mean absolute
tracking error with compensation over that without.  (The window names follow the
issue; (3.13) as printed runs the 0.8 Hz sine first and the 1.6 Hz one second, while
the text calls them 1.5 Hz and 0.8 Hz.)  Thesis: 0.15 and 0.20.

``friction_bench`` -- §4.2.5.  The MiCaRoSi drive 3 with its cable tied to a force sensor
on the frame (the plant's clamped platform, elastic cables), in position mode through
the simulated drive (P--PI cascade, the command response (4.31), encoder quantisation,
drivetrain friction with stiction).  Desired length: a 1 mm, 0.2 Hz sine about the
start; the friction compensation (the adaptive estimate of (3.15) mapped to a virtual
length offset ``delta_FC`` (3.4), :func:`controllers.friction.friction_length_offset`)
is on for the first half and off for the second.  Metrics: ``rel_error_on`` and
``rel_error_off``, the mean absolute length error of each half over the amplitude, and
``rel_error_on_reversals``, the same within 0.25 s of the direction changes of the
first half.  Thesis: 0.5 % (on, in motion), 2.5 % (on, reversals), 3 % (off).

``direct_torque`` -- §4.2, (4.17)--(4.20).  A detached MiCaRoSi motor (rotor and drum,
no cable) driven by ``a cos(2 pi f t)`` in torque mode through the drive's torque path,
``f`` stepping through 1--33 Hz; the velocity amplitude of each step is fitted and
``velocity_amplitude_slope`` is the log--log slope of amplitude over frequency: -1 for
an inertia, (4.20).  Campaign parameters (:data:`DT_PARAMETERS`, ``params=``):
``torque_fraction`` (the amplitude over ``M0``, default 5 %) and ``periods`` per step.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from cdpr.config import RobotConfig
from cdpr.drivetrain import FrictionParams, Winch, friction_params_from_effect
from cdpr.plant import CommandChannel
from cdpr.signals import AxisMode, Command
from controllers.friction import (
    AdaptiveFrictionCompensation,
    DrivetrainModel,
    FrictionCompensationGains,
    friction_length_offset,
)
from drivers.simulated import SimulatedDrive
from scenarios.parameters import Parameter, Value, bind, declare
from scenarios.runner import ScenarioResult, register

# --- friction_compensation (thesis §3.2.1) -------------------------------------------------
FC_DT = 1e-3
FC_DURATION = 25.0
FC_TRUE = DrivetrainModel(inertia=0.12, viscous=0.002, stiffness=0.1)  # Table 3.1
FC_NOMINAL = FC_TRUE  # the controller's f^-1: the drivetrain is known, its friction is not
FC_FRICTION = FrictionParams(
    viscous=FC_TRUE.viscous, coulomb=8.0, static=8.0,
    schedule_times=(10.5, 18.0), schedule_coulomb=(12.0, 2.0), schedule_static=(12.0, 2.0),
)  # fmt: skip  # (3.12)
WINDOWS = {"ramp": (0.0, 10.0), "fast": (10.0, 16.28), "slow": (16.28, 25.0)}


def trajectory_313(t: float) -> tuple[float, float, float]:
    """Thesis (3.13): ``l_d``, ``l_d'``, ``l_d''`` at ``t`` s (rad, rad/s, rad/s^2)."""
    if t <= 5.0:
        return 0.25 * t, 0.25, 0.0
    if t <= 10.0:
        return -0.25 * (t - 10.0), -0.25, 0.0
    if t <= 16.28:
        a = 5.0 * (t - 10.0)
        return math.sin(a), 5.0 * math.cos(a), -25.0 * math.sin(a)
    a = 10.0 * (t - 16.28)
    return math.sin(a), 10.0 * math.cos(a), -100.0 * math.sin(a)


def _run_313(compensate: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    plant = Winch(FC_TRUE.inertia, FC_FRICTION, stiffness=FC_TRUE.stiffness, step=1e-4)
    ctrl = AdaptiveFrictionCompensation(FC_NOMINAL, FrictionCompensationGains(), compensate=compensate)
    n = int(round(FC_DURATION / FC_DT))
    T = np.arange(n) * FC_DT
    ref, pos, kc = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        ld, vd, ad = trajectory_313(T[k])
        ref[k], pos[k] = ld, float(plant.length[0])  # both at T[k]
        o = ctrl.update(ld, vd, ad, plant.length, plant.speed, FC_DT)
        plant.step(o.torque, FC_DT)
        kc[k] = float(o.kc[0])
    return T, ref, pos, kc


@register(
    "friction_compensation",
    "adaptive friction compensation on the drivetrain model (thesis §3.2.1)",
    "thesis_sim",
)
def run_friction_compensation(robot: RobotConfig, seed: int = 0, out: Path | None = None) -> ScenarioResult:
    """Run ``friction_compensation``; see the module docstring (the robot is not used:
    the drivetrain is Table 3.1's)."""
    T, ref, on, kc = _run_313(True)
    _, _, off, _ = _run_313(False)
    metrics: dict[str, float] = {}
    for name, (a, b) in WINDOWS.items():
        w = (T >= a) & (T < b)
        mae_on, mae_off = np.mean(np.abs(ref[w] - on[w])), np.mean(np.abs(ref[w] - off[w]))
        metrics[f"mae_on_{name}_rad"] = float(mae_on)
        metrics[f"mae_off_{name}_rad"] = float(mae_off)
        metrics[f"mae_ratio_{name}"] = float(mae_on / mae_off)
    metrics["kc_final_Nm"] = float(kc[-1])
    figures = [] if out is None else [str(_plot_313(T, ref, on, off, kc, Path(out)))]
    passed = metrics["mae_ratio_fast"] <= 0.15 and metrics["mae_ratio_slow"] <= 0.20
    return ScenarioResult(
        "friction_compensation", robot.name, seed, metrics, figures, passed,
        "passes with mae_ratio_fast <= 0.15 and mae_ratio_slow <= 0.20 (thesis 0.15 / 0.20)",
    )  # fmt: skip


def _plot_313(
    T: np.ndarray, ref: np.ndarray, on: np.ndarray, off: np.ndarray, kc: np.ndarray, out: Path
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    ax[0].plot(T, ref, "b", lw=1, label="desired (3.13)")
    ax[0].plot(T, on, "r", lw=1, label="with compensation")
    ax[0].plot(T, off, "g", lw=1, label="PID + feed-forward only")
    ax[0].set_ylabel("l [rad]")
    ax[0].legend(loc="upper right")
    ax[1].plot(T, np.abs(ref - on), "r", lw=1, label="with")
    ax[1].plot(T, np.abs(ref - off), "g", lw=1, label="without")
    ax[1].set_ylabel("|error| [rad]")
    ax[1].legend(loc="upper right")
    ax[2].plot(T, kc, "k", lw=1, label="estimate k_c (3.15)")
    levels = np.array([FC_FRICTION.coulomb if t < 10.5 else (12.0 if t < 18.0 else 2.0) for t in T])
    ax[2].plot(T, levels, "k--", lw=1, label="true static friction (3.12)")
    ax[2].set_ylabel("N m")
    ax[2].set_xlabel("time [s]")
    ax[2].legend(loc="upper right")
    fig.suptitle("Adaptive friction compensation (thesis §3.2.1, Figs. 3.2-3.7)")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "friction_compensation.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# --- friction_bench (thesis §4.2.5) ----------------------------------------------------------
BENCH_AXIS = 2  # drive 3
BENCH_AMPLITUDE = 1e-3  # m
BENCH_FREQ = 0.2  # Hz
BENCH_DURATION = 20.0  # two periods on, two off
BENCH_LAMBDA1, BENCH_LAMBDA2 = 2000.0, 20.0  # (3.15) for metre-scale errors (chosen)
BENCH_PRETENSION = 90.0  # N
BENCH_EFFECTS = {
    "cable_elasticity": {},
    # assumed drivetrain friction at the motor (N m), of the order of a small servo with a
    # drum bearing: break-away 0.05 N m (2.6 N at the cable), Coulomb 0.04 N m
    "friction": {"viscous": 1e-4, "coulomb": 0.04, "static": 0.05, "stribeck_velocity": 0.05},
    "actuation": {"dead_time": 0.006, "lag": 0.00057665},  # thesis (4.31)
    "encoder": {"counts_per_rev": 2**20},
    "force_sensor": {"noise_std": 0.05},
}


@register(
    "friction_bench",
    "friction compensation on one MiCaRoSi drive tied to the frame (thesis §4.2.5)",
    "micarosi",
)
def run_friction_bench(robot: RobotConfig, seed: int = 0, out: Path | None = None) -> ScenarioResult:
    """Run ``friction_bench``; see the module docstring."""
    bench = robot.replace(
        platform={**robot.platform.model_dump(), "fixed": True},
        effects={**robot.effects, **BENCH_EFFECTS},
    )
    # the cable is pretensioned so that it stays taut over the +-1 mm (+-65 N) stroke
    drive = SimulatedDrive(bench, seed=seed, tensions=np.full(bench.m, BENCH_PRETENSION))
    drive.start()
    drive.activate()
    dt = bench.sample_times.control
    rho = robot.drum_list[BENCH_AXIS].radius / robot.motor_list[BENCH_AXIS].gear_ratio
    kp, kv = float(drive.gains.kp[BENCH_AXIS]), float(drive.gains.kv[BENCH_AXIS])
    fc = AdaptiveFrictionCompensation(
        DrivetrainModel(rho=rho), FrictionCompensationGains(lambda1=BENCH_LAMBDA1, lambda2=BENCH_LAMBDA2,
                                                            epsilon=1e-4, kc_max=0.5),
    )  # fmt: skip
    first = drive.read()
    l0 = first.lengths.copy()
    hold_ff = drive.plant.hold_torques.copy()
    n = int(round(BENCH_DURATION / dt))
    T = np.arange(n) * dt
    ref, meas, force, kc = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    w = 2 * math.pi * BENCH_FREQ
    half = n // 2
    me = first
    try:
        for k in range(n):
            t = T[k]
            ld = l0[BENCH_AXIS] + BENCH_AMPLITUDE * math.sin(w * t)
            vd = BENCH_AMPLITUDE * w * math.cos(w * t)
            sp = l0.copy()
            sp[BENCH_AXIS] = ld
            if k < half:
                # along the cable length (positive pays out = unwinding torque): the
                # driving effort of the cascade is minus its torque beyond the hold
                effort = -(me.torques[BENCH_AXIS] - hold_ff[BENCH_AXIS])
                u_fc, kc_k, _ = fc.compensation(
                    ld, vd, me.lengths[BENCH_AXIS], me.velocities[BENCH_AXIS], effort, dt
                )
                sp[BENCH_AXIS] += float(friction_length_offset(u_fc, rho, kp, kv)[0])
                kc[k] = kc_k[0]
            else:
                kc[k] = np.nan
            drive.write(Command.uniform(AxisMode.POSITION, sp, hold_ff))
            me = drive.read()
            ref[k], meas[k] = ld, me.lengths[BENCH_AXIS]
            force[k] = np.nan if me.forces is None else me.forces[BENCH_AXIS]
    finally:
        drive.stop()
    err = np.abs(ref - meas) / BENCH_AMPLITUDE
    settle = T >= 1.0  # past the start transient
    on = settle & (np.arange(n) < half)
    off = np.arange(n) >= half + int(1.0 / dt)
    # direction changes of the reference: w t = pi/2 + k pi
    rev_times = (np.arange(0, 2 * BENCH_FREQ * BENCH_DURATION) + 0.5) / (2 * BENCH_FREQ)
    near = np.zeros(n, dtype=bool)
    for tr in rev_times:
        near |= np.abs(T - tr) <= 0.25
    metrics = {
        "rel_error_on": float(err[on & ~near].mean()),
        "rel_error_off": float(err[off & ~near].mean()),
        "rel_error_on_reversals": float(err[on & near].mean()),
        "rel_error_off_reversals": float(err[off & near].mean()),
        "kc_final_Nm": float(kc[half - 1]),
        "force_range_N": float(np.nanmax(force) - np.nanmin(force)),
    }
    figures = [] if out is None else [str(_plot_bench(T, ref, meas, force, half, Path(out)))]
    passed = metrics["rel_error_on"] < metrics["rel_error_off"]
    return ScenarioResult(
        "friction_bench", robot.name, seed, metrics, figures, passed,
        "passes when the error with compensation (first half) is below the error without (second half)",
    )  # fmt: skip


def _plot_bench(
    T: np.ndarray, ref: np.ndarray, meas: np.ndarray, force: np.ndarray, half: int, out: Path
) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(10, 8))
    l0 = ref[0]
    ax[0].plot(T, (ref - l0) * 1e3, "r", lw=1, label="desired")
    ax[0].plot(T, (meas - l0) * 1e3, "b", lw=1, label="measured")
    ax[0].axvline(T[half], color="k", ls="--", lw=1)
    ax[0].set_ylabel("l - l0 [mm]")
    ax[0].legend(loc="upper right")
    ax[1].plot(T, (ref - meas) * 1e3, "k", lw=1)
    ax[1].axvline(T[half], color="k", ls="--", lw=1)
    ax[1].set_ylabel("error [mm]")
    ax[1].set_xlabel("time [s] (compensation on | off)")
    ax[2].plot((meas - l0) * 1e3, force, "m", lw=0.5)
    ax[2].set_xlabel("cable length change [mm]")
    ax[2].set_ylabel("sensor force [N]")
    fig.suptitle("Friction bench, MiCaRoSi drive 3 tied to the frame (thesis §4.2.5, Figs. 4.38-4.40)")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "friction_bench.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# --- direct_torque (thesis §4.2, (4.17)-(4.20)) ----------------------------------------------
DT_FREQS = np.array([1.0, 2.0, 3.0, 5.0, 8.0, 12.0, 16.0, 20.0, 25.0, 29.0, 33.0])  # Hz
DT_PERIODS = 6  # periods per frequency step; the first two are discarded (transient)
# the motor's own friction (assumed, as in micarosi_disturbance) and the torque path of
# the drive (2 ms dead time, the current loop's 0.58 ms lag), unless the robot file has them
DT_EFFECTS = {
    "friction": {"viscous": 2e-5, "coulomb": 0.01, "static": 0.013, "stribeck_velocity": 0.5},
    "actuation": {"torque_dead_time": 0.002, "torque_lag": 0.00057665},
}
DT_PARAMETERS = {
    "torque_fraction": Parameter(0.05, "torque amplitude a_a over the standstill torque M0 (-)",
                                 minimum=0.0, exclusive_minimum=True, maximum=1.0),
    "periods": Parameter(DT_PERIODS, "periods per frequency step (the first two are discarded)", minimum=3),
}  # fmt: skip


@register(
    "direct_torque",
    "detached motor under a cosine torque of rising frequency (thesis (4.17)-(4.20))",
    "micarosi",
)
@declare(DT_PARAMETERS)
def run_direct_torque(
    robot: RobotConfig, seed: int = 0, out: Path | None = None, params: Mapping[str, Value] | None = None
) -> ScenarioResult:
    """Run ``direct_torque``; see the module docstring.  ``params``: values of
    :data:`DT_PARAMETERS` (the others keep their defaults)."""
    p = bind(DT_PARAMETERS, params)
    periods = int(p["periods"])
    mo, dr = robot.motor_list[0], robot.drum_list[0]
    inertia = mo.rotor_inertia + dr.inertia / mo.gear_ratio**2
    effects = {**DT_EFFECTS, **robot.effects}
    friction = friction_params_from_effect(effects.get("friction"))
    act = effects.get("actuation") or {}
    dt = robot.sample_times.control
    chan = CommandChannel(
        1, dt, float(act.get("torque_dead_time", act.get("dead_time", 0.0))),
        float(act.get("torque_lag", act.get("lag", 0.0))),
    )  # fmt: skip
    motor = Winch(inertia, friction, step=min(1e-4, dt / 10))
    amp = float(p["torque_fraction"]) * mo.standstill_torque  # a_a: 5 % of M0 by default
    amps, t_all, w_all = [], [], []
    t = 0.0
    for f in DT_FREQS:
        n = int(round(periods / f / dt))
        # centre the speed: start the cosine where the integral (4.19) has zero mean
        motor.omega[:] = 0.0
        speeds = np.empty(n)
        times = np.empty(n)
        for k in range(n):
            tau = amp * math.cos(2 * math.pi * f * k * dt)
            motor.step(chan([tau]), dt)
            speeds[k], times[k] = motor.omega[0], t + k * dt
        t += n * dt
        keep = times >= times[0] + 2.0 / f
        # least-squares sine + cosine + offset fit of the speed at f
        ph = 2 * math.pi * f * (times[keep] - times[0])
        A = np.column_stack([np.sin(ph), np.cos(ph), np.ones(ph.size)])
        c = np.linalg.lstsq(A, speeds[keep], rcond=None)[0]
        amps.append(math.hypot(c[0], c[1]))
        t_all.append(times)
        w_all.append(speeds)
    amps_a = np.array(amps)
    slope = float(np.polyfit(np.log(DT_FREQS), np.log(amps_a), 1)[0])
    theory = amp / (inertia * 2 * math.pi * DT_FREQS)  # (4.20)
    metrics = {
        "velocity_amplitude_slope": slope,
        "max_rel_deviation_from_4_20": float(np.max(np.abs(amps_a / theory - 1.0))),
        "torque_amplitude_Nm": amp,
    }
    figures = (
        []
        if out is None
        else [str(_plot_direct(np.concatenate(t_all), np.concatenate(w_all), amps_a, theory, Path(out)))]
    )
    return ScenarioResult(
        "direct_torque", robot.name, seed, metrics, figures, abs(slope + 1.0) <= 0.1,
        "passes with the log-log slope of the velocity amplitude within -1 +- 0.1 ((4.20))",
    )  # fmt: skip


def _plot_direct(t: np.ndarray, w: np.ndarray, amps: np.ndarray, theory: np.ndarray, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(2, 1, figsize=(10, 7))
    ax[0].plot(t, w, lw=0.6)
    ax[0].set_xlabel("time [s] (frequency steps 1-33 Hz)")
    ax[0].set_ylabel("motor speed [rad/s]")
    ax[1].loglog(DT_FREQS, amps, "o-", label="simulated")
    ax[1].loglog(DT_FREQS, theory, "k--", label="(4.20): a / (J 2 pi f)")
    ax[1].set_xlabel("frequency [Hz]")
    ax[1].set_ylabel("speed amplitude [rad/s]")
    ax[1].legend()
    fig.suptitle("Detached motor in direct torque mode (thesis (4.17)-(4.20), Fig. 4.22)")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "direct_torque.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
