"""The CiA 402 drive profile, independent of the transport: objects, state machine, scaling, bus budget.

CiA 402 ("CANopen device profile for drives and motion control", IEC 61800-7-201) is
what a servo drive exposes over CANopen and, unchanged, over EtherCAT (CoE).  This
module holds everything about it that does not depend on the wire, so that
:mod:`drivers.canopen_drive` (the CANopen master), :mod:`drivers.cia402_node` (the
simulated drives) and an EtherCAT master would share it:

* the object indices (:class:`Index`) and the PDO layouts (:class:`PdoLayout`);
* the power state machine: :func:`decode_statusword` and :func:`encode_statusword`,
  the drive side (:class:`DriveStateMachine`) and the master side
  (:func:`next_controlword`);
* the unit scaling (:class:`AxisScaling`): encoder counts <-> metres of cable and
  per-mille torque <-> newton metres, thesis (4.32);
* the bus budget of classic CAN (:func:`bus_load`, :func:`check_bus_budget`,
  :func:`plan_buses`), with CAN FD figures for the advice it gives.

**State machine** (CiA 402 §6.3, transitions numbered as there)::

    NOT READY TO SWITCH ON --1--> SWITCH ON DISABLED --2 shutdown--> READY TO SWITCH ON
    READY TO SWITCH ON --3 switch on--> SWITCHED ON --4 enable operation--> OPERATION ENABLED
    OPERATION ENABLED --5 disable operation--> SWITCHED ON --6 shutdown--> READY TO SWITCH ON
    READY --7--> / SWITCHED ON --10--> / OPERATION ENABLED --9--> SWITCH ON DISABLED
        (disable voltage; 7 and 10 also on quick stop)
    OPERATION ENABLED --8 shutdown--> READY TO SWITCH ON
    OPERATION ENABLED --11 quick stop--> QUICK STOP ACTIVE --12 disable voltage--> SWITCH ON DISABLED
    QUICK STOP ACTIVE --16 enable operation--> OPERATION ENABLED
    any --13 fault--> FAULT REACTION ACTIVE --14--> FAULT
    FAULT --15 fault reset (rising edge of bit 7)--> SWITCH ON DISABLED

The quick-stop option code (0x605A) is 6 ("slow down on the quick-stop ramp and stay in
QUICK STOP ACTIVE"): the axis is brought to rest and held until the master disables
the voltage (12) or enables operation again (16).

**Bus budget.**  The bit length of a classic CAN data frame with an 11-bit identifier
and ``n`` data bytes, with worst-case bit stuffing, is (Davis, Burns, Bril, Lukkien,
"Controller Area Network (CAN) schedulability analysis: refuted, revisited and
revised", Real-Time Systems 35, 2007, eq. (3))::

    C(n) = g + 8 n + 13 + floor((g + 8 n - 1) / 4),   g = 34 (11-bit id; 54 for 29-bit)

where ``g + 8 n`` bits (start of frame to CRC) are subject to stuffing and 13 bits
(CRC delimiter, ACK, end of frame, 3 bits of interframe space) are not: 55 bits for
a SYNC (n = 0), 135 bits for an 8-byte PDO (111 without stuffing, whence the
"~9 000 frames/s" of 1 Mbit/s).  One control cycle carries a SYNC plus every RPDO and
TPDO of every axis on the bus; the load is ``rate * bits_per_cycle / bitrate`` plus
the heartbeats, and a configuration is accepted while that stays at or below
``max_load`` (default 80 %, the headroom for SDO, EMCY, error frames and jitter).
CAN FD frames (ISO 11898-1:2015) are estimated the same way: the arbitration phase
and the ACK/EOF/IFS at the nominal bit rate, the data phase with the stuff count,
the 17- or 21-bit CRC and its fixed stuff bits at the data bit rate.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from cdpr.signals import AxisMode
from cdpr.types import FloatArray

__all__ = [
    "DriveConfigError",
    "BusBudgetError",
    "Index",
    "DEVICE_TYPE_SERVO",
    "State",
    "Cw",
    "decode_statusword",
    "encode_statusword",
    "DriveStateMachine",
    "next_controlword",
    "MODE_CODES",
    "AxisScaling",
    "PdoEntry",
    "PdoLayout",
    "CLASSIC_LAYOUT",
    "FD_LAYOUT",
    "CLASSIC_BITRATES",
    "classic_frame_bits",
    "fd_frame_time",
    "BusLoad",
    "bus_load",
    "max_rate",
    "max_axes_per_bus",
    "check_bus_budget",
    "plan_buses",
]


class DriveConfigError(ValueError):
    """A drive or bus configuration is invalid; the message names what and why."""


class BusBudgetError(DriveConfigError):
    """The cyclic traffic of a bus configuration does not fit its bit rate at its cycle rate."""


class Index(enum.IntEnum):
    """Object dictionary indices used by the profile (CiA 301 communication, CiA 402 drive)."""

    DEVICE_TYPE = 0x1000
    ERROR_REGISTER = 0x1001
    PRODUCER_HEARTBEAT_TIME = 0x1017
    RPDO_COMMUNICATION = 0x1400  # .. 0x15FF
    RPDO_MAPPING = 0x1600  # .. 0x17FF
    TPDO_COMMUNICATION = 0x1800  # .. 0x19FF
    TPDO_MAPPING = 0x1A00  # .. 0x1BFF
    ERROR_CODE = 0x603F
    CONTROLWORD = 0x6040
    STATUSWORD = 0x6041
    QUICK_STOP_OPTION_CODE = 0x605A
    MODES_OF_OPERATION = 0x6060
    MODES_OF_OPERATION_DISPLAY = 0x6061
    POSITION_ACTUAL_VALUE = 0x6064
    VELOCITY_ACTUAL_VALUE = 0x606C
    TARGET_TORQUE = 0x6071
    MOTOR_RATED_TORQUE = 0x6076
    TORQUE_ACTUAL_VALUE = 0x6077
    TARGET_POSITION = 0x607A
    POSITION_ENCODER_RESOLUTION = 0x608F  # :1 encoder increments, :2 motor revolutions
    TORQUE_OFFSET = 0x60B2
    TARGET_VELOCITY = 0x60FF
    SUPPORTED_DRIVE_MODES = 0x6502


#: 0x1000 of a CiA 402 servo drive: profile 402 (0x0192), additional information 0x0002
DEVICE_TYPE_SERVO = 0x00020192

#: modes of operation (0x6060) of the three cyclic synchronous modes
MODE_CODES: dict[AxisMode, int] = {AxisMode.POSITION: 8, AxisMode.VELOCITY: 9, AxisMode.TORQUE: 10}


# --- the power state machine -------------------------------------------------------------
class State(enum.Enum):
    """States of the CiA 402 power state machine."""

    NOT_READY_TO_SWITCH_ON = "not ready to switch on"
    SWITCH_ON_DISABLED = "switch on disabled"
    READY_TO_SWITCH_ON = "ready to switch on"
    SWITCHED_ON = "switched on"
    OPERATION_ENABLED = "operation enabled"
    QUICK_STOP_ACTIVE = "quick stop active"
    FAULT_REACTION_ACTIVE = "fault reaction active"
    FAULT = "fault"


class Cw(enum.IntEnum):
    """Controlword (0x6040) commands, bits 0-3 and 7 (CiA 402 Table 30)."""

    DISABLE_VOLTAGE = 0x0000
    QUICK_STOP = 0x0002
    SHUTDOWN = 0x0006
    SWITCH_ON = 0x0007  # also "disable operation"
    ENABLE_OPERATION = 0x000F
    FAULT_RESET = 0x0080


# statusword (0x6041) bits
SW_READY_TO_SWITCH_ON = 1 << 0
SW_SWITCHED_ON = 1 << 1
SW_OPERATION_ENABLED = 1 << 2
SW_FAULT = 1 << 3
SW_VOLTAGE_ENABLED = 1 << 4
SW_QUICK_STOP = 1 << 5  # 0 = quick stop active
SW_SWITCH_ON_DISABLED = 1 << 6
SW_WARNING = 1 << 7
SW_REMOTE = 1 << 9
SW_TARGET_REACHED = 1 << 10
SW_FOLLOWS_COMMAND = 1 << 12  # cyclic synchronous modes: the drive follows the set-point

# (mask, value) of each state in the statusword, CiA 402 Table 31
_SW_PATTERNS: tuple[tuple[State, int, int], ...] = (
    (State.NOT_READY_TO_SWITCH_ON, 0x4F, 0x00),
    (State.SWITCH_ON_DISABLED, 0x4F, 0x40),
    (State.READY_TO_SWITCH_ON, 0x6F, 0x21),
    (State.SWITCHED_ON, 0x6F, 0x23),
    (State.OPERATION_ENABLED, 0x6F, 0x27),
    (State.QUICK_STOP_ACTIVE, 0x6F, 0x07),
    (State.FAULT_REACTION_ACTIVE, 0x4F, 0x0F),
    (State.FAULT, 0x4F, 0x08),
)
_SW_BITS: dict[State, int] = {
    State.NOT_READY_TO_SWITCH_ON: 0x0000,
    State.SWITCH_ON_DISABLED: 0x0040,
    State.READY_TO_SWITCH_ON: 0x0021 | SW_QUICK_STOP,
    State.SWITCHED_ON: 0x0023 | SW_QUICK_STOP,
    State.OPERATION_ENABLED: 0x0027 | SW_QUICK_STOP,
    State.QUICK_STOP_ACTIVE: 0x0007,
    State.FAULT_REACTION_ACTIVE: 0x000F,
    State.FAULT: 0x0008,
}


def decode_statusword(statusword: int) -> State | None:
    """The power state a statusword (0x6041) reports, or ``None`` for an invalid pattern."""
    for state, mask, value in _SW_PATTERNS:
        if statusword & mask == value:
            return state
    return None


def encode_statusword(
    state: State, *, voltage: bool = True, warning: bool = False, follows: bool = False
) -> int:
    """The statusword of a drive in ``state``.

    Parameters
    ----------
    state : the power state
    voltage : high voltage applied (bit 4), set in every state but switch on disabled
        and not ready
    warning : a warning is pending (bit 7)
    follows : in a cyclic synchronous mode with operation enabled, the drive follows the
        set-point (bit 12)
    """
    sw = _SW_BITS[state] | SW_REMOTE
    if voltage and state not in (State.SWITCH_ON_DISABLED, State.NOT_READY_TO_SWITCH_ON):
        sw |= SW_VOLTAGE_ENABLED
    if warning:
        sw |= SW_WARNING
    if follows and state is State.OPERATION_ENABLED:
        sw |= SW_FOLLOWS_COMMAND
    return sw


def _command(cw: int) -> Cw | None:
    """The device-control command in bits 0-3 of a controlword (bit 7 handled apart)."""
    if cw & 0x82 == 0x00:
        return Cw.DISABLE_VOLTAGE
    if cw & 0x86 == 0x02:
        return Cw.QUICK_STOP
    if cw & 0x87 == 0x06:
        return Cw.SHUTDOWN
    if cw & 0x8F == 0x07:
        return Cw.SWITCH_ON
    if cw & 0x8F == 0x0F:
        return Cw.ENABLE_OPERATION
    return None


class DriveStateMachine:
    """The drive side of the CiA 402 power state machine (see the module docstring).

    :meth:`controlword` applies a controlword written by the master and returns the
    transition numbers it caused; :meth:`fault` is the drive detecting an error (13, 14).
    A fault reset acts on the *rising edge* of bit 7 only, as the profile requires.
    """

    def __init__(self) -> None:
        self.state = State.NOT_READY_TO_SWITCH_ON
        self._cw = 0
        self.transitions: list[int] = []

    def initialise(self) -> None:
        """Power-on: transitions 0 and 1 (the drive's self-test passed)."""
        self.state = State.SWITCH_ON_DISABLED
        self._cw = 0

    def fault(self) -> None:
        """The drive detected an error: 13 (fault reaction) then 14 (fault)."""
        if self.state is not State.FAULT:
            self.transitions += [13, 14]
            self.state = State.FAULT

    def controlword(self, cw: int) -> list[int]:
        """Apply controlword ``cw``; the CiA 402 transition numbers taken, in order."""
        rising_reset = bool(cw & 0x80) and not (self._cw & 0x80)
        self._cw = cw
        s = self.state
        taken: list[int] = []
        if s is State.FAULT:
            if rising_reset:
                self.state = State.SWITCH_ON_DISABLED
                taken.append(15)
            self.transitions += taken
            return taken
        cmd = _command(cw)
        if s is State.SWITCH_ON_DISABLED:
            if cmd is Cw.SHUTDOWN:
                self.state, taken = State.READY_TO_SWITCH_ON, [2]
        elif s is State.READY_TO_SWITCH_ON:
            if cmd is Cw.SWITCH_ON:
                self.state, taken = State.SWITCHED_ON, [3]
            elif cmd is Cw.ENABLE_OPERATION:  # "switch on + enable operation": 3 then 4
                self.state, taken = State.OPERATION_ENABLED, [3, 4]
            elif cmd in (Cw.DISABLE_VOLTAGE, Cw.QUICK_STOP):
                self.state, taken = State.SWITCH_ON_DISABLED, [7]
        elif s is State.SWITCHED_ON:
            if cmd is Cw.ENABLE_OPERATION:
                self.state, taken = State.OPERATION_ENABLED, [4]
            elif cmd is Cw.SHUTDOWN:
                self.state, taken = State.READY_TO_SWITCH_ON, [6]
            elif cmd in (Cw.DISABLE_VOLTAGE, Cw.QUICK_STOP):
                self.state, taken = State.SWITCH_ON_DISABLED, [10]
        elif s is State.OPERATION_ENABLED:
            if cmd is Cw.SWITCH_ON:
                self.state, taken = State.SWITCHED_ON, [5]
            elif cmd is Cw.SHUTDOWN:
                self.state, taken = State.READY_TO_SWITCH_ON, [8]
            elif cmd is Cw.DISABLE_VOLTAGE:
                self.state, taken = State.SWITCH_ON_DISABLED, [9]
            elif cmd is Cw.QUICK_STOP:
                self.state, taken = State.QUICK_STOP_ACTIVE, [11]
        elif s is State.QUICK_STOP_ACTIVE:
            if cmd is Cw.DISABLE_VOLTAGE:
                self.state, taken = State.SWITCH_ON_DISABLED, [12]
            elif cmd is Cw.ENABLE_OPERATION:
                self.state, taken = State.OPERATION_ENABLED, [16]
        self.transitions += taken
        return taken


def next_controlword(state: State | None, target: State) -> int | None:
    """The controlword that moves a drive in ``state`` one step towards ``target``.

    The master side of the state machine.  ``target`` is one of switch on disabled,
    ready to switch on, switched on, operation enabled or quick stop active.  Returns
    ``None`` when the drive is already there, or when no command leads there from
    ``state`` (an unknown state, a fault reaction in progress, quick stop from a state
    that is not operation enabled, which the profile sends to switch on disabled).
    From a fault the answer is :attr:`Cw.FAULT_RESET`, which acts on its rising edge:
    the caller sends a controlword without bit 7 first if the previous one had it.
    """
    if state is target or state is None or state is State.FAULT_REACTION_ACTIVE:
        return None
    if state is State.FAULT:
        return int(Cw.FAULT_RESET)
    if target is State.SWITCH_ON_DISABLED:
        return int(Cw.DISABLE_VOLTAGE)
    if target is State.QUICK_STOP_ACTIVE:
        return int(Cw.QUICK_STOP) if state is State.OPERATION_ENABLED else None
    order = (State.SWITCH_ON_DISABLED, State.READY_TO_SWITCH_ON, State.SWITCHED_ON, State.OPERATION_ENABLED)
    if target not in order:
        raise ValueError(f"cannot aim at {target.value}")
    if state is State.NOT_READY_TO_SWITCH_ON:
        return None  # automatic transition 1
    if state is State.QUICK_STOP_ACTIVE:
        return int(Cw.ENABLE_OPERATION) if target is State.OPERATION_ENABLED else int(Cw.DISABLE_VOLTAGE)
    here, there = order.index(state), order.index(target)
    if there > here:
        return int((Cw.SHUTDOWN, Cw.SWITCH_ON, Cw.ENABLE_OPERATION)[here])
    # downwards: 5 (disable operation), 6/8 (shutdown), 7/9/10 (disable voltage)
    return int((Cw.DISABLE_VOLTAGE, Cw.SHUTDOWN, Cw.SWITCH_ON)[there])


# --- unit scaling --------------------------------------------------------------------------
_INT32 = 2**31 - 1
_INT16 = 2**15 - 1


@dataclass(frozen=True, eq=False)
class AxisScaling:
    """Conversion between SI units and the CiA 402 process data of ``m`` axes.

    Per axis, with ``c`` encoder increments per motor revolution (0x608F), the drum
    radius over the gear ratio ``rho = r_D / n`` (m/rad) and the rated torque ``M0``
    (0x6076, the motor's standstill torque):

    * motor angle ``theta = 2 pi p / c`` for a position actual value ``p`` (increments);
      cable length ``l = l_home - rho theta`` (the length at ``p = 0`` is ``l_home``),
      the same convention as :mod:`cdpr.plant` (``theta`` positive winding in);
    * cable speed ``v = -rho omega`` with ``omega = 2 pi w / c`` for a velocity actual
      value ``w`` (increments/s);
    * motor torque ``tau = tau* M0 / 1000`` for a torque in per mille of ``M0``
      (0x6071, 0x6077, 0x60B2); the cable force behind it is thesis (4.32),
      ``tau* = f r_D / M0 * 1000`` (direct drive, ``n = 1``; ``f rho`` in general).

    Set-point conversions round to the nearest integer and raise :class:`ValueError`
    when a value does not fit its object (INTEGER32 positions and speeds, INTEGER16
    torques): such a command is invalid, never silently clipped.

    Attributes
    ----------
    counts_per_rev : (m,) encoder increments per motor revolution
    rho : (m,) drum radius over gear ratio, m/rad
    rated_torque : (m,) M0, N m
    home_length : (m,) cable length at position actual value 0, m
    """

    counts_per_rev: npt.NDArray[np.int64]
    rho: FloatArray
    rated_torque: FloatArray
    home_length: FloatArray

    def __post_init__(self) -> None:
        arrs = {}
        for name in ("counts_per_rev", "rho", "rated_torque", "home_length"):
            a = np.array(getattr(self, name), dtype=float).reshape(-1)
            if not np.all(np.isfinite(a)):
                raise DriveConfigError(f"{name} must be finite, got {a.tolist()}")
            if name != "home_length" and np.any(a <= 0):
                raise DriveConfigError(f"{name} must be > 0, got {a.tolist()}")
            arrs[name] = a
        sizes = {a.size for a in arrs.values()}
        if len(sizes) != 1:
            raise DriveConfigError(
                f"scaling arrays differ in length: { {k: v.size for k, v in arrs.items()} }"
            )
        cpr = arrs["counts_per_rev"]
        if np.any(cpr != np.round(cpr)):
            raise DriveConfigError(f"counts_per_rev must be integers, got {cpr.tolist()}")
        object.__setattr__(self, "counts_per_rev", cpr.astype(np.int64))
        for name in ("rho", "rated_torque", "home_length"):
            object.__setattr__(self, name, arrs[name])

    @property
    def m(self) -> int:
        """Number of axes."""
        return int(self.rho.size)

    @property
    def rad_per_count(self) -> FloatArray:
        """Motor angle of one encoder increment, rad."""
        return 2.0 * math.pi / self.counts_per_rev

    @property
    def length_quantum(self) -> FloatArray:
        """Cable length of one encoder increment, m."""
        return self.rho * self.rad_per_count

    # actual values -> SI
    def angles(self, counts: npt.ArrayLike) -> FloatArray:
        """Motor angles (rad) of position actual values (increments)."""
        return np.asarray(counts, dtype=float) * self.rad_per_count

    def lengths(self, counts: npt.ArrayLike) -> FloatArray:
        """Cable lengths (m) of position actual values (increments)."""
        return self.home_length - self.rho * self.angles(counts)

    def velocities(self, counts_per_s: npt.ArrayLike) -> FloatArray:
        """Cable speeds (m/s, positive paying out) of velocity actual values (increments/s)."""
        return -self.rho * np.asarray(counts_per_s, dtype=float) * self.rad_per_count

    def torques(self, per_mille: npt.ArrayLike) -> FloatArray:
        """Motor torques (N m) of torque values in per mille of the rated torque."""
        return np.asarray(per_mille, dtype=float) * self.rated_torque / 1000.0

    # SI -> set-points
    def position_counts(self, lengths: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Target positions (increments, 0x607A) of cable lengths (m)."""
        theta = (self.home_length - np.asarray(lengths, dtype=float)) / self.rho
        return _fit(theta / self.rad_per_count, _INT32, "target position (increments)")

    def angle_counts(self, angles: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Position values (increments) of motor angles (rad)."""
        return _fit(np.asarray(angles, dtype=float) / self.rad_per_count, _INT32, "position (increments)")

    def velocity_counts(self, velocities: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Target velocities (increments/s, 0x60FF) of cable speeds (m/s)."""
        omega = -np.asarray(velocities, dtype=float) / self.rho
        return _fit(omega / self.rad_per_count, _INT32, "velocity (increments/s)")

    def torque_per_mille(self, torques: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Torques in per mille of ``M0`` (0x6071, 0x60B2, 0x6077) of motor torques (N m)."""
        return _fit(
            np.asarray(torques, dtype=float) / self.rated_torque * 1000.0, _INT16, "torque (per mille)"
        )

    def force_per_mille(self, forces: npt.ArrayLike) -> npt.NDArray[np.int64]:
        """Thesis (4.32): the per-mille torque ``tau* = f rho / M0 * 1000`` for cable forces ``f`` (N)."""
        return self.torque_per_mille(np.asarray(forces, dtype=float) * self.rho)


def _fit(x: FloatArray, limit: int, what: str) -> npt.NDArray[np.int64]:
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{what}: not finite")
    r = np.rint(x)
    if np.any(np.abs(r) > limit):
        raise ValueError(f"{what}: {r[np.abs(r) > limit].tolist()} outside +-{limit}")
    return r.astype(np.int64)


# --- PDO layouts ---------------------------------------------------------------------------
@dataclass(frozen=True)
class PdoEntry:
    """One object mapped into a PDO."""

    index: int
    bits: int
    name: str
    subindex: int = 0


CONTROLWORD = PdoEntry(Index.CONTROLWORD, 16, "controlword")
STATUSWORD = PdoEntry(Index.STATUSWORD, 16, "statusword")
MODES = PdoEntry(Index.MODES_OF_OPERATION, 8, "modes of operation")
MODES_DISPLAY = PdoEntry(Index.MODES_OF_OPERATION_DISPLAY, 8, "modes of operation display")
TARGET_POSITION = PdoEntry(Index.TARGET_POSITION, 32, "target position")
TARGET_VELOCITY = PdoEntry(Index.TARGET_VELOCITY, 32, "target velocity")
TARGET_TORQUE = PdoEntry(Index.TARGET_TORQUE, 16, "target torque")
TORQUE_OFFSET = PdoEntry(Index.TORQUE_OFFSET, 16, "torque offset")
POSITION_ACTUAL = PdoEntry(Index.POSITION_ACTUAL_VALUE, 32, "position actual value")
VELOCITY_ACTUAL = PdoEntry(Index.VELOCITY_ACTUAL_VALUE, 32, "velocity actual value")
TORQUE_ACTUAL = PdoEntry(Index.TORQUE_ACTUAL_VALUE, 16, "torque actual value")

_REQUIRED_RX = (CONTROLWORD, MODES, TARGET_POSITION, TARGET_VELOCITY, TARGET_TORQUE, TORQUE_OFFSET)
_REQUIRED_TX = (STATUSWORD, MODES_DISPLAY, POSITION_ACTUAL, VELOCITY_ACTUAL, TORQUE_ACTUAL)
_FD_SIZES = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


@dataclass(frozen=True)
class PdoLayout:
    """The process data of one axis: its RPDOs (master -> drive) and TPDOs (drive -> master).

    Every layout maps the controlword, the mode of operation, the three targets and the
    torque offset into the RPDOs, and the statusword, the mode display and the three
    actual values into the TPDOs, so that an axis can switch between CSP, CSV and CST
    from one cycle to the next without an SDO.  ``fd`` layouts need CAN FD frames.
    """

    name: str
    rpdos: tuple[tuple[PdoEntry, ...], ...]
    tpdos: tuple[tuple[PdoEntry, ...], ...]
    fd: bool = False

    def __post_init__(self) -> None:
        limit = 64 if self.fd else 8
        for kind, pdos, required in (("RPDO", self.rpdos, _REQUIRED_RX), ("TPDO", self.tpdos, _REQUIRED_TX)):
            if not 1 <= len(pdos) <= 4:
                raise DriveConfigError(f"layout {self.name}: 1 to 4 {kind}s, got {len(pdos)}")
            for k, entries in enumerate(pdos, start=1):
                n = sum(e.bits for e in entries) / 8
                if n > limit:
                    raise DriveConfigError(f"layout {self.name}: {kind}{k} has {n:g} bytes > {limit}")
            mapped = {e.index for entries in pdos for e in entries}
            missing = [e.name for e in required if e.index not in mapped]
            if missing:
                raise DriveConfigError(f"layout {self.name}: {kind}s lack {', '.join(missing)}")

    def frame_bytes(self, entries: tuple[PdoEntry, ...]) -> int:
        """Data bytes of the frame carrying ``entries`` (CAN FD sizes rounded up to a DLC)."""
        n = math.ceil(sum(e.bits for e in entries) / 8)
        return next(s for s in _FD_SIZES if s >= n) if self.fd else n

    def describe(self) -> str:
        """``2 RPDO + 2 TPDO`` for messages."""
        return f"{len(self.rpdos)} RPDO + {len(self.tpdos)} TPDO"


#: classic CAN: two RPDOs and two TPDOs of at most 8 bytes per axis
CLASSIC_LAYOUT = PdoLayout(
    "classic",
    rpdos=((CONTROLWORD, TARGET_POSITION, TARGET_TORQUE), (TARGET_VELOCITY, TORQUE_OFFSET, MODES)),
    tpdos=((STATUSWORD, POSITION_ACTUAL, TORQUE_ACTUAL), (VELOCITY_ACTUAL, MODES_DISPLAY)),
)
#: CAN FD: everything in one RPDO and one TPDO per axis (16-byte frames)
FD_LAYOUT = PdoLayout(
    "fd",
    rpdos=((CONTROLWORD, TARGET_POSITION, TARGET_VELOCITY, TARGET_TORQUE, TORQUE_OFFSET, MODES),),
    tpdos=((STATUSWORD, POSITION_ACTUAL, VELOCITY_ACTUAL, TORQUE_ACTUAL, MODES_DISPLAY),),
    fd=True,
)


# --- bus budget ----------------------------------------------------------------------------
CLASSIC_BITRATES = (10_000, 20_000, 50_000, 125_000, 250_000, 500_000, 800_000, 1_000_000)
DEFAULT_MAX_LOAD = 0.8
DEFAULT_FD_DATA_BITRATE = 5_000_000


def classic_frame_bits(n_bytes: int, *, extended_id: bool = False) -> int:
    """Worst-case bit length of a classic CAN data frame with ``n_bytes`` (0-8) of data.

    ``C(n) = g + 8 n + 13 + floor((g + 8 n - 1) / 4)`` with ``g = 34`` for an 11-bit and
    54 for a 29-bit identifier, including the 3-bit interframe space (Davis et al. 2007,
    eq. (3)): 55 bits for a SYNC, 135 bits for an 8-byte PDO.
    """
    if not 0 <= n_bytes <= 8:
        raise ValueError(f"a classic CAN frame carries 0-8 bytes, got {n_bytes}")
    g = 54 if extended_id else 34
    return g + 8 * n_bytes + 13 + (g + 8 * n_bytes - 1) // 4


def fd_frame_time(n_bytes: int, nominal_bitrate: float, data_bitrate: float) -> float:
    """Worst-case duration (s) of a CAN FD frame (11-bit id, bit-rate switch) with ``n_bytes``.

    Nominal phase: SOF, identifier, RRS, IDE, FDF, res, BRS (17 bits, up to 4 stuff bits)
    and ACK slot, ACK delimiter, EOF and interframe space (12 bits).  Data phase: ESI,
    DLC and data (``5 + 8 n`` bits, up to ``floor((5 + 8 n - 1) / 4)`` stuff bits), the
    4-bit stuff count and the CRC (17 bits up to 16 bytes, 21 beyond) with a fixed
    stuff bit every 4 bits, and the CRC delimiter.  An estimate of ISO 11898-1:2015.
    """
    if n_bytes not in _FD_SIZES:
        raise ValueError(f"CAN FD frames carry one of {_FD_SIZES} bytes, got {n_bytes}")
    nominal = 17 + 4 + 12
    crc = 17 if n_bytes <= 16 else 21
    dyn = 5 + 8 * n_bytes
    data = dyn + (dyn - 1) // 4 + 4 + crc + math.ceil((4 + crc) / 4) + 1
    return nominal / nominal_bitrate + data / data_bitrate


@dataclass(frozen=True)
class BusLoad:
    """Cyclic traffic of one bus: ``axes`` drives exchanging ``layout`` at ``rate_hz`` plus SYNC.

    Attributes
    ----------
    axes : drives on the bus
    rate_hz : SYNC (control) rate, Hz
    bitrate : nominal bit rate, bit/s
    layout : the PDO layout
    frames_per_cycle : SYNC + RPDOs + TPDOs of one cycle
    cycle_bus_time_s : bus time of one cycle's frames, s (worst-case stuffing)
    heartbeat_load : fraction of the bus used by the drives' heartbeats
    load : fraction of the bus used in total (cyclic + heartbeats)
    max_load : largest accepted load
    """

    axes: int
    rate_hz: float
    bitrate: float
    layout: PdoLayout
    frames_per_cycle: int
    cycle_bus_time_s: float
    heartbeat_load: float
    load: float
    max_load: float
    data_bitrate: float | None = None

    @property
    def fits(self) -> bool:
        """The load is within ``max_load`` (and one cycle's frames fit in one period)."""
        return self.load <= self.max_load + 1e-12 and self.cycle_bus_time_s * self.rate_hz <= 1.0

    @property
    def frames_per_s(self) -> float:
        """Cyclic frames per second."""
        return self.frames_per_cycle * self.rate_hz

    def describe(self) -> str:
        """One line: what the cycle needs and how much of the bus that is."""
        rate = _bitrate_text(self.bitrate, self.data_bitrate)
        if self.data_bitrate is not None:
            rate = f"CAN FD {rate}"
        return (
            f"{self.axes} axes x ({self.layout.describe()}) + SYNC at {self.rate_hz:g} Hz need "
            f"{self.frames_per_cycle} frames and {self.cycle_bus_time_s * 1e3:.3f} ms of bus time per "
            f"cycle, {self.frames_per_s:,.0f} frames/s = {100 * self.load:.1f} % of a {rate} bus "
            f"(heartbeats included; limit {100 * self.max_load:.0f} %)"
        )


def _bitrate_text(bitrate: float, data_bitrate: float | None = None) -> str:
    def one(b: float) -> str:
        return f"{b / 1e6:g} Mbit/s" if b >= 1e6 else f"{b / 1e3:g} kbit/s"

    if data_bitrate is None:
        return one(bitrate)
    return f"{one(bitrate).split()[0]}/{one(data_bitrate)}"


def bus_load(
    axes: int,
    rate_hz: float,
    *,
    layout: PdoLayout = CLASSIC_LAYOUT,
    bitrate: float = 1_000_000,
    data_bitrate: float | None = None,
    heartbeat_period: float | None = 0.05,
    max_load: float = DEFAULT_MAX_LOAD,
) -> BusLoad:
    """The cyclic load of ``axes`` drives on one bus at ``rate_hz``; see the module docstring.

    Parameters
    ----------
    axes : drives on the bus (each one node with the PDOs of ``layout``)
    rate_hz : SYNC rate, Hz
    layout : the PDO layout; an ``fd`` layout needs ``data_bitrate``
        (default 5 Mbit/s)
    bitrate : nominal bit rate, bit/s
    data_bitrate : CAN FD data-phase bit rate, bit/s (FD layouts only)
    heartbeat_period : producer heartbeat time of each drive, s (``None``: no heartbeats)
    max_load : largest accepted load (fraction of the bus)
    """
    if axes < 0 or not (math.isfinite(rate_hz) and rate_hz > 0) or not bitrate > 0:
        raise DriveConfigError(
            f"bus_load needs axes >= 0, rate > 0, bitrate > 0 (got {axes}, {rate_hz}, {bitrate})"
        )
    if not 0 < max_load <= 1:
        raise DriveConfigError(f"max_load must be in (0, 1], got {max_load}")
    sync_t = classic_frame_bits(0) / bitrate
    if layout.fd:
        dbr = float(data_bitrate or DEFAULT_FD_DATA_BITRATE)

        def frame_t(entries: tuple[PdoEntry, ...]) -> float:
            return fd_frame_time(layout.frame_bytes(entries), bitrate, dbr)
    else:
        dbr = None

        def frame_t(entries: tuple[PdoEntry, ...]) -> float:
            return classic_frame_bits(layout.frame_bytes(entries)) / bitrate

    per_axis = sum(frame_t(e) for e in layout.rpdos + layout.tpdos)
    cycle = sync_t + axes * per_axis
    hb = 0.0 if not heartbeat_period else axes * classic_frame_bits(1) / bitrate / heartbeat_period
    load = cycle * rate_hz + hb
    n_frames = 1 + axes * (len(layout.rpdos) + len(layout.tpdos))
    return BusLoad(axes, float(rate_hz), float(bitrate), layout, n_frames, cycle, hb, load, max_load, dbr)


def max_rate(
    axes: int,
    *,
    layout: PdoLayout = CLASSIC_LAYOUT,
    bitrate: float = 1_000_000,
    heartbeat_period: float | None = 0.05,
    max_load: float = DEFAULT_MAX_LOAD,
) -> float:
    """The highest SYNC rate (Hz) at which ``axes`` drives fit one bus (parameters of :func:`bus_load`)."""
    probe = bus_load(
        axes, 1.0, layout=layout, bitrate=bitrate, heartbeat_period=heartbeat_period, max_load=max_load
    )
    free = probe.max_load - probe.heartbeat_load
    return max(0.0, free / probe.cycle_bus_time_s)


def max_axes_per_bus(
    rate_hz: float,
    *,
    layout: PdoLayout = CLASSIC_LAYOUT,
    bitrate: float = 1_000_000,
    heartbeat_period: float | None = 0.05,
    max_load: float = DEFAULT_MAX_LOAD,
) -> int:
    """The most drives (at most 127) that fit one bus at ``rate_hz`` (parameters of :func:`bus_load`)."""
    n = 0
    while (
        n < 127
        and bus_load(
            n + 1,
            rate_hz,
            layout=layout,
            bitrate=bitrate,
            heartbeat_period=heartbeat_period,
            max_load=max_load,
        ).fits
    ):
        n += 1
    return n


def check_bus_budget(
    bus_axes: Sequence[int],
    rate_hz: float,
    *,
    layout: PdoLayout = CLASSIC_LAYOUT,
    bitrates: Sequence[float] | None = None,
    heartbeat_period: float | None = 0.05,
    max_load: float = DEFAULT_MAX_LOAD,
) -> list[BusLoad]:
    """The load of every bus; raises :class:`BusBudgetError` naming what would fit instead.

    The message gives, for each bus that does not fit, what its cycle needs (frames, bus
    time, frames/s, load) and then the alternatives: how many buses the axes need at
    this rate, the highest rate for the most loaded bus, and what CAN FD would give.

    Parameters
    ----------
    bus_axes : number of drives on each bus
    rate_hz : SYNC (control) rate, Hz
    layout, heartbeat_period, max_load : as for :func:`bus_load`
    bitrates : bit rate of each bus, bit/s (default 1 Mbit/s each)
    """
    rates = list(bitrates) if bitrates is not None else [1_000_000.0] * len(bus_axes)
    if len(rates) != len(bus_axes):
        raise DriveConfigError(f"{len(bus_axes)} buses but {len(rates)} bit rates")
    loads = [
        bus_load(n, rate_hz, layout=layout, bitrate=b, heartbeat_period=heartbeat_period, max_load=max_load)
        for n, b in zip(bus_axes, rates, strict=True)
    ]
    bad = [(k, ld) for k, ld in enumerate(loads) if not ld.fits]
    if not bad:
        return loads
    total = sum(bus_axes)
    lines = []
    for k, ld in bad:
        where = f"bus {k}: " if len(loads) > 1 else ""
        lines.append(f"{where}{ld.describe()}")
    worst = min(rates[k] for k, _ in bad)
    most = max(ld.axes for _, ld in bad)
    per_bus = max_axes_per_bus(
        rate_hz, layout=layout, bitrate=worst, heartbeat_period=heartbeat_period, max_load=max_load
    )
    advice = []
    if per_bus >= 1:
        need = math.ceil(total / per_bus)
        each = f"{per_bus} axis" if per_bus == 1 else f"{per_bus} axes"
        advice.append(f"use {need} buses ({each} each at {rate_hz:g} Hz)")
    else:
        advice.append(f"no bus at {_bitrate_text(worst)} carries even one axis at {rate_hz:g} Hz")
    fmax = max_rate(most, layout=layout, bitrate=worst, heartbeat_period=heartbeat_period, max_load=max_load)
    advice.append(f"<= {math.floor(fmax)} Hz for {most} axes on one bus")
    if not layout.fd:
        fd = bus_load(
            most,
            rate_hz,
            layout=FD_LAYOUT,
            bitrate=worst,
            heartbeat_period=heartbeat_period,
            max_load=max_load,
        )
        fd_per_bus = max_axes_per_bus(
            rate_hz, layout=FD_LAYOUT, bitrate=worst, heartbeat_period=heartbeat_period, max_load=max_load
        )
        fd_rate = _bitrate_text(worst, fd.data_bitrate)
        fd_text = f"CAN FD ({FD_LAYOUT.describe()} of 16 bytes per axis) at {fd_rate}"
        if fd.fits:
            advice.append(f"or {fd_text}: {100 * fd.load:.0f} % on one bus")
        elif fd_per_bus >= 1:
            n_fd = math.ceil(total / fd_per_bus)
            advice.append(f"or {fd_text}: {n_fd} buses ({100 * fd.load:.0f} % for all on one)")
    raise BusBudgetError("; ".join(lines) + "; " + ", ".join(advice))


def plan_buses(
    m: int,
    rate_hz: float,
    *,
    layout: PdoLayout = CLASSIC_LAYOUT,
    bitrate: float = 1_000_000,
    heartbeat_period: float | None = 0.05,
    max_load: float = DEFAULT_MAX_LOAD,
) -> list[list[int]]:
    """The fewest buses that carry ``m`` axes at ``rate_hz``: consecutive axes, spread evenly.

    Raises :class:`BusBudgetError` when not even one axis fits a bus.
    """
    per_bus = max_axes_per_bus(
        rate_hz, layout=layout, bitrate=bitrate, heartbeat_period=heartbeat_period, max_load=max_load
    )
    if per_bus < 1:
        check_bus_budget(
            [1],
            rate_hz,
            layout=layout,
            bitrates=[bitrate],
            heartbeat_period=heartbeat_period,
            max_load=max_load,
        )
    n_bus = math.ceil(m / per_bus)
    sizes = [m // n_bus + (1 if k < m % n_bus else 0) for k in range(n_bus)]
    out, start = [], 0
    for s in sizes:
        out.append(list(range(start, start + s)))
        start += s
    return out
