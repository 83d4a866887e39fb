"""The Flash-Hogan minimum-jerk movement in closed form (Flash & Hogan 1985).

A movement of duration ``D`` from ``x0`` to ``xf``, at rest (zero velocity and
acceleration) at both ends, minimising ``int_0^D ||d^3 x / dt^3||^2 dt``::

    x(t) = x0 + (xf - x0) (10 s^3 - 15 s^4 + 6 s^5),   s = t / D

a straight line in space, with a bell-shaped speed profile peaking at
``1.875 |xf - x0| / D`` at ``s = 1/2``, and the cost ``720 |xf - x0|^2 / D^5``.
Before ``t = 0`` the point rests at ``x0``, after ``t = D`` at ``xf``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["MinimumJerk", "minimum_jerk", "minimum_jerk_cost", "PEAK_SPEED_FACTOR"]

PEAK_SPEED_FACTOR = 1.875  # peak speed = 1.875 * amplitude / duration, at mid-movement


@dataclass(frozen=True)
class MinimumJerk:
    """Position, velocity, acceleration and jerk, each ``(len(t), nc)``."""

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray


def minimum_jerk(t, start, goal, duration: float) -> MinimumJerk:
    """The minimum-jerk movement from ``start`` to ``goal`` (``(nc,)``) sampled at times ``t``.

    Parameters
    ----------
    t
        Times [s], any shape broadcast to ``(len(t),)``; outside ``[0, duration]``
        the point rests at the nearer end.
    start, goal
        End points ``(nc,)`` [m].
    duration
        Movement time ``D`` [s], > 0.

    Returns
    -------
    MinimumJerk
    """
    if not duration > 0:
        raise ValueError(f"duration must be > 0, got {duration}")
    t = np.atleast_1d(np.asarray(t, dtype=float))
    start, goal = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
    s = np.clip(t / duration, 0.0, 1.0)[:, None]
    moving = ((t >= 0.0) & (t <= duration))[:, None]  # derivatives vanish outside the movement
    d = goal - start
    p = start + d * (10 * s**3 - 15 * s**4 + 6 * s**5)
    v = moving * d * (30 * s**2 - 60 * s**3 + 30 * s**4) / duration
    a = moving * d * (60 * s - 180 * s**2 + 120 * s**3) / duration**2
    j = moving * d * (60 - 360 * s + 360 * s**2) / duration**3
    return MinimumJerk(t=t, p=p, v=v, a=a, j=j)


def minimum_jerk_cost(amplitude, duration: float):
    """``int_0^D ||jerk||^2 dt = 720 amplitude^2 / D^5`` of the closed form."""
    return 720.0 * np.asarray(amplitude, dtype=float) ** 2 / duration**5
