"""Figures: tracking (the paper's Figure 3), training curves, an animated GIF of the arm, minimum-jerk reaching
(the paper's Figure 2), the NMPC comparison, and sweeps. Every figure is written by :func:`save_figure`.

Matplotlib (the ``cli`` extra) is imported when a figure is drawn, with the
non-interactive Agg back end.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from rhnc.analysis.benchmark import BenchResult
    from rhnc.analysis.reaching import Reach

__all__ = [
    "save_figure",
    "plot_tracking",
    "animate_arm",
    "plot_training",
    "workspace_outline",
    "plot_joints",
    "plot_reach",
    "plot_bench",
    "suboptimality_cdf",
    "plot_sweep_fields",
    "plot_tradeoff",
]


def _plt():
    try:
        import matplotlib
    except ImportError as exc:  # the cli extra is missing
        from rhnc.errors import InputError

        raise InputError("figures need matplotlib: pip install 'rhnc[cli]'") from exc

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path, dpi: int = 120) -> Path:
    """Lay out ``fig``, write it to ``path`` (the format from the suffix) and close it."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return Path(path)


def workspace_outline(arm, points: int = 100) -> np.ndarray:
    """Closed outline ``(4 * points, 2)`` of a 2-joint arm's reachable set: images of the joint box's edges."""
    lo, hi = arm.q_min, arm.q_max
    s = np.linspace(0.0, 1.0, points)
    edges = [
        np.stack([lo[0] + s * (hi[0] - lo[0]), np.full(points, lo[1])], 1),
        np.stack([np.full(points, hi[0]), lo[1] + s * (hi[1] - lo[1])], 1),
        np.stack([hi[0] - s * (hi[0] - lo[0]), np.full(points, hi[1])], 1),
        np.stack([np.full(points, lo[0]), hi[1] - s * (hi[1] - lo[1])], 1),
    ]
    return np.array([arm.position(q) for q in np.concatenate(edges)])


def _draw_plane(ax, run, arm, instants: int = 6) -> None:
    outline = workspace_outline(arm)
    ax.fill(outline[:, 0], outline[:, 1], color="0.93", zorder=0, label="reachable workspace")
    for i, k in enumerate(np.linspace(0, len(run.t) - 1, instants).astype(int)):
        pts = arm.link_points(run.q[k])
        shade = 0.75 - 0.5 * i / max(instants - 1, 1)
        ax.plot(pts[:, 0], pts[:, 1], "-o", color=str(shade), lw=2.5, ms=4, zorder=1)
        ax.annotate(f"{run.t[k]:.1f}s", pts[-1], textcoords="offset points", xytext=(4, 4), fontsize=7, color="0.4")
    ax.plot(run.target[:, 0], run.target[:, 1], color="tab:green", lw=1.5, label="target")
    ax.plot(run.ee[:, 0], run.ee[:, 1], color="k", lw=1.2, label="end effector")
    ax.plot(*run.target[0], "o", color="tab:green", ms=5)
    ax.plot(*run.ee[0], "ko", ms=5)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(loc="lower left", fontsize=8)


def _draw_error_and_commands(fig, gs, run) -> None:
    """Tracking error (top right of ``gs``) and commands (bottom right) over time."""
    err = 1e3 * np.linalg.norm(run.target - run.ee, axis=1)
    ax1 = fig.add_subplot(gs[0, 1])
    ax1.plot(run.t, err, color="tab:red")
    ax1.set_ylabel("tracking error [mm]")
    ax1.grid(alpha=0.3)
    m = run.metrics
    ax1.set_title(
        f"RMS {1e3 * m['rms_error_m']:.1f} mm, max {1e3 * m['max_error_m']:.1f} mm, "
        f"joint-limit violations {m['joint_limit_violations']}",
        fontsize=9,
    )
    ax2 = fig.add_subplot(gs[1, 1], sharex=ax1)
    joint = run.u_cartesian is not None
    names = [f"uq{j + 1}" for j in range(run.u.shape[1])] if joint else [f"u_{a}" for a in "xyz"[: run.u.shape[1]]]
    for j, name in enumerate(names):
        ax2.plot(run.t, run.u[:, j], lw=1, label=name)
    ax2.set_ylabel("joint command [rad/s]" if joint else "command u [m/s²]")
    ax2.set_xlabel("t [s]")
    ax2.legend(fontsize=8, ncol=3)
    ax2.grid(alpha=0.3)


