"""Benchmark: real-time factor of the simulated plant, rigid, elastic and finite-element cables.

Steps the MiCaRoSi plant at the 1 kHz control rate with sinusoidal motor torques
around the holding torques and prints, per control period, the median and p99 wall
time and the real-time factor (control period / median), beside a straightforward
numpy implementation of the same model (RK4 on ``cdpr.kinematics`` and
``cdpr.dynamics``, all cables taut, no friction) run in the same process, and the
ratio.  The finite-element cables (effect ``fem_cable``, ``--elements`` points per
cable) have no numpy baseline; their line compares with the elastic plant of the same
run instead, and gives the mean coupling iterations per internal step.  Last, one
write + read of the simulated drive per period in torque mode and in position mode
(the drives' cascade at every internal step), the latter beside the same cascade in
numpy array operations (:class:`NumpyCascadeDrive`), whose samples must be equal.

Run: ``python benchmarks/plant.py [--seconds S] [--robot NAME] [--elements N]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from cdpr.config import RobotConfig, load_robot
from cdpr.dynamics import coriolis_vector, gravity_wrench, mass_matrix
from cdpr.kinematics import cable_lengths, jacobian
from cdpr.plant import Plant
from cdpr.rotations import world_rates_to_euler_rates
from drivers.base import AxisMode
from drivers.simulated import SimulatedDrive


class NumpyPlant:
    """The same platform + winches model written plainly with the library's array functions.

    State ``[r, nu, r_dot, omega, theta, omega_m]``; elastic cables as in ``cdpr.plant``;
    rigid cables by reflecting the drum inertia (every cable taut).
    """

    def __init__(self, robot: RobotConfig, plant: Plant) -> None:
        self.robot = robot
        p = plant.params
        self.p = p
        self.L0 = plant._L0.copy()
        self.cd = plant._cdamp.copy()
        self.elastic = p.cable_model == "elastic"
        m = robot.m
        self.y = np.concatenate([plant.pose0, np.zeros(6), np.zeros(2 * m)])

    def rhs(self, y: np.ndarray, tau: np.ndarray) -> np.ndarray:
        p, robot, m = self.p, self.robot, self.robot.m
        pose, xd = y[:6], y[6:12]
        th, om = y[12 : 12 + m], y[12 + m :]
        nu = pose[3:]
        l = cable_lengths(pose, robot)
        J = jacobian(pose, robot)
        M = mass_matrix(nu, robot.platform)
        bias = gravity_wrench(nu, robot.platform, robot.gravity) - coriolis_vector(nu, xd, robot.platform)
        if self.elastic:
            L = self.L0 - p.rho * th
            s = l - L
            f = np.where(s > 0, np.maximum(p.EA / L * s + self.cd * (J @ xd + p.rho * om), 0.0), 0.0)
            xdd = np.linalg.solve(M, bias - J.T @ f)
            thdd = (tau - p.rho * f) / p.inertia_motor
        else:
            md = p.inertia_motor / p.rho**2
            # J_dot xdot by a central difference along the motion
            h = 1e-6
            Jp = jacobian(pose + h * np.concatenate([xd[:3], world_rates_to_euler_rates(nu) @ xd[3:]]), robot)
            Jm = jacobian(pose - h * np.concatenate([xd[:3], world_rates_to_euler_rates(nu) @ xd[3:]]), robot)
            jd = (Jp - Jm) @ xd / (2 * h)
            A = M + (J.T * md) @ J
            xdd = np.linalg.solve(A, bias - J.T @ (tau / p.rho + md * jd))
            thdd = -(J @ xdd + jd) / p.rho
        posed = np.concatenate([xd[:3], world_rates_to_euler_rates(nu) @ xd[3:]])
        return np.concatenate([posed, xdd, om, thdd])

    def step(self, tau: np.ndarray, T: float, n: int) -> None:
        dt = T / n
        y = self.y
        for _ in range(n):
            k1 = self.rhs(y, tau)
            k2 = self.rhs(y + 0.5 * dt * k1, tau)
            k3 = self.rhs(y + 0.5 * dt * k2, tau)
            k4 = self.rhs(y + dt * k3, tau)
            y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        self.y = y


def run(robot: RobotConfig, seconds: float, elements: int = 10) -> None:
    T = robot.sample_times.control
    steps = int(round(seconds / T))
    medians: dict[str, float] = {}
    for label, eff in (
        ("rigid", {}),
        ("elastic", {"cable_elasticity": {}}),
        ("fem", {"fem_cable": {"elements": elements}}),
    ):
        r = robot.replace(effects=eff)
        plant = Plant(r)
        plant.step(plant.hold_torques)  # compile / load the kernels
        if label == "fem":
            fem_line(plant, steps, medians.get("elastic"))
            continue
        base = NumpyPlant(r, plant)
        n_int = int(round(T / plant.dt))
        amp = 0.05 * plant.hold_torques
        phase = np.arange(r.m)
        times = np.empty(steps)
        for k in range(steps):
            tau = plant.hold_torques + amp * np.sin(2 * np.pi * 1.5 * k * T + phase)
            t0 = time.perf_counter_ns()
            plant.step(tau)
            times[k] = time.perf_counter_ns() - t0
        nb = max(50, steps // 20)
        btimes = np.empty(nb)
        for k in range(nb):
            tau = plant.hold_torques + amp * np.sin(2 * np.pi * 1.5 * k * T + phase)
            t0 = time.perf_counter_ns()
            base.step(tau, T, n_int)
            btimes[k] = time.perf_counter_ns() - t0
        med, p99 = np.median(times) / 1e3, np.percentile(times, 99) / 1e3
        medians[label] = med
        bmed, bp99 = np.median(btimes) / 1e3, np.percentile(btimes, 99) / 1e3
        print(
            f"{label:<8} internal step {plant.dt * 1e3:.3f} ms | cdpr median {med:7.1f} us p99 {p99:7.1f} us"
            f" -> real-time factor {T * 1e6 / med:6.1f}x | numpy baseline median {bmed:8.1f} us"
            f" p99 {bp99:8.1f} us ({T * 1e6 / bmed:5.2f}x) | speed-up {bmed / med:5.1f}x"
        )
    print(f"robot {robot.name}, {steps} control periods of {T * 1e3:g} ms, numpy {np.__version__}")
    drive_cycle(robot, seconds)


def fem_line(plant: Plant, steps: int, elastic_median: float | None = None) -> float:
    """Time ``steps`` control periods of the FEM plant; print median, p99, real-time factor."""
    T = plant.robot.sample_times.control
    amp = 0.05 * plant.hold_torques
    phase = np.arange(plant.params.m)
    times = np.empty(steps)
    for k in range(steps):
        tau = plant.hold_torques + amp * np.sin(2 * np.pi * 1.5 * k * T + phase)
        t0 = time.perf_counter_ns()
        plant.step(tau)
        times[k] = time.perf_counter_ns() - t0
    med, p99 = np.median(times) / 1e3, np.percentile(times, 99) / 1e3
    fc = plant.fem_cables
    assert fc is not None
    ref = f" | {med / elastic_median:5.1f}x the elastic plant's median" if elastic_median else ""
    print(
        f"fem      internal step {plant.dt * 1e3:.3f} ms | cdpr median {med:7.1f} us p99 {p99:7.1f} us"
        f" -> real-time factor {T * 1e6 / med:6.1f}x | {fc.positions.shape[1]} points per cable,"
        f" {fc.coupling_iterations:.2f} coupling iterations per step{ref}"
    )
    return float(med)


def drive_cycle(robot: RobotConfig, seconds: float) -> None:
    """One read + write of the SimulatedDrive per control period, torque and position modes.

    Position mode runs the drives' cascade at every internal step; its baseline is the
    same cascade written with numpy array operations and the plant's checked ``step``
    and full ``measure`` at every step (the implementation before the compiled
    ``_cascade_step``), run on the same commands: the samples must be equal.
    """
    from drivers.base import Command

    T = robot.sample_times.control
    steps = int(round(seconds / T))
    samples: dict[str, np.ndarray] = {}
    medians: dict[str, float] = {}
    for mode, cls in (
        (AxisMode.TORQUE, SimulatedDrive),
        (AxisMode.POSITION, SimulatedDrive),
        (AxisMode.POSITION, NumpyCascadeDrive),
    ):
        drive = cls(robot)
        drive.start()
        drive.activate()
        meas = drive.read()
        hold = drive.plant.hold_torques
        l0 = meas.lengths.copy()
        times = np.empty(steps)
        angles = np.empty((steps, robot.m))
        for k in range(steps):
            s = np.sin(2 * np.pi * 1.5 * k * T + np.arange(robot.m))
            sp = hold * (1 + 0.05 * s) if mode is AxisMode.TORQUE else l0 + 2e-4 * s
            t0 = time.perf_counter_ns()
            drive.write(Command.uniform(mode, sp))
            m = drive.read()
            times[k] = time.perf_counter_ns() - t0
            angles[k] = m.motor_angles
        med, p99 = np.median(times) / 1e3, np.percentile(times, 99) / 1e3
        name = f"{cls.__name__} {mode.name.lower()}"
        samples[name] = angles
        extra = ""
        if cls is NumpyCascadeDrive:
            fast = f"SimulatedDrive {mode.name.lower()}"
            same = np.array_equal(samples[fast], angles)
            verdict = "equal" if same else "DIFFER"
            extra = f" | compiled cascade {med / medians[fast]:4.1f}x faster, samples {verdict}"
        medians[name] = med
        print(
            f"{name:<26} write+read median {med:7.1f} us p99 {p99:7.1f} us"
            f" -> real-time factor {T * 1e6 / med:6.1f}x ({drive.plant.dt * 1e6:.0f} us internal step){extra}"
        )


class NumpyCascadeDrive(SimulatedDrive):
    """Baseline: the drives' cascade as numpy array operations, checked plant calls."""

    def _advance(self) -> None:
        if self._passthrough:
            self._sp, self._ff = self._cmd_sp.copy(), self._cmd_ff.copy()
        else:
            out = self._chan(np.column_stack([self._cmd_sp, self._cmd_ff]))
            self._sp[:], self._ff[:] = out[:, 0], out[:, 1]
        pos = self._modes == int(AxisMode.POSITION)
        trq = self._modes == int(AxisMode.TORQUE)
        theta_sp = np.where(pos, (self._home - self._sp) / self._rho, 0.0)
        theta_prev = np.where(pos, self._theta_sp_prev, 0.0)
        w_ff = (theta_sp - theta_prev) / self._Tc if self.gains.velocity_feedforward else 0.0
        w_vel = -self._sp / self._rho
        ff = np.where(~trq, self._ff, 0.0)
        n, h = self._n_sub, self.plant.dt
        ki_h = self._kv / self._ti * h
        for j in range(n):
            th_sp = theta_prev + (theta_sp - theta_prev) * ((j + 1) / n)
            w_sp = np.where(pos, self._kp * (th_sp - self._theta) + w_ff, w_vel)
            w_sp = np.clip(w_sp, -self._omega_max, self._omega_max)
            e = w_sp - self._omega
            tau_c = self._kv * e + self._integ + ff
            tau = np.where(trq, self._sp, tau_c)
            grow = ki_h * e
            windup = ((tau_c >= self._limit) & (grow > 0)) | ((tau_c <= -self._limit) & (grow < 0))
            self._integ = self._integ + np.where(~trq & ~windup, grow, 0.0)
            self._tau = tau
            self.plant.step(tau, duration=h)
            if j < n - 1:
                pm = self.plant.measure()
                self._theta, self._omega = pm.motor_angle, pm.motor_velocity
        self._theta_sp_prev = np.where(pos, theta_sp, self._theta_sp_prev)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--robot", default="micarosi")
    ap.add_argument("--elements", type=int, default=10, help="points per finite-element cable")
    args = ap.parse_args()
    run(load_robot(args.robot), args.seconds, args.elements)


if __name__ == "__main__":
    main()
