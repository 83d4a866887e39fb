"""The optimiser of ``train.optimizer``: Adam with a decaying step, the paper's stochastic gradient (eq. (10)), or
Gauss-Newton on the problem's residuals (:mod:`rhnc.training.gauss_newton`)."""

from __future__ import annotations

import jax
import numpy as np
import optax

from rhnc.config import TrainSection
from rhnc.errors import InputError
from rhnc.interfaces import Problem
from rhnc.training.gauss_newton import GaussNewton

__all__ = ["make_optimizer", "batch_residuals", "optimizer_for"]


def make_optimizer(tc: TrainSection, total_steps: int):
    """Adam with an exponentially decaying step (default; the initial step held in the optimiser's state), or the
    paper's stochastic gradient.

    ``sgd`` is eq. (10) exactly: ``w(k+1) = w(k) - alpha(k) g(k) + eta (w(k) - w(k-1))`` with the Robbins-Monro
    step ``alpha(k) = alpha0 c / (c + k)`` (``sum alpha = inf``, ``sum alpha^2 < inf``).
    """
    if tc.optimizer == "adam":
        # the initial step is a value of the optimiser's state, not a constant of the compiled program: phases of
        # one length but different steps (train.finetune_learning_rate) then compile to one XLA program, which the
        # persistent compilation cache loads instead of compiling again (the same arithmetic: the same networks)
        def adam(learning_rate):
            return optax.adam(optax.exponential_decay(learning_rate, max(total_steps, 1), tc.lr_final))

        return optax.inject_hyperparams(adam)(learning_rate=tc.learning_rate)
    alpha0, c = tc.learning_rate, tc.rm_c
    return optax.chain(optax.scale_by_schedule(lambda k: -alpha0 * c / (c + k)), optax.trace(decay=tc.momentum))


def batch_residuals(problem: Problem, rollout, scale, split):
    """Residuals of a batch ``(N, n)`` (laid across devices by ``split``) whose sum of squares is the mean cost
    (:meth:`Problem.rollout_residuals`)."""

    def one(params, x0):
        xs, us, _ = rollout(params, scale, x0)
        return problem.rollout_residuals(xs, us).astype(x0.dtype)

    def batch(params, x0s):
        return jax.vmap(one, (None, 0))(params, split(x0s)).ravel() / np.sqrt(x0s.shape[0])

    return batch


def optimizer_for(problem: Problem, tc: TrainSection, rollout, scale_j, split, horizon: int):
    """The optax optimiser of ``train.optimizer`` (its step decaying over ``horizon`` steps), or the Gauss-Newton
    one on the problem's residuals."""
    if tc.optimizer != "gauss_newton":
        return make_optimizer(tc, horizon)
    T, n, m = problem.horizon, problem.n, problem.m
    if problem.rollout_residuals(np.zeros((T + 1, n)), np.zeros((T, m))) is None:
        raise InputError(
            "train.optimizer: 'gauss_newton' needs a sum-of-squares cost (this problem offers no residuals)"
        )
    residuals = batch_residuals(problem, rollout, scale_j, split)
    return GaussNewton(residuals, cg_iterations=tc.cg_iterations, damping=tc.lm_damping)
