"""Exact optimum of a finite-horizon linear-quadratic problem (Riccati recursion): the Cartesian problem's reference.

Problem, with ``x_{t+1} = A x_t + B u_t`` (rhnc's error dynamics pass ``-B``)::

    min sum_{t<T} u_t' R u_t + x_{t+1}' W_{t+1} x_{t+1},  W_t = Q (t < T), W_T = Q_f

The optimal law is linear, ``u_t = -K_t x_t``, and the optimal cost from
``x_0`` is ``x_0' P_0 x_0``. With the quadratic ``c(u)`` and a bound that never
binds, rhnc's training problem is exactly this one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rhnc.problems.rollout import rollout

__all__ = ["LQSolution", "riccati", "lq_from_problem"]


@dataclass(frozen=True)
class LQSolution:
    """Gains ``K`` ``(T, m, n)`` and cost-to-go matrices ``P`` ``(T+1, n, n)``."""

    A: np.ndarray
    B: np.ndarray
    K: np.ndarray
    P: np.ndarray

    def cost(self, x0: np.ndarray) -> np.ndarray:
        """Optimal cost from ``x0`` ``(n,)`` or ``(N, n)``."""
        return np.einsum("...i,ij,...j->...", x0, self.P[0], x0)

    def rollout(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Optimal states ``(..., T+1, n)`` and commands ``(..., T, m)`` from ``x0``."""
        return rollout(lambda x, u: x @ self.A.T + u @ self.B.T, lambda t, x: -x @ self.K[t].T, x0, len(self.K))


def riccati(A: np.ndarray, B: np.ndarray, R: np.ndarray, Q: np.ndarray, Qf: np.ndarray, horizon: int) -> LQSolution:
    """Solve the finite-horizon LQ problem above by the backward Riccati recursion.

    Parameters
    ----------
    A, B
        Dynamics ``(n, n)``, ``(n, m)``.
    R, Q, Qf
        Control, stage-state and terminal-state weights (``(m, m)``, ``(n, n)``, ``(n, n)``).
    horizon
        ``T``.
    """
    n, m = B.shape
    P = np.zeros((horizon + 1, n, n))
    K = np.zeros((horizon, m, n))
    P[horizon] = Qf
    for t in range(horizon - 1, -1, -1):
        S = P[t + 1] + (Q if t + 1 < horizon else 0.0)  # weight on x_{t+1} plus its cost-to-go
        H = R + B.T @ S @ B
        K[t] = np.linalg.solve(H, B.T @ S @ A)
        P[t] = A.T @ S @ (A - B @ K[t])
        P[t] = 0.5 * (P[t] + P[t].T)
    return LQSolution(A=A, B=B, K=K, P=P)


def lq_from_problem(problem) -> LQSolution:
    """Riccati solution of a :class:`rhnc.problems.cartesian.CartesianProblem` with ``c(u)`` replaced by ``r u^2``.

    Exact when the problem's ``c`` is quadratic and the bound does not bind;
    otherwise its linear-quadratic approximation.
    """
    return riccati(
        problem.A, -problem.B, problem.r * np.eye(problem.m), np.diag(problem.q), np.diag(problem.qf), problem.horizon
    )
