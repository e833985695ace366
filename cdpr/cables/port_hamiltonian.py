r"""The finite-element cable in port-Hamiltonian form, damping injection, and winding, thesis §3.5.

Fixed-length cable, (3.63)--(3.86)
----------------------------------
State ``x = [q, p]``: positions ``q`` (m) and momenta ``p = M q_dot`` (kg m/s) of the
``n - 2`` free points of a :class:`cdpr.cables.fem.FemCable` in ``K_W``, and the
Hamiltonian (3.77)

.. math::  H(q, p) = \tfrac12 p^T M^{-1} p + V_{el}(q) + V_g(q),
    \qquad V_g = -\sum_j m_j\, g^T q_j,

with ``V_el`` the cable's strain energy -- the non-linear springs of
:mod:`cdpr.cables.fem`, whose Hessian at the equilibrium is the stiffness ``K_C`` of the
thesis's quadratic (3.75) -- and the port-Hamiltonian system (3.81)--(3.83)

.. math::  \dot x = (J - R(x)) \nabla H + G u_c + G_e f_e,\qquad y = G^T \nabla H,

``J = [[0, I], [-I, 0]]``, ``R = diag(0, D(q))`` with ``D`` the cable's damping (the
diagonal (2.35) and the axial dashpots), ``G_e = [0; I]`` for external point forces
``f_e`` and ``G`` the control input.  ``dH/dq = dV_el/dq - M g`` (3.78)--(3.79) and
``dH/dp = M^{-1} p``; (3.80) prints ``R^T M R p`` for the latter, a misprint (the derivative
of ``p^T M^{-1} p / 2``).  The boundary conditions (3.84)--(3.85) -- which print ``p`` for
``q`` -- are enforced by the penalty forces (3.86) ``Lambda_b (q_end - a)`` in the thesis;
here they are exact: the end points are not states, their positions are inputs (fixed
or moved by the platform), which is the limit ``Lambda_b -> infinity``; the boundary
forces are the multipliers the thesis mentions, returned as end forces.

Power balance: ``dH/dt = -dH/dp^T D dH/dp + y^T u_c + v^T f_e`` (+ the support power when
the ends move) -- :meth:`PortHamiltonianCable.power_balance`.

Damping injection, §3.5.2
-------------------------
The controllers (3.88) and (3.95) feed the measured velocities ``dH/dp = M^{-1} p`` back
through the input matrix:

.. math::  u_c = -\tilde G^\dagger \Lambda A_o M^{-1} p, \qquad
    \tilde G^\dagger = (\tilde G^T \tilde G + \epsilon I)^{-1} \tilde G^T,

which adds ``G~ G~^dagger Lambda A_o`` to the damping ``D`` (the proof (3.90)--(3.92)).
(3.88) writes the regularised pseudo-inverse as ``G~^T (G~ G~^T - eps I)^{-1}``; with ``-eps``
that matrix is indefinite, the Tikhonov form ``+eps`` (equal to the above by the push-through
identity) is meant.)  The three cases of §3.5.2, with the thesis's element numbering
(element 1 at the pulley, fixed; element 2 the first free one):

* **C1** -- all elements observed (``A_o = I``), a three-dimensional force on element 2:
  ``G~`` from (3.87) shifted to element 2 (as the text says);
* **C2** -- element 2 observed in all directions (the pulley's panning) and element
  ``n-1`` along the cable, (3.96); control of element 2 along the cable only, (3.94).
  (3.96) has one entry too many (``3(n-4)+1``); it is read as 3 ones for element 2,
  ``[0, 1, 0]`` for element ``n-1``, zeros elsewhere.  Because ``G~^dagger`` projects the
  observation onto the input direction, only element 2's own longitudinal velocity
  reaches the actuator: C2 is a collocated longitudinal damper;
* **C3** -- full observation and control, ``G~ = I``.

Directions are those of the cable frame ``K_C`` (``x_C`` out-of-plane, ``y_C`` along the
cable, ``z_C`` in-plane).  Every case is a positive semi-definite velocity feedback, so
the injected power ``-v^T K v`` is never positive and the Hamiltonian never increases
(3.92).

Changing length, §3.5.3 (3.115)--(3.118)
----------------------------------------
:class:`WindingCable`: a cable reeled by a drum at ``A``.  Material points at fixed
unstretched spacing ``l_s`` are numbered from the drum; a point is *wound* -- frozen,
``A_act`` = 0 in (3.115) -- once the free length ``L_f = L_f0 - r theta`` no longer reaches
it, and its mass then rotates with the drum: the drum inertia grows by ``r^2 m_j``
(3.117).  Only the active points carry kinetic, strain and gravitational energy (3.116),
(3.118); the wound material is kept at the drum's height.  The segment between the
drum exit ``A`` and the first active point has the unstretched length
``L_p = L_f - s_first`` (``s`` measured from ``B``), which the drum angle changes; the drum
angle is a state of the same discrete-gradient step, so the energy exchanged between
cable and drum is exact.  The thesis's "conceptual flaw" -- the stiffness ``EA/L_p`` grows
without bound as a point approaches the drum -- is avoided by winding a point once
``L_p < alpha l_s`` (and unwinding the next when ``L_p > (1 + alpha) l_s``; a hysteresis of
one segment).  At a winding event the point's momentum along the cable passes to the
drum and its transverse kinetic energy is lost (an inelastic capture, booked as
``capture_loss``); what the lumped discretisation moves at an event (the point's
potential energy, the strain of the merged segments) is booked as ``lumping``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cdpr.cables import _kernels as kern
from cdpr.cables.fem import FemCable, StepLoad, _vec3
from cdpr.types import FloatArray

__all__ = [
    "PowerBalance",
    "PHTrajectory",
    "PortHamiltonianCable",
    "DampingInjection",
    "WindingEnergy",
    "WindingTrajectory",
    "WindingCable",
]


@dataclass(frozen=True)
class PowerBalance:
    """Terms of ``dH/dt`` in W at one state: ``dH_dt = -dissipation + supply_control + supply_external``."""

    dH_dt: float
    dissipation: float
    supply_control: float
    supply_external: float

    @property
    def residual(self) -> float:
        """``dH/dt + dissipation - supplies`` (W): zero for a port-Hamiltonian system."""
        return self.dH_dt + self.dissipation - self.supply_control - self.supply_external


@dataclass(frozen=True)
class PHTrajectory:
    """A simulated port-Hamiltonian cable (:meth:`PortHamiltonianCable.simulate`).

    ``t`` (k,) s; ``q, p`` (k, n-2, 3) m and kg m/s (``K_W``); ``H``, ``kinetic`` (k,) J;
    cumulated ``dissipated`` (internal damping), ``injected`` (energy removed by the
    controller, >= 0), ``external_work`` (J).
    """

    t: FloatArray
    q: FloatArray
    p: FloatArray
    H: FloatArray
    kinetic: FloatArray
    dissipated: FloatArray
    injected: FloatArray
    external_work: FloatArray

    @property
    def balance(self) -> FloatArray:
        """``H - H_0 + dissipated + injected - external_work`` (J), zero for an exact balance."""
        out: FloatArray = self.H - self.H[0] + self.dissipated + self.injected - self.external_work
        return out


class PortHamiltonianCable:
    """A :class:`~cdpr.cables.fem.FemCable` with fixed ends ``a``, ``b`` as a port-Hamiltonian system.

    Parameters
    ----------
    cable : the finite-element cable
    a, b : end points in m (``K_W``); thesis (3.84)--(3.85)
    """

    def __init__(self, cable: FemCable, a: npt.ArrayLike, b: npt.ArrayLike) -> None:
        self.cable = cable
        self.a = _vec3(a, "a")
        self.b = _vec3(b, "b")
        self.nf = cable.n - 2
        self.m = cable.masses[1:-1].copy()
        self._m3 = np.repeat(self.m, 3)

    # --- state helpers ----------------------------------------------------------------
    def state(self, x: npt.ArrayLike, v: npt.ArrayLike) -> FloatArray:
        """``[q, p]`` (6(n-2),) from all-point positions ``x`` and velocities ``v`` (n, 3)."""
        xx = np.asarray(x, dtype=float)
        vv = np.asarray(v, dtype=float)
        out: FloatArray = np.concatenate([xx[1:-1].ravel(), (self.m[:, None] * vv[1:-1]).ravel()])
        return out

    def points(self, state: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """All-point positions and velocities (n, 3) of ``state`` = ``[q, p]``."""
        s = self._check(state)
        n3 = 3 * self.nf
        x = np.vstack([self.a, s[:n3].reshape(-1, 3), self.b])
        v = np.zeros_like(x)
        v[1:-1] = (s[n3:] / self._m3).reshape(-1, 3)
        return x, v

    def _check(self, state: npt.ArrayLike) -> FloatArray:
        s = np.asarray(state, dtype=float)
        if s.shape != (6 * self.nf,) or not np.all(np.isfinite(s)):
            raise ValueError(f"state must be a finite ({6 * self.nf},) vector [q, p], got shape {s.shape}")
        return s

    # --- the port-Hamiltonian structure ----------------------------------------------
    def hamiltonian(self, state: npt.ArrayLike) -> float:
        """``H(q, p)`` in J, (3.77)."""
        x, v = self.points(state)
        return self.cable.energy(x, v).total

    def gradient(self, state: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
        """``(dH/dq, dH/dp)`` (3(n-2),) each: N and m/s, (3.78)--(3.80)."""
        x, v = self.points(state)
        dq = self.cable.elastic_gradient(x)[1:-1] - self.m[:, None] * self.cable.gravity
        return dq.ravel(), v[1:-1].ravel()

    @property
    def J(self) -> FloatArray:
        """The canonical interconnection ``[[0, I], [-I, 0]]`` (6(n-2), 6(n-2)), (3.81)."""
        n3 = 3 * self.nf
        out = np.zeros((2 * n3, 2 * n3))
        out[:n3, n3:] = np.eye(n3)
        out[n3:, :n3] = -np.eye(n3)
        return out

    def damping_matrix(self, state: npt.ArrayLike) -> FloatArray:
        """``D(q)`` (3(n-2), 3(n-2)) in N s/m: (2.35) and the axial dashpots (fixed ends)."""
        x, _ = self.points(state)
        c = self.cable
        n3 = 3 * self.nf
        D = np.kron(np.diag(self.m), c.damping_matrix).astype(np.float64)
        if c.axial_damping > 0:
            d = np.diff(x, axis=0)
            e = d / np.linalg.norm(d, axis=1)[:, None]
            for s in range(c.n - 1):
                ks = c.axial_damping / c.rest[s] * np.outer(e[s], e[s])
                for i, j, sg in ((s, s, 1.0), (s + 1, s + 1, 1.0), (s, s + 1, -1.0), (s + 1, s, -1.0)):
                    if 1 <= i <= c.n - 2 and 1 <= j <= c.n - 2:
                        D[3 * (i - 1) : 3 * i, 3 * (j - 1) : 3 * j] += sg * ks
        assert D.shape == (n3, n3)
        return D

    def R(self, state: npt.ArrayLike) -> FloatArray:
        """The dissipation matrix ``diag(0, D(q))`` (6(n-2), 6(n-2)), (3.81)."""
        n3 = 3 * self.nf
        out = np.zeros((2 * n3, 2 * n3))
        out[n3:, n3:] = self.damping_matrix(state)
        return out

    def dynamics(
        self,
        state: npt.ArrayLike,
        controller: DampingInjection | None = None,
        f_ext: npt.ArrayLike | None = None,
    ) -> FloatArray:
        """``x_dot = (J - R) grad H + G u_c + G_e f_ext``, (3.81)--(3.82); ``f_ext`` (n-2, 3) N."""
        s = self._check(state)
        dq, dp = self.gradient(s)
        grad = np.concatenate([dq, dp])
        xd: FloatArray = (self.J - self.R(s)) @ grad
        n3 = 3 * self.nf
        if controller is not None:
            xd[n3:] += controller.node_forces(s)
        if f_ext is not None:
            xd[n3:] += np.asarray(f_ext, dtype=float).reshape(-1)
        return xd

    def power_balance(
        self,
        state: npt.ArrayLike,
        controller: DampingInjection | None = None,
        f_ext: npt.ArrayLike | None = None,
    ) -> PowerBalance:
        """The terms of ``dH/dt`` (W): ``grad H . x_dot`` beside ``-dH/dp^T D dH/dp + y^T u + v^T f``."""
        s = self._check(state)
        dq, dp = self.gradient(s)
        xd = self.dynamics(s, controller, f_ext)
        dH = float(np.concatenate([dq, dp]) @ xd)
        diss = float(dp @ self.damping_matrix(s) @ dp)
        sc = 0.0
        if controller is not None:
            sc = float(controller.output(s) @ controller.control(s))
        se = 0.0 if f_ext is None else float(dp @ np.asarray(f_ext, dtype=float).reshape(-1))
        return PowerBalance(dH_dt=dH, dissipation=diss, supply_control=sc, supply_external=se)

    def simulate(
        self,
        state: npt.ArrayLike,
        duration: float,
        h: float,
        *,
        controller: DampingInjection | None = None,
        loads: Sequence[StepLoad] = (),
        record_every: int = 1,
    ) -> PHTrajectory:
        """Integrate with the discrete-gradient step of :meth:`FemCable.simulate` (exact energy balance).

        The controllers are linear velocity feedback and enter the implicit step at the
        midpoint, so the energy they remove is exact too.  ``loads`` name the points by their
        index ``1 .. n-2`` (thesis element ``j + 1``).
        """
        x, v = self.points(state)
        K = None if controller is None else controller.feedback_matrix()
        tr = self.cable.simulate(x, v, duration, h, loads=loads, feedback=K, record_every=record_every)
        q = tr.x[:, 1:-1]
        p = self.m[None, :, None] * tr.v[:, 1:-1]
        return PHTrajectory(
            t=tr.t, q=q, p=p, H=tr.hamiltonian, kinetic=tr.kinetic, dissipated=tr.dissipated,
            injected=tr.control_dissipated, external_work=tr.external_work,
        )  # fmt: skip


class DampingInjection:
    """Velocity feedback ``u_c = -G~^dagger Lambda A_o M^{-1} p`` of (3.88)/(3.95) on a PH cable.

    Parameters
    ----------
    ph : the cable
    G_tilde : (3(n-2), k) input matrix in the cable frame ``K_C`` (rows: x, y, z of each
        free point, thesis element 2 first)
    observe : (3(n-2),) diagonal of the observation selection ``A_o`` (0 or 1)
    gains : (3(n-2),) diagonal of ``Lambda`` (``D_Ci`` of (3.88)) in N s/m, along ``K_C``
    epsilon : regularisation of the pseudo-inverse (-)
    name : a label (``"C1"``, ...)
    """

    def __init__(
        self,
        ph: PortHamiltonianCable,
        G_tilde: npt.ArrayLike,
        observe: npt.ArrayLike,
        gains: npt.ArrayLike,
        *,
        epsilon: float = 1e-9,
        name: str = "",
    ) -> None:
        n3 = 3 * ph.nf
        G = np.asarray(G_tilde, dtype=float)
        if G.ndim != 2 or G.shape[0] != n3:
            raise ValueError(f"G_tilde must be ({n3}, k), got shape {G.shape}")
        Ao = np.asarray(observe, dtype=float)
        lam = np.asarray(gains, dtype=float)
        if Ao.shape != (n3,) or not np.all((Ao == 0) | (Ao == 1)):
            raise ValueError(f"observe must be ({n3},) zeros and ones, the diagonal of A_o")
        if lam.shape != (n3,) or not np.all(np.isfinite(lam)) or np.any(lam < 0):
            raise ValueError(f"gains must be ({n3},) finite values >= 0 (N s/m)")
        if not (math.isfinite(epsilon) and epsilon > 0):
            raise ValueError(f"epsilon must be > 0, got {epsilon}")
        self.ph = ph
        self.G_tilde = G
        self.observe = Ao
        self.gains = lam
        self.epsilon = float(epsilon)
        self.name = name
        Rb = np.kron(np.eye(ph.nf), ph.cable.frame)  # K_W -> K_C for all free points
        self._Rb = Rb
        self.G_world = Rb.T @ G
        self._pinv = np.linalg.solve(G.T @ G + epsilon * np.eye(G.shape[1]), G.T)
        # K_fb (world): node forces = -K_fb v
        self._K = self.G_world @ (self._pinv * (lam * Ao)[None, :]) @ Rb

    # --- the three cases of §3.5.2 -----------------------------------------------------
    @classmethod
    def c1(cls, ph: PortHamiltonianCable, gains: npt.ArrayLike, *, epsilon: float = 1e-9) -> DampingInjection:
        """C1: all elements observed, a 3-D force on element 2; ``gains`` (3,) N s/m along ``K_C``."""
        g = _vec3(gains, "gains")
        n3 = 3 * ph.nf
        G = np.zeros((n3, 3))
        G[:3, :3] = np.eye(3)
        lam = np.zeros(n3)
        lam[:3] = g
        return cls(ph, G, np.ones(n3), lam, epsilon=epsilon, name="C1")

    @classmethod
    def c2(
        cls,
        ph: PortHamiltonianCable,
        gain: float,
        *,
        observe_gains: npt.ArrayLike | None = None,
        epsilon: float = 1e-9,
    ) -> DampingInjection:
        """C2: elements 2 and ``n-1`` (along the cable) observed (3.96), element 2 driven along it (3.94).

        ``gain`` (N s/m) is ``Lambda`` for element 2's longitudinal velocity; ``observe_gains``
        (3,) optionally sets the other observed entries (element 2 x, z and element ``n-1`` y)
        -- they cannot reach the scalar actuator (see the module docstring).
        """
        if not (math.isfinite(gain) and gain >= 0):
            raise ValueError(f"gain must be >= 0 N s/m, got {gain}")
        n3 = 3 * ph.nf
        G = np.zeros((n3, 3))
        G[1, 1] = 1.0
        Ao = np.zeros(n3)
        Ao[:3] = 1.0
        Ao[n3 - 3 + 1] = 1.0
        lam = np.zeros(n3)
        og = np.zeros(3) if observe_gains is None else np.asarray(observe_gains, dtype=float)
        if og.shape != (3,) or not np.all(np.isfinite(og)) or np.any(og < 0):
            raise ValueError("observe_gains must be 3 finite values >= 0 (N s/m)")
        lam[[0, 2, n3 - 2]] = og[[0, 1, 2]]
        lam[1] = gain
        return cls(ph, G, Ao, lam, epsilon=epsilon, name="C2")

    @classmethod
    def c3(cls, ph: PortHamiltonianCable, gains: npt.ArrayLike, *, epsilon: float = 1e-9) -> DampingInjection:
        """C3: full observation and control, ``G~ = I``; ``gains`` (n-2, 3) or (3,) N s/m along ``K_C``."""
        n3 = 3 * ph.nf
        g = np.broadcast_to(np.asarray(gains, dtype=float), (ph.nf, 3)).reshape(-1)
        return cls(ph, np.eye(n3), np.ones(n3), g, epsilon=epsilon, name="C3")

    # --- the feedback -------------------------------------------------------------------
    def control(self, state: npt.ArrayLike) -> FloatArray:
        """``u_c`` (k,) in N along the columns of ``G~``, (3.88)/(3.95)."""
        _, dp = self.ph.gradient(state)
        vC = self._Rb @ dp
        out: FloatArray = -self._pinv @ (self.gains * self.observe * vC)
        return out

    def output(self, state: npt.ArrayLike) -> FloatArray:
        """The collocated output ``y = G^T grad H = G~_W^T M^{-1} p`` (k,) in m/s, (3.83)."""
        _, dp = self.ph.gradient(state)
        out: FloatArray = self.G_world.T @ dp
        return out

    def node_forces(self, state: npt.ArrayLike) -> FloatArray:
        """Forces ``G~_W u_c`` (3(n-2),) on the free points in N, ``K_W``."""
        out: FloatArray = self.G_world @ self.control(state)
        return out

    @property
    def K(self) -> FloatArray:
        """The injected damping ``G~_W G~^dagger Lambda A_o R`` (3(n-2), 3(n-2)) in N s/m: forces ``-K v``."""
        return self._K.copy()

    def feedback_matrix(self) -> FloatArray:
        """Per-point blocks (n, 3, 3) of :attr:`K` for :meth:`FemCable.step`.

        ``ValueError`` when the feedback couples different points (not block-diagonal).
        """
        nf = self.ph.nf
        K = self._K
        out = np.zeros((nf + 2, 3, 3))
        off = K.copy()
        for j in range(nf):
            out[j + 1] = K[3 * j : 3 * j + 3, 3 * j : 3 * j + 3]
            off[3 * j : 3 * j + 3, 3 * j : 3 * j + 3] = 0.0
        if np.abs(off).max() > 1e-12 * max(1.0, float(np.abs(K).max())):
            raise ValueError(
                "the feedback couples different points; the implicit step takes per-point gains only"
            )
        return out

    def injected_power(self, state: npt.ArrayLike) -> float:
        """``y^T u_c = -v^T K v`` (W): never positive for these gains, (3.92)."""
        return float(self.output(state) @ self.control(state))


# ======================================================================================
# the changing-length cable
# ======================================================================================
@dataclass(frozen=True)
class WindingEnergy:
    """Energies of a :class:`WindingCable` in J (gravity zero at the world origin)."""

    kinetic_cable: float
    kinetic_drum: float
    strain: float
    gravity: float

    @property
    def total(self) -> float:
        """The Hamiltonian of cable and drum, (3.116)--(3.118)."""
        return self.kinetic_cable + self.kinetic_drum + self.strain + self.gravity


@dataclass(frozen=True)
class WindingTrajectory:
    """A reeling run of a :class:`WindingCable`, sampled every ``record_every`` steps.

    ``t`` s, ``theta`` rad, ``omega`` rad/s, ``torque`` N m, ``free_length`` m, ``wound``
    (number of wound points), ``tension_drum`` N (tension at the drum), ``energy`` J (total),
    and the cumulated ledger in J: ``motor_work``, ``dissipated``, ``capture_loss``,
    ``lumping``; ``payload`` (k, 3) positions of point ``B`` in m.
    """

    t: FloatArray
    theta: FloatArray
    omega: FloatArray
    torque: FloatArray
    free_length: FloatArray
    wound: npt.NDArray[np.int_]
    tension_drum: FloatArray
    energy: FloatArray
    motor_work: FloatArray
    dissipated: FloatArray
    capture_loss: FloatArray
    lumping: FloatArray
    payload: FloatArray

    @property
    def balance(self) -> FloatArray:
        """``E - E_0 - W_motor + dissipated + capture_loss`` (J): what the physical ledger leaves open."""
        out: FloatArray = self.energy - self.energy[0] - self.motor_work + self.dissipated + self.capture_loss
        return out

    @property
    def integrator_residual(self) -> FloatArray:
        """:attr:`balance` minus the lumping transfers (J): the integration's own error."""
        out: FloatArray = self.balance - self.lumping
        return out


