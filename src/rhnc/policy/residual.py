"""A residual on the analytic damped-least-squares joint law, in command space (``policy.residual = "dls"``).

For a joint-space task (:class:`rhnc.problems.joint.JointProblem`) the stage networks can output a correction to
the problem's own reference law instead of the command itself::

    u_law(x) = JointProblem.pinv_command(x, REFERENCE_GAIN)        clip(J^# (k e + w)) within +-U and the limits
    u(x)     = clip(u_law(x) + rho g(e) U tanh(net(x)), -U, U)      rho = policy.residual_scale
    g(e)     = ||e|| / sqrt(||e||^2 + e0^2)                          e0 = policy.residual_gate (0: g = 1)

The gate ``g`` shrinks the residual near the target, where the law already tracks to a fraction of a
millimetre and a network would need a resolution of a per cent of ``U`` to do as well (an ungated residual
trained on the sampler lost the law's tracking: 15 mm on the circle against the law's 0.45 mm).
``U tanh(net(x))`` is exactly :func:`rhnc.policy.network.network`'s output, so the residual is ``rho`` times the
network. Training starts with the last layer at zero, so the untrained policy *is* the law (to rounding)
and its cost is the law's. Why command space: the law sits at its clip ``+-U`` on a large share of the
commands of sampled states; a parametrisation inside a ``tanh`` (``U tanh(artanh(u_law / U) + net)``) has
slope about ``1 - 0.999^2`` there, so the network gets hundreds of times less gradient where it must change
the law (measured: ``/work/shared/DESIGN.md`` section 8). Here the derivative of ``u`` with respect to the
residual is 1 wherever ``|u| <= U`` (the clip passes the gradient on its boundary, :func:`clip_keep`), so a
law at its bound can be pulled back into the range.

On line the law needs the arm's Jacobian and a ``nc x nc`` solve per step (NumPy, :class:`ResidualOutput`;
the training's JAX form is :mod:`rhnc.training.residual`):
the exports (C, ONNX, JSON) hold the networks only, so they refuse a residual controller
(:func:`check_exportable`).
"""

from __future__ import annotations

import numpy as np

from rhnc._xp import array_namespace
from rhnc.config import TaskConfig
from rhnc.errors import ConfigError
from rhnc.interfaces import Problem
from rhnc.problems.factory import problem_for
from rhnc.problems.joint import REFERENCE_GAIN, JointProblem

__all__ = ["ResidualOutput", "check_exportable", "clip_keep", "residual_output"]


def clip_keep(v, lo, hi):
    """``clip(v, lo, hi)`` whose derivative is 1 on the closed interval (JAX or NumPy).

    ``jnp.clip`` splits the derivative at a tie (0.5 on the boundary); a law clipped to ``U`` exactly would
    then pass half the residual's gradient. Here ``v == U`` keeps the identity branch.
    """
    xp = array_namespace(v)
    return xp.where(v > hi, hi, xp.where(v < lo, lo, v))


class ResidualOutput:
    """The command ``clip(u_law(x) + rho g(e) u_net, -U, U)`` of a residual controller (NumPy, batched or one
    state; :meth:`shrink` also takes JAX arrays).

    ``problem`` a :class:`rhnc.problems.joint.JointProblem`; ``u_net`` the network's ``U tanh(.)`` output.
    """

    def __init__(self, problem: JointProblem, scale: float, gate: float = 0.0):
        self.problem, self.scale, self.gain, self.gate = problem, float(scale), REFERENCE_GAIN, float(gate)
        self.u_max = np.asarray(problem.u_max, float)

    def law(self, x):
        return self.problem.pinv_command(np.asarray(x, float), self.gain)

    def shrink(self, x):
        """``||e|| / sqrt(||e||^2 + e0^2)`` ``(..., 1)`` with ``e0 = policy.residual_gate`` (1 when ``e0 = 0``)."""
        if self.gate <= 0:
            return 1.0
        xp = array_namespace(x)
        e2 = xp.sum(self.problem.split(x)[2] ** 2, axis=-1, keepdims=True)
        return xp.sqrt(e2 / (e2 + self.gate**2))

    def __call__(self, x, u_net):
        x = np.asarray(x, float)
        u = self.law(x) + self.scale * self.shrink(x) * np.asarray(u_net, float)
        return np.clip(u, -self.u_max, self.u_max)


def residual_output(cfg: TaskConfig, problem: Problem | None = None) -> ResidualOutput | None:
    """The residual output of a task config (``None`` when ``policy.residual = "none"``); ``problem`` the task's
    (default built from ``cfg``). The config's rules (:mod:`rhnc.config.rules`) allow a residual on joint-space
    tasks only, whose problem is a :class:`~rhnc.problems.joint.JointProblem`."""
    if cfg.policy.residual == "none":
        return None
    problem = problem_for(cfg) if problem is None else problem
    assert isinstance(problem, JointProblem)
    return ResidualOutput(problem, cfg.policy.residual_scale, cfg.policy.residual_gate)


def check_exportable(config: TaskConfig) -> None:
    """Refuse to export a residual controller: the exports hold the networks, not the law's kinematics."""
    if config.policy.residual != "none":
        raise ConfigError(
            "export: a residual controller (policy.residual = "
            f"{config.policy.residual!r}) needs the arm's kinematics on line; the exports hold the networks only"
        )
