"""The parameters a campaign (``scenarios.campaign``) may sweep, per scenario.

Two namespaces, both validated before anything runs:

``robot.<path>``
    Any scalar of the robot file, by its key path in the YAML layout: ``robot.platform.mass``,
    ``robot.cable.youngs_modulus``, ``robot.drums.radius`` (``robot.drums.3.radius`` when
    the file lists one drum per axis), ``robot.anchors.2.0`` (list entries by index).
    The changed robot goes through :meth:`cdpr.config.RobotConfig.replace`, so a value the
    robot file would reject is rejected here with the file's message.  The plant's
    effects are reachable as ``robot.effects.<effect>.<key>`` for every effect and key
    :data:`cdpr.plant.EFFECTS` knows, e.g. ``robot.effects.friction.coulomb``: an effect
    the robot file lacks is added with just that key (as if the file named it), and the
    plant checks effect values when the run builds it (a bad one fails that run).
    Every scenario takes these: it receives the changed robot.

scenario parameters
    What a scenario declares with :func:`declare`: a name, a default (its type is the
    parameter's type), a description, bounds and, where the thesis has one, the thesis's
    value (marked in the campaign's figures).  The scenario's ``run`` takes the keyword
    ``params`` (a mapping of the names to values) and reads them with :func:`bind`::

        PARAMETERS = {"mu_scale": Parameter(1.0, "factor on the band mu", minimum=0.0,
                                            exclusive_minimum=True, thesis=1.0)}

        @register("my_scenario", "...", "thesis_sim")
        @declare(PARAMETERS)
        def run(robot, seed=0, out=None, params=None):
            p = bind(PARAMETERS, params)  # defaults, overridden and checked
            ...

A scenario may also declare the two metrics of its trade-off (:class:`Pareto`): the
campaign then draws their Pareto front.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, TypeVar

from cdpr.config import RobotConfig, RobotConfigError

if TYPE_CHECKING:
    from scenarios.runner import Scenario

__all__ = [
    "Value",
    "ParameterError",
    "Parameter",
    "Pareto",
    "Declaration",
    "declare",
    "declaration",
    "bind",
    "ParameterSpace",
    "ROBOT_PREFIX",
]

Value = float | int | bool | str
ROBOT_PREFIX = "robot."
# bookkeeping of the robot file, not physical values
_ROBOT_SKIP = ("name", "description", "source")

F = TypeVar("F", bound=Callable[..., Any])


class ParameterError(ValueError):
    """An unknown parameter name, or a value that does not fit its parameter.

    The message names the parameter and the reason (and lists the valid names for an
    unknown one).
    """


@dataclass(frozen=True)
class Parameter:
    """A parameter a scenario declares.

    Attributes
    ----------
    default : the value the scenario uses when not told otherwise; its type (float,
        int, bool or str) is the parameter's type
    description : what it is, with its unit
    minimum, maximum : bounds of a numeric parameter (``None``: unbounded)
    exclusive_minimum : the minimum itself is not allowed (``> minimum``)
    thesis : the thesis's value, if it has one (the campaign marks the point)
    """

    default: Value
    description: str
    minimum: float | None = None
    maximum: float | None = None
    exclusive_minimum: bool = False
    thesis: Value | None = None

    @property
    def kind(self) -> type:
        """The parameter's type: ``bool``, ``int``, ``float`` or ``str``."""
        return type(self.default)

    def check(self, name: str, value: Any) -> Value:
        """``value`` coerced to the parameter's type and checked against its bounds."""
        v = coerce(name, value, self.kind)
        if isinstance(v, bool) or isinstance(v, str):
            return v
        if self.minimum is not None:
            if self.exclusive_minimum and not v > self.minimum:
                raise ParameterError(f"{name}: must be > {self.minimum:g}, got {v!r}")
            if not self.exclusive_minimum and not v >= self.minimum:
                raise ParameterError(f"{name}: must be >= {self.minimum:g}, got {v!r}")
        if self.maximum is not None and not v <= self.maximum:
            raise ParameterError(f"{name}: must be <= {self.maximum:g}, got {v!r}")
        return v


