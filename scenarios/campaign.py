"""Campaigns: a scenario run over a grid or a Monte-Carlo sample of its parameters.

``cdpr sweep SCENARIO --param NAME=V1,V2,... [--random NAME=LOW:HIGH[:log] --samples N]
[--seeds K] [--out DIR] [--workers W] [--ray ADDRESS|auto] [--resume]``

What is swept
    Any name of the scenario's :class:`scenarios.parameters.ParameterSpace`: the robot
    file's values (``robot.platform.mass``, ``robot.effects.friction.coulomb``) and the
    scenario's declared parameters (``mu_scale`` of ``astsmc_vs_tsmc``).  Every name and
    every value is checked before anything runs; an unknown name is refused with the
    list of valid ones.

The plan (:func:`plan`)
    The points are the full factorial of the ``--param`` values (in the order given),
    crossed with ``--samples`` Monte-Carlo draws of the ``--random`` parameters (uniform,
    or log-uniform with ``:log``; the draw of sample ``s`` for parameter ``name`` comes
    from ``numpy.random.default_rng([seed, s, crc32(name)])``, so it does not depend on
    the executor, the other parameters or the order of the runs).  Each point runs
    ``--seeds K`` times with the seeds ``seed + k``, ``k = 0..K-1``: every point sees the
    same K noise realisations (common random numbers), so a difference between points is
    the parameters', and replicate 0 of a point reproduces ``cdpr scenario run --seed
    <seed>``.  Run ``i`` is point ``i // K``, replicate ``i % K``.

Executors (:class:`LocalPool`, :class:`RayCluster`)
    A local process pool (:class:`concurrent.futures.ProcessPoolExecutor`, spawn
    context) by default; Ray tasks when given a cluster address (or ``auto``: Ray's local
    instance -- the one ``ray start`` runs on this machine, else a new one).  Both call
    the same function, :func:`execute_run`, on the same plain-data run description and
    the robot file's data, so both give the same rows; only ``wall_time_s`` differs.
    Neither keeps more runs in flight than it has workers, so the progress and the
    estimate of the time left are honest and an interrupt loses little.

Results (:class:`ResultsFile`)
    ``DIR/results.parquet``: one row per run -- ``index``, ``run_id``, ``scenario``,
    ``robot``, ``seed``, ``param.<name>`` for every swept parameter, ``status`` (``ok``,
    ``error`` or ``timeout``), ``error`` (the exception and where it was raised),
    ``passed`` (the scenario's own criteria), ``wall_time_s`` and ``metric.<name>`` for
    every metric the scenario reports -- sorted by ``index``, with the campaign's
    definition in the file's metadata (key ``cdpr.campaign``).  The file is rewritten
    (atomically) as runs finish, at most once a second and at the end, so a campaign
    killed half-way leaves a readable file with what had finished.  A run that raises
    or exceeds ``--timeout`` is a row with its error; the campaign goes on.

Resume
    ``--resume`` reads the file, checks that it holds the same campaign (scenario,
    robot, parameters, samples, seeds, seed) and runs only what is not ``ok`` in it:
    finished runs are not recomputed; failed and timed-out ones are retried.

Summary (:func:`summarise`)
    ``DIR/summary.csv`` (per point: the parameter values, runs ok and the mean and
    standard deviation of every metric over the seeds), a table, one figure per swept
    parameter (``metrics_vs_<name>.png``: every metric over that parameter) and, for a
    scenario that declares its trade-off (:class:`scenarios.parameters.Pareto`), the
    Pareto front of the per-point means (``pareto.png``), the thesis's settings and the
    scenario's comparators marked.
"""

from __future__ import annotations

import argparse
import hashlib
import inspect
import itertools
import json
import math
import os
import signal
import threading
import time
import traceback
import zlib
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from multiprocessing import get_context
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from cdpr.arguments import EXIT_FAILED, UsageError
from cdpr.config import RobotConfig, load_robot, robot_from_dict
from scenarios.parameters import (
    ROBOT_PREFIX,
    ParameterError,
    ParameterSpace,
    Value,
    apply_robot_parameters,
)

if TYPE_CHECKING:
    from rich.console import Console

__all__ = [
    "CampaignError",
    "Range",
    "CampaignSpec",
    "RunSpec",
    "Plan",
    "plan",
    "execute_run",
    "Executor",
    "LocalPool",
    "RayCluster",
    "ResultsFile",
    "CampaignOutcome",
    "Summary",
    "run_campaign",
    "summarise",
    "pareto_front",
    "add_parser",
]

RESULTS = "results.parquet"
METADATA_KEY = b"cdpr.campaign"
STATUSES = ("ok", "error", "timeout")
_FILE_VERSION = 1


class CampaignError(ValueError):
    """A campaign that cannot run as asked (bad definition, an existing results file, ...)."""


# --- the definition ---------------------------------------------------------------------------
@dataclass(frozen=True)
class Range:
    """The Monte-Carlo range of a ``--random`` parameter: uniform in ``[low, high]``
    (integers inclusive for an integer parameter), log-uniform with ``log``."""

    low: float
    high: float
    log: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.low) and math.isfinite(self.high)) or self.high < self.low:
            raise CampaignError(f"range {self.low}:{self.high}: needs finite LOW <= HIGH")
        if self.log and self.low <= 0:
            raise CampaignError(f"range {self.low}:{self.high}:log: a log range needs LOW > 0")

    @classmethod
    def parse(cls, name: str, text: str) -> Range:
        """``LOW:HIGH`` or ``LOW:HIGH:log``."""
        parts = text.split(":")
        if len(parts) not in (2, 3) or (len(parts) == 3 and parts[2] != "log"):
            raise CampaignError(f"--random {name}: expected LOW:HIGH or LOW:HIGH:log, got {text!r}")
        try:
            low, high = float(parts[0]), float(parts[1])
        except ValueError:
            raise CampaignError(f"--random {name}: LOW and HIGH must be numbers, got {text!r}") from None
        try:
            return cls(low, high, len(parts) == 3)
        except CampaignError as e:
            raise CampaignError(f"--random {name}: {e}") from None

    def draw(self, rng: np.random.Generator, kind: type) -> float | int:
        """One value, as ``kind`` (``int`` or ``float``)."""
        if kind is int:
            if self.log:
                return int(round(math.exp(rng.uniform(math.log(self.low), math.log(self.high)))))
            return int(rng.integers(math.ceil(self.low), math.floor(self.high) + 1))
        if self.log:
            return float(math.exp(rng.uniform(math.log(self.low), math.log(self.high))))
        return float(rng.uniform(self.low, self.high))


