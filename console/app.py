"""``cdpr console``: the viser operator console of a running ``cdpr serve``.

::

    cdpr console [--connect ROUTER_OR_PEER ...] [--api URL] [--host H] [--port P]
                 [--token-file F] [--fps HZ] [--wait S] [--workspace-grid N]

It starts the viser web server, prints ``Console: http://<host>:<port>`` (the address
to open in a browser), waits for the service's REST API (``--wait`` seconds), reads the
robot file from it and then renders at ``--fps`` (30 by default, at most 60) until
Ctrl-C or SIGTERM.

How data moves (see also :mod:`console.feed`, :mod:`console.scene`,
:mod:`console.panels`):

* **state**: zenoh ``cdpr/<robot>/state`` (the service publishes at its ``--state-rate``,
  100 Hz by default); the render loop takes the newest message once per frame, so the
  browser gets at most ``--fps`` updates a second whatever the publication rate, and
  only of the values that changed.  Without zenoh samples it polls ``GET /state``.
* **sent once**: the robot's frame, anchors, platform body and points, and the
  workspace surface (computed in a background thread once per robot and cached on
  disk, :mod:`console.surface`); the toggle only flips its visibility.
* **commands**: through the REST API with the service's bearer token (``$CDPR_TOKEN``,
  else ``--token-file``, default where ``cdpr serve`` keeps it).  Without a token the
  console is view-only and says so.

The console never shares a process with the service: ``cdpr serve`` starts it as a
process of its own (lowered priority, ``--priority``), which dies with the service
(``--exit-with-parent``); it only ever talks to the service over zenoh and HTTP, so it
can as well run on another machine (``--api http://robot-pc:8000 --connect
tcp/robot-pc:7447``; the service then has to listen beyond loopback).
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import io
import os
import signal
import sys
import threading
import time
from collections.abc import Sequence
from typing import Any

__all__ = ["add_parser", "run_console", "main", "ConsoleApp"]

EXIT_USAGE = 2


class ConsoleApp:
    """One console: viser server, scene, panels, state feed, request queue.

    Parameters
    ----------
    server : a started ``viser.ViserServer``
    client : REST client of the service (:class:`console.client.ServiceClient`)
    robot : the robot file (:class:`cdpr.config.RobotConfig`)
    connect : zenoh endpoints (empty: REST only)
    view_only_reason : why the console may not operate, or ``None``
    fps : render rate, Hz
    workspace_grid : points per axis of the workspace evaluation (0: no surface)
    """

    def __init__(
        self,
        server: Any,
        client: Any,
        robot: Any,
        *,
        connect: Sequence[str] = (),
        view_only_reason: str | None = None,
        fps: float = 30.0,
        workspace_grid: int = 20,
    ) -> None:
        from console.client import CommandQueue
        from console.feed import StateFeed
        from console.panels import OperatorPanels, PlotHistory
        from console.scene import RobotScene

        self.server, self.client, self.robot = server, client, robot
        self.fps = fps
        self.stop_event = threading.Event()
        self.scene = RobotScene(server, robot)
        self.commands = CommandQueue(on_error=self._job_failed)
        zen = ", ".join(connect) if connect else "off"
        self.panels = OperatorPanels(
            server,
            robot,
            client,
            self.commands,
            self.scene,
            view_only_reason=view_only_reason,
            api=client.api,
            zenoh=zen,
        )
        self.history = PlotHistory(robot.m)
        self.feed = StateFeed(robot.name, client, connect)
        self.frames = 0
        self._last_key: tuple[int, float] | None = None
        self._workspace_grid = workspace_grid
        self._surface_thread: threading.Thread | None = None
        span = robot.a.max(0) - robot.a.min(0)
        centre = (robot.a.max(0) + robot.a.min(0)) / 2.0
        server.initial_camera.position = tuple(centre + [0.95 * span[0], -1.15 * span[1], 0.4 * span[2]])
        server.initial_camera.look_at = tuple(centre)
        server.initial_camera.up = (0.0, 0.0, 1.0)

    def _job_failed(self, key: str, exc: BaseException) -> None:
        from console.panels import describe_error

        self.panels.mode_result.content = f"**{key}: {describe_error(exc)}**"

    # -- life -----------------------------------------------------------------------------
    def start(self) -> None:
        """Start the feed, read gains and trajectories, compute the workspace surface."""
        self.feed.start()
        self.panels.refresh_gains()
        self.panels.refresh_trajectories()
        if self._workspace_grid >= 2:
            self._surface_thread = threading.Thread(
                target=self._surface, name="console-workspace", daemon=True
            )
            self._surface_thread.start()
        else:
            self.panels.workspace_info.content = "workspace surface: off (--workspace-grid 0)"

    def _surface(self) -> None:
        from console.surface import workspace_surface

        t0 = time.perf_counter()
        try:
            surf = workspace_surface(self.robot, self._workspace_grid)
        except Exception as exc:  # noqa: BLE001 - the console works without it
            self.panels.workspace_info.content = f"workspace surface: failed ({exc})"
            return
        if surf is None:
            self.panels.workspace_info.content = "workspace surface: the wrench-feasible workspace is empty"
            return
        self.scene.set_workspace(surf.vertices, surf.faces, visible=bool(self.panels.v_workspace.value))
        how = "from the cache" if surf.cached else f"computed in {time.perf_counter() - t0:.1f} s"
        self.panels.workspace_info.content = (
            f"workspace surface: {surf.volume_m3:.3f} m³ on a {surf.grid}³ grid ({how}); "
            f"gravity + default wrench margin, zero orientation"
        )
        self.panels.v_workspace.disabled = False

    def step(self, now: float | None = None) -> set[str]:
        """One rendered frame: newest state -> scene, plots, status, events.  Returns the
        scene parts sent (see :meth:`console.scene.RobotScene.update`)."""
        now = time.monotonic() if now is None else now
        sent: set[str] = set()
        st = self.feed.latest()
        with self.server.atomic():
            if st is not None and (st.seq, st.t) != self._last_key:
                self._last_key = (st.seq, st.t)
                sent = self.scene.update(st, now)
                self.history.append(st)
            self.panels.update_status(st, self.feed.status(), now)
            self.panels.update_plots(self.history, now)
            self.panels.add_events(self.feed.take_events())
        self.frames += 1
        return sent

    def run(self, parent_pid: int | None = None) -> None:
        """Render at :attr:`fps` until :attr:`stop_event` is set (or the parent process,
        when given, has gone)."""
        period = 1.0 / self.fps
        nxt = time.monotonic()
        while not self.stop_event.is_set():
            self.step()
            if parent_pid is not None and os.getppid() != parent_pid:
                break
            nxt += period
            delay = nxt - time.monotonic()
            if delay > 0:
                self.stop_event.wait(delay)
            else:
                nxt = time.monotonic()

    def close(self) -> None:
        """Stop the feed and the request queue (the viser server is the caller's)."""
        self.stop_event.set()
        self.commands.close()
        self.feed.close()


def _die_with_parent() -> None:
    """Ask Linux to SIGTERM this process when its parent dies (``PR_SET_PDEATHSIG``)."""
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)
        except OSError:
            pass


