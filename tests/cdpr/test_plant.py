"""Tests for cdpr.plant: the simulated robot's physics, energy bookkeeping, effects and sensors.

Conventions: motor angle ``theta`` positive when winding in, free length
``L = L_0 - rho theta`` with ``rho = r_D / n``; winch ``i_M theta_dd = tau - rho f - tau_f - k_M theta``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from cdpr import dynamics as dyn
from cdpr.config import PlatformConfig, RobotConfig, load_robot
from cdpr.drivetrain import sliding_friction
from cdpr.kinematics import cable_lengths, jacobian, structure_matrix
from cdpr.plant import CommandChannel, CommandChannelBank, Plant, PlantParams, correlated_noise
from cdpr.rotations import rpy_to_matrix

FRICTION = {"viscous": 1e-4, "coulomb": 0.02, "static": 0.03, "stribeck_velocity": 0.5}


@pytest.fixture(scope="module")
def robot() -> RobotConfig:
    return load_robot("micarosi")


@pytest.fixture(scope="module")
def fixed_robot(robot: RobotConfig) -> RobotConfig:
    """The MiCaRoSi with a clamped platform: every drum is a winch against a fixed cable end."""
    return robot.replace(platform={**robot.platform.model_dump(), "fixed": True})


def with_effects(robot: RobotConfig, **effects: Any) -> RobotConfig:
    return robot.replace(effects=effects)


def sine_torques(plant: Plant, t: float, amp: float = 0.05, freq: float = 1.0) -> np.ndarray:
    """Torques a few per cent around the hold torques, a different phase on every axis."""
    m = plant.params.m
    ph = 2 * np.pi * np.arange(m) / m
    return plant.hold_torques * (1.0 + amp * np.sin(2 * np.pi * freq * t + ph))


# ======================================================================================
# 1. agreement with the reference rigid-body model, rigid constraint, drum equation
# ======================================================================================
def test_rigid_plant_matches_reference_dynamics(robot: RobotConfig) -> None:
    p = Plant(robot)
    assert robot.effects == {}
    worst_acc = worst_len = 0.0
    for _ in range(400):
        p.step(sine_torques(p, p.t, amp=0.05, freq=2.0))
        s = p.state
        A = structure_matrix(s.pose, robot)
        ref = dyn.forward_dynamics(s.pose[3:], s.twist, A @ s.tension, robot.platform, robot.gravity)
        worst_acc = max(worst_acc, float(np.abs(s.acceleration - ref).max() / np.abs(ref).max()))
        taut = ~s.slack
        assert taut.all()
        worst_len = max(
            worst_len, float(np.abs(cable_lengths(s.pose, robot)[taut] - s.free_length[taut]).max())
        )
    # the run really moved the platform (not a trivial equilibrium)
    assert np.linalg.norm(p.state.pose[:3] - p.pose0[:3]) > 1e-3
    assert np.abs(p.state.acceleration).max() > 0.1
    assert worst_acc < 1e-9
    assert worst_len < 1e-9


def test_rigid_plant_drum_equation_by_finite_differences(robot: RobotConfig) -> None:
    """Taut drums: ``i_M theta_dd = tau - rho f`` and ``theta_dd = -l_dd / rho``."""
    h = 1e-4
    p = Plant(robot, dt=h)
    rho, iM = p.params.rho, p.params.inertia_motor
    worst = 0.0
    scale = 0.0
    for _ in range(6):
        for _ in range(50):
            p.step(sine_torques(p, p.t, amp=0.05, freq=3.0), duration=h)
        tau = sine_torques(p, p.t, amp=0.05, freq=3.0)
        p.step(tau, duration=h)
        s0 = p.state
        p.step(tau, duration=h)
        s1 = p.state
        p.step(tau, duration=h)
        s2 = p.state
        fd = (s2.motor_velocity - s0.motor_velocity) / (2 * h)
        model = (tau - rho * s1.tension) / iM
        worst = max(worst, float(np.abs(fd - model).max()))
        scale = max(scale, float(np.abs(model).max()))
        # the constraint: theta_dd = -l_dd / rho, l from the true geometry
        l0, l1, l2 = (cable_lengths(s.pose, robot) for s in (s0, s1, s2))
        np.testing.assert_allclose(-(l2 - 2 * l1 + l0) / h**2 / rho, fd, rtol=1e-3, atol=1e-3 * scale)
    assert scale > 10.0  # the drums do accelerate
    assert worst < 1e-4 * scale


# ======================================================================================
# 2. energy bookkeeping
# ======================================================================================
def _energy_run(plant: Plant, seconds: float, amp: float = 0.05) -> tuple[float, float, float]:
    e0 = plant.energy()
    b0 = e0.balance
    dev = 0.0
    fmin = np.inf
    for k in range(int(round(seconds / plant.robot.sample_times.control))):
        plant.step(sine_torques(plant, plant.t, amp=amp))
        if k % 10 == 0:
            dev = max(dev, abs(plant.energy().balance - b0))
            fmin = min(fmin, float(plant.state.tension.min()))
    dev = max(dev, abs(plant.energy().balance - b0))
    return dev, dev / e0.stored, fmin


@pytest.mark.parametrize(
    "effects",
    [
        pytest.param({}, id="rigid"),
        pytest.param({"cable_elasticity": {}}, id="elastic"),
        pytest.param({"cable_elasticity": {}, "friction": FRICTION}, id="elastic+friction"),
        # rigid cables with Coulomb / Stribeck sliding but no stiction window
        pytest.param({"friction": {**FRICTION, "stiction_velocity": 0.0}}, id="rigid+sliding-friction"),
    ],
)
def test_energy_balance_is_constant(robot: RobotConfig, effects: dict[str, Any]) -> None:
    p = Plant(with_effects(robot, **effects))
    dev, rel, fmin = _energy_run(p, 10.0)
    e = p.energy()
    print(f"{effects}: |balance drift| = {dev:.3e} J, relative {rel:.3e}, min tension {fmin:.1f} N")
    assert fmin > 0.0  # cables stayed taut
    assert e.work_motor != 0.0
    if "friction" in effects:
        assert e.work_friction > 1.0  # friction dissipated a lot ...
    if "cable_elasticity" in effects:
        assert e.work_damping > 0.0
    assert rel < 1e-4  # ... and the books still balance


def test_energy_balance_rigid_with_stiction(robot: RobotConfig) -> None:
    """BUG: with rigid cables, m > 6 and stiction, all drums start stuck and the Schur
    complement ``J M^-1 J^T`` (8x8, rank 6) of the coupled branch of ``_rhs`` is singular:
    ``_chol_solve`` divides by zero on the very first step."""
    p = Plant(with_effects(robot, friction=FRICTION))
    dev, rel, fmin = _energy_run(p, 10.0)
    assert rel < 1e-4


# ======================================================================================
# 3. effects
# ======================================================================================
# --- friction on a free drum (broken cable) --------------------------------------------
def test_stiction_holds_a_free_drum_until_breakaway(fixed_robot: RobotConfig) -> None:
    p = Plant(with_effects(fixed_robot, friction={"coulomb": 0.02, "static": 0.03}))
    p.break_cable(0)
    iM = p.params.inertia_motor[0]
    tau = p.hold_torques.copy()
    tau[0] = 0.029  # below break-away
    for _ in range(100):
        p.step(tau)
    s = p.state
    assert s.slack[0] and s.stuck[0]
    assert s.motor_velocity[0] == 0.0 and s.motor_angle[0] == 0.0
    tau[0] = -0.029
    for _ in range(20):
        p.step(tau)
    assert p.state.motor_velocity[0] == 0.0
    tau[0] = 0.05  # above: breaks away and slides against Coulomb
    for _ in range(20):
        p.step(tau)
    w1, t1 = p.state.motor_velocity[0], p.t
    for _ in range(30):
        p.step(tau)
    w2, t2 = p.state.motor_velocity[0], p.t
    assert not p.state.stuck[0]
    assert (w2 - w1) / (t2 - t1) == pytest.approx((0.05 - 0.02) / iM, rel=1e-9)
    assert w2 == pytest.approx((0.05 - 0.02) * 0.05 / iM, rel=2e-2)


def _coast_free_drum(robot: RobotConfig, coast_steps: int) -> tuple[Plant, float, float]:
    """Spin the free drum 0 up for 50 ms at 0.05 N m, then let it coast (torque 0)."""
    p = Plant(with_effects(robot, friction={"coulomb": 0.02, "static": 0.03}))
    p.break_cable(0)
    tau = p.hold_torques.copy()
    tau[0] = 0.05
    for _ in range(50):
        p.step(tau)
    w0, t0 = p.state.motor_velocity[0], p.t
    tau[0] = 0.0
    for _ in range(coast_steps):
        p.step(tau)
    return p, w0, t0


def test_coulomb_friction_decelerates_a_free_drum_linearly(fixed_robot: RobotConfig) -> None:
    p, w0, t0 = _coast_free_drum(fixed_robot, 50)
    iM = p.params.inertia_motor[0]
    assert w0 == pytest.approx(0.03 * 0.05 / iM, rel=2e-2)
    assert p.state.motor_velocity[0] == pytest.approx(w0 - 0.02 * (p.t - t0) / iM, rel=1e-9)


def test_coulomb_friction_stops_a_free_drum_and_it_sticks(fixed_robot: RobotConfig) -> None:
    """BUG: when |omega| falls below ``tau_c dt / (2 i_M)`` but stays above the Karnopp window,
    the four RK4 stages see alternating friction signs that cancel exactly
    (k1 + 2 k2 + 2 k3 + k4 = 0): the drum spins on at a constant 0.022 rad/s for ever and
    the friction work keeps growing, so the energy balance drifts."""
    p, w0, t0 = _coast_free_drum(fixed_robot, 150)  # stops after ~84 ms
    b1 = p.energy().balance
    s = p.state
    for _ in range(1000):
        p.step(p.hold_torques * np.r_[0.0, np.ones(7)])
    assert s.stuck[0] and s.motor_velocity[0] == 0.0
    assert abs(p.energy().balance - b1) < 1e-6


def test_a_drum_reversing_inside_a_step_keeps_the_speed_it_gains_after(fixed_robot: RobotConfig) -> None:
    """A free drum driven by 0.2 N m at 25 Hz against 0.02 N m of Coulomb friction reverses
    five times in 100 ms, each time inside a 1 ms step.  Its motion at that step must be the
    motion at 1/64 of it: the step accounts for the friction's direction changing at the
    crossing (0.0008 rad and 0.011 rad/s apart, measured).  Stopping the drum at every
    reversal, as the plant did, lost the speed gained after the crossing (0.021 rad and
    0.79 rad/s apart).  The friction work booked keeps the energy balance."""

    def run(refine: int) -> tuple[np.ndarray, Plant, float]:
        p = Plant(with_effects(fixed_robot, friction={"coulomb": 0.02, "static": 0.03}))
        p.break_cable(0)
        b0, out = p.energy().balance, []
        for k in range(100):
            tau = p.hold_torques.copy()
            tau[0] = 0.2 * math.sin(2 * math.pi * 25 * (k + 0.5) * 1e-3)
            p.step(tau, internal_step=p.dt / refine)
            out.append((p.state.motor_angle[0], p.state.motor_velocity[0]))
        return np.array(out), p, b0

    coarse, p, b0 = run(1)
    fine, _, _ = run(64)
    assert p.dt == pytest.approx(1e-3)
    assert np.abs(np.diff(np.sign(fine[:, 1]))).sum() >= 8  # it does reverse, again and again
    assert np.abs(coarse[:, 0] - fine[:, 0]).max() < 3e-3
    assert np.abs(coarse[:, 1] - fine[:, 1]).max() < 0.05
    e = p.energy()
    assert e.work_friction > 0.01 and abs(e.balance - b0) < 1e-7


def test_elastic_drums_reversing_inside_steps_move_as_at_a_finer_step(robot: RobotConfig) -> None:
    """The same on the elastic MiCaRoSi: 0.3 N m at 20 Hz on every motor (phases apart) turns
    the platform by ~1 deg and reverses the drums ~30 times in 100 ms.  At the plant's step
    and at 1/16 of it the platform stays within 0.00011 deg and the drums within 0.003 rad/s
    (measured; stopping every reversed drum: 0.0072 deg and 0.48 rad/s)."""

    def run(refine: int) -> np.ndarray:
        p = Plant(with_effects(robot, cable_elasticity={}, friction={"coulomb": 0.01, "static": 0.013}))
        m = p.params.m
        ph = 2 * np.pi * np.arange(m) / m
        out = []
        for k in range(100):
            p.step(p.hold_torques + 0.3 * np.sin(2 * np.pi * 20 * (k + 0.5) * 1e-3 + ph),
                   internal_step=p.dt / refine)  # fmt: skip
            out.append(np.concatenate([p.state.pose[3:], p.state.motor_velocity]))
        return np.array(out)

    coarse, fine = run(1), run(16)
    assert (np.abs(np.diff(np.sign(fine[:, 3:]), axis=0)) > 0).sum() >= 20
    assert np.degrees(np.abs(coarse[:, :3] - fine[:, :3]).max()) < 1e-3
    assert np.abs(coarse[:, 3:] - fine[:, 3:]).max() < 0.05


def test_breakaway_first_step_matches_elastic_and_winch_model(fixed_robot: RobotConfig) -> None:
    """At rest above break-away, winch_acceleration and the elastic plant use the friction
    ``tau_s``; the rigid plant's ``_rhs`` uses 0 (``fr`` only set when ``omega != 0``)."""
    fr = {"coulomb": 0.02, "static": 0.03}
    out = []
    for eff in ({"friction": fr}, {"friction": fr, "cable_elasticity": {}}):
        p = Plant(with_effects(fixed_robot, **eff), dt=1e-3)
        p.break_cable(0)
        tau = p.hold_torques.copy()
        tau[0] = 0.05
        p.step(tau)
        out.append(p.state.motor_velocity[0])
    assert out[0] == pytest.approx(out[1], rel=1e-9)