@dataclass(frozen=True)
class CampaignSpec:
    """What to run.

    Attributes
    ----------
    scenario : registered scenario name
    robot : preset or robot file (``None``: the scenario's default robot)
    grid : ``(name, values)`` pairs, the full factorial, in this order
    random : ``(name, range)`` pairs drawn ``samples`` times
    samples : Monte-Carlo samples per grid point (1 without ``random``)
    seeds : replicates per point; replicate ``k`` runs with ``seed + k``
    seed : the campaign's seed
    timeout_s : per-run limit in s (``None``: none); a run over it is a ``timeout`` row
    """

    scenario: str
    robot: str | None = None
    grid: tuple[tuple[str, tuple[Value, ...]], ...] = ()
    random: tuple[tuple[str, Range], ...] = ()
    samples: int = 1
    seeds: int = 1
    seed: int = 0
    timeout_s: float | None = None

    def __post_init__(self) -> None:
        if self.seeds < 1:
            raise CampaignError(f"--seeds: must be >= 1, got {self.seeds}")
        if self.samples < 1:
            raise CampaignError(f"--samples: must be >= 1, got {self.samples}")
        if self.samples > 1 and not self.random:
            raise CampaignError("--samples: needs at least one --random parameter")
        if self.timeout_s is not None and not (math.isfinite(self.timeout_s) and self.timeout_s > 0):
            raise CampaignError(f"--timeout: must be > 0 s, got {self.timeout_s}")
        names = [n for n, _ in self.grid] + [n for n, _ in self.random]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise CampaignError(f"parameter given more than once: {', '.join(dup)}")
        for name, values in self.grid:
            if not values:
                raise CampaignError(f"--param {name}: no values")

    @property
    def names(self) -> list[str]:
        """The swept parameters: grid first, then random, in the order given."""
        return [n for n, _ in self.grid] + [n for n, _ in self.random]

    def definition(self) -> dict[str, Any]:
        """The JSON-ready definition (what a resumed campaign must match; no timeout)."""
        return {
            "scenario": self.scenario,
            "robot": self.robot,
            "grid": [[n, list(v)] for n, v in self.grid],
            "random": [[n, [r.low, r.high, r.log]] for n, r in self.random],
            "samples": self.samples,
            "seeds": self.seeds,
            "seed": self.seed,
        }


@dataclass(frozen=True)
class RunSpec:
    """One run: plain data, the same for every executor.

    ``params`` holds the values of the swept parameters (``robot.`` paths and scenario
    parameters), ``seed`` the run's seed, ``point`` the index of its parameter point.
    """

    index: int
    run_id: str
    point: int
    scenario: str
    robot: str
    params: dict[str, Value]
    seed: int
    timeout_s: float | None = None


@dataclass(frozen=True)
class Plan:
    """A checked campaign: the robot, its parameter space, the points and the runs."""

    spec: CampaignSpec
    robot: RobotConfig
    space: ParameterSpace
    points: list[dict[str, Value]]
    runs: list[RunSpec]

    @property
    def robot_data(self) -> dict[str, Any]:
        """The robot file's data the workers rebuild the robot from."""
        return self.robot.model_dump()

    def metadata(self) -> dict[str, Any]:
        """What the results file records about the campaign."""
        return {
            "version": _FILE_VERSION,
            "definition": self.spec.definition(),
            "robot_name": self.robot.name,
            "robot_digest": _digest(self.robot_data),
            "runs": len(self.runs),
            "parameters": self.spec.names,
        }


def _digest(obj: Any) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, default=str).encode()).hexdigest()[:16]


def plan(spec: CampaignSpec, robot: RobotConfig | None = None) -> Plan:
    """Check ``spec`` and lay out its runs; nothing runs.

    ``robot`` overrides ``spec.robot`` (else the preset or file it names, else the
    scenario's default robot).  Raises :class:`scenarios.parameters.ParameterError`
    for an unknown parameter (listing the valid names) or a value that does not fit
    (naming the parameter and the reason, for robot values the robot file's), and
    :class:`CampaignError` / :class:`KeyError` for an unknown scenario.
    """
    from scenarios.runner import get

    sc = get(spec.scenario)
    if robot is None:
        robot = load_robot(spec.robot or sc.default_robot)
    space = ParameterSpace.of(sc, robot)
    takes_params = "params" in inspect.signature(sc.run).parameters
    for name in spec.names:
        space.kind(name)  # unknown names first, all before any value
        if not name.startswith(ROBOT_PREFIX) and not takes_params:
            raise ParameterError(f"{name}: scenario '{sc.name}' takes no parameters of its own")
    grid: list[tuple[str, tuple[Value, ...]]] = []
    for name, values in spec.grid:
        grid.append((name, tuple(space.check(name, v) for v in values)))
    for name, rng_ in spec.random:
        kind = space.kind(name)
        if kind not in (int, float):
            raise ParameterError(f"--random {name}: needs a numeric parameter, {name} is {kind.__name__}")
        for bound in (rng_.low, rng_.high):
            space.check(name, int(bound) if kind is int and bound == int(bound) else bound)
    draws: list[dict[str, Value]] = []
    for s in range(spec.samples):
        d: dict[str, Value] = {}
        for name, rng_ in spec.random:
            gen = np.random.default_rng([spec.seed, s, zlib.crc32(name.encode())])
            d[name] = space.check(name, rng_.draw(gen, space.kind(name)))
        draws.append(d)
    combos = itertools.product(*(values for _, values in grid)) if grid else iter([()])
    points: list[dict[str, Value]] = []
    for combo in combos:
        base = dict(zip((n for n, _ in grid), combo, strict=True))
        for d in draws:
            points.append({**base, **d})
    robot_name = robot.name
    digest = _digest(robot.model_dump())
    runs: list[RunSpec] = []
    checked: set[str] = set()
    for p_index, point in enumerate(points):
        changes, _ = space.split(point)
        key = json.dumps(changes, sort_keys=True)
        if changes and key not in checked:  # the robot validates with this combination
            apply_robot_parameters(robot, changes)
            checked.add(key)
        for k in range(spec.seeds):
            seed = spec.seed + k
            rid = _digest({"scenario": sc.name, "robot": digest, "params": point, "seed": seed})
            runs.append(
                RunSpec(len(runs), rid, p_index, sc.name, robot_name, dict(point), seed, spec.timeout_s)
            )
    # the checked values (``0.10`` and ``0.1`` are one campaign for --resume)
    spec = replace(spec, grid=tuple(grid))
    return Plan(spec, robot, space, points, runs)


