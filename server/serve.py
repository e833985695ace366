"""``cdpr serve``: the service on one robot -- loop process, REST (uvicorn), zenoh.

Prints, on lines of their own, ``REST: http://<host>:<port>``, ``Console: ...`` and
``Token: ...`` (the bearer token at its first creation; afterwards where it is stored),
then serves until Ctrl-C (SIGINT) or SIGTERM, and shuts down in order: REST stops
accepting, the loop stops the drives and closes the recording, zenoh closes, the port
is released.

The operator console (``cdpr console``, :mod:`console.app`) is started by default as a
process of its own (``python -m console``, never imported here: it talks to the service
only over REST and zenoh), on ``--console-port``, with the token in its environment;
``Console: http://127.0.0.1:<port>`` is the address it reports.  It dies with the
service; ``--no-console`` leaves it out.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import errno
import os
import queue
import signal
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from cdpr.arguments import UsageError

__all__ = ["add_parser", "run_service", "bind", "rest_in_thread", "start_console"]


def bind(host: str, port: int) -> socket.socket:
    """A listening TCP socket on ``host:port`` (``port`` 0: a free one).

    The protocol is given explicitly: asyncio turns Nagle's algorithm off (TCP_NODELAY)
    only on sockets whose ``proto`` is ``IPPROTO_TCP``, and with it on, every response
    written in two parts waited for the client's delayed ACK -- 40 ms per request.
    """
    fam = socket.AF_INET6 if ":" in host else socket.AF_INET
    s = socket.socket(fam, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind((host, port))
    s.listen(128)
    s.setblocking(False)
    return s


@contextlib.contextmanager
def rest_in_thread(service: Any, token: str, host: str = "127.0.0.1", port: int = 0) -> Iterator[str]:
    """Serve ``service``'s REST API with uvicorn in a daemon thread of this process while
    the ``with`` block runs; yields its base URL (``port`` 0: a free one).  For tests and
    benchmarks -- ``cdpr serve`` runs uvicorn in its main thread.  On exit uvicorn stops
    and the port is released (the service itself is the caller's to close)."""
    import uvicorn

    from server.api import create_app

    sock = bind(host, port)
    bound = sock.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(create_app(service, token), log_level="warning", lifespan="off"))
    th = threading.Thread(target=lambda: server.run(sockets=[sock]), name="uvicorn", daemon=True)
    th.start()
    try:
        yield f"http://{host}:{bound}"
    finally:
        server.should_exit = True
        th.join(10)
        sock.close()


def start_console(api: str, zenoh: str | None, port: int, token: str, timeout: float = 60.0
                  ) -> tuple[subprocess.Popen[str] | None, str]:  # fmt: skip
    """Start the console process on ``port`` for the service at ``api`` (zenoh endpoint
    ``zenoh`` or ``None``); returns the process and its address, or ``None`` and why not.
    A daemon thread reads its output: the address line, then the rest (to stderr)."""
    cmd = [sys.executable, "-m", "console", "--api", api, "--connect", zenoh or "none", "--port", str(port),
           "--wait", "120", "--exit-with-parent"]  # fmt: skip
    env = {**os.environ, "CDPR_TOKEN": token}
    try:
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env)
    except OSError as exc:
        return None, f"failed to start ({exc})"
    found: queue.Queue[str] = queue.Queue()

    def read() -> None:
        for line in proc.stdout or ():
            if line.startswith("Console: http"):
                found.put(line.split(" ", 1)[1].strip())
            else:
                print(f"console: {line}", end="", file=sys.stderr, flush=True)
        found.put("")

    threading.Thread(target=read, name="console-output", daemon=True).start()
    try:
        where = found.get(timeout=timeout)
    except queue.Empty:
        where = ""
    if where:
        return proc, where
    proc.kill()
    return None, f"failed to start (exit code {proc.wait()}; see its messages above)"


def _cpus(text: str | None) -> tuple[int, ...] | None:
    """``--cpus 1`` or ``--cpus 0,1`` as a tuple (``None``: all CPUs)."""
    if text is None:
        return None
    try:
        return tuple(int(c) for c in text.split(","))
    except ValueError:
        raise ValueError(
            f"--cpus: expected CPU numbers separated by commas (e.g. 0,1), got {text!r}"
        ) from None


def _scheduling(svc: Any, timeout: float = 2.0) -> str:
    """What the loop process got from the scheduler (its ``scheduling`` event)."""
    import time

    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        for ev in list(svc.events):
            if ev.get("kind") == "scheduling":
                got = f"{ev['policy']}" + (f" priority {ev['priority']}" if ev["priority"] else "")
                cpus = ",".join(str(c) for c in ev["cpus"])
                refused = f"; {ev['reason']}" if "refused" in ev["reason"] else ""
                return f"{got} on CPUs {cpus}{refused}"
        time.sleep(0.05)
    return "scheduling unknown (no report from the loop)"


def default_state_dir() -> Path:
    """Where the token lives: ``$CDPR_STATE_DIR`` or ``~/.config/cdpr``."""
    return Path(os.environ.get("CDPR_STATE_DIR", Path.home() / ".config" / "cdpr"))