def plot_tracking(run, arm, path: str | Path, title: str = "") -> Path:
    """End-effector path against target path with the arm drawn at a few instants (in 3-D when ``nc = 3``),
    and the error and commands over time."""
    plt = _plt()
    fig = plt.figure(figsize=(12, 5.2))
    gs = fig.add_gridspec(2, 2, width_ratios=[1.1, 1.0])
    if run.ee.shape[1] == 3:
        ax = fig.add_subplot(gs[:, 0], projection="3d")
        _draw_space(ax, run, arm)
    else:
        ax = fig.add_subplot(gs[:, 0])
        _draw_plane(ax, run, arm)
    ax.set_title(title or "receding-horizon neural tracking")
    _draw_error_and_commands(fig, gs, run)
    return save_figure(fig, path, dpi=110)


def _put(line, pts: np.ndarray) -> None:
    """Set a line's points ``(k, 2)`` or ``(k, 3)``."""
    if pts.shape[1] == 3:
        line.set_data_3d(pts[:, 0], pts[:, 1], pts[:, 2])
    else:
        line.set_data(pts[:, 0], pts[:, 1])


def animate_arm(run, arm, path: str | Path, fps: int = 15, max_seconds: float = 12.0) -> Path:
    """Animated GIF of the arm following the target, in the plane or in 3-D (frames subsampled to ``fps``)."""
    plt = _plt()
    from matplotlib.animation import FuncAnimation, PillowWriter

    step = max(1, int(round(1.0 / (fps * run.dt))))
    frames = np.arange(0, len(run.t), step)[: int(max_seconds * fps)]
    space = run.ee.shape[1] == 3
    fig = plt.figure(figsize=(4.8, 4.8))
    if space:
        ax = fig.add_subplot(projection="3d")
        _equal_3d(ax, np.vstack([run.target, run.ee] + [arm.link_points(run.q[k]) for k in frames[::10]]))
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
    else:
        ax = fig.add_subplot()
        outline = workspace_outline(arm)
        ax.fill(outline[:, 0], outline[:, 1], color="0.93", zorder=0)
        pad = 0.02
        ax.set_xlim(outline[:, 0].min() - pad, outline[:, 0].max() + pad)
        ax.set_ylim(outline[:, 1].min() - pad, outline[:, 1].max() + pad)
        ax.set_aspect("equal")
    empty: list[list[float]] = [[]] * run.ee.shape[1]
    (links,) = ax.plot(*empty, "-o", color="0.3", lw=3, ms=5)
    (trail,) = ax.plot(*empty, "k", lw=1)
    (tpath,) = ax.plot(*empty, color="tab:green", lw=1, alpha=0.6)
    (tdot,) = ax.plot(*empty, "o", color="tab:green", ms=8)
    label = (ax.text2D if space else ax.text)(0.02, 0.96, "", transform=ax.transAxes, va="top", fontsize=9)

    def draw(k):
        _put(links, arm.link_points(run.q[k]))
        lo = max(0, k - int(2.0 / run.dt))
        _put(trail, run.ee[lo : k + 1])
        _put(tpath, run.target[lo : k + 1])
        _put(tdot, run.target[k : k + 1])
        label.set_text(f"t = {run.t[k]:.2f} s   error {1e3 * np.linalg.norm(run.target[k] - run.ee[k]):.1f} mm")
        return links, trail, tpath, tdot, label

    anim = FuncAnimation(fig, draw, frames=frames, blit=not space)  # 3-D axes do not blit
    anim.save(path, writer=PillowWriter(fps=fps), dpi=80)
    plt.close(fig)
    return Path(path)


