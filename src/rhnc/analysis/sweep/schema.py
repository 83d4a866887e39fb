"""A sweep's schema: what is evaluated, what Ray reserves, the points and the validated sweep."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from rhnc.config import TaskConfig, _f

__all__ = [
    "VALIDATION_FIGURES",
    "TRACKING_FIGURES",
    "NMPC_FIGURES",
    "Evaluation",
    "Resources",
    "Point",
    "Sweep",
    "field_value",
]

VALIDATION_FIGURES = ("val_cost", "reference_cost", "val_gap")
TRACKING_FIGURES = ("rms_error_m", "max_error_m", "effort", "joint_limit_violations")
NMPC_FIGURES = ("suboptimality_median", "suboptimality_p95", "closed_loop_cost_ratio", "step_time_ratio")


@dataclass(frozen=True)
class Evaluation:
    """What is measured for every point besides the validation cost (always reported).

    Attributes
    ----------
    motions
        Generated target motions tracked in closed loop.
    targets
        Target CSV files tracked in closed loop (absolute paths).
    seeds
        Seeds every motion and CSV runs with (motion, noise and faults), as ``rhnc track --seed``.
    duration
        Length of each run [s]; ``None``: ``track.duration`` (a CSV: its own length).
    nmpc
        Also run the quick comparison with online NMPC.
    """

    motions: tuple[str, ...] = ()
    targets: tuple[str, ...] = ()
    seeds: tuple[int, ...] = (0,)
    duration: float | None = None
    nmpc: bool = False

    @property
    def tracking(self) -> bool:
        return bool(self.motions or self.targets)

    @property
    def figures(self) -> tuple[str, ...]:
        """Names of the figures every successful point reports."""
        return VALIDATION_FIGURES + (TRACKING_FIGURES if self.tracking else ()) + (NMPC_FIGURES if self.nmpc else ())


@dataclass(frozen=True)
class Resources:
    """What Ray reserves for each point's task, and how often a lost worker's point is rerun."""

    cpus: float = _f(1.0, gt=0.0, le=1024.0, doc="CPUs reserved per point")
    gpus: float = _f(0.0, ge=0.0, le=64.0, doc="GPUs reserved per point (set it to the devices a training uses)")
    max_retries: int = _f(3, ge=0, le=100, doc="reruns of a point whose worker process died")


@dataclass(frozen=True)
class Point:
    """One point of a sweep.

    Attributes
    ----------
    index
        Position in the sweep (grid points first, in order, then the explicit ones).
    overrides
        ``(field, value)`` pairs applied to the base, ``[set]`` first.
    base
        The task file the overrides apply to.
    config
        The resulting task, or ``None`` when the config refuses the values.
    error
        The config's message when it refuses them.
    key
        Hash of the config and the evaluation: the point's directory name, what ``resume`` matches.
    """

    index: int
    overrides: tuple[tuple[str, Any], ...]
    base: Path
    config: TaskConfig | None
    error: str | None
    key: str

    def label(self, varied: tuple[str, ...]) -> str:
        """The varied fields' values, e.g. ``horizon=25 hidden=32``."""
        return " ".join(f"{k.rpartition('.')[2]}={field_value(self, k)}" for k in varied) or f"point {self.index}"


@dataclass(frozen=True)
class Sweep:
    """A validated sweep file."""

    path: Path
    objective: str
    points: tuple[Point, ...]
    fields: tuple[str, ...]
    varied: tuple[str, ...]
    evaluation: Evaluation
    resources: Resources
    targets: Mapping[tuple[str, int], tuple[np.ndarray, np.ndarray]] = field(repr=False, default_factory=dict)


def field_value(point: Point, key: str) -> Any:
    """The value of a field at a point: its override, else the base config's."""
    given = dict(point.overrides)
    if key == "base":
        return given.get("base", point.base.name)
    if key in given or point.config is None:
        return given.get(key, "")
    section, _, name = key.partition(".")
    return getattr(getattr(point.config, section), name)
