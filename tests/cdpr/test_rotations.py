"""Tests for cdpr.rotations: roll-pitch-yaw (2.1), Euler-rate maps (2.8), (2.9) and their inverses."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy.spatial.transform import Rotation

from cdpr.rotations import (
    euler_rates_to_body_rates,
    euler_rates_to_world_rates,
    euler_rates_to_world_rates_dot,
    matrix_to_rpy,
    rotx,
    roty,
    rotz,
    rpy_to_matrix,
    skew,
    unskew,
    world_rates_to_euler_rates,
    world_rates_to_euler_rates_dot,
)

PI = np.pi
SETTINGS = settings(max_examples=100, deadline=None)

angle = st.floats(-PI, PI, allow_nan=False, allow_infinity=False)
pitch_regular = st.floats(-PI / 2 + 1e-3, PI / 2 - 1e-3, allow_nan=False)
pitch_safe = st.floats(-1.5, 1.5, allow_nan=False)
rate = st.floats(-3.0, 3.0, allow_nan=False)
component = st.floats(-10.0, 10.0, allow_nan=False, allow_infinity=False)

angles_any = st.tuples(angle, angle, angle).map(np.array)
angles_regular = st.tuples(angle, pitch_regular, angle).map(np.array)
angles_safe = st.tuples(angle, pitch_safe, angle).map(np.array)
rates = st.tuples(rate, rate, rate).map(np.array)
vectors = st.tuples(component, component, component).map(np.array)


def _wrap(a: np.ndarray) -> np.ndarray:
    """Angles wrapped to (-pi, pi]."""
    return np.angle(np.exp(1j * np.asarray(a)))


def _rdot(nu: np.ndarray, nu_dot: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """dR/dt along nu(t) = nu + t nu_dot, by a central difference."""
    return (rpy_to_matrix(nu + h * nu_dot) - rpy_to_matrix(nu - h * nu_dot)) / (2 * h)


# --- rotation matrices ---------------------------------------------------------------------
@SETTINGS
@given(angles_any)
def test_rpy_to_matrix_is_a_proper_rotation(nu: np.ndarray) -> None:
    R = rpy_to_matrix(nu)
    assert R.shape == (3, 3)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-13)


@SETTINGS
@given(angles_any)
def test_rpy_to_matrix_is_rz_ry_rx(nu: np.ndarray) -> None:
    phi, theta, psi = nu
    R = rpy_to_matrix(nu)
    np.testing.assert_allclose(R, rotz(psi) @ roty(theta) @ rotx(phi), atol=1e-15)
    # independent reference: intrinsic z-y'-x'' Euler angles (yaw, pitch, roll)
    ref = Rotation.from_euler("ZYX", [psi, theta, phi]).as_matrix()
    np.testing.assert_allclose(R, ref, atol=1e-14)


def test_elementary_rotations_turn_axes_the_right_way() -> None:
    q = PI / 2
    ex, ey, ez = np.eye(3)
    np.testing.assert_allclose(rotz(q) @ ex, ey, atol=1e-15)
    np.testing.assert_allclose(rotx(q) @ ey, ez, atol=1e-15)
    np.testing.assert_allclose(roty(q) @ ez, ex, atol=1e-15)
    # (2.1) as expanded: the (1, 3) entry is +c_psi s_theta c_phi + s_psi s_phi
    R = rpy_to_matrix([0.0, 0.3, 0.0])
    assert R[0, 2] == pytest.approx(np.sin(0.3))
    assert R[2, 0] == pytest.approx(-np.sin(0.3))
    # yaw only: a platform x axis turned by psi in the world xy plane
    np.testing.assert_allclose(rpy_to_matrix([0.0, 0.0, 0.4]) @ ex, [np.cos(0.4), np.sin(0.4), 0.0])
    np.testing.assert_array_equal(rpy_to_matrix(np.zeros(3)), np.eye(3))


@settings(max_examples=40, deadline=None)
@given(arrays(np.float64, st.tuples(st.integers(1, 6), st.just(3)), elements=angle))
def test_rotation_functions_are_vectorised(nus: np.ndarray) -> None:
    nu_dots = np.roll(nus, 1, axis=0) * 0.7 + 0.1
    safe = nus.copy()
    safe[:, 1] = np.clip(safe[:, 1], -1.5, 1.5)
    R = rpy_to_matrix(nus)
    assert R.shape == (len(nus), 3, 3)
    for i, nu in enumerate(nus):
        np.testing.assert_array_equal(R[i], rpy_to_matrix(nu))
        np.testing.assert_array_equal(euler_rates_to_world_rates(nus)[i], euler_rates_to_world_rates(nu))
        np.testing.assert_array_equal(euler_rates_to_body_rates(nus)[i], euler_rates_to_body_rates(nu))
        np.testing.assert_array_equal(
            euler_rates_to_world_rates_dot(nus, nu_dots)[i], euler_rates_to_world_rates_dot(nu, nu_dots[i])
        )
        np.testing.assert_array_equal(
            world_rates_to_euler_rates(safe)[i], world_rates_to_euler_rates(safe[i])
        )
        np.testing.assert_allclose(
            world_rates_to_euler_rates_dot(safe, nu_dots)[i],
            world_rates_to_euler_rates_dot(safe[i], nu_dots[i]),
            rtol=1e-15,
            atol=0,
        )
    back = matrix_to_rpy(R)
    assert back.shape == (len(nus), 3)
    for i in range(len(nus)):
        np.testing.assert_array_equal(back[i], matrix_to_rpy(R[i]))
    S = skew(nus)
    assert S.shape == (len(nus), 3, 3)
    np.testing.assert_array_equal(unskew(S), nus)


# --- matrix_to_rpy -------------------------------------------------------------------------
@SETTINGS
@given(angles_regular)
def test_matrix_to_rpy_inverts_rpy_to_matrix(nu: np.ndarray) -> None:
    back = matrix_to_rpy(rpy_to_matrix(nu))
    assert -PI / 2 <= back[1] <= PI / 2
    np.testing.assert_allclose(_wrap(back - nu), 0.0, atol=1e-9)


@SETTINGS
@given(angle, angle, st.sampled_from([1.0, -1.0]), st.sampled_from([0.0, 1e-16, 1e-12, 1e-9, 1e-6, 1e-4]))
def test_matrix_to_rpy_reproduces_the_matrix_near_gimbal_lock(
    phi: float, psi: float, sign: float, gap: float
) -> None:
    nu = np.array([phi, sign * (PI / 2 - gap), psi])
    R = rpy_to_matrix(nu)
    back = matrix_to_rpy(R)
    assert np.all(np.isfinite(back))
    assert abs(back[1]) <= PI / 2
    # theta comes from atan2(-R_31, hypot(R_32, R_33)), accurate to machine precision
    # even where arcsin(-R_31) would resolve pi/2 - gap only to ~sqrt(eps)
    np.testing.assert_allclose(rpy_to_matrix(back), R, atol=1e-14)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_matrix_to_rpy_at_exact_gimbal_lock(sign: float) -> None:
    for phi, psi in [(0.3, -1.1), (-2.0, 2.5), (0.0, 0.0), (1.0, 1.0)]:
        R = rotz(psi) @ roty(sign * PI / 2) @ rotx(phi)
        back = matrix_to_rpy(R)
        assert back[0] == 0.0  # roll set to zero at the lock
        assert back[1] == pytest.approx(sign * PI / 2)
        np.testing.assert_allclose(rpy_to_matrix(back), R, atol=1e-12)
        # only psi - phi (theta = +pi/2) or psi + phi (theta = -pi/2) is determined
        expected = psi - phi if sign > 0 else psi + phi
        assert _wrap(back[2] - expected) == pytest.approx(0.0, abs=1e-12)


def test_matrix_to_rpy_of_one_matrix_equals_the_array_path_to_the_bit() -> None:
    """One (3, 3) matrix takes a scalar fast path; it must give the stack's values exactly,
    at gimbal lock (exact and within 1e-12 of it) and with NaN entries too."""
    rng = np.random.default_rng(7)
    nus = rng.uniform(-PI, PI, (3000, 3))
    nus[:, 1] /= 2.0
    nus[::5, 1] = PI / 2
    nus[1::5, 1] = -PI / 2
    nus[2::5, 1] = PI / 2 - 1e-13
    nus[3::50] *= 1e-9
    R = rpy_to_matrix(nus)
    R[4::100, 1, 0] = np.nan
    R[::300, 2, 1:] = 0.0  # hypot exactly zero: the lock branch
    batch = matrix_to_rpy(R)
    one = np.array([matrix_to_rpy(np.ascontiguousarray(Ri)) for Ri in R])
    np.testing.assert_array_equal(one, batch)
    assert np.isnan(one[4::100, 2]).all() and np.isfinite(one[::5, 1]).all()
    assert (one[::300, 0] == 0.0).all()
    # a transposed (non-contiguous) view and a nested list agree as well
    np.testing.assert_array_equal(matrix_to_rpy(R[7].T.T), batch[7])
    np.testing.assert_array_equal(matrix_to_rpy(R[7].tolist()), batch[7])



def test_euler_rate_maps_of_one_pose_equal_the_array_path_to_the_bit() -> None:
    """``E_w`` and ``E_w^-1`` of one pose take a scalar fast path (the 1 kHz stack); they must
    be the rows of the batch, bit for bit, near the pitch singularity and with NaN too."""
    rng = np.random.default_rng(11)
    nus = rng.uniform(-PI, PI, (2000, 3))
    nus[:, 1] /= 2.0
    nus[::7, 1] = PI / 2 - 1e-9
    nus[3::100, 2] = np.nan
    for fn in (euler_rates_to_world_rates, world_rates_to_euler_rates):
        batch = fn(nus)
        one = np.array([fn(nu) for nu in nus])
        np.testing.assert_array_equal(one, batch)
        np.testing.assert_array_equal(fn(nus[5].tolist()), batch[5])
        assert np.isnan(one[3::100]).any(axis=(1, 2)).all()

# --- skew ----------------------------------------------------------------------------------
@SETTINGS
@given(vectors, vectors)
def test_skew_is_the_cross_product(v: np.ndarray, u: np.ndarray) -> None:
    S = skew(v)
    np.testing.assert_allclose(S @ u, np.cross(v, u), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(S, -S.T)
    np.testing.assert_array_equal(np.diag(S), 0.0)
    np.testing.assert_array_equal(unskew(S), v)


def test_skew_matches_thesis_2_11() -> None:
    S = skew([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(S, [[0.0, -3.0, 2.0], [3.0, 0.0, -1.0], [-2.0, 1.0, 0.0]])


# --- Euler rates and angular velocity ------------------------------------------------------
@SETTINGS
@given(angles_any, rates)
def test_world_rates_2_9_equal_unskew_of_rdot_rt(nu: np.ndarray, nu_dot: np.ndarray) -> None:
    R = rpy_to_matrix(nu)
    W = _rdot(nu, nu_dot) @ R.T  # = S(omega) for the world-frame angular velocity
    np.testing.assert_allclose(W, -W.T, atol=1e-8)
    omega = euler_rates_to_world_rates(nu) @ nu_dot
    np.testing.assert_allclose(omega, unskew(W), atol=1e-8)


@SETTINGS
@given(angles_any, rates)
def test_body_rates_2_8_equal_rt_times_world_rates_2_9(nu: np.ndarray, nu_dot: np.ndarray) -> None:
    R = rpy_to_matrix(nu)
    omega_body = euler_rates_to_body_rates(nu) @ nu_dot
    omega_world = euler_rates_to_world_rates(nu) @ nu_dot
    np.testing.assert_allclose(omega_body, R.T @ omega_world, atol=1e-13)
    np.testing.assert_allclose(
        euler_rates_to_body_rates(nu), R.T @ euler_rates_to_world_rates(nu), atol=1e-14
    )
    # independently: R^T R_dot = S(body omega)
    np.testing.assert_allclose(omega_body, unskew(R.T @ _rdot(nu, nu_dot)), atol=1e-8)


def test_euler_rate_maps_at_zero_orientation_are_identity() -> None:
    np.testing.assert_array_equal(euler_rates_to_world_rates(np.zeros(3)), np.eye(3))
    np.testing.assert_array_equal(euler_rates_to_body_rates(np.zeros(3)), np.eye(3))
    np.testing.assert_array_equal(world_rates_to_euler_rates(np.zeros(3)), np.eye(3))
    # a pure yaw rate is a rotation about world z whatever the attitude
    nu = np.array([0.4, -0.7, 1.2])
    np.testing.assert_allclose(euler_rates_to_world_rates(nu) @ [0.0, 0.0, 1.0], [0.0, 0.0, 1.0])


@SETTINGS
@given(angles_safe)
def test_world_rates_to_euler_rates_is_the_inverse_of_e_w(nu: np.ndarray) -> None:
    E = euler_rates_to_world_rates(nu)
    Ei = world_rates_to_euler_rates(nu)
    np.testing.assert_allclose(Ei @ E, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(E @ Ei, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(Ei, np.linalg.inv(E), atol=1e-10)


def test_e_w_is_singular_at_gimbal_lock() -> None:
    E = euler_rates_to_world_rates([0.2, PI / 2, -0.5])
    assert abs(np.linalg.det(E)) < 1e-15
    # det E_w = cos(theta)
    for theta in (-1.2, 0.0, 0.5, 1.4):
        assert np.linalg.det(euler_rates_to_world_rates([0.3, theta, 0.8])) == pytest.approx(np.cos(theta))


@SETTINGS
@given(angles_any, rates)
def test_e_w_dot_matches_a_finite_difference(nu: np.ndarray, nu_dot: np.ndarray) -> None:
    h = 1e-6
    fd = (euler_rates_to_world_rates(nu + h * nu_dot) - euler_rates_to_world_rates(nu - h * nu_dot)) / (2 * h)
    np.testing.assert_allclose(euler_rates_to_world_rates_dot(nu, nu_dot), fd, atol=1e-8)


@SETTINGS
@given(angles_safe, rates)
def test_e_w_inverse_dot_matches_a_finite_difference(nu: np.ndarray, nu_dot: np.ndarray) -> None:
    h = 1e-7
    fd = (world_rates_to_euler_rates(nu + h * nu_dot) - world_rates_to_euler_rates(nu - h * nu_dot)) / (2 * h)
    # |E_w^{-1}| grows like 1/cos(theta) and its derivative like 1/cos(theta)^2 (<= 200 here)
    scale = 1.0 / np.cos(nu[1]) ** 2
    np.testing.assert_allclose(world_rates_to_euler_rates_dot(nu, nu_dot), fd, atol=1e-6 * scale)


@SETTINGS
@given(angles_safe, rates, rates)
def test_angular_acceleration_chain_rule(nu: np.ndarray, nu_dot: np.ndarray, nu_ddot: np.ndarray) -> None:
    # omega_dot = E_w nu_ddot + E_w_dot nu_dot, and inverting it gives nu_ddot back
    E = euler_rates_to_world_rates(nu)
    omega = E @ nu_dot
    omega_dot = E @ nu_ddot + euler_rates_to_world_rates_dot(nu, nu_dot) @ nu_dot
    back = world_rates_to_euler_rates(nu) @ omega_dot + world_rates_to_euler_rates_dot(nu, nu_dot) @ omega
    scale = 1.0 / np.cos(nu[1]) ** 2
    np.testing.assert_allclose(back, nu_ddot, atol=1e-11 * scale)


# --- bad input -----------------------------------------------------------------------------
@pytest.mark.parametrize(
    "call",
    [
        lambda: rpy_to_matrix(np.zeros(2)),
        lambda: rpy_to_matrix(np.zeros((4, 2))),
        lambda: rpy_to_matrix(np.zeros(6)),
        lambda: euler_rates_to_world_rates(np.zeros(4)),
        lambda: euler_rates_to_body_rates(np.zeros((2, 5))),
        lambda: world_rates_to_euler_rates(np.zeros(2)),
        lambda: euler_rates_to_world_rates_dot(np.zeros(3), np.zeros(2)),
        lambda: euler_rates_to_world_rates_dot(np.zeros(4), np.zeros(3)),
        lambda: world_rates_to_euler_rates_dot(np.zeros(3), np.zeros(4)),
        lambda: skew(np.zeros(4)),
        lambda: skew(np.zeros((3, 2))),
    ],
)
def test_bad_shapes_raise_value_error(call) -> None:  # noqa: ANN001
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 3\)"):
        call()


@pytest.mark.parametrize(
    "call",
    [
        lambda: matrix_to_rpy(np.zeros((2, 2))),
        lambda: matrix_to_rpy(np.zeros((3, 4))),
        lambda: unskew(np.zeros((2, 2))),
        lambda: unskew(np.zeros(3)),
    ],
)
def test_bad_matrix_shapes_raise_value_error(call) -> None:  # noqa: ANN001
    with pytest.raises(ValueError):
        call()