def test_viscous_friction_decays_exponentially(robot: RobotConfig) -> None:
    b = 1e-4
    p = Plant(with_effects(robot, friction={"viscous": b}))
    p.break_cable(0)
    iM = p.params.inertia_motor[0]
    tau = p.hold_torques.copy()
    tau[0] = 0.01
    for _ in range(50):
        p.step(tau)
    tau[0] = 0.0
    w0, t0 = p.state.motor_velocity[0], p.t
    assert w0 > 1.0
    for _ in range(500):
        p.step(tau)
    assert p.state.motor_velocity[0] == pytest.approx(w0 * math.exp(-b * (p.t - t0) / iM), rel=1e-8)


def test_stribeck_friction_at_low_speed_above_coulomb(fixed_robot: RobotConfig) -> None:
    fr = {"coulomb": 0.02, "static": 0.03, "stribeck_velocity": 0.5}
    p = Plant(with_effects(fixed_robot, friction=fr), dt=1e-4)
    p.break_cable(0)
    iM = p.params.inertia_motor[0]
    tau = p.hold_torques.copy()
    tau[0] = 0.04
    ts, ws = [], []
    for _ in range(150):
        p.step(tau)
        ts.append(p.t)
        ws.append(p.state.motor_velocity[0])
    ts_a, ws_a = np.array(ts), np.array(ws)
    # effective friction torque from the drum's acceleration, tau_f = tau - i_M omega_dot
    acc = (ws_a[2:] - ws_a[:-2]) / (ts_a[2:] - ts_a[:-2])
    w_mid = ws_a[1:-1]
    tau_f = 0.04 - iM * acc
    model = np.array([sliding_friction(w, 0.0, 0.02, 0.03, 0.5, 2.0) for w in w_mid])
    np.testing.assert_allclose(tau_f, model, rtol=0, atol=1e-4)
    # at low speed it lies above Coulomb, near break-away; at speed it falls to Coulomb
    slow = w_mid < 0.3 * 0.5
    assert slow.sum() >= 1 and np.all(tau_f[slow] > 0.02 + 0.85 * 0.01)
    assert w_mid[-1] > 4 * 0.5
    assert tau_f[-1] == pytest.approx(0.02, abs=1e-4)
    # so the drum lags a Coulomb-only drum
    assert ws_a[-1] < (0.04 - 0.02) * ts_a[-1] / iM - 0.01


