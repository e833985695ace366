"""The real-time loop: its own process, absolute deadlines, a lock-light channel.

:class:`LoopProcess` starts :func:`_run` in a separate process (``spawn``): the cycle
read -> :class:`~controllers.stack.Stack` -> :class:`~server.supervisor.Supervisor` ->
write runs there at a fixed rate, never beside uvicorn, zenoh or viser threads, which
share one interpreter lock with whatever runs next to them.

Scheduling: the deadline of cycle ``k`` is ``t0 + k T``; the loop sleeps until
``spin_us`` before it, then spins on ``perf_counter_ns``.  Lateness (start minus deadline)
and compute time are measured every cycle; a cycle that ends after the next deadline is
an *overrun*, and deadlines already missed are skipped (counted, never run late in a
burst).  Compute time runs from the deadline to the end of the write (the latency from
measurement to command); after it come the publish, :meth:`drivers.base.Drive.prepare`
(a simulated drive integrates its plant over the next period there: on hardware that is
physics, not the loop's work), then, with time to spare, the supervisor's capacity
margin and a garbage collection.  Work that runs past the next deadline shows as that
cycle's lateness.

Channel to the service:

* **state** -- a shared-memory block (:class:`StateBlock`) the loop writes every cycle
  under a sequence lock (odd while writing); readers copy and retry on a torn read.
* **commands** -- a one-way pipe read without blocking once per cycle
  (:class:`CommandReader`), so a trajectory, gains or a mode takes effect at a cycle
  boundary, never half-applied.  The loop takes whatever bytes have arrived (at most
  256 KiB per cycle) and acts on a command only once all of it is there: a large
  message (a trajectory of a few thousand samples is ~0.2 MB, more than the pipe holds)
  never makes the loop wait for the sender, as ``Connection.recv`` must once the first
  bytes are there (the service writes the rest only as the loop drains the pipe).
* **e-stop** -- a flag in the shared block read every cycle (it reaches the drives in the
  next cycle, without waiting behind queued commands).
* **events** -- a one-way pipe back (lifecycle changes, violations, trajectory ends).

Lifecycle of the loop (ros2_control's): ``inactive`` (reading and publishing, drives
holding, nothing commanded) -> ``active`` (commands flow) -> ``fault`` (a ``stop``
violation: drives deactivated, holding, until ``reset_fault``) ; ``stopped`` at the end.
A ``hold`` violation keeps ``active`` and holds the present pose.

Real-time scheduling (``LoopConfig.realtime_priority``, ``cpus``): after the warm-up the
loop process asks Linux for ``SCHED_FIFO`` at that priority (as ros2_control's
``thread_priority``; it needs root or ``CAP_SYS_NICE``, else it stays ``SCHED_OTHER``
and says why in its ``scheduling`` event), optionally pins itself to ``cpus``, collects
and freezes the garbage collector's objects and then collects only the youngest
generation, in the slack after a cycle's work.  On this 2-core machine a fixed-priority
loop is what keeps REST, zenoh, the console and other processes from delaying its
wake-ups (see ``benchmarks/loop.py``).  Linux's real-time throttling (95 % of each
second by default) keeps a runaway loop from locking the machine.

The loop dies with its parent (``PR_SET_PDEATHSIG`` on Linux; a parent check every 100
cycles elsewhere): the drives are stopped and the recording closed on the way out.
"""

from __future__ import annotations

import ctypes
import enum
import gc
import math
import multiprocessing as mp
import os
import pickle
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from dataclasses import replace as _replace
from multiprocessing.connection import Connection
from multiprocessing.shared_memory import SharedMemory
from typing import Any

import numpy as np

from cdpr.config import RobotConfig
from cdpr.rotations import rpy_to_matrix
from cdpr.types import FloatArray

__all__ = [
    "Lifecycle",
    "LoopConfig",
    "StateBlock",
    "TimingRing",
    "LoopProcess",
    "CommandReader",
    "frame_command",
    "MODE_CODES",
    "realtime_scheduling",
]


class Lifecycle(enum.IntEnum):
    """Lifecycle of the loop; see the module docstring."""

    CONFIGURED = 0
    INACTIVE = 1
    ACTIVE = 2
    FAULT = 3
    STOPPED = 4


MODE_CODES = {"torque": 0, "position": 1}


