"""Tests for cdpr.cables.port_hamiltonian: (3.63)-(3.86), damping injection (3.88)/(3.95), winding."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdpr.cables.fem import FemCable, StepLoad
from cdpr.cables.port_hamiltonian import DampingInjection, PortHamiltonianCable, WindingCable
from cdpr.config import load_robot

CRS = load_robot("crs_cable")
A, B = CRS.a[0].copy(), CRS.b[0].copy()
ZETA = (0.0095, 0.0044, 0.0028)


@pytest.fixture(scope="module")
def cable10() -> tuple[FemCable, np.ndarray]:
    return FemCable.from_config(CRS.cable, A, B, 10, 4500.0)


def controllers(ph: PortHamiltonianCable) -> list[DampingInjection]:
    return [
        DampingInjection.c1(ph, [170.0, 7800.0, 170.0]),
        DampingInjection.c2(ph, 7800.0),
        DampingInjection.c3(ph, np.outer(ph.m, [40.0, 1400.0, 40.0])),
    ]


def perturbed(
    ph: PortHamiltonianCable, x: np.ndarray, seed: int, dx: float = 0.02, dv: float = 0.2
) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xp = x.copy()
    xp[1:-1] += dx * rng.standard_normal((ph.nf, 3))
    v = np.zeros_like(x)
    v[1:-1] = dv * rng.standard_normal((ph.nf, 3))
    return ph.state(xp, v)


def test_ph_model_conserves_energy_without_damping(cable10: tuple[FemCable, np.ndarray]) -> None:
    cable, x = cable10
    ph = PortHamiltonianCable(cable, A, B)
    s0 = perturbed(ph, x, 0)
    tr = ph.simulate(s0, 10.0, 1e-3, record_every=10)
    H_eq = ph.hamiltonian(ph.state(x, np.zeros_like(x)))
    E_exc = tr.H[0] - H_eq
    assert E_exc > 1.0
    assert np.abs(tr.H - tr.H[0]).max() / E_exc <= 1e-6


def test_dH_dt_is_minus_dissipation_plus_supplied_power(cable10: tuple[FemCable, np.ndarray]) -> None:
    cable, x = cable10
    ph = PortHamiltonianCable(cable.with_modal_damping(ZETA, x).with_damping(axial_damping=300.0), A, B)
    rng = np.random.default_rng(5)
    for k, ctrl in enumerate([None, *controllers(ph)]):
        s = perturbed(ph, x, 10 + k, dx=2e-4)  # a millimetre-scale state: tensions stay ~ kN
        f = 50.0 * rng.standard_normal((ph.nf, 3))
        pb = ph.power_balance(s, ctrl, f)
        scale = abs(pb.dH_dt) + pb.dissipation + abs(pb.supply_control) + abs(pb.supply_external)
        assert pb.dissipation > 0
        assert abs(pb.residual) <= 1e-10 * scale
        # and grad H . x_dot by finite differences of H along x_dot
        xd = ph.dynamics(s, ctrl, f)
        eps = 1e-5
        fd = (ph.hamiltonian(s + eps * xd) - ph.hamiltonian(s - eps * xd)) / (2 * eps)
        assert fd == pytest.approx(pb.dH_dt, rel=1e-4, abs=1e-5 * scale)


def test_ph_dynamics_is_the_fem_cable(cable10: tuple[FemCable, np.ndarray]) -> None:
    cable, x = cable10
    c = cable.with_modal_damping(ZETA, x).with_damping(axial_damping=300.0)
    ph = PortHamiltonianCable(c, A, B)
    s = perturbed(ph, x, 2)
    xx, vv = ph.points(s)
    y = np.concatenate([xx[1:-1].ravel(), vv[1:-1].ravel()])
    yd = c.rhs(0.0, y, A, B)
    xd = ph.dynamics(s)
    n3 = 3 * ph.nf
    np.testing.assert_allclose(xd[:n3], yd[:n3])
    np.testing.assert_allclose(xd[n3:], np.repeat(ph.m, 3) * yd[n3:], rtol=1e-10, atol=1e-8)
    R = ph.R(s)
    assert np.all(np.linalg.eigvalsh(0.5 * (R + R.T)) >= -1e-9)
    np.testing.assert_allclose(ph.J, -ph.J.T)


def test_damping_injection_never_increases_the_hamiltonian(cable10: tuple[FemCable, np.ndarray]) -> None:
    cable, x = cable10
    ph = PortHamiltonianCable(cable, A, B)  # no internal damping: all loss is the controller's
    s0 = perturbed(ph, x, 7)
    for ctrl in controllers(ph):
        for k in range(5):
            assert ctrl.injected_power(perturbed(ph, x, 100 + k)) <= 0.0
        tr = ph.simulate(s0, 1.5, 2e-4, controller=ctrl, record_every=5)
        assert np.all(np.diff(tr.H) <= 1e-9 * abs(tr.H[0]))
        assert tr.H[-1] < tr.H[0] - 0.1 * (tr.H[0] - ph.hamiltonian(ph.state(x, np.zeros_like(x))))
        assert np.abs(tr.balance).max() <= 1e-9 * abs(tr.H[0])
        np.testing.assert_allclose(tr.injected[-1], tr.H[0] - tr.H[-1], rtol=1e-8)


def test_the_three_cases_of_3_5_2(cable10: tuple[FemCable, np.ndarray]) -> None:
    cable, x = cable10
    ph = PortHamiltonianCable(cable, A, B)
    c1, c2, c3 = controllers(ph)
    R = cable.frame
    K1, K2 = c1.feedback_matrix(), c2.feedback_matrix()
    # C1 and C2 act on element 2 only (index 1 of all points)
    assert np.abs(K1[2:]).max() == 0 and np.abs(K2[2:]).max() == 0
    np.testing.assert_allclose(K1[1], R.T @ np.diag([170.0, 7800.0, 170.0]) @ R, rtol=1e-8)
    # C2: a scalar input along the cable, (3.94)
    np.testing.assert_allclose(K2[1], 7800.0 * np.outer(R[1], R[1]), rtol=1e-8)
    assert np.linalg.matrix_rank(K2[1], tol=1e-6) == 1
    # observing element n-1 does not reach the scalar actuator
    c2b = DampingInjection.c2(ph, 7800.0, observe_gains=[300.0, 300.0, 5000.0])
    np.testing.assert_allclose(c2b.K, c2.K)
    assert c3.feedback_matrix()[1:-1].any() and c3.G_tilde.shape == (24, 24)
    assert c1.G_tilde.shape == (24, 3) and c2.G_tilde.shape == (24, 3)
    s = perturbed(ph, x, 3)
    np.testing.assert_allclose(c1.node_forces(s), -c1.K @ ph.gradient(s)[1], atol=1e-9)
    with pytest.raises(ValueError, match="gains"):
        DampingInjection.c1(ph, [1.0, 2.0])
    with pytest.raises(ValueError, match="gain must be >= 0"):
        DampingInjection.c2(ph, -1.0)


def test_loads_and_control_reduce_kinetic_energy(cable10: tuple[FemCable, np.ndarray]) -> None:
    cable, x = cable10
    ph = PortHamiltonianCable(cable.with_modal_damping(ZETA, x), A, B)
    s0 = ph.state(x, np.zeros_like(x))
    loads = [StepLoad(4, (0.0, 0.0, -300.0), 0.1, 0.6)]
    ke = {}
    for ctrl in (None, controllers(ph)[0]):
        tr = ph.simulate(s0, 2.0, 2e-4, controller=ctrl, loads=loads, record_every=10)
        assert tr.external_work[-1] > 0
        ke[ctrl is None] = tr.kinetic[tr.t > 1.0].mean()
    assert ke[False] < 0.2 * ke[True]


# --- winding --------------------------------------------------------------------------
def make_hoist(**kw) -> WindingCable:  # noqa: ANN003
    args = dict(
        wound=2, EA=CRS.cable.axial_stiffness, mu=0.8, drum_radius=0.3, drum_inertia=15.5, payload=500.0
    )
    args.update(kw)
    return WindingCable(A, (0.0, 0.0, -1.0), 12, 0.6, **args)  # type: ignore[arg-type]


def test_hoist_starts_in_equilibrium_and_holds() -> None:
    wc = make_hoist()
    assert wc.free_length == pytest.approx(10 * 0.6)
    assert wc.tension_drum == pytest.approx(9.81 * (500.0 + 0.8 * 0.6 * 9.5), rel=1e-9)
    E0 = wc.energy().total
    # the drum holds with r (-dV/dL) = r T (1 + eps/2), the force conjugate to the free length
    assert wc.holding_torque == pytest.approx(wc.r * wc.tension_drum * (1 + wc.tension_drum / (2 * wc.EA)))
    for _ in range(200):
        assert wc.step(1e-4, wc.holding_torque)
    assert abs(wc.energy().total - E0 - wc.motor_work) < 1e-9
    assert abs(wc.theta) < 1e-9 and np.abs(wc.v).max() < 1e-7


def test_winding_freezes_points_and_moves_their_mass_to_the_drum() -> None:
    wc = make_hoist(axial_damping=2000.0)
    m_total = wc.mass.sum()
    J0 = wc.drum_inertia
    w0 = wc.wound
    stroke = 1.5 / wc.r
    t_weight = wc.tension_drum

    def torque(c: WindingCable) -> float:
        s = min(c.t / 1.5, 1.0)
        th = stroke * (1 - math.cos(math.pi * s)) / 2
        om = stroke * math.pi / 3.0 * math.sin(math.pi * s) if s < 1 else 0.0
        Je = c.drum_inertia + c.r**2 * 500.0
        return c.r * t_weight + Je * (900.0 * (th - c.theta) + 60.0 * (om - c.omega))

    tr = wc.simulate(2.0, 1e-4, torque, record_every=20)
    assert tr.wound.max() == tr.wound[-1] > w0 + 1
    k = wc.wound - w0
    # (3.117): every wound point adds r^2 m_j to the drum
    assert wc.drum_inertia == pytest.approx(J0 + wc.r**2 * wc.mass[w0 : wc.wound].sum())
    assert wc.mass.sum() == m_total  # mass is conserved, only moved
    # (3.115): the sign test switches off exactly the wound points, which are frozen
    act = np.diag(wc.activation_matrix())[::3]
    np.testing.assert_array_equal(act, (np.arange(wc.n) >= wc.wound).astype(float))
    assert np.all(wc.v[: wc.wound] == 0.0)
    assert k >= 2
    # the ledger closes: motor work = energy change + losses
    W = np.abs(tr.motor_work).max()
    assert W > 5000.0
    assert np.abs(tr.balance).max() <= 1e-3 * W
    assert np.abs(tr.integrator_residual).max() <= 1e-8 * W
    assert tr.dissipated[-1] > 0 and tr.capture_loss[-1] >= 0


def test_winding_errors() -> None:
    with pytest.raises(ValueError, match="wound must be in"):
        make_hoist(wound=11)
    with pytest.raises(ValueError, match="payload"):
        make_hoist(payload=-1.0)
    with pytest.raises(ValueError, match="h must be > 0"):
        make_hoist().step(0.0, 0.0)