def test_friction_schedule_changes_level_at_the_scheduled_time(fixed_robot: RobotConfig) -> None:
    fr = {"coulomb": 0.02, "static": 0.03, "schedule": [[0.0505, 0.01, 0.015]]}
    p = Plant(with_effects(fixed_robot, friction=fr))
    p.break_cable(0)
    iM = p.params.inertia_motor[0]
    tau = p.hold_torques.copy()
    tau[0] = 0.025  # held by 0.03, not by 0.015
    for _ in range(50):
        p.step(tau)
    assert p.state.motor_velocity[0] == 0.0 and p.state.stuck[0]
    p.step(tau)  # t = 0.050 -> 0.051
    p.step(tau)
    assert p.state.motor_velocity[0] > 0.0
    for _ in range(20):
        p.step(tau)
    w1, t1 = p.state.motor_velocity[0], p.t
    for _ in range(30):
        p.step(tau)
    assert (p.state.motor_velocity[0] - w1) / (p.t - t1) == pytest.approx((0.025 - 0.01) / iM, rel=1e-9)


def test_friction_drift_lowers_breakaway_over_time(fixed_robot: RobotConfig) -> None:
    # static 0.03 (1 - 2 t) falls below the 0.015 N m drive at t = 0.25 s
    p = Plant(with_effects(fixed_robot, friction={"coulomb": 0.02, "static": 0.03, "drift": -2.0}))
    p.break_cable(0)
    tau = p.hold_torques.copy()
    tau[0] = 0.015
    t_move = None
    while p.t < 0.3:
        p.step(tau)
        if t_move is None and p.state.motor_velocity[0] != 0.0:
            t_move = p.t
    assert t_move is not None
    assert 0.25 <= t_move <= 0.253


# --- cable elasticity -------------------------------------------------------------------
def test_elastic_cable_static_stretch(robot: RobotConfig) -> None:
    p = Plant(with_effects(robot, cable_elasticity={}))
    s = p.state
    l = cable_lengths(p.pose0, robot)
    EA = robot.cable.axial_stiffness
    assert EA == pytest.approx(1e11 * math.pi * 0.0005**2)
    # stretch f L / (E A), about 0.5 to 0.9 mm here
    np.testing.assert_allclose(l - s.free_length, p.tensions0 * s.free_length / EA, rtol=1e-12)
    assert np.all(l - s.free_length > 4e-4)
    # the start is an equilibrium: hold torques keep it
    for _ in range(100):
        p.step(p.hold_torques)
    assert np.abs(p.state.pose - p.pose0).max() < 1e-9
    np.testing.assert_allclose(p.state.tension, p.tensions0, rtol=1e-8)
    assert p.energy().strain == pytest.approx(
        float(np.sum(0.5 * p.tensions0**2 * s.free_length / EA)), rel=1e-6
    )


def test_elastic_drum_mode_frequency_on_a_clamped_platform(fixed_robot: RobotConfig) -> None:
    """One drum on a clamped cable: ``omega = sqrt(EA / L rho^2 / i_M)``."""
    p = Plant(with_effects(fixed_robot, cable_elasticity={"damping_ratio": 0.0}))
    rho, iM, L = p.params.rho[0], p.params.inertia_motor[0], p.state.free_length[0]
    l0 = cable_lengths(p.pose0, fixed_robot)[0]
    # d f / d theta of f = EA (l - L) / L with L = L0 - rho theta: EA l / L^2 per rho
    k = p.params.EA * l0 / L**2
    omega = math.sqrt(k * rho**2 / iM)
    tau = p.hold_torques.copy()
    dtau = 0.1
    tau[0] += dtau
    ts, th = [], []
    for _ in range(300):
        p.step(tau, duration=p.dt)
        ts.append(p.t)
        th.append(p.state.motor_angle[0])
    ts_a, th_a = np.array(ts), np.array(th)
    # undamped step response theta = theta_s (1 - cos omega t), theta_s = dtau / (k rho^2)
    theta_s = dtau / (k * rho**2)
    np.testing.assert_allclose(th_a, theta_s * (1 - np.cos(omega * ts_a)), atol=5e-3 * theta_s)
    print(f"drum mode: {omega / 2 / math.pi:.2f} Hz")


def test_elastic_platform_oscillates_at_linearised_eigenfrequency(robot: RobotConfig) -> None:
    p = Plant(with_effects(robot, cable_elasticity={"damping_ratio": 0.0}))
    pose = p.pose0
    k = p.params.EA / p.state.free_length
    rho, iM = p.params.rho, p.params.inertia_motor
    m = robot.m
    # linearised platform + drums: M q_dd + B^T K B q = 0, stretch = J dx + rho dtheta
    Mq = np.zeros((6 + m, 6 + m))
    Mq[:6, :6] = dyn.mass_matrix(pose[3:], robot.platform)
    Mq[6:, 6:] = np.diag(iM)
    B = np.hstack([jacobian(pose, robot), np.diag(rho)])
    w2 = np.linalg.eigvals(np.linalg.solve(Mq, B.T @ (k[:, None] * B))).real
    f_eig = np.sort(np.sqrt(np.clip(w2, 0, None)))[6:] / (2 * np.pi)
    assert p.dt <= 0.3 / (2 * np.pi * f_eig.max())  # the integrator resolves the stiffest mode
    tau = p.hold_torques.copy()
    tau[0] += 0.1
    f0 = []
    for _ in range(2000):
        p.step(tau)
        f0.append(p.state.tension[0])
    x = np.array(f0)
    x = (x - np.convolve(x, np.ones(51) / 51, mode="same"))[100:-100]
    x *= np.hanning(len(x))
    spec = np.abs(np.fft.rfft(x, 8 * len(x)))
    freq = np.fft.rfftfreq(8 * len(x), robot.sample_times.control)
    band = freq > 15.0
    peak = freq[band][np.argmax(spec[band])]
    print(f"eigenfrequencies {np.round(f_eig, 2)} Hz, tension peak {peak:.2f} Hz")
    assert f_eig.min() < peak < f_eig.max()
    assert np.abs(f_eig - peak).min() < 1.0


