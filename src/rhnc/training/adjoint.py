"""The paper's backward phase, eqs. (12)-(13), written out in NumPy.

A reference for the autodiff engine of :mod:`rhnc.training.trainer`: for the chain of
stage networks ``u_t = mu_t(x_t)`` and ``x_{t+1} = A x_t - B u_t`` with
``h_t(x_t, u_t) = c(u_t) + [t > 0] x_t' Q x_t`` and ``h_T(x_T) = x_T' Q_f x_T``
(the eq. (2) cost regrouped by stage), it computes, for ``t = T-1, ..., 0``::

    dJ/du_t = dh_t/du_t + dJ/dx_{t+1} df/du_t                              (12)
    dJ/dx_t = dh_t/dx_t + dJ/dx_{t+1} df/dx_t + dJ/du_t dmu_t/dx_t          (13)

initialised by ``dJ/dx_T = dh_T/dx_T``, and the parameter gradients
``dJ/dw_t = dJ/du_t dmu_t/dw_t`` (eq. (11)).
"""

from __future__ import annotations

import numpy as np

from rhnc.policy.network import INPUT_CLIP, mlp
from rhnc.problems.cartesian import CartesianProblem
from rhnc.problems.costs import control_cost_grad
from rhnc.problems.rollout import rollout

__all__ = ["expected_cost_gradient"]


def expected_cost_gradient(
    problem: CartesianProblem, params: dict, scale: np.ndarray, x0: np.ndarray
) -> tuple[float, dict]:
    """Mean cost over ``x0`` ``(N, n)`` and its gradient with respect to the stacked parameters.

    Returns
    -------
    cost : float
    grads : dict
        Same keys and shapes as ``params``.
    """
    p = {k: np.asarray(v, dtype=float) for k, v in params.items()}
    A, B, T, U = problem.A, problem.B, problem.horizon, problem.u_max
    N = x0.shape[0]
    # Forward phase: unroll the closed loop; keep the scaled inputs and hidden activations for the backward phase.
    X, Us = rollout(
        problem.step, lambda t, x: mlp(p["W1"][t], p["b1"][t], p["W2"][t], p["b2"][t], scale[t], x, U), x0, T
    )
    xs, us = [X[:, t] for t in range(T + 1)], [Us[:, t] for t in range(T)]
    zs = [np.clip(xs[t] * scale[t], -INPUT_CLIP, INPUT_CLIP) for t in range(T)]
    hs = [np.tanh(zs[t] @ p["W1"][t].T + p["b1"][t]) for t in range(T)]
    cost = problem.rollout_cost(X, Us)
    # Backward phase.
    grads = {k: np.zeros_like(v) for k, v in p.items()}
    lam = 2.0 * problem.qf * xs[T]  # dJ/dx_T = dh_T/dx_T
    for t in range(T - 1, -1, -1):
        g_u = control_cost_grad(us[t], problem.energy, problem.r, problem.shape, U) - lam @ B  # (12), df/du = -B
        d2 = g_u * (U - us[t] ** 2 / U)  # through U tanh
        d1 = (d2 @ p["W2"][t]) * (1.0 - hs[t] ** 2)  # through the tanh hidden layer
        grads["W2"][t] = d2.T @ hs[t] / N
        grads["b2"][t] = d2.sum(0) / N
        grads["W1"][t] = d1.T @ zs[t] / N
        grads["b1"][t] = d1.sum(0) / N
        dh_dx = 2.0 * problem.q * xs[t] if t > 0 else 0.0
        inside = np.abs(xs[t] * scale[t]) < INPUT_CLIP
        lam = dh_dx + lam @ A + (d1 @ p["W1"][t]) * scale[t] * inside  # (13)
    return float(np.mean(cost)), grads
