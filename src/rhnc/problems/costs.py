"""Costs as pure functions (NumPy or JAX inputs).

The energy + proximity cost of eq. (2), ``sum_t c(u_t) + ||x_{t+1}||^2_{V_{t+1}}``,
with ``c`` convex and summed over the command axes. The minimum-jerk cost
eq. (1) discretised, ``sum_t dt ||u_t||^2`` plus a terminal penalty, is the
quadratic ``c`` with ``r = dt`` and no stage state weight.

Control costs ``c(u)`` (``u`` shape ``(m,)``, bound ``U``, weight ``r``):

- ``quadratic``: ``r u^2``
- ``quadratic_quartic``: ``r (u^2 + kappa u^4 / U^2)``, steeper near the bound
  (current draw grows faster than the torque);
- ``logcosh``: ``2 r s^2 log cosh(u / s)`` with ``s = shape * U``: ``r u^2`` near
  zero, linear growth for large commands.

All three have curvature ``2 r`` at ``u = 0``, so ``r u^2`` is their
linear-quadratic approximation (used by the Riccati reference and for scaling).
"""

from __future__ import annotations

from rhnc._xp import array_namespace

__all__ = ["ENERGY_KINDS", "control_cost", "control_cost_grad", "quadratic_form"]

ENERGY_KINDS = ("quadratic", "quadratic_quartic", "logcosh")


def _logcosh(z, xp):
    a = xp.abs(z)
    return a + xp.log1p(xp.exp(-2.0 * a)) - xp.log(2.0)  # overflow-free log(cosh(z))


def control_cost(u, kind: str, r: float, shape: float, u_max: float):
    """``c(u)`` summed over the last axis of ``u``."""
    xp = array_namespace(u)
    if kind == "quadratic":
        e = u**2
    elif kind == "quadratic_quartic":
        e = u**2 + shape * u**4 / u_max**2
    elif kind == "logcosh":
        s = shape * u_max
        e = 2.0 * s**2 * _logcosh(u / s, xp)
    else:
        raise ValueError(f"unknown control cost {kind!r}; allowed: {ENERGY_KINDS}")
    return r * xp.sum(e, axis=-1)


def control_cost_grad(u, kind: str, r: float, shape: float, u_max: float):
    """``dc/du``, same shape as ``u`` (for the explicit backward recursion)."""
    xp = array_namespace(u)
    if kind == "quadratic":
        g = 2.0 * u
    elif kind == "quadratic_quartic":
        g = 2.0 * u + 4.0 * shape * u**3 / u_max**2
    elif kind == "logcosh":
        s = shape * u_max
        g = 2.0 * s * xp.tanh(u / s)
    else:
        raise ValueError(f"unknown control cost {kind!r}; allowed: {ENERGY_KINDS}")
    return r * g


def quadratic_form(x, w):
    """``sum_i w_i x_i^2``: a diagonal weighted squared norm over the last axis."""
    xp = array_namespace(x, w)
    return xp.sum(w * x**2, axis=-1)
