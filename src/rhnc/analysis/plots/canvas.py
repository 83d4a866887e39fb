"""The figures' canvas: Matplotlib (the ``cli`` extra, imported when a figure is drawn, with the
non-interactive Agg back end), writing a figure, and drawing helpers shared by several figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from rhnc.errors import InputError

__all__ = ["pyplot", "save_figure", "workspace_outline", "equal_3d"]


def pyplot():
    """``matplotlib.pyplot`` on the Agg back end; :class:`~rhnc.errors.InputError` without the ``cli`` extra."""
    try:
        import matplotlib
    except ImportError as exc:  # the cli extra is missing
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


def equal_3d(ax, pts: np.ndarray, pad: float = 0.02) -> None:
    """Equal scales on the three axes around ``pts`` ``(k, 3)``."""
    mid, half = 0.5 * (pts.max(0) + pts.min(0)), 0.5 * np.max(pts.max(0) - pts.min(0)) + pad
    ax.set_xlim(mid[0] - half, mid[0] + half)
    ax.set_ylim(mid[1] - half, mid[1] + half)
    ax.set_zlim(mid[2] - half, mid[2] + half)
    ax.set_box_aspect((1, 1, 1))
