"""Simulated CiA 402 servo drives speaking real CANopen: :class:`SimulatedCiA402Node`, :class:`VirtualRobot`.

A :class:`SimulatedCiA402Node` is a ``canopen.LocalNode`` on a python-can bus (the
``virtual`` interface in tests, any interface in principle) that implements the drive
side of one axis: the object dictionary of
:func:`drivers.canopen_drive.cia402_object_dictionary`, the NMT slave and heartbeat
producer (``canopen``'s ``NmtSlave``), the SDO server (``SdoServer``), the EMCY
producer, the CiA 402 power state machine (:class:`~drivers.cia402.DriveStateMachine`)
and the cyclic synchronous modes CSP/CSV/CST with synchronous PDOs.  The PDO mapping
is whatever the master wrote by SDO; it takes effect when the node is started (NMT
*operational*), as on a real drive.  ``canopen`` leaves a local node's PDO timing to
the application (it has no SYNC-triggered TPDOs), so the node subscribes to SYNC
itself and calls ``PdoMap.transmit``.

A :class:`VirtualRobot` owns ``m`` such nodes on one or more buses and *one*
:class:`~drivers.simulated.SimulatedDrive` -- the plant of :mod:`cdpr.plant` with the
servo cascade of the real drives -- of which each node is one axis.  At every SYNC
(once the SYNC of every bus has arrived):

1. each node that saw the SYNC applies the RPDOs it received since the previous one
   (controlword, mode of operation, targets, torque offset: synchronous RPDOs);
2. each node's axis command goes to the simulated drive: in OPERATION ENABLED the
   latched mode and target (lengths from counts and torques from per mille with
   :class:`~drivers.cia402.AxisScaling`, thesis (4.32)); in QUICK STOP ACTIVE
   velocity 0 (the quick-stop ramp of the drive's velocity loop); in every other state
   a position hold where the axis was, with the plant's holding torques as
   feed-forward (the stand-in for the motor brake, as in ``SimulatedDrive``).  After
   ``enable operation`` an axis holds until its first RPDO;
3. the plant advances one control period (``SimulatedDrive.read``) and each node
   answers with its TPDOs: statusword, mode display, position (increments), velocity
   (increments/s) and torque (per mille).

With ``CANopenDrive`` in its default SYNC-per-read cycle this is the same sequence as
``SimulatedDrive`` driven directly: same plant, same seed, the command of read ``k``
acting from read ``k + 1`` on -- only quantised to increments and per mille.

**Bus faults** (set on the :class:`VirtualRobot`, any time):

``loss_rate``   probability that a node misses a received RPDO or SYNC, or that one of
                its TPDOs is lost (independent draws from a seeded generator; SDO,
                NMT, heartbeat and EMCY frames are not lost)
``latency``     delay of the nodes' TPDO answers after a SYNC, s
``silence(i)``  the node of axis ``i`` stops answering altogether (no heartbeat, PDO,
                SDO or EMCY); its drive applies the brake (position hold)
``fault(i)``    the drive of axis ``i`` detects an error: FAULT REACTION ACTIVE -> FAULT,
                an EMCY with the error code (default 0x8611, following error), the
                axis holds; a fault reset (controlword bit 7) clears it with an EMCY
                *error reset* (code 0x0000)
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from functools import partial
from typing import Any

import canopen
import numpy as np
import numpy.typing as npt
from canopen.sdo import SdoAbortedError

from cdpr.config import RobotConfig
from cdpr.plant import Plant
from drivers.base import AxisMode, Command, Lifecycle
from drivers.canopen_drive import (
    DEFAULT_COUNTS_PER_REV,
    CANopenDrive,
    NetworkConfig,
    PdoCodec,
    cia402_object_dictionary,
)
from drivers.cia402 import (
    MODE_CODES,
    AxisScaling,
    DriveConfigError,
    DriveStateMachine,
    Index,
    PdoLayout,
    State,
    encode_statusword,
)
from drivers.simulated import SimulatedDrive

__all__ = ["NodeCounters", "SimulatedCiA402Node", "VirtualRobot", "simulated_canopen_drive"]

_CODE_MODE = {code: mode for mode, code in MODE_CODES.items()}
_SYNC_COB_ID = 0x80
_INT32 = 2**31 - 1
_INT16 = 2**15 - 1
_FOLLOWING_ERROR = 0x8611
_DEVICE_HARDWARE = 0x5000


@dataclass(frozen=True)
class NodeCounters:
    """What the bus-fault injection did, summed over the nodes.

    Attributes
    ----------
    syncs : control periods simulated (SYNCs of every bus)
    sync_dropped : SYNCs a node missed
    rpdo_dropped : RPDOs a node missed
    tpdo_dropped : TPDOs lost on their way out
    tpdo_sent : TPDOs transmitted
    """

    syncs: int
    sync_dropped: int
    rpdo_dropped: int
    tpdo_dropped: int
    tpdo_sent: int


class SimulatedCiA402Node:
    """The drive side of one axis: a ``canopen.LocalNode`` backed by one axis of a :class:`VirtualRobot`.

    Created by :class:`VirtualRobot` (which holds the lock every callback takes and
    the plant); see the module docstring for the behaviour.

    Attributes
    ----------
    node : the ``canopen.LocalNode``
    axis : the plant axis
    machine : the power state machine
    silent : the node stopped answering
    """

    def __init__(
        self,
        robot: VirtualRobot,
        axis: int,
        node_id: int,
        network: canopen.Network,
        *,
        layout: PdoLayout,
        counts_per_rev: int,
        rated_torque_mNm: int,
    ) -> None:
        self._robot = robot
        self.axis = axis
        self.network = network
        od = cia402_object_dictionary(
            node_id, counts_per_rev=counts_per_rev, rated_torque_mNm=rated_torque_mNm, layout=layout
        )
        self.node = canopen.LocalNode(node_id, od)
        network.add_node(self.node)
        self.node.add_read_callback(self._on_read)
        self.node.add_write_callback(self._on_write)
        network.subscribe(0, self._on_nmt)  # after the NmtSlave's own handler
        self.machine = DriveStateMachine()
        self.silent = False
        self.cw = 0
        self.mode = MODE_CODES[AxisMode.POSITION]
        self.target_position = 0
        self.target_velocity = 0
        self.target_torque = 0
        self.torque_offset = 0
        self.position = 0
        self.velocity = 0
        self.torque = 0
        self.error_code = 0
        self.error_register = 0
        self.has_target = False
        self.hold_length = float(robot.plant.home_lengths[axis])
        self._nmt = ""
        self._rpdo_by_cob: dict[int, PdoCodec] = {}
        self._rpdo_new: dict[int, bytes] = {}
        self._tpdos: list[PdoCodec] = []
        self._subs: list[tuple[int, Any]] = []
        self._syncs = 0
        self.sync_dropped = 0
        self.rpdo_dropped = 0
        self.tpdo_dropped = 0
        self.tpdo_sent = 0

    @property
    def node_id(self) -> int:
        """The CANopen node id."""
        return int(self.node.id or 0)

    @property
    def state(self) -> State:
        """The power state."""
        return self.machine.state

    @property
    def statusword(self) -> int:
        """The statusword (0x6041) the node reports now."""
        st = self.machine.state
        return encode_statusword(st, follows=self.has_target and st is State.OPERATION_ENABLED)

    @property
    def nmt_state(self) -> str:
        """The NMT state (``canopen`` naming: ``OPERATIONAL``, ``PRE-OPERATIONAL`` ...)."""
        return str(self.node.nmt.state)

    # -- lifecycle --------------------------------------------------------------------------
    def boot(self) -> None:
        """Power-on: boot-up message, PRE-OPERATIONAL, state machine to SWITCH ON DISABLED."""
        self.machine.initialise()
        self.node.nmt.send_command(0x81)  # reset node: state INITIALISING sends the boot-up frame
        self.node.nmt.send_command(0x80)  # -> PRE-OPERATIONAL (starts the heartbeat if 0x1017 > 0)
        self._nmt = self.nmt_state

    def silence(self) -> None:
        """Stop answering: no heartbeat, PDO, SDO or EMCY from now on; the axis holds."""
        with self._robot.lock:
            if self.silent:
                return
            self.silent = True
            self._capture_hold()
            self.node.nmt.stop_heartbeat()
            try:
                self.network.unsubscribe(self.node.sdo.rx_cobid, self.node.sdo.on_request)
            except (KeyError, ValueError):
                pass

    def fault(self, code: int = _FOLLOWING_ERROR, register: int = 0x21) -> None:
        """The drive detects an error: FAULT (transitions 13, 14), EMCY ``code``, the axis holds."""
        with self._robot.lock:
            if self.machine.state is State.FAULT:
                return
            self._capture_hold()
            self.machine.fault()
            self.has_target = False
            self.error_code = int(code)
            self.error_register = int(register)
            if not self.silent:
                self.node.emcy.send(self.error_code, self.error_register)

    def close(self) -> None:
        """Stop the heartbeat producer."""
        self.node.nmt.stop_heartbeat()

    # -- SDO and NMT callbacks (bus threads) --------------------------------------------------
    def _on_read(self, index: int, subindex: int, od: Any) -> int | None:
        if subindex != 0:
            return None
        with self._robot.lock:
            values: dict[int, int] = {
                Index.STATUSWORD: self.statusword,
                Index.CONTROLWORD: self.cw,
                Index.MODES_OF_OPERATION: self.mode,
                Index.MODES_OF_OPERATION_DISPLAY: self.mode,
                Index.POSITION_ACTUAL_VALUE: self.position,
                Index.VELOCITY_ACTUAL_VALUE: self.velocity,
                Index.TORQUE_ACTUAL_VALUE: self.torque,
                Index.TARGET_POSITION: self.target_position,
                Index.TARGET_VELOCITY: self.target_velocity,
                Index.TARGET_TORQUE: self.target_torque,
                Index.TORQUE_OFFSET: self.torque_offset,
                Index.ERROR_CODE: self.error_code,
                Index.ERROR_REGISTER: self.error_register,
            }
            return values.get(index)

    def _on_write(self, index: int, subindex: int, od: Any, data: bytes) -> None:
        if subindex != 0:
            return
        value = int(od.decode_raw(data))
        with self._robot.lock:
            if index == Index.MODES_OF_OPERATION and value not in _CODE_MODE:
                raise SdoAbortedError(0x06090030)  # value range of parameter exceeded
            self._store({index: value})

    def _on_nmt(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._robot.lock:
            if self.silent:
                return
            st = self.nmt_state
            if st == self._nmt:
                return
            self._nmt = st
            if st == "INITIALISING":  # reset node / reset communication: boot again
                self.boot()
            elif st == "OPERATIONAL":
                self._load_pdos()

    def _load_pdos(self) -> None:
        """Adopt the PDO configuration in the object dictionary (as written by the master)."""
        net = self.network
        for cob, cb in self._subs:
            try:
                net.unsubscribe(cob, cb)
            except (KeyError, ValueError):
                pass
        self._subs = []
        self.node.rpdo.read(from_od=False)
        self.node.tpdo.read(from_od=False)
        self._rpdo_by_cob = {}
        rmaps, tmaps = self.node.rpdo.map, self.node.tpdo.map
        assert rmaps is not None and tmaps is not None  # the built-in dictionary has PDOs
        for pm in rmaps.values():
            if pm.enabled and pm.cob_id is not None:
                net.unsubscribe(pm.cob_id, pm.on_message)  # received through the lossy wrapper instead
                net.subscribe(pm.cob_id, self._on_rpdo)
                self._subs.append((pm.cob_id, self._on_rpdo))
                self._rpdo_by_cob[pm.cob_id] = PdoCodec(pm)
        self._tpdos = []
        for pm in tmaps.values():
            if pm.enabled and pm.cob_id is not None:
                net.unsubscribe(pm.cob_id, pm.on_message)  # a node does not receive its own TPDOs
                if pm.trans_type is not None and 1 <= pm.trans_type <= 240:
                    self._tpdos.append(PdoCodec(pm))
        self._rpdo_new.clear()

    def _on_rpdo(self, can_id: int, data: bytearray, timestamp: float) -> None:
        with self._robot.lock:
            if self.silent:
                return
            if self._robot._drop():
                self.rpdo_dropped += 1
                return
            codec = self._rpdo_by_cob.get(can_id)
            if codec is not None:
                codec.map.on_message(can_id, data, timestamp)  # the library's record of the RPDO
                self._rpdo_new[can_id] = bytes(data)

    # -- the cycle (called by VirtualRobot under its lock) ------------------------------------
    def on_sync(self) -> bool:
        """A SYNC arrived: apply the RPDOs received since the last one; whether it was seen."""
        if self.silent or self._nmt != "OPERATIONAL":
            return False
        if self._robot._drop():
            self.sync_dropped += 1
            return False
        self._syncs += 1
        if self._rpdo_new:
            values: dict[int, int] = {}
            for cob in sorted(self._rpdo_new):
                codec = self._rpdo_by_cob[cob]
                values.update(zip(codec.indices, codec.unpack(self._rpdo_new[cob]), strict=True))
            self._rpdo_new.clear()
            self._store(values, from_pdo=True)
        return True

    def command(self) -> tuple[AxisMode, float, float]:
        """This axis's command to the simulated drive: mode, set-point (m, m/s or N m), feed-forward (N m)."""
        sc = self._robot.scaling
        i = self.axis
        st = self.machine.state
        if not self.silent and st is State.OPERATION_ENABLED and self.has_target:
            mode = _CODE_MODE.get(self.mode, AxisMode.POSITION)
            m0 = float(sc.rated_torque[i])
            ff = self.torque_offset * m0 / 1000.0
            q = float(sc.rad_per_count[i])
            if mode is AxisMode.POSITION:
                return mode, float(sc.home_length[i] - sc.rho[i] * self.target_position * q), ff
            if mode is AxisMode.VELOCITY:
                return mode, float(-sc.rho[i] * self.target_velocity * q), ff
            return mode, self.target_torque * m0 / 1000.0, 0.0
        if not self.silent and st is State.QUICK_STOP_ACTIVE:
            return AxisMode.VELOCITY, 0.0, 0.0
        return AxisMode.POSITION, self.hold_length, float(self._robot.plant.hold_torques[i])

    def publish(self, position: int, velocity: int, torque: int, saw_sync: bool) -> list[tuple[int, bytes]]:
        """New actual values; the TPDO frames (COB-ID, data) due at this SYNC."""
        self.position, self.velocity, self.torque = position, velocity, torque
        if not saw_sync:
            return []
        values: dict[int, int] = {
            Index.STATUSWORD: self.statusword,
            Index.MODES_OF_OPERATION_DISPLAY: self.mode,
            Index.POSITION_ACTUAL_VALUE: position,
            Index.VELOCITY_ACTUAL_VALUE: velocity,
            Index.TORQUE_ACTUAL_VALUE: torque,
            Index.ERROR_CODE: self.error_code,
            Index.CONTROLWORD: self.cw,
        }
        out = []
        for codec in self._tpdos:
            pm = codec.map
            if self._syncs % int(pm.trans_type or 1):
                continue
            payload = codec.pack([values.get(idx, 0) for idx in codec.indices])
            pm.data = bytearray(payload)
            if self._robot._drop():
                self.tpdo_dropped += 1
                continue
            self.tpdo_sent += 1
            out.append((int(pm.cob_id or 0), payload))
        return out

    # -- internals ------------------------------------------------------------------------------
    def _store(self, values: dict[int, int], from_pdo: bool = False) -> None:
        """Apply written objects: targets and mode first, the controlword last."""
        for index, value in values.items():
            if index == Index.MODES_OF_OPERATION:
                if value in _CODE_MODE:
                    self.mode = value
            elif index == Index.TARGET_POSITION:
                self.target_position = value
            elif index == Index.TARGET_VELOCITY:
                self.target_velocity = value
            elif index == Index.TARGET_TORQUE:
                self.target_torque = value
            elif index == Index.TORQUE_OFFSET:
                self.torque_offset = value
        if Index.CONTROLWORD in values:
            self._controlword(values[Index.CONTROLWORD])
        if from_pdo and self.machine.state is State.OPERATION_ENABLED:
            self.has_target = True

    def _controlword(self, cw: int) -> None:
        before = self.machine.state
        self.cw = cw
        taken = self.machine.controlword(cw)
        after = self.machine.state
        if not taken:
            return
        moving = (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE)
        if after is State.OPERATION_ENABLED and before is not State.OPERATION_ENABLED:
            self.has_target = False  # hold here until the first set-point arrives
            self._capture_hold()
        elif after not in moving and before in moving:
            self.has_target = False
            self._capture_hold()
        if 15 in taken:  # fault reset
            self.error_code = 0
            self.error_register = 0
            self._robot._recover()
            if not self.silent:
                self.node.emcy.reset()

    def _capture_hold(self) -> None:
        self.hold_length = float(self._robot.last_lengths[self.axis])


