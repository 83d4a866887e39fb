"""Closed-loop model selection (rhnc.training.select): the JAX closed-loop score is the benchmark's metric of the
NumPy loop, and training returns the best-scoring candidate."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rhnc.analysis.bench.metrics import joint_closed_loop_cost
from rhnc.config import load_config, with_overrides
from rhnc.online.loop import simulate
from rhnc.policy.network import init_params, input_map, input_scale
from rhnc.policy.residual import residual_output
from rhnc.policy.runtime import Controller
from rhnc.problems.joint import build_joint_problem
from rhnc.training.onpolicy import OnPolicySampler, target_bank
from rhnc.training.residual import residual_jax
from rhnc.training.select import HELD_OUT, LAW_STEP
from rhnc.training.trainer import make_command, train

CONFIGS = __import__("pathlib").Path(__file__).resolve().parents[1] / "configs"
RESIDUAL = {"policy.hidden": [16], "policy.residual": "dls"}


def _networks(problem, seed: int, out_scale: float):
    """Random stacked stage networks (output layer shrunk by ``out_scale``: a residual that moves the law but
    keeps the loop sane) and their input scale."""
    x = np.asarray(problem.sample_x0(jax.random.PRNGKey(seed), 256), float)
    scale = input_scale(input_map(np.asarray(problem.scaling_states(x)), problem.input_angles))
    params = init_params(jax.random.PRNGKey(seed), problem.horizon, scale.shape[-1], problem.m, (16,), "float64")
    last = max(k for k in params if k.startswith("W"))
    return {**params, last: out_scale * params[last]}, scale


# (task, relative tolerance): the planar arm never meets the real loop's joint-limit guard, so the two loops are the
# same to rounding; the iCub's guard (its shoulder cable constraints, which the DLS law's box clip does not see)
# acts a few times a second from the start, and the JAX loop does not model it (measured: 0.1-2.3% apart)
TOLERANCES = [("planar_joint", 1e-8), ("icub_joint", 0.03)]


@pytest.mark.parametrize("name, rtol", TOLERANCES, ids=[t[0] for t in TOLERANCES])
def test_jax_closed_loop_cost_is_the_numpy_loops(name, rtol):
    """The score of each motion equals rhnc.online.loop.simulate of the same controller (kinematic plant, the same
    Kalman filter fed noise-free measurements) scored by joint_closed_loop_cost, in float64."""
    cfg = with_overrides(load_config(CONFIGS / f"{name}.toml"), RESIDUAL)
    problem = build_joint_problem(cfg)
    with jax.enable_x64(True):
        params, scale = _networks(problem, 3, 0.3)
        command = make_command(problem, "float64", residual_jax(residual_output(cfg, problem)))
        sampler = OnPolicySampler(cfg, problem, command, motions=3, duration=2.0, seed=5, dtype="float64", noise=0.0)
        jax_costs = np.asarray(sampler.closed_loop_costs(params, jnp.asarray(scale)))
    ctrl = Controller(cfg, {k: np.asarray(v) for k, v in params.items()}, scale, problem.u_max)
    truth = target_bank(cfg, problem.arm, 3, 2.0, seed=5, noise=0.0).truth
    np_costs, guards = [], 0
    for target in truth:
        run = simulate(ctrl, problem.arm, cfg, target, measurement_noise=0.0, seed=0)
        np_costs.append(joint_closed_loop_cost(problem, run.q, run.qd, run.target, run.u[:-1], cfg.dynamics.dt))
        guards += run.guard_activations or 0
    assert (guards == 0) == (rtol < 1e-6)  # exact where the guard never acts
    np.testing.assert_allclose(jax_costs, np_costs, rtol=rtol)
    assert np.ptp(np_costs) > 0.05 * np.mean(np_costs)  # three different motions


@pytest.mark.parametrize("residual", ["dls", "none"])
def test_selection_returns_the_best_recorded_candidate(residual):
    """Short runs with selection: the candidates are recorded, the returned networks score the minimum of the
    recorded scores on the held-out bank. A residual's first candidate is its law, equal to the untrained start
    (without pre-training) and never beaten by the returned networks; plain networks improve from their random
    start, so a later candidate is returned."""
    cfg = with_overrides(
        load_config(CONFIGS / "planar_joint.toml"),
        {
            **RESIDUAL,
            "policy.residual": residual,
            "train.steps": 60,
            "train.eval_every": 20,
            "train.batch": 64,
            "train.validation": 64,
            "train.learning_rate": 0.01,  # large: the candidates differ
            "train.select": "closed_loop",
            "train.select_every": 20,
            "train.select_motions": 3,
        },
    )
    problem = build_joint_problem(cfg)
    trained = train(cfg, problem=problem)
    h = trained.history
    out = None if residual == "none" else residual_jax(residual_output(cfg, problem))
    sampler = OnPolicySampler(
        cfg, problem, make_command(problem, "float32", out), motions=3, duration=6.0, seed=HELD_OUT
    )
    params = {k: jnp.asarray(v) for k, v in trained.params.items()}
    score = float(np.sum(np.asarray(sampler.closed_loop_costs(params, jnp.asarray(trained.scale, jnp.float32)))))
    assert score == pytest.approx(min(h["select_cost"]), rel=1e-6)
    best = int(np.argmin(h["select_cost"]))
    assert h["select_kept"][best] == 1 and sum(h["select_kept"]) >= 1
    if residual == "dls":
        assert h["select_step"] == [LAW_STEP, 0, 20, 40, 60]
        assert h["select_cost"][0] == pytest.approx(h["select_cost"][1], rel=1e-6)  # the untrained residual: the law
        assert score <= h["select_cost"][0]  # never worse than the law on the bank
    else:
        assert h["select_step"] == [0, 20, 40, 60]
        assert h["select_step"][best] > 0 and score < h["select_cost"][0]
    assert len(set(h["select_cost"][-4:])) == 4  # the candidates do differ


def test_default_returns_the_last_networks_and_records_no_selection():
    cfg = with_overrides(
        load_config(CONFIGS / "planar_joint.toml"),
        {**RESIDUAL, "train.steps": 20, "train.eval_every": 20, "train.batch": 32, "train.validation": 32},
    )
    trained = train(cfg)
    assert cfg.train.select == "last" and "select_cost" not in trained.history


def test_selection_is_for_joint_tasks():
    with pytest.raises(Exception, match="train.select"):
        with_overrides(load_config(CONFIGS / "planar_track.toml"), {"train.select": "closed_loop"})
