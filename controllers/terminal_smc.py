"""Adaptive nonsingular terminal sliding-mode control (TSMC), the thesis's Table 3.3 baseline.

The baseline the thesis compares its super-twisting controller with (Table 3.3, its [31]):
El-Ghazaly, Gouttefarde & Creuze, "Adaptive terminal sliding mode control of a
redundantly-actuated cable-driven parallel manipulator: CoGiRo", CableCon 2014.  Its
ingredients are a nonsingular terminal sliding surface in ``e`` and ``e_dot``
(Feng, Yu & Man, "Non-singular terminal sliding mode control of rigid manipulators",
Automatica 38(12), 2002), the reaching law ``K1 s + K2 |s|^rho sign(s)`` and the on-line
adaptation of the ten inertial parameters of the platform.  The paper itself was not at
hand; the law below is derived here from those ingredients and stated exactly.

Dynamic parameters and regressor
--------------------------------
The platform model of :mod:`cdpr.dynamics` (``M xdd + C xdot - g_w = w``, world frame
``K_W``, moments about the platform frame origin) is linear in

.. math:: \\pi = [m,\\ m c_x,\\ m c_y,\\ m c_z,\\ I_{xx},\\ I_{xy},\\ I_{xz},\\ I_{yy},
          \\ I_{yz},\\ I_{zz}]

with ``c`` the centre of mass in the platform frame ``K_P`` (m) and ``I_O`` the inertia
tensor **about the platform frame origin, in** ``K_P`` (kg m^2),
``I_O = I_c + m (|c|^2 I_3 - c c^T)`` (parallel-axis theorem; ``I_c`` about the CoM).  With
``R = R_wp(nu)``, ``p = m c``, ``omega_b = R^T omega``, ``alpha_b = R^T omega_dot`` and
``a_g = r_ddot + [0, 0, g]``, the regressor :func:`regressor` is

.. math::

    Y \\pi = \\begin{bmatrix} m\\, a_g + (S(\\dot\\omega) + S(\\omega)^2) R p \\\\
              -S(a_g) R p + R\\,(I_O \\alpha_b + \\omega_b \\times I_O \\omega_b)
              \\end{bmatrix}
           = M \\ddot x + C \\dot x - g_w ,

i.e. exactly :func:`cdpr.dynamics.inverse_dynamics`.

Control law (sign convention ``e = z1 - z1_d``, as Feng et al. 2002)
----------------------------------------------------------------------
Per task coordinate ``i`` (``z1 = [r, nu]``, ``z2 = [r_dot, nu_dot]``, Euler rates, the
regular form of thesis (3.20)):

* ``e = z1 - z1_d`` (actual minus desired, angle part wrapped to ``(-pi, pi]``),
  ``e_dot = z2 - z2_d``.  **Note**: the opposite sign of :mod:`controllers.smc`
  (``z1_d - z1``); a positive ``e`` / ``s`` means the platform is *ahead of* (above,
  beyond) the reference, and the reaching term then pushes it back (negative wrench).
* nonsingular terminal surface (Feng et al. 2002, with ``gamma = p/q``):
  ``s = e + (1/beta) |e_dot|^gamma sign(e_dot)``, ``1 < gamma < 2``, ``beta > 0``.
* equivalent-control acceleration (Feng et al.'s nonsingular law: only the positive
  power ``2 - gamma`` of ``|e_dot|`` appears, so there is no singularity at
  ``e_dot = 0``; the inverse ``|e_dot|^(1-gamma)`` is never formed):

  .. math:: v = \\dot z_{2,d} - \\frac{\\beta}{\\gamma} |\\dot e|^{2-\\gamma}
            \\mathrm{sign}(\\dot e), \\qquad a = A^{-1}(v - \\dot A \\dot x)

  with ``A = blkdiag(I_3, E_w^{-1})``, ``A^{-1} = blkdiag(I_3, E_w)``
  (:func:`cdpr.dynamics.regular_form_A`, :func:`~cdpr.dynamics.regular_form_A_dot`);
* wrench, the certainty-equivalence inverse dynamics plus the reaching law as a
  generalised force on ``z1`` mapped to the wrench by ``A^T`` (power duality:
  ``f^T z2 = (A^T f)^T xdot``):

  .. math:: u = Y(\\nu, \\dot x, a)\\, \\hat\\pi - A^T \\big(K_1 s + K_2 |s|^{\\rho}
            \\mathrm{sign}(s)\\big) = \\hat M a + \\hat C \\dot x - \\hat g_w - A^T R(s).

  ``K1``, ``K2`` are therefore in wrench units (N/m, N/m^rho for the translations,
  N m/rad, N m/rad^rho for the angles), which is what the magnitudes of Table 3.3
  (3000 vs 150 on a 50 kg, 50 kg m^2 platform) indicate.

On the model with ``pi_hat = pi``, ``e_ddot = -(beta/gamma)|e_dot|^(2-gamma) sign(e_dot)
- N R(s)`` with ``N = A M^{-1} A^T`` (symmetric positive definite), and

.. math:: \\dot s = \\dot e + D \\ddot e = -D N \\big(K_1 s + K_2 |s|^{\\rho}
          \\mathrm{sign}(s)\\big), \\qquad D = \\frac{\\gamma}{\\beta}
          \\mathrm{diag}(|\\dot e|^{\\gamma-1}) \\ge 0 ,

i.e. the reaching law with ``K1' = D N K1``, ``K2' = D N K2``.  When ``N`` is diagonal
(CoM at the origin and diagonal inertia at ``nu = 0``, the Table 3.2 platform; then
``N = diag(1/m, 1/m, 1/m, 1/I_xx, ...)``) every axis obeys
``s_dot_i = -D_i N_i (K1_i s_i + K2_i |s_i|^rho sign(s_i))``; ``V = 1/2 s^T s`` is
non-increasing; where ``e_dot_i = 0`` but ``s_i != 0`` the acceleration ``-N_i R(s_i)``
is non-zero and moves the state off that set (the argument of Feng et al.), so ``s``
reaches 0 in finite time and then ``e_dot = -(beta |e|)^(1/gamma) sign(e)`` takes ``e``
to 0 in finite time.  Discrete-time limit: the ``K1 s`` term contains
``K1 |e_dot|^gamma / beta``, whose slope ``N K1 (gamma/beta) |e_dot|^(gamma-1)`` must stay
below ``2 / dt``; with Table 3.3 on the 40--50 kg platform at 1 kHz that holds up to
``|e_dot| ~ 100 m/s``, far beyond any reachable velocity.  (With ``K1``, ``K2`` read as
accelerations instead, a 1 cm error would command 300 m/s^2 and the 1 kHz loop diverges.)

Adaptation law
--------------
With ``pi_tilde = pi_hat - pi`` the closed loop is
``M (xdd - a) = Y(nu, xdot, a) pi_tilde - A^T R(s)``.  Two gradient laws
``pi_hat_dot = -Gamma Y^T s_w``, ``Gamma = diag(Lambda_TSMC)``, are implemented:

* ``adaptation_law="surface"`` (default): ``s_w = A^T s``, the surface mapped to twist
  space by the same duality as the reaching wrench (the Slotine--Li form
  ``pi_hat_dot = -Gamma Y^T s`` of adaptive sliding control, with the terminal surface in
  place of the linear one).  It is a certainty-equivalence law without a Lyapunov
  proof for the terminal surface.
* ``adaptation_law="lyapunov"``: ``s_w = M_hat^{-1} A^T D s``.  With
  ``V = 1/2 s^T s + 1/2 pi_tilde^T Gamma^{-1} pi_tilde`` it gives
  ``V_dot = -s^T D N R(s)`` when ``M_hat = M`` (certainty equivalence in ``M^{-1}``, as in
  Craig, Hsu & Sastry, IJRR 6(2), 1987).  Because ``D -> 0`` with ``e_dot``, it stops
  adapting exactly where a parameter error leaves a constant offset (``e_dot = 0``,
  ``s = e != 0``): measured on the Table 3.2 platform it moves the mass by 0.01 kg in
  10 s, while the surface law moves it from 50 to about 43 kg.

Discretisation (explicit, at the sample time): the wrench at cycle ``k`` uses
``pi_hat_k``; then ``pi_hat_{k+1} = P(pi_hat_k - dt Gamma Y^T s_w)``, where the optional
projection ``P`` keeps the body physically consistent: ``m >= mass_min`` and the
inertia about the CoM, ``I_c = I_O - S(p) S(p)^T / m`` (``p = m c``), with eigenvalues
``>= inertia_min`` (eigenvalue clipping; the first moments ``p`` are kept).  This keeps
``M_hat`` positive definite.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import numpy.typing as npt

from cdpr.arguments import check_vector
from cdpr.dynamics import PlatformLike, PlatformParams, regular_form_A_dot
from cdpr.rotations import euler_rates_to_world_rates, rpy_to_matrix, world_rates_to_euler_rates
from cdpr.types import FloatArray, Wrench
from controllers.handover import HandoverLock

__all__ = [
    "N_PARAMS",
    "PARAM_NAMES",
    "RigidBody",
    "regressor",
    "params_from_platform",
    "platform_from_params",
    "TSMCGains",
    "TSMCOutput",
    "AdaptiveTerminalSMC",
]

#: Number of inertial parameters.
N_PARAMS = 10
#: Order of the parameter vector ``pi`` (inertia about the platform origin, in ``K_P``).
PARAM_NAMES = ("m", "m*c_x", "m*c_y", "m*c_z", "I_xx", "I_xy", "I_xz", "I_yy", "I_yz", "I_zz")

# Table 3.3 Lambda_TSMC = [1000 * 1(6), 500 * 1(4)]: read as 1000 on the six inertia entries
# and 500 on the four mass / first-moment entries (the natural 6 + 4 split of the ten
# parameters); in the order of ``pi`` above that is [500] * 4 + [1000] * 6.
_DEFAULT_ADAPTATION = (500.0,) * 4 + (1000.0,) * 6


# --- small helpers -------------------------------------------------------------------------
def _skew(v: FloatArray) -> FloatArray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _lin(v: FloatArray) -> FloatArray:
    """``L(v)`` (3, 6) with ``L(v) @ [Ixx, Ixy, Ixz, Iyy, Iyz, Izz] = I @ v``."""
    return np.array(
        [
            [v[0], v[1], v[2], 0.0, 0.0, 0.0],
            [0.0, v[0], 0.0, v[1], v[2], 0.0],
            [0.0, 0.0, v[0], 0.0, v[1], v[2]],
        ]
    )


def _inertia_from_vec(i6: FloatArray) -> FloatArray:
    xx, xy, xz, yy, yz, zz = i6
    return np.array([[xx, xy, xz], [xy, yy, yz], [xz, yz, zz]])


def _vec_from_inertia(I: FloatArray) -> FloatArray:
    return np.array([I[0, 0], I[0, 1], I[0, 2], I[1, 1], I[1, 2], I[2, 2]])


def _array(name: str, value: Any, n: int) -> FloatArray:
    return check_vector(name, value, n)


def _vec(name: str, value: Any, n: int, *, allow_zero: bool = False) -> FloatArray:
    """A read-only (n,) float array from a scalar or length-n input, checked > 0 (or >= 0)."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: must be a number or a sequence of {n} numbers, got {value!r}") from exc
    if a.ndim == 0:
        a = np.full(n, float(a))
    if a.shape != (n,):
        raise ValueError(f"{name}: expected a scalar or shape ({n},), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be finite, got {a.tolist()}")
    if allow_zero and np.any(a < 0):
        raise ValueError(f"{name}: must be >= 0, got {a.tolist()}")
    if not allow_zero and np.any(a <= 0):
        raise ValueError(f"{name}: must be > 0, got {a.tolist()}")
    a = a.copy()
    a.setflags(write=False)
    return a


