"""The simulated robot: platform, cables and drivetrains with switchable physical effects.

The plant is deliberately richer than the controllers' nominal model.  It integrates

* the platform as a rigid body, Newton--Euler at the platform origin in world
  coordinates with a centre-of-mass offset -- the same equations as
  :mod:`cdpr.dynamics` (thesis (2.28)), orientation kept as a unit quaternion so the
  simulation never meets the gimbal lock of roll-pitch-yaw angles;
* per drivetrain the winch model (3.8) / (4.30) of :mod:`cdpr.drivetrain` (motor
  angle ``theta``, positive when winding in; free length ``L = L_0 - (r_D/n) theta``);
* the cables, either

  ``rigid`` (default)
      a unilateral kinematic constraint ``l_i(x) = L_i``: while cable ``i`` is taut its
      drum moves with the platform and the drum inertia is reflected onto it.  The
      tensions follow from the constrained dynamics (a Schur complement per
      evaluation); a cable whose tension would turn negative is released (reported
      slack, never pushed) and its drum turns freely until the cable is taut again;
  ``elastic`` (effect ``cable_elasticity``)
      a unilateral spring--damper per cable, tension ``EA (l - L)/L + c (l_dot - L_dot)``
      while stretched, from the cable's modulus, cross-section and current free length.

  ``fem`` (effect ``fem_cable``)
      a lumped-mass finite-element cable per cable, thesis (2.33)--(2.36)
      (:class:`cdpr.cables.fem.FemCable`): ``n`` points from the anchor ``a_i`` (node 0,
      fixed) to the platform point ``B_i = r + R b_i`` (node ``n - 1``, moved by the
      platform), joined by tension-only axial springs with the elastic and geometric
      stiffness, gravity on the free nodes, so the cables sag.  The segments' unstretched
      lengths scale together with the free length ``L_i = L_0 - (r_D/n) theta_i``; the
      lumped masses stay those of the start (the cable's mass in the span is constant, an
      error of ``mu`` times the length paid out).  The end node's mean force acts on the
      platform at ``b_i``; the drum feels ``(r_D/n) dV/dL``, the force conjugate to the
      free length -- for segments scaled together the length-weighted mean of
      ``T_s (1 + eps_s/2)``, between the anchor and platform-end tensions (which differ
      by the cable's weight along the height, ~0.03 N on the MiCaRoSi).  The platform
      carries the platform-end half segments (``mu L_s / 2`` at each ``b_i``), the frame
      the anchor-end halves.  The start is the static sag equilibrium: each cable's
      unstretched length gives the platform-end tension, and the tensions are
      redistributed (3.16) with the sagging ends' directions until the platform is at
      rest too.  Damping: the cable's ``damping_ratio`` as an axial Kelvin--Voigt dashpot
      ``c_ax = c L_0`` (the elastic model's ``c`` on the strain rate) and, optionally, the
      diagonal damping (2.35) with ratios ``modal_damping`` of the fundamentals along the
      cable frame ``K_C`` (3.68)--(3.70) of the start.  The cable runs straight from
      ``a_i``: it cannot be combined with ``pulley_kinematics`` (the point where the cable
      leaves a pulley moves, which a fixed node cannot represent), nor with
      ``cable_elasticity``.  :attr:`Plant.fem_cables` gives the nodes and end forces;
      ``PlantState.tension`` is the platform-end tension (mean over the last internal
      step).

**Integrator.**  Classical fourth-order Runge--Kutta with a fixed internal step,
chosen from the stiffest mode: for elastic cables ``dt <= 0.3 / omega_max`` with
``omega_max`` the highest eigenfrequency of the linearised platform--cable--drum
system at the start pose (about 0.4 ms for the MiCaRoSi's 1 mm steel cables), for
rigid cables the control period.  Why explicit RK4 rather than an implicit method: the
axial modes of these cables are resolved, not merely stabilised, at that step (RK4's
error at ``omega dt = 0.3`` is ~1e-5 per period), the unilateral cable and the stick--
slip friction are non-smooth and make Newton iterations of an implicit step fragile,
and one RK4 step costs four right-hand sides with no Jacobian and no linear solve
beyond the 6x6 mass matrix.  Switching events (slack/taut, stick/slip) are decided at
the start of each internal step and held during it.  The right-hand sides are
compiled with numba: numpy's per-call overhead on 8-element arrays would otherwise
cost more than the arithmetic.

**Integrator of the finite-element cables.**  Their axial modes (kHz for 10 points on the
MiCaRoSi) are far too stiff for RK4, so the ``fem`` model integrates the whole system --
platform, drums, cables -- with the implicit midpoint rule, the cables by the discrete-
gradient step of :mod:`cdpr.cables._kernels` (energy-exact, A-stable), the platform by
the midpoint Newton--Euler equations about its centre of mass with a Cayley attitude
update, the drums by the midpoint winch equation.  The parts are coupled by a fixed-point
iteration on the platform's and drums' end-of-step velocities (each iteration one
Newton-solved step per cable to the platform point it implies), predicted from the last
step's accelerations and repeated until the end positions move less than 1e-12 m (3
iterations on the MiCaRoSi in motion).  Moments are taken as ``(b - c) x (R_0^T + R_1^T) F
/ 2``, which makes their work with the Cayley update exactly the cable's support work,
and the drum's length work is exactly the cable's: the energy books balance to the
iteration tolerance (~1e-11 of the stored energy) at any step.  An explicit, staggered
coupling (forces of the last step held) gains energy and diverges.  The step is the
elastic model's (0.33 ms for the MiCaRoSi, three per control period); stick/slip is
decided at each step start as for the elastic cables.  Cost: ~0.6 ms per 1 ms control
period for 8 cables of 10 points (``benchmarks/plant.py``), ~30x the elastic model.

**Effects** (``RobotConfig.effects``; each off unless named, every key checked):

``friction``             drivetrain friction, :func:`cdpr.drivetrain.friction_params_from_effect`
``cable_elasticity``     elastic cables; optional ``damping_ratio`` overrides the cable's
``fem_cable``            finite-element cables: ``elements`` (points per cable including both
                         ends, thesis ``n_i``, integer >= 3, default 10), ``damping_ratio``
                         (axial, default the cable's), ``modal_damping`` [zeta_x, zeta_y,
                         zeta_z] of (2.35) along ``K_C``, each in [0, 1) (default 0)
``pulley_kinematics``    the plant uses the pulley model (2.2)--(2.5) (the controller may not)
``platform_error``       ``com_offset`` [m, K_P], ``payload_mass`` [kg] at ``payload_position``
                         [m, K_P], ``inertia_scale`` [3 factors] of the principal inertia
``geometry_error``       ``anchor_offset`` [(m, 3) m] or ``anchor_std`` [m, seeded],
                         ``drum_radius_scale`` [m factors] or ``drum_radius_std`` [relative]
``drivetrain``           ``stiffness`` k_M [N m/rad] of (4.30), ``torque_limit`` [N m]
``actuation``            ``lag`` [s] and ``dead_time`` [s] of the command response (4.31),
                         applied to commands by the drive (:class:`CommandChannel`);
                         ``torque_lag``, ``torque_dead_time`` [s] for the torque mode
``encoder``              ``counts_per_rev`` quantisation, ``noise_std`` [rad] or
                         ``noise_cov`` [(m, m) rad^2]
``force_sensor``         ``noise_std`` [N] or ``noise_cov``, ``bias`` [N]
``imu``                  ``bias`` [6: m/s^2, rad/s], ``noise_std`` [6] or ``noise_cov`` [(6, 6)]
``external_wrench``      ``events``: list of ``{start, end, wrench: [Fx, Fy, Fz, Mx, My, Mz]}``
                         in N, N m (world frame, about the platform origin), optional
                         ``rise`` [s]: the wrench builds up (and dies away) along a
                         smooth cosine ramp of that length (default 0: a step)

Noise with a covariance is drawn as in thesis §2.3.2: ``xi = T sqrt(Lambda) r`` with
``R = T Lambda T^T`` and ``r ~ N(0, I)``.  The plant is deterministic for a given seed.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numba
import numpy as np
import numpy.typing as npt
from scipy.optimize import lsq_linear

from cdpr.cables import _kernels as kern
from cdpr.cables.fem import FemCable
from cdpr.config import RobotConfig
from cdpr.drivetrain import FrictionParams, friction_params_from_effect, schedule_levels, sliding_friction
from cdpr.dynamics import _body_kernel
from cdpr.kinematics import Model, cable_lengths, structure_matrix
from cdpr.rotations import matrix_to_rpy, rpy_to_matrix
from cdpr.types import FloatArray

__all__ = [
    "EFFECTS",
    "PlantParams",
    "PlantState",
    "FemCableState",
    "PlantSensors",
    "CommandChannel",
    "CommandChannelBank",
    "Plant",
    "correlated_noise",
]

EFFECTS: dict[str, set[str]] = {
    "friction": {
        "viscous", "coulomb", "static", "stribeck_velocity", "stribeck_exponent",
        "stiction_velocity", "drift", "schedule",
    },
    "cable_elasticity": {"damping_ratio"},
    "fem_cable": {"elements", "damping_ratio", "modal_damping"},
    "pulley_kinematics": set(),
    "platform_error": {"com_offset", "payload_mass", "payload_position", "inertia_scale"},
    "geometry_error": {"anchor_offset", "anchor_std", "drum_radius_scale", "drum_radius_std"},
    "drivetrain": {"stiffness", "torque_limit"},
    "actuation": {"lag", "dead_time", "torque_lag", "torque_dead_time"},
    "encoder": {"counts_per_rev", "noise_std", "noise_cov"},
    "force_sensor": {"noise_std", "noise_cov", "bias"},
    "imu": {"bias", "noise_std", "noise_cov"},
    "external_wrench": {"events"},
}  # fmt: skip

CableModel = Literal["rigid", "elastic", "fem"]

# layout of the integrated state vector y (m cables)
_R, _Q, _V, _W = slice(0, 3), slice(3, 7), slice(7, 10), slice(10, 13)
# then theta (m), omega (m), and the work accumulators (see Plant.energy)
_N_WORK = 5  # motor, friction, damping, external, wound-strain


def _check_effects(effects: dict[str, dict[str, Any]]) -> None:
    for name, params in effects.items():
        if name not in EFFECTS:
            raise ValueError(f"effects.{name}: unknown effect (known: {', '.join(sorted(EFFECTS))})")
        if params is None:
            continue
        if not isinstance(params, dict):
            raise ValueError(f"effects.{name}: must be a mapping of parameters")
        unknown = set(params) - EFFECTS[name]
        if unknown:
            raise ValueError(
                f"effects.{name}: unknown keys {sorted(unknown)} (known: {sorted(EFFECTS[name])})"
            )


def _vec(val: Any, shape: tuple[int, ...], key: str) -> FloatArray:
    arr = np.asarray(val, dtype=float)
    if arr.shape != shape:
        try:
            arr = np.broadcast_to(arr, shape).copy()
        except ValueError:
            raise ValueError(f"effects.{key}: expected shape {shape}, got {np.shape(val)}") from None
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"effects.{key}: must be finite")
    return arr


def correlated_noise(rng: np.random.Generator, cov: FloatArray, size: int | None = None) -> FloatArray:
    """Zero-mean Gaussian noise with covariance ``cov``, thesis §2.3.2.

    ``xi = T sqrt(Lambda) r`` with the eigen-decomposition ``cov = T Lambda T^T`` and
    ``r ~ N(0, I)``; ``size`` draws a stack ``(size, n)``.
    """
    scale = _noise_factor(cov)
    n = cov.shape[0]
    r = rng.standard_normal(n if size is None else (size, n))
    out: FloatArray = r @ scale.T
    return out


def _noise_factor(cov: FloatArray) -> FloatArray:
    """``T sqrt(Lambda)`` of ``cov = T Lambda T^T``; ``ValueError`` unless positive semi-definite."""
    lam, T = np.linalg.eigh(cov)
    if lam.min() < -1e-12 * max(1.0, float(lam.max())):
        raise ValueError("noise covariance must be positive semi-definite")
    out: FloatArray = T * np.sqrt(np.clip(lam, 0.0, None))
    return out


def _fem_effect(
    params: dict[str, Any] | None, elastic: bool, pulleys: bool, zeta_cable: float
) -> tuple[int, float, FloatArray]:
    """Check the ``fem_cable`` effect: ``(elements, axial damping ratio, modal damping ratios)``.

    ``elements`` is the number of mass points per cable including both ends (the thesis's
    ``n_i`` of (2.34), as :meth:`cdpr.cables.fem.FemCable.between`), an integer >= 3 (two
    ends and at least one free point), default 10.  ``damping_ratio`` (-) defaults to the
    cable's; ``modal_damping`` are the ratios ``[zeta_x, zeta_y, zeta_z]`` of the diagonal
    damping (2.35) along the cable frame (out-of-plane, longitudinal, in-plane), default 0.
    """
    if params is None:
        return 0, zeta_cable, np.zeros(3)
    if elastic:
        raise ValueError(
            "effects.fem_cable: cannot be combined with effects.cable_elasticity (choose one cable model)"
        )
    if pulleys:
        raise ValueError(
            "effects.fem_cable: cannot be combined with effects.pulley_kinematics (the finite-element "
            "cable runs from the anchor point a_i; the point where it leaves a pulley moves)"
        )
    n = params.get("elements", 10)
    if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 3:
        raise ValueError(
            f"effects.fem_cable.elements: must be an integer >= 3 (mass points per cable including "
            f"both ends), got {n!r}"
        )
    try:
        zeta = float(params.get("damping_ratio", zeta_cable))
    except (TypeError, ValueError):
        raise ValueError("effects.fem_cable.damping_ratio: must be a number >= 0") from None
    if not (math.isfinite(zeta) and zeta >= 0):
        raise ValueError(f"effects.fem_cable.damping_ratio: must be >= 0, got {zeta}")
    try:
        modal = _vec(params.get("modal_damping", 0.0), (3,), "fem_cable.modal_damping")
    except (TypeError, ValueError) as exc:
        if "fem_cable" in str(exc):
            raise
        raise ValueError("effects.fem_cable.modal_damping: must be three numbers in [0, 1)") from None
    if np.any(modal < 0) or np.any(modal >= 1):
        raise ValueError(f"effects.fem_cable.modal_damping: ratios must be in [0, 1), got {modal.tolist()}")
    return int(n), zeta, modal


def _cov_from(params: dict[str, Any], n: int, key: str) -> FloatArray | None:
    if "noise_cov" in params:
        cov = _vec(params["noise_cov"], (n, n), f"{key}.noise_cov")
        if not np.allclose(cov, cov.T):
            raise ValueError(f"effects.{key}.noise_cov: must be symmetric")
        return cov
    if "noise_std" in params:
        std = _vec(params["noise_std"], (n,), f"{key}.noise_std")
        if np.any(std < 0):
            raise ValueError(f"effects.{key}.noise_std: must be >= 0")
        return np.diag(std**2)
    return None


@dataclass(frozen=True)
class PlantSensors:
    """Sensor models of the plant (from the ``encoder``, ``force_sensor``, ``imu`` effects)."""

    counts_per_rev: int = 0
    encoder_cov: FloatArray | None = None
    force_cov: FloatArray | None = None
    force_bias: FloatArray | None = None
    force: bool = False
    imu: bool = False
    imu_bias: FloatArray = field(default_factory=lambda: np.zeros(6))
    imu_cov: FloatArray | None = None


@dataclass(frozen=True)
class PlantParams:
    """Everything the plant integrates, as arrays: the *true* robot with its effects applied.

    Built by :meth:`from_robot`; SI units, frames as in :mod:`cdpr.kinematics`.
    """

    m: int
    cable_model: CableModel
    pulleys: bool
    mass: float
    inertia_c: FloatArray  # (3, 3) about the CoM, K_P
    com: FloatArray  # (3,) K_P
    gravity: float
    fixed_platform: bool
    a: FloatArray  # (m, 3) true anchors
    b: FloatArray  # (m, 3)
    pulley_radius: FloatArray
    pulley_axis: FloatArray
    pulley_ex: FloatArray
    pulley_ey: FloatArray
    rho: FloatArray  # (m,) true r_D / n, m/rad
    rho_nominal: FloatArray  # (m,) nominal r_D / n
    inertia_motor: FloatArray  # (m,) rotor + drum at the motor, kg m^2
    stiffness_motor: FloatArray  # (m,) k_M, N m/rad
    torque_limit: FloatArray  # (m,) N m
    EA: float
    damping_ratio: float
    friction: FrictionParams
    ext_start: FloatArray
    ext_end: FloatArray
    ext_wrench: FloatArray  # (k, 6)
    ext_rise: FloatArray  # (k,) s, length of the cosine ramps at both ends (0: a step)
    sensors: PlantSensors
    effects: tuple[str, ...]
    mu: float = 0.0  # linear density of the cables, kg/m
    fem_elements: int = 0  # mass points per finite-element cable (both ends included), 0: no FEM
    fem_modal_damping: FloatArray = field(default_factory=lambda: np.zeros(3))  # zeta_x, zeta_y, zeta_z

    @classmethod
    def from_robot(cls, robot: RobotConfig, rng: np.random.Generator | None = None) -> PlantParams:
        """True plant parameters: the robot file with ``robot.effects`` applied."""
        rng = rng or np.random.default_rng(0)
        eff = robot.effects
        _check_effects(eff)
        m = robot.m

        def get(name: str) -> dict[str, Any] | None:
            if name not in eff:
                return None
            return eff[name] or {}

        p = robot.platform
        mass = p.mass
        Ic = p.inertia_matrix.copy()
        com = p.com_vector.copy()
        pe = get("platform_error")
        if pe is not None:
            if "inertia_scale" in pe:
                sc = _vec(pe["inertia_scale"], (3,), "platform_error.inertia_scale")
                if np.any(sc <= 0):
                    raise ValueError("effects.platform_error.inertia_scale: must be > 0")
                w, V = np.linalg.eigh(Ic)
                Ic = (V * (w * sc)) @ V.T
            if "com_offset" in pe:
                com = com + _vec(pe["com_offset"], (3,), "platform_error.com_offset")
            mp = float(pe.get("payload_mass", 0.0))
            if not (math.isfinite(mp) and mp >= 0):
                raise ValueError("effects.platform_error.payload_mass: must be >= 0")
            if mp > 0:
                pos = _vec(
                    pe.get("payload_position", [0.0, 0.0, 0.0]), (3,), "platform_error.payload_position"
                )
                new_com = (mass * com + mp * pos) / (mass + mp)

                # parallel-axis theorem: both bodies about the new CoM
                def shift(d: FloatArray) -> FloatArray:
                    return float(d @ d) * np.eye(3) - np.outer(d, d)

                Ic = Ic + mass * shift(com - new_com) + mp * shift(pos - new_com)
                mass, com = mass + mp, new_com

        a = robot.a.copy()
        rho_nom = np.array(
            [d.radius / mo.gear_ratio for d, mo in zip(robot.drum_list, robot.motor_list, strict=True)]
        )
        rho = rho_nom.copy()
        ge = get("geometry_error")
        if ge is not None:
            if "anchor_offset" in ge:
                a = a + _vec(ge["anchor_offset"], (m, 3), "geometry_error.anchor_offset")
            if "anchor_std" in ge:
                a = a + rng.normal(0.0, float(ge["anchor_std"]), size=(m, 3))
            if "drum_radius_scale" in ge:
                sc = _vec(ge["drum_radius_scale"], (m,), "geometry_error.drum_radius_scale")
                if np.any(sc <= 0):
                    raise ValueError("effects.geometry_error.drum_radius_scale: must be > 0")
                rho = rho * sc
            if "drum_radius_std" in ge:
                rho = rho * (1.0 + rng.normal(0.0, float(ge["drum_radius_std"]), size=m))

        use_pulleys = "pulley_kinematics" in eff
        axes = robot.pulley_axes.copy()
        ref = np.where(np.abs(axes[:, 0:1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
        ex = ref - np.sum(ref * axes, axis=1, keepdims=True) * axes
        ex /= np.linalg.norm(ex, axis=1, keepdims=True)
        ey = np.cross(axes, ex)

        inertia_motor = np.array(
            [
                mo.rotor_inertia + d.inertia / mo.gear_ratio**2
                for d, mo in zip(robot.drum_list, robot.motor_list, strict=True)
            ]
        )
        if np.any(inertia_motor <= 0):
            raise ValueError("drivetrain inertia (rotor + drum) must be > 0 for the plant")
        dt_eff = get("drivetrain") or {}
        kM = _vec(dt_eff.get("stiffness", 0.0), (m,), "drivetrain.stiffness")
        tlim = _vec(
            dt_eff.get("torque_limit", [mo.peak_torque for mo in robot.motor_list]),
            (m,),
            "drivetrain.torque_limit",
        )
        if np.any(kM < 0) or np.any(tlim <= 0):
            raise ValueError("effects.drivetrain: stiffness must be >= 0 and torque_limit > 0")

        fr = friction_params_from_effect(get("friction"))
        ce = get("cable_elasticity")
        zeta = (
            robot.cable.damping_ratio
            if ce is None
            else float(ce.get("damping_ratio", robot.cable.damping_ratio))
        )
        if not (math.isfinite(zeta) and zeta >= 0):
            raise ValueError("effects.cable_elasticity.damping_ratio: must be >= 0")
        fem = get("fem_cable")
        fem_n, fem_zeta, fem_modal = _fem_effect(fem, ce is not None, use_pulleys, robot.cable.damping_ratio)
        if fem is not None:
            zeta = fem_zeta

        ev = (get("external_wrench") or {}).get("events", []) or []
        starts, ends, wr, rises = [], [], [], []
        for k, e in enumerate(ev):
            try:
                s0, s1 = float(e["start"]), float(e["end"])
                w6 = _vec(e["wrench"], (6,), f"external_wrench.events.{k}.wrench")
                rise = float(e.get("rise", 0.0))
            except (KeyError, TypeError, ValueError):
                raise ValueError(
                    f"effects.external_wrench.events.{k}: needs start, end and wrench [6] (and rise >= 0 s)"
                ) from None
            if not s1 > s0:
                raise ValueError(f"effects.external_wrench.events.{k}: end must be > start")
            if not (math.isfinite(rise) and 0.0 <= rise <= 0.5 * (s1 - s0)):
                raise ValueError(
                    f"effects.external_wrench.events.{k}.rise: must be in [0, (end - start)/2] s, got {rise}"
                )
            starts.append(s0)
            ends.append(s1)
            wr.append(w6)
            rises.append(rise)

        enc = get("encoder") or {}
        cpr = int(enc.get("counts_per_rev", 0))
        if cpr < 0:
            raise ValueError("effects.encoder.counts_per_rev: must be >= 0")
        fs = get("force_sensor")
        imu = get("imu")
        sensors = PlantSensors(
            counts_per_rev=cpr,
            encoder_cov=_cov_from(enc, m, "encoder"),
            force=fs is not None,
            force_cov=None if fs is None else _cov_from(fs, m, "force_sensor"),
            force_bias=None if fs is None else _vec(fs.get("bias", 0.0), (m,), "force_sensor.bias"),
            imu=imu is not None,
            imu_bias=np.zeros(6) if imu is None else _vec(imu.get("bias", 0.0), (6,), "imu.bias"),
            imu_cov=None if imu is None else _cov_from(imu, 6, "imu"),
        )
        return cls(
            m=m,
            cable_model="fem" if fem is not None else ("elastic" if ce is not None else "rigid"),
            pulleys=use_pulleys,
            mass=mass,
            inertia_c=Ic,
            com=com,
            gravity=robot.gravity,
            fixed_platform=p.fixed,
            a=a,
            b=robot.b.copy(),
            pulley_radius=robot.pulley_radii.copy() if use_pulleys else np.zeros(m),
            pulley_axis=axes,
            pulley_ex=ex,
            pulley_ey=ey,
            rho=rho,
            rho_nominal=rho_nom,
            inertia_motor=inertia_motor,
            stiffness_motor=kM,
            torque_limit=tlim,
            EA=robot.cable.axial_stiffness,
            damping_ratio=zeta,
            friction=fr,
            ext_start=np.asarray(starts, dtype=float),
            ext_end=np.asarray(ends, dtype=float),
            ext_wrench=np.asarray(wr, dtype=float).reshape(-1, 6),
            ext_rise=np.asarray(rises, dtype=float),
            sensors=sensors,
            effects=tuple(sorted(eff)),
            mu=robot.cable.linear_density,
            fem_elements=fem_n,
            fem_modal_damping=fem_modal,
        )


# ======================================================================================
# compiled kernels
# ======================================================================================
# Parameters are packed so that one call crosses the Python/numba boundary with few
# arguments: per-cable columns of ``cab`` and scalars in ``par``.
_CA, _CB, _CRC, _CAX, _CEX, _CEY = 0, 3, 6, 7, 10, 13
_CRHO, _CL0, _CJM, _CKM, _CDAMP = 16, 17, 18, 19, 20
_NCAB = 21
_PMASS, _PG, _PEA, _PFIXED, _PELASTIC, _PPULLEYS = 0, 1, 2, 3, 4, 5
_PVISC, _POMS, _PDELTA, _PDRIFT, _PWEPS, _PIC, _PCOM = 6, 7, 8, 9, 10, 11, 20
_NPAR = 23


@numba.njit(cache=True)
def _quat_to_R(q: FloatArray) -> FloatArray:
    w, x, y, z = q[0], q[1], q[2], q[3]
    R = np.empty((3, 3))
    R[0, 0] = 1 - 2 * (y * y + z * z)
    R[0, 1] = 2 * (x * y - w * z)
    R[0, 2] = 2 * (x * z + w * y)
    R[1, 0] = 2 * (x * y + w * z)
    R[1, 1] = 1 - 2 * (x * x + z * z)
    R[1, 2] = 2 * (y * z - w * x)
    R[2, 0] = 2 * (x * z - w * y)
    R[2, 1] = 2 * (y * z + w * x)
    R[2, 2] = 1 - 2 * (x * x + y * y)
    return R


@numba.njit(cache=True)
def _chol_solve(A: FloatArray, B: FloatArray) -> None:
    """Solve ``A X = B`` in place (``B`` becomes ``X``) for a small SPD ``A`` (destroyed)."""
    n = A.shape[0]
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= A[j, k] * A[j, k]
        d = math.sqrt(d)
        A[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= A[i, k] * A[j, k]
            A[i, j] = s / d
    for c in range(B.shape[1]):
        for i in range(n):
            s = B[i, c]
            for k in range(i):
                s -= A[i, k] * B[k, c]
            B[i, c] = s / A[i, i]
        for i in range(n - 1, -1, -1):
            s = B[i, c]
            for k in range(i + 1, n):
                s -= A[k, i] * B[k, c]
            B[i, c] = s / A[i, i]


@numba.njit(cache=True)
def _cables(
    y: FloatArray,
    R: FloatArray,
    cab: FloatArray,
    pulleys: bool,
    l: FloatArray,
    n: FloatArray,
    Rb: FloatArray,
    J: FloatArray,
) -> None:
    """Cable lengths ``l`` (m,), unit vectors ``n`` towards the frame (m, 3), ``R b`` (m, 3)
    and the Jacobian rows ``J_i = [-n_i, -(R b_i x n_i)]`` (2.13), written in place.

    Simplified model (2.6)--(2.7), or the pulley model (2.2)--(2.5) as in
    :func:`cdpr.kinematics.pulley_geometry`.
    """
    m = cab.shape[0]
    for i in range(m):
        bx, by, bz_ = cab[i, _CB], cab[i, _CB + 1], cab[i, _CB + 2]
        r0 = R[0, 0] * bx + R[0, 1] * by + R[0, 2] * bz_
        r1 = R[1, 0] * bx + R[1, 1] * by + R[1, 2] * bz_
        r2 = R[2, 0] * bx + R[2, 1] * by + R[2, 2] * bz_
        Rb[i, 0], Rb[i, 1], Rb[i, 2] = r0, r1, r2
        rc = cab[i, _CRC]
        if not pulleys or rc == 0.0:
            v0 = cab[i, _CA] - y[0] - r0
            v1 = cab[i, _CA + 1] - y[1] - r1
            v2 = cab[i, _CA + 2] - y[2] - r2
            li = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
            l[i] = li
            n0, n1, n2 = v0 / li, v1 / li, v2 / li
        else:
            B0, B1, B2 = y[0] + r0, y[1] + r1, y[2] + r2
            v0, v1, v2 = B0 - cab[i, _CA], B1 - cab[i, _CA + 1], B2 - cab[i, _CA + 2]
            z0, z1, z2 = cab[i, _CAX], cab[i, _CAX + 1], cab[i, _CAX + 2]
            bz = v0 * z0 + v1 * z1 + v2 * z2
            vx = v0 * cab[i, _CEX] + v1 * cab[i, _CEX + 1] + v2 * cab[i, _CEX + 2]
            vy = v0 * cab[i, _CEY] + v1 * cab[i, _CEY + 1] + v2 * cab[i, _CEY + 2]
            bxy = math.hypot(vx, vy)
            if bxy > 0:
                e0 = (vx * cab[i, _CEX] + vy * cab[i, _CEY]) / bxy
                e1 = (vx * cab[i, _CEX + 1] + vy * cab[i, _CEY + 1]) / bxy
                e2 = (vx * cab[i, _CEX + 2] + vy * cab[i, _CEY + 2]) / bxy
            else:
                e0, e1, e2 = cab[i, _CEX], cab[i, _CEX + 1], cab[i, _CEX + 2]
            d = math.hypot(bxy - rc, bz)
            lf = math.sqrt(max(d * d - rc * rc, 0.0))
            beta = math.pi - math.atan2(bz, bxy - rc) - math.acos(min(1.0, rc / d))
            cu = rc * (1.0 + math.cos(math.pi - beta))
            cz = rc * math.sin(math.pi - beta)
            u0 = cab[i, _CA] + cu * e0 + cz * z0 - B0
            u1 = cab[i, _CA + 1] + cu * e1 + cz * z1 - B1
            u2 = cab[i, _CA + 2] + cu * e2 + cz * z2 - B2
            nu = math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
            n0, n1, n2 = u0 / nu, u1 / nu, u2 / nu
            l[i] = lf + beta * rc
        n[i, 0], n[i, 1], n[i, 2] = n0, n1, n2
        J[i, 0], J[i, 1], J[i, 2] = -n0, -n1, -n2
        J[i, 3] = -(r1 * n2 - r2 * n1)
        J[i, 4] = -(r2 * n0 - r0 * n2)
        J[i, 5] = -(r0 * n1 - r1 * n0)


@numba.njit(cache=True)
def _body(R: FloatArray, par: FloatArray, M: FloatArray, cw: FloatArray, H: FloatArray) -> None:
    """Mass matrix ``M`` (2.29) at the origin, world CoM offset ``c_w`` and the inertia ``H``
    about the origin (2.31), written in place (:func:`cdpr.dynamics._body_kernel`)."""
    _body_kernel(R, par[_PMASS], par[_PIC : _PIC + 9].reshape((3, 3)), par[_PCOM : _PCOM + 3], M, cw, H)


@numba.njit(cache=True)
def _friction(omega: float, direction: float, par: FloatArray, tau_c: float, tau_s: float) -> float:
    """Sliding friction torque with the direction frozen at the start of the step.

    ``b omega + direction * level(|omega|)`` where ``level`` is the Stribeck curve of
    :func:`cdpr.drivetrain.sliding_friction`: evaluating the sign at every Runge--Kutta
    stage instead would let a drum coast for ever at a speed where the stages' signs
    alternate.  ``direction`` is ``sign(omega)``, or at break-away the sign of the
    driving torque.
    """
    if direction == 0.0:
        return par[_PVISC] * omega
    a = abs(omega)
    # at rest the break-away level; moving, the (Stribeck) sliding level at |omega|
    level = tau_s if a == 0.0 else sliding_friction(a, 0.0, tau_c, tau_s, par[_POMS], par[_PDELTA])
    return par[_PVISC] * omega + direction * level


@numba.njit(cache=True)
def _reversed_speed(
    om_start: float, om_end: float, dt: float, inertia: float, tau_c: float, tau_s: float, par: FloatArray
) -> float:
    """The end speed (rad/s) of a drum whose speed reversed within a step of ``dt`` s that
    held its friction direction (``sign(om_start)``, or the drive's at break-away).

    After the crossing (the last ``|om_end| / (|om_start| + |om_end|)`` of the step, the
    speed taken linear) the held direction pushed the drum on with the friction level
    instead of braking it: twice that impulse comes off the end speed, the level the
    Stribeck curve's at the mean speed since the crossing.  If that is more than the speed
    gained, the drum stopped (0; the next step decides whether it sticks).  Stopping every
    reversed drum instead loses up to a step's worth of its acceleration at each reversal:
    on the MiCaRoSi at the 0.125 ms step, 0.014 deg of platform rotation 20 ms after a
    100 N push whose transient reverses the drums (measured against 1/32 of the step).
    """
    after = abs(om_end) / (abs(om_start) + abs(om_end)) * dt
    level = sliding_friction(0.5 * abs(om_end), 0.0, tau_c, tau_s, par[_POMS], par[_PDELTA])
    left = abs(om_end) - 2.0 * level * after / inertia
    return math.copysign(left, om_end) if left > 0.0 else 0.0


# a stuck drum on a taut rigid cable: its inertia is taken this many times larger, so the
# platform along that cable is held (a regularised stick constraint that stays solvable
# when the stuck cables over-constrain the platform)
_STICK_INERTIA = 1e6


@numba.njit(cache=True)
def _rhs(
    t: float,
    y: FloatArray,
    tau: FloatArray,
    elastic: bool,
    sw: FloatArray,
    cab: FloatArray,
    par: FloatArray,
    sched: FloatArray,
    ext: FloatArray,
    out: FloatArray,
) -> FloatArray:
    """Time derivative of the plant state ``y``; writes the tensions (m,) and the platform
    acceleration ``[r_ddot, omega_dot]`` into ``out``.

    ``sw[0, i] = 1`` marks a taut rigid cable, ``sw[1, i] = 1`` a drum held by stiction,
    ``sw[2, i]`` the direction of its sliding friction (all decided at the start of the
    internal step).  Rigid cables: with the taut drums slaved to their cables
    (``l_ddot = -rho theta_ddot``), the winch (4.30) gives
    ``f = (tau - tau_f - k_M theta)/rho + (i/rho^2) l_ddot`` and the platform (2.28)
    ``(M + sum J^T (i/rho^2) J) xdd = g_w - C xdot - sum J^T [(tau - tau_f - k_M theta)/rho
    + (i/rho^2) J_dot xdot]``.
    """
    m = cab.shape[0]
    fixed = par[_PFIXED] > 0.5
    pulleys = par[_PPULLEYS] > 0.5
    mass, g = par[_PMASS], par[_PG]
    dy = np.zeros(y.shape[0])
    R = _quat_to_R(y[3:7])
    l = np.empty(m)
    n = np.empty((m, 3))
    Rb = np.empty((m, 3))
    J = np.empty((m, 6))
    _cables(y, R, cab, pulleys, l, n, Rb, J)
    M = np.empty((6, 6))
    cw = np.empty(3)
    H = np.empty((3, 3))
    _body(R, par, M, cw, H)
    v0, v1, v2 = y[7], y[8], y[9]
    w0, w1, w2 = y[10], y[11], y[12]
    # gravity wrench about the origin minus the velocity terms of (2.30), plus external
    oc0, oc1, oc2 = w1 * cw[2] - w2 * cw[1], w2 * cw[0] - w0 * cw[2], w0 * cw[1] - w1 * cw[0]
    ooc0, ooc1, ooc2 = w1 * oc2 - w2 * oc1, w2 * oc0 - w0 * oc2, w0 * oc1 - w1 * oc0
    Ho0 = H[0, 0] * w0 + H[0, 1] * w1 + H[0, 2] * w2
    Ho1 = H[1, 0] * w0 + H[1, 1] * w1 + H[1, 2] * w2
    Ho2 = H[2, 0] * w0 + H[2, 1] * w1 + H[2, 2] * w2
    fz = -mass * g
    bias = np.empty((6, 1))
    bias[0, 0] = -mass * ooc0
    bias[1, 0] = -mass * ooc1
    bias[2, 0] = fz - mass * ooc2
    bias[3, 0] = cw[1] * fz - (w1 * Ho2 - w2 * Ho1)
    bias[4, 0] = -cw[0] * fz - (w2 * Ho0 - w0 * Ho2)
    bias[5, 0] = -(w0 * Ho1 - w1 * Ho0)
    wext = np.zeros(6)
    for k in range(ext.shape[0]):
        if ext[k, 0] <= t < ext[k, 1]:
            # cosine ramps of length ext[k, 8] at both ends (a step when 0)
            scale = 1.0
            rise = ext[k, 8]
            if rise > 0.0:
                edge = min(t - ext[k, 0], ext[k, 1] - t)
                if edge < rise:
                    scale = 0.5 - 0.5 * math.cos(math.pi * edge / rise)
            for j in range(6):
                wext[j] += scale * ext[k, 2 + j]
    for j in range(6):
        bias[j, 0] += wext[j]
    ldot = np.empty(m)
    for i in range(m):
        ldot[i] = J[i, 0] * v0 + J[i, 1] * v1 + J[i, 2] * v2 + J[i, 3] * w0 + J[i, 4] * w1 + J[i, 5] * w2
    tau_c, tau_s = schedule_levels(t, sched[:, 0], sched[:, 1], sched[:, 2], par[_PDRIFT])
    th = y[13 : 13 + m]
    om = y[13 + m : 13 + 2 * m]
    f = np.zeros(m)
    thdd = np.zeros(m)
    fr = np.zeros(m)
    p_damp = 0.0
    p_wound = 0.0
    xdd = np.zeros(6)
    if elastic:
        for i in range(m):
            rho = cab[i, _CRHO]
            Li = cab[i, _CL0] - rho * th[i]
            s = l[i] - Li
            if s > 0.0:
                fk = par[_PEA] / Li * s
                sdot = ldot[i] + rho * om[i]
                fi = fk + cab[i, _CDAMP] * sdot
                if fi < 0.0:
                    fi = 0.0
                f[i] = fi
                p_damp += (fi - fk) * sdot
                # strain energy carried onto the drum with the wound rope
                p_wound += 0.5 * fk * (s / Li) * rho * om[i]
        if not fixed:
            for k in range(6):
                acc = bias[k, 0]
                for i in range(m):
                    acc -= J[i, k] * f[i]
                bias[k, 0] = acc
            _chol_solve(M, bias)
            for k in range(6):
                xdd[k] = bias[k, 0]
        for i in range(m):
            drive = tau[i] - cab[i, _CRHO] * f[i] - cab[i, _CKM] * th[i]
            if sw[1, i] > 0.5:
                fr[i] = drive
            else:
                fr[i] = _friction(om[i], sw[2, i], par, tau_c, tau_s)
                thdd[i] = (drive - fr[i]) / cab[i, _CJM]
    else:
        # velocity-product term of the straight segment: l_ddot = J xdd + jd
        jd = np.empty(m)
        for i in range(m):
            c0 = w1 * Rb[i, 2] - w2 * Rb[i, 1]
            c1 = w2 * Rb[i, 0] - w0 * Rb[i, 2]
            c2 = w0 * Rb[i, 1] - w1 * Rb[i, 0]
            Bd0, Bd1, Bd2 = v0 + c0, v1 + c1, v2 + c2
            a0, a1, a2 = w1 * c2 - w2 * c1, w2 * c0 - w0 * c2, w0 * c1 - w1 * c0
            nB = n[i, 0] * Bd0 + n[i, 1] * Bd1 + n[i, 2] * Bd2
            jd[i] = (
                -(n[i, 0] * a0 + n[i, 1] * a1 + n[i, 2] * a2)
                + (Bd0 * Bd0 + Bd1 * Bd1 + Bd2 * Bd2 - nB * nB) / l[i]
            )
            if sw[1, i] < 0.5:
                fr[i] = _friction(om[i], sw[2, i], par, tau_c, tau_s)
        if fixed:
            for i in range(m):
                if sw[0, i] > 0.5:
                    # the platform cannot move: the winch alone sets the tension (a stuck
                    # drum's friction carries nothing then)
                    f[i] = (tau[i] - fr[i] - cab[i, _CKM] * th[i]) / cab[i, _CRHO]
                    if sw[1, i] > 0.5:
                        f[i] = (tau[i] - cab[i, _CKM] * th[i]) / cab[i, _CRHO]
        else:
            # every taut drum moves with its cable: reflect the drum inertia onto the
            # platform, (M + sum J^T (i/rho^2) J) xdd = bias - sum J^T [(tau - tau_f -
            # k theta)/rho + (i/rho^2) jd] -- one 6x6 solve.  A stuck drum's friction
            # cancels its motor and stiffness torques and its inertia is _STICK_INERTIA
            # times larger: it holds its cable (theta_ddot ~ 0).
            A6 = M.copy()
            rhs6 = bias.copy()
            ups = np.zeros(m)
            mds = np.zeros(m)
            for i in range(m):
                if sw[0, i] < 0.5:
                    continue
                rho = cab[i, _CRHO]
                md = cab[i, _CJM] / (rho * rho)
                if sw[1, i] > 0.5:
                    md *= _STICK_INERTIA
                    ups[i] = 0.0
                else:
                    ups[i] = (tau[i] - fr[i] - cab[i, _CKM] * th[i]) / rho
                mds[i] = md
                u = ups[i] + md * jd[i]
                for k in range(6):
                    rhs6[k, 0] -= J[i, k] * u
                    for q in range(6):
                        A6[k, q] += md * J[i, k] * J[i, q]
            _chol_solve(A6, rhs6)
            for k in range(6):
                xdd[k] = rhs6[k, 0]
            for i in range(m):
                if sw[0, i] > 0.5:
                    ldd = jd[i]
                    for k in range(6):
                        ldd += J[i, k] * xdd[k]
                    f[i] = ups[i] + mds[i] * ldd
        for i in range(m):
            rho = cab[i, _CRHO]
            kth = cab[i, _CKM] * th[i]
            if sw[0, i] > 0.5:
                if sw[1, i] > 0.5:
                    # holding friction: what the drum needs to stay still under the cable
                    fr[i] = tau[i] - kth - rho * f[i]
                else:
                    # the drum follows the cable: L_ddot = l_ddot with L = L0 - rho theta
                    ldd = jd[i]
                    for k in range(6):
                        ldd += J[i, k] * xdd[k]
                    thdd[i] = -ldd / rho
            elif sw[1, i] > 0.5:
                fr[i] = tau[i] - kth
            else:
                thdd[i] = (tau[i] - fr[i] - kth) / cab[i, _CJM]
    if not fixed:
        dy[0], dy[1], dy[2] = v0, v1, v2
        for k in range(6):
            dy[7 + k] = xdd[k]
        # quaternion: q_dot = 1/2 [0, omega] (x) q (omega in the world frame)
        q0, q1, q2, q3 = y[3], y[4], y[5], y[6]
        dy[3] = 0.5 * (-w0 * q1 - w1 * q2 - w2 * q3)
        dy[4] = 0.5 * (w0 * q0 + w1 * q3 - w2 * q2)
        dy[5] = 0.5 * (w1 * q0 + w2 * q1 - w0 * q3)
        dy[6] = 0.5 * (w2 * q0 + w0 * q2 - w1 * q1)
    p_motor = 0.0
    p_fric = 0.0
    for i in range(m):
        dy[13 + i] = om[i]
        dy[13 + m + i] = thdd[i]
        p_motor += tau[i] * om[i]
        p_fric += fr[i] * om[i]
    base = 13 + 2 * m
    dy[base + 0] = p_motor
    dy[base + 1] = p_fric
    dy[base + 2] = p_damp
    dy[base + 3] = wext[0] * v0 + wext[1] * v1 + wext[2] * v2 + wext[3] * w0 + wext[4] * w1 + wext[5] * w2
    dy[base + 4] = p_wound
    for i in range(m):
        out[i] = f[i]
    for k in range(6):
        out[m + k] = xdd[k]
    return dy


@numba.njit(cache=True)
def _impulse(
    y: FloatArray,
    sel: FloatArray,
    drum_free: FloatArray,
    unilateral: FloatArray,
    cab: FloatArray,
    par: FloatArray,
    J: FloatArray,
    M: FloatArray,
) -> float:
    """Inelastic velocity projection onto ``J_i xdot + rho_i omega_i = 0`` for cables in ``sel``.

    A cable that turns taut catches its drum, a drum that sticks stops its cable: the
    impulses ``lambda`` solve ``(J M^-1 J^T + diag(rho^2 / i)) lambda = J xdot + rho omega``
    over all selected cables together (the drum term only where ``drum_free``).  A
    ``unilateral`` cable whose impulse would be negative is separating: it is dropped
    and the rest solved again.  Returns the kinetic energy lost (J).
    """
    m = cab.shape[0]
    fixed = par[_PFIXED] > 0.5
    e0 = 0.0
    for i in range(6):
        for j in range(6):
            e0 += 0.5 * y[7 + i] * M[i, j] * y[7 + j] * (0.0 if fixed else 1.0)
    for i in range(m):
        e0 += 0.5 * cab[i, _CJM] * y[13 + m + i] ** 2
    X = np.zeros((6, m))
    if not fixed:
        Mc = M.copy()
        for k in range(6):
            for i in range(m):
                X[k, i] = J[i, k]
        _chol_solve(Mc, X)
    use = sel.copy()
    for _attempt in range(m + 1):
        idx = np.empty(m, dtype=np.int64)
        ns = 0
        for i in range(m):
            if use[i] > 0.5:
                idx[ns] = i
                ns += 1
        if ns == 0:
            return 0.0
        A = np.zeros((ns, ns))
        rhs = np.zeros((ns, 1))
        for p in range(ns):
            i = idx[p]
            s = cab[i, _CRHO] * y[13 + m + i]
            for k in range(6):
                s += J[i, k] * y[7 + k]
            rhs[p, 0] = s
            for qq in range(ns):
                acc = 0.0
                for k in range(6):
                    acc += J[i, k] * X[k, idx[qq]]
                A[p, qq] = acc
            A[p, p] += cab[i, _CRHO] ** 2 / (cab[i, _CJM] * (1.0 if drum_free[i] > 0.5 else _STICK_INERTIA))
        _chol_solve(A, rhs)
        dropped = False
        for p in range(ns):
            if unilateral[idx[p]] > 0.5 and rhs[p, 0] < 0.0:
                use[idx[p]] = 0.0
                dropped = True
        if not dropped:
            break
    for k in range(6):
        for p in range(ns):
            y[7 + k] -= X[k, idx[p]] * rhs[p, 0]
    for p in range(ns):
        i = idx[p]
        if drum_free[i] > 0.5:
            y[13 + m + i] -= cab[i, _CRHO] * rhs[p, 0] / cab[i, _CJM]
        else:
            y[13 + m + i] = 0.0
    e1 = 0.0
    for i in range(6):
        for j in range(6):
            e1 += 0.5 * y[7 + i] * M[i, j] * y[7 + j] * (0.0 if fixed else 1.0)
    for i in range(m):
        e1 += 0.5 * cab[i, _CJM] * y[13 + m + i] ** 2
    return e0 - e1


@numba.njit(cache=True)
def _geometry(y: FloatArray, cab: FloatArray, par: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Cable lengths (m,), Jacobian (m, 6) and mass matrix (6, 6) at state ``y``."""
    m = cab.shape[0]
    R = _quat_to_R(y[3:7])
    l = np.empty(m)
    n = np.empty((m, 3))
    Rb = np.empty((m, 3))
    J = np.empty((m, 6))
    _cables(y, R, cab, par[_PPULLEYS] > 0.5, l, n, Rb, J)
    M = np.empty((6, 6))
    cw = np.empty(3)
    H = np.empty((3, 3))
    _body(R, par, M, cw, H)
    return l, J, M


@numba.njit(cache=True)
def _advance(
    y: FloatArray,
    t: float,
    dt: float,
    nsteps: int,
    tau: FloatArray,
    cab: FloatArray,
    par: FloatArray,
    sched: FloatArray,
    ext: FloatArray,
    sw: FloatArray,
    out: FloatArray,
) -> float:
    """Advance the plant by ``nsteps`` RK4 steps of ``dt`` with motor torques ``tau`` held.

    At the start of every step the switching state ``sw`` is decided: which rigid cables
    are taut (geometrically stretched and pulling -- an active-set loop releases cables
    whose tension would be negative), which drums stick (speed inside the Karnopp window
    ``omega_eps`` and holding torque within the break-away level: ``sign*`` of (3.7)),
    and the direction of each sliding drum's friction.  A drum whose speed reversed within
    a step passed through zero there: the friction's impulse after the crossing is turned
    round (:func:`_reversed_speed`; the kinetic energy removed is booked as friction
    work), or, if that impulse exceeds what it gained, it stopped and the next step
    decides whether it sticks.  Velocity
    jumps where a cable catches its drum or a drum sticks on a taut cable are inelastic
    impulses.  Updates ``y`` and ``sw`` in place; ``out`` receives the final tensions and
    platform acceleration; returns the energy lost in impulses (J).
    """
    m = cab.shape[0]
    elastic = par[_PELASTIC] > 0.5
    weps = par[_PWEPS]
    base = 13 + 2 * m
    lost = 0.0
    om_start = np.empty(m)
    for step in range(nsteps):
        ts = t + step * dt
        tau_c, tau_s = schedule_levels(ts, sched[:, 0], sched[:, 1], sched[:, 2], par[_PDRIFT])
        if elastic:
            # the tensions at the step start decide which drums stick
            for i in range(m):
                sw[1, i] = 0.0
                sw[2, i] = 0.0
            k1 = _rhs(ts, y, tau, True, sw, cab, par, sched, ext, out)
            for i in range(m):
                om = y[13 + m + i]
                drive = tau[i] - cab[i, _CRHO] * out[i] - cab[i, _CKM] * y[13 + i]
                if abs(om) >= weps or tau_s == 0.0:
                    sw[2, i] = 1.0 if om > 0.0 else (-1.0 if om < 0.0 else 0.0)
                elif abs(drive) <= tau_s:
                    sw[1, i] = 1.0
                    y[13 + m + i] = 0.0
                else:  # break-away: friction at the static level against the drive
                    sw[2, i] = 1.0 if drive > 0.0 else -1.0
            k1 = _rhs(ts, y, tau, True, sw, cab, par, sched, ext, out)
        else:
            l, J, M = _geometry(y, cab, par)
            catch = np.zeros(m)
            for i in range(m):
                Li = cab[i, _CL0] - cab[i, _CRHO] * y[13 + i]
                was = sw[0, i] > 0.5
                sw[0, i] = 1.0 if l[i] >= Li - 1e-12 else 0.0
                if sw[0, i] > 0.5 and not was:
                    catch[i] = 1.0
                om = y[13 + m + i]
                slow = abs(om) < weps and tau_s > 0.0
                sw[1, i] = 1.0 if slow else 0.0
                sw[2, i] = 0.0 if slow else (1.0 if om > 0.0 else (-1.0 if om < 0.0 else 0.0))
            # active set: release cables that would push, unstick drums past break-away
            k1 = _rhs(ts, y, tau, False, sw, cab, par, sched, ext, out)
            for _it in range(2 * m + 2):
                worst = -1
                worst_f = 0.0
                for i in range(m):
                    if sw[0, i] > 0.5 and out[i] < worst_f:
                        worst, worst_f = i, out[i]
                changed = False
                if worst >= 0:
                    sw[0, worst] = 0.0
                    catch[worst] = 0.0
                    changed = True
                else:
                    for i in range(m):
                        if sw[1, i] > 0.5:
                            hold = tau[i] - cab[i, _CKM] * y[13 + i]
                            if sw[0, i] > 0.5:
                                hold -= cab[i, _CRHO] * out[i]
                            if abs(hold) > tau_s:
                                sw[1, i] = 0.0
                                sw[2, i] = 1.0 if hold > 0.0 else -1.0
                                changed = True
                if not changed:
                    break
                k1 = _rhs(ts, y, tau, False, sw, cab, par, sched, ext, out)
            # impulses: a cable that caught its drum, a drum that sticks on a taut cable --
            # projected onto the constraints of every taut cable at once
            need = False
            for i in range(m):
                if sw[0, i] > 0.5 and (catch[i] > 0.5 or (sw[1, i] > 0.5 and y[13 + m + i] != 0.0)):
                    need = True
                if sw[0, i] < 0.5 and sw[1, i] > 0.5:
                    y[13 + m + i] = 0.0  # a stuck drum without load simply stops
            if need:
                sel = np.zeros(m)
                free = np.zeros(m)
                for i in range(m):
                    if sw[0, i] > 0.5:
                        sel[i] = 1.0
                        free[i] = 0.0 if sw[1, i] > 0.5 else 1.0
                lost += _impulse(y, sel, free, catch, cab, par, J, M)
                for i in range(m):
                    if sw[1, i] > 0.5:
                        y[13 + m + i] = 0.0
                k1 = _rhs(ts, y, tau, False, sw, cab, par, sched, ext, out)
        # classical RK4 with the switching state held (k1 at the step start)
        for i in range(m):
            om_start[i] = y[13 + m + i]
        k2 = _rhs(ts + 0.5 * dt, y + 0.5 * dt * k1, tau, elastic, sw, cab, par, sched, ext, out)
        k3 = _rhs(ts + 0.5 * dt, y + 0.5 * dt * k2, tau, elastic, sw, cab, par, sched, ext, out)
        k4 = _rhs(ts + dt, y + dt * k3, tau, elastic, sw, cab, par, sched, ext, out)
        for k in range(y.shape[0]):
            y[k] += dt / 6.0 * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k])
        qn = math.sqrt(y[3] ** 2 + y[4] ** 2 + y[5] ** 2 + y[6] ** 2)
        for k in range(3, 7):
            y[k] /= qn
        # a drum whose friction direction no longer matches its speed reversed in the step
        for i in range(m):
            if tau_s > 0.0 and sw[2, i] != 0.0 and (elastic or sw[0, i] < 0.5):
                om = y[13 + m + i]
                if om * sw[2, i] < 0.0:
                    new = _reversed_speed(om_start[i], om, dt, cab[i, _CJM], tau_c, tau_s, par)
                    y[base + 1] += 0.5 * cab[i, _CJM] * (om * om - new * new)
                    y[13 + m + i] = new
        if not elastic:
            # taut drums follow their cables exactly (no drift of the constraint)
            l, J, M = _geometry(y, cab, par)
            for i in range(m):
                if sw[0, i] > 0.5:
                    rho = cab[i, _CRHO]
                    y[13 + i] = (cab[i, _CL0] - l[i]) / rho
                    ld = 0.0
                    for k in range(6):
                        ld += J[i, k] * y[7 + k]
                    y[13 + m + i] = -ld / rho
    # tensions and accelerations at the end state, for the sensors
    _rhs(t + nsteps * dt, y, tau, elastic, sw, cab, par, sched, ext, out)
    return lost


