"""Reachability of arms without a closed-form inverse: numerical IK, the nearest reachable point, a workspace ball.

Every function takes an arm (:class:`rhnc.interfaces.Arm`: ``position``,
``jacob0``, ``q_min``/``q_max``, ``coupled_constraints``) and a ``memo`` dict the arm owns (its table of sampled
configurations and its last answers).
"""

from __future__ import annotations

import warnings

import numpy as np

from rhnc.arms.resolved_rate import JointConstraints, resolved_rate
from rhnc.interfaces import IKResult

__all__ = [
    "SINGULAR_FRACTION",
    "SingularPostureWarning",
    "IKResult",
    "check_posture",
    "feasible_draw",
    "joint_table",
    "nearest_reachable",
    "reach_ik",
    "solve_ik",
    "uniform_joints",
    "workspace_ball",
]

SUCCESS_TOL = 1e-6  # [m]: an IK solution this close to the target reaches it
# A posture is near-singular when the smallest singular value of its position Jacobian [m/rad] is below this
# fraction of the arm's reach (the length of its chain [m]): along its worst direction the hand then moves at
# most 2% of the reach per radian of joint motion, and resolved rate needs large joint speeds to go that way.
# The shipped arms' homes are at 0.09 (iCub wrist) to 0.33 (planar); a stretched arm is at 0.
SINGULAR_FRACTION = 0.02


class SingularPostureWarning(UserWarning):
    """A start or home posture close to a singularity (see :func:`check_posture`)."""


def check_posture(arm, q, what: str = "q_home") -> float:
    """The smallest singular value ``sigma_min`` [m/rad] of the position Jacobian at ``q``; warns
    (:class:`SingularPostureWarning`, naming ``what``) when it is below :data:`SINGULAR_FRACTION` times the
    arm's reach (the summed lengths of its chain's links, from the first joint to the tool)."""
    q = np.asarray(q, float)
    sigma = float(np.linalg.svd(np.asarray(arm.jacob0(q), float)[: arm.nc], compute_uv=False)[-1])
    reach = float(np.linalg.norm(np.diff(np.asarray(arm.chain.points(q)), axis=0), axis=1).sum())
    if sigma < SINGULAR_FRACTION * reach:
        warnings.warn(
            f"{arm.name}: {what} is near a singularity: the smallest singular value of the position Jacobian is "
            f"{sigma:.3g} m/rad, below {SINGULAR_FRACTION:g} x the arm's reach {reach:.3g} m; tracking from it "
            "needs large joint speeds (choose another posture, e.g. [arm] q_home or --q0)",
            SingularPostureWarning,
            stacklevel=3,
        )
    return sigma


def feasible_draw(arm, rng: np.random.Generator, count: int) -> np.ndarray:
    """``count`` configurations uniform in the joint box, those breaking a coupled constraint left out."""
    q = rng.uniform(arm.q_min, arm.q_max, (count, arm.n_joints))
    return q[JointConstraints.of_arm(arm).contains(q)]


def uniform_joints(key, count: int, q_min: np.ndarray, q_max: np.ndarray):
    """``(count, n_joints)`` configurations drawn uniformly in the joint box ``[q_min, q_max]`` (JAX, traceable)."""
    import jax  # only training draws under JAX; the NumPy paths of the arms must not load it
    import jax.numpy as jnp

    return jax.random.uniform(key, (count, len(q_min)), minval=jnp.asarray(q_min), maxval=jnp.asarray(q_max))


def solve_ik(arm, p: np.ndarray, q0: np.ndarray, iterations: int = 200, tol: float = 1e-10) -> IKResult:
    """Joint angles within the constraints whose end effector is nearest ``p``, from the start ``q0``.

    Damped Gauss-Newton steps solved by :func:`rhnc.arms.resolved_rate.resolved_rate`
    with the constraints as bounds on the step, halved until the distance
    to ``p`` falls (a local solution; every iterate stays feasible, the
    feasible set being convex).
    """
    cons = JointConstraints.of_arm(arm)
    q = np.clip(np.asarray(q0, float), arm.q_min, arm.q_max)
    err = float(np.linalg.norm(p - arm.position(q)))
    for _ in range(iterations):
        g = cons.G @ q
        step = resolved_rate(
            arm.jacob0(q), p - arm.position(q), cons.lo - g, cons.hi - g, G=cons.G, damping=0.01, speed_max=0.3
        )
        for _ in range(8):
            new_err = float(np.linalg.norm(p - arm.position(q + step)))
            if new_err < err:
                break
            step = 0.5 * step
        else:
            break
        q, gain, err = q + step, err - new_err, new_err
        if gain < tol:
            break
    return IKResult(q=q, success=err <= SUCCESS_TOL, error=err)