# --- pulley kinematics --------------------------------------------------------------------
def test_pulley_kinematics_lengths(robot: RobotConfig) -> None:
    p = Plant(with_effects(robot, pulley_kinematics={}))
    assert p.params.pulleys
    worst = 0.0
    for _ in range(200):
        p.step(sine_torques(p, p.t, amp=0.05, freq=2.0))
        s = p.state
        worst = max(worst, float(np.abs(cable_lengths(s.pose, robot, "extended") - s.free_length).max()))
    s = p.state
    assert np.abs(cable_lengths(s.pose, robot, "simplified") - s.free_length).max() > 2e-4
    assert worst < 1e-9
    # the plant's dynamics use the extended structure matrix
    A = structure_matrix(s.pose, robot, "extended")
    ref = dyn.forward_dynamics(s.pose[3:], s.twist, A @ s.tension, robot.platform, robot.gravity)
    np.testing.assert_allclose(s.acceleration, ref, rtol=0, atol=1e-9 * np.abs(ref).max())


# --- platform error -----------------------------------------------------------------------
def test_payload_mass_makes_the_platform_sink(robot: RobotConfig) -> None:
    nominal = Plant(robot)
    pe = {"payload_mass": 0.5, "payload_position": [0.1, 0.0, 0.0]}
    p = Plant(with_effects(robot, platform_error=pe))
    # parallel-axis theorem on the combined body
    mp, m0 = 0.5, robot.platform.mass
    c = np.array([0.1, 0.0, 0.0]) * mp / (m0 + mp)
    assert p.params.mass == pytest.approx(m0 + mp)
    np.testing.assert_allclose(p.params.com, c, atol=1e-15)
    d0, d1 = -c, np.array([0.1, 0.0, 0.0]) - c
    Ic = robot.platform.inertia_matrix + sum(
        mi * (d @ d * np.eye(3) - np.outer(d, d)) for mi, d in ((m0, d0), (mp, d1))
    )
    np.testing.assert_allclose(p.params.inertia_c, Ic, atol=1e-15)
    # its own hold torques hold it ...
    q = Plant(with_effects(robot, platform_error=pe))
    for _ in range(100):
        q.step(q.hold_torques)
    assert np.abs(q.state.pose - q.pose0).max() < 1e-9
    # ... the nominal ones do not: it sinks and tilts towards the payload (+x: pitch about +y)
    for _ in range(100):
        p.step(nominal.hold_torques)
    s = p.state
    assert s.pose[2] < p.pose0[2] - 5e-3
    assert s.twist[4] > 0.0  # gravity moment m g c_x about +y


def test_com_offset_tilts_the_platform(robot: RobotConfig) -> None:
    nominal = Plant(robot)
    p = Plant(with_effects(robot, platform_error={"com_offset": [0.0, 0.02, 0.0]}))
    p.step(nominal.hold_torques)
    s = p.state
    # gravity moment about the origin c_w x (0, 0, -m g) = m g [-c_y, c_x, 0]: negative roll
    assert s.acceleration[3] < -0.1
    true_platform = PlatformConfig(**{**robot.platform.model_dump(), "com": [0.0, 0.02, 0.0]})
    A = structure_matrix(s.pose, robot)
    ref = dyn.forward_dynamics(s.pose[3:], s.twist, A @ s.tension, true_platform, robot.gravity)
    np.testing.assert_allclose(s.acceleration, ref, rtol=0, atol=1e-9 * np.abs(ref).max())
    for _ in range(100):
        p.step(nominal.hold_torques)
    assert p.state.pose[3] < -1e-3


# --- geometry error -----------------------------------------------------------------------
def test_anchor_offset_changes_true_lengths(robot: RobotConfig) -> None:
    off = np.zeros((robot.m, 3))
    off[2] = [0.01, -0.005, 0.02]
    p = Plant(with_effects(robot, geometry_error={"anchor_offset": off.tolist()}))
    true = robot.replace(anchors=(robot.a + off).tolist())
    L = p.state.free_length
    np.testing.assert_allclose(L, cable_lengths(p.pose0, true), rtol=0, atol=1e-12)
    nominal = cable_lengths(p.pose0, robot)
    diff = L - nominal
    assert abs(diff[2]) > 5e-3
    np.testing.assert_array_equal(np.delete(diff, 2), 0.0)
    # the measured lengths are the nominal ones: they miss the offset
    np.testing.assert_allclose(p.measure().cable_length, nominal, atol=1e-12)


def test_drum_radius_scale_makes_measured_lengths_drift(robot: RobotConfig) -> None:
    scale = np.ones(robot.m)
    scale[1] = 1.01
    p = Plant(with_effects(robot, geometry_error={"drum_radius_scale": scale.tolist()}))
    for _ in range(300):
        p.step(sine_torques(p, p.t, amp=0.05, freq=2.0))
    s, meas = p.state, p.measure()
    err = meas.cable_length - s.free_length
    rho_nom = p.params.rho_nominal
    np.testing.assert_allclose(err, (scale - 1) * rho_nom * s.motor_angle, rtol=1e-9, atol=1e-15)
    assert abs(s.motor_angle[1]) > 0.05
    assert abs(err[1]) > 0.01 * rho_nom[1] * 0.05
    np.testing.assert_array_equal(np.delete(err, 1), 0.0)


# --- drivetrain ---------------------------------------------------------------------------
def test_motor_stiffness_makes_a_free_drum_an_oscillator(robot: RobotConfig) -> None:
    kM = 1.0
    p = Plant(with_effects(robot, drivetrain={"stiffness": kM}))
    p.break_cable(3)
    iM = p.params.inertia_motor[3]
    omega = math.sqrt(kM / iM)
    tau = p.hold_torques.copy()
    tau[3] = 0.2
    ts, th = [], []
    for _ in range(200):
        p.step(tau)
        ts.append(p.t)
        th.append(p.state.motor_angle[3])
    # theta = tau / k (1 - cos omega t)
    np.testing.assert_allclose(th, 0.2 / kM * (1 - np.cos(omega * np.array(ts))), rtol=0, atol=1e-5)


def test_torque_limit_saturates(robot: RobotConfig) -> None:
    p = Plant(with_effects(robot, drivetrain={"torque_limit": 2.0}))
    tau = p.hold_torques.copy()
    tau[0], tau[1] = 50.0, -50.0
    p.step(tau)
    mt = p.measure().motor_torque
    assert mt[0] == 2.0 and mt[1] == -2.0
    np.testing.assert_array_equal(mt[2:], tau[2:])
    p.set_torque_limit(2, 0.1)
    p.step(p.hold_torques)
    assert p.measure().motor_torque[2] == pytest.approx(0.1)


