"""A residual on the analytic damped-least-squares joint law, in command space (``policy.residual = "dls"``).

For a joint-space task (:class:`rhnc.problems.joint.JointProblem`) the stage networks can output a correction to
the problem's own reference law instead of the command itself::

    u_law(x) = JointProblem.pinv_command(x, k)                     clip(J^# (k e + w)) within +-U and the limits
    u(x)     = clip(u_law(x) + rho g(e) U tanh(net(x)), -U, U)      rho = policy.residual_scale
    g(e)     = ||e|| / sqrt(||e||^2 + e0^2)                          e0 = policy.residual_gate (0: g = 1)
    k = policy.residual_gain (default REFERENCE_GAIN, the pseudo-inverse baseline's)

``policy.deploy_gate`` sets a task-space gate on the controller only, after training (:func:`residual_output`,
``deployed``): the networks' push off the target, which the law's gain balances at a millimetre on a slow circle,
then has no error to balance it but zero.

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
the training's JAX form is :mod:`rhnc.training.residual`). For one state the generic NumPy code spends 150-260 us
on the calls of its small arrays, so one finite state takes a short path instead: the same arithmetic traced once
into one straight-line function of floats (:mod:`rhnc.arms.straight`: the arm's serial chain, ``J J^T`` and its
Cholesky solve, the clips), about 8 us on the iCub. The two agree to rounding amplified by the conditioning of
``J J^T + lambda^2 I`` (up to ``1e4`` near a singular posture): at most 1.2e-12 rad/s over 20,000 sampler
states (``tests/test_residual.py``); batches take the generic code. The exports evaluate it too, from the numbers of
:meth:`ResidualOutput.parameters` and the arm's serial chain: the C network and step in C
(:mod:`rhnc.export.cstep.law`), the ONNX graph (:mod:`rhnc.export.onnx_law`), and the JSON file carries them for
its reader (:mod:`rhnc.export.json`).
"""

from __future__ import annotations

import functools
import math
import operator
from collections.abc import Callable
from functools import cached_property

import numpy as np

from rhnc._xp import array_namespace
from rhnc.arms.chain import chain_of
from rhnc.arms.straight import Tape
from rhnc.config import TaskConfig
from rhnc.interfaces import Problem
from rhnc.problems.factory import problem_for
from rhnc.problems.joint import REFERENCE_GAIN, JointProblem
from rhnc.problems.servo import servo_lag

__all__ = ["DAMPING", "ResidualOutput", "clip_keep", "residual_output"]

