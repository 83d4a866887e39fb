"""A trained controller as data: what training returns, a controller file holds and the runtime evaluates.

:func:`rhnc.training.trainer.train` returns a :class:`Trained`; :func:`rhnc.policy.files.save_controller`
writes one and :func:`rhnc.policy.files.load_controller` reads it back;
:meth:`rhnc.policy.runtime.Controller.from_trained` evaluates it with NumPy. NumPy only.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from rhnc.config import TaskConfig

__all__ = ["Trained", "HISTORY_KEYS", "SELECTION_KEYS", "empty_history"]

HISTORY_KEYS = ("step", "train_cost", "val_cost", "time_s")
# closed-loop selection's record (rhnc.training.select), one entry per candidate, in runs that select
SELECTION_KEYS = ("select_step", "select_cost", "select_kept")


def empty_history() -> dict[str, list]:
    """A training history with no entry yet (one list per :data:`HISTORY_KEYS` entry)."""
    return {k: [] for k in HISTORY_KEYS}


@dataclass(frozen=True, eq=False)
class Trained:
    """Stage networks and their training record.

    Attributes
    ----------
    config
        The task it was trained for.
    params, scale
        Stacked stage parameters ``W1 b1 W2 b2`` and input scaling ``(T, n)`` (:mod:`rhnc.policy.network`).
    u_max
        Bound of each command component ``(m,)``: the ``U`` of the ``U tanh`` output layer.
    history
        ``step``, ``train_cost``, ``val_cost``, ``time_s`` lists, one entry per validation; with closed-loop
        selection also the :data:`SELECTION_KEYS` lists, one entry per candidate of every phase.
    steps_done, wall_time_s
        Optimisation steps taken and their wall time [s] (over resumed runs too).
    reference_cost
        Mean cost of the problem's reference law on the validation set (for the
        Cartesian tasks the clipped Riccati law: the exact optimum when ``c``
        is quadratic and the bound does not bind), or ``None`` if the problem has none.
    opt_state
        Optimiser state leaves, kept so training can resume (empty when not stored).
    """

    config: TaskConfig
    params: dict[str, np.ndarray]
    scale: np.ndarray
    u_max: np.ndarray
    history: dict[str, list] = field(default_factory=empty_history)
    steps_done: int = 0
    wall_time_s: float = 0.0
    reference_cost: float | None = None
    opt_state: list[np.ndarray] = field(default_factory=list)

    @property
    def val_cost(self) -> float:
        """The last validation cost (NaN if none was recorded)."""
        v = self.history.get("val_cost") or [float("nan")]
        return float(v[-1])

    @property
    def training(self) -> dict[str, Any]:
        """The training record as a controller file stores it."""
        return {
            "steps": self.steps_done,
            "wall_time_s": self.wall_time_s,
            "val_cost": self.val_cost if self.history.get("val_cost") else None,
            "reference_cost": self.reference_cost,
            "history": self.history,
        }
