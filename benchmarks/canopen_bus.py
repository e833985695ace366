"""Benchmark: the CANopen path for 8 axes -- bus budget, achieved cycle rate and round-trip time.

Prints, for the MiCaRoSi's 8 axes with the classic PDO layout (2 RPDO + 2 TPDO per
axis, :data:`drivers.cia402.CLASSIC_LAYOUT`):

1. the bus budget: frames and worst-case bus time per cycle, the highest SYNC rate on
   one 1 Mbit/s bus, the buses needed at the robot's 1 kHz, and CAN FD for comparison;
2. the SYNC-per-read cycle (``CANopenDrive`` + 8 ``SimulatedCiA402Node`` on python-can's
   virtual bus, the plant behind them) run as fast as it goes, once on one bus at the
   highest budget rate and once on the 8 buses the budget plans at 1 kHz: achieved
   cycles per second, the time of ``read`` and ``write``, and the round trip from the
   SYNC to the last TPDO (median, p99, max); the plant's own share of a cycle beside;
3. a periodic SYNC producer (``canopen``'s ``SyncProducer.start``) on one bus for a few
   seconds, at the highest budget rate, or at 80 % of the rate the one-bus lockstep run
   achieved when that is lower (a producer faster than the simulated nodes can answer
   piles SYNCs up in their queue until even SDO answers time out): SYNCs sent per
   second and the reads that got every axis's TPDOs.

Everything runs in one Python process: master, nodes and plant share one interpreter
lock, so the figures are the cost of Python per frame, not of the bus (a real 1 Mbit/s
bus carries one 8-byte frame in 135 us).

Run: ``python benchmarks/canopen_bus.py [--cycles N] [--seconds S]``
"""

from __future__ import annotations

import argparse
import math
import time

import can
import numpy as np

from cdpr.config import RobotConfig, load_robot
from drivers.base import AxisMode, Command
from drivers.cia402 import CLASSIC_LAYOUT, FD_LAYOUT, bus_load, max_rate, plan_buses
from drivers.cia402_node import simulated_canopen_drive
from drivers.simulated import SimulatedDrive


def budget(m: int, rate: float) -> float:
    ld = bus_load(m, rate)
    fmax = max_rate(m)
    print("bus budget (worst-case bit stuffing, heartbeats every 50 ms, limit 80 % of the bus):")
    print(f"  {ld.describe()}")
    print(f"  highest SYNC rate for {m} axes on one 1 Mbit/s bus: {fmax:.1f} Hz")
    plan = plan_buses(m, rate)
    print(f"  at {rate:g} Hz: {len(plan)} buses of {[len(p) for p in plan]} axes")
    fd = bus_load(m, rate, layout=FD_LAYOUT)
    print(f"  for comparison, {fd.describe()}")
    print(f"  per axis per cycle: {CLASSIC_LAYOUT.describe()}, "
          f"{ld.cycle_bus_time_s / m * 1e6 - 55 / m:.0f} us of a 1 Mbit/s bus")  # fmt: skip
    return fmax


def sim_step_time(robot: RobotConfig, cycles: int) -> float:
    """Wall time of one control period of the plant and cascade alone (torque mode), s."""
    sim = SimulatedDrive(robot)
    sim.start()
    sim.activate()
    sim.read()
    cmd = Command.uniform(AxisMode.TORQUE, sim.plant.hold_torques)
    for _ in range(10):  # compile the plant's kernels first
        sim.write(cmd)
        sim.read()
    t0 = time.perf_counter()
    for _ in range(cycles):
        sim.write(cmd)
        sim.read()
    return (time.perf_counter() - t0) / cycles


