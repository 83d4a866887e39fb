"""The minimum-jerk reaching figure (the paper's Figure 2)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from rhnc.analysis.plots.canvas import pyplot, save_figure, workspace_outline

if TYPE_CHECKING:
    from rhnc.analysis.reaching import Reach

__all__ = ["plot_reach"]


def plot_reach(r: Reach, arm, path, title: str = ""):
    """A figure like the paper's Figure 2: Cartesian and joint positions and velocities over time
    (neural against closed form and optimum), and the path in the plane with the arm drawn."""
    plt = pyplot()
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