# --- sensors ------------------------------------------------------------------------------
def test_encoder_quantisation(robot: RobotConfig) -> None:
    cpr = 4096
    p = Plant(with_effects(robot, encoder={"counts_per_rev": cpr}))
    for _ in range(100):
        p.step(sine_torques(p, p.t, amp=0.05, freq=3.0))
    th_true = p.state.motor_angle
    th = p.measure().motor_angle
    q = 2 * math.pi / cpr
    np.testing.assert_allclose(th / q, np.round(th / q), atol=1e-9)
    assert np.abs(th - th_true).max() <= q / 2 + 1e-15
    assert np.any(th != 0)


def test_encoder_noise_std(robot: RobotConfig) -> None:
    std = 1e-3
    p = Plant(with_effects(robot, encoder={"noise_std": std}))
    x = np.array([p.measure().motor_angle for _ in range(4000)])
    assert np.abs(x.mean(axis=0)).max() < 4 * std / math.sqrt(4000)
    np.testing.assert_allclose(x.std(axis=0), std, rtol=0.06)


def test_encoder_noise_covariance_thesis_2_3_2(robot: RobotConfig) -> None:
    m = robot.m
    rng = np.random.default_rng(3)
    G = rng.normal(size=(m, m))
    cov = 1e-6 * (G @ G.T / m + 0.2 * np.eye(m))
    p = Plant(with_effects(robot, encoder={"noise_cov": cov.tolist()}))
    n = 20000
    x = np.array([p.measure().motor_angle for _ in range(n)])
    S = np.cov(x.T)
    # sampling error of a covariance entry: sqrt((S_ii S_jj + S_ij^2) / n)
    se = np.sqrt((np.outer(np.diag(cov), np.diag(cov)) + cov**2) / n)
    assert np.all(np.abs(S - cov) < 5 * se)
    # off-diagonal correlations are real and reproduced
    corr = cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
    assert np.abs(corr - np.eye(m)).max() > 0.3
    # the function itself: xi = T sqrt(Lambda) r
    xi = correlated_noise(np.random.default_rng(0), cov, size=n)
    assert np.all(np.abs(np.cov(xi.T) - cov) < 5 * se)
    with pytest.raises(ValueError, match="positive semi-definite"):
        correlated_noise(rng, -cov)


def test_motor_feedback_and_step_internal_are_measure_and_step_of_one_internal_step(
    robot: RobotConfig,
) -> None:
    # every sensor noisy: the feedback draws what measure() draws, in the same order
    eff = {"encoder": {"noise_std": 1e-4}, "force_sensor": {"noise_std": 0.5}, "imu": {"noise_std": 0.01}}
    a, b = Plant(with_effects(robot, **eff), seed=4), Plant(with_effects(robot, **eff), seed=4)
    for k in range(30):
        tau = sine_torques(a, a.t, amp=0.05, freq=2.0)
        tau[0] = 1e3  # saturated by both
        a.step(tau, duration=a.dt)
        b.step_internal(tau)
        if k % 3 == 2:
            pm = a.measure()
            th, om = b.motor_feedback()
            np.testing.assert_array_equal(th, pm.motor_angle)
            np.testing.assert_array_equal(om, pm.motor_velocity)
        else:
            np.testing.assert_array_equal(a.measure().cable_force, b.measure().cable_force)
    assert a.t == b.t and np.array_equal(a.state.pose, b.state.pose)
    assert b.measure().motor_torque[0] == b.params.torque_limit[0]  # saturated
    pose = b.state.pose
    with pytest.raises(ValueError, match="finite"):
        b.step_internal(np.full(robot.m, np.nan))
    assert np.array_equal(b.state.pose, pose)


def test_force_sensor_bias_and_noise(robot: RobotConfig) -> None:
    bias = np.linspace(-1.0, 1.0, robot.m)
    p = Plant(with_effects(robot, force_sensor={"bias": bias.tolist(), "noise_std": 0.5}))
    assert Plant(robot).measure().cable_force is None
    p.step(p.hold_torques)
    f = p.state.tension
    x = np.array([p.measure().cable_force - f for _ in range(4000)])
    np.testing.assert_allclose(x.mean(axis=0), bias, atol=4 * 0.5 / math.sqrt(4000))
    np.testing.assert_allclose(x.std(axis=0), 0.5, rtol=0.06)


def test_imu_at_rest_reports_gravity_plus_bias(robot: RobotConfig) -> None:
    bias = [0.1, -0.2, 0.05, 0.01, -0.02, 0.003]
    pose = [0.02, -0.03, 0.85, 0.05, -0.03, 0.1]
    p = Plant(with_effects(robot, imu={"bias": bias, "noise_std": [0.02] * 3 + [0.001] * 3}), pose=pose)
    p.step(p.hold_torques)
    assert np.abs(p.state.acceleration).max() < 1e-9
    x = np.array([p.measure().imu for _ in range(4000)])
    R = rpy_to_matrix(np.array(pose[3:]))
    expected = np.concatenate([R.T @ [0.0, 0.0, robot.gravity], np.zeros(3)]) + bias
    np.testing.assert_allclose(x.mean(axis=0), expected, atol=4 * 0.02 / math.sqrt(4000))
    np.testing.assert_allclose(x.std(axis=0), [0.02] * 3 + [0.001] * 3, rtol=0.06)
    assert Plant(robot).measure().imu is None


def test_imu_measures_acceleration_and_rotation_in_platform_frame(robot: RobotConfig) -> None:
    p = Plant(with_effects(robot, imu={}))
    for _ in range(200):
        p.step(sine_torques(p, p.t, amp=0.05, freq=2.0))
    s = p.state
    R = rpy_to_matrix(s.pose[3:])
    imu = p.measure().imu
    np.testing.assert_allclose(imu[:3], R.T @ (s.acceleration[:3] + [0, 0, robot.gravity]), atol=1e-9)
    np.testing.assert_allclose(imu[3:], R.T @ s.twist[3:], atol=1e-12)
    assert np.abs(s.twist[3:]).max() > 1e-3


# --- external wrench ----------------------------------------------------------------------
def test_external_wrench_pushes_the_platform(robot: RobotConfig) -> None:
    w = np.array([0.0, 3.0, 5.0, 0.2, 0.0, 0.0])
    ev = {"events": [{"start": 0.0205, "end": 0.0605, "wrench": w.tolist()}]}
    p = Plant(with_effects(robot, external_wrench=ev))
    b0 = p.energy().balance
    acc = []
    for _ in range(100):
        p.step(p.hold_torques)
        s = p.state
        A = structure_matrix(s.pose, robot)
        on = 0.0205 <= p.t < 0.0605
        ref = dyn.forward_dynamics(
            s.pose[3:], s.twist, A @ s.tension + (w if on else 0), robot.platform, robot.gravity
        )
        np.testing.assert_allclose(s.acceleration, ref, rtol=0, atol=1e-9 * max(1.0, np.abs(ref).max()))
        acc.append(s.acceleration.copy())
    acc_a = np.array(acc)
    assert np.abs(acc_a[:19]).max() < 1e-9  # at rest before the push
    assert acc_a[21, 2] > 0.1 and acc_a[21, 1] > 0.05  # pushed up and along +y
    assert np.abs(acc_a[60] - acc_a[59]).max() > 0.1  # released at the end
    e = p.energy()
    assert abs(e.work_external) > 1e-6
    assert abs(e.balance - b0) < 1e-4 * p.energy().stored
    # without the bookkeeping of the external work the balance would be off
    assert abs(e.balance + e.work_external - b0) > 10 * abs(e.balance - b0)