class VirtualRobot:
    """A complete hardware-free robot on CANopen: ``m`` :class:`SimulatedCiA402Node` s and one plant.

    Parameters
    ----------
    robot : the robot; its effects configure the plant
    network : the buses and node ids the nodes answer on (the master's :class:`NetworkConfig`)
    seed : seed of the plant (as :class:`~drivers.simulated.SimulatedDrive`)
    pose, tensions : start pose and tensions of the plant
    counts_per_rev : encoder increments per motor revolution (0x608F); default the
        plant's ``encoder.counts_per_rev`` effect, else 2**20
    loss_rate, latency : bus faults (see the module docstring); also settable later
    fault_seed : seed of the frame-loss draws
    sim : the simulated drive to use instead of a new one

    Attributes
    ----------
    sim : the :class:`~drivers.simulated.SimulatedDrive` (plant + cascade) behind the nodes
    nodes : one node per axis
    scaling : the drives' unit scaling
    lock : held by every node callback
    """

    def __init__(
        self,
        robot: RobotConfig,
        network: NetworkConfig,
        *,
        seed: int = 0,
        pose: npt.ArrayLike | None = None,
        tensions: npt.ArrayLike | None = None,
        counts_per_rev: int | None = None,
        loss_rate: float = 0.0,
        latency: float = 0.0,
        fault_seed: int = 0,
        sim: SimulatedDrive | None = None,
    ) -> None:
        if network.m != robot.m:
            raise DriveConfigError(f"the network assigns {network.m} axes but the robot has {robot.m} cables")
        self.robot = robot
        self.network_config = network
        self.sim = sim if sim is not None else SimulatedDrive(robot, seed=seed, pose=pose, tensions=tensions)
        p = self.sim.plant.params
        enc = robot.effects.get("encoder") or {}
        cpr = int(counts_per_rev or enc.get("counts_per_rev") or DEFAULT_COUNTS_PER_REV)
        m0 = np.array([mo.standstill_torque for mo in robot.motor_list])
        self.scaling = AxisScaling(np.full(robot.m, cpr), p.rho_nominal, m0, self.sim.plant.home_lengths)
        self.counts_per_rev = cpr
        self.lock = threading.RLock()
        self.loss_rate = loss_rate
        self.latency = latency
        self._rng = np.random.default_rng(fault_seed)
        self.last_lengths = self.sim.plant.home_lengths.copy()
        self.nodes: list[SimulatedCiA402Node] = []
        self._networks: list[canopen.Network] = []
        self._pending: set[int] = set()
        self._syncs = 0
        self._sim_fault = False
        self._started = False

    # -- settings ------------------------------------------------------------------------------
    @property
    def plant(self) -> Plant:
        """The simulated plant (its ``state`` is the truth)."""
        return self.sim.plant

    @property
    def loss_rate(self) -> float:
        """Probability of a lost PDO or SYNC frame (see the module docstring)."""
        return self._loss

    @loss_rate.setter
    def loss_rate(self, value: float) -> None:
        if not 0.0 <= float(value) < 1.0:
            raise ValueError(f"loss_rate must be in [0, 1), got {value}")
        self._loss = float(value)

    @property
    def latency(self) -> float:
        """Delay of the TPDO answers after a SYNC, s."""
        return self._latency

    @latency.setter
    def latency(self, value: float) -> None:
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"latency must be finite and >= 0, got {value}")
        self._latency = float(value)

    def silence(self, axis: int) -> None:
        """The node of ``axis`` stops answering (see the module docstring)."""
        self.nodes[axis].silence()

    def fault(self, axis: int, code: int = _FOLLOWING_ERROR, register: int = 0x21) -> None:
        """The drive of ``axis`` goes to FAULT with EMCY ``code`` (default 0x8611, following error)."""
        self.nodes[axis].fault(code, register)

    def counters(self) -> NodeCounters:
        """What the fault injection did so far."""
        with self.lock:
            return NodeCounters(
                syncs=self._syncs,
                sync_dropped=sum(n.sync_dropped for n in self.nodes),
                rpdo_dropped=sum(n.rpdo_dropped for n in self.nodes),
                tpdo_dropped=sum(n.tpdo_dropped for n in self.nodes),
                tpdo_sent=sum(n.tpdo_sent for n in self.nodes),
            )

    # -- lifecycle -------------------------------------------------------------------------------
    def start(self) -> None:
        """Open the buses, create and boot the nodes, start the plant (its axes hold)."""
        if self._started:
            raise RuntimeError("the virtual robot is already started")
        cfg = self.network_config
        rated = [int(round(mo.standstill_torque * 1000)) for mo in self.robot.motor_list]
        try:
            for b, spec in enumerate(cfg.buses):
                net = canopen.Network()
                net.NOTIFIER_CYCLE = 0.05  # closing a bus joins the receive thread: ~1 poll
                net.connect(interface=spec.interface, channel=spec.channel, bitrate=spec.bitrate)
                net.subscribe(_SYNC_COB_ID, partial(self._on_sync, b))
                self._networks.append(net)
            for i in range(self.robot.m):
                b = cfg.axis_bus[i]
                self.nodes.append(
                    SimulatedCiA402Node(
                        self,
                        i,
                        cfg.node_ids[i],
                        self._networks[b],
                        layout=cfg.layout,
                        counts_per_rev=self.counts_per_rev,
                        rated_torque_mNm=rated[i],
                    )
                )
            _warm_up(self.robot)
            if self.sim.state is Lifecycle.CONFIGURED:
                self.sim.start()
            if self.sim.state is Lifecycle.INACTIVE:
                self.sim.activate()
            with self.lock:
                for node in self.nodes:
                    node.boot()
        except Exception:
            self.close()
            raise
        self._started = True

    def close(self) -> None:
        """Stop the heartbeats, close the buses and stop the simulated drive."""
        for node in self.nodes:
            try:
                node.close()
            except Exception:
                pass
        for net in self._networks:
            try:
                net.disconnect()
            except Exception:
                pass
        self._networks = []
        if self.sim.state is not Lifecycle.STOPPED:
            self.sim.stop()
        self._started = False

    # -- the cycle -------------------------------------------------------------------------------
    def _drop(self) -> bool:
        return self._loss > 0.0 and float(self._rng.random()) < self._loss

    def _recover(self) -> None:
        """A fault reset after a simulation fault: the simulated drive resumes (its axes hold)."""
        if self.sim.state is Lifecycle.FAULT:
            self.sim.reset_fault()
            self.sim.activate()
            self._sim_fault = False

    def _on_sync(self, bus: int, can_id: int, data: bytearray, timestamp: float) -> None:
        with self.lock:
            self._pending.add(bus)
            if len(self._pending) < len(self._networks):
                return  # wait for the SYNC of every bus: the plant has one clock
            self._pending.clear()
            frames = self._step()
            latency = self._latency
        if latency > 0:
            time.sleep(latency)
        for b, cob, payload in frames:
            try:
                self._networks[b].send_message(cob, payload)
            except Exception:
                pass  # a closed bus at shutdown: the frame is lost like on a real bus

    def _step(self) -> list[tuple[int, int, bytes]]:
        nodes = self.nodes
        saw = [node.on_sync() for node in nodes]
        cmds = [node.command() for node in nodes]
        command = Command(
            tuple(c[0] for c in cmds), np.array([c[1] for c in cmds]), np.array([c[2] for c in cmds])
        )
        self.sim.write(command)
        meas = self.sim.read()
        self._syncs += 1
        if self.sim.state is Lifecycle.FAULT and not self._sim_fault:
            self._sim_fault = True
            for node in nodes:
                node.fault(_DEVICE_HARDWARE, 0x01)
        ok = np.isfinite(meas.motor_angles)
        if np.all(ok):
            self.last_lengths = meas.lengths.copy()
        sc = self.scaling
        pos = _clip_int(np.where(ok, meas.motor_angles, 0.0) / sc.rad_per_count, _INT32)
        omega = -np.where(np.isfinite(meas.velocities), meas.velocities, 0.0) / sc.rho
        vel = _clip_int(omega / sc.rad_per_count, _INT32)
        trq = _clip_int(
            np.where(np.isfinite(meas.torques), meas.torques, 0.0) / sc.rated_torque * 1000.0, _INT16
        )
        frames: list[tuple[int, int, bytes]] = []
        for i, node in enumerate(nodes):
            b = self.network_config.axis_bus[i]
            for cob, payload in node.publish(int(pos[i]), int(vel[i]), int(trq[i]), saw[i]):
                frames.append((b, cob, payload))
        return frames