# --- one run (in a worker) ----------------------------------------------------------------------
class RunTimeout(BaseException):
    """Raised inside a run that exceeds its time limit (a BaseException, so that a
    scenario's own ``except Exception`` does not swallow it)."""


class _Deadline:
    """``SIGALRM`` after ``seconds`` in the main thread (the pool's and Ray's workers run
    tasks there); elsewhere, or without ``setitimer``, no limit is enforced."""

    def __init__(self, seconds: float | None) -> None:
        self.seconds = seconds
        self.active = False
        self._old: Any = None

    def __enter__(self) -> _Deadline:
        if (
            self.seconds is not None
            and hasattr(signal, "setitimer")
            and threading.current_thread() is threading.main_thread()
        ):

            def fire(signum: int, frame: FrameType | None) -> None:
                raise RunTimeout(f"timed out after {self.seconds:g} s")

            self._old = signal.signal(signal.SIGALRM, fire)
            signal.setitimer(signal.ITIMER_REAL, self.seconds)
            self.active = True
        return self

    def __exit__(self, *exc: object) -> None:
        if self.active:
            signal.setitimer(signal.ITIMER_REAL, 0)
            signal.signal(signal.SIGALRM, self._old)


def _where(exc: BaseException) -> str:
    tb = traceback.extract_tb(exc.__traceback__)
    if not tb:
        return ""
    f = tb[-1]
    parts = Path(f.filename).parts
    short = "/".join(parts[-2:]) if len(parts) >= 2 else f.filename
    return f" (at {short}:{f.lineno})"


def _row(run: RunSpec) -> dict[str, Any]:
    row: dict[str, Any] = {
        "index": run.index, "run_id": run.run_id, "scenario": run.scenario, "robot": run.robot,
        "seed": run.seed,
    }  # fmt: skip
    for k, v in run.params.items():
        row[f"param.{k}"] = v
    return row


def failed_row(run: RunSpec, status: str, error: str, wall_time_s: float = math.nan) -> dict[str, Any]:
    """The row of a run that did not produce metrics."""
    row = _row(run)
    row.update(status=status, error=error, passed=None, wall_time_s=wall_time_s)
    return row


def execute_run(run: RunSpec, robot_data: Mapping[str, Any]) -> dict[str, Any]:
    """Run ``run`` on the robot described by ``robot_data``; return its row.

    Never raises for a failure of the run itself: an exception becomes a row with
    ``status`` ``error`` and the exception's type, message and place; exceeding
    ``run.timeout_s`` a row with ``status`` ``timeout``.  The executors call this.
    """
    from scenarios.runner import get

    t0 = time.perf_counter()
    try:
        with _Deadline(run.timeout_s):
            sc = get(run.scenario)
            robot = robot_from_dict(dict(robot_data), f"robot of campaign run {run.index}")
            changes = {k: v for k, v in run.params.items() if k.startswith(ROBOT_PREFIX)}
            scenario_params = {k: v for k, v in run.params.items() if not k.startswith(ROBOT_PREFIX)}
            robot = apply_robot_parameters(robot, changes)
            if scenario_params:
                res = sc.run(robot, run.seed, None, params=scenario_params)  # type: ignore[call-arg]
            else:
                res = sc.run(robot, run.seed, None)
    except RunTimeout as e:
        return failed_row(run, "timeout", str(e), time.perf_counter() - t0)
    except Exception as e:  # a failed run is a row, not the end of the campaign
        return failed_row(run, "error", f"{type(e).__name__}: {e}{_where(e)}", time.perf_counter() - t0)
    row = _row(run)
    row.update(status="ok", error="", passed=bool(res.passed), wall_time_s=time.perf_counter() - t0)
    for k, v in res.metrics.items():
        row[f"metric.{k}"] = float(v)
    return row


# --- executors ----------------------------------------------------------------------------------
class Executor(Protocol):
    """Runs :func:`execute_run` over runs and yields the rows as they finish."""

    name: str

    def results(self, runs: Sequence[RunSpec], robot_data: Mapping[str, Any]) -> Iterator[dict[str, Any]]:
        """The rows of ``runs``, in the order they finish."""
        ...


_CRASH_STRIKES = 2  # a run in flight when the pool broke this often is recorded as failed


def _warm_up() -> None:
    """Import the scenarios once per worker process (not inside the first run's wall time)."""
    from scenarios.runner import scenarios

    scenarios()


