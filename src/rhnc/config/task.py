"""A whole task config: its sections put together, read from TOML, written back, overridden.

:func:`config_from_dict` checks which sections are there, builds each (:mod:`rhnc.config.sections`, every
field checked by :mod:`rhnc.config.fields`) and runs the rules across sections (:mod:`rhnc.config.rules`).
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

from rhnc.config.fields import _allowed, _check
from rhnc.config.rules import ENERGY_ONLY, apply_rules
from rhnc.config.sections import (
    _SECTIONS,
    ArmSection,
    BoundsSection,
    CostSection,
    DynamicsSection,
    EstimatorSection,
    FaultsSection,
    JointSection,
    PlantSection,
    PolicySection,
    SamplingSection,
    TaskSection,
    TrackSection,
    TrainSection,
    VisionSection,
)
from rhnc.errors import ConfigError

__all__ = [
    "TaskConfig",
    "ProblemConfig",
    "RunConfig",
    "PROBLEM_SECTIONS",
    "TRAINING_SECTIONS",
    "RUN_SECTIONS",
    "load_config",
    "config_from_dict",
    "config_to_dict",
    "check_field",
    "read_toml",
    "with_overrides",
]

_REQUIRED = ("task", "dynamics", "cost", "bounds")
_CARTESIAN_ONLY = ("cost", "bounds")


@dataclass(frozen=True)
class TaskConfig:
    """A whole task: arm, dynamics, cost, bounds, sampling, network, training, closed loop."""

    task: TaskSection
    dynamics: DynamicsSection
    cost: CostSection | None = None  # None for joint-space tasks: their cost and bound are in [joint]
    bounds: BoundsSection | None = None
    sampling: SamplingSection = field(default_factory=SamplingSection)
    joint: JointSection = field(default_factory=JointSection)
    policy: PolicySection = field(default_factory=PolicySection)
    train: TrainSection = field(default_factory=TrainSection)
    plant: PlantSection = field(default_factory=PlantSection)
    estimator: EstimatorSection = field(default_factory=EstimatorSection)
    track: TrackSection = field(default_factory=TrackSection)
    faults: FaultsSection = field(default_factory=FaultsSection)
    vision: VisionSection = field(default_factory=VisionSection)
    arm: ArmSection | None = None

    @property
    def nc(self) -> int:
        """Task-space dimension: 2 for the planar arm, 3 for the others."""
        return 2 if self.task.arm == "planar" else 3

    @property
    def problem(self) -> ProblemConfig:
        """The sections that define the problem and the controller (:data:`PROBLEM_SECTIONS`)."""
        return ProblemConfig(**{name: getattr(self, name) for name in PROBLEM_SECTIONS})

    @property
    def run(self) -> RunConfig:
        """The sections only a closed-loop run reads (:data:`RUN_SECTIONS`)."""
        return RunConfig(**{name: getattr(self, name) for name in RUN_SECTIONS})


# The lifecycle of a task's settings: what defines the problem and the controller (a controller is only valid
# for these), what only training reads ([train]), and what only a closed-loop run reads. The joint-space
# problem takes its servo lag from plant.servo_tau, the servo model it is trained for.
PROBLEM_SECTIONS = ("task", "dynamics", "cost", "bounds", "joint", "sampling", "policy", "arm")
TRAINING_SECTIONS = ("train",)
RUN_SECTIONS = ("plant", "estimator", "track", "faults", "vision")


@dataclass(frozen=True)
class ProblemConfig:
    """The sections of a :class:`TaskConfig` that define the problem and the controller."""

    task: TaskSection
    dynamics: DynamicsSection
    cost: CostSection | None
    bounds: BoundsSection | None
    joint: JointSection
    sampling: SamplingSection
    policy: PolicySection
    arm: ArmSection | None


@dataclass(frozen=True)
class RunConfig:
    """The sections of a :class:`TaskConfig` that only a closed-loop run reads: plant, estimator, target, faults,
    cameras."""

    plant: PlantSection
    estimator: EstimatorSection
    track: TrackSection
    faults: FaultsSection
    vision: VisionSection


def _section(name: str, table: Any) -> Any:
    cls = _SECTIONS[name]
    if not isinstance(table, dict):
        raise ConfigError(f"[{name}]: must be a table of fields, got {table!r}")
    known = {f.name: f for f in fields(cls)}
    for key in table:
        if key not in known:
            raise ConfigError(f"{name}.{key}: unknown field; allowed: {', '.join(known)}")
    for key, f in known.items():
        if key not in table and f.default is MISSING and f.default_factory is MISSING:
            raise ConfigError(f"{name}.{key}: missing required field ({f.metadata['doc']}; {_allowed(f.metadata)})")
    obj = cls(**table)
    _check(name, obj)
    return obj


def config_from_dict(data: Mapping[str, Any]) -> TaskConfig:
    """Build and validate a :class:`TaskConfig` from a nested mapping (a parsed TOML file).

    The sections are checked field by field, then the config goes through the rules across sections
    (:func:`rhnc.config.rules.apply_rules`: the config's own, then the arm's registered by :mod:`rhnc.factory`).

    Raises
    ------
    ConfigError
        Naming the first field that is unknown, missing or out of range, or the first rule broken.
    """
    for key in data:
        if key not in _SECTIONS:
            raise ConfigError(f"[{key}]: unknown section; allowed: {', '.join(_SECTIONS)}")
    joint = isinstance(data.get("task"), dict) and data["task"].get("space") == "joint"
    for key in _REQUIRED:
        if joint and key in _CARTESIAN_ONLY:
            if key in data:
                raise ConfigError(
                    f"[{key}]: not used with task.space = 'joint' (the cost and the command bound "
                    "are in [joint]); remove it"
                )
        elif key not in data:
            raise ConfigError(f"[{key}]: missing required section")
    sections = {name: _section(name, data[name]) for name in _SECTIONS if name in data}
    return apply_rules(TaskConfig(**sections), data)


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """The tables of a TOML file; a missing, unreadable or malformed file raises ConfigError naming it as ``what``."""
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such {what} file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read {what} ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None


def load_config(path: str | Path) -> TaskConfig:
    """Read and validate a task TOML file.

    Parameters
    ----------
    path
        A TOML file such as ``configs/planar_track.toml``.

    Returns
    -------
    TaskConfig

    Raises
    ------
    ConfigError
        If the file cannot be read or parsed, or any field is wrong.
    """
    path = Path(path)
    data = read_toml(path, "config")
    urdf = data.get("arm", {}).get("urdf") if isinstance(data.get("arm"), dict) else None
    if isinstance(urdf, str) and not urdf.startswith("example-robot-data:") and not Path(urdf).is_absolute():
        data["arm"]["urdf"] = str((path.parent / urdf).resolve())  # a URDF next to the config file
    try:
        return config_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def config_to_dict(cfg: TaskConfig) -> dict[str, dict[str, Any]]:
    """The config as a nested dict of plain values (inverse of :func:`config_from_dict`)."""
    data = {name: dataclasses.asdict(getattr(cfg, name)) for name in _SECTIONS if getattr(cfg, name) is not None}
    if cfg.task.space != "joint":
        del data["joint"]
    if (
        cfg.cost is not None and cfg.cost.kind == "minjerk"
    ):  # config_from_dict refuses the energy-only fields with this kind
        data["cost"] = {k: v for k, v in data["cost"].items() if k not in ENERGY_ONLY}
    return data


def check_field(key: str) -> None:
    """Refuse a dotted field name such as ``"policy.hidden"`` that names no config field.

    Raises
    ------
    ConfigError
        Naming the key and what is allowed in its place.
    """
    section, _, name = key.partition(".")
    if section not in _SECTIONS or not name:
        raise ConfigError(f"{key}: unknown field; use section.field, sections: {', '.join(_SECTIONS)}")
    known = [f.name for f in fields(_SECTIONS[section])]
    if name not in known:
        raise ConfigError(f"{key}: unknown field; allowed in [{section}]: {', '.join(known)}")


def with_overrides(cfg: TaskConfig, overrides: Mapping[str, Any]) -> TaskConfig:
    """A new validated config with dotted fields replaced, e.g. ``{"train.steps": 100}``; ``None`` values are skipped."""
    data = config_to_dict(cfg)
    for key, value in overrides.items():
        if value is None:
            continue
        check_field(key)
        section, _, name = key.partition(".")
        data.setdefault(section, {})[name] = value  # a section the task lacks: config_from_dict says why
    return config_from_dict(data)
