"""Sweeps: many controllers trained and compared, each point a Ray task.

A sweep file (TOML) names a base task file and the points to train: a grid
(every combination of the listed values) and/or an explicit list of
overrides, each a dotted config field (``dynamics.horizon``, ``policy.hidden``,
``cost.r``, ``train.seed``, ...; ``base`` picks another task file, to compare
robots). For every point the training's validation cost is reported against
the reference law's cost (:meth:`rhnc.interfaces.Problem.reference_rollout`: the clipped Riccati law); optionally
the point is tracked in closed loop (:func:`rhnc.online.loop.simulate`) on
generated motions and target CSVs, and compared with online NMPC
(:func:`rhnc.analysis.benchmark.bench_task`, the ``rhnc bench --quick`` options)::

    [sweep]
    base = "planar_track.toml"        # relative to the sweep file
    objective = "rms_error_m"         # the progress bar's running best (lower is better)

    [set]                             # applied to every point
    "train.steps" = 1000

    [grid]                            # every combination
    "dynamics.horizon" = [10, 25]
    "policy.hidden" = [16, 32]

    [[points]]                        # explicit points, after the grid's
    "cost.r" = 0.01

    [evaluate]
    motions = ["lissajous"]           # generated target motions (rhnc.online.targets.MOTIONS)
    targets = []                      # target CSV files (t,x,y[,z]), relative to the sweep file
    seeds = [0]                       # every motion and CSV is run with every seed
    duration = 10.0                   # [s]; default track.duration (a CSV: its own length)
    nmpc = false                      # the quick comparison with online NMPC (needs CasADi)

    [resources]                       # what Ray reserves for each point
    cpus = 1.0
    gpus = 0.0
    max_retries = 3                   # reruns of a point whose worker process was lost

A malformed sweep file (an unknown table or key, a field no config has, a grid
entry that is not a list of values, a missing base or target file) is refused
by :func:`load_sweep` with a :class:`~rhnc.errors.ConfigError` naming it.
A point whose values the config refuses (``policy.hidden = 0``) is not: it is
recorded as failed with the config's message, like a point whose training
diverges or whose worker is lost beyond its retries, and the others go on.

:func:`run_sweep` writes, in the output directory, ``points/<key>/controller.npz``
and ``points/<key>/result.json`` for every finished point (``key`` hashes the
point's whole config and evaluation, so ``resume=True`` skips exactly the points
already done), ``sweep.csv`` and ``sweep.json`` after every point, and at the
end the figures of :func:`rhnc.analysis.plots.plot_sweep_fields` and
:func:`rhnc.analysis.plots.plot_tradeoff`. Ray is imported only here, when a sweep runs.
"""

from __future__ import annotations

import csv
import hashlib
import itertools
import json
import math
import os
import socket
import tempfile
import time
import traceback
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any, Callable, Mapping

import numpy as np

from rhnc.analysis.outputs import write_json
from rhnc.config import TaskConfig, _check, _f, check_field, config_to_dict, load_config, read_toml, with_overrides
from rhnc.errors import ConfigError, InputError, RhncError
from rhnc.online.targets import MOTIONS, load_target_csv, resample, target_trajectory

__all__ = [
    "Evaluation",
    "Resources",
    "Point",
    "Sweep",
    "load_sweep",
    "run_point",
    "run_sweep",
    "pareto_front",
    "VALIDATION_FIGURES",
    "TRACKING_FIGURES",
    "NMPC_FIGURES",
]

VALIDATION_FIGURES = ("val_cost", "reference_cost", "val_gap")
TRACKING_FIGURES = ("rms_error_m", "max_error_m", "effort", "joint_limit_violations")
NMPC_FIGURES = ("suboptimality_median", "suboptimality_p95", "closed_loop_cost_ratio", "step_time_ratio")
_TABLES = ("sweep", "set", "grid", "points", "evaluate", "resources")
_SCALARS = (bool, int, float, str)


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
        return " ".join(f"{k.rpartition('.')[2]}={_value(self, k)}" for k in varied) or f"point {self.index}"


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


def _value(point: Point, key: str) -> Any:
    """The value of a field at a point: its override, else the base config's."""
    given = dict(point.overrides)
    if key == "base":
        return given.get("base", point.base.name)
    if key in given or point.config is None:
        return given.get(key, "")
    section, _, name = key.partition(".")
    return getattr(getattr(point.config, section), name)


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
            if not isinstance(value, list) or not value or not all(_is_value(v) for v in value):
                raise ConfigError(f"{name}: must be a non-empty list of values, got {value!r}")
            if len({json.dumps(v) for v in value}) < len(value):
                raise ConfigError(f"{name}: lists a value twice: {value!r}")
        elif not _is_value(value):
            raise ConfigError(f"{name}: must be one value (a number, string, boolean or a list of them), got {value!r}")
    return out


