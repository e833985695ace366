"""Kalman estimation of an external wrench from the motor encoders, on the drum--cable--platform model.

A step of external wrench on the platform reaches the drums through the elastic cables
within one or two control periods (:func:`scenarios.step_transient.encoder_signal`), and
the thesis's disturbance observer (3.36)--(3.43), which sees it only through the
platform's forward kinematics and a sliding-mode loop, needs ~0.1 s to converge.  This
module estimates it from the encoders with the whole linearised robot instead: the
one-period model of :mod:`cdpr.linearisation` (platform, elastic cables, drums),
augmented with the drives' torque path -- ``d`` periods of dead time and the
first-order lag of (4.31), ``tau_k = a tau_{k-1} + (1 - a) u_{k-d}``,
``a = exp(-T / T_lag)`` -- and with the wrench as a random walk::

    z = [dx (n), tau_{k-1} (m), u_{k-1} .. u_{k-d} (d m), w (6)]
    z_{k+1} = F z_k + G u_k + noise,      theta_k = H z_k + encoder noise

This is the Kalman filter (2.69)--(2.76) in its steady state: the gain comes from the
discrete algebraic Riccati equation (:func:`scipy.linalg.solve_discrete_are`); a cycle
is then two matrix--vector products (:meth:`WrenchKalmanFilter.correct` with the sample
just read, :meth:`~WrenchKalmanFilter.predict` with the command just written).  Process
noise: the wrench's random walk (``wrench_force``, ``wrench_torque`` per period), an
unmodelled motor torque (``motor_torque``, entering as
``B``: the friction the model lacks) and an unmodelled platform wrench
(``platform_wrench``, entering as ``E``); measurement noise: the encoder's quantisation,
``q^2 / 12`` with ``q = 2 pi / counts_per_rev``.

The drives' dead time counts as in :mod:`drivers.simulated` and (4.31): it includes the
one period between a write and the sample that first shows it, so ``d = round(T_d / T) -
1`` periods are in the channel (:func:`dead_periods`).

:class:`ModelWrenchObserver` runs such gains about a nonlinear model instead of a fixed
operating point: the extended Kalman filter (2.77)--(2.80) with its gain frozen per pose
(scheduled by the model's position) rather than recomputed each cycle: a
:class:`cdpr.plant.Plant` of the controller's robot file (nominal geometry, elastic
cables, the identified friction) is stepped with the commands sent through the same
torque path; the estimated wrench's effect over the period (``E w``) and each
correction are put into its state, so the filter follows the robot along a trajectory
(:func:`scheduled_observer` designs the gains at poses along it).  On the MiCaRoSi's
circle (``micarosi_disturbance_observed``'s gains and noise) the estimate stays within
10.1 N without a wrench (p99 4.4 N, over a lap) and reads the -100 N push as -76, -110
and -100.3 N 3, 5 and 10 ms after its onset, the -50 N payload as -38, -59 and -48.9 N;
a cycle costs about 0.1 ms here (``benchmarks/wrench_observer.py``).

:class:`WrenchGate` decides what a controller is told: the estimate feeds back through
the stack's tensions into the drums, and where the model's friction is wrong (stiction
the identification does not see) that loop has gain at the sampling rate -- told every
cycle unfiltered the MiCaRoSi's loop oscillated and diverged within 1.5 s (measured).  As
in disturbance-observer design (the "Q-filter" of Ohnishi's observer; Sariyildiz &
Ohnishi, IEEE Trans. Ind. Electron. 62 (2015)), the estimate is low-passed before it is
fed back, and it is fed back only while a wrench is confirmed above the estimate's floor.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt
from scipy.linalg import solve_discrete_are

from cdpr.config import RobotConfig
from cdpr.linearisation import PeriodModel, linearise_period
from cdpr.plant import CommandChannel, Plant
from cdpr.types import FloatArray


def dead_periods(dead_time: float, period: float) -> int:
    """Periods of dead time inside the drives' channel for an identified dead time
    ``dead_time`` (s) that includes the cyclic exchange's own period (:mod:`drivers.simulated`)."""
    if not (math.isfinite(dead_time) and dead_time >= 0 and math.isfinite(period) and period > 0):
        raise ValueError(f"dead_time must be >= 0 and period > 0, got {dead_time} and {period}")
    return max(int(round(dead_time / period)) - 1, 0)


