"""Figures of a closed-loop run: tracking (the paper's Figure 3), an animated GIF of the arm, the joints against
their limits; and the training curve."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rhnc.analysis.plots.canvas import equal_3d, pyplot, save_figure, workspace_outline
from rhnc.arms.resolved_rate import JointConstraints

__all__ = ["plot_tracking", "animate_arm", "plot_training", "plot_joints"]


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
    plt = pyplot()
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
    """Animated GIF of the arm following the target, in the plane or in 3-D (frames subsampled to ``fps``); a
    run with a camera that kept its images (``run.vision.images``) shows the left camera's latest frame and
    its detection beside the arm."""
    plt = pyplot()
    from matplotlib.animation import FuncAnimation, PillowWriter

    step = max(1, int(round(1.0 / (fps * run.dt))))
    frames = np.arange(0, len(run.t), step)[: int(max_seconds * fps)]
    space = run.ee.shape[1] == 3
    shots = run.vision.images if getattr(run, "vision", None) is not None else {}
    fig = plt.figure(figsize=(10.4 if shots else 4.8, 4.8))
    if space:
        ax = fig.add_subplot(1, 2 if shots else 1, 1, projection="3d")
        equal_3d(ax, np.vstack([run.target, run.ee] + [arm.link_points(run.q[k]) for k in frames[::10]]))
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.set_zlabel("z [m]")
    else:
        ax = fig.add_subplot(1, 2 if shots else 1, 1)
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
    camera = _camera_panel(fig, shots) if shots else None

    def draw(k):
        _put(links, arm.link_points(run.q[k]))
        lo = max(0, k - int(2.0 / run.dt))
        _put(trail, run.ee[lo : k + 1])
        _put(tpath, run.target[lo : k + 1])
        _put(tdot, run.target[k : k + 1])
        label.set_text(f"t = {run.t[k]:.2f} s   error {1e3 * np.linalg.norm(run.target[k] - run.ee[k]):.1f} mm")
        return (links, trail, tpath, tdot, label) + (camera(k) if camera else ())

    anim = FuncAnimation(fig, draw, frames=frames, blit=not space)  # 3-D axes do not blit
    anim.save(path, writer=PillowWriter(fps=fps), dpi=80)
    plt.close(fig)
    return Path(path)


def _camera_panel(fig, shots: dict):
    """The right-hand panel of :func:`animate_arm`: ``draw(k)`` shows the latest camera frame kept at or
    before row ``k`` with a cross on its detection (none when not seen)."""
    rows = sorted(shots)
    ax = fig.add_subplot(1, 2, 2)
    image = ax.imshow(shots[rows[0]][0])
    (mark,) = ax.plot([], [], "+", color="cyan", ms=16, mew=2)
    ax.set_title("left camera (+: detection)", fontsize=9)
    ax.set_axis_off()

    def draw(k):
        frame, uv = shots[rows[max(int(np.searchsorted(rows, k, side="right")) - 1, 0)]]
        image.set_data(frame)
        mark.set_data([], []) if uv is None else mark.set_data([uv[0]], [uv[1]])
        return image, mark

    return draw


def plot_training(history: dict, path: str | Path, reference: float | None = None, label: str = "validation") -> Path:
    """Validation cost against step (and wall time), with the Riccati reference if given."""
    plt = pyplot()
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
    equal_3d(ax, np.vstack([run.target, run.ee, arm.link_points(run.q[0])]))
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.legend(loc="upper left", fontsize=8)


def plot_joints(run, arm, path: str | Path) -> Path:
    """Every joint angle against its limits over time, and the slack of the coupled (cable) constraints."""
    plt = pyplot()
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
