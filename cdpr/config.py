"""Robot descriptions: the validated :class:`RobotConfig` and the shipped presets.

A robot file is YAML in SI units (metres, kilograms, newtons, seconds, radians).
Every robot the toolkit knows is one :class:`RobotConfig`; presets ship as YAML
files inside the package (``cdpr/presets/*.yaml``) and are loaded by name::

    from cdpr.config import load_robot
    robot = load_robot("micarosi")          # a preset
    robot = load_robot("my_robot.yaml")     # a file

An invalid file raises :class:`RobotConfigError` naming the key path and the reason,
e.g. ``platform.mass: must be > 0``.

Frames: anchor points ``a_i`` (the cable's exit point of the frame: the point where
the cable enters its pulley along the pulley's swivel axis) are given in the world
frame ``K_W``; platform points ``b_i`` in the platform frame ``K_P``.
"""

from __future__ import annotations

import math
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

from cdpr.types import FloatArray

__all__ = [
    "RobotConfigError",
    "Vector3",
    "PulleyConfig",
    "PlatformConfig",
    "CableConfig",
    "DrumConfig",
    "MotorConfig",
    "TensionLimits",
    "SampleTimes",
    "WorkspaceBox",
    "CanBusConfig",
    "DriveAxisConfig",
    "DriveConfig",
    "RobotConfig",
    "preset_names",
    "load_robot",
    "robot_from_dict",
]


class RobotConfigError(ValueError):
    """A robot description is invalid; the message names the key path and the reason."""


Vector3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    def __eq__(self, other: object) -> bool:
        # compare the validated data only: cached derived arrays live in __dict__ too
        if not isinstance(other, BaseModel):
            return NotImplemented
        return type(self) is type(other) and self.model_dump() == other.model_dump()

    __hash__ = None  # type: ignore[assignment]  # frozen, but holds lists


def _finite3(v: list[float]) -> list[float]:
    if not all(math.isfinite(x) for x in v):
        raise ValueError("must be finite")
    return [float(x) for x in v]


class PulleyConfig(_Model):
    """A swivelling guide pulley at an anchor point (extended kinematics (2.2)--(2.5)).

    The cable arrives from the winch along the pulley's swivel axis and enters the
    pulley at the anchor point ``a_i``; the pulley turns about that axis to follow
    the platform and the cable wraps around it before leaving at the contact point
    ``C_i`` towards ``b_i``.
    """

    radius: NonNegative = Field(description="pulley radius r_C in m (0 reduces to the simplified model)")
    axis: Vector3 = Field(
        default=[0.0, 0.0, 1.0],
        description="unit swivel axis z_A in K_W: the direction in which the cable travels "
        "when it enters the pulley from the winch side",
    )

    @field_validator("axis")
    @classmethod
    def _unit_axis(cls, v: list[float]) -> list[float]:
        v = _finite3(v)
        n = math.sqrt(sum(x * x for x in v))
        if n < 1e-9:
            raise ValueError("must be a non-zero vector")
        if abs(n - 1.0) < 1e-12:  # already unit: keep as given, so a reload is exact
            return v
        return [x / n for x in v]


class PlatformConfig(_Model):
    """Rigid-body parameters of the platform (thesis (2.28)--(2.32))."""

    mass: Positive = Field(description="platform mass m_P in kg")
    inertia: list[float] | list[list[float]] = Field(
        description="inertia about the centre of mass in K_P, kg m^2: 3 principal values "
        "or a full symmetric 3x3 matrix"
    )
    com: Vector3 = Field(default=[0.0, 0.0, 0.0], description="centre of mass c in K_P, m")
    fixed: bool = Field(
        default=False,
        description="the platform is clamped (e.g. a cable end fixed to the ground, thesis §4.1)",
    )

    @field_validator("com")
    @classmethod
    def _com_finite(cls, v: list[float]) -> list[float]:
        return _finite3(v)

    @field_validator("inertia")
    @classmethod
    def _inertia_spd(cls, v: Any) -> Any:
        I = np.asarray(v, dtype=float)
        if I.shape == (3,):
            I = np.diag(I)
        elif I.shape != (3, 3):
            raise ValueError("must be 3 principal values or a 3x3 matrix")
        if not np.all(np.isfinite(I)):
            raise ValueError("must be finite")
        if not np.allclose(I, I.T, rtol=0, atol=1e-12 * max(1.0, float(np.abs(I).max()))):
            raise ValueError("must be symmetric")
        w = np.linalg.eigvalsh(I)
        if w[0] <= 0:
            raise ValueError("must be positive definite")
        # triangle inequality of principal moments (a physical rigid body)
        if w[0] + w[1] < w[2] * (1 - 1e-9):
            raise ValueError("principal moments violate the triangle inequality I1 + I2 >= I3")
        return v

    @cached_property
    def inertia_matrix(self) -> FloatArray:
        """Inertia about the centre of mass in ``K_P`` as a (3, 3) array, kg m^2."""
        I = np.asarray(self.inertia, dtype=float)
        return np.diag(I) if I.shape == (3,) else I

    @cached_property
    def com_vector(self) -> FloatArray:
        """Centre of mass in ``K_P`` as a (3,) array, m."""
        return np.asarray(self.com, dtype=float)