@dataclass(frozen=True)
class LoopConfig:
    """What the loop process needs (picklable).

    ``robot`` the robot file as a dict; ``rate_hz`` the cycle rate in wall time (each
    cycle advances the controlled time by the robot's control period; a CANopen drive
    needs the two equal); ``drive`` ``"sim"``
    or ``"canopen"`` (:func:`drivers.factory.make_drive`); ``record`` a recording path or
    ``None``; ``spin_us`` the busy-wait before each deadline (``None``: 100 us under
    ``SCHED_FIFO``, whose wake-ups come within a few tens of us, 300 us without; a spin
    is CPU taken from everything else, see :func:`_run`); ``activate`` go ``active``
    at once (else start ``inactive``); ``gains`` a :class:`controllers.stack.StackGains`
    or ``None`` for the defaults; ``seed`` of the simulated plant; ``realtime_priority``
    the ``SCHED_FIFO`` priority (1..98; 0: normal scheduling) and ``cpus`` the CPUs the
    loop may run on (``None``: all), see :func:`realtime_scheduling`.
    """

    robot: dict[str, Any]
    rate_hz: float = 1000.0
    drive: Any = "sim"
    record: str | None = None
    spin_us: float | None = None
    activate: bool = False
    gains: Any = None
    seed: int = 0
    supervisor: Any = None
    extra: dict[str, Any] = field(default_factory=dict)
    realtime_priority: int = 0
    cpus: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if not 0 <= int(self.realtime_priority) <= 98:
            raise ValueError(f"realtime priority: must be 0 (off) or 1..98, got {self.realtime_priority}")
        if self.spin_us is not None and not (
            math.isfinite(self.spin_us) and 0 <= self.spin_us < 1e6 / self.rate_hz
        ):
            raise ValueError(f"spin_us: must be >= 0 and below the period, got {self.spin_us}")
        if self.cpus is not None:
            have = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
            bad = [c for c in self.cpus if c not in have]
            if not self.cpus or bad:
                raise ValueError(f"cpus: {list(self.cpus)} are not all available CPUs (available: {have})")


_HEADER = 8  # bytes of the little-endian length before each pickled command


def frame_command(msg: tuple[Any, ...]) -> bytes:
    """One command as it travels to the loop: its pickle's length (8 bytes, little
    endian) and the pickle."""
    body = pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)
    return len(body).to_bytes(_HEADER, "little") + body


class CommandReader:
    """The loop's end of the command pipe: never blocks, returns whole commands only.

    ``poll()`` reads what has arrived (non-blocking ``os.read``, at most ``max_bytes`` per
    call so a burst cannot take a cycle) and returns the commands that are complete;
    the rest of a partial one waits for the next call.  Raises :class:`EOFError` once
    the service has closed its end (it is gone) and every whole command it sent before
    was returned.
    """

    def __init__(self, fd: int, max_bytes: int = 256 * 1024) -> None:
        self.fd = fd
        self.max_bytes = int(max_bytes)
        self._buf = bytearray()
        self._eof = False
        os.set_blocking(fd, False)

    def poll(self) -> list[tuple[Any, ...]]:
        """Commands complete since the last call, oldest first."""
        got = 0
        while got < self.max_bytes and not self._eof:
            try:
                chunk = os.read(self.fd, min(65536, self.max_bytes - got))
            except BlockingIOError:
                break
            if not chunk:
                self._eof = True
                break
            self._buf += chunk
            got += len(chunk)
        out = []
        buf = self._buf
        while len(buf) >= _HEADER:
            n = int.from_bytes(buf[:_HEADER], "little")
            if len(buf) < _HEADER + n:
                break
            out.append(pickle.loads(memoryview(buf)[_HEADER : _HEADER + n]))
            del buf[: _HEADER + n]
        if not out and self._eof:
            raise EOFError("the service closed the command pipe")
        return out

    @property
    def pending_bytes(self) -> int:
        """Bytes of a command that has not fully arrived yet."""
        return len(self._buf)


def realtime_scheduling(priority: int, cpus: tuple[int, ...] | None = None) -> dict[str, Any]:
    """Put the calling process on ``SCHED_FIFO`` at ``priority`` and pin it to ``cpus``.

    Returns what it got: ``policy`` (``"SCHED_FIFO"`` or ``"SCHED_OTHER"``), ``priority``,
    ``cpus`` and a ``reason`` when a request was refused (no privilege, not Linux).  It
    never raises: a loop without real-time priority still runs, only later.
    """
    got: dict[str, Any] = {"policy": "SCHED_OTHER", "priority": 0, "reason": ""}
    reasons = []
    if cpus is not None:
        try:
            os.sched_setaffinity(0, cpus)
        except (AttributeError, OSError) as exc:
            reasons.append(f"affinity {list(cpus)} refused ({exc})")
    if priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
            got.update(policy="SCHED_FIFO", priority=priority)
        except (AttributeError, OSError) as exc:
            reasons.append(f"SCHED_FIFO {priority} refused ({exc}): needs root or CAP_SYS_NICE")
    got["cpus"] = sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else []
    got["reason"] = "; ".join(reasons)
    return got