def run_service(args: argparse.Namespace, out: Any = None) -> int:
    """Start everything, print the addresses, serve until interrupted; exit code."""
    import uvicorn

    from cdpr.config import load_robot
    from server.api import create_app
    from server.bus import BusConfig
    from server.service import Service, ServiceConfig, load_or_create_token

    out = out or sys.stdout
    robot = load_robot(args.robot)
    try:  # first, before anything is built: a second service on the same port is refused
        sock = bind(args.host, args.port)
    except OSError as e:
        busy = e.errno == errno.EADDRINUSE
        why = "is in use (another `cdpr serve`?)" if busy else f"cannot be bound: {e.strerror}"
        raise UsageError(f"--port: {args.host}:{args.port} {why}; stop it or pass another --port") from None
    try:
        token_path = default_state_dir() / "token"
        token, created = load_or_create_token(token_path)
        bus = None if args.no_zenoh else BusConfig(listen=(f"tcp/127.0.0.1:{args.zenoh_port}",),
                                                   connect=tuple(args.zenoh_connect or ()))  # fmt: skip
        record_dir = args.record_dir if args.record else None
        svc = Service(
            robot, ServiceConfig(rate_hz=args.rate, drive=args.drive, record_dir=record_dir, bus=bus,
                                 state_hz=min(args.state_rate, args.rate),
                                 realtime_priority=args.realtime, cpus=_cpus(args.cpus)),
        )  # fmt: skip
    except BaseException:
        sock.close()  # the port is released whatever stopped the start
        raise
    host, port = sock.getsockname()[:2]
    console: subprocess.Popen[str] | None = None
    try:
        print(f"starting the control loop ({args.drive} drive, {args.rate:g} Hz) ...", file=out, flush=True)
        svc.start(
            progress=lambda s: print(
                f"  still starting ({s:.0f} s): the first run on a machine compiles the numba kernels",
                file=out, flush=True,
            )
        )  # fmt: skip
        app = create_app(svc, token)
        config = uvicorn.Config(app, log_level="warning", lifespan="off")
        server = uvicorn.Server(config)
        if not args.no_console:
            local = "127.0.0.1" if host in ("0.0.0.0", "::") else host
            zen = None if bus is None else f"tcp/127.0.0.1:{args.zenoh_port}"
            console, where = start_console(f"http://{local}:{port}", zen, args.console_port, token)
        print(f"REST: http://{host}:{port}  (docs: http://{host}:{port}/docs)", file=out, flush=True)
        print(f"Console: {'off (--no-console)' if args.no_console else where}", file=out, flush=True)
        if created:
            print(f"Token: {token}  (stored in {token_path}, mode 0600; shown once)", file=out, flush=True)
        else:
            print(f"Token: stored in {token_path}", file=out, flush=True)
        if bus is not None:
            print(f"zenoh: cdpr/{robot.name}/state on tcp/127.0.0.1:{args.zenoh_port}", file=out, flush=True)
        if svc.recording is not None:
            print(f"Recording: {svc.recording}", file=out, flush=True)
        print(f"Loop: {args.rate:g} Hz, {_scheduling(svc)}", file=out, flush=True)
        signal.signal(signal.SIGTERM, lambda *_: setattr(server, "should_exit", True))
        try:
            asyncio.run(server.serve(sockets=[sock]))
        except KeyboardInterrupt:  # uvicorn re-raises the Ctrl-C it handled: a clean stop
            pass
    finally:
        sock.close()
        if console is not None:
            console.terminate()
            try:
                console.wait(10)
            except subprocess.TimeoutExpired:
                console.kill()
        svc.close()
        print("stopped: drives stopped, recording closed, port released", file=out, flush=True)
    return 0


def add_parser(sub: Any) -> None:
    """Add the ``serve`` command to the CLI's subparsers."""
    ps = sub.add_parser("serve", help="run the service (real-time loop, REST, zenoh) on a robot")
    ps.add_argument("--robot", default="micarosi", help="preset or YAML file (default: micarosi)")
    ps.add_argument("--drive", choices=("sim", "canopen"), default="sim", help="drive (default: sim)")
    ps.add_argument("--rate", type=float, default=1000.0, help="loop rate in Hz (default 1000)")
    ps.add_argument("--state-rate", type=float, default=100.0, help="zenoh state rate in Hz (default 100)")
    ps.add_argument("--host", default="127.0.0.1", help="REST address (default loopback only)")
    ps.add_argument("--port", type=int, default=8000, help="REST port (0: any free port)")
    ps.add_argument("--zenoh-port", type=int, default=7447, help="zenoh listen port on 127.0.0.1")
    ps.add_argument("--zenoh-connect", action="append", help="zenoh endpoint to connect to (repeatable)")
    ps.add_argument("--no-zenoh", action="store_true", help="do not open a zenoh session")
    ps.add_argument("--no-console", action="store_true", help="do not start the viser console")
    ps.add_argument(
        "--realtime",
        type=int,
        default=50,
        metavar="PRIO",
        help="SCHED_FIFO priority of the loop process, 1..98 (0: normal scheduling; "
        "needs root or CAP_SYS_NICE, else it runs without and says so; default 50)",
    )
    ps.add_argument("--cpus", default=None, help="CPUs the loop may run on, e.g. 1 or 0,1 (default: all)")
    ps.add_argument("--console-port", type=int, default=8080, help="console port (0: any free port)")
    ps.add_argument("--record", action="store_true", help="record the run (see docs/recording-format.md)")
    ps.add_argument("--record-dir", default="recordings", help="directory of the recordings")
    ps.set_defaults(func=lambda args, con: run_service(args))