def joint_table(arm, memo: dict, count: int = 8000) -> tuple[np.ndarray, np.ndarray]:
    """Feasible configurations (a fixed seeded draw, uniform in the joint box) and their end-effector positions."""
    if "table" not in memo:
        q = feasible_draw(arm, np.random.default_rng(0), count)
        memo["table"] = (q, np.asarray(arm.position(q))[:, : arm.nc])
    return memo["table"]


def reach_ik(arm, p: np.ndarray, memo: dict, q0: np.ndarray | None = None) -> IKResult:
    """:func:`solve_ik` from ``q0`` (default the last solution), then, unless that reached ``p``, from the
    three stored configurations whose end effectors lie nearest ``p``: the best answer (a local search)."""
    p = np.asarray(p, dtype=float)
    table_q, table_p = joint_table(arm, memo)
    near = np.argsort(np.sum((table_p - p) ** 2, axis=1))[:3]
    first = q0 if q0 is not None else memo.get("last_q")
    starts = ([np.asarray(first, float)] if first is not None else []) + [table_q[i] for i in near]
    best = solve_ik(arm, p, starts[0])
    for start in starts[1:]:
        if best.success:
            break
        res = solve_ik(arm, p, start)
        if res.error < best.error:
            best = res
    memo["last_q"] = best.q
    return best


def nearest_reachable(arm, p: np.ndarray, memo: dict) -> np.ndarray:
    """The nearest reachable point to ``p`` (``p`` itself when reachable), found numerically.

    Points in the workspace ball are returned at once; others by
    :func:`reach_ik` (a local search: a point hidden behind an unreachable
    region may map to a farther one). The last answers are remembered.
    """
    p = np.asarray(p, dtype=float)
    if np.linalg.norm(p - arm.workspace_center) <= arm.workspace_radius:
        return p.copy()
    answers = memo.setdefault("answers", {})
    key = p.tobytes()
    if key not in answers:
        res = reach_ik(arm, p, memo)
        if len(answers) > 256:
            answers.clear()
        answers[key] = p.copy() if res.success else np.asarray(arm.position(res.q), float)[: arm.nc]
    return answers[key].copy()


def workspace_ball(
    arm, samples: int = 40000, cells: int = 32, seed: int = 0, radius_max: float = 0.2
) -> tuple[np.ndarray, float]:
    """A ball ``(center (nc,), radius)`` inside the well-conditioned part of the reachable set, near the hand's
    home position, from forward kinematics alone.

    Of ``samples`` configurations drawn uniformly over the feasible joint set,
    the better-conditioned half (smallest singular value of the position
    Jacobian above its median) marks the voxels (``cells`` across the largest
    extent) of a region where the arm is dexterous; its holes closed, the
    centre is, of the voxels at least 0.7 as deep inside as the deepest
    (Euclidean distance transform), the one nearest the end effector at
    ``arm.q_home``, and the radius 0.7 of its depth, at most ``radius_max``
    [m]: the ball stays clear of the boundary, where the arm is singular or at
    its limits, and lies where the arm starts.
    """
    from scipy import ndimage

    q = feasible_draw(arm, np.random.default_rng(seed), samples)
    pts = np.asarray(arm.position(q))[:, : arm.nc]
    s_min = np.linalg.svd(np.asarray(arm.jacob0(q))[:, : arm.nc], compute_uv=False)[:, -1]
    pts = pts[s_min >= np.median(s_min)]
    lo, hi = pts.min(0), pts.max(0)
    h = float((hi - lo).max()) / cells
    idx = np.floor((pts - lo) / h).astype(int) + 2  # a margin of empty cells around the set
    grid = np.zeros(tuple(idx.max(0) + 3), dtype=bool)
    grid[tuple(idx.T)] = True
    grid = ndimage.binary_fill_holes(ndimage.binary_closing(grid))
    depth = ndimage.distance_transform_edt(grid)
    deep = np.argwhere(depth >= 0.7 * depth.max())
    centers = lo + (deep - 2 + 0.5) * h
    home = np.asarray(arm.position(np.asarray(arm.q_home, float)))[: arm.nc]
    k = int(np.argmin(np.sum((centers - home) ** 2, axis=1)))
    return centers[k], min(0.7 * float(depth[tuple(deep[k])] - 0.5) * h, radius_max)