class CableConfig(_Model):
    """Cable material and geometry (used by the elastic and finite-element cable models)."""

    diameter: Positive = Field(description="nominal diameter in m")
    youngs_modulus: Positive = Field(description="effective Young's modulus E in Pa")
    area: Positive | None = Field(
        default=None,
        description="load-bearing cross-section S in m^2; default: the full circle of the diameter",
    )
    linear_density: Positive = Field(description="mass per length mu in kg/m")
    damping_ratio: NonNegative = Field(default=0.0, description="axial damping ratio zeta (-)")
    material: str = "steel"

    @property
    def cross_section(self) -> float:
        """Load-bearing cross-section ``S`` in m^2."""
        return self.area if self.area is not None else math.pi * self.diameter**2 / 4.0

    @property
    def axial_stiffness(self) -> float:
        """``E S`` in N (stiffness of a unit length of cable)."""
        return self.youngs_modulus * self.cross_section


class DrumConfig(_Model):
    """Winch drum."""

    radius: Positive = Field(description="drum radius r_D in m")
    inertia: NonNegative = Field(description="drum inertia about its axis in kg m^2")


class MotorConfig(_Model):
    """Servo motor driving one drum (directly, gear ratio 1 unless given)."""

    model: str = ""
    standstill_torque: Positive = Field(description="continuous standstill torque M0 in N m")
    peak_torque: Positive = Field(description="peak torque in N m (torque saturation)")
    rotor_inertia: NonNegative = Field(description="rotor inertia in kg m^2")
    rated_speed: Positive | None = Field(default=None, description="rated speed in rad/s")
    gear_ratio: Positive = Field(default=1.0, description="motor turns per drum turn")

    @model_validator(mode="after")
    def _peak_above_standstill(self) -> MotorConfig:
        if self.peak_torque < self.standstill_torque:
            raise ValueError("peak_torque must be >= standstill_torque")
        return self


class TensionLimits(_Model):
    """Admissible cable tensions ``f_min <= f_i <= f_max`` in N."""

    min: Positive
    max: Positive

    @model_validator(mode="after")
    def _ordered(self) -> TensionLimits:
        if self.max <= self.min:
            raise ValueError("max must be > min")
        return self


class SampleTimes(_Model):
    """Sample times in s."""

    control: Positive = 1e-3
    encoder: Positive | None = None
    force: Positive | None = None
    imu: Positive | None = None


class WorkspaceBox(_Model):
    """Axis-aligned box in ``K_W`` (m) that bounds the platform origin: grids and random poses."""

    min: Vector3
    max: Vector3

    @model_validator(mode="after")
    def _ordered(self) -> WorkspaceBox:
        if any(hi <= lo for lo, hi in zip(self.min, self.max, strict=True)):
            raise ValueError("every component of max must be > min")
        return self


_CAN_BITRATES = (10_000, 20_000, 50_000, 125_000, 250_000, 500_000, 800_000, 1_000_000)