SHORT_PATH_BOUND = 1e100  # |(x, u_net)| below which one state takes the straight-line path (no overflow there)
DAMPING = 0.01  # [m]: the law's damping lambda, (J J^T + lambda^2 I); JointProblem.pinv_command's default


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

    def __init__(
        self, problem: JointProblem, scale: float, gate: float = 0.0, gain: float = REFERENCE_GAIN, space: str = "all"
    ):
        self.problem, self.scale, self.gain, self.gate = problem, float(scale), float(gain), float(gate)
        self.space = space
        self.damping = DAMPING
        self.u_max = np.asarray(problem.u_max, float)
        self._size = problem.n + problem.nq  # of a state and its network output, for the short path's test

    def law(self, x):
        return self.problem.pinv_command(np.asarray(x, float), self.gain, self.damping)

    def parameters(self) -> dict:
        """The numbers the law and the residual are evaluated from, for the exports (floats and lists):

        ``gain`` ``k`` [1/s], ``damping`` ``lambda`` [m], ``scale`` ``rho``, ``gate`` ``e0`` [m], ``u_max`` ``U``
        ``(nq,)``; the joint bounds ``q_hi = q_max - margin`` and ``q_lo = q_min + margin`` ``(nq,)`` [rad] of the
        law's clip; ``lag_qd`` and ``gain_u``, the servo's ``q' = z + gain_u u`` with ``z = q + lag_qd qd``
        (:func:`rhnc.problems.servo.servo_lag`; ``lag_qd = 0`` without a servo lag). With them::

            v = k e + w;   u_law = J^T (J J^T + lambda^2 I)^{-1} v   (J the position Jacobian at q)
            hi = (q_hi - z) / gain_u;   lo = min((q_lo - z) / gain_u, hi)
            u_law = clip(clip(u_law, lo, hi), -U, U)
            u = clip(u_law + rho g(e) u_net, -U, U),   g(e) = sqrt(|e|^2 / (|e|^2 + e0^2))  (1 when e0 = 0)

        with ``gate_space = "task"`` (and ``e0 > 0``) ``g(e) u_net`` is ``u_net - (1 - g(e)) J^# J u_net``,
        ``J^# = J^T (J J^T + lambda^2 I)^{-1}``: the gate on the residual's task-space part only.
        """
        p = self.problem
        margin = np.asarray(p.d_lim[: p.nq], float)
        return {
            "gain": float(self.gain),
            "damping": float(self.damping),
            "scale": self.scale,
            "gate": self.gate,
            "gate_space": self.space,
            "u_max": self.u_max.tolist(),
            "q_hi": (np.asarray(p.arm.q_max, float) - margin).tolist(),
            "q_lo": (np.asarray(p.arm.q_min, float) + margin).tolist(),
            "lag_qd": float(servo_lag(0.0, 1.0, 0.0, p.dt, p.tau)[0]) if p.tau > 0 else 0.0,
            "gain_u": float(servo_lag(0.0, 0.0, 1.0, p.dt, p.tau)[0]),
        }

    @cached_property
    def _command_one(self) -> Callable[[list[float]], tuple[float, ...]]:
        """``f(x + u_net) -> u`` of one state ``x`` and its network output (a list of ``n + nq`` floats): the
        arithmetic of :meth:`__call__` on a finite state, as one straight-line function of floats (the arm's
        traced kinematics, :meth:`rhnc.arms.chain.SerialChain.trace`, then the law), made at the first call."""
        prob, par = self.problem, self.parameters()
        tape = Tape()
        values = tape.inputs(prob.n + prob.nq)
        parts = [v if v is None else v.tolist() for v in prob.split(np.array(values[: prob.n], dtype=object))]
        none: list = []  # qd without a servo lag (then unread)
        q, qd, e, w = (p if p is not None else none for p in parts)
        u_net, nc = values[prob.n :], prob.nc
        J = chain_of(prob.arm).trace(tape, q)[1][:nc]
        v = [self.gain * e[r] + w[r] for r in range(nc)]
        A = [[_sum([a * b for a, b in zip(J[r], J[s])]) for s in range(r + 1)] for r in range(nc)]  # J J^T, lower
        L = _cholesky(tape, [[A[r][s] + (self.damping**2 if r == s else 0.0) for s in range(r + 1)] for r in range(nc)])
        y = _solve(L, v)
        floor, cap = tape.call("max"), tape.call("min")  # np.clip(a, lo, hi) is min(max(a, lo), hi)
        gain_u, u = par["gain_u"], []
        for j in range(prob.nq):
            z = q[j] + qd[j] * par["lag_qd"] if prob.tau > 0 else q[j]
            hi = (par["q_hi"][j] - z) / gain_u
            lo = cap((par["q_lo"][j] - z) / gain_u, hi)
            law = _sum([J[r][j] * y[r] for r in range(nc)])
            u.append(cap(floor(cap(floor(law, lo), hi), -self.u_max[j]), self.u_max[j]))
        if self.gate > 0:
            e2 = _sum([e[r] * e[r] for r in range(nc)])
            g = tape.call("sqrt")(e2 / (e2 + self.gate**2))
        else:
            g = 1.0
        if self.space == "task" and self.gate > 0:  # only the part J^# J u_net that moves the end effector shrinks
            y = _solve(L, [_sum([J[r][j] * u_net[j] for j in range(prob.nq)]) for r in range(nc)])
            u_net = [u_net[j] - (1.0 - g) * _sum([J[r][j] * y[r] for r in range(nc)]) for j in range(prob.nq)]
            g = 1.0
        rho = self.scale * g
        return tape.function(
            values, [cap(floor(u[j] + rho * u_net[j], -self.u_max[j]), self.u_max[j]) for j in range(prob.nq)]
        )

    def shrink(self, x):
        """``||e|| / sqrt(||e||^2 + e0^2)`` ``(..., 1)`` with ``e0 = policy.residual_gate`` (1 when ``e0 = 0``)."""
        if self.gate <= 0:
            return 1.0
        xp = array_namespace(x)
        e2 = xp.sum(self.problem.split(x)[2] ** 2, axis=-1, keepdims=True)
        return xp.sqrt(e2 / (e2 + self.gate**2))

    def gated(self, x, u_net):
        """The residual ``u_net`` through the gate: ``g(e) u_net`` (``space = "all"``), or with only its part that
        moves the end effector shrunk, ``u_net - (1 - g(e)) J^# J u_net`` (``"task"``). NumPy or JAX."""
        g = self.shrink(x)
        if self.space == "all" or self.gate <= 0:
            return g * u_net
        return u_net - (1.0 - g) * self.problem.task_part(self.problem.split(x)[0], u_net, self.damping)

    def __call__(self, x, u_net):
        x = np.asarray(x, float)
        if x.ndim == 1:
            values = x.tolist() + np.asarray(u_net, float).tolist()
            # the short path's arithmetic stays far from overflow; NaN and inf fail the test (math.hypot is
            # inf with an inf, NaN with a NaN) and take the long path
            if len(values) == self._size and math.hypot(*values) < SHORT_PATH_BOUND:
                return np.array(self._command_one(values))
        with np.errstate(over="ignore", invalid="ignore"):  # a finite but absurd error (1e308 m) overflows the law
            u = self.law(x) + self.scale * self.gated(x, np.asarray(u_net, float))
        # where the law has no finite value the command is zero, as the generated C's (which returns 1 there)
        u = np.where(np.isfinite(u).all(axis=-1, keepdims=True), u, 0.0)
        return np.clip(u, -self.u_max, self.u_max)