def _scalar(
    name: str, value: Any, lo: float, hi: float, *, lo_open: bool = True, hi_open: bool = True
) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: must be a real number, got {value!r}") from exc
    ok = math.isfinite(v) and (v > lo if lo_open else v >= lo) and (v < hi if hi_open else v <= hi)
    if not ok:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ValueError(f"{name}: must be in {lb}{lo}, {hi}{rb}, got {v}")
    return v


# --- parameters <-> platform ---------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class RigidBody:
    """A platform description built from ``pi`` (satisfies :class:`cdpr.dynamics.PlatformLike`).

    Attributes
    ----------
    mass : float
        kg.
    inertia_matrix : (3, 3)
        Inertia about the centre of mass in ``K_P``, kg m^2.
    com_vector : (3,)
        Centre of mass in ``K_P``, m.
    """

    mass: float
    inertia_matrix: FloatArray
    com_vector: FloatArray


def params_from_platform(platform: PlatformLike) -> FloatArray:
    """The inertial parameters ``pi`` (10,) of a platform (order :data:`PARAM_NAMES`).

    ``pi = [m, m c, I_O]`` with ``I_O = I_c + m (|c|^2 I_3 - c c^T)`` the inertia about the
    platform frame origin in ``K_P`` (``I_c``, ``c`` from ``platform.inertia_matrix``,
    ``platform.com_vector``).
    """
    m = float(platform.mass)
    c = np.asarray(platform.com_vector, dtype=float).reshape(3)
    I_c = np.asarray(platform.inertia_matrix, dtype=float).reshape(3, 3)
    I_o = I_c + m * (float(c @ c) * np.eye(3) - np.outer(c, c))
    return np.concatenate(([m], m * c, _vec_from_inertia(I_o)))


