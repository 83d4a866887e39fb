"""Controller files: versioned NumPy ``.npz`` archives, read without pickle.

Format ``rhnc-controller`` version 2 (version 1 is read too). Members (all plain arrays; the archive
is read with ``allow_pickle=False``, so no file can run code):

``format``   string ``"rhnc-controller"``
``version``  integer format version (this rhnc reads 1 and 2)
``meta``     JSON string: ``config`` (the sections that define the problem
             and the controller, :data:`rhnc.config.PROBLEM_SECTIONS`), ``training``
             (steps, wall time, validation and reference costs, history, and the
             ``train`` section it ran with), ``run`` (the run sections of the task
             file, :data:`rhnc.config.RUN_SECTIONS`: only the defaults a later
             closed-loop run starts from) and ``rhnc_version``. A version-1 file
             has the whole task config in ``config``.
``W1`` ``b1`` ``W2`` ``b2`` ``scale``
             stacked stage parameters, shapes of :mod:`rhnc.policy.network`
             (``T = dynamics.horizon``; Cartesian tasks ``n = order * nc``, ``m = nc``, joint-space
             tasks :func:`rhnc.problems.factory.dimensions`; ``nu = policy.hidden``); with several hidden
             layers ``W1 b1 .. W{L+1} b{L+1}``; float, all finite
``u_max``    bound of each command component ``(m,)``, positive (version 2;
             a version-1 file has the one bound ``bounds.u_max`` of its config)
``opt_0000``...  optimiser state, only in checkpoints (for ``--resume``)

A file that is not a zip archive, is truncated, has a bad checksum (every
member carries a CRC-32 that is checked on reading), lacks a member, holds
pickled objects, comes from a newer format version, has corrupt metadata, or
holds wrong shapes, non-floating, non-finite or implausibly large
(``|value| > MAX_ABS``) weights is refused with a
:class:`~rhnc.errors.ControllerFileError` naming the problem; nothing in it is
executed. The magnitude limit also guarantees that every back end (NumPy, C in
float or double, ONNX) evaluates the networks without overflow. Files are
written to a temporary name and renamed, so an interrupted save never leaves a
half-written controller behind.
"""

from __future__ import annotations

import json
import os
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import numpy as np

from rhnc.config import PROBLEM_SECTIONS, RUN_SECTIONS, TaskConfig, config_from_dict, config_to_dict
from rhnc.errors import ConfigError, ControllerFileError
from rhnc.policy.network import param_names
from rhnc.policy.record import HISTORY_KEYS, SELECTION_KEYS, Trained, empty_history
from rhnc.problems.factory import dimensions, input_angles

__all__ = [
    "FORMAT",
    "VERSION",
    "MAX_ABS",
    "save_controller",
    "load_controller",
    "expected_shapes",
    "check_arrays",
    "trained_from_record",
]

FORMAT = "rhnc-controller"
VERSION = 2
_ZIP_MAGIC = b"PK\x03\x04"
MAX_ABS = 1.0e12  # largest |weight| or |scale| accepted: far above any trained value, far below float overflow


def expected_shapes(cfg: TaskConfig) -> dict[str, tuple[int, ...]]:
    """Array shapes a controller for ``cfg`` must have."""
    (n, m), T = dimensions(cfg), cfg.dynamics.horizon
    widths = (n + 2 * input_angles(cfg), *cfg.policy.layers, m)
    shapes: dict[str, tuple[int, ...]] = {}
    for i, (a, b) in enumerate(zip(widths[:-1], widths[1:]), start=1):
        shapes[f"W{i}"], shapes[f"b{i}"] = (T, b, a), (T, b)
    return {**shapes, "scale": (T, widths[0]), "u_max": (m,)}


def _package_version() -> str:
    try:
        return version("rhnc")
    except PackageNotFoundError:
        return "unknown"


