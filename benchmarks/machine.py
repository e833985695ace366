"""Benchmark: what this machine allows a 1 kHz loop, with none of the project's code in it.

The service's loop (``benchmarks/loop.py``) can only be as punctual as the machine under
it.  This runs a bare deadline loop -- sleep to ``--spin`` us before each deadline, spin,
then a fixed numpy workload of about a third of the period -- under ``SCHED_FIFO``
(when allowed) on the last CPU, twice in the same process:

1. **idle**: nothing else runs;
2. **saturated**: every CPU also runs a ``nice 19`` busy loop (which cannot preempt a
   ``SCHED_FIFO`` task inside the machine; whatever still stops the loop comes from
   outside it, e.g. a host's CPU quota on a virtual machine).

For each it prints the deadlines missed (cycles that ended after the next deadline, and
deadlines skipped after a stall), the stalls of 50 ms or more and the lateness
median / p99 / max; for the saturated run also the work rate each busy loop got against
one running alone (below 100 %: the machine gets less CPU than it has cores).

Run: ``python benchmarks/machine.py [--seconds 20] [--spin 100]``
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time
from typing import Any

import numpy as np


def _burn(cpu: int, seconds: float, nice: int, out: Any) -> None:
    """Count loop iterations on ``cpu`` for ``seconds`` (own process) into ``out``."""
    os.sched_setaffinity(0, {cpu})
    os.nice(nice)
    n = 0
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        n += 1
    out.value = n / seconds


def _deadline_loop(seconds: float, spin_us: float, cpu: int) -> dict[str, Any]:
    """A 1 kHz loop on absolute deadlines with a fixed workload; the figures of the run."""
    os.sched_setaffinity(0, {cpu})
    policy = "SCHED_OTHER"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(50))
        policy = "SCHED_FIFO"
    except (AttributeError, OSError):
        pass
    period = 1_000_000
    spin = int(spin_us * 1000)
    a = np.random.default_rng(0).random((60, 60))
    late, comp = [], []
    skipped = 0
    nxt = time.perf_counter_ns() + period
    end = nxt + int(seconds * 1e9)
    while nxt < end:
        d = nxt - time.perf_counter_ns() - spin
        if d > 0:
            time.sleep(d / 1e9)
        while time.perf_counter_ns() < nxt:
            pass
        t0 = time.perf_counter_ns()
        late.append(t0 - nxt)
        x = a
        for _ in range(3):
            x = np.tanh(x @ a * 1e-2)
        comp.append(time.perf_counter_ns() - t0)
        nxt += period
        now = time.perf_counter_ns()
        if now > nxt:  # as the service's loop: skip the deadlines already missed
            behind = (now - nxt) // period + 1
            skipped += int(behind)
            nxt += int(behind) * period
    if policy == "SCHED_FIFO":
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    lat = np.array(late) / 1e3
    cmp_ = np.array(comp) / 1e3
    over = int(np.sum(lat + cmp_ > 1000.0))
    return {
        "policy": policy, "cycles": lat.size, "over": over, "skipped": skipped,
        "stalls": int(np.sum(lat + cmp_ > 50_000.0)), "lat": lat, "work_us": float(np.median(cmp_)),
    }  # fmt: skip


def _report(name: str, r: dict[str, Any]) -> None:
    deadlines = r["cycles"] + r["skipped"]
    missed = r["over"] + r["skipped"]
    lat = r["lat"]
    q50, q99, top = np.median(lat), np.percentile(lat, 99), lat.max()
    print(
        f"{name:10s} {r['policy']}, work {r['work_us']:.0f} us/cycle: missed {missed} of {deadlines} "
        f"deadlines ({100 * missed / max(1, deadlines):.3f} %), {r['stalls']} stalls >= 50 ms; "
        f"lateness median {q50:.1f} us, p99 {q99:.1f} us, max {top:.0f} us"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--spin", type=float, default=100.0, help="busy-wait before each deadline, us")
    args = ap.parse_args()
    cpus = sorted(os.sched_getaffinity(0))
    loop_cpu = cpus[-1]
    ctx = mp.get_context("spawn")

    solo = ctx.Value("d", 0.0)
    p = ctx.Process(target=_burn, args=(cpus[0], 3.0, 0, solo))
    p.start()
    p.join()
    print(f"machine: {len(cpus)} CPUs; the loop on CPU {loop_cpu}; one busy loop alone: "
          f"{solo.value / 1e6:.2f} M iterations/s")  # fmt: skip

    _report("idle", _deadline_loop(args.seconds, args.spin, loop_cpu))

    rates = [ctx.Value("d", 0.0) for _ in cpus]
    burners = [
        ctx.Process(target=_burn, args=(c, args.seconds + 2.0, 19, v), daemon=True)
        for c, v in zip(cpus, rates, strict=True)
    ]
    for b in burners:
        b.start()
    time.sleep(1.0)
    sat = _deadline_loop(args.seconds, args.spin, loop_cpu)
    for b in burners:
        b.join()
    _report("saturated", sat)
    got = ", ".join(
        f"CPU {c} {100 * v.value / max(solo.value, 1e-9):.0f} %" for c, v in zip(cpus, rates, strict=True)
    )
    print(f"           busy loops' work rate against one alone: {got} (CPU {loop_cpu}: beside the loop)")


if __name__ == "__main__":
    main()
