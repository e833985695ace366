"""CANopenDrive against simulated CiA 402 nodes on python-can's virtual bus, frame by frame.

Every test gets fresh virtual channels (``NetworkConfig.from_robot`` names them with a
random tag) and a sniffer bus on the channel that records every frame the master and
the nodes send.  Robots run at 100 Hz where all 8 axes share one bus, except where the
1 kHz of the MiCaRoSi itself matters.
"""

from __future__ import annotations

import contextlib
import math
import struct
import time
import uuid
from collections.abc import Iterator

import can
import canopen
import numpy as np
import pytest

from cdpr.config import RobotConfigError, load_robot
from controllers.joint_space import JointSpacePID
from drivers.base import AxisMode, Command, Lifecycle, WriteStatus
from drivers.canopen_drive import BusSpec, CANopenDrive, NetworkConfig, cia402_object_dictionary
from drivers.cia402 import AxisScaling, BusBudgetError, DriveConfigError, State, decode_statusword, max_rate
from drivers.cia402_node import VirtualRobot, simulated_canopen_drive
from drivers.factory import DriveSpec, make_drive, simulated_plant
from drivers.simulated import SimulatedDrive
from scenarios.runner import get
from server.cli import main

MICAROSI = load_robot("micarosi")
SLOW = MICAROSI.replace(sample_times={"control": 0.01})  # 100 Hz: 8 axes fit one bus
IDS = range(1, 9)


def drain(bus: can.BusABC) -> list[can.Message]:
    out = []
    while (msg := bus.recv(0)) is not None:
        out.append(msg)
    return out


def sdo_writes(frames: list[can.Message], node: int, index: int, sub: int = 0) -> list[int]:
    """Values of the expedited SDO downloads to ``index:sub`` of ``node``."""
    out = []
    for f in frames:
        d = bytes(f.data)
        if (
            f.arbitration_id == 0x600 + node
            and d[0] & 0xE3 == 0x23
            and d[1:4] == struct.pack("<HB", index, sub)
        ):
            n = 4 - ((d[0] >> 2) & 3)
            out.append(int.from_bytes(d[4 : 4 + n], "little"))
    return out


def rpdo1_controlwords(frames: list[can.Message], node: int) -> list[int]:
    return [int.from_bytes(f.data[0:2], "little") for f in frames if f.arbitration_id == 0x200 + node]


def tpdo1_statuswords(frames: list[can.Message], node: int) -> list[int]:
    return [int.from_bytes(f.data[0:2], "little") for f in frames if f.arbitration_id == 0x180 + node]


@contextlib.contextmanager
def virtual(
    robot=SLOW, *, activate: bool = True, **kw
) -> Iterator[tuple[CANopenDrive, VirtualRobot, can.BusABC]]:
    """A started (and activated) CANopen drive with simulated nodes, and a sniffer on bus 0."""
    # the simulated nodes answer SDOs and SYNCs from Python threads of this process: on a
    # loaded 2-core machine (CI) an answer can take longer than the drive's 0.3 s SDO
    # default, and a cycle's TPDOs longer than 0.5 s (one cycle in 1940 was incomplete in
    # a full-suite run); tests of lost frames set their own short response timeout
    kw.setdefault("response_timeout", 2.0)
    kw.setdefault("heartbeat_timeout", 2.0)
    kw.setdefault("sdo_timeout", 2.0)
    drive, vr = simulated_canopen_drive(robot, **kw)
    sniffer = can.Bus(interface="virtual", channel=drive.config.buses[0].channel)
    try:
        drive.start()
        if activate:
            drive.activate()
        yield drive, vr, sniffer
    finally:
        drive.stop()
        sniffer.shutdown()


def hold(drive: CANopenDrive, vr: VirtualRobot) -> Command:
    return Command.uniform(AxisMode.TORQUE, vr.plant.hold_torques)