def save_controller(path: str | Path, trained: Trained, *, with_optimizer: bool = False) -> Path:
    """Write a trained controller to ``path``.

    Parameters
    ----------
    with_optimizer
        Also store the optimiser state, making the file a checkpoint that
        ``rhnc train --resume`` can continue from.
    """
    path = Path(path)
    full = config_to_dict(trained.config)
    meta = {
        "config": {k: v for k, v in full.items() if k in PROBLEM_SECTIONS},
        "training": {**trained.training, "train": full["train"]},
        "run": {k: v for k, v in full.items() if k in RUN_SECTIONS},
        "rhnc_version": _package_version(),
    }
    arrays = {k: np.asarray(trained.params[k]) for k in param_names(len(trained.config.policy.layers))}
    arrays["scale"] = np.asarray(trained.scale)
    arrays["u_max"] = np.asarray(trained.u_max, dtype=np.float64)
    if with_optimizer:
        arrays.update({f"opt_{i:04d}": np.asarray(v) for i, v in enumerate(trained.opt_state)})
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        members = {
            "format": np.array(FORMAT),
            "version": np.array(VERSION),
            "meta": np.array(json.dumps(meta)),
            **arrays,
        }
        np.savez(fh, allow_pickle=False, **members)
    os.replace(tmp, path)
    return path


