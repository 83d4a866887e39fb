"""The on-policy bank's closed loops in JAX (rhnc.training.onpolicy): their cost is the benchmark's metric of the
NumPy loop, differentiable through the whole loop (the closed-loop objective, train.closed_loop_weight)."""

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
from rhnc.training.onpolicy import OnPolicySampler, first_stage, target_bank
from rhnc.training.residual import residual_jax
from rhnc.training.trainer import make_command, train

CONFIGS = __import__("pathlib").Path(__file__).resolve().parents[1] / "configs"
RESIDUAL = {"policy.hidden": [16], "policy.residual": "dls"}


def _networks(problem, seed: int, out_scale: float):
    """Random stacked stage networks in float64 (output layer shrunk by ``out_scale``: a residual that moves the law
    but keeps the loop sane) and their input scale."""
    x = np.asarray(problem.sample_x0(jax.random.PRNGKey(seed), 256), float)
    scale = input_scale(input_map(np.asarray(problem.scaling_states(x)), problem.input_angles))
    params = init_params(jax.random.PRNGKey(seed), problem.horizon, scale.shape[-1], problem.m, (16,), "float64")
    last = max(k for k in params if k.startswith("W"))
    return {**params, last: out_scale * params[last]}, scale


def _stage_costs_at(problem, bank, command, stage0, scale0, xs):
    """Each command's stage cost ``(motions, K - 1)`` recomputed from the visited states ``xs`` ``(motions, K, n)``
    held fixed: the command of ``stage0`` at each, one model step, scored on the bank's true target."""
    us = jax.vmap(jax.vmap(lambda x: command(stage0, scale0, x)))(xs[:, :-1])
    q1, qd1, _, _ = problem.split(problem.step(xs[:, :-1], us))
    e1 = bank.truth[:, 1:] - jax.vmap(jax.vmap(problem.arm.position))(q1)
    return problem.stage_cost(problem.state(q1, qd1, e1, bank.truth_vels[:, 1:]), us)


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


def test_closed_loop_cost_gradient_matches_finite_differences():
    """The gradient the closed-loop objective follows: d/dW of the bank's summed cost along a random direction of
    the stage-0 output layer, against a central difference (float64, planar arm, 1.5 s motions)."""
    cfg = with_overrides(load_config(CONFIGS / "planar_joint.toml"), RESIDUAL)
    problem = build_joint_problem(cfg)
    with jax.enable_x64(True):
        params, scale = _networks(problem, 4, 0.3)
        command = make_command(problem, "float64", residual_jax(residual_output(cfg, problem)))
        sampler = OnPolicySampler(cfg, problem, command, motions=2, duration=1.5, seed=2, dtype="float64")
        stage0, scale0 = first_stage(params, jnp.asarray(scale))
        last = max(k for k in stage0 if k.startswith("W"))
        d = jax.random.normal(jax.random.PRNGKey(9), stage0[last].shape, jnp.float64)

        def f(t):
            return jnp.sum(sampler.costs({**stage0, last: stage0[last] + t * d}, scale0))

        g = float(jax.grad(f)(0.0))
        h = 1e-5
        fd = float((f(h) - f(-h)) / (2 * h))
    assert abs(g) > 1e-3 and g == pytest.approx(fd, rel=1e-4)


def test_the_closed_loop_objective_lowers_the_banks_closed_loop_cost():
    """Training plain networks with a closed-loop term lowers the on-policy bank's closed-loop cost further than
    the same steps without it (planar arm, 60 steps)."""
    over = {
        "policy.hidden": [16],
        "train.steps": 60,
        "train.eval_every": 60,
        "train.batch": 64,
        "train.validation": 64,
        "train.onpolicy_fraction": 0.3,
        "train.onpolicy_every": 30,
    }
    base = with_overrides(load_config(CONFIGS / "planar_joint.toml"), over)
    problem = build_joint_problem(base)
    sampler = OnPolicySampler(base, problem, make_command(problem), seed=base.train.seed)
    scores = {}
    for w in (0.0, 1.0):
        trained = train(with_overrides(base, {"train.closed_loop_weight": w}), problem=problem)
        params = {k: jnp.asarray(v) for k, v in trained.params.items()}
        scores[w] = float(jnp.sum(sampler.closed_loop_costs(params, jnp.asarray(trained.scale, jnp.float32))))
    assert scores[1.0] < 0.9 * scores[0.0], scores