@dataclass(frozen=True)
class WrenchKalmanNoise:
    """The filter's noise levels, one standard deviation each.

    Attributes
    ----------
    wrench_force, wrench_torque : random walk of the external wrench per period (N, N m):
        how fast the filter lets its estimate move (larger: faster, noisier)
    motor_torque : unmodelled motor torque (N m) per period (friction the model lacks)
    platform_wrench : unmodelled wrench on the platform per period (N and N m alike)
    encoder : encoder noise (rad); ``None``: the quantisation of ``counts_per_rev``
    counts_per_rev : encoder resolution used when ``encoder`` is ``None``
    """

    wrench_force: float = 5.0
    wrench_torque: float = 0.5
    motor_torque: float = 1e-3
    platform_wrench: float = 0.1
    encoder: float | None = None
    counts_per_rev: int = 2**20

    def __post_init__(self) -> None:
        for name in ("wrench_force", "wrench_torque", "motor_torque", "platform_wrench"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: a finite standard deviation > 0 expected, got {v}")
        if self.encoder is not None and not (math.isfinite(self.encoder) and self.encoder > 0):
            raise ValueError(f"encoder: a finite standard deviation > 0 (rad) expected, got {self.encoder}")
        if self.encoder is None and self.counts_per_rev <= 0:
            raise ValueError(f"counts_per_rev must be > 0 when encoder is None, got {self.counts_per_rev}")

    @property
    def encoder_std(self) -> float:
        """The encoder noise (rad) the filter assumes."""
        if self.encoder is not None:
            return self.encoder
        return 2.0 * math.pi / self.counts_per_rev / math.sqrt(12.0)


def torque_path(model: PeriodModel, dead: int, lag: float) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The model with the drives' torque path: ``(F, G, Ea)`` of
    ``X_{k+1} = F X_k + G u_k + Ea w``, ``X = [dx, tau_{k-1}, u_{k-1} .. u_{k-dead}]``
    (``dead`` periods of dead time in the channel, then the lag ``lag`` s)."""
    if dead < 0:
        raise ValueError(f"dead must be >= 0 periods, got {dead}")
    if not (math.isfinite(lag) and lag >= 0):
        raise ValueError(f"lag must be a finite time constant >= 0 s, got {lag}")
    n, m = model.n, model.m
    a = math.exp(-model.period / lag) if lag > 0 else 0.0
    N = n + m + dead * m
    F, G, Ea = np.zeros((N, N)), np.zeros((N, m)), np.zeros((N, 6))
    t0 = n  # tau_{k-1}
    F[:n, :n] = model.A
    F[:n, t0 : t0 + m] = a * model.B
    F[t0 : t0 + m, t0 : t0 + m] = a * np.eye(m)
    Ea[:n] = model.E
    if dead == 0:  # tau_k = a tau_{k-1} + (1 - a) u_k
        G[:n] = (1.0 - a) * model.B
        G[t0 : t0 + m] = (1.0 - a) * np.eye(m)
        return F, G, Ea
    last = n + m + (dead - 1) * m  # u_{k-dead}
    F[:n, last : last + m] = (1.0 - a) * model.B
    F[t0 : t0 + m, last : last + m] = (1.0 - a) * np.eye(m)
    G[n + m : n + 2 * m] = np.eye(m)  # the new command enters the FIFO
    for j in range(1, dead):  # and the older ones move down
        F[n + m + j * m : n + m + (j + 1) * m, n + m + (j - 1) * m : n + m + j * m] = np.eye(m)
    return F, G, Ea


class WrenchKalmanFilter:
    """Steady-state Kalman filter of the robot's state deviation and the external wrench
    about one operating point (:class:`~cdpr.linearisation.PeriodModel`); see the module docstring.

    Parameters
    ----------
    model : the robot's one-period model at the operating point
    dead : periods of dead time in the drives' channel (:func:`dead_periods`)
    lag : the torque path's lag time constant (s)
    noise : the noise levels

    Per cycle call :meth:`correct` with the motor angles' deviation from the operating
    point (m,) rad, then :meth:`predict` with the command's deviation (m,) N m.
    """

    def __init__(
        self, model: PeriodModel, dead: int, lag: float, noise: WrenchKalmanNoise | None = None
    ) -> None:
        self.model = model
        self.noise = nz = WrenchKalmanNoise() if noise is None else noise
        F, G, Ea = torque_path(model, dead, lag)
        N, m, n = F.shape[0], model.m, model.n
        self.F = np.block([[F, Ea], [np.zeros((6, N)), np.eye(6)]])
        self.G = np.vstack([G, np.zeros((6, m))])
        self.H = np.zeros((m, N + 6))
        self.H[:, model.angle_rows] = np.eye(m)
        Q = np.zeros((N + 6, N + 6))
        Q[:n, :n] = nz.motor_torque**2 * model.B @ model.B.T + nz.platform_wrench**2 * model.E @ model.E.T
        Q[N:, N:] = np.diag([nz.wrench_force**2] * 3 + [nz.wrench_torque**2] * 3)
        Q[n:N, n:N] = 1e-18 * np.eye(N - n)  # the commands in flight are known: a regulariser
        R = nz.encoder_std**2 * np.eye(m)
        P = solve_discrete_are(self.F.T, self.H.T, Q, R)
        S = self.H @ P @ self.H.T + R
        #: (N + 6, m) gain of the correction by the innovation of a sample
        self.gain = np.linalg.solve(S, self.H @ P).T
        post = P - self.gain @ self.H @ P
        #: (6,) standard deviation of the wrench estimate after a correction, steady state
        self.wrench_std = np.sqrt(np.clip(np.diag(post)[N:], 0.0, None))
        self._N = N
        self._z = np.zeros(N + 6)

    @property
    def wrench(self) -> FloatArray:
        """The wrench estimate (6,) N, N m (world frame, about the platform origin)."""
        return self._z[self._N :].copy()

    @property
    def wrench_rows(self) -> slice:
        """The rows of the wrench in the filter's state (and in :attr:`gain`)."""
        return slice(self._N, self._N + 6)

    @property
    def deviation(self) -> FloatArray:
        """The estimated state deviation (n,) in the model's minimal coordinates."""
        return self._z[: self.model.n].copy()

    def reset(self) -> None:
        """Back to the operating point, no wrench."""
        self._z[:] = 0.0

    def correct(self, angles: npt.ArrayLike) -> FloatArray:
        """Correct with the motor angles' deviation ``angles`` (m,) rad from the operating
        point; returns the wrench estimate (6,).  A non-finite sample is skipped (the
        prediction stands, as for a stale sample); a wrong shape raises ``ValueError``."""
        y = np.asarray(angles, dtype=float)
        if y.shape != (self.model.m,):
            raise ValueError(f"angles must be ({self.model.m},) rad, got shape {y.shape}")
        if math.isfinite(float(y @ y)):
            self._z += self.gain @ (y - self.H @ self._z)
        return self.wrench

    def predict(self, command: npt.ArrayLike) -> None:
        """Advance one period with the command's deviation ``command`` (m,) N m just written."""
        u = np.asarray(command, dtype=float)
        if u.shape != (self.model.m,) or not math.isfinite(float(u @ u)):
            raise ValueError(f"command must be a finite ({self.model.m},) array (N m), got {command!r}")
        self._z = self.F @ self._z + self.G @ u


class ModelWrenchObserver:
    """The gains of :class:`WrenchKalmanFilter` s run about a nonlinear model of the robot
    (a constant-gain extended Kalman filter, scheduled by pose); see the module docstring.

    Parameters
    ----------
    filters : filters designed at poses along the motion (their torque paths and
        dimensions equal); each correction uses the one whose pose is nearest to the
        model's present position (the gains change with the geometry: a gain designed
        half a circle (0.3 m) away reads the drums' motion as 300 N of wrench, measured)
    poses : (k, 6) the poses the filters were designed at
    model : the controller's simulated robot, at the robot's state (it is copied)
    dead_time, lag : the drives' torque path (s), as for :func:`dead_periods`

    Per cycle: :meth:`correct` with the measured motor angles (rad, the model's zero),
    then :meth:`predict` with the motor torques just commanded (N m).
    """

    def __init__(
        self,
        filters: list[WrenchKalmanFilter],
        poses: npt.ArrayLike,
        model: Plant,
        dead_time: float,
        lag: float,
    ) -> None:
        P = np.asarray(poses, dtype=float)
        if not filters or P.shape != (len(filters), 6) or not np.all(np.isfinite(P)):
            raise ValueError(
                f"poses must be ({len(filters)}, 6), one finite pose per filter, got shape {P.shape}"
            )
        shapes = {f.gain.shape for f in filters}
        if len(shapes) != 1:
            raise ValueError(f"the filters' gains differ in shape: {sorted(shapes)}")
        self.filters = filters
        self.poses = P
        self.plant = copy.deepcopy(model)
        T = filters[0].model.period
        self._T = T
        self._channel = CommandChannel(
            self.plant.params.m,
            T,
            dead_time=max(dead_time - T, 0.0),
            lag=lag,
            initial=self.plant.hold_torques,
        )
        n = filters[0].model.n
        self._gx = [f.gain[:n] for f in filters]  # corrections of the model's state
        self._gw = [f.gain[f.wrench_rows] for f in filters]  # and of the wrench
        self._E = [f.model.E for f in filters]  # the wrench's effect over a period
        self._rows = filters[0].model.angle_rows
        self._w = np.zeros(6)
        self._pending = np.zeros(6)  # the wrench the model's last period did not see yet
        self.active = 0  # index of the filter in use

    @property
    def wrench(self) -> FloatArray:
        """The wrench estimate (6,) N, N m."""
        return self._w.copy()

    def correct(self, angles: npt.ArrayLike) -> FloatArray:
        """Correct with the measured motor angles (m,) rad; returns the wrench estimate.
        A non-finite sample is skipped; a wrong shape raises ``ValueError``.

        The model was stepped without the wrench; its effect over that period enters here,
        linearised (``E w``, the response the gains were designed with), together with
        the correction, in one move of the model's state."""
        y = np.asarray(angles, dtype=float)
        m = self.plant.params.m
        if y.shape != (m,):
            raise ValueError(f"angles must be ({m},) rad, got shape {y.shape}")
        position, theta = self.plant.position_and_angles
        d = self.poses[:, :3] - position
        j = self.active = int(np.argmin(np.einsum("ij,ij->i", d, d)))
        shift = self._E[j] @ self._pending
        self._pending = np.zeros(6)
        if math.isfinite(float(y @ y)):
            nu = y - theta - shift[self._rows]
            shift = shift + self._gx[j] @ nu
            self._w = self._w + self._gw[j] @ nu
        self.plant.displace(shift)
        return self.wrench

    def predict(self, torque: npt.ArrayLike) -> None:
        """Advance the model one period with the motor torques ``torque`` (m,) N m just
        commanded (through the torque path); the wrench estimate's effect over the period
        is added at the next :meth:`correct`."""
        u = np.asarray(torque, dtype=float)
        m = self.plant.params.m
        if u.shape != (m,) or not math.isfinite(float(u @ u)):
            raise ValueError(f"torque must be a finite ({m},) array (N m), got {torque!r}")
        self.plant.step(self._channel(u), duration=self._T)
        self._pending = self._w.copy()


def scheduled_observer(
    robot: RobotConfig,
    poses: npt.ArrayLike,
    tensions: npt.ArrayLike,
    start: int,
    dead_time: float,
    lag: float,
    noise: WrenchKalmanNoise | None = None,
) -> ModelWrenchObserver:
    """A :class:`ModelWrenchObserver` for the controller's robot file ``robot``.

    ``poses`` (k, 6) are poses along the motion and ``tensions`` (k, m) N the tensions the
    controller holds them with; a :class:`WrenchKalmanFilter` is designed at each (the
    robot linearised with elastic cables and its viscous friction, at rest there).  The
    model starts at rest at ``poses[start]`` under ``tensions[start]``, with elastic
    cables and the robot file's friction (``effects.friction``, what was identified),
    motor angles zero: where the encoders are homed.  ``dead_time`` and ``lag`` (s) are
    the drives' torque path (4.31).  About 0.1 s per pose here."""
    P, Tn = np.asarray(poses, dtype=float), np.asarray(tensions, dtype=float)
    if P.ndim != 2 or P.shape[1] != 6 or Tn.shape != (P.shape[0], robot.m):
        raise ValueError(f"poses (k, 6) and tensions (k, {robot.m}) expected, got {P.shape} and {Tn.shape}")
    if not 0 <= start < P.shape[0]:
        raise ValueError(f"start must index poses (0..{P.shape[0] - 1}), got {start}")
    friction = dict(robot.effects.get("friction") or {})
    elastic = {"cable_elasticity": robot.effects.get("cable_elasticity") or {}}
    smooth = robot.replace(effects={**elastic, "friction": {"viscous": float(friction.get("viscous", 0.0))}})
    T = robot.sample_times.control
    d = dead_periods(dead_time, T)
    filters = [
        WrenchKalmanFilter(linearise_period(Plant(smooth, pose=p, tensions=f)), d, lag, noise)
        for p, f in zip(P, Tn, strict=True)
    ]
    model = Plant(robot.replace(effects={**elastic, "friction": friction}), pose=P[start], tensions=Tn[start])
    return ModelWrenchObserver(filters, P, model, dead_time, lag)


@dataclass
class WrenchGate:
    """What of a wrench estimate a controller is told; see the module docstring.

    Each call takes the estimate (6,) and returns the wrench to tell, or ``None``.  The
    force (and, unless ``force_only``, the moment) is low-passed, ``w += smoothing (w_hat -
    w)`` per cycle (0.5: a time constant of 1.4 periods), and told only while an event is
    confirmed: from ``confirm`` consecutive cycles with the estimated force above ``on``
    (N) until ``release`` consecutive cycles below ``off`` (N).  ``on`` belongs above the
    estimate's floor without a wrench (on the MiCaRoSi's circle up to 10.1 N over a lap,
    11.5 N over ``micarosi_disturbance_observed``'s 160 s, measured).
    """

    on: float = 30.0
    off: float = 15.0
    confirm: int = 2
    release: int = 50
    smoothing: float = 0.5
    force_only: bool = True

    def __post_init__(self) -> None:
        if not (math.isfinite(self.on) and math.isfinite(self.off) and 0 <= self.off <= self.on):
            raise ValueError(f"0 <= off <= on (N) expected, got off={self.off}, on={self.on}")
        if self.confirm < 1 or self.release < 1:
            raise ValueError(f"confirm and release must be >= 1 cycle, got {self.confirm}, {self.release}")
        if not (0 < self.smoothing <= 1):
            raise ValueError(f"smoothing must be in (0, 1], got {self.smoothing}")
        self._w: FloatArray | None = None
        self._count = 0
        self.active = False

    def __call__(self, estimate: npt.ArrayLike) -> FloatArray | None:
        w = np.array(estimate, dtype=float)
        if w.shape != (6,) or not math.isfinite(float(w @ w)):
            return self.wrench if self.active else None  # a bad estimate changes nothing
        if self.force_only:
            w[3:] = 0.0
        self._w = w if self._w is None else self._w + self.smoothing * (w - self._w)
        force = math.sqrt(float(self._w[:3] @ self._w[:3]))
        above = force > self.on if not self.active else force < self.off
        self._count = self._count + 1 if above else 0
        if self._count >= (self.release if self.active else self.confirm):
            self.active, self._count = not self.active, 0
        return self.wrench if self.active else None

    @property
    def wrench(self) -> FloatArray:
        """The low-passed estimate (6,), told or not."""
        return np.zeros(6) if self._w is None else self._w.copy()