def _lower_priority(priority: str) -> None:
    """Give the console's threads (this one and all it starts) less CPU priority than the
    service's: ``low`` nice 10, ``idle`` Linux's SCHED_IDLE (runs only on a CPU nothing
    else wants; nice 19 elsewhere), ``normal`` unchanged."""
    with contextlib.suppress(OSError, AttributeError):
        if priority == "idle" and hasattr(os, "SCHED_IDLE"):
            os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
        elif priority == "idle":
            os.nice(19)
        elif priority == "low":
            os.nice(10)


def _start_viser(host: str, port: int) -> Any:
    import viser

    with contextlib.redirect_stdout(io.StringIO()):  # viser prints a banner of its own
        return viser.ViserServer(host=host, port=port, verbose=False)


def run_console(args: argparse.Namespace, out: Any = None, err: Any = None) -> int:
    """Run the console of ``args`` (the ``cdpr console`` options); the exit code."""
    from cdpr.config import RobotConfigError, robot_from_dict
    from console.client import ServiceClient, ServiceUnreachable, default_token_path, load_token

    out = out or sys.stdout
    err = err or sys.stderr
    if not 1.0 <= args.fps <= 60.0:
        print(f"error: --fps must be in [1, 60] Hz, got {args.fps:g}", file=err)
        return EXIT_USAGE
    if not args.api.startswith(("http://", "https://")):
        print(f"error: --api must be an http:// or https:// URL, got {args.api!r}", file=err)
        return EXIT_USAGE
    connect = [c for c in (args.connect or ["tcp/127.0.0.1:7447"]) if c.lower() != "none"]
    parent = os.getppid() if args.exit_with_parent else None
    if args.exit_with_parent:
        _die_with_parent()
    _lower_priority(args.priority)
    token_path = args.token_file or default_token_path()
    token = load_token(token_path)
    client = ServiceClient(args.api, token)
    try:
        server = _start_viser(args.host, args.port)
    except OSError as exc:
        print(f"error: cannot serve the console on {args.host}:{args.port}: {exc.strerror or exc}", file=err)
        return EXIT_USAGE
    print(f"Console: http://{args.host}:{server.get_port()}", file=out, flush=True)
    app: ConsoleApp | None = None
    stop = threading.Event()
    old = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        # set from a helper thread, not in the handler: Event.set takes the event's lock,
        # which this (main) thread may hold inside Event.wait when the signal comes -- a
        # handler calling set() would then wait for itself forever (the loop process hung
        # that way; see server.loop.StopFlag)
        def on_signal(*_: Any) -> None:
            threading.Thread(target=stop.set, name="console-stop", daemon=True).start()

        signal.signal(signal.SIGTERM, on_signal)
        signal.signal(signal.SIGINT, on_signal)
        try:
            robot = robot_from_dict(client.wait_until_reachable(args.wait), f"{args.api}/robot")
        except ServiceUnreachable as exc:
            print(
                f"error: {exc}; start one with `cdpr serve` or point --api at it (waited {args.wait:g} s)",
                file=err,
            )
            return EXIT_USAGE
        except RobotConfigError as exc:
            print(f"error: the service's robot file is invalid: {exc}", file=err)
            return EXIT_USAGE
        if token is None:
            reason = (
                f"no token (set CDPR_TOKEN or --token-file; {token_path} does not exist or is unreadable)"
            )
        elif not client.check_token():
            origin = "CDPR_TOKEN" if os.environ.get("CDPR_TOKEN") else token_path
            reason = f"the service refused the token from {origin}"
            client.token = None
        else:
            reason = None
        app = ConsoleApp(
            server,
            client,
            robot,
            connect=connect,
            view_only_reason=reason,
            fps=args.fps,
            workspace_grid=args.workspace_grid,
        )
        app.stop_event = stop
        app.start()
        if reason is not None:
            print(f"Console: view-only: {reason}", file=out, flush=True)
        app.run(parent)
        return 0
    finally:
        for s, h in old.items():
            signal.signal(s, h)
        if app is not None:
            app.close()
        with contextlib.redirect_stdout(io.StringIO()):
            server.stop()
        client.close()