# --- finite-element cables ------------------------------------------------------------
# per-cable outputs of the FEM step (``fout``): mean forces of the last internal step
_FA, _FB, _FQ = 0, 3, 6  # force on the anchor (3), force on the platform (3), length force dV/dL
_NFOUT = 7
# statistics of the coupled step (``fstat``): coupling iterations, unconverged steps, cable
# Newton failures
_COUPLE_MAXIT = 30
_COUPLE_TOL = 1e-12  # m: change of the end positions between coupling iterations


@numba.njit(cache=True)
def _fem_length_force(
    x0: FloatArray, x1: FloatArray, rest0: FloatArray, rest1: FloatArray, fpar: FloatArray
) -> float:
    """``dV/dL`` (N) of a cable over a step, its segments scaled together with the free length.

    The force conjugate to the free length ``L`` in the discrete-gradient step of
    :func:`cdpr.cables._kernels.dg_step`: per segment the rest-length quotient of the strain
    energy plus the axial dashpot's share, weighted by the segment's part of ``L`` -- the
    same terms whose sum the kernel reports as the length work, so that the drum's work
    ``-rho dV/dL dtheta`` is exactly the work the cable receives.  For ``x0 = x1`` and
    ``rest0 = rest1`` it is the static ``dV/dL = -sum T_s (1 + eps_s/2) L_s / L`` (negative:
    a taut cable pulls its drum).
    """
    n = x0.shape[0]
    EA = fpar[kern.P_EA]
    slack = fpar[kern.P_SLACK] > 0.5
    cax = fpar[kern.P_CAX]
    h = fpar[kern.P_H]
    num = 0.0
    den = 0.0
    for s in range(n - 1):
        a0 = x0[s + 1, 0] - x0[s, 0]
        a1 = x0[s + 1, 1] - x0[s, 1]
        a2 = x0[s + 1, 2] - x0[s, 2]
        b0 = x1[s + 1, 0] - x1[s, 0]
        b1 = x1[s + 1, 1] - x1[s, 1]
        b2 = x1[s + 1, 2] - x1[s, 2]
        l0 = math.sqrt(a0 * a0 + a1 * a1 + a2 * a2)
        l1 = math.sqrt(b0 * b0 + b1 * b1 + b2 * b2)
        L0, L1 = rest0[s], rest1[s]
        q = kern._rest_quotient(l0, l1, L0, L1, EA, slack)
        Lbar = 0.5 * (L0 + L1)
        if cax > 0.0:
            u0, u1, u2 = a0 + b0, a1 + b1, a2 + b2
            lm = 0.5 * math.sqrt(u0 * u0 + u1 * u1 + u2 * u2)
            lam = lm / Lbar
            rate = (0.5 / lm) * (u0 * (b0 - a0) + u1 * (b1 - a1) + u2 * (b2 - a2))
            erate = (rate - lam * (L1 - L0)) / (h * Lbar)
            q -= cax * erate * lam
        num += q * Lbar
        den += Lbar
    return num / den