class CanBusConfig(_Model):
    """One CAN bus of the drives (a python-can interface and channel)."""

    channel: str = Field(min_length=1, description="python-can channel, e.g. can0")
    interface: str = Field(default="virtual", min_length=1, description="python-can interface (socketcan)")
    bitrate: int = Field(default=1_000_000, description="bit rate in bit/s")

    @field_validator("bitrate")
    @classmethod
    def _standard_bitrate(cls, v: int) -> int:
        if v not in _CAN_BITRATES:
            raise ValueError(f"must be one of the CAN bit rates {', '.join(map(str, _CAN_BITRATES))} bit/s")
        return v


class DriveAxisConfig(_Model):
    """Where the drive of one axis sits: its bus (index into ``drive.buses``) and node id."""

    bus: int = Field(default=0, ge=0)
    node_id: int = Field(ge=1, le=127)


class DriveConfig(_Model):
    """The drives of the robot: simulated, or CiA 402 servo drives over CANopen (``drivers``).

    Without ``buses`` a ``canopen`` drive runs simulated CiA 402 nodes on virtual buses
    (as many as ``axes`` names, or as the bus budget needs).  ``axes`` lists one entry
    per cable; by default node ids 1..m, consecutive axes sharing a bus.
    """

    kind: Literal["sim", "canopen"] = "sim"
    buses: list[CanBusConfig] = Field(default_factory=list)
    axes: list[DriveAxisConfig] | None = None
    heartbeat_period: Positive = Field(default=0.05, description="producer heartbeat time of the drives in s")
    heartbeat_timeout: Positive = Field(default=0.3, description="heartbeat consumer timeout in s")
    pdo_timeout_cycles: int = Field(default=5, ge=1, description="cycles without a TPDO before a fault")
    max_bus_load: float = Field(default=0.8, gt=0, le=1, description="largest accepted bus load (fraction)")
    object_dictionary: str | None = Field(default=None, description="EDS or DCF file of the drives")

    @model_validator(mode="after")
    def _consistent(self) -> DriveConfig:
        if self.heartbeat_timeout <= self.heartbeat_period:
            raise ValueError("heartbeat_timeout must be > heartbeat_period")
        if self.axes is not None:
            if self.buses:
                for k, ax in enumerate(self.axes):
                    if ax.bus >= len(self.buses):
                        raise ValueError(
                            f"axes.{k}.bus is {ax.bus} but only {len(self.buses)} buses are listed "
                            f"(0..{len(self.buses) - 1})"
                        )
            seen: dict[tuple[int, int], int] = {}
            for k, ax in enumerate(self.axes):
                key = (ax.bus, ax.node_id)
                if key in seen:
                    raise ValueError(
                        f"axes.{k} and axes.{seen[key]} both use node id {ax.node_id} on bus {ax.bus}"
                    )
                seen[key] = k
        return self


