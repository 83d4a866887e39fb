"""The JAX form of the residual output (:mod:`rhnc.policy.residual`) that training differentiates: the
damped-least-squares law of :meth:`rhnc.problems.joint.JointProblem.pinv_command` in JAX, the residual's
command for one state, and the zero output layer that makes an untrained residual equal the law."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from rhnc.policy.residual import ResidualOutput, clip_keep
from rhnc.problems.joint import JointProblem
from rhnc.problems.servo import servo_lag

__all__ = ["dls_law_jax", "residual_jax", "zero_last_layer"]


def _solve_small(A, b):
    """``A^{-1} b`` for symmetric positive definite ``A`` ``(k, k)``, ``k`` 2 or 3, by the adjugate (JAX, one state)."""
    k = A.shape[-1]
    if k == 2:
        det = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
        adj = jnp.array([[A[1, 1], -A[0, 1]], [-A[1, 0], A[0, 0]]])
        return adj @ b / det
    if k == 3:
        c0 = jnp.cross(A[1], A[2])
        c1 = jnp.cross(A[2], A[0])
        c2 = jnp.cross(A[0], A[1])
        det = A[0] @ c0
        adj = jnp.stack([c0, c1, c2], axis=1)  # A^{-1} = adj / det (A symmetric: rows and columns alike)
        return adj @ b / det
    return jnp.linalg.solve(A, b)


def dls_law_jax(problem: JointProblem, gain: float, damping: float = 0.01):
    """``law(x) -> u`` for one state ``x`` ``(n,)`` (JAX): :meth:`JointProblem.pinv_command`, its Jacobian by
    forward differentiation of the fused kinematics and a closed-form solve (about 1.75 times cheaper inside a
    rollout than the batched frame products). Equal to ``pinv_command`` to rounding (tested)."""
    parts = _dls_parts(problem, gain, damping)
    return lambda x: parts(x)[0]


def _dls_parts(problem: JointProblem, gain: float, damping: float):
    """``parts(x) -> (u_law, dls)``: :func:`dls_law_jax`'s law and ``dls(b) = J^T (J J^T + damping^2 I)^{-1} b``
    with its Jacobian ``J`` and solve at ``x``, for the residual's projection (:func:`residual_jax`)."""
    nc, nq = problem.nc, problem.nq
    U = jnp.asarray(problem.u_max)
    gain_u = servo_lag(0.0, 0.0, 1.0, problem.dt, problem.tau)[0]  # dq' / du
    margin = np.asarray(problem.d_lim[:nq])
    q_hi = jnp.asarray(problem.arm.q_max - margin)
    q_lo = jnp.asarray(problem.arm.q_min + margin)

    def parts(x):
        q, qd, e, w = problem.split(x)
        J = jax.jacfwd(problem.arm.position)(q)  # (nc, nq)
        A = J @ J.T + damping**2 * jnp.eye(nc, dtype=x.dtype)

        def dls(b):  # b (nc,) or J times a joint velocity: the damped least-squares joint velocity
            return J.T @ _solve_small(A, b)

        u = dls(gain * e + w)
        z = servo_lag(q, qd, 0.0, problem.dt, problem.tau)[0]  # where the servo's lag carries the joints
        hi = (q_hi - z) / gain_u
        lo = jnp.minimum((q_lo - z) / gain_u, hi)
        return jnp.clip(jnp.clip(u, lo, hi), -U, U).astype(x.dtype), lambda v: dls(J @ v)

    return parts


def residual_jax(residual: ResidualOutput):
    """``out(x, u_net) -> u`` for one state (JAX): ``residual``'s command, the gradient kept on the clip's
    boundary (:func:`rhnc.policy.residual.clip_keep`)."""
    parts, rho = _dls_parts(residual.problem, residual.gain, residual.damping), residual.scale
    task, U = residual.space == "task" and residual.gate > 0, jnp.asarray(residual.u_max)

    def out(x, u_net):
        u_law, task_part = parts(x)
        g = residual.shrink(x)
        # "task": only the part J^# J u_net that moves the end effector shrinks (the law's Jacobian and solve)
        r = u_net - (1.0 - g) * task_part(u_net) if task else g * u_net
        return clip_keep(u_law + rho * r, -U.astype(x.dtype), U.astype(x.dtype))

    return out


def zero_last_layer(params: dict) -> dict:
    """Stacked parameters with the output layer at zero: the untrained residual is exactly the law."""
    last = sum(1 for k in params if k.startswith("W"))
    return {**params, f"W{last}": 0.0 * params[f"W{last}"], f"b{last}": 0.0 * params[f"b{last}"]}