class StateBlock:
    """The loop's state in shared memory, written under a sequence lock.

    Layout (float64): ``seq``, ``estop``, ``t``, ``lifecycle``, ``mode``, ``status``,
    ``violation`` (code of the last violation check, -1 none), ``overruns``,
    ``missed``, ``lateness_us``, ``compute_us``, ``cycles``, ``traj_slot``, ``progress``,
    ``margin``, then ``pose`` (6), ``rate`` (6), ``reference`` (6), ``lambda1`` (6),
    ``true_pose`` (6; NaN unless simulated), ``tensions`` (m), ``lengths`` (m),
    ``torques`` (m).
    """

    SCALARS = (
        "seq", "estop", "t", "lifecycle", "mode", "status", "violation", "overruns", "missed",
        "lateness_us", "compute_us", "cycles", "traj_slot", "progress", "margin",
    )  # fmt: skip
    SIX = ("pose", "rate", "reference", "lambda1", "true_pose")
    AXES = ("tensions", "lengths", "torques")

    def __init__(self, m: int, name: str | None = None) -> None:
        self.m = m
        self.slices: dict[str, slice | int] = {}
        k = 0
        for s in self.SCALARS:
            self.slices[s] = k
            k += 1
        for s in self.SIX:
            self.slices[s] = slice(k, k + 6)
            k += 6
        for s in self.AXES:
            self.slices[s] = slice(k, k + m)
            k += m
        self.size = k
        create = name is None
        self.shm = SharedMemory(name=name, create=create, size=8 * k)
        self.array = np.ndarray((k,), dtype=np.float64, buffer=self.shm.buf)
        if create:
            self.array[:] = np.nan
            self.array[0] = 0.0
            self.array[1] = 0.0

    @property
    def name(self) -> str:
        """Name of the shared-memory segment (to attach from another process)."""
        return self.shm.name

    def begin(self) -> None:
        """Writer: mark the block as being written (odd sequence)."""
        self.array[0] += 1.0

    def end(self) -> None:
        """Writer: mark the block as consistent (even sequence)."""
        self.array[0] += 1.0

    def snapshot(self, retries: int = 100) -> dict[str, Any] | None:
        """Reader: a consistent copy as a dict, or ``None`` if the writer kept it busy."""
        a = self.array
        for _ in range(retries):
            s1 = a[0]
            if s1 % 2:
                time.sleep(0)
                continue
            copy = a.copy()
            if a[0] == s1:
                return {
                    k: (float(copy[v]) if isinstance(v, int) else copy[v].copy())
                    for k, v in self.slices.items()
                }
        return None

    def set_estop(self) -> None:
        """Request the e-stop (read by the loop every cycle)."""
        self.array[1] = 1.0

    def clear_estop(self) -> None:
        """Withdraw the e-stop request (the loop stays in fault until reset)."""
        self.array[1] = 0.0

    def close(self, unlink: bool = False) -> None:
        """Detach (and remove the segment when ``unlink``)."""
        del self.array
        self.shm.close()
        if unlink:
            try:
                self.shm.unlink()
            except FileNotFoundError:
                pass


class TimingRing:
    """Per-cycle timing in shared memory: the last ``capacity`` cycles' lateness and
    compute time (us), written by the loop, read by benchmarks and diagnostics.

    Layout (float64): ``[count, (lateness_us, compute_us) * capacity]``; entry ``k`` of
    cycle ``k`` sits at ``k % capacity``.  A reader that comes back within ``capacity``
    cycles loses nothing (32768 cycles = 33 s at 1 kHz).
    """

    def __init__(self, capacity: int = 32768, name: str | None = None) -> None:
        self.capacity = capacity
        create = name is None
        self.shm = SharedMemory(name=name, create=create, size=8 * (1 + 2 * capacity))
        self.array = np.ndarray((1 + 2 * capacity,), dtype=np.float64, buffer=self.shm.buf)
        if create:
            self.array[0] = 0.0
        self._data = self.array[1:].reshape(capacity, 2)

    @property
    def name(self) -> str:
        """Name of the shared-memory segment."""
        return self.shm.name

    def put(self, lateness_us: float, compute_us: float) -> None:
        """Writer: append one cycle."""
        n = int(self.array[0])
        self._data[n % self.capacity] = (lateness_us, compute_us)
        self.array[0] = n + 1

    def read(self, since: int) -> tuple[np.ndarray, int]:
        """Reader: the entries of cycles ``since .. count-1`` (at most ``capacity``), (k, 2),
        and the new ``count``."""
        n = int(self.array[0])
        start = max(since, n - self.capacity + 1)
        idx = np.arange(start, n) % self.capacity
        return self._data[idx].copy(), n

    def close(self, unlink: bool = False) -> None:
        """Detach (and remove the segment when ``unlink``)."""
        del self._data
        del self.array
        self.shm.close()
        if unlink:
            try:
                self.shm.unlink()
            except FileNotFoundError:
                pass