class RobotConfig(_Model):
    """One validated description of a cable-driven parallel robot.

    ``m`` cables; cable ``i`` runs from anchor ``a_i`` (``K_W``) through pulley ``i`` to the
    platform point ``b_i`` (``K_P``) and is wound on drum ``i`` by motor ``i``.  ``drums``
    and ``motors`` may be a single entry shared by all axes.  ``nominal_platform`` is what
    the controllers believe when it differs from the true ``platform`` (thesis Table 3.2).
    """

    name: str
    description: str = ""
    source: str = ""
    anchors: list[Vector3] = Field(min_length=1, description="a_i in K_W, m")
    platform_points: list[Vector3] = Field(min_length=1, description="b_i in K_P, m")
    pulleys: list[PulleyConfig] | PulleyConfig | None = None
    platform: PlatformConfig
    nominal_platform: PlatformConfig | None = None
    cable: CableConfig
    drums: list[DrumConfig] | DrumConfig
    motors: list[MotorConfig] | MotorConfig
    tension: TensionLimits
    sample_times: SampleTimes = SampleTimes()
    workspace: WorkspaceBox
    gravity: Annotated[float, Field(ge=0, allow_inf_nan=False)] = 9.81
    effects: dict[str, dict[str, Any]] = Field(
        default_factory=dict,
        description="physical effects of the simulated plant and their parameters (cdpr.plant)",
    )
    drive: DriveConfig | None = Field(default=None, description="drive kind and field-bus settings (drivers)")

    @field_validator("anchors", "platform_points")
    @classmethod
    def _points_finite(cls, v: list[list[float]]) -> list[list[float]]:
        return [_finite3(p) for p in v]

    @model_validator(mode="after")
    def _consistent(self) -> RobotConfig:
        m = len(self.anchors)
        if len(self.platform_points) != m:
            raise ValueError(f"platform_points has {len(self.platform_points)} entries but anchors has {m}")
        for key in ("pulleys", "drums", "motors"):
            val = getattr(self, key)
            if isinstance(val, list) and len(val) != m:
                raise ValueError(f"{key} has {len(val)} entries but the robot has {m} cables")
        if self.drive is not None and self.drive.axes is not None and len(self.drive.axes) != m:
            raise ValueError(f"drive.axes has {len(self.drive.axes)} entries but the robot has {m} cables")
        return self

    # --- derived arrays (cached; the model is frozen) -------------------------------
    @property
    def m(self) -> int:
        """Number of cables."""
        return len(self.anchors)

    @cached_property
    def a(self) -> FloatArray:
        """Anchor points ``a_i`` as an (m, 3) array in ``K_W``, m."""
        return np.asarray(self.anchors, dtype=float)

    @cached_property
    def b(self) -> FloatArray:
        """Platform points ``b_i`` as an (m, 3) array in ``K_P``, m."""
        return np.asarray(self.platform_points, dtype=float)

    def _per_axis(self, val: Any) -> list[Any]:
        return list(val) if isinstance(val, list) else [val] * self.m

    @cached_property
    def pulley_radii(self) -> FloatArray:
        """Pulley radii ``r_C`` (m,), m; zeros when the robot has no pulleys."""
        if self.pulleys is None:
            return np.zeros(self.m)
        return np.array([p.radius for p in self._per_axis(self.pulleys)])

    @cached_property
    def pulley_axes(self) -> FloatArray:
        """Unit swivel axes (m, 3) in ``K_W``."""
        if self.pulleys is None:
            return np.tile([0.0, 0.0, 1.0], (self.m, 1))
        return np.array([p.axis for p in self._per_axis(self.pulleys)])

    @property
    def drum_list(self) -> list[DrumConfig]:
        """One :class:`DrumConfig` per axis."""
        return self._per_axis(self.drums)

    @property
    def motor_list(self) -> list[MotorConfig]:
        """One :class:`MotorConfig` per axis."""
        return self._per_axis(self.motors)

    @property
    def controller_platform(self) -> PlatformConfig:
        """The platform parameters a controller uses: ``nominal_platform`` or ``platform``."""
        return self.nominal_platform or self.platform

    def replace(self, **changes: Any) -> RobotConfig:
        """A validated copy with top-level keys replaced (plain data or config objects).

        Use this rather than ``model_copy(update=...)``, which neither validates nor
        drops the cached arrays (``a``, ``b``, ``pulley_radii``, ...) of the original.
        """
        data = self.model_dump()
        for key, val in changes.items():
            if isinstance(val, BaseModel):
                val = val.model_dump()
            elif isinstance(val, list):
                val = [v.model_dump() if isinstance(v, BaseModel) else v for v in val]
            data[key] = val
        return robot_from_dict(data, f"'{self.name}' with {sorted(changes)} replaced")

    def with_pulley_radius(self, radius: float) -> RobotConfig:
        """A copy of this robot with every pulley radius set to ``radius`` (m)."""
        axes = self.pulley_axes.tolist()
        return self.replace(pulleys=[{"radius": radius, "axis": ax} for ax in axes])

    def summary(self) -> dict[str, Any]:
        """A JSON-ready summary (SI units) for ``cdpr info``."""
        p = self.platform
        drums = self.drum_list
        motors = self.motor_list
        return {
            "name": self.name,
            "description": self.description,
            "cables": self.m,
            "platform_mass_kg": p.mass,
            "platform_inertia_kgm2": p.inertia_matrix.tolist(),
            "platform_com_m": p.com,
            "nominal_platform_mass_kg": self.controller_platform.mass,
            "pulley_radius_m": sorted(set(self.pulley_radii.tolist())),
            "drum_radius_m": sorted({d.radius for d in drums}),
            "motor": sorted({mo.model for mo in motors}),
            "standstill_torque_Nm": sorted({mo.standstill_torque for mo in motors}),
            "tension_min_N": self.tension.min,
            "tension_max_N": self.tension.max,
            "cable_diameter_m": self.cable.diameter,
            "cable_EA_N": self.cable.axial_stiffness,
            "control_sample_time_s": self.sample_times.control,
            "workspace_min_m": self.workspace.min,
            "workspace_max_m": self.workspace.max,
            "frame_extent_m": (self.a.max(axis=0) - self.a.min(axis=0)).tolist(),
            "effects": sorted(self.effects),
        }