@numba.njit(cache=True)
def _ext_wrench(t: float, ext: FloatArray, w: FloatArray) -> None:
    """External wrench at time ``t`` (world, about the platform origin) into ``w`` (6,);
    the events and cosine ramps of the ``external_wrench`` effect, as in :func:`_rhs`."""
    for j in range(6):
        w[j] = 0.0
    for k in range(ext.shape[0]):
        if ext[k, 0] <= t < ext[k, 1]:
            scale = 1.0
            rise = ext[k, 8]
            if rise > 0.0:
                edge = min(t - ext[k, 0], ext[k, 1] - t)
                if edge < rise:
                    scale = 0.5 - 0.5 * math.cos(math.pi * edge / rise)
            for j in range(6):
                w[j] += scale * ext[k, 2 + j]


@numba.njit(cache=True)
def _cross(a: FloatArray, b: FloatArray, out: FloatArray) -> None:
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@numba.njit(cache=True)
def _advance_fem(
    y: FloatArray,
    t: float,
    dt: float,
    nsteps: int,
    tau: FloatArray,
    cab: FloatArray,
    par: FloatArray,
    sched: FloatArray,
    ext: FloatArray,
    sw: FloatArray,
    out: FloatArray,
    X: FloatArray,
    V: FloatArray,
    nmass: FloatArray,
    rref: FloatArray,
    Lref: FloatArray,
    Cm: FloatArray,
    wA: FloatArray,
    wB: FloatArray,
    fpar: FloatArray,
    fout: FloatArray,
    pred: FloatArray,
    fstat: FloatArray,
) -> None:
    """Advance the plant with finite-element cables by ``nsteps`` implicit steps of ``dt``.

    Every step is the implicit midpoint rule on the whole system -- platform, drums and the
    lumped-mass cables (2.33)--(2.36) -- solved by a fixed-point (block Gauss--Seidel)
    iteration on the end-of-step velocities of the platform and the drums:

    1. from the iterate, the end-of-step platform pose (centre of mass ``r_c1 = r_c0 + dt
       v_mid``, attitude ``R1 = R0 cay(dt Omega_mid)``, ``Omega`` in ``K_P``), the platform
       points ``B_i1 = r_c1 + R1 (b_i - c)`` and the drum angles ``theta_1 = theta_0 + dt
       omega_mid``, hence the free lengths ``L = L_0 - rho theta`` and the segments' rest
       lengths (all scaled by ``L / L_ref``);
    2. per cable one discrete-gradient step (:func:`cdpr.cables._kernels.dg_step`) with
       the anchor fixed at ``a_i`` and the end at ``B_i1``: the mean force ``F_i`` on the
       platform over the step and the length force ``Q_i = dV/dL`` (:func:`_fem_length_force`);
    3. the platform's midpoint Newton--Euler equations about its centre of mass,
       ``m (v_c1 - v_c0) = dt (m g + sum F_i + F_ext)``, ``I_c (Omega_1 - Omega_0) + dt
       Omega_mid x I_c Omega_mid = dt M``, with every force's moment taken as ``(b - c) x
       (R0^T + R1^T) F / 2`` -- for the Cayley update this makes the moment's work exactly
       ``F . (B_1 - B_0)``, the support work of the cable step -- and the drums' midpoint
       winch equations ``i_M (omega_1 - omega_0) = dt (tau - tau_f - k_M theta_mid + rho Q)``;

    repeated until the end positions move less than ``_COUPLE_TOL``.  The energy exchanged
    between the parts then cancels exactly: the platform receives ``F . dB``, the cable
    ``-F . dB`` as support work, the drum ``rho Q dtheta`` and the cable ``Q dL = -rho Q
    dtheta`` as length work, and the discrete-gradient step balances the cable's energy;
    what remains is the coupling tolerance and round-off.  Stick/slip of the drums and the
    friction direction are decided at the step start, as for the elastic cables, from the
    static length force.  ``X, V`` (m, n, 3) are the node states, updated in place; ``pred``
    (6 + m) the previous step's accelerations (the predictor of the iteration); ``fout``
    (m, 7) receives the last step's mean end forces and length forces; ``fstat`` counts
    coupling iterations, steps that missed the coupling tolerance, cable steps whose
    Newton iteration missed its tolerance, and steps.
    """
    m = cab.shape[0]
    n = X.shape[1]
    fixed = par[_PFIXED] > 0.5
    mass, g = par[_PMASS], par[_PG]
    Ic = par[_PIC : _PIC + 9].reshape((3, 3)).copy()
    c = par[_PCOM : _PCOM + 3].copy()
    Icinv = np.linalg.inv(Ic)
    weps = par[_PWEPS]
    base = 13 + 2 * m
    free = np.ones(n)
    free[0] = 0.0
    free[n - 1] = 0.0
    fz = np.zeros((n, 3))
    Kz = np.zeros((n, 3, 3))
    drum = np.zeros(kern.N_DRUM)
    dout = np.zeros(2)
    sup = np.zeros((n, 3))
    stats = np.zeros(kern.N_STATS)
    Xt = np.empty((m, n, 3))
    Vt = np.empty((m, n, 3))
    rest0 = np.empty((m, n - 1))
    rest1 = np.empty((m, n - 1))
    bc = np.empty((m, 3))  # platform points about the CoM, K_P
    bmax = 0.0
    for i in range(m):
        for k in range(3):
            bc[i, k] = cab[i, _CB + k] - c[k]
        bmax = max(bmax, math.sqrt(bc[i, 0] ** 2 + bc[i, 1] ** 2 + bc[i, 2] ** 2))
    FB = np.zeros((m, 3))
    FA = np.zeros((m, 3))
    Q = np.zeros(m)
    diss = np.zeros(m)
    wext = np.zeros(6)
    th0 = np.empty(m)
    om0 = np.empty(m)
    th1 = np.empty(m)
    om1 = np.empty(m)
    om1n = np.empty(m)
    tf = np.zeros(m)
    vc0 = np.empty(3)
    vc1 = np.empty(3)
    vc1n = np.empty(3)
    Om0 = np.empty(3)
    Om1 = np.empty(3)
    Om1n = np.empty(3)
    Omm = np.empty(3)
    rc0 = np.empty(3)
    rc1 = np.empty(3)
    q1 = np.empty(4)
    tmp = np.empty(3)
    tmp2 = np.empty(3)
    Fb = np.empty(3)
    for step in range(nsteps):
        fstat[3] += 1.0
        ts = t + step * dt
        tm = ts + 0.5 * dt
        for i in range(m):
            fpar[i, kern.P_H] = dt
        # --- platform at the step start, about its centre of mass
        R0 = _quat_to_R(y[3:7])
        cw0 = R0 @ c
        w0 = y[10:13]
        _cross(w0, cw0, tmp)
        for k in range(3):
            rc0[k] = y[k] + cw0[k]
            vc0[k] = y[7 + k] + tmp[k]
        Om0[:] = R0.T @ w0
        # --- drums: stick/slip decided at the step start (the static length force)
        tau_c, tau_s = schedule_levels(ts, sched[:, 0], sched[:, 1], sched[:, 2], par[_PDRIFT])
        for i in range(m):
            rho = cab[i, _CRHO]
            th0[i] = y[13 + i]
            s0 = (cab[i, _CL0] - rho * th0[i]) / Lref[i]
            for s in range(n - 1):
                rest0[i, s] = rref[i, s] * s0
            sw[1, i] = 0.0
            sw[2, i] = 0.0
            om = y[13 + m + i]
            q0 = _fem_length_force(X[i], X[i], rest0[i], rest0[i], fpar[i])
            drive = tau[i] + rho * q0 - cab[i, _CKM] * th0[i]
            if abs(om) >= weps or tau_s == 0.0:
                sw[2, i] = 1.0 if om > 0.0 else (-1.0 if om < 0.0 else 0.0)
            elif abs(drive) <= tau_s:
                sw[1, i] = 1.0
                y[13 + m + i] = 0.0
            else:  # break-away: friction at the static level against the drive
                sw[2, i] = 1.0 if drive > 0.0 else -1.0
            om0[i] = y[13 + m + i]
        tau_c, tau_s = schedule_levels(tm, sched[:, 0], sched[:, 1], sched[:, 2], par[_PDRIFT])
        _ext_wrench(tm, ext, wext)
        # --- predictor: the previous step's accelerations
        for k in range(3):
            vc1[k] = vc0[k] + dt * pred[k]
            Om1[k] = Om0[k] + dt * pred[3 + k]
        for i in range(m):
            om1[i] = 0.0 if sw[1, i] > 0.5 else om0[i] + dt * pred[6 + i]
        if fixed:
            for k in range(3):
                vc1[k] = 0.0
                Om1[k] = 0.0
        converged = False
        R1 = R0.copy()
        for _it in range(_COUPLE_MAXIT):
            fstat[0] += 1.0
            # 1. end-of-step pose and drum angles from the iterate
            for k in range(3):
                rc1[k] = rc0[k] + 0.5 * dt * (vc0[k] + vc1[k])
                Omm[k] = 0.5 * (Om0[k] + Om1[k])
            if not fixed:
                a0, a1, a2 = 0.5 * dt * Omm[0], 0.5 * dt * Omm[1], 0.5 * dt * Omm[2]
                nq = 1.0 / math.sqrt(1.0 + a0 * a0 + a1 * a1 + a2 * a2)
                w_, x_, y_, z_ = y[3], y[4], y[5], y[6]
                q1[0] = (w_ - x_ * a0 - y_ * a1 - z_ * a2) * nq
                q1[1] = (w_ * a0 + x_ + y_ * a2 - z_ * a1) * nq
                q1[2] = (w_ * a1 - x_ * a2 + y_ + z_ * a0) * nq
                q1[3] = (w_ * a2 + x_ * a1 - y_ * a0 + z_) * nq
                R1 = _quat_to_R(q1)
            # 2. one discrete-gradient step per cable to those ends
            for i in range(m):
                rho = cab[i, _CRHO]
                th1[i] = th0[i] if sw[1, i] > 0.5 else th0[i] + 0.5 * dt * (om0[i] + om1[i])
                s1 = (cab[i, _CL0] - rho * th1[i]) / Lref[i]
                for s in range(n - 1):
                    rest1[i, s] = rref[i, s] * s1
                xt = Xt[i]
                for j in range(n):
                    for k in range(3):
                        xt[j, k] = X[i, j, k]
                for k in range(3):
                    xt[0, k] = cab[i, _CA + k]
                    if not fixed:
                        xt[n - 1, k] = (
                            rc1[k] + R1[k, 0] * bc[i, 0] + R1[k, 1] * bc[i, 1] + R1[k, 2] * bc[i, 2]
                        )
                kern.dg_step(X[i], V[i], xt, Vt[i], free, nmass[i], rest0[i], rest1[i], fpar[i], Cm[i],
                             wA[i], wB[i], fz, Kz, drum, dout, sup, stats)  # fmt: skip
                if stats[kern.S_OK] < 0.5:
                    fstat[2] += 1.0
                for k in range(3):
                    FA[i, k] = -sup[0, k]
                    FB[i, k] = -sup[n - 1, k]
                diss[i] = stats[kern.S_DINT]
                Q[i] = _fem_length_force(X[i], xt, rest0[i], rest1[i], fpar[i])
            # 3. platform and drums from the mean forces
            err = 0.0
            if not fixed:
                RbT = 0.5 * (R0.T + R1.T)
                Mb = np.zeros(3)
                F = np.zeros(3)
                F[2] = -mass * g
                for i in range(m):
                    for k in range(3):
                        F[k] += FB[i, k]
                    Fb[:] = RbT @ FB[i]
                    _cross(bc[i], Fb, tmp)
                    Mb += tmp
                # external wrench: the force at the origin (lever -c), the moment as it is
                for k in range(3):
                    F[k] += wext[k]
                    tmp2[k] = wext[k]
                Fb[:] = RbT @ tmp2
                _cross(-c, Fb, tmp)
                Mb += tmp
                for k in range(3):
                    tmp2[k] = wext[3 + k]
                Mb += RbT @ tmp2
                _cross(Omm, Ic @ Omm, tmp)
                Lm = Ic @ Om0 + dt * (Mb - tmp)
                Om1n[:] = Icinv @ Lm
                for k in range(3):
                    vc1n[k] = vc0[k] + dt / mass * F[k]
                    err = max(err, 0.5 * dt * abs(vc1n[k] - vc1[k]))
                    err = max(err, 0.5 * dt * bmax * abs(Om1n[k] - Om1[k]))
            for i in range(m):
                if sw[1, i] > 0.5:
                    om1n[i] = 0.0
                    continue
                rho = cab[i, _CRHO]
                omm = 0.5 * (om0[i] + om1[i])
                tf[i] = _friction(omm, sw[2, i], par, tau_c, tau_s)
                thm = 0.5 * (th0[i] + th1[i])
                om1n[i] = om0[i] + dt / cab[i, _CJM] * (tau[i] - tf[i] - cab[i, _CKM] * thm + rho * Q[i])
                err = max(err, 0.5 * dt * rho * abs(om1n[i] - om1[i]))
            if not fixed:
                for k in range(3):
                    vc1[k] = vc1n[k]
                    Om1[k] = Om1n[k]
            for i in range(m):
                om1[i] = om1n[i]
            if err <= _COUPLE_TOL:
                converged = True
                break
        if not converged:
            fstat[1] += 1.0
        # --- accept: platform (back to the origin and world rates), drums, cables, books
        w_ext = 0.0
        if not fixed:
            for k in range(3):
                rc1[k] = rc0[k] + 0.5 * dt * (vc0[k] + vc1[k])
                Omm[k] = 0.5 * (Om0[k] + Om1[k])
            a0, a1, a2 = 0.5 * dt * Omm[0], 0.5 * dt * Omm[1], 0.5 * dt * Omm[2]
            nq = 1.0 / math.sqrt(1.0 + a0 * a0 + a1 * a1 + a2 * a2)
            w_, x_, y_, z_ = y[3], y[4], y[5], y[6]
            q1[0] = (w_ - x_ * a0 - y_ * a1 - z_ * a2) * nq
            q1[1] = (w_ * a0 + x_ + y_ * a2 - z_ * a1) * nq
            q1[2] = (w_ * a1 - x_ * a2 + y_ + z_ * a0) * nq
            q1[3] = (w_ * a2 + x_ * a1 - y_ * a0 + z_) * nq
            qn = math.sqrt(q1[0] ** 2 + q1[1] ** 2 + q1[2] ** 2 + q1[3] ** 2)
            for k in range(4):
                q1[k] /= qn
            R1 = _quat_to_R(q1)
            # work of the external wrench as the platform received it
            RbT = 0.5 * (R0.T + R1.T)
            for k in range(3):
                tmp2[k] = wext[k]
            Fb[:] = RbT @ tmp2
            _cross(-c, Fb, tmp)
            for k in range(3):
                tmp2[k] = wext[3 + k]
            Mx = RbT @ tmp2
            for k in range(3):
                w_ext += wext[k] * (rc1[k] - rc0[k]) + dt * Omm[k] * (tmp[k] + Mx[k])
            cw1 = R1 @ c
            w1 = R1 @ Om1
            _cross(w1, cw1, tmp)
            vold = y[7:13].copy()
            for k in range(3):
                y[k] = rc1[k] - cw1[k]
                y[7 + k] = vc1[k] - tmp[k]
                y[10 + k] = w1[k]
            for k in range(4):
                y[3 + k] = q1[k]
            for k in range(6):
                out[m + k] = (y[7 + k] - vold[k]) / dt
            acc_c = (vc1[0] - vc0[0]) / dt, (vc1[1] - vc0[1]) / dt, (vc1[2] - vc0[2]) / dt
            for k in range(3):
                pred[k] = acc_c[k]
                pred[3 + k] = (Om1[k] - Om0[k]) / dt
        else:
            for k in range(6):
                out[m + k] = 0.0
        p_motor = 0.0
        p_fric = 0.0
        p_damp = 0.0
        for i in range(m):
            if sw[1, i] > 0.5:
                om1[i] = 0.0
                th1[i] = th0[i]
            else:
                th1[i] = th0[i] + 0.5 * dt * (om0[i] + om1[i])
            dth = th1[i] - th0[i]
            p_motor += tau[i] * dth
            p_fric += tf[i] * dth if sw[1, i] < 0.5 else 0.0
            pred[6 + i] = (om1[i] - om0[i]) / dt
            y[13 + i] = th1[i]
            y[13 + m + i] = om1[i]
            # a drum whose friction direction no longer matches its speed reversed in the step
            if tau_s > 0.0 and sw[2, i] != 0.0 and om1[i] * sw[2, i] < 0.0:
                new = _reversed_speed(om0[i], om1[i], dt, cab[i, _CJM], tau_c, tau_s, par)
                p_fric += 0.5 * cab[i, _CJM] * (om1[i] * om1[i] - new * new)
                y[13 + m + i] = new
            p_damp += diss[i]
            for j in range(n):
                for k in range(3):
                    X[i, j, k] = Xt[i, j, k]
                    V[i, j, k] = Vt[i, j, k]
            if not fixed:  # the end node sits on the accepted platform point
                for k in range(3):
                    X[i, n - 1, k] = y[k] + (R1[k, 0] * cab[i, _CB] + R1[k, 1] * cab[i, _CB + 1]
                                             + R1[k, 2] * cab[i, _CB + 2])  # fmt: skip
            fb = math.sqrt(FB[i, 0] ** 2 + FB[i, 1] ** 2 + FB[i, 2] ** 2)
            out[i] = fb
            sw[0, i] = 1.0 if fb > 0.0 else 0.0
            for k in range(3):
                fout[i, _FA + k] = FA[i, k]
                fout[i, _FB + k] = FB[i, k]
            fout[i, _FQ] = Q[i]
        y[base + 0] += p_motor
        y[base + 1] += p_fric
        y[base + 2] += p_damp
        y[base + 3] += w_ext


