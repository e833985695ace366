"""The console's REST client (token, view-only), its request queue, the state feed over
real zenoh, the workspace cache, and ``cdpr console`` started without a service."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cdpr.config import load_robot
from cdpr.telemetry import StateMessage, encode
from console import surface
from console.client import CommandQueue, ServiceClient, ServiceUnreachable, ViewOnlyError, load_token
from console.feed import StateFeed

MAIN = Path(__file__).resolve().parents[2]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_a_client_without_token_refuses_mutations_before_sending_them() -> None:
    c = ServiceClient(f"http://127.0.0.1:{_free_port()}")  # nothing listens there
    for call in (
        lambda: c.put_gains({}),
        lambda: c.put_mode("active"),
        lambda: c.post_trajectory({}),
        lambda: c.start_trajectory(1),
        c.stop,
    ):
        with pytest.raises(ViewOnlyError, match="view-only"):
            call()
    # a read or the e-stop does go out (and finds no service)
    with pytest.raises(ServiceUnreachable, match="no cdpr service"):
        c.gains()
    with pytest.raises(ServiceUnreachable):
        c.estop()
    assert not c.check_token()
    with pytest.raises(ServiceUnreachable, match="no cdpr service"):
        c.wait_until_reachable(0.3)


def test_token_from_the_environment_wins_over_the_file(tmp_path: Path) -> None:
    f = tmp_path / "token"
    f.write_text("file-token\n")
    assert load_token(f, env={}) == "file-token"
    assert load_token(f, env={"CDPR_TOKEN": "env-token"}) == "env-token"
    assert load_token(tmp_path / "missing", env={}) is None


def test_command_queue_runs_in_order_and_the_newest_job_of_a_key_wins() -> None:
    done: list[str] = []
    errors: list[tuple[str, BaseException]] = []
    q = CommandQueue(on_error=lambda k, e: errors.append((k, e)))
    gate = threading.Event()
    q.submit("block", lambda: (gate.wait(5), done.append("block")) and None)
    for v in range(5):
        q.submit("gains", lambda v=v: done.append(f"gains{v}"))
    q.submit("mode", lambda: done.append("mode"))
    q.submit("boom", lambda: 1 / 0)  # type: ignore[func-returns-value]
    assert q.pending("gains")
    gate.set()
    assert q.wait_idle(5)
    q.close()
    assert done == ["block", "gains4", "mode"]  # one PUT for five slider positions
    assert errors and errors[0][0] == "boom" and isinstance(errors[0][1], ZeroDivisionError)


class _FakeClient:
    """What StateFeed needs of ServiceClient, in memory."""

    def __init__(self, state: dict[str, Any] | None, events: list[dict[str, Any]]) -> None:
        self._state, self._events = state, events
        self.state_calls = 0

    def state(self) -> dict[str, Any]:
        self.state_calls += 1
        if self._state is None:
            raise ServiceUnreachable("down")
        return self._state

    def events(self, since: int = 0) -> list[dict[str, Any]]:
        return [e for e in self._events if e["seq"] > since]


def _msg(seq: int, x: float = 0.0) -> StateMessage:
    return StateMessage(
        robot="micarosi",
        seq=seq,
        t=seq * 0.01,
        lifecycle="active",
        mode="torque",
        status="ok",
        pose=[x, 0, 0.85, 0, 0, 0],
        rate=[0.0] * 6,
        reference=[x, 0, 0.85, 0, 0, 0],
        tensions=[50.0] * 8,
        lengths=[1.0] * 8,
        pos_error=0.0,
        orient_error=0.0,
    )


def test_feed_takes_state_and_events_from_zenoh_and_dedupes_events() -> None:
    import zenoh

    port = _free_port()
    c = zenoh.Config()
    c.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    c.insert_json5("scouting/multicast/enabled", "false")
    history = [{"seq": 1, "kind": "lifecycle", "state": "active"}]
    client = _FakeClient(_msg(1).to_dict(), history)
    with zenoh.open(c) as pub_session:
        pub = pub_session.declare_publisher("cdpr/micarosi/state")
        ev = pub_session.declare_publisher("cdpr/micarosi/event")
        feed = StateFeed("micarosi", client, [f"tcp/127.0.0.1:{port}"], stale_after=5.0, events_every=0.2)
        feed.start()
        try:
            t_end = time.monotonic() + 10
            got = None
            while time.monotonic() < t_end:
                pub.put(encode(_msg(100 + int(time.monotonic() * 100) % 1000, x=0.042)))
                ev.put(json.dumps({"v": 1, "seq": 2, "kind": "gains", "reason": "changed"}).encode())
                time.sleep(0.02)
                got = feed.latest()
                if got is not None and got.pose[0] == 0.042 and feed.status().source == "zenoh":
                    break
            assert got is not None and got.pose[0] == 0.042
            # the event subscriber is declared after the state one and may be matched later:
            # the event goes on being published (its repeats are dropped), or a run whose first
            # state arrived before that match would never see it (seen once in CI)
            for k in range(30):  # 50 Hz for 0.6 s
                pub.put(encode(_msg(2000 + k, x=0.043)))
                ev.put(json.dumps({"v": 1, "seq": 2, "kind": "gains", "reason": "changed"}).encode())
                time.sleep(0.02)
            assert feed.latest().pose[0] == 0.043 and feed.latest().seq == 2029
            assert feed.status().source == "zenoh" and 20 <= feed.status().zenoh_hz <= 60
            evs = feed.take_events()
            assert [e["seq"] for e in evs] == [1, 2]  # history + zenoh, the repeats dropped
            assert feed.take_events() == []
        finally:
            feed.close()
            pub.undeclare()
            ev.undeclare()


def test_feed_falls_back_to_rest_polling_without_zenoh() -> None:
    client = _FakeClient(_msg(7, x=0.01).to_dict(), [])
    feed = StateFeed("micarosi", client, [], poll_hz=50.0)
    feed.start()
    try:
        t_end = time.monotonic() + 5
        while feed.latest() is None and time.monotonic() < t_end:
            time.sleep(0.02)
        got = feed.latest()
        assert got is not None and got.seq == 7 and got.pose[0] == 0.01
        assert feed.status().source == "REST" and feed.status().rest_ok
        assert client.state_calls >= 1
    finally:
        feed.close()


def test_workspace_surface_is_computed_once_per_robot_and_cached(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import cdpr.workspace as ws

    calls = []
    real = ws.workspace_grid

    def counting(*a: Any, **k: Any) -> Any:
        calls.append(a)
        return real(*a, **k)

    monkeypatch.setattr(ws, "workspace_grid", counting)
    robot = load_robot("micarosi")
    s1 = surface.workspace_surface(robot, 8, tmp_path)
    s2 = surface.workspace_surface(robot, 8, tmp_path)
    assert s1 is not None and s2 is not None
    assert len(calls) == 1 and not s1.cached and s2.cached
    np.testing.assert_array_equal(s1.vertices, s2.vertices)
    np.testing.assert_array_equal(s1.faces, s2.faces)
    assert s1.volume_m3 > 0.05
    # the vertices lie in the workspace box (the grid box, padded by one cell)
    lo, hi = np.array(robot.workspace.min), np.array(robot.workspace.max)
    cell = (hi - lo) / 7
    assert np.all(s1.vertices >= lo - cell - 1e-9) and np.all(s1.vertices <= hi + cell + 1e-9)
    other = robot.replace(platform={**robot.platform.model_dump(), "mass": 3.0})
    surface.workspace_surface(other, 8, tmp_path)
    assert len(calls) == 2  # another robot file, another cache entry


def test_console_without_a_reachable_service_says_so_and_exits_2(tmp_path: Path) -> None:
    env = {**os.environ, "CDPR_STATE_DIR": str(tmp_path)}
    cmd = [
        sys.executable,
        "-m",
        "server.cli",
        "console",
        "--api",
        f"http://127.0.0.1:{_free_port()}",
        "--connect",
        "none",
        "--port",
        "0",
        "--wait",
        "0.5",
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=MAIN, timeout=60)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "error: no cdpr service at http://127.0.0.1:" in r.stderr
    assert "cdpr serve" in r.stderr and "Traceback" not in r.stderr + r.stdout
    r = subprocess.run(
        [*cmd[:-2], "--fps", "500"], capture_output=True, text=True, env=env, cwd=MAIN, timeout=60
    )
    assert r.returncode == 2 and "--fps must be in [1, 60]" in r.stderr and "Traceback" not in r.stderr
    r = subprocess.run(
        [*cmd[:5], "ftp://x", *cmd[6:]], capture_output=True, text=True, env=env, cwd=MAIN, timeout=60
    )
    assert r.returncode == 2 and "--api must be an http" in r.stderr
