"""Choosing the drive: :func:`make_drive` builds a simulated or a CANopen drive from one setting.

``make_drive(robot, "sim")`` is a :class:`~drivers.simulated.SimulatedDrive`;
``make_drive(robot, "canopen")`` a :class:`~drivers.canopen_drive.CANopenDrive` --
with simulated CiA 402 nodes on virtual buses (:class:`~drivers.cia402_node.VirtualRobot`)
unless a real interface is given, e.g.
``make_drive(robot, DriveSpec("canopen", interface="socketcan", channels=("can0", "can1")))``.
Without an explicit kind the robot file's ``drive.kind`` decides (default ``sim``); the
buses and node ids come from its ``drive`` section, overridden by the spec.  So the
code that runs the loop is the same on either: only this setting changes.

:func:`simulated_plant` gives the plant behind a drive, the truth for a scenario's
metrics, whichever kind it is (and says so clearly on real hardware, where there is none).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any, Literal, cast, get_args

import numpy as np
import numpy.typing as npt

from cdpr.config import RobotConfig
from cdpr.kinematics import cable_lengths
from cdpr.plant import Plant
from drivers.base import Drive
from drivers.canopen_drive import CANopenDrive, NetworkConfig
from drivers.cia402 import DriveConfigError
from drivers.cia402_node import simulated_canopen_drive
from drivers.simulated import SimulatedDrive

__all__ = ["DriveKind", "DriveSpec", "make_drive", "simulated_plant"]

DriveKind = Literal["sim", "canopen"]
_KINDS: tuple[str, ...] = get_args(DriveKind)
#: timeouts of a CANopen drive in front of simulated nodes, s (see make_drive): the nodes
#: share the interpreter with the master and the plant, so on a loaded 2-core machine an
#: SDO answer took more than 0.5 s (measured: a CI failure); 2 s costs nothing in simulation
SIM_RESPONSE_TIMEOUT = 2.0
SIM_HEARTBEAT_TIMEOUT = 2.0
SIM_SDO_TIMEOUT = 2.0


@dataclass(frozen=True)
class DriveSpec:
    """Which drive to build, as chosen on the command line.

    Attributes
    ----------
    kind : ``"sim"`` or ``"canopen"``; ``None``: the robot file's ``drive.kind`` (default sim)
    interface : python-can interface of every bus (``socketcan``, ``pcan``, ``virtual``, ...)
    channels : one channel per bus (``("can0", "can1")``)
    bitrate : bit rate of every bus, bit/s
    simulate : run simulated CiA 402 nodes behind the buses; ``None``: exactly when
        every bus is ``virtual``
    record : record every cycle into this ``NAME.cdpr`` recording
        (:class:`drivers.recording.RecordingDrive`); ``None``: no recording
    """

    kind: DriveKind | None = None
    interface: str | None = None
    channels: tuple[str, ...] = ()
    bitrate: int | None = None
    simulate: bool | None = None
    record: str | None = None

    def __post_init__(self) -> None:
        if self.kind is not None and self.kind not in _KINDS:
            raise DriveConfigError(f"drive kind must be one of {', '.join(_KINDS)}, got {self.kind!r}")
        chans = (self.channels,) if isinstance(self.channels, str) else tuple(self.channels)
        if any(not isinstance(c, str) or not c.strip() for c in chans):
            raise DriveConfigError(f"CAN channels must be non-empty names, got {list(chans)}")
        object.__setattr__(self, "channels", tuple(c.strip() for c in chans))
        if self.interface is not None and not self.interface.strip():
            raise DriveConfigError("the CAN interface must be a non-empty name")
        if self.bitrate is not None and self.bitrate <= 0:
            raise DriveConfigError(f"the CAN bit rate must be > 0, got {self.bitrate}")

    @classmethod
    def of(cls, value: str | DriveSpec | None) -> DriveSpec:
        """A spec from a kind name, a spec, or ``None`` (the robot file decides)."""
        if isinstance(value, DriveSpec):
            return value
        if value is None:
            return cls()
        if value not in _KINDS:
            raise DriveConfigError(f"drive kind must be one of {', '.join(_KINDS)}, got {value!r}")
        return cls(kind=cast(DriveKind, value))

    def resolved_kind(self, robot: RobotConfig) -> DriveKind:
        """The kind to build for ``robot``."""
        if self.kind is not None:
            return self.kind
        return robot.drive.kind if robot.drive is not None else "sim"


def make_drive(
    robot: RobotConfig,
    drive: str | DriveSpec | None = "sim",
    *,
    seed: int = 0,
    pose: npt.ArrayLike | None = None,
    tensions: npt.ArrayLike | None = None,
    loss_rate: float = 0.0,
    latency: float = 0.0,
    **network_options: Any,
) -> Drive:
    """The drive ``drive`` names for ``robot``, not yet started.

    Parameters
    ----------
    robot : the robot (its ``drive`` section configures a CANopen drive)
    drive : ``"sim"``, ``"canopen"``, a :class:`DriveSpec`, or ``None`` for the robot
        file's choice
    seed, pose, tensions : of the simulated plant (a simulated drive or simulated nodes);
        ``pose`` is also the homing pose of a real CANopen drive (its cable lengths are
        the lengths at encoder zero; default the centre of the workspace box)
    loss_rate, latency : bus faults of simulated nodes
        (:class:`~drivers.cia402_node.VirtualRobot`)
    network_options : further :class:`~drivers.canopen_drive.NetworkConfig` fields
        (``heartbeat_timeout=0.2``, ``sync="periodic"`` ...).  With simulated nodes the
        defaults of the response and heartbeat timeouts are 2 s unless the
        robot file or these options set them: the simulation is not real-time (a
        period of the plant may take longer than the period it simulates)

    Raises
    ------
    DriveConfigError : an unknown kind or an inconsistent bus configuration
    BusBudgetError : the buses cannot carry the PDOs at the control rate
    FileExistsError : ``drive.record`` names a recording that exists already
    """
    spec = DriveSpec.of(drive)
    drv = _make(robot, spec, seed, pose, tensions, loss_rate, latency, network_options)
    if spec.record is None:
        return drv
    from drivers.recording import RecordingDrive

    return RecordingDrive(drv, spec.record, robot, notes=f"{spec.resolved_kind(robot)} drive")


def _make(
    robot: RobotConfig,
    spec: DriveSpec,
    seed: int,
    pose: npt.ArrayLike | None,
    tensions: npt.ArrayLike | None,
    loss_rate: float,
    latency: float,
    network_options: dict[str, Any],
) -> Drive:
    kind = spec.resolved_kind(robot)
    if kind == "sim":
        if spec.interface or spec.channels or spec.bitrate:
            raise DriveConfigError("CAN interface, channel and bit rate apply to --drive canopen only")
        return SimulatedDrive(robot, seed=seed, pose=pose, tensions=tensions)
    net = NetworkConfig.from_robot(
        robot,
        interface=spec.interface,
        channels=spec.channels or None,
        bitrate=spec.bitrate,
        **network_options,
    )
    simulate = (
        spec.simulate if spec.simulate is not None else all(b.interface == "virtual" for b in net.buses)
    )
    if simulate:
        if "response_timeout" not in network_options:
            net = replace(net, response_timeout=SIM_RESPONSE_TIMEOUT)
        if "heartbeat_timeout" not in network_options and robot.drive is None:
            net = replace(net, heartbeat_timeout=SIM_HEARTBEAT_TIMEOUT)
        if "sdo_timeout" not in network_options:
            net = replace(net, sdo_timeout=SIM_SDO_TIMEOUT)
        drv, _ = simulated_canopen_drive(
            robot, seed=seed, pose=pose, tensions=tensions, network=net, loss_rate=loss_rate, latency=latency
        )
        return drv
    if loss_rate or latency:
        raise DriveConfigError("bus faults (loss_rate, latency) can only be injected into simulated nodes")
    if pose is None:
        centre = (np.array(robot.workspace.min) + np.array(robot.workspace.max)) / 2
        pose0 = np.concatenate([centre, np.zeros(3)])
    else:
        pose0 = np.asarray(pose, dtype=float)
    home = cable_lengths(pose0, robot, "simplified")
    return CANopenDrive(robot, net, home_lengths=home)


def simulated_plant(drive: Drive) -> Plant:
    """The simulated plant behind ``drive`` (the truth); ``ValueError`` on real hardware."""
    plant = getattr(drive, "plant", None)
    if isinstance(plant, Plant):
        return plant
    raise ValueError(
        f"{type(drive).__name__} talks to real drives: there is no simulated plant to take the truth from"
    )