# ======================================================================================
# the Python side
# ======================================================================================
@dataclass(frozen=True)
class PlantMeasurement:
    """What the plant's sensors report at time ``t`` (s).

    Attributes
    ----------
    t : time in s
    motor_angle : (m,) encoder angles in rad (quantised and noisy per the ``encoder`` effect)
    motor_velocity : (m,) motor speeds in rad/s
    motor_torque : (m,) applied motor torques in N m (after saturation)
    cable_length : (m,) cable lengths in m as the drive computes them from the encoder with
        the *nominal* drum radius: ``l_home - (r_D/n) theta``
    cable_force : (m,) force-sensor readings in N, or ``None`` without the ``force_sensor`` effect
    imu : (6,) specific force in ``K_P`` (m/s^2) and angular velocity in ``K_P`` (rad/s)
        at the platform origin, with bias and noise, or ``None`` without the ``imu`` effect
    """

    t: float
    motor_angle: FloatArray
    motor_velocity: FloatArray
    motor_torque: FloatArray
    cable_length: FloatArray
    cable_force: FloatArray | None
    imu: FloatArray | None


@dataclass(frozen=True)
class PlantState:
    """True state of the plant (for tests, figures and the discrepancy workflow)."""

    t: float
    pose: FloatArray  # (6,) r [m], roll-pitch-yaw [rad]
    twist: FloatArray  # (6,) r_dot [m/s], omega [rad/s] (world)
    acceleration: FloatArray  # (6,) r_ddot, omega_dot
    motor_angle: FloatArray
    motor_velocity: FloatArray
    tension: FloatArray  # (m,) N
    free_length: FloatArray  # (m,) unstretched free cable lengths, m
    slack: npt.NDArray[np.bool_]
    stuck: npt.NDArray[np.bool_]


