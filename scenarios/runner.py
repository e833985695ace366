"""The scenario registry and runner behind ``cdpr scenario list|run``.

A scenario is a named, runnable simulation experiment: it takes a robot, a seed and an
output directory, writes its figures (PNG) there and returns its metrics as a
:class:`ScenarioResult`, which serialises to the one JSON object the CLI prints.

A scenario that runs its loop through a drive takes the keyword ``drive`` (``"sim"``,
``"canopen"`` or a :class:`drivers.factory.DriveSpec`) and builds its drive with
:func:`drivers.factory.make_drive`; :meth:`Scenario.execute` passes the choice of
``cdpr scenario run --drive ...`` on, and refuses a CANopen drive for a scenario that
has none.
"""

from __future__ import annotations

import importlib
import inspect
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from cdpr.config import RobotConfig
from drivers.factory import DriveSpec

__all__ = ["Scenario", "ScenarioResult", "register", "scenarios", "get"]


@dataclass(frozen=True)
class ScenarioResult:
    """Outcome of a scenario run.

    Attributes
    ----------
    name : scenario name
    robot : robot name
    seed : random seed
    metrics : named figures (SI units, the unit in the key's suffix: ``_m``, ``_N``, ``_s``)
    figures : paths of the written PNG files
    passed : whether the scenario's own acceptance criteria hold
    notes : what the criteria are, in words
    """

    name: str
    robot: str
    seed: int
    metrics: dict[str, float]
    figures: list[str] = field(default_factory=list)
    passed: bool = True
    notes: str = ""

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready form: the metrics at the top level beside the bookkeeping."""
        out: dict[str, Any] = {"scenario": self.name, "robot": self.robot, "seed": self.seed}
        for k, v in self.metrics.items():
            out[k] = None if isinstance(v, float) and not math.isfinite(v) else v
        out["passed"] = self.passed
        out["figures"] = self.figures
        out["notes"] = self.notes
        return out


@dataclass(frozen=True)
class Scenario:
    """A registered scenario: ``run(robot, seed, out_dir[, drive=...]) -> ScenarioResult``.

    ``takes_drive`` says whether ``run`` accepts the keyword ``drive``.
    """

    name: str
    summary: str
    default_robot: str
    run: Callable[[RobotConfig, int, Path | None], ScenarioResult]
    takes_drive: bool = False

    def execute(
        self, robot: RobotConfig, seed: int, out: Path | None, drive: str | DriveSpec | None = None
    ) -> ScenarioResult:
        """Run with the drive choice ``drive`` (``None``: the robot file's ``drive.kind``, else sim).

        Raises :class:`ValueError` when a CANopen drive is asked explicitly of a
        scenario that does not run through a drive (a robot file's ``drive.kind`` does
        not stop such a scenario: it has no drive to configure).
        """
        if self.takes_drive:
            return self.run(robot, seed, out, drive=drive)  # type: ignore[call-arg]
        if DriveSpec.of(drive).kind == "canopen":
            raise ValueError(
                f"scenario '{self.name}' integrates its model directly and has no drive: "
                "--drive canopen does not apply to it"
            )
        return self.run(robot, seed, out)


_REGISTRY: dict[str, Scenario] = {}
# modules that register scenarios when imported
_MODULES = (
    "scenarios.hold",
    "scenarios.observer",
    "scenarios.astsmc_vs_tsmc",
    "scenarios.micarosi_disturbance",
    "scenarios.step_transient",
    "scenarios.closed_loop_transient",
    "scenarios.step_detection",
    "scenarios.detected_transient",
    "scenarios.friction",
    "scenarios.ukf_estimation",
    "scenarios.cables",
)


def register(name: str, summary: str, default_robot: str) -> Callable[
    [Callable[[RobotConfig, int, Path | None], ScenarioResult]],
    Callable[[RobotConfig, int, Path | None], ScenarioResult],
]:
    """Decorator that registers a scenario function under ``name``."""

    def deco(
        fn: Callable[[RobotConfig, int, Path | None], ScenarioResult],
    ) -> Callable[[RobotConfig, int, Path | None], ScenarioResult]:
        takes = "drive" in inspect.signature(fn).parameters
        _REGISTRY[name] = Scenario(name, summary, default_robot, fn, takes)
        return fn

    return deco


def scenarios() -> dict[str, Scenario]:
    """All registered scenarios by name."""
    for mod in _MODULES:
        importlib.import_module(mod)
    return dict(sorted(_REGISTRY.items()))


def get(name: str) -> Scenario:
    """The scenario called ``name``; ``KeyError`` naming the known ones otherwise."""
    all_ = scenarios()
    if name not in all_:
        raise KeyError(f"no scenario named '{name}' (known: {', '.join(all_)})")
    return all_[name]
