"""Task-space sliding-mode control with nominal-model feed-forward, thesis §2.3 and §3.3.

Both controllers work on the regular form of the platform, thesis (3.20)--(3.28),

.. math:: \\dot z_1 = z_2, \\qquad \\dot z_2 = f(z) + h(z)\\, u + \\xi,

with ``z1 = [r, nu]`` (m, rad), ``z2 = [r_dot, nu_dot]`` (m/s, rad/s; Euler rates),
``u`` the cable wrench (N, N m; world frame ``K_W``, moment about the platform origin;
``u = -J^T t``) and ``xi`` the lumped perturbation (external wrench, model error).
``f`` and ``h`` come from the *nominal* model (:func:`cdpr.dynamics.regular_form`).

Sign conventions (as thesis §4.2.6, per task coordinate ``i = 0..5``)
---------------------------------------------------------------------
* error ``e = z1_d - z1`` (desired minus actual; the angle part is wrapped to
  ``(-pi, pi]``), ``e_dot = z2_d - z2``;
* sliding variable ``sigma = e_dot + Lambda e``, thesis (2.52) / (3.31);
* ``sigma_dot = z2d_dot - f - h u - xi + Lambda e_dot``.  The commanded wrench is

  .. math:: u = h^{-1}\\big(\\dot z_{2,d} - f + \\Lambda \\dot e + v\\big)
            = \\underbrace{h^{-1}(\\dot z_{2,d} - f)}_{u_{FF},\\ (3.35)}
              + \\underbrace{h^{-1}(\\Lambda \\dot e + v)}_{u_{SMC}},

  so that on the nominal model ``sigma_dot = -v - xi``: a positive ``sigma`` (the
  platform lags behind the reference) gives a positive ``v``, which accelerates the
  platform towards the reference.  ``Lambda e_dot`` is the equivalent control of the
  sliding variable itself; the thesis's ``u_SMC`` (3.30) leaves it to the switching
  term, which also works (it is a smooth perturbation) but makes the super-twisting
  gains carry a state-dependent term.  The whole wrench is evaluated in one call of
  :func:`cdpr.dynamics.feedforward_wrench` with the acceleration
  ``z2d_dot + Lambda e_dot + v``, i.e. without inverting ``h``.

Controllers
-----------
* :class:`AdaptiveSuperTwisting` -- super-twisting, thesis (2.61) / (3.30)--(3.33),
  ``v = Lambda1 |sigma|^(1/2) sign(sigma) + w``, ``w_dot = Lambda2 sign(sigma)``, with
  the gain adaptation (3.34) of Shtessel, Taleb & Plestan, "A novel adaptive-gain
  supertwisting sliding mode controller", Automatica 48(5), 2012; the CDPR use with
  feed-forward is Schenk, Bülthoff & Masone, ICSTCC 2015.
* :class:`ClassicalSMC` -- first-order sliding mode, the ``Lambda1 sign(sigma)`` term of
  thesis (2.58) (the classical controller of §2.3.1), with an optional boundary layer.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field, fields
from typing import Any

import numba
import numpy as np
import numpy.typing as npt

from cdpr.arguments import check_vector
from cdpr.dynamics import Feedforward, PlatformLike, PlatformParams
from cdpr.rotations import world_rates_to_euler_rates
from cdpr.types import FloatArray, Wrench
from controllers.handover import HandoverLock

__all__ = [
    "SMCGains",
    "ASTSMCGains",
    "SMCOutput",
    "AdaptiveSuperTwisting",
    "ClassicalSMC",
    "tracking_errors",
]

#: Adaptation rate of thesis §4.2.6: ``Omega = omega1 sqrt(gamma1 / 2)`` with
#: ``omega1 = 30``, ``gamma1 = 1`` (Shtessel et al. 2012), ``= 21.213``.
OMEGA_THESIS = 30.0 * math.sqrt(0.5)


# --- validation helpers -------------------------------------------------------------------
def _vec6(name: str, value: Any, *, allow_zero: bool = False) -> FloatArray:
    """A read-only (6,) float array from a scalar or length-6 input, checked > 0 (or >= 0)."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: must be a number or a sequence of 6 numbers, got {value!r}") from exc
    if a.ndim == 0:
        a = np.full(6, float(a))
    if a.shape != (6,):
        raise ValueError(f"{name}: expected a scalar or shape (6,), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: must be finite, got {a.tolist()}")
    if allow_zero and np.any(a < 0):
        raise ValueError(f"{name}: must be >= 0, got {a.tolist()}")
    if not allow_zero and np.any(a <= 0):
        raise ValueError(f"{name}: must be > 0, got {a.tolist()}")
    a = a.copy()
    a.setflags(write=False)
    return a