STATUS_CODES = {"ok": 0, "fk_not_converged": 1, "tension_infeasible": 2}
_CHECKS = (
    "estop",
    "drive",
    "nonfinite",
    "estimator",
    "tension",
    "workspace",
    "velocity",
    "tracking",
    "overrun",
)
VIOLATION_CODES = {n: k for k, n in enumerate(_CHECKS)}


def _die_with_parent() -> None:
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL("libc.so.6", use_errno=True)
            libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
        except OSError:
            pass


class StopFlag:
    """A stop request that a signal handler may set.

    Not a ``threading.Event``: its ``set`` takes a lock, and a second SIGTERM arriving
    while the handler of the first held it (the service's ``terminate`` and the parent's
    death signal) deadlocked the loop process for good -- found orphaned after a test
    run, its drives never stopped.  A plain attribute write cannot block.
    """

    __slots__ = ("_set",)

    def __init__(self) -> None:
        self._set = False

    def set(self) -> None:
        """Request the stop (idempotent, never blocks)."""
        self._set = True

    def is_set(self) -> bool:
        """Whether the stop was requested."""
        return self._set


def _run(cfg: LoopConfig, shm_name: str, cmd: Connection, events: Connection, ring_name: str) -> None:
    """Body of the loop process (see the module docstring)."""
    _die_with_parent()
    stop_requested = StopFlag()
    commands = CommandReader(cmd.fileno())
    signal.signal(signal.SIGTERM, lambda *_: stop_requested.set())
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the service decides when to stop

    from cdpr.config import robot_from_dict
    from controllers.stack import Stack, StackGains, TrajectoryPoint
    from drivers.factory import make_drive, simulated_plant
    from server.supervisor import Action, Supervisor

    robot: RobotConfig = robot_from_dict(cfg.robot, "loop config")
    m = robot.m
    block = StateBlock(m, shm_name)
    ring = TimingRing(name=ring_name)
    # controlled time advances one control period per cycle; the rate only paces the
    # cycles in wall time (equal for real drives; a simulated robot may run slower)
    dt = float(robot.sample_times.control)

    def emit(kind: str, **info: Any) -> None:
        try:
            events.send({"kind": kind, "t": float(k * dt), **info})
        except (BrokenPipeError, OSError):
            stop_requested.set()

    k = 0
    gains = cfg.gains or StackGains()
    stack = Stack(robot, gains)
    try:
        drive = make_drive(robot, cfg.drive, seed=cfg.seed)
    except Exception as exc:  # noqa: BLE001 - reported to the service, which shows it
        emit("error", reason=f"drive: {exc}")
        return
    plant = None
    try:
        plant = simulated_plant(drive)
    except Exception:  # noqa: BLE001 - real hardware: no simulated truth
        plant = None
    supervisor = Supervisor(robot, cfg.supervisor)
    recorder = None
    if cfg.record:
        from cdpr.recording import RecordingWriter, mode_codes

        recorder = RecordingWriter(
            cfg.record, m, cfg.robot, cfg.rate_hz, channels=("pose", "ref", "tension_cmd", "status"),
            control_mode=gains.output.value, notes="cdpr serve",
        )  # fmt: skip
        names = ("t", "mode_0", "setpoint_0", "feedforward_0", "length_0", "velocity_0", "torque_0",
                 "pose_0", "ref_0", "tension_cmd_0", "status")  # fmt: skip
        ci = {name: recorder.column_index(name) for name in names}
        row = np.zeros(len(recorder.columns))

    lifecycle = Lifecycle.CONFIGURED
    drive.start()
    meas = drive.read()
    res = stack.fk.solve(meas.lengths)  # cold start from the box guess (2.16)
    pose0 = (
        res.pose
        if res.converged
        else np.r_[(np.asarray(robot.workspace.min) + robot.workspace.max) / 2, 0, 0, 0]
    )
    # warm-up before the first deadline: the compiled kernels' first calls, the caches and
    # the allocator settle here, not as overruns of the first real-time cycles
    for _ in range(300):
        w = stack.update(meas, TrajectoryPoint(pose0))
        supervisor.check(w.command, w.tensions, w.status, w.pose, w.z2, pose0, True, False, False)
    # and the first trajectory's: its module is imported by the first command that holds
    # one (18 ms in a cycle, measured), and its first samples are slower
    from server.trajectories import Trajectory

    warm = pickle.loads(pickle.dumps(Trajectory.hold(pose0, None, 0.1, validate=False)))
    for tt in np.linspace(0.0, 0.2, 50):
        warm.sample(float(tt))
    supervisor.reset()
    stack.reset(pose0)
    hold_pose = pose0.copy()
    traj: Any = None
    traj_t0 = 0.0
    traj_slot = -1.0
    trajs: dict[int, Any] = {}
    # service-level faults for tests on the simulated robot: (kind, first cycle, last cycle, magnitude)
    loop_faults: list[tuple[str, int, int, float]] = []
    stale = 0
    lifecycle = Lifecycle.INACTIVE
    emit("lifecycle", state="inactive", reason="loop started, drives holding")
    if cfg.activate:
        drive.activate()
        lifecycle = Lifecycle.ACTIVE
        emit("lifecycle", state="active", reason="activated at start")

    sched = realtime_scheduling(int(cfg.realtime_priority), cfg.cpus)
    # The spin before each deadline buys wake-up precision with CPU time.  Under SCHED_FIFO
    # the wake-up itself is precise (on the 2-vCPU VM: lateness p99 0.4 us with a 60 us
    # spin, 31 us with 20 us), and a longer spin only takes CPU from the rest: with the
    # console, a browser and clients the machine ran at 196 % of its 200 % and its host
    # then stopped the whole VM for 100 ms at a time (benchmarks/loop.py).
    fifo = sched["policy"] == "SCHED_FIFO"
    spin_us = cfg.spin_us if cfg.spin_us is not None else (100.0 if fifo else 300.0)
    sched["spin_us"] = spin_us
    emit("scheduling", **{**sched, "reason": sched["reason"] or f"{sched['policy']} on CPUs {sched['cpus']}"})
    # the warm-up's garbage is collected now and the survivors frozen out of later
    # collections; from here only the youngest generation is collected, in a cycle's slack
    gc.collect()
    gc.freeze()
    gc.disable()
    period = int(round(1e9 / cfg.rate_hz))
    spin = int(spin_us * 1e3)
    gc_slack = spin + 200_000  # ns left before the next deadline's spin
    margin_slack = spin + 300_000  # the capacity margin: 60-140 us, measured here
    supervisor.defer_margin = True  # computed after the write, in the slack (see its module)
    overruns = missed = 0
    t_start = time.perf_counter_ns()
    deadline = t_start + period
    last_parent_check = 0
    held_reason = ""
    last_overrun = False
    hold_ref: Any = None
    a = block.array
    sl = block.slices
    out = None

    def go_fault(reason: str, check: str) -> None:
        nonlocal lifecycle, traj
        traj = None
        if lifecycle == Lifecycle.ACTIVE:
            drive.deactivate()
        lifecycle = Lifecycle.FAULT
        emit("fault", check=check, reason=reason, action="stop")

    def handle(msg: tuple[Any, ...], t: float) -> None:
        """One command from the service, at a cycle boundary."""
        nonlocal traj, traj_t0, traj_slot, hold_pose, lifecycle
        op = msg[0]
        if op == "shutdown":
            stop_requested.set()
        elif op == "trajectory":
            trajs[int(msg[1])] = msg[2]
        elif op == "start":
            slot = int(msg[1])
            if lifecycle != Lifecycle.ACTIVE:
                emit(
                    "rejected",
                    reason=f"cannot start trajectory {slot}: the loop is {lifecycle.name.lower()}",
                )
            elif slot not in trajs:
                emit("rejected", reason=f"no trajectory in slot {slot}")
            else:
                traj, traj_t0, traj_slot = trajs[slot], t, float(slot)
                emit("trajectory", state="started", slot=slot)
        elif op == "stop":
            if traj is not None:
                p_now = out.pose if out is not None else hold_pose
                hold_pose = np.asarray(p_now, dtype=float).copy()
                traj = None
                emit("trajectory", state="stopped", slot=int(traj_slot), reason="stop requested")
        elif op == "gains":
            try:
                stack.set_gains(msg[1])
            except ValueError as exc:  # the API checks first; never let a gain stop the loop
                emit("rejected", reason=str(exc))
            else:
                emit("gains", reason="gains changed at the next cycle")
        elif op == "output":
            stack.set_gains(msg[1])
            emit("mode", output=msg[1].output.value)
        elif op == "inject":
            spec = dict(msg[1])
            kind = str(spec["kind"])
            delay, duration = float(spec.get("delay", 0.0)), spec.get("duration")
            if plant is None:
                emit("rejected", reason="fault injection needs the simulated robot")
            elif kind in ("estimator_nan", "overrun"):
                first = k + 1 + int(round(delay / dt))
                last = first + max(1, int(round(float(duration or dt) / dt))) - 1
                loop_faults.append((kind, first, last, float(spec.get("magnitude", 0.0))))
                emit("inject", fault=kind, reason=f"{kind} from cycle {first} to {last}")
            else:
                from drivers.simulated import Fault, SimulatedDrive

                if not isinstance(drive, SimulatedDrive):
                    emit("rejected", reason=f"drive fault {kind!r} needs the simulated drive (--drive sim)")
                else:
                    f = Fault(kind, spec.get("axis"), start=drive.t + delay,  # type: ignore[arg-type]
                              duration=None if duration is None else float(duration),
                              magnitude=float(spec.get("magnitude", 0.0)))  # fmt: skip
                    drive.inject(f)
                    emit("inject", fault=kind, reason=f.describe())
        elif op == "lifecycle":
            want = msg[1]
            if want == "active" and lifecycle == Lifecycle.INACTIVE:
                stack.reset(hold_pose if out is None else out.pose)
                hold_pose = np.asarray(stack.fk.last if stack.fk.last is not None else hold_pose).copy()
                drive.activate()
                lifecycle = Lifecycle.ACTIVE
                emit("lifecycle", state="active", reason="activated")
            elif want == "inactive" and lifecycle == Lifecycle.ACTIVE:
                traj = None
                drive.deactivate()
                lifecycle = Lifecycle.INACTIVE
                emit("lifecycle", state="inactive", reason="deactivated")
            elif want == "reset" and lifecycle == Lifecycle.FAULT:
                if a[1] != 0.0:
                    emit("rejected", reason="e-stop still requested: clear it first")
                else:
                    from drivers.base import Lifecycle as DriveLifecycle

                    if drive.state is DriveLifecycle.FAULT and hasattr(drive, "reset_fault"):
                        drive.reset_fault()
                    supervisor.reset()
                    lifecycle = Lifecycle.INACTIVE
                    emit("lifecycle", state="inactive", reason="fault reset")

    try:
        while not stop_requested.is_set():
            now = time.perf_counter_ns()
            if deadline - now > spin:
                time.sleep((deadline - now - spin) / 1e9)
            while time.perf_counter_ns() < deadline:
                pass
            t0 = time.perf_counter_ns()
            lateness = t0 - deadline
            k += 1
            t = k * dt
            # --- commands, at the cycle boundary -------------------------------------
            try:
                msgs = commands.poll()
            except (EOFError, OSError):
                stop_requested.set()
                msgs = []
            for msg in msgs:
                try:
                    handle(msg, t)
                except Exception as exc:  # noqa: BLE001 - a bad command must not end the loop
                    emit("rejected", reason=f"command {msg[0]!r} failed: {exc}")

            # --- one cycle -----------------------------------------------------------
            meas = drive.read()
            if traj is not None:
                tt = t - traj_t0
                ref = traj.sample(tt)
                progress = min(1.0, tt / traj.duration) if traj.duration > 0 else 1.0
                if tt > traj.duration:
                    hold_pose = np.asarray(traj.end_pose, dtype=float).copy()
                    traj = None
                    emit("trajectory", state="finished", slot=int(traj_slot))
            else:
                if hold_ref is None or hold_ref.pose is not hold_pose:
                    # built (and validated) once per hold pose, not every cycle (38 us)
                    hold_pose = np.asarray(hold_pose, dtype=float)
                    hold_ref = TrajectoryPoint(hold_pose)  # keeps the array: pose is hold_pose
                ref = hold_ref
                progress = 0.0
            out = stack.update(meas, ref)
            overrun_extra = 0.0
            for kind, first, last, mag in loop_faults:
                if first <= k <= last:
                    if kind == "estimator_nan":
                        out = _replace(out, pose=np.full(6, np.nan), z2=np.full(6, np.nan))
                    else:
                        overrun_extra = max(overrun_extra, mag if mag > 0 else 1.5)  # periods
            if loop_faults and k > max(f[2] for f in loop_faults):
                loop_faults.clear()
            health = drive.health()
            stale = 0 if True in meas.fresh.tolist() else stale + 1
            drive_reason = "; ".join(health.events[-2:])
            if stale >= 3:
                drive_reason = f"no fresh measurement for {stale} cycles"
            drive_ok = (health.ok and stale < 3) or lifecycle != Lifecycle.ACTIVE
            estop = a[1] != 0.0
            violation = None
            if lifecycle == Lifecycle.ACTIVE or estop:
                violation = supervisor.check(
                    out.command, out.tensions, out.status, out.pose, out.z2, ref.pose, drive_ok,
                    last_overrun, estop and lifecycle != Lifecycle.FAULT, drive_reason,
                    out.residual if math.isfinite(out.residual) else 0.0,
                )  # fmt: skip
            if violation is not None and violation.action is Action.HOLD and lifecycle == Lifecycle.ACTIVE:
                hold_pose = np.asarray(
                    out.pose if np.all(np.isfinite(out.pose)) else hold_pose, dtype=float
                ).copy()
                if violation.reason != held_reason or traj is not None:
                    emit("violation", check=violation.check, reason=violation.reason, action="hold")
                held_reason = violation.reason
                traj = None
                out = stack.update(meas, TrajectoryPoint(hold_pose))  # the hold command, checked again
                again = supervisor.check(
                    out.command, out.tensions, out.status, out.pose, out.z2, hold_pose, drive_ok, False, False
                )
                if again is not None and again.action is Action.STOP:
                    go_fault(again.reason, again.check)
            elif violation is not None and violation.action is Action.STOP:
                if lifecycle != Lifecycle.FAULT:
                    go_fault(violation.reason, violation.check)
            else:
                held_reason = ""
            if lifecycle == Lifecycle.ACTIVE:
                drive.write(out.command)
            # --- publish -------------------------------------------------------------
            if overrun_extra > 0:  # injected: the cycle takes longer than its period
                t_busy = time.perf_counter_ns() + int(overrun_extra * period)
                while time.perf_counter_ns() < t_busy:
                    pass
            compute = time.perf_counter_ns() - t0
            ring.put(lateness / 1e3, compute / 1e3)
            block.begin()
            a[2] = t
            a[3] = float(lifecycle)
            a[4] = float(MODE_CODES[stack.gains.output.value])
            a[5] = float(STATUS_CODES.get(out.status, 9))
            a[6] = float(VIOLATION_CODES[violation.check]) if violation is not None else -1.0
            a[7], a[8] = overruns, missed
            a[9], a[10], a[11] = lateness / 1e3, compute / 1e3, k
            a[12], a[13] = (traj_slot if traj is not None else -1.0), progress
            a[14] = supervisor.last_margin
            a[sl["pose"]] = out.pose
            a[sl["rate"]] = out.z2
            a[sl["reference"]] = ref.pose
            a[sl["lambda1"]] = out.lambda1
            if plant is not None and k % 10 == 0:  # the plant's full state costs ~100 us
                a[sl["true_pose"]] = plant.state.pose
            a[sl["tensions"]] = out.tensions
            a[sl["lengths"]] = meas.lengths
            a[sl["torques"]] = meas.torques
            block.end()
            if recorder is not None:
                cmd_ = out.command
                row[ci["t"]] = t
                row[ci["mode_0"] : ci["mode_0"] + m] = mode_codes(cmd_.modes)
                row[ci["setpoint_0"] : ci["setpoint_0"] + m] = cmd_.setpoints
                row[ci["feedforward_0"] : ci["feedforward_0"] + m] = (
                    0.0 if cmd_.feedforward is None else cmd_.feedforward
                )
                row[ci["length_0"] : ci["length_0"] + m] = meas.lengths
                row[ci["velocity_0"] : ci["velocity_0"] + m] = meas.velocities
                row[ci["torque_0"] : ci["torque_0"] + m] = meas.torques
                row[ci["pose_0"] : ci["pose_0"] + 6] = out.pose
                row[ci["ref_0"] : ci["ref_0"] + 6] = ref.pose
                row[ci["tension_cmd_0"] : ci["tension_cmd_0"] + m] = out.tensions
                row[ci["status"]] = STATUS_CODES.get(out.status, 9)
                recorder.append(row)
            # --- schedule ------------------------------------------------------------
            end = time.perf_counter_ns()
            deadline += period
            last_overrun = end > deadline
            if last_overrun:
                overruns += 1
                behind = (end - deadline) // period
                if behind > 0:
                    missed += int(behind)
                    deadline += int(behind) * period
            # the next period's simulation, off the path from measurement to command (a
            # simulated drive: its plant, which on hardware is physics; a real drive: nothing)
            drive.prepare()
            if not last_overrun:
                end = time.perf_counter_ns()
                if supervisor.margin_due() and deadline - end > margin_slack:
                    supervisor.update_margin()  # acted on by the next cycle's check
                    end = time.perf_counter_ns()
                if k % 50 == 0 and deadline - end > gc_slack:
                    # only in a cycle with time to spare; the frozen objects are never
                    # scanned, so even the oldest generation holds only what the loop made since
                    gc.collect(2 if k % 5000 == 0 else 1 if k % 500 == 0 else 0)
            if k - last_parent_check >= 100:
                last_parent_check = k
                parent = mp.parent_process()
                if parent is not None and not parent.is_alive():
                    break
    finally:
        # stopping now: a SIGTERM has nothing more to ask.  Ignored rather than handled,
        # because the interpreter's exit puts a Python-handled signal back to its default
        # action, and one still arriving then (a burst, with this process at real-time
        # priority running ahead of the sender) would end it by SIGTERM (exit code -15)
        # instead of its normal way out; an ignored signal stays ignored through the exit.
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        try:
            drive.stop()
        finally:
            if recorder is not None:
                recorder.close()
            block.begin()
            a[3] = float(Lifecycle.STOPPED)
            block.end()
            emit("lifecycle", state="stopped", reason="loop ended")
            block.close()
            ring.close()


