"""Tests for the plant's finite-element cables (effect ``fem_cable``, cable model ``fem``).

Every cable is a lumped-mass cable (thesis (2.33)--(2.36), :mod:`cdpr.cables.fem`) from its
anchor to its platform point, coupled to the platform and its drum by the implicit midpoint
rule (see :func:`cdpr.plant._advance_fem`).  Checked here: the static sag equilibrium
against the elastic model, the energy books, a transverse eigenfrequency of a cable in the
plant against the taut string and :mod:`cdpr.cables.modal`, closed-loop tracking through
:class:`drivers.simulated.SimulatedDrive` against the elastic model, and the errors of bad
configurations.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from cdpr.cables.fem import cable_frame
from cdpr.cables.modal import modal_analysis
from cdpr.config import RobotConfig, load_robot
from cdpr.plant import Plant, PlantParams
from drivers.base import AxisMode, Command
from drivers.simulated import SimulatedDrive
from scenarios import hold

ELEMENTS = 10
FRICTION = {"viscous": 1e-4, "coulomb": 0.02, "static": 0.03, "stribeck_velocity": 0.5}


@pytest.fixture(scope="module")
def robot() -> RobotConfig:
    return load_robot("micarosi")


def fem(robot: RobotConfig, **extra: Any) -> RobotConfig:
    params = {"elements": ELEMENTS, **extra.pop("fem_cable", {})}
    return robot.replace(effects={"fem_cable": params, **extra})


def sine_torques(plant: Plant, t: float, amp: float = 0.05, freq: float = 1.0) -> np.ndarray:
    m = plant.params.m
    ph = 2 * np.pi * np.arange(m) / m
    return plant.hold_torques * (1.0 + amp * np.sin(2 * np.pi * freq * t + ph))


# ======================================================================================
# (a) statics: the sag equilibrium against the elastic and rigid models
# ======================================================================================
def test_fem_start_is_the_static_sag_equilibrium(robot: RobotConfig) -> None:
    pf = Plant(fem(robot))
    pe = Plant(robot.replace(effects={"cable_elasticity": {}}))
    fc = pf.fem_cables
    assert fc is not None and fc.positions.shape == (8, ELEMENTS, 3)
    mu, g = robot.cable.linear_density, robot.gravity
    # every cable at its own sag equilibrium (the static solver of cdpr.cables.fem)
    for i, c in enumerate(pf._fem.cables if pf._fem else []):
        x = fc.positions[i]
        np.testing.assert_allclose(c.static_equilibrium(x[0], x[-1], x), x, atol=1e-10)
    # the platform is in equilibrium under the sagging cables' end forces and its weight
    # (the cables' platform-end half segments included)
    Rb = fc.positions[:, -1] - pf.pose0[:3]
    F = fc.platform_force.sum(axis=0) + np.array([0.0, 0.0, -pf.params.mass * g])
    M = np.cross(Rb, fc.platform_force).sum(axis=0) + np.cross(pf.params.com, [0.0, 0.0, -pf.params.mass * g])
    assert np.abs(F).max() < 1e-7 and np.abs(M).max() < 1e-7
    # the anchor and platform tensions differ by the weight of the free nodes along the
    # height: T_A - T_B = mu g dz (n-2)/(n-1) (catenary; end half-segments on the supports)
    dz = fc.positions[:, 0, 2] - fc.positions[:, -1, 2]
    dT = fc.anchor_tension - fc.platform_tension
    np.testing.assert_allclose(dT, mu * g * dz * (ELEMENTS - 2) / (ELEMENTS - 1), rtol=2e-3)
    # the platform-end tensions are the elastic model's up to the sag effect (the tilt of the
    # end forces and the cables' weight): below two cable weights, 0.3 % of the tension
    L = pf.state.free_length
    diff = np.abs(fc.platform_tension - pe.tensions0)
    print(f"|T_B(fem) - f(elastic)| max {diff.max():.4f} N; cable weights {mu * g * L}")
    assert np.all(diff <= 2 * mu * g * L)
    assert np.all(diff <= 3e-3 * pe.tensions0)
    np.testing.assert_allclose(pf.state.tension, fc.platform_tension, rtol=1e-12)
    # the free lengths are the elastic model's up to the sag (< 1 um) and the tension change
    np.testing.assert_allclose(pf.state.free_length, pe.state.free_length, atol=3e-6)
    # the drums' holding torques: -rho dV/dL, between the anchor and platform-end tensions
    Q = -fc.length_force
    lo = np.minimum(fc.anchor_tension, fc.platform_tension)
    hi = np.maximum(fc.anchor_tension, fc.platform_tension)
    assert np.all(Q >= lo - 1e-9) and np.all(Q <= hi * (1 + 1e-3))
    np.testing.assert_allclose(pf.hold_torques, pf.params.rho * Q, rtol=1e-12)


def test_fem_holds_its_pose_like_the_elastic_and_rigid_models(robot: RobotConfig) -> None:
    """Position mode through the drive holding the home lengths, the feed-forward of the
    *elastic* model: every cable model settles at the same pose; the tensions agree up to
    the sag effect."""
    f_el = Plant(robot.replace(effects={"cable_elasticity": {}})).tensions0
    out = {}
    for name, eff in (("rigid", {}), ("elastic", {"cable_elasticity": {}}), ("fem", fem(robot).effects)):
        drive = SimulatedDrive(robot.replace(effects=eff))
        drive.start()
        drive.activate()
        l0 = drive.read().lengths.copy()
        ff = drive.plant.params.rho * f_el
        for _ in range(400):
            drive.write(Command.uniform(AxisMode.POSITION, l0, ff))
            drive.read()
        out[name] = drive.plant.state
        drive.stop()
    s_f, s_e, s_r = out["fem"], out["elastic"], out["rigid"]
    print(f"fem - elastic: pose {np.abs(s_f.pose - s_e.pose).max():.2e}, tension "
          f"{np.abs(s_f.tension - s_e.tension).max():.4f} N")  # fmt: skip
    assert np.abs(s_e.pose - s_r.pose).max() < 1e-9
    assert np.abs(s_f.pose - s_e.pose).max() < 1e-6
    assert np.abs(s_f.twist).max() < 1e-4
    mu, g = robot.cable.linear_density, robot.gravity
    assert np.all(np.abs(s_f.tension - s_e.tension) <= 2 * mu * g * s_e.free_length)


# ======================================================================================
# (b) energy books
# ======================================================================================
@pytest.mark.parametrize(
    "extra",
    [
        pytest.param({}, id="free"),
        pytest.param(
            {
                "fem_cable": {"modal_damping": [0.02, 0.02, 0.02]},
                "friction": FRICTION,
                "external_wrench": {
                    "events": [{"start": 0.3, "end": 0.8, "wrench": [2, 0, -3, 0.1, 0, 0.2], "rise": 0.05}]
                },  # fmt: skip
            },
            id="damped+friction+external",
        ),
    ],
)
def test_fem_energy_balance(robot: RobotConfig, extra: dict[str, Any]) -> None:
    """Commanded motion (torques +-5 % about the hold torques): the balance of
    :class:`cdpr.plant.EnergyReport` -- platform, drums and the cables' nodes -- stays
    constant to 1e-9 of the stored energy (measured: ~1e-11)."""
    p = Plant(fem(robot, **extra))
    e0 = p.energy()
    b0 = e0.balance
    dev = 0.0
    for k in range(2000):
        p.step(sine_torques(p, p.t))
        if k % 20 == 0:
            dev = max(dev, abs(p.energy().balance - b0))
    e = p.energy()
    dev = max(dev, abs(e.balance - b0))
    print(f"{extra}: |balance drift| {dev:.2e} J, relative {dev / e0.stored:.2e}; {e}")
    assert e.work_motor != 0.0 and e.kinetic > 1e-3 and e.cable_kinetic > 0.0
    assert abs(e.strain - e0.strain) > 1e-4  # the cables did stretch and relax
    assert np.abs(p.state.pose - p.pose0).max() > 1e-2  # it really moved
    if extra:
        assert e.work_friction > 0.1 and e.work_damping > 0.0 and e.work_external != 0.0
    fc = p.fem_cables
    assert fc is not None and fc.unconverged == (0, 0)
    assert fc.coupling_iterations < 6
    assert dev / e0.stored < 1e-9


# ======================================================================================
# (c) a transverse eigenfrequency of a cable in the plant
# ======================================================================================
def _tapped_cable_frequency(robot: RobotConfig, elements: int) -> tuple[float, float, float]:
    """Tap cable 0 of a plant with ``elements``-point cables out of its plane, hold the
    torques, time the zero crossings of its middle node: ``(measured, taut string, modal)`` Hz."""
    p = Plant(fem(robot, fem_cable={"elements": elements}))
    fc = p.fem_cables
    assert fc is not None and p._fem is not None
    i = 0
    x = fc.positions[i]
    ex = cable_frame(x[0], x[-1])[0][0]  # out-of-plane axis of K_C
    s = np.linspace(0.0, 1.0, elements)[1:-1]
    e0 = p.energy().balance
    p.kick_cable(i, 0.01 * np.sin(np.pi * s)[:, None] * ex)
    assert p.energy().balance == pytest.approx(e0, abs=1e-12)  # the tap is booked as external work
    mid = elements // 2
    n = 600
    d = np.empty(n)
    t = np.empty(n)
    for k in range(n):
        p.step(p.hold_torques)
        cs = p.fem_cables
        assert cs is not None
        d[k] = (cs.positions[i, mid] - x[mid]) @ ex
        t[k] = p.t
    z = np.nonzero(np.diff(np.sign(d)) != 0)[0]
    assert len(z) > 40
    tz = t[z] - d[z] * (t[z + 1] - t[z]) / (d[z + 1] - d[z])
    f_meas = (len(tz) - 1) / 2.0 / (tz[-1] - tz[0])
    c = p._fem.cables[i]
    chord = float(np.linalg.norm(x[-1] - x[0]))
    T = float(np.mean(c.tensions(x)))
    mu_stretched = c.mu * c.rest_length / chord
    f_string = 1.0 / (2.0 * chord) * np.sqrt(T / mu_stretched)
    f_modal = modal_analysis(c, x).fundamental("out-of-plane")
    return f_meas, f_string, f_modal


def test_fem_cable_transverse_frequency_converges_to_the_string(robot: RobotConfig) -> None:
    """The fundamental of a cable in the plant against the taut string ``1/(2l) sqrt(T/mu)``
    and the fixed-end modal analysis of :mod:`cdpr.cables.modal`.  The lumped string with
    ``N = n - 1`` segments is low by ``sin(pi/2N) / (pi/2N)``: measured -0.56 % at 10 points
    (predicted -0.51 %), -0.16 % at 20 (-0.11 %); the modal analysis of the same cable
    agrees within 0.05 % -- about the period error of the implicit midpoint rule,
    ``-(omega dt)^2 / 12 = -0.07 %`` at 45 Hz and dt = 1/3 ms."""
    errors = []
    for elements in (10, 20):
        f_meas, f_string, f_modal = _tapped_cable_frequency(robot, elements)
        N = elements - 1
        lumped = np.sin(np.pi / (2 * N)) / (np.pi / (2 * N))
        err = f_meas / f_string - 1
        print(f"{elements} points: measured {f_meas:.3f} Hz, taut string {f_string:.3f} Hz ({err:+.3%}, "
              f"lumped {lumped - 1:+.3%}), modal {f_modal:.3f} Hz ({f_meas / f_modal - 1:+.3%})")  # fmt: skip
        assert abs(err) < 0.01
        assert abs(f_meas / f_string - lumped) < 1e-3
        assert abs(f_meas / f_modal - 1) < 1e-3
        errors.append(abs(err))
    assert errors[1] < 0.5 * errors[0]


def test_fem_coupled_step_converges_with_the_step_size(robot: RobotConfig) -> None:
    """The coupled implicit midpoint step is convergent of second order: halving the
    internal step shrinks the error (pose and drum angles after 0.3 s of commanded motion,
    against dt = 1/16 ms) by 4 or more (measured ~5.6)."""
    eff = fem(robot, fem_cable={"elements": 6})
    states = {}
    for n in (2, 4, 8, 16):
        p = Plant(eff, dt=1e-3 / n)
        for _ in range(300):
            p.step(sine_torques(p, p.t, freq=2.0))
        states[n] = np.concatenate([p.state.pose, p.state.motor_angle])
    err = [float(np.abs(states[n] - states[16]).max()) for n in (2, 4, 8)]
    print(f"errors at dt = 1/2, 1/4, 1/8 ms: {err}")
    assert err[0] / err[1] > 4.0 and err[1] / err[2] > 4.0
    assert err[2] < 1e-5


# ======================================================================================
# (d) closed loop through the simulated drive
# ======================================================================================
def test_fem_plant_tracks_like_the_elastic_one_in_the_hold_scenario(robot: RobotConfig) -> None:
    """The ``hold`` scenario (joint-space PID, torque mode through SimulatedDrive, a step of
    10 mm per axis and 2 deg of yaw): stable with FEM cables, and the same errors as with
    elastic cables to within 0.1 mm."""
    r_el = hold.run(robot.replace(effects={"cable_elasticity": {}}))
    r_fem = hold.run(fem(robot))
    print("elastic", r_el.metrics)
    print("fem    ", r_fem.metrics)
    assert r_fem.passed and r_el.passed
    assert abs(r_fem.metrics["max_pos_error_m"] - r_el.metrics["max_pos_error_m"]) < 1e-4
    assert abs(r_fem.metrics["max_rot_error_rad"] - r_el.metrics["max_rot_error_rad"]) < 1e-3
    assert abs(r_fem.metrics["settling_time_s"] - r_el.metrics["settling_time_s"]) < 0.1
    assert abs(r_fem.metrics["max_tension_N"] - r_el.metrics["max_tension_N"]) < 1.0


# ======================================================================================
# (e) configuration errors
# ======================================================================================
@pytest.mark.parametrize(
    ("params", "key"),
    [
        ({"elements": 2}, "effects.fem_cable.elements"),
        ({"elements": 1}, "effects.fem_cable.elements"),
        ({"elements": 5.5}, "effects.fem_cable.elements"),
        ({"elements": "ten"}, "effects.fem_cable.elements"),
        ({"elements": True}, "effects.fem_cable.elements"),
        ({"segments": 10}, "effects.fem_cable: unknown keys ['segments']"),
        ({"damping_ratio": -0.1}, "effects.fem_cable.damping_ratio"),
        ({"damping_ratio": "x"}, "effects.fem_cable.damping_ratio"),
        ({"modal_damping": [0.1, 0.2]}, "effects.fem_cable.modal_damping"),
        ({"modal_damping": [0.1, 0.2, 1.5]}, "effects.fem_cable.modal_damping"),
        ({"modal_damping": "abc"}, "effects.fem_cable.modal_damping"),
    ],
)
def test_fem_bad_config_names_the_key(robot: RobotConfig, params: dict[str, Any], key: str) -> None:
    with pytest.raises(ValueError, match=key.replace("[", r"\[").replace("]", r"\]").replace(".", r"\.")):
        PlantParams.from_robot(robot.replace(effects={"fem_cable": params}))


def test_fem_conflicting_effects(robot: RobotConfig) -> None:
    with pytest.raises(
        ValueError, match="effects.fem_cable: cannot be combined with effects.cable_elasticity"
    ):
        PlantParams.from_robot(robot.replace(effects={"fem_cable": {}, "cable_elasticity": {}}))
    with pytest.raises(
        ValueError, match="effects.fem_cable: cannot be combined with effects.pulley_kinematics"
    ):
        PlantParams.from_robot(robot.replace(effects={"fem_cable": {}, "pulley_kinematics": {}}))
    with pytest.raises(ValueError, match="tensions > 0 N"):
        Plant(fem(robot), tensions=np.zeros(robot.m))


def test_fem_defaults(robot: RobotConfig) -> None:
    p = PlantParams.from_robot(robot.replace(effects={"fem_cable": {}}))
    assert p.cable_model == "fem" and p.fem_elements == 10
    assert p.damping_ratio == robot.cable.damping_ratio
    assert Plant(robot).fem_cables is None
    with pytest.raises(ValueError, match="fem_cable"):
        Plant(robot).kick_cable(0, [0.0, 0.0, 0.01])