def platform_from_params(params: npt.ArrayLike) -> RigidBody:
    """The inverse of :func:`params_from_platform`: a :class:`RigidBody` from ``pi``.

    Raises
    ------
    ValueError
        ``params`` not a finite (10,) array, or mass ``<= 0``.
    """
    p = _array("params", params, N_PARAMS)
    m = float(p[0])
    if m <= 0:
        raise ValueError(f"params: mass params[0] must be > 0, got {m}")
    c = p[1:4] / m
    I_c = _inertia_from_vec(p[4:10]) - m * (float(c @ c) * np.eye(3) - np.outer(c, c))
    return RigidBody(mass=m, inertia_matrix=I_c, com_vector=c)


def regressor(nu: npt.ArrayLike, twist: npt.ArrayLike, twist_dot: npt.ArrayLike, g: float) -> FloatArray:
    """Regressor ``Y`` (6, 10) with ``Y @ pi = M xdd + C xdot - g_w`` (world frame).

    Parameters
    ----------
    nu : (3,)
        Roll-pitch-yaw angles in rad.
    twist : (6,)
        ``[r_dot (m/s), omega (rad/s)]`` in ``K_W``.
    twist_dot : (6,)
        ``[r_ddot (m/s^2), omega_dot (rad/s^2)]`` in ``K_W``.
    g : float
        Gravitational acceleration (m/s^2) along ``-z`` of ``K_W``.

    Returns
    -------
    (6, 10)
        Rows ``[force (N), moment about the origin (N m)]`` in ``K_W``, columns in the
        order of :data:`PARAM_NAMES`; ``Y @ params_from_platform(p)`` equals
        :func:`cdpr.dynamics.inverse_dynamics` for platform ``p``.
    """
    R = rpy_to_matrix(np.asarray(nu, dtype=float))
    xd = np.asarray(twist, dtype=float)
    xdd = np.asarray(twist_dot, dtype=float)
    omega, alpha = xd[3:6], xdd[3:6]
    a_g = xdd[:3].copy()
    a_g[2] += float(g)
    Sw = _skew(omega)
    w_b = R.T @ omega
    al_b = R.T @ alpha
    Y = np.zeros((6, N_PARAMS))
    Y[:3, 0] = a_g
    Y[:3, 1:4] = (_skew(alpha) + Sw @ Sw) @ R
    Y[3:, 1:4] = -_skew(a_g) @ R
    Y[3:, 4:10] = R @ (_lin(al_b) + _skew(w_b) @ _lin(w_b))
    return Y


