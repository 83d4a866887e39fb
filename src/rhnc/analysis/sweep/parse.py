"""Reading and validating a sweep file (:func:`load_sweep`; the layout in :mod:`rhnc.analysis.sweep`)."""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any, Mapping

from rhnc.analysis.sweep.schema import Evaluation, Point, Resources, Sweep, field_value
from rhnc.config import TaskConfig, _check, check_field, config_to_dict, load_config, read_toml, with_overrides
from rhnc.errors import ConfigError, InputError
from rhnc.online.targets import MOTIONS, load_target_csv

__all__ = ["load_sweep"]

_TABLES = ("sweep", "set", "grid", "points", "evaluate", "resources")
_SCALARS = (bool, int, float, str)


def _flatten(table: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested TOML tables as dotted keys (``[grid] policy.hidden = ...`` and ``"policy.hidden" = ...`` alike);
    below ``section.field`` a table is a value (``"arm.locked" = { torso_pitch = 0.0 }``)."""
    out: dict[str, Any] = {}
    for key, value in table.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict) and "." not in name:
            out.update(_flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def _table(data: Mapping[str, Any], name: str) -> dict[str, Any]:
    value = data.get(name, {})
    if not isinstance(value, dict):
        raise ConfigError(f"[{name}]: must be a table, got {value!r}")
    return value


def _overrides(where: str, table: Mapping[str, Any], *, grid: bool) -> dict[str, Any]:
    """Check the keys of an override table and the shape of its values (a list of values in a grid)."""
    out = _flatten(table)
    for key, value in out.items():
        name = f"{where}.{key}"
        if key != "base":
            try:
                check_field(key)
            except ConfigError as exc:
                raise ConfigError(f"{where}.{exc}") from None
        if grid:
            if not isinstance(value, list) or not value or not all(_isfield_value(v) for v in value):
                raise ConfigError(f"{name}: must be a non-empty list of values, got {value!r}")
            if len({json.dumps(v) for v in value}) < len(value):
                raise ConfigError(f"{name}: lists a value twice: {value!r}")
        elif not _isfield_value(value):
            raise ConfigError(f"{name}: must be one value (a number, string, boolean or a list of them), got {value!r}")
    return out


def _isfield_value(v: Any) -> bool:
    """A config field's value: a scalar, a list of scalars (``policy.hidden = [64, 64]``) or a table of them."""
    return (
        isinstance(v, _SCALARS)
        or (isinstance(v, list) and all(isinstance(x, _SCALARS) for x in v))
        or (isinstance(v, dict) and all(isinstance(x, _SCALARS) for x in v.values()))
    )


def _string_list(where: str, value: Any, allowed: tuple[str, ...] | None = None) -> tuple[str, ...]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ConfigError(f"{where}: must be a list of strings, got {value!r}")
    bad = [v for v in value if allowed is not None and v not in allowed]
    if bad:
        raise ConfigError(f"{where}: unknown {bad[0]!r}; allowed: {', '.join(allowed or ())}")
    return tuple(value)


def _evaluation(table: Mapping[str, Any], here: Path) -> Evaluation:
    known = [f.name for f in fields(Evaluation)]
    for key in table:
        if key not in known:
            raise ConfigError(f"evaluate.{key}: unknown key; allowed: {', '.join(known)}")
    motions = _string_list("evaluate.motions", table.get("motions", []), MOTIONS)
    targets = tuple(str((here / t).resolve()) for t in _string_list("evaluate.targets", table.get("targets", [])))
    for t in targets:
        if not Path(t).is_file():
            raise ConfigError(f"evaluate.targets: {t}: no such target file")
    seeds = table.get("seeds", [0])
    if (
        not isinstance(seeds, list)
        or not seeds
        or not all(isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in seeds)
    ):
        raise ConfigError(f"evaluate.seeds: must be a non-empty list of whole numbers >= 0, got {seeds!r}")
    duration = table.get("duration")
    if duration is not None and (
        isinstance(duration, bool) or not isinstance(duration, (int, float)) or not 0 < duration <= 1e6
    ):
        raise ConfigError(f"evaluate.duration: must be a number of seconds in (0, 1e6], got {duration!r}")
    nmpc = table.get("nmpc", False)
    if not isinstance(nmpc, bool):
        raise ConfigError(f"evaluate.nmpc: must be true or false, got {nmpc!r}")
    return Evaluation(
        motions=motions,
        targets=targets,
        seeds=tuple(seeds),
        duration=None if duration is None else float(duration),
        nmpc=nmpc,
    )


def _resources(table: Mapping[str, Any]) -> Resources:
    known = [f.name for f in fields(Resources)]
    for key in table:
        if key not in known:
            raise ConfigError(f"resources.{key}: unknown key; allowed: {', '.join(known)}")
    res = Resources(**table)
    _check("resources", res)
    return res


def _point_key(cfg: TaskConfig, evaluation: Evaluation) -> str:
    """Hash of everything a point's result depends on: its config, the evaluation and the target files' content."""
    digests = [hashlib.sha256(Path(t).read_bytes()).hexdigest() for t in evaluation.targets]
    blob = json.dumps(
        {"config": config_to_dict(cfg), "evaluation": asdict(evaluation), "targets": digests},
        sort_keys=True,
        default=str,
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate a sweep file (see the module docstring for its layout).

    Returns
    -------
    Sweep
        Its points, each with its config (or the config's refusal), key and overrides.

    Raises
    ------
    ConfigError
        Naming ``path`` and the first malformed field; nothing has run.
    """
    path = Path(path)
    data = read_toml(path, "sweep")
    try:
        return _parse(data, path)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def _head(data: Mapping[str, Any]) -> dict[str, Any]:
    """The file's tables checked, and its ``[sweep]`` table (``base`` given)."""
    for key in data:
        if key not in _TABLES:
            raise ConfigError(f"[{key}]: unknown table; allowed: {', '.join(_TABLES)}")
    head = _table(data, "sweep")
    for key in head:
        if key not in ("base", "objective"):
            raise ConfigError(f"sweep.{key}: unknown key; allowed: base, objective")
    if not isinstance(head.get("base"), str):
        raise ConfigError('sweep.base: missing: the task file the points modify, e.g. base = "planar_track.toml"')
    return head


def _point(
    index: int, overrides: dict, where: str, head: dict, here: Path, bases: dict, evaluation: Evaluation
) -> Point:
    """One point: its base (loaded once into ``bases``), its config (or the config's refusal) and its key."""
    base_name = overrides.get("base", head["base"])
    if not isinstance(base_name, str):
        raise ConfigError(f"{where}.base: must be a task file name, got {base_name!r}")
    base_path = (here / base_name).resolve()
    if str(base_path) not in bases:
        try:
            bases[str(base_path)] = load_config(base_path)
        except ConfigError as exc:
            raise ConfigError(f"{'sweep' if base_name == head['base'] else where}.base: {exc}") from None
    fields_only = {k: v for k, v in overrides.items() if k != "base"}
    urdf = fields_only.get("arm.urdf")
    if isinstance(urdf, str) and not urdf.startswith("example-robot-data:"):
        fields_only["arm.urdf"] = str((here / urdf).resolve())  # relative to the sweep file, as in a task file
    try:
        cfg, error = with_overrides(bases[str(base_path)], fields_only), None
        key = _point_key(cfg, evaluation)
    except ConfigError as exc:
        cfg, error = None, str(exc)
        key = (
            "invalid-"
            + hashlib.sha256(json.dumps([str(base_path), fields_only], sort_keys=True).encode()).hexdigest()[:12]
        )
    return Point(index=index, overrides=tuple(overrides.items()), base=base_path, config=cfg, error=error, key=key)


def _targets(points: list[Point], evaluation: Evaluation) -> dict:
    """The target CSVs read once per end-effector dimension of the points."""
    targets = {}
    for nc in sorted({p.config.nc for p in points if p.config is not None}):
        for t in evaluation.targets:
            try:
                targets[(t, nc)] = load_target_csv(t, nc)
            except InputError as exc:
                raise ConfigError(f"evaluate.targets: {exc}") from None
    return targets


def _parse(data: Mapping[str, Any], path: Path) -> Sweep:
    here = path.resolve().parent
    head = _head(data)
    common = _overrides("set", _table(data, "set"), grid=False)
    grid = _overrides("grid", _table(data, "grid"), grid=True)
    explicit = data.get("points", [])
    if not isinstance(explicit, list) or not all(isinstance(p, dict) for p in explicit):
        raise ConfigError("points: must be an array of tables, [[points]]")
    explicit = [_overrides(f"points[{i}]", p, grid=False) for i, p in enumerate(explicit)]
    if not grid and not explicit:
        raise ConfigError("[grid] and [[points]]: both missing or empty: nothing to sweep")
    evaluation = _evaluation(_table(data, "evaluate"), here)
    resources = _resources(_table(data, "resources"))

    combos = [dict(zip(grid, values)) for values in itertools.product(*grid.values())] if grid else []
    bases: dict[str, TaskConfig] = {}
    points: list[Point] = []
    seen: dict = {}
    for index, given in enumerate(combos + explicit):
        where = f"points[{index - len(combos)}]" if index >= len(combos) else "grid"
        point = _point(index, {**common, **given}, where, head, here, bases, evaluation)
        if point.key in seen:
            raise ConfigError(f"{where}: point {index} repeats point {seen[point.key]} (the same config)")
        seen[point.key] = index
        points.append(point)

    names = list(dict.fromkeys(k for p in points for k, _ in p.overrides))
    varied = tuple(k for k in names if len({json.dumps(field_value(p, k), default=str) for p in points}) > 1)
    objective = head.get("objective", "rms_error_m" if evaluation.tracking else "val_gap")
    allowed = evaluation.figures + ("train_time_s",)
    if objective not in allowed:
        raise ConfigError(
            f"sweep.objective: {objective!r} is not measured by this sweep; allowed: {', '.join(allowed)}"
        )
    return Sweep(
        path=path,
        objective=objective,
        points=tuple(points),
        fields=tuple(names),
        varied=varied,
        evaluation=evaluation,
        resources=resources,
        targets=_targets(points, evaluation),
    )