class LocalPool:
    """A local process pool of ``workers`` processes (spawn context).

    A worker process that dies (a crash, the out-of-memory killer) breaks a
    :class:`~concurrent.futures.ProcessPoolExecutor`: the pool is then restarted and the
    runs that were in flight are retried; one that was in flight at two breaks is
    recorded as an ``error`` row.
    """

    name = "local"

    def __init__(self, workers: int | None = None) -> None:
        w = (os.cpu_count() or 1) if workers is None else workers
        if w < 1:
            raise CampaignError(f"--workers: must be >= 1, got {w}")
        self.workers = w

    def results(self, runs: Sequence[RunSpec], robot_data: Mapping[str, Any]) -> Iterator[dict[str, Any]]:
        """See :class:`Executor`."""
        pending = deque(runs)
        strikes: dict[int, int] = {}
        data = dict(robot_data)
        dead_pools = 0  # pools in a row that broke before finishing any run
        while pending:
            finished = 0
            pool = ProcessPoolExecutor(
                max_workers=self.workers, mp_context=get_context("spawn"), initializer=_warm_up
            )
            inflight: dict[Future[dict[str, Any]], RunSpec] = {}
            broken = False
            try:
                while pending or inflight:
                    while pending and not broken and len(inflight) < self.workers:
                        r = pending.popleft()
                        inflight[pool.submit(execute_run, r, data)] = r
                    if not inflight:
                        break
                    done, _ = wait(inflight, return_when=FIRST_COMPLETED)
                    for f in sorted(done, key=lambda f: inflight[f].index):
                        r = inflight.pop(f)
                        try:
                            row = f.result()
                        except BrokenProcessPool as e:
                            broken = True
                            strikes[r.index] = strikes.get(r.index, 0) + 1
                            if strikes[r.index] >= _CRASH_STRIKES:
                                yield failed_row(r, "error", f"worker process died: {e}")
                            else:
                                pending.appendleft(r)
                            continue
                        finished += 1
                        yield row
                    if broken and not inflight:
                        break
            finally:
                pool.shutdown(wait=not broken, cancel_futures=True)
            dead_pools = dead_pools + 1 if broken and finished == 0 else 0
            if dead_pools >= 3:
                raise CampaignError(
                    "the local worker processes die before finishing any run (three pools in a row); "
                    "when calling run_campaign from a script, guard it with if __name__ == '__main__'"
                )


class RayCluster:
    """Ray tasks on the cluster at ``address``, or ``"auto"``: Ray's local instance.

    Joins Ray if this process is already connected (``ray.is_initialized()``), else
    ``ray.init(address=...)`` and shuts down again afterwards.  ``workers`` caps the
    runs in flight (default: the cluster's CPUs).  The cluster's nodes need this
    package installed, as the workers import :mod:`scenarios`.
    """

    name = "ray"

    def __init__(self, address: str = "auto", workers: int | None = None) -> None:
        if workers is not None and workers < 1:
            raise CampaignError(f"--workers: must be >= 1, got {workers}")
        self.address = address
        self.workers = workers

    def results(self, runs: Sequence[RunSpec], robot_data: Mapping[str, Any]) -> Iterator[dict[str, Any]]:
        """See :class:`Executor`."""
        try:
            import ray
        except ImportError:
            raise CampaignError("--ray needs Ray: pip install 'cdpr[ray]'") from None
        started = False
        if not ray.is_initialized():
            address = None if self.address == "auto" else self.address
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
            started = True
        inflight: dict[Any, RunSpec] = {}
        try:
            task = ray.remote(num_cpus=1, max_retries=_CRASH_STRIKES - 1)(execute_run)
            data: Any = ray.put(dict(robot_data))
            cap = self.workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
            pending = deque(runs)
            while pending or inflight:
                while pending and len(inflight) < cap:
                    r = pending.popleft()
                    inflight[task.remote(r, data)] = r
                ready, _ = ray.wait(list(inflight), num_returns=1)
                for ref in ready:
                    r = inflight.pop(ref)
                    try:
                        yield ray.get(ref)
                    except ray.exceptions.RayError as e:  # the worker died
                        yield failed_row(r, "error", f"{type(e).__name__}: {e}".splitlines()[0])
        finally:
            for ref in inflight:
                ray.cancel(ref, force=True)
            if started:
                ray.shutdown()


# --- the results file ---------------------------------------------------------------------------
_FIXED: list[tuple[str, str]] = [
    ("index", "int64"), ("run_id", "string"), ("scenario", "string"), ("robot", "string"),
    ("seed", "int64"),
]  # fmt: skip
_STATUS: list[tuple[str, str]] = [
    ("status", "string"), ("error", "string"), ("passed", "bool"), ("wall_time_s", "float64"),
]  # fmt: skip


class ResultsFile:
    """``results.parquet`` of a campaign: rows by run id, rewritten atomically.

    ``metadata`` (the campaign's, :meth:`Plan.metadata`) goes into the file's schema
    metadata; ``param_types`` gives each ``param.`` column's type.
    """

    def __init__(
        self, path: Path, metadata: Mapping[str, Any], param_types: Mapping[str, type],
        flush_interval_s: float = 1.0,
    ) -> None:  # fmt: skip
        self.path = Path(path)
        self.metadata = dict(metadata)
        self.param_types = dict(param_types)
        self.flush_interval_s = flush_interval_s
        self.rows: dict[str, dict[str, Any]] = {}
        self._last_flush = -math.inf
        self._dirty = False

    @staticmethod
    def read(path: Path) -> tuple[dict[str, Any], list[dict[str, Any]]]:
        """The metadata and the rows of an existing file."""
        import pyarrow.parquet as pq

        table = pq.read_table(path)
        meta = table.schema.metadata or {}
        if METADATA_KEY not in meta:
            raise CampaignError(f"{path}: not a campaign results file (no {METADATA_KEY.decode()} metadata)")
        return json.loads(meta[METADATA_KEY]), table.to_pylist()

    def add(self, row: Mapping[str, Any]) -> None:
        """Record ``row`` (replacing an earlier row of the same run); write if due."""
        self.rows[str(row["run_id"])] = dict(row)
        self._dirty = True
        if time.monotonic() - self._last_flush >= self.flush_interval_s:
            self.flush()

    def sorted_rows(self) -> list[dict[str, Any]]:
        """The rows in run order."""
        return sorted(self.rows.values(), key=lambda r: int(r["index"]))

    def flush(self) -> None:
        """Write the file now (to a temporary file, then renamed over the old one)."""
        import pyarrow as pa
        import pyarrow.parquet as pq

        rows = self.sorted_rows()
        metrics = list(dict.fromkeys(k for r in rows for k in r if k.startswith("metric.")))
        kinds = {bool: pa.bool_(), int: pa.int64(), float: pa.float64(), str: pa.string()}
        fields = [pa.field(n, t) for n, t in _FIXED]
        fields += [pa.field(f"param.{n}", kinds[t]) for n, t in self.param_types.items()]
        fields += [pa.field(n, t) for n, t in _STATUS]
        fields += [pa.field(m, pa.float64()) for m in metrics]
        columns = {f.name: [r.get(f.name) for r in rows] for f in fields}
        meta = {METADATA_KEY: json.dumps(self.metadata).encode()}
        table = pa.Table.from_pydict(columns, schema=pa.schema(fields, metadata=meta))
        tmp = self.path.with_name(self.path.name + ".tmp")
        pq.write_table(table, tmp)
        os.replace(tmp, self.path)
        self._last_flush = time.monotonic()
        self._dirty = False

    def close(self) -> None:
        """Write what is not yet written."""
        if self._dirty or not self.path.exists():
            self.flush()


