"""The imitation term kept beside the ERIM objective after pre-training, and DAgger's labels for it.

:func:`rhnc.training.trainer.train` with ``train.imitation_weight = w0 > 0`` minimises, at step ``k`` of
``steps``, ``L_ERIM + w0 * imitation_final**(k / steps) * L_imit``: ``L_imit`` the stage networks' distance
from the teacher's optimal commands (:func:`rhnc.training.teacher.imitation_loss`) on a batch of the labelled
trajectories. The labels are the teacher's (:func:`rhnc.training.teacher.teacher_labels`, the pre-training's)
and, with ``train.onpolicy_labels = L > 0``, at every on-policy re-collection the optima of ``L`` of the states the
current networks' closed loops visit, warm-started from the networks' own rollouts there (so that a redundant
arm's labels stay on the networks' branch) and added to the set (DAgger: the labels aggregate). The weight
decays: the ERIM objective has the last word. The set has a fixed capacity (the compiled step takes it
whole), its unfilled rows never drawn.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from rhnc.training.teacher import BatchOptimum, batch_optimum, imitation_loss, make_batch_optimizer

__all__ = ["Imitation"]


class Imitation:
    """The labelled trajectories ``(x*_t, u*_t)`` of the imitation term, and the term itself.

    ``rollout(params, scale, x0) -> (xs, us, cost)`` the training rollout (to warm-start the labels of on-policy
    states); ``command`` one stage's command (:func:`rhnc.training.trainer.make_command`); ``labels`` the
    teacher's optima; ``collections`` how many on-policy re-collections the run makes.
    """

    def __init__(self, cfg, problem, rollout, command, params, labels: BatchOptimum | None, collections: int):
        tc = cfg.train
        self.problem, self.tc, self.dtype = problem, tc, tc.dtype
        self.rollout = jax.jit(jax.vmap(rollout, (None, None, 0)))
        cap = (0 if labels is None else len(labels.us)) + tc.onpolicy_labels * collections
        self.X = np.zeros((max(cap, 1), problem.horizon, problem.n), tc.dtype)
        self.Y = np.zeros((max(cap, 1), problem.horizon, problem.m), tc.dtype)
        self.count = 0
        if labels is not None:
            self._add(labels)
        self.loss = imitation_loss(command, problem.u_max, params)
        self._solve = None
        self.f64 = "float64" in (tc.dtype, tc.teacher_dtype)

    def _add(self, best: BatchOptimum) -> None:
        k = min(len(best.us), len(self.X) - self.count)
        self.X[self.count : self.count + k] = best.xs[:k, :-1]
        self.Y[self.count : self.count + k] = best.us[:k]
        self.count += k

    def label(self, pool, params, scale, key) -> None:
        """Add the optima of ``train.onpolicy_labels`` states drawn from ``pool`` (the on-policy states)."""
        L = self.tc.onpolicy_labels
        if L == 0 or self.count >= len(self.X):
            return
        idx = np.asarray(jax.random.choice(key, pool.shape[0], (L,), replace=False))
        x0 = np.asarray(pool)[idx]
        _, us0, _ = self.rollout(params, scale, jnp.asarray(x0, self.dtype))
        dtype = "float64" if self.f64 else "float32"
        if self._solve is None:  # one compilation for the run's labels
            with jax.enable_x64(self.f64):
                self._solve = make_batch_optimizer(self.problem, self.tc.teacher_iterations)
        best = batch_optimum(self.problem, x0, np.asarray(us0), dtype=dtype, solve=self._solve, chunk=L)
        self._add(best)

    def weight(self, step):
        """``w0 * imitation_final**(step / steps)`` (JAX, inside the compiled step)."""
        tc = self.tc
        return tc.imitation_weight * jnp.power(tc.imitation_final, step / max(tc.steps, 1))

    def arrays(self):
        """``(X, Y, count)`` as the compiled step takes them."""
        return jnp.asarray(self.X), jnp.asarray(self.Y), jnp.asarray(self.count)