# --- loading ---------------------------------------------------------------------------
_MESSAGES = {
    "greater_than": "must be > {gt}",
    "greater_than_equal": "must be >= {ge}",
    "less_than": "must be < {lt}",
    "less_than_equal": "must be <= {le}",
    "missing": "is required",
    "extra_forbidden": "is not a known key",
    "finite_number": "must be a finite number",
    "too_short": "must have at least {min_length} entries",
    "too_long": "must have at most {max_length} entries",
    "float_parsing": "must be a number",
    "float_type": "must be a number",
}


def _clean_location(loc: tuple[Any, ...], data: Any) -> tuple[str, bool]:
    """Key path of an error without pydantic's union tags, and whether to report it.

    A section such as ``drums`` may be one entry or a list; pydantic then reports an
    error for each alternative, tagged ``DrumConfig`` or ``list[DrumConfig]``.  Only the
    alternative that matches what the file holds is reported.
    """
    parts: list[str] = []
    node: Any = data
    for el in loc:
        if isinstance(node, dict) and isinstance(el, str) and el in node:
            parts.append(el)
            node = node[el]
        elif isinstance(node, list) and isinstance(el, int) and 0 <= el < len(node):
            parts.append(str(el))
            node = node[el]
        elif isinstance(el, str) and (el.startswith("list[") or el == "none"):
            if el == "none" or not isinstance(node, list):
                return "", False
        elif isinstance(el, str) and el[:1].isupper() and el.isidentifier():
            if not isinstance(node, dict):
                return "", False
        else:  # a missing or unknown key
            parts.append(str(el))
            node = None
    return ".".join(parts), True


def _format_errors(err: ValidationError, origin: str, data: Any) -> str:
    lines = []
    for e in err.errors():
        loc, keep = _clean_location(tuple(e["loc"]), data)
        if not keep:
            continue
        msg = _MESSAGES.get(e["type"])
        if msg is None:
            msg = e["msg"].removeprefix("Value error, ")
        else:
            ctx = {k: (f"{v:g}" if isinstance(v, float) else v) for k, v in e.get("ctx", {}).items()}
            msg = msg.format(**ctx)
        lines.append(f"{loc or '<root>'}: {msg}")
    uniq = list(dict.fromkeys(lines)) or [str(err)]
    return f"invalid robot description {origin}:\n  " + "\n  ".join(uniq)


def robot_from_dict(data: dict[str, Any], origin: str = "<dict>") -> RobotConfig:
    """Validate a mapping as a :class:`RobotConfig`, raising :class:`RobotConfigError`."""
    if not isinstance(data, dict):
        raise RobotConfigError(f"invalid robot description {origin}: top level must be a mapping")
    try:
        return RobotConfig.model_validate(data)
    except ValidationError as err:
        raise RobotConfigError(_format_errors(err, origin, data)) from None


def preset_names() -> list[str]:
    """Names of the robot presets shipped with the package."""
    root = resources.files("cdpr") / "presets"
    return sorted(p.name.removesuffix(".yaml") for p in root.iterdir() if p.name.endswith(".yaml"))


def load_robot(name_or_path: str | Path) -> RobotConfig:
    """Load a robot by preset name (``micarosi``) or from a YAML file path."""
    s = str(name_or_path)
    if s in preset_names():
        text = (resources.files("cdpr") / "presets" / f"{s}.yaml").read_text()
        origin = f"preset '{s}'"
    else:
        path = Path(s)
        if not path.is_file():
            raise RobotConfigError(
                f"no robot preset or file named '{s}' (presets: {', '.join(preset_names())})"
            )
        text = path.read_text()
        origin = f"'{path}'"
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as err:
        raise RobotConfigError(f"invalid robot description {origin}: not valid YAML: {err}") from None
    return robot_from_dict(data, origin)
