"""Demo and test recordings for the discrepancy workflow: the simulated plant with hidden effects.

:func:`make_recording` runs the simulated MiCaRoSi (:class:`drivers.simulated.SimulatedDrive`
around :mod:`cdpr.plant`) in torque mode under a joint-space PID
(:class:`controllers.joint_space.JointSpacePID`) that tracks a multi-sine excitation of
all six degrees of freedom (every cable reverses its speed many times), with the chosen
effects switched on in the plant only.  The recording's robot file is the *nominal* one
(the effects hidden), so :func:`calibration.diagnose.diagnose` has to find them.

This module plays the part of the rig: it may look at the plant's true state to write a
motion-capture column (true pose plus Gaussian noise, as a camera system would measure
it) and adds Gaussian noise to the torque read-back (the drive's current measurement).
The workflow itself never sees anything but the recording.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from calibration.effects import EFFECT_NAMES
from cdpr.config import RobotConfig, load_robot
from cdpr.recording import Recording, RecordingWriter, read_recording
from controllers.joint_space import JointSpacePID
from drivers.base import AxisMode, Command
from drivers.factory import make_drive, simulated_plant

__all__ = ["NOISE_LEVELS", "NoiseLevel", "hidden_truth", "make_recording", "demo_robot", "param_error"]


@dataclass(frozen=True)
class NoiseLevel:
    """Measurement noise of a demo recording (standard deviations).

    Attributes
    ----------
    torque : N m, added to the torque read-back
    encoder : rad, encoder angle noise (plant effect ``encoder``)
    mocap_pos : m, motion-capture position noise
    mocap_rot : rad, motion-capture orientation noise
    imu_acc : m/s^2, IMU specific-force noise
    imu_gyro : rad/s, IMU angular-rate noise
    """

    torque: float
    encoder: float
    mocap_pos: float
    mocap_rot: float
    imu_acc: float
    imu_gyro: float


NOISE_LEVELS: dict[str, NoiseLevel] = {
    "low": NoiseLevel(
        torque=0.002, encoder=2e-5, mocap_pos=2e-4, mocap_rot=4e-4, imu_acc=0.02, imu_gyro=0.002
    ),
    "high": NoiseLevel(
        torque=0.006, encoder=6e-5, mocap_pos=5e-4, mocap_rot=1e-3, imu_acc=0.06, imu_gyro=0.006
    ),
}


def demo_robot(control_period: float = 0.001) -> RobotConfig:
    """The nominal MiCaRoSi preset with control period ``control_period`` (s)."""
    robot = load_robot("micarosi")
    st = robot.sample_times.model_dump()
    st["control"] = float(control_period)
    return robot.replace(sample_times=st)


def hidden_truth(name: str, robot: RobotConfig, seed: int = 0) -> tuple[dict[str, Any], dict[str, Any]]:
    """The plant ``effects`` section and the true parameters of hidden effect ``name``.

    The true parameters are in the units and shapes of :mod:`calibration.effects`
    (what :func:`calibration.diagnose.diagnose` reports).  ``seed`` varies the random
    parts (anchor offsets, drum radius scales, the CoM offset's direction).
    """
    if name not in EFFECT_NAMES:
        raise ValueError(f"unknown effect {name!r} (known: {', '.join(EFFECT_NAMES)})")
    rng = np.random.default_rng(1000 + seed)
    m = robot.m
    Tc = robot.sample_times.control
    if name == "viscous_friction":
        b = 0.010 * (1 + 0.2 * rng.uniform(-1, 1))
        return {"friction": {"viscous": b}}, {"viscous": b}
    if name == "coulomb_friction":
        c = 0.05 * (1 + 0.2 * rng.uniform(-1, 1))
        return {"friction": {"coulomb": c, "static": c}}, {"coulomb": c}
    if name == "stribeck_friction":
        c = 0.04 * (1 + 0.2 * rng.uniform(-1, 1))
        s = 2.5 * c
        ws = 2.0 * (1 + 0.2 * rng.uniform(-1, 1))
        eff = {"coulomb": c, "static": s, "stribeck_velocity": ws, "stribeck_exponent": 2.0}
        return {"friction": eff}, {"coulomb": c, "static": s, "stribeck_velocity": ws}
    if name == "cable_elasticity":
        return {"cable_elasticity": {}}, {"EA": float(robot.cable.axial_stiffness)}
    if name == "pulley_kinematics":
        return {"pulley_kinematics": {}}, {"pulley_radius": float(np.mean(robot.pulley_radii))}
    if name == "com_offset":
        d = rng.normal(size=3)
        d = 0.03 * d / np.linalg.norm(d)
        return {"platform_error": {"com_offset": d.tolist()}}, {"com_offset": d.tolist()}
    if name == "payload_mass":
        mp = 0.3 * (1 + 0.2 * rng.uniform(-1, 1))
        return {"platform_error": {"payload_mass": mp}}, {"payload_mass": mp}
    if name == "anchor_error":
        off = rng.normal(0.0, 0.005, size=(m, 3))
        return {"geometry_error": {"anchor_offset": off.tolist()}}, {"anchor_offset": off.tolist()}
    if name == "drum_radius":
        sc = 1.0 + rng.normal(0.0, 0.02, size=m)
        return {"geometry_error": {"drum_radius_scale": sc.tolist()}}, {"drum_radius_scale": sc.tolist()}
    if name == "actuation_delay":
        k = int(rng.integers(8, 15))  # ms-scale dead time as whole control periods
        dead = k * Tc if Tc <= 0.002 else max(3, round(0.012 / Tc)) * Tc
        return {"actuation": {"torque_dead_time": dead}}, {"dead_time": dead}
    # imu_bias
    sign = rng.choice([-1.0, 1.0], size=6)
    bias = sign * np.concatenate([rng.uniform(0.05, 0.15, 3), rng.uniform(0.003, 0.008, 3)])
    return {"imu": {"bias": bias.tolist()}}, {"bias": bias.tolist()}


def _excitation(t: float, pose0: np.ndarray, scale: float, phase: np.ndarray) -> np.ndarray:
    """Multi-sine reference pose (6,) in m and rad around ``pose0``."""
    amp = scale * np.array([0.10, 0.10, 0.08, np.radians(4.0), np.radians(4.0), np.radians(6.0)])
    f1 = np.array([0.23, 0.31, 0.41, 0.37, 0.29, 0.19])
    f2 = np.array([0.53, 0.67, 0.59, 0.71, 0.83, 0.61])
    ramp = min(1.0, t / 1.0) ** 2
    s = 0.7 * np.sin(2 * np.pi * f1 * t + phase) + 0.3 * np.sin(2 * np.pi * f2 * t + 2 * phase)
    return pose0 + ramp * amp * s


def make_recording(
    effects: dict[str, Any] | None,
    *,
    duration: float = 20.0,
    control_period: float = 0.004,
    noise: str | NoiseLevel = "low",
    seed: int = 0,
    path: str | Path | None = None,
    excitation_scale: float = 1.0,
) -> Recording:
    """Simulate a run with the plant ``effects`` hidden and return (and optionally write) it.

    Parameters
    ----------
    effects : the plant's ``effects`` section (e.g. from :func:`hidden_truth`); ``None``: none
    duration : s of recording
    control_period : s, the control (and recording) period
    noise : a key of :data:`NOISE_LEVELS` or a :class:`NoiseLevel`
    seed : seeds the plant, the noise and the excitation phases
    path : write the recording there (a ``.cdpr`` directory) when given
    excitation_scale : multiplies the excitation amplitudes
    """
    nl = NOISE_LEVELS[noise] if isinstance(noise, str) else noise
    nominal = demo_robot(control_period)
    eff: dict[str, Any] = {k: dict(v) for k, v in (effects or {}).items()}
    eff.setdefault("encoder", {})["noise_std"] = nl.encoder
    imu = eff.setdefault("imu", {})
    imu["noise_std"] = [nl.imu_acc] * 3 + [nl.imu_gyro] * 3
    plant_robot = nominal.replace(effects=eff)
    rng = np.random.default_rng(seed + 7)
    phase = rng.uniform(0, 2 * np.pi, 6)
    drv = make_drive(plant_robot, "sim", seed=seed)
    plant = simulated_plant(drv)
    pose0 = plant.pose0.copy()
    ctrl = JointSpacePID(nominal, pose0)
    m = nominal.m
    n = int(round(duration / control_period))
    channels = ["imu", "mocap", "pose", "ref", "tension_cmd"]
    from cdpr.recording import columns_for

    cols = columns_for(m, channels)
    idx = {c: k for k, c in enumerate(cols)}
    rows = np.zeros((n, len(cols)))
    drv.start()
    drv.activate()
    prev_cmd = np.zeros(m)
    try:
        for k in range(n):
            meas = drv.read()
            t = k * control_period
            ref = _excitation(t, pose0, excitation_scale, phase)
            try:
                if k % 4 == 0:  # the reference is smooth: a new tension distribution every 4th cycle
                    ctrl.set_reference(ref)
            except ValueError:  # outside the feasible tensions: keep the previous reference
                pass
            tau = ctrl.update(meas.lengths, meas.velocities, control_period)
            drv.write(Command.uniform(AxisMode.TORQUE, tau))
            s = plant.state
            row = rows[k]
            row[0] = t
            row[idx["mode_0"] : idx["mode_0"] + m] = 3  # recording format: 3 = torque mode
            row[idx["setpoint_0"] : idx["setpoint_0"] + m] = tau
            row[idx["length_0"] : idx["length_0"] + m] = meas.lengths
            row[idx["velocity_0"] : idx["velocity_0"] + m] = meas.velocities
            row[idx["torque_0"] : idx["torque_0"] + m] = meas.torques + rng.normal(0, nl.torque, m)
            if meas.imu is not None:
                row[idx["imu_0"] : idx["imu_0"] + 6] = meas.imu
            mc = s.pose + np.concatenate([rng.normal(0, nl.mocap_pos, 3), rng.normal(0, nl.mocap_rot, 3)])
            row[idx["mocap_0"] : idx["mocap_0"] + 6] = mc
            row[idx["pose_0"] : idx["pose_0"] + 6] = ref  # no estimator in this loop: the reference
            row[idx["ref_0"] : idx["ref_0"] + 6] = ref
            row[idx["tension_cmd_0"] : idx["tension_cmd_0"] + m] = ctrl.last_tensions
            prev_cmd = tau
    finally:
        drv.stop()
    del prev_cmd
    if not np.all(np.isfinite(rows)):
        raise RuntimeError("the demo simulation produced non-finite values")
    data = {c: rows[:, k] for k, c in enumerate(cols)}
    data.pop("pose_0")  # the pose estimate columns are the reference here: drop the group
    for j in range(1, 6):
        data.pop(f"pose_{j}")
    channels = ["imu", "mocap", "ref", "tension_cmd"]
    meta: dict[str, Any] = {
        "format": "cdpr-recording", "version": 1, "robot": nominal.model_dump(mode="json"), "m": m,
        "sample_rate_hz": 1.0 / control_period, "control_mode": "torque",
        "notes": f"calibration demo, hidden effects: {sorted(effects or {})}", "channels": channels,
    }  # fmt: skip
    if path is not None:
        w = RecordingWriter(
            path, m, robot=meta["robot"], sample_rate_hz=1.0 / control_period, channels=channels,
            control_mode="torque", notes=str(meta["notes"]), flush_seconds=max(1.0, duration + 1.0),
        )  # fmt: skip
        wcols = w.columns
        block = np.column_stack([data[c] for c in wcols])
        for r in block:
            w.append(r)
        w.close()
        return read_recording(w.path)
    return Recording(data, meta)


def demo_recording(
    effect: str,
    *,
    seed: int = 0,
    duration: float = 30.0,
    control_period: float = 0.002,
    noise: str = "low",
    out: Path | None = None,
) -> Recording:
    """The recording of ``cdpr diagnose --demo EFFECT``: ``effect`` (or ``"none"``) hidden.

    Written to ``out/demo-recording.cdpr`` when ``out`` is given (replaced if present).
    """
    if effect != "none" and effect not in EFFECT_NAMES:
        raise ValueError(f"--demo: unknown effect {effect!r} (known: none, {', '.join(EFFECT_NAMES)})")
    robot = demo_robot(control_period)
    eff = {} if effect == "none" else hidden_truth(effect, robot, seed)[0]
    path = None
    if out is not None:
        import shutil

        out.mkdir(parents=True, exist_ok=True)
        path = out / "demo-recording.cdpr"
        if path.exists():
            shutil.rmtree(path)
    return make_recording(
        eff, duration=duration, control_period=control_period, noise=noise, seed=seed, path=path
    )


def param_error(truth: dict[str, Any], fitted: dict[str, Any]) -> float:
    """Largest relative error of ``fitted`` over the parameters of :func:`hidden_truth` (for
    the drum-radius scales, of ``scale - 1``): how the tests and the benchmark score a fit."""
    worst = 0.0
    for key, tv in truth.items():
        t = np.asarray(tv, dtype=float)
        f = np.asarray(fitted[key], dtype=float)
        if key == "drum_radius_scale":
            t, f = t - 1.0, f - 1.0
        worst = max(worst, float(np.linalg.norm(f - t)) / max(float(np.linalg.norm(t)), 1e-12))
    return worst