@dataclass(frozen=True)
class EnergyReport:
    """Energy bookkeeping in J.

    ``balance = kinetic + potential + drums + strain - work_motor + work_friction +
    work_damping - work_external - strain_wound + impacts`` is constant in time when the
    integrator is exact: motor work goes in, friction, cable damping and inelastic
    impacts go out, external wrenches do work on the platform, and winding a stretched
    cable carries strain energy onto the drum (``strain_wound``).

    With finite-element cables ``strain`` is the cables' strain energy (2.33),
    ``cable_kinetic`` the kinetic energy of their free nodes and ``cable_potential`` their
    gravitational energy (zero at ``z = 0``, like ``potential``); both are in :attr:`stored`
    (and 0 for the other cable models).  ``work_damping`` then holds the energy the
    cables' dampers dissipated and ``strain_wound`` stays 0: the drum works against the
    length force ``dV/dL`` itself.
    """

    kinetic: float
    potential: float
    drums: float
    strain: float
    work_motor: float
    work_friction: float
    work_damping: float
    work_external: float
    strain_wound: float
    impacts: float
    cable_kinetic: float = 0.0
    cable_potential: float = 0.0

    @property
    def stored(self) -> float:
        """Mechanical energy stored in the plant (the cables' nodes included)."""
        return (
            self.kinetic
            + self.potential
            + self.drums
            + self.strain
            + self.cable_kinetic
            + self.cable_potential
        )

    @property
    def balance(self) -> float:
        """Stored energy minus the net work that entered; constant for an exact integration."""
        return (
            self.stored
            - self.work_motor
            + self.work_friction
            + self.work_damping
            - self.work_external
            - self.strain_wound
            + self.impacts
        )


