"""What a training run draws once from its seed (:func:`draws`): the keys, the validation set, the networks' input
scaling and the reference law's validation cost. Every phase of a run reads the same draws
(:func:`rhnc.training.trainer.train`)."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import numpy as np

from rhnc.config import TrainSection
from rhnc.interfaces import Problem
from rhnc.policy.network import input_map, input_scale

__all__ = ["Draws", "draws"]


class Draws(NamedTuple):
    """What a run draws once from its seed: the keys, the validation set, the input scaling, the reference."""

    key: Any  # the seed's key, from which the teacher's states and the on-policy draws fold their own
    k_init: Any
    k_sample: Any
    k_probe: Any
    x_val: Any
    scale: np.ndarray
    reference: float | None


def draws(problem: Problem, tc: TrainSection) -> Draws:
    """The :class:`Draws` of ``train.seed`` (``train.validation`` states; the scaling from 4096 sampler states;
    the reference law's mean cost on the validation set, ``None`` without a law)."""
    key = jax.random.PRNGKey(tc.seed)
    k_init, k_sample, k_val, k_scale = jax.random.split(key, 4)
    x_val = problem.sample_x0(k_val, tc.validation).astype(tc.dtype)
    scale = input_scale(
        input_map(
            np.asarray(problem.scaling_states(np.asarray(problem.sample_x0(k_scale, 4096), dtype=float))),
            problem.input_angles,
        )
    )
    ref = problem.reference_rollout(np.asarray(x_val, dtype=float))
    reference = None if ref is None else float(np.mean(problem.rollout_cost(*ref)))
    return Draws(key, k_init, k_sample, jax.random.fold_in(key, 7), x_val, scale, reference)
