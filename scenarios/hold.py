"""Scenario ``hold``: the platform moves to and holds a nearby pose (plant + drive end to end).

A joint-space PID with closed-form tension feed-forward
(:class:`controllers.joint_space.JointSpacePID`) commands motor torques through the
drive at the control rate -- :class:`drivers.simulated.SimulatedDrive` (``drive="sim"``)
or :class:`drivers.canopen_drive.CANopenDrive` with simulated CiA 402 nodes on virtual
CAN buses (``drive="canopen"``), made by :func:`drivers.factory.make_drive`; the
reference is the start pose moved by (10, -10, 10) mm and 2 degrees of yaw.  Metrics,
from the true plant state:

``max_pos_error_m``      largest position error after settling (t >= 1.5 s); passes at <= 1 mm
``max_rot_error_rad``    largest orientation error after settling
``settling_time_s``      when the position error last left 1 mm
``min_tension_N``, ``max_tension_N``  over the whole run; pass inside the robot's limits
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cdpr.config import RobotConfig
from cdpr.rotations import rpy_to_matrix
from controllers.joint_space import JointSpacePID
from drivers.base import AxisMode, Command, WriteStatus
from drivers.factory import DriveSpec, make_drive, simulated_plant
from scenarios.runner import ScenarioResult, register

DURATION_S = 3.0
SETTLED_AFTER_S = 1.5
STEP = np.array([0.01, -0.01, 0.01, 0.0, 0.0, np.radians(2.0)])


def _drive_name(drv: object) -> str:
    from drivers.recording import RecordingDrive

    if isinstance(drv, RecordingDrive):
        return f"{type(drv.inner).__name__}, recorded to {drv.path}"
    return type(drv).__name__


@register("hold", "move to and hold a pose with a joint-space PID (plant + drive end to end)", "micarosi")
def run(
    robot: RobotConfig, seed: int = 0, out: Path | None = None, drive: str | DriveSpec | None = None
) -> ScenarioResult:
    """Run the scenario through the drive ``drive`` names (``None``: the robot file's choice).

    See the module docstring.
    """
    drv = make_drive(robot, drive, seed=seed)
    plant = simulated_plant(drv)
    reference = plant.pose0 + STEP
    ctrl = JointSpacePID(robot, reference)
    dt = robot.sample_times.control
    n = int(round(DURATION_S / dt))
    t = np.zeros(n)
    pos_err = np.zeros(n)
    rot_err = np.zeros(n)
    tensions = np.zeros((n, robot.m))
    R_ref = rpy_to_matrix(reference[3:])
    drv.start()
    drv.activate()
    try:
        for k in range(n):
            meas = drv.read()
            tau = ctrl.update(meas.lengths, meas.velocities, dt)
            status = drv.write(Command.uniform(AxisMode.TORQUE, tau))
            if status is not WriteStatus.OK:
                raise RuntimeError(f"the drive refused the command: {status.value}")
            s = plant.state
            t[k] = s.t
            pos_err[k] = float(np.linalg.norm(s.pose[:3] - reference[:3]))
            dR = rpy_to_matrix(s.pose[3:]) @ R_ref.T
            rot_err[k] = float(np.arccos(np.clip((np.trace(dR) - 1) / 2, -1.0, 1.0)))
            tensions[k] = s.tension
    finally:
        drv.stop()
    settled = t >= SETTLED_AFTER_S
    outside = np.nonzero(pos_err > 1e-3)[0]
    settling = float(t[outside[-1]]) if outside.size else 0.0
    metrics = {
        "max_pos_error_m": float(pos_err[settled].max()),
        "max_rot_error_rad": float(rot_err[settled].max()),
        "settling_time_s": settling,
        "min_tension_N": float(tensions.min()),
        "max_tension_N": float(tensions.max()),
        "duration_s": DURATION_S,
    }
    passed = (
        metrics["max_pos_error_m"] <= 1e-3
        and metrics["min_tension_N"] >= robot.tension.min - 1e-9
        and metrics["max_tension_N"] <= robot.tension.max + 1e-9
    )
    figures: list[str] = []
    if out is not None:
        figures.append(str(_plot(t, pos_err, rot_err, tensions, robot, Path(out))))
    return ScenarioResult(
        name="hold",
        robot=robot.name,
        seed=seed,
        metrics=metrics,
        figures=figures,
        passed=passed,
        notes="passes when the position error after 1.5 s stays <= 1 mm and every tension stays "
        f"inside the robot's limits (drive: {_drive_name(drv)})",
    )


def _plot(t: np.ndarray, pos_err: np.ndarray, rot_err: np.ndarray, tensions: np.ndarray,
          robot: RobotConfig, out: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    ax[0].semilogy(t, np.maximum(pos_err, 1e-9) * 1e3)
    ax[0].axhline(1.0, color="r", ls="--", lw=1, label="1 mm")
    ax[0].set_ylabel("position error [mm]")
    ax[0].legend()
    ax[1].plot(t, np.degrees(rot_err))
    ax[1].set_ylabel("orientation error [deg]")
    ax[2].plot(t, tensions, lw=1)
    ax[2].axhline(robot.tension.min, color="k", ls=":", lw=1)
    ax[2].axhline(robot.tension.max, color="k", ls=":", lw=1)
    ax[2].set_ylabel("cable tension [N]")
    ax[2].set_xlabel("time [s]")
    fig.suptitle(f"hold: {robot.name}, step of 10 mm per axis and 2 deg yaw")
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "hold.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