def plot_training(history: dict, path: str | Path, reference: float | None = None, label: str = "validation") -> Path:
    """Validation cost against step (and wall time), with the Riccati reference if given."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(history["step"], history["val_cost"], label=label)
    if reference is not None:
        ax.axhline(reference, color="k", ls="--", lw=1, label="Riccati (LQ) reference")
    ax.set_xlabel("step")
    ax.set_ylabel("expected cost")
    ax.set_yscale("log")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    return save_figure(fig, path, dpi=110)


def _draw_space(ax, run, arm, instants: int = 5) -> None:
    """3-D paths of target and end effector, with the arm drawn at a few instants."""
    for i, k in enumerate(np.linspace(0, len(run.t) - 1, instants).astype(int)):
        pts = arm.link_points(run.q[k])
        shade = 0.75 - 0.5 * i / max(instants - 1, 1)
        ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], "-o", color=str(shade), lw=2.5, ms=3)
    ax.plot(*run.target.T, color="tab:green", lw=1.5, label="target")
    ax.plot(*run.ee.T, color="k", lw=1.2, label="end effector")
    ax.plot(*run.target[0], "o", color="tab:green", ms=5)
    ax.plot(*run.ee[0], "ko", ms=5)
    _equal_3d(ax, np.vstack([run.target, run.ee, arm.link_points(run.q[0])]))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="upper left", fontsize=8)


def _equal_3d(ax, pts: np.ndarray, pad: float = 0.02) -> None:
    """Equal scales on the three axes around ``pts`` ``(k, 3)``."""
    mid, half = 0.5 * (pts.max(0) + pts.min(0)), 0.5 * np.max(pts.max(0) - pts.min(0)) + pad
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))


def plot_joints(run, arm, path: str | Path) -> Path:
    """Every joint angle against its limits over time, and the slack of the coupled (cable) constraints."""
    from rhnc.arms.resolved_rate import JointConstraints

    plt = _plt()
    nq = run.q.shape[1]
    cons = JointConstraints.of_arm(arm)
    coupled = len(cons.G) > nq
    cols = 4
    rows = -(-(nq + coupled) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.3 * rows), sharex=True, squeeze=False)
    for j, ax in enumerate(axes.flat):
        if j < nq:
            lo, hi = np.degrees(arm.q_min[j]), np.degrees(arm.q_max[j])
            ax.axhspan(lo, hi, color="0.93")
            ax.axhline(lo, color="tab:red", lw=0.8)
            ax.axhline(hi, color="tab:red", lw=0.8)
            ax.plot(run.t, np.degrees(run.q[:, j]), color="k", lw=1)
            ax.set_title(f"q{j + 1} [deg]", fontsize=9)
        elif j == nq and coupled:
            g = run.q @ cons.G[nq:].T
            slack = np.minimum(g - cons.lo[nq:], cons.hi[nq:] - g) / np.linalg.norm(cons.G[nq:], axis=1)
            ax.plot(run.t, np.degrees(slack), lw=1)
            ax.axhline(0.0, color="tab:red", lw=0.8)
            ax.set_title("cable constraints: slack [deg]", fontsize=9)
        else:
            ax.axis("off")
            continue
        ax.grid(alpha=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    return save_figure(fig, path, dpi=100)


def _numeric(values: list) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def plot_sweep_fields(rows: list[dict], fields: list[str], figures: list[str], path: str | Path) -> Path:
    """Each figure (a row of panels) against each varied field (a column): every point, and the mean per value.

    ``rows`` are a sweep's successful points (dicts holding the fields and figures,
    as in ``sweep.csv``); a field with non-numeric values is drawn as categories.
    """
    plt = _plt()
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
    plt = _plt()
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


def plot_reach(r: Reach, arm, path, title: str = ""):
    """A figure like the paper's Figure 2: Cartesian and joint positions and velocities over time
    (neural against closed form and optimum), and the path in the plane with the arm drawn."""
    plt = _plt()
    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5))
    styles = (
        ("neural", "k", "-", 1.6),
        ("closed form", "tab:orange", "--", 1.4),
        ("Riccati optimum", "tab:blue", ":", 1.8),
    )

    def lines(ax, series, ylabel, names):
        for (label, color, ls, lw), data in zip(styles, series):
            for j, name in enumerate(names):
                ax.plot(
                    r.t, data[:, j], color=color, ls=ls, lw=lw, alpha=1.0 if j == 0 else 0.55, label=f"{name} {label}"
                )
        ax.set_ylabel(ylabel)
        ax.set_xlabel("t [s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6.5, ncol=2)

    ax = axes[0, 0]
    outline = workspace_outline(arm)
    ax.fill(outline[:, 0], outline[:, 1], color="0.93", zorder=0, label="reachable workspace")
    for i, k in enumerate(np.linspace(0, len(r.t) - 1, 5).astype(int)):
        pts = arm.link_points(r.q[k])
        ax.plot(pts[:, 0], pts[:, 1], "-o", color=str(0.75 - 0.12 * i), lw=2.2, ms=3.5, zorder=1)
    for (label, color, ls, lw), p in zip(styles, (r.ee_p, r.ref_p, r.opt_p)):
        ax.plot(p[:, 0], p[:, 1], color=color, ls=ls, lw=lw, label=label, zorder=2)
    ax.plot(*r.start, "ko", ms=5)
    ax.plot(*r.goal, "*", color="tab:green", ms=11, label="goal")
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.legend(fontsize=7, loc="lower left")
    ax.set_title(title or "minimum-jerk reaching", fontsize=10)
    lines(axes[0, 1], (r.ee_p, r.ref_p, r.opt_p), "end-effector position [m]", ("x", "y"))
    lines(axes[0, 2], (r.ee_v, r.ref_v, r.opt_v), "end-effector velocity [m/s]", ("vx", "vy"))
    lines(axes[1, 0], (r.q, r.ref_q, r.opt_q), "joint angle [rad]", ("q1", "q2"))
    lines(axes[1, 1], (r.qd, r.ref_qd, r.opt_qd), "joint velocity [rad/s]", ("qd1", "qd2"))
    ax = axes[1, 2]
    m = r.metrics
    ax.plot(r.t, 1e3 * np.linalg.norm(r.ee_p - r.ref_p, axis=1), color="tab:orange", label="neural - closed form")
    ax.plot(r.t, 1e3 * np.linalg.norm(r.ee_p - r.opt_p, axis=1), color="tab:blue", label="neural - optimum")
    ax.plot(r.t, 1e3 * np.linalg.norm(r.opt_p - r.ref_p, axis=1), color="0.5", ls="--", label="optimum - closed form")
    ax.set_ylabel("position deviation [mm]")
    ax.set_xlabel("t [s]")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(
        f"amplitude {1e3 * m['amplitude_m']:.0f} mm: RMS dev. {100 * m['rms_dev_optimum_rel']:.3f}% (optimum), "
        f"{100 * m['rms_dev_closed_form_rel']:.3f}% (closed form)\ncost {100 * m['suboptimality']:+.3f}% "
        f"against the optimum, peak speed {100 * m['peak_speed_error']:+.2f}%",
        fontsize=8,
    )
    return save_figure(fig, path, dpi=110)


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
    """Figures of one task's :class:`rhnc.analysis.benchmark.BenchResult`: suboptimality distribution, step times, closed-loop costs."""
    result = bench.to_dict()
    plt, outdir, name = _plt(), Path(outdir), result["task"]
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