def _is_value(v: Any) -> bool:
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


def _parse(data: Mapping[str, Any], path: Path) -> Sweep:
    here = path.resolve().parent
    for key in data:
        if key not in _TABLES:
            raise ConfigError(f"[{key}]: unknown table; allowed: {', '.join(_TABLES)}")
    head = _table(data, "sweep")
    for key in head:
        if key not in ("base", "objective"):
            raise ConfigError(f"sweep.{key}: unknown key; allowed: base, objective")
    if not isinstance(head.get("base"), str):
        raise ConfigError('sweep.base: missing: the task file the points modify, e.g. base = "planar_track.toml"')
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
    points: list = []
    seen: dict = {}
    for index, given in enumerate(combos + explicit):
        overrides = {**common, **given}
        where = f"points[{index - len(combos)}]" if index >= len(combos) else "grid"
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
        if key in seen:
            raise ConfigError(f"{where}: point {index} repeats point {seen[key]} (the same config)")
        seen[key] = index
        points.append(
            Point(index=index, overrides=tuple(overrides.items()), base=base_path, config=cfg, error=error, key=key)
        )

    names = list(dict.fromkeys(k for p in points for k, _ in p.overrides))
    varied = tuple(k for k in names if len({json.dumps(_value(p, k), default=str) for p in points}) > 1)
    objective = head.get("objective", "rms_error_m" if evaluation.tracking else "val_gap")
    allowed = evaluation.figures + ("train_time_s",)
    if objective not in allowed:
        raise ConfigError(
            f"sweep.objective: {objective!r} is not measured by this sweep; allowed: {', '.join(allowed)}"
        )
    targets = {}
    for nc in sorted({p.config.nc for p in points if p.config is not None}):
        for t in evaluation.targets:
            try:
                targets[(t, nc)] = load_target_csv(t, nc)
            except InputError as exc:
                raise ConfigError(f"evaluate.targets: {exc}") from None
    return Sweep(
        path=path,
        objective=objective,
        points=tuple(points),
        fields=tuple(names),
        varied=varied,
        evaluation=evaluation,
        resources=resources,
        targets=targets,
    )


# ---- one point (runs in a Ray worker, or directly) ----


def _tracking(ctrl, cfg: TaskConfig, evaluation: Evaluation, targets: Mapping[str, tuple]) -> tuple[dict, list]:
    """Closed-loop runs of every motion and target CSV with every seed, as ``rhnc track`` runs them."""
    from rhnc.factory import arm_for
    from rhnc.online.loop import simulate

    arm = arm_for(cfg)
    sources = [(m, None) for m in evaluation.motions] + [(Path(t).stem, targets[t]) for t in evaluation.targets]
    runs = []
    for label, samples in sources:
        for seed in evaluation.seeds:
            if samples is None:
                t0, target = target_trajectory(cfg, arm, kind=label, duration=evaluation.duration, seed=seed)
            else:
                t0, target = (
                    float(samples[0][0]),
                    resample(samples[0], samples[1], cfg.dynamics.dt, evaluation.duration),
                )
            m = simulate(ctrl, arm, cfg, target, t0=t0, seed=seed).metrics
            runs.append({"target": label, "seed": seed, **{k: m[k] for k in TRACKING_FIGURES}})
    figures = {
        "rms_error_m": float(np.mean([r["rms_error_m"] for r in runs])),
        "max_error_m": float(np.max([r["max_error_m"] for r in runs])),
        "effort": float(np.mean([r["effort"] for r in runs])),
        "joint_limit_violations": int(np.sum([r["joint_limit_violations"] for r in runs])),
    }
    for label, _ in sources:
        figures[f"rms_error_m[{label}]"] = float(np.mean([r["rms_error_m"] for r in runs if r["target"] == label]))
    return figures, runs


