"""Benchmark: the control loop's lateness with and without the operator console and a
connected browser.

Runs the service on the simulated MiCaRoSi (loop at ``--rate`` Hz in its own process,
REST through uvicorn on 127.0.0.1, zenoh on loopback) while the platform follows the
circle of thesis (4.33) (posted and started over REST, so the scene changes every
frame), and measures the cycle lateness (start minus deadline) and the overruns in four
phases of ``--seconds`` each:

1. ``no console``: the service alone;
2. ``console``: ``python -m console`` connected (zenoh state at the service's 100 Hz,
   rendering at 30 Hz into a viser server no one watches);
3. ``console + browser``: the same with a headless Chromium (Debian's ``chromium``,
   software WebGL) showing the page -- on the same two cores as the loop;
4. ``no console again``: the service alone, to see the drift of the machine.

It prints lateness median / p99 / max, the share of cycles over their period, the
console's and the browser's CPU use, and the difference to phase 1.  With
``--screenshots DIR`` it then drives the page through the circle as an operator would --
Waypoint editor -> "Circle (4.33) from here" -> Upload -> Start -- and saves
``console-circle-planned.png`` (the planned path before it starts),
``console-circle.png`` (mid-circle, with the trail) and ``console-tune.png`` (the gains
panel) to ``DIR``.

Run: ``python benchmarks/console.py [--seconds 20] [--rate 500] [--browser-dpr 0.5] [--loop-nice -10]
[--screenshots docs]``
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

# run as ``python benchmarks/console.py``, this file's folder comes first on the path and
# its name would shadow the ``console`` package it measures
sys.path[:] = [q for q in sys.path if Path(q or ".").resolve() != Path(__file__).resolve().parent]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` and its children so far."""
    with open(f"/proc/{pid}/stat") as f:
        parts = f.read().rsplit(")", 1)[1].split()
    tick = os.sysconf("SC_CLK_TCK")
    return sum(int(x) for x in parts[11:15]) / tick


