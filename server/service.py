"""The service: owns the loop process, the zenoh bus, the event log and the token.

:class:`Service` is what the REST API (:mod:`server.api`) and ``cdpr serve`` talk to.  It
runs in the asyncio process; the real-time loop runs in its own process
(:class:`server.loop.LoopProcess`).  Two threads here move data between them: the
*event pump* (loop events -> event log -> zenoh ``event``) and the *state publisher*
(shared-memory snapshot -> :mod:`cdpr.telemetry` message -> zenoh ``state`` at the
decimated rate, and the websocket subscribers).

The bearer token of the mutating REST endpoints is generated at the first start
(:func:`load_or_create_token`), stored with owner-only permissions (0600) and printed
once by ``cdpr serve``.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from cdpr.config import RobotConfig
from cdpr.telemetry import StateMessage, encode
from controllers.friction import FrictionCompensationGains
from controllers.stack import OutputMode, StackGains
from server.bus import Bus, BusConfig
from server.loop import MODE_CODES, Lifecycle, LoopConfig, LoopProcess, pose_error
from server.supervisor import SupervisorLimits

__all__ = ["ServiceConfig", "Service", "load_or_create_token", "ServiceError"]

_MODES = {v: k for k, v in MODE_CODES.items()}
_STATUS = {0: "ok", 1: "fk_not_converged", 2: "tension_infeasible"}


class ServiceError(RuntimeError):
    """A request the service cannot carry out now (``status`` is the HTTP status to use)."""

    def __init__(self, message: str, status: int = 409) -> None:
        super().__init__(message)
        self.status = status


def load_or_create_token(path: Path) -> tuple[str, bool]:
    """The token stored at ``path``, or a new one written there with mode 0600;
    returns ``(token, created)``."""
    if path.exists():
        mode = path.stat().st_mode & 0o777
        if mode & 0o077:
            raise PermissionError(f"{path} is readable by others (mode {oct(mode)}); chmod 600 it")
        tok = path.read_text().strip()
        if len(tok) >= 32:
            return tok, False
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    tok = secrets.token_urlsafe(32)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(tok + "\n")
    return tok, True


@dataclass(frozen=True)
class ServiceConfig:
    """Settings of :class:`Service` (``cdpr serve`` flags).

    ``rate_hz`` loop rate; ``drive`` ``sim``/``canopen`` or a DriveSpec; ``state_hz``
    zenoh/websocket state rate (<= ``rate_hz``); ``record_dir`` where runs are recorded
    (``None``: no recording); ``activate`` go active at start (default: with the
    simulated drive only); ``bus`` zenoh settings or ``None`` for no zenoh; ``supervisor``
    the supervisor's thresholds (default :class:`~server.supervisor.SupervisorLimits`);
    ``realtime_priority`` and ``cpus`` the loop process's ``SCHED_FIFO`` priority (0: off)
    and CPU set (:func:`server.loop.realtime_scheduling`).
    """

    rate_hz: float = 1000.0
    drive: Any = "sim"
    state_hz: float = 100.0
    record_dir: str | None = None
    activate: bool | None = None
    bus: BusConfig | None = BusConfig()
    seed: int = 0
    spin_us: float | None = None
    supervisor: SupervisorLimits | None = None
    realtime_priority: int = 0
    cpus: tuple[int, ...] | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and 1.0 <= self.rate_hz <= 10000.0):
            raise ValueError(f"rate: must be in [1, 10000] Hz, got {self.rate_hz}")
        if not (math.isfinite(self.state_hz) and 0 < self.state_hz <= self.rate_hz):
            raise ValueError(f"state rate: must be in (0, {self.rate_hz}] Hz, got {self.state_hz}")


class Service:
    """The running service; see the module docstring."""

    def __init__(self, robot: RobotConfig, config: ServiceConfig | None = None) -> None:
        self.robot = robot
        self.config = cfg = config or ServiceConfig()
        self.gains = StackGains()
        self.events: deque[dict[str, Any]] = deque(maxlen=10_000)
        self._event_seq = 0
        self._lock = threading.Lock()
        self.trajectories: dict[int, dict[str, Any]] = {}
        self._traj_objects: dict[int, Any] = {}
        self._next_id = 1
        self.recording: Path | None = None
        if cfg.record_dir is not None:
            d = Path(cfg.record_dir)
            d.mkdir(parents=True, exist_ok=True)
            stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
            self.recording = d / f"{robot.name}-{stamp}.cdpr"
        kind = cfg.drive if isinstance(cfg.drive, str) else getattr(cfg.drive, "kind", None)
        if kind == "canopen" and abs(cfg.rate_hz * robot.sample_times.control - 1.0) > 1e-9:
            raise ValueError(
                "rate: a CANopen drive runs at the robot's control rate "
                f"{1 / robot.sample_times.control:g} Hz, "
                f"not {cfg.rate_hz:g} Hz (change sample_times.control in the robot file)"
            )
        activate = cfg.activate if cfg.activate is not None else (kind in (None, "sim"))
        self.loop = LoopProcess(
            LoopConfig(
                robot=robot.model_dump(mode="json"), rate_hz=cfg.rate_hz, drive=cfg.drive,
                record=None if self.recording is None else str(self.recording), spin_us=cfg.spin_us,
                activate=activate, gains=self.gains, seed=cfg.seed, supervisor=cfg.supervisor,
                realtime_priority=cfg.realtime_priority, cpus=cfg.cpus,
            )
        )  # fmt: skip
        self.bus: Bus | None = None
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._ws_listeners: list[Any] = []
        self._seq = 0
        self.latest: StateMessage | None = None

    # -- life -----------------------------------------------------------------------------
    def start(self, progress: Callable[[float], None] | None = None) -> None:
        """Start the loop process, the zenoh bus and the two pump threads.

        ``progress(elapsed_s)`` is called every 15 s while the loop process starts (its
        first start on a machine compiles the numba kernels), see :meth:`server.loop.LoopProcess.start`.
        """
        self.loop.start(progress=progress)
        if self.config.bus is not None:
            self.bus = Bus(
                self.robot.name, self.config.bus,
                config_json=lambda: self.robot.model_dump_json(),
                gains_json=lambda: _json(gains_to_dict(self.gains)),
                on_estop=self.estop,
            )  # fmt: skip
        for target, name in ((self._pump_events, "cdpr-events"), (self._pump_state, "cdpr-state")):
            th = threading.Thread(target=target, name=name, daemon=True)
            th.start()
            self._threads.append(th)

    def close(self) -> None:
        """Stop everything: loop (drives stopped, recording closed), threads, bus."""
        self._stop.set()
        self.loop.stop()
        for th in self._threads:
            th.join(2.0)
        self._drain_events()
        if self.bus is not None:
            self.bus.close()
            self.bus = None

    # -- pumps ----------------------------------------------------------------------------
    def _record_event(self, ev: dict[str, Any]) -> None:
        with self._lock:
            self._event_seq += 1
            ev = {"seq": self._event_seq, "wall": time.time(), **ev}
            self.events.append(ev)
        if self.bus is not None:
            try:
                self.bus.publish_event(ev)
            except Exception:  # noqa: BLE001 - a bus problem must not stop the service
                pass

    def _drain_events(self) -> None:
        for ev in self.loop.events(0.0):
            self._record_event(ev)

    def _pump_events(self) -> None:
        while not self._stop.is_set():
            try:
                evs = self.loop.events(0.1)
            except (EOFError, OSError):
                return
            for ev in evs:
                self._record_event(ev)

    def _pump_state(self) -> None:
        period = 1.0 / self.config.state_hz
        nxt = time.monotonic()
        while not self._stop.is_set():
            nxt += period
            msg = self.state()
            if msg is not None and self.bus is not None:
                try:
                    self.bus.publish_state(encode(msg))
                except Exception:  # noqa: BLE001
                    pass
            delay = nxt - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            else:
                nxt = time.monotonic()

    # -- state ----------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any] | None:
        """The loop's raw state block (see :class:`server.loop.StateBlock`)."""
        return self.loop.snapshot()

    def state(self) -> StateMessage | None:
        """The latest state as a :class:`cdpr.telemetry.StateMessage`."""
        s = self.loop.snapshot()
        if s is None or not math.isfinite(s["cycles"]):
            return self.latest
        self._seq += 1
        pe, oe = pose_error(s["reference"], s["pose"]) if np.all(np.isfinite(s["pose"])) else (math.nan,) * 2
        slot = int(s["traj_slot"]) if math.isfinite(s["traj_slot"]) and s["traj_slot"] >= 0 else None
        msg = StateMessage(
            robot=self.robot.name, seq=self._seq, t=s["t"],
            lifecycle=Lifecycle(int(s["lifecycle"])).name.lower(),
            mode=_MODES.get(int(s["mode"]), "?"), status=_STATUS.get(int(s["status"]), "error"),
            pose=s["pose"].tolist(), rate=s["rate"].tolist(), reference=s["reference"].tolist(),
            tensions=s["tensions"].tolist(), lengths=s["lengths"].tolist(), pos_error=pe, orient_error=oe,
            lambda1=s["lambda1"].tolist(), trajectory=None if slot is None else str(slot),
            progress=float(s["progress"]), lateness_us=s["lateness_us"], compute_us=s["compute_us"],
            overruns=int(s["overruns"]),
        )  # fmt: skip
        self.latest = msg
        return msg

    def lifecycle(self) -> Lifecycle:
        """The loop's lifecycle now."""
        s = self.loop.snapshot()
        return Lifecycle(int(s["lifecycle"])) if s is not None else Lifecycle.CONFIGURED

    # -- commands -------------------------------------------------------------------------
    def add_trajectory(self, trajectory: Any, name: str | None, request: dict[str, Any]) -> dict[str, Any]:
        """Store a validated trajectory in the loop (it starts only on :meth:`start_trajectory`)."""
        with self._lock:
            tid = self._next_id
            self._next_id += 1
        info = {
            "id": tid, "name": name or f"trajectory-{tid}", "duration": float(trajectory.duration),
            "start_pose": np.asarray(trajectory.start_pose, dtype=float).tolist(),
            "end_pose": np.asarray(trajectory.end_pose, dtype=float).tolist(), "kind": request.get("kind"),
        }  # fmt: skip
        self.trajectories[tid] = info
        self._traj_objects[tid] = trajectory
        self.loop.send("trajectory", tid, trajectory)
        return info

    def start_trajectory(self, tid: int, start_tolerance: float = 0.01) -> None:
        """Start stored trajectory ``tid`` at the next cycle; it must begin where the platform is."""
        if tid not in self.trajectories:
            raise ServiceError(f"no trajectory {tid}", 404)
        if self.lifecycle() != Lifecycle.ACTIVE:
            raise ServiceError(f"the loop is {self.lifecycle().name.lower()}, not active (PUT /mode first)")
        s = self.loop.snapshot()
        if s is not None:
            d = float(np.linalg.norm(np.asarray(self.trajectories[tid]["start_pose"][:3]) - s["pose"][:3]))
            if d > start_tolerance:
                raise ServiceError(
                    f"trajectory {tid} starts {d * 1e3:.1f} mm from the platform (tolerance "
                    f"{start_tolerance * 1e3:.0f} mm): move there first", 409,
                )  # fmt: skip
        self.loop.send("start", tid)

    def stop_motion(self) -> None:
        """Drop the running trajectory and hold the present pose."""
        self.loop.send("stop")

    def estop(self) -> None:
        """E-stop: the loop deactivates the drives in its next cycle (fault until reset)."""
        self.loop.estop()
        self._record_event({"kind": "estop", "reason": "e-stop requested"})

    def clear_estop(self) -> None:
        """Withdraw the e-stop request (a fault reset is still needed)."""
        self.loop.block.clear_estop()

    def set_gains(self, gains: StackGains) -> None:
        """New gains at the next cycle boundary."""
        self.gains = replace(gains, output=self.gains.output)
        self.loop.send("gains", self.gains)

    def set_mode(self, lifecycle: str | None = None, output: str | None = None) -> None:
        """Lifecycle ``active``/``inactive``/``reset`` and/or output ``torque``/``position``."""
        if output is not None:
            self.gains = replace(self.gains, output=OutputMode(output))
            self.loop.send("output", self.gains)
        if lifecycle is not None:
            if lifecycle == "reset":
                self.clear_estop()
            self.loop.send("lifecycle", lifecycle)

    def inject_fault(self, spec: dict[str, Any]) -> None:
        """Inject a fault into the simulated robot at the next cycle (HIL testing): a drive
        fault of :class:`drivers.simulated.Fault` (``kind``, ``axis``, ``delay`` s from now,
        ``duration`` s, ``magnitude``) or a service fault ``estimator_nan`` / ``overrun``
        (``magnitude``: the cycle's length in periods)."""
        self.loop.send("inject", dict(spec))

    def recordings(self) -> list[dict[str, Any]]:
        """Recordings in the record directory (name, size in bytes, modified time)."""
        d = self.config.record_dir
        if d is None or not Path(d).exists():
            return []
        out = []
        for p in sorted(Path(d).glob("*.cdpr")):
            size = sum(f.stat().st_size for f in p.glob("*") if f.is_file())
            out.append({"name": p.name, "path": str(p), "bytes": size, "modified": p.stat().st_mtime,
                        "active": self.recording is not None and p == self.recording})  # fmt: skip
        return out


def gains_to_dict(g: StackGains) -> dict[str, Any]:
    """JSON-ready form of the tunable gains (see :class:`server.api.GainsModel`)."""
    a = g.astsmc
    return {
        "lam": a.lam.tolist(), "lambda1_min": a.lambda1_min.tolist(), "epsilon": a.epsilon,
        "mu_scale": a.mu_scale,
        "omega": a.omega.tolist(), "eta": a.eta.tolist(), "boundary_layer": a.boundary_layer.tolist(),
        "differentiator_L": float(np.mean(np.asarray(g.differentiator_L, dtype=float))),
        "axial_damping": g.axial_damping, "tension_reference": g.tension_reference.value,
        "drum_inertia": g.drum_inertia, "stretch_compensation": g.stretch_compensation,
        "friction_feedforward": g.friction_feedforward,
        "friction_compensation": g.friction is not None,
        "friction_lambda1": (g.friction or FrictionCompensationGains()).lambda1,
        "friction_lambda2": (g.friction or FrictionCompensationGains()).lambda2,
        "output": g.output.value,
    }  # fmt: skip


def _json(d: dict[str, Any]) -> str:
    import json

    return json.dumps(d)
