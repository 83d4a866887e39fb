"""Figures of a benchmark (:class:`~rhnc.analysis.bench.result.BenchResult`): the suboptimality's distribution,
the controllers' step times and their closed-loop costs relative to NMPC's, for either task space."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rhnc.analysis.bench.result import BenchResult
from rhnc.analysis.plots.canvas import pyplot, save_figure

__all__ = ["plot_bench", "suboptimality_cdf"]


def suboptimality_cdf(ax, sub: dict, samples_label: str, goal_pct: float, goal_label: str, xlabel: str) -> None:
    """Cumulative distributions of ``J_nn / J_opt - 1`` [%] on held-out states and on closed-loop states."""
    loop = sub["closed_loop_states"]
    floor = f" (over max(J_opt, {loop['floor']:g}))" if loop.get("floor", 0) >= 1e-6 else ""
    for values, label, color in (
        (sub["per_sample"], samples_label, "k"),
        (loop["per_sample"], "states of a closed-loop run" + floor, "tab:blue"),
    ):
        v = np.sort(np.maximum(100 * np.asarray(values), 1e-4))
        ax.plot(v, np.arange(1, len(v) + 1) / len(v), color=color, label=label)
    ax.axvline(goal_pct, color="tab:red", ls="--", lw=1, label=goal_label)
    ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("cumulative fraction")


def plot_bench(bench: BenchResult, outdir: str | Path) -> list[Path]:
    """Figures of one task: ``<task>_suboptimality.png``, ``_step_time.png`` and ``_closed_loop_cost.png`` in
    ``outdir`` (a joint-space task's suboptimality figure adds the ratios against ``J_opt``; its costs are per plant)."""
    figures = _joint_figures if bench.space == "joint" else _cartesian_figures
    return figures(bench.to_dict(), Path(outdir))


def _cartesian_figures(result: dict, outdir: Path) -> list[Path]:
    plt, name = pyplot(), result["task"]
    paths = []
    sub = result["suboptimality"]
    fig, ax = plt.subplots(figsize=(6, 4))
    suboptimality_cdf(
        ax,
        sub,
        f"{sub['samples']} held-out x0 (training law)",
        1.0,
        "1% goal",
        "suboptimality J_nn / J_opt - 1 [%] (floored at 1e-4 %)",
    )
    ax.set_title(f"{name}: median {100 * result['suboptimality_median']:.3f}% on held-out x0")
    ax.legend(fontsize=8)
    paths.append(save_figure(fig, outdir / f"{name}_suboptimality.png"))

    times = result["step_times_us"]
    fig, ax = plt.subplots(figsize=(7, 4))
    labels = list(times)
    ax.boxplot([times[k] for k in labels], whis=(1, 99), showfliers=False)
    ax.set_xticks(range(1, len(labels) + 1), [k if k != "nmpc" else f"nmpc ({result['nmpc_solver']})" for k in labels])
    ax.set_yscale("log")
    ax.set_ylabel("controller time per step [us]")
    ax.set_title(f"{name}: per-step time (whiskers p1-p99); NMPC/neural {result['step_time_ratio']:.0f}x")
    paths.append(save_figure(fig, outdir / f"{name}_step_time.png"))

    runs = result["closed_loop"]["runs"]
    keys = [(r["motion"], r["seed"]) for r in runs["nmpc"]]
    fig, ax = plt.subplots(figsize=(max(6, 0.5 * len(keys) + 2), 4))
    width = 0.8 / len(runs)
    for i, (ctrl, rs) in enumerate(runs.items()):
        ratio = [r["cost"] / b["cost"] for r, b in zip(rs, runs["nmpc"])]
        ax.bar(np.arange(len(keys)) + i * width, ratio, width, label=ctrl)
    ax.axhline(1.02, color="tab:red", ls="--", lw=1, label="+2% goal")
    ax.set_xticks(np.arange(len(keys)) + 0.4 - width / 2, [f"{m}\n{s}" for m, s in keys], fontsize=7)
    ax.set_ylabel("accumulated cost / NMPC's")
    ratios = [r["cost"] / b["cost"] for rs in runs.values() for r, b in zip(rs, runs["nmpc"])]
    ax.set_ylim(min(0.9, min(ratios) - 0.05), max(1.1, min(3.0, max(ratios) + 0.05)))
    ax.set_title(f"{name}: closed-loop cost relative to NMPC")
    ax.legend(fontsize=7)
    paths.append(save_figure(fig, outdir / f"{name}_closed_loop_cost.png"))
    return paths


def _joint_figures(result: dict, outdir: Path) -> list[Path]:
    plt, name = pyplot(), result["task"]
    sub, paths = result["suboptimality"], []
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4))
    suboptimality_cdf(
        ax,
        sub,
        f"{sub['samples']} held-out states",
        2.0,
        "2% (median goal)",
        "J_nn / J_opt - 1 [%] (floored at 1e-4 %)",
    )
    ax.set_title(f"{name}: median {100 * sub['median']:.2f}%, E-ratio {100 * sub['mean_ratio']:.2f}%")
    ax.legend(fontsize=8)
    bx.scatter(sub["j_opt"], np.maximum(100 * np.asarray(sub["per_sample"]), 1e-4), s=6, color="k")
    bx.set_xscale("log")
    bx.set_yscale("log")
    bx.set_xlabel("J_opt (per-sample optimum)")
    bx.set_ylabel("J_nn / J_opt - 1 [%]")
    bx.set_title("the large ratios are states with a small optimum")
    paths.append(save_figure(fig, outdir / f"{name}_suboptimality.png"))

    times = result["step_times_us"]
    fig, ax = plt.subplots(figsize=(8, 4))
    labels = list(times)
    ax.boxplot([times[k] for k in labels], whis=(1, 99), showfliers=False)
    ax.set_xticks(range(1, len(labels) + 1), [f"nmpc\n({result['nmpc_solver']})" if k == "nmpc" else k for k in labels])
    if result.get("c_step_time_us"):
        ax.axhline(result["c_step_time_us"]["median"], color="tab:green", ls="--", lw=1, label="generated C (median)")
        ax.legend(fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("controller time per step [us]")
    ax.set_title(
        f"{name}: NMPC/NumPy {result['step_time_ratio']:.0f}x, NMPC/C "
        f"{result['step_time_ratio_c'] or float('nan'):.0f}x (medians)"
    )
    paths.append(save_figure(fig, outdir / f"{name}_step_time.png"))

    plants = list(result["closed_loop"]["runs"])
    fig, axes = plt.subplots(1, len(plants), figsize=(6 * len(plants), 4), squeeze=False)
    for ax, plant in zip(axes[0], plants):
        runs = result["closed_loop"]["runs"][plant]
        keys = [(r["motion"], r["seed"]) for r in runs["nmpc"]]
        width = 0.8 / len(runs)
        for i, (ctrl, rs) in enumerate(runs.items()):
            ax.bar(
                np.arange(len(keys)) + i * width,
                [r["cost"] / b["cost"] for r, b in zip(rs, runs["nmpc"])],
                width,
                label=ctrl,
            )
        ax.axhline(1.05, color="tab:red", ls="--", lw=1, label="+5% goal")
        ax.set_xticks(np.arange(len(keys)) + 0.4 - width / 2, [f"{m}\n{s}" for m, s in keys], fontsize=7)
        ax.set_yscale("log")
        ax.set_ylabel("accumulated cost / NMPC's")
        ax.set_title(f"{name}, {plant} plant")
        ax.legend(fontsize=7)
    paths.append(save_figure(fig, outdir / f"{name}_closed_loop_cost.png"))
    return paths