def test_start_up_configures_the_nodes_by_sdo_and_walks_the_state_machine():
    drive, vr = simulated_canopen_drive(SLOW, response_timeout=2.0, sdo_timeout=2.0)
    sniffer = can.Bus(interface="virtual", channel=drive.config.buses[0].channel)
    with pytest.raises(RuntimeError, match="not measuring"):
        drive.read()
    try:
        drive.start()
        assert drive.state is Lifecycle.INACTIVE and len(drive.config.buses) == 1
        f = drain(sniffer)
        ids = [m.arbitration_id for m in f]
        for n in IDS:
            # NMT pre-operational, then start, each addressed to the node
            nmt = [bytes(m.data) for m in f if m.arbitration_id == 0]
            assert bytes([0x80, n]) in nmt and bytes([0x01, n]) in nmt
            assert nmt.index(bytes([0x80, n])) < nmt.index(bytes([0x01, n]))
            assert sdo_writes(f, n, 0x1017) == [50]  # producer heartbeat 50 ms
            assert sdo_writes(f, n, 0x605A) == [6]  # quick stop: ramp and hold
            # PDO mapping: statusword, position, torque in TPDO1; velocity, mode display in TPDO2
            assert sdo_writes(f, n, 0x1A00, 1) == [0x60410010]
            assert sdo_writes(f, n, 0x1A00, 2) == [0x60640020]
            assert sdo_writes(f, n, 0x1A00, 3) == [0x60770010]
            assert sdo_writes(f, n, 0x1A01, 1) == [0x606C0020]
            assert sdo_writes(f, n, 0x1600, 1) == [0x60400010]
            assert sdo_writes(f, n, 0x1601, 3) == [0x60600008]
            assert sdo_writes(f, n, 0x1800, 2) == [1] and sdo_writes(f, n, 0x1400, 2) == [1]  # synchronous
            assert 0x80000000 | (0x380 + n) in sdo_writes(f, n, 0x1802, 1)  # TPDO3 disabled
            # the walk: shutdown, switch on
            assert sdo_writes(f, n, 0x6040) == [0x06, 0x07]
            assert 0x580 + n in ids  # SDO answers
        assert 0x80 not in ids  # nothing cyclic yet
        assert all(vr.nodes[i].state is State.SWITCHED_ON for i in range(8))
        assert all(vr.nodes[i].nmt_state == "OPERATIONAL" for i in range(8))
        assert drive.write(hold(drive, vr)) is WriteStatus.REFUSED  # inactive: measurements only
        meas = drive.read()
        assert meas.t == 0.0 and meas.fresh.all()
        np.testing.assert_allclose(meas.lengths, vr.plant.home_lengths)
        assert [decode_statusword(drive.statusword(i)) for i in range(8)] == [State.SWITCHED_ON] * 8
        drive.activate()
        f = drain(sniffer)
        for n in IDS:
            assert sdo_writes(f, n, 0x6040) == [0x0F]
        drive.read()
        assert [drive.axis_state(i) for i in range(8)] == [State.OPERATION_ENABLED] * 8
        hb = [m for m in drain(sniffer) + f if m.arbitration_id == 0x701]
        time.sleep(0.12)
        hb += [m for m in drain(sniffer) if m.arbitration_id == 0x701]
        assert hb and bytes(hb[-1].data) == b"\x05"  # heartbeat: operational
        with pytest.raises(RuntimeError, match="needs the drive inactive"):
            drive.activate()
    finally:
        drive.stop()
        sniffer.shutdown()


def test_a_node_fault_is_reported_the_others_quick_stop_and_fault_reset_recovers():
    with virtual() as (drive, vr, sniffer):
        for _ in range(3):
            drive.read()
            assert drive.write(hold(drive, vr)) is WriteStatus.OK
        drain(sniffer)
        vr.fault(2)  # node 3: following error
        meas = drive.read()
        f = drain(sniffer)
        emcy = [bytes(m.data) for m in f if m.arbitration_id == 0x83]
        assert emcy == [bytes([0x11, 0x86, 0x21, 0, 0, 0, 0, 0])]  # 0x8611, error register 0x21
        assert tpdo1_statuswords(f, 3)[-1] & 0x4F == 0x08  # statusword: fault
        assert meas.fresh.all() and drive.state is Lifecycle.FAULT
        events = " | ".join(drive.health().events)
        assert "EMCY from node 3 (axis 2): code 0x8611 (Monitoring)" in events
        assert "drive fault" in events and "quick stop sent" in events
        for n in IDS:
            if n != 3:
                assert rpdo1_controlwords(f, n) == [0x0002]  # quick stop in the next RPDO
        assert rpdo1_controlwords(f, 3) == []
        assert drive.write(hold(drive, vr)) is WriteStatus.REFUSED
        assert rpdo1_controlwords(drain(sniffer), 1) == []
        drive.read()
        assert drive.axis_state(2) is State.FAULT
        assert all(drive.axis_state(i) is State.QUICK_STOP_ACTIVE for i in range(8) if i != 2)
        assert vr.nodes[2].error_code == 0x8611
        health = drive.health()
        assert not health.ok and health.state is Lifecycle.FAULT
        drive.reset_fault()
        f = drain(sniffer)
        assert sdo_writes(f, 3, 0x6040) == [0x80, 0x06, 0x07]  # fault reset, shutdown, switch on
        assert bytes([0, 0, 0, 0, 0, 0, 0, 0]) in [bytes(m.data) for m in f if m.arbitration_id == 0x83]
        for n in IDS:
            if n != 3:
                assert sdo_writes(f, n, 0x6040) == [0x00, 0x06, 0x07]  # from quick stop: disable voltage
        assert drive.state is Lifecycle.INACTIVE and vr.nodes[2].error_code == 0
        assert all(n.state is State.SWITCHED_ON for n in vr.nodes)
        drive.activate()
        drive.read()
        assert drive.write(hold(drive, vr)) is WriteStatus.OK
        drive.read()
        health = drive.health()
        assert health.ok and health.state is Lifecycle.ACTIVE
        events = " | ".join(health.events)
        assert "fault reset" in events
        assert "EMCY from node 3 (axis 2): code 0x0000 (Error Reset / No Error), error reset" in events


