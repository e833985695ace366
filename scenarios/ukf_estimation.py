"""Scenario ``ukf_estimation``: the dual KF/UKF estimator on the 8-cable robot, thesis §3.4
(Figs. 3.18--3.20).

Setup (thesis §3.4, below (3.62)):

* robot ``thesis_sim`` (Table 3.2) as the simulated plant :class:`cdpr.plant.Plant`
  (rigid cables, drums), driven by **feed-forward alone** along a smooth six-axis
  trajectory (:func:`trajectory`): the inverse model (3.35) of the *actual* platform
  ("an exactly known dynamic model ... in absence of disturbances and uncertainties"),
  tensions by the improved closed form (§3.2) near a low reference, motor torques
  ``rho f - J_M l_ddot / rho`` (drum inertia included), held over each control period;
* control cycle 100 Hz; encoders, motor torques and cable forces 20 Hz; IMU 10 Hz;
* poor-quality sensors with correlated noise (§2.3.2, the plant draws
  ``xi = T sqrt(Lambda) r``): cable lengths 1 mm (correlation 0.3 between cables),
  forces 5 N (0.2), accelerometer 0.1 m/s^2 and gyro 0.01 rad/s (0.2 within, 0.1
  across), IMU bias ``[0.5, -0.5, 1, 0, 0, 0]`` (m/s^2, rad/s);
* the estimator (:class:`controllers.estimation.Estimator`) uses the actual platform as
  its model (the thesis's exactly known model) and the sensor covariances of the robot
  file.

**Multi-rate sampling.**  The simulated plant measures every sensor whenever asked and
:class:`drivers.simulated.SimulatedDrive` returns every sensor at every read (it does not
use ``robot.sample_times.encoder / force / imu``).  :class:`MultiRateSampler` therefore
samples here: it reads the plant every control cycle and passes a sensor's new value
only on that sensor's sample instants -- encoders, torques and forces with
``fresh = True`` (else the previous sample, ``fresh = False``), the IMU only at its
instants (else ``None``), as :class:`cdpr.signals.Measurement` documents.

Metrics: ``bias_converged_s`` -- the time after which every component of the estimated
IMU bias stays within 10 % of the true value or 0.05 (whichever is larger; thesis: about
5 s); ``pose_rmse_ukf_m`` / ``orient_rmse_ukf_rad`` -- RMS position / orientation error
of the estimate over every cycle after ``SETTLE_S``; ``pose_rmse_fk_m`` /
``orient_rmse_fk_rad`` -- the same for the forward kinematics of each encoder sample;
``vel_rmse_ukf_m_s``.  Passes when ``bias_converged_s <= 5`` and the UKF's position error
is at most the forward kinematics'.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cdpr.config import RobotConfig
from cdpr.dynamics import feedforward_wrench
from cdpr.kinematics import ForwardKinematics, SimplifiedKinematics
from cdpr.plant import Plant
from cdpr.rotations import euler_rates_to_world_rates
from cdpr.signals import Measurement
from cdpr.types import FloatArray
from controllers.estimation import Estimator, EstimatorSettings, StateEstimate
from controllers.tension import RealTimeDistributor, Reference
from scenarios.runner import ScenarioResult, register

CONTROL_S = 0.01  # 100 Hz
ENCODER_S = 0.05  # encoders, torques, forces: 20 Hz
IMU_S = 0.1  # 10 Hz
DURATION_S = 20.0
SETTLE_S = 1.0
IMU_BIAS = (0.5, -0.5, 1.0, 0.0, 0.0, 0.0)
LENGTH_STD = 2e-3  # m
FORCE_STD = 2.0  # N
ACC_STD, GYRO_STD = 0.1, 0.01  # m/s^2, rad/s
CENTRE = np.array([0.0, 0.0, 5.0])
# The drives' own joint-space position loop (Hz): a cable robot driven by torques alone
# has no restoring force, and pure feed-forward drifts (measured here: 0.7 m in 10 s, then
# a slack cable), so the drives hold their axes on the trajectory with a weak loop.
LOOP_HZ = 1.5
TENSION_MIN = 100.0  # N, lower bound of the feed-forward's distribution (kept off slack)


def trajectory(t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Desired pose (m, rad), rate and acceleration (Euler rates) at ``t`` s: smooth motion in
    all six coordinates about the frame centre, starting at rest (as in Fig. 3.20)."""
    amp = np.array([1.0, 0.8, 0.5, 0.1, 0.1, 0.2])
    w = np.array([0.6, 0.5, 0.8, 0.9, 0.7, 0.4])
    e = math.exp(-t / 0.5)
    ramp, dramp, ddramp = 1.0 - e, e / 0.5, -e / 0.25
    s, c = np.sin(w * t), np.cos(w * t)
    p, v, a = amp * s, amp * w * c, -amp * w**2 * s
    pose = np.concatenate([CENTRE, np.zeros(3)]) + ramp * p
    return pose, ramp * v + dramp * p, ramp * a + 2 * dramp * v + ddramp * p