def _positive(name: str, value: Any) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name}: must be a real number, got {value!r}") from exc
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name}: must be finite and > 0, got {v}")
    return v


def _array(name: str, value: Any, n: int) -> FloatArray:
    return check_vector(name, value, n)


def _gains_eq(a: Any, b: Any) -> bool:
    if type(a) is not type(b):
        return NotImplemented
    return all(np.array_equal(getattr(a, f.name), getattr(b, f.name)) for f in fields(a))


# --- gains -----------------------------------------------------------------------------------
@dataclass(frozen=True, eq=False)
class ASTSMCGains:
    """Parameters of the adaptive super-twisting controller, thesis (3.31)--(3.34).

    Vectors are per task coordinate ``[x, y, z, roll, pitch, yaw]``; a scalar is
    broadcast to all six.  Every field is validated (finite, > 0, shape (6,)) and a bad
    one raises :class:`ValueError` naming it.

    Attributes
    ----------
    lam : (6,)
        Sliding-surface weights ``Lambda`` (= ``Lambda_SMC``) of ``sigma = e_dot + Lambda e``
        in 1/s, thesis (2.52), (3.31).  **Chosen** (the thesis gives no numbers):
        10 1/s, i.e. a 0.1 s time constant of ``e`` on the surface.
    lambda1_min : (6,)
        Floor ``Lambda1,m`` of the adaptive gain, thesis Table 3.3:
        ``[10, 10, 10, 4, 4, 4]``.  Units of ``Lambda1``: ``(m/s^2) / (m/s)^(1/2)`` for
        the translations, ``(rad/s^2) / (rad/s)^(1/2)`` for the rotations.
    lambda1_init : (6,) or None
        Initial ``Lambda1`` (>= ``lambda1_min``); ``None`` starts at ``lambda1_min``
        (chosen).
    epsilon : float
        ``Lambda2 = 2 epsilon Lambda1``, thesis (3.34); Table 3.3: 0.75 (the §4.2.6
        experiment used 0.3).
    omega : (6,)
        Adaptation rate ``Omega_Lambda`` (units of ``Lambda1`` per s), thesis (3.34).
        Default 21.213 = ``omega1 sqrt(gamma1/2)`` with ``omega1 = 30``, ``gamma1 = 1``,
        the §4.2.6 experiment (Shtessel et al. 2012).  Table 3.3 prints ``1e5`` for the
        simulation; at ``T_e = 1 ms`` that would move ``Lambda1`` by 100 per sample
        (ten times its floor), so it is not used as the default.
    eta : (6,)
        Growth rate of ``Lambda1`` while it is at or below its floor, (3.34).
        **Chosen**: 1 per s (Shtessel et al. ask only for a small positive number).
    sample_time : float
        ``T_e`` in s, which sets the band ``mu = 4 Lambda1 T_e`` (3.34).  Default
        1 ms, the control period of the presets (``sample_times.control``).
    mu_scale : float
        Factor on the adaptation band: ``mu = 4 mu_scale Lambda1 T_e`` (> 0).  Default 1,
        thesis (3.34).  This is the sensitivity the thesis (§3.3) calls hard to tune:
        a wider band lets ``Lambda1`` fall back sooner (less chattering, larger
        error); a narrower one keeps ``Lambda1`` growing while noise keeps ``|sigma|``
        outside it (the gains grow without bound).  It is a knob for sweeps
        (``scenarios.campaign``); ``T_e`` itself stays the control period.
    boundary_layer : (6,)
        Half width ``delta`` of a band around ``sigma = 0`` (m/s, rad/s) inside which the
        two discontinuous functions of the law are replaced by their continuous
        interpolations: ``|sigma|^(1/2) sign(sigma)`` by ``sigma / delta^(1/2)`` and
        ``sign(sigma)`` by ``sigma / delta`` (both continuous at ``|sigma| = delta``).
        Inside the band the controller is the linear PI law on ``sigma`` with gains
        ``Lambda1 / delta^(1/2)`` and ``Lambda2 / delta``; outside it is exactly (3.33).
        0 (default) is the thesis's law.  Why: with a dead time in the loop the
        super-twisting law, whose gain ``Lambda1 / |sigma|^(1/2)`` grows without bound as
        ``sigma -> 0``, sustains a limit cycle (describing-function analysis: Boiko &
        Fridman, "Analysis of chattering in continuous sliding-mode controllers", IEEE
        TAC 50(9), 2005; Levant, "Chattering analysis", IEEE TAC 55(6), 2010); a band
        whose linear gain keeps the loop's phase margin removes it at the cost of
        exactness inside ``|sigma| < delta``.
        **Chosen** per robot and delay (``scenarios.micarosi_disturbance`` measures it).
    """

    lam: FloatArray = field(default_factory=lambda: np.full(6, 10.0))
    lambda1_min: FloatArray = field(default_factory=lambda: np.array([10.0, 10.0, 10.0, 4.0, 4.0, 4.0]))
    lambda1_init: FloatArray | None = None
    epsilon: float = 0.75
    omega: FloatArray = field(default_factory=lambda: np.full(6, OMEGA_THESIS))
    eta: FloatArray = field(default_factory=lambda: np.full(6, 1.0))
    sample_time: float = 1e-3
    mu_scale: float = 1.0
    boundary_layer: FloatArray = field(default_factory=lambda: np.zeros(6))

    def __post_init__(self) -> None:
        for name in ("lam", "lambda1_min", "omega", "eta"):
            object.__setattr__(self, name, _vec6(name, getattr(self, name)))
        object.__setattr__(
            self, "boundary_layer", _vec6("boundary_layer", self.boundary_layer, allow_zero=True)
        )
        object.__setattr__(self, "epsilon", _positive("epsilon", self.epsilon))
        object.__setattr__(self, "sample_time", _positive("sample_time", self.sample_time))
        object.__setattr__(self, "mu_scale", _positive("mu_scale", self.mu_scale))
        if self.lambda1_init is None:
            object.__setattr__(self, "lambda1_init", self.lambda1_min)
        else:
            init = _vec6("lambda1_init", self.lambda1_init)
            if np.any(init < self.lambda1_min):
                raise ValueError(
                    f"lambda1_init: must be >= lambda1_min {self.lambda1_min.tolist()}, got {init.tolist()}"
                )
            object.__setattr__(self, "lambda1_init", init)

    __eq__ = _gains_eq
    __hash__ = None  # type: ignore[assignment]

    @property
    def lambda1_start(self) -> FloatArray:
        """``lambda1_init`` resolved (never ``None`` after construction)."""
        assert self.lambda1_init is not None
        return self.lambda1_init