def _cholesky(tape: Tape, A: list[list]) -> list[list]:
    """The Cholesky factor ``L`` (``A = L L^T``) of a small symmetric positive definite ``A`` (its lower triangle:
    row ``i`` has ``i + 1`` entries), as entries."""
    sqrt, n = tape.call("sqrt"), len(A)
    L: list[list] = [[0.0] * n for _ in range(n)]
    for i in range(n):
        for j in range(i + 1):
            s = A[i][j] - _sum([L[i][k] * L[j][k] for k in range(j)])
            L[i][j] = sqrt(s) if i == j else s / L[j][j]
    return L


def _solve(L: list[list], b: list) -> list:
    """``A^{-1} b`` from ``A``'s Cholesky factor ``L`` (:func:`_cholesky`), as entries."""
    n = len(b)
    y: list = []
    for i in range(n):
        y.append((b[i] - _sum([L[i][k] * y[k] for k in range(i)])) / L[i][i])
    out: list = [0.0] * n
    for i in reversed(range(n)):
        out[i] = (y[i] - _sum([L[k][i] * out[k] for k in range(i + 1, n)])) / L[i][i]
    return out


def _sum(terms: list):
    """``terms[0] + terms[1] + ...`` left to right (``0.0`` when empty), as NumPy sums a short row."""
    return functools.reduce(operator.add, terms, 0.0)


def residual_output(cfg: TaskConfig, problem: Problem | None = None, *, deployed: bool = True) -> ResidualOutput | None:
    """The residual output of a task config (``None`` when ``policy.residual = "none"``); ``problem`` the task's
    (default built from ``cfg``). The config's rules (:mod:`rhnc.config.rules`) allow a residual on joint-space
    tasks only, whose problem is a :class:`~rhnc.problems.joint.JointProblem`.

    ``deployed``: the controller's output, with ``policy.deploy_gate`` (a task-space gate set after training) if
    there is one; ``False``: the output training optimises, without it."""
    if cfg.policy.residual == "none":
        return None
    problem = problem_for(cfg) if problem is None else problem
    assert isinstance(problem, JointProblem)
    pc = cfg.policy
    if deployed and pc.deploy_gate > 0:
        return ResidualOutput(problem, pc.residual_scale, pc.deploy_gate, pc.residual_gain, "task")
    return ResidualOutput(problem, pc.residual_scale, pc.residual_gate, pc.residual_gain, pc.residual_gate_space)