def _correlated(std: FloatArray, corr: FloatArray) -> FloatArray:
    return np.asarray(std[:, None] * corr * std[None, :], dtype=float)


def sensor_effects(robot: RobotConfig, *, noise: bool = True, bias: tuple[float, ...] = IMU_BIAS) -> dict:
    """The ``effects`` of the scenario's sensors (thesis §2.3.2: correlated Gaussian noise)."""
    m = robot.m
    rho = np.array(
        [d.radius / mo.gear_ratio for d, mo in zip(robot.drum_list, robot.motor_list, strict=True)]
    )
    k = 1.0 if noise else 0.0
    c_enc = 0.7 * np.eye(m) + 0.3
    c_force = 0.8 * np.eye(m) + 0.2
    c_imu = np.full((6, 6), 0.1)
    c_imu[:3, :3] = c_imu[3:, 3:] = 0.2
    np.fill_diagonal(c_imu, 1.0)
    imu_std = np.array([ACC_STD] * 3 + [GYRO_STD] * 3)
    return {
        "encoder": {"noise_cov": (k**2 * _correlated(LENGTH_STD / rho, c_enc)).tolist()},
        "force_sensor": {"noise_cov": (k**2 * _correlated(np.full(m, FORCE_STD), c_force)).tolist()},
        "imu": {"bias": list(bias), "noise_cov": (k**2 * _correlated(imu_std, c_imu)).tolist()},
    }


def scenario_robot(
    robot: RobotConfig, *, noise: bool = True, bias: tuple[float, ...] = IMU_BIAS
) -> RobotConfig:
    """``robot`` with the scenario's sample times and sensor effects."""
    times = {"control": CONTROL_S, "encoder": ENCODER_S, "force": ENCODER_S, "imu": IMU_S}
    return robot.replace(sample_times=times, effects=sensor_effects(robot, noise=noise, bias=bias))


@dataclass
class MultiRateSampler:
    """Per-sensor sample rates on top of :meth:`cdpr.plant.Plant.measure` (see the module doc).

    ``imu_dropout`` lists ``(start, end)`` windows (s) in which no IMU sample is delivered.
    """

    plant: Plant
    encoder_period: float
    imu_period: float
    imu_dropout: list[tuple[float, float]] = field(default_factory=list)
    _last: Measurement | None = None
    _k: int = 0

    def read(self) -> Measurement:
        """The measurement of the current control cycle (call once per cycle)."""
        pm = self.plant.measure()
        t = self.plant.t
        dt = self.plant.robot.sample_times.control
        k, self._k = self._k, self._k + 1
        enc_due = k % max(1, round(self.encoder_period / dt)) == 0
        imu_due = k % max(1, round(self.imu_period / dt)) == 0
        if any(t0 <= t < t1 for t0, t1 in self.imu_dropout):
            imu_due = False
        rho = self.plant.params.rho_nominal
        m = self.plant.params.m
        if enc_due or self._last is None:
            meas = Measurement(
                t=t, lengths=pm.cable_length.copy(), velocities=-rho * pm.motor_velocity,
                torques=pm.motor_torque.copy(), motor_angles=pm.motor_angle.copy(),
                forces=None if pm.cable_force is None else pm.cable_force.copy(),
                imu=pm.imu.copy() if (imu_due and pm.imu is not None) else None,
                fresh=np.ones(m, dtype=bool),
            )  # fmt: skip
            self._last = meas
            return meas
        p = self._last
        return Measurement(
            t=t, lengths=p.lengths.copy(), velocities=p.velocities.copy(), torques=p.torques.copy(),
            motor_angles=p.motor_angles.copy(), forces=None if p.forces is None else p.forces.copy(),
            imu=pm.imu.copy() if (imu_due and pm.imu is not None) else None,
            fresh=np.zeros(m, dtype=bool),
        )  # fmt: skip


