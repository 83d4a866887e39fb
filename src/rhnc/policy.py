"""The ERIM controller: one one-hidden-layer network per stage, eq. (7).

``mu_t(x) = U * tanh(W2_t tanh(W1_t (s_t * x) + b1_t) + b2_t)``: ``nu`` tanh
hidden units, a ``U * tanh`` output layer that embeds the bound ``|u_j| <= U_j``
(the paper's modification; ``U`` a float or one bound per component ``(m,)``), and a fixed input scaling ``s_t`` ``(n,)`` taken
from the state distribution. The ``T`` stages' parameters are stacked along a
leading stage axis::

    W1 (T, nu, n)   b1 (T, nu)   W2 (T, m, nu)   b2 (T, m)   scale (T, n)

so one pytree drives JAX training, the NumPy runtime and every export.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._xp import array_namespace

__all__ = ["PARAM_NAMES", "init_params", "mlp", "input_scale", "INPUT_CLIP"]

PARAM_NAMES = ("W1", "b1", "W2", "b2")
INPUT_CLIP = 1.0e6  # scaled inputs are clipped here: tanh saturates long before, and W1 @ inf could give NaN


def mlp(w1, b1, w2, b2, scale, x, u_max):
    """One stage network on one state ``x`` ``(n,)`` or a batch ``(N, n)`` (NumPy or JAX); ``u_max`` float or ``(m,)``."""
    xp = array_namespace(w1, x)
    z = xp.clip(x * scale, -INPUT_CLIP, INPUT_CLIP)
    h = xp.tanh(z @ w1.T + b1)
    return u_max * xp.tanh(h @ w2.T + b2)


def init_params(key, horizon: int, n: int, m: int, hidden: int, dtype: Any = "float32") -> dict:
    """Random stacked parameters (JAX): ``W1 ~ N(0, 1/n)``, small output weights, zero biases.

    The output layer starts small so the first rollouts use modest commands
    and the cost gradient is informative rather than saturated.
    """
    import jax
    import jax.numpy as jnp

    k1, k2, k3 = jax.random.split(key, 3)
    return {
        "W1": jax.random.normal(k1, (horizon, hidden, n), dtype) * n**-0.5,
        "b1": 0.1 * jax.random.normal(k2, (horizon, hidden), dtype),
        "W2": 0.1 * hidden**-0.5 * jax.random.normal(k3, (horizon, m, hidden), dtype),
        "b2": jnp.zeros((horizon, m), dtype),
    }


def input_scale(states: np.ndarray, floor: float = 0.05) -> np.ndarray:
    """Per-stage input scaling ``(T, n)`` from sample states ``(N, T+1, n)``.

    ``1 / std`` of each state component at each stage, the std floored at
    ``floor`` times the component's largest std over the stages, so that
    late stages where the states have shrunk are not amplified without limit.
    """
    std = states[:, :-1, :].std(axis=0)
    std = np.maximum(std, floor * std.max(axis=0, keepdims=True))
    std = np.where(std > 0, std, 1.0)
    return 1.0 / std
