"""Closed-loop model selection: training returns the checkpoint whose closed loop costs least on held-out motions.

The validation cost a run records is the mean finite-horizon cost on sampled states; on a joint task it can
disagree with what the benchmarks measure, the stage cost summed along a closed loop (issue 19: a Panda run whose
validation cost fell while its closed loop rose to four times the law's). With ``train.select = "closed_loop"``,
:func:`rhnc.training.trainer.train` scores candidates by that closed-loop cost itself and returns the best:

- the bank: ``train.select_motions`` target motions (jumps, Lissajous, random acceleration, 6 s, measured with the
  estimator's noise) of seeds apart from the on-policy bank's (:data:`HELD_OUT` added to the seed) and from the
  benchmarks' small seeds;
- the score: the stage-0 law's closed loops on the training model in JAX
  (:meth:`rhnc.training.onpolicy.OnPolicySampler.closed_loop_costs`), summed over the bank, the stage cost on the
  true target states as :func:`rhnc.analysis.bench.metrics.joint_closed_loop_cost` sums it;
- the candidates: for a residual policy the law itself (the output layer at zero), the networks when the
  ERIM steps start (after the teacher's pre-training, if any), every ``train.select_every`` steps and the last.

So a residual policy trained this way is never worse than its law on the bank, and a fine-tune that drifts
returns its best point instead of its end. The scores are kept in the training history, every phase's after the
one before, and in the controller file (``select_step``: -1 the law; ``select_cost``; ``select_kept``: 1 where the
candidate became the best so far in its phase).
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from rhnc.config import TaskConfig
from rhnc.policy.record import SELECTION_KEYS, Trained
from rhnc.training.onpolicy import OnPolicySampler
from rhnc.training.residual import zero_last_layer

__all__ = ["HELD_OUT", "LAW_STEP", "Selection", "selection_bank"]

HELD_OUT = 100_003  # added to train.seed for the selection bank: apart from the on-policy bank's seeds
LAW_STEP = -1  # the step recorded for the law itself (a residual's output layer at zero)
DURATION = 6.0  # [s] per motion


def selection_bank(cfg: TaskConfig, problem, command) -> OnPolicySampler:
    """The held-out bank of ``train.select_motions`` motions (module docstring) that :class:`Selection` scores on:
    ``problem`` the joint problem, ``command(stage_params, stage_scale, x) -> u`` as the training rollout applies it
    (``train.seed``, ``train.dtype`` set the bank's seeds and type)."""
    tc = cfg.train
    return OnPolicySampler(
        cfg, problem, command, motions=tc.select_motions, duration=DURATION, seed=tc.seed + HELD_OUT, dtype=tc.dtype
    )


class Selection:
    """The held-out bank, the candidates' scores and the best candidate so far.

    Parameters
    ----------
    cfg
        The task (``train.select_every``; ``policy.residual``: a residual's law is the first candidate).
    step, params, scale
        The networks (stacked) when the ERIM steps start, and their step: the first candidates, scored at once
        (for a residual policy the law first).
    bank
        The held-out bank (:func:`selection_bank`; a run's phases of one structure share it).
    """

    def __init__(self, cfg: TaskConfig, step: int, params, scale, bank: OnPolicySampler):
        tc = cfg.train
        self.every, self.residual = tc.select_every, cfg.policy.residual != "none"
        self.bank = bank
        self.best: dict | None = None
        self.best_cost, self.last_step = float("inf"), step
        self.record: dict[str, list] = {k: [] for k in SELECTION_KEYS}
        if self.residual:
            self._consider(LAW_STEP, zero_last_layer(params), scale)
        self._consider(step, params, scale)

    def score(self, params, scale) -> float:
        """The summed closed-loop cost of stacked ``params`` on the bank."""
        return float(np.sum(np.asarray(self.bank.closed_loop_costs(params, scale), dtype=float)))

    def offer(self, step: int, params, scale, final: bool = False) -> None:
        """Score the networks at ``step`` if they are a candidate (every ``select_every`` steps, and the
        ``final`` ones) and keep them if they beat the best."""
        if final or step - self.last_step >= self.every:
            self._consider(step, params, scale)

    def _consider(self, step: int, params, scale) -> None:
        cost = self.score(params, scale)
        if not np.isfinite(cost):
            cost = float("inf")  # a diverged closed loop is never kept
        kept = cost < self.best_cost
        if kept:
            self.best_cost, self.best = cost, jax.tree_util.tree_map(np.asarray, params)
        self.last_step = max(step, 0)
        for name, v in zip(self.record, (step, cost, int(kept))):
            self.record[name].append(v)

    def chosen(self, trained: Trained) -> Trained:
        """``trained`` (the run's end) with the best candidate's networks and the scores added to its history
        (after an earlier phase's).

        The optimiser state, steps and validation history stay the run's end (a resumed run continues the run;
        its selection starts anew)."""
        history = {**trained.history, **{k: [*trained.history.get(k, []), *v] for k, v in self.record.items()}}
        if self.best is None:  # no finite closed loop: nothing to choose
            return dataclasses.replace(trained, history=history)
        return dataclasses.replace(trained, params={k: np.asarray(v) for k, v in self.best.items()}, history=history)