class Feedforward:
    """Motor torques that move the plant along :func:`trajectory`: the inverse model (3.35)
    plus the drives' own weak joint-space position loop (see :data:`LOOP_HZ`)."""

    def __init__(self, robot: RobotConfig, plant: Plant) -> None:
        self.robot = robot
        self.plant = plant
        self.kin = SimplifiedKinematics(robot)
        self.td = RealTimeDistributor(TENSION_MIN, robot.tension.max, Reference.LOWER)
        self.rho = plant.params.rho
        self.J = plant.params.inertia_motor
        self.platform = robot.platform  # the actual platform: an exactly known model
        self.g = robot.gravity
        # PD per axis on the motor angle: J_eff = J_M + rho^2 m_P, bandwidth LOOP_HZ, damping 1
        w = 2.0 * math.pi * LOOP_HZ
        j_eff = self.J + self.rho**2 * self.platform.mass
        self.kp, self.kd = j_eff * w**2, 2.0 * j_eff * w
        self.l_home = plant.home_lengths

    def torques(self, t: float) -> FloatArray:
        """Torques (m,) in N m to hold over the control period starting at ``t`` (evaluated at
        its middle)."""
        tm = t + 0.5 * self.robot.sample_times.control
        pose, vel, acc = trajectory(tm)
        xbar = np.concatenate([pose, vel[:3], euler_rates_to_world_rates(pose[3:]) @ vel[3:]])
        wrench = feedforward_wrench(xbar, acc, self.platform, self.g)
        _, J = self.kin.lengths_jacobian(pose)
        f, _ = self.td(-J.T, wrench)
        d = 1e-3
        l_p, l_0, l_m = (self.kin.lengths(trajectory(tm + s)[0]) for s in (d, 0.0, -d))
        l_dd = (l_p - 2 * l_0 + l_m) / d**2
        tau = self.rho * f - self.J * l_dd / self.rho
        # the drives' position loop on their own motor encoders (true angles, not the
        # scenario's noisy signal): theta = (l_home - l) / rho
        st = self.plant.state
        l_t = self.kin.lengths(trajectory(t)[0])
        l_dot = (l_p - l_m) / (2 * d)
        th_d, om_d = (self.l_home - l_t) / self.rho, -l_dot / self.rho
        tau += self.kp * (th_d - st.motor_angle) + self.kd * (om_d - st.motor_velocity)
        return np.asarray(tau, dtype=float)