def lockstep(robot: RobotConfig, cycles: int, label: str) -> float:
    """Run the SYNC-per-read cycle ``cycles`` times; print the figures, return the wall time per cycle, s."""
    drive, vr = simulated_canopen_drive(robot, response_timeout=1.0, heartbeat_timeout=2.0)
    drive.start()
    drive.activate()
    cmd = Command.uniform(AxisMode.TORQUE, vr.plant.hold_torques)
    t_read = t_write = 0.0
    try:
        drive.read()
        t0 = time.perf_counter()
        for _ in range(cycles):
            a = time.perf_counter()
            drive.read()
            b = time.perf_counter()
            drive.write(cmd)
            t_read += b - a
            t_write += time.perf_counter() - b
        wall = time.perf_counter() - t0
        st = drive.statistics()
        p50, p99, pmax = (1e3 * v for v in st.round_trip_percentiles((50, 99, 100)))
    finally:
        drive.stop()
    rate = 1.0 / robot.sample_times.control
    print(f"  {label}: {len(drive.config.buses)} bus(es), SYNC every read, control rate {rate:g} Hz")
    print(f"    achieved {cycles / wall:.0f} cycles/s ({1e3 * wall / cycles:.2f} ms per cycle: "
          f"read {1e3 * t_read / cycles:.2f} ms, write {1e3 * t_write / cycles:.2f} ms)")  # fmt: skip
    print(f"    round trip SYNC -> last TPDO: median {p50:.2f} ms, p99 {p99:.2f} ms, max {pmax:.2f} ms")
    real = "yes" if cycles / wall >= rate else "no"
    print(
        f"    lost frames {st.lost_frames} of {st.tpdo_expected} ({st.late_frames} of them late);"
        f" keeps up with {rate:g} Hz: {real}"
    )
    return wall / cycles


def periodic(robot: RobotConfig, seconds: float) -> None:
    drive, vr = simulated_canopen_drive(robot, sync="periodic", response_timeout=0.05, heartbeat_timeout=2.0)
    sniffer = can.Bus(interface="virtual", channel=drive.config.buses[0].channel)
    drive.start()
    drive.activate()
    cmd = Command.uniform(AxisMode.TORQUE, vr.plant.hold_torques)
    reads = complete = syncs = 0
    try:
        while sniffer.recv(0) is not None:
            pass
        t0 = time.perf_counter()
        while time.perf_counter() - t0 < seconds:
            meas = drive.read()
            drive.write(cmd)
            reads += 1
            complete += int(meas.fresh.all())
            while (msg := sniffer.recv(0)) is not None:
                syncs += int(msg.arbitration_id == 0x80)
        wall = time.perf_counter() - t0
    finally:
        drive.stop()
        sniffer.shutdown()
    rate = 1.0 / robot.sample_times.control
    print(f"  periodic SYNC producer at {rate:g} Hz on one bus for {wall:.1f} s:")
    print(f"    {syncs / wall:.1f} SYNC/s sent, {reads / wall:.1f} reads/s, "
          f"{100 * complete / max(reads, 1):.1f} % of the reads with every axis's TPDOs")  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--cycles", type=int, default=2000, help="cycles per lockstep run")
    ap.add_argument("--seconds", type=float, default=3.0, help="duration of the periodic run, s")
    args = ap.parse_args()
    robot = load_robot("micarosi")
    rate = 1.0 / robot.sample_times.control
    fmax = budget(robot.m, rate)
    one_bus = robot.replace(sample_times={"control": 1.0 / math.floor(fmax)})
    step = sim_step_time(robot, args.cycles)
    print(f"plant + cascade alone: {1e3 * step:.3f} ms per 1 ms period (torque mode)")
    print("SYNC-per-read cycle, as fast as it runs (8 axes):")
    per_cycle = lockstep(
        one_bus, args.cycles, f"one bus at the budget's highest rate ({math.floor(fmax)} Hz)"
    )
    lockstep(robot, args.cycles, "the budget's plan at 1 kHz")
    f_periodic = min(math.floor(fmax), math.floor(0.8 / per_cycle))
    if f_periodic < math.floor(fmax):
        print(f"  (the nodes answered {1 / per_cycle:.0f} cycles/s: the periodic run uses 80 % of that)")
    periodic(robot.replace(sample_times={"control": 1.0 / f_periodic}), args.seconds)
    frames = bus_load(robot.m, 1.0).frames_per_cycle
    print(
        f"limit: Python's cost per frame in one process, {1e6 * (per_cycle - step) / frames:.0f} us "
        f"((cycle - plant) / {frames} frames on one bus: python-can's virtual bus copies every frame,"
    )
    print("a notifier thread per bus and side, canopen's PDO callbacks), and one interpreter lock shared")
    print("by master, nodes and plant -- not the bus: a real 1 Mbit/s bus carries an 8-byte frame in 135 us.")
    print(f"numpy {np.__version__}, python-can {can.__version__}")


if __name__ == "__main__":
    main()
