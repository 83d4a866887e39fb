"""A Gauss-Newton (Levenberg-Marquardt) optimiser for the ERIM cost, matrix free.

The finite-horizon cost of a batch is a sum of squares, ``J = sum_i r_i(w)^2``
with residuals ``sqrt(r) u_t`` and ``sqrt(W_{t+1}) x_{t+1}`` (quadratic ``c``,
diagonal weights), so each step solves the damped Gauss-Newton system::

    (G + lambda I) d = -g,   G = Jr' Jr,   g = Jr' r

by conjugate gradients, with products ``G v`` from one forward-mode and one
reverse-mode pass through the rollout (never forming ``G``), preconditioned by
an estimate of ``diag(G)`` (Rademacher probes: ``E[(Jr' e)^2] = diag(G)``), and
warm-started from the previous step. ``lambda = mu * mean(diag G)`` follows the
usual trust-region rule on the ratio ``rho`` of actual to predicted decrease;
a step that does not decrease the cost is rejected.

Why: a terminal penalty stiff enough to impose boundary conditions (minimum
jerk) makes the cost ill-conditioned, the curvature along the few directions
that move the terminal state exceeding the rest by ``~1e6``; first-order
methods (Adam, SGD) then stall far from the optimum, Gauss-Newton does not.
Each step draws a fresh batch, like the stochastic methods.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp

__all__ = ["GaussNewton"]


@dataclass(frozen=True)
class GaussNewton:
    """Levenberg-Marquardt steps on ``residuals(params, x0s) -> (R,)`` (JAX).

    Parameters
    ----------
    residuals
        Residual vector of a batch; the batch cost is ``sum(residuals**2)``.
    cg_iterations
        Conjugate-gradient iterations per step.
    probes
        Rademacher probes for the diagonal preconditioner.
    damping
        Initial ``mu`` (``lambda = mu * mean(diag G)``).
    warm_start
        The previous step, scaled by this, starts the CG iterations.
    """

    residuals: Callable[..., Any]
    cg_iterations: int = 100
    probes: int = 8
    damping: float = 1.0
    warm_start: float = 0.9

    def init(self, params) -> dict:
        dtype = jax.tree_util.tree_leaves(params)[0].dtype
        return {"mu": jnp.asarray(self.damping, dtype), "step": jax.tree_util.tree_map(jnp.zeros_like, params)}

    def update(self, params, state: dict, x0s, key):
        """One step on the batch ``x0s``: ``(params, state, batch cost before the step)``."""
        tm = jax.tree_util.tree_map
        res = lambda p: self.residuals(p, x0s)  # noqa: E731
        r, jvp = jax.linearize(res, params)
        vjp = jax.linear_transpose(jvp, params)
        value = jnp.sum(r**2)
        g = vjp(r)[0]

        def probe(k):
            return tm(jnp.square, vjp(jax.random.rademacher(k, r.shape, r.dtype))[0])

        diag = tm(lambda a: a.mean(0), jax.lax.map(probe, jax.random.split(key, self.probes)))
        leaves = jax.tree_util.tree_leaves(diag)
        lam = state["mu"] * sum(jnp.sum(a) for a in leaves) / sum(a.size for a in leaves)
        d, _ = jax.scipy.sparse.linalg.cg(
            lambda v: tm(lambda a, b: a + lam * b, vjp(jvp(v))[0], v),
            tm(jnp.negative, g),
            x0=tm(lambda a: self.warm_start * a, state["step"]),
            maxiter=self.cg_iterations,
            M=lambda v: tm(lambda a, b: a / (b + lam), v, diag),
        )
        predicted = value - jnp.sum((r + jvp(d)) ** 2)
        candidate = tm(jnp.add, params, d)
        rho = (value - jnp.sum(res(candidate) ** 2)) / predicted
        accept = jnp.isfinite(rho) & (rho > 0) & (predicted > 0)
        mu = jnp.clip(state["mu"] * jnp.where(rho > 0.75, 1.0 / 3.0, jnp.where(rho > 0.25, 1.0, 4.0)), 1e-12, 1e12)
        params = tm(lambda new, old: jnp.where(accept, new, old), candidate, params)
        step = tm(lambda a: jnp.where(accept, a, jnp.zeros_like(a)), d)
        return params, {"mu": mu, "step": step}, value
