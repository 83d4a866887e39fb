"""The closed-loop rollout: one definition for NumPy (evaluation, baselines) and one ``lax.scan`` twin (training).

A rollout of ``T`` stages from ``x_0`` applies ``u_t = policy(t, x_t)`` and
``x_{t+1} = step(x_t, u_t)``; both functions return the states ``x_0 .. x_T``
``(..., T+1, n)`` and the commands ``u_0 .. u_{T-1}`` ``(..., T, m)``, the
layout :meth:`rhnc.interfaces.Problem.rollout_cost` takes (``x_0`` included,
though the cost starts at ``x_1``). ``step`` and ``policy`` see a single state
``(n,)`` or a batch ``(N, n)``, as ``x0`` is.
"""

from __future__ import annotations

from typing import Any, Callable

import numpy as np

from rhnc._xp import is_casadi

__all__ = ["rollout", "scan_rollout", "finite_horizon_cost"]


def rollout(
    step: Callable[[Any, Any], Any],
    policy: Callable[[int, Any], Any],
    x0: Any,
    T: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Roll ``policy`` forward ``T`` stages from ``x0`` ``(..., n)`` in NumPy.

    Parameters
    ----------
    step
        ``step(x, u) -> x'``, batched over leading axes.
    policy
        ``policy(t, x) -> u`` for stage ``t = 0..T-1`` (an open-loop sequence ignores ``x``).
    x0
        Initial state(s).
    T
        Number of stages.

    Returns
    -------
    xs : ndarray
        States ``(..., T+1, n)``, ``xs[..., 0, :] = x0``.
    us : ndarray
        Commands ``(..., T, m)``.
    """
    x0 = np.asarray(x0)
    xs, us = [x0 if is_casadi(x0) else x0.astype(float)], []  # CasADi symbols (NMPC) stay symbols
    for t in range(T):
        us.append(policy(t, xs[-1]))
        xs.append(step(xs[-1], us[-1]))
    return np.stack(xs, axis=-2), np.stack(us, axis=-2)


def scan_rollout(step: Callable[[Any, Any], Any], policy: Callable[[Any, Any], Any], stages: Any, x0: Any):
    """The JAX twin of :func:`rollout`, by ``lax.scan`` over the stage parameters (traceable, differentiable).

    Parameters
    ----------
    step
        ``step(x, u) -> x'`` (JAX); its result is cast to the dtype of ``x0`` so the scan carry keeps its type.
    policy
        ``policy(stage_params, x) -> u``, called with one stage's slice of ``stages``.
    stages
        A pytree whose leaves are stacked on a leading stage axis of length ``T``.
    x0
        Initial state(s) ``(..., n)``.

    Returns
    -------
    xs, us
        ``(..., T+1, n)`` and ``(..., T, m)``, as :func:`rollout`.
    """
    import jax
    import jax.numpy as jnp

    def body(x, p):
        u = policy(p, x)
        x1 = step(x, u).astype(x.dtype)
        return x1, (x1, u)

    _, (xs, us) = jax.lax.scan(body, x0, stages)
    xs = jnp.concatenate([x0[None], xs], axis=0)
    return jnp.moveaxis(xs, 0, -2), jnp.moveaxis(us, 0, -2)


def finite_horizon_cost(problem: Any, policy: Callable[[int, Any], Any], x0: np.ndarray) -> np.ndarray:
    """Cost of the problem's ``T``-stage rollout of ``policy`` from each ``x0`` ``(..., n)``, shape ``(...)``.

    ``policy`` is ``policy(t, x)``, e.g. :meth:`rhnc.policy.runtime.Controller.policy` (all stage networks in turn).
    """
    xs, us = rollout(problem.step, policy, x0, problem.horizon)
    return problem.rollout_cost(xs, us)