class LoopProcess:
    """Start, command and stop the loop process (the service side of the channel)."""

    def __init__(self, cfg: LoopConfig) -> None:
        from cdpr.config import robot_from_dict

        self.cfg = cfg
        self.robot = robot_from_dict(cfg.robot, "loop config")
        self.block = StateBlock(self.robot.m)
        self.ring = TimingRing()
        ctx = mp.get_context("spawn")
        self._cmd_r, self._cmd_w = ctx.Pipe(duplex=False)
        self._ev_r, self._ev_w = ctx.Pipe(duplex=False)
        self._lock = threading.Lock()
        self._pending_events: list[dict[str, Any]] = []
        self.process = ctx.Process(
            target=_run,
            args=(cfg, self.block.name, self._cmd_r, self._ev_w, self.ring.name),
            name="cdpr-loop",
            daemon=True,
        )

    def start(
        self, timeout: float = 600.0, progress: Callable[[float], None] | None = None, every: float = 15.0
    ) -> None:
        """Start the process and wait until it publishes its first cycle.

        The first start on a machine compiles the numba kernels (cached afterwards): about
        a minute on two cores, several on a slow machine, so the wait is long and
        ``progress(elapsed_s)`` is called every ``every`` s of it.  ``RuntimeError`` when
        the process ends or reports an error first, or after ``timeout`` s.
        """
        self.process.start()
        t0 = time.monotonic()
        t_end = t0 + timeout
        t_next = t0 + every
        while time.monotonic() < t_end:
            if progress is not None and time.monotonic() >= t_next:
                progress(time.monotonic() - t0)
                t_next += every
            s = self.block.snapshot()
            if s is not None and math.isfinite(s["cycles"]) and s["cycles"] >= 1:
                return
            if not self.process.is_alive():
                break
            if self._ev_r.poll(0.05):
                ev = self._ev_r.recv()
                self._pending_events.append(ev)
                if ev.get("kind") == "error":
                    raise RuntimeError(f"the loop could not start: {ev.get('reason')}")
        code = self.process.exitcode
        if code is None:  # still starting: ended here, not left behind
            self.process.kill()
            self.process.join(5.0)
        raise RuntimeError(f"the loop process did not start within {timeout} s (exit code {code})")

    def send(self, *msg: Any) -> None:
        """Queue a command for the next cycle boundary."""
        data = memoryview(frame_command(msg))
        fd = self._cmd_w.fileno()
        with self._lock:
            while data:  # a blocking pipe: each write takes what fits, the loop drains it
                data = data[os.write(fd, data) :]

    def estop(self) -> None:
        """Set the e-stop flag (seen by the loop in its next cycle)."""
        self.block.set_estop()

    def events(self, timeout: float = 0.0) -> list[dict[str, Any]]:
        """Events that arrived (waits up to ``timeout`` s for the first)."""
        out, self._pending_events = list(self._pending_events), []
        if self._ev_r.poll(timeout):
            while self._ev_r.poll():
                try:
                    out.append(self._ev_r.recv())
                except (EOFError, OSError):
                    break
        return out

    def snapshot(self) -> dict[str, Any] | None:
        """The latest consistent state (see :class:`StateBlock`)."""
        return self.block.snapshot()

    def stop(self, timeout: float = 10.0) -> None:
        """Ask the loop to end (drives stopped, recording closed) and wait for it."""
        if self.process.is_alive():
            try:
                self.send("shutdown")
            except (BrokenPipeError, OSError):
                pass
            self.process.join(timeout)
            if self.process.is_alive():
                self.process.terminate()
                self.process.join(timeout)
        self.block.close(unlink=True)
        self.ring.close(unlink=True)


def pose_error(reference: FloatArray, pose: FloatArray) -> tuple[float, float]:
    """Position (m) and orientation (rad) distance between two poses."""
    dp = float(np.linalg.norm(np.asarray(reference[:3]) - np.asarray(pose[:3])))
    R = rpy_to_matrix(np.asarray(reference[3:])).T @ rpy_to_matrix(np.asarray(pose[3:]))
    ang = float(np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)))
    return dp, ang
