"""A sweep's files: ``sweep.csv``, ``sweep.json``, ``points/<key>/``; the Pareto front and the figures."""

from __future__ import annotations

import csv
import json
import math
import os
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from rhnc.analysis.outputs import write_json
from rhnc.analysis.plots import plot_sweep_fields, plot_tradeoff
from rhnc.analysis.sweep.schema import NMPC_FIGURES, Point, Sweep, field_value

__all__ = ["pareto_front", "table_row", "write_tables", "store_point", "stored_point", "plot_sweep"]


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


def table_row(sweep: Sweep, point: Point, result: dict | None) -> dict:
    row: dict[str, Any] = {"point": point.index, "key": point.key}
    row.update({k: field_value(point, k) for k in sweep.fields})
    result = result or {"status": "pending"}
    row["status"] = result["status"]
    row.update(result.get("figures", {}))
    for k in ("train_time_s", "point_time_s", "controller", "error"):
        row[k] = result.get(k, "")
    return row


def write_tables(sweep: Sweep, out: Path, results: dict[int, dict], extra: dict) -> list[dict]:
    """``sweep.csv`` (one row per point) and ``sweep.json`` (rows, per-run records and the summary)."""
    rows = [table_row(sweep, p, results.get(p.index)) for p in sweep.points]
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


def store_point(out: Path, point: Point, result: dict) -> dict:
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


def stored_point(out: Path, point: Point) -> dict | None:
    """A finished point's result on disk (a successful one with its controller), else ``None``."""
    where = out / "points" / point.key
    try:
        result = json.loads((where / "result.json").read_text())
    except (OSError, ValueError):
        return None
    if result.get("status") != "ok" or not (where / "controller.npz").is_file():
        return None
    return result


def plot_sweep(sweep: Sweep, rows: list[dict], front: list[int], out: Path) -> list[Path]:
    """The sweep's figures: each figure against each varied field; tracking error against effort."""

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