def _warm_up(robot: RobotConfig) -> None:
    """Compile the plant's kernels now, on a throwaway drive, not in the first SYNC.

    The first step of a plant in a process compiles (or loads) its numba kernels,
    about 0.3 s: a first cycle that long would trip the master's PDO timeout.
    """
    sim = SimulatedDrive(robot)
    sim.start()
    sim.activate()
    meas = sim.read()
    sim.write(Command.uniform(AxisMode.POSITION, meas.lengths, sim.plant.hold_torques))
    sim.read()
    sim.write(Command.uniform(AxisMode.TORQUE, sim.plant.hold_torques))
    sim.read()
    sim.stop()


def _clip_int(x: npt.NDArray[np.float64], limit: int) -> npt.NDArray[np.int64]:
    return np.clip(np.rint(x), -limit, limit).astype(np.int64)


def simulated_canopen_drive(
    robot: RobotConfig,
    *,
    seed: int = 0,
    pose: npt.ArrayLike | None = None,
    tensions: npt.ArrayLike | None = None,
    network: NetworkConfig | None = None,
    counts_per_rev: int | None = None,
    loss_rate: float = 0.0,
    latency: float = 0.0,
    fault_seed: int = 0,
    **network_options: Any,
) -> tuple[CANopenDrive, VirtualRobot]:
    """A :class:`~drivers.canopen_drive.CANopenDrive` with a :class:`VirtualRobot` behind its buses.

    Starting the drive starts the virtual robot; stopping it closes it.  ``network``
    defaults to :meth:`NetworkConfig.from_robot` (virtual buses with unique channel
    names, as many as the bus budget needs) with ``network_options`` applied.
    """
    if network is None:
        network = NetworkConfig.from_robot(robot, **network_options)
    elif network_options:
        raise ValueError("give either network or network options, not both")
    vr = VirtualRobot(
        robot, network, seed=seed, pose=pose, tensions=tensions, counts_per_rev=counts_per_rev,
        loss_rate=loss_rate, latency=latency, fault_seed=fault_seed,
    )  # fmt: skip
    drive = CANopenDrive(robot, network, home_lengths=vr.plant.home_lengths, companion=vr)
    return drive, vr
