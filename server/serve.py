"""``cdpr serve``: the service on one robot -- loop process, REST (uvicorn), zenoh.

Prints, on lines of their own, ``REST: http://<host>:<port>``, ``Console: ...`` and
``Token: ...`` (the bearer token at its first creation; afterwards where it is stored),
then serves until Ctrl-C (SIGINT) or SIGTERM, and shuts down in order: REST stops
accepting, the loop stops the drives and closes the recording, zenoh closes, the port
is released.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import socket
import sys
from pathlib import Path
from typing import Any

__all__ = ["add_parser", "run_service", "bind"]


def bind(host: str, port: int) -> socket.socket:
    """A listening TCP socket on ``host:port`` (``port`` 0: a free one)."""
    fam = socket.AF_INET6 if ":" in host else socket.AF_INET
    s = socket.socket(fam, socket.SOCK_STREAM)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    s.bind((host, port))
    s.listen(128)
    s.setblocking(False)
    return s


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
    token_path = default_state_dir() / "token"
    token, created = load_or_create_token(token_path)
    bus = None if args.no_zenoh else BusConfig(listen=(f"tcp/127.0.0.1:{args.zenoh_port}",),
                                               connect=tuple(args.zenoh_connect or ()))  # fmt: skip
    record_dir = args.record_dir if args.record else None
    svc = Service(
        robot, ServiceConfig(rate_hz=args.rate, drive=args.drive, record_dir=record_dir, bus=bus,
                             state_hz=min(args.state_rate, args.rate)),
    )  # fmt: skip
    sock = bind(args.host, args.port)
    host, port = sock.getsockname()[:2]
    try:
        svc.start()
        app = create_app(svc, token)
        config = uvicorn.Config(app, log_level="warning", lifespan="off")
        server = uvicorn.Server(config)
        print(f"REST: http://{host}:{port}  (docs: http://{host}:{port}/docs)", file=out, flush=True)
        print("Console: disabled -- the viser console is not part of this build yet", file=out, flush=True)
        if created:
            print(f"Token: {token}  (stored in {token_path}, mode 0600; shown once)", file=out, flush=True)
        else:
            print(f"Token: stored in {token_path}", file=out, flush=True)
        if bus is not None:
            print(f"zenoh: cdpr/{robot.name}/state on tcp/127.0.0.1:{args.zenoh_port}", file=out, flush=True)
        if svc.recording is not None:
            print(f"Recording: {svc.recording}", file=out, flush=True)
        signal.signal(signal.SIGTERM, lambda *_: setattr(server, "should_exit", True))
        try:
            asyncio.run(server.serve(sockets=[sock]))
        except KeyboardInterrupt:  # uvicorn re-raises the Ctrl-C it handled: a clean stop
            pass
    finally:
        sock.close()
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
    ps.add_argument("--record", action="store_true", help="record the run (see docs/recording-format.md)")
    ps.add_argument("--record-dir", default="recordings", help="directory of the recordings")
    ps.set_defaults(func=lambda args, con: run_service(args))
