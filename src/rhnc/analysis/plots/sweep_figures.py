"""Figures of a sweep: each figure against each varied field; tracking error against effort."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rhnc.analysis.plots.canvas import pyplot, save_figure

__all__ = ["plot_sweep_fields", "plot_tradeoff"]


def _numeric(values: list) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def plot_sweep_fields(rows: list[dict], fields: list[str], figures: list[str], path: str | Path) -> Path:
    """Each figure (a row of panels) against each varied field (a column): every point, and the mean per value.

    ``rows`` are a sweep's successful points (dicts holding the fields and figures,
    as in ``sweep.csv``); a field with non-numeric values is drawn as categories.
    """
    plt = pyplot()
    fig, axes = plt.subplots(
        len(figures), len(fields), figsize=(3.4 * len(fields), 2.6 * len(figures)), squeeze=False, sharex="col"
    )
    for j, name in enumerate(fields):
        values = [r[name] for r in rows]
        levels = sorted(set(values), key=lambda v: (str(type(v)), v))
        numeric = _numeric(levels)
        pos = {v: (v if numeric else i) for i, v in enumerate(levels)}
        for i, fig_name in enumerate(figures):
            ax = axes[i, j]
            y = np.array([r.get(fig_name, np.nan) for r in rows], dtype=float)
            x = np.array([pos[v] for v in values], dtype=float)
            ax.plot(x, y, "o", color="tab:blue", alpha=0.5, ms=4)
            means = [np.nanmean(y[x == pos[v]]) if np.isfinite(y[x == pos[v]]).any() else np.nan for v in levels]
            ax.plot([pos[v] for v in levels], means, "-", color="k", lw=1.2, label="mean")
            finite = y[np.isfinite(y)]
            if finite.size and finite.min() > 0 and finite.max() / finite.min() > 30:
                ax.set_yscale("log")
            if numeric and min(levels) > 0 and max(levels) / min(levels) >= 10:
                ax.set_xscale("log")
            if not numeric:
                ax.set_xticks(range(len(levels)), [str(v) for v in levels], fontsize=7)
            if j == 0:
                ax.set_ylabel(fig_name, fontsize=8)
            if i == len(figures) - 1:
                ax.set_xlabel(name, fontsize=8)
            ax.grid(alpha=0.3)
            ax.tick_params(labelsize=7)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(
        f"{len(rows)} points: each figure against each varied field (line: mean over the other fields)", fontsize=9
    )
    return save_figure(fig, path, dpi=100)


def plot_tradeoff(rows: list[dict], front: list[int], labels: dict, path: str | Path) -> Path:
    """Tracking error against effort for every point, the Pareto front (``front``: point indices) marked and named."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.5))
    effort = np.array([r["effort"] for r in rows], dtype=float)
    error = 1e3 * np.array([r["rms_error_m"] for r in rows], dtype=float)
    on = np.array([r["point"] in front for r in rows])
    ax.plot(effort[~on], error[~on], "o", color="0.6", ms=5, label="points")
    order = np.argsort(effort[on])
    ax.step(effort[on][order], error[on][order], "-", where="post", color="tab:red", lw=1, alpha=0.6)
    ax.plot(effort[on], error[on], "o", color="tab:red", ms=6, label="Pareto front")
    for r, x, y in zip([r for r, o in zip(rows, on) if o], effort[on], error[on]):
        ax.annotate(
            labels.get(r["point"], str(r["point"])), (x, y), textcoords="offset points", xytext=(4, 3), fontsize=7
        )
    ax.set_xlabel("effort sum dt ||u||^2 (mean over runs)")
    ax.set_ylabel("tracking RMS error [mm] (mean over runs)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("tracking error against effort (lower left is better)", fontsize=9)
    return save_figure(fig, path, dpi=110)
