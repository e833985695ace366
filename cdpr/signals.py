"""The signals exchanged with drives: measurements, commands and axis modes.

They live in ``cdpr`` (the bottom layer) because both the control stack
(``controllers``) and the drives (``drivers``) speak them; ``drivers.base`` re-exports
them.  Units: lengths in m, speeds in m/s, motor torques in N m, cable forces in N,
time in s.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from cdpr.arguments import all_finite
from cdpr.types import FloatArray

__all__ = ["AxisMode", "Measurement", "Command"]


class AxisMode(enum.IntEnum):
    """Operating mode of one axis (values as CiA 402 modes of operation, 0x6060)."""

    POSITION = 8  # cyclic synchronous position: set-point = cable length, m
    VELOCITY = 9  # cyclic synchronous velocity: set-point = cable speed, m/s
    TORQUE = 10  # cyclic synchronous torque: set-point = motor torque, N m


@dataclass(frozen=True)
class Measurement:
    """One sample of all axes.

    Attributes
    ----------
    t : time of the sample in s (the drive's clock)
    lengths : (m,) cable lengths from the encoders, m (nominal drum radius)
    velocities : (m,) cable speeds, m/s (positive = paying out)
    torques : (m,) motor torques, N m (positive = winding in)
    motor_angles : (m,) encoder angles, rad
    forces : (m,) cable forces in N, or ``None`` without force sensors
    imu : (6,) IMU sample (specific force m/s^2 and angular rate rad/s in the platform
        frame), or ``None`` without an IMU or when no new IMU sample arrived
    fresh : (m,) ``True`` where the axis delivered a new sample this cycle (``False`` for
        a stale or dropped one: the previous value is repeated)
    """

    t: float
    lengths: FloatArray
    velocities: FloatArray
    torques: FloatArray
    motor_angles: FloatArray
    forces: FloatArray | None = None
    imu: FloatArray | None = None
    fresh: np.ndarray = field(default_factory=lambda: np.ones(0, dtype=bool))


@dataclass(frozen=True)
class Command:
    """Set-points for all axes.

    ``modes[i]`` selects what ``setpoints[i]`` means (:class:`AxisMode`): a cable length
    (m), a cable speed (m/s) or a motor torque (N m).  ``feedforward`` (m,) is an
    optional motor torque added to the output of the low-level cascade in position and
    velocity modes (N m), as a servo drive's torque offset (0x60B2).
    """

    modes: tuple[AxisMode, ...]
    setpoints: FloatArray
    feedforward: FloatArray | None = None

    @classmethod
    def uniform(cls, mode: AxisMode, setpoints: FloatArray, feedforward: FloatArray | None = None) -> Command:
        """The same mode on every axis."""
        sp = np.asarray(setpoints, dtype=float)
        return cls((mode,) * sp.shape[0], sp, feedforward)

    def problem(self, m: int) -> str | None:
        """Why this command cannot be applied to ``m`` axes, or ``None`` when it can."""
        sp = np.asarray(self.setpoints)
        if sp.dtype.kind not in "fiub":  # strings, None, complex: not a set-point
            return f"setpoints must be real numbers, got dtype {sp.dtype}"
        sp = sp.astype(float, copy=False)
        if sp.shape != (m,):
            return f"setpoints must have shape ({m},), got {sp.shape}"
        if len(self.modes) != m:
            return f"modes must have {m} entries, got {len(self.modes)}"
        if any(not isinstance(md, AxisMode) for md in self.modes):
            return "modes must be AxisMode values"
        if not all_finite(sp):  # compiled: this runs every cycle
            return "setpoints must be finite"
        if self.feedforward is not None:
            ff = np.asarray(self.feedforward)
            real = ff.dtype.kind in "fiub"
            if not real or ff.shape != (m,) or not all_finite(ff.astype(float, copy=False)):
                return f"feedforward must be a finite ({m},) array"
        return None
