"""Controller files: versioned NumPy ``.npz`` archives, read without pickle.

Format ``rhnc-controller`` version 1. Members (all plain arrays; the archive
is read with ``allow_pickle=False``, so no file can run code):

``format``   string ``"rhnc-controller"``
``version``  integer format version (this rhnc reads 1)
``meta``     JSON string: ``config`` (the task config as a nested dict),
             ``training`` (steps, wall time, validation and reference costs,
             history) and ``rhnc_version``
``W1`` ``b1`` ``W2`` ``b2`` ``scale``
             stacked stage parameters, shapes of :mod:`rhnc.policy`
             (``T = dynamics.horizon``, ``n = order * nc``, ``m = nc``,
             ``nu = policy.hidden``), float, all finite
``opt_0000``...  optimiser state, only in checkpoints (for ``--resume``)

A file that is not a zip archive, is truncated, has a bad checksum, lacks a
member, comes from a newer format version, or holds wrong shapes or
non-finite weights is refused with a :class:`~rhnc.errors.ControllerFileError`
naming the problem. Files are written to a temporary name and renamed, so an
interrupted save never leaves a half-written controller behind.
"""

from __future__ import annotations

import json
import os
import zipfile
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .config import TaskConfig, config_from_dict, config_to_dict
from .errors import ConfigError, ControllerFileError
from .policy import PARAM_NAMES

__all__ = ["FORMAT", "VERSION", "ControllerData", "save_controller", "load_controller", "expected_shapes"]

FORMAT = "rhnc-controller"
VERSION = 1


@dataclass(frozen=True, eq=False)
class ControllerData:
    """The validated content of a controller file."""

    config: TaskConfig
    params: dict
    scale: np.ndarray
    training: dict
    opt_state: list = field(default_factory=list)


def expected_shapes(cfg: TaskConfig) -> dict[str, tuple[int, ...]]:
    """Array shapes a controller for ``cfg`` must have."""
    T, n, m, nu = cfg.dynamics.horizon, cfg.task.order * cfg.nc, cfg.nc, cfg.policy.hidden
    return {"W1": (T, nu, n), "b1": (T, nu), "W2": (T, m, nu), "b2": (T, m), "scale": (T, n)}


def _package_version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("rhnc")
    except PackageNotFoundError:
        return "unknown"


def save_controller(path: str | Path, trained: Any, *, with_optimizer: bool = False) -> Path:
    """Write a trained controller (a :class:`rhnc.train.Trained`) to ``path``.

    Parameters
    ----------
    with_optimizer
        Also store the optimiser state, making the file a checkpoint that
        ``rhnc train --resume`` can continue from.
    """
    path = Path(path)
    training = {
        "steps": trained.steps_done, "wall_time_s": trained.wall_time_s,
        "val_cost": trained.history["val_cost"][-1] if trained.history["val_cost"] else None,
        "reference_cost": trained.reference_cost, "history": trained.history,
    }
    meta = {"config": config_to_dict(trained.config), "training": training, "rhnc_version": _package_version()}
    arrays = {k: np.asarray(trained.params[k]) for k in PARAM_NAMES}
    arrays["scale"] = np.asarray(trained.scale)
    if with_optimizer:
        arrays.update({f"opt_{i:04d}": np.asarray(v) for i, v in enumerate(trained.opt_state)})
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.savez(fh, format=np.array(FORMAT), version=np.array(VERSION), meta=np.array(json.dumps(meta)), **arrays)
    os.replace(tmp, path)
    return path


def load_controller(path: str | Path) -> ControllerData:
    """Read and validate a controller file.

    Raises
    ------
    ControllerFileError
        If the file is missing, unreadable, corrupt, foreign, too new or malformed.
    """
    path = Path(path)
    where = f"{path}"
    if not path.is_file():
        raise ControllerFileError(f"{where}: no such controller file")
    try:
        with np.load(path, allow_pickle=False) as z:
            names = set(z.files)
            data = {k: z[k] for k in names}
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError) as exc:
        raise ControllerFileError(f"{where}: not a readable controller file (truncated or corrupt: {exc})") from None
    for key in ("format", "version", "meta"):
        if key not in data:
            raise ControllerFileError(f"{where}: not an rhnc controller file (no '{key}' member)")
    if data["format"].shape != () or str(data["format"]) != FORMAT:
        raise ControllerFileError(f"{where}: not an rhnc controller file (format {str(data['format'])[:40]!r})")
    try:
        version = int(data["version"])
    except (TypeError, ValueError):
        raise ControllerFileError(f"{where}: invalid format version {data['version']!r}") from None
    if version > VERSION:
        raise ControllerFileError(f"{where}: written by a newer rhnc (format version {version}); this rhnc reads version {VERSION}: upgrade rhnc")
    if version < 1:
        raise ControllerFileError(f"{where}: invalid format version {version}")
    try:
        meta = json.loads(str(data["meta"]))
        config = config_from_dict(meta["config"])
        training = dict(meta.get("training", {}))
    except (json.JSONDecodeError, KeyError, TypeError, AttributeError) as exc:
        raise ControllerFileError(f"{where}: corrupt metadata ({exc.__class__.__name__}: {exc})") from None
    except ConfigError as exc:
        raise ControllerFileError(f"{where}: its task config is invalid ({exc})") from None
    shapes = expected_shapes(config)
    for key, shape in shapes.items():
        if key not in data:
            raise ControllerFileError(f"{where}: missing array '{key}'")
        a = data[key]
        if a.dtype.kind != "f":
            raise ControllerFileError(f"{where}: array '{key}' has dtype {a.dtype}, expected floating point")
        if a.shape != shape:
            raise ControllerFileError(f"{where}: array '{key}' has shape {a.shape}, expected {shape} for this task")
        if not np.all(np.isfinite(a)):
            raise ControllerFileError(f"{where}: array '{key}' holds non-finite values")
    opt = [data[k] for k in sorted(n for n in names if n.startswith("opt_"))]
    return ControllerData(
        config=config, params={k: data[k] for k in PARAM_NAMES}, scale=data["scale"], training=training, opt_state=opt,
    )