# --- the campaign -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Summary:
    """Per-point aggregates and the figures of a campaign.

    ``points`` holds per point: ``point``, the parameter values, ``runs``, ``ok``, and
    ``mean.<metric>`` / ``std.<metric>`` over its ok runs; ``front`` the points on the
    Pareto front (when the scenario declares its trade-off); ``reference`` the point of
    the thesis's settings (``None`` when not in the campaign).
    """

    points: list[dict[str, Any]]
    metrics: list[str]
    front: list[int] = field(default_factory=list)
    reference: int | None = None
    figures: list[str] = field(default_factory=list)
    csv: str = ""


@dataclass(frozen=True)
class CampaignOutcome:
    """What :func:`run_campaign` did.

    ``executed`` runs ran now, ``skipped`` were already ``ok`` in the file (resume);
    ``ok`` and ``failed`` count the file's rows at the end; ``runs_per_s`` is
    ``executed / wall_time_s``.
    """

    results: Path
    total: int
    executed: int
    skipped: int
    ok: int
    failed: int
    wall_time_s: float
    executor: str
    summary: Summary | None = None

    @property
    def runs_per_s(self) -> float:
        """Runs executed per second of wall time."""
        return self.executed / self.wall_time_s if self.wall_time_s > 0 else math.nan


def _check_resumable(meta: Mapping[str, Any], p: Plan, path: Path) -> None:
    want = p.metadata()
    for key in ("definition", "robot_digest"):
        if meta.get(key) != want[key]:
            what = "the robot file's values differ" if key == "robot_digest" else "its definition differs"
            raise CampaignError(
                f"{path} holds a different campaign ({what}: {meta.get(key)} there, "
                f"{want[key]} now); choose another --out or run the same campaign"
            )


def run_campaign(
    p: Plan,
    out: Path,
    executor: Executor | None = None,
    *,
    resume: bool = False,
    progress: bool = False,
    summary: bool = True,
    console: Console | None = None,
    flush_interval_s: float = 1.0,
) -> CampaignOutcome:
    """Run the plan ``p`` into the directory ``out``.

    Without ``resume`` an existing results file is an error (so nothing is overwritten);
    with it, runs already ``ok`` there are skipped.  ``progress`` shows a progress bar
    (runs done, failed, time left) on ``console`` (default: stderr).  ``summary`` writes
    the summary and figures at the end (:func:`summarise`).  On an interrupt the file is
    written before the exception propagates.
    """
    executor = executor or LocalPool()
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / RESULTS
    param_types = {n: p.space.kind(n) for n in p.spec.names}
    rf = ResultsFile(path, p.metadata(), param_types, flush_interval_s)
    if path.exists():
        if not resume:
            raise CampaignError(f"{path} exists: pass --resume to continue that campaign, or another --out")
        meta, rows = ResultsFile.read(path)
        _check_resumable(meta, p, path)
        known = {r.run_id for r in p.runs}
        for row in rows:
            if row["run_id"] in known:
                rf.rows[row["run_id"]] = row
    done = {rid for rid, r in rf.rows.items() if r.get("status") == "ok"}
    todo = [r for r in p.runs if r.run_id not in done]
    t0 = time.perf_counter()
    bar = _Progress(len(p.runs), len(done), p.spec.scenario, executor.name, console) if progress else None
    results = executor.results(todo, p.robot_data) if todo else iter(())
    try:
        for row in results:
            rf.add(row)
            if bar is not None:
                bar.advance(row["status"] != "ok")
    finally:
        close = getattr(results, "close", None)
        if close is not None:  # stop the executor now, not when the traceback is freed
            close()
        rf.close()
        if bar is not None:
            bar.stop()
    wall = time.perf_counter() - t0
    rows = rf.sorted_rows()
    ok = sum(r["status"] == "ok" for r in rows)
    summ = summarise(p, rows, out) if summary else None
    return CampaignOutcome(
        path, len(p.runs), len(todo), len(done), ok, len(rows) - ok, wall, executor.name, summ
    )


class _Progress:
    """A rich progress bar: runs done of all, failed, elapsed, estimated time left."""

    def __init__(self, total: int, done: int, scenario: str, executor: str, console: Console | None) -> None:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.failed = 0
        self.progress = Progress(
            TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
            TextColumn("failed [red]{task.fields[failed]}"), TimeElapsedColumn(), TextColumn("left"),
            TimeRemainingColumn(), console=console or Console(stderr=True), speed_estimate_period=600.0,
        )  # fmt: skip
        self.task = self.progress.add_task(
            f"sweep {scenario} ({executor})", total=total, completed=done, failed=0
        )
        self.progress.start()

    def advance(self, failed: bool) -> None:
        self.failed += failed
        self.progress.update(self.task, advance=1, failed=self.failed)

    def stop(self) -> None:
        self.progress.stop()


# --- summary ------------------------------------------------------------------------------------
def pareto_front(x: Sequence[float], y: Sequence[float]) -> list[int]:
    """Indices of the points not dominated when minimising both ``x`` and ``y``
    (non-finite points are never on it), in order of increasing ``x``."""
    idx = [i for i in range(len(x)) if math.isfinite(x[i]) and math.isfinite(y[i])]
    front = []
    for i in idx:
        dominated = any(x[j] <= x[i] and y[j] <= y[i] and (x[j] < x[i] or y[j] < y[i]) for j in idx if j != i)
        if not dominated:
            front.append(i)
    return sorted(front, key=lambda i: (x[i], y[i]))