def simulate(
    robot: RobotConfig,
    seed: int = 0,
    duration: float = DURATION_S,
    *,
    noise: bool = True,
    imu_dropout: list[tuple[float, float]] | None = None,
    settings: EstimatorSettings | None = None,
    encoder_period: float = ENCODER_S,
    imu_period: float = IMU_S,
) -> dict[str, FloatArray]:
    """Run plant, sampler and estimator; arrays per control cycle (see the keys below).

    ``robot`` is the plain robot (``thesis_sim``); the scenario's sensors are added here
    (``noise=False``: noise-free, the IMU bias stays).  ``imu_dropout``: windows (s)
    without IMU samples.  ``encoder_period`` / ``imu_period``: sample periods (s) of the
    encoders (with torques and forces) and of the IMU.
    Keys: ``t``, ``true_pose``, ``true_twist``, ``desired``, ``pose``, ``rate``, ``twist``,
    ``bias``, ``true_bias``, ``cov`` (12, 12 per cycle), ``healthy``, ``status``,
    ``fk_t``, ``fk_pose``, ``fk_true``, ``enc_t``, ``enc_len``, ``true_len``.
    """
    rob = scenario_robot(robot, noise=noise)
    pose0, _, _ = trajectory(0.0)
    plant = Plant(rob, seed=seed, pose=pose0, dt=1e-3)
    sampler = MultiRateSampler(plant, encoder_period, imu_period, imu_dropout or [])
    ff = Feedforward(rob, plant)
    est = Estimator(rob, settings=settings, platform=rob.platform)
    fk = ForwardKinematics(rob, residual_tol=est.fk.residual_tol)
    kin = SimplifiedKinematics(rob)
    n = int(round(duration / CONTROL_S))
    out: dict[str, list] = {k: [] for k in (
        "t", "true_pose", "true_twist", "desired", "pose", "rate", "twist", "bias", "cov", "healthy",
        "status", "fk_t", "fk_pose", "fk_true", "enc_t", "enc_len", "true_len",
    )}  # fmt: skip
    for _ in range(n):
        meas = sampler.read()
        e: StateEstimate = est.update(meas)
        st = plant.state
        out["t"].append(meas.t)
        out["true_pose"].append(st.pose)
        out["true_twist"].append(st.twist)
        out["desired"].append(trajectory(meas.t)[0])
        out["pose"].append(e.pose)
        out["rate"].append(e.rate)
        out["twist"].append(e.twist)
        out["bias"].append(e.imu_bias)
        out["cov"].append(e.covariance)
        out["healthy"].append(e.healthy)
        out["status"].append(e.status)
        if meas.fresh.all():
            out["enc_t"].append(meas.t)
            out["enc_len"].append(meas.lengths)
            out["true_len"].append(kin.lengths(st.pose))
            res = fk.solve(meas.lengths)
            if res.converged:
                out["fk_t"].append(meas.t)
                out["fk_pose"].append(res.pose)
                out["fk_true"].append(st.pose)
        plant.step(ff.torques(plant.t))
    res_ = {k: np.asarray(v) for k, v in out.items()}
    res_["true_bias"] = np.asarray(IMU_BIAS, dtype=float)
    return res_


def _wrap(a: FloatArray) -> FloatArray:
    return np.asarray((a + np.pi) % (2 * np.pi) - np.pi)


def bias_convergence_time(t: FloatArray, bias: FloatArray, true: FloatArray) -> float:
    """Time (s) after which every component stays within ``max(0.1 |b|, 0.05)`` of ``true``
    (``inf`` if it is outside at the end)."""
    tol = np.maximum(0.1 * np.abs(true), 0.05)
    bad = np.nonzero(~np.all(np.abs(bias - true) <= tol, axis=1))[0]
    if len(bad) == 0:
        return round(float(t[0]), 9)
    if bad[-1] == len(t) - 1:
        return math.inf
    return round(float(t[bad[-1] + 1]), 9)  # the clock sums periods: drop the rounding noise


def metrics(sim: dict[str, FloatArray]) -> dict[str, float]:
    """The scenario's metrics from :func:`simulate`'s arrays."""
    t = sim["t"]
    win = t >= SETTLE_S
    e_pos = np.linalg.norm(sim["pose"][win, :3] - sim["true_pose"][win, :3], axis=1)
    e_rot = np.linalg.norm(_wrap(sim["pose"][win, 3:] - sim["true_pose"][win, 3:]), axis=1)
    e_vel = np.linalg.norm(sim["twist"][win, :3] - sim["true_twist"][win, :3], axis=1)
    fw = sim["fk_t"] >= SETTLE_S
    f_pos = np.linalg.norm(sim["fk_pose"][fw, :3] - sim["fk_true"][fw, :3], axis=1)
    f_rot = np.linalg.norm(_wrap(sim["fk_pose"][fw, 3:] - sim["fk_true"][fw, 3:]), axis=1)
    rms = lambda v: float(np.sqrt(np.mean(v**2)))  # noqa: E731
    return {
        "bias_converged_s": bias_convergence_time(t, sim["bias"], sim["true_bias"]),
        "pose_rmse_ukf_m": rms(e_pos),
        "pose_rmse_fk_m": rms(f_pos),
        "orient_rmse_ukf_rad": rms(e_rot),
        "orient_rmse_fk_rad": rms(f_rot),
        "vel_rmse_ukf_m_s": rms(e_vel),
        "bias_error_final": float(np.abs(sim["bias"][-1] - sim["true_bias"]).max()),
        "tracking_error_max_m": float(np.abs(sim["true_pose"][:, :3] - sim["desired"][:, :3]).max()),
    }