class CommandChannel:
    """Dead time and first-order lag of a command path, thesis (4.31).

    ``G(s) = e^{-T_d s} / (1 + T s)`` per axis, discretised at the step ``dt``: a FIFO of
    ``round(T_d / dt)`` samples followed by the exact zero-order-hold discretisation of
    the lag, ``y_k = a y_{k-1} + (1 - a) u_{k-d}`` with ``a = exp(-dt / T)``.
    """

    def __init__(
        self,
        m: int,
        dt: float,
        dead_time: float = 0.0,
        lag: float = 0.0,
        initial: npt.ArrayLike | None = None,
    ) -> None:
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be > 0, got {dt}")
        if not (dead_time >= 0 and lag >= 0 and math.isfinite(dead_time) and math.isfinite(lag)):
            raise ValueError("effects.actuation: dead_time and lag must be finite and >= 0")
        self.dt = dt
        self.dead_time = dead_time
        self.lag = lag
        self.delay_steps = int(round(dead_time / dt))
        self.alpha = math.exp(-dt / lag) if lag > 0 else 0.0
        y0 = np.zeros(m) if initial is None else np.asarray(initial, dtype=float).copy()
        self._fifo = [y0.copy() for _ in range(self.delay_steps)]
        self._y = y0.copy()

    def __call__(self, u: npt.ArrayLike) -> FloatArray:
        """Push command ``u`` (m,) and return the delayed, lagged output."""
        x = np.asarray(u, dtype=float)
        if self.delay_steps:
            self._fifo.append(x.copy())
            x = self._fifo.pop(0)
        self._y = self.alpha * self._y + (1.0 - self.alpha) * x
        return self._y.copy()

    @property
    def output(self) -> FloatArray:
        """The last output (m,): what the path delivers until the next call."""
        return self._y.copy()

    def copy(self) -> CommandChannel:
        """A copy that runs on alone from this state, as ``copy.deepcopy`` would, for a
        fraction of its cost: the FIFO's list is its own, its arrays (never written in
        place) are shared."""
        new = copy.copy(self)
        new._fifo = list(self._fifo)
        return new


class CommandChannelBank:
    """``m`` independent :class:`CommandChannel` rows of ``width`` signals, stepped together.

    Row ``i`` has its own dead time and lag, set by :meth:`reset` (which also restarts the
    row's history from a value): the simulated drive's axes, whose channel restarts with
    the parameters of the new mode when an axis changes mode.  The dead time is a ring
    buffer of ``capacity + 1`` samples (``capacity`` the longest dead time in samples);
    the outputs are those of ``m`` :class:`CommandChannel` to the bit (same arithmetic,
    elementwise), for one vectorised step per call instead of ``m`` calls (19 us against
    59 us per period for the MiCaRoSi's eight axes, measured here).
    """

    def __init__(self, m: int, width: int, dt: float, capacity: int) -> None:
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be > 0, got {dt}")
        if capacity < 0:
            raise ValueError(f"capacity must be >= 0 samples, got {capacity}")
        self.dt = dt
        self._n = capacity + 1
        self._buf = np.zeros((self._n, m, width))
        self._delay = np.zeros(m, dtype=np.intp)
        self._alpha = np.zeros((m, 1))
        self._y = np.zeros((m, width))
        self._w = 0

    def reset(self, i: int, dead_time: float, lag: float, initial: npt.ArrayLike) -> None:
        """Row ``i`` restarts at ``initial`` (width,) with ``dead_time`` and ``lag`` (s)."""
        if not (dead_time >= 0 and lag >= 0 and math.isfinite(dead_time) and math.isfinite(lag)):
            raise ValueError("effects.actuation: dead_time and lag must be finite and >= 0")
        d = int(round(dead_time / self.dt))
        if d >= self._n:
            raise ValueError(f"dead time of {d} samples exceeds the bank's capacity of {self._n - 1}")
        y0 = np.asarray(initial, dtype=float)
        self._buf[:, i] = y0
        self._delay[i] = d
        self._alpha[i, 0] = math.exp(-self.dt / lag) if lag > 0 else 0.0
        self._y[i] = y0

    def __call__(self, u: FloatArray) -> FloatArray:
        """Push the commands ``u`` (m, width) and return the rows' delayed, lagged outputs
        (a new array)."""
        w = self._w
        self._buf[w] = u
        _bank_step(self._buf, w, self._delay, self._alpha, self._y)
        self._w = (w + 1) % self._n
        return self._y.copy()


@numba.njit(cache=True)
def _bank_step(
    buf: FloatArray, w: int, delay: npt.NDArray[np.intp], alpha: FloatArray, y: FloatArray
) -> None:
    """:meth:`CommandChannelBank.__call__`'s lag update in place, ``y = a y + (1 - a) x`` with
    ``x`` row ``i``'s command ``delay[i]`` samples back: the same operations in the same order
    as the array expression it replaced (bit-identical), without its fancy indexing."""
    n = buf.shape[0]
    for i in range(y.shape[0]):
        r = (w - delay[i]) % n
        a = alpha[i, 0]
        for c in range(y.shape[1]):
            y[i, c] = a * y[i, c] + (1.0 - a) * buf[r, i, c]


def _equilibrium_tensions(
    robot: RobotConfig, params: PlantParams, pose: FloatArray, A: FloatArray | None = None
) -> FloatArray:
    """Tensions that hold ``pose`` at rest against gravity, inside the robot's limits.

    Closed-form distribution (3.16) about a reference a quarter into the tension range,
    falling back to a bounded least-squares solve when that leaves the limits.  ``A``
    (6, m) replaces the structure matrix of the straight cables (the finite-element cables
    pass the directions of their sagging ends).
    """
    if A is None:
        A = structure_matrix(pose, _true_robot(robot, params), "extended" if params.pulleys else "simplified")
    R = rpy_to_matrix(pose[3:])
    cw = R @ params.com
    fg = np.array([0.0, 0.0, -params.mass * params.gravity])
    gw = np.concatenate([fg, np.cross(cw, fg)])
    lo, hi = robot.tension.min, robot.tension.max
    f_ref = np.full(params.m, lo + 0.25 * (hi - lo))
    if params.m < 6:
        return f_ref
    f = f_ref - np.linalg.pinv(A) @ (A @ f_ref + gw)
    if np.all(f >= lo) and np.all(f <= hi):
        return np.asarray(f, dtype=float)
    res = lsq_linear(A, -gw, bounds=(lo, hi))
    if np.abs(A @ res.x + gw).max() > 1e-6 * max(1.0, np.abs(gw).max()):
        raise ValueError(
            f"the start pose {np.round(pose, 4).tolist()} cannot be held with tensions in "
            f"[{lo}, {hi}] N (outside the wrench-feasible workspace)"
        )
    return np.asarray(res.x, dtype=float)


def _true_robot(robot: RobotConfig, params: PlantParams) -> RobotConfig:
    if np.array_equal(params.a, robot.a):
        return robot
    return robot.replace(anchors=params.a.tolist())


def _with_end_masses(p: PlantParams, l0: FloatArray) -> PlantParams:
    """``p`` with the half-segment masses of the cables' platform ends on the platform.

    Each finite-element cable's end point at ``b_i`` carries ``mu L_s / 2`` (kg,
    :attr:`cdpr.cables.fem.FemCable.end_masses`), taken from the chord ``l0`` (m) at the
    start pose; they are added as point masses at ``b_i`` (parallel-axis theorem).  The
    anchor ends' halves rest on the fixed frame.
    """
    mB = p.mu * l0 / (2.0 * (p.fem_elements - 1))
    mass = p.mass + float(mB.sum())
    com = (p.mass * p.com + mB @ p.b) / mass

    def shift(d: FloatArray) -> FloatArray:
        return float(d @ d) * np.eye(3) - np.outer(d, d)

    Ic = p.inertia_c + p.mass * shift(p.com - com)
    for i in range(p.m):
        Ic = Ic + mB[i] * shift(p.b[i] - com)
    return replace(p, mass=mass, com=com, inertia_c=Ic)


@dataclass(frozen=True)
class FemCableState:
    """State of the plant's finite-element cables (:attr:`Plant.fem_cables`), ``K_W``, SI units.

    Attributes
    ----------
    positions, velocities : (m, n, 3) node positions (m) and velocities (m/s), node 0 at the
        anchor ``a_i``, node ``n - 1`` at the platform point ``B_i``
    anchor_force : (m, 3) force the cable exerts on its anchor, N (mean over the last
        internal step; at the start, the static value)
    platform_force : (m, 3) force the cable exerts on the platform at ``B_i``, N (likewise)
    length_force : (m,) ``dV/dL`` in N, the force conjugate to the free length: the drum
        feels the torque ``(r_D/n) dV/dL`` (negative: the cable pulls)
    rest_lengths : (m, n - 1) unstretched segment lengths now, m
    coupling_iterations : mean fixed-point iterations per internal step so far
    unconverged : internal steps whose coupling iteration missed its tolerance, and cable
        steps whose Newton iteration missed its tolerance (both 0 normally)
    """

    positions: FloatArray
    velocities: FloatArray
    anchor_force: FloatArray
    platform_force: FloatArray
    length_force: FloatArray
    rest_lengths: FloatArray
    coupling_iterations: float
    unconverged: tuple[int, int]

    @property
    def anchor_tension(self) -> FloatArray:
        """(m,) magnitude of :attr:`anchor_force`, N."""
        out: FloatArray = np.linalg.norm(self.anchor_force, axis=1)
        return out

    @property
    def platform_tension(self) -> FloatArray:
        """(m,) magnitude of :attr:`platform_force`, N."""
        out: FloatArray = np.linalg.norm(self.platform_force, axis=1)
        return out


class _FemCables:
    """The arrays of the plant's finite-element cables (one :class:`FemCable` per cable).

    Built at a static equilibrium: every cable at its sag equilibrium (2.33)--(2.36) with the
    anchor at ``a_i`` and the end at the platform point ``B_i`` of the start pose, its
    unstretched length chosen for the platform-end tension; with ``rebalance`` the tensions
    are redistributed (3.16) with the directions of the sagging ends until the platform is
    in equilibrium too.
    """

    def __init__(self, cables: list[FemCable], xs: list[FloatArray], tensions: FloatArray, rho: FloatArray,
                 dt: float) -> None:  # fmt: skip
        m = len(cables)
        n = cables[0].n
        self.cables = cables
        self.X = np.ascontiguousarray(np.stack(xs))
        self.V = np.zeros((m, n, 3))
        self.nmass = np.stack([c.masses for c in cables])
        self.rref = np.stack([c.rest for c in cables])
        self.Lref = np.array([c.rest_length for c in cables])
        self.L0 = self.Lref.copy()
        self.Cm = np.ascontiguousarray(np.stack([c.damping_matrix for c in cables]))
        w = [c._weights() for c in cables]
        self.wA = np.stack([a for a, _ in w])
        self.wB = np.stack([b for _, b in w])
        self.fpar = np.stack([c._par(dt) for c in cables])
        self.free = cables[0]._free()
        self.fout = np.zeros((m, _NFOUT))
        for i, (c, x) in enumerate(zip(cables, xs, strict=True)):
            fa, fb = c.end_forces(x, np.zeros_like(x))
            self.fout[i, _FA : _FA + 3] = fa
            self.fout[i, _FB : _FB + 3] = fb
            self.fout[i, _FQ] = _fem_length_force(x, x, c.rest, c.rest, self.fpar[i])
        self.pred = np.zeros(6 + m)
        self.fstat = np.zeros(4)
        self.tensions0 = np.asarray(tensions, dtype=float).copy()
        self.hold = -rho * self.fout[:, _FQ]

    @classmethod
    def build(
        cls, robot: RobotConfig, p: PlantParams, pose: FloatArray, f0: FloatArray, *, rebalance: bool
    ) -> _FemCables:
        """The cables at the static equilibrium of ``pose`` with platform-end tensions ``f0`` (N)."""
        m, ne = p.m, p.fem_elements
        if np.any(f0 <= 0):
            raise ValueError("tensions: the finite-element cables need start tensions > 0 N (a slack "
                             "cable has no sag equilibrium)")  # fmt: skip
        R = rpy_to_matrix(pose[3:])
        Rb = p.b @ R.T
        B = pose[:3] + Rb
        grav = (0.0, 0.0, -p.gravity)
        chords = np.linalg.norm(B - p.a, axis=1)
        base = [
            FemCable.between(p.a[i], B[i], ne, EA=p.EA, mu=p.mu, rest_length=float(chords[i]), gravity=grav)
            for i in range(m)
        ]
        Ls = chords / (1.0 + f0 / p.EA)
        xs: list[FloatArray | None] = [None] * m
        cables: list[FemCable] = list(base)

        def solve(i: int, T: float) -> None:
            # Newton on the platform-end tension, dT/dL ~ -EA chord / L^2 (sag changes it little)
            L = float(Ls[i])
            for _ in range(60):
                c = base[i].with_rest_length(L)
                x = c.static_equilibrium(p.a[i], B[i], xs[i])
                xs[i], cables[i] = x, c
                err = float(c.tensions(x)[-1]) - T
                if abs(err) <= 1e-11 * T:
                    break
                L += err * L * L / (p.EA * float(chords[i]))
            else:
                raise ValueError(f"cable {i}: no sag equilibrium with {T:.4g} N at the platform")
            Ls[i] = L

        f = np.asarray(f0, dtype=float).copy()
        for i in range(m):
            solve(i, float(f[i]))
        for _ in range(20 if rebalance else 0):
            # the tensions that balance the platform with the sagging ends' directions
            U = np.empty((m, 3))
            for i in range(m):
                x = xs[i]
                assert x is not None
                fb = cables[i].end_forces(x, np.zeros_like(x))[1]
                U[i] = fb / np.linalg.norm(fb)
            A = np.vstack([U.T, np.cross(Rb, U).T])
            f_new = _equilibrium_tensions(robot, p, pose, A)
            done = float(np.abs(f_new - f).max()) <= 1e-11 * float(np.abs(f).max())
            f = f_new
            for i in range(m):
                solve(i, float(f[i]))
            if done:
                break
        else:
            if rebalance:
                raise ValueError("the start tensions of the finite-element cables did not converge")
        zeta = p.fem_modal_damping
        if np.any(zeta > 0):
            cables = [c.with_modal_damping(zeta, x) for c, x in zip(cables, xs, strict=True) if x is not None]
        dt = robot.sample_times.control
        return cls(cables, [x for x in xs if x is not None], f, p.rho, dt)

    def energy(self, L: FloatArray) -> tuple[float, float, float]:
        """Kinetic, strain and gravitational energy (J) of all cables at free lengths ``L`` (m)."""
        kin = el = gr = 0.0
        for i in range(self.X.shape[0]):
            rest = self.rref[i] * (L[i] / self.Lref[i])
            k, e, g = kern.cable_energy(self.X[i], self.V[i], self.free, self.nmass[i], rest, self.fpar[i])
            kin, el, gr = kin + k, el + e, gr + g
        return kin, el, gr