def _label(point: Mapping[str, Any], names: Sequence[str]) -> str:
    return ", ".join(f"{n.removeprefix(ROBOT_PREFIX)}={_fmt(point[n])}" for n in names)


def _fmt(v: Any) -> str:
    return f"{v:.4g}" if isinstance(v, float) else str(v)


def summarise(p: Plan, rows: Sequence[Mapping[str, Any]], out: Path | None) -> Summary:
    """Aggregate ``rows`` per point; with ``out``, write ``summary.csv`` and the figures."""
    names = p.spec.names
    metrics = list(
        dict.fromkeys(k.removeprefix("metric.") for r in rows for k in r if k.startswith("metric."))
    )
    by_point: dict[int, list[Mapping[str, Any]]] = {}
    for r in rows:
        by_point.setdefault(int(r["index"]) // p.spec.seeds, []).append(r)
    points: list[dict[str, Any]] = []
    for i, values in enumerate(p.points):
        rs = by_point.get(i, [])
        oks = [r for r in rs if r.get("status") == "ok"]
        d: dict[str, Any] = {"point": i, **values, "runs": len(rs), "ok": len(oks)}
        for m in metrics:
            vals = np.array([r.get(f"metric.{m}") for r in oks if r.get(f"metric.{m}") is not None], float)
            d[f"mean.{m}"] = float(vals.mean()) if vals.size else math.nan
            d[f"std.{m}"] = float(vals.std()) if vals.size > 1 else (0.0 if vals.size else math.nan)
        points.append(d)
    pareto = p.space.pareto
    front: list[int] = []
    if pareto is not None and pareto.x in metrics and pareto.y in metrics:
        front = pareto_front([q[f"mean.{pareto.x}"] for q in points], [q[f"mean.{pareto.y}"] for q in points])
    ref_values = {n: p.space.reference(n) for n in names}
    reference = next((q["point"] for q in points if all(q[n] == ref_values[n] for n in names)), None)
    figures: list[str] = []
    csv = ""
    if out is not None:
        out = Path(out)
        csv = str(_write_csv(points, out / "summary.csv"))
        if rows:
            for n in names:
                figures.append(str(_plot_metrics(p, rows, points, n, metrics, out)))
            if pareto is not None and front:
                figures.append(str(_plot_pareto(p, rows, points, front, reference, out)))
    return Summary(points, metrics, front, reference, figures, csv)


def _write_csv(points: Sequence[Mapping[str, Any]], path: Path) -> Path:
    import csv

    cols = list(dict.fromkeys(k for q in points for k in q))
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for q in points:
            w.writerow({k: (_fmt(v) if isinstance(v, float) else v) for k, v in q.items()})
    return path


def _numeric(values: Iterable[Any]) -> bool:
    return all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)


def _log_scale(values: Sequence[float]) -> bool:
    vals = [v for v in values if math.isfinite(v)]
    return bool(vals) and min(vals) > 0 and max(vals) / min(vals) >= 20