@register(
    "ukf_estimation",
    "dual KF/UKF state and IMU-bias estimation, multi-rate sensors (thesis §3.4)",
    "thesis_sim",
)
def run(robot: RobotConfig, seed: int = 0, out: Path | None = None) -> ScenarioResult:
    """Run the scenario; see the module docstring."""
    sim = simulate(robot, seed)
    mets = metrics(sim)
    figures: list[str] = []
    if out is not None:
        figures = [str(p) for p in _plot(sim, Path(out))]
    passed = mets["bias_converged_s"] <= 5.0 and mets["pose_rmse_ukf_m"] <= mets["pose_rmse_fk_m"]
    return ScenarioResult(
        name="ukf_estimation", robot=robot.name, seed=seed, metrics=mets, figures=figures, passed=passed,
        notes="passes when the IMU bias is within 10 % (or 0.05) from 5 s on (thesis Fig. 3.18) and the "
        "UKF's position error is at most that of the forward kinematics (Fig. 3.20)",
    )  # fmt: skip


def _plot(sim: dict[str, FloatArray], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    t = sim["t"]
    paths = []
    # Fig. 3.18: bias estimation
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    names = ["b_ax", "b_ay", "b_az", "b_gx", "b_gy", "b_gz"]
    for i in range(6):
        a = ax[0] if i < 3 else ax[1]
        (ln,) = a.plot(t, sim["bias"][:, i], label=names[i] + " estimate")
        a.axhline(sim["true_bias"][i], ls="--", color=ln.get_color(), lw=1)
    ax[0].set_ylabel("accelerometer bias [m/s^2]")
    ax[1].set_ylabel("gyro bias [rad/s]")
    ax[1].set_xlabel("time [s]")
    for a in ax:
        a.legend(ncol=3, fontsize=8)
    fig.suptitle("IMU bias: estimates (solid) and true values (dashed), cf. thesis Fig. 3.18")
    fig.tight_layout()
    paths.append(out / "ukf_estimation_bias.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    # Fig. 3.19: the encoder signal the filter receives
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for i, c in zip((0, 4), ("tab:blue", "tab:orange"), strict=True):
        ax[0].step(
            sim["enc_t"],
            sim["enc_len"][:, i],
            where="post",
            color=c,
            lw=1,
            label=f"cable {i + 1}, 20 Hz sample",
        )
        ax[0].plot(sim["enc_t"], sim["true_len"][:, i], "--", color=c, lw=1, label=f"cable {i + 1}, true")
        ax[1].plot(sim["enc_t"], 1e3 * (sim["enc_len"][:, i] - sim["true_len"][:, i]), ".", ms=2, color=c)
    ax[0].set_ylabel("cable length [m]")
    ax[1].set_ylabel("measurement error [mm]")
    ax[1].set_xlabel("time [s]")
    ax[0].legend(fontsize=8)
    fig.suptitle("encoder signal given to the estimator, cf. thesis Fig. 3.19")
    fig.tight_layout()
    paths.append(out / "ukf_estimation_encoder.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    # Fig. 3.20: the estimated pose
    fig, ax = plt.subplots(3, 2, figsize=(11, 8), sharex=True)
    labels = ["x [m]", "y [m]", "z [m]", "roll [rad]", "pitch [rad]", "yaw [rad]"]
    for i in range(6):
        a = ax[i % 3, i // 3]
        a.plot(t, sim["desired"][:, i], color="k", lw=1.2, label="desired")
        a.plot(t, sim["true_pose"][:, i], color="tab:green", lw=1, label="true")
        a.plot(t, sim["pose"][:, i], "--", color="tab:red", lw=1, label="UKF")
        a.set_ylabel(labels[i])
    ax[0, 0].legend(fontsize=8)
    ax[2, 0].set_xlabel("time [s]")
    ax[2, 1].set_xlabel("time [s]")
    fig.suptitle("pose: desired (solid), true, and UKF estimate (dashed), cf. thesis Fig. 3.20")
    fig.tight_layout()
    paths.append(out / "ukf_estimation_pose.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths
