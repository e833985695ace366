"""Rotations and the maps between Euler rates and angular velocities.

Plain functions on arrays (``spatialmath.base`` style).  The orientation of the
platform frame ``K_P`` in the world frame ``K_W`` is given by roll-pitch-yaw angles
``nu = [phi, theta, psi]`` (radians) composed as thesis (2.1):

.. math:: {}^W R_P(\\nu) = R_z(\\psi) R_y(\\theta) R_x(\\phi)

``R_wp`` rotates platform-frame vectors into the world frame.  Every function
accepts a single angle triple ``(3,)`` or a stack ``(N, 3)`` and returns ``(3, 3)``
or ``(N, 3, 3)`` accordingly.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from cdpr.types import FloatArray

__all__ = [
    "rotx",
    "roty",
    "rotz",
    "rpy_to_matrix",
    "matrix_to_rpy",
    "skew",
    "unskew",
    "euler_rates_to_body_rates",
    "euler_rates_to_world_rates",
    "world_rates_to_euler_rates",
    "euler_rates_to_world_rates_dot",
    "world_rates_to_euler_rates_dot",
]


def _as_matrices(M: npt.ArrayLike) -> FloatArray:
    a = np.asarray(M, dtype=float)
    if a.ndim < 2 or a.shape[-2:] != (3, 3):
        raise ValueError(f"expected matrices of shape (..., 3, 3), got {a.shape}")
    return a


def _as_angles(nu: npt.ArrayLike) -> FloatArray:
    a = np.asarray(nu, dtype=float)
    if a.ndim == 0 or a.shape[-1] != 3:
        raise ValueError(f"expected roll-pitch-yaw angles of shape (..., 3), got {a.shape}")
    return a


def rotx(phi: float) -> FloatArray:
    """Rotation about x by ``phi`` radians (3, 3)."""
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def roty(theta: float) -> FloatArray:
    """Rotation about y by ``theta`` radians (3, 3)."""
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rotz(psi: float) -> FloatArray:
    """Rotation about z by ``psi`` radians (3, 3)."""
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_to_matrix(nu: npt.ArrayLike) -> FloatArray:
    """Rotation matrix ``R_wp`` from roll-pitch-yaw angles, thesis (2.1).

    Parameters
    ----------
    nu : (3,) or (N, 3)
        ``[phi, theta, psi]`` in radians.

    Returns
    -------
    (3, 3) or (N, 3, 3)
        ``R_z(psi) R_y(theta) R_x(phi)``.

    Notes
    -----
    The middle factor of (2.1) is printed with ``-s_theta`` in the (1, 3) entry,
    but the expanded product in the same equation (and every reference it cites)
    is the proper rotation ``R_y(theta)`` with ``+s_theta`` there; the expanded
    form is implemented.
    """
    a = _as_angles(nu)
    cf, sf = np.cos(a[..., 0]), np.sin(a[..., 0])
    ct, st = np.cos(a[..., 1]), np.sin(a[..., 1])
    cp, sp = np.cos(a[..., 2]), np.sin(a[..., 2])
    R = np.empty(a.shape[:-1] + (3, 3))
    R[..., 0, 0] = cp * ct
    R[..., 0, 1] = cp * st * sf - sp * cf
    R[..., 0, 2] = cp * st * cf + sp * sf
    R[..., 1, 0] = sp * ct
    R[..., 1, 1] = sp * st * sf + cp * cf
    R[..., 1, 2] = sp * st * cf - cp * sf
    R[..., 2, 0] = -st
    R[..., 2, 1] = ct * sf
    R[..., 2, 2] = ct * cf
    return R


def matrix_to_rpy(R: npt.ArrayLike) -> FloatArray:
    """Roll-pitch-yaw angles of a rotation matrix, the inverse of :func:`rpy_to_matrix`.

    Returns ``theta`` in ``[-pi/2, pi/2]``; at ``|theta| = pi/2`` (gimbal lock) roll is
    set to zero and the whole rotation about z is given to yaw.
    """
    if isinstance(R, np.ndarray) and R.shape == (3, 3):
        return _matrix_to_rpy_one(R)
    M = _as_matrices(R)
    # atan2 rather than arcsin(-R31): accurate to machine precision near +-pi/2
    theta = np.arctan2(-M[..., 2, 0], np.hypot(M[..., 2, 1], M[..., 2, 2]))
    phi = np.arctan2(M[..., 2, 1], M[..., 2, 2])
    psi = np.arctan2(M[..., 1, 0], M[..., 0, 0])
    lock = np.hypot(M[..., 2, 1], M[..., 2, 2]) < 1e-12
    if np.any(lock):
        phi = np.where(lock, 0.0, phi)
        psi = np.where(lock, np.arctan2(-M[..., 0, 1], M[..., 1, 1]), psi)
    return np.stack([phi, theta, psi], axis=-1)


def _matrix_to_rpy_one(R: FloatArray) -> FloatArray:
    """:func:`matrix_to_rpy` of one (3, 3) matrix on scalars: the same ufuncs on the same
    numbers as the array path, so the same values on any CPU, without the array path's
    indexing and stacking (43 -> 12 us here; the plant's :attr:`~cdpr.plant.Plant.state`
    calls this every cycle)."""
    r00, r01, r10, r11 = float(R[0, 0]), float(R[0, 1]), float(R[1, 0]), float(R[1, 1])
    r20, r21, r22 = float(R[2, 0]), float(R[2, 1]), float(R[2, 2])
    h = np.hypot(r21, r22)
    theta = np.arctan2(-r20, h)
    if h < 1e-12:  # gimbal lock, as in the array path
        return np.array([0.0, theta, np.arctan2(-r01, r11)])
    return np.array([np.arctan2(r21, r22), theta, np.arctan2(r10, r00)])


def skew(v: npt.ArrayLike) -> FloatArray:
    """Skew-symmetric cross-product matrix ``S(v)`` with ``S(v) @ u = v x u``, thesis (2.11).

    Accepts ``(3,)`` or ``(N, 3)``.
    """
    a = np.asarray(v, dtype=float)
    if a.ndim == 0 or a.shape[-1] != 3:
        raise ValueError(f"expected vectors of shape (..., 3), got {a.shape}")
    S = np.zeros(a.shape[:-1] + (3, 3))
    S[..., 0, 1] = -a[..., 2]
    S[..., 0, 2] = a[..., 1]
    S[..., 1, 0] = a[..., 2]
    S[..., 1, 2] = -a[..., 0]
    S[..., 2, 0] = -a[..., 1]
    S[..., 2, 1] = a[..., 0]
    return S


def unskew(S: npt.ArrayLike) -> FloatArray:
    """The vector ``v`` of a skew-symmetric matrix ``S(v)``, the inverse of :func:`skew`."""
    M = _as_matrices(S)
    return np.stack([M[..., 2, 1], M[..., 0, 2], M[..., 1, 0]], axis=-1)


def euler_rates_to_body_rates(nu: npt.ArrayLike) -> FloatArray:
    """``E_nu`` with ``{}^P omega = E_nu(nu) @ nu_dot``, thesis (2.8).

    Maps roll-pitch-yaw rates (rad/s) to the angular velocity in the platform frame.
    """
    a = _as_angles(nu)
    cf, sf = np.cos(a[..., 0]), np.sin(a[..., 0])
    ct, st = np.cos(a[..., 1]), np.sin(a[..., 1])
    E = np.zeros(a.shape[:-1] + (3, 3))
    E[..., 0, 0] = 1.0
    E[..., 0, 2] = -st
    E[..., 1, 1] = cf
    E[..., 1, 2] = sf * ct
    E[..., 2, 1] = -sf
    E[..., 2, 2] = cf * ct
    return E


def euler_rates_to_world_rates(nu: npt.ArrayLike) -> FloatArray:
    """``E_w`` with ``omega = E_w(nu) @ nu_dot``, thesis (2.9) (world-frame angular velocity)."""
    a = _as_angles(nu)
    if a.shape == (3,):  # one pose (the 1 kHz path): the same ufuncs on scalars, no fancy indexing
        ct, st = np.cos(a[1]), np.sin(a[1])
        cp, sp = np.cos(a[2]), np.sin(a[2])
        return np.array([[ct * cp, -sp, 0.0], [ct * sp, cp, 0.0], [-st, 0.0, 1.0]])
    ct, st = np.cos(a[..., 1]), np.sin(a[..., 1])
    cp, sp = np.cos(a[..., 2]), np.sin(a[..., 2])
    E = np.zeros(a.shape[:-1] + (3, 3))
    E[..., 0, 0] = ct * cp
    E[..., 0, 1] = -sp
    E[..., 1, 0] = ct * sp
    E[..., 1, 1] = cp
    E[..., 2, 0] = -st
    E[..., 2, 2] = 1.0
    return E


def world_rates_to_euler_rates(nu: npt.ArrayLike) -> FloatArray:
    """``E_w^{-1}`` with ``nu_dot = E_w^{-1}(nu) @ omega``: the block ``nu E_omega`` of thesis (3.20).

    Closed form; singular at ``cos(theta) = 0`` (pitch of +-90 degrees), which the
    thesis excludes (``theta in (-pi/2, pi/2)``, below (3.25)).
    """
    a = _as_angles(nu)
    if a.shape == (3,):  # one pose: as in euler_rates_to_world_rates
        ct, st = np.cos(a[1]), np.sin(a[1])
        cp, sp = np.cos(a[2]), np.sin(a[2])
        return np.array([[cp / ct, sp / ct, 0.0], [-sp, cp, 0.0], [cp * st / ct, sp * st / ct, 1.0]])
    ct, st = np.cos(a[..., 1]), np.sin(a[..., 1])
    cp, sp = np.cos(a[..., 2]), np.sin(a[..., 2])
    Ei = np.zeros(a.shape[:-1] + (3, 3))
    Ei[..., 0, 0] = cp / ct
    Ei[..., 0, 1] = sp / ct
    Ei[..., 1, 0] = -sp
    Ei[..., 1, 1] = cp
    Ei[..., 2, 0] = cp * st / ct
    Ei[..., 2, 1] = sp * st / ct
    Ei[..., 2, 2] = 1.0
    return Ei


def euler_rates_to_world_rates_dot(nu: npt.ArrayLike, nu_dot: npt.ArrayLike) -> FloatArray:
    """Time derivative ``dE_w/dt`` of (2.9) along the Euler rates ``nu_dot`` (rad/s)."""
    a = _as_angles(nu)
    d = _as_angles(nu_dot)
    ct, st = np.cos(a[..., 1]), np.sin(a[..., 1])
    cp, sp = np.cos(a[..., 2]), np.sin(a[..., 2])
    td, pd = d[..., 1], d[..., 2]
    Ed = np.zeros(np.broadcast_shapes(a.shape, d.shape)[:-1] + (3, 3))
    Ed[..., 0, 0] = -st * td * cp - ct * sp * pd
    Ed[..., 0, 1] = -cp * pd
    Ed[..., 1, 0] = -st * td * sp + ct * cp * pd
    Ed[..., 1, 1] = -sp * pd
    Ed[..., 2, 0] = -ct * td
    return Ed


def world_rates_to_euler_rates_dot(nu: npt.ArrayLike, nu_dot: npt.ArrayLike) -> FloatArray:
    """Time derivative of ``E_w^{-1}(nu)``: ``-E_w^{-1} (dE_w/dt) E_w^{-1}``.

    This is the lower-right block of ``A_dot`` in thesis (3.24).
    """
    Ei = world_rates_to_euler_rates(nu)
    Ed = euler_rates_to_world_rates_dot(nu, nu_dot)
    return -Ei @ Ed @ Ei