class WindingCable:
    """A cable reeled in and out by a drum at ``A`` with a mass (or a fixed point) at ``B``.

    Parameters
    ----------
    a : drum exit point ``A`` in m (``K_W``)
    direction : unit vector from ``A`` along the hanging cable towards ``B`` (initially straight)
    n_points : material points, thesis elements (point 0 nearest the drum ... ``n-1`` at ``B``)
    segment : unstretched spacing ``l_s`` in m
    wound : points on the drum at the start (the free length is ``(n - wound) l_s``)
    EA, mu : axial stiffness (N) and linear density (kg/m)
    drum_radius : m; drum_inertia : kg m^2 (drum and motor, without cable)
    payload : mass at ``B`` in kg (``B`` moves freely), or ``None`` for ``B`` fixed
    gravity : (3,) m/s^2; axial_damping : N s; drum_damping : N m s
    alpha : winding threshold, a fraction of ``l_s`` (hysteresis ``[alpha, 1 + alpha] l_s``)

    The start is the static equilibrium hanging from ``A`` along ``direction`` (for a fixed
    ``B``: straight between the two points, with the tension of the strain ``prestrain``).
    :attr:`holding_torque` holds it.

    Step size: the point next to the drum sits between the drum segment (down to
    ``alpha l_s``) and a full one, a local mode of ``omega = sqrt(EA (1 + 1/alpha) / (mu l_s^2))``.
    The midpoint rule is A-stable but not L-stable: it keeps an unresolved mode bounded but
    lets the point drift off its quasi-static place while the drum segment shrinks, so
    ``h`` should resolve it, ``h <= 1.5 / omega`` (0.1 ms for 0.5 m segments of steel).
    """

    def __init__(
        self,
        a: npt.ArrayLike,
        direction: npt.ArrayLike,
        n_points: int,
        segment: float,
        *,
        wound: int = 0,
        EA: float,
        mu: float,
        drum_radius: float,
        drum_inertia: float,
        payload: float | None,
        gravity: npt.ArrayLike = (0.0, 0.0, -9.81),
        axial_damping: float = 0.0,
        drum_damping: float = 0.0,
        alpha: float = 0.3,
        prestrain: float = 0.0,
    ) -> None:
        self.a = _vec3(a, "a")
        u = _vec3(direction, "direction")
        if np.linalg.norm(u) < 1e-12:
            raise ValueError("direction must be non-zero")
        u = u / np.linalg.norm(u)
        if not (isinstance(n_points, int) and n_points >= 4):
            raise ValueError(f"n_points must be an integer >= 4, got {n_points!r}")
        if not (isinstance(wound, int) and 0 <= wound <= n_points - 3):
            raise ValueError(f"wound must be in [0, n_points - 3], got {wound!r}")
        for name, val in (("segment", segment), ("EA", EA), ("mu", mu), ("drum_radius", drum_radius)):
            if not (math.isfinite(val) and val > 0):
                raise ValueError(f"{name} must be > 0, got {val}")
        if not (math.isfinite(drum_inertia) and drum_inertia > 0):
            raise ValueError(f"drum_inertia must be > 0 kg m^2, got {drum_inertia}")
        if payload is not None and not (math.isfinite(payload) and payload > 0):
            raise ValueError(f"payload must be > 0 kg or None, got {payload}")
        if not (0.05 <= alpha <= 0.5):
            raise ValueError(f"alpha must be in [0.05, 0.5], got {alpha}")
        self.n = n_points
        self.ls = float(segment)
        self.EA, self.mu = float(EA), float(mu)
        self.r, self.J_drum = float(drum_radius), float(drum_inertia)
        self.payload = payload
        self.g = _vec3(gravity, "gravity")
        self.c_ax, self.c_drum = float(axial_damping), float(drum_damping)
        self.alpha = float(alpha)
        n = n_points
        self.s = (n - 1 - np.arange(n)) * self.ls  # material coordinate from B, m
        self.mass = np.full(n, mu * self.ls)
        self.mass[-1] = 0.5 * mu * self.ls + (payload or 0.0)
        self.w = wound
        self.L_f0 = float(self.s[wound] + self.ls)
        self.theta = 0.0
        self.omega = 0.0
        self.x = np.zeros((n, 3))
        self.v = np.zeros((n, 3))
        self._u = u
        # static equilibrium on the straight line: tension of each active segment
        act = np.arange(wound, n)
        below = np.cumsum(self.mass[act][::-1])[::-1]  # mass at and below each active point
        gpar = float(self.g @ u)  # gravity along the cable towards B (m/s^2)
        pos = self.a.copy()
        for k, j in enumerate(act):
            Lseg = self.ls
            T = below[k] * gpar if payload is not None else EA * prestrain
            pos = pos + u * Lseg * (1.0 + T / EA)
            self.x[j] = pos
        self._place_wound()
        self.t = 0.0
        self._par = np.zeros(kern.N_PAR)
        self._par[kern.P_EA] = self.EA
        self._par[kern.P_SLACK] = 1.0
        self._par[kern.P_CAX] = self.c_ax
        self._par[kern.P_G : kern.P_G + 3] = self.g
        self.capture_loss = 0.0
        self.lumping = 0.0
        self.motor_work = 0.0
        self.dissipated = 0.0
        self.events = 0
        self._cache: dict[tuple[int, float], dict[str, FloatArray]] = {}

    # --- bookkeeping ------------------------------------------------------------------
    @property
    def free_length(self) -> float:
        """Unstretched free length ``L_f = L_f0 - r theta`` in m."""
        return self.L_f0 - self.r * self.theta

    @property
    def wound(self) -> int:
        """Number of points on the drum."""
        return self.w

    @property
    def drum_inertia(self) -> float:
        """Drum inertia with the wound points, ``J + r^2 sum m_wound`` (kg m^2), (3.117)."""
        return self.J_drum + self.r**2 * float(self.mass[: self.w].sum())

    @property
    def partial_rest(self) -> float:
        """Unstretched length of the segment between ``A`` and the first active point (m)."""
        return self.free_length - float(self.s[self.w])

    @property
    def tension_drum(self) -> float:
        """Tension (N) of the segment at the drum."""
        d = self.x[self.w] - self.a
        lp = math.sqrt(float(d @ d))
        L = self.partial_rest
        return max(0.0, self.EA * (lp - L) / L)

    @property
    def holding_torque(self) -> float:
        """Drum torque (N m) that balances the cable now: ``r (-dV/dL_p) = r T (1 + eps/2)``.

        With the strain energy ``EA (l - L)^2 / (2 L)`` the force conjugate to the unstretched
        length is the tension times ``(1 + eps/2)``, ``eps`` the strain of the drum segment.
        """
        lp = float(np.linalg.norm(self.x[self.w] - self.a))
        L = self.partial_rest
        if lp <= L:
            return 0.0
        return self.r * 0.5 * self.EA * (lp * lp / (L * L) - 1.0)

    def _u_in(self) -> FloatArray:
        d = self.a - self.x[self.w]
        out: FloatArray = d / np.linalg.norm(d)
        return out

    def _place_wound(self) -> None:
        # wound points are frozen on the continuation of the cable beyond A at the segment
        # spacing (Fig. 3.30), so that (3.115) switches them off
        w = self.w
        if w:
            u_in = self._u_in()
            self.x[:w] = self.a + ((w - np.arange(w)) * self.ls)[:, None] * u_in
            self.v[:w] = 0.0

    def activation_matrix(self) -> FloatArray:
        """``A_act`` (3n, 3n), thesis (3.115): ``1/2 (1 + sign((q_j - a)^T l))`` per point.

        ``l`` is the cable vector from ``A`` to ``B``; a wound point lies behind the drum
        exit (negative projection) and is switched off.
        """
        self._place_wound()
        lvec = self.x[-1] - self.a
        act = 0.5 * (1.0 + np.sign((self.x - self.a) @ lvec))
        return np.diag(np.repeat(act, 3))

    def energy(self) -> WindingEnergy:
        """Energies (J): kinetic of the active points (3.116) and of the drum with its wound mass (3.117),
        strain and gravity of the active points (3.118)."""
        w = self.w
        m = self.mass[w:]
        kin = 0.5 * float(np.einsum("j,jk,jk->", m, self.v[w:], self.v[w:]))
        kd = 0.5 * self.drum_inertia * self.omega**2
        pts = np.vstack([self.a, self.x[w:]])
        l = np.sqrt(np.einsum("jk,jk->j", d := np.diff(pts, axis=0), d))
        L = np.full(l.shape[0], self.ls)
        L[0] = self.partial_rest
        st = np.maximum(l - L, 0.0)
        el = float(np.sum(0.5 * self.EA * st * st / L))
        grav = -float(m @ (self.x[w:] @ self.g)) - float(self.mass[:w].sum()) * float(self.a @ self.g)
        return WindingEnergy(kin, kd, el, grav)

    # --- stepping ---------------------------------------------------------------------
    def _buffers(self, h: float) -> dict[str, FloatArray]:
        """Work arrays of the compiled step for the current number of active points."""
        key = (self.w, h)
        buf = self._cache.get(key)
        if buf is None:
            na = self.n - self.w + 1
            free = np.ones(na)
            free[0] = 0.0
            if self.payload is None:
                free[-1] = 0.0
            par = self._par.copy()
            par[kern.P_H] = h
            par[kern.P_TOL] = 1e-13 * self.L_f0
            z3 = np.zeros((na, 3))
            buf = {
                "x0": z3.copy(), "v0": z3.copy(), "x1": z3.copy(), "v1": z3.copy(), "free": free,
                "m": np.concatenate([[0.0], self.mass[self.w :]]), "rest": np.full(na - 1, self.ls),
                "par": par, "C": np.zeros((3, 3)), "zero": np.zeros(na), "f": np.zeros((na, 3)),
                "K": np.zeros((na, 3, 3)), "drum": np.zeros(kern.N_DRUM), "dout": np.zeros(2),
                "sup": np.zeros((na, 3)), "stats": np.zeros(kern.N_STATS),
            }  # fmt: skip
            self._cache = {key: buf}
        return buf

    def step(self, h: float, torque: float) -> bool:
        """Advance ``h`` s with the motor torque ``torque`` (N m, positive winds in) held.

        Returns ``False`` when the Newton iteration missed its tolerance.  Winding and
        unwinding events are applied after the step.
        """
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"h must be > 0 s, got {h}")
        if not math.isfinite(torque):
            raise ValueError(f"torque must be finite, got {torque}")
        w = self.w
        b = self._buffers(h)
        x0, v0, x1 = b["x0"], b["v0"], b["x1"]
        x0[0] = self.a
        x0[1:] = self.x[w:]
        v0[1:] = self.v[w:]
        x1[:] = x0
        b["rest"][0] = self.partial_rest
        drum = b["drum"]
        drum[kern.D_ON] = 1.0
        drum[kern.D_J] = self.drum_inertia
        drum[kern.D_R] = self.r
        drum[kern.D_LC] = self.L_f0 - float(self.s[w])
        drum[kern.D_TH] = self.theta
        drum[kern.D_OM] = self.omega
        drum[kern.D_TAU] = torque
        drum[kern.D_C] = self.c_drum
        stats = b["stats"]
        kern.dg_step(x0, v0, x1, b["v1"], b["free"], b["m"], b["rest"], b["rest"], b["par"], b["C"],
                     b["zero"], b["zero"], b["f"], b["K"], drum, b["dout"], b["sup"], stats)  # fmt: skip
        self.x[w:] = x1[1:]
        self.v[w:] = b["v1"][1:]
        self.theta, self.omega = float(b["dout"][0]), float(b["dout"][1])
        self.motor_work += float(stats[kern.S_WMOT])
        self.dissipated += float(stats[kern.S_DINT] + stats[kern.S_DDRUM])
        self.t += h
        self._events()
        return bool(stats[kern.S_OK] > 0.5)

    def _events(self) -> None:
        while self.partial_rest < self.alpha * self.ls and self.n - self.w > 3:
            self._wind()
        while self.partial_rest > (1.0 + self.alpha) * self.ls and self.w > 0:
            self._unwind()

    def _wind(self) -> None:
        """Point ``w`` reaches the drum: its mass joins the drum inertia (3.117)."""
        w = self.w
        before = self.energy().total
        u_in = self._u_in()
        mw = float(self.mass[w])
        Jold = self.drum_inertia
        Jnew = Jold + self.r**2 * mw
        ke_before = 0.5 * Jold * self.omega**2 + 0.5 * mw * float(self.v[w] @ self.v[w])
        om_new = (Jold * self.omega + self.r * mw * float(self.v[w] @ u_in)) / Jnew
        ke_after = 0.5 * Jnew * om_new**2
        self.omega = om_new
        self.w = w + 1
        self._place_wound()
        after = self.energy().total
        loss = ke_before - ke_after
        self.capture_loss += loss
        self.lumping += (after - before) + loss
        self.events += 1

    def _unwind(self) -> None:
        """Point ``w - 1`` leaves the drum onto the straight first segment, with the drum's surface speed."""
        w = self.w
        j = w - 1
        before = self.energy().total
        u_in = self._u_in()
        frac = (self.partial_rest - self.ls) / self.partial_rest
        self.x[j] = self.a + frac * (self.x[w] - self.a)
        va = self.r * self.omega * u_in  # material velocity at the drum exit
        self.v[j] = va + frac * (self.v[w] - va)
        self.w = j
        after = self.energy().total
        self.lumping += after - before
        self.events += 1

    def simulate(
        self,
        duration: float,
        h: float,
        torque: Callable[[WindingCable], float],
        *,
        record_every: int = 1,
    ) -> WindingTrajectory:
        """Run for ``duration`` s with steps of ``h`` s; ``torque(self)`` (N m) is read at each step's start.

        The ledger is recorded every ``record_every`` steps (and at the end).
        """
        if not (isinstance(record_every, int) and record_every >= 1):
            raise ValueError(f"record_every must be an integer >= 1, got {record_every!r}")
        if not (math.isfinite(duration) and duration > 0):
            raise ValueError(f"duration must be > 0 s, got {duration}")
        nsteps = max(1, int(round(duration / h)))
        cols: dict[str, list[float]] = {k: [] for k in (
            "t", "theta", "omega", "torque", "free_length", "wound", "tension_drum", "energy",
            "motor_work", "dissipated", "capture_loss", "lumping",
        )}  # fmt: skip
        pay = []
        tau = 0.0
        for k in range(nsteps + 1):
            tau = float(torque(self)) if k < nsteps else tau
            if k % record_every and k != nsteps:
                if not self.step(h, tau):
                    raise ValueError(f"WindingCable.simulate: Newton iteration failed at t = {self.t:.4f} s")
                continue
            e = self.energy().total
            for key, val in (
                ("t", self.t), ("theta", self.theta), ("omega", self.omega), ("torque", tau),
                ("free_length", self.free_length), ("wound", float(self.w)),
                ("tension_drum", self.tension_drum), ("energy", e), ("motor_work", self.motor_work),
                ("dissipated", self.dissipated), ("capture_loss", self.capture_loss),
                ("lumping", self.lumping),
            ):  # fmt: skip
                cols[key].append(val)
            pay.append(self.x[-1].copy())
            if k == nsteps:
                break
            if not self.step(h, tau):
                raise ValueError(f"WindingCable.simulate: Newton iteration failed at t = {self.t:.4f} s")
        arr = {k: np.asarray(v, dtype=float) for k, v in cols.items()}
        return WindingTrajectory(
            t=arr["t"], theta=arr["theta"], omega=arr["omega"], torque=arr["torque"],
            free_length=arr["free_length"], wound=arr["wound"].astype(int), tension_drum=arr["tension_drum"],
            energy=arr["energy"], motor_work=arr["motor_work"], dissipated=arr["dissipated"],
            capture_loss=arr["capture_loss"], lumping=arr["lumping"], payload=np.asarray(pay),
        )  # fmt: skip
