"""Replay a recording against a model: the residuals the discrepancy workflow works on.

Given a recording (:mod:`cdpr.recording`) and a robot file (the *model*, with whatever
``effects`` it already lists), :func:`replay` computes, at a decimated rate, four groups
of residual channels -- *measured minus model* -- from the recording's documented
columns only:

``torque`` (m channels, N m)
    The inverse-dynamics residual.  The measured motor torque gives the cable tensions
    through the winch model (4.30), ``f = (tau - i_M theta_ddot - tau_f(omega)) / (r_D/n)``
    (motor stiffness ``k_M`` taken as zero); the platform motion (forward kinematics
    (2.14)--(2.16) of the encoder lengths, with Savitzky--Golay smoothed derivatives)
    gives the wrench the cables must supply, ``w = M x_ddot + C x_dot - g`` (2.28), in
    Newton--Euler form.  With ``m > 6`` cables the tensions are not determined by the
    motion, so the wrench mismatch ``e_w = A f - w`` (structure matrix ``A`` of (2.22))
    is mapped back to the axes as the smallest tension change that explains it,
    ``r_tau = (r_D/n) A^T (A A^T)^{-1} e_w``: per axis, the torque the model misses.
``length`` (m channels, m)
    Cable length from the encoder (with the model's drum radius and cable stretch
    ``L (1 + f/EA)``) minus the length the model's kinematics (2.5)/(2.7) gives at the
    motion-capture pose (``mocap_*``; without it at the forward-kinematics pose, where only
    the ``m - 6`` redundant combinations are informative).  The mean per axis is removed:
    an encoder's homing offset is unknown on every rig.
``imu`` (6 channels, m/s^2 and rad/s; when the recording has ``imu_*``)
    IMU reading minus the specific force ``R^T (r_ddot + g e_z)`` and angular rate
    ``R^T omega`` of the platform origin from the motion, minus the model's IMU bias.
``command`` (m channels, N m; axes recorded in torque mode)
    Torque read back minus the torque set-point delayed by the model's dead time (the
    cyclic exchange alone delays by one period) and lagged (4.31).

Smoothing and decimation: every signal is block-averaged to about ``rate_hz`` (the
same boxcar for all, so measured and modelled quantities see the same filter) and then
Savitzky--Golay smoothed/differentiated with one window.  The noise floor of each
channel is estimated from first differences of its residual (a white-noise estimate
that a slowly varying discrepancy does not inflate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.signal import savgol_filter

from cdpr.config import RobotConfig, robot_from_dict
from cdpr.drivetrain import friction_params_from_effect
from cdpr.kinematics import ForwardKinematics, Model, cable_lengths, structure_matrix
from cdpr.recording import Recording, RecordingError
from cdpr.rotations import euler_rates_to_world_rates, rpy_to_matrix
from cdpr.types import FloatArray

__all__ = [
    "GROUPS",
    "ReplayData",
    "replay",
    "robot_of",
    "check_recording",
    "block_average",
    "smooth_sign",
    "segments_of",
]

GROUPS = ("torque", "length", "imu", "command")
_SIGN_EPS = 0.05  # rad/s, default velocity window of the smoothed sign (stiction zone)


def robot_of(rec: Recording, robot: RobotConfig | str | None = None) -> RobotConfig:
    """The model robot: ``robot`` (a config or a file/preset name) or the recording's own file."""
    from cdpr.config import load_robot

    if isinstance(robot, RobotConfig):
        return robot
    if robot is not None:
        return load_robot(robot)
    data = rec.meta.get("robot")
    if not data:
        raise RecordingError("the recording has no robot file in its metadata: pass --robot FILE")
    return robot_from_dict(dict(data), "recording metadata 'robot'")


