"""A drive that records what passes through it, in the run recording format.

:class:`RecordingDrive` wraps any :class:`~drivers.base.Drive` and writes one row of
:mod:`cdpr.recording` per :meth:`write`: the command written, beside the measurement
read before it in the same cycle (time, encoder lengths, cable speeds, motor torques,
and cable forces and IMU when the drive delivers them).  Behind a simulated drive it
also records the plant's true pose as the ``mocap`` group -- a noise-free motion capture
(the metadata's ``notes`` say so), which is what kinematic calibration and the
discrepancy workflow compare the model with.  Everything else (start, stop, health,
fault injection, the plant) is the wrapped drive's.

The optional groups are fixed by the first row: a group the drive delivers then is
recorded in every row (an IMU sample that did not arrive in a cycle repeats the last
one, as a zero-order hold); one it does not deliver then is absent.  The recording is
closed -- its part files merged into ``run.parquet`` -- when the drive stops; a killed
process leaves the parts, readable up to the last second (:class:`cdpr.recording.RecordingWriter`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from cdpr.config import RobotConfig
from cdpr.recording import MODE_NAMES, RecordingWriter, mode_codes
from cdpr.signals import Command, Measurement
from drivers.base import Drive, Health, Lifecycle, WriteStatus

__all__ = ["RecordingDrive"]


class RecordingDrive(Drive):
    """Record every cycle of ``inner`` into ``path`` (a ``NAME.cdpr`` directory).

    Parameters
    ----------
    inner : the drive that talks to the robot (simulated or real)
    path : the recording to create; an existing one is never overwritten
        (:class:`FileExistsError`)
    robot : the robot file stored in the recording's metadata
    notes : free text for the metadata
    """

    def __init__(self, inner: Drive, path: str | Path, robot: RobotConfig, notes: str = "") -> None:
        self.inner = inner
        self.robot = robot
        self.path = self.path_of(path)
        if self.path.exists():
            raise FileExistsError(f"recording {self.path} exists already; nothing was overwritten")
        self.notes = notes
        self.writer: RecordingWriter | None = None
        self._last: Measurement | None = None
        self._imu: np.ndarray | None = None
        self._cols: dict[str, int] = {}
        self._row: np.ndarray | None = None

    @staticmethod
    def path_of(path: str | Path) -> Path:
        """Where the recording named ``path`` goes: ``path``, with ``.cdpr`` added if missing."""
        p = Path(path)
        return p if p.suffix == ".cdpr" else p.with_name(p.name + ".cdpr")

    def __getattr__(self, name: str) -> Any:  # the plant, gains, inject, t, ...
        if name == "inner":
            raise AttributeError(name)
        return getattr(self.inner, name)

    # -- the Drive interface ------------------------------------------------------------
    def start(self) -> None:
        self.inner.start()

    def activate(self) -> None:
        self.inner.activate()

    def deactivate(self) -> None:
        self.inner.deactivate()

    def read(self) -> Measurement:
        meas = self.inner.read()
        self._last = meas
        if meas.imu is not None:
            self._imu = np.asarray(meas.imu, dtype=float)
        return meas

    def write(self, command: Command) -> WriteStatus:
        status = self.inner.write(command)
        if self._last is not None:
            self._record(self._last, command)
        return status

    def stop(self) -> None:
        try:
            self.inner.stop()
        finally:
            if self.writer is not None:
                self.writer.close()

    def prepare(self) -> None:
        self.inner.prepare()

    def health(self) -> Health:
        return self.inner.health()

    @property
    def state(self) -> Lifecycle:
        return self.inner.state

    # -- rows -----------------------------------------------------------------------------
    def _truth(self) -> np.ndarray | None:
        from cdpr.plant import Plant

        plant = getattr(self.inner, "plant", None)
        return np.asarray(plant.state.pose, dtype=float) if isinstance(plant, Plant) else None

    def _open(self, meas: Measurement, command: Command) -> RecordingWriter:
        channels = []
        if meas.forces is not None:
            channels.append("force")
        if self._imu is not None:
            channels.append("imu")
        truth = self._truth() is not None
        if truth:
            channels.append("mocap")
        modes = set(mode_codes(command.modes))
        mode = MODE_NAMES[modes.pop()] if len(modes) == 1 else "mixed"
        notes = self.notes + ("; mocap_* is the simulated plant's true pose (noise-free)" if truth else "")
        w = RecordingWriter(
            self.path, self.robot.m, self.robot.model_dump(mode="json"),
            1.0 / float(self.robot.sample_times.control), channels=channels, control_mode=mode,
            notes=notes.strip("; "),
        )  # fmt: skip
        self._cols = {c: w.column_index(c) for c in w.columns if c.endswith("_0") or c == "t"}
        self._row = np.zeros(len(w.columns))
        return w

    def _record(self, meas: Measurement, command: Command) -> None:
        if self.writer is None:
            self.writer = self._open(meas, command)
        m, ci, row = self.robot.m, self._cols, self._row
        assert row is not None
        row[ci["t"]] = meas.t
        row[ci["mode_0"] : ci["mode_0"] + m] = mode_codes(command.modes)
        row[ci["setpoint_0"] : ci["setpoint_0"] + m] = command.setpoints
        ff = command.feedforward
        row[ci["feedforward_0"] : ci["feedforward_0"] + m] = 0.0 if ff is None else ff
        row[ci["length_0"] : ci["length_0"] + m] = meas.lengths
        row[ci["velocity_0"] : ci["velocity_0"] + m] = meas.velocities
        row[ci["torque_0"] : ci["torque_0"] + m] = meas.torques
        if "force_0" in ci:
            row[ci["force_0"] : ci["force_0"] + m] = np.nan if meas.forces is None else meas.forces
        if "imu_0" in ci:
            row[ci["imu_0"] : ci["imu_0"] + 6] = self._imu
        if "mocap_0" in ci:
            row[ci["mocap_0"] : ci["mocap_0"] + 6] = self._truth()
        self.writer.append(row)
