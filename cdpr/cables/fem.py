r"""Finite-element (lumped-mass) cable, thesis §2.2.2 (2.33)--(2.36), and the cable frame (3.68)--(3.70).

The model
---------
A cable is ``n`` mass points -- the thesis's *elements*, (2.34), (3.63) -- numbered from
the anchor end ``A`` (the pulley or winch, thesis element 1, index 0 here) to the
platform end ``B`` (thesis element ``n_i``, index ``n - 1``), joined by ``n - 1`` axial
spring--dampers of unstretched lengths ``L_s`` (m).  The two end points are attachment
points whose motion is prescribed (fixed, or moved by the platform and the pulley); the
``n - 2`` interior points carry the lumped masses ``m_j = mu (L_{j-1} + L_j) / 2`` (kg) of
(2.35)/(3.73).  (2.35) writes the masses with ``||l_12 + l_23||``, the norm of the sum of
the segment vectors, and (4.16) puts a stray square root around them; we use the
standard lumped mass from the unstretched lengths, which conserves the cable's mass.)
The end points' half-segment masses ``mu L_0 / 2`` belong to the bodies the cable is
attached to (:attr:`FemCable.end_masses`).

Each segment is a tension-only axial spring, tension ``T = EA (l - L_s) / L_s`` (N) while
stretched (engineering strain; ``EA`` in N), with strain energy
``phi(l) = EA (l - L_s)^2 / (2 L_s)``.  Its tangent stiffness -- the stiffness matrix
(2.36) ``K = K_el + K_g``, whose printed parts (2.37)--(2.40) the thesis omits -- is the
standard one of the lumped-mass cable (e.g. Irvine, *Cable Structures*, 1981;
Bathe, *Finite Element Procedures*, 1996, truss element with geometric stiffness):

.. math::  K_s = \frac{EA}{L_s} e e^T + \frac{T}{l} (I - e e^T),

``e`` the unit segment vector and ``l`` its current length; (this is the exact derivative
of the spring force; the textbook's ``EA/l_seg e e^T + T/l_seg (I - e e^T)`` differs from
it by the strain, below 0.1 %).  Gravity acts on the lumped masses.  Damping, both
dissipative and passive:

* the thesis's diagonal damping (2.35), ``D = M (I_n (x) R^T diag(alpha) R)`` with one
  coefficient ``alpha_d = 2 zeta_d omega_d`` (1/s) per axis ``d`` of the cable frame ``K_C``,
  as identified in §4.1 ((4.2)--(4.7): ``zeta_x, zeta_y, zeta_z``).  It acts on the velocity
  relative to the linear interpolation of the two end velocities, so it damps vibration
  but not the rigid motion of a cable carried by a moving platform (for fixed ends it is
  exactly (2.35));
* an axial (Kelvin--Voigt) dashpot per segment, force ``c_ax (e . d_dot) / L_s`` (N),
  ``c_ax`` in N s (strain-rate damping).

Time integration is the discrete-gradient midpoint rule of :mod:`cdpr.cables._kernels`
(Gonzalez 1996; Simo & Tarnow 1992): implicit, A-stable, exact in the energy balance
``H_{k+1} - H_k = -dissipated + supplied``, one Newton solve per step on a block-
tridiagonal Jacobian, compiled with numba.  :meth:`FemCable.simulate_ivp` integrates
the same equations with scipy's Radau as a cross-check.

Frames and units: positions in the world frame ``K_W`` (m), forces in N, time in s.  The
cable frame ``K_C`` (:func:`cable_frame`) has its origin at ``A``, ``y_C`` along the chord
to ``B``, ``z_C`` perpendicular to it in the vertical plane through the chord (the
*in-plane* direction of §4.1, against gravity) and ``x_C`` horizontal (*out-of-plane*).

Coupling to a plant
-------------------
:meth:`FemCable.step` advances the cable over one step given the end positions at the
step's start (the state) and end (``a1``, ``b1``) and returns the mean forces the cable
exerts on its two supports over the step (:attr:`StepResult.end_forces`, N, ``K_W``).
:class:`FemStepper` does the same with preallocated buffers for a plant's inner loop:
``try_step(b1)`` evaluates a step without accepting it, ``commit()`` accepts the last one.
An energy-consistent coupling integrates the platform by the midpoint rule with these
mean forces and iterates on the end positions (a fixed point, 3--4 iterations):
the cable's support work is then exactly the platform's, and the coupled system keeps
the energy balance of its parts.  Holding the forces of the previous step instead (a
staggered, explicit coupling) pumps energy into the platform--cable mode at every
step size (measured: 2 kJ in 10 s for a 500 kg mass at 1 ms).  The plant's ``fem``
cable model (:mod:`cdpr.plant`) runs this coupling for the whole robot, compiled: it
calls the kernel behind :meth:`FemStepper.try_step` directly.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np
import numpy.typing as npt
from scipy.integrate import solve_ivp
from scipy.linalg import solve_banded
from scipy.optimize import brentq

from cdpr.cables import _kernels as kern
from cdpr.config import CableConfig
from cdpr.types import FloatArray

if TYPE_CHECKING:
    from cdpr.cables.modal import Modes

__all__ = [
    "cable_frame",
    "CableEnergy",
    "FemStepper",
    "StepLoad",
    "StepResult",
    "FemTrajectory",
    "FemCable",
]


def _vec3(val: npt.ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(val, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be a finite 3-vector, got {val!r}")
    return arr


def cable_frame(a: npt.ArrayLike, b: npt.ArrayLike) -> tuple[FloatArray, float, float]:
    r"""The cable frame ``K_C`` of the chord from ``a`` to ``b``: ``(R_CW, theta_z, theta_x)``.

    Thesis (3.68)--(3.70): ``R_CW = R_x(theta_x) R_z(theta_z)`` with the passive rotations

    .. math::
        R_z = \begin{bmatrix} c_z & s_z & 0 \\ -s_z & c_z & 0 \\ 0 & 0 & 1 \end{bmatrix},\quad
        R_x = \begin{bmatrix} 1 & 0 & 0 \\ 0 & c_x & s_x \\ 0 & -s_x & c_x \end{bmatrix},

    ``theta_z`` turning the chord's horizontal projection onto ``y`` and ``theta_x`` its
    elevation, so that ``R_CW (b - a) = [0, |b - a|, 0]``.  (3.70) writes the two angles as
    arc-cosines of projected lengths with per-cable sign constants ``c_1, c_2``; the
    ``atan2`` form used here is the same rotation for every quadrant.  Rows of ``R_CW`` are
    the axes of ``K_C`` in ``K_W``: ``x_C`` horizontal (out-of-plane), ``y_C`` along the chord
    towards ``b``, ``z_C`` in the vertical plane through the chord, upwards (in-plane).  For a
    vertical chord ``theta_z = 0``.  ``a, b`` in m (``K_W``); angles in rad.
    """
    av, bv = _vec3(a, "a"), _vec3(b, "b")
    l = bv - av
    if float(np.linalg.norm(l)) < 1e-12:
        raise ValueError("a and b must be distinct points")
    rho = math.hypot(l[0], l[1])
    tz = math.atan2(-l[0], l[1]) if rho > 1e-12 * float(np.linalg.norm(l)) else 0.0
    cz, sz = math.cos(tz), math.sin(tz)
    Rz = np.array([[cz, sz, 0.0], [-sz, cz, 0.0], [0.0, 0.0, 1.0]])
    ly = float((Rz @ l)[1])
    tx = math.atan2(l[2], ly)
    cx, sx = math.cos(tx), math.sin(tx)
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cx, sx], [0.0, -sx, cx]])
    return Rx @ Rz, tz, tx


@dataclass(frozen=True)
class CableEnergy:
    """Energies of a cable state in J: kinetic, strain, gravitational (zero at the origin)."""

    kinetic: float
    strain: float
    gravity: float

    @property
    def total(self) -> float:
        """The Hamiltonian ``H = T + V_el + V_g`` (J), thesis (3.77)."""
        return self.kinetic + self.strain + self.gravity


@dataclass(frozen=True)
class StepLoad:
    """An external step force ``force`` (N, ``K_W``) on node ``node`` for ``start <= t < end`` (s)."""

    node: int
    force: tuple[float, float, float]
    start: float
    end: float


@dataclass(frozen=True)
class StepResult:
    """Outcome of :meth:`FemCable.step`.

    Attributes
    ----------
    x, v : (n, 3) positions (m) and velocities (m/s) at the end of the step, ``K_W``
    end_forces : (2, 3) mean forces the cable exerts on its supports at ``A`` and ``B`` over
        the step (N, ``K_W``); the support work of the step is ``-end_forces . (x1 - x0)``
    dissipated : energy dissipated by the cable's damping (J)
    control_dissipated : energy removed by velocity feedback (J)
    external_work : work of the external loads (J)
    support_work : work done on the cable by the moving supports (J)
    length_work : work done on the cable by changing its unstretched length (J)
    length_force : ``dV/dL`` averaged over the step (N), the force conjugate to the free
        length: minus the mean tension times ``(1 + strain/2)``; a winch that pays out ``dL``
        does the work ``length_force dL`` on the cable (a drum of radius ``r`` feels the torque
        ``r length_force``)
    iterations : Newton iterations used
    converged : whether the Newton iteration met its tolerance
    """

    x: FloatArray
    v: FloatArray
    end_forces: FloatArray
    dissipated: float
    control_dissipated: float
    external_work: float
    support_work: float
    length_work: float
    length_force: float
    iterations: int
    converged: bool


@dataclass(frozen=True)
class FemTrajectory:
    """A simulated cable motion (:meth:`FemCable.simulate`), sampled every ``record_every`` steps.

    ``t`` (k,) s; ``x, v`` (k, n, 3) m and m/s in ``K_W``; energies (k,) in J -- ``kinetic``,
    ``strain``, ``gravity`` and the cumulated ``dissipated``, ``control_dissipated``,
    ``external_work``, ``support_work``; ``unconverged`` counts steps whose Newton iteration
    missed its tolerance.
    """

    t: FloatArray
    x: FloatArray
    v: FloatArray
    kinetic: FloatArray
    strain: FloatArray
    gravity: FloatArray
    dissipated: FloatArray
    control_dissipated: FloatArray
    external_work: FloatArray
    support_work: FloatArray
    iterations: FloatArray
    unconverged: int

    @property
    def hamiltonian(self) -> FloatArray:
        """``H = T + V_el + V_g`` (J) at the samples."""
        out: FloatArray = self.kinetic + self.strain + self.gravity
        return out

    @property
    def balance(self) -> FloatArray:
        """``H - H_0 + dissipated - supplied`` (J): zero for an exact energy balance."""
        out: FloatArray = (
            self.hamiltonian
            - self.hamiltonian[0]
            + self.dissipated
            + self.control_dissipated
            - self.external_work
            - self.support_work
        )
        return out


@dataclass(frozen=True)
class FemCable:
    """A lumped-mass cable of ``n`` points; see the module docstring for the model.

    Parameters
    ----------
    rest : (n-1,) unstretched segment lengths ``L_s`` in m
    EA : axial stiffness in N
    mu : linear density in kg/m
    gravity : (3,) gravitational acceleration in ``K_W``, m/s^2
    frame : (3, 3) rotation ``R_CW`` of the cable frame (:func:`cable_frame`)
    damping : (3,) coefficients ``alpha_x, alpha_y, alpha_z`` (1/s) of the diagonal damping
        (2.35) along the axes of ``K_C``; ``alpha_d = 2 zeta_d omega_d``
    axial_damping : axial dashpot ``c_ax`` in N s (force ``c_ax`` times the strain rate)
    slack : segments carry no compression (a cable); ``False`` makes them bilateral springs
    """

    rest: FloatArray
    EA: float
    mu: float
    gravity: FloatArray = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))
    frame: FloatArray = field(default_factory=lambda: np.eye(3))
    damping: FloatArray = field(default_factory=lambda: np.zeros(3))
    axial_damping: float = 0.0
    slack: bool = True

    def __post_init__(self) -> None:
        rest = np.asarray(self.rest, dtype=float)
        if rest.ndim != 1 or rest.shape[0] < 2:
            raise ValueError(
                f"rest must hold at least 2 segment lengths (n >= 3 points), got shape {rest.shape}"
            )
        if not np.all(np.isfinite(rest)) or np.any(rest <= 0):
            raise ValueError("rest: segment lengths must be finite and > 0")
        for name in ("EA", "mu"):
            val = getattr(self, name)
            if not (math.isfinite(val) and val > 0):
                raise ValueError(f"{name} must be > 0, got {val}")
        if not (math.isfinite(self.axial_damping) and self.axial_damping >= 0):
            raise ValueError(f"axial_damping must be >= 0, got {self.axial_damping}")
        g = _vec3(self.gravity, "gravity")
        R = np.asarray(self.frame, dtype=float)
        if R.shape != (3, 3) or not np.allclose(R @ R.T, np.eye(3), atol=1e-9):
            raise ValueError("frame must be a (3, 3) rotation matrix")
        al = np.asarray(self.damping, dtype=float)
        if al.shape != (3,) or not np.all(np.isfinite(al)) or np.any(al < 0):
            raise ValueError(f"damping must be three coefficients >= 0 (1/s), got {self.damping!r}")
        object.__setattr__(self, "rest", rest)
        object.__setattr__(self, "gravity", g)
        object.__setattr__(self, "frame", R)
        object.__setattr__(self, "damping", al)

    # --- construction -----------------------------------------------------------------
    @classmethod
    def between(
        cls,
        a: npt.ArrayLike,
        b: npt.ArrayLike,
        n_elements: int,
        *,
        EA: float,
        mu: float,
        rest_length: float,
        gravity: npt.ArrayLike = (0.0, 0.0, -9.81),
        damping: npt.ArrayLike = (0.0, 0.0, 0.0),
        axial_damping: float = 0.0,
        slack: bool = True,
    ) -> FemCable:
        """A cable of ``n_elements`` points from ``a`` to ``b`` (m, ``K_W``).

        Total unstretched length ``rest_length`` (m) in equal segments; the frame is the
        chord's :func:`cable_frame`.
        """
        if not (isinstance(n_elements, int | np.integer) and n_elements >= 3):
            raise ValueError(
                f"n_elements must be an integer >= 3 (two ends and a free point), got {n_elements!r}"
            )
        if not (math.isfinite(rest_length) and rest_length > 0):
            raise ValueError(f"rest_length must be > 0, got {rest_length}")
        R, _, _ = cable_frame(a, b)
        nseg = int(n_elements) - 1
        return cls(
            rest=np.full(nseg, rest_length / nseg),
            EA=float(EA),
            mu=float(mu),
            gravity=np.asarray(gravity, dtype=float),
            frame=R,
            damping=np.asarray(damping, dtype=float),
            axial_damping=float(axial_damping),
            slack=slack,
        )

    @classmethod
    def for_tension(
        cls,
        a: npt.ArrayLike,
        b: npt.ArrayLike,
        n_elements: int,
        tension: float,
        *,
        EA: float,
        mu: float,
        gravity: npt.ArrayLike = (0.0, 0.0, -9.81),
        damping: npt.ArrayLike = (0.0, 0.0, 0.0),
        axial_damping: float = 0.0,
        slack: bool = True,
    ) -> tuple[FemCable, FloatArray]:
        """The cable from ``a`` to ``b`` whose static sag equilibrium has ``tension`` (N) at ``A``.

        Returns the cable and its equilibrium positions (n, 3) in m.  The unstretched length
        is found by Brent's method on the end tension of :meth:`static_equilibrium`.
        """
        if not (math.isfinite(tension) and tension > 0):
            raise ValueError(f"tension must be > 0 N, got {tension}")
        chord = float(np.linalg.norm(_vec3(b, "b") - _vec3(a, "a")))
        base = cls.between(a, b, n_elements, EA=EA, mu=mu, rest_length=chord, gravity=gravity,
                           damping=damping, axial_damping=axial_damping, slack=slack)  # fmt: skip
        cache: dict[str, FloatArray] = {}

        def excess(L: float) -> float:
            c = base.with_rest_length(L)
            x = c.static_equilibrium(a, b, cache.get("x"))
            cache["x"] = x
            return float(c.tensions(x)[0] - tension)

        lo = chord / (1.0 + 2.0 * tension / EA)
        hi = chord / (1.0 + 0.5 * tension / EA)
        for _ in range(60):
            if excess(hi) < 0.0:
                break
            hi = chord + 2.0 * (hi - chord) + 1e-6 * chord
        for _ in range(60):
            if excess(lo) > 0.0:
                break
            lo = chord - 2.0 * (chord - lo)
        L = brentq(excess, lo, hi, xtol=1e-14 * chord, rtol=1e-15, maxiter=200)
        cable = base.with_rest_length(float(L))
        return cable, cable.static_equilibrium(a, b, cache.get("x"))

    @classmethod
    def from_config(
        cls,
        cable: CableConfig,
        a: npt.ArrayLike,
        b: npt.ArrayLike,
        n_elements: int,
        tension: float,
        *,
        gravity: float = 9.81,
        damping: npt.ArrayLike = (0.0, 0.0, 0.0),
        axial_damping: float = 0.0,
    ) -> tuple[FemCable, FloatArray]:
        """:meth:`for_tension` with ``EA`` and ``mu`` of a :class:`cdpr.config.CableConfig`.

        ``gravity`` is the magnitude g (m/s^2) along ``-z`` of ``K_W``.
        """
        if not (math.isfinite(gravity) and gravity >= 0):
            raise ValueError(f"gravity must be >= 0 m/s^2, got {gravity}")
        return cls.for_tension(
            a, b, n_elements, tension, EA=cable.axial_stiffness, mu=cable.linear_density,
            gravity=(0.0, 0.0, -gravity), damping=damping, axial_damping=axial_damping,
        )  # fmt: skip

    def with_rest_length(self, rest_length: float) -> FemCable:
        """A copy with the segments scaled to the total unstretched length ``rest_length`` (m)."""
        if not (math.isfinite(rest_length) and rest_length > 0):
            raise ValueError(f"rest_length must be > 0, got {rest_length}")
        return replace(self, rest=self.rest * (rest_length / self.rest_length))

    def with_damping(
        self, damping: npt.ArrayLike | None = None, axial_damping: float | None = None
    ) -> FemCable:
        """A copy with other damping coefficients (``alpha`` in 1/s, ``c_ax`` in N s)."""
        return replace(
            self,
            damping=self.damping if damping is None else np.asarray(damping, dtype=float),
            axial_damping=self.axial_damping if axial_damping is None else float(axial_damping),
        )

    def with_modal_damping(self, zeta: npt.ArrayLike, x_eq: FloatArray) -> FemCable:
        """A copy whose damping (2.35) gives each family's fundamental the damping ratio ``zeta``.

        ``zeta = [zeta_x, zeta_y, zeta_z]`` along ``K_C`` -- out-of-plane, longitudinal,
        in-plane, as identified in §4.1 -- and ``alpha_d = 2 zeta_d omega_d`` with ``omega_d``
        the lowest eigenfrequency of family ``d`` at the equilibrium ``x_eq`` (m).  Being
        mass-proportional, this damping makes every mode of a family decay at the same rate
        ``zeta_d omega_d``.
        """
        from cdpr.cables.modal import modal_analysis

        z = np.asarray(zeta, dtype=float)
        if z.shape != (3,) or not np.all(np.isfinite(z)) or np.any(z < 0) or np.any(z >= 1):
            raise ValueError(f"zeta must be three damping ratios in [0, 1), got {zeta!r}")
        modes = modal_analysis(self.with_damping(np.zeros(3)), x_eq)
        om = np.array([modes.fundamental(lab) for lab in ("out-of-plane", "longitudinal", "in-plane")])
        return self.with_damping(2.0 * z * 2.0 * np.pi * om)

    # --- properties -------------------------------------------------------------------
    @property
    def n(self) -> int:
        """Number of points (thesis ``n_i``: elements including both ends)."""
        return int(self.rest.shape[0] + 1)

    @property
    def rest_length(self) -> float:
        """Total unstretched length in m."""
        return float(self.rest.sum())

    @property
    def masses(self) -> FloatArray:
        """(n,) lumped masses in kg; zero at the two end points (see :attr:`end_masses`)."""
        m = np.zeros(self.n)
        m[1:-1] = 0.5 * self.mu * (self.rest[:-1] + self.rest[1:])
        return m

    @property
    def end_masses(self) -> tuple[float, float]:
        """Half-segment masses ``mu L_s / 2`` (kg) at ``A`` and ``B``, carried by the supports."""
        return 0.5 * self.mu * float(self.rest[0]), 0.5 * self.mu * float(self.rest[-1])

    @property
    def material_fraction(self) -> FloatArray:
        """(n,) unstretched arc length from ``A`` over the total: 0 at ``A``, 1 at ``B``."""
        s = np.concatenate([[0.0], np.cumsum(self.rest)])
        out: FloatArray = s / s[-1]
        return out

    @property
    def damping_matrix(self) -> FloatArray:
        """(3, 3) ``R_CW^T diag(alpha) R_CW`` in ``K_W`` (1/s): the damping per unit mass."""
        out: FloatArray = self.frame.T @ np.diag(self.damping) @ self.frame
        return out

    def _par(self, h: float = 1.0, tol: float | None = None) -> FloatArray:
        par = np.zeros(kern.N_PAR)
        par[kern.P_EA] = self.EA
        par[kern.P_SLACK] = 1.0 if self.slack else 0.0
        par[kern.P_CAX] = self.axial_damping
        par[kern.P_H] = h
        par[kern.P_TOL] = 1e-13 * self.rest_length if tol is None else tol
        par[kern.P_G : kern.P_G + 3] = self.gravity
        return par

    def _free(self) -> FloatArray:
        f = np.ones(self.n)
        f[0] = f[-1] = 0.0
        return f

    def _weights(self) -> tuple[FloatArray, FloatArray]:
        s = self.material_fraction
        wA, wB = 1.0 - s, s.copy()
        wA[[0, -1]] = 0.0
        wB[[0, -1]] = 0.0
        return wA, wB

    # --- statics ----------------------------------------------------------------------
    def straight(self, a: npt.ArrayLike, b: npt.ArrayLike) -> FloatArray:
        """(n, 3) points on the chord from ``a`` to ``b`` at the unstretched fractions (m)."""
        av, bv = _vec3(a, "a"), _vec3(b, "b")
        out: FloatArray = av + np.outer(self.material_fraction, bv - av)
        return out

    def tensions(self, x: FloatArray) -> FloatArray:
        """(n-1,) segment tensions in N for positions ``x`` (n, 3) m."""
        l = np.linalg.norm(np.diff(self._check_x(x), axis=0), axis=1)
        T: FloatArray = self.EA * (l - self.rest) / self.rest
        return np.maximum(T, 0.0) if self.slack else T

    def _check_x(self, x: npt.ArrayLike, name: str = "x") -> FloatArray:
        arr = np.asarray(x, dtype=float)
        if arr.shape != (self.n, 3) or not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be a finite ({self.n}, 3) array, got shape {arr.shape}")
        return arr

    def elastic_gradient(self, x: FloatArray) -> FloatArray:
        """(n, 3) ``dV_el/dx`` in N: minus the spring forces on every point."""
        d = np.diff(x, axis=0)
        l = np.linalg.norm(d, axis=1)
        T = self.EA * (l - self.rest) / self.rest
        if self.slack:
            T = np.maximum(T, 0.0)
        f = (T / l)[:, None] * d
        g = np.zeros_like(x)
        g[1:] += f
        g[:-1] -= f
        return g

    def dissipation_forces(self, x: FloatArray, v: FloatArray) -> FloatArray:
        """(n, 3) ``dPhi/dv`` in N: the damping forces (with minus sign) of (2.35) and the dashpots.

        At the two end points, the reactions of the interior points' damping.
        """
        m = self.masses
        wA, wB = self._weights()
        vr = v - wA[:, None] * v[0] - wB[:, None] * v[-1]
        fd = m[:, None] * (vr @ self.damping_matrix.T)
        out = fd.copy()
        out[0] -= (wA[:, None] * fd).sum(axis=0)
        out[-1] -= (wB[:, None] * fd).sum(axis=0)
        if self.axial_damping > 0:
            d = np.diff(x, axis=0)
            e = d / np.linalg.norm(d, axis=1)[:, None]
            rate = np.einsum("ij,ij->i", e, np.diff(v, axis=0))
            fa = (self.axial_damping / self.rest * rate)[:, None] * e
            out[1:] += fa
            out[:-1] -= fa
        return out

    def forces(self, x: npt.ArrayLike, v: npt.ArrayLike) -> FloatArray:
        """(n, 3) net force (N, ``K_W``) on every point: springs, damping and, on the free points, gravity.

        At the two end points: the force the cable exerts on its supports.
        """
        xx, vv = self._check_x(x), self._check_x(v, "v")
        f = -self.elastic_gradient(xx) - self.dissipation_forces(xx, vv)
        f[1:-1] += self.masses[1:-1, None] * self.gravity
        return f

    def end_forces(self, x: npt.ArrayLike, v: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Forces (N, ``K_W``) the cable exerts on its supports at ``A`` and at ``B``.

        For a taut straight cable these are ``T e`` at ``A`` (pulling towards ``B``) and
        ``-T e`` at ``B``.  The supports also carry the end masses (:attr:`end_masses`).
        """
        f = self.forces(x, v)
        return f[0].copy(), f[-1].copy()

    def tangent_stiffness(self, x: npt.ArrayLike) -> FloatArray:
        """(3(n-2), 3(n-2)) stiffness matrix (2.36) ``K_el + K_g`` of the free points (N/m).

        Per segment ``EA/L_s e e^T + T/l (I - e e^T)``; slack segments contribute nothing.
        """
        xx = self._check_x(x)
        n = self.n
        d = np.diff(xx, axis=0)
        l = np.linalg.norm(d, axis=1)
        e = d / l[:, None]
        T = self.EA * (l - self.rest) / self.rest
        ka = np.full(n - 1, self.EA) / self.rest
        if self.slack:
            taut = T > 0
            T = np.where(taut, T, 0.0)
            ka = np.where(taut, ka, 0.0)
        Ks = ka[:, None, None] * np.einsum("si,sj->sij", e, e) + (T / l)[:, None, None] * (
            np.eye(3) - np.einsum("si,sj->sij", e, e)
        )
        K = np.zeros((3 * n, 3 * n))
        for s in range(n - 1):
            i, j = 3 * s, 3 * (s + 1)
            K[i : i + 3, i : i + 3] += Ks[s]
            K[j : j + 3, j : j + 3] += Ks[s]
            K[i : i + 3, j : j + 3] -= Ks[s]
            K[j : j + 3, i : i + 3] -= Ks[s]
        out: FloatArray = K[3:-3, 3:-3]
        return out

    def static_equilibrium(
        self, a: npt.ArrayLike, b: npt.ArrayLike, x0: npt.ArrayLike | None = None, *, tol: float = 1e-9
    ) -> FloatArray:
        """(n, 3) positions (m) of the static sag equilibrium with the ends at ``a`` and ``b``.

        Damped Newton iteration on ``dV_el/dx = m g`` from ``x0`` (default: the chord with a
        parabolic sag), to a residual of ``tol`` times the largest tension (or the round-off
        floor of the positions, ``1e-13`` of the length).  Raises ``ValueError`` when it does not converge.
        """
        av, bv = _vec3(a, "a"), _vec3(b, "b")
        if x0 is None:
            x = self._initial_sag(av, bv)
        else:
            x = self._check_x(x0, "x0").copy()
            x[0], x[-1] = av, bv
        m = self.masses
        # forces are sums of tensions: judge the residual against the largest of them
        scale = max(1.0, float(np.abs(m[1:-1, None] * self.gravity).max()))

        def residual(xx: FloatArray) -> FloatArray:
            r = self.elastic_gradient(xx) - m[:, None] * self.gravity
            out: FloatArray = r[1:-1].ravel()
            return out

        r = residual(x)
        for _ in range(200):
            nr = float(np.abs(r).max())
            if nr <= tol * max(scale, float(np.abs(self.tensions(x)).max())):
                return x
            K = self.tangent_stiffness(x)
            K += 1e-12 * self.EA / self.rest.min() * np.eye(K.shape[0])
            dx = solve_banded((5, 5), _to_banded(K, 5), r)
            t = 1.0
            for _ls in range(40):
                xt = x.copy()
                xt[1:-1] -= t * dx.reshape(-1, 3)
                rt = residual(xt)
                if float(np.abs(rt).max()) < (1.0 - 0.25 * t) * nr or t < 1e-6:
                    break
                t *= 0.5
            x, r = xt, rt
            if t == 1.0 and float(np.abs(dx).max()) < 1e-13 * self.rest_length:
                return x  # at the round-off floor of the positions
        raise ValueError("static_equilibrium: Newton iteration did not converge (is the cable slack?)")

    def _initial_sag(self, a: FloatArray, b: FloatArray) -> FloatArray:
        x = self.straight(a, b)
        chord = float(np.linalg.norm(b - a))
        g = float(np.linalg.norm(self.gravity))
        if g == 0.0:
            return x
        # parabola of the taut cable whose strain makes up the length: T ~ EA (chord - L)/L
        T = max(self.EA * (chord - self.rest_length) / self.rest_length, 1e-3 * self.mu * g * chord)
        R = cable_frame(a, b)[0]
        gz = float(R[2] @ self.gravity)  # gravity along the in-plane axis z_C (negative)
        s = self.material_fraction * chord
        sag = 0.5 * gz * self.mu / T * s * (chord - s)
        out: FloatArray = x + np.outer(sag, R[2])
        return out

    def energy(self, x: npt.ArrayLike, v: npt.ArrayLike) -> CableEnergy:
        """Kinetic, strain and gravitational energy (J) of a state, thesis (3.72)--(3.77)."""
        xx, vv = self._check_x(x), self._check_x(v, "v")
        kin, el, gr = kern.cable_energy(xx, vv, self._free(), self.masses, self.rest, self._par())
        return CableEnergy(float(kin), float(el), float(gr))

    # --- dynamics ---------------------------------------------------------------------
    def rhs(
        self,
        t: float,
        y: FloatArray,
        a: FloatArray,
        b: FloatArray,
        va: FloatArray | None = None,
        vb: FloatArray | None = None,
        f_ext: FloatArray | None = None,
    ) -> FloatArray:
        """Time derivative of ``y = [x_free, v_free]`` (flattened, 6(n-2)) with the ends at ``a, b``.

        ``va, vb`` are the end velocities (m/s; default 0) and ``f_ext`` (n, 3) external forces
        (N).  The form ``f(t, x, u, params)`` of the package, for scipy's integrators.
        """
        n = self.n
        nf = 3 * (n - 2)
        x = np.empty((n, 3))
        v = np.zeros((n, 3))
        x[0], x[-1] = a, b
        x[1:-1] = y[:nf].reshape(-1, 3)
        v[1:-1] = y[nf:].reshape(-1, 3)
        if va is not None:
            v[0] = va
        if vb is not None:
            v[-1] = vb
        f = -self.elastic_gradient(x) - self.dissipation_forces(x, v)
        if f_ext is not None:
            f = f + f_ext
        acc = f[1:-1] / self.masses[1:-1, None] + self.gravity
        out: FloatArray = np.concatenate([y[nf:], acc.ravel()])
        return out

    def step(
        self,
        x: npt.ArrayLike,
        v: npt.ArrayLike,
        h: float,
        *,
        a1: npt.ArrayLike | None = None,
        b1: npt.ArrayLike | None = None,
        f_ext: npt.ArrayLike | None = None,
        feedback: npt.ArrayLike | None = None,
        rest_scale: tuple[float, float] = (1.0, 1.0),
    ) -> StepResult:
        """Advance the state ``(x, v)`` (n, 3) by ``h`` seconds with the discrete-gradient step.

        ``a1, b1`` (m, ``K_W``) are the end positions at the end of the step (default: where
        they are); ``f_ext`` (n, 3) the external forces (N) averaged over the step;
        ``feedback`` (n, 3, 3) velocity-feedback gains (N s/m): force ``-K_j v_j`` on point
        ``j``, as the damping injection of :mod:`cdpr.cables.port_hamiltonian`; ``rest_scale``
        the factors on the unstretched lengths at the step's start and end (a winch paying
        out or reeling in, the length shared evenly by the segments; the lumped masses stay
        those of the cable, so the cable's mass in the span is held constant -- an error of
        ``mu`` times the length paid, which :class:`~cdpr.cables.port_hamiltonian.WindingCable`
        avoids by moving mass to the drum).
        """
        xx, vv = self._check_x(x), self._check_x(v, "v")
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"h must be > 0 s, got {h}")
        n = self.n
        x1 = xx.copy()
        if a1 is not None:
            x1[0] = _vec3(a1, "a1")
        if b1 is not None:
            x1[-1] = _vec3(b1, "b1")
        fm = np.zeros((n, 3)) if f_ext is None else self._check_x(f_ext, "f_ext")
        K = self._feedback(feedback)
        s0, s1 = (float(rest_scale[0]), float(rest_scale[1]))
        if not (s0 > 0 and s1 > 0 and math.isfinite(s0) and math.isfinite(s1)):
            raise ValueError(f"rest_scale must be two factors > 0, got {rest_scale!r}")
        v1 = np.empty((n, 3))
        sup = np.zeros((n, 3))
        stats = np.zeros(kern.N_STATS)
        wA, wB = self._weights()
        drum_out = np.zeros(2)
        rest0, rest1 = self.rest * s0, self.rest * s1
        kern.dg_step(xx, vv, x1, v1, self._free(), self.masses, rest0, rest1, self._par(h),
                     self.damping_matrix, wA, wB, fm, K, np.zeros(kern.N_DRUM), drum_out, sup,
                     stats)  # fmt: skip
        dL = float(np.sum(rest1 - rest0))
        return StepResult(
            x=x1,
            v=v1,
            end_forces=np.array([-sup[0], -sup[-1]]),
            dissipated=float(stats[kern.S_DINT]),
            control_dissipated=float(stats[kern.S_DCTRL]),
            external_work=float(stats[kern.S_WEXT]),
            support_work=float(stats[kern.S_WSUP]),
            length_work=float(stats[kern.S_WLEN]),
            length_force=float(stats[kern.S_WLEN]) / dL if dL != 0.0 else self._length_force(x1, rest1),
            iterations=int(stats[kern.S_IT]),
            converged=bool(stats[kern.S_OK] > 0.5),
        )

    def _length_force(self, x: FloatArray, rest: FloatArray) -> float:
        """``dV/dL`` (N) for the lengths shared evenly: ``-sum T_s (1 + eps_s/2) L_s / L``."""
        l = np.linalg.norm(np.diff(x, axis=0), axis=1)
        dVdL = -0.5 * self.EA * (l * l / (rest * rest) - 1.0)
        if self.slack:
            dVdL = np.where(l > rest, dVdL, 0.0)
        return float(np.sum(dVdL * rest) / np.sum(rest))

    def _feedback(self, feedback: npt.ArrayLike | None) -> FloatArray:
        if feedback is None:
            return np.zeros((self.n, 3, 3))
        K = np.asarray(feedback, dtype=float)
        if K.shape != (self.n, 3, 3) or not np.all(np.isfinite(K)):
            raise ValueError(
                f"feedback must be a finite ({self.n}, 3, 3) array of gains, got shape {K.shape}"
            )
        return K

    def simulate(
        self,
        x: npt.ArrayLike,
        v: npt.ArrayLike,
        duration: float,
        h: float,
        *,
        ends: Callable[[float], tuple[FloatArray, FloatArray]] | None = None,
        loads: Sequence[StepLoad] = (),
        feedback: npt.ArrayLike | None = None,
        record_every: int = 1,
        t0: float = 0.0,
    ) -> FemTrajectory:
        """Integrate from the state ``(x, v)`` (n, 3) for ``duration`` s with steps of ``h`` s.

        ``ends(t) -> (a, b)`` moves the end points (default: fixed where they are); ``loads``
        are external step forces; ``feedback`` as in :meth:`step`.  The loop runs compiled.
        """
        xx, vv = self._check_x(x).copy(), self._check_x(v, "v").copy()
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"h must be > 0 s, got {h}")
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be > 0 s, got {duration}")
        if not (isinstance(record_every, int) and record_every >= 1):
            raise ValueError(f"record_every must be an integer >= 1, got {record_every!r}")
        nsteps = max(1, int(round(duration / h)))
        n = self.n
        E = np.empty((nsteps + 1, 2, 3))
        if ends is None:
            E[:, 0], E[:, 1] = xx[0], xx[-1]
        else:
            for k in range(nsteps + 1):
                a, b = ends(t0 + k * h)
                E[k, 0], E[k, 1] = a, b
        fn, fv, fon, foff = _loads_arrays(loads, n)
        nrec = nsteps // record_every + 1
        rx = np.zeros((nrec, n, 3))
        rv = np.zeros((nrec, n, 3))
        re = np.zeros((nrec, 9))
        wA, wB = self._weights()
        bad = kern.dg_run(xx, vv, self._free(), self.masses, self.rest, self._par(h), self.damping_matrix,
                          wA, wB, self._feedback(feedback), E, fn, fv, fon, foff, float(t0), record_every,
                          rx, rv, re)  # fmt: skip
        return FemTrajectory(
            t=re[:, 0], x=rx, v=rv, kinetic=re[:, 1], strain=re[:, 2], gravity=re[:, 3],
            dissipated=re[:, 4], control_dissipated=re[:, 5], external_work=re[:, 6],
            support_work=re[:, 7], iterations=re[:, 8], unconverged=int(bad),
        )  # fmt: skip

    def simulate_ivp(
        self,
        x: npt.ArrayLike,
        v: npt.ArrayLike,
        t_eval: npt.ArrayLike,
        *,
        method: str = "Radau",
        rtol: float = 1e-8,
        atol: float = 1e-11,
    ) -> FloatArray:
        """Cross-check: integrate the fixed-end cable with :func:`scipy.integrate.solve_ivp`.

        Returns positions (len(t_eval), n, 3) in m.  The Jacobian passed to an implicit
        method (Radau, BDF, LSODA) is the linearisation with the tangent stiffness; for a
        non-stiff cable (small ``EA / T``) an explicit method such as DOP853 is faster.
        """
        xx, vv = self._check_x(x), self._check_x(v, "v")
        te = np.asarray(t_eval, dtype=float)
        a, b = xx[0].copy(), xx[-1].copy()
        nf = 3 * (self.n - 2)
        y0 = np.concatenate([xx[1:-1].ravel(), vv[1:-1].ravel()])
        minv = np.repeat(1.0 / self.masses[1:-1], 3)
        Dm = np.kron(np.eye(self.n - 2), self.damping_matrix)

        def jac(t: float, y: FloatArray) -> FloatArray:
            xs = np.vstack([a, y[:nf].reshape(-1, 3), b])
            J = np.zeros((2 * nf, 2 * nf))
            J[:nf, nf:] = np.eye(nf)
            J[nf:, :nf] = -minv[:, None] * self.tangent_stiffness(xs)
            J[nf:, nf:] = -Dm
            return J

        implicit = method in ("Radau", "BDF", "LSODA")
        sol = solve_ivp(lambda t, y: self.rhs(t, y, a, b), (0.0, float(te[-1])), y0, method=method,
                        t_eval=te, rtol=rtol, atol=atol, **({"jac": jac} if implicit else {}))  # fmt: skip
        if not sol.success:
            raise ValueError(f"simulate_ivp: {sol.message}")
        out = np.empty((te.shape[0], self.n, 3))
        out[:, 0], out[:, -1] = a, b
        out[:, 1:-1] = sol.y[:nf].T.reshape(te.shape[0], -1, 3)
        return out

    def modes(self, x_eq: FloatArray) -> Modes:
        """Modal analysis at the equilibrium ``x_eq``: :func:`cdpr.cables.modal.modal_analysis`."""
        from cdpr.cables.modal import modal_analysis

        return modal_analysis(self, x_eq)


