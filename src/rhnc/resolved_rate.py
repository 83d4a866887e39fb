"""Resolved-rate control: Cartesian velocity command to joint velocities.

``qdot = J#(q) xdot`` with the damped-least-squares pseudo-inverse (the damping
rises smoothly from 0 as the smallest singular value falls below ``eps``, so
away from singularities it is the Moore-Penrose inverse and at an exact
singularity the command stays bounded). A secondary joint velocity (null-space
task) may be added through ``I - J# J``. Joint velocities are kept inside
per-joint bounds by clamping the offending joints and re-solving the task with
the rest, then scaled as a whole (direction kept) to the speed limit.

Joint-limit safety for velocity servos with lag ``tau`` and a delay of ``d``
steps: with ``z = q + tau qdot`` the servo gives ``dz/dt = command`` and ``q``
is a low-pass filtered ``z``, so keeping ``z`` (after the commands still in
flight) inside the limits keeps ``q`` inside them for ever.
"""

from __future__ import annotations

import numpy as np

__all__ = ["dls_pinv", "joint_velocity_bounds", "resolved_rate"]


def dls_pinv(J: np.ndarray, damping: float = 0.02, eps: float | None = None) -> np.ndarray:
    """Damped-least-squares pseudo-inverse ``(n_joints, nc)`` of ``J`` ``(nc, n_joints)``.

    ``lambda^2 = damping^2 (1 - (s_min / eps)^2)`` when ``s_min < eps`` (else 0),
    ``eps`` defaulting to ``2 * damping``; ``J# = V diag(s / (s^2 + lambda^2)) U'``.
    """
    eps = 2.0 * damping if eps is None else eps
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    lam2 = damping**2 * (1.0 - (s[-1] / eps) ** 2) if s[-1] < eps else 0.0
    return (Vt.T * (s / (s**2 + lam2))) @ U.T


def joint_velocity_bounds(q: np.ndarray, qd: np.ndarray, in_flight: np.ndarray, q_min: np.ndarray, q_max: np.ndarray,
                          dt: float, tau: float, margin: float, speed_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint ``(lo, hi)`` on the next command that keep the joints inside their limits.

    ``in_flight`` is the sum of the commands issued but not yet applied (delay).
    """
    z = q + tau * qd + dt * in_flight
    lo = np.maximum((q_min + margin - z) / dt, -speed_max)
    hi = np.minimum((q_max - margin - z) / dt, speed_max)
    return np.minimum(lo, hi), hi


def resolved_rate(J: np.ndarray, xdot: np.ndarray, lo: np.ndarray, hi: np.ndarray, *, damping: float = 0.02,
                  speed_max: float = np.inf, qd_null: np.ndarray | None = None) -> np.ndarray:
    """Joint velocities ``(n_joints,)`` realising ``xdot`` ``(nc,)`` as well as the bounds allow.

    Parameters
    ----------
    J
        Position Jacobian ``(nc, n_joints)``.
    xdot
        Cartesian velocity command; a non-finite one is treated as zero.
    lo, hi
        Per-joint bounds on the result (see :func:`joint_velocity_bounds`).
    speed_max
        Joint speed limit, enforced by scaling the whole vector.
    qd_null
        Secondary joint velocity projected into the null space of ``J``.
    """
    xdot = np.where(np.isfinite(xdot), xdot, 0.0)
    nq = J.shape[1]
    free = np.ones(nq, dtype=bool)
    qd = np.zeros(nq)
    for _ in range(nq):
        Jf = J[:, free]
        fixed_part = J[:, ~free] @ qd[~free]
        pinv = dls_pinv(Jf, damping)
        qd_f = pinv @ (xdot - fixed_part)
        if qd_null is not None:
            qd_f = qd_f + (np.eye(Jf.shape[1]) - pinv @ Jf) @ qd_null[free]
        qd[free] = qd_f
        over = free & ((qd < lo) | (qd > hi))
        if not over.any():
            break
        qd[over] = np.clip(qd[over], lo[over], hi[over])  # clamp those joints at their bound, re-solve with the rest
        free &= ~over
        if not free.any():
            break
    peak = np.max(np.abs(qd))
    if peak > speed_max:
        qd = qd * (speed_max / peak)
    return np.clip(qd, lo, hi)
