"""On-policy training states: the states the current stage-0 network's own closed loop visits.

A bank of target motions (jumps, Lissajous, random acceleration, seeds apart from the benchmarks') is
generated once and passed through the task's target estimator with measurement noise of the estimator's
assumed ``meas_std`` (:func:`rhnc.online.estimate.make_estimator`), so the goals ``goal_k`` (the reachable point
nearest the estimate, as :class:`rhnc.online.loop.Loop` forms it on a joint task) and velocities ``w_k`` carry the
estimator's lag and noise; they do not depend on the controller. :meth:`OnPolicySampler.collect` then runs
the closed loop of the *current* receding-horizon law ``u = mu_0(x)`` on the training model
(``x_k = (q_k, qd_k, goal_k - f(q_k), w_k)``, ``(q, qd)`` advanced by :meth:`JointProblem.step`; the
joint-limit guard of the real loop is not modelled: the barrier keeps the states inside) in JAX, all
motions at once, and returns every visited state. :func:`rhnc.training.trainer.train` re-collects them every
``train.onpolicy_every`` steps and draws ``train.onpolicy_fraction`` of each batch from them (DAgger-style
on-policy resampling, beside the ordinary sampler), so changing the networks changes the states.
:meth:`OnPolicySampler.closed_loop_costs` scores the same closed loops as the benchmarks do
(:func:`rhnc.analysis.bench.metrics.joint_closed_loop_cost`): the stage cost summed on the *true* target
motion, its velocity by central differences (closed-loop model selection, :mod:`rhnc.training.select`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from rhnc.online.estimate import make_estimator
from rhnc.online.targets import target_trajectory
from rhnc.vision.model import vision_target_bank

__all__ = ["MOTIONS", "Bank", "target_bank", "OnPolicySampler", "first_stage", "onpolicy_count", "onpolicy_pool"]

MOTIONS = ("jumps", "lissajous", "random_accel")
SEED_OFFSET = 7919  # bank seeds start here: the benchmarks' motions use small seeds


class Bank(NamedTuple):
    """A bank of target motions, each ``(count, K, nc)``: the goals and velocities the estimator gives, the truth."""

    goals: np.ndarray
    vels: np.ndarray
    truth: np.ndarray


def target_bank(cfg, arm, count: int, duration: float, seed: int = 0, noise: float | None = None) -> Bank:
    """The :class:`Bank` of ``count`` motions, measured with noise of std ``noise`` [m] (default the estimator's
    assumed ``meas_std``; with ``vision.training = 'camera'`` and no ``noise`` given, seen through the camera
    model instead: :func:`rhnc.vision.model.vision_target_bank`)."""
    dt, rng = cfg.dynamics.dt, np.random.default_rng(seed + SEED_OFFSET)
    if cfg.vision.training == "camera" and noise is None:  # delay-aware: as the [vision] camera and estimator see them
        seeds = [SEED_OFFSET + seed + i for i in range(count)]
        kinds = [MOTIONS[i % len(MOTIONS)] for i in range(count)]
        trajs = [target_trajectory(cfg, arm, kind=k, duration=duration, seed=s)[1] for k, s in zip(kinds, seeds)]
        return Bank(*vision_target_bank(cfg, arm, trajs, seed=seed + SEED_OFFSET), np.stack(trajs))
    noise = cfg.estimator.meas_std if noise is None else noise
    goals, vels, truth = [], [], []
    for i in range(count):
        _, p = target_trajectory(
            cfg, arm, kind=MOTIONS[i % len(MOTIONS)], duration=duration, seed=SEED_OFFSET + seed + i
        )
        est = make_estimator(cfg.estimator, dt)
        g, v = [], []
        for pk in p:
            pe, ve = est.update(pk + noise * rng.normal(size=pk.shape))
            g.append(arm.project_reachable(pe))
            v.append(ve if cfg.dynamics.predictor != "hold" else 0.0 * ve)
        goals.append(np.stack(g))
        vels.append(np.stack(v))
        truth.append(p)
    return Bank(np.stack(goals), np.stack(vels), np.stack(truth))


class OnPolicySampler:
    """Closed-loop states of the current stage-0 law on a fixed bank of estimated target motions (JAX).

    ``command(stage_params, stage_scale, x) -> u`` is one stage's command for one state, as the training
    rollout applies it (the residual's law included). ``motions``, ``duration`` [s], ``seed`` and ``noise`` make
    the bank (:func:`target_bank`). ``truncate > 0`` cuts the gradient of :attr:`costs` at the joint state every
    ``truncate`` steps (truncated backpropagation through time: a command's effect is followed to the end of its
    window of ``truncate`` steps); the values are the same, and 0 follows the whole loop.
    """

    def __init__(
        self,
        cfg,
        problem,
        command,
        *,
        motions: int = 24,
        duration: float = 6.0,
        seed: int = 0,
        dtype="float32",
        noise: float | None = None,
        truncate: int = 0,
    ):
        self.problem = problem
        bank = target_bank(cfg, problem.arm, motions, duration, seed, noise)
        self.goals, self.vels = jnp.asarray(bank.goals, dtype), jnp.asarray(bank.vels, dtype)
        self.truth = jnp.asarray(bank.truth, dtype)
        self.truth_vels = jnp.asarray(np.gradient(bank.truth, cfg.dynamics.dt, axis=1), dtype)
        q0 = jnp.asarray(np.broadcast_to(problem.arm.q_home, (motions, problem.nq)), dtype)
        qd0 = jnp.zeros((motions, problem.nq), dtype)

        def loop(stage0, scale0):
            def one(goal, vel):
                def body(carry, gwk):
                    q, qd = carry
                    g, w, k = gwk
                    if truncate > 0:  # a long loop's Jacobian products explode: windows
                        cut = (k % truncate == 0) & (k > 0)
                        q, qd = (jnp.where(cut, jax.lax.stop_gradient(v), v) for v in (q, qd))
                    x = problem.state(q, qd, g - problem.arm.position(q), w)
                    u = command(stage0, scale0, x)
                    x1 = problem.step(x, u).astype(x.dtype)
                    q1, qd1, _, _ = problem.split(x1)
                    return (q1.astype(q.dtype), (qd1 if qd1 is not None else qd).astype(q.dtype)), (x, u, x1)

                _, xux = jax.lax.scan(body, (q0[0], qd0[0]), (goal, vel, jnp.arange(goal.shape[0])))
                return xux

            return jax.vmap(one)(self.goals, self.vels)  # (motions, K, .) each

        def step_costs(stage0, scale0):
            _, us, x1s = loop(stage0, scale0)
            # the state after each command but the last, on the true motion (the benchmark's metric)
            q1, qd1, _, _ = problem.split(x1s[:, :-1])
            truth, w = self.truth[:, 1:], self.truth_vels[:, 1:]
            x_true = problem.state(q1, qd1, truth - jax.vmap(jax.vmap(problem.arm.position))(q1), w)
            return problem.stage_cost(x_true, us[:, :-1])

        def costs(stage0, scale0):
            return jnp.sum(step_costs(stage0, scale0), axis=1)

        self._loop = jax.jit(lambda stage0, scale0: loop(stage0, scale0)[0].reshape(-1, problem.n))
        self.costs = costs  # (stage-0 params, scale) -> (motions,), differentiable: the closed-loop objective's
        self.step_costs = step_costs  # (stage-0 params, scale) -> (motions, K - 1), each command's stage cost
        self._costs = jax.jit(costs)

    def window_costs(self, stage0, scale0, window: int):
        """Each motion's cost summed over windows of ``window`` commands ``(motions, ceil((K - 1) / window))`` (the
        last window the rest), differentiable; ``window = 0``: the whole motion's ``(motions, 1)``."""
        if window == 0:
            return self.costs(stage0, scale0)[:, None]
        c = self.step_costs(stage0, scale0)
        pad = -c.shape[1] % window
        c = jnp.concatenate([c, jnp.zeros((c.shape[0], pad), c.dtype)], axis=1)
        return jnp.sum(c.reshape(c.shape[0], -1, window), axis=2)

    def collect(self, params, scale):
        """Every state ``(motions * K, n)`` the stage-0 law visits (``params``, ``scale`` stacked over stages)."""
        return self._loop(*first_stage(params, scale))

    def closed_loop_costs(self, params, scale):
        """Each motion's closed-loop cost ``(motions,)``: ``sum_k l(x_{k+1}, u_k)`` over the ``K - 1`` commands,
        ``x_{k+1}`` the joints reached with the error and velocity of the true target (as
        :func:`rhnc.analysis.bench.metrics.joint_closed_loop_cost` scores a run of ``K`` instants)."""
        return self._costs(*first_stage(params, scale))


def first_stage(params, scale):
    """The first stage's parameters and input scale of stacked ``params``, ``scale``: the one acting on line."""
    return jax.tree_util.tree_map(lambda v: v[0], params), scale[0]


def onpolicy_count(tc) -> int:
    """How many states of each batch come from the on-policy pool (``train.onpolicy_fraction``)."""
    return int(round(tc.onpolicy_fraction * tc.batch))


def onpolicy_pool(sampler: OnPolicySampler | None, every: int, step: int, params, scale, last):
    """``(pool, collected at)``: the on-policy states, re-collected when ``every`` steps have passed since
    ``last`` (or first); without a sampler a one-state placeholder that the compiled step never reads."""
    if sampler is None:
        return jnp.zeros((1, 1), scale.dtype) if last is None else last[0], step
    if last is None or step - last[1] >= every:
        return sampler.collect(params, scale), step
    return last