@dataclass(frozen=True, eq=False)
class SMCGains:
    """Parameters of the classical sliding-mode controller, thesis (2.52), (2.58).

    Attributes
    ----------
    lam : (6,)
        Sliding-surface weights ``Lambda`` in 1/s, as :class:`ASTSMCGains` (chosen 10).
    k : (6,)
        Switching gain ``Lambda1`` of ``v = Lambda1 sign(sigma)``, in m/s^2 (rad/s^2);
        must exceed the bound of the lumped perturbation ``|xi|`` (per axis, in
        acceleration units) for sliding.  **Chosen**: ``[5, 5, 5, 2, 2, 2]``.
    phi : (6,)
        Boundary-layer half width in m/s (rad/s): ``sign(sigma)`` is replaced by
        ``clip(sigma / phi, -1, 1)``.  0 (default) is the pure discontinuous law.
    """

    lam: FloatArray = field(default_factory=lambda: np.full(6, 10.0))
    k: FloatArray = field(default_factory=lambda: np.array([5.0, 5.0, 5.0, 2.0, 2.0, 2.0]))
    phi: FloatArray = field(default_factory=lambda: np.zeros(6))

    def __post_init__(self) -> None:
        object.__setattr__(self, "lam", _vec6("lam", self.lam))
        object.__setattr__(self, "k", _vec6("k", self.k))
        object.__setattr__(self, "phi", _vec6("phi", self.phi, allow_zero=True))

    __eq__ = _gains_eq
    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True)
