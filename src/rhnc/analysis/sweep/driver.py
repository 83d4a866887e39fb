"""Running a sweep: Ray (locally or on a cluster), the points in flight, the files after every point."""

from __future__ import annotations

import logging
import math
import socket
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np

from rhnc.analysis.sweep.files import pareto_front, plot_sweep, store_point, stored_point, table_row, write_tables
from rhnc.analysis.sweep.point import point_task
from rhnc.analysis.sweep.schema import Point, Sweep
from rhnc.errors import InputError

__all__ = ["run_sweep"]

# The workers import the driver's rhnc, shipped with the job: a cluster need not have it installed.
_PACKAGE_DIR = Path(__file__).resolve().parents[2]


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
    try:
        import ray
    except ImportError:
        raise InputError("rhnc sweep needs Ray: pip install 'rhnc[sweep]'") from None
    if ray.is_initialized():
        return ray, False
    if address is not None:
        _check_reachable(address)
    options: dict[str, Any] = {
        "log_to_driver": False,
        "logging_level": logging.WARNING,
        "runtime_env": {"py_modules": [str(_PACKAGE_DIR)]},
    }
    if address is None:
        options["include_dashboard"] = False
    try:
        ray.init(address=address, **options)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise InputError(f"--address {address}: cannot connect to a Ray cluster ({exc})") from None
    return ray, True


Progress = Callable[[Point, dict, "dict | None"], None]  # (point, its result, the best so far)


def _schedule(ray, sweep: Sweep, todo: list[Point], max_parallel: int | None, done_cb) -> None:
    """Run the ``todo`` points as Ray tasks, at most ``max_parallel`` in flight; ``done_cb(point, result)`` after
    each (a worker lost beyond its retries gives a failed result); the tasks still in flight are cancelled on exit."""
    res = sweep.resources
    task = ray.remote(max_retries=res.max_retries, retry_exceptions=False)(point_task)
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
                done_cb(p, result)
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)


def _pareto_points(ok: list[dict]) -> list[int]:
    """The indices of the successful points on the front of tracking error against effort."""
    mask = pareto_front(np.array([r["rms_error_m"] for r in ok]), np.array([r["effort"] for r in ok]))
    return [r["point"] for r, m in zip(ok, mask) if m]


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
        elif resume and (stored := stored_point(out, p)) is not None:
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
        row = table_row(sweep, point, result)
        if result["status"] == "ok" and better(row):
            best = {**row, "label": point.label(sweep.varied)}
        if write:
            write_tables(sweep, out, results, {})
        if progress is not None:
            progress(point, result, best)

    for p in sweep.points:
        if p.index in results:
            finish(p, results[p.index], write=False)
    write_tables(sweep, out, results, {})
    if todo:
        assert ray is not None  # connected above whenever there is work to do
        try:
            _schedule(ray, sweep, todo, max_parallel, lambda p, result: finish(p, store_point(out, p, result)))
        finally:
            if started:
                ray.shutdown()
    wall = time.perf_counter() - tic
    rows = [table_row(sweep, p, results.get(p.index)) for p in sweep.points]
    ok = [r for r in rows if r["status"] == "ok"]
    front = _pareto_points(ok) if ok and sweep.evaluation.tracking else []
    summary = {
        "ok": len(ok),
        "failed": sum(r["status"] == "failed" for r in rows),
        "resumed": resumed,
        "wall_time_s": wall,
        "best": best,
        "pareto_points": front,
    }
    rows = write_tables(sweep, out, results, summary)
    figures = plot_sweep(sweep, rows, front, out) if ok else []
    return {"rows": rows, **summary, "figures": [str(f) for f in figures]}