@dataclass(frozen=True)
class Pareto:
    """The trade-off of a scenario: two metrics to minimise, drawn as a Pareto front.

    Attributes
    ----------
    x, y : metric names (keys of ``ScenarioResult.metrics``)
    x_label, y_label : axis labels with units
    comparators : ``(label, x metric, y metric)`` of other points the scenario reports
        (e.g. the controller it is compared with), drawn beside the front
    """

    x: str
    y: str
    x_label: str = ""
    y_label: str = ""
    comparators: tuple[tuple[str, str, str], ...] = ()


@dataclass(frozen=True)
class Declaration:
    """What a scenario declares: its parameters and, optionally, its trade-off."""

    parameters: Mapping[str, Parameter] = field(default_factory=dict)
    pareto: Pareto | None = None


_DECLARATIONS: dict[Callable[..., Any], Declaration] = {}


def declare(parameters: Mapping[str, Parameter], pareto: Pareto | None = None) -> Callable[[F], F]:
    """Decorator: ``fn`` (a scenario's ``run``, taking ``params=``) has these parameters.

    Names must not start with ``robot.`` (that namespace is the robot file's).
    """
    for name, p in parameters.items():
        if name.startswith(ROBOT_PREFIX) or not name or "=" in name or "," in name:
            raise ValueError(f"scenario parameter '{name}': not a valid name")
        p.check(name, p.default)

    def deco(fn: F) -> F:
        _DECLARATIONS[fn] = Declaration(dict(parameters), pareto)
        return fn

    return deco


def declaration(run: Callable[..., Any]) -> Declaration:
    """What the scenario function ``run`` declares (nothing, if it declares nothing)."""
    return _DECLARATIONS.get(run, Declaration())


def bind(parameters: Mapping[str, Parameter], given: Mapping[str, Any] | None) -> dict[str, Value]:
    """The declared parameters' defaults, overridden by ``given`` (each checked).

    Raises :class:`ParameterError` for a name that is not declared (listing the
    declared ones) or a value that does not fit.
    """
    out: dict[str, Value] = {k: p.default for k, p in parameters.items()}
    for k, v in (given or {}).items():
        if k not in parameters:
            raise ParameterError(
                f"unknown scenario parameter '{k}' (declared: {', '.join(parameters) or 'none'})"
            )
        out[k] = parameters[k].check(k, v)
    return out


def coerce(name: str, value: Any, kind: type) -> Value:
    """``value`` (or its text) as ``kind``; :class:`ParameterError` naming ``name`` otherwise."""
    if kind is bool:
        if isinstance(value, bool):
            return value
        text = str(value).strip().lower()
        if text in ("true", "1", "yes", "on"):
            return True
        if text in ("false", "0", "no", "off"):
            return False
        raise ParameterError(f"{name}: expected true or false, got {value!r}")
    if kind is str:
        return str(value)
    if isinstance(value, bool):
        raise ParameterError(f"{name}: expected a number, got {value!r}")
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(f):
        raise ParameterError(f"{name}: must be finite, got {value!r}")
    if kind is int:
        if f != int(f):
            raise ParameterError(f"{name}: expected an integer, got {value!r}")
        return int(f)
    return f


# --- the robot namespace ----------------------------------------------------------------------
def _leaves(node: Any, path: str) -> Iterator[tuple[str, Any]]:
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _leaves(v, f"{path}.{k}")
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _leaves(v, f"{path}.{i}")
    else:
        yield path, node


def _pattern(path: str) -> str:
    return ".".join("<i>" if part.isdigit() else part for part in path.split("."))


