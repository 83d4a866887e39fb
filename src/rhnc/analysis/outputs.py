"""Files a closed-loop run writes: ``trajectory.csv``, ``metrics.json`` and figures."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from rhnc.analysis.plots import animate_arm, plot_joints, plot_tracking

__all__ = ["write_trajectory", "write_json", "write_run"]


def write_trajectory(run, path: str | Path) -> Path:
    """``trajectory.csv``: ``t``, ``target_*``, ``ee_*``, ``q1..``, ``qd1..``, ``u_*``, ``target_est_*``.

    ``u_*`` is the Cartesian command (acceleration); a joint-space run writes there the end-effector
    velocity its joint commands ask for, ``J(q) u``, and adds the joint commands ``uq1..`` [rad/s]. A run
    with a camera adds ``detected_*`` (the detection folded in at the row, the tracked point; empty when none
    arrived), ``t_capture`` (its capture time [s], empty likewise) and ``target_est_std`` (the std [m] of
    the target estimate predicted to the row, per axis; empty while there is none).
    """
    axes = "xyz"[: run.ee.shape[1]]
    nq = run.q.shape[1]
    joint = run.u_cartesian is not None
    cols = (
        ["t"]
        + [f"target_{a}" for a in axes]
        + [f"ee_{a}" for a in axes]
        + [f"q{i + 1}" for i in range(nq)]
        + [f"qd{i + 1}" for i in range(nq)]
        + [f"u_{a}" for a in axes]
        + [f"target_est_{a}" for a in axes]
        + ([f"uq{i + 1}" for i in range(run.u.shape[1])] if joint else [])
    )
    v = run.vision
    if v is not None:
        cols += [f"detected_{a}" for a in axes] + ["t_capture", "target_est_std"]
    data = np.column_stack(
        [run.t, run.target, run.ee, run.q, run.qd, run.u_cartesian if joint else run.u, run.target_estimate]
        + ([run.u] if joint else [])
        + ([] if v is None else [v.detected, v.t_capture, v.estimate_std])
    )
    np.savetxt(path, data, delimiter=",", header=",".join(cols), comments="", fmt="%.9g")
    if v is not None:  # nothing measured: an empty field, not "nan"
        text = Path(path).read_text()
        Path(path).write_text(re.sub(r"(?<=,)nan(?=,|$)", "", text, flags=re.MULTILINE))
    return Path(path)


def write_json(obj: dict, path: str | Path) -> Path:
    """Indented JSON (NaN written as null)."""

    def clean(v):
        if isinstance(v, dict):
            return {k: clean(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [clean(x) for x in v]
        if isinstance(v, (float, np.floating)):
            return float(v) if np.isfinite(v) else None
        if isinstance(v, np.integer):
            return int(v)
        return v

    Path(path).write_text(json.dumps(clean(obj), indent=2) + "\n")
    return Path(path)


def write_run(run, arm, outdir: str | Path, *, title: str = "", gif: bool = False, extra: dict | None = None) -> dict:
    """Write trajectory, metrics and the tracking figure (and a GIF) of a run; return the metrics."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    metrics = {**run.metrics, **(extra or {})}
    write_trajectory(run, outdir / "trajectory.csv")
    write_json(metrics, outdir / "metrics.json")
    plot_tracking(run, arm, outdir / "tracking.png", title=title)
    if run.ee.shape[1] == 3:  # the 7-DOF arm: its joints against their limits
        plot_joints(run, arm, outdir / "joints.png")
    if gif:
        animate_arm(run, arm, outdir / "tracking.gif")
    return metrics
