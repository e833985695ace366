"""Tests for controllers.friction: the composite controller (3.11), the adaptive static
friction (3.14)-(3.15) and the virtual lengths (3.1)-(3.6), on cdpr.drivetrain.Winch and
the simulated drive."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdpr.config import load_robot
from cdpr.drivetrain import FrictionParams, Winch
from cdpr.signals import AxisMode, Command
from controllers.friction import (
    AdaptiveFrictionCompensation,
    DrivetrainModel,
    FrictionCompensationGains,
    friction_length_offset,
    tension_length_offset,
)
from drivers.simulated import SimulatedDrive

MODEL = DrivetrainModel()  # Table 3.1


def test_stiction_holds_below_breakaway_then_moves() -> None:
    w = Winch(0.12, FrictionParams(coulomb=6.0, static=8.0, viscous=0.002), stiffness=0.0)
    w.step(7.99, 0.5)
    assert w.theta[0] == 0.0 and w.omega[0] == 0.0
    assert w.friction_torque[0] == pytest.approx(7.99)  # friction balances the drive exactly
    w.step(-7.99, 0.5)
    assert w.theta[0] == 0.0
    w.step(8.2, 0.2)  # beyond the break-away level: slides against the Coulomb level
    assert w.omega[0] > 0.0
    # after break-away, sliding friction 6 + 0.002 omega: acceleration (8.2 - 6) / 0.12
    w0 = w.omega[0]
    w.step(8.2, 0.1)
    assert (w.omega[0] - w0) / 0.1 == pytest.approx((8.2 - 6.0 - 0.002 * w.omega[0]) / 0.12, rel=2e-3)
    # taking the torque away: it coasts to a stop and stays (no creeping back)
    w.step(0.0, 2.0)
    th = w.theta[0]
    w.step(0.0, 1.0)
    assert w.omega[0] == 0.0 and w.theta[0] == th


def test_winch_without_friction_is_an_inertia() -> None:
    w = Winch(0.5, None)
    w.step(1.0, 1.0)
    assert w.omega[0] == pytest.approx(2.0, rel=1e-9)
    assert w.theta[0] == pytest.approx(1.0, rel=1e-3)


def _track(ctrl: AdaptiveFrictionCompensation, plant: Winch, seconds: float, t0: float = 0.0):
    dt = 1e-3
    kc, err = [], []
    for k in range(int(seconds / dt)):
        t = t0 + k * dt
        ld, vd, ad = 0.5 * math.sin(2 * t), math.cos(2 * t), -2 * math.sin(2 * t)
        o = ctrl.update(ld, vd, ad, plant.length, plant.speed, dt)
        plant.step(o.torque, dt)
        kc.append(o.kc[0])
        err.append(abs(ld - plant.length[0]))
    return np.array(kc), np.array(err)


def test_adaptive_estimate_converges_and_tracks_a_step_in_static_friction() -> None:
    fr = FrictionParams(coulomb=5.0, static=5.0, viscous=0.002, schedule_times=(12.0,),
                        schedule_coulomb=(9.0,), schedule_static=(9.0,))  # fmt: skip
    plant = Winch(0.12, fr, stiffness=0.1)
    ctrl = AdaptiveFrictionCompensation(MODEL)
    kc, err = _track(ctrl, plant, 24.0)
    t = np.arange(kc.size) * 1e-3
    late1 = (t > 8) & (t < 12)
    late2 = t > 20
    assert abs(np.median(kc[late1]) - 5.0) < 0.5, np.median(kc[late1])
    assert abs(np.median(kc[late2]) - 9.0) < 0.9, np.median(kc[late2])
    # and the compensation pays off against the same loop without it
    plant_off = Winch(0.12, fr, stiffness=0.1)
    _, err_off = _track(AdaptiveFrictionCompensation(MODEL, compensate=False), plant_off, 24.0)
    assert err[late2].mean() < 0.3 * err_off[late2].mean()


def test_without_compensation_the_estimate_stays_put() -> None:
    ctrl = AdaptiveFrictionCompensation(MODEL, FrictionCompensationGains(kc_init=1.0), compensate=False)
    o = ctrl.update(0.1, 1.0, 0.0, 0.0, 0.5, 1e-3)
    assert o.compensation[0] == 0.0 and ctrl.kc[0] == 1.0


def test_sign_star_dead_band_and_ratio_at_rest() -> None:
    ctrl = AdaptiveFrictionCompensation(MODEL, FrictionCompensationGains(kc_init=4.0, epsilon=0.01), m=4)
    s = ctrl.sign(np.array([0.5, -0.5, 0.005, 0.0]), np.array([0.0, 0.0, 2.0, -9.0]))
    np.testing.assert_allclose(s, [1.0, -1.0, 0.5, -1.0])


def test_gains_are_validated_with_names() -> None:
    with pytest.raises(ValueError, match="lambda1"):
        FrictionCompensationGains(lambda1=float("nan"))
    with pytest.raises(ValueError, match="kc_init"):
        FrictionCompensationGains(kc_init=2.0, kc_max=1.0)
    with pytest.raises(ValueError, match="inertia"):
        DrivetrainModel(inertia=0.0)
    with pytest.raises(ValueError, match="l_des"):
        AdaptiveFrictionCompensation().update(float("nan"), 0, 0, 0, 0, 1e-3)


def test_friction_length_offset_scales_with_the_cascade_stiffness() -> None:
    d = friction_length_offset(np.array([0.1, -0.2]), 0.02, 40.0, 0.5)
    np.testing.assert_allclose(d, [0.02 * 0.1 / 20.0, -0.02 * 0.2 / 20.0])
    with pytest.raises(ValueError, match="position_gain"):
        friction_length_offset(0.1, 0.02, 0.0, 0.5)


def test_virtual_length_reproduces_the_commanded_tension_in_position_mode() -> None:
    """(3.1): a drive in position mode on an elastic cable tied to the frame carries the
    tension whose stretch the virtual length takes off the geometric length."""
    robot = load_robot("micarosi")
    bench = robot.replace(
        platform={**robot.platform.model_dump(), "fixed": True}, effects={"cable_elasticity": {}}
    )
    f0 = 60.0
    drive = SimulatedDrive(bench, tensions=np.full(bench.m, f0))
    drive.start()
    drive.activate()
    m0 = drive.read()
    ea = bench.cable.axial_stiffness
    f_des = np.linspace(30.0, 130.0, bench.m)
    # encoders were homed under f0: the set-point moves by the change of the offset
    sp = m0.lengths + tension_length_offset(f_des, m0.lengths, ea) - tension_length_offset(f0, m0.lengths, ea)
    ff = drive.plant.hold_torques * f_des / f0
    for _ in range(1500):
        drive.write(Command.uniform(AxisMode.POSITION, sp, ff))
        drive.read()
    f = drive.plant.state.tension
    # steady state of the P-PI cascade: zero, up to the stretch's second-order terms
    np.testing.assert_allclose(f, f_des, rtol=2e-3, atol=0.05)
    with pytest.raises(ValueError, match="tension"):
        tension_length_offset(-2 * ea, 1.0, ea)