def test_mode_switching_between_csp_csv_and_cst():
    with virtual() as (drive, vr, sniffer):
        sc = drive.scaling
        assert sc is not None
        m0 = drive.read()
        modes = (AxisMode.POSITION, AxisMode.VELOCITY) + (AxisMode.TORQUE,) * 6
        target = m0.lengths[0] - 0.002
        sp = np.r_[target, -0.005, vr.plant.hold_torques[2:]]
        ff = vr.plant.hold_torques.copy()
        cmd = Command(modes, sp, ff)
        drain(sniffer)
        for _ in range(40):
            assert drive.write(cmd) is WriteStatus.OK
            meas = drive.read()
        f = drain(sniffer)
        r1 = [bytes(m.data) for m in f if m.arbitration_id == 0x201]
        r2 = {n: [bytes(m.data) for m in f if m.arbitration_id == 0x300 + n] for n in (1, 2, 3)}
        assert r2[1][0][6] == 8 and r2[2][0][6] == 9 and r2[3][0][6] == 10  # 0x6060 in RPDO2
        # CSP target in increments, CSV target in increments/s, both per (4.32) scaling
        assert struct.unpack_from("<l", r1[0], 2)[0] == sc.position_counts([target] * 8)[0]
        assert struct.unpack_from("<l", r2[2][0], 0)[0] == sc.velocity_counts([-0.005] * 8)[0] > 0
        # torque offset (feed-forward) in RPDO2 of the CSP axis; CST axes carry their target torque
        assert struct.unpack_from("<h", r2[1][0], 4)[0] == sc.torque_per_mille(ff)[0]
        r3 = [bytes(m.data) for m in f if m.arbitration_id == 0x203]
        assert struct.unpack_from("<h", r3[0], 6)[0] == sc.torque_per_mille(sp)[2]
        assert [drive.mode_display(i) for i in range(3)] == [8, 9, 10]
        t2 = [bytes(m.data) for m in f if m.arbitration_id == 0x282]
        assert t2[-1][4] == 9  # mode display in TPDO2
        # behaviour: axis 0 reached its length, axis 1 winds in at 5 mm/s
        assert abs(meas.lengths[0] - target) < 5e-5
        assert meas.velocities[1] == pytest.approx(-0.005, abs=5e-4)
        # switch axis 1 to CST, axis 0 to CSV at rest, from one cycle to the next
        cmd2 = Command((AxisMode.VELOCITY, AxisMode.TORQUE) + (AxisMode.TORQUE,) * 6,
                       np.r_[0.0, vr.plant.hold_torques[1:]], ff)  # fmt: skip
        for _ in range(3):
            drive.write(cmd2)
            drive.read()
        assert [drive.mode_display(i) for i in range(2)] == [9, 10]
        assert drive.state is Lifecycle.ACTIVE and drive.health().ok


