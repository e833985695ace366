"""The candidate-effect library of the discrepancy workflow.

Each candidate is a small parametric add-on to the nominal model with its expected
*residual signature*: given the motion of a recording (:class:`calibration.replay.ReplayData`)
it predicts the part of each residual group (``torque``, ``length``, ``imu``, ``command``)
that the effect would explain, as a linear function of its linear parameters, for
fixed values of its (few) nonlinear parameters, which are searched on a grid.  And it
maps fitted parameters onto the ``effects`` section of a robot file (the plant's
vocabulary, :mod:`cdpr.plant`), so the model can be written and re-simulated with it.

Identifiers (used in all output): ``viscous_friction``, ``coulomb_friction``,
``stribeck_friction``, ``cable_elasticity``, ``pulley_kinematics``, ``com_offset``,
``payload_mass``, ``anchor_error``, ``drum_radius``, ``actuation_delay``, ``imu_bias``.

Signatures (``P`` maps a per-axis torque error into the torque residual, ``W`` a
platform wrench error; see :mod:`calibration.replay`):

===================  ====================================================================
viscous_friction     torque: ``P (b omega)``, the viscous term of the winch model (4.30)/(3.8)
coulomb_friction     torque: ``P (tau_c tanh(omega/eps))``: Coulomb level, stiction zone
                     ``eps`` on a grid (the break-away level equals the sliding level)
stribeck_friction    torque: ``P sign(omega)(tau_c + (tau_s - tau_c) exp(-(|omega|/omega_s)^2))``
                     (the Stribeck curve; the smoothed sign stands in for the stick phase of
                     sign* (3.7)); ``omega_s`` and the sign's velocity scale on a grid
cable_elasticity     length: ``-L f / EA`` (Hooke's law on the free length); parameter ``EA``
pulley_kinematics    length: ``l_pulley(x; r_p) - l(x)``, (2.2)--(2.5) vs (2.6)--(2.7), and torque:
                     ``W (A - A_pulley) f``; the pulley radius ``r_p`` on a grid
com_offset           torque: ``W (dw/dc) dc``: the gravity and inertia wrench (2.28) of a
                     shifted centre of mass
payload_mass         torque: ``W m_p [r_ddot + g e_z; 0]``: a point mass at the platform origin
anchor_error         length: ``u_i . da_i`` per cable (direction from platform point to
                     anchor), the first-order change of (2.7); torque: ``-W f_i (dA_i/da_i) da_i``,
                     the change of the structure matrix ``A = -J^T`` (2.13), (2.22)
drum_radius          length: ``-(s_i - 1) (L_i - mean)`` (the drive's conversion
                     ``L = L_0 - (r_D/n) theta`` with the wrong radius);
                     torque: ``P_i (s_i - 1) r_i f_i`` (the torque-to-tension conversion)
actuation_delay      command: ``tau_sp(t - T_d)`` through a lag ``T_1`` minus the model's
                     command response (4.31); ``T_d``, ``T_1`` on a grid
imu_bias             imu: a constant per channel
===================  ====================================================================
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from calibration.replay import ReplayData, block_average, cable_wrench, delayed, model_body, smooth_sign
from cdpr.config import RobotConfig
from cdpr.kinematics import cable_lengths, cable_vectors, structure_matrix
from cdpr.types import FloatArray

__all__ = ["EFFECT_NAMES", "Candidate", "CANDIDATES", "candidate", "Design", "apply_effects"]

EFFECT_NAMES: tuple[str, ...] = (
    "viscous_friction", "coulomb_friction", "stribeck_friction", "cable_elasticity", "pulley_kinematics",
    "com_offset", "payload_mass", "anchor_error", "drum_radius", "actuation_delay", "imu_bias",
)  # fmt: skip

# group -> (N, channels, k) regressors of the linear parameters, and a fixed part (N, channels)
Design = tuple[dict[str, FloatArray], dict[str, FloatArray]]


def _center(x: FloatArray) -> FloatArray:
    return np.asarray(x - x.mean(axis=0, keepdims=True), dtype=float)


@dataclass(frozen=True)
class Candidate:
    """One candidate effect.

    Attributes
    ----------
    name : identifier (one of :data:`EFFECT_NAMES`)
    description : one line, plain language
    signature : what it leaves in the residuals, plain language
    groups : residual groups it touches
    linear : names of the linear parameters (internal coordinates, see :meth:`params`)
    nonlinear : names of the grid-searched parameters
    lower, upper : bounds of the linear parameters (scalars broadcast)
    """

    name: str
    description: str
    signature: str
    groups: tuple[str, ...]
    linear: tuple[str, ...]
    nonlinear: tuple[str, ...] = ()
    lower: float = -np.inf
    upper: float = np.inf

    # -- the model -------------------------------------------------------------------
    def available(self, d: ReplayData) -> bool:
        """Whether the recording has the channels this candidate needs."""
        return all(g in d.residuals for g in self.groups)

    def n_linear(self, d: ReplayData) -> int:
        """Number of linear parameters for this robot."""
        m = d.residuals["torque"].shape[1]
        return {"anchor_error": 3 * m, "drum_radius": m, "com_offset": 3, "imu_bias": 6}.get(
            self.name, len(self.linear)
        )

    def grid(self, d: ReplayData) -> list[tuple[float, ...]]:
        """Values of the nonlinear parameters to search (``[()]`` when there are none)."""
        if self.name == "coulomb_friction":
            return [(e,) for e in (0.02, 0.05, 0.15, 0.4, 0.8)]
        if self.name == "stribeck_friction":
            return [(float(w), e) for w in np.geomspace(0.3, 30.0, 11) for e in (0.1, 0.4, 0.8)]
        if self.name == "pulley_kinematics":
            return [(float(r),) for r in np.linspace(0.002, 0.04, 11)]
        if self.name == "actuation_delay":
            kmax = max(2, int(round(0.1 / d.raw_dt)))
            step = max(1, kmax // 60)
            return [(k * d.raw_dt, 0.0) for k in range(1, kmax + 1, step)]
        return [()]

    def refine_grid(self, d: ReplayData, best: tuple[float, ...]) -> list[tuple[float, ...]]:
        """A finer grid around ``best`` (second pass)."""
        if self.name == "stribeck_friction":
            eps = [best[1] * f for f in (0.7, 1.0, 1.4)]
            return [(best[0] * f, e) for f in np.geomspace(0.67, 1.5, 7) for e in eps]
        if self.name == "pulley_kinematics":
            return [(max(1e-4, best[0] + dr),) for dr in np.linspace(-0.004, 0.004, 9)]
        if self.name == "actuation_delay":
            D = best[0]
            ks = np.arange(max(1, round(D / d.raw_dt) - 6), round(D / d.raw_dt) + 7)
            lags = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0)
            return [(float(k) * d.raw_dt, lag * d.raw_dt) for k in ks for lag in lags]
        return []

    def design(self, d: ReplayData, nl: tuple[float, ...]) -> Design:
        """Regressors (group -> (N, ch, k)) and fixed contributions (group -> (N, ch)) at ``nl``."""
        n, m = d.omega_m.shape
        name = self.name
        if name in ("viscous_friction", "coulomb_friction", "stribeck_friction"):
            w = d.omega_m
            if name == "viscous_friction":
                cols = [w]
            elif name == "coulomb_friction":
                cols = [smooth_sign(w, nl[0])]
            else:
                sg = smooth_sign(w, nl[1])
                cols = [sg, sg * np.exp(-((np.abs(w) / nl[0]) ** 2))]
            X = np.stack([np.einsum("nij,nj->ni", d.P_tau, c) for c in cols], axis=2)
            return {"torque": X}, {}
        if name == "cable_elasticity":
            X = _center(-d.lengths * d.tension)[:, :, None]
            return {"length": X}, {}
        if name == "pulley_kinematics":
            geo = d.extras["geo"]
            robot_p = geo.with_pulley_radius(nl[0])
            lp = cable_lengths(d.pose_ref, robot_p, "extended") - cable_lengths(d.pose_ref, geo, "simplified")
            # the cable directions change too: e_w = (A - A_pulley) f
            dA = d.A - structure_matrix(d.pose_ref, robot_p, "extended")
            ft = np.einsum("nij,nj->ni", d.W_tau, np.einsum("nij,nj->ni", dA, d.tension))
            return {"length": np.zeros((n, m, 0)), "torque": np.zeros((n, m, 0))}, {
                "length": _center(lp),
                "torque": ft,
            }
        if name == "com_offset":
            body = model_body(d.robot)
            g = float(d.robot.gravity)
            base = d.extras["wrench_required"]
            h = 1e-3
            cols = []
            for k in range(3):
                c = body.com.copy()
                c[k] += h
                wk = cable_wrench(type(body)(body.mass, c, body.inertia), d.pose, d.twist, d.accel, g)
                cols.append(np.einsum("nij,nj->ni", d.W_tau, (wk - base) / h))
            return {"torque": np.stack(cols, axis=2)}, {}
        if name == "payload_mass":
            g = float(d.robot.gravity)
            dw = np.concatenate([d.accel[:, :3] + np.array([0.0, 0.0, g]), np.zeros((n, 3))], axis=1)
            return {"torque": np.einsum("nij,nj->ni", d.W_tau, dw)[:, :, None]}, {}
        if name == "anchor_error":
            geo = d.extras["geo"]
            v = cable_vectors(d.pose_ref, geo)  # a - r - R b, (N, m, 3)
            ln = np.linalg.norm(v, axis=-1, keepdims=True)
            u = v / ln
            Rb = geo.a[None] - d.pose_ref[:, None, :3] - v
            X = np.zeros((n, m, 3 * m))
            Xt = np.zeros((n, m, 3 * m))
            eye = np.eye(3)
            for i in range(m):
                X[:, i, 3 * i : 3 * i + 3] = _center(u[:, i, :])
                # column i of A = [u_i; R b_i x u_i]; d u_i / d a_i = (I - u u^T) / l
                Du = (eye[None] - np.einsum("nj,nk->njk", u[:, i], u[:, i])) / ln[:, i, :, None]
                dcol = np.concatenate(
                    [Du, np.cross(Rb[:, i, None, :], np.swapaxes(Du, 1, 2)).swapaxes(1, 2)], axis=1
                )
                G = -d.tension[:, i, None, None] * dcol  # (N, 6, 3): e_w = (A - A_true) f
                Xt[:, :, 3 * i : 3 * i + 3] = np.einsum("nij,njk->nik", d.W_tau, G)
            return {"length": X, "torque": Xt}, {}
        if name == "drum_radius":
            Xl = np.zeros((n, m, m))
            Xt = np.zeros((n, m, m))
            Lc = _center(d.lengths)
            for i in range(m):
                Xl[:, i, i] = -Lc[:, i]
                Xt[:, :, i] = d.P_tau[:, :, i] * d.rho[i] * d.tension[:, i][:, None]
            return {"length": Xl, "torque": Xt}, {}
        if name == "actuation_delay":
            assert d.command_raw is not None
            act = d.robot.effects.get("actuation") or {}
            d0 = float(act.get("torque_dead_time", act.get("dead_time", 0.0)))
            lag0 = float(act.get("torque_lag", act.get("lag", 0.0)))
            s0 = max(1.0, round(d0 / d.raw_dt)) if d0 > 0 else 1.0
            pred = delayed(d.command_raw, nl[0] / d.raw_dt, nl[1] / d.raw_dt) - delayed(
                d.command_raw, s0, lag0 / d.raw_dt
            )
            i0 = int(d.extras["first"])
            fixed = block_average(pred, d.q)[i0 : i0 + n]
            return {"command": np.zeros((n, fixed.shape[1], 0))}, {"command": fixed}
        if name == "imu_bias":
            X = np.zeros((n, 6, 6))
            for j in range(6):
                X[:, j, j] = 1.0
            return {"imu": X}, {}
        raise KeyError(name)

    # -- parameters -------------------------------------------------------------------
    def bounds(self, d: ReplayData) -> tuple[FloatArray, FloatArray]:
        """Lower and upper bounds of the linear parameters."""
        k = self.n_linear(d)
        lo = np.full(k, self.lower)
        hi = np.full(k, self.upper)
        if self.name == "payload_mass":
            lo[:] = -0.5 * d.robot.controller_platform.mass
        return lo, hi

    def params(self, theta: FloatArray, nl: tuple[float, ...]) -> dict[str, Any]:
        """Reported parameters (SI units) from the linear ``theta`` and nonlinear ``nl``."""
        th = [float(v) for v in theta]
        n = self.name
        if n == "viscous_friction":
            return {"viscous": th[0]}
        if n == "coulomb_friction":
            return {"coulomb": th[0]}
        if n == "stribeck_friction":
            return {"coulomb": th[0], "static": th[0] + th[1], "stribeck_velocity": float(nl[0])}
        if n == "cable_elasticity":
            return {"EA": 1.0 / th[0] if th[0] > 0 else math.inf}
        if n == "pulley_kinematics":
            return {"pulley_radius": float(nl[0])}
        if n == "com_offset":
            return {"com_offset": th}
        if n == "payload_mass":
            return {"payload_mass": th[0]}
        if n == "anchor_error":
            return {"anchor_offset": np.asarray(th).reshape(-1, 3).tolist()}
        if n == "drum_radius":
            return {"drum_radius_scale": [1.0 + v for v in th]}
        if n == "actuation_delay":
            return {"dead_time": float(nl[0]), "lag": float(nl[1])}
        return {"bias": th}

    def param_jacobian(self, theta: FloatArray, nl: tuple[float, ...]) -> tuple[list[str], FloatArray]:
        """Flat reported-parameter names and d(reported)/d(theta) for the delta-method CI."""
        k = theta.size
        n = self.name
        if n == "stribeck_friction":
            return ["coulomb", "static"], np.array([[1.0, 0.0], [1.0, 1.0]])
        if n == "cable_elasticity":
            c = float(theta[0])
            return ["EA"], np.array([[-1.0 / c**2 if c > 0 else 0.0]])
        names = {
            "viscous_friction": ["viscous"], "coulomb_friction": ["coulomb"],
            "payload_mass": ["payload_mass"], "com_offset": [f"com_offset[{j}]" for j in range(3)],
            "imu_bias": [f"bias[{j}]" for j in range(6)],
            "drum_radius": [f"drum_radius_scale[{j}]" for j in range(k)],
            "anchor_error": [f"anchor_offset[{j // 3}][{j % 3}]" for j in range(k)],
        }.get(n, [])  # fmt: skip
        return names, np.eye(len(names), k)

    def effects_section(
        self, params: dict[str, Any], robot: RobotConfig
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        """(effects entries to merge into ``robot.effects``, top-level robot-file changes)."""
        eff = {k: dict(v or {}) for k, v in robot.effects.items()}
        changes: dict[str, Any] = {}
        n = self.name
        if n in ("viscous_friction", "coulomb_friction", "stribeck_friction"):
            fr = eff.setdefault("friction", {})
            if n == "viscous_friction":
                fr["viscous"] = float(fr.get("viscous", 0.0)) + max(0.0, params["viscous"])
            elif n == "coulomb_friction":
                c = float(fr.get("coulomb", 0.0)) + max(0.0, params["coulomb"])
                fr["coulomb"] = c
                fr["static"] = max(c, float(fr.get("static", 0.0)))
            else:
                # a Coulomb level c1 already there plus this curve (c2, s2): levels add,
                # the Stribeck excess s2 - c2 stays: static = c1 + s2
                c1 = float(fr.get("coulomb", 0.0))
                c2 = max(0.0, params["coulomb"])
                fr["coulomb"] = c1 + c2
                fr["static"] = c1 + max(c2, params["static"])
                fr["stribeck_velocity"] = params["stribeck_velocity"]
                fr["stribeck_exponent"] = 2.0
        elif n == "cable_elasticity":
            eff.setdefault("cable_elasticity", {})
            if math.isfinite(params["EA"]):
                cable = robot.cable.model_dump()
                cable["youngs_modulus"] = float(params["EA"]) / robot.cable.cross_section
                changes["cable"] = cable
        elif n == "pulley_kinematics":
            eff.setdefault("pulley_kinematics", {})
            changes["pulleys"] = [
                {"radius": float(params["pulley_radius"]), "axis": ax} for ax in robot.pulley_axes.tolist()
            ]
        elif n in ("com_offset", "payload_mass"):
            pe = eff.setdefault("platform_error", {})
            if n == "com_offset":
                pe["com_offset"] = (
                    np.asarray(pe.get("com_offset", np.zeros(3))) + params["com_offset"]
                ).tolist()
            else:
                pe["payload_mass"] = float(pe.get("payload_mass", 0.0)) + params["payload_mass"]
                if pe["payload_mass"] < 0:
                    # a lighter platform than the file says: correct the nominal mass instead
                    plat = robot.platform.model_dump()
                    plat["mass"] = robot.platform.mass + pe.pop("payload_mass")
                    changes["platform"] = plat
        elif n in ("anchor_error", "drum_radius"):
            ge = eff.setdefault("geometry_error", {})
            m = robot.m
            if n == "anchor_error":
                ge["anchor_offset"] = (
                    np.asarray(ge.get("anchor_offset", np.zeros((m, 3))))
                    + np.asarray(params["anchor_offset"])
                ).tolist()
            else:
                ge["drum_radius_scale"] = (
                    np.asarray(ge.get("drum_radius_scale", np.ones(m)))
                    * np.asarray(params["drum_radius_scale"])
                ).tolist()
        elif n == "actuation_delay":
            act = eff.setdefault("actuation", {})
            act["torque_dead_time"] = float(params["dead_time"])
            act["torque_lag"] = float(params["lag"])
        elif n == "imu_bias":
            imu = eff.setdefault("imu", {})
            imu["bias"] = (np.asarray(imu.get("bias", np.zeros(6))) + np.asarray(params["bias"])).tolist()
        return eff, changes


def apply_effects(robot: RobotConfig, fitted: list[tuple[str, dict[str, Any]]]) -> RobotConfig:
    """The robot file with the fitted effects ``[(name, params), ...]`` added, in order."""
    out = robot
    for name, params in fitted:
        eff, changes = candidate(name).effects_section(params, out)
        out = out.replace(effects=eff, **changes)
    return out


CANDIDATES: dict[str, Candidate] = {
    c.name: c
    for c in (
        Candidate("viscous_friction", "viscous friction in the drivetrains",
                  "torque residual proportional to the motor speed", ("torque",), ("viscous",), lower=0.0),
        Candidate("coulomb_friction", "Coulomb friction (with stiction) in the drivetrains",
                  "torque residual that flips sign at every velocity reversal, constant in between",
                  ("torque",), ("coulomb",), ("eps",), lower=0.0),
        Candidate("stribeck_friction", "Stribeck friction: break-away level falling to the Coulomb level",
                  "torque residual that flips at velocity reversals and is largest at low speed",
                  ("torque",), ("coulomb", "static_minus_coulomb"), ("stribeck_velocity", "eps"), lower=0.0),
        Candidate("cable_elasticity", "elastic cables (stretch under tension)",
                  "length residual proportional to tension times length", ("length",), ("compliance",),
                  lower=0.0),
        Candidate("pulley_kinematics", "cables run over pulleys (extended kinematics)",
                  "pose-dependent length residual of a few millimetres", ("length", "torque"), (),
                  ("pulley_radius",)),
        Candidate("com_offset", "centre of mass offset from the file's value",
                  "torque residual following the platform orientation (gravity moment)", ("torque",),
                  ("dx", "dy", "dz"), lower=-0.2, upper=0.2),
        Candidate("payload_mass", "an extra payload mass at the platform origin",
                  "torque residual proportional to the tensions' weight share and the acceleration",
                  ("torque",), ("payload_mass",)),
        Candidate("anchor_error", "frame anchor points off their nominal positions",
                  "pose-dependent length and torque residual per cable", ("length", "torque"),
                  ("anchor_offset",),
                  lower=-0.1, upper=0.1),
        Candidate("drum_radius", "drum radius different from the file's value",
                  "length residual growing with the wound length, torque residual proportional to tension",
                  ("length", "torque"), ("scale_minus_one",), lower=-0.3, upper=0.3),
        Candidate("actuation_delay", "dead time and lag between torque command and torque",
                  "command residual proportional to the command's rate of change", ("command",), (),
                  ("dead_time", "lag")),
        Candidate("imu_bias", "constant IMU bias", "constant offset in the IMU channels",
                  ("imu",), ("bias",)),
    )
}  # fmt: skip


def candidate(name: str) -> Candidate:
    """The candidate named ``name``; ``KeyError`` with the known names otherwise."""
    try:
        return CANDIDATES[name]
    except KeyError:
        raise KeyError(f"unknown effect {name!r} (known: {', '.join(EFFECT_NAMES)})") from None
