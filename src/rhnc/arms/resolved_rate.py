"""Resolved-rate control: Cartesian velocity command to joint velocities.

``qdot = J#(q) xdot`` with the damped-least-squares pseudo-inverse (the damping
rises smoothly from 0 as the smallest singular value falls below ``eps``, so
away from singularities it is the Moore-Penrose inverse and at an exact
singularity the command stays bounded). With redundancy a secondary joint
velocity (joint-limit avoidance and a preferred posture) moves the joints in
the exact null space of ``J``, so it leaves the end effector still.

Joint constraints are linear, ``lo <= G q <= hi`` (:class:`JointConstraints`):
the joint limits (identity rows) and coupled ones such as iCub's shoulder
cables. A row the command would violate is held at its bound and the task is
re-solved in the null space of the held rows (saturation in the null space);
the result is then scaled as a whole (direction kept) to the joint speed
limit and, if still needed, into the bounds, which contain the zero command.

Joint-limit safety for velocity servos with lag ``tau`` and a delay of ``d``
steps: with ``z = q + tau qdot`` the servo gives ``dz/dt = command`` and ``q``
is a low-pass filtered ``z``, so keeping ``G z`` (after the commands still in
flight) inside the bounds keeps ``G q`` inside them for ever (the constraint
set is convex).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "BOUND_TOL",
    "JointConstraints",
    "dls_pinv",
    "constraint_velocity_bounds",
    "joint_velocity_bounds",
    "secondary_velocity",
    "resolved_rate",
]

_RANK_TOL = 1e-9
# [units of G qd]: a row within this of its bound meets it. The active set holds a row only when the command
# breaks it by more, and the final scaling into the bounds meets each row to within it: so a bound that is zero
# to rounding (a joint resting at its limit) neither holds a row nor scales the command on rounding's say-so.
BOUND_TOL = 1e-12

XDOT_MAX = 1.0e3  # [m/s]: far beyond any arm; larger commands are scaled to it


@dataclass(frozen=True, eq=False)
class JointConstraints:
    """Linear constraints ``lo <= G q <= hi`` on the joint angles (``+-inf`` for a one-sided row).

    Attributes
    ----------
    G
        ``(k, n_joints)``; the first ``n_joints`` rows are the identity (joint limits).
    lo, hi
        ``(k,)`` bounds [rad].
    """

    G: np.ndarray
    lo: np.ndarray
    hi: np.ndarray

    @classmethod
    def of_arm(cls, arm) -> JointConstraints:
        """The joint limits of ``arm`` and its coupled constraints ``arm.coupled_constraints`` (if not ``None``)."""
        n = arm.n_joints
        G, lo, hi = [np.eye(n)], [np.asarray(arm.q_min, float)], [np.asarray(arm.q_max, float)]
        coupled = arm.coupled_constraints
        if coupled is not None:
            G.append(coupled[0])
            lo.append(coupled[1])
            hi.append(coupled[2])
        return cls(np.concatenate(G), np.concatenate(lo), np.concatenate(hi))

    def contains(self, q: np.ndarray, tol: float = 1e-9) -> np.ndarray:
        """Whether each ``q`` ``(..., n)`` satisfies every row within ``tol``."""
        return np.all(self.violation(q) <= tol, axis=-1)

    def violation(self, q: np.ndarray) -> np.ndarray:
        """How far ``G q`` lies outside the bounds, per row (0 inside), for ``q`` ``(..., n)``."""
        g = np.asarray(q) @ self.G.T
        return np.maximum(np.maximum(self.lo - g, g - self.hi), 0.0)


def _svd_parts(J: np.ndarray, damping: float, eps: float | None):
    """SVD of ``J``, the damped inverse of its singular values and an orthonormal basis of its null space."""
    eps = 2.0 * damping if eps is None else eps
    U, s, Vt = np.linalg.svd(J, full_matrices=True)
    r = min(J.shape)
    s_min = s[r - 1] if r else np.inf
    lam2 = damping**2 * (1.0 - (s_min / eps) ** 2) if s_min < eps else 0.0
    rank = int(np.sum(s > _RANK_TOL * max(1.0, s[0] if r else 1.0)))
    return U[:, :r], s / (s**2 + lam2), Vt[:r], Vt[rank:].T


def dls_pinv(J: np.ndarray, damping: float = 0.02, eps: float | None = None) -> np.ndarray:
    """Damped-least-squares pseudo-inverse ``(n_joints, nc)`` of ``J`` ``(nc, n_joints)``.

    ``lambda^2 = damping^2 (1 - (s_min / eps)^2)`` when ``s_min < eps`` (else 0),
    ``eps`` defaulting to ``2 * damping``; ``J# = V diag(s / (s^2 + lambda^2)) U'``.
    """
    U, s_inv, Vt, _ = _svd_parts(J, damping, eps)
    return (Vt.T * s_inv) @ U.T


def constraint_velocity_bounds(
    q: np.ndarray,
    qd: np.ndarray,
    in_flight: np.ndarray,
    constraints: JointConstraints,
    dt: float,
    tau: float,
    margin: float,
    guard: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Bounds ``(lo, hi)`` on ``G @ command`` for the next command that keep the joints inside the constraints.

    ``in_flight`` is the sum of the commands issued but not yet applied (delay);
    each row keeps ``margin`` [rad] (scaled by the row's norm) from its bound.
    ``guard`` ``(k, n_joints)`` holds earlier commands that may, for all the
    controller knows, still be in flight (an actuation delay longer than
    modelled): each row counts those that push it towards a bound against that
    bound only, so the guard never loosens a bound.
    """
    G = constraints.G
    z = G @ (q + tau * qd + dt * in_flight)
    m = margin * np.linalg.norm(G, axis=1)
    up = down = 0.0
    if guard is not None and len(guard):
        g = np.asarray(guard) @ G.T  # (k, rows)
        up, down = dt * np.maximum(g, 0.0).sum(0), dt * np.minimum(g, 0.0).sum(0)
    lo = (constraints.lo + m - z - down) / dt
    hi = (constraints.hi - m - z - up) / dt
    return np.minimum(lo, hi), hi


