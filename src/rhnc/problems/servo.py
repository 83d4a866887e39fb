"""The velocity servo model shared by the plant, the joint-space problem and its NMPC: a first-order lag.

A joint velocity servo with time constant ``tau`` driven by a command ``c`` held over a step of ``dt``
seconds, integrated exactly::

    a   = 1 - exp(-dt / tau)
    q'  = q + dt c + (qd - c) tau a          (tau = 0: q' = q + dt c, qd' = c)
    qd' = qd + a (c - qd)

Only arithmetic on the arrays, so the same function runs on NumPy arrays, JAX arrays and tracers and
CasADi symbols (``dt`` and ``tau`` are numbers).
"""

from __future__ import annotations

import math

__all__ = ["lag_share", "servo_lag"]


def lag_share(dt: float, tau: float) -> float:
    """``a = 1 - exp(-dt / tau)``: the share of a step's velocity change the servo shows (1 when ``tau = 0``)."""
    return 1.0 - math.exp(-dt / tau) if tau > 0 else 1.0


def servo_lag(q, qd, c, dt: float, tau: float):
    """Joints ``(q', qd')`` after holding the command ``c`` for ``dt`` seconds (see the module docstring).

    Parameters
    ----------
    q, qd
        Joint angles [rad] and velocities [rad/s] ``(..., nq)``; ``qd`` is not read when ``tau = 0``.
    c
        Joint velocity command [rad/s] ``(..., nq)``.
    dt, tau
        Step [s] and servo time constant [s].
    """
    if tau <= 0:
        return q + dt * c, c
    a = lag_share(dt, tau)
    return q + dt * c + (qd - c) * (tau * a), qd + a * (c - qd)