def _states(p: Plant, n: int) -> np.ndarray:
    """Pose, twist and motor angles over ``n`` control periods under sine torques."""
    out = []
    for _ in range(n):
        p.step(sine_torques(p, p.t, amp=0.3, freq=3.0))
        s = p.state
        out.append(np.concatenate([s.pose, s.twist, s.motor_angle]))
    return np.array(out)


def test_set_event_wrench_runs_as_a_plant_built_with_that_wrench(robot: RobotConfig) -> None:
    w = [0.0, -4.0, 6.0, 0.0, 0.1, 0.0]
    ev = [{"start": 0.0505, "end": 0.2, "wrench": [0.0] * 6}, {"start": 0.08, "end": 0.09, "wrench": w}]
    built = Plant(
        with_effects(robot, cable_elasticity={}, external_wrench={"events": [ev[0] | {"wrench": w}, ev[1]]})
    )
    changed = Plant(with_effects(robot, cable_elasticity={}, external_wrench={"events": ev}))
    before = _states(changed, 30)  # the first event's start is still ahead: its wrench may change
    changed.set_event_wrench(0, w)
    assert changed.params.ext_wrench[0].tolist() == w and changed.params.ext_wrench[1].tolist() == w
    np.testing.assert_array_equal(np.vstack([before, _states(changed, 100)]), _states(built, 130))
    changed.set_event_wrench(0, [0.0] * 6)  # and back: the platform no longer feels it
    assert np.abs(_states(changed, 1)[0] - _states(built, 1)[0]).max() > 0
    for event, wrench, match in (
        (2, w, r"event must be in \[0, 2\)"),
        (-1, w, "event must be"),
        (0, [0.0, math.nan, 0, 0, 0, 0], "finite"),
        (0, [1.0, 2.0], r"\(6,\)"),
    ):
        with pytest.raises(ValueError, match=match):
            changed.set_event_wrench(event, wrench)


def test_drop_stiction_runs_as_a_plant_with_breakaway_at_coulomb(robot: RobotConfig) -> None:
    sched = [[0.05, 0.03, 0.05]]
    full = {**FRICTION, "schedule": sched}
    coulomb_only = {**FRICTION, "static": FRICTION["coulomb"], "schedule": [[0.05, 0.03, 0.03]]}
    dropped, built = (
        Plant(with_effects(robot, friction=full)),
        Plant(with_effects(robot, friction=coulomb_only)),
    )
    stiction = Plant(with_effects(robot, friction=full))
    dropped.drop_stiction()
    assert dropped.params.friction.static == FRICTION["coulomb"]
    assert dropped.params.friction.schedule_static == (0.03,)
    np.testing.assert_array_equal(_states(dropped, 150), _states(built, 150))
    assert np.abs(_states(stiction, 150)[:, 12:] - _states(built, 150)[:, 12:]).max() > 0  # stiction shows


# --- command channel (4.31) ---------------------------------------------------------------
def test_command_channel_dead_time_shifts_by_samples() -> None:
    dt = 1e-3
    ch = CommandChannel(2, dt, dead_time=0.0053)
    assert ch.delay_steps == 5
    u = np.zeros((40, 2))
    u[10:, 0] = 1.0
    u[:, 1] = np.sin(np.arange(40) * 0.4)
    y = np.array([ch(ui) for ui in u])
    np.testing.assert_array_equal(y[5:], u[:-5])
    np.testing.assert_array_equal(y[:5], 0.0)
    # cross-correlation of command and response peaks at the dead time
    rng = np.random.default_rng(0)
    ch = CommandChannel(1, dt, dead_time=0.012)
    r = rng.normal(size=500)
    out = np.array([ch([v])[0] for v in r])
    lags = np.arange(0, 30)
    xc = [np.dot(r[: len(r) - k], out[k:]) for k in lags]
    assert lags[int(np.argmax(xc))] == 12


def test_a_command_channel_copy_runs_on_alone() -> None:
    """A copy of a channel with commands in flight answers the same commands with the same
    bits as the original, and feeding one leaves the other as it was."""
    rng = np.random.default_rng(1)
    ch = CommandChannel(3, 1e-3, dead_time=0.004, lag=0.0006)
    for _ in range(7):
        ch(rng.normal(size=3))
    twin, before = ch.copy(), ch.output
    u = rng.normal(size=(10, 3))
    ours = np.array([twin(x) for x in u])
    np.testing.assert_array_equal(ch.output, before)  # the original untouched
    np.testing.assert_array_equal(np.array([ch(x) for x in u]), ours)


def test_command_channel_lag_step_response() -> None:
    dt, T = 1e-3, 0.02
    ch = CommandChannel(1, dt, lag=T, dead_time=0.003)
    y = np.array([ch([1.0])[0] for _ in range(200)])
    k = np.arange(200)
    # after the 3 dead samples: exact ZOH discretisation, 1 - exp(-t/T) at the sample times
    expected = np.where(k >= 3, 1.0 - np.exp(-(k - 3 + 1) * dt / T), 0.0)
    np.testing.assert_allclose(y, expected, rtol=0, atol=1e-12)
    # initial value and validation
    ch = CommandChannel(2, dt, lag=T, initial=[2.0, -1.0])
    np.testing.assert_allclose(ch([2.0, -1.0]), [2.0, -1.0])
    with pytest.raises(ValueError, match="dt must be > 0"):
        CommandChannel(1, 0.0)
    with pytest.raises(ValueError, match="dead_time and lag"):
        CommandChannel(1, dt, lag=-1.0)


def test_command_channel_bank_rows_are_command_channels_to_the_bit() -> None:
    """Each row of the bank behaves as its own CommandChannel, also when a row restarts
    with other parameters in the middle of a run (an axis changing mode)."""
    dt, m = 1e-3, 4
    params = [(0.0, 0.0), (0.003, 0.0), (0.0, 0.0006), (0.005, 0.002)]
    bank = CommandChannelBank(m, 2, dt, capacity=5)
    chans = []
    for i, (d, lag) in enumerate(params):
        bank.reset(i, d, lag, [float(i), -float(i)])
        chans.append(CommandChannel(2, dt, dead_time=d, lag=lag, initial=[float(i), -float(i)]))
    rng = np.random.default_rng(3)
    for k in range(300):
        if k == 120:  # row 1 restarts with the longest dead time, row 3 with none
            bank.reset(1, 0.005, 0.0006, [9.0, 8.0])
            chans[1] = CommandChannel(2, dt, dead_time=0.005, lag=0.0006, initial=[9.0, 8.0])
            bank.reset(3, 0.0, 0.0, [1.0, 1.0])
            chans[3] = CommandChannel(2, dt, initial=[1.0, 1.0])
        u = rng.normal(size=(m, 2))
        out = bank(u)
        expected = np.array([c(u[i]) for i, c in enumerate(chans)])
        np.testing.assert_array_equal(out, expected)
    with pytest.raises(ValueError, match="capacity of 5"):
        bank.reset(0, 0.006, 0.0, [0.0, 0.0])
    with pytest.raises(ValueError, match="dead_time and lag"):
        bank.reset(0, 0.001, math.nan, [0.0, 0.0])