def _plot_metrics(
    p: Plan, rows: Sequence[Mapping[str, Any]], points: Sequence[Mapping[str, Any]], name: str,
    metrics: Sequence[str], out: Path,
) -> Path:  # fmt: skip
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    oks = [r for r in rows if r.get("status") == "ok"]
    xs_all = [r[f"param.{name}"] for r in oks]
    numeric = _numeric(xs_all + [q[name] for q in points])
    cats = list(dict.fromkeys(str(q[name]) for q in points))

    def pos(v: Any) -> float:
        return float(v) if numeric else float(cats.index(str(v)))

    ncol = min(3, max(1, len(metrics)))
    nrow = max(1, math.ceil(len(metrics) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, 3.4 * nrow), squeeze=False)
    grid_values = dict(p.spec.grid).get(name)
    for ax, m in zip(axes.flat, metrics, strict=False):
        xs = [pos(r[f"param.{name}"]) for r in oks if r.get(f"metric.{m}") is not None]
        ys = [r[f"metric.{m}"] for r in oks if r.get(f"metric.{m}") is not None]
        ax.plot(xs, ys, "o", ms=3, alpha=0.35, color="tab:blue", label="runs")
        if grid_values is not None:  # the mean over everything else, per value
            ux = sorted({pos(v) for v in grid_values})
            my = [np.mean([y for x, y in zip(xs, ys, strict=True) if x == u] or [np.nan]) for u in ux]
            ax.plot(ux, my, "-", color="tab:red", lw=1.5, label="mean")
        if numeric and _log_scale(xs):
            ax.set_xscale("log")
        if _log_scale(ys):
            ax.set_yscale("log")
        if not numeric:
            ax.set_xticks(range(len(cats)), cats)
        ax.set_title(m, fontsize=9)
        ax.set_xlabel(name, fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in list(axes.flat)[len(metrics) :]:
        ax.set_visible(False)
    if axes.flat[0].get_legend_handles_labels()[0]:
        axes.flat[0].legend(fontsize=7)
    fig.suptitle(f"{p.spec.scenario} on {p.robot.name}: metrics over {name} ({len(oks)} runs ok)")
    fig.tight_layout()
    safe = name.replace("/", "_").replace(".", "_")
    path = out / f"metrics_vs_{safe}.png"
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _plot_pareto(
    p: Plan, rows: Sequence[Mapping[str, Any]], points: Sequence[Mapping[str, Any]], front: Sequence[int],
    reference: int | None, out: Path,
) -> Path:  # fmt: skip
    """Every point (left) and the neighbourhood of the front (right): the front, the
    thesis's settings (a star) and the comparators (triangles)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    par = p.space.pareto
    assert par is not None
    names = p.spec.names
    oks = [r for r in rows if r.get("status") == "ok"]
    runs = [
        (r[f"metric.{par.x}"], r[f"metric.{par.y}"])
        for r in oks
        if r.get(f"metric.{par.x}") is not None and r.get(f"metric.{par.y}") is not None
    ]
    mx = np.array([q[f"mean.{par.x}"] for q in points])
    my = np.array([q[f"mean.{par.y}"] for q in points])
    comps = []
    for label, cx, cy in par.comparators:
        vx = [r[f"metric.{cx}"] for r in oks if r.get(f"metric.{cx}") is not None]
        vy = [r[f"metric.{cy}"] for r in oks if r.get(f"metric.{cy}") is not None]
        if vx and vy:
            comps.append((label, float(np.mean(vx)), float(np.mean(vy))))
    # points at the same place share one label
    labels: dict[tuple[float, float], list[str]] = {}
    for i, q in enumerate(points):
        if math.isfinite(mx[i]) and math.isfinite(my[i]):
            labels.setdefault((float(mx[i]), float(my[i])), []).append(_label(q, names))
    fig, axes = plt.subplots(1, 2, figsize=(14, 6.2))
    for k, ax in enumerate(axes):
        if runs:
            ax.plot(*zip(*runs, strict=True), ".", color="0.7", ms=4, label="runs (every seed)")
        ax.plot(mx, my, "o", color="tab:blue", ms=6, label="points (mean over seeds)")
        fx, fy = mx[list(front)], my[list(front)]
        ax.step(fx, fy, "-", where="post", color="tab:red", lw=1.2)
        ax.plot(fx, fy, "o", color="tab:red", ms=7, label="Pareto front")
        if reference is not None:
            ax.plot(mx[reference], my[reference], "*", color="gold", mec="k", ms=18, zorder=5,
                    label=f"thesis settings ({_label(points[reference], names)})")  # fmt: skip
        for c_label, c_x, c_y in comps:
            ax.plot(c_x, c_y, "^", color="tab:green", mec="k", ms=11, label=f"{c_label} (mean)")
        xs = list(mx) + [c[1] for c in comps]
        ys = list(my) + [c[2] for c in comps]
        if k == 1:  # zoom: the front, the thesis point and the comparators, padded
            near = list(front) + ([reference] if reference is not None else [])
            zx = [mx[i] for i in near] + [c[1] for c in comps]
            zy = [my[i] for i in near] + [c[2] for c in comps]
            x0, x1, y0, y1 = min(zx), max(zx), min(zy), max(zy)
            px, py = 0.15 * (x1 - x0 or abs(x1) or 1.0), 0.15 * (y1 - y0 or abs(y1) or 1.0)
            ax.set_xlim(x0 - px, x1 + px)
            ax.set_ylim(y0 - py, y1 + py)
            ax.set_title("near the front", fontsize=10)
        else:
            if _log_scale(xs):
                ax.set_xscale("log")
            if _log_scale(ys):
                ax.set_yscale("log")
            ax.set_title("all points", fontsize=10)
        if len(labels) <= 30 or k == 1:
            for (x, y), texts in labels.items():
                ax.annotate("; ".join(texts), (x, y), fontsize=7, xytext=(4, 4), textcoords="offset points",
                            annotation_clip=True)  # fmt: skip
        ax.set_xlabel(par.x_label or par.x)
        ax.set_ylabel(par.y_label or par.y)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{p.spec.scenario} on {p.robot.name}: Pareto front over {', '.join(names)} "
                 f"({p.spec.seeds} seeds per point)", fontsize=11)  # fmt: skip
    fig.tight_layout()
    path = out / "pareto.png"
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


# --- command line -------------------------------------------------------------------------------
def add_parser(sub: Any) -> None:
    """Add ``sweep`` to the ``cdpr`` command's subparsers."""
    ps = sub.add_parser(
        "sweep",
        help="run a scenario over a grid or a Monte-Carlo sample of its parameters",
        description="A full-factorial (--param) and/or Monte-Carlo (--random, --samples) campaign of a "
        "scenario, every point with --seeds seeds, on a local process pool or a Ray cluster; one row "
        "per run in DIR/results.parquet, a summary and figures in DIR.",
    )  # fmt: skip
    ps.add_argument("scenario", help="scenario name (cdpr scenario list)")
    ps.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=V1,V2,...",
        help="grid values of a parameter (repeatable): a scenario parameter or robot.<path>",
    )
    ps.add_argument(
        "--random",
        action="append",
        default=[],
        metavar="NAME=LOW:HIGH[:log]",
        help="Monte-Carlo range of a parameter (repeatable), uniform or log-uniform",
    )
    ps.add_argument("--samples", type=int, default=None, help="Monte-Carlo samples (with --random)")
    ps.add_argument("--seeds", type=int, default=1, help="seeds per point: seed, seed+1, ... (default 1)")
    ps.add_argument("--seed", type=int, default=0, help="the campaign's first seed (default 0)")
    ps.add_argument("--robot", default=None, help="preset or YAML file (default: the scenario's)")
    ps.add_argument("--out", default=None, help="results directory (default: campaigns/SCENARIO)")
    ps.add_argument(
        "--workers",
        type=int,
        default=None,
        help="local processes (default: the CPUs), with --ray the runs in flight",
    )
    ps.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS|auto",
        help="run on the Ray cluster at ADDRESS, or auto: Ray's local instance",
    )
    ps.add_argument(
        "--resume", action="store_true", help="continue the campaign in --out: skip finished runs"
    )
    ps.add_argument(
        "--timeout", type=float, default=None, help="per-run limit in s (a timed-out run is a row)"
    )
    ps.add_argument("--list-parameters", action="store_true", help="list the sweepable parameters and exit")
    ps.add_argument("--json", action="store_true", help="print one JSON object as the last line")
    ps.set_defaults(func=cmd_sweep)  # fmt: skip


def _split_assignment(option: str, text: str) -> tuple[str, str]:
    name, sep, rest = text.partition("=")
    if not sep or not name.strip() or not rest.strip():
        raise CampaignError(f"{option}: expected NAME=VALUES, got {text!r}")
    return name.strip(), rest.strip()


def spec_from_args(args: argparse.Namespace) -> CampaignSpec:
    """The :class:`CampaignSpec` of parsed ``cdpr sweep`` arguments."""
    grid = []
    for text in args.param:
        name, values = _split_assignment("--param", text)
        vals = tuple(v.strip() for v in values.split(","))
        if any(v == "" for v in vals):
            raise CampaignError(f"--param {name}: empty value in {values!r}")
        grid.append((name, vals))
    random = []
    for text in args.random:
        name, rng_ = _split_assignment("--random", text)
        random.append((name, Range.parse(name, rng_)))
    if random and args.samples is None:
        raise CampaignError("--random needs --samples N")
    return CampaignSpec(
        args.scenario, args.robot, tuple(grid), tuple(random), args.samples or 1, args.seeds, args.seed,
        args.timeout,
    )  # fmt: skip