class Plant:
    """The simulated robot; see the module docstring for the model and the effects.

    Parameters
    ----------
    robot : the robot description; ``robot.effects`` selects the effects
    seed : seed of the random generator (sensor noise, random geometry errors)
    pose : (6,) start pose ``[r, roll-pitch-yaw]``; default: centre of the workspace box
    tensions : (m,) start tensions in N; default: an equilibrium inside the limits
    dt : internal integration step in s; default from the stiffness (see module docstring),
        always dividing the control period ``robot.sample_times.control``

    The start is a static equilibrium: platform at rest at ``pose``, cables at
    ``tensions``, motor angles zero.  :meth:`hold_torques` are the motor torques that keep
    it there.  Call :meth:`step` with motor torques (N m) to advance the simulation.
    """

    def __init__(
        self,
        robot: RobotConfig,
        *,
        seed: int = 0,
        pose: npt.ArrayLike | None = None,
        tensions: npt.ArrayLike | None = None,
        dt: float | None = None,
    ) -> None:
        self.robot = robot
        self.rng = np.random.default_rng(seed)
        self.params = p = PlantParams.from_robot(robot, self.rng)
        m = p.m
        if pose is None:
            centre = (np.array(robot.workspace.min) + np.array(robot.workspace.max)) / 2
            pose0 = np.concatenate([centre, np.zeros(3)])
        else:
            pose0 = np.asarray(pose, dtype=float)
            if pose0.shape != (6,) or not np.all(np.isfinite(pose0)):
                raise ValueError(f"pose must be a finite (6,) pose, got {pose!r}")
        model: Model = "extended" if p.pulleys else "simplified"
        true_robot = _true_robot(robot, p)
        l0 = cable_lengths(pose0, true_robot, model)
        if p.cable_model == "fem":
            self.params = p = _with_end_masses(p, l0)
        if tensions is None:
            f0 = _equilibrium_tensions(robot, p, pose0)
        else:
            f0 = np.asarray(tensions, dtype=float)
            if f0.shape != (m,) or not np.all(np.isfinite(f0)) or np.any(f0 < 0):
                raise ValueError(f"tensions must be a finite, non-negative ({m},) array")
        elastic = p.cable_model == "elastic"
        # free (unstretched) lengths at theta = 0 so that the start tensions hold
        self._L0 = l0 * p.EA / (p.EA + f0) if elastic else l0.copy()
        self._fem: _FemCables | None = None
        if p.cable_model == "fem":
            self._fem = _FemCables.build(robot, p, pose0, f0, rebalance=tensions is None)
            f0 = self._fem.tensions0.copy()
            self._L0 = self._fem.L0.copy()
        # what the drive believes: the length at the home pose with the nominal geometry
        self.home_lengths = cable_lengths(pose0, robot, "simplified")
        self._dt_control = robot.sample_times.control
        self.dt = self._choose_dt(pose0, f0) if dt is None else float(dt)
        if not (self.dt > 0 and math.isfinite(self.dt)):
            raise ValueError(f"dt must be > 0, got {dt}")
        # cable damping: c = 2 zeta sqrt(k m_d), m_d the drum inertia seen at the cable
        k0 = p.EA / self._L0
        md = p.inertia_motor / p.rho**2
        self._cdamp = 2.0 * p.damping_ratio * np.sqrt(k0 * md)
        if self._fem is not None:
            # the same damping as a Kelvin--Voigt dashpot on the strain rate: c_ax = c L (N s)
            self._fem.fpar[:, kern.P_CAX] = self._cdamp * self._L0
        fr = p.friction
        st, sc, ss = fr.arrays()
        self._sched = np.column_stack([st, sc, ss])
        self._ext = np.column_stack([p.ext_start, p.ext_end, p.ext_wrench, p.ext_rise]).reshape(-1, 9)
        cab = np.zeros((m, _NCAB))
        cab[:, _CA : _CA + 3] = p.a
        cab[:, _CB : _CB + 3] = p.b
        cab[:, _CRC] = p.pulley_radius
        cab[:, _CAX : _CAX + 3] = p.pulley_axis
        cab[:, _CEX : _CEX + 3] = p.pulley_ex
        cab[:, _CEY : _CEY + 3] = p.pulley_ey
        cab[:, _CRHO] = p.rho
        cab[:, _CL0] = self._L0
        cab[:, _CJM] = p.inertia_motor
        cab[:, _CKM] = p.stiffness_motor
        cab[:, _CDAMP] = self._cdamp
        self._cab = cab
        par = np.zeros(_NPAR)
        par[_PMASS], par[_PG], par[_PEA] = p.mass, p.gravity, p.EA
        par[_PFIXED] = float(p.fixed_platform)
        par[_PELASTIC] = float(elastic)
        par[_PPULLEYS] = float(p.pulleys)
        par[_PVISC], par[_POMS] = fr.viscous, fr.stribeck_velocity
        par[_PDELTA], par[_PDRIFT] = fr.stribeck_exponent, fr.drift
        par[_PWEPS] = fr.stiction_velocity
        par[_PIC : _PIC + 9] = p.inertia_c.reshape(-1)
        par[_PCOM : _PCOM + 3] = p.com
        self._par = par
        q0 = _rpy_to_quat(pose0[3:])
        self._y = np.zeros(13 + 2 * m + _N_WORK)
        self._y[0:3] = pose0[:3]
        self._y[3:7] = q0
        self._sw = np.zeros((3, m))
        self._sw[0] = 1.0  # every cable starts taut
        self._out = np.concatenate([f0, np.zeros(6)])
        self._tau = np.zeros(m)
        self._limit = p.torque_limit.copy()
        self._neg_limit = -p.torque_limit
        self._n_control = max(1, int(round(self._dt_control / self.dt)))
        self._impacts = 0.0
        self._noise_factors: dict[int, tuple[FloatArray, FloatArray]] = {}
        self.t = 0.0
        self.tensions0 = f0
        self.pose0 = pose0

    def __deepcopy__(self, memo: dict[int, Any]) -> Plant:
        """A copy that runs on independently (state, buffers, random generator), sharing the
        immutable robot description and parameters (a frozen pydantic model and a frozen
        dataclass, replaced and never changed in place).  Copying the robot file's pydantic
        models took more than half of :func:`cdpr.linearisation.linearise_period`'s time
        when it deep-copied the plant for each of its 84 periods (it now takes
        :meth:`probe_copy`): on the MiCaRoSi's observer model a copy took 327 us and 71 us
        sharing them, the linearisation 78 ms and 37 ms (median of 8, both in one process;
        the same matrices to the bit; measured)."""
        memo[id(self.robot)] = self.robot
        memo[id(self.params)] = self.params
        new = object.__new__(type(self))
        memo[id(self)] = new
        for name, value in self.__dict__.items():
            setattr(new, name, copy.deepcopy(value, memo))
        return new

    def probe_copy(self) -> Plant:
        """A copy to probe the dynamics from this state with (:meth:`displace`,
        :meth:`add_wrench`, :meth:`step`, :meth:`deviation`, :attr:`state`), cheaper than
        ``copy.deepcopy``: it owns every array of its own (copied) and shares the rest --
        the frozen description, the effects' tables and the random generator, so that a
        :meth:`measure` on it draws from this plant's noise stream.  What
        :func:`cdpr.linearisation.linearise_period` runs its 84 periods on: a copy took
        71 us and this one 7 us (measured); the same bits (``tests/cdpr/test_plant.py``).
        Finite-element cables: a deep copy (their node arrays live in a helper object)."""
        if self._fem is not None:
            return copy.deepcopy(self)
        new = copy.copy(self)
        for name, value in self.__dict__.items():
            if isinstance(value, np.ndarray):
                setattr(new, name, value.copy())
        return new

    # -- configuration ----------------------------------------------------------------
    def _choose_dt(self, pose: FloatArray, f0: FloatArray) -> float:
        p = self.params
        Tc = self._dt_control
        if p.cable_model == "rigid":
            return Tc
        L = cable_lengths(pose, _true_robot(self.robot, p), "extended" if p.pulleys else "simplified")
        k = p.EA / L
        A = structure_matrix(pose, _true_robot(self.robot, p))
        from cdpr.dynamics import mass_matrix

        plat = self.robot.platform
        M = mass_matrix(pose[3:], plat) if not p.fixed_platform else None
        lam_p = 0.0
        if M is not None:
            K = (A * k) @ A.T
            lam_p = float(np.max(np.real(np.linalg.eigvals(np.linalg.solve(M, K)))))
        lam_d = float(np.max(k * p.rho**2 / p.inertia_motor))
        omega_max = math.sqrt(lam_p + lam_d)
        n = max(1, math.ceil(Tc / (0.3 / omega_max)))
        return Tc / n

    @property
    def hold_torques(self) -> FloatArray:
        """Motor torques (N m) that hold the start equilibrium: ``(r_D/n) f_0``.

        With finite-element cables ``-(r_D/n) dV/dL``, the length force of the sagging cable
        at rest (between its anchor and platform-end tensions, see the module docstring).
        """
        if self._fem is not None:
            return self._fem.hold.copy()
        return self.params.rho * self.tensions0

    # -- stepping ---------------------------------------------------------------------
    def step(
        self, torque: npt.ArrayLike, duration: float | None = None, internal_step: float | None = None
    ) -> None:
        """Advance by ``duration`` s (default: one control period) with motor torques held.

        ``torque`` (m,) in N m is saturated to the drivetrain torque limits.
        ``internal_step`` (s) overrides the integration step for this call only, e.g. for
        a caller that refined ``dt`` for its own feedback loop and now just holds torques.
        A non-finite torque raises ``ValueError`` and nothing moves.
        """
        tau = np.asarray(torque, dtype=float)
        if tau.shape != self._tau.shape:
            raise ValueError(f"torque must have shape {self._tau.shape}, got {tau.shape}")
        if not math.isfinite(float(tau @ tau)):  # before saturation would hide an inf
            raise ValueError(f"torque must be finite, got {tau.tolist()}")
        tau = np.minimum(np.maximum(tau, self._neg_limit), self._limit)
        h = self.dt
        if duration is None and internal_step is None:
            n = self._n_control
        else:
            if internal_step is not None:
                h = float(internal_step)
                if not (h > 0 and math.isfinite(h)):
                    raise ValueError(f"internal_step must be > 0, got {internal_step}")
            T = self._dt_control if duration is None else float(duration)
            if not (T > 0 and math.isfinite(T)):
                raise ValueError(f"duration must be > 0, got {duration}")
            n = max(1, int(round(T / h)))
            h = T / n if internal_step is not None else h
        self._integrate(tau, h, n)

    def step_internal(self, torque: FloatArray) -> None:
        """Advance by one internal step ``dt`` with the motor torques ``torque`` held.

        The fast path of :meth:`step` for a caller that closes its own loop at every
        internal step (the simulated drive's cascade, 80 steps per 10 ms period):
        ``torque`` must be a float array of shape (m,) in N m (not checked); it is
        saturated to the torque limits like :meth:`step`'s, and a non-finite torque
        raises ``ValueError`` with nothing moved.
        """
        if not math.isfinite(float(torque @ torque)):
            raise ValueError(f"torque must be finite, got {torque.tolist()}")
        self._integrate(np.minimum(np.maximum(torque, self._neg_limit), self._limit), self.dt, 1)

    def _integrate(self, tau: FloatArray, h: float, n: int) -> None:
        """``n`` steps of ``h`` s with the saturated torques ``tau`` held."""
        fem = self._fem
        if fem is not None:
            _advance_fem(
                self._y, self.t, h, n, tau, self._cab, self._par, self._sched, self._ext, self._sw,
                self._out, fem.X, fem.V, fem.nmass, fem.rref, fem.Lref, fem.Cm, fem.wA, fem.wB,
                fem.fpar, fem.fout, fem.pred, fem.fstat,
            )  # fmt: skip
            lost = 0.0
        else:
            lost = _advance(
                self._y, self.t, h, n, tau, self._cab, self._par, self._sched, self._ext, self._sw, self._out
            )
        self._impacts += lost
        self._tau = tau
        self.t += n * h

    # -- faults (used by the simulated drive's fault injection) -----------------------
    def pay_out(self, axis: int, length: float) -> None:
        """Add ``length`` (m) of free cable on ``axis`` without turning the drum.

        Models a cable that slipped on its drum: the cable goes slack until the drum
        has wound the extra length in.  A negative length shortens the cable.
        """
        self._check_axis(axis)
        if not math.isfinite(length):
            raise ValueError("length must be finite")
        self._cab[axis, _CL0] += float(length)
        self._L0[axis] += float(length)

    def break_cable(self, axis: int) -> None:
        """Cable ``axis`` breaks: it never carries tension again (its drum spins freely)."""
        self.pay_out(axis, 1e6)

    def set_torque_limit(self, axis: int, limit: float) -> None:
        """Saturate motor ``axis`` at ``limit`` N m (a drive in current limit)."""
        self._check_axis(axis)
        if not (math.isfinite(limit) and limit >= 0):
            raise ValueError("limit must be finite and >= 0")
        self._limit[axis] = limit
        self._neg_limit[axis] = -limit

    # -- model changes (what-if copies of a running plant) -----------------------------
    def set_event_wrench(self, event: int, wrench: npt.ArrayLike) -> None:
        """Give external-wrench event ``event`` (its index in the ``external_wrench``
        effect's ``events``) the wrench ``wrench`` (6,) N, N m (world frame, about the
        platform origin) from now on; its times and ramps stay.  With ``copy.deepcopy``
        of a drive this asks what the robot would have done under another wrench."""
        n = self._ext.shape[0]
        if not 0 <= event < n:
            raise ValueError(f"event must be in [0, {n}) (the external_wrench events), got {event}")
        w = np.asarray(wrench, dtype=float)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            raise ValueError(f"wrench must be a finite (6,) wrench [N, N m], got {wrench!r}")
        self._ext[event, 2:8] = w
        ext_w = self.params.ext_wrench.copy()
        ext_w[event] = w
        self.params = replace(self.params, ext_wrench=ext_w)

    def drop_stiction(self) -> None:
        """From now on the drivetrains break away at their Coulomb level (every entry of
        the friction schedule): no stiction and no Stribeck dip, the viscous and Coulomb
        parts unchanged.  The drivetrain as a controller that identified only those two
        levels (:mod:`calibration.drivetrain`) models it."""
        self._sched[:, 2] = self._sched[:, 1]
        fr = self.params.friction
        self.params = replace(
            self.params,
            friction=replace(fr, static=fr.coulomb, schedule_static=fr.schedule_coulomb),
        )

    @property
    def coulomb_level(self) -> float:
        """The drivetrains' Coulomb friction level now (N m at the motor, >= 0): the sliding
        drums' dry friction torque ``sign(omega) tau_c`` of the friction schedule at the
        plant's time, what a model linearised after :meth:`drop_dry_friction` lacks."""
        s = self._sched
        return float(schedule_levels(self.t, s[:, 0], s[:, 1], s[:, 2], float(self._par[_PDRIFT]))[0])

    def drop_dry_friction(self) -> None:
        """From now on the drivetrains have their viscous friction only: no Coulomb level, no
        stiction (every entry of the friction schedule).  The map such a plant integrates is
        smooth in the motor speeds, as :func:`cdpr.linearisation.linearise_period` needs: a
        sliding drum's Coulomb torque is constant (no derivative), and a drum at rest under
        dry friction does not answer a small torque change at all."""
        self._sched[:, 1:] = 0.0
        fr = self.params.friction
        zeros = tuple(0.0 for _ in fr.schedule_coulomb)
        self.params = replace(
            self.params,
            friction=replace(fr, coulomb=0.0, static=0.0, schedule_coulomb=zeros, schedule_static=zeros),
        )

    def add_wrench(self, wrench: npt.ArrayLike) -> None:
        """Add a constant external wrench ``wrench`` (6,) N, N m (world frame, about the
        platform origin) from now on, on top of the ``external_wrench`` events: a new event
        from ``t`` to the end of time.  With ``copy.deepcopy`` this probes how the robot
        answers a wrench, e.g. the wrench columns of :func:`cdpr.linearisation.linearise_period`."""
        w = np.asarray(wrench, dtype=float)
        if w.shape != (6,) or not np.all(np.isfinite(w)):
            raise ValueError(f"wrench must be a finite (6,) wrench [N, N m], got {wrench!r}")
        row = np.concatenate([[self.t, math.inf], w, [0.0]])
        self._ext = np.vstack([self._ext, row])
        p = self.params
        self.params = replace(
            p,
            ext_start=np.append(p.ext_start, self.t),
            ext_end=np.append(p.ext_end, math.inf),
            ext_wrench=np.vstack([p.ext_wrench.reshape(-1, 6), w]),
            ext_rise=np.append(p.ext_rise, 0.0),
        )

    @property
    def position_and_angles(self) -> tuple[FloatArray, FloatArray]:
        """The platform position (3,) m and the true motor angles (m,) rad, without the rest
        of :attr:`state` (a fifth of its cost: for observers that run a plant every cycle)."""
        m = self.params.m
        return self._y[0:3].copy(), self._y[13 : 13 + m].copy()

    @property
    def minimal_dimension(self) -> int:
        """Length ``12 + 2 m`` of the minimal coordinates of :meth:`displace` and :meth:`deviation`."""
        return 12 + 2 * self.params.m

    def deviation(self, reference: Plant) -> FloatArray:
        """This plant's state relative to ``reference``'s in minimal coordinates (12 + 2m,):
        position (m), orientation as the world-frame rotation vector ``phi`` with
        ``R = exp([phi]x) R_ref`` (rad), linear velocity (m/s), angular velocity (rad/s,
        world), motor angles (rad), motor speeds (rad/s).  Rigid and elastic cables only."""
        self._check_minimal(reference)
        m = self.params.m
        y, y0 = self._y, reference._y
        d = np.empty(12 + 2 * m)
        d[0:3] = y[0:3] - y0[0:3]
        d[3:6] = _relative_rotvec(y[3:7], y0[3:7])
        d[6:12] = y[7:13] - y0[7:13]
        d[12:] = y[13 : 13 + 2 * m] - y0[13 : 13 + 2 * m]
        return d

    def displace(self, delta: npt.ArrayLike) -> None:
        """Move the state by ``delta`` (12 + 2m,) in the minimal coordinates of
        :meth:`deviation` (the orientation turned by ``exp([phi]x)`` in the world frame), and
        re-evaluate the tensions and accelerations there.  Nothing else changes (time,
        switches, the energy books).  Rigid and elastic cables only."""
        self._check_minimal(self)
        m = self.params.m
        d = np.asarray(delta, dtype=float)
        with np.errstate(over="ignore"):  # a finite delta whose square overflows is refused too
            finite = d.shape == (12 + 2 * m,) and math.isfinite(float(d @ d))
        if not finite:
            raise ValueError(f"delta must be a finite ({12 + 2 * m},) array, got {d!r}")
        y = self._y
        y[0:3] += d[0:3]
        y[3:7] = _turn_quat(d[3:6], y[3:7])
        y[7:13] += d[6:12]
        y[13 : 13 + 2 * m] += d[12:]
        elastic = self._par[_PELASTIC] > 0.5
        _rhs(self.t, y, self._tau, elastic, self._sw, self._cab, self._par, self._sched, self._ext, self._out)

    def _check_minimal(self, other: Plant) -> None:
        if self._fem is not None or other._fem is not None:
            raise ValueError("minimal coordinates exist for rigid and elastic cables only, not fem_cable")
        if other.params.m != self.params.m:
            raise ValueError(f"reference has {other.params.m} cables, this plant {self.params.m}")

    def _check_axis(self, axis: int) -> None:
        if not 0 <= axis < self.params.m:
            raise ValueError(f"axis must be in [0, {self.params.m}), got {axis}")

    # -- finite-element cables ----------------------------------------------------------
    @property
    def fem_cables(self) -> FemCableState | None:
        """The finite-element cables' nodes and end forces, or ``None`` for the other cable models."""
        fem = self._fem
        if fem is None:
            return None
        L = self._cab[:, _CL0] - self.params.rho * self._y[13 : 13 + self.params.m]
        nsteps = max(1.0, float(fem.fstat[3]))
        return FemCableState(
            positions=fem.X.copy(),
            velocities=fem.V.copy(),
            anchor_force=fem.fout[:, _FA : _FA + 3].copy(),
            platform_force=fem.fout[:, _FB : _FB + 3].copy(),
            length_force=fem.fout[:, _FQ].copy(),
            rest_lengths=fem.rref * (L / fem.Lref)[:, None],
            coupling_iterations=float(fem.fstat[0]) / nsteps,
            unconverged=(int(fem.fstat[1]), int(fem.fstat[2])),
        )

    def kick_cable(self, axis: int, velocity: npt.ArrayLike) -> None:
        """Add ``velocity`` (m/s, ``K_W``; (3,) or (n - 2, 3)) to the free nodes of FEM cable ``axis``.

        A tap on the cable (to excite its modes); the kinetic energy it adds is booked as
        external work.  Only for the ``fem`` cable model.
        """
        self._check_axis(axis)
        fem = self._fem
        if fem is None:
            raise ValueError("kick_cable needs the finite-element cables (effect fem_cable)")
        n = fem.X.shape[1]
        dv = np.broadcast_to(np.asarray(velocity, dtype=float), (n - 2, 3))
        if not np.all(np.isfinite(dv)):
            raise ValueError("velocity must be finite")
        mj = fem.nmass[axis, 1:-1, None]
        v = fem.V[axis, 1:-1]
        self._y[13 + 2 * self.params.m + 3] += float(np.sum(0.5 * mj * ((v + dv) ** 2 - v**2)))
        fem.V[axis, 1:-1] = v + dv

    # -- state and sensors ------------------------------------------------------------
    @property
    def state(self) -> PlantState:
        """The true state."""
        p = self.params
        m = p.m
        y = self._y
        R = _quat_to_R(y[3:7])
        pose = np.concatenate([y[0:3], matrix_to_rpy(R)])
        th = y[13 : 13 + m].copy()
        L = self._L0 - p.rho * th
        f = self._out[:m].copy()
        return PlantState(
            t=self.t,
            pose=pose,
            twist=y[7:13].copy(),
            acceleration=self._out[m:].copy(),
            motor_angle=th,
            motor_velocity=y[13 + m : 13 + 2 * m].copy(),
            tension=f,
            free_length=L,
            slack=f <= 0.0,
            stuck=self._sw[1] > 0.5,
        )

    def motor_feedback(self) -> tuple[FloatArray, FloatArray]:
        """The motor encoders' angles (rad, noise and quantisation as in :meth:`measure`)
        and the motor velocities (rad/s), without the rest of a measurement.

        Draws the same noise as :meth:`measure` (that of the force sensors and the IMU
        too, discarded), so a run that reads either way has the same random stream.
        """
        th = self._encoder_angles()
        self._other_noise()
        m = self.params.m
        return th, self._y[13 + m : 13 + 2 * m].copy()

    def _encoder_angles(self) -> FloatArray:
        s = self.params.sensors
        th: FloatArray = self._y[13 : 13 + self.params.m].copy()
        if s.encoder_cov is not None:
            th = th + self._noise(s.encoder_cov)
        if s.counts_per_rev > 0:
            q = 2.0 * math.pi / s.counts_per_rev
            th = np.round(th / q) * q
        return th

    def _other_noise(self) -> tuple[FloatArray | None, FloatArray | None]:
        """The force sensors' and the IMU's noise draws (after the encoders')."""
        s = self.params.sensors
        force = self._noise(s.force_cov) if s.force and s.force_cov is not None else None
        imu = self._noise(s.imu_cov) if s.imu and s.imu_cov is not None else None
        return force, imu

    def _noise(self, cov: FloatArray) -> FloatArray:
        """:func:`correlated_noise` with the covariance's factor computed once."""
        cached = self._noise_factors.get(id(cov))
        if cached is None or cached[0] is not cov:
            cached = (cov, _noise_factor(cov))
            self._noise_factors[id(cov)] = cached
        out: FloatArray = self.rng.standard_normal(cov.shape[0]) @ cached[1].T
        return out

    def measure(self) -> PlantMeasurement:
        """Sensor readings now (draws noise from the plant's generator)."""
        p = self.params
        s = p.sensors
        m = p.m
        y = self._y
        th = self._encoder_angles()
        force_noise, imu_noise = self._other_noise()
        force = None
        if s.force:
            force = self._out[:m].copy()
            if s.force_bias is not None:
                force = force + s.force_bias
            if force_noise is not None:
                force = force + force_noise
        imu = None
        if s.imu:
            R = _quat_to_R(y[3:7])
            sf = self._out[m : m + 3] + np.array([0.0, 0.0, p.gravity])
            imu = np.concatenate([R.T @ sf, R.T @ y[10:13]]) + s.imu_bias
            if imu_noise is not None:
                imu = imu + imu_noise
        return PlantMeasurement(
            t=self.t,
            motor_angle=th,
            motor_velocity=y[13 + m : 13 + 2 * m].copy(),
            motor_torque=self._tau.copy(),
            cable_length=self.home_lengths - p.rho_nominal * th,
            cable_force=force,
            imu=imu,
        )

    def energy(self) -> EnergyReport:
        """Energy bookkeeping (J); see :class:`EnergyReport`."""
        p = self.params
        m = p.m
        y = self._y
        R = _quat_to_R(y[3:7])
        l, _, M = _geometry(y, self._cab, self._par)
        cw = R @ p.com
        xd = y[7:13]
        kin = 0.0 if p.fixed_platform else 0.5 * float(xd @ M @ xd)
        pot = p.mass * p.gravity * float(y[2] + cw[2])
        om = y[13 + m : 13 + 2 * m]
        drums = 0.5 * float(np.sum(p.inertia_motor * om**2))
        strain = 0.0
        cable_kin = cable_pot = 0.0
        if p.cable_model == "elastic":
            L = self._L0 - p.rho * y[13 : 13 + m]
            s = np.maximum(l - L, 0.0)
            strain = float(np.sum(0.5 * p.EA * s**2 / L))
        elif self._fem is not None:
            cable_kin, strain, cable_pot = self._fem.energy(self._cab[:, _CL0] - p.rho * y[13 : 13 + m])
        w = y[13 + 2 * m :]
        return EnergyReport(
            kinetic=kin,
            potential=pot,
            drums=drums,
            strain=strain,
            work_motor=float(w[0]),
            work_friction=float(w[1]),
            work_damping=float(w[2]),
            work_external=float(w[3]),
            strain_wound=float(w[4]),
            impacts=self._impacts,
            cable_kinetic=cable_kin,
            cable_potential=cable_pot,
        )


