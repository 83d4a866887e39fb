"""A clipped proportional-derivative law on the Cartesian error: the floor every controller must beat."""

from __future__ import annotations

import numpy as np

from rhnc.baselines.lq import lq_from_problem
from rhnc.problems.cartesian import CartesianProblem

__all__ = ["PDController", "pd_from_problem"]


class PDController:
    """The floor: ``u = clip(sum_j g_j e_j, -U, U)``, a fixed gain per derivative (``g = (Kp, Kd[, Ka])``).

    With the simulation's pseudo-inverse resolved-rate mapping this is the
    plain pseudo-inverse proportional-derivative controller.
    """

    def __init__(self, gains, nc: int, u_max):
        self.gains = np.asarray(gains, dtype=float)
        self.nc, self.u_max = nc, np.asarray(u_max, dtype=float)
        self._K = np.kron(self.gains, np.eye(nc))

    def control(self, x, stage: int = 0) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return np.clip(self._K @ np.where(np.isfinite(x), x, 0.0), -self.u_max, self.u_max)

    __call__ = control


def pd_from_problem(problem: CartesianProblem) -> PDController:
    """PD gains from the first-stage Riccati gain of the task's linear-quadratic approximation.

    ``u = -K_0 x`` is decoupled per axis, ``K_0 = -kron(g, I)``; ``g`` is read off the first axis.
    """
    K0 = lq_from_problem(problem).K[0]
    return PDController(-K0[0, :: problem.nc], problem.nc, problem.u_max)