def run_point(cfg: TaskConfig, evaluation: Evaluation, targets: Mapping[str, tuple] | None = None) -> dict:
    """Train one point and evaluate it; never raises for a failure of the point itself.

    Parameters
    ----------
    cfg
        The point's task.
    evaluation
        What to measure.
    targets
        ``path -> (times, positions)`` of the target CSVs in ``evaluation.targets``
        (read by the driver, so workers need not see its files).

    Returns
    -------
    dict
        ``status`` (``"ok"`` or ``"failed"``), ``figures``, ``runs`` (per closed-loop
        run), ``controller`` (the controller file's bytes), ``train_time_s``,
        ``point_time_s``, ``worker`` (host and process id); or ``error`` and ``traceback``.
    """
    from rhnc.policy.files import save_controller
    from rhnc.policy.runtime import load
    from rhnc.training.trainer import train

    tic = time.perf_counter()
    worker = {"host": socket.gethostname(), "pid": os.getpid()}
    try:
        trained = train(cfg)
        with tempfile.TemporaryDirectory() as tmp:
            path = save_controller(Path(tmp) / "controller.npz", trained)
            blob, ctrl = path.read_bytes(), load(path)
        ref = trained.reference_cost
        gap = trained.val_cost / ref - 1.0 if ref is not None and math.isfinite(ref) and ref > 0 else float("nan")
        figures: dict[str, Any] = {"val_cost": trained.val_cost, "reference_cost": ref, "val_gap": gap}
        runs: list = []
        if evaluation.tracking:
            tracked, runs = _tracking(ctrl, cfg, evaluation, targets or {})
            figures.update(tracked)
        if evaluation.nmpc:
            from rhnc.analysis.benchmark import QUICK, bench_task

            r = bench_task(cfg, ctrl, QUICK, log=lambda _: None).to_dict()
            figures.update({k: r[k] for k in NMPC_FIGURES})
        return {
            "status": "ok",
            "figures": figures,
            "runs": runs,
            "controller": blob,
            "train_time_s": trained.wall_time_s,
            "steps": trained.steps_done,
            "point_time_s": time.perf_counter() - tic,
            "worker": worker,
        }
    except Exception as exc:  # noqa: BLE001 - a failing point is recorded with its error and the sweep goes on
        message = str(exc) if isinstance(exc, RhncError) else f"{type(exc).__name__}: {exc}"
        return {
            "status": "failed",
            "error": message,
            "traceback": traceback.format_exc(limit=8),
            "point_time_s": time.perf_counter() - tic,
            "worker": worker,
        }


def _point_task(cfg: TaskConfig, evaluation: Evaluation, targets: Mapping[str, tuple]) -> dict:
    """:func:`run_point` as a Ray task: each point starts as in a fresh process (a float64 point turns on
    JAX's x64 mode for the whole worker, which would change the float32 points it runs next)."""
    import jax

    jax.config.update("jax_enable_x64", False)
    return run_point(cfg, evaluation, targets)


# ---- the driver ----


def pareto_front(error: np.ndarray, effort: np.ndarray) -> np.ndarray:
    """Mask ``(N,)`` of the points no other point beats on both (lower is better; NaN never on the front).

    A point is dominated when another is at least as good on both figures and
    better on one.
    """
    e, u = np.asarray(error, float), np.asarray(effort, float)
    ok = np.isfinite(e) & np.isfinite(u)
    front = ok.copy()
    for i in np.flatnonzero(ok):
        others = ok & (e <= e[i]) & (u <= u[i]) & ((e < e[i]) | (u < u[i]))
        front[i] = not others.any()
    return front


def _row(sweep: Sweep, point: Point, result: dict | None) -> dict:
    row: dict[str, Any] = {"point": point.index, "key": point.key}
    row.update({k: _value(point, k) for k in sweep.fields})
    result = result or {"status": "pending"}
    row["status"] = result["status"]
    row.update(result.get("figures", {}))
    for k in ("train_time_s", "point_time_s", "controller", "error"):
        row[k] = result.get(k, "")
    return row


def _write_tables(sweep: Sweep, out: Path, results: dict[int, dict], extra: dict) -> list[dict]:
    """``sweep.csv`` (one row per point) and ``sweep.json`` (rows, per-run records and the summary)."""
    rows = [_row(sweep, p, results.get(p.index)) for p in sweep.points]
    columns = list(dict.fromkeys(k for r in rows for k in r))
    first = ["point", "key", *sweep.fields, "status"]
    last = ["train_time_s", "point_time_s", "controller", "error"]
    columns = first + [c for c in columns if c not in first + last] + last
    tmp = out / "sweep.csv.tmp"
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=columns, restval="")
        w.writeheader()
        w.writerows(rows)
    os.replace(tmp, out / "sweep.csv")
    records = [
        {
            **r,
            "overrides": dict(p.overrides),
            "runs": results.get(p.index, {}).get("runs", []),
            "worker": results.get(p.index, {}).get("worker"),
        }
        for r, p in zip(rows, sweep.points)
    ]
    write_json(
        {
            "sweep": str(sweep.path.resolve()),
            "objective": sweep.objective,
            "varied": list(sweep.varied),
            "evaluation": asdict(sweep.evaluation),
            "resources": asdict(sweep.resources),
            **extra,
            "points": records,
        },
        out / "sweep.json",
    )
    return rows