class SMCOutput:
    """One controller cycle.

    Attributes
    ----------
    wrench : (6,)
        Commanded cable wrench ``u = u_FF + u_SMC``: force (N) and moment about the
        platform origin (N m) in ``K_W`` (give it to the tension distribution).
    sigma : (6,)
        Sliding variable ``e_dot + Lambda e`` at this cycle (m/s, rad/s).
    lambda1 : (6,)
        ``Lambda1`` used at this cycle (the classical controller reports its ``k``).
    lambda2 : (6,)
        ``Lambda2 = 2 epsilon Lambda1`` used at this cycle (0 for the classical one).
    mu : (6,)
        Adaptation band ``4 mu_scale Lambda1 T_e`` at this cycle (0 for the classical one).
    feedforward : (6,)
        The feed-forward part ``u_FF = h^{-1}(z2d_dot - f)``, thesis (3.35) (N, N m).
    acceleration : (6,)
        The regular-form acceleration the wrench asks for, ``z2d_dot + Lambda e_dot + v``
        (m/s^2, Euler-angle accelerations rad/s^2): what the drums must follow in torque
        mode (their inertia is not in the platform model).
    """

    wrench: Wrench
    sigma: FloatArray
    lambda1: FloatArray
    lambda2: FloatArray
    mu: FloatArray
    feedforward: Wrench
    acceleration: FloatArray = field(default_factory=lambda: np.full(6, np.nan))


# --- shared pieces ---------------------------------------------------------------------------
def _wrap(a: FloatArray) -> FloatArray:
    out: FloatArray = (a + np.pi) % (2.0 * np.pi) - np.pi
    return out


def tracking_errors(
    xbar: npt.ArrayLike, z1_d: npt.ArrayLike, z2_d: npt.ArrayLike
) -> tuple[FloatArray, FloatArray]:
    """Errors ``e = z1_d - z1`` and ``e_dot = z2_d - z2`` of the regular form (6,) each.

    Parameters
    ----------
    xbar : (12,)
        ``[r (m), nu (rad), r_dot (m/s), omega (rad/s)]`` in ``K_W``.
    z1_d : (6,)
        Desired ``[r, nu]`` (m, rad).
    z2_d : (6,)
        Desired ``[r_dot, nu_dot]`` (m/s, Euler rates rad/s).

    Returns
    -------
    e : (6,)
        Pose error, the angle part wrapped to ``(-pi, pi]``.
    e_dot : (6,)
        Rate error; ``z2 = [r_dot, E_w^{-1}(nu) omega]``, thesis (3.20).
    """
    x = np.asarray(xbar, dtype=float)
    z1d = np.asarray(z1_d, dtype=float)
    z2d = np.asarray(z2_d, dtype=float)
    e = z1d - x[:6]
    e[3:] = _wrap(e[3:])
    z2 = np.empty(6)
    z2[:3] = x[6:9]
    z2[3:] = world_rates_to_euler_rates(x[3:6]) @ x[9:12]
    return e, z2d - z2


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
    return p


class _TaskSpaceSMC(HandoverLock):
    """Common machinery: inputs, feed-forward, gain hand-over at cycle boundaries."""

    def __init__(self, platform: PlatformLike | PlatformParams, g: float | None) -> None:
        self.params = _resolve_params(platform, g)
        self._ff = Feedforward(self.params.platform, self.params.g)
        self._lock = threading.Lock()

    def _inputs(
        self,
        xbar: npt.ArrayLike,
        z1_d: npt.ArrayLike,
        z2_d: npt.ArrayLike,
        z2d_dot: npt.ArrayLike,
        dt: float,
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, float]:
        x = _array("xbar", xbar, 12)
        z1d = _array("z1_d", z1_d, 6)
        z2d = _array("z2_d", z2_d, 6)
        a_d = _array("z2d_dot", z2d_dot, 6)
        h = _positive("dt", dt)
        if abs(math.cos(x[4])) < 1e-9:
            raise ValueError(f"xbar: pitch xbar[4] = {x[4]} is at +-pi/2 (Euler-angle singularity)")
        e, e_dot = tracking_errors(x, z1d, z2d)
        return x, e, e_dot, a_d, z2d, h

    def _wrenches(
        self, x: FloatArray, a_d: FloatArray, correction: FloatArray
    ) -> tuple[FloatArray, FloatArray]:
        u_ff, G = self._ff(x, a_d)  # compiled (3.35); the wrench is affine in the acceleration
        return u_ff + G @ correction, u_ff