# ======================================================================================
# 4. determinism
# ======================================================================================
def _noisy_run(robot: RobotConfig, seed: int) -> tuple[np.ndarray, np.ndarray]:
    eff = {
        "encoder": {"noise_std": 1e-4},
        "force_sensor": {"noise_std": 0.1},
        "imu": {"noise_std": 0.01},
        "geometry_error": {"anchor_std": 1e-3},
    }
    p = Plant(with_effects(robot, **eff), seed=seed)
    states, meas = [], []
    for _ in range(30):
        p.step(sine_torques(p, p.t))
        s, mm = p.state, p.measure()
        states.append(np.concatenate([s.pose, s.twist, s.motor_angle, s.tension]))
        meas.append(np.concatenate([mm.motor_angle, mm.cable_force, mm.imu]))
    return np.array(states), np.array(meas)


def test_same_seed_same_run_different_seed_different_noise(robot: RobotConfig) -> None:
    s1, m1 = _noisy_run(robot, 7)
    s2, m2 = _noisy_run(robot, 7)
    np.testing.assert_array_equal(s1, s2)
    np.testing.assert_array_equal(m1, m2)
    s3, m3 = _noisy_run(robot, 8)
    assert np.abs(m1 - m3).min() > 0.0
    assert not np.array_equal(s1, s3)  # the random anchor errors differ too


# ======================================================================================
# 5. stiff elastic cables at the control rate
# ======================================================================================
def test_elastic_steel_cables_run_stably_with_a_torque_step(robot: RobotConfig) -> None:
    p = Plant(with_effects(robot, cable_elasticity={}))
    assert robot.sample_times.control == 1e-3
    e0 = p.energy()
    tau = p.hold_torques * 1.05
    fmax = 0.0
    for _ in range(5000):
        p.step(tau)
        f = p.state.tension
        fmax = max(fmax, float(f.max()))
        assert np.all(np.isfinite(f)) and np.all(f >= 0.0)
    s, e = p.state, p.energy()
    assert np.all(np.isfinite(s.pose)) and np.all(np.isfinite(s.twist))
    assert fmax < 3 * robot.tension.max
    assert abs(e.balance - e0.balance) < 1e-4 * e0.stored
    # the platform rises (more torque than needed to hold) and stays inside the frame
    assert s.pose[2] > p.pose0[2]
    assert np.all(s.pose[:3] > robot.a.min(axis=0)) and np.all(s.pose[:3] < robot.a.max(axis=0))


# ======================================================================================
# 6. slack cables
# ======================================================================================
def test_paying_out_faster_than_the_platform_follows_makes_a_cable_slack(robot: RobotConfig) -> None:
    p = Plant(robot)
    tau = p.hold_torques.copy()
    tau[0] = -0.5
    seen_slack = False
    for _ in range(100):
        p.step(tau)
        s = p.state
        assert np.all(s.tension >= 0.0)
        seen_slack |= bool(s.slack[0])
        if s.slack[0]:
            assert s.tension[0] == 0.0
            assert s.free_length[0] > cable_lengths(s.pose, robot)[0]
    assert seen_slack
    assert p.state.slack[0] and not p.state.slack[1:].any()


def test_pay_out_then_catch(robot: RobotConfig) -> None:
    p = Plant(robot)
    b0 = p.energy().balance
    p.pay_out(2, 0.01)
    tau = p.hold_torques
    p.step(tau)
    s = p.state
    assert s.slack[2] and s.tension[2] == 0.0
    assert s.free_length[2] - cable_lengths(s.pose, robot)[2] > 0.005
    caught_at = None
    for k in range(300):
        p.step(tau)
        s = p.state
        assert np.all(s.tension >= 0.0)
        if caught_at is None and not s.slack[2]:
            caught_at = k
    assert caught_at is not None
    e = p.energy()
    assert not p.state.slack[2]
    assert e.impacts > 1e-2  # the drum winding in at speed was stopped inelastically
    assert abs(p.state.free_length[2] - cable_lengths(p.state.pose, robot)[2]) < 1e-9
    assert abs(e.balance - b0) < 0.2 * e.impacts  # see the strict test below


@pytest.mark.parametrize("dt", [1e-3, 1e-5])
def test_pay_out_then_catch_energy_balance(robot: RobotConfig, dt: float) -> None:
    """BUG: the catch impulse of ``_impulse`` projects only the catching cable's constraint
    with the bare platform mass; the drums of the other taut cables keep their speeds and
    are snapped onto their cables by the end-of-step projection in ``_advance``, a velocity
    jump whose kinetic energy is booked nowhere: the balance jumps by -0.0325 J at dt = 1 ms
    and still by -0.0071 J at dt = 10 us (not an integration error)."""
    p = Plant(robot, dt=dt)
    b0 = p.energy().balance
    p.pay_out(2, 0.01)
    for _ in range(30):
        p.step(p.hold_torques)
    e = p.energy()
    assert not p.state.slack[2] and e.impacts > 0.3
    assert abs(e.balance - b0) < 1e-4 * e.stored


# ======================================================================================
# 7. bad input
# ======================================================================================
def test_unknown_effect_or_key_raises(robot: RobotConfig) -> None:
    with pytest.raises(ValueError, match=r"effects\.frction: unknown effect"):
        Plant(with_effects(robot, frction={}))
    with pytest.raises(ValueError, match=r"effects\.friction: unknown keys \['colomb'\]"):
        Plant(with_effects(robot, friction={"colomb": 0.1}))
    with pytest.raises(ValueError, match=r"effects\.encoder: unknown keys \['noise'\]"):
        PlantParams.from_robot(with_effects(robot, encoder={"noise": 1.0}))
    with pytest.raises(ValueError, match=r"geometry_error\.anchor_offset: expected shape"):
        Plant(with_effects(robot, geometry_error={"anchor_offset": [[0.0, 0.0, 0.0]] * 3}))
    with pytest.raises(ValueError, match=r"external_wrench\.events\.0: end must be > start"):
        Plant(
            with_effects(robot, external_wrench={"events": [{"start": 1.0, "end": 0.5, "wrench": [0] * 6}]})
        )


@pytest.mark.parametrize(
    "torque, match",
    [
        (np.zeros(7), "torque must have shape"),
        (np.zeros((8, 1)), "torque must have shape"),
        (np.r_[np.ones(7), np.nan], "torque must be finite"),
        (np.r_[np.ones(7), np.inf], "torque must be finite"),
    ],
)
def test_bad_torque_raises_and_leaves_state(robot: RobotConfig, torque: np.ndarray, match: str) -> None:
    p = Plant(robot)
    p.step(sine_torques(p, 0.3))
    before = p.state
    e_before = p.energy()
    with pytest.raises(ValueError, match=match):
        p.step(torque)
    after = p.state
    assert after.t == before.t
    for name in ("pose", "twist", "motor_angle", "motor_velocity", "tension", "acceleration"):
        np.testing.assert_array_equal(getattr(after, name), getattr(before, name))
    assert p.energy() == e_before


