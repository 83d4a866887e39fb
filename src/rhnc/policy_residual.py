"""A residual on the analytic damped-least-squares joint law, in command space (``policy.residual = "dls"``).

For a joint-space task (:class:`rhnc.joint.JointProblem`) the stage networks can output a correction to
the problem's own reference law instead of the command itself::

    u_law(x) = JointProblem.pinv_command(x, REFERENCE_GAIN)        clip(J^# (k e + w)) within +-U and the limits
    u(x)     = clip(u_law(x) + rho g(e) U tanh(net(x)), -U, U)      rho = policy.residual_scale
    g(e)     = ||e|| / sqrt(||e||^2 + e0^2)                          e0 = policy.residual_gate (0: g = 1)

The gate ``g`` shrinks the residual near the target, where the law already tracks to a fraction of a
millimetre and a network would need a resolution of a per cent of ``U`` to do as well (an ungated residual
trained on the sampler lost the law's tracking: 15 mm on the circle against the law's 0.45 mm).
``U tanh(net(x))`` is exactly :func:`rhnc.policy.network`'s output, so the residual is ``rho`` times the
network. Training starts with the last layer at zero, so the untrained policy *is* the law (to rounding)
and its cost is the law's. Why command space: the law sits at its clip ``+-U`` on a large share of the
commands of sampled states; a parametrisation inside a ``tanh`` (``U tanh(artanh(u_law / U) + net)``) has
slope about ``1 - 0.999^2`` there, so the network gets hundreds of times less gradient where it must change
the law (measured: ``/work/shared/DESIGN.md`` section 8). Here the derivative of ``u`` with respect to the
residual is 1 wherever ``|u| <= U`` (the clip passes the gradient on its boundary, :func:`clip_keep`), so a
law at its bound can be pulled back into the range.

On line the law needs the arm's Jacobian and a ``nc x nc`` solve per step (NumPy, :class:`ResidualOutput`):
the exports (C, ONNX, JSON) hold the networks only, so they refuse a residual controller
(:func:`check_exportable`).
"""

from __future__ import annotations

import numpy as np

from .errors import ConfigError

__all__ = ["RESIDUALS", "ResidualOutput", "clip_keep", "dls_law_jax", "check_exportable", "zero_last_layer"]

RESIDUALS = ("none", "dls")


def clip_keep(v, lo, hi):
    """``clip(v, lo, hi)`` whose derivative is 1 on the closed interval (JAX or NumPy).

    ``jnp.clip`` splits the derivative at a tie (0.5 on the boundary); a law clipped to ``U`` exactly would
    then pass half the residual's gradient. Here ``v == U`` keeps the identity branch.
    """
    from ._xp import array_namespace

    xp = array_namespace(v)
    return xp.where(v > hi, hi, xp.where(v < lo, lo, v))


def _solve_small(A, b):
    """``A^{-1} b`` for symmetric positive definite ``A`` ``(k, k)``, ``k`` 2 or 3, by the adjugate (JAX, one state)."""
    import jax.numpy as jnp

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


def dls_law_jax(problem, gain: float, damping: float = 0.01):
    """``law(x) -> u`` for one state ``x`` ``(n,)`` (JAX): :meth:`JointProblem.pinv_command`, its Jacobian by
    forward differentiation of the fused kinematics and a closed-form solve (about 1.75 times cheaper inside a
    rollout than the batched frame products). Equal to ``pinv_command`` to rounding (tested)."""
    import jax
    import jax.numpy as jnp

    nc, nq = problem.nc, problem.nq
    U = jnp.asarray(problem.u_max)
    gain_u = problem.dt - problem.tau * problem.lag
    margin = np.asarray(problem.d_lim[:nq])
    q_hi = jnp.asarray(problem.arm.q_max - margin)
    q_lo = jnp.asarray(problem.arm.q_min + margin)

    def law(x):
        q, qd, e, w = problem.split(x)
        J = jax.jacfwd(problem.arm.position)(q)  # (nc, nq)
        v = gain * e + w
        A = J @ J.T + damping**2 * jnp.eye(nc, dtype=x.dtype)
        u = J.T @ _solve_small(A, v)
        z = q + problem.tau * problem.lag * qd if problem.tau > 0 else q
        hi = (q_hi - z) / gain_u
        lo = jnp.minimum((q_lo - z) / gain_u, hi)
        return jnp.clip(jnp.clip(u, lo, hi), -U, U).astype(x.dtype)

    return law


class ResidualOutput:
    """The command ``clip(u_law(x) + rho u_net, -U, U)`` of a residual controller (NumPy, batched or one state).

    ``problem`` a :class:`rhnc.joint.JointProblem`; ``u_net`` the network's ``U tanh(.)`` output.
    """

    def __init__(self, problem, scale: float, gate: float = 0.0):
        from .joint import REFERENCE_GAIN

        self.problem, self.scale, self.gain, self.gate = problem, float(scale), REFERENCE_GAIN, float(gate)
        self.u_max = np.asarray(problem.u_max, float)

    def law(self, x):
        return self.problem.pinv_command(np.asarray(x, float), self.gain)

    def shrink(self, x):
        """``||e|| / sqrt(||e||^2 + e0^2)`` ``(..., 1)`` with ``e0 = policy.residual_gate`` (1 when ``e0 = 0``)."""
        from ._xp import array_namespace

        if self.gate <= 0:
            return 1.0
        xp = array_namespace(x)
        e2 = xp.sum(self.problem.split(x)[2] ** 2, axis=-1, keepdims=True)
        return xp.sqrt(e2 / (e2 + self.gate**2))

    def __call__(self, x, u_net):
        x = np.asarray(x, float)
        u = self.law(x) + self.scale * self.shrink(x) * np.asarray(u_net, float)
        return np.clip(u, -self.u_max, self.u_max)

    def jax(self):
        """``out(x, u_net) -> u`` for one state (JAX), with the gradient kept on the clip's boundary."""
        import jax.numpy as jnp

        law, U, rho = dls_law_jax(self.problem, self.gain), jnp.asarray(self.u_max), self.scale

        def out(x, u_net):
            return clip_keep(law(x) + rho * self.shrink(x) * u_net, -U.astype(x.dtype), U.astype(x.dtype))

        return out


def residual_output(cfg, problem=None) -> ResidualOutput | None:
    """The residual output of a task config (``None`` when ``policy.residual = "none"``)."""
    if cfg.policy.residual == "none":
        return None
    if cfg.task.space != "joint":
        raise ConfigError(f"policy.residual: {cfg.policy.residual!r} needs a joint-space task (task.space = 'joint')")
    if problem is None:
        from .joint import build_joint_problem

        problem = build_joint_problem(cfg)
    return ResidualOutput(problem, cfg.policy.residual_scale, cfg.policy.residual_gate)


def zero_last_layer(params: dict) -> dict:
    """Stacked parameters with the output layer at zero: the untrained residual is exactly the law."""
    last = sum(1 for k in params if k.startswith("W"))
    return {**params, f"W{last}": 0.0 * params[f"W{last}"], f"b{last}": 0.0 * params[f"b{last}"]}


def check_exportable(config) -> None:
    """Refuse to export a residual controller: the exports hold the networks, not the law's kinematics."""
    if getattr(config.policy, "residual", "none") != "none":
        raise ConfigError(
            "export: a residual controller (policy.residual = "
            f"{config.policy.residual!r}) needs the arm's kinematics on line; the exports hold the networks only"
        )