@dataclass(frozen=True)
class ParameterSpace:
    """The sweepable parameters of one scenario on one robot.

    Build with :meth:`of`.  ``declared`` are the scenario's own parameters (applied by
    the scenario through ``params``), ``robot_leaves`` the robot file's scalars by
    ``robot.<path>`` (applied through :meth:`RobotConfig.replace`).
    """

    scenario: str
    robot: RobotConfig
    declared: Mapping[str, Parameter]
    pareto: Pareto | None
    robot_leaves: Mapping[str, Any]
    effect_keys: Mapping[str, frozenset[str]]

    @classmethod
    def of(cls, scenario: Scenario, robot: RobotConfig) -> ParameterSpace:
        """The space of the registered ``scenario`` on ``robot``."""
        from cdpr.plant import EFFECTS

        decl = declaration(scenario.run)
        data = robot.model_dump()
        leaves: dict[str, Any] = {}
        for key, val in data.items():
            if key in _ROBOT_SKIP:
                continue
            if val is None:  # an absent section (nominal_platform, drive): not a value
                continue
            for path, v in _leaves(val, f"{ROBOT_PREFIX}{key}"):
                if v is None or isinstance(v, bool | int | float | str):
                    leaves[path] = v
        return cls(
            scenario.name, robot, decl.parameters, decl.pareto, leaves,
            {k: frozenset(v) for k, v in EFFECTS.items()},
        )  # fmt: skip

    # --- names -----------------------------------------------------------------------------
    def kind(self, name: str) -> type:
        """The type of parameter ``name``; :class:`ParameterError` listing the valid names."""
        if name in self.declared:
            return self.declared[name].kind
        if name in self.robot_leaves:
            v = self.robot_leaves[name]
            return float if v is None else type(v)
        parts = name.split(".")
        if len(parts) == 4 and name.startswith(f"{ROBOT_PREFIX}effects."):
            effect, key = parts[2], parts[3]
            if key in self.effect_keys.get(effect, ()):
                return float
        raise ParameterError(f"unknown parameter '{name}' for scenario '{self.scenario}'; {self.listing()}")

    def listing(self) -> str:
        """The valid names in words (for error messages)."""
        declared = (
            ", ".join(self.declared) if self.declared else "none (this scenario declares no parameters)"
        )
        robot = ", ".join(self.robot_patterns())
        return f"valid: the scenario's parameters: {declared}; the robot file's values: {robot}"

    def robot_patterns(self) -> list[str]:
        """The ``robot.`` names, list indices folded to ``<i>``, effects as ``<effect>.<key>``."""
        seen = dict.fromkeys(_pattern(p) for p in self.robot_leaves if not p.startswith("robot.effects."))
        out = list(seen)
        out.append(f"robot.effects.<effect>.<key> (effects: {', '.join(sorted(self.effect_keys))})")
        return out

    def default(self, name: str) -> Value | None:
        """The value ``name`` has when not swept (the declared default, the robot file's value)."""
        if name in self.declared:
            return self.declared[name].default
        v = self.robot_leaves.get(name)
        return v if v is None or isinstance(v, bool | int | float | str) else None

    def reference(self, name: str) -> Value | None:
        """The thesis's value of ``name`` where declared, else its :meth:`default`."""
        p = self.declared.get(name)
        if p is not None and p.thesis is not None:
            return p.thesis
        return self.default(name)

    # --- values ----------------------------------------------------------------------------
    def check(self, name: str, value: Any) -> Value:
        """``value`` as parameter ``name``'s type, within the declared bounds."""
        kind = self.kind(name)
        if name in self.declared:
            return self.declared[name].check(name, value)
        return coerce(name, value, kind)

    def split(self, values: Mapping[str, Value]) -> tuple[dict[str, Value], dict[str, Value]]:
        """``values`` as (robot changes by ``robot.`` path, scenario parameters)."""
        robot = {k: v for k, v in values.items() if k.startswith(ROBOT_PREFIX)}
        return robot, {k: v for k, v in values.items() if not k.startswith(ROBOT_PREFIX)}

    def takes_params(self) -> bool:
        """Whether the scenario's ``run`` accepts ``params=`` (it declares parameters)."""
        return bool(self.declared)


def apply_robot_parameters(robot: RobotConfig, changes: Mapping[str, Value]) -> RobotConfig:
    """``robot`` with the ``robot.<path>`` values of ``changes`` set, validated.

    Raises :class:`ParameterError` naming the parameters and the robot file's reason.
    """
    if not changes:
        return robot
    data = robot.model_dump()
    touched: set[str] = set()
    for name, value in changes.items():
        parts = name.removeprefix(ROBOT_PREFIX).split(".")
        node: Any = data
        for i, part in enumerate(parts[:-1]):
            nxt_missing = isinstance(node, dict) and part not in node
            if nxt_missing and parts[0] == "effects" and i <= 1:
                node[part] = {}  # an effect the robot file lacks
            node = node[int(part)] if isinstance(node, list) else node[part]
        last = parts[-1]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
        touched.add(parts[0])
    try:
        return robot.replace(**{k: data[k] for k in sorted(touched)})
    except RobotConfigError as e:
        settings = ", ".join(f"{k} = {v!r}" for k, v in changes.items())
        raise ParameterError(f"{settings}: the robot does not validate: {e}") from None
