"""The ERIM controller: one network per stage, eq. (7), optionally deeper and with angle features.

``mu_t(x) = U * tanh(W2_t tanh(W1_t (s_t * x) + b1_t) + b2_t)``: ``nu`` tanh
hidden units, a ``U * tanh`` output layer that embeds the bound ``|u_j| <= U_j``
(the paper's modification; ``U`` a float or one bound per component ``(m,)``), and a fixed input scaling
``s_t`` taken from the state distribution. With ``policy.hidden = [nu_1, .., nu_L]`` the network has ``L``
tanh hidden layers (``W1 b1 .. W{L+1} b{L+1}``). A network may also see the cos and sin of the first
``k`` state entries when they are angles (joint-space tasks, :func:`input_map`), so its input is
``phi(x) = (x, cos x_{:k}, sin x_{:k})`` of length ``n_in = n + 2k``. The ``T`` stages' parameters are
stacked along a leading stage axis::

    W1 (T, nu_1, n_in)   b1 (T, nu_1)   ...   W{L+1} (T, m, nu_L)   b{L+1} (T, m)   scale (T, n_in)

so one pytree drives JAX training, the NumPy runtime and every export.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from rhnc._xp import array_namespace

__all__ = [
    "PARAM_NAMES",
    "param_names",
    "depth",
    "input_map",
    "network",
    "init_params",
    "mlp",
    "input_scale",
    "INPUT_CLIP",
]

INPUT_CLIP = 1.0e6  # scaled inputs are clipped here: tanh saturates long before, and W1 @ inf could give NaN


def param_names(hidden_layers: int = 1) -> tuple[str, ...]:
    """Parameter names of a network with this many hidden layers: ``W1 b1 .. W{L+1} b{L+1}``."""
    return tuple(f"{k}{i}" for i in range(1, hidden_layers + 2) for k in ("W", "b"))


PARAM_NAMES = param_names(1)


def depth(params: Mapping[str, Any]) -> int:
    """Number of hidden layers of (stacked or one stage's) parameters."""
    return sum(1 for k in params if k.startswith("W")) - 1


def input_map(x, angles: int = 0):
    """The network input ``phi(x) = (x, cos x[:angles], sin x[:angles])``, ``(..., n + 2 angles)`` (NumPy or JAX)."""
    if not angles:
        return x
    xp = array_namespace(x)
    q = x[..., :angles]
    return xp.concatenate([x, xp.cos(q), xp.sin(q)], axis=-1)


def network(stage: Mapping[str, Any], scale, x, u_max, angles: int = 0):
    """One stage network on one state ``x`` ``(n,)`` or a batch ``(N, n)`` (NumPy or JAX).

    ``stage`` holds one stage's ``W1 b1 .. W{L+1} b{L+1}``, ``scale`` its input scaling ``(n_in,)``;
    ``u_max`` a float or ``(m,)``; ``angles`` as in :func:`input_map`.
    """
    xp = array_namespace(stage["W1"], x)
    h = xp.clip(input_map(x, angles) * scale, -INPUT_CLIP, INPUT_CLIP)
    last = depth(stage) + 1
    for i in range(1, last):
        h = xp.tanh(h @ stage[f"W{i}"].T + stage[f"b{i}"])
    return u_max * xp.tanh(h @ stage[f"W{last}"].T + stage[f"b{last}"])


def mlp(w1, b1, w2, b2, scale, x, u_max):
    """The one-hidden-layer network of eq. (7), :func:`network` without angle features."""
    return network({"W1": w1, "b1": b1, "W2": w2, "b2": b2}, scale, x, u_max)


def init_params(key, horizon: int, n: int, m: int, hidden: int | tuple[int, ...], dtype: Any = "float32") -> dict:
    """Random stacked parameters (JAX): ``W_i ~ N(0, 1/fan_in)``, small output weights, small hidden biases.

    ``n`` is the network's input size (``n_in``), ``hidden`` one width or one per hidden layer. The
    output layer starts small so the first rollouts use modest commands and the cost gradient is
    informative rather than saturated.
    """
    import jax
    import jax.numpy as jnp

    widths = (n, *(hidden if isinstance(hidden, tuple) else (hidden,)), m)
    last = len(widths) - 1
    keys = jax.random.split(key, 2 * last - 1)  # W1 b1 W2 b2 .. W{last}: one key each
    params = {}
    for i, (a, b) in enumerate(zip(widths[:-1], widths[1:]), start=1):
        out = i == last
        params[f"W{i}"] = (0.1 if out else 1.0) * a**-0.5 * jax.random.normal(keys[2 * i - 2], (horizon, b, a), dtype)
        params[f"b{i}"] = (
            jnp.zeros((horizon, b), dtype) if out else 0.1 * jax.random.normal(keys[2 * i - 1], (horizon, b), dtype)
        )
    return params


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