def check_recording(rec: Recording, robot: RobotConfig) -> None:
    """Raise :class:`RecordingError` naming the problem: axis count, missing or non-finite columns."""
    m = robot.m
    if rec.m != m:
        raise RecordingError(f"recording has {rec.m} axes but the robot file '{robot.name}' has {m}")
    need = ["t"] + [
        f"{g}_{i}" for g in ("mode", "setpoint", "length", "velocity", "torque") for i in range(m)
    ]
    for c in need:
        if c not in rec.data:
            raise RecordingError(f"recording is missing column '{c}' (needed by cdpr diagnose)")
    opt = [f"imu_{k}" for k in range(6)] * ("imu_0" in rec.data) + [f"mocap_{k}" for k in range(6)] * (
        "mocap_0" in rec.data
    )
    for c in need + opt + [f"feedforward_{i}" for i in range(m) if f"feedforward_{i}" in rec.data]:
        if c not in rec.data:
            raise RecordingError(f"recording is missing column '{c}' of an optional group that is present")
        col = np.asarray(rec.data[c], dtype=float)
        bad = np.nonzero(~np.isfinite(col))[0]
        if bad.size:
            raise RecordingError(
                f"column '{c}' has {bad.size} non-finite value(s) (NaN/inf), first at row {int(bad[0])}"
            )
    n = len(rec)
    if n < 200:
        raise RecordingError(f"recording has {n} rows; cdpr diagnose needs at least 200")
    L = rec.axis("length")
    if not np.all(L > 0):
        raise RecordingError("column group 'length' must be > 0 m")


