"""The dual Kalman / unscented Kalman estimator of thesis §3.4 for the control stack.

One :meth:`Estimator.update` per control cycle turns a :class:`~cdpr.signals.Measurement`
into a :class:`StateEstimate`: the pose ``z1`` and its rate ``z2`` (Euler rates, the
coordinates of (3.21)) that the :class:`~controllers.stack.Stack` otherwise gets from the
forward kinematics and the differentiator (3.29).

Per cycle (control period ``dt``)::

    stage 1 (KinematicKF, (3.44)-(3.55)):  predict with the held accelerometer sample
    stage 2 (PlatformUKF, (3.56)-(3.62)):  predict with the held cable forces
    new force sample   -> stage 2 restarts the held-force error e_w
    new IMU sample     -> stage 1: restart the held-accelerometer error e_a, gyro correction
                          stage 2: correction with the bias-free IMU u - b_hat (b_hat of
                          stage 1 before this cycle's corrections: independent of the sample)
    new encoder sample -> forward kinematics (2.14) -> pose, covariance J^+ Sigma_l J^+T
                          stage 2 and stage 1: pose correction (Joseph form (3.55))

**Multi-rate** (thesis below (3.62), iii).  A sensor corrects only when a new sample of
it arrives: the axes' encoders, torques and forces when ``Measurement.fresh`` is true for
every axis, the IMU when ``Measurement.imu`` is not ``None`` (the drive sends ``None`` when
no new IMU sample came).  Between samples the inputs are held, and the noise of a held
sample is a state of each filter (``e_a``, ``e_w``), so that holding does not make the
filters overconfident.  Nothing here assumes a rate: the held samples' covariances are
restarted at each arrival.

**The UKF's input** is the cable forces of the force sensors when the measurement has
them, else the tensions ``tau / rho`` of the motor torques (the drum inertia and the
friction neglected, covered by ``SensorNoise.torque_tension_std``).

**Measurement noise** (§2.3.2).  The covariances are full matrices, so that correlated
sensor noise (``xi = T sqrt(Lambda) r``, as the simulated plant draws it) is modelled:
:meth:`SensorNoise.from_robot` reads them from the robot's ``effects`` (encoder noise in
rad is mapped to cable length with the nominal drum radius; quantisation adds ``q^2 / 12``).

**Health.**  ``healthy`` is false before the first forward-kinematics pose, when no
encoder sample has been accepted for ``encoder_timeout_s``, and after a numerical failure
(the filters restart from the next pose).  Without IMU samples for ``imu_timeout_s`` the
estimate stays healthy (encoders and dynamics) with status ``no_imu``; stage 1 stops, the
bias is held and its uncertainty grows, and stage 1 restarts from the UKF when the IMU
returns.  A pose whose normalised innovation exceeds ``pose_gate`` is rejected as an
outlier (an encoder spike); after ``max_rejections`` in a row both filters restart from
the forward kinematics.  A wrongly shaped measurement raises ``ValueError``; a non-finite
value never enters the filters: that sensor's sample is skipped and named in
``StateEstimate.warnings``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np
import numpy.typing as npt

from cdpr.config import RobotConfig
from cdpr.dynamics import PlatformLike
from cdpr.kinematics import ForwardKinematics
from cdpr.rotations import world_rates_to_euler_rates
from cdpr.signals import Measurement
from cdpr.types import FloatArray
from controllers.estimation.kinematic_kf import KinematicKF, _cho_solve, _chol
from controllers.estimation.ukf import (
    N_UKF,
    PlatformModel,
    PlatformUKF,
    UnscentedWeights,
    white_acceleration_q,
)

__all__ = ["SensorNoise", "EstimatorSettings", "StateEstimate", "Estimator"]

# floors added to the diagonals so that the covariances stay positive definite for
# noise-free sensors: cable length (m), force (N), accelerometer (m/s^2), gyro (rad/s)
_FLOOR_LENGTH, _FLOOR_FORCE, _FLOOR_ACC, _FLOOR_GYRO = 1e-6, 1e-2, 1e-3, 1e-4


def _cov(name: str, v: npt.ArrayLike, n: int) -> FloatArray:
    c = np.asarray(v, dtype=float)
    if c.shape != (n, n) or not np.all(np.isfinite(c)):
        raise ValueError(f"{name}: must be a finite ({n}, {n}) matrix, got shape {c.shape}")
    if not np.allclose(c, c.T, rtol=1e-9, atol=1e-15):
        raise ValueError(f"{name}: must be symmetric")
    if np.linalg.eigvalsh(c).min() <= 0.0:
        raise ValueError(f"{name}: must be positive definite")
    return c


def _effect_cov(params: dict[str, object], n: int, key: str) -> FloatArray:
    if "noise_cov" in params:
        return np.asarray(params["noise_cov"], dtype=float).reshape(n, n)
    if "noise_std" in params:
        std = np.broadcast_to(np.asarray(params["noise_std"], dtype=float), (n,))
        return np.diag(std**2)
    return np.zeros((n, n))


def _rates(x: FloatArray) -> FloatArray:
    """``z2 = [r_dot, E_w^{-1}(nu) omega]`` (6,) of a state ``[r, nu, r_dot, omega, ...]``, (3.20)."""
    ct, st = math.cos(x[4]), math.sin(x[4])
    cp, sp = math.cos(x[5]), math.sin(x[5])
    w0, w1, w2 = x[9], x[10], x[11]
    e = (cp * w0 + sp * w1) / ct
    return np.array([x[6], x[7], x[8], e, -sp * w0 + cp * w1, e * st + w2])


@numba.njit(cache=True)
def _lengths_jacobian(x: FloatArray, a: FloatArray, b: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Cable lengths (m,) and ``dl/dx`` (m, 6) with respect to ``[r, nu]``: (2.7), (2.13), (2.9)."""
    cf, sf = math.cos(x[3]), math.sin(x[3])
    ct, st = math.cos(x[4]), math.sin(x[4])
    cp, sp = math.cos(x[5]), math.sin(x[5])
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = cp * ct, cp * st * sf - sp * cf, cp * st * cf + sp * sf
    R[1, 0], R[1, 1], R[1, 2] = sp * ct, sp * st * sf + cp * cf, sp * st * cf - cp * sf
    R[2, 0], R[2, 1], R[2, 2] = -st, ct * sf, ct * cf
    Ew = np.zeros((3, 3))  # (2.9): omega = E_w nu_dot
    Ew[0, 0], Ew[0, 1], Ew[1, 0], Ew[1, 1], Ew[2, 0], Ew[2, 2] = ct * cp, -sp, ct * sp, cp, -st, 1.0
    m = a.shape[0]
    l = np.empty(m)
    J = np.empty((m, 6))
    for i in range(m):
        rb = R @ b[i]
        v = a[i] - x[:3] - rb
        li = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        u = v / li
        l[i] = li
        J[i, 0], J[i, 1], J[i, 2] = -u[0], -u[1], -u[2]
        jw0 = -(rb[1] * u[2] - rb[2] * u[1])
        jw1 = -(rb[2] * u[0] - rb[0] * u[2])
        jw2 = -(rb[0] * u[1] - rb[1] * u[0])
        for k in range(3):
            J[i, 3 + k] = jw0 * Ew[0, k] + jw1 * Ew[1, k] + jw2 * Ew[2, k]
    return l, J