def test_pdo_values_round_trip_with_the_drum_and_torque_scaling():
    with virtual() as (drive, vr, sniffer):
        sc = drive.scaling
        assert sc is not None
        drive.read()
        tau = np.linspace(0.5, 1.2, 8)
        cmd = Command.uniform(AxisMode.TORQUE, tau)
        drain(sniffer)
        assert drive.write(cmd) is WriteStatus.OK
        meas = drive.read()
        f = drain(sniffer)
        per_mille = [struct.unpack_from("<h", bytes(m.data), 6)[0] for n in IDS for m in f
                     if m.arbitration_id == 0x200 + n]  # fmt: skip
        assert per_mille == np.rint(tau / 3.2 * 1000).astype(int).tolist()  # (4.32) per mille of M0
        assert [vr.nodes[i].target_torque for i in range(8)] == per_mille
        # the plant got the per-mille torque back in N m, and the TPDO reports it
        np.testing.assert_allclose(vr.plant.measure().motor_torque, np.array(per_mille) * 3.2e-3)
        np.testing.assert_allclose(meas.torques, np.array(per_mille) * 3.2e-3)
        for _ in range(20):
            drive.write(cmd)
            meas = drive.read()
        f = drain(sniffer)
        pm = vr.plant.measure()
        q = 2 * math.pi / vr.counts_per_rev
        for i, n in enumerate(IDS):
            tp1 = [bytes(m.data) for m in f if m.arbitration_id == 0x180 + n][-1]
            tp2 = [bytes(m.data) for m in f if m.arbitration_id == 0x280 + n][-1]
            sw, pos, trq = struct.unpack("<Hlh", tp1)
            vel, mode = struct.unpack("<lb", tp2)
            assert decode_statusword(sw) is State.OPERATION_ENABLED and sw & 0x1000  # following the set-point
            assert pos == round(pm.motor_angle[i] / q) and mode == 10
            assert meas.motor_angles[i] == pos * q
            assert abs(meas.lengths[i] - pm.cable_length[i]) <= sc.length_quantum[i] / 2 + 1e-12
            assert vel == round(pm.motor_velocity[i] / q)
            assert meas.velocities[i] == pytest.approx(-0.019575 * pm.motor_velocity[i], abs=0.019575 * q)


def test_sync_exchange_for_10_s_at_the_highest_budget_rate_for_8_axes_loses_no_cycle():
    rate = math.floor(max_rate(8))  # 194 Hz: 8 axes x (2 RPDO + 2 TPDO) + SYNC within 80 % of 1 Mbit/s
    assert rate == 194
    robot = MICAROSI.replace(sample_times={"control": 1.0 / rate})
    n = 10 * rate
    with virtual(robot) as (drive, vr, sniffer):
        assert len(drive.config.buses) == 1 and 0.79 < drive.bus_loads[0].load <= 0.8
        drain(sniffer)
        cmd = hold(drive, vr)
        fresh = 0
        frames: list[can.Message] = []
        for k in range(n):
            meas = drive.read()
            fresh += int(meas.fresh.all())
            assert drive.write(cmd) is WriteStatus.OK
            if k % 200 == 0:
                frames += drain(sniffer)
        frames += drain(sniffer)
        stats = drive.statistics()
        assert meas.t == pytest.approx((n - 1) / rate)
        assert fresh == n and stats.cycles == n
        assert stats.lost_frames == 0 and stats.incomplete_cycles == 0 and stats.tpdo_received == n * 16
        assert drive.state is Lifecycle.ACTIVE and drive.health().ok
        ids = np.array([m.arbitration_id for m in frames])
        assert int((ids == 0x80).sum()) == n
        for node in IDS:
            for base in (0x180, 0x280, 0x200, 0x300):
                assert int((ids == base + node).sum()) == n, hex(base + node)
        # every SYNC is answered by the 16 TPDOs before the next SYNC (all arrive within the cycle)
        sync_at = np.nonzero(ids == 0x80)[0]
        tpdo = (ids & 0x780 == 0x180) | (ids & 0x780 == 0x280)
        per_cycle = np.add.reduceat(tpdo.astype(int), sync_at)
        assert per_cycle.tolist() == [16] * n
        assert vr.counters().syncs == n


def test_the_budget_refuses_8_axes_at_1_khz_on_one_1_mbit_bus():
    one_bus = NetworkConfig(buses=(BusSpec(f"t-{uuid.uuid4().hex}"),), axis_bus=(0,) * 8, node_ids=tuple(IDS))
    with pytest.raises(BusBudgetError) as err:
        CANopenDrive(MICAROSI, one_bus, home_lengths=np.ones(8))
    msg = str(err.value)
    assert "8 axes x (2 RPDO + 2 TPDO) + SYNC at 1000 Hz need 33 frames" in msg
    assert "406.5 % of a 1 Mbit/s bus" in msg and "use 8 buses" in msg and "<= 194 Hz" in msg
    # from a robot file naming one real bus: refused before anything is opened
    robot = MICAROSI.replace(
        drive={"kind": "canopen", "buses": [{"channel": "can0", "interface": "socketcan"}]}
    )
    with pytest.raises(BusBudgetError, match="406.5 %"):
        make_drive(robot, None)
    # the default plan of the same robot uses as many virtual buses as the budget needs
    assert len(NetworkConfig.from_robot(MICAROSI).buses) == 8


