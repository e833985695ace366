"""Benchmark: campaign throughput of the local process pool (1 and 2 workers) and of Ray.

Runs the same campaign -- ``direct_torque`` (``--scenario``) over ``--runs`` torque
amplitudes, one seed each -- on :class:`scenarios.campaign.LocalPool` with 1 and 2
workers and on :class:`scenarios.campaign.RayCluster` (a local Ray instance with
``--ray-cpus`` CPUs, started before the clock runs; its start-up is printed apart), and
prints per executor the wall time, runs/s, the mean time of one run inside its worker
and the scaling efficiency ``rate(n) / (n rate(1))`` against the 1-worker pool.  The
wall times include starting the worker processes (spawn, imports), which a campaign of
a few runs feels and a long one does not.  ``--repeat R`` runs every campaign R times and
keeps the fastest (on a shared machine the others' load makes single timings noisy).
Also checks that every executor gave the same rows (wall times aside).

Run: ``python benchmarks/campaign.py [--runs N] [--repeat R] [--no-ray]``
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from scenarios.campaign import CampaignSpec, Executor, LocalPool, RayCluster, ResultsFile, plan, run_campaign


def _run(spec: CampaignSpec, executor: Executor) -> tuple[float, float, list[dict[str, Any]]]:
    with tempfile.TemporaryDirectory() as d:
        outcome = run_campaign(plan(spec), Path(d), executor, summary=False)
        _, rows = ResultsFile.read(Path(d) / "results.parquet")
    if outcome.failed:
        raise SystemExit(f"{outcome.failed} runs failed on {executor.name}: {rows[0].get('error')}")
    return outcome.wall_time_s, float(np.mean([r["wall_time_s"] for r in rows])), rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=24, help="runs per campaign (default 24)")
    ap.add_argument("--scenario", default="direct_torque")
    ap.add_argument("--param", default="torque_fraction", help="the swept parameter")
    ap.add_argument("--low", type=float, default=0.02)
    ap.add_argument("--high", type=float, default=0.1)
    ap.add_argument("--repeat", type=int, default=1, help="campaigns per executor; the fastest counts")
    ap.add_argument("--ray-cpus", type=int, default=2)
    ap.add_argument("--no-ray", action="store_true")
    args = ap.parse_args()
    values = tuple(f"{v:.6g}" for v in np.linspace(args.low, args.high, args.runs))
    spec = CampaignSpec(args.scenario, grid=((args.param, values),))
    print(f"campaign: {args.scenario} over {args.runs} values of {args.param}, 1 seed each")
    results: list[tuple[str, int, float, float]] = []
    reference: list[dict[str, Any]] | None = None

    def record(name: str, n: int, executor: Executor) -> None:
        nonlocal reference
        wall, per_run, rows = min((_run(spec, executor) for _ in range(args.repeat)), key=lambda t: t[0])
        same = [{k: v for k, v in r.items() if k != "wall_time_s"} for r in rows]
        if reference is None:
            reference = same
        elif same != reference:
            raise SystemExit(f"{name}: the rows differ from the 1-worker pool's")
        results.append((name, n, wall, per_run))

    record("local pool, 1 worker", 1, LocalPool(1))
    record("local pool, 2 workers", 2, LocalPool(2))
    if not args.no_ray:
        import ray

        t0 = time.perf_counter()
        ray.init(num_cpus=args.ray_cpus, include_dashboard=False, log_to_driver=False)
        print(f"ray.init (local instance, {args.ray_cpus} CPUs): {time.perf_counter() - t0:.1f} s")
        try:
            record(f"Ray, {args.ray_cpus} CPUs", args.ray_cpus, RayCluster("auto"))
        finally:
            ray.shutdown()
    base = args.runs / results[0][2]
    print(f"{'executor':<24}{'wall [s]':>10}{'runs/s':>10}{'per run [s]':>13}{'efficiency':>12}")
    for name, n, wall, per_run in results:
        rate = args.runs / wall
        print(f"{name:<24}{wall:>10.2f}{rate:>10.3f}{per_run:>13.3f}{rate / (n * base):>12.2f}")
    print("identical rows on every executor (wall times aside)")


if __name__ == "__main__":
    main()
