"""CiA 402 servo drives over CANopen: :class:`CANopenDrive`, the ``canopen`` package on python-can.

One :class:`CANopenDrive` owns the ``m`` axes of a robot, spread over one or more CAN
buses (one ``canopen.Network`` per bus, the axis -> bus and node-id assignment from
:class:`NetworkConfig`, usually from the robot file's ``drive`` section).  The profile
logic (state machine, scaling, PDO layouts, bus budget) is :mod:`drivers.cia402`;
this module is the CANopen transport around it.

**Configuration time** (the constructor).  The bus load of the PDO layout at the
control rate ``1 / robot.sample_times.control`` is computed for every bus and a
configuration that does not fit is refused with :class:`~drivers.cia402.BusBudgetError`
saying how much it needs and what would fit (more buses, a lower rate, CAN FD).

**Start-up** (:meth:`CANopenDrive.start`, by SDO; nothing cyclic runs yet):

1. NMT *enter pre-operational* to every node; read 0x1000 (must be a CiA 402 drive),
   0x608F (encoder increments per motor revolution) and 0x6076 (rated torque, which
   must equal the robot file's standstill torque ``M0``: thesis (4.32) scales by it);
2. write 0x605A = 6 (quick stop: ramp down and hold), 0x1017 (producer heartbeat
   time) and the PDO mapping of the layout (RPDOs and TPDOs synchronous, transmission
   type 1; unused PDOs disabled) with ``canopen``'s ``PdoMap.save``;
3. NMT *start* every node; walk the power state machine to SWITCHED ON by writing the
   controlword 0x6040 and reading back the statusword 0x6041 over SDO
   (``shutdown`` 0x06, ``switch on`` 0x07; a fault is reset first).

:meth:`~CANopenDrive.activate` sends ``enable operation`` 0x0F (-> OPERATION ENABLED),
:meth:`~CANopenDrive.deactivate` ``disable operation`` 0x07 (-> SWITCHED ON).

**The cycle** (``sync="cycle"``, the default): every :meth:`~CANopenDrive.read`
transmits one SYNC on every bus (``network.sync.transmit()``) and waits -- at most
``response_timeout`` -- for every TPDO of every axis that is still talking; the drives
sample their actual values at the SYNC and answer with their TPDOs.  The loop's own
deadline schedule is thus the SYNC producer at the control rate, and the exchange is
deterministic (one SYNC per read), which the simulated nodes of
:mod:`drivers.cia402_node` rely on to match :class:`~drivers.simulated.SimulatedDrive`
sample for sample.  :meth:`~CANopenDrive.write` fills the RPDOs (controlword, mode of
operation 0x6060, the target of the mode -- 0x607A, 0x60FF or 0x6071 -- and the torque
offset 0x60B2) and transmits them at once; a drive applies them at the next SYNC
(synchronous RPDOs).  With ``sync="periodic"`` the SYNC comes from ``canopen``'s
``SyncProducer.start(T_c)`` (a python-can cyclic task) and ``read`` waits for the TPDOs
of the next SYNC after the previous read.

**Supervision** (every read; nothing raises in the real-time path): an axis is in
fault when

* its TPDOs were not received for ``pdo_timeout_cycles`` consecutive cycles (a missing
  TPDO makes the sample stale, ``fresh = False``, and counts as a lost frame);
* its heartbeat (``canopen``'s heartbeat consumer, ``NmtMaster``) was not seen for
  ``heartbeat_timeout``, or it reports another NMT state than OPERATIONAL, or a boot-up;
* it sent an EMCY (``EmcyConsumer``) with an error code, or its statusword reports
  FAULT, or it left OPERATION ENABLED while the drive is ``active`` (SWITCHED ON while
  ``inactive``).

The first axis fault moves the drive to ``fault`` (:mod:`drivers.base`) with a health
event naming the node and the reason, and every other axis gets the ``quick stop``
controlword 0x02 in its next RPDO: it ramps down and holds.  :meth:`~CANopenDrive.stop`
sends ``quick stop`` to every axis, waits for the axes to stand still, then ``disable
voltage`` 0x00 (-> SWITCH ON DISABLED), NMT *enter pre-operational*, and closes the buses.

Units: see :class:`~drivers.cia402.AxisScaling` (counts and per mille <-> m, m/s, N m).
"""

from __future__ import annotations

import math
import struct
import threading
import time
import uuid
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, Protocol

import canopen
import numpy as np
import numpy.typing as npt
from canopen.emcy import EmcyError
from canopen.objectdictionary import ObjectDictionary, ODRecord, ODVariable
from canopen.objectdictionary import datatypes as dt
from canopen.pdo import PdoMap

from cdpr.config import RobotConfig
from cdpr.types import FloatArray
from drivers.base import AxisMode, Command, Drive, Health, Lifecycle, Measurement, WriteStatus
from drivers.cia402 import (
    CLASSIC_BITRATES,
    CLASSIC_LAYOUT,
    DEFAULT_MAX_LOAD,
    DEVICE_TYPE_SERVO,
    MODE_CODES,
    AxisScaling,
    BusLoad,
    Cw,
    DriveConfigError,
    Index,
    PdoLayout,
    State,
    check_bus_budget,
    decode_statusword,
    next_controlword,
    plan_buses,
)

if TYPE_CHECKING:
    from cdpr.plant import Plant

__all__ = [
    "BusSpec",
    "NetworkConfig",
    "BusStatistics",
    "CANopenDrive",
    "cia402_object_dictionary",
    "PdoCodec",
    "DEFAULT_COUNTS_PER_REV",
]

#: encoder increments per motor revolution of the built-in object dictionary (20 bit)
DEFAULT_COUNTS_PER_REV = 2**20
_NMT_OPERATIONAL = 5
_NMT_BOOTUP = 0
_RTT_SAMPLES = 20_000
# the power state every axis must report in each lifecycle state
_EXPECTED = {Lifecycle.ACTIVE: State.OPERATION_ENABLED, Lifecycle.INACTIVE: State.SWITCHED_ON}
# a network's receive thread waits this long per poll; closing a bus joins it (default 1 s)
_NOTIFIER_CYCLE = 0.05


# --- the built-in object dictionary -------------------------------------------------------
def _var(
    name: str, index: int, subindex: int, data_type: int, access: str, default: int, pdo: bool = False
) -> ODVariable:
    v = ODVariable(name, index, subindex)
    v.data_type = data_type
    v.access_type = access
    v.default = default
    v.pdo_mappable = pdo
    return v


def _mapping_value(index: int, subindex: int, bits: int) -> int:
    return (index << 16) | (subindex << 8) | bits