def block_average(x: FloatArray, q: int) -> FloatArray:
    """Average consecutive blocks of ``q`` rows of ``x`` (N, ...) -> (N // q, ...)."""
    if q == 1:
        return np.asarray(x, dtype=float)
    n = (x.shape[0] // q) * q
    return np.asarray(x[:n], dtype=float).reshape((n // q, q) + x.shape[1:]).mean(axis=1)


def smooth_sign(omega: FloatArray, eps: float = _SIGN_EPS) -> FloatArray:
    """``tanh(omega / eps)``: the sign with a stiction zone of half-width ~``eps`` (rad/s)."""
    return np.tanh(np.asarray(omega) / max(eps, 1e-9))


def segments_of(n: int, dt: float, seconds: float = 2.0) -> FloatArray:
    """Whole-segment index (n,) of every sample: consecutive blocks of ``seconds`` s."""
    seg_len = max(8, int(round(seconds / dt)))
    return np.asarray(np.arange(n) // seg_len, dtype=float)


@dataclass
class ReplayData:
    """Residuals and the motion they were computed at (decimated rate, SI units).

    Attributes
    ----------
    t : (N,) s
    dt : s, decimated sample period
    q : decimation factor from the recording rate
    residuals : group name -> (N, channels) residual, measured minus model
    floor : group name -> (channels,) noise-floor estimate (same units)
    pose : (N, 6) forward-kinematics pose (m, rad), the motion of the dynamics
    pose_ref : (N, 6) pose of the length channel (motion capture if recorded, else ``pose``)
    twist, accel : (N, 6) ``[r_dot, omega]`` and ``[r_ddot, omega_dot]`` (world)
    omega_m : (N, m) motor speeds, rad/s (positive winding in)
    theta_ddot : (N, m) motor accelerations, rad/s^2
    tension : (N, m) cable tensions from the torques, N
    lengths : (N, m) encoder cable lengths (as recorded, smoothed), m
    A : (N, 6, m) structure matrix at ``pose``
    P_tau : (N, m, m) map from a per-axis torque error to the ``torque`` residual
    W_tau : (N, m, 6) map from a platform wrench error to the ``torque`` residual
    rho : (m,) model drum radius over gear ratio, m/rad
    rho_nominal : (m,) the robot file's ``r_D/n`` (the drive's length conversion)
    command_raw : (N_raw, m) torque set-points at the recording rate (torque axes), or None
    torque_raw : (N_raw, m) torque read at the recording rate, or None
    torque_axes : (m,) bool, axes in torque mode throughout
    segment : (N,) whole-segment index for hold-out splits
    raw_dt : s, recording sample period
    model_kin : the kinematic model used ("simplified" or "extended")
    """

    t: FloatArray
    dt: float
    q: int
    residuals: dict[str, FloatArray]
    floor: dict[str, FloatArray]
    pose: FloatArray
    pose_ref: FloatArray
    twist: FloatArray
    accel: FloatArray
    omega_m: FloatArray
    theta_ddot: FloatArray
    tension: FloatArray
    lengths: FloatArray
    A: FloatArray
    P_tau: FloatArray
    W_tau: FloatArray
    rho: FloatArray
    rho_nominal: FloatArray
    command_raw: FloatArray | None
    torque_raw: FloatArray | None
    torque_axes: FloatArray
    segment: FloatArray
    raw_dt: float
    model_kin: str
    window: int
    robot: RobotConfig
    has_mocap: bool
    extras: dict[str, Any] = field(default_factory=dict)

    @property
    def groups(self) -> list[str]:
        """Residual groups present, in :data:`GROUPS` order."""
        return [g for g in GROUPS if g in self.residuals]

    def channel_names(self, group: str) -> list[str]:
        """Readable channel names of ``group``."""
        n = self.residuals[group].shape[1]
        if group == "imu":
            return ["imu ax", "imu ay", "imu az", "imu wx", "imu wy", "imu wz"][:n]
        return [f"cable {i} {group}" for i in range(n)]


def _rho_nominal(robot: RobotConfig) -> FloatArray:
    return np.array(
        [d.radius / mo.gear_ratio for d, mo in zip(robot.drum_list, robot.motor_list, strict=True)]
    )


def _inertia_motor(robot: RobotConfig) -> FloatArray:
    return np.array(
        [
            mo.rotor_inertia + d.inertia / mo.gear_ratio**2
            for d, mo in zip(robot.drum_list, robot.motor_list, strict=True)
        ]
    )


@dataclass(frozen=True)
class RigidBody:
    """A rigid body for the Newton--Euler wrench: mass (kg), CoM (3,) in ``K_P`` (m),
    inertia about the CoM (3, 3) in ``K_P`` (kg m^2)."""

    mass: float
    com: FloatArray
    inertia: FloatArray


def model_body(robot: RobotConfig) -> RigidBody:
    """The platform of the model: ``robot.controller_platform`` with the model's
    ``platform_error`` effect (CoM offset, payload point mass, inertia scale) applied
    (parallel-axis theorem for the payload)."""
    p = robot.controller_platform
    mass, com, Ic = (
        float(p.mass),
        np.array(p.com_vector, dtype=float),
        np.array(p.inertia_matrix, dtype=float),
    )
    pe = robot.effects.get("platform_error") or {}
    if "inertia_scale" in pe:
        w, V = np.linalg.eigh(Ic)
        Ic = (V * (w * np.asarray(pe["inertia_scale"], dtype=float))) @ V.T
    if "com_offset" in pe:
        com = com + np.asarray(pe["com_offset"], dtype=float)
    mp = float(pe.get("payload_mass", 0.0))
    if mp > 0:
        pos = np.asarray(pe.get("payload_position", [0.0, 0.0, 0.0]), dtype=float)
        new = (mass * com + mp * pos) / (mass + mp)

        def shift(d: FloatArray) -> FloatArray:
            return float(d @ d) * np.eye(3) - np.outer(d, d)

        Ic = Ic + mass * shift(com - new) + mp * shift(pos - new)
        mass, com = mass + mp, new
    return RigidBody(mass, com, Ic)


def cable_wrench(
    body: RigidBody, pose: FloatArray, twist: FloatArray, accel: FloatArray, g: float
) -> FloatArray:
    """Wrench (N, 6) the cables must exert for the motion, Newton--Euler form of (2.28).

    Force ``m (a_c - g_vec)`` with the CoM acceleration ``a_c = a + alpha x c_w + omega x
    (omega x c_w)``, and moment about the platform origin ``c_w x F + I_w alpha + omega x
    (I_w omega)``; ``I_w = R I_c R^T``, ``c_w = R c``, gravity ``g`` along ``-z``.
    """
    R = rpy_to_matrix(pose[:, 3:])
    cw = R @ body.com
    w = twist[:, 3:]
    al = accel[:, 3:]
    ac = accel[:, :3] + np.cross(al, cw) + np.cross(w, np.cross(w, cw))
    F = body.mass * (ac + np.array([0.0, 0.0, g]))
    Iw = np.einsum("nij,jk,nlk->nil", R, body.inertia, R)
    M = np.cross(cw, F) + np.einsum("nij,nj->ni", Iw, al) + np.cross(w, np.einsum("nij,nj->ni", Iw, w))
    return np.concatenate([F, M], axis=1)


def _model_geometry(robot: RobotConfig) -> tuple[RobotConfig, Model, FloatArray]:
    """Robot with the model's anchor offsets applied, the kinematic model, the drum scales."""
    ge = robot.effects.get("geometry_error") or {}
    m = robot.m
    geo = robot
    if "anchor_offset" in ge:
        a = robot.a + np.asarray(ge["anchor_offset"], dtype=float).reshape(m, 3)
        geo = robot.replace(anchors=a.tolist())
    scale = np.asarray(ge.get("drum_radius_scale", np.ones(m)), dtype=float) * np.ones(m)
    kin: Model = "extended" if "pulley_kinematics" in robot.effects else "simplified"
    return geo, kin, scale


def _fk(lengths: FloatArray, robot: RobotConfig, kin: Model, x0: FloatArray | None) -> FloatArray:
    """Forward kinematics (2.14)--(2.16) for every row of ``lengths`` (N, m), warm-started."""
    fk = ForwardKinematics(robot, model=kin, residual_tol=1e-2, max_iter=30)
    out = np.empty((lengths.shape[0], 6))
    prev = None if x0 is None else np.asarray(x0, dtype=float)
    for k in range(lengths.shape[0]):
        res = fk.solve(lengths[k], prev if k == 0 else None)
        out[k] = res.pose
        prev = res.pose
    return out


def _d1(x: FloatArray, dt: float) -> FloatArray:
    """Central first difference along axis 0 (one-sided at the ends), per second."""
    return np.asarray(np.gradient(x, dt, axis=0), dtype=float)


def _d2(x: FloatArray, dt: float) -> FloatArray:
    """Central second difference along axis 0 (ends repeated), per second squared."""
    out = np.empty_like(x, dtype=float)
    out[1:-1] = (x[2:] - 2 * x[1:-1] + x[:-2]) / dt**2
    out[0], out[-1] = out[1], out[-2]
    return out


def _noise_floor(r: FloatArray, window: int) -> FloatArray:
    """Per-channel white-noise std estimate of a Savitzky--Golay smoothed residual.

    From the first differences (robust: MAD), corrected for the smoothing: white noise
    through the filter ``h`` has ``var(y) = sum h^2`` and ``var(dy) = sum (dh)^2``."""
    from scipy.signal import savgol_coeffs

    if window > 3:
        h = savgol_coeffs(window, 3)
        dh = np.diff(np.concatenate([[0.0], h, [0.0]]))
        gain = math.sqrt(float(np.sum(h**2)) / float(np.sum(dh**2)))
    else:
        gain = 1.0 / math.sqrt(2.0)
    d = np.diff(r, axis=0)
    mad = np.median(np.abs(d - np.median(d, axis=0)), axis=0)
    return np.asarray(1.4826 * mad * gain, dtype=float)


def delayed(u: FloatArray, delay_steps: float, lag_steps: float) -> FloatArray:
    """``u`` (N, m) delayed by ``delay_steps`` samples (linear interpolation, held at the
    start) and passed through a first-order lag of time constant ``lag_steps`` samples
    (the command response (4.31))."""
    n = u.shape[0]
    idx = np.arange(n) - float(delay_steps)
    k0 = np.clip(np.floor(idx).astype(int), 0, n - 1)
    k1 = np.clip(k0 + 1, 0, n - 1)
    fr = np.clip(idx - np.floor(idx), 0.0, 1.0)[:, None]
    y = u[k0] * (1 - fr) + u[k1] * fr
    y[idx < 0] = u[0]
    if lag_steps > 0:
        from scipy.signal import lfilter

        a = math.exp(-1.0 / lag_steps)
        y = lfilter([1 - a], [1, -a], y - y[0], axis=0) + y[0]
    return np.asarray(y, dtype=float)


def replay(
    rec: Recording,
    robot: RobotConfig,
    *,
    rate_hz: float = 200.0,
    smooth_s: float = 0.06,
    segment_s: float = 2.0,
    pose_init: FloatArray | None = None,
    sign_eps: float | None = None,
) -> ReplayData:
    """Residuals of the recording ``rec`` against the model ``robot`` (see the module docstring).

    Parameters
    ----------
    rec : the recording (validated with :func:`check_recording`)
    robot : the model: robot file with the effects it already includes
    rate_hz : decimated analysis rate, Hz
    smooth_s : Savitzky--Golay window, s
    segment_s : length of the whole segments used for hold-out splits, s
    pose_init : warm start of the forward kinematics (6,); default: motion capture or the box guess
    sign_eps : rad/s, velocity scale of the smoothed sign in the model's Coulomb/Stribeck
        friction (an analysis setting, not the plant's Karnopp window); default 0.05
    """
    check_recording(rec, robot)
    t_raw = rec.t
    raw_dt = float(np.median(np.diff(t_raw)))
    q = max(1, int(round(1.0 / (rate_hz * raw_dt))))
    dt = raw_dt * q
    win = max(5, int(round(smooth_s / dt)) | 1)
    sg = dict(window_length=win, polyorder=3, axis=0, mode="interp")

    def dec(x: FloatArray) -> FloatArray:
        return block_average(np.asarray(x, dtype=float), q)

    L_raw = rec.axis("length").astype(float)
    v_raw = rec.axis("velocity").astype(float)
    tau_raw = rec.axis("torque").astype(float)
    sp_raw = rec.axis("setpoint").astype(float)
    modes = rec.axis("mode").astype(int)
    t = dec(t_raw)
    n = t.shape[0]
    if n < 3 * win:
        raise RecordingError(f"recording too short for the analysis: {n} samples at {1 / dt:.0f} Hz")
    Lb = dec(L_raw)
    L = savgol_filter(Lb, deriv=0, **sg)
    Ldd = savgol_filter(_d2(Lb, dt), deriv=0, **sg)
    vel = savgol_filter(dec(v_raw), deriv=0, **sg)
    tau = savgol_filter(dec(tau_raw), deriv=0, **sg)

    geo, kin, scale = _model_geometry(robot)
    rho_nom = _rho_nominal(robot)
    rho = rho_nom * scale
    iM = _inertia_motor(robot)
    omega = -vel / rho_nom
    thdd = -Ldd / rho_nom
    fr = friction_params_from_effect(robot.effects.get("friction"))
    tau_f = fr.viscous * omega
    if fr.coulomb > 0 or fr.static > 0:
        level = np.full_like(omega, fr.coulomb)
        if fr.stribeck_velocity > 0 and fr.static > fr.coulomb:
            level = level + (fr.static - fr.coulomb) * np.exp(
                -((np.abs(omega) / fr.stribeck_velocity) ** fr.stribeck_exponent)
            )
        tau_f = tau_f + level * smooth_sign(omega, sign_eps if sign_eps is not None else _SIGN_EPS)
    f_hat = (tau - iM * thdd - tau_f) / rho

    # the lengths the model believes: drum radius scaling about the first sample, cable stretch
    L_free = L[0] + scale * (L - L[0])
    elastic = "cable_elasticity" in robot.effects
    EA = float(robot.cable.axial_stiffness)
    L_geom = L_free * (1.0 + f_hat / EA) if elastic else L_free

    mocap = rec.six("mocap")
    has_mocap = mocap is not None
    mocap_s = None
    if mocap is not None:
        mocap_s = savgol_filter(dec(mocap), deriv=0, **sg)
    x0 = pose_init if pose_init is not None else (None if mocap_s is None else mocap_s[0])
    if mocap_s is not None:
        # encoder homing offsets: the mean difference to the lengths at the motion-capture pose
        offset = np.mean(L_geom - cable_lengths(mocap_s, geo, kin), axis=0)
        L_geom = L_geom - offset
    pose = _fk(L_geom, geo, kin, x0)
    # derivatives: differences first, then the same Savitzky-Golay smoother as every
    # measured signal, so that measured and modelled quantities see one filter
    pose_s = savgol_filter(pose, deriv=0, **sg)
    pd = savgol_filter(_d1(pose, dt), deriv=0, **sg)
    E = euler_rates_to_world_rates(pose_s[:, 3:])
    w_world = np.einsum("nij,nj->ni", E, pd[:, 3:])
    twist = np.concatenate([pd[:, :3], w_world], axis=1)
    acc_lin = savgol_filter(_d2(pose[:, :3], dt), deriv=0, **sg)
    w_raw = np.einsum("nij,nj->ni", euler_rates_to_world_rates(pose[:, 3:]), _d1(pose, dt)[:, 3:])
    alpha = savgol_filter(_d1(w_raw, dt), deriv=0, **sg)
    accel = np.concatenate([acc_lin, alpha], axis=1)

    body = model_body(robot)
    w_req = cable_wrench(body, pose_s, twist, accel, float(robot.gravity))
    pose_ref = mocap_s if mocap_s is not None else pose_s
    # the cable directions at the measured pose (motion capture when recorded): the
    # forward-kinematics pose inherits the model's geometry errors
    A = structure_matrix(pose_ref, geo, kin)  # (N, 6, m)
    AAt = np.einsum("nik,njk->nij", A, A)
    W = np.einsum("nki,nkj->nij", A, np.linalg.inv(AAt))  # A^T (A A^T)^-1, (N, m, 6)
    W_tau = rho[None, :, None] * W
    P_tau = np.einsum("nij,njk->nik", W_tau, A) / rho[None, None, :]  # torque error -> residual
    e_w = np.einsum("nij,nj->ni", A, f_hat) - w_req
    residuals: dict[str, FloatArray] = {"torque": np.einsum("nij,nj->ni", W_tau, e_w)}

    l_pose = cable_lengths(pose_ref, geo, kin)
    rl = L_geom - l_pose
    residuals["length"] = rl - rl.mean(axis=0)

    imu = rec.six("imu")
    if imu is not None:
        imu_s = savgol_filter(dec(imu), deriv=0, **sg)
        R = rpy_to_matrix(pose_s[:, 3:])
        sf = np.einsum("nji,nj->ni", R, acc_lin + np.array([0.0, 0.0, float(robot.gravity)]))
        wr = np.einsum("nji,nj->ni", R, w_world)
        bias = np.asarray((robot.effects.get("imu") or {}).get("bias", np.zeros(6)), dtype=float) * np.ones(6)
        residuals["imu"] = imu_s - np.concatenate([sf, wr], axis=1) - bias

    torque_axes = np.all(modes == 3, axis=0)
    cmd_raw = tq_raw = None
    if torque_axes.any():
        act = robot.effects.get("actuation") or {}
        d = float(act.get("torque_dead_time", act.get("dead_time", 0.0)))
        lag = float(act.get("torque_lag", act.get("lag", 0.0)))
        steps = max(1.0, round(d / raw_dt)) if d > 0 else 1.0
        cmd_raw = sp_raw[:, torque_axes]
        tq_raw = tau_raw[:, torque_axes]
        rc = tq_raw - delayed(cmd_raw, steps, lag / raw_dt)
        residuals["command"] = dec(rc)

    # drop the start (transients before the first command, filter edges) and the end
    i0 = min(n // 4, max(win, int(math.ceil(0.5 / dt))))
    i1 = n - win
    sl = slice(i0, i1)
    residuals = {g: r[sl] for g, r in residuals.items()}
    if cmd_raw is not None and tq_raw is not None:
        cmd_raw, tq_raw = cmd_raw[: i1 * q], tq_raw[: i1 * q]
    t, pose_s, pose_ref, twist, accel = t[sl], pose_s[sl], pose_ref[sl], twist[sl], accel[sl]
    omega, thdd, f_hat, L, A, P_tau, W_tau = (
        omega[sl],
        thdd[sl],
        f_hat[sl],
        L[sl],
        A[sl],
        P_tau[sl],
        W_tau[sl],
    )
    w_req, L_geom = w_req[sl], L_geom[sl]
    n = i1 - i0
    floor = {}
    for g, r in residuals.items():
        fl = _noise_floor(r, 1 if g == "command" else win)
        scale_g = np.sqrt(np.mean(r**2, axis=0))
        floor[g] = np.maximum(fl, np.maximum(1e-3 * scale_g, 1e-12))
    return ReplayData(
        t=t, dt=dt, q=q, residuals=residuals, floor=floor, pose=pose_s, pose_ref=pose_ref, twist=twist,
        accel=accel, omega_m=omega, theta_ddot=thdd, tension=f_hat, lengths=L, A=A, P_tau=P_tau,
        W_tau=W_tau, rho=rho, rho_nominal=rho_nom, command_raw=cmd_raw, torque_raw=tq_raw,
        torque_axes=torque_axes, segment=segments_of(n, dt, segment_s), raw_dt=raw_dt, model_kin=kin,
        window=win, robot=robot, has_mocap=has_mocap,
        extras={"wrench_required": w_req, "L_geom": L_geom, "geo": geo, "first": i0},
    )  # fmt: skip