def test_hold_scenario_through_canopen_matches_the_simulated_drive():
    sc = get("hold")
    res_can = sc.execute(MICAROSI, 3, None, drive="canopen")
    res_sim = sc.execute(MICAROSI, 3, None, drive="sim")
    assert res_can.passed and res_sim.passed and "CANopenDrive" in res_can.notes
    a, b = res_can.metrics, res_sim.metrics
    # the difference is the per-mille torque resolution (M0/1000 = 3.2 mN m = 0.16 N of cable
    # force by (4.32)); the encoder resolution alone would give < 0.1 um
    assert abs(a["max_pos_error_m"] - b["max_pos_error_m"]) < 1e-5
    assert abs(a["settling_time_s"] - b["settling_time_s"]) < 0.02
    assert (
        abs(a["min_tension_N"] - b["min_tension_N"]) < 1.0
        and abs(a["max_tension_N"] - b["max_tension_N"]) < 1.0
    )


def test_closed_loop_through_canopen_equals_the_simulated_drive_with_the_same_quantisation():
    """The bus adds nothing but quantisation: same poses as SimulatedDrive fed counts and per mille."""
    n = 800
    reference = None

    def run_canopen() -> np.ndarray:
        nonlocal reference
        drive, vr = simulated_canopen_drive(
            MICAROSI, seed=5, response_timeout=1.0, heartbeat_timeout=2.0, sdo_timeout=2.0
        )
        reference = vr.plant.pose0 + np.array([0.01, -0.01, 0.01, 0, 0, 0.03])
        ctrl = JointSpacePID(MICAROSI, reference)
        poses = []
        drive.start()
        drive.activate()
        try:
            for _ in range(n):
                meas = drive.read()
                assert meas.fresh.all()
                drive.write(
                    Command.uniform(AxisMode.TORQUE, ctrl.update(meas.lengths, meas.velocities, 1e-3))
                )
                poses.append(vr.plant.state.pose)
        finally:
            drive.stop()
        return np.array(poses)

    def run_sim(quantise: bool) -> np.ndarray:
        sim = SimulatedDrive(MICAROSI, seed=5)
        p = sim.plant
        sc = AxisScaling(np.full(8, 2**20), p.params.rho_nominal, np.full(8, 3.2), p.home_lengths)
        ctrl = JointSpacePID(MICAROSI, reference)
        poses = []
        sim.start()
        sim.activate()
        for _ in range(n):
            meas = sim.read()
            lengths, vel = meas.lengths, meas.velocities
            if quantise:
                lengths = sc.lengths(sc.angle_counts(meas.motor_angles))
                vel = sc.velocities(sc.velocity_counts(meas.velocities))
            tau = ctrl.update(lengths, vel, 1e-3)
            if quantise:
                tau = sc.torques(sc.torque_per_mille(tau))
            sim.write(Command.uniform(AxisMode.TORQUE, tau))
            poses.append(p.state.pose)
        return np.array(poses)

    can_poses = run_canopen()
    quantised = run_sim(True)
    exact = run_sim(False)
    quantum = 2 * math.pi / 2**20 * 0.019575  # one encoder increment of cable, 0.12 um
    assert np.abs(can_poses[:, :3] - quantised[:, :3]).max() <= quantum
    # and the quantisation does matter at this resolution: the exact loop differs by far more
    assert np.abs(exact[:, :3] - quantised[:, :3]).max() > 10 * quantum


def test_one_percent_frame_loss_keeps_the_loop_running_and_counts_the_losses():
    with virtual(loss_rate=0.01, fault_seed=7, response_timeout=0.01) as (drive, vr, sniffer):
        cmd = hold(drive, vr)
        n = 600
        stale = 0
        for _ in range(n):
            meas = drive.read()
            stale += int((~meas.fresh).sum())
            assert drive.write(cmd) is WriteStatus.OK
            drain(sniffer)
        c = vr.counters()
        stats = drive.statistics()
        assert drive.state is Lifecycle.ACTIVE
        assert c.tpdo_dropped > 0 and c.sync_dropped > 0 and c.rpdo_dropped > 0
        expected = c.tpdo_dropped + 2 * c.sync_dropped  # a node that missed the SYNC sends no TPDO
        # a cycle whose frames came after the 10 ms (a stall of this machine, a garbage
        # collection in a long test run) lost them too: counted, and said late
        assert expected <= stats.lost_frames - stats.late_frames <= expected + 5
        assert stats.incomplete_cycles > 0 and stale >= stats.incomplete_cycles
        # the injected losses: ~1 % TPDO + 2 x 1 % SYNC; late frames are this machine's stalls
        # (227 of 9600 once, with the browser tests running beside this test)
        lost = stats.lost_frames - stats.late_frames
        assert 0.004 < lost / stats.tpdo_expected < 0.04
        assert np.abs(vr.plant.state.pose - vr.plant.pose0).max() < 1e-3  # still holding