def cia402_object_dictionary(
    node_id: int,
    *,
    counts_per_rev: int = DEFAULT_COUNTS_PER_REV,
    rated_torque_mNm: int = 1000,
    layout: PdoLayout = CLASSIC_LAYOUT,
) -> ObjectDictionary:
    """The object dictionary of a CiA 402 servo drive, as the built-in default of both sides.

    Communication objects (0x1000, 0x1001, 0x1017, four RPDOs 0x1400/0x1600 and four
    TPDOs 0x1800/0x1A00 with the pre-defined COB-IDs ``0x200/0x300 + id`` and
    ``0x180/0x280 + id``) and the drive objects of the cyclic synchronous modes.  The
    default PDO mapping is ``layout`` (synchronous, transmission type 1); unused PDOs are
    disabled (bit 31 of the COB-ID).  ``canopen.export_od`` writes it as an EDS file.

    Parameters
    ----------
    node_id : 1..127
    counts_per_rev : default of 0x608F:1, encoder increments per motor revolution
    rated_torque_mNm : default of 0x6076, motor rated torque in mN m
    layout : default PDO mapping
    """
    if not 1 <= node_id <= 127:
        raise DriveConfigError(f"node id must be in 1..127, got {node_id}")
    od = ObjectDictionary()
    od.node_id = node_id
    od.device_information.product_name = "cdpr CiA 402 servo drive"
    od.device_information.vendor_name = "cdpr"
    U8, U16, U32 = dt.UNSIGNED8, dt.UNSIGNED16, dt.UNSIGNED32
    I8, I16, I32 = dt.INTEGER8, dt.INTEGER16, dt.INTEGER32
    od.add_object(_var("Device type", Index.DEVICE_TYPE, 0, U32, "ro", DEVICE_TYPE_SERVO))
    od.add_object(_var("Error register", Index.ERROR_REGISTER, 0, U8, "ro", 0, True))
    od.add_object(_var("Producer heartbeat time", Index.PRODUCER_HEARTBEAT_TIME, 0, U16, "rw", 0))
    for kind, com, mapping, cobs, pdos in (
        ("RPDO", Index.RPDO_COMMUNICATION, Index.RPDO_MAPPING, 0x200, layout.rpdos),
        ("TPDO", Index.TPDO_COMMUNICATION, Index.TPDO_MAPPING, 0x180, layout.tpdos),
    ):
        for n in range(4):
            used = n < len(pdos)
            rec = ODRecord(f"{kind}{n + 1} communication parameter", com + n)
            rec.add_member(_var("Highest sub-index supported", com + n, 0, U8, "const", 2))
            cob = cobs + 0x100 * n + node_id
            rec.add_member(_var("COB-ID", com + n, 1, U32, "rw", cob if used else cob | 0x80000000))
            rec.add_member(_var("Transmission type", com + n, 2, U8, "rw", 1))
            od.add_object(rec)
            mrec = ODRecord(f"{kind}{n + 1} mapping parameter", mapping + n)
            entries = pdos[n] if used else ()
            mrec.add_member(_var("Number of mapped objects", mapping + n, 0, U8, "rw", len(entries)))
            for s in range(1, 9):
                val = (
                    _mapping_value(entries[s - 1].index, entries[s - 1].subindex, entries[s - 1].bits)
                    if s <= len(entries)
                    else 0
                )
                mrec.add_member(_var(f"Mapped object {s}", mapping + n, s, U32, "rw", val))
            od.add_object(mrec)
    od.add_object(_var("Error code", Index.ERROR_CODE, 0, U16, "ro", 0, True))
    od.add_object(_var("Controlword", Index.CONTROLWORD, 0, U16, "rw", 0, True))
    od.add_object(_var("Statusword", Index.STATUSWORD, 0, U16, "ro", 0, True))
    od.add_object(_var("Quick stop option code", Index.QUICK_STOP_OPTION_CODE, 0, I16, "rw", 6))
    od.add_object(_var("Modes of operation", Index.MODES_OF_OPERATION, 0, I8, "rw", 8, True))
    od.add_object(_var("Modes of operation display", Index.MODES_OF_OPERATION_DISPLAY, 0, I8, "ro", 8, True))
    od.add_object(_var("Position actual value", Index.POSITION_ACTUAL_VALUE, 0, I32, "ro", 0, True))
    od.add_object(_var("Velocity actual value", Index.VELOCITY_ACTUAL_VALUE, 0, I32, "ro", 0, True))
    od.add_object(_var("Target torque", Index.TARGET_TORQUE, 0, I16, "rw", 0, True))
    od.add_object(_var("Motor rated torque", Index.MOTOR_RATED_TORQUE, 0, U32, "rw", rated_torque_mNm))
    od.add_object(_var("Torque actual value", Index.TORQUE_ACTUAL_VALUE, 0, I16, "ro", 0, True))
    od.add_object(_var("Target position", Index.TARGET_POSITION, 0, I32, "rw", 0, True))
    res = ODRecord("Position encoder resolution", Index.POSITION_ENCODER_RESOLUTION)
    res.add_member(_var("Highest sub-index supported", Index.POSITION_ENCODER_RESOLUTION, 0, U8, "const", 2))
    res.add_member(
        _var("Encoder increments", Index.POSITION_ENCODER_RESOLUTION, 1, U32, "rw", counts_per_rev)
    )
    res.add_member(_var("Motor revolutions", Index.POSITION_ENCODER_RESOLUTION, 2, U32, "rw", 1))
    od.add_object(res)
    od.add_object(_var("Torque offset", Index.TORQUE_OFFSET, 0, I16, "rw", 0, True))
    od.add_object(_var("Target velocity", Index.TARGET_VELOCITY, 0, I32, "rw", 0, True))
    od.add_object(_var("Supported drive modes", Index.SUPPORTED_DRIVE_MODES, 0, U32, "ro", 0x380))
    return od


class PdoCodec:
    """Packs and unpacks the data of one ``canopen`` ``PdoMap`` in one ``struct`` call.

    The layout (order, offsets, data types) is the map's own; setting ``var.raw`` on the
    map's variables one by one costs ~15 us each in ``canopen`` (encoding, a debug
    log line, the periodic-task update), which at 8 axes x 11 objects per cycle was a
    large part of the cycle.  Maps with entries that are not whole, aligned bytes fall
    back to the library's variables.
    """

    def __init__(self, pdo_map: PdoMap) -> None:
        self.map = pdo_map
        self.indices = [int(var.index) for var in pdo_map.map]
        fmt, offset = "<", 0
        fast = True
        for var in pdo_map.map:
            st = None if var.od.data_type is None else ODVariable.STRUCT_TYPES.get(var.od.data_type)
            if (
                st is None
                or not isinstance(st, struct.Struct)
                or var.offset != offset
                or var.length != 8 * st.size
            ):
                fast = False
                break
            fmt += st.format.lstrip("<>")
            offset += var.length
        self._struct = struct.Struct(fmt) if fast else None

    def pack(self, values: Sequence[int]) -> bytes:
        """The data bytes of the map for ``values`` (one per mapped object, in map order)."""
        if self._struct is not None:
            return self._struct.pack(*values)
        for var, v in zip(self.map.map, values, strict=True):
            var.raw = v
        return bytes(self.map.data)

    def unpack(self, data: bytes) -> tuple[int, ...]:
        """The mapped values (map order) of the data bytes ``data``."""
        if self._struct is not None:
            return tuple(self._struct.unpack_from(data))
        out = []
        for var in self.map.map:
            off, n = int(var.offset or 0) // 8, max(1, var.length // 8)
            out.append(int(var.od.decode_raw(bytes(data[off : off + n]))))
        return tuple(out)


# --- configuration -----------------------------------------------------------------------
@dataclass(frozen=True)
class BusSpec:
    """One CAN bus: a python-can interface, channel and bit rate (bit/s)."""

    channel: str
    interface: str = "virtual"
    bitrate: int = 1_000_000