def _mass_matrix_from_params(R: FloatArray, p: FloatArray) -> FloatArray:
    """``M(pi)`` (6, 6) at rotation ``R`` (the same ``M`` as :func:`cdpr.dynamics.mass_matrix`)."""
    m = p[0]
    S = _skew(R @ p[1:4])  # S(m c_w)
    M = np.empty((6, 6))
    M[:3, :3] = m * np.eye(3)
    M[:3, 3:] = S.T
    M[3:, :3] = S
    M[3:, 3:] = R @ _inertia_from_vec(p[4:10]) @ R.T
    return M


def _project(p: FloatArray, mass_min: float, inertia_min: float) -> FloatArray:
    """Clip ``pi`` to a physically consistent body: ``m >= mass_min``, ``eig(I_c) >= inertia_min``.

    The first moments ``m c`` are kept; ``I_c = I_O - S(mc) S(mc)^T / m``.
    """
    out = p.copy()
    m = max(float(p[0]), mass_min)
    mc = p[1:4]
    shift = (float(mc @ mc) * np.eye(3) - np.outer(mc, mc)) / m
    I_c = _inertia_from_vec(p[4:10]) - shift
    w, V = np.linalg.eigh(I_c)
    if w[0] < inertia_min:
        I_c = (V * np.maximum(w, inertia_min)) @ V.T
    out[0] = m
    out[4:10] = _vec_from_inertia(I_c + shift)
    return out


