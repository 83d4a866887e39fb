"""Training: optimality against the Riccati optimum, reproducibility, resume, both optimisers."""

import jax
import numpy as np
import pytest

from conftest import PLANAR, ROOT
from rhnc.baselines.lq import lq_from_problem
from rhnc.config import load_config, with_overrides
from rhnc.errors import InputError
from rhnc.policy.record import Trained
from rhnc.policy.runtime import Controller
from rhnc.problems.cartesian import build_problem
from rhnc.problems.factory import problem_for
from rhnc.problems.rollout import finite_horizon_cost
from rhnc.training.trainer import check_resume, problem_reads, train


def networks_cost(problem, trained, x0):
    """Finite-horizon cost of every stage network in turn from each ``x0`` (NumPy runtime, float64)."""
    return finite_horizon_cost(problem, Controller.from_trained(trained).policy, x0)


@pytest.mark.slow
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


@pytest.mark.slow
def test_reproducible_and_resume_equals_uninterrupted(planar_cfg):
    cfg = with_overrides(
        planar_cfg,
        {"train.steps": 60, "train.eval_every": 30, "train.batch": 32, "train.validation": 64, "policy.hidden": 8},
    )
    a = train(cfg)
    b = train(cfg)
    for k in a.params:
        np.testing.assert_array_equal(a.params[k], b.params[k])
    np.testing.assert_array_equal(a.scale, b.scale)
    assert a.history["train_cost"] == b.history["train_cost"] and a.history["val_cost"] == b.history["val_cost"]
    other = train(with_overrides(cfg, {"train.seed": 1}))
    assert not np.allclose(other.params["W1"], a.params["W1"])  # the seed matters
    saved = []
    train(cfg, checkpoint=saved.append)  # an interrupted run: keep its checkpoint after the first chunk
    assert saved[0].steps_done == 30
    resumed = train(cfg, resume=saved[0])
    for k in a.params:
        np.testing.assert_allclose(resumed.params[k], a.params[k], rtol=1e-5, atol=1e-7)
    assert resumed.history["step"] == a.history["step"]


@pytest.mark.parametrize("optimizer, lr", [("sgd", 0.05), ("adam", 0.01)])
def test_both_optimisers_decrease_the_cost(planar_cfg, optimizer, lr):
    cfg = with_overrides(
        planar_cfg,
        {
            "train.steps": 200,
            "train.eval_every": 50,
            "train.optimizer": optimizer,
            "train.learning_rate": lr,
            "train.validation": 256,
            "train.batch": 64,
        },
    )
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


def _checkpoint(cfg):
    """A resumable checkpoint of ``cfg`` (100 steps done, optimiser state): what check_resume looks at."""
    return Trained(
        config=cfg,
        params={},
        scale=np.ones(1),
        u_max=np.ones(2),
        steps_done=100,
        history={"step": [100], "train_cost": [1.0], "val_cost": [1.0], "time_s": [1.0]},
        opt_state=[np.zeros(1)],
    )


def test_resume_refuses_what_cannot_continue(planar_cfg):
    """Checkpoint compatibility is checked by the library: optimiser state, task, seed, optimiser, record."""
    from dataclasses import replace

    good = _checkpoint(planar_cfg)
    check_resume(
        good, with_overrides(planar_cfg, {"train.steps": 500, "plant.servo_tau": 0.05})
    )  # run settings may change
    cases = {
        "holds no optimiser state": (replace(good, opt_state=[]), planar_cfg),
        "different task": (good, with_overrides(planar_cfg, {"cost.r": 0.5})),
        "another seed or optimiser": (good, with_overrides(planar_cfg, {"train.seed": 3})),
        "training record is incomplete": (replace(good, steps_done=200), planar_cfg),
    }
    for message, (checkpoint, cfg) in cases.items():
        with pytest.raises(InputError, match=message):
            check_resume(checkpoint, cfg)


def test_resume_refuses_a_joint_checkpoint_trained_for_another_servo_lag():
    """The joint-space problem reads plant.servo_tau and plant.joint_speed_max (run sections): a checkpoint is
    refused when they differ, while the run fields no problem reads may change."""
    cfg = load_config(ROOT / "configs/planar_joint.toml")
    assert set(problem_reads(cfg)) == {"plant.servo_tau", "plant.joint_speed_max"}
    assert problem_for(with_overrides(cfg, {"plant.servo_tau": 0.05})).tau == 0.05  # indeed what it trains for
    good = _checkpoint(cfg)
    check_resume(
        good, with_overrides(cfg, {"train.steps": 500, "plant.delay_steps": 2, "estimator.kind": "alpha_beta"})
    )
    with pytest.raises(InputError, match=r"different task: plant\.servo_tau = 0\.02, not 0\.05"):
        train(with_overrides(cfg, {"plant.servo_tau": 0.05}), resume=good)  # the resume path itself
    with pytest.raises(InputError, match=r"different task: plant\.servo_tau = 0\.02, not 0\.0\b"):
        check_resume(good, with_overrides(cfg, {"plant.servo_tau": 0.0}))  # no lag: another state layout, too
    with pytest.raises(InputError, match=r"different task: plant\.joint_speed_max = 2\.0, not 1\.5"):
        check_resume(good, with_overrides(cfg, {"plant.joint_speed_max": 1.5}))
    # a Cartesian problem reads no run field: its servo lag is only the plant's
    assert problem_reads(load_config(PLANAR)) == []


def test_log_loss_weighs_the_small_cost_states():
    """``train.loss = "log"`` minimises E[log(J + eps)]: every sample counts by its own scale, so after the same
    budget the networks are relatively better on the states of small cost (near the target, where closed-loop
    tracking lives), which the mean cost E[J] hardly sees; and the recorded costs stay the mean cost."""
    from rhnc.config import load_config
    from rhnc.problems.joint import REFERENCE_GAIN, build_joint_problem

    base = with_overrides(
        load_config("configs/planar_joint.toml"),
        {
            "dynamics.horizon": 10,
            "policy.hidden": 16,
            "train.steps": 600,
            "train.batch": 128,
            "train.eval_every": 600,
            "train.validation": 256,
            "train.learning_rate": 0.01,
        },
    )
    problem = build_joint_problem(base)
    x0 = np.asarray(problem.sample_x0(jax.random.PRNGKey(5), 1000), float)
    j_ref = problem.rollout_cost(*problem.rollout_law(lambda x: problem.pinv_command(x, REFERENCE_GAIN), x0))
    small = j_ref < np.quantile(j_ref, 0.3)
    ratio = {}
    for loss in ("mean", "log"):
        trained = train(with_overrides(base, {"train.loss": loss}))
        j_nn = networks_cost(problem, trained, x0)
        ratio[loss] = np.median(j_nn[small] / j_ref[small])
        # the history records the mean cost whatever the objective (a log would be some 50 times smaller)
        h = trained.history
        assert 0.5 < h["train_cost"][-1] / h["val_cost"][-1] < 2.0
    assert ratio["log"] < 0.8 * ratio["mean"]