def _tree(pid: int) -> list[int]:
    out = [pid]
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                ppid = int((p / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError, ValueError):
                continue
            if ppid == pid:
                out += _tree(int(p.name))
    return out


def _tree_cpu(pid: int) -> float:
    total = 0.0
    for p in _tree(pid):
        with contextlib.suppress(OSError, ValueError, IndexError):
            total += _cpu_s(p)
    return total


def _own_cpu() -> float:
    """CPU seconds of this process (the service's threads: REST, zenoh, publishers)."""
    t = os.times()
    return t.user + t.system


def _stats(late: np.ndarray, comp: np.ndarray, period_us: float) -> dict[str, float]:
    over = float(np.mean(late + comp > period_us))
    return {
        "median": float(np.median(late)),
        "p99": float(np.percentile(late, 99)),
        "max": float(late.max()),
        "over": 100.0 * over,
        "cycles": float(len(late)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    ap.add_argument("--seconds", type=float, default=20.0, help="length of each phase, s")
    ap.add_argument(
        "--rate",
        type=float,
        default=500.0,
        help="loop rate, Hz (default 500: at 1 kHz a 2-core machine overruns alone)",
    )
    ap.add_argument("--screenshots", default=None, help="directory for the docs screenshots")
    ap.add_argument("--chromium", default=os.environ.get("CDPR_CHROMIUM") or shutil.which("chromium"))
    ap.add_argument(
        "--browser-dpr",
        type=float,
        default=None,
        help="render the page at this device-pixel ratio (viser's ?fixedDpr=; default: the browser's)",
    )
    ap.add_argument(
        "--console-priority",
        choices=("low", "idle", "normal"),
        default="low",
        help="the console's --priority (default low: its default)",
    )
    ap.add_argument(
        "--realtime",
        type=int,
        default=50,
        help="SCHED_FIFO priority of the loop process (0: normal scheduling), as cdpr serve's --realtime",
    )
    ap.add_argument(
        "--loop-nice",
        type=int,
        default=0,
        help="experiment: give the loop process this nice value (e.g. -10; needs root)",
    )
    args = ap.parse_args()
    if not args.chromium:
        sys.exit("no chromium: run scripts/install-browser.sh (or pass --chromium)")

    import httpx

    from cdpr.config import load_robot
    from console.waypoints import circle_points
    from server.bus import BusConfig
    from server.serve import rest_in_thread
    from server.service import Service, ServiceConfig, load_or_create_token

    robot = load_robot("micarosi")
    tmp = Path(tempfile.mkdtemp())
    token, _ = load_or_create_token(tmp / "token")
    zport = _free_port()
    svc = Service(robot, ServiceConfig(rate_hz=args.rate, bus=BusConfig(listen=(f"tcp/127.0.0.1:{zport}",)),
                                       realtime_priority=args.realtime))  # fmt: skip
    svc.start()
    rest = contextlib.ExitStack()
    url = rest.enter_context(rest_in_thread(svc, token))
    http = httpx.Client(base_url=url, timeout=10.0)
    auth = {"Authorization": f"Bearer {token}"}
    t_end = time.monotonic() + 60
    while time.monotonic() < t_end:
        with contextlib.suppress(httpx.HTTPError):
            if http.get("/state").json().get("lifecycle") == "active":
                break
        time.sleep(0.2)
    time.sleep(2.0)  # settle
    ring = svc.loop.ring
    period_us = 1e6 / args.rate
    loop_pid = svc.loop.process.pid
    for q in _tree(loop_pid) if loop_pid is not None else []:  # every thread of the loop process
        for tid in (int(x.name) for x in Path(f"/proc/{q}/task").iterdir()):
            if args.loop_nice:
                os.setpriority(os.PRIO_PROCESS, tid, args.loop_nice)
    console_proc: subprocess.Popen[str] | None = None
    pw: Any = None
    browser: Any = None
    page: Any = None
    results: list[tuple[str, dict[str, float], str]] = []
    try:
        home = http.get("/state").json()["pose"]

        def start_circle() -> None:
            """The circle (4.33) from ``home``, long enough for the four phases; when the
            platform is elsewhere (the supervisor held it mid-circle), first back home."""
            pose = http.get("/state").json()["pose"]
            if max(abs(a - b) for a, b in zip(pose[:3], home[:3], strict=True)) > 0.005:
                body = {"kind": "waypoints", "times": [0.0, 3.0], "poses": [pose, home], "name": "home"}
            else:
                turns = math.ceil((4 * args.seconds + 30) * 0.5 / (2 * math.pi))
                t, p = circle_points(pose, turns=turns, dt=0.05)
                body = {"kind": "samples", "times": t.tolist(), "poses": p.tolist(), "name": "circle (4.33)"}
            r = http.post("/trajectories", json=body, headers=auth)
            r.raise_for_status()
            http.post(f"/trajectories/{r.json()['id']}/start", headers=auth)

        start_circle()
        time.sleep(1.0)

        def measure(name: str, extra: list[int]) -> None:
            own0, loop0 = _own_cpu(), _tree_cpu(loop_pid) if loop_pid else 0.0
            cpu0 = {q: _tree_cpu(q) for q in extra}
            _, n = ring.read(0)
            chunks = []
            t_phase = time.monotonic() + args.seconds
            t0 = time.monotonic()
            moving = []
            while time.monotonic() < t_phase:
                time.sleep(1.0)
                d, n = ring.read(n)
                chunks.append(d)
                st = http.get("/state").json()
                moving.append(st["trajectory"] is not None)
                if not moving[-1] and st["lifecycle"] == "active":
                    start_circle()  # the supervisor held the pose (overrun burst): go on from here
            wall = time.monotonic() - t0
            data = np.concatenate(chunks)
            cpu = ", ".join(f"{100 * (_tree_cpu(q) - c) / wall:.0f} %" for q, c in cpu0.items())
            own = 100 * (_own_cpu() - own0) / wall
            loop = 100 * ((_tree_cpu(loop_pid) if loop_pid else 0.0) - loop0) / wall
            cpu = f"loop {loop:.0f} %, service {own:.0f} %" + (f"; {cpu}" if cpu else "")
            stats = _stats(data[:, 0], data[:, 1], period_us)
            stats["moving"] = 100.0 * float(np.mean(moving))
            stats["compute"] = float(np.median(data[:, 1]))
            results.append((name, stats, cpu))

        measure("no console", [])
        env = {**os.environ, "CDPR_TOKEN": token, "CDPR_CACHE_DIR": str(tmp / "cache")}
        cmd = [sys.executable, "-m", "console", "--api", url, "--connect", f"tcp/127.0.0.1:{zport}"]
        cmd += ["--port", "0", "--priority", args.console_priority]
        console_proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True, env=env)
        assert console_proc.stdout is not None
        line = console_proc.stdout.readline()
        m = re.match(r"Console: (http://\S+)", line)
        if not m:
            raise SystemExit(f"the console did not start: {line!r}")
        console_url = m.group(1)
        threading.Thread(target=lambda: [None for _ in console_proc.stdout or ()], daemon=True).start()
        time.sleep(8.0)  # workspace surface, first frames
        measure("console", [console_proc.pid])
        from playwright.sync_api import sync_playwright

        pw = sync_playwright().start()
        flags = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
        flags.append("--disable-gpu-compositing")  # as the browser tests: ~13 instead of ~1 frame/s
        browser = pw.chromium.launch(executable_path=args.chromium, headless=True, args=flags)
        page = browser.new_page(viewport={"width": 1600, "height": 900})
        page.goto(console_url + ("" if args.browser_dpr is None else f"?fixedDpr={args.browser_dpr:g}"))
        page.get_by_role("button", name="E-STOP").wait_for(timeout=60_000)
        page.get_by_text("lifecycle", exact=True).wait_for(timeout=60_000)
        time.sleep(3.0)
        fps = page.evaluate(
            "() => new Promise(r => { let n = 0; const t0 = performance.now();"
            " function f() { n++; if (performance.now() - t0 < 2000) requestAnimationFrame(f);"
            " else r(n / 2); }"
            " requestAnimationFrame(f); })"
        )
        browser_pid = _browser_pid()
        measure(
            f"console + browser ({fps:.0f} fps)", [console_proc.pid] + ([browser_pid] if browser_pid else [])
        )
        if args.screenshots:
            _screenshots(page, http, auth, Path(args.screenshots), home)
        page.close()
        page = None
        browser.close()
        browser = None
        console_proc.send_signal(signal.SIGTERM)
        console_proc.wait(15)
        console_proc = None
        if not args.screenshots:
            time.sleep(2.0)
            measure("no console again", [])
    finally:
        if page is not None:
            page.close()
        if browser is not None:
            browser.close()
        if pw is not None:
            pw.stop()
        if console_proc is not None:
            console_proc.kill()
        rest.close()
        svc.close()
    base = results[0][1] if results else None
    prio = f"SCHED_FIFO {args.realtime}" if args.realtime else "SCHED_OTHER"
    prio += f", nice {args.loop_nice}" if args.loop_nice else ""
    dpr = "default" if args.browser_dpr is None else f"{args.browser_dpr:g}"
    print(
        f"loop at {args.rate:g} Hz ({prio}) on the MiCaRoSi following the circle (4.33), "
        f"{args.seconds:g} s per phase, {os.cpu_count()} cores, console priority {args.console_priority}, "
        f"browser DPR {dpr}"
    )
    head = f"{'phase':34s} {'median':>8s} {'p99':>8s} {'max':>9s} {'over period':>12s} {'moving':>7s}"
    print(head + "  CPU (loop, service; console, browser)")
    for name, s, cpu in results:
        print(
            f"{name:34s} {s['median']:6.1f}us {s['p99']:6.1f}us {s['max']:7.0f}us {s['over']:10.3f} % "
            f"{s['moving']:5.0f} %  {cpu}"
        )
    if base is not None:
        for name, s, _ in results[1:]:
            print(
                f"  {name}: p99 {s['p99'] - base['p99']:+.1f} us, overruns {s['over'] - base['over']:+.3f} "
                "points vs no console"
            )
    if results:
        print("compute per cycle (median): " + ", ".join(f"{r[1]['compute']:.0f} us" for r in results))
    print(
        "lateness = cycle start minus its deadline; over period = lateness + compute > 1/rate; "
        "moving = share of the phase the circle was running (the supervisor holds on overrun bursts)"
    )


def _browser_pid() -> int | None:
    """The pid of the headless browser's main process among this process's descendants."""
    for q in _tree(os.getpid()):
        with contextlib.suppress(OSError):
            cmd = (Path("/proc") / str(q) / "cmdline").read_bytes().split(b"\0")
            if (
                cmd
                and Path(cmd[0].decode(errors="replace")).name == "chromium"
                and not any(c.startswith(b"--type=") for c in cmd)
            ):
                return q
    return None


def _screenshots(page: Any, http: Any, auth: dict[str, str], out: Path, home: list[float]) -> None:
    """Stop the benchmark's circle, go back to ``home``, then run the circle (4.33) through
    the page itself, as an operator would."""
    out.mkdir(parents=True, exist_ok=True)
    http.post("/stop", headers=auth).raise_for_status()
    time.sleep(1.0)
    pose = http.get("/state").json()["pose"]
    body = {"kind": "waypoints", "times": [0.0, 3.0], "poses": [pose, home], "name": "home"}
    r = http.post("/trajectories", json=body, headers=auth)
    r.raise_for_status()
    http.post(f"/trajectories/{r.json()['id']}/start", headers=auth).raise_for_status()
    t_end = time.monotonic() + 30
    while time.monotonic() < t_end:
        time.sleep(0.5)
        st = http.get("/state").json()
        if (
            st["trajectory"] is None
            and max(abs(a - b) for a, b in zip(st["pose"][:3], home[:3], strict=True)) < 0.005
        ):
            break
    with contextlib.suppress(Exception):  # viser's "software WebGL rendering" notice
        page.locator(".mantine-Notification-closeButton").first.click(timeout=2000)
    canvases = page.locator("canvas")
    boxes = [b for b in (canvases.nth(i).bounding_box() for i in range(canvases.count())) if b]
    view = max(boxes, key=lambda b: b["width"] * b["height"])
    page.mouse.move(view["x"] + view["width"] / 2, view["y"] + view["height"] / 2)
    for _ in range(2):  # zoom in on the platform, as an operator would with the wheel
        page.mouse.wheel(0, -250)
        time.sleep(0.4)
    page.get_by_role("tab", name="Operate").click()
    page.get_by_text("Waypoint editor").click()
    page.get_by_role("button", name="Circle (4.33) from here").click()
    time.sleep(1.5)
    page.get_by_role("button", name="Upload (validated by the service)").click()
    try:
        page.get_by_text(re.compile(r"stored as trajectory \d+")).wait_for(timeout=30_000)
    except Exception:
        page.screenshot(path=str(out / "failed-upload.png"))
        raise
    time.sleep(2.5)
    page.screenshot(path=str(out / "console-circle-planned.png"))
    page.get_by_text("Waypoint editor").click()  # fold the editor again
    page.get_by_role("button", name="Start", exact=True).click()
    time.sleep(7.0)  # about a quarter of the circle (0.5 rad/s)
    page.screenshot(path=str(out / "console-circle.png"))
    page.get_by_role("tab", name="Tune").click()
    time.sleep(1.5)
    page.screenshot(path=str(out / "console-tune.png"))
    page.get_by_role("tab", name="Events").click()
    time.sleep(1.5)
    page.screenshot(path=str(out / "console-events.png"))
    page.get_by_role("tab", name="Operate").click()
    for ev in http.get("/events").json()[-8:]:
        print("event:", {k: v for k, v in ev.items() if k not in ("wall",)})
    print(f"screenshots in {out}")


if __name__ == "__main__":
    main()