def test_a_silenced_node_gives_a_heartbeat_fault_within_the_timeout_and_the_others_stop_safely():
    timeout = 0.25
    with virtual(heartbeat_period=0.02, heartbeat_timeout=timeout, response_timeout=0.005) as (
        drive,
        vr,
        sniffer,
    ):
        cmd = hold(drive, vr)
        for _ in range(10):
            drive.read()
            drive.write(cmd)
        pose0 = vr.plant.state.pose
        drive.health()
        vr.silence(4)  # node 5
        t_silent = time.monotonic()
        drain(sniffer)
        events: list[str] = []
        detected = None
        while time.monotonic() - t_silent < 2.0 and detected is None:
            meas = drive.read()
            assert not meas.fresh[4]
            drive.write(cmd)
            for e in drive.health().events:
                events.append(e)
                if "heartbeat lost" in e:
                    detected = time.monotonic() - t_silent
        # first the PDO timeout (5 cycles), the drive faults; then the heartbeat consumer
        text = " | ".join(events)
        assert "PDO timeout: no TPDO from node 5 (axis 4) for 5 cycles" in text
        assert "drive fault: PDO timeout" in text and drive.state is Lifecycle.FAULT
        assert detected is not None, text
        assert timeout - 0.02 - 0.01 <= detected <= timeout + 0.15  # the last heartbeat came <= 20 ms before
        assert "heartbeat lost: node 5 (axis 4) silent for" in text and "consumer timeout 0.25 s" in text
        age = float(text.split("silent for ")[1].split(" s")[0])  # printed to the millisecond
        assert timeout - 0.0005 <= age <= timeout + 0.15
        f = drain(sniffer)
        assert not [m for m in f if m.arbitration_id in (0x185, 0x285, 0x705)]  # node 5 is silent
        for n in IDS:
            if n != 5:
                cws = rpdo1_controlwords(f, n)  # the cycles' enable operation, then quick stop once
                assert cws.count(0x0002) == 1 and set(cws) == {0x000F, 0x0002}
                assert cws.index(0x0002) < 10  # right after the PDO timeout, long before the heartbeat
        assert all(drive.axis_state(i) is State.QUICK_STOP_ACTIVE for i in range(8) if i != 4)
        assert np.abs(vr.plant.state.pose - pose0).max() < 5e-4  # the platform stayed where it was
        with pytest.raises(RuntimeError, match="node 5 .* sends no heartbeat"):
            drive.reset_fault()
        drive.stop()
        f = drain(sniffer)
        for n in IDS:
            if n != 5:
                assert rpdo1_controlwords(f, n)[-1] == 0x0000  # disable voltage
                assert bytes([0x80, n]) in [bytes(m.data) for m in f if m.arbitration_id == 0]
        assert all(vr.nodes[i].state is State.SWITCH_ON_DISABLED for i in range(8) if i != 4)
        assert drive.state is Lifecycle.STOPPED


def test_stop_quick_stops_every_axis_then_disables_power():
    with virtual() as (drive, vr, sniffer):
        for _ in range(5):
            drive.read()
            drive.write(hold(drive, vr))
        drain(sniffer)
        drive.stop()
        f = drain(sniffer)
        for n in IDS:
            cws = rpdo1_controlwords(f, n)
            assert cws[0] == 0x0002 and cws[-1] == 0x0000
            sws = [decode_statusword(s) for s in tpdo1_statuswords(f, n)]
            assert State.QUICK_STOP_ACTIVE in sws and sws[-1] is State.SWITCH_ON_DISABLED
            assert sws.index(State.QUICK_STOP_ACTIVE) < sws.index(State.SWITCH_ON_DISABLED)
        assert [bytes(m.data) for m in f if m.arbitration_id == 0][-8:] == [bytes([0x80, n]) for n in IDS]
        # NMT commands are unconfirmed: the nodes act on them on their bus thread, after stop()
        deadline = time.monotonic() + 2.0
        while not all(n.nmt_state == "PRE-OPERATIONAL" for n in vr.nodes) and time.monotonic() < deadline:
            time.sleep(0.005)
        assert all(n.state is State.SWITCH_ON_DISABLED and n.nmt_state == "PRE-OPERATIONAL" for n in vr.nodes)
        assert drive.state is Lifecycle.STOPPED
        with pytest.raises(RuntimeError, match="not measuring"):
            drive.read()
        drive.stop()  # idempotent


