"""Benchmark: the service's real-time loop under load.

Runs the service on the simulated MiCaRoSi (loop at ``--rate`` Hz in its own process,
REST through uvicorn on 127.0.0.1, zenoh on loopback) for ``--seconds`` while two zenoh
subscribers take the state and a client sends ``--rest`` REST requests per second, and
the platform follows a circle like (4.33) (posted and started over REST), with the
operator console attached (``python -m console`` on zenoh and REST, as ``cdpr serve``
starts it) and, when Debian's chromium is there, a headless browser showing it.  The
loop runs ``SCHED_FIFO`` at ``--realtime`` (as ``cdpr serve`` does; 0: normal
scheduling, to compare).  Prints the
cycle lateness (start minus deadline) median / p99 / max, the overrun count and share,
the compute time per cycle median / p99, the loop process's memory growth, and, as the
baseline in the same run, the lateness of the same loop before the load starts
(``--baseline`` seconds, no subscribers, no requests).  Compute is the time from the
deadline to the end of the write (measurement to command); the rest of the cycle (the
publish, the simulated plant's next period, see ``Drive.prepare``) follows it and shows
as lateness when it runs past the next deadline.  Target: p99 lateness <= 200 us
and <= 0.1 % overruns, read here as missed deadlines (overrunning cycles and the deadlines
skipped after them).  The machine's CPU use over the run is printed too: with a browser
rendering the console in software on the same 2 cores the machine runs at ~190 % of
200 %, and a virtual machine's host may then stop it for 100 ms at a time
(``benchmarks/machine.py`` shows this with a bare loop).  So the browser runs in a CPU
cgroup capped at ``--browser-cpus`` (default 0.5 CPU; needs root, else it runs uncapped
and says so), as an operator's browser on the control computer should (``systemd-run
--scope -p CPUQuota=50% chromium``); on a real rig it runs on another computer.
``--no-browser`` leaves the console attached without a browser.

Run: ``python benchmarks/loop.py [--seconds 60] [--rate 1000] [--rest 50] [--realtime 50]
[--no-console] [--no-browser] [--browser-cpus 0.5] [--pin]``
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import multiprocessing as mp
import os
import shutil
import socket
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def _rss_mb(pid: int) -> float:
    with open(f"/proc/{pid}/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _faults(pid: int) -> tuple[int, int]:
    """Minor and major page faults of process ``pid`` so far (``/proc/PID/stat``)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return int(fields[7]), int(fields[9])