def _store(out: Path, point: Point, result: dict) -> dict:
    """Write a finished point's controller and result under ``points/<key>/``; the result file comes last."""
    where = out / "points" / point.key
    where.mkdir(parents=True, exist_ok=True)
    blob = result.pop("controller", None)
    if blob is not None:
        tmp = where / "controller.npz.tmp"
        tmp.write_bytes(blob)
        os.replace(tmp, where / "controller.npz")
        result["controller"] = str(Path("points") / point.key / "controller.npz")
    write_json({"overrides": dict(point.overrides), **result}, where / "result.json.tmp")
    os.replace(where / "result.json.tmp", where / "result.json")
    return result


def _stored(out: Path, point: Point) -> dict | None:
    """A finished point's result on disk (a successful one with its controller), else ``None``."""
    where = out / "points" / point.key
    try:
        result = json.loads((where / "result.json").read_text())
    except (OSError, ValueError):
        return None
    if result.get("status") != "ok" or not (where / "controller.npz").is_file():
        return None
    return result


def _check_reachable(address: str) -> None:
    """Refuse at once a ``host:port`` where nothing listens (Ray itself would retry for minutes)."""
    host, sep, port = address.rpartition(":")
    if "://" in address or not sep or not port.isdigit():  # 'auto', or a client address: left to Ray
        return
    try:
        socket.create_connection((host, int(port)), timeout=5).close()
    except OSError as exc:
        raise InputError(
            f"--address {address}: no Ray cluster answers there ({exc.strerror or exc}); start one "
            "with 'ray start --head', or leave --address out to run Ray on this machine"
        ) from None


def _connect(address: str | None):
    """Ray, initialised here (locally, or on the cluster at ``address``) unless it already is; and whether we did."""
    import logging

    try:
        import ray
    except ImportError:
        raise InputError("rhnc sweep needs Ray: pip install 'rhnc[sweep]'") from None
    if ray.is_initialized():
        return ray, False
    if address is not None:
        _check_reachable(address)
    import rhnc

    # The workers import the driver's rhnc, shipped with the job: a cluster need not have it installed.
    options: dict[str, Any] = {
        "log_to_driver": False,
        "logging_level": logging.WARNING,
        "runtime_env": {"py_modules": [str(Path(rhnc.__file__).parent)]},
    }
    if address is None:
        options["include_dashboard"] = False
    try:
        ray.init(address=address, **options)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise InputError(f"--address {address}: cannot connect to a Ray cluster ({exc})") from None
    return ray, True


Progress = Callable[[Point, dict, "dict | None"], None]  # (point, its result, the best so far)