def test_invalid_commands_and_a_broken_bus_never_raise_in_the_loop():
    with virtual() as (drive, vr, sniffer):
        drive.read()
        assert drive.write(Command.uniform(AxisMode.TORQUE, np.ones(7))) is WriteStatus.INVALID
        assert drive.write(Command.uniform(AxisMode.TORQUE, np.full(8, np.nan))) is WriteStatus.INVALID
        assert (
            drive.write(Command.uniform(AxisMode.TORQUE, np.full(8, 200.0))) is WriteStatus.INVALID
        )  # > 32 M0
        assert drive.write(Command.uniform(AxisMode.TORQUE, vr.plant.hold_torques)) is WriteStatus.OK
        drive.networks[0].bus.shutdown()  # the adapter goes away under the loop
        meas = drive.read()
        assert not meas.fresh.any() and np.isfinite(meas.lengths).all()
        assert drive.state is Lifecycle.FAULT and "read error" in " | ".join(drive.health().events)
        assert drive.write(Command.uniform(AxisMode.TORQUE, vr.plant.hold_torques)) is WriteStatus.REFUSED


def test_latency_shows_in_the_round_trip_and_beyond_the_timeout_as_lost_frames():
    with virtual(latency=0.004) as (drive, vr, sniffer):
        for _ in range(20):
            drive.read()
            drain(sniffer)
        rtt = drive.statistics().round_trip_s
        assert rtt.size == 20 and rtt.min() >= 0.004
        assert drive.statistics().late_frames == 0
        vr.latency = 0.05
        drive.response_timeout = 0.01
        meas = drive.read()
        assert not meas.fresh.any() and drive.statistics().lost_frames == 16
        time.sleep(0.2)  # the frames come 50 ms after the SYNC, well before the next one
        assert drive.statistics().late_frames == 16  # lost for their cycle, and said late
        vr.latency = 0.0
        drive.response_timeout = 2.0
        assert drive.read().fresh.all() and drive.statistics().late_frames == 16


@pytest.mark.parametrize("suffix", ["eds", "dcf"])
def test_configuration_from_an_eds_or_dcf_file_and_a_wrong_rated_torque(tmp_path, suffix):
    eds = tmp_path / f"drive.{suffix}"
    canopen.export_od(cia402_object_dictionary(1), str(eds))
    assert "[6040]" in eds.read_text() and "[1A01sub1]" in eds.read_text()
    with virtual(object_dictionary=str(eds)) as (drive, vr, _):
        assert isinstance(drive.nodes[0].object_dictionary, canopen.ObjectDictionary)
        assert drive.nodes[0].object_dictionary[0x6040].name == "Controlword"
        drive.read()
        assert drive.write(hold(drive, vr)) is WriteStatus.OK
        assert drive.read().fresh.all()
    # a drive whose rated torque (0x6076) is not the robot's M0
    net = NetworkConfig.from_robot(SLOW)
    vr = VirtualRobot(SLOW, net)
    motor = SLOW.motor_list[0].model_dump()
    other = SLOW.replace(motors={**motor, "standstill_torque": 4.0})
    drive = CANopenDrive(other, net, home_lengths=vr.plant.home_lengths, companion=vr)
    with pytest.raises(
        DriveConfigError, match=r"0x6076 is 3.2 N m but the robot file's standstill torque M0 is 4"
    ):
        drive.start()
    drive.stop()


def test_periodic_sync_producer_runs_at_the_control_rate_without_reads():
    with virtual(sync="periodic") as (drive, vr, sniffer):
        drain(sniffer)
        time.sleep(0.1)  # 10 periods at 100 Hz
        f = drain(sniffer)
        syncs = [m for m in f if m.arbitration_id == 0x80]
        assert len(syncs) >= 3 and all(len(m.data) == 0 for m in syncs)
        assert [m for m in f if m.arbitration_id == 0x181]  # the nodes answer every SYNC
        meas = []
        for _ in range(5):  # each read waits for the TPDOs of the next SYNC
            meas.append(drive.read())
            assert drive.write(hold(drive, vr)) is WriteStatus.OK
        assert all(m.fresh.all() for m in meas) and meas[-1].t > meas[0].t
        assert [drive.axis_state(i) for i in range(8)] == [State.OPERATION_ENABLED] * 8
        health = drive.health()
        assert health.ok and health.state is Lifecycle.ACTIVE


