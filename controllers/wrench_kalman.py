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
circle (``micarosi_disturbance_observed``'s gains and noise, the stack not told) the
estimate stays within 9.9 N without a wrench (p99 4.5 N, median 2.0 N, over a lap from
1 s) and reads the -100 N push as -78, -108 and -99 N 3, 5 and 10 ms after its onset,
the -50 N payload as -37, -47 and -53 N (it swings between -46 and -58 N from 4 to
10 ms; measured with the step 2 s into the circle);
a cycle costs about 0.1 ms here (``benchmarks/wrench_observer.py``).

:class:`WrenchStepDetector` decides what a controller is told.  The estimate feeds back
through the stack's tensions into the drums, and where the model's friction is wrong
(stiction the identification does not see) that loop has gain at the sampling rate:
told every cycle unfiltered, the MiCaRoSi's loop oscillated and diverged within 1.5 s
(measured).  As in disturbance-observer design (the "Q-filter" of Ohnishi's observer;
Sariyildiz & Ohnishi, IEEE Trans. Ind. Electron. 62 (2015)) the told force follows the
estimate slowly, and steps -- which the Kalman estimate takes 5 ms or more to follow --
are found by a generalised-likelihood-ratio test on the innovations 2--3 ms after their
onset and told at once.
"""

from __future__ import annotations

import copy
import math
from collections import deque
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
    counts_per_rev : encoder resolution (counts per motor revolution): the quantisation
        when ``encoder`` is ``None``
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
        if self.counts_per_rev <= 0:
            raise ValueError(f"counts_per_rev must be > 0, got {self.counts_per_rev}")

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

    def step_signature(self, samples: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """What this filter sees of a unit force step (x, y, z, 1 N each, from the period
        before the first sample that shows it), over ``samples`` samples: the innovations
        (samples, m, 3) rad per N, and after each correction what it has not yet taken in:
        the state error (samples, n, 3) and the wrench error (samples, 6, 3), per N.
        The signatures of the generalised-likelihood-ratio test (:class:`WrenchStepDetector`)."""
        if samples < 1:
            raise ValueError(f"samples must be >= 1, got {samples}")
        m, n, N = self.model.m, self.model.n, self._N
        nu, dx, dw = np.zeros((samples, m, 3)), np.zeros((samples, n, 3)), np.zeros((samples, 6, 3))
        for a in range(3):
            truth, z = np.zeros(N + 6), np.zeros(N + 6)
            truth[N + a] = 1.0  # the wrench is a state of the model: constant from the onset
            for j in range(samples):
                truth = self.F @ truth
                prior = self.F @ z
                nu[j, :, a] = self.H @ truth - self.H @ prior
                z = prior + self.gain @ nu[j, :, a]
                dx[j, :, a] = (truth - z)[:n]
                dw[j, :, a] = (truth - z)[N:]
        return nu, dx, dw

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


@dataclass
class _Cycle:
    """One cycle of :class:`ModelWrenchObserver` as :meth:`~ModelWrenchObserver.replay` needs it:
    the model, torque path and wrench before the correction, the sample, the command."""

    plant: Plant
    channel: CommandChannel
    wrench: FloatArray
    pending: FloatArray
    angles: FloatArray
    command: FloatArray | None = None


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
        #: (m,) rad, the innovation of the last :meth:`correct` (zero when it skipped a sample)
        self.innovation = np.zeros(self.plant.params.m)
        self._signatures: dict[tuple[int, int], tuple[FloatArray, FloatArray, FloatArray]] = {}
        self._history: deque[_Cycle] | None = None  # kept for replay (keep_history)

    def keep_history(self, cycles: int) -> None:
        """Keep the model's state, the sample and the command of the last ``cycles`` cycles,
        for :meth:`replay` (0: none, the default): a probe copy of the model
        (:meth:`cdpr.plant.Plant.probe_copy`) and of the torque path each cycle."""
        if cycles < 0:
            raise ValueError(f"cycles must be >= 0, got {cycles}")
        self._history = deque(self._history or (), maxlen=cycles) if cycles else None

    def replay(self, samples: int, force: npt.ArrayLike, commit: bool = False) -> FloatArray:
        """Run the model again over the last ``samples`` samples (the newest, this cycle's,
        included) as if a force step ``force`` (3,) N had acted from the period before the
        first of them, the onset of :meth:`WrenchKalmanFilter.step_signature`: the same
        corrections and commands, the step in the wrench estimate and in the model's
        wrench effect.  Returns the innovations (samples, m) rad it gives: the nonlinear
        counterpart of ``nu - S f`` of the step's linear signature, which misses what the
        model does not answer linearly (a drum the step reverses meets its Coulomb friction
        of the other sign).  With ``commit`` the observer keeps the replayed state, as
        Willsky & Jones's update after a detected jump (:meth:`jump`) does linearly, and
        the cycles since the onset as replayed, the onset's own as it was (before the
        step): a later replay from there again takes ``force`` as the whole step;
        otherwise the observer is left as it was.  Needs :meth:`keep_history` of
        ``samples`` or more; call it between :meth:`correct` and :meth:`predict`."""
        hist = self._history
        if hist is None or not 1 <= samples <= len(hist):
            kept = 0 if hist is None else len(hist)
            raise ValueError(f"samples must be within 1 and the {kept} cycles kept (keep_history): {samples}")
        f = np.asarray(force, dtype=float)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            raise ValueError(f"force must be a finite (3,) force (N), got {force!r}")
        if hist[-1].command is not None:
            raise ValueError("replay between correct and predict: the last cycle's command is already in")
        cycles = list(hist)
        entries = cycles[-samples:]
        saved = self.plant, self._channel, self._w, self._pending, self.active, self.innovation
        start = entries[0]
        self.plant, self._channel = start.plant.probe_copy(), start.channel.copy()
        self._w, self._pending = start.wrench.copy(), start.pending.copy()
        self._w[:3] += f
        self._pending[:3] += f
        # the replayed cycles are kept only when they are committed: a trial keeps none
        replayed = deque(cycles[: len(cycles) - samples], maxlen=hist.maxlen) if commit else None
        self._history = replayed
        nu = np.empty((samples, self.plant.params.m))
        for i, e in enumerate(entries):
            self.correct(e.angles)
            nu[i] = self.innovation
            if i < samples - 1:
                assert e.command is not None
                self.predict(e.command)
        if replayed is not None:  # the onset's cycle as it was: a later replay from it takes the whole step
            replayed[len(replayed) - samples] = start
        else:
            self.plant, self._channel, self._w, self._pending, self.active, self.innovation = saved
            self._history = hist
        return nu

    def signature(self, samples: int) -> tuple[FloatArray, FloatArray, FloatArray]:
        """:meth:`WrenchKalmanFilter.step_signature` of the filter in use (cached)."""
        key = (self.active, samples)
        if key not in self._signatures:
            self._signatures[key] = self.filters[self.active].step_signature(samples)
        return self._signatures[key]

    def jump(self, force: npt.ArrayLike, samples: int) -> None:
        """Take in a force step ``force`` (3,) N found ``samples`` samples after its onset
        (a :class:`WrenchStepDetector`'s): the part of the step's effect on the state and
        on the wrench estimate that the corrections since the onset have not taken in
        (Willsky & Jones's update after a detected jump)."""
        f = np.asarray(force, dtype=float)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            raise ValueError(f"force must be a finite (3,) force (N), got {force!r}")
        _, dx, dw = self.signature(samples)
        self.plant.displace(dx[samples - 1] @ f)
        self._w = self._w + dw[samples - 1] @ f

    @property
    def torque(self) -> FloatArray:
        """The motor torques (m,) N m the model's last period was under (after the torque path)."""
        return self._channel.output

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
        if self._history is not None:
            model, channel = self.plant.probe_copy(), self._channel.copy()
            self._history.append(_Cycle(model, channel, self._w.copy(), self._pending.copy(), y.copy()))
        position, theta = self.plant.position_and_angles
        d = self.poses[:, :3] - position
        j = self.active = int(np.argmin(np.einsum("ij,ij->i", d, d)))
        shift = self._E[j] @ self._pending
        self._pending = np.zeros(6)
        if math.isfinite(float(y @ y)):
            nu = y - theta - shift[self._rows]
            shift = shift + self._gx[j] @ nu
            self._w = self._w + self._gw[j] @ nu
            self.innovation = nu
        else:
            self.innovation = np.zeros(m)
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
        if self._history:
            self._history[-1].command = u.copy()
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


#: At most this many replays of the observer's model per refit (:meth:`WrenchStepDetector._replay_fit`).
REPLAY_ITERATIONS = 3
#: A replayed refit stops when the chord step is below this (N).
REPLAY_TOLERANCE = 0.01

#: :class:`WrenchStepDetector`'s default noise floor (rad of motor angle per encoder):
#: 5 counts of a 2^20 encoder, 2.5 times the quiet innovations on the MiCaRoSi's circle.
DETECTOR_FLOOR = 5.0 * 2.0 * math.pi / 2**20


class WrenchStepDetector:
    """What of the observer's estimate a controller is told: the force, in steps found by a
    generalised-likelihood-ratio test (Willsky & Jones, IEEE Trans. Autom. Control 21
    (1976)) on the observer's innovations, then followed slowly; see the module docstring.

    Each cycle, after :meth:`ModelWrenchObserver.correct`, call it: for an onset ``L`` =
    1 .. ``longest`` samples ago it fits the force step whose signature
    (:meth:`ModelWrenchObserver.signature`) best explains the last ``L`` innovations,
    ``f = argmin sum |nu_i - S_i f|^2``, and the energy it explains, ``(|nu|^2 - |nu -
    S f|^2) / (m floor^2)``.  The onset that explains most wins; a step is declared when
    that onset is at least ``shortest`` samples back,
    its force exceeds ``on`` (N) and its energy ``statistic``.  Then the observer takes it
    in (:meth:`ModelWrenchObserver.jump`), the told force jumps by it, and no step is
    declared for ``refractory`` cycles (the model's mismatch after a jump looks like a
    second step: with 20 cycles the +100 N push was declared twice, the second time 106 N
    the wrong way, and turned the platform by 0.43 deg; measured).  Between steps the told
    force follows the observer's estimate by ``tracking`` per cycle (0.05: 20 ms), a slow
    Q-filter that keeps the feedback loop stable, and an estimate under ``deadband`` (N) is
    taken as zero: told, the floor raised the circle's orientation error away from the
    events from 0.0062 to 0.0098 deg (measured).  The estimate wanders by several newtons
    under a push too (the model's mismatch, as the floor): at 0.05 per cycle the circle
    under the -100 N push turned the platform by 0.0104 deg, at 0.005 (200 ms) by 0.0056
    and at 0 (the declared steps alone) by 0.0058 deg, the true push told by 0.0063 (10 s
    excerpts, measured).  Slower following leaves a declared step's error longer, though:
    at 0.005 the -100 N push at 2 s, declared 2-3 samples after its onset, turned the
    platform by 0.132 deg against 0.118 at 0.05 (measured), so the default stays 0.05 and
    ``micarosi_disturbance_planned``, whose re-plans refine each step, follows at 0.005.
    ``floor`` (:data:`DETECTOR_FLOOR`, rad of motor angle) is a margin over the quiet
    innovations, 1.2e-5 rad per encoder on the MiCaRoSi's circle (5.4 counts of a 2^20
    encoder over the eight, measured).  Those are the model's mismatch, not the
    quantisation (1.7e-6 rad at 2^20 counts per revolution), so the floor is an angle and
    not a number of counts: stated as 5 counts it grew 16-fold at the motors' 18 bit
    (:data:`scenarios.micarosi_disturbance.MOTOR_COUNTS_PER_REV`) and the detector missed
    the payload and the -100 N push (``micarosi_disturbance_planned``: 0.32 deg; measured).
    With ``refine`` > 0 each declared step is fitted again at each of the ``refine`` samples
    after its declaration, on the innovations it was declared on and those since (each with
    the signature of the force the observer had taken in when it came added back: the jumps
    took it in), and the difference is taken in and told at once (``refined``); in
    ``micarosi_disturbance_planned`` one sample later the six edges' errors fell from
    1.7--10.3 to 2.4--3.3 N (measured).  Later refits gain little on one step (the
    payload, -50 N: (2.6, 3.5, -48.6) N declared at 3 samples, then (0.8, 1.5, -48.5),
    (0.6, 1.4, -48.8), (0.2, 1.6, -49.3) N; measured; over whole runs refits at each of the
    first four samples did lower the peaks:
    :data:`scenarios.micarosi_disturbance.PLANNED_REFINE`): the innovations' share of a
    step shrinks as the filter takes it in, and the encoders' quantisation sets what is
    left, 0.4 N per axis (one standard deviation of the fit) from 3 samples on.  It, not
    the model's mismatch, is the error: with the simulated encoders at 2^30 counts per
    revolution (the observer unchanged) the payload's refit was within 0.08--0.15 N, at
    2^20 1.1--1.5 N (10 s excerpts at 6.3 and 8.9 s; measured).

    With ``replay`` the refits are nonlinear: the observer's model is run again from the
    onset with the step (:meth:`ModelWrenchObserver.replay`), the force that leaves the
    least innovation energy is found by a chord iteration from the linear fit (``f +=
    S^+ nu(f)``, at most :data:`REPLAY_ITERATIONS` replays of the ``L + n`` samples) and the
    observer keeps that replay instead of the linear jump.  A step reverses drums, and the
    model meets their Coulomb friction of the other sign, which the linear signature
    lacks: in ``micarosi_disturbance_planned`` (refine 4) the payload's removal was
    refitted 2.0--5.0 N off along x in each of eight runs; in one of them 2.6 N off with the
    plant's stiction removed and its encoders at 2^30 counts, 0.1 N with no Coulomb
    friction either, and replayed 0.3 N (all measured).  With the stiction, which the
    model lacks, the replayed refits are not better at every step: over the eight runs the
    median error at the payload's removal fell from 2.9 to 2.4 N (the sign along x no
    longer the same), at the +100 N push's end it rose from 1.5 to 2.7 N; the peaks fell
    (:data:`scenarios.micarosi_disturbance.PLANNED_REPLAY`).  A refit then costs up to
    four replays of at most ``longest + refine`` periods of the model, and the observer
    keeps that many cycles (:meth:`ModelWrenchObserver.keep_history`): a cycle with a
    refit took 1.6-1.8 ms (median of two runs, 13 times the stack's cycle), beyond the
    1 ms period, as the planner's plans are, and the kept cycles add about a tenth of the
    stack's cycle to every other (``benchmarks/wrench_observer.py --planned``; measured).

    Measured on ``micarosi_disturbance_observed``'s 160 s: the six steps (the payload on and
    off, each push on and off) were declared 2 or 3 ms after their onset within 2--14 N of
    the true force, and nothing else was; energies 5.2--18.6.
    """

    def __init__(
        self, observer: ModelWrenchObserver, on: float = 25.0, statistic: float = 4.0,
        floor: float = DETECTOR_FLOOR,
        shortest: int = 2, longest: int = 4, refractory: int = 100, tracking: float = 0.05,
        deadband: float = 15.0, refine: int = 0, replay: bool = False,
    ) -> None:  # fmt: skip
        if not (math.isfinite(on) and on > 0 and math.isfinite(statistic) and statistic > 0):
            raise ValueError(f"on (N) and statistic must be finite and > 0, got {on}, {statistic}")
        if not (math.isfinite(floor) and floor > 0):
            raise ValueError(f"floor must be a finite motor angle > 0 (rad), got {floor}")
        if not 1 <= shortest <= longest:
            raise ValueError(f"need 1 <= shortest <= longest samples, got {shortest}, {longest}")
        if refractory < 0 or not (0 <= tracking <= 1):
            raise ValueError(f"refractory >= 0 cycles and tracking in [0, 1], got {refractory}, {tracking}")
        self.observer = observer
        self.on, self.statistic, self.shortest, self.longest = on, statistic, shortest, longest
        self.refractory, self.tracking = refractory, tracking
        if not (math.isfinite(deadband) and deadband >= 0):
            raise ValueError(f"deadband must be a finite force >= 0 (N), got {deadband}")
        self.deadband = deadband
        if refine < 0 or 0 < refine and refractory <= refine:
            # a re-estimate is due before the next declaration can be made
            raise ValueError(f"refine must be >= 0 and below the refractory ({refractory}), got {refine}")
        self.refine = refine
        if replay and refine == 0:
            raise ValueError("replay refits the declared steps: it needs refine > 0")
        self.replay = replay
        if replay:
            observer.keep_history(longest + refine)
        self._scale = observer.plant.params.m * floor**2
        self._history: list[FloatArray] = []
        self._level = np.zeros(3)
        self._cycle = 0
        self._quiet = 0  # cycles left without a declaration
        self._fits: dict[tuple[int, int], tuple[FloatArray, FloatArray]] = {}
        #: (cycle, samples after the onset, force (3,) N) of every step declared; cycles count the calls
        self.steps: list[tuple[int, int, np.ndarray]] = []
        #: the same of every re-estimate, 1 .. ``refine`` samples after a declaration (the whole step)
        self.refined: list[tuple[int, int, np.ndarray]] = []
        self._onset: list[FloatArray] = []  # the innovations a declaration was fitted on
        # those since, each with the force taken in when it came, while re-estimates are due
        self._after: list[tuple[FloatArray, FloatArray]] | None = None
        self._taken = np.zeros(3)  # the last declared step's force as the observer has taken it in

    def _fit(self, filter_index: int, samples: int) -> tuple[FloatArray, FloatArray]:
        """The stacked signature (samples m, 3) of the filter in use and its pseudo-inverse (cached)."""
        key = (filter_index, samples)
        if key not in self._fits:
            S = self.observer.signature(samples)[0].reshape(-1, 3)
            self._fits[key] = (S, np.asarray(np.linalg.pinv(S), dtype=float))
        return self._fits[key]

    def _re_estimate(self) -> None:
        """Fit the last declared step again on the ``L`` innovations it was found with and the
        ``n`` since (each with the signature of the force the observer had taken in when it
        came added back: the jumps took it in), take the difference in and tell it (module
        docstring)."""
        obs = self.observer
        _, L, _ = self.steps[-1]
        after = self._after or []
        n = len(after)
        S, S_pinv = self._fit(obs.active, L + n)  # ((L + n) m, 3) rad per N, stacked
        m = obs.plant.params.m
        back = [nu + S[(L + i) * m : (L + i + 1) * m] @ f for i, (nu, f) in enumerate(after)]
        whole = S_pinv @ np.concatenate([*self._onset, *back])
        if self.replay:
            whole = self._replay_fit(L + n, whole, S_pinv)
        self._take(whole, L + n, replayed=self.replay)
        self.refined.append((self._cycle, L + n, whole))
        if n >= self.refine:
            self._after = None

    def _replay_fit(self, samples: int, force: FloatArray, S_pinv: FloatArray) -> FloatArray:
        """The step (3,) N that leaves the least innovation energy over the last ``samples``
        samples when the observer's model is replayed with it from the onset
        (:meth:`ModelWrenchObserver.replay`), from the linear fit ``force``: a chord
        iteration, ``f += S^+ nu(f)`` with the linear signature's pseudo-inverse ``S_pinv``,
        at most :data:`REPLAY_ITERATIONS` replays, the best kept."""
        best_energy, best = math.inf, force
        f = force
        for _ in range(REPLAY_ITERATIONS):
            nu = self.observer.replay(samples, f).ravel()
            energy = float(nu @ nu)
            if energy < best_energy:
                best_energy, best = energy, f
            step = S_pinv @ nu
            if float(step @ step) < REPLAY_TOLERANCE**2:
                break
            f = f + step
        return best

    def _take(self, force: FloatArray, samples: int, replayed: bool = False) -> None:
        """The last step is now ``force`` (3,) N, ``samples`` after its onset: the observer
        and the told force take the difference from what was taken in.  ``replayed``: the
        observer replays its model with the whole step from the onset
        (:meth:`ModelWrenchObserver.replay`) instead of the linear jump."""
        if replayed:
            self.observer.replay(samples, force, commit=True)
        else:
            self.observer.jump(force - self._taken, samples)
        self._level = self._level + (force - self._taken)
        self._taken = force

    def __call__(self) -> FloatArray:
        """The wrench (6,) to tell the controller this cycle (force only, moments zero)."""
        obs = self.observer
        self._history = [*self._history, obs.innovation.copy()][-self.longest :]
        if self._after is not None:
            self._after.append((obs.innovation.copy(), self._taken))
            self._re_estimate()
        if self._quiet > 0:
            self._quiet -= 1
        else:
            best: tuple[float, int, np.ndarray] | None = None
            for L in range(1, len(self._history) + 1):
                S, S_pinv = self._fit(obs.active, L)
                nu = np.concatenate(self._history[-L:])
                f = S_pinv @ nu
                r = nu - S @ f
                energy = float(nu @ nu - r @ r) / self._scale
                if best is None or energy > best[0]:
                    best = (energy, L, f)
            assert best is not None
            energy, L, f = best
            if L >= self.shortest and energy > self.statistic and math.sqrt(float(f @ f)) > self.on:
                self._taken = np.zeros(3)  # a new step: nothing of it taken in yet
                self._take(f, L)
                self.steps.append((self._cycle, L, f))
                if self.refine > 0:
                    self._onset, self._after = self._history[-L:], []
                self._history = []
                self._quiet = self.refractory
        target = obs.wrench[:3]
        if float(target @ target) < self.deadband**2:
            target = np.zeros(3)  # the floor is not told
        self._level = self._level + self.tracking * (target - self._level)
        self._cycle += 1
        return np.concatenate([self._level, np.zeros(3)])

    def replace_step(self, force: npt.ArrayLike) -> FloatArray:
        """Replace the last declared step's force, as the observer has taken it in (declared or
        refitted), by ``force`` (3,) N from a better source: a force sensor, or in simulation
        the true step (``micarosi_disturbance_planned_true``).  The observer and the told
        force take the difference in, as for a refit, and refits still due are dropped;
        ``steps`` and ``refined`` keep the detector's own estimates.  Call it after the
        cycle's :meth:`__call__`; returns the wrench (6,) to tell the controller now."""
        if not self.steps:
            raise ValueError("no step has been declared: nothing to replace")
        f = np.asarray(force, dtype=float)
        if f.shape != (3,) or not np.all(np.isfinite(f)):
            raise ValueError(f"force must be a finite (3,) force (N), got {force!r}")
        cycle, L, _ = self.steps[-1]
        self._take(f.copy(), L + self._cycle - 1 - cycle)  # samples since the onset
        self._after = None
        return np.concatenate([self._level, np.zeros(3)])