@numba.njit(cache=True)
def _fk_refine(
    x0: FloatArray, lm: FloatArray, a: FloatArray, b: FloatArray, Sl: FloatArray, max_iter: int
) -> tuple[FloatArray, float, FloatArray, bool]:
    """Gauss--Newton forward kinematics (2.14) from a close start ``x0`` (the prediction).

    Returns the pose, the RMS length residual (m), the pose covariance
    ``J^+ Sigma_l J^+T`` (6, 6) at the solution and whether the step fell below 1e-9.
    """
    x = x0.copy()
    done = False
    for _ in range(max_iter):
        l, J = _lengths_jacobian(x, a, b)
        L, ok = _chol(J.T @ J)
        if not ok:
            break
        h = _cho_solve(L, (J.T @ (l - lm)).reshape((6, 1))).ravel()  # contiguous
        x = x - h
        if not math.isfinite(h[0] + h[1] + h[2] + h[3] + h[4] + h[5]):
            break
        if math.sqrt(h @ h) < 1e-9:  # m / rad: a millionth of the encoder noise
            done = True
            break
    l, J = _lengths_jacobian(x, a, b)
    r = l - lm
    L, ok = _chol(J.T @ J)
    if not ok:
        return x, math.inf, np.eye(6), False
    Jp = _cho_solve(L, np.ascontiguousarray(J.T))
    Rp = Jp @ Sl @ Jp.T
    return x, math.sqrt(r @ r / r.shape[0]), 0.5 * (Rp + Rp.T), done


