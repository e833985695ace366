"""The service through real sockets: uvicorn on 127.0.0.1, zenoh over TCP loopback, the
loop in its own process on the simulated MiCaRoSi."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from cdpr.config import load_robot
from cdpr.recording import read_recording
from cdpr.telemetry import decode
from server.bus import BusConfig
from server.loop import Lifecycle, LoopConfig, StopFlag
from server.serve import rest_in_thread
from server.service import Service, ServiceConfig, load_or_create_token
from server.supervisor import SupervisorLimits

ROBOT = load_robot("micarosi")
RATE = 250.0  # Hz of wall pacing: slack for a loaded 2-core test machine (sim time is 1 ms/cycle)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Running:
    def __init__(self, svc: Service, url: str, token: str, zport: int) -> None:
        self.svc, self.url, self.token, self.zport = svc, url, token, zport
        self.client = httpx.Client(base_url=url, timeout=10.0)
        self.auth = {"Authorization": f"Bearer {token}"}

    def state(self) -> dict:
        r = self.client.get("/state")
        assert r.status_code == 200, r.text
        return r.json()

    def wait(self, pred, timeout: float = 30.0) -> dict:
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            s = self.state()
            if pred(s):
                return s
            time.sleep(0.02)
        raise AssertionError(f"condition not reached in {timeout} s; last state {s}")


@contextlib.contextmanager
def _service(tmp: Path) -> Iterator[Running]:
    token, _ = load_or_create_token(tmp / "token")
    zport = _free_port()
    svc = Service(
        ROBOT,
        ServiceConfig(
            rate_hz=RATE,
            state_hz=50.0,
            record_dir=str(tmp / "rec"),
            bus=BusConfig(listen=(f"tcp/127.0.0.1:{zport}",)),
            # a loaded 2-core test machine overruns now and then: only a real burst counts
            supervisor=SupervisorLimits(overrun_burst=200),
            realtime_priority=50,  # as cdpr serve
        ),
    )
    svc.start()
    try:
        with rest_in_thread(svc, token) as url:
            r = Running(svc, url, token, zport)
            r.wait(lambda s: s["lifecycle"] == "active")
            yield r
    finally:
        svc.close()
    port = int(url.rsplit(":", 1)[1])
    # the port is free after shutdown
    with socket.socket() as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))


@pytest.fixture(scope="module")
def running(tmp_path_factory) -> Iterator[Running]:
    with _service(tmp_path_factory.mktemp("svc")) as r:
        yield r


@pytest.fixture()
def fresh(tmp_path) -> Iterator[Running]:
    """A service of its own (a broken cable stays broken)."""
    with _service(tmp_path) as r:
        yield r


def _waypoints(start: list[float], dx: float, duration: float) -> dict:
    end = list(start)
    end[0] += dx
    return {"kind": "waypoints", "times": [0.0, duration], "poses": [start, end], "name": "step-x"}


def test_loop_runs_with_the_realtime_priority_it_reports(running: Running) -> None:
    def reported() -> list[dict]:
        return [e for e in list(running.svc.events) if e.get("kind") == "scheduling"]

    t_end = time.monotonic() + 10.0  # the events pump takes it from the loop's pipe
    while not reported() and time.monotonic() < t_end:
        time.sleep(0.05)
    sched = reported()
    assert len(sched) == 1, running.svc.events
    pid = running.svc.loop.process.pid
    assert pid is not None
    if os.geteuid() == 0:  # root may: the loop process really is SCHED_FIFO 50
        assert sched[0]["policy"] == "SCHED_FIFO" and sched[0]["priority"] == 50
        assert sched[0]["spin_us"] == 100.0  # a FIFO wake-up needs only a short spin
        assert os.sched_getscheduler(pid) == os.SCHED_FIFO
        assert os.sched_getparam(pid).sched_priority == 50
    else:  # refused: it runs on, says why
        assert sched[0]["policy"] == "SCHED_OTHER" and "refused" in sched[0]["reason"]
        assert sched[0]["spin_us"] == 300.0
    assert sched[0]["cpus"] == sorted(os.sched_getaffinity(pid))
    with pytest.raises(ValueError, match="realtime priority: must be 0 \\(off\\) or 1..98, got 99"):
        LoopConfig(robot={}, realtime_priority=99)
    with pytest.raises(ValueError, match="cpus: \\[999\\] are not all available CPUs"):
        LoopConfig(robot={}, cpus=(999,))
    with pytest.raises(ValueError, match="spin_us: must be >= 0 and below the period, got 1500"):
        LoopConfig(robot={}, spin_us=1500.0)
    with pytest.raises(ValueError, match="spin_us: .* got nan"):
        LoopConfig(robot={}, spin_us=float("nan"))


def test_state_and_robot_over_rest(running: Running) -> None:
    s = running.state()
    assert s["v"] == 1 and s["robot"] == "micarosi" and s["lifecycle"] == "active"
    assert all(math.isfinite(v) for v in s["pose"])
    f = np.array(s["tensions"])
    assert f.min() >= ROBOT.tension.min - 1e-6 and f.max() <= ROBOT.tension.max + 1e-6
    rob = running.client.get("/robot").json()
    assert rob["name"] == "micarosi" and len(rob["anchors"]) == 8


def test_mutating_endpoints_need_the_token(running: Running) -> None:
    c = running.client
    body = _waypoints(running.state()["pose"], 0.01, 1.0)
    assert c.post("/trajectories", json=body).status_code == 401
    assert c.post("/trajectories", json=body, headers={"Authorization": "Bearer wrong"}).status_code == 401
    assert c.put("/mode", json={"output": "torque"}).status_code == 401
    assert c.post("/stop").status_code == 401
    g = c.get("/gains").json()
    assert c.put("/gains", json=g).status_code == 401
    assert c.put("/gains", json=g, headers=running.auth).status_code == 200


def test_friction_compensation_gains_round_trip_and_are_range_checked(running: Running) -> None:
    c = running.client
    g = c.get("/gains").json()
    assert g["friction_compensation"] is False and g["friction_lambda1"] == 50.0
    on = {**g, "friction_compensation": True, "friction_lambda1": 120.0, "friction_lambda2": 30.0}
    r = c.put("/gains", json=on, headers=running.auth)
    assert r.status_code == 200 and r.json()["friction_lambda1"] == 120.0
    back = c.get("/gains").json()
    assert back["friction_compensation"] is True and back["friction_lambda2"] == 30.0
    bad = c.put("/gains", json={**on, "friction_lambda1": -1.0}, headers=running.auth)
    assert bad.status_code == 422 and "friction_lambda1" in bad.text
    assert c.put("/gains", json=g, headers=running.auth).status_code == 200  # as it was
    assert c.get("/gains").json()["friction_compensation"] is False


def test_boundary_layer_gains_round_trip_and_are_range_checked(running: Running) -> None:
    c = running.client
    g = c.get("/gains").json()
    assert g["boundary_layer"] == [0.0] * 6  # the thesis's law
    band = [0.04, 0.04, 0.04, 0.1, 0.1, 0.1]
    r = c.put("/gains", json={**g, "boundary_layer": band}, headers=running.auth)
    assert r.status_code == 200 and r.json()["boundary_layer"] == band
    assert c.get("/gains").json()["boundary_layer"] == band
    older = {k: v for k, v in g.items() if k != "boundary_layer"}  # a client that predates it
    assert c.put("/gains", json=older, headers=running.auth).json()["boundary_layer"] == [0.0] * 6
    for wrong in ([-0.1] + band[1:], band[:5], [1e3] * 6, ["wide"] * 6):
        bad = c.put("/gains", json={**g, "boundary_layer": wrong}, headers=running.auth)
        assert bad.status_code == 422 and "boundary_layer" in bad.text
    assert c.get("/gains").json()["boundary_layer"] == [0.0] * 6  # nothing half-applied


def test_a_gains_update_keeps_what_the_rest_api_does_not_carry() -> None:
    """PUT /gains sets the REST fields; the stack's other settings (the output mode, the
    stretch filter and its feed-forward tensions, the friction width, the FK tolerance)
    stay as the service had them, not reset to the defaults."""
    from controllers.smc import ASTSMCGains
    from controllers.stack import OutputMode, StackGains
    from server.api import GainsModel
    from server.service import gains_to_dict

    current = StackGains(
        astsmc=ASTSMCGains(sample_time=1e-3), output=OutputMode.POSITION, stretch_filter=0.05,
        stretch_feedforward=True, friction_width=0.1, fk_residual_tol=2e-3,
    )  # fmt: skip
    body = {k: v for k, v in gains_to_dict(current).items() if k != "output"}
    new = GainsModel(**{**body, "axial_damping": 99.0}).to_gains(current)
    assert new.axial_damping == 99.0
    assert new.output is OutputMode.POSITION and new.stretch_filter == 0.05
    assert new.stretch_feedforward is True and new.friction_width == 0.1 and new.fk_residual_tol == 2e-3


def test_friction_feedforward_is_refused_without_a_friction_model(running: Running) -> None:
    """The service's robot file models no drivetrain friction: switching the feed-forward on
    is a 422 naming it, and the loop keeps its gains."""
    c = running.client
    g = c.get("/gains").json()
    assert g["friction_feedforward"] is False
    bad = c.put("/gains", json={**g, "friction_feedforward": True}, headers=running.auth)
    assert bad.status_code == 422 and "friction_feedforward" in bad.text and "effects.friction" in bad.text
    assert c.get("/gains").json()["friction_feedforward"] is False
    assert running.state()["lifecycle"] == "active"


@pytest.mark.parametrize(
    "change, reason",
    [
        (lambda b: b["poses"][1].__setitem__(0, 3.0), "workspace"),
        (lambda b: b.__setitem__("times", [0.0, 0.0]), "time"),
        (
            lambda b: (
                b["poses"][1].__setitem__(0, b["poses"][1][0] + 0.4) or b.__setitem__("times", [0.0, 0.05])
            ),
            "velocity",
        ),
        (lambda b: b.__setitem__("extra", 1), "extra"),
        (lambda b: b["times"].__setitem__(1, "2.0"), "float"),
    ],
)
def test_invalid_trajectories_get_422_and_nothing_moves(running: Running, change, reason) -> None:
    before = running.state()["pose"]
    body = _waypoints(before, 0.02, 2.0)
    change(body)
    r = running.client.post("/trajectories", json=body, headers=running.auth)
    assert r.status_code == 422, r.text
    assert reason in r.text.lower() or reason == "float"
    time.sleep(0.1)
    after = running.state()["pose"]
    assert np.abs(np.array(after[:3]) - np.array(before[:3])).max() < 1e-3


def test_nan_in_a_trajectory_is_refused(running: Running) -> None:
    body = _waypoints(running.state()["pose"], 0.02, 2.0)
    raw = json.dumps(body).replace(str(body["poses"][1][1]), "NaN", 1)
    r = running.client.post("/trajectories", content=raw,
                            headers={**running.auth, "Content-Type": "application/json"})  # fmt: skip
    assert r.status_code == 422, r.text


def test_posted_trajectory_moves_the_platform(running: Running) -> None:
    start = running.state()["pose"]
    r = running.client.post("/trajectories", json=_waypoints(start, 0.05, 2.0), headers=running.auth)
    assert r.status_code == 201, r.text
    tid = r.json()["id"]
    assert running.client.post(f"/trajectories/{tid}/start").status_code == 401
    r = running.client.post(f"/trajectories/{tid}/start", headers=running.auth)
    assert r.status_code == 202, r.text
    running.wait(lambda s: s["trajectory"] == str(tid))
    errs = []
    s = running.state()
    while s["trajectory"] == str(tid):
        errs.append(s["pos_error"])
        time.sleep(0.02)
        s = running.state()
    s = running.wait(lambda s: abs(s["pose"][0] - (start[0] + 0.05)) < 1e-3, timeout=30)
    assert max(errs) < 2e-3  # the control stack's bound along a smooth move (m)
    evs = running.client.get("/events").json()
    kinds = [(e["kind"], e.get("state")) for e in evs]
    assert ("trajectory", "started") in kinds and ("trajectory", "finished") in kinds


def test_zenoh_subscriber_receives_state_at_the_configured_rate(running: Running) -> None:
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{running.zport}"]))
    c.insert_json5("scouting/multicast/enabled", "false")
    got: list[bytes] = []
    with zenoh.open(c) as z:
        sub = z.declare_subscriber("cdpr/micarosi/state", lambda smp: got.append(smp.payload.to_bytes()))
        time.sleep(0.7)
        got.clear()
        time.sleep(2.0)
        n = len(got)
        replies = list(z.get("cdpr/micarosi/config"))
        sub.undeclare()
    assert 0.6 * 2.0 * 50 <= n <= 1.2 * 2.0 * 50, n  # 50 Hz configured (wall time)
    msgs = [decode(p) for p in got]
    assert all(m.robot == "micarosi" for m in msgs)
    seqs = [m.seq for m in msgs]
    assert seqs == sorted(seqs)
    assert json.loads(replies[0].ok.payload.to_bytes())["name"] == "micarosi"


def test_estop_takes_effect_within_two_cycles(running: Running) -> None:
    svc = running.svc
    s0 = svc.snapshot()
    assert s0 is not None and Lifecycle(int(s0["lifecycle"])) == Lifecycle.ACTIVE
    c0 = s0["cycles"]
    svc.estop()
    t_end = time.monotonic() + 5
    s = svc.snapshot()
    while Lifecycle(int(s["lifecycle"])) != Lifecycle.FAULT and time.monotonic() < t_end:
        s = svc.snapshot()
    assert Lifecycle(int(s["lifecycle"])) == Lifecycle.FAULT
    assert s["cycles"] - c0 <= 2 + 1, (c0, s["cycles"])  # +1: c0 was read before the flag
    # a trajectory cannot start in fault; reset brings it back to inactive, then active
    r = running.client.put("/mode", json={"lifecycle": "reset"}, headers=running.auth)
    assert r.status_code == 202
    running.wait(lambda st: st["lifecycle"] == "inactive")
    running.client.put("/mode", json={"lifecycle": "active"}, headers=running.auth)
    running.wait(lambda st: st["lifecycle"] == "active")
    evs = running.client.get("/events").json()
    assert any(e["kind"] == "fault" and e.get("check") == "estop" for e in evs)


def test_serve_killed_with_sigkill_leaves_a_readable_recording(tmp_path: Path) -> None:
    env = {**os.environ, "CDPR_STATE_DIR": str(tmp_path / "state")}
    port = _free_port()
    cmd = [sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--no-zenoh", "--record",
           "--record-dir", str(tmp_path / "rec"), "--rate", str(RATE)]  # fmt: skip
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                         cwd=Path(__file__).resolve().parents[2])  # fmt: skip
    lines = []
    try:
        t_end = time.monotonic() + 90
        while time.monotonic() < t_end:
            line = p.stdout.readline()
            lines.append(line)
            if line.startswith("Recording:"):
                break
        assert any(ln.startswith("REST: ") for ln in lines), lines
        assert any(ln.startswith("Token: ") for ln in lines), lines
        time.sleep(3.0)
        p.send_signal(signal.SIGKILL)
        p.wait(10)
    finally:
        if p.poll() is None:
            p.kill()
    time.sleep(1.0)  # the loop process dies with its parent
    rec_dirs = list((tmp_path / "rec").glob("*.cdpr"))
    assert len(rec_dirs) == 1
    rec = read_recording(rec_dirs[0])
    assert len(rec) > 0.5 * RATE  # at least about a second of cycles survived (of ~3 s)
    t = rec.t
    assert np.all(np.diff(t) > 0)
    assert np.all(np.isfinite(rec.axis("length")))
    assert set(np.unique(rec.axis("mode")).tolist()) <= {1, 2, 3}  # the format's mode codes


@pytest.mark.parametrize(
    "fault, expect",
    [
        ({"kind": "broken_cable", "axis": 3}, {"estimator", "drive", "tension", "tracking", "workspace"}),
        ({"kind": "frozen_encoder", "axis": 2}, {"estimator", "tracking", "drive"}),
        ({"kind": "dropped", "duration": 0.05}, {"drive"}),
        ({"kind": "estimator_nan", "duration": 0.01}, {"nonfinite", "estimator"}),
        ({"kind": "overrun", "duration": 0.3, "magnitude": 2.0}, {"overrun"}),
    ],
)
def test_faults_end_in_the_documented_safe_state(fresh: Running, fault, expect) -> None:
    running = fresh
    c, auth = running.client, running.auth
    start = running.state()["pose"]
    since = max((e["seq"] for e in c.get("/events").json()), default=0)
    if fault["kind"] == "frozen_encoder":  # a frozen encoder shows only while moving
        tid = c.post("/trajectories", json=_waypoints(start, 0.04, 1.0), headers=auth).json()["id"]
        c.post(f"/trajectories/{tid}/start", headers=auth)
    r = c.post("/sim/faults", json=fault, headers=auth)
    assert r.status_code == 202, r.text
    t_end = time.monotonic() + 30
    hit = []
    tensions = []
    while time.monotonic() < t_end and not hit:
        tensions.append(running.state()["tensions"])
        evs = c.get("/events", params={"since": since}).json()
        hit = [e for e in evs if e["kind"] in ("fault", "violation")]
        time.sleep(0.02)
    assert hit, f"no violation after {fault}"
    first = hit[0]
    assert first["check"] in expect, first
    assert first["reason"]
    action = first["action"]
    assert action == ("hold" if first["check"] in ("tension", "workspace", "velocity", "tracking", "overrun")
                      else "stop")  # fmt: skip
    f = np.array(tensions)
    assert f.min() >= ROBOT.tension.min - 1e-6 and f.max() <= ROBOT.tension.max + 1e-6
    time.sleep(0.3)
    s = running.state()
    assert s["lifecycle"] == ("fault" if action == "stop" else "active")


def test_estop_over_zenoh_reaches_the_loop(fresh: Running) -> None:
    import zenoh

    c = zenoh.Config()
    c.insert_json5("mode", '"peer"')
    c.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{fresh.zport}"]))
    c.insert_json5("scouting/multicast/enabled", "false")
    with zenoh.open(c) as z:
        time.sleep(0.5)  # routes established
        z.put("cdpr/micarosi/estop", b"operator")
        s = fresh.wait(lambda st: st["lifecycle"] == "fault", timeout=5)
    assert s["lifecycle"] == "fault"
    evs = fresh.client.get("/events").json()
    assert any(e["kind"] == "fault" and e.get("check") == "estop" for e in evs)


def _set_with_a_signal_at_every_line(flag: Any) -> bool:
    """Call ``flag.set()`` as a SIGTERM handler would, with a second "signal" (a nested
    ``flag.set()``) arriving at every line of the first; ``True`` if it returned (in 2 s)."""

    def run() -> None:
        depth = [0]

        def local(frame: Any, event: str, arg: Any) -> Any:
            if event == "line" and depth[0] == 1:
                depth[0] += 1
                flag.set()  # the nested handler
                depth[0] -= 1
            return local

        def calls(frame: Any, event: str, arg: Any) -> Any:
            if frame.f_code.co_name == "set" and depth[0] == 0:
                depth[0] = 1
                return local
            return None

        sys.settrace(calls)
        try:
            flag.set()
        finally:
            sys.settrace(None)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(2.0)
    return not t.is_alive()


def test_the_loop_stop_flag_can_be_set_from_inside_its_own_set() -> None:
    """The loop's SIGTERM handler sets a :class:`StopFlag`; a second SIGTERM may arrive
    while the first handler runs (the service's ``terminate`` and the parent's death
    signal).  With ``threading.Event`` (the control here) the nested ``set`` waits for the
    lock the outer one holds, forever: a loop process was found hung like that, orphaned
    after a test run, its drives never stopped."""
    assert not _set_with_a_signal_at_every_line(threading.Event())  # the harness sees the deadlock
    flag = StopFlag()
    assert _set_with_a_signal_at_every_line(flag) and flag.is_set()


def test_a_storm_of_sigterms_stops_the_loop_process_cleanly(tmp_path: Path) -> None:
    """End to end: 200 SIGTERMs at once end the loop process through its normal way out
    (drive stopped, ``stopped`` event, exit code 0).  The handler's re-entrancy itself,
    which a burst hits only by chance, is tested deterministically above."""
    svc = Service(ROBOT, ServiceConfig(rate_hz=RATE, bus=None, activate=True))
    svc.start()
    try:
        proc = svc.loop.process
        assert proc.pid is not None
        for _ in range(200):
            os.kill(proc.pid, signal.SIGTERM)
        proc.join(15.0)
        assert not proc.is_alive(), "the loop process hung after a burst of SIGTERMs"
        assert proc.exitcode == 0
        t_end = time.monotonic() + 5.0  # the service's event pump takes the loop's last events
        while time.monotonic() < t_end and not any(e.get("state") == "stopped" for e in list(svc.events)):
            time.sleep(0.05)
        stopped = [e for e in list(svc.events) if e.get("kind") == "lifecycle" and e["state"] == "stopped"]
        assert stopped and stopped[-1]["reason"] == "loop ended", list(svc.events)
    finally:
        svc.close()


def test_the_loop_start_reports_progress_and_a_wait_too_short_ends_the_process() -> None:
    svc = Service(ROBOT, ServiceConfig(rate_hz=RATE, bus=None))
    seen: list[float] = []
    # spawning, importing and warming up take seconds even with the kernels cached
    with pytest.raises(RuntimeError, match=r"did not start within 0.5 s \(exit code None\)"):
        svc.loop.start(timeout=0.5, progress=seen.append, every=0.1)
    assert len(seen) >= 3 and seen == sorted(seen) and seen[-1] < 0.5
    assert not svc.loop.process.is_alive()
    svc = Service(ROBOT, ServiceConfig(rate_hz=RATE, bus=None))
    seen = []
    svc.start(progress=seen.append)  # every 15 s: a start with cached kernels calls it rarely
    try:
        assert svc.loop.process.is_alive() and all(s >= 15.0 for s in seen)
    finally:
        svc.close()


def test_serve_on_a_port_in_use_says_so_and_starts_nothing(tmp_path: Path) -> None:
    """A second ``cdpr serve`` on the port of a running one is refused before anything is
    built: a one-line error naming the port, exit code 2, no traceback, no token written."""
    with socket.socket() as held:
        held.bind(("127.0.0.1", 0))
        held.listen(1)
        port = held.getsockname()[1]
        env = {**os.environ, "CDPR_STATE_DIR": str(tmp_path / "state")}
        cmd = [sys.executable, "-m", "server.cli", "serve", "--port", str(port), "--no-zenoh", "--no-console"]
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env=env)
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert f"127.0.0.1:{port} is in use" in res.stderr and "Traceback" not in res.stderr
    assert "starting the control loop" not in res.stdout
    assert not (tmp_path / "state" / "token").exists()
