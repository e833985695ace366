"""Tests for cdpr.linearisation and the plant's minimal coordinates it rests on."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from cdpr.config import RobotConfig, load_robot
from cdpr.kinematics import cable_lengths
from cdpr.linearisation import PeriodModel, linearise_period
from cdpr.plant import Plant


@pytest.fixture(scope="module")
def robot() -> RobotConfig:
    """The MiCaRoSi with elastic cables and viscous drivetrain friction: a smooth plant."""
    base = load_robot("micarosi")
    return base.replace(effects={"cable_elasticity": {}, "friction": {"viscous": 2e-5}})


@pytest.fixture(scope="module")
def model(robot: RobotConfig) -> tuple[Plant, PeriodModel]:
    plant = Plant(robot)
    return plant, linearise_period(plant)


def test_displace_then_deviation_returns_the_displacement(robot: RobotConfig) -> None:
    p = Plant(robot, pose=[0.1, -0.05, 0.8, 0.02, -0.03, 0.05])
    rng = np.random.default_rng(3)
    for scale in (1e-6, 1e-3, 0.05):
        d = scale * rng.standard_normal(p.minimal_dimension)
        q = copy.deepcopy(p)
        q.displace(d)
        np.testing.assert_allclose(q.deviation(p), d, rtol=1e-9, atol=1e-15)
        assert abs(np.linalg.norm(q._y[3:7]) - 1.0) < 1e-14  # still a unit quaternion
    # the tensions are re-evaluated where the state was moved to
    q = copy.deepcopy(p)
    e = np.zeros(p.minimal_dimension)
    e[12] = 1e-4  # motor 0 winds in: its cable stretches
    q.displace(e)
    assert q.state.tension[0] > p.state.tension[0] + 0.05
    np.testing.assert_allclose(q.state.tension[1:], p.state.tension[1:], rtol=1e-12)


def test_minimal_coordinates_refuse_bad_input(robot: RobotConfig) -> None:
    p = Plant(robot)
    with pytest.raises(ValueError, match="delta must be a finite"):
        p.displace(np.full(p.minimal_dimension, np.nan))
    with pytest.raises(ValueError, match="delta must be a finite"):
        p.displace(np.zeros(3))
    with pytest.raises(ValueError, match="delta must be a finite"):
        p.displace(np.full(p.minimal_dimension, 1e200))  # finite, but its rotation is not
    with pytest.raises(ValueError, match="wrench must be a finite"):
        p.add_wrench([1.0, 2.0])
    fem = Plant(load_robot("micarosi").replace(effects={"fem_cable": {"elements": 4}}))
    with pytest.raises(ValueError, match="not fem_cable"):
        fem.deviation(fem)
    with pytest.raises(ValueError, match="torque must be a finite"):
        linearise_period(p, torque=np.zeros(3))


def test_added_wrench_acts_like_an_external_wrench_event(robot: RobotConfig) -> None:
    w = [3.0, -2.0, -5.0, 0.1, 0.0, -0.2]
    ev = robot.replace(
        effects={**robot.effects, "external_wrench": {"events": [{"start": 0.0, "end": 10.0, "wrench": w}]}}
    )
    a, b = Plant(ev), Plant(robot)
    b.add_wrench(w)
    for _ in range(30):
        a.step(a.hold_torques)
        b.step(b.hold_torques)
    assert np.abs(a.deviation(b)).max() == 0.0
    assert np.linalg.norm(b.state.pose[:3] - b.pose0[:3]) > 1e-5  # and it did push


def test_tension_rows_are_the_elastic_cable_law(model: tuple[Plant, PeriodModel]) -> None:
    """``f = EA (l - L) / L`` with ``L = L_0 - rho theta``: ``df/dtheta = EA rho l / L^2``."""
    plant, M = model
    p = plant.params
    L = plant.state.free_length
    l = cable_lengths(plant.pose0, plant.robot, "simplified")
    expected = p.EA * p.rho * l / L**2
    np.testing.assert_allclose(np.diag(M.C_tension[:, M.angle_rows]), expected, rtol=1e-6)
    # the cable's own drum only: another motor's angle does not change a tension
    off = M.C_tension[:, M.angle_rows] - np.diag(np.diag(M.C_tension[:, M.angle_rows]))
    assert np.abs(off).max() < 1e-6 * expected.min()


def test_torque_column_starts_the_drum_as_its_inertia_says(model: tuple[Plant, PeriodModel]) -> None:
    """Over one 1 ms period the cable has barely reacted (the drum-on-cable mode has a
    period of ~17 ms), so a torque step accelerates its drum by about ``T / i_M``."""
    plant, M = model
    m = M.m
    speed = M.B[12 + m : 12 + 2 * m]
    free = M.period / plant.params.inertia_motor
    np.testing.assert_allclose(np.diag(speed), free, rtol=0.05)
    assert np.all(np.diag(speed) < free)  # the stretching cable already pulls back
    assert np.abs(speed - np.diag(np.diag(speed))).max() < 0.01 * free.min()


def test_period_model_predicts_the_plant_over_many_periods(model: tuple[Plant, PeriodModel]) -> None:
    """The linear model, iterated, against the plant itself under small torque changes and
    an external wrench: the same response to 0.1 % over 30 periods."""
    plant, M = model
    assert np.abs(M.drift).max() < 1e-10  # the start is an equilibrium under the hold torques
    rng = np.random.default_rng(7)
    dtau = 2e-3 * rng.standard_normal((30, M.m))
    w = np.array([0.5, -0.3, 0.4, 0.02, -0.01, 0.01])
    p = copy.deepcopy(plant)
    p.add_wrench(w)
    calm = copy.deepcopy(plant)
    x = np.zeros(M.n)
    worst = 0.0
    for k in range(30):
        p.step(M.torque + dtau[k])
        calm.step(M.torque)
        x = M.predict(x, dtau[k], w)
        true = p.deviation(calm)
        worst = max(worst, float(np.abs(true - x).max() / np.abs(true).max()))
    assert worst < 1e-3
    assert np.abs(x[M.angle_rows]).max() > 1e-5  # the drums did turn (not a vacuous match)


def test_dropping_the_dry_friction_makes_a_drum_at_rest_answer_a_small_torque(robot: RobotConfig) -> None:
    """Under Coulomb friction and stiction (0.01 / 0.013 N m) a drum at rest does not answer a
    torque change below them, so the linearised map has no column for it; with the dry
    friction dropped (what :mod:`controllers.transient_plan` linearises) it does, and the
    map equals that of a plant built with the viscous friction alone."""
    dry = robot.replace(
        effects={**robot.effects, "friction": {"viscous": 2e-5, "coulomb": 0.01, "static": 0.013}}
    )
    held = Plant(dry)
    lin_dry = linearise_period(held)
    smooth = copy.deepcopy(held)
    smooth.drop_dry_friction()
    lin_smooth = linearise_period(smooth)
    rows = lin_dry.angle_rows.start + lin_dry.m  # the motor speeds
    assert (
        np.abs(lin_dry.B[rows : rows + lin_dry.m]).max()
        < 1e-3 * np.abs(lin_smooth.B[rows : rows + lin_dry.m]).max()
    )
    reference = linearise_period(Plant(robot))
    np.testing.assert_allclose(lin_smooth.B, reference.B, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(lin_smooth.A, reference.A, rtol=1e-6, atol=1e-9)