def test_unholdable_start_pose_raises(robot: RobotConfig) -> None:
    with pytest.raises(ValueError, match=r"start pose .* cannot be held"):
        Plant(robot, pose=[0.0, 0.0, 1.6, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="pose must be a finite"):
        Plant(robot, pose=[0.0, 0.0, np.nan, 0.0, 0.0, 0.0])
    with pytest.raises(ValueError, match="tensions must be"):
        Plant(robot, tensions=-np.ones(robot.m))


def test_external_wrench_rises_along_a_cosine_ramp(robot: RobotConfig) -> None:
    """With ``rise`` the push builds up as 0.5 - 0.5 cos(pi t / rise) and dies away the same way."""
    w = np.array([0.0, 0.0, 4.0, 0.0, 0.0, 0.0])
    ev = {"events": [{"start": 0.01, "end": 0.09, "wrench": w.tolist(), "rise": 0.02}]}
    p = Plant(with_effects(robot, external_wrench=ev))
    for _ in range(100):
        p.step(p.hold_torques)
        s = p.state
        A = structure_matrix(s.pose, robot)
        t = p.t
        edge = min(t - 0.01, 0.09 - t)
        scale = (
            0.0
            if not 0.01 <= t < 0.09
            else (1.0 if edge >= 0.02 else 0.5 - 0.5 * np.cos(np.pi * edge / 0.02))
        )
        ref = dyn.forward_dynamics(
            s.pose[3:], s.twist, A @ s.tension + scale * w, robot.platform, robot.gravity
        )
        np.testing.assert_allclose(s.acceleration, ref, rtol=0, atol=1e-9 * max(1.0, np.abs(ref).max()))
    with pytest.raises(ValueError, match="rise"):
        Plant(with_effects(robot, external_wrench={"events": [{**ev["events"][0], "rise": 0.05}]}))


def test_a_deep_copy_runs_on_alone_and_shares_only_the_frozen_description(robot: RobotConfig) -> None:
    """``copy.deepcopy`` of a plant with elastic cables, friction, noisy encoders and a
    wrench step: the copy shares the robot file and the parameters (frozen) and nothing
    that moves; stepped, it leaves the original where it was, and stepped alike both
    reach the same state and the same noisy samples (the random generator is copied)."""
    import copy

    step = {"start": 0.002, "end": 1.0, "wrench": [5.0, 0, -20.0, 0, 0, 0]}
    effects = {
        "cable_elasticity": {}, "friction": FRICTION, "encoder": {"counts_per_rev": 2**18, "noise_std": 1e-5},
        "external_wrench": {"events": [step]},
    }  # fmt: skip
    plant = Plant(with_effects(robot, **effects), seed=3)
    tau = plant.hold_torques
    plant.step(tau, duration=0.003)
    twin = copy.deepcopy(plant)
    assert twin.robot is plant.robot and twin.params is plant.params
    assert twin.rng is not plant.rng and twin._y is not plant._y
    before = plant.state
    twin.step(tau + 0.05, duration=0.01)
    after = plant.state
    np.testing.assert_array_equal(after.pose, before.pose)
    np.testing.assert_array_equal(after.tension, before.tension)
    assert twin.state.t > plant.state.t
    again = copy.deepcopy(plant)
    for p in (plant, again):
        p.step(tau + 0.05, duration=0.01)
    np.testing.assert_array_equal(plant.state.pose, again.state.pose)
    np.testing.assert_array_equal(plant.measure().motor_angle, again.measure().motor_angle)
    assert not np.array_equal(plant.state.pose, before.pose)


def test_the_relative_rotation_vector_is_the_logarithm_of_so3() -> None:
    """``deviation``'s orientation part, from the quaternions directly: the rotation vector
    ``phi`` with ``R(q) = exp([phi]x) R(q0)``, as scipy finds it from the matrices, to
    1e-12 rad over random rotations, tiny ones and ones near half a turn (there by the
    rotation it stands for, the axis' sign being free at pi), for either sign of the
    quaternions, and ``|phi| <= pi``."""
    from scipy.spatial.transform import Rotation

    from cdpr.plant import _quat_to_R, _relative_rotvec

    rng = np.random.default_rng(5)
    cases = []
    for _ in range(300):
        q0 = Rotation.random(random_state=rng).as_quat(scalar_first=True)
        for angle in (rng.uniform(0, math.pi), 1e-9 * rng.uniform(), math.pi - 1e-7 * rng.uniform(), 0.0):
            axis = rng.normal(size=3)
            turn = Rotation.from_rotvec(angle * axis / np.linalg.norm(axis))
            q = (turn * Rotation.from_quat(q0, scalar_first=True)).as_quat(scalar_first=True)
            cases.append((q * rng.choice([-1.0, 1.0]), q0 * rng.choice([-1.0, 1.0]), angle))
    for q, q0, angle in cases:
        phi = _relative_rotvec(q, q0)
        ref = Rotation.from_matrix(_quat_to_R(q) @ _quat_to_R(q0).T).as_rotvec()
        assert np.linalg.norm(phi) <= math.pi + 1e-12
        if angle < math.pi - 1e-6:
            np.testing.assert_allclose(phi, ref, atol=1e-12)
        else:
            same = Rotation.from_rotvec(ref).as_matrix()
            np.testing.assert_allclose(Rotation.from_rotvec(phi).as_matrix(), same, atol=1e-12)


def test_a_probe_copy_steps_alone_and_linearises_to_the_same_bits(robot: RobotConfig) -> None:
    """:meth:`Plant.probe_copy` owns its arrays: displaced, given a wrench and stepped, it
    leaves the original where it was, and it moves as a deep copy does, to the bit; so
    :func:`cdpr.linearisation.linearise_period`, which runs on such copies, gives the
    matrices it gave on deep copies."""
    import copy

    from cdpr.linearisation import linearise_period

    effects = {"cable_elasticity": {}, "friction": {"viscous": 2e-5}}
    plant = Plant(with_effects(robot, **effects), seed=1)
    tau = plant.hold_torques + 0.02
    plant.step(tau, duration=0.004)
    before = plant.state
    probe, deep = plant.probe_copy(), copy.deepcopy(plant)
    dx = np.full(plant.minimal_dimension, 1e-5)
    for p in (probe, deep):
        p.displace(dx)
        p.add_wrench([1.0, 0, -3.0, 0, 0.1, 0])
        p.step(tau, duration=0.005)
    np.testing.assert_array_equal(probe.deviation(deep), np.zeros(plant.minimal_dimension))
    np.testing.assert_array_equal(probe.state.tension, deep.state.tension)
    np.testing.assert_array_equal(plant.state.pose, before.pose)
    np.testing.assert_array_equal(plant.state.tension, before.tension)
    assert probe.t == deep.t > plant.t
    fast = linearise_period(plant, tau)
    original = Plant.probe_copy
    try:
        Plant.probe_copy = lambda self: copy.deepcopy(self)  # type: ignore[method-assign]
        slow = linearise_period(plant, tau)
    finally:
        Plant.probe_copy = original  # type: ignore[method-assign]
    for name in ("A", "B", "E", "C_tension", "drift", "tension"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(slow, name))