def run_sweep(
    sweep: Sweep,
    out: str | Path,
    *,
    address: str | None = None,
    max_parallel: int | None = None,
    resume: bool = False,
    progress: Progress | None = None,
) -> dict:
    """Run every point of a sweep as a Ray task and write the results.

    Parameters
    ----------
    sweep
        From :func:`load_sweep`.
    out
        Output directory.
    address
        A running Ray cluster (``host:port``, or ``"auto"``); ``None`` starts Ray on
        this machine (unless Ray is already initialised in this process).
    max_parallel
        At most this many points in flight; ``None``: as many as the cluster's resources allow.
    resume
        Skip the points whose results are already in ``out``; without it, a
        directory holding a sweep's results is refused.
    progress
        Called after each point with the point, its result and the best one so far.

    Returns
    -------
    dict
        ``rows`` (as in ``sweep.csv``), ``ok``, ``failed``, ``resumed`` (counts),
        ``best`` (row), ``wall_time_s`` and ``figures`` (paths).
    """
    out = Path(out)
    if (out / "points").is_dir() and any((out / "points").iterdir()) and not resume:
        raise InputError(f"{out}: holds results of a sweep; add --resume to continue it, or choose another directory")
    tic = time.perf_counter()
    results: dict[int, dict] = {}
    for p in sweep.points:
        if p.config is None:
            results[p.index] = {"status": "failed", "error": p.error}
        elif resume and (stored := _stored(out, p)) is not None:
            results[p.index] = {**stored, "resumed": True}
    resumed = sum(1 for r in results.values() if r.get("resumed"))
    todo = [p for p in sweep.points if p.index not in results]
    ray, started = _connect(address) if todo else (None, False)  # first: a wrong address leaves nothing behind
    out.mkdir(parents=True, exist_ok=True)
    best: dict | None = None

    def better(row: dict) -> bool:
        v = row.get(sweep.objective)
        return isinstance(v, (int, float)) and math.isfinite(v) and (best is None or v < best[sweep.objective])

    def finish(point: Point, result: dict, write: bool = True) -> None:
        nonlocal best
        results[point.index] = result
        row = _row(sweep, point, result)
        if result["status"] == "ok" and better(row):
            best = {**row, "label": point.label(sweep.varied)}
        if write:
            _write_tables(sweep, out, results, {})
        if progress is not None:
            progress(point, result, best)

    for p in sweep.points:
        if p.index in results:
            finish(p, results[p.index], write=False)
    _write_tables(sweep, out, results, {})
    if todo:
        assert ray is not None  # connected above whenever there is work to do
        res = sweep.resources
        task = ray.remote(max_retries=res.max_retries, retry_exceptions=False)(_point_task)
        pending: dict = {}
        queue = list(todo)
        try:
            while queue or pending:
                while queue and (max_parallel is None or len(pending) < max_parallel):
                    p = queue.pop(0)
                    assert p.config is not None  # a point without a config failed to build and was never queued
                    targets = {t: sweep.targets[(t, p.config.nc)] for t in sweep.evaluation.targets}
                    ref = task.options(num_cpus=res.cpus, num_gpus=res.gpus, name=f"rhnc-sweep-{p.key}").remote(
                        p.config, sweep.evaluation, targets
                    )
                    pending[ref] = p
                done, _ = ray.wait(list(pending), num_returns=1)
                for ref in done:
                    p = pending.pop(ref)
                    try:
                        result = ray.get(ref)
                    except ray.exceptions.RayError as exc:  # the worker died beyond its retries, or the node
                        result = {
                            "status": "failed",
                            "error": f"worker lost after {res.max_retries} retries: "
                            f"{type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}",
                        }
                    finish(p, _store(out, p, result))
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
            if started:
                ray.shutdown()
    wall = time.perf_counter() - tic
    rows = [_row(sweep, p, results.get(p.index)) for p in sweep.points]
    ok = [r for r in rows if r["status"] == "ok"]
    front = []
    if ok and sweep.evaluation.tracking:
        mask = pareto_front(np.array([r["rms_error_m"] for r in ok]), np.array([r["effort"] for r in ok]))
        front = [r["point"] for r, m in zip(ok, mask) if m]
    summary = {
        "ok": len(ok),
        "failed": sum(r["status"] == "failed" for r in rows),
        "resumed": resumed,
        "wall_time_s": wall,
        "best": best,
        "pareto_points": front,
    }
    rows = _write_tables(sweep, out, results, summary)
    figures = _plot(sweep, rows, front, out) if ok else []
    return {"rows": rows, **summary, "figures": [str(f) for f in figures]}


def _plot(sweep: Sweep, rows: list[dict], front: list[int], out: Path) -> list[Path]:
    """The sweep's figures: each figure against each varied field; tracking error against effort."""
    from rhnc.analysis.plots import plot_sweep_fields, plot_tradeoff

    ok = [r for r in rows if r["status"] == "ok"]
    shown = [
        f
        for f in ("val_gap", "rms_error_m", "effort", "joint_limit_violations", *NMPC_FIGURES, "train_time_s")
        if any(isinstance(r.get(f), (int, float)) and math.isfinite(r[f]) for r in ok)
    ]
    varied = [k for k in sweep.varied if len({json.dumps(r[k], default=str) for r in ok}) > 1]
    paths = []
    if varied:  # lists and tables of values are drawn as categories, by their text
        shown_rows = [
            {**r, **{k: r[k] if isinstance(r[k], (int, float, str)) else str(r[k]) for k in varied}} for r in ok
        ]
        paths.append(plot_sweep_fields(shown_rows, varied, shown, out / "sweep_fields.png"))
    if sweep.evaluation.tracking:
        labels = {p.index: p.label(sweep.varied) for p in sweep.points}
        paths.append(plot_tradeoff(ok, front, labels, out / "sweep_tradeoff.png"))
    return paths
