"""Suboptimality of the networks on held-out states: ``J_nn / J_opt - 1`` against the exact optimum.

``J_nn`` is the finite-horizon cost of the ``T`` stage networks applied in turn, ``J_opt`` the optimum of
the same problem at the same state: exact for the (convex) Cartesian problem
(:func:`rhnc.baselines.nmpc.cartesian.optimum`), the best of three starts for the joint one
(:func:`rhnc.baselines.nmpc.joint.joint_optimum`: zero commands, the reference law's rollout and the
networks' own rollout, so ``J_opt <= J_nn``).

Only the first network acts on line (the receding horizon), and ``J_nn`` also carries the later stages, which
the closed loop never runs. :func:`applied_command_excess` separates them: the cost of the network's first
command followed by the optimal remaining ``T - 1`` stages, against ``J_opt``.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Callable

import jax
import numpy as np

from rhnc.analysis.bench.metrics import by_decile, suboptimality_summary
from rhnc.baselines.nmpc.cartesian import optimum
from rhnc.baselines.nmpc.joint import joint_optimum
from rhnc.interfaces import Problem
from rhnc.problems.rollout import finite_horizon_cost, rollout

__all__ = [
    "J_FLOOR",
    "SURVEY_FLOOR",
    "Log",
    "held_out_states",
    "suboptimality",
    "joint_suboptimality",
    "applied_command_excess",
]

Log = Callable[[str], None]

# Relative excesses are taken over max(J_opt, this): a state at rest on the target of a non-redundant arm has
# J_opt = 0 exactly, where any ratio is meaningless.
J_FLOOR = 1e-12
# The joint survey's correctness is relative above a cost of 1, absolute below (a tracking error of about 6 um
# over the horizon at the shipped weights costs 1e-6): a relative test would fail exact solves of J_opt = 0.
SURVEY_FLOOR = 1.0


def held_out_states(problem: Problem, count: int, seed: int) -> np.ndarray:
    """``(count, n)`` initial states from the training law, on a key training never uses."""
    key = jax.random.fold_in(jax.random.PRNGKey(seed), 0x0B5E7)  # training splits PRNGKey(seed); this folds in
    return np.asarray(problem.sample_x0(key, count), dtype=float)


def suboptimality(controller, problem, x0: np.ndarray) -> dict:
    """Per-sample ``J_nn / J_opt - 1`` on ``x0`` ``(N, n)`` of a Cartesian problem: its distribution and
    ``E[J_nn] / E[J_opt] - 1``."""
    opt = optimum(problem, x0)
    return suboptimality_summary(finite_horizon_cost(problem, controller.policy, x0), opt.cost, opt.success)


def joint_suboptimality(controller, problem, x0: np.ndarray, *, log: Log = print) -> dict:
    """``J_nn / J_opt - 1`` on ``x0`` ``(N, n)`` of a joint problem against the multi-start per-sample optimum;
    with the ratio per decile of ``J_opt`` (states whose optimum is near zero give large ratios of small costs)
    and, under ``"applied"``, the excess of the first command alone (:func:`applied_command_excess`)."""
    xs, us = rollout(problem.step, controller.policy, x0, problem.horizon)
    j_nn = problem.rollout_cost(xs=xs, us=us)
    tic = time.perf_counter()
    opt = joint_optimum(problem, x0, {"reference": problem.reference_rollout(x0)[1], "network": us})
    log(f"  per-sample optimum of {len(x0)} states, 3 starts each: {time.perf_counter() - tic:.0f} s")
    starts = ("zero", "reference", "network")
    tic = time.perf_counter()
    applied = applied_command_excess(problem, xs, us, opt.cost)
    log(f"  optimal tails after the first command, {len(x0)} states: {time.perf_counter() - tic:.0f} s")
    return {
        **suboptimality_summary(j_nn, opt.cost, opt.success, J_FLOOR),
        "by_j_opt_decile": by_decile(opt.cost, j_nn),
        "best_start": {k: int(np.sum(opt.best_start == i)) for i, k in enumerate(starts)},
        "j_opt": opt.cost.tolist(),
        "j_nn": j_nn.tolist(),
        "applied": applied,
    }


def applied_command_excess(problem, xs: np.ndarray, us: np.ndarray, j_opt: np.ndarray) -> dict:
    """The excess of the command a receding-horizon controller applies, on the rollouts ``xs`` ``(N, T+1, n)``,
    ``us`` ``(N, T, m)`` of its stage networks from ``xs[:, 0]``, whose optima are ``j_opt`` ``(N,)``.

    ``J_first = c(x_0, u_0) + J*_{T-1}(x_1)``: the networks' first command, then the optimum of the problem
    shortened by one stage from the state it leads to (IPOPT's multi-start :func:`joint_optimum` from zero, the
    reference law's rollout and the networks' own tail, so ``J_first <= J_nn``). ``J_first >= J*(x_0)``: where the tail solve beat the whole problem's
    (a local optimum there), ``J_opt`` is taken as ``J_first`` (counted in ``improved_optima``). Returns the
    distribution of ``J_first / J_opt - 1`` (as :func:`suboptimality_summary`), the decile nearest the target
    and the share of ``J_nn``'s excess the later stages carry.
    """
    tail = dataclasses.replace(problem, horizon=problem.horizon - 1)
    x1, j_nn = xs[:, 1], problem.rollout_cost(xs, us)
    j_tail_nn = tail.rollout_cost(xs[:, 1:], us[:, 1:])
    j_tail = joint_optimum(tail, x1, {"reference": tail.reference_rollout(x1)[1], "network": us[:, 1:]}).cost
    j_first = j_nn - j_tail_nn + np.minimum(j_tail, j_tail_nn)
    best = np.minimum(j_opt, j_first)
    near = best <= np.quantile(best, 0.1)
    excess = np.sum(j_nn - best)
    return {
        **suboptimality_summary(j_first, best, np.ones(len(best), bool), J_FLOOR),
        "decile_near": float(np.median(j_first[near] / np.maximum(best[near], J_FLOOR) - 1.0)),
        "later_stages_share": float(np.sum(j_nn - j_first) / excess) if excess > 0 else 0.0,
        "improved_optima": int(np.sum(j_first < j_opt)),
    }