def _list_parameters(space: ParameterSpace, con: Console, as_json: bool) -> None:
    from rich.table import Table

    if as_json:
        print(json.dumps({
            "scenario": space.scenario,
            "parameters": {n: {"default": q.default, "description": q.description, "thesis": q.thesis}
                           for n, q in space.declared.items()},
            "robot": space.robot_patterns(),
        }))  # fmt: skip
        return
    t = Table(title=f"parameters of {space.scenario} on {space.robot.name}")
    t.add_column("name", style="bold")
    t.add_column("default", justify="right")
    t.add_column("description")
    for n, q in space.declared.items():
        t.add_row(n, _fmt(q.default), q.description + ("" if q.thesis is None else f" (thesis: {q.thesis})"))
    con.print(t)
    con.print("and the robot file's values: " + ", ".join(space.robot_patterns()))


def _print_summary(outcome: CampaignOutcome, p: Plan, con: Console) -> None:
    from rich.table import Table

    s = outcome.summary
    if s is None:
        return
    par = p.space.pareto
    shown = [m for m in ((par.x, par.y) if par else ()) if m in s.metrics] or s.metrics[:6]
    t = Table(title=f"{p.spec.scenario}: {outcome.ok} of {outcome.total} runs ok, mean over seeds")
    for n in p.spec.names:
        t.add_column(n, justify="right")
    t.add_column("ok", justify="right")
    for m in shown:
        t.add_column(m, justify="right")
    if s.front:
        t.add_column("front")
    rows = s.points if len(s.points) <= 50 else [s.points[i] for i in s.front] or s.points[:50]
    for q in rows:
        mark = ("★ " if q["point"] == s.reference else "") + ("✓" if q["point"] in s.front else "")
        cells = [_fmt(q[n]) for n in p.spec.names] + [f"{q['ok']}/{q['runs']}"]
        cells += [_fmt(q[f"mean.{m}"]) for m in shown]
        t.add_row(*cells, *([mark] if s.front else []))
    con.print(t)
    if s.reference is not None and s.front:
        con.print("★ the thesis's settings; ✓ on the Pareto front")
    for f in s.figures:
        con.print(f"figure: {f}")
    con.print(f"results: {outcome.results}  summary: {s.csv}")


def cmd_sweep(args: argparse.Namespace, con: Console) -> int:
    """``cdpr sweep``: see the module docstring.  Exit code 0 when every run is ok, 1
    when some failed, 2 for bad input (nothing runs), 130 when interrupted."""
    from rich.console import Console as RichConsole

    from scenarios.runner import get

    try:
        if args.list_parameters:
            sc = get(args.scenario)
            robot = load_robot(args.robot or sc.default_robot)
            _list_parameters(ParameterSpace.of(sc, robot), con, args.json)
            return 0
        spec = spec_from_args(args)
        the_plan = plan(spec)
        executor: Executor = (
            RayCluster(args.ray, args.workers) if args.ray is not None else LocalPool(args.workers)
        )
    except KeyError as e:
        raise UsageError(str(e.args[0])) from None
    except (CampaignError, ParameterError) as e:
        raise UsageError(str(e)) from None
    out = Path(args.out) if args.out else Path("campaigns") / spec.scenario
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out: {out} exists and is not a directory")
    err = RichConsole(stderr=True)
    err.print(
        f"sweep [bold]{spec.scenario}[/] on {the_plan.robot.name}: {len(the_plan.points)} points x "
        f"{spec.seeds} seeds = {len(the_plan.runs)} runs on {executor.name} -> {out}"
    )
    try:
        outcome = run_campaign(the_plan, out, executor, resume=args.resume, progress=True, console=err)
    except CampaignError as e:
        raise UsageError(str(e)) from None
    except KeyboardInterrupt:
        err.print(f"[bold red]interrupted[/]: finished runs are in {out / RESULTS}; continue with --resume")
        return 130
    s = outcome.summary
    if args.json:
        d: dict[str, Any] = {
            "scenario": spec.scenario, "robot": the_plan.robot.name, "results": str(outcome.results),
            "runs": outcome.total, "executed": outcome.executed, "skipped": outcome.skipped,
            "ok": outcome.ok, "failed": outcome.failed, "wall_time_s": outcome.wall_time_s,
            "runs_per_s": outcome.runs_per_s if outcome.executed else None, "executor": outcome.executor,
        }  # fmt: skip
        if s is not None:
            d["summary"] = s.csv
            d["figures"] = s.figures
            d["pareto_front"] = [_json_point(s.points[i], the_plan) for i in s.front]
            d["reference"] = None if s.reference is None else _json_point(s.points[s.reference], the_plan)
        print(json.dumps(d, allow_nan=False, default=str))
    else:
        _print_summary(outcome, the_plan, con)
        con.print(
            f"{outcome.executed} runs in {outcome.wall_time_s:.1f} s"
            + (f" ({outcome.runs_per_s:.3g} runs/s)" if outcome.executed else "")
            + (f", {outcome.skipped} already done" if outcome.skipped else "")
            + (f", [red]{outcome.failed} failed[/] (see the error column)" if outcome.failed else "")
        )
    return 0 if outcome.failed == 0 else EXIT_FAILED


def _json_point(q: Mapping[str, Any], p: Plan) -> dict[str, Any]:
    keys = list(p.spec.names) + ["ok"]
    par = p.space.pareto
    if par is not None:
        keys += [f"mean.{par.x}", f"mean.{par.y}"]
    return {k: (None if isinstance(q.get(k), float) and not math.isfinite(q[k]) else q.get(k)) for k in keys}


#: executors by name, for scripts (``benchmarks/campaign.py``)
EXECUTORS: dict[str, Callable[..., Executor]] = {"local": LocalPool, "ray": RayCluster}
