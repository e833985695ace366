"""Scenario ``astsmc_vs_tsmc``: the adaptive super-twisting controller against the adaptive
terminal SMC on the simulated 8-cable robot of thesis §3.3.3.

Setup (thesis §3.3.3, Tables 3.2 and 3.3):

* robot ``thesis_sim``: the controllers use the nominal platform (50 kg, diag 50 kg m^2),
  the simulated platform is the actual one (40 kg, diag 40 kg m^2);
* the platform moves under its rigid-body dynamics (2.28) (``cdpr.dynamics.platform_rhs``,
  RK4 at 1 kHz) driven by the cable wrench ``A f`` of the commanded tensions (limits
  10--10 000 N, Table 3.3) plus external wrenches -- the thesis simulates the platform
  without drum dynamics, and so does this scenario;
* feedback from the encoders only: cable lengths from the true pose with zero-mean
  Gaussian noise (``ENCODER_STD``), forward kinematics and the differentiator (the
  :class:`controllers.stack.Stack` pipeline for both controllers);
* trajectory in the manner of Fig. 3.9: smooth motion in all six coordinates
  (:func:`trajectory`);
* external wrench steps from t = 1 s, up to more than half the platform weight
  (:data:`DISTURBANCES`), in the manner of Fig. 3.10.

Metrics per controller (keys ``astsmc.*`` and ``tsmc.*``): ``max_pos_error_m`` and
``max_orient_error_rad`` (largest error after the first 0.5 s), ``rms_pos_error_m``, and
``chattering``: the RMS of the part of the commanded cable forces above 20 Hz (N;
4th-order Butterworth high-pass, zero phase); for the ASTSMC also ``lambda1_growth``, the
largest ``Lambda1 / Lambda1,m`` over the run and the six axes (how far the adaptation
raised the gains above their floor; cycles the stack held are left out).  Thesis:
ASTSMC below 0.005 m, TSMC about 0.02 m and visibly more chattering.

Parameters for campaigns (:data:`PARAMETERS`, ``run(..., params=...)``; the defaults are
the settings above): the ASTSMC's ``mu_scale`` (the sensitivity ``mu = 4 mu_scale
Lambda1 T_e`` of (3.34), :attr:`controllers.smc.ASTSMCGains.mu_scale`), ``omega``,
``epsilon``; the shared ``differentiator_L``, ``encoder_std`` and ``disturbance_scale``
(a factor on every wrench of :data:`DISTURBANCES`); ``duration_s``.  The trade-off of a
controller sweep is ``astsmc.max_pos_error_m`` against ``astsmc.chattering``
(:data:`PARETO`).
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
from scipy.signal import butter, sosfiltfilt

from cdpr.config import RobotConfig
from cdpr.dynamics import PlatformParams, platform_rhs
from cdpr.kinematics import cable_lengths, structure_matrix
from cdpr.signals import Measurement
from controllers.smc import ASTSMCGains
from controllers.stack import Stack, StackGains, TrajectoryPoint
from controllers.terminal_smc import AdaptiveTerminalSMC
from scenarios.parameters import Parameter, Pareto, Value, bind, declare
from scenarios.runner import ScenarioResult, register

DT = 1e-3
DURATION_S = 10.0
# Both controllers share the pipeline and these settings.  Differentiator L = 1000: the
# terminal SMC is unstable with L <= 300 here (its surface uses |e_dot|^gamma), the ASTSMC
# works with either (4.4 mm at 300, 4.2 mm at 1000).  ASTSMC adaptation rate Omega = 200:
# Table 3.3's 1e5 diverges at a 1 kHz step (1000 already does), §4.2.6's 21.2 adapts too
# slowly to steps of 64 % of the weight (8.2 mm).
GAINS = StackGains(astsmc=ASTSMCGains(sample_time=DT, omega=np.full(6, 200.0)), differentiator_L=1000.0)
ENCODER_STD = 1e-5  # m, zero-mean Gaussian noise on every cable length
CENTRE = np.array([0.0, 0.0, 5.0])
# (start s, end s, wrench [Fx, Fy, Fz, Mx, My, Mz] N, N m): the weight is 392 N
DISTURBANCES = [
    (1.0, 4.0, [120.0, 0, 0, 0, 0, 0]),
    (2.0, 6.0, [0, -150.0, 0, 0, 30.0, 0]),
    (3.0, 7.0, [0, 0, -250.0, 0, 0, 0]),  # 64 % of the weight
    (5.0, 8.5, [80.0, 100.0, 0, -25.0, 0, 40.0]),
    (8.0, 9.5, [0, 0, 210.0, 20.0, -20.0, 0]),
]
PARAMETERS = {
    "mu_scale": Parameter(
        1.0, "ASTSMC sensitivity: factor on the adaptation band mu = 4 Lambda1 T_e (3.34)",
        minimum=0.0, exclusive_minimum=True, thesis=1.0,
    ),
    "omega": Parameter(200.0, "ASTSMC adaptation rate Omega, all six axes (units of Lambda1 per s)",
                       minimum=0.0, exclusive_minimum=True),
    "epsilon": Parameter(0.75, "ASTSMC Lambda2 = 2 epsilon Lambda1 (3.34); Table 3.3: 0.75",
                         minimum=0.0, exclusive_minimum=True, thesis=0.75),
    "differentiator_L": Parameter(1000.0, "differentiator (3.29) Lipschitz constant L, both controllers",
                                  minimum=0.0, exclusive_minimum=True),
    "encoder_std": Parameter(ENCODER_STD, "std of the Gaussian noise on every cable length, m", minimum=0.0),
    "disturbance_scale": Parameter(1.0, "factor on every external wrench step (DISTURBANCES)", minimum=0.0),
    "duration_s": Parameter(DURATION_S, "simulated time per controller, s", minimum=1.0),
}  # fmt: skip
PARETO = Pareto(
    "astsmc.max_pos_error_m", "astsmc.chattering", "ASTSMC max position error after 0.5 s [m]",
    "ASTSMC chattering: RMS of the cable forces above 20 Hz [N]",
    comparators=(("TSMC", "tsmc.max_pos_error_m", "tsmc.chattering"),),
)  # fmt: skip


def stack_gains(p: dict[str, Value]) -> StackGains:
    """The stack's gains for the parameters ``p`` (:func:`scenarios.parameters.bind` of
    :data:`PARAMETERS`); the defaults give :data:`GAINS`."""
    if all(p[k] == PARAMETERS[k].default for k in ("mu_scale", "omega", "epsilon", "differentiator_L")):
        return GAINS
    astsmc = ASTSMCGains(
        sample_time=DT, omega=np.full(6, float(p["omega"])), epsilon=float(p["epsilon"]),
        mu_scale=float(p["mu_scale"]),
    )  # fmt: skip
    return StackGains(astsmc=astsmc, differentiator_L=float(p["differentiator_L"]))


def trajectory(t: float) -> TrajectoryPoint:
    """Smooth six-axis motion about the centre of the frame (m, rad) with its derivatives."""
    amp = np.array([1.0, 0.8, 0.5, 0.1, 0.1, 0.2])
    w = np.array([0.6, 0.5, 0.8, 0.9, 0.7, 0.4])
    ramp = 1.0 - np.exp(-t / 0.5)  # start at rest on the trajectory
    dramp = np.exp(-t / 0.5) / 0.5
    ddramp = -np.exp(-t / 0.5) / 0.25
    s, c = np.sin(w * t), np.cos(w * t)
    p = amp * s
    v = amp * w * c
    a = -amp * w**2 * s
    pose = np.concatenate([CENTRE, np.zeros(3)]) + ramp * p
    vel = ramp * v + dramp * p
    acc = ramp * a + 2 * dramp * v + ddramp * p
    return TrajectoryPoint(pose, vel, acc)


def _disturbance(t: float, scale: float = 1.0) -> np.ndarray:
    w = np.zeros(6)
    for t0, t1, val in DISTURBANCES:
        if t0 <= t < t1:
            w += np.asarray(val, dtype=float)
    return w if scale == 1.0 else scale * w


def _simulate(
    robot: RobotConfig, stack: Stack, seed: int, p: dict[str, Value] | None = None
) -> dict[str, np.ndarray]:
    p = bind(PARAMETERS, None) if p is None else p
    encoder_std, scale = float(p["encoder_std"]), float(p["disturbance_scale"])
    rng = np.random.default_rng(seed)
    true = PlatformParams.from_robot(robot)  # the actual 40 kg platform
    n = int(float(p["duration_s"]) / DT)
    ref0 = trajectory(0.0)
    x = np.concatenate([ref0.pose, np.zeros(6)])
    stack.reset(ref0.pose)
    T = np.arange(n) * DT
    pos_err, rot_err = np.zeros(n), np.zeros(n)
    forces = np.zeros((n, robot.m))
    lam1 = np.zeros((n, 6))
    statuses = set()

    def rhs(xx: np.ndarray, u: np.ndarray) -> np.ndarray:
        return platform_rhs(0.0, xx, u, true)

    for k in range(n):
        ref = trajectory(T[k])
        lengths = cable_lengths(x[:6], robot) + rng.normal(0.0, encoder_std, robot.m)
        meas = Measurement(T[k], lengths, np.zeros(robot.m), np.zeros(robot.m), np.zeros(robot.m))
        out = stack.update(meas, ref)
        statuses.add(out.status)
        f = out.tensions
        u = structure_matrix(x[:6], robot) @ f + _disturbance(T[k], scale)
        k1 = rhs(x, u)
        k2 = rhs(x + DT / 2 * k1, u)
        k3 = rhs(x + DT / 2 * k2, u)
        k4 = rhs(x + DT * k3, u)
        x = x + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        nxt = trajectory(T[k] + DT)
        pos_err[k] = np.linalg.norm(x[:3] - nxt.pose[:3])
        d = x[3:6] - nxt.pose[3:]
        rot_err[k] = np.abs((d + np.pi) % (2 * np.pi) - np.pi).max()
        forces[k] = f
        lam1[k] = out.lambda1
    return {
        "t": T, "pos": pos_err, "rot": rot_err, "f": forces, "status": np.array(sorted(statuses)),
        "growth": lam1 / stack.gains.astsmc.lambda1_min,
    }  # fmt: skip


def _metrics(res: dict[str, np.ndarray]) -> dict[str, float]:
    T = res["t"]
    after = T >= 0.5
    sos = butter(4, 20.0, btype="highpass", fs=1.0 / DT, output="sos")
    hf = sosfiltfilt(sos, res["f"], axis=0)
    out = {
        "max_pos_error_m": float(res["pos"][after].max()),
        "max_orient_error_rad": float(res["rot"][after].max()),
        "rms_pos_error_m": float(np.sqrt(np.mean(res["pos"][after] ** 2))),
        "chattering": float(np.sqrt(np.mean(hf[after] ** 2))),
    }
    growth = res["growth"][np.isfinite(res["growth"])]  # NaN: cycles on hold
    if growth.size:  # the terminal SMC has no Lambda1
        out["lambda1_growth"] = float(growth.max())
    return out


@register(
    "astsmc_vs_tsmc", "ASTSMC vs adaptive terminal SMC, 40 kg plant on a 50 kg model (§3.3.3)", "thesis_sim"
)
@declare(PARAMETERS, PARETO)
def run(
    robot: RobotConfig, seed: int = 0, out: Path | None = None, params: Mapping[str, Value] | None = None
) -> ScenarioResult:
    """Run the scenario; see the module docstring.  ``params``: values of
    :data:`PARAMETERS` (the others keep their defaults)."""
    p = bind(PARAMETERS, params)
    gains = stack_gains(p)
    results = {
        "astsmc": _simulate(robot, Stack(robot, gains), seed, p),
        "tsmc": _simulate(
            robot, Stack(robot, gains, controller=AdaptiveTerminalSMC.from_robot(robot)), seed, p
        ),
    }
    metrics: dict[str, float] = {}
    for name, res in results.items():
        for k, v in _metrics(res).items():
            metrics[f"{name}.{k}"] = v
    passed = (
        metrics["astsmc.max_pos_error_m"] <= 0.005
        and metrics["astsmc.chattering"] < metrics["tsmc.chattering"]
    )
    figures: list[str] = []
    if out is not None:
        figures.append(str(_plot(results, Path(out))))
    return ScenarioResult(
        name="astsmc_vs_tsmc", robot=robot.name, seed=seed, metrics=metrics, figures=figures, passed=passed,
        notes="passes when the ASTSMC stays within 5 mm and chatters less than the TSMC (thesis §3.3.3)",
    )  # fmt: skip


def _plot(results: dict[str, dict[str, np.ndarray]], out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    for name, res in results.items():
        ax[0].plot(res["t"], res["pos"] * 1e3, label=name.upper())
        ax[1].plot(res["t"], np.degrees(res["rot"]), label=name.upper())
    ax[2].plot(results["astsmc"]["t"], results["astsmc"]["f"][:, 0], label="ASTSMC, cable 1")
    ax[2].plot(results["tsmc"]["t"], results["tsmc"]["f"][:, 0], alpha=0.7, label="TSMC, cable 1")
    ax[0].set_ylabel("position error [mm]")
    ax[1].set_ylabel("orientation error [deg]")
    ax[2].set_ylabel("cable force [N]")
    ax[2].set_xlabel("time [s]")
    for a in ax:
        a.legend()
    fig.suptitle("thesis §3.3.3: 40 kg platform, 50 kg model, wrench steps from 1 s")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "astsmc_vs_tsmc.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