def add_parser(sub: Any) -> None:
    """Add the ``console`` command to the CLI's subparsers."""
    pc = sub.add_parser(
        "console",
        help="the viser operator console of a running `cdpr serve`",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
    )
    _arguments(pc)
    pc.set_defaults(func=lambda args, con: run_console(args))


def _arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--connect",
        action="append",
        metavar="ROUTER_OR_PEER",
        help="zenoh endpoint of the service or a router (repeatable; default tcp/127.0.0.1:7447; "
        "'none': state over REST only)",
    )
    p.add_argument("--api", default="http://127.0.0.1:8000", help="REST URL of the service")
    p.add_argument(
        "--host", default="127.0.0.1", help="address the console serves on (default loopback only)"
    )
    p.add_argument(
        "--port", type=int, default=8080, help="console port (0: any free port; taken: the next free)"
    )
    p.add_argument(
        "--token-file",
        default=None,
        help="file with the service's token (default: where cdpr serve "
        "stores it; $CDPR_TOKEN wins); without a token the console is view-only",
    )
    p.add_argument("--fps", type=float, default=30.0, help="render rate in Hz (1..60, default 30)")
    p.add_argument("--wait", type=float, default=5.0, help="seconds to wait for the service (default 5)")
    p.add_argument(
        "--workspace-grid",
        type=int,
        default=20,
        help="grid points per axis of the workspace surface (0: none; default 20)",
    )
    p.add_argument(
        "--priority",
        choices=("low", "idle", "normal"),
        default="low",
        help="CPU priority of the console: low (nice 10, default), idle (SCHED_IDLE: only spare CPU), normal",
    )
    p.add_argument("--exit-with-parent", action="store_true", help=argparse.SUPPRESS)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m console``: the same as ``cdpr console``."""
    p = argparse.ArgumentParser(
        prog="cdpr console", description=__doc__.split("\n\n")[0] if __doc__ else None
    )
    _arguments(p)
    return run_console(p.parse_args(argv))