@dataclass(frozen=True)
class SensorNoise:
    """Measurement noise the estimator assumes (full covariances, §2.3.2).

    Attributes
    ----------
    length_cov : (m, m) covariance of the encoder cable lengths, m^2
    imu_cov : (6, 6) covariance of an IMU sample ``[specific force (m/s^2), rate (rad/s)]``
    force_cov : (m, m) covariance of the cable-force sensors, N^2 (``None``: no sensors)
    torque_tension_std : std of the tensions ``tau / rho`` from the motor torques, N (used
        when a measurement has no forces; drum inertia and friction are neglected)
    """

    length_cov: FloatArray
    imu_cov: FloatArray
    force_cov: FloatArray | None = None
    torque_tension_std: float = 10.0

    def __post_init__(self) -> None:
        lc = np.asarray(self.length_cov, dtype=float)
        m = lc.shape[0] if lc.ndim == 2 else -1
        object.__setattr__(self, "length_cov", _cov("length_cov", lc, m))
        object.__setattr__(self, "imu_cov", _cov("imu_cov", self.imu_cov, 6))
        if self.force_cov is not None:
            object.__setattr__(self, "force_cov", _cov("force_cov", self.force_cov, m))
        if not (math.isfinite(self.torque_tension_std) and self.torque_tension_std > 0):
            raise ValueError(f"torque_tension_std: must be > 0, got {self.torque_tension_std}")

    @property
    def m(self) -> int:
        """Number of cables."""
        return int(self.length_cov.shape[0])

    @classmethod
    def from_robot(cls, robot: RobotConfig, torque_tension_std: float = 10.0) -> SensorNoise:
        """The noise of the robot's ``effects`` (``encoder``, ``force_sensor``, ``imu``), with
        small floors on the diagonals (noise-free sensors still give definite covariances).

        Encoder noise (rad at the motor) becomes cable-length noise through the nominal
        ``rho = r_D / n``: ``Sigma_l = diag(rho) Sigma_theta diag(rho)``; ``counts_per_rev``
        adds the quantisation variance ``q^2 / 12`` per axis.  A force-sensor ``bias`` is not
        known to the estimator and is ignored.
        """
        m = robot.m
        eff = robot.effects
        rho = np.array(
            [d.radius / mo.gear_ratio for d, mo in zip(robot.drum_list, robot.motor_list, strict=True)]
        )
        enc = eff.get("encoder") or {}
        c_theta = _effect_cov(enc, m, "encoder")
        cpr = int(enc.get("counts_per_rev", 0) or 0)
        if cpr > 0:
            q = 2.0 * math.pi / cpr
            c_theta = c_theta + np.eye(m) * q**2 / 12.0
        length_cov = (rho[:, None] * c_theta * rho[None, :]) + np.eye(m) * _FLOOR_LENGTH**2
        imu = eff.get("imu") or {}
        imu_cov = _effect_cov(imu, 6, "imu") + np.diag([_FLOOR_ACC**2] * 3 + [_FLOOR_GYRO**2] * 3)
        force_cov = None
        if "force_sensor" in eff:
            fs = eff.get("force_sensor") or {}
            force_cov = _effect_cov(fs, m, "force_sensor") + np.eye(m) * _FLOOR_FORCE**2
        return cls(length_cov, imu_cov, force_cov, torque_tension_std)