class FemStepper:
    """Low-overhead stepping of one :class:`FemCable` inside a plant loop (no argument checks).

    Holds the state ``x, v`` (n, 3); :meth:`try_step` computes the step to given end
    positions and returns the mean end forces ``(2, 3)`` (N, ``K_W``, on the supports at
    ``A`` and ``B``) without accepting it; :meth:`commit` accepts the last tried step.
    """

    def __init__(self, cable: FemCable, x: npt.ArrayLike, v: npt.ArrayLike, h: float) -> None:
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"h must be > 0 s, got {h}")
        self.cable = cable
        self.h = float(h)
        self.x = cable._check_x(x).copy()
        self.v = cable._check_x(v, "v").copy()
        n = cable.n
        self._free = cable._free()
        self._m = cable.masses
        self._par = cable._par(h)
        self._C = cable.damping_matrix
        self._wA, self._wB = cable._weights()
        self._f = np.zeros((n, 3))
        self._K = np.zeros((n, 3, 3))
        self._drum = np.zeros(kern.N_DRUM)
        self._dout = np.zeros(2)
        self._x1 = self.x.copy()
        self._v1 = np.zeros((n, 3))
        self._sup = np.zeros((n, 3))
        self.stats = np.zeros(kern.N_STATS)
        self._r0 = cable.rest.copy()
        self._r1 = cable.rest.copy()

    def try_step(
        self, b1: FloatArray, a1: FloatArray | None = None, rest_scale: tuple[float, float] = (1.0, 1.0)
    ) -> FloatArray:
        """Mean end forces (2, 3) of the step to ``b1`` (and ``a1``); the state is not changed.

        ``rest_scale`` as in :meth:`FemCable.step`.  The energy terms of the step are in
        :attr:`stats` (indices ``S_*`` of :mod:`cdpr.cables._kernels`).
        """
        x1 = self._x1
        x1[:] = self.x
        x1[-1] = b1
        if a1 is not None:
            x1[0] = a1
        np.multiply(self.cable.rest, rest_scale[0], out=self._r0)
        np.multiply(self.cable.rest, rest_scale[1], out=self._r1)
        kern.dg_step(self.x, self.v, x1, self._v1, self._free, self._m, self._r0, self._r1, self._par,
                     self._C, self._wA, self._wB, self._f, self._K, self._drum, self._dout, self._sup,
                     self.stats)  # fmt: skip
        return np.array([-self._sup[0], -self._sup[-1]])

    @property
    def length_work(self) -> float:
        """Work (J) done on the cable by the change of its unstretched length in the last try."""
        return float(self.stats[kern.S_WLEN])

    @property
    def support_work(self) -> float:
        """Work (J) done on the cable by the moving supports in the last try."""
        return float(self.stats[kern.S_WSUP])

    @property
    def dissipated(self) -> float:
        """Energy (J) dissipated by the cable's damping in the last try."""
        return float(self.stats[kern.S_DINT])

    def commit(self) -> None:
        """Accept the last :meth:`try_step`."""
        self.x[:] = self._x1
        self.v[:] = self._v1


def _to_banded(K: FloatArray, w: int) -> FloatArray:
    """``K`` in the (2w+1, N) diagonal-ordered form of :func:`scipy.linalg.solve_banded`."""
    N = K.shape[0]
    ab = np.zeros((2 * w + 1, N))
    for k in range(-w, w + 1):
        dg = np.diagonal(K, k)
        if k >= 0:
            ab[w - k, k:] = dg
        else:
            ab[w - k, : N + k] = dg
    return ab


def _loads_arrays(loads: Sequence[StepLoad], n: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    k = len(loads)
    fn, fv, fon, foff = np.zeros(k), np.zeros((k, 3)), np.zeros(k), np.zeros(k)
    for i, ld in enumerate(loads):
        if not (0 < ld.node < n - 1):
            raise ValueError(f"loads[{i}].node must be a free point in 1..{n - 2}, got {ld.node}")
        if not ld.end > ld.start:
            raise ValueError(f"loads[{i}]: end must be > start")
        fn[i], fv[i], fon[i], foff[i] = ld.node, _vec3(ld.force, f"loads[{i}].force"), ld.start, ld.end
    return fn, fv, fon, foff