def _read_members(fh, where: str) -> dict[str, np.ndarray]:
    """Every member of the open archive ``fh`` as an array, never unpickling; damage raises ControllerFileError."""
    magic = fh.read(4)
    if magic != _ZIP_MAGIC:
        if _ZIP_MAGIC.startswith(magic):
            raise ControllerFileError(
                f"{where}: "
                + ("empty file, not a controller" if not magic else f"truncated controller file ({len(magic)} bytes)")
            )
        raise ControllerFileError(
            f"{where}: not an rhnc controller file (not a zip archive; expected an .npz written by rhnc train)"
        )
    fh.seek(0)
    try:
        with np.load(fh, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except ValueError as exc:
        if "allow_pickle" in str(exc):
            raise ControllerFileError(
                f"{where}: holds pickled Python objects, which are never loaded "
                "(a controller file holds plain arrays only)"
            ) from None
        raise ControllerFileError(f"{where}: not a readable controller file (truncated or corrupt: {exc})") from None
    except Exception as exc:  # noqa: BLE001 - any failure to parse an untrusted archive means it is damaged
        raise ControllerFileError(
            f"{where}: not a readable controller file (truncated or corrupt: {exc.__class__.__name__}: {exc})"
        ) from None


def load_controller(path: str | Path) -> Trained:
    """Read and validate a controller file.

    Raises
    ------
    ControllerFileError
        If the file is missing, unreadable, corrupt, foreign, too new or malformed.
    """
    path = Path(path)
    where = f"{path}"
    if not path.is_file():
        raise ControllerFileError(
            f"{where}: " + ("is a directory, not a controller file" if path.is_dir() else "no such controller file")
        )
    try:
        with open(path, "rb") as fh:
            data = _read_members(fh, where)
    except OSError as exc:
        raise ControllerFileError(f"{where}: cannot read the controller file ({exc.strerror or exc})") from None
    names = set(data)
    for key in ("format", "version", "meta"):
        if key not in data:
            raise ControllerFileError(f"{where}: not an rhnc controller file (no '{key}' member)")
    if data["format"].shape != () or str(data["format"]) != FORMAT:
        raise ControllerFileError(f"{where}: not an rhnc controller file (format {str(data['format'])[:40]!r})")
    if data["version"].shape != () or data["version"].dtype.kind not in "iu":
        raise ControllerFileError(f"{where}: invalid format version {str(data['version'])[:40]!r}")
    version = int(data["version"])
    if version > VERSION:
        raise ControllerFileError(
            f"{where}: written by a newer rhnc (format version {version}); this rhnc reads version {VERSION}: upgrade rhnc"
        )
    if version < 1:
        raise ControllerFileError(f"{where}: invalid format version {version}")
    try:
        if data["meta"].shape != () or data["meta"].dtype.kind != "U":
            raise TypeError(
                f"'meta' must be a JSON string, got a {data['meta'].dtype} array of shape {data['meta'].shape}"
            )
        meta = json.loads(str(data["meta"]))
        training = dict(meta.get("training", {}))
        parts = {**meta["config"], **meta.get("run", {})}
        if "train" in training:
            parts["train"] = training.pop("train")
        config = config_from_dict(parts)
    except ConfigError as exc:
        raise ControllerFileError(f"{where}: its task config is invalid ({exc})") from None
    except (ValueError, KeyError, TypeError, AttributeError) as exc:  # ValueError includes json.JSONDecodeError
        raise ControllerFileError(f"{where}: corrupt metadata ({exc.__class__.__name__}: {exc})") from None
    if version == 1:  # one bound for every component, from the config (version-1 files hold Cartesian tasks)
        if config.bounds is None:
            raise ControllerFileError(f"{where}: a version-1 file of a task without [bounds]")
        data["u_max"] = np.full(config.nc, float(config.bounds.u_max))
    check_arrays(where, config, data)
    opt = [data[k] for k in sorted(n for n in names if n.startswith("opt_"))]
    return trained_from_record(where, config, data, training, opt)


def trained_from_record(
    where: str, config: TaskConfig, arrays: dict, training: dict, opt_state: list | None = None
) -> Trained:
    """A :class:`Trained` from checked arrays and a training record (as a controller file stores them).

    A record with missing entries (an export's, an old file's) gives an empty
    history and no reference cost; a malformed one is refused.
    """
    try:
        history = training.get("history") or empty_history()
        keys = HISTORY_KEYS + tuple(k for k in SELECTION_KEYS if k in history)  # selection's: where it ran
        history = {k: [float(v) for v in history[k]] for k in keys}
        reference = training.get("reference_cost")
        names = param_names(len(config.policy.layers))
        return Trained(
            config=config,
            params={k: arrays[k] for k in names},
            scale=arrays["scale"],
            u_max=np.asarray(arrays["u_max"], dtype=np.float64),
            history=history,
            steps_done=int(training.get("steps") or 0),
            wall_time_s=float(training.get("wall_time_s") or 0.0),
            reference_cost=None if reference is None else float(reference),
            opt_state=list(opt_state or []),
        )
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ControllerFileError(f"{where}: corrupt training record ({exc.__class__.__name__}: {exc})") from None


def check_arrays(where: str, config: TaskConfig, arrays: dict) -> None:
    """Refuse stage arrays that are missing, not floating point, misshapen, non-finite or beyond ``MAX_ABS``.

    Raises
    ------
    ControllerFileError
        Naming ``where`` (the file), the array and the problem.
    """
    for key, shape in expected_shapes(config).items():
        if key not in arrays:
            raise ControllerFileError(f"{where}: missing array '{key}'")
        a = arrays[key]
        if a.dtype.kind != "f":
            raise ControllerFileError(f"{where}: array '{key}' has dtype {a.dtype}, expected floating point")
        if a.shape != shape:
            raise ControllerFileError(f"{where}: array '{key}' has shape {a.shape}, expected {shape} for this task")
        if not np.all(np.isfinite(a)):
            raise ControllerFileError(f"{where}: array '{key}' holds non-finite values")
        if a.size and np.abs(a).max() > MAX_ABS:
            raise ControllerFileError(
                f"{where}: array '{key}' holds implausibly large values "
                f"(|value| up to {np.abs(a).max():.3g} > {MAX_ABS:g})"
            )
    if not np.all(arrays["u_max"] > 0):
        raise ControllerFileError(f"{where}: array 'u_max' must be positive, got {arrays['u_max'].tolist()}")
