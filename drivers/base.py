"""The ``Drive`` interface: what the real-time loop talks to (ros2_control's hardware shape).

A drive owns ``m`` axes, one per cable.  The loop calls, every cycle::

    meas = drive.read()          # Measurement: time, lengths, speeds, torques, ...
    ...                          # estimate, control, supervise
    drive.write(command)         # Command: per-axis mode and set-points

Lifecycle (the meanings are part of the contract):

``configured``
    created; nothing talks to the hardware yet.  ``start()`` moves on.
``inactive``
    measurements flow (``read()`` works); commands are refused (``write`` returns
    ``WriteStatus.REFUSED``).  ``activate()`` moves on.
``active``
    commands flow.  ``deactivate()`` returns to ``inactive``.
``fault``
    a failure was detected (lost communication, a drive fault); ``read`` may still
    return the last data with ``health.ok = False``; commands are refused until
    ``reset_fault()`` returns the drive to ``inactive``.
``stopped``
    ``stop()`` was called; the axes are powered down.  Final.

In the real-time path nothing raises: ``read`` and ``write`` return statuses and the
health report says what went wrong.  Bad *arguments* (a command of the wrong size, a
non-finite set-point) are refused with ``WriteStatus.INVALID`` and never reach an axis.

Units: lengths in m, speeds in m/s, motor torques in N m, cable forces in N, time in s.
Axis positions are reported as **cable lengths** computed from the encoder with the
nominal drum radius (thesis (4.32)); the raw motor angles are there too.
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from cdpr.signals import AxisMode, Command, Measurement

__all__ = [
    "AxisMode",
    "Lifecycle",
    "WriteStatus",
    "Measurement",
    "Command",
    "Health",
    "Drive",
]


class Lifecycle(enum.Enum):
    """Lifecycle states of a drive; see the module docstring for their meanings."""

    CONFIGURED = "configured"
    INACTIVE = "inactive"
    ACTIVE = "active"
    FAULT = "fault"
    STOPPED = "stopped"


class WriteStatus(enum.Enum):
    """Outcome of :meth:`Drive.write`."""

    OK = "ok"
    REFUSED = "refused"  # not active (inactive, fault or stopped)
    INVALID = "invalid"  # wrong shape, unknown mode or non-finite set-points: nothing applied


@dataclass(frozen=True)
class Health:
    """Health report of a drive.

    ``ok`` is ``False`` when any axis is faulty or communication is lost; ``events`` lists
    what happened since the previous report, newest last, as short human-readable texts.
    """

    ok: bool
    state: Lifecycle
    axis_ok: np.ndarray
    events: tuple[str, ...] = ()


class Drive(ABC):
    """Base class of every drive implementation; see the module docstring."""

    m: int

    @abstractmethod
    def start(self) -> None:
        """``configured`` -> ``inactive``: connect, bring the axes up, start measuring."""

    @abstractmethod
    def activate(self) -> None:
        """``inactive`` -> ``active``: enable the axes so commands flow."""

    @abstractmethod
    def deactivate(self) -> None:
        """``active`` -> ``inactive``: hold, stop accepting commands."""

    @abstractmethod
    def read(self) -> Measurement:
        """The latest sample of all axes (never raises in the active states)."""

    @abstractmethod
    def write(self, command: Command) -> WriteStatus:
        """Apply set-points (only in ``active``)."""

    def prepare(self) -> None:
        """Do now the work of the next :meth:`read` that nothing before it can change.

        The real-time loop calls it after the cycle's write, in the time left before the
        next deadline.  A simulated drive integrates its plant over the next period here
        (the robot's physics, which on hardware happens outside the computer); a hardware
        drive has nothing to do (this default).
        """
        return None  # a concrete default: nothing to prepare

    @abstractmethod
    def stop(self) -> None:
        """Power the axes down and release the hardware (-> ``stopped``)."""

    @abstractmethod
    def health(self) -> Health:
        """Current health and the events since the last call."""

    @property
    @abstractmethod
    def state(self) -> Lifecycle:
        """Current lifecycle state."""