def _rpy_to_quat(nu: FloatArray) -> FloatArray:
    """Unit quaternion ``[w, x, y, z]`` of ``R_z(psi) R_y(theta) R_x(phi)``."""
    cf, sf = math.cos(nu[0] / 2), math.sin(nu[0] / 2)
    ct, st = math.cos(nu[1] / 2), math.sin(nu[1] / 2)
    cp, sp = math.cos(nu[2] / 2), math.sin(nu[2] / 2)
    return np.array(
        [
            cp * ct * cf + sp * st * sf,
            cp * ct * sf - sp * st * cf,
            cp * st * cf + sp * ct * sf,
            sp * ct * cf - cp * st * sf,
        ]
    )


def _relative_rotvec(q: FloatArray, q0: FloatArray) -> FloatArray:
    """Rotation vector ``phi`` (3,) rad with ``R(q) = exp([phi]x) R(q0)``, for unit
    quaternions ``[w, x, y, z]``: the logarithm of ``q q0^*`` (Hamilton product), taken
    with ``w >= 0`` so that ``|phi| <= pi``.  Directly from the quaternions: scipy's
    ``Rotation.from_matrix(R(q) R(q0)^T).as_rotvec()`` took 45 % of
    :func:`cdpr.linearisation.linearise_period`'s time (measured); the same vectors to
    rounding (``tests/cdpr/test_plant.py``)."""
    w0, x0, y0, z0 = q0[0], -q0[1], -q0[2], -q0[3]
    w1, x1, y1, z1 = q[0], q[1], q[2], q[3]
    w = w1 * w0 - x1 * x0 - y1 * y0 - z1 * z0
    # paired so that for q = q0 each pair cancels exactly: no rotation, exactly zero
    v = np.array([
        (w1 * x0 + x1 * w0) + (y1 * z0 - z1 * y0),
        (w1 * y0 + y1 * w0) + (z1 * x0 - x1 * z0),
        (w1 * z0 + z1 * w0) + (x1 * y0 - y1 * x0),
    ])  # fmt: skip
    if w < 0.0:
        w, v = -w, -v
    s = math.sqrt(float(v @ v))
    if s < 1e-12:  # 2 atan2(s, w) / s -> 2 / w (relative error ~ s^2 / 3)
        return (2.0 / w) * v if w > 0.0 else v
    return (2.0 * math.atan2(s, w) / s) * v


def _turn_quat(phi: FloatArray, q: FloatArray) -> FloatArray:
    """The unit quaternion ``[w, x, y, z]`` of ``exp([phi]x) R(q)``: ``q`` turned by the
    world-frame rotation vector ``phi`` (3,) rad (Hamilton product ``q_phi q``, normalised)."""
    a = math.sqrt(float(phi @ phi))
    s = 0.5 if a < 1e-8 else math.sin(0.5 * a) / a  # sin(a/2)/a -> 1/2
    w0, x0, y0, z0 = math.cos(0.5 * a), s * phi[0], s * phi[1], s * phi[2]
    w, x, y, z = q[0], q[1], q[2], q[3]
    out = np.array([
        w0 * w - x0 * x - y0 * y - z0 * z,
        w0 * x + x0 * w + y0 * z - z0 * y,
        w0 * y - x0 * z + y0 * w + z0 * x,
        w0 * z + x0 * y - y0 * x + z0 * w,
    ])  # fmt: skip
    return out / math.sqrt(float(out @ out))
