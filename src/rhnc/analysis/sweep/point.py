"""One point of a sweep: trained and evaluated, in a Ray worker or directly."""

from __future__ import annotations

import math
import os
import socket
import tempfile
import time
import traceback
from pathlib import Path
from typing import Any, Mapping

import jax
import numpy as np

from rhnc.analysis.bench import bench_task, options_for
from rhnc.analysis.sweep.schema import NMPC_FIGURES, TRACKING_FIGURES, Evaluation
from rhnc.config import TaskConfig
from rhnc.errors import RhncError
from rhnc.factory import arm_for
from rhnc.online.loop import simulate
from rhnc.online.targets import resample, target_trajectory
from rhnc.policy.files import save_controller
from rhnc.policy.runtime import load
from rhnc.training.trainer import train

__all__ = ["run_point", "point_task"]


def _tracking(ctrl, cfg: TaskConfig, evaluation: Evaluation, targets: Mapping[str, tuple]) -> tuple[dict, list]:
    """Closed-loop runs of every motion and target CSV with every seed, as ``rhnc track`` runs them."""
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
            r = bench_task(cfg, ctrl, options_for(cfg.task.space, quick=True), log=lambda _: None).to_dict()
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


def point_task(cfg: TaskConfig, evaluation: Evaluation, targets: Mapping[str, tuple]) -> dict:
    """:func:`run_point` as a Ray task: each point starts as in a fresh process (a float64 point turns on
    JAX's x64 mode for the whole worker, which would change the float32 points it runs next)."""
    jax.config.update("jax_enable_x64", False)
    return run_point(cfg, evaluation, targets)