def _psd(name: str, v: npt.ArrayLike, n: int) -> tuple[float, ...]:
    a = np.asarray(v, dtype=float)
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,) or not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{name}: must be one or {n} finite values >= 0, got {np.asarray(v).tolist()}")
    return tuple(float(x) for x in a)


@dataclass(frozen=True)
class EstimatorSettings:
    """Tuning of the estimator (process noise, initial uncertainty, timeouts).

    Attributes
    ----------
    model_psd : (6,) white-acceleration spectral density of the UKF's model error,
        ``[m^2/s^3] * 3 + [rad^2/s^3] * 3`` (forces changing between samples, model errors)
    kf_accel_psd : (3,) the same for stage 1's translational rows (the acceleration
        changing while an accelerometer sample is held), m^2/s^3
    kf_angular_psd : (3,) angular acceleration density of stage 1's constant-rate rows, rad^2/s^3
    bias_psd : (6,) random-walk densities of the IMU bias ``[b_a, b_g]``
    velocity_std0 : initial std of the twist ``[m/s, rad/s]``
    bias_std0 : (6,) initial std of the IMU bias ``[m/s^2] * 3 + [rad/s] * 3``
    alpha, beta, kappa : scaled unscented transform (:class:`UnscentedWeights`)
    encoder_timeout_s : no accepted encoder sample for longer -> unhealthy
    imu_timeout_s : no IMU sample for longer -> stage 1 stops (status ``no_imu``);
        ``None``: 2.5 IMU periods of ``robot.sample_times.imu``, or 0.3 s
    pose_gate : NIS above which a forward-kinematics pose is rejected (6 DoF; the default
        is the chi-square quantile for a false-rejection probability of 1e-6)
    max_rejections : rejected poses in a row after which the filters restart
    """

    model_psd: tuple[float, ...] = (1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4)
    kf_accel_psd: tuple[float, ...] = (5e-3, 5e-3, 5e-3)
    kf_angular_psd: tuple[float, ...] = (1e-3, 1e-3, 1e-3)
    bias_psd: tuple[float, ...] = (1e-6, 1e-6, 1e-6, 1e-8, 1e-8, 1e-8)
    velocity_std0: tuple[float, float] = (0.1, 0.1)
    bias_std0: tuple[float, ...] = (1.0, 1.0, 1.0, 0.05, 0.05, 0.05)
    alpha: float = 1.0
    beta: float = 2.0
    kappa: float = 0.0
    encoder_timeout_s: float = 0.5
    imu_timeout_s: float | None = None
    pose_gate: float = 35.9
    max_rejections: int = 5

    def __post_init__(self) -> None:
        object.__setattr__(self, "model_psd", _psd("model_psd", self.model_psd, 6))
        object.__setattr__(self, "kf_accel_psd", _psd("kf_accel_psd", self.kf_accel_psd, 3))
        object.__setattr__(self, "kf_angular_psd", _psd("kf_angular_psd", self.kf_angular_psd, 3))
        object.__setattr__(self, "bias_psd", _psd("bias_psd", self.bias_psd, 6))
        object.__setattr__(self, "bias_std0", _psd("bias_std0", self.bias_std0, 6))
        vs = _psd("velocity_std0", self.velocity_std0, 2)
        if min(vs) <= 0:
            raise ValueError("velocity_std0: must be > 0")
        object.__setattr__(self, "velocity_std0", vs)
        UnscentedWeights.scaled(N_UKF, self.alpha, self.beta, self.kappa)  # validates
        for name in ("encoder_timeout_s", "pose_gate"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be > 0, got {v}")
        if self.imu_timeout_s is not None and not (
            math.isfinite(self.imu_timeout_s) and self.imu_timeout_s > 0
        ):
            raise ValueError(f"imu_timeout_s: must be > 0, got {self.imu_timeout_s}")
        if self.max_rejections < 1:
            raise ValueError(f"max_rejections: must be >= 1, got {self.max_rejections}")


@dataclass(frozen=True)
class StateEstimate:
    """One cycle's estimate.

    Attributes
    ----------
    t : time of the measurement, s
    pose : (6,) ``z1 = [r (m), nu (rad)]``, ``K_W``, roll-pitch-yaw
    rate : (6,) ``z2 = [r_dot (m/s), nu_dot (rad/s)]`` -- Euler rates, as the stack uses
    twist : (6,) ``[r_dot (m/s), omega (rad/s)]``, ``K_W``
    covariance : (12, 12) covariance of ``[pose, twist]``
    imu_bias : (6,) estimated IMU bias ``[accelerometer (m/s^2), gyro (rad/s)]``, ``K_P``
    imu_bias_cov : (6, 6) its covariance
    healthy : whether the estimate may be used for control
    status : ``ok``, ``no_imu`` (healthy, without IMU), ``initialising``,
        ``encoders_lost`` or ``diverged`` (unhealthy)
    warnings : what happened to this cycle's samples (``invalid_lengths``,
        ``invalid_forces``, ``invalid_imu``, ``fk_not_converged``, ``pose_rejected``,
        ``restarted``)
    """

    t: float
    pose: FloatArray
    rate: FloatArray
    twist: FloatArray
    covariance: FloatArray
    imu_bias: FloatArray
    imu_bias_cov: FloatArray
    healthy: bool
    status: str
    warnings: tuple[str, ...] = field(default=())


class Estimator:
    """Dual KF/UKF estimator (thesis §3.4); see the module docstring.

    Parameters
    ----------
    robot : the robot (geometry for the forward kinematics and the UKF's cable wrench,
        ``sample_times``, and by default the noise of its ``effects``)
    noise : the sensor noise (default :meth:`SensorNoise.from_robot`)
    settings : :class:`EstimatorSettings`
    platform : rigid-body parameters of the UKF's model (default
        ``robot.controller_platform``, the nominal platform)
    dt : control period in s (default ``robot.sample_times.control``); the filters
        predict by ``dt`` at every :meth:`update`
    """

    def __init__(
        self,
        robot: RobotConfig,
        noise: SensorNoise | None = None,
        settings: EstimatorSettings | None = None,
        platform: PlatformLike | None = None,
        dt: float | None = None,
    ) -> None:
        self.robot = robot
        self.m = robot.m
        self.noise = noise if noise is not None else SensorNoise.from_robot(robot)
        if self.noise.m != self.m:
            raise ValueError(f"noise is for {self.noise.m} cables, the robot has {self.m}")
        self.settings = s = settings if settings is not None else EstimatorSettings()
        self.dt = float(robot.sample_times.control if dt is None else dt)
        if not (math.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"dt must be > 0, got {dt}")
        st = robot.sample_times
        self.imu_timeout = (
            s.imu_timeout_s if s.imu_timeout_s is not None else (2.5 * st.imu if st.imu is not None else 0.3)
        )
        self.model = PlatformModel(robot.a, robot.b, platform or robot.controller_platform, robot.gravity)
        self.ukf = PlatformUKF(self.model, UnscentedWeights.scaled(N_UKF, s.alpha, s.beta, s.kappa))
        self.kf = KinematicKF(robot.gravity, s.kf_accel_psd, s.kf_angular_psd, s.bias_psd)
        std_l = math.sqrt(float(np.mean(np.diag(self.noise.length_cov))))
        self.fk = ForwardKinematics(robot, residual_tol=max(1e-3, 6.0 * std_l))
        self._a = np.ascontiguousarray(robot.a)
        self._b = np.ascontiguousarray(robot.b)
        self.rho = np.array(
            [d.radius / mo.gear_ratio for d, mo in zip(robot.drum_list, robot.motor_list, strict=True)]
        )
        self._torque_cov = np.eye(self.m) * self.noise.torque_tension_std**2
        self._imu_cov = self.noise.imu_cov
        self._acc_cov = self.noise.imu_cov[:3, :3].copy()
        self._bias_q = np.diag(np.asarray(s.bias_psd))
        self._model_psd = np.asarray(s.model_psd)
        self.reset()

    # -- state ------------------------------------------------------------------------
    def reset(self, pose: npt.ArrayLike | None = None) -> None:
        """Forget everything; the filters start from the next encoder sample.

        ``pose`` (6,), if given, warm-starts the forward kinematics there.
        """
        self.fk.reset()
        if pose is not None:
            p = np.asarray(pose, dtype=float)
            if p.shape != (6,) or not np.all(np.isfinite(p)):
                raise ValueError(f"pose must be a finite (6,) array, got {pose!r}")
            self.fk.last = p.copy()
        self._initialised = False
        self._kf_active = False
        self._diverged = False
        s = self.settings
        self._bias = np.zeros(6)
        self._Pb = np.diag(np.asarray(s.bias_std0) ** 2)
        self._f_held = np.zeros(self.m)
        self._acc_held = np.zeros(3)
        self._t_imu = -math.inf
        self._t_enc = -math.inf
        self._t_last = math.nan
        self._rejects = 0
        self._Q: FloatArray | None = None

    @property
    def initialised(self) -> bool:
        """Whether the filters have started (a first pose was accepted)."""
        return self._initialised

    @property
    def kf_active(self) -> bool:
        """Whether stage 1 (bias estimation) is running: IMU samples arrive."""
        return self._kf_active

    # -- helpers ----------------------------------------------------------------------
    def _check(self, meas: Measurement) -> None:
        m = self.m
        for name in ("lengths", "torques"):
            a = np.asarray(getattr(meas, name))
            if a.shape != (m,):
                raise ValueError(f"measurement.{name}: expected shape ({m},), got {a.shape}")
        if meas.forces is not None and np.asarray(meas.forces).shape != (m,):
            raise ValueError(
                f"measurement.forces: expected shape ({m},), got {np.asarray(meas.forces).shape}"
            )
        if meas.imu is not None and np.asarray(meas.imu).shape != (6,):
            raise ValueError(f"measurement.imu: expected shape (6,), got {np.asarray(meas.imu).shape}")
        fr = np.asarray(meas.fresh)
        if fr.size not in (0, m):
            raise ValueError(f"measurement.fresh: expected shape ({m},) or empty, got {fr.shape}")
        if not math.isfinite(float(meas.t)):
            raise ValueError(f"measurement.t: must be finite, got {meas.t}")

    def _pose(self, lengths: FloatArray, x0: FloatArray | None) -> tuple[FloatArray | None, FloatArray]:
        """Forward kinematics (2.14) of an encoder sample and its covariance ``J^+ Sigma_l J^+T``.

        From ``x0`` (the UKF's prediction, millimetres off) a few compiled Gauss--Newton
        steps; without a start, or when they fail, the warm-started Levenberg--Marquardt
        :class:`cdpr.kinematics.ForwardKinematics`.  ``None`` when the lengths are
        inconsistent with the robot (RMS residual above ``fk.residual_tol``).
        """
        if x0 is not None:
            x, rms, R, done = _fk_refine(x0, lengths, self._a, self._b, self.noise.length_cov, 10)
            if done and rms <= self.fk.residual_tol:
                return x, R
        res = self.fk.solve(lengths)
        if not res.converged:
            return None, np.eye(6)
        x, rms, R, done = _fk_refine(res.pose, lengths, self._a, self._b, self.noise.length_cov, 1)
        return x, R

    def _wrench_cov(self, f_cov: FloatArray) -> FloatArray:
        return self.model.wrench_covariance(self.ukf.x[:6], f_cov)

    def _process_q(self) -> FloatArray:
        """Process noise (18, 18) of one step: white accelerations on ``xbar``, none on ``e_w``."""
        Q = np.zeros((N_UKF, N_UKF))
        x = self.ukf.x
        ct, st, cp, sp = math.cos(x[4]), math.sin(x[4]), math.cos(x[5]), math.sin(x[5])
        Ei = np.array([[cp / ct, sp / ct, 0.0], [-sp, cp, 0.0], [cp * st / ct, sp * st / ct, 1.0]])
        Q[:12, :12] = white_acceleration_q(self._model_psd, self.dt, Ei)
        return Q

    def _kf_start(self) -> None:
        """(Re)start stage 1 from the UKF's pose and velocity and the held bias."""
        x, P = self.ukf.x, self.ukf.P
        Ei = world_rates_to_euler_rates(x[3:6])
        T = np.eye(12)
        T[9:, 9:] = Ei
        rate = np.concatenate([x[6:9], Ei @ x[9:12]])
        self.kf.reset(x[:6], rate, T @ P[:12, :12] @ T.T, self._bias, self._Pb, self._acc_cov)
        self._kf_active = True

    def _initialise(self, pose: FloatArray, R_pose: FloatArray, f: FloatArray, f_cov: FloatArray) -> None:
        vs = self.settings.velocity_std0
        P = np.zeros((12, 12))
        P[:6, :6] = R_pose
        P[6:9, 6:9] = np.eye(3) * vs[0] ** 2
        P[9:, 9:] = np.eye(3) * vs[1] ** 2
        xbar = np.concatenate([pose, np.zeros(6)])
        self.ukf.reset(xbar, P, np.eye(6))
        self.ukf.new_force_sample(self._wrench_cov(f_cov))
        self._f_held = f.copy()
        self._Q = self._process_q()
        self._initialised = True
        self._diverged = False
        self._kf_active = False
        self._rejects = 0

    def _estimate(self, t: float, warnings: list[str]) -> StateEstimate:
        if not self._initialised:
            nan6 = np.full(6, math.nan)
            status = "diverged" if self._diverged else "initialising"
            return StateEstimate(
                t, nan6, nan6.copy(), nan6.copy(), np.full((12, 12), math.nan), self._bias.copy(),
                self._Pb.copy(), False, status, tuple(warnings),
            )  # fmt: skip
        x = self.ukf.x
        rate = _rates(x)
        if t - self._t_enc > self.settings.encoder_timeout_s:
            healthy, status = False, "encoders_lost"
        elif not self._kf_active:
            healthy, status = True, "no_imu"
        else:
            healthy, status = True, "ok"
        bias, Pb = (
            (self.kf.bias, self.kf.bias_cov) if self._kf_active else (self._bias.copy(), self._Pb.copy())
        )
        return StateEstimate(
            t, x[:6].copy(), rate, x[6:12].copy(), self.ukf.P[:12, :12].copy(), bias, Pb, healthy, status,
            tuple(warnings),
        )  # fmt: skip

    # -- the cycle --------------------------------------------------------------------
    def update(self, measurement: Measurement) -> StateEstimate:
        """One control cycle; see the module docstring.  Raises ``ValueError`` only for a
        wrongly shaped measurement."""
        self._check(measurement)
        meas = measurement
        t = float(meas.t)
        warnings: list[str] = []
        lengths = np.asarray(meas.lengths, dtype=float)
        fresh = np.asarray(meas.fresh, dtype=bool)
        axes_new = bool(fresh.size == 0 or fresh.all())
        enc_new = axes_new
        if axes_new and not (np.all(np.isfinite(lengths)) and lengths.min() > 0.0):
            enc_new = False
            warnings.append("invalid_lengths")
        # the tension sample of the axes (forces, else torques)
        f_new: FloatArray | None = None
        f_cov = self._torque_cov
        if axes_new:
            if meas.forces is not None:
                fm = np.asarray(meas.forces, dtype=float)
                if np.all(np.isfinite(fm)):
                    f_new = fm.copy()
                    f_cov = self.noise.force_cov if self.noise.force_cov is not None else self._torque_cov
                else:
                    warnings.append("invalid_forces")
            else:
                tq = np.asarray(meas.torques, dtype=float)
                if np.all(np.isfinite(tq)):
                    f_new = tq / self.rho
                else:
                    warnings.append("invalid_forces")
        imu: FloatArray | None = None
        if meas.imu is not None:
            u = np.asarray(meas.imu, dtype=float)
            if np.all(np.isfinite(u)):
                imu = u.copy()
            else:
                warnings.append("invalid_imu")
        if not self._initialised:
            if not enc_new or f_new is None:
                return self._estimate(t, warnings)
            fk_pose, R_fk = self._pose(lengths, None)
            if fk_pose is None:
                warnings.append("fk_not_converged")
                return self._estimate(t, warnings)
            self._initialise(fk_pose, R_fk, f_new, f_cov)
            self._t_enc = t
            if imu is not None:
                self._kf_start()
                self._acc_held = imu[:3].copy()
                self._t_imu = t
                self.kf.update_gyro(imu[3:], self._imu_cov)
            self._t_last = t
            return self._estimate(t, warnings)

        try:
            self._cycle(t, lengths if enc_new else None, f_new, f_cov, imu, warnings)
        except np.linalg.LinAlgError:
            self._fail(warnings)
        if not (np.all(np.isfinite(self.ukf.x)) and np.all(np.isfinite(self.ukf.P))):
            self._fail(warnings)
        self._t_last = t
        return self._estimate(t, warnings)

    def _fail(self, warnings: list[str]) -> None:
        self._initialised = False
        self._kf_active = False
        self._diverged = True
        self.fk.reset()
        warnings.append("restarted")

    def _cycle(
        self,
        t: float,
        lengths: FloatArray | None,
        f_new: FloatArray | None,
        f_cov: FloatArray,
        imu: FloatArray | None,
        warnings: list[str],
    ) -> None:
        h = self.dt
        s = self.settings
        # stage 1 prediction with the held accelerometer sample (3.44), (3.50)
        if self._kf_active:
            if t - self._t_imu > self.imu_timeout:
                self._bias, self._Pb = self.kf.bias, self.kf.bias_cov
                self._kf_active = False
            else:
                self.kf.predict(self._acc_held, h)
        if self._kf_active:
            bias_prior, Pb_prior = self.kf.bias, self.kf.bias_cov
        else:
            self._Pb = self._Pb + self._bias_q * h  # the held bias grows uncertain
            bias_prior, Pb_prior = self._bias, self._Pb
        # stage 2 prediction with the held tensions (3.56), (3.59)-(3.62)
        assert self._Q is not None
        self.ukf.predict(self._f_held, h, self._Q)
        if f_new is not None:
            self._f_held = f_new
            self.ukf.new_force_sample(self._wrench_cov(f_cov))
        # IMU: stage 1 gyro correction, stage 2 with the bias-free sample
        if imu is not None:
            if self._kf_active:
                self.kf.new_accel_sample(self._acc_cov)
            else:
                self._kf_start()
            self.kf.update_gyro(imu[3:], self._imu_cov)
            self._acc_held = imu[:3].copy()
            self._t_imu = t
            self.ukf.update_imu(imu - bias_prior, self._imu_cov + Pb_prior, self._f_held)
        # encoders: forward-kinematics pose (3.51)-(3.55)
        fk_pose: FloatArray | None = None
        if lengths is not None:
            fk_pose, R_fk = self._pose(lengths, self.ukf.x[:6].copy())
            if fk_pose is None:
                warnings.append("fk_not_converged")
        if fk_pose is not None:
            ok, _ = self.ukf.update_pose(fk_pose, R_fk, s.pose_gate)
            if ok:
                self._rejects = 0
                self._t_enc = t
                if self._kf_active:
                    self.kf.update_pose(fk_pose, R_fk)
                self._Q = self._process_q()
            else:
                self._rejects += 1
                warnings.append("pose_rejected")
                if self._rejects >= s.max_rejections:
                    keep = (self._bias, self._Pb) if not self._kf_active else (self.kf.bias, self.kf.bias_cov)
                    self._initialise(fk_pose, R_fk, self._f_held, f_cov)
                    self._bias, self._Pb = keep
                    self._t_enc = t
                    warnings.append("restarted")