def test_robot_file_drive_section_is_validated():
    with pytest.raises(RobotConfigError, match="drive.axes has 7 entries but the robot has 8 cables"):
        MICAROSI.replace(drive={"kind": "canopen", "axes": [{"node_id": k} for k in range(1, 8)]})
    with pytest.raises(RobotConfigError, match=r"axes.7.bus is 2 but only 2 buses are listed \(0..1\)"):
        axes = [{"bus": 0, "node_id": k} for k in range(1, 8)] + [{"bus": 2, "node_id": 8}]
        MICAROSI.replace(drive={"buses": [{"channel": "a"}, {"channel": "b"}], "axes": axes})
    with pytest.raises(RobotConfigError, match="axes.1 and axes.0 both use node id 1 on bus 0"):
        MICAROSI.replace(drive={"axes": [{"node_id": 1}] * 8})
    with pytest.raises(RobotConfigError, match="drive.buses.0.bitrate: must be one of the CAN bit rates"):
        MICAROSI.replace(drive={"buses": [{"channel": "a", "bitrate": 900_000}]})
    with pytest.raises(RobotConfigError, match="drive.kind"):
        MICAROSI.replace(drive={"kind": "ethercat"})
    # a valid section: two buses, four axes each, node ids from the file
    robot = SLOW.replace(drive={
        "kind": "canopen",
        "buses": [{"channel": f"a-{uuid.uuid4().hex}"}, {"channel": f"b-{uuid.uuid4().hex}"}],
        "axes": [{"bus": k // 4, "node_id": 10 + k} for k in range(8)],
        "heartbeat_timeout": 0.8,
    })  # fmt: skip
    net = NetworkConfig.from_robot(robot)
    assert net.axis_bus == (0, 0, 0, 0, 1, 1, 1, 1) and net.node_ids == tuple(range(10, 18))
    assert net.heartbeat_timeout == 0.8
    drive = make_drive(robot, None)  # the robot file says canopen; virtual buses: simulated nodes
    assert isinstance(drive, CANopenDrive) and simulated_plant(drive) is not None
    drive.start()
    try:
        drive.activate()
        drive.read()
        assert drive.read().fresh.all() and [node.id for node in drive.nodes] == list(range(10, 18))
    finally:
        drive.stop()
    with pytest.raises(DriveConfigError, match="node id 0 is outside"):
        NetworkConfig(buses=(BusSpec("x"),), axis_bus=(0,), node_ids=(0,))
    with pytest.raises(DriveConfigError, match="axes 0 and 1 both use node id 3 on bus 0"):
        NetworkConfig(buses=(BusSpec("x"),), axis_bus=(0, 0), node_ids=(3, 3))


def test_factory_and_command_line_select_the_drive(capsys):
    assert isinstance(make_drive(SLOW, "sim"), SimulatedDrive)
    real = make_drive(SLOW, DriveSpec("canopen", interface="socketcan", channels=("can0",)))
    assert isinstance(real, CANopenDrive) and real.plant is None  # nothing opened yet
    with pytest.raises(ValueError, match="no simulated plant"):
        simulated_plant(real)
    with pytest.raises(DriveConfigError, match="drive kind must be one of sim, canopen"):
        make_drive(SLOW, "ethercat")
    with pytest.raises(DriveConfigError, match="apply to --drive canopen only"):
        make_drive(SLOW, DriveSpec("sim", channels=("can0",)))
    # one real 1 Mbit/s bus cannot carry the MiCaRoSi at 1 kHz: exit code 2 and the reason
    code = main(["scenario", "run", "hold", "--drive", "canopen", "--can-interface", "socketcan",
                 "--can-channel", "can0"])  # fmt: skip
    err = " ".join(capsys.readouterr().err.split())  # rich wraps long lines
    assert code == 2 and "406.5 %" in err and "use 8 buses" in err
    eight = ",".join(f"can{k}" for k in range(8))
    code = main(["scenario", "run", "hold", "--drive", "canopen", "--can-interface", "socketcan",
                 "--can-channel", eight, "--can-bitrate", "900000"])  # fmt: skip
    assert code == 2 and "bit rate 900000 is not a CAN bit rate" in " ".join(capsys.readouterr().err.split())
    assert main(["scenario", "run", "hold", "--can-channel", "can0"]) == 2
    assert "need --drive canopen" in " ".join(capsys.readouterr().err.split())
    assert main(["scenario", "run", "observer", "--drive", "canopen"]) == 2
    assert "has no drive" in " ".join(capsys.readouterr().err.split())