def test_truncated_closed_loop_gradient():
    """``truncate``: the values stay, a window as long as the loop is the whole gradient, and a window of one step
    is the gradient of each command's own stage cost with the states it acted in held fixed (a reference computed
    here from the visited states; float64, planar arm, 1 s motions)."""
    cfg = with_overrides(load_config(CONFIGS / "planar_joint.toml"), RESIDUAL)
    problem = build_joint_problem(cfg)
    with jax.enable_x64(True):
        params, scale = _networks(problem, 5, 0.3)
        command = make_command(problem, "float64", residual_jax(residual_output(cfg, problem)))

        def sampler(truncate):
            return OnPolicySampler(
                cfg, problem, command, motions=2, duration=1.0, seed=3, dtype="float64", truncate=truncate
            )

        full, whole, one = sampler(0), sampler(10_000), sampler(1)
        stage0, scale0 = first_stage(params, jnp.asarray(scale))
        np.testing.assert_array_equal(np.asarray(one.costs(stage0, scale0)), np.asarray(full.costs(stage0, scale0)))
        xs = full.collect(params, jnp.asarray(scale)).reshape(full.goals.shape[:2] + (problem.n,))

        def own_stage_costs(p):
            return jnp.sum(_stage_costs_at(problem, full, command, p, scale0, xs))

        def grad(s):
            return jax.grad(lambda p: jnp.sum(s.costs(p, scale0)))(stage0)

        g_full, g_whole, g_one, g_ref = grad(full), grad(whole), grad(one), jax.grad(own_stage_costs)(stage0)
    for k in stage0:
        np.testing.assert_allclose(g_whole[k], g_full[k], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(g_one[k], g_ref[k], rtol=1e-9, atol=1e-9)
    assert any(not np.allclose(g_one[k], g_full[k], rtol=1e-3) for k in stage0)  # the cut changes the gradient


def test_window_costs_partition_each_motions_cost():
    """``window_costs``: the windows of a motion add up to its cost, a window of one command is that command's stage
    cost (recomputed here from the visited states), the last window holds the rest, and 0 is the whole motion
    (float64, planar arm, 1 s motions: 50 commands, windows of 12 -> 5, the last of 2)."""
    cfg = with_overrides(load_config(CONFIGS / "planar_joint.toml"), RESIDUAL)
    problem = build_joint_problem(cfg)
    with jax.enable_x64(True):
        params, scale = _networks(problem, 6, 0.3)
        command = make_command(problem, "float64", residual_jax(residual_output(cfg, problem)))
        bank = OnPolicySampler(cfg, problem, command, motions=2, duration=1.0, seed=4, dtype="float64")
        stage0, scale0 = first_stage(params, jnp.asarray(scale))
        whole = np.asarray(bank.closed_loop_costs(params, jnp.asarray(scale)))
        tens, ones = (np.asarray(bank.window_costs(stage0, scale0, w)) for w in (12, 1))
        xs = bank.collect(params, jnp.asarray(scale)).reshape(bank.goals.shape[:2] + (problem.n,))
        own = np.asarray(_stage_costs_at(problem, bank, command, stage0, scale0, xs))
        zero = np.asarray(bank.window_costs(stage0, scale0, 0))
    assert tens.shape == (2, 5) and ones.shape == own.shape == (2, 50)
    np.testing.assert_allclose(ones, own, rtol=1e-12)
    np.testing.assert_allclose(tens.sum(axis=1), whole, rtol=1e-12)
    np.testing.assert_allclose(tens[:, -1], own[:, 48:].sum(axis=1), rtol=1e-12)
    np.testing.assert_allclose(zero[:, 0], whole, rtol=1e-12)
    assert np.ptp(tens[0]) > 0.1 * tens[0].mean()  # the windows differ: the reach, then tracking