def joint_velocity_bounds(
    q: np.ndarray,
    qd: np.ndarray,
    in_flight: np.ndarray,
    q_min: np.ndarray,
    q_max: np.ndarray,
    dt: float,
    tau: float,
    margin: float,
    speed_max: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """Per-joint ``(lo, hi)`` on the next command: the joint limits only (see :func:`constraint_velocity_bounds`), within ``speed_max``."""
    box = JointConstraints(np.eye(len(q)), np.asarray(q_min, float), np.asarray(q_max, float))
    lo, hi = constraint_velocity_bounds(q, qd, in_flight, box, dt, tau, margin)
    lo, hi = np.maximum(lo, -speed_max), np.minimum(hi, speed_max)
    return np.minimum(lo, hi), hi


def secondary_velocity(
    q: np.ndarray,
    constraints: JointConstraints,
    q_pref: np.ndarray,
    *,
    posture_gain: float = 0.5,
    limit_gain: float = 1.0,
    zone: float = np.radians(15.0),
) -> np.ndarray:
    """Joint velocity ``(n,)`` towards the preferred posture and away from the constraints.

    ``posture_gain * (q_pref - q)`` plus, for every constraint row whose bound
    is nearer than ``zone`` [rad, distance along the row's normal], a push along
    the normal growing linearly to ``limit_gain`` [rad/s] at the bound.
    """
    G = constraints.G
    norm = np.linalg.norm(G, axis=1)
    g = G @ q
    push_lo = np.clip(1.0 - (g - constraints.lo) / (norm * zone), 0.0, 1.0)
    push_hi = np.clip(1.0 - (constraints.hi - g) / (norm * zone), 0.0, 1.0)
    return posture_gain * (q_pref - q) + limit_gain * ((push_lo - push_hi) / norm) @ G


def _task_solution(J, xdot, GA, bA, damping, qd_null):
    """Joint velocity meeting ``GA qd = bA``, then ``J qd = xdot`` (DLS) with the rest, then ``qd_null`` in what remains."""
    n = J.shape[1]
    if len(GA):
        _, s, Vt = np.linalg.svd(GA, full_matrices=True)
        rank = int(np.sum(s > _RANK_TOL * max(1.0, s[0])))
        q0, Z = np.linalg.lstsq(GA, bA, rcond=None)[0], Vt[rank:].T
    else:
        q0, Z = np.zeros(n), np.eye(n)
    if Z.shape[1] == 0:
        return q0
    U, s_inv, Vt, N = _svd_parts(J @ Z, damping, None)
    w = (Vt.T * s_inv) @ (U.T @ (xdot - J @ q0))
    if qd_null is not None and N.shape[1]:
        w = w + N @ (N.T @ (Z.T @ qd_null))
    return q0 + Z @ w


def resolved_rate(
    J: np.ndarray,
    xdot: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    *,
    G: np.ndarray | None = None,
    damping: float = 0.02,
    speed_max: float = np.inf,
    qd_null: np.ndarray | None = None,
) -> np.ndarray:
    """Joint velocities ``(n_joints,)`` realising ``xdot`` ``(nc,)`` as well as the bounds allow.

    Parameters
    ----------
    J
        Position Jacobian ``(nc, n_joints)``.
    xdot
        Cartesian velocity command; a non-finite one is treated as zero, and one
        faster than ``XDOT_MAX`` is scaled down to it (direction kept).
    lo, hi
        Bounds on ``G @ qd`` (see :func:`constraint_velocity_bounds`); a bound that
        excludes 0 is met as well as the others allow.
    G
        Constraint rows ``(k, n_joints)``; default the identity (per-joint bounds).
    speed_max
        Joint speed limit, enforced by scaling the whole vector.
    qd_null
        Secondary joint velocity, projected into the null space of ``J``
        (and of the constraints held at their bounds).
    """
    xdot = np.where(np.isfinite(xdot), xdot, 0.0)
    peak = np.max(np.abs(xdot))
    if peak > XDOT_MAX:  # keep the direction; huge finite commands would overflow the solve
        xdot = xdot * (XDOT_MAX / peak)
    n = J.shape[1]
    G = np.eye(n) if G is None else G
    held, b = np.zeros(len(G), dtype=bool), np.zeros(len(G))
    for _ in range(n):
        qd = _task_solution(J, xdot, G[held], b[held], damping, qd_null)
        g = G @ qd
        over = ~held & ((g < lo - BOUND_TOL) | (g > hi + BOUND_TOL))
        if not over.any():
            break
        b[over] = np.clip(g[over], lo[over], hi[over])  # hold those rows at their bound, re-solve with the rest
        held |= over
    s = 1.0
    peak = np.max(np.abs(qd))
    if peak > speed_max:
        s = speed_max / peak
    g = G @ qd
    # scaling keeps the rows that admit the zero command, each met to within BOUND_TOL: the scale is continuous
    # in g and the bounds (it is 1 where a row is just met), where scaling to the bound itself would jump from 1
    # to 0 as a bound of 0 to rounding changed sign, or as g crossed it by 1e-17
    lo0, hi0 = np.minimum(lo, 0.0) - BOUND_TOL, np.maximum(hi, 0.0) + BOUND_TOL
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        ratio = np.where(g > hi0, hi0 / g, np.where(g < lo0, lo0 / g, 1.0))
    return min(s, float(np.min(ratio))) * qd
