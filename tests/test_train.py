"""Training: optimality against the Riccati optimum, reproducibility, resume, both optimisers."""

import jax
import numpy as np
import pytest

from rhnc.baselines.lq import lq_from_problem
from rhnc.config import with_overrides
from rhnc.problem import build_problem
from rhnc.rollout import finite_horizon_cost
from rhnc.runtime import Controller
from rhnc.train import train


def networks_cost(problem, trained, x0):
    """Finite-horizon cost of every stage network in turn from each ``x0`` (NumPy runtime, float64)."""
    return finite_horizon_cost(problem, Controller.from_trained(trained).policy, x0)


def test_lq_variant_comes_within_2_percent_of_riccati(lq_cfg):
    """Quadratic c(u) and a bound that never binds: the problem is LQ, its optimum a Riccati recursion."""
    cfg = with_overrides(lq_cfg, {"train.steps": 800})
    trained = train(cfg)
    p = build_problem(cfg)
    x0 = np.asarray(p.sample_x0(jax.random.PRNGKey(987), 2000), dtype=float)  # held out: not the training stream
    lq = lq_from_problem(p)
    xs, us = lq.rollout(x0)
    assert np.abs(us).max() < cfg.bounds.u_max  # the bound indeed never binds
    optimal = lq.cost(x0).mean()
    np.testing.assert_allclose(p.rollout_cost(xs, us).mean(), optimal, rtol=1e-10)  # Riccati cost = its rollout's cost
    nn = networks_cost(p, trained, x0).mean()
    assert optimal <= nn <= 1.02 * optimal


def test_reproducible_and_resume_equals_uninterrupted(planar_cfg):
    cfg = with_overrides(planar_cfg, {"train.steps": 60, "train.eval_every": 30, "train.batch": 32,
                                      "train.validation": 64, "policy.hidden": 8})
    a = train(cfg)
    b = train(cfg)
    np.testing.assert_array_equal(a.params["W1"], b.params["W1"])
    saved = []
    train(cfg, checkpoint=saved.append)  # an interrupted run: keep its checkpoint after the first chunk
    assert saved[0].steps_done == 30
    resumed = train(cfg, resume=saved[0])
    np.testing.assert_allclose(resumed.params["W1"], a.params["W1"], rtol=1e-5, atol=1e-7)
    assert resumed.history["step"] == a.history["step"]


@pytest.mark.parametrize("optimizer, lr", [("sgd", 0.05), ("adam", 0.01)])
def test_both_optimisers_decrease_the_cost(planar_cfg, optimizer, lr):
    cfg = with_overrides(planar_cfg, {"train.steps": 200, "train.eval_every": 50, "train.optimizer": optimizer,
                                      "train.learning_rate": lr, "train.validation": 256, "train.batch": 64})
    trained = train(cfg)
    p = build_problem(cfg)
    x0 = np.asarray(p.sample_x0(jax.random.PRNGKey(5), 1000), dtype=float)
    zero = finite_horizon_cost(p, lambda t, x: np.zeros((len(x), p.m)), x0).mean()
    nn = networks_cost(p, trained, x0).mean()
    v = trained.history["val_cost"]
    assert np.isfinite(v).all() and v[-1] <= v[0]
    assert nn < 0.6 * zero  # much better than doing nothing
    clipped_riccati = p.rollout_cost(*p.reference_rollout(x0)).mean()
    assert nn < 1.10 * clipped_riccati  # and near the clipped Riccati law after only 200 small steps
