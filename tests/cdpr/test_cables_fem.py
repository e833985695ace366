"""Tests for cdpr.cables.fem: cable frame (3.68)-(3.70), statics, the energy-consistent step, coupling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cdpr.cables.fem import FemCable, FemStepper, StepLoad, cable_frame
from cdpr.cables.modal import modal_analysis
from cdpr.config import load_robot

CRS = load_robot("crs_cable")
A = CRS.a[0].copy()
B = CRS.b[0].copy()
EA = CRS.cable.axial_stiffness
MU = CRS.cable.linear_density


# --- the cable frame ------------------------------------------------------------------
@pytest.mark.parametrize(
    "b", [[0.0, 0.0, 0.0], [8.0, 3.0, 5.0], [-2.0, -7.0, 1.0], [6.8, -4.0, -1.0], [6.8, 0.0, -5.0]]
)
def test_cable_frame_is_the_rotation_of_3_68_to_3_70(b: list[float]) -> None:
    a = np.array([6.8, 0.0, 2.8])
    bv = np.array(b)
    R, tz, tx = cable_frame(a, bv)
    l = bv - a
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    # y_C along the chord, x_C horizontal, z_C in the vertical plane, upwards
    np.testing.assert_allclose(R @ l, [0.0, np.linalg.norm(l), 0.0], atol=1e-12)
    assert abs(R[0, 2]) < 1e-12
    assert R[2, 2] >= 0.0
    # the product of the printed elementary rotations (3.69) with the returned angles
    cz, sz, cx, sx = math.cos(tz), math.sin(tz), math.cos(tx), math.sin(tx)
    Rz = np.array([[cz, sz, 0], [-sz, cz, 0], [0, 0, 1]])
    Rx = np.array([[1, 0, 0], [0, cx, sx], [0, -sx, cx]])
    np.testing.assert_allclose(R, Rx @ Rz, atol=1e-15)
    # gravity has no out-of-plane component
    assert abs(R[0] @ [0.0, 0.0, -9.81]) < 1e-12


def test_cable_frame_of_a_vertical_chord_and_bad_input() -> None:
    R, tz, _ = cable_frame([0, 0, 3.0], [0, 0, 0.0])
    assert tz == 0.0
    np.testing.assert_allclose(R @ [0, 0, -3.0], [0, 3.0, 0], atol=1e-12)
    with pytest.raises(ValueError, match="distinct"):
        cable_frame([1, 2, 3], [1, 2, 3])
    with pytest.raises(ValueError, match="a must be a finite 3-vector"):
        cable_frame([1, 2], [1, 2, 3])


# --- statics --------------------------------------------------------------------------
@pytest.fixture(scope="module")
def c2() -> tuple[FemCable, np.ndarray]:
    return FemCable.from_config(CRS.cable, A, B, 20, 4500.0)


def test_static_equilibrium_has_the_asked_tension_and_the_parabolic_sag(
    c2: tuple[FemCable, np.ndarray],
) -> None:
    cable, x = c2
    assert cable.tensions(x)[0] == pytest.approx(4500.0, rel=1e-9)
    # mid-span sag perpendicular to the chord: mu g cos(theta) L^2 / (8 T)
    L = float(np.linalg.norm(B - A))
    theta = math.asin(abs(B[2] - A[2]) / L)
    sag_expected = MU * 9.81 * math.cos(theta) * L**2 / (8 * float(cable.tensions(x).mean()))
    z = (x - cable.straight(A, B)) @ cable.frame[2]
    assert -z.min() == pytest.approx(sag_expected, rel=0.01)
    # the supports carry the weight of the free points: F_A + F_B = sum m_j g
    v = np.zeros_like(x)
    fa, fb = cable.end_forces(x, v)
    np.testing.assert_allclose(fa + fb, cable.masses.sum() * cable.gravity, atol=1e-8 * 4500.0)
    # every free point is in equilibrium
    assert np.abs(cable.forces(x, v)[1:-1]).max() < 1e-8 * 4500.0
    # the end force at A pulls along the first segment with the tension
    e0 = (x[1] - x[0]) / np.linalg.norm(x[1] - x[0])
    np.testing.assert_allclose(fa, 4500.0 * e0, rtol=1e-9)


def test_construction_errors_name_the_argument() -> None:
    with pytest.raises(ValueError, match="n_elements"):
        FemCable.between(A, B, 2, EA=EA, mu=MU, rest_length=7.0)
    with pytest.raises(ValueError, match="tension"):
        FemCable.for_tension(A, B, 10, -1.0, EA=EA, mu=MU)
    with pytest.raises(ValueError, match="mu"):
        FemCable.between(A, B, 10, EA=EA, mu=0.0, rest_length=7.0)
    with pytest.raises(ValueError, match="damping"):
        FemCable.between(A, B, 10, EA=EA, mu=MU, rest_length=7.0, damping=(-1.0, 0.0, 0.0))
    cable = FemCable.between(A, B, 10, EA=EA, mu=MU, rest_length=7.0)
    with pytest.raises(ValueError, match=r"x must be a finite \(10, 3\)"):
        cable.tensions(np.zeros((9, 3)))
    with pytest.raises(ValueError, match="h must be > 0"):
        cable.step(cable.straight(A, B), np.zeros((10, 3)), 0.0)
    with pytest.raises(ValueError, match="loads"):
        cable.simulate(
            cable.straight(A, B), np.zeros((10, 3)), 0.01, 1e-3, loads=[StepLoad(0, (0, 0, 1), 0, 1)]
        )


# --- modal convergence to the taut string -------------------------------------------
def _string_error(n: int, T: float, g: float) -> float:
    a, b = np.array([0.0, 0.0, 3.0]), np.array([7.0, 0.0, 3.0])
    cable, x = FemCable.for_tension(a, b, n, T, EA=EA, mu=MU, gravity=(0.0, 0.0, -g))
    modes = modal_analysis(cable, x)
    L = 7.0
    Tm = float(cable.tensions(x).mean())
    string = np.arange(1, 5) / (2 * L) * math.sqrt(Tm / MU)
    errs = [np.abs(modes.family(f, 4) / string - 1).max() for f in ("out-of-plane", "in-plane")]
    return float(max(errs))


def test_fem_eigenfrequencies_converge_to_the_taut_string() -> None:
    # high tension (the cable's 14 kN) and negligible sag
    errs = [_string_error(n, 14000.0, 9.81) for n in (6, 11, 21, 31, 41)]
    assert all(e2 < e1 for e1, e2 in zip(errs, errs[1:], strict=False))
    assert errs[3] < 0.01 and errs[4] < 0.01  # n_e >= 30: within 1 %
    assert errs[0] > 0.05  # a coarse cable is clearly off: the test can fail


def test_fem_without_gravity_is_the_discrete_string_exactly() -> None:
    n, T = 12, 3000.0
    a, b = np.array([0.0, 0.0, 0.0]), np.array([5.0, 1.0, 2.0])
    cable, x = FemCable.for_tension(a, b, n, T, EA=EA, mu=MU, gravity=(0.0, 0.0, 0.0))
    modes = modal_analysis(cable, x)
    N = n - 1
    m = cable.masses[1]
    l = float(np.linalg.norm(x[1] - x[0]))
    k = np.arange(1, N)
    # lumped string: omega_k = 2 sqrt(T/(m l)) sin(k pi / 2N); lateral modes are doubly degenerate
    omega = 2 * np.sqrt(T / (m * l)) * np.sin(k * np.pi / (2 * N))
    np.testing.assert_allclose(modes.family("out-of-plane") * 2 * np.pi, omega, rtol=1e-9)
    np.testing.assert_allclose(modes.family("in-plane") * 2 * np.pi, omega, rtol=1e-9)
    # longitudinal: the tangent stiffness EA/L_s along e
    kax = EA / cable.rest[0]
    np.testing.assert_allclose(
        modes.family("longitudinal") * 2 * np.pi,
        2 * np.sqrt(kax / m) * np.sin(k * np.pi / (2 * N)),
        rtol=1e-9,
    )


def test_all_resonances_rise_with_pretension() -> None:
    freqs = []
    for T in (1500.0, 2600.0, 4500.0, 7700.0, 14000.0):
        cable, x = FemCable.from_config(CRS.cable, A, B, 16, T)
        modes = modal_analysis(cable, x)
        freqs.append(
            np.concatenate([modes.family(f, 4) for f in ("out-of-plane", "in-plane", "longitudinal")])
        )
    assert np.all(np.diff(np.array(freqs), axis=0) > 0)


# --- time integration -----------------------------------------------------------------
def test_undamped_large_motion_conserves_energy(c2: tuple[FemCable, np.ndarray]) -> None:
    cable, x = c2
    modes = modal_analysis(cable, x)
    x0 = x.copy()
    # a 10 cm mix of the first in-plane and out-of-plane modes: geometrically non-linear
    x0[1:-1] += 0.1 * (modes.shapes[0] + modes.shapes[1]) / np.abs(modes.shapes[0]).max()
    v0 = np.zeros_like(x)
    tr = cable.simulate(x0, v0, 10.0, 1e-3, record_every=20)
    assert tr.unconverged == 0
    E_exc = cable.energy(x0, v0).total - cable.energy(x, v0).total
    assert E_exc > 1.0
    H = tr.hamiltonian
    assert np.abs(H - H[0]).max() / E_exc <= 1e-6
    assert tr.kinetic.max() > 0.5 * E_exc  # it did move


def test_discrete_energy_balance_with_damping_loads_and_a_moving_support(
    c2: tuple[FemCable, np.ndarray],
) -> None:
    cable, x = c2
    c = cable.with_modal_damping([0.0095, 0.0044, 0.0028], x).with_damping(axial_damping=300.0)
    loads = [StepLoad(7, (0.0, 80.0, -120.0), 0.05, 0.4)]

    def ends(t: float) -> tuple[np.ndarray, np.ndarray]:
        return A + np.array([0.0, 0.01 * math.sin(5 * t), 0.004 * t]), B

    tr = c.simulate(x, np.zeros_like(x), 1.0, 2e-4, loads=loads, ends=ends, record_every=50)
    scale = tr.dissipated[-1] + abs(tr.external_work).max() + abs(tr.support_work).max()
    assert tr.dissipated[-1] > 0.01 and abs(tr.support_work[-1]) > 0.01
    assert np.abs(tr.balance).max() <= 1e-9 * scale + 1e-10
    assert np.all(np.diff(tr.dissipated) >= 0)


def test_step_with_a_winch_books_the_length_work(c2: tuple[FemCable, np.ndarray]) -> None:
    cable, x = c2
    c = cable.with_damping(axial_damping=200.0)
    xs, vs = x.copy(), np.zeros_like(x)
    H0 = c.energy(xs, vs).total
    Wl = Wd = 0.0
    for k in range(200):  # reel in 0.1 % of the length in 0.2 s
        s0, s1 = 1.0 - 1e-3 * k / 200, 1.0 - 1e-3 * (k + 1) / 200
        res = c.step(xs, vs, 1e-3, rest_scale=(s0, s1))
        assert res.converged
        xs, vs = res.x, res.v
        Wl += res.length_work
        Wd += res.dissipated
        assert res.length_force < 0  # dV/dL = -tension: shortening does work on the cable
    # the lumped masses stay those of the cable; only the strain energy sees the new lengths
    e1 = c.energy(xs, vs)
    H1 = e1.kinetic + e1.gravity + c.with_rest_length(c.rest_length * (1 - 1e-3)).energy(xs, vs).strain
    assert Wl > 1.0  # ~ tension x length paid in
    assert H1 - H0 == pytest.approx(Wl - Wd, abs=1e-9 * Wl)


def test_dg_step_converges_to_scipy_solution_at_second_order() -> None:
    # a soft cable (EA/T = 10) so that an explicit reference integrator is cheap
    a, b = np.array([0.0, 0.0, 1.0]), np.array([2.0, 0.5, 0.0])
    cable, x = FemCable.for_tension(
        a, b, 6, 300.0, EA=3000.0, mu=0.2, damping=(0.5, 0.2, 0.5), axial_damping=20.0
    )
    x0 = x.copy()
    x0[2] += [0.0, 0.05, 0.03]
    v0 = np.zeros_like(x)
    te = np.linspace(0.0, 0.3, 4)
    ref = cable.simulate_ivp(x0, v0, te, method="DOP853", rtol=1e-10, atol=1e-12)
    errs = []
    for h in (1e-4, 5e-5):
        tr = cable.simulate(x0, v0, 0.3, h, record_every=int(round(0.1 / h)))
        errs.append(float(np.abs(tr.x - ref).max()))
    assert 3.5 < errs[0] / errs[1] < 4.5  # the midpoint rule is second order
    assert errs[1] < 5e-6  # m, of a 5 cm motion


def test_stepper_midpoint_coupling_to_a_mass_conserves_energy() -> None:
    """The coupling recipe for the plant: midpoint platform step, fixed point on the end position."""
    mp, h = 50.0, 1e-3
    g = np.array([0.0, 0.0, -9.81])
    a, b = np.array([0.0, 0.0, 3.0]), np.array([0.5, 0.0, 0.0])
    cable, x = FemCable.for_tension(a, b, 10, mp * 9.81, EA=EA, mu=MU)
    st = FemStepper(cable, x, np.zeros_like(x), h)
    pb, vb = x[-1].copy(), np.array([0.1, 0.05, 0.0])
    E0 = None
    worst = 0.0
    for _ in range(1000):
        b1 = pb + h * vb
        for _it in range(30):
            F = st.try_step(b1)[1]
            v1 = vb + h * (F / mp + g)
            b1n = pb + 0.5 * h * (vb + v1)
            done = np.abs(b1n - b1).max() < 1e-13
            b1 = b1n
            if done:
                break
        st.try_step(b1)
        st.commit()
        vb = 2 * (b1 - pb) / h - vb
        pb = b1
        E = cable.energy(st.x, st.v).total + 0.5 * mp * vb @ vb - mp * g @ pb
        E0 = E if E0 is None else E0
        worst = max(worst, abs(E - E0))
    assert worst < 1e-6  # J; the swing carries ~ 10 J
    assert np.linalg.norm(pb - b) > 0.01