@dataclass(frozen=True)
class NetworkConfig:
    """Buses, node assignment and supervision settings of a :class:`CANopenDrive`.

    Attributes
    ----------
    buses : the CAN buses (one ``canopen.Network`` each)
    axis_bus : (m,) bus index of each axis
    node_ids : (m,) node id of each axis (1..127, unique per bus)
    layout : the PDO layout (classic CAN)
    sync : ``"cycle"`` (every read sends one SYNC) or ``"periodic"`` (a SYNC producer)
    heartbeat_period : producer heartbeat time written to the drives (0x1017), s
    heartbeat_timeout : heartbeat consumer timeout, s
    pdo_timeout_cycles : consecutive cycles without an axis's TPDOs before a fault
    response_timeout : longest wait of a read for the TPDOs of one SYNC, s (``None``: two
        control periods, at least 2 ms)
    sdo_timeout : SDO response timeout during start-up and state changes, s
    max_load : largest accepted bus load (fraction)
    object_dictionary : EDS or DCF file of the drives (``None``: the built-in one)
    configure_pdos : write the PDO mapping by SDO at start-up (``False``: trust the
        drives' stored mapping to equal ``layout``)
    counts_per_rev : encoder increments per motor revolution, for drives without 0x608F
    stop_timeout : longest ramp-down of :meth:`CANopenDrive.stop` before the voltage is
        disabled, s
    """

    buses: tuple[BusSpec, ...]
    axis_bus: tuple[int, ...]
    node_ids: tuple[int, ...]
    layout: PdoLayout = CLASSIC_LAYOUT
    sync: Literal["cycle", "periodic"] = "cycle"
    heartbeat_period: float = 0.05
    heartbeat_timeout: float = 0.3
    pdo_timeout_cycles: int = 5
    response_timeout: float | None = None
    sdo_timeout: float = 0.3
    max_load: float = DEFAULT_MAX_LOAD
    object_dictionary: str | None = None
    configure_pdos: bool = True
    counts_per_rev: int | None = None
    stop_timeout: float = 0.5

    def __post_init__(self) -> None:
        object.__setattr__(self, "buses", tuple(self.buses))
        object.__setattr__(self, "axis_bus", tuple(int(b) for b in self.axis_bus))
        object.__setattr__(self, "node_ids", tuple(int(n) for n in self.node_ids))
        nb = len(self.buses)
        if nb == 0:
            raise DriveConfigError("a CANopen drive needs at least one bus")
        if len(self.axis_bus) != len(self.node_ids):
            raise DriveConfigError(
                f"axis_bus has {len(self.axis_bus)} entries but node_ids has {len(self.node_ids)}"
            )
        for k, b in enumerate(self.axis_bus):
            if not 0 <= b < nb:
                raise DriveConfigError(f"axis {k} is on bus {b} but there are {nb} buses (0..{nb - 1})")
        seen: dict[tuple[int, int], int] = {}
        for k, (b, nid) in enumerate(zip(self.axis_bus, self.node_ids, strict=True)):
            if not 1 <= nid <= 127:
                raise DriveConfigError(f"axis {k}: node id {nid} is outside 1..127")
            if (b, nid) in seen:
                raise DriveConfigError(f"axes {seen[(b, nid)]} and {k} both use node id {nid} on bus {b}")
            seen[(b, nid)] = k
        chans = [(s.interface, s.channel) for s in self.buses]
        if len(set(chans)) != len(chans):
            raise DriveConfigError(f"two buses share an interface and channel: {chans}")
        for k, s in enumerate(self.buses):
            if s.bitrate not in CLASSIC_BITRATES:
                raise DriveConfigError(
                    f"bus {k} ({s.channel}): bit rate {s.bitrate} is not a CAN bit rate {CLASSIC_BITRATES}"
                )
        if self.layout.fd:
            raise DriveConfigError(
                f"layout {self.layout.name} needs CAN FD; CANopenDrive sends classic CAN frames only"
            )
        if self.sync not in ("cycle", "periodic"):
            raise DriveConfigError(f"sync must be 'cycle' or 'periodic', got {self.sync!r}")
        for name in (
            "heartbeat_period",
            "heartbeat_timeout",
            "response_timeout",
            "sdo_timeout",
            "stop_timeout",
        ):
            v = getattr(self, name)
            if v is None and name == "response_timeout":
                continue
            if not (math.isfinite(v) and v > 0):
                raise DriveConfigError(f"{name} must be finite and > 0, got {v}")
        if self.heartbeat_timeout <= self.heartbeat_period:
            raise DriveConfigError(
                f"heartbeat_timeout ({self.heartbeat_timeout} s) must exceed heartbeat_period "
                f"({self.heartbeat_period} s)"
            )
        if self.pdo_timeout_cycles < 1:
            raise DriveConfigError(f"pdo_timeout_cycles must be >= 1, got {self.pdo_timeout_cycles}")
        if self.counts_per_rev is not None and self.counts_per_rev < 1:
            raise DriveConfigError(f"counts_per_rev must be >= 1, got {self.counts_per_rev}")
        if self.object_dictionary is not None and not Path(self.object_dictionary).is_file():
            raise DriveConfigError(f"object dictionary file {self.object_dictionary!r} does not exist")

    @property
    def m(self) -> int:
        """Number of axes."""
        return len(self.axis_bus)

    def axes_on(self, bus: int) -> list[int]:
        """The axes on bus ``bus``."""
        return [i for i, b in enumerate(self.axis_bus) if b == bus]

    def bus_loads(self, rate_hz: float) -> list[BusLoad]:
        """The load of every bus at ``rate_hz``; raises :class:`~drivers.cia402.BusBudgetError`."""
        return check_bus_budget(
            [len(self.axes_on(b)) for b in range(len(self.buses))],
            rate_hz,
            layout=self.layout,
            bitrates=[s.bitrate for s in self.buses],
            heartbeat_period=self.heartbeat_period,
            max_load=self.max_load,
        )

    @classmethod
    def from_robot(
        cls,
        robot: RobotConfig,
        *,
        interface: str | None = None,
        channels: Sequence[str] | None = None,
        bitrate: int | None = None,
        **overrides: Any,
    ) -> NetworkConfig:
        """The network of ``robot``: its ``drive`` section, with command-line overrides.

        Buses: ``channels`` (one bus each) or the robot file's ``drive.buses``; without
        either, virtual buses with fresh unique channel names, as many as the axis
        assignment names or, without one, as few as the bus budget allows at the
        control rate (:func:`~drivers.cia402.plan_buses`).  ``interface`` and
        ``bitrate`` override every bus's.  Axes: the robot file's ``drive.axes``, else
        node ids ``1..m`` with consecutive axes spread evenly over the buses.
        ``overrides`` set the other fields (``heartbeat_timeout=...``).
        """
        m = robot.m
        dc = robot.drive
        rate = 1.0 / robot.sample_times.control
        kw: dict[str, Any] = {}
        if dc is not None:
            kw.update(
                heartbeat_period=dc.heartbeat_period,
                heartbeat_timeout=dc.heartbeat_timeout,
                pdo_timeout_cycles=dc.pdo_timeout_cycles,
                max_load=dc.max_bus_load,
                object_dictionary=dc.object_dictionary,
            )
        kw.update(overrides)
        br = int(bitrate) if bitrate is not None else None
        axes = dc.axes if dc is not None else None
        if channels:
            specs = [BusSpec(str(c), interface or "virtual", br or 1_000_000) for c in channels]
        elif dc is not None and dc.buses:
            specs = [BusSpec(b.channel, interface or b.interface, br or b.bitrate) for b in dc.buses]
        else:
            tag = uuid.uuid4().hex[:8]
            if axes is not None:
                n_bus = max(a.bus for a in axes) + 1
            else:
                probe = dict(kw)
                n_bus = len(
                    plan_buses(
                        m,
                        rate,
                        layout=probe.get("layout", CLASSIC_LAYOUT),
                        bitrate=br or 1_000_000,
                        heartbeat_period=probe.get("heartbeat_period", 0.05),
                        max_load=probe.get("max_load", DEFAULT_MAX_LOAD),
                    )
                )
            specs = [
                BusSpec(f"cdpr-{robot.name}-{tag}-{k}", interface or "virtual", br or 1_000_000)
                for k in range(n_bus)
            ]
        if axes is not None:
            if len(axes) != m:
                raise DriveConfigError(f"drive.axes has {len(axes)} entries but the robot has {m} cables")
            axis_bus = tuple(a.bus for a in axes)
            node_ids = tuple(a.node_id for a in axes)
            if max(axis_bus) >= len(specs):
                raise DriveConfigError(
                    f"drive.axes uses bus {max(axis_bus)} but {len(specs)} buses are given"
                )
        else:
            n_bus = len(specs)
            sizes = [m // n_bus + (1 if k < m % n_bus else 0) for k in range(n_bus)]
            axis_bus = tuple(k for k, s in enumerate(sizes) for _ in range(s))
            node_ids = tuple(range(1, m + 1))
        return cls(buses=tuple(specs), axis_bus=axis_bus, node_ids=node_ids, **kw)


# --- statistics --------------------------------------------------------------------------
@dataclass(frozen=True)
class BusStatistics:
    """Counters of the cyclic exchange since :meth:`CANopenDrive.start`.

    Attributes
    ----------
    cycles : SYNC cycles (reads)
    tpdo_expected : TPDO frames the cycles should have brought
    tpdo_received : TPDO frames that arrived within their cycle
    lost_frames : ``tpdo_expected - tpdo_received``
    incomplete_cycles : cycles in which at least one expected TPDO was missing
    late_frames : TPDO frames that came after their cycle had stopped waiting
        (``response_timeout``), ``sync="cycle"`` only: before the next SYNC, or after it
        as a second frame of the same object in that next cycle.  Lost for their cycle
        all the same; lost frames that are not late were not sent.  A late frame that
        comes after the next SYNC while that cycle's own frame is still on its way is
        taken as that cycle's: its values are one cycle old.  Late frames say the
        timeout is too short for the nodes (or the host stalled).
    round_trip_s : per complete cycle, SYNC transmission to the last TPDO, s (the last
        up to 20 000 cycles)
    """

    cycles: int
    tpdo_expected: int
    tpdo_received: int
    incomplete_cycles: int
    round_trip_s: FloatArray = field(repr=False)
    late_frames: int = 0

    @property
    def lost_frames(self) -> int:
        """Expected TPDOs that did not arrive in their cycle."""
        return self.tpdo_expected - self.tpdo_received

    def round_trip_percentiles(self, q: Sequence[float] = (50, 99, 100)) -> list[float]:
        """Percentiles of the round-trip time, s (NaN without complete cycles)."""
        if self.round_trip_s.size == 0:
            return [math.nan] * len(q)
        return [float(v) for v in np.percentile(self.round_trip_s, list(q))]


class _Companion(Protocol):
    """What runs behind the bus in a simulation (:class:`drivers.cia402_node.VirtualRobot`)."""

    @property
    def plant(self) -> Plant: ...

    def start(self) -> None: ...

    def close(self) -> None: ...


class _AxisLink:
    """The master's view of one axis: its node, PDO variables and supervision state."""

    def __init__(self, axis: int, bus: int, node: canopen.RemoteNode) -> None:
        self.axis = axis
        self.bus = bus
        self.node = node
        self.rpdo_vars: dict[int, Any] = {}
        self.rpdo_maps: list[PdoMap] = []
        self.rpdo_codecs: list[PdoCodec] = []
        self.tpdo_codecs: list[PdoCodec] = []
        self.last_heartbeat = 0.0
        self.hb_state: int | None = None
        self.hb_operational = False
        self.missed = 0
        self.fault: str | None = None
        self.hb_lost = False  # no heartbeat within the consumer timeout
        self.pdo_lost = False  # no TPDO for pdo_timeout_cycles

    @property
    def silent(self) -> bool:
        """Heartbeat or PDOs lost: a read does not wait for this axis."""
        return self.hb_lost or self.pdo_lost


class CANopenDrive(Drive):
    """``m`` CiA 402 servo axes on CAN buses, implementing :class:`~drivers.base.Drive`.

    See the module docstring for the start-up, the SYNC cycle and the supervision.

    Parameters
    ----------
    robot : the robot (control rate, drum radii, gear ratios, motor standstill torques)
    network : buses, node assignment and settings (:meth:`NetworkConfig.from_robot`)
    home_lengths : (m,) cable lengths at position actual value 0 (the homing), m
    companion : a simulation behind the bus (:class:`drivers.cia402_node.VirtualRobot`),
        started before the buses are opened and closed after; its plant is
        :attr:`plant`

    Raises
    ------
    BusBudgetError : the PDO traffic does not fit the buses at the control rate
    DriveConfigError : an inconsistent configuration (the message says what)
    """

    def __init__(
        self,
        robot: RobotConfig,
        network: NetworkConfig,
        *,
        home_lengths: npt.ArrayLike,
        companion: _Companion | None = None,
    ) -> None:
        self.robot = robot
        self.m = robot.m
        self.config = network
        if network.m != self.m:
            raise DriveConfigError(f"the network assigns {network.m} axes but the robot has {self.m} cables")
        self._Tc = float(robot.sample_times.control)
        self._periodic = network.sync == "periodic"
        self.rate_hz = 1.0 / self._Tc
        self.bus_loads = network.bus_loads(self.rate_hz)  # refuses what does not fit
        rt = network.response_timeout
        self.response_timeout = float(rt) if rt is not None else max(2.0 * self._Tc, 0.002)
        home = np.asarray(home_lengths, dtype=float).reshape(-1)
        if home.shape != (self.m,) or not np.all(np.isfinite(home)):
            raise DriveConfigError(f"home_lengths must be {self.m} finite lengths, got {home_lengths!r}")
        self._home = home
        self._rho = np.array(
            [d.radius / mo.gear_ratio for d, mo in zip(robot.drum_list, robot.motor_list, strict=True)]
        )
        self._m0 = np.array([mo.standstill_torque for mo in robot.motor_list])
        self._companion = companion
        self.scaling: AxisScaling | None = None
        self._state = Lifecycle.CONFIGURED
        self._events: deque[str] = deque()
        self._emcy: deque[tuple[int, EmcyError]] = deque()
        self._networks: list[canopen.Network] = []
        self._links: list[_AxisLink] = []
        self._cond = threading.Condition()
        n_tp = len(network.layout.tpdos)
        self._n_tpdo = n_tp
        self._rx = np.zeros((self.m, n_tp), dtype=bool)  # received this cycle
        self._gen = np.zeros((self.m, n_tp), dtype=np.int64)  # receptions ever (periodic mode)
        self._seen_gen = np.zeros((self.m, n_tp), dtype=np.int64)
        self._raw: list[list[bytes | None]] = [[None] * n_tp for _ in range(self.m)]
        self._rx_need = 0
        self._rx_count = 0
        self._rx_last = 0.0
        self._waiting = np.ones(self.m, dtype=bool)
        # actual values, raw: statusword, mode display, position, velocity, torque
        self._sw = np.zeros(self.m, dtype=np.int64)
        self._mode_display = np.zeros(self.m, dtype=np.int64)
        self._pos = np.zeros(self.m, dtype=np.int64)
        self._vel = np.zeros(self.m, dtype=np.int64)
        self._trq = np.zeros(self.m, dtype=np.int64)
        self._valid = np.zeros(self.m, dtype=bool)
        self._fresh = np.zeros(self.m, dtype=bool)
        self._cw = np.zeros(self.m, dtype=np.int64)
        self._cycles = 0
        self._t0 = 0.0
        self._tpdo_expected = 0
        self._tpdo_received = 0
        self._incomplete = 0
        self._late = 0
        self._after_wait = False  # a cycle has stopped waiting; its next SYNC is not out yet
        self._rtt: deque[float] = deque(maxlen=_RTT_SAMPLES)
        self._last: Measurement | None = None

    # -- Drive interface: lifecycle ---------------------------------------------------------
    @property
    def state(self) -> Lifecycle:
        """Current lifecycle state."""
        return self._state

    @property
    def plant(self) -> Plant | None:
        """The simulated plant behind the bus (the truth), or ``None`` on real drives."""
        return None if self._companion is None else self._companion.plant

    @property
    def nodes(self) -> list[canopen.RemoteNode]:
        """The ``canopen.RemoteNode`` of each axis (after :meth:`start`)."""
        return [lk.node for lk in self._links]

    @property
    def networks(self) -> list[canopen.Network]:
        """The ``canopen.Network`` of each bus (after :meth:`start`)."""
        return list(self._networks)

    def start(self) -> None:
        """``configured`` -> ``inactive``: NMT, SDO configuration, state machine to SWITCHED ON.

        Raises :class:`RuntimeError` naming the node when a drive does not answer or
        does not reach its state, and :class:`~drivers.cia402.DriveConfigError` when a
        drive is not what the configuration expects; the buses are closed again then.
        """
        self._require(Lifecycle.CONFIGURED, "start")
        cfg = self.config
        try:
            if self._companion is not None:
                self._companion.start()
            for spec in cfg.buses:
                net = canopen.Network()
                net.NOTIFIER_CYCLE = _NOTIFIER_CYCLE
                net.connect(interface=spec.interface, channel=spec.channel, bitrate=spec.bitrate)
                self._networks.append(net)
            for i in range(self.m):
                b, nid = cfg.axis_bus[i], cfg.node_ids[i]
                od: ObjectDictionary | str = (
                    cfg.object_dictionary
                    if cfg.object_dictionary is not None
                    else cia402_object_dictionary(nid, layout=cfg.layout)
                )
                node = canopen.RemoteNode(nid, od)
                node.sdo.RESPONSE_TIMEOUT = cfg.sdo_timeout
                self._networks[b].add_node(node)
                self._links.append(_AxisLink(i, b, node))
            for lk in self._links:
                lk.node.nmt.state = "PRE-OPERATIONAL"
            cpr, rated = [], []
            for lk in self._links:
                c, r = self._configure(lk)
                cpr.append(c)
                rated.append(r)
            self.scaling = AxisScaling(np.array(cpr), self._rho, np.array(rated), self._home)
            for lk in self._links:
                lk.node.nmt.state = "OPERATIONAL"
            now = time.monotonic()
            for lk in self._links:
                lk.last_heartbeat = now  # grace: the first heartbeat is due within the timeout
                self._walk(lk, State.SWITCHED_ON)
            if cfg.sync == "periodic":
                for net in self._networks:
                    net.sync.start(self._Tc)
        except DriveConfigError:
            self._close_buses()
            raise
        except Exception as exc:
            self._close_buses()
            raise RuntimeError(f"CANopen start-up failed: {type(exc).__name__}: {exc}") from exc
        self._settle()
        self._t0 = time.monotonic()
        self._state = Lifecycle.INACTIVE
        self._event(
            f"started: {self.m} axes on {len(cfg.buses)} bus(es), SYNC {cfg.sync} at {self.rate_hz:g} Hz"
        )

    def activate(self) -> None:
        """``inactive`` -> ``active``: ``enable operation`` on every axis (SDO)."""
        self._require(Lifecycle.INACTIVE, "activate")
        try:
            for lk in self._links:
                self._walk(lk, State.OPERATION_ENABLED)
        except Exception as exc:
            self._to_fault(f"enabling operation failed: {exc}")
            raise RuntimeError(f"activate() failed: {exc}") from exc
        self._settle()
        self._state = Lifecycle.ACTIVE

    def deactivate(self) -> None:
        """``active`` -> ``inactive``: ``disable operation`` on every axis (SDO); they hold."""
        self._require(Lifecycle.ACTIVE, "deactivate")
        try:
            for lk in self._links:
                self._walk(lk, State.SWITCHED_ON)
        except Exception as exc:
            self._to_fault(f"disabling operation failed: {exc}")
            raise RuntimeError(f"deactivate() failed: {exc}") from exc
        self._settle()
        self._state = Lifecycle.INACTIVE

    def reset_fault(self) -> None:
        """``fault`` -> ``inactive``: fault reset and the walk back to SWITCHED ON on every axis.

        Raises :class:`RuntimeError` (staying in ``fault``) when an axis cannot be
        reset, e.g. a node that does not answer.
        """
        self._require(Lifecycle.FAULT, "reset_fault")
        now = time.monotonic()
        for lk in self._links:
            if now - lk.last_heartbeat > self.config.heartbeat_timeout:
                raise RuntimeError(
                    f"reset_fault(): node {lk.node.id} (axis {lk.axis}) sends no heartbeat: cannot reset it"
                )
        while self._emcy:  # what the drives reported before the reset is history now
            axis, entry = self._emcy.popleft()
            self._event(f"EMCY from node {self._links[axis].node.id} (axis {axis}) before the reset: {entry}")
        try:
            for lk in self._links:
                self._walk(lk, State.SWITCHED_ON)
        except Exception as exc:
            raise RuntimeError(f"reset_fault() failed: {exc}") from exc
        with self._cond:
            for lk in self._links:
                lk.fault, lk.missed, lk.hb_lost, lk.pdo_lost = None, 0, False, False
                lk.hb_operational = lk.hb_state == _NMT_OPERATIONAL
                lk.node.emcy.reset()
        self._settle()
        self._state = Lifecycle.INACTIVE
        self._event("fault reset")

    def stop(self) -> None:
        """Quick stop every axis, wait for standstill, disable the voltage, release the buses (final).

        Works from every state and never raises; what could not be done is a health event.
        """
        if self._state is Lifecycle.STOPPED:
            return
        try:
            if self._links and self._state is not Lifecycle.CONFIGURED:
                self._power_down()
        except Exception as exc:
            self._event(f"stop: {type(exc).__name__}: {exc}")
        self._close_buses()
        self._state = Lifecycle.STOPPED
        self._event("stopped")

    # -- Drive interface: real-time path ----------------------------------------------------
    def read(self) -> Measurement:
        """One SYNC cycle: the actual values of every axis (see the module docstring).

        Raises :class:`RuntimeError` in ``configured`` and ``stopped``; never raises otherwise.
        """
        if self._state in (Lifecycle.CONFIGURED, Lifecycle.STOPPED):
            raise RuntimeError(f"read() while {self._state.value}: the drive is not measuring")
        try:
            self._exchange()
            self._supervise()
            meas = self._measurement()
        except Exception as exc:  # the real-time path never raises: report and repeat
            self._to_fault(f"read error: {type(exc).__name__}: {exc}")
            return self._repeat_last()
        self._last = meas
        return meas

    def write(self, command: Command) -> WriteStatus:
        """Fill and transmit the RPDOs of every axis (only while ``active``).

        ``REFUSED`` unless ``active`` (and when the bus refuses the frames, which faults
        the drive); ``INVALID`` for a command that :meth:`~drivers.base.Command.problem`
        rejects or whose set-points do not fit the objects (e.g. a torque beyond
        +-32.767 M0).  The drives apply the set-points at the next SYNC.
        """
        if self._state is not Lifecycle.ACTIVE or self.scaling is None:
            return WriteStatus.REFUSED
        try:
            if command.problem(self.m) is not None:
                return WriteStatus.INVALID
            sp = np.asarray(command.setpoints, dtype=float)
            ff = (
                np.zeros(self.m)
                if command.feedforward is None
                else np.asarray(command.feedforward, dtype=float)
            )
            modes = np.array([MODE_CODES[md] for md in command.modes], dtype=np.int64)
            sc = self.scaling
            pos = modes == MODE_CODES[AxisMode.POSITION]
            vel = modes == MODE_CODES[AxisMode.VELOCITY]
            trq = modes == MODE_CODES[AxisMode.TORQUE]
            tpos = np.where(pos, sc.position_counts(np.where(pos, sp, sc.lengths(self._pos))), self._pos)
            tvel = np.where(vel, sc.velocity_counts(np.where(vel, sp, 0.0)), 0)
            ttrq = np.where(trq, sc.torque_per_mille(np.where(trq, sp, 0.0)), 0)
            toff = np.where(trq, 0, sc.torque_per_mille(ff))
        except (ValueError, KeyError, TypeError):
            return WriteStatus.INVALID
        values = {
            Index.CONTROLWORD: self._cw,
            Index.MODES_OF_OPERATION: modes,
            Index.TARGET_POSITION: tpos,
            Index.TARGET_VELOCITY: tvel,
            Index.TARGET_TORQUE: ttrq,
            Index.TORQUE_OFFSET: toff,
        }
        try:
            for lk in self._links:
                self._fill_rpdos(lk, {k: int(v[lk.axis]) for k, v in values.items()})
            for lk in self._links:
                for pm in lk.rpdo_maps:
                    pm.transmit()
        except Exception as exc:
            self._to_fault(f"transmitting the RPDOs failed: {type(exc).__name__}: {exc}")
            return WriteStatus.REFUSED
        return WriteStatus.OK

    def health(self) -> Health:
        """Current health and the events since the previous call (newest last)."""
        events = tuple(self._events)
        self._events.clear()
        faults = (
            np.array([lk.fault is not None for lk in self._links], dtype=bool)
            if self._links
            else np.zeros(self.m, dtype=bool)
        )
        axis_ok = (
            ~faults & self._fresh if self._state is not Lifecycle.FAULT else np.zeros(self.m, dtype=bool)
        )
        ok = self._state in (Lifecycle.INACTIVE, Lifecycle.ACTIVE) and bool(np.all(axis_ok))
        return Health(ok=ok, state=self._state, axis_ok=axis_ok, events=events)

    def statistics(self) -> BusStatistics:
        """Counters of the cyclic exchange (:class:`BusStatistics`)."""
        return BusStatistics(
            cycles=self._cycles,
            tpdo_expected=self._tpdo_expected,
            tpdo_received=self._tpdo_received,
            incomplete_cycles=self._incomplete,
            round_trip_s=np.array(self._rtt),
            late_frames=self._late,
        )

    def statusword(self, axis: int) -> int:
        """The last statusword (0x6041) received from ``axis``."""
        return int(self._sw[axis])

    def axis_state(self, axis: int) -> State | None:
        """The power state ``axis`` reported in its last statusword."""
        return decode_statusword(int(self._sw[axis]))

    def mode_display(self, axis: int) -> int:
        """The last modes of operation display (0x6061) of ``axis``."""
        return int(self._mode_display[axis])

    # -- start-up helpers --------------------------------------------------------------------
    def _configure(self, lk: _AxisLink) -> tuple[int, float]:
        """SDO configuration of one node; its encoder resolution and rated torque (N m)."""
        node, cfg, i = lk.node, self.config, lk.axis
        where = f"node {node.id} (axis {i}, bus {lk.bus})"
        dev = int(node.sdo[Index.DEVICE_TYPE].raw)
        if dev & 0xFFFF != DEVICE_TYPE_SERVO & 0xFFFF:
            raise DriveConfigError(f"{where} is not a CiA 402 drive: device type 0x{dev:08X}")
        if cfg.counts_per_rev is not None:
            cpr = int(cfg.counts_per_rev)
        else:
            try:
                inc = int(node.sdo[Index.POSITION_ENCODER_RESOLUTION][1].raw)
                rev = int(node.sdo[Index.POSITION_ENCODER_RESOLUTION][2].raw)
            except KeyError:
                raise DriveConfigError(
                    f"{where}: its object dictionary has no 0x608F (encoder resolution); set counts_per_rev"
                ) from None
            if inc <= 0 or rev <= 0 or inc % rev:
                raise DriveConfigError(
                    f"{where}: encoder resolution 0x608F = {inc} increments / {rev} revolutions"
                )
            cpr = inc // rev
        rated = int(node.sdo[Index.MOTOR_RATED_TORQUE].raw) / 1000.0
        m0 = float(self._m0[i])
        if not math.isclose(rated, m0, rel_tol=0.01):
            raise DriveConfigError(
                f"{where}: motor rated torque 0x6076 is {rated:g} N m but the robot file's standstill torque "
                f"M0 is {m0:g} N m; torques are scaled in per mille of M0 (thesis (4.32))"
            )
        try:
            node.sdo[Index.QUICK_STOP_OPTION_CODE].raw = 6
        except KeyError:
            pass  # not in this drive's dictionary: its own default applies
        node.sdo[Index.PRODUCER_HEARTBEAT_TIME].raw = int(round(cfg.heartbeat_period * 1000))
        self._map_pdos(lk)
        node.nmt.add_heartbeat_callback(partial(self._on_heartbeat, lk))
        node.emcy.add_callback(partial(self._on_emcy, lk))
        return cpr, rated

    def _map_pdos(self, lk: _AxisLink) -> None:
        node, layout = lk.node, self.config.layout
        rmaps, tmaps = node.rpdo.map, node.tpdo.map
        if rmaps is None or tmaps is None:
            raise DriveConfigError(f"node {node.id}: its object dictionary has no PDOs")
        for maps, pdos in ((rmaps, layout.rpdos), (tmaps, layout.tpdos)):
            for n in range(1, 5):
                if n not in maps:
                    if n <= len(pdos):
                        raise DriveConfigError(f"node {node.id}: its object dictionary lacks PDO {n}")
                    continue
                pm = maps[n]
                pm.clear()
                pm.cob_id = pm.predefined_cob_id
                if n <= len(pdos):
                    for e in pdos[n - 1]:
                        if pm.add_variable(e.index, e.subindex, e.bits) is None:
                            raise DriveConfigError(f"node {node.id}: cannot map 0x{e.index:04X} ({e.name})")
                    pm.trans_type = 1
                    pm.enabled = True
                else:
                    pm.trans_type = None
                    pm.enabled = False
        if self.config.configure_pdos:
            node.rpdo.save()
            node.tpdo.save()
        else:
            node.tpdo.subscribe()
        lk.rpdo_maps = [rmaps[n] for n in range(1, len(layout.rpdos) + 1)]
        lk.rpdo_vars = {var.index: var for pm in lk.rpdo_maps for var in pm.map}
        lk.rpdo_codecs = [PdoCodec(pm) for pm in lk.rpdo_maps]
        lk.tpdo_codecs = []
        for k in range(len(layout.tpdos)):
            pm = tmaps[k + 1]
            lk.tpdo_codecs.append(PdoCodec(pm))
            pm.add_callback(partial(self._on_tpdo, lk.axis, k))

    def _walk(self, lk: _AxisLink, target: State, attempts: int = 8) -> None:
        """Move one axis to ``target`` with SDO writes of the controlword (start-up, state changes)."""
        node = lk.node
        st: State | None = None
        for _ in range(attempts):
            sw = int(node.sdo[Index.STATUSWORD].raw)
            st = decode_statusword(sw)
            if st is target:
                self._sw[lk.axis] = sw
                return
            cw = next_controlword(st, target)
            if cw is None:
                time.sleep(0.002)  # an automatic transition (not ready, fault reaction) in progress
                continue
            if cw == Cw.FAULT_RESET and int(self._cw[lk.axis]) & 0x80:
                node.sdo[Index.CONTROLWORD].raw = int(Cw.DISABLE_VOLTAGE)  # for a rising edge of bit 7
            node.sdo[Index.CONTROLWORD].raw = cw
            self._cw[lk.axis] = cw
        what = "unknown" if st is None else st.value
        raise RuntimeError(f"node {node.id} (axis {lk.axis}) did not reach {target.value}; it is {what}")

    def _settle(self) -> None:
        """With a periodic SYNC: let TPDOs sampled before a state change pass before reading on.

        A SYNC queued at a drive before an SDO state change is answered with the old
        statusword, possibly after the SDO answer; two new TPDO sets per axis (or five
        periods) later every sample is from after the change.
        """
        if not self._periodic:
            return
        with self._cond:
            base = self._gen.copy()
            talking = np.array([not lk.silent for lk in self._links], dtype=bool)
            self._cond.wait_for(
                lambda: bool(np.all((self._gen - base >= 2)[talking])), timeout=max(5 * self._Tc, 0.05)
            )
            self._seen_gen = self._gen.copy()

    # -- callbacks (network threads) ---------------------------------------------------------
    def _on_tpdo(self, axis: int, k: int, pdo_map: PdoMap) -> None:
        with self._cond:
            if self._after_wait or (self._rx[axis, k] and not self._periodic):
                self._late += 1  # after the wait, or a second frame in one cycle
            self._raw[axis][k] = bytes(pdo_map.data)
            self._gen[axis, k] += 1
            if not self._rx[axis, k]:
                self._rx[axis, k] = True
                if self._waiting[axis]:
                    self._rx_count += 1
                    self._rx_last = time.perf_counter()
                    if self._rx_count >= self._rx_need:
                        self._cond.notify_all()
            if self._periodic:
                self._cond.notify_all()  # the reader checks the generations itself

    def _on_heartbeat(self, lk: _AxisLink, state: int) -> None:
        lk.last_heartbeat = time.monotonic()
        lk.hb_state = state
        if state == _NMT_OPERATIONAL:
            lk.hb_operational = True

    def _on_emcy(self, lk: _AxisLink, entry: EmcyError) -> None:
        self._emcy.append((lk.axis, entry))

    # -- the cycle ---------------------------------------------------------------------------
    def _exchange(self) -> None:
        cfg = self.config
        with self._cond:
            self._waiting = np.array([not lk.silent for lk in self._links], dtype=bool)
            self._rx_need = int(self._waiting.sum()) * self._n_tpdo
            if cfg.sync == "cycle":
                self._rx[:] = False
                self._rx_count = 0
                self._after_wait = False
        t_sync = time.perf_counter()
        if cfg.sync == "cycle":
            for net in self._networks:
                net.sync.transmit()
            with self._cond:
                self._cond.wait_for(lambda: self._rx_count >= self._rx_need, timeout=self.response_timeout)
                self._after_wait = True
                got = self._rx.copy()
                raw = [list(r) for r in self._raw]
                t_last = self._rx_last
        else:
            with self._cond:

                def fresh() -> np.ndarray:
                    return np.all(self._gen > self._seen_gen, axis=1)

                self._cond.wait_for(
                    lambda: bool(np.all(fresh()[self._waiting])),
                    timeout=max(self.response_timeout, 1.5 * self._Tc),
                )
                got = self._gen > self._seen_gen
                self._seen_gen = self._gen.copy()
                raw = [list(r) for r in self._raw]
                t_last = self._rx_last
        self._cycles += 1
        expected = self._waiting[:, None] & np.ones_like(got)
        n_exp, n_got = int(expected.sum()), int((got & expected).sum())
        self._tpdo_expected += n_exp
        self._tpdo_received += n_got
        if n_got < n_exp:
            self._incomplete += 1
        elif cfg.sync == "cycle" and n_exp > 0:
            self._rtt.append(t_last - t_sync)
        complete = np.all(got, axis=1)
        for lk in self._links:
            i = lk.axis
            if complete[i]:
                for k, codec in enumerate(lk.tpdo_codecs):
                    data = raw[i][k]
                    if data is None:
                        continue
                    for index, val in zip(codec.indices, codec.unpack(data), strict=True):
                        if index == Index.STATUSWORD:
                            self._sw[i] = val
                        elif index == Index.POSITION_ACTUAL_VALUE:
                            self._pos[i] = val
                        elif index == Index.VELOCITY_ACTUAL_VALUE:
                            self._vel[i] = val
                        elif index == Index.TORQUE_ACTUAL_VALUE:
                            self._trq[i] = val
                        elif index == Index.MODES_OF_OPERATION_DISPLAY:
                            self._mode_display[i] = val
                self._valid[i] = True
                lk.missed = 0
            else:
                lk.missed += 1
        self._fresh = complete

    def _supervise(self) -> None:
        cfg = self.config
        now = time.monotonic()
        new: list[str] = []
        while self._emcy:
            axis, entry = self._emcy.popleft()
            lk = self._links[axis]
            text = f"EMCY from node {lk.node.id} (axis {axis}): code 0x{entry.code:04X}"
            desc = entry.get_desc()
            if desc:
                text += f" ({desc})"
            if entry.code & 0xFF00 == 0:
                self._event(f"{text}, error reset")
            else:
                new += self._axis_fault(lk, f"{text}, error register 0x{entry.register:02X}")
        for lk in self._links:
            i, nid = lk.axis, lk.node.id
            age = now - lk.last_heartbeat
            if age > cfg.heartbeat_timeout and not lk.hb_lost:
                lk.hb_lost = True
                new += self._axis_fault(
                    lk,
                    f"heartbeat lost: node {nid} (axis {i}) silent for {age:.3f} s "
                    f"(consumer timeout {cfg.heartbeat_timeout:g} s)",
                )
            elif lk.hb_state == _NMT_BOOTUP and lk.fault is None:
                new += self._axis_fault(lk, f"node {nid} (axis {i}) rebooted (boot-up message)")
            elif lk.hb_operational and lk.hb_state not in (None, _NMT_OPERATIONAL) and lk.fault is None:
                new += self._axis_fault(
                    lk, f"node {nid} (axis {i}) reports NMT state {lk.hb_state}, not OPERATIONAL"
                )
            if lk.missed >= cfg.pdo_timeout_cycles and not lk.pdo_lost:
                lk.pdo_lost = True
                new += self._axis_fault(
                    lk, f"PDO timeout: no TPDO from node {nid} (axis {i}) for {lk.missed} cycles"
                )
            if self._fresh[i]:
                st = decode_statusword(int(self._sw[i]))
                if st in (State.FAULT, State.FAULT_REACTION_ACTIVE) and lk.fault is None:
                    new += self._axis_fault(
                        lk, f"node {nid} (axis {i}) reports {st.value} (statusword 0x{int(self._sw[i]):04X})"
                    )
                elif lk.fault is None and self._state in _EXPECTED and st is not _EXPECTED[self._state]:
                    what = "an invalid statusword" if st is None else st.value
                    new += self._axis_fault(
                        lk,
                        f"node {nid} (axis {i}) left {_EXPECTED[self._state].value}: {what} "
                        f"(statusword 0x{int(self._sw[i]):04X})",
                    )
        if new and self._state in (Lifecycle.INACTIVE, Lifecycle.ACTIVE):
            self._to_fault(new[0])
            self._quick_stop_others()

    def _axis_fault(self, lk: _AxisLink, reason: str) -> list[str]:
        first = lk.fault is None
        if first:
            lk.fault = reason
        self._event(reason)
        return [reason] if first else []

    def _quick_stop_others(self) -> None:
        """The safe reaction to a fault: ``quick stop`` in the next RPDO of every talking axis."""
        for lk in self._links:
            if lk.silent or lk.fault is not None:
                continue
            self._cw[lk.axis] = int(Cw.QUICK_STOP)
            try:
                self._send_controlword(lk)
            except Exception as exc:
                self._event(f"quick stop of node {lk.node.id} failed: {exc}")
        self._event("quick stop sent to the other axes")

    def _fill_rpdos(self, lk: _AxisLink, values: dict[int, int]) -> None:
        """Put ``values`` (index -> raw value) into the RPDO maps; objects not given keep theirs."""
        for codec in lk.rpdo_codecs:
            old = codec.unpack(codec.map.data) if len(codec.map.data) else (0,) * len(codec.indices)
            new = [values.get(idx, v) for idx, v in zip(codec.indices, old, strict=True)]
            codec.map.data = bytearray(codec.pack(new))

    def _send_controlword(self, lk: _AxisLink) -> None:
        """Transmit the RPDO holding the controlword with the axis's current controlword."""
        self._fill_rpdos(lk, {Index.CONTROLWORD: int(self._cw[lk.axis])})
        for codec in lk.rpdo_codecs:
            if Index.CONTROLWORD in codec.indices:
                codec.map.transmit()

    def _power_down(self) -> None:
        """stop(): quick stop -> standstill -> disable voltage, over the cyclic exchange."""
        talking = [lk for lk in self._links if not lk.silent]
        steps = max(1, int(math.ceil(self.config.stop_timeout / self._Tc)))
        for cw, done in (
            (Cw.QUICK_STOP, (State.QUICK_STOP_ACTIVE, State.SWITCH_ON_DISABLED, State.FAULT)),
            (Cw.DISABLE_VOLTAGE, (State.SWITCH_ON_DISABLED, State.FAULT)),
        ):
            for lk in talking:
                self._cw[lk.axis] = int(cw)
                self._send_controlword(lk)
            for k in range(steps):
                self._exchange()
                if k == 0:
                    continue  # the RPDO is applied at the first SYNC, seen in the next TPDO
                states = [decode_statusword(int(self._sw[lk.axis])) for lk in talking]
                still = self.scaling is None or bool(
                    np.all(np.abs(self.scaling.velocities(self._vel))[[lk.axis for lk in talking]] < 1e-3)
                )
                if all(s in done for s in states) and (cw != Cw.QUICK_STOP or still):
                    break
            else:
                self._event(
                    f"stop: not every axis confirmed {'quick stop' if cw == Cw.QUICK_STOP else 'power off'}"
                )
        for lk in talking:
            st = decode_statusword(int(self._sw[lk.axis]))
            if st not in (State.SWITCH_ON_DISABLED, State.FAULT):
                self._event(
                    f"stop: node {lk.node.id} (axis {lk.axis}) ends in {st.value if st else 'unknown'}"
                )
        for lk in self._links:
            lk.node.nmt.state = "PRE-OPERATIONAL"

    def _close_buses(self) -> None:
        for net in self._networks:
            try:
                net.sync.stop()
            except Exception:
                pass
            try:
                net.disconnect()
            except Exception as exc:
                self._event(f"closing bus {net.bus}: {exc}")
        self._networks = []
        if self._companion is not None:
            try:
                self._companion.close()
            except Exception as exc:
                self._event(f"closing the simulation: {exc}")

    # -- measurements --------------------------------------------------------------------------
    def _measurement(self) -> Measurement:
        sc = self.scaling
        assert sc is not None
        t = (self._cycles - 1) * self._Tc if self.config.sync == "cycle" else time.monotonic() - self._t0
        nan = ~self._valid
        lengths = np.where(nan, np.nan, sc.lengths(self._pos))
        vel = np.where(nan, np.nan, sc.velocities(self._vel))
        trq = np.where(nan, np.nan, sc.torques(self._trq))
        ang = np.where(nan, np.nan, sc.angles(self._pos))
        return Measurement(
            t=float(t),
            lengths=lengths,
            velocities=vel,
            torques=trq,
            motor_angles=ang,
            fresh=self._fresh.copy(),
        )

    def _repeat_last(self) -> Measurement:
        prev = self._last
        if prev is None:
            nan = np.full(self.m, np.nan)
            return Measurement(
                t=0.0, lengths=nan, velocities=nan.copy(), torques=nan.copy(), motor_angles=nan.copy(),
                fresh=np.zeros(self.m, dtype=bool),
            )  # fmt: skip
        return replace(prev, fresh=np.zeros(self.m, dtype=bool))

    # -- bookkeeping -----------------------------------------------------------------------------
    def _event(self, text: str) -> None:
        t = (self._cycles - 1) * self._Tc if self._cycles else 0.0
        self._events.append(f"t={t:.4f} s: {text}")

    def _to_fault(self, reason: str) -> None:
        if self._state in (Lifecycle.FAULT, Lifecycle.STOPPED):
            return
        self._state = Lifecycle.FAULT
        self._event(f"drive fault: {reason}")

    def _require(self, state: Lifecycle, what: str) -> None:
        if self._state is not state:
            raise RuntimeError(f"{what}() needs the drive {state.value}, it is {self._state.value}")