def _proc_cpu_s(pid: int) -> float:
    """User + system CPU time of process ``pid`` so far, s (``/proc/PID/stat``)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _cpu_ticks() -> tuple[int, int]:
    """Busy and total CPU ticks of the whole machine so far (``/proc/stat``)."""
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    idle = v[3] + v[4]  # idle, iowait
    return sum(v[:8]) - idle, sum(v[:8])


class CpuCap:
    """A CPU cgroup with a CFS quota of ``cpus`` CPUs for the processes started inside it.

    The cgroup v1 ``cpu`` controller (``cpu.cfs_quota_us``) or cgroup v2 (``cpu.max``),
    whichever this machine mounts, under the caller's own cgroup; needs the right to make
    cgroups (root).  ``inside()`` moves this process in while it starts the processes to
    cap (children inherit their cgroup) and back out after, so only they stay capped.
    ``reason`` says why there is no cap when one could not be made.
    """

    def __init__(self, cpus: float, name: str) -> None:
        self.path: Path | None = None
        self.home: Path | None = None
        self.reason = ""
        if not (cpus > 0 and math.isfinite(cpus)):
            self.reason = "no cap asked for"
            return
        try:
            with open("/proc/self/cgroup") as f:
                lines = [ln.rstrip("\n").split(":", 2) for ln in f]
            v1 = next((ln[2] for ln in lines if "cpu" in ln[1].split(",")), None)
            if v1 is not None:
                home = Path("/sys/fs/cgroup/cpu") / v1.lstrip("/")
                quota = (home / name / "cpu.cfs_quota_us", f"{int(cpus * 100_000)}")
            else:
                v2 = next(ln[2] for ln in lines if ln[0] == "0")
                home = Path("/sys/fs/cgroup") / v2.lstrip("/")
                quota = (home / name / "cpu.max", f"{int(cpus * 100_000)} 100000")
            (home / name).mkdir(exist_ok=True)
            if v1 is not None:
                (home / name / "cpu.cfs_period_us").write_text("100000")
            quota[0].write_text(quota[1])
        except (OSError, StopIteration) as exc:
            self.reason = f"no CPU cgroup could be made ({exc})"
            return
        self.path, self.home = home / name, home

    @contextlib.contextmanager
    def inside(self) -> Any:
        """This process in the capped cgroup for the block (no-op without a cap)."""
        if self.path is None or self.home is None:
            yield
            return
        (self.path / "cgroup.procs").write_text(str(os.getpid()))
        try:
            yield
        finally:
            (self.home / "cgroup.procs").write_text(str(os.getpid()))

    def close(self) -> None:
        """Move what is left back to the parent cgroup and remove the capped one."""
        if self.path is None or self.home is None:
            return
        with contextlib.suppress(OSError):
            for pid in (self.path / "cgroup.procs").read_text().split():
                with contextlib.suppress(OSError):
                    (self.home / "cgroup.procs").write_text(pid)
            self.path.rmdir()
        self.path = None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _requester(url: str, rate: float, count: Any, stop_file: Path) -> None:
    """``GET /state`` at ``rate`` per second until ``stop_file`` exists (own process)."""
    import httpx

    with httpx.Client(base_url=url, timeout=10.0) as client:
        period = 1.0 / rate
        nxt = time.monotonic()
        while not stop_file.exists():
            client.get("/state").raise_for_status()
            count.value += 1
            nxt += period
            time.sleep(max(0.0, nxt - time.monotonic()))


def _stats(t: np.ndarray) -> str:
    return f"median {np.median(t):7.1f} us  p99 {np.percentile(t, 99):7.1f} us  max {t.max():8.1f} us"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--baseline", type=float, default=5.0)
    ap.add_argument("--rate", type=float, default=1000.0)
    ap.add_argument("--rest", type=float, default=50.0, help="REST requests per second")
    ap.add_argument("--realtime", type=int, default=50, help="SCHED_FIFO priority of the loop (0: off)")
    ap.add_argument("--no-console", action="store_true", help="without the operator console")
    ap.add_argument(
        "--pin", action="store_true",
        help="the loop alone on the last CPU; the service, console, browser and clients on the others",
    )  # fmt: skip
    ap.add_argument("--no-browser", action="store_true", help="console without a browser showing it")
    ap.add_argument(
        "--browser-size", type=int, nargs=2, default=(1280, 720), metavar=("W", "H"),
        help="the browser's viewport in pixels (its software rendering is most of its CPU)",
    )
    ap.add_argument(
        "--browser-cpus", type=float, default=0.5, metavar="CPUS",
        help="CPU quota of the browser's processes (a cgroup; 0: uncapped)",
    )  # fmt: skip
    args = ap.parse_args()

    import httpx
    import zenoh

    from cdpr.config import load_robot
    from server.bus import BusConfig
    from server.serve import rest_in_thread
    from server.service import Service, ServiceConfig, load_or_create_token

    robot = load_robot("micarosi")
    tmp = Path(tempfile.mkdtemp())
    token, _ = load_or_create_token(tmp / "token")
    zport = _free_port()
    cpus = sorted(os.sched_getaffinity(0))
    loop_cpus = (cpus[-1],) if args.pin and len(cpus) > 1 else None
    svc = Service(robot, ServiceConfig(rate_hz=args.rate, bus=BusConfig(listen=(f"tcp/127.0.0.1:{zport}",)),
                                       realtime_priority=args.realtime, cpus=loop_cpus))  # fmt: skip
    if loop_cpus is not None:  # this process and all it starts (threads, children): the other CPUs
        os.sched_setaffinity(0, set(cpus[:-1]))  # the loop process moves itself to its own
    svc.start()
    rest = contextlib.ExitStack()
    url = rest.enter_context(rest_in_thread(svc, token))
    client = httpx.Client(base_url=url, timeout=10.0)
    auth = {"Authorization": f"Bearer {token}"}
    pid = svc.loop.process.pid
    assert pid is not None
    sched = next((e for e in list(svc.events) if e.get("kind") == "scheduling"), {"reason": "unknown"})
    console = browser = pw = None
    cap: CpuCap | None = None
    attached = "no console"
    if not args.no_console:
        from server.serve import start_console

        console, where = start_console(url, f"tcp/127.0.0.1:{zport}", 0, token)
        if console is None:
            raise SystemExit(f"the console did not start: {where}")
        attached = f"console at {where}"
        chromium = os.environ.get("CDPR_CHROMIUM") or shutil.which("chromium")
        if chromium and not args.no_browser:
            from playwright.sync_api import sync_playwright

            cap = CpuCap(args.browser_cpus, f"cdpr-bench-browser-{os.getpid()}")
            with cap.inside():  # the driver and chromium inherit the cgroup; this process leaves
                pw = sync_playwright().start()
                flags = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"]
                flags.append("--disable-gpu-compositing")  # as the browser tests: ~13 instead of ~1 frame/s
                browser = pw.chromium.launch(executable_path=chromium, headless=True, args=flags)
            page = browser.new_page(viewport={"width": args.browser_size[0], "height": args.browser_size[1]})
            page.goto(where)
            page.get_by_role("button", name="E-STOP").wait_for(timeout=60_000)
            capped = f"capped at {args.browser_cpus:g} CPU" if cap.path else f"uncapped: {cap.reason}"
            attached += f" with a headless chromium showing it ({capped})"
        time.sleep(5.0)  # workspace surface, first frames
    time.sleep(2.0)  # settle
    ring = svc.loop.ring
    # --- baseline: the loop alone -------------------------------------------------------
    _, n0 = ring.read(0)
    time.sleep(args.baseline)
    base, n1 = ring.read(n0)
    # --- load: circle, two subscribers, REST requests -----------------------------------
    s0 = client.get("/state").json()["pose"]
    w = 0.5
    T = np.arange(0.0, args.seconds + 1e-9, 0.05)
    poses = [[s0[0] + 0.1 * math.sin(w * t), s0[1] + 0.1 * (1 - math.cos(w * t)), s0[2], 0, 0, 0] for t in T]
    r = client.post(
        "/trajectories", json={"kind": "samples", "times": T.tolist(), "poses": poses}, headers=auth
    )
    r.raise_for_status()
    tid = r.json()["id"]
    counts = [0, 0]
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"peer"')
    cfg.insert_json5("connect/endpoints", json.dumps([f"tcp/127.0.0.1:{zport}"]))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    zs = [zenoh.open(cfg) for _ in range(2)]
    key = f"cdpr/{robot.name}/state"
    subs = [
        z.declare_subscriber(key, lambda s, k=k: counts.__setitem__(k, counts[k] + 1))
        for k, z in enumerate(zs)
    ]
    stop_file = tmp / "stop-requests"
    # the REST client is a process of its own, as a real client is: in this process it
    # would share the interpreter lock with uvicorn and the zenoh callbacks
    spawn = mp.get_context("spawn")
    n_req = spawn.Value("l", 0)
    rq = spawn.Process(target=_requester, args=(url, args.rest, n_req, stop_file), daemon=True)
    mem0 = _rss_mb(pid)
    flt0 = _faults(pid)
    client.post(f"/trajectories/{tid}/start", headers=auth).raise_for_status()
    rq.start()
    chunks = []
    snap0, cpu0, loop_cpu0, t0 = svc.loop.snapshot(), _cpu_ticks(), _proc_cpu_s(pid), time.monotonic()
    n = ring.read(0)[1]
    t_end = time.monotonic() + args.seconds
    while time.monotonic() < t_end:
        time.sleep(1.0)
        d, n = ring.read(n)
        chunks.append(d)
    snap1, cpu1, loop_cpu1, t1 = svc.loop.snapshot(), _cpu_ticks(), _proc_cpu_s(pid), time.monotonic()
    stop_file.touch()
    rq.join(5)
    mem1 = _rss_mb(pid)
    flt1 = _faults(pid)
    state = client.get("/state").json()
    for sub in subs:
        sub.undeclare()
    for z in zs:
        z.close()
    if browser is not None:
        browser.close()
    if pw is not None:
        pw.stop()
    if cap is not None:
        cap.close()
    if console is not None:
        console.terminate()
        console.wait(10)
    rest.close()
    svc.close()
    load = np.concatenate(chunks)
    late, comp = load[:, 0], load[:, 1]
    period_us = 1e6 / args.rate
    over = int(np.sum(late + comp > period_us))
    print(f"loop at {args.rate:g} Hz, {args.seconds:g} s under load: {load.shape[0]} cycles, "
          f"{counts[0]} + {counts[1]} zenoh samples, {n_req.value} REST requests "
          f"({n_req.value / args.seconds:.0f}/s), {attached}")  # fmt: skip
    print(f"scheduling {sched['reason']}")
    print(f"lateness  under load  {_stats(late)}")
    print(f"lateness  baseline    {_stats(base[:, 0])}  ({base.shape[0]} cycles, no subscribers or requests)")
    print(f"compute   under load  median {np.median(comp):7.1f} us  p99 {np.percentile(comp, 99):7.1f} us")
    bc = base[:, 1]
    print(f"compute   baseline    median {np.median(bc):7.1f} us  p99 {np.percentile(bc, 99):7.1f} us")
    assert snap0 is not None and snap1 is not None
    skipped = int(snap1["missed"] - snap0["missed"])
    deadlines = load.shape[0] + skipped
    print(f"overruns  {over} ({100 * over / max(1, load.shape[0]):.3f} % of the cycles run)  "
          "(lateness + compute > period)")  # fmt: skip
    is_over = late + comp > period_us
    stall = int(np.sum(is_over & (comp > 2 * period_us)))
    alone = int(np.sum(is_over & (comp > period_us)))
    print(f"          of them {alone} with compute alone above the period, {stall} above twice "
          "the period (the process stood still: under SCHED_FIFO, the VM's vCPU)")
    comp_over = np.sort(comp[is_over])
    if comp_over.size:
        q = np.percentile(comp_over, [10, 50, 90])
        print(f"          compute of the overrunning cycles: p10 {q[0]:.0f} us, median {q[1]:.0f} us, "
              f"p90 {q[2]:.0f} us")
    share = 100 * (over + skipped) / max(1, deadlines)
    print(f"missed    {over + skipped} of {deadlines} deadlines ({share:.3f} %): the overruns and "
          f"{skipped} deadlines skipped after them (the loop never runs late in a burst)")  # fmt: skip
    busy = 100 * len(cpus) * (cpu1[0] - cpu0[0]) / max(1, cpu1[1] - cpu0[1])
    print(f"machine   {busy:.0f} % of {100 * len(cpus)} % CPU busy over the run (all processes); the loop "
          f"process {100 * (loop_cpu1 - loop_cpu0) / (t1 - t0):.0f} % of one CPU (its whole cycle: compute, "
          "publish, the simulated plant's next period, the spin before each deadline)")  # fmt: skip
    if busy > 90 * len(cpus):
        print("          the machine was saturated: a virtual machine's host may then stop it for up to "
              "100 ms at a time, whatever runs inside (python benchmarks/machine.py measures it)")
    print(f"memory    loop process {mem0:.1f} -> {mem1:.1f} MiB ({mem1 - mem0:+.1f} MiB over the run); "
          f"page faults in the run: {flt1[0] - flt0[0]} minor, {flt1[1] - flt0[1]} major")  # fmt: skip
    print(f"tracking  last pos_error {state['pos_error'] * 1e3:.3f} mm; lifecycle {state['lifecycle']}")
    print("target: p99 lateness <= 200 us and <= 0.1 % overruns (here: missed deadlines)")


if __name__ == "__main__":
    main()