# --- gains ---------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class TSMCGains:
    """Parameters of :class:`AdaptiveTerminalSMC`, defaults from thesis Table 3.3.

    Vector fields accept a scalar (broadcast).  Every field is validated at construction
    and a bad one raises :class:`ValueError` naming it.

    Attributes
    ----------
    k1 : (6,)
        Linear reaching gain ``K1`` per task axis ``[x, y, z, roll, pitch, yaw]``, > 0,
        in N/m (translations) and N m/rad (angles; a generalised force on the Euler
        angles, mapped to the wrench by ``A^T``).
        Table 3.3: ``[3000, 2500, 3000, 150, 300, 500]``.
    k2 : (6,)
        Power reaching gain ``K2``, >= 0, in N/m^rho (N m/rad^rho).
        Table 3.3: ``[1220, 700, 1000, 150, 300, 500]``.
    beta : (6,)
        Surface weight ``beta`` of ``s = e + (1/beta)|e_dot|^gamma sign(e_dot)``, > 0.
        Table 3.3: 1.
    gamma : float
        Surface exponent, ``1 < gamma < 2`` (Feng et al. 2002). Table 3.3: 1.5.
    rho : float
        Reaching exponent, ``0 < rho < 1``. Table 3.3: 0.33.
    adaptation : (10,)
        ``Gamma = diag(adaptation)`` of the parameter adaptation, >= 0 (0 freezes that
        parameter), order :data:`PARAM_NAMES`.  Table 3.3 ``Lambda_TSMC =
        [1000 * 1(6), 500 * 1(4)]``, read as 1000 on the six inertia entries and 500 on
        ``m`` and ``m c`` (the table does not give the order), i.e.
        ``[500] * 4 + [1000] * 6``.
    adaptation_law : str
        ``"surface"`` (default, ``s_w = A^T s``) or ``"lyapunov"``
        (``s_w = M_hat^{-1} A^T D s``); see the module docstring.
    projection : bool
        Keep ``m >= mass_min`` and the CoM inertia's eigenvalues ``>= inertia_min``
        after each adaptation step (default True).
    mass_min : float
        Lower bound of the mass estimate in kg (> 0); **chosen** 1 kg.
    inertia_min : float
        Lower bound of the eigenvalues of the estimated inertia about the CoM in kg m^2
        (> 0); **chosen** 0.01 kg m^2.
    """

    k1: FloatArray = field(default_factory=lambda: np.array([3000.0, 2500.0, 3000.0, 150.0, 300.0, 500.0]))
    k2: FloatArray = field(default_factory=lambda: np.array([1220.0, 700.0, 1000.0, 150.0, 300.0, 500.0]))
    beta: FloatArray = field(default_factory=lambda: np.ones(6))
    gamma: float = 1.5
    rho: float = 0.33
    adaptation: FloatArray = field(default_factory=lambda: np.array(_DEFAULT_ADAPTATION))
    adaptation_law: str = "surface"
    projection: bool = True
    mass_min: float = 1.0
    inertia_min: float = 0.01

    def __post_init__(self) -> None:
        object.__setattr__(self, "k1", _vec("k1", self.k1, 6))
        object.__setattr__(self, "k2", _vec("k2", self.k2, 6, allow_zero=True))
        object.__setattr__(self, "beta", _vec("beta", self.beta, 6))
        object.__setattr__(self, "gamma", _scalar("gamma", self.gamma, 1.0, 2.0))
        object.__setattr__(self, "rho", _scalar("rho", self.rho, 0.0, 1.0))
        object.__setattr__(self, "adaptation", _vec("adaptation", self.adaptation, N_PARAMS, allow_zero=True))
        if self.adaptation_law not in ("surface", "lyapunov"):
            raise ValueError(f"adaptation_law: must be 'surface' or 'lyapunov', got {self.adaptation_law!r}")
        if not isinstance(self.projection, bool | np.bool_):
            raise ValueError(f"projection: must be a bool, got {self.projection!r}")
        object.__setattr__(self, "projection", bool(self.projection))
        object.__setattr__(self, "mass_min", _scalar("mass_min", self.mass_min, 0.0, math.inf))
        object.__setattr__(self, "inertia_min", _scalar("inertia_min", self.inertia_min, 0.0, math.inf))

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(np.array_equal(getattr(self, f.name), getattr(other, f.name)) for f in fields(self))

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True)
class TSMCOutput:
    """One controller cycle.

    Attributes
    ----------
    wrench : (6,)
        Commanded cable wrench ``u = Y(nu, xdot, a) pi_hat - A^T R(s)``: force (N) and moment about
        the platform origin (N m) in ``K_W``.
    s : (6,)
        Terminal sliding variable ``e + (1/beta)|e_dot|^gamma sign(e_dot)`` (m, rad),
        ``e = z1 - z1_d``.
    params : (10,)
        The parameter estimate ``pi_hat_k`` used for this wrench (order
        :data:`PARAM_NAMES`); the estimate for the next cycle is
        :attr:`AdaptiveTerminalSMC.params`.
    """

    wrench: Wrench
    s: FloatArray
    params: FloatArray