# --- adaptive super-twisting ----------------------------------------------------------------
@numba.njit(cache=True)
def _super_twisting_step(
    e: FloatArray,
    e_dot: FloatArray,
    lam: FloatArray,
    lam1: FloatArray,
    w: FloatArray,
    lam1_min: FloatArray,
    epsilon: float,
    omega: FloatArray,
    eta: FloatArray,
    Te: float,
    h: float,
    delta: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """One cycle of the law in :class:`AdaptiveSuperTwisting` (compiled): returns
    ``sigma``, the acceleration correction ``Lambda e_dot + v``, ``Lambda2``, ``mu`` and the
    next ``w`` and ``Lambda1`` (explicit Euler with step ``h``).  ``Te`` is the band's time
    ``mu_scale T_e``: ``mu = 4 Lambda1 Te``; ``delta`` the boundary layer (0: none)."""
    n = e.shape[0]
    sigma, corr, lam2, mu = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    w_new, lam1_new = np.empty(n), np.empty(n)
    for i in range(n):
        si = e_dot[i] + lam[i] * e[i]
        sg = 1.0 if si > 0.0 else (-1.0 if si < 0.0 else 0.0)
        sigma[i] = si
        lam2[i] = 2.0 * epsilon * lam1[i]
        mu[i] = 4.0 * lam1[i] * Te
        if abs(si) < delta[i]:
            root = si / math.sqrt(delta[i])
            sw = si / delta[i]
        else:
            root = math.sqrt(abs(si)) * sg
            sw = sg
        corr[i] = lam[i] * e_dot[i] + lam1[i] * root + w[i]
        w_new[i] = w[i] + h * lam2[i] * sw
        if lam1[i] > lam1_min[i]:
            d = abs(si) - mu[i]
            rate = omega[i] * (1.0 if d > 0.0 else (-1.0 if d < 0.0 else 0.0))
        else:
            rate = eta[i]
        lam1_new[i] = max(lam1_min[i], lam1[i] + h * rate)
    return sigma, corr, lam2, mu, w_new, lam1_new


class AdaptiveSuperTwisting(_TaskSpaceSMC):
    """Adaptive super-twisting sliding-mode controller with feed-forward, thesis (3.30)--(3.35).

    Per task coordinate, at cycle ``k`` with period ``dt`` (explicit Euler for both the
    integral and the adaptation; the output uses the states at the start of the cycle):

    .. math::

        \\sigma_k &= \\dot e_k + \\Lambda e_k \\\\
        \\Lambda_{2,k} &= 2 \\epsilon \\Lambda_{1,k}, \\qquad \\mu_k = 4 s_\\mu \\Lambda_{1,k} T_e \\\\
        v_k &= \\Lambda_{1,k}\\, \\psi_\\delta(\\sigma_k) + w_k \\\\
        u_k &= h^{-1}\\big(\\dot z_{2,d} - f + \\Lambda \\dot e_k + v_k\\big) \\\\
        w_{k+1} &= w_k + dt\\, \\Lambda_{2,k}\\, \\chi_\\delta(\\sigma_k) \\\\
        \\Lambda_{1,k+1} &= \\max\\Big(\\Lambda_{1,m},\\ \\Lambda_{1,k} + dt
            \\begin{cases} \\Omega\\, \\mathrm{sign}(|\\sigma_k| - \\mu_k) &
            \\Lambda_{1,k} > \\Lambda_{1,m} \\\\ \\eta & \\Lambda_{1,k} \\le \\Lambda_{1,m}
            \\end{cases}\\Big)

    ``s_mu`` is :attr:`ASTSMCGains.mu_scale` (1 in the thesis's (3.34)).
    ``psi_delta(sigma) = |sigma|^(1/2) sign(sigma)`` and ``chi_delta(sigma) = sign(sigma)``
    for ``|sigma| >= delta``; inside the band ``|sigma| < delta`` (``delta`` =
    :attr:`ASTSMCGains.boundary_layer`, 0 by default: the thesis's (3.33) everywhere) they
    are ``sigma / delta^(1/2)`` and ``sigma / delta``.  The adaptation always uses ``sigma``
    itself.

    The ``max`` is a projection added to the discrete law: the continuous law (3.34)
    leaves the floor only by ``eta``; in discrete time a decreasing step could jump below
    it, so it is clipped to ``Lambda1,m`` (then ``eta`` takes over).  The super-twisting
    integral ``w`` is the thesis's ``v`` of (2.61) (its saturation branch with the bound
    ``u_bar`` is not implemented; the tension distribution limits the wrench).

    Parameters
    ----------
    platform : PlatformParams or PlatformLike
        The nominal platform (``robot.controller_platform``) and, for
        :class:`PlatformParams`, gravity.
    g : float, optional
        Gravitational acceleration in m/s^2 (overrides ``PlatformParams.g``; default
        9.81 for a bare platform).
    gains : ASTSMCGains, optional
        Defaults from thesis Table 3.3 / §4.2.6 (see :class:`ASTSMCGains`).
    """

    def __init__(
        self,
        platform: PlatformLike | PlatformParams,
        g: float | None = None,
        gains: ASTSMCGains | None = None,
    ) -> None:
        super().__init__(platform, g)
        gains = ASTSMCGains() if gains is None else gains
        if not isinstance(gains, ASTSMCGains):
            raise ValueError(f"gains: expected ASTSMCGains, got {type(gains).__name__}")
        self._gains = gains
        self._pending: ASTSMCGains | None = None
        self.reset()

    @classmethod
    def from_robot(cls, robot: Any, gains: ASTSMCGains | None = None) -> AdaptiveSuperTwisting:
        """Build on ``robot.controller_platform`` and ``robot.gravity``.

        Without ``gains`` the defaults are used with ``T_e = robot.sample_times.control``.
        """
        if gains is None:
            gains = ASTSMCGains(sample_time=float(robot.sample_times.control))
        return cls(PlatformParams.from_robot(robot, nominal=True), gains=gains)

    @property
    def gains(self) -> ASTSMCGains:
        """The gains in use (a :meth:`set_gains` swap shows here after the next update)."""
        return self._gains

    @property
    def lambda1(self) -> FloatArray:
        """The adaptive gain ``Lambda1`` (6,) that the next update will use."""
        return self._lambda1.copy()

    @property
    def integral(self) -> FloatArray:
        """The super-twisting integral ``w`` (6,) in m/s^2 (rad/s^2)."""
        return self._w.copy()

    def set_gains(self, gains: ASTSMCGains) -> None:
        """Swap the gains at the next cycle boundary (the next :meth:`update`).

        The adapted ``Lambda1`` and the integral ``w`` carry over (bumpless), with
        ``Lambda1`` raised to the new ``lambda1_min`` if it is below it.  Thread-safe.
        """
        if not isinstance(gains, ASTSMCGains):
            raise ValueError(f"gains: expected ASTSMCGains, got {type(gains).__name__}")
        with self._lock:
            self._pending = gains

    def reset(self) -> None:
        """Clear the integral and restart ``Lambda1`` from ``lambda1_init`` (applies pending gains)."""
        with self._lock:
            if self._pending is not None:
                self._gains, self._pending = self._pending, None
        self._lambda1 = self._gains.lambda1_start.copy()
        self._w = np.zeros(6)

    def update(
        self,
        xbar: npt.ArrayLike,
        z1_d: npt.ArrayLike,
        z2_d: npt.ArrayLike,
        z2d_dot: npt.ArrayLike,
        dt: float,
    ) -> SMCOutput:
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
            Time since the previous cycle in s (the integration step of ``w`` and
            ``Lambda1``; normally equal to ``gains.sample_time``).

        Returns
        -------
        SMCOutput
        """
        x, e, e_dot, a_d, _, h = self._inputs(xbar, z1_d, z2_d, z2d_dot, dt)
        return self.update_errors(x, e, e_dot, a_d, h)

    def update_errors(
        self, xbar: FloatArray, e: FloatArray, e_dot: FloatArray, z2d_dot: FloatArray, dt: float
    ) -> SMCOutput:
        """Unchecked fast path of :meth:`update` for the 1 kHz stack: the caller gives the
        errors ``e = z1_d - z1`` (angles wrapped) and ``e_dot = z2_d - z2`` it already has."""
        x, a_d, h = xbar, z2d_dot, dt
        with self._lock:
            if self._pending is not None:
                self._gains, self._pending = self._pending, None
                self._lambda1 = np.maximum(self._lambda1, self._gains.lambda1_min)
        gn = self._gains
        lam1 = self._lambda1
        sigma, corr, lam2, mu, self._w, self._lambda1 = _super_twisting_step(
            e, e_dot, gn.lam, lam1, self._w, gn.lambda1_min, gn.epsilon, gn.omega, gn.eta,
            gn.mu_scale * gn.sample_time, h, gn.boundary_layer,
        )  # fmt: skip
        u, u_ff = self._wrenches(x, a_d, corr)
        return SMCOutput(
            wrench=u, sigma=sigma, lambda1=lam1, lambda2=lam2, mu=mu, feedforward=u_ff,
            acceleration=a_d + corr,
        )  # fmt: skip


# --- classical SMC ---------------------------------------------------------------------------
class ClassicalSMC(_TaskSpaceSMC):
    """First-order sliding-mode controller with feed-forward, thesis (2.52), (2.58), (3.35).

    .. math::

        \\sigma = \\dot e + \\Lambda e, \\qquad
        u = h^{-1}\\big(\\dot z_{2,d} - f + \\Lambda \\dot e + K\\, s(\\sigma)\\big),\\qquad
        s(\\sigma) = \\begin{cases} \\mathrm{sign}(\\sigma) & \\phi = 0 \\\\
        \\mathrm{clip}(\\sigma/\\phi, -1, 1) & \\phi > 0 \\end{cases}

    On the nominal model ``sigma_dot = -K s(sigma) - xi``: ``sigma`` reaches zero in
    finite time if ``K > |xi|`` (thesis (2.56)--(2.57)), but in discrete time the sign
    switches every sample, so the wrench chatters with amplitude ``~ 2 K`` (in
    acceleration units).  This is the ``Lambda1 sign(sigma)`` part of (2.58); its
    ``Lambda2 sign(sigma_dot)`` part needs ``sigma_dot`` and is not implemented.

    Parameters
    ----------
    platform : PlatformParams or PlatformLike
        The nominal platform and, for :class:`PlatformParams`, gravity.
    g : float, optional
        Gravitational acceleration in m/s^2.
    gains : SMCGains, optional
        See :class:`SMCGains`.
    """

    def __init__(
        self,
        platform: PlatformLike | PlatformParams,
        g: float | None = None,
        gains: SMCGains | None = None,
    ) -> None:
        super().__init__(platform, g)
        gains = SMCGains() if gains is None else gains
        if not isinstance(gains, SMCGains):
            raise ValueError(f"gains: expected SMCGains, got {type(gains).__name__}")
        self._gains = gains
        self._pending: SMCGains | None = None

    @classmethod
    def from_robot(cls, robot: Any, gains: SMCGains | None = None) -> ClassicalSMC:
        """Build on ``robot.controller_platform`` and ``robot.gravity``."""
        return cls(PlatformParams.from_robot(robot, nominal=True), gains=gains)

    @property
    def gains(self) -> SMCGains:
        """The gains in use (a :meth:`set_gains` swap shows here after the next update)."""
        return self._gains

    def set_gains(self, gains: SMCGains) -> None:
        """Swap the gains at the next :meth:`update` (thread-safe)."""
        if not isinstance(gains, SMCGains):
            raise ValueError(f"gains: expected SMCGains, got {type(gains).__name__}")
        with self._lock:
            self._pending = gains

    def reset(self) -> None:
        """The controller is static; this only applies pending gains."""
        with self._lock:
            if self._pending is not None:
                self._gains, self._pending = self._pending, None

    def update(
        self,
        xbar: npt.ArrayLike,
        z1_d: npt.ArrayLike,
        z2_d: npt.ArrayLike,
        z2d_dot: npt.ArrayLike,
        dt: float,
    ) -> SMCOutput:
        """One control cycle; arguments as :meth:`AdaptiveSuperTwisting.update`.

        ``dt`` is checked but unused (the law is static).
        """
        x, e, e_dot, a_d, _, _ = self._inputs(xbar, z1_d, z2_d, z2d_dot, dt)
        with self._lock:
            if self._pending is not None:
                self._gains, self._pending = self._pending, None
        gn = self._gains
        sigma = e_dot + gn.lam * e
        safe_phi = np.where(gn.phi > 0, gn.phi, 1.0)
        s = np.where(gn.phi > 0, np.clip(sigma / safe_phi, -1.0, 1.0), np.sign(sigma))
        corr = gn.lam * e_dot + gn.k * s
        u, u_ff = self._wrenches(x, a_d, corr)
        return SMCOutput(
            wrench=u,
            sigma=sigma,
            lambda1=gn.k.copy(),
            lambda2=np.zeros(6),
            mu=np.zeros(6),
            feedforward=u_ff,
            acceleration=a_d + corr,
        )