def _wrap(a: FloatArray) -> FloatArray:
    out: FloatArray = (a + np.pi) % (2.0 * np.pi) - np.pi
    return out


def _resolve_params(platform: PlatformLike | PlatformParams, g: float | None) -> PlatformParams:
    if isinstance(platform, PlatformParams):
        p = platform if g is None else PlatformParams(platform=platform.platform, g=float(g))
    elif all(hasattr(platform, k) for k in ("mass", "inertia_matrix", "com_vector")):
        p = PlatformParams(platform=platform, g=9.81 if g is None else float(g))
    else:
        raise ValueError(
            "platform: expected PlatformParams or a platform with .mass, .inertia_matrix, "
            f".com_vector, got {type(platform).__name__}"
        )
    if not math.isfinite(p.g):
        raise ValueError(f"g: must be finite, got {p.g}")
    mass = float(p.platform.mass)
    if not (math.isfinite(mass) and mass > 0):
        raise ValueError(f"platform.mass: must be finite and > 0, got {mass}")
    return p


# --- controller ----------------------------------------------------------------------------
class AdaptiveTerminalSMC(HandoverLock):
    """Adaptive nonsingular terminal sliding-mode controller (Table 3.3 baseline).

    The exact law is in the module docstring.  Per cycle (state ``xbar``, period ``dt``):

    1. ``e = z1 - z1_d`` (angles wrapped), ``e_dot = z2 - z2_d``, ``z2 = [r_dot, E_w^{-1} omega]``;
    2. ``s = e + (1/beta)|e_dot|^gamma sign(e_dot)``;
    3. ``v = z2d_dot - (beta/gamma)|e_dot|^(2-gamma) sign(e_dot)``, ``a = A^{-1}(v - A_dot xdot)``;
    4. ``Y = regressor(nu, xdot, a, g)``, ``u = Y pi_hat_k - A^T (K1 s + K2 |s|^rho sign(s))``;
    5. ``s_w = A^T s`` (``"surface"``) or ``M(pi_hat_k)^{-1} A^T D s`` (``"lyapunov"``,
       ``D = (gamma/beta)|e_dot|^(gamma-1)``);
       ``pi_hat_{k+1} = P(pi_hat_k - dt Gamma Y^T s_w)`` (explicit Euler, projection ``P``).

    Parameters
    ----------
    platform : PlatformParams or PlatformLike
        The nominal platform (``robot.controller_platform``): the initial estimate
        ``pi_hat_0 = params_from_platform(platform)``; for :class:`PlatformParams` also
        gravity.
    g : float, optional
        Gravitational acceleration in m/s^2 (overrides ``PlatformParams.g``; default
        9.81 for a bare platform).
    gains : TSMCGains, optional
        Defaults: Table 3.3.
    """

    def __init__(
        self,
        platform: PlatformLike | PlatformParams,
        g: float | None = None,
        gains: TSMCGains | None = None,
    ) -> None:
        p = _resolve_params(platform, g)
        self.g = float(p.g)
        self._params0 = params_from_platform(p.platform)
        gains = TSMCGains() if gains is None else gains
        if not isinstance(gains, TSMCGains):
            raise ValueError(f"gains: expected TSMCGains, got {type(gains).__name__}")
        self._gains = gains
        self._pending: TSMCGains | None = None
        self._lock = threading.Lock()
        self._params = self._params0.copy()

    @classmethod
    def from_robot(cls, robot: Any, gains: TSMCGains | None = None) -> AdaptiveTerminalSMC:
        """Build on ``robot.controller_platform`` and ``robot.gravity``."""
        return cls(PlatformParams.from_robot(robot, nominal=True), gains=gains)

    @property
    def gains(self) -> TSMCGains:
        """The gains in use (a :meth:`set_gains` swap shows here after the next update)."""
        return self._gains

    @property
    def params(self) -> FloatArray:
        """The current estimate ``pi_hat`` (10,) that the next update will use."""
        return self._params.copy()

    @property
    def platform_estimate(self) -> RigidBody:
        """The current estimate as a platform (mass, CoM inertia, CoM)."""
        return platform_from_params(self._params)

    def set_gains(self, gains: TSMCGains) -> None:
        """Swap the gains at the next :meth:`update` (thread-safe); ``pi_hat`` carries over."""
        if not isinstance(gains, TSMCGains):
            raise ValueError(f"gains: expected TSMCGains, got {type(gains).__name__}")
        with self._lock:
            self._pending = gains

    def reset(self) -> None:
        """Restart the estimate from the nominal platform (and apply pending gains)."""
        with self._lock:
            if self._pending is not None:
                self._gains, self._pending = self._pending, None
        self._params = self._params0.copy()

    def update(
        self,
        xbar: npt.ArrayLike,
        z1_d: npt.ArrayLike,
        z2_d: npt.ArrayLike,
        z2d_dot: npt.ArrayLike,
        dt: float,
    ) -> TSMCOutput:
        """One control cycle: the wrench for the measured state ``xbar``.

        Parameters
        ----------
        xbar : (12,)
            ``[r (m), nu (rad), r_dot (m/s), omega (rad/s)]`` in ``K_W``.
        z1_d : (6,)
            Desired pose ``[r, nu]`` (m, rad).
        z2_d : (6,)
            Desired ``[r_dot, nu_dot]`` (m/s, Euler rates rad/s).
        z2d_dot : (6,)
            Desired ``[r_ddot, nu_ddot]`` (m/s^2, rad/s^2).
        dt : float
            Time since the previous cycle in s (> 0): the Euler step of the adaptation.

        Returns
        -------
        TSMCOutput
        """
        x = _array("xbar", xbar, 12)
        z1d = _array("z1_d", z1_d, 6)
        z2d = _array("z2_d", z2_d, 6)
        z2dd = _array("z2d_dot", z2d_dot, 6)
        h = _scalar("dt", dt, 0.0, math.inf)
        if abs(math.cos(x[4])) < 1e-9:
            raise ValueError(f"xbar: pitch xbar[4] = {x[4]} is at +-pi/2 (Euler-angle singularity)")
        with self._lock:
            if self._pending is not None:
                self._gains, self._pending = self._pending, None
        gn = self._gains
        nu, twist = x[3:6], x[6:12]
        Ei = world_rates_to_euler_rates(nu)
        nu_dot = Ei @ twist[3:]
        e = x[:6] - z1d
        e[3:] = _wrap(e[3:])
        e_dot = np.concatenate((twist[:3], nu_dot)) - z2d
        abs_ed = np.abs(e_dot)
        sg_ed = np.sign(e_dot)
        s = e + abs_ed**gn.gamma * sg_ed / gn.beta
        # equivalent-control acceleration (task space), then twist space:
        # a = A^{-1}(v - A_dot xdot), A^{-1} = blkdiag(I_3, E_w)
        v = z2dd - (gn.beta / gn.gamma) * abs_ed ** (2.0 - gn.gamma) * sg_ed
        Ad = regular_form_A_dot(nu, nu_dot)
        rhs = v - Ad @ twist
        a = np.empty(6)
        a[:3] = rhs[:3]
        a[3:] = euler_rates_to_world_rates(nu) @ rhs[3:]
        Y = regressor(nu, twist, a, self.g)
        pi_k = self._params
        # reaching law as a generalised force on z1, mapped to the wrench by A^T
        A = np.eye(6)
        A[3:, 3:] = Ei
        reach = gn.k1 * s + gn.k2 * np.abs(s) ** gn.rho * np.sign(s)
        u = Y @ pi_k - A.T @ reach
        # adaptation (explicit Euler): pi_{k+1} = P(pi_k - dt Gamma Y^T M_hat^{-1} A^T D s)
        if np.any(gn.adaptation > 0):
            if gn.adaptation_law == "lyapunov":
                D = (gn.gamma / gn.beta) * abs_ed ** (gn.gamma - 1.0)
                M_hat = _mass_matrix_from_params(rpy_to_matrix(nu), pi_k)
                s_w = np.linalg.solve(M_hat, A.T @ (D * s))
            else:
                s_w = A.T @ s
            pi_next = pi_k - h * gn.adaptation * (Y.T @ s_w)
            if gn.projection:
                pi_next = _project(pi_next, gn.mass_min, gn.inertia_min)
            self._params = pi_next
        return TSMCOutput(wrench=u, s=s, params=pi_k.copy())
