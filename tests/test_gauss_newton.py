"""The Gauss-Newton optimiser: exact on a linear least-squares problem, residuals that sum to the ERIM cost."""

import jax
import jax.numpy as jnp
import numpy as np

from conftest import ROOT
from rhnc.config import load_config
from rhnc.policy.network import init_params
from rhnc.problems.cartesian import build_problem
from rhnc.training.gauss_newton import GaussNewton
from rhnc.training.optimizers import batch_residuals
from rhnc.training.trainer import make_rollout


def test_one_step_solves_a_linear_least_squares_problem(rng):
    M, b = rng.normal(size=(40, 12)), rng.normal(size=40)
    scale = np.logspace(0, 3, 12)  # badly scaled columns: the diagonal preconditioner's case
    M = M * scale

    def residuals(p, x):
        return jnp.asarray(M) @ p["w"] - jnp.asarray(b) * x[0]

    gn = GaussNewton(residuals, cg_iterations=200, damping=1e-12)
    params = {"w": jnp.zeros(12)}
    new, state, value = gn.update(params, gn.init(params), jnp.ones(1), jax.random.PRNGKey(0))
    w_ls = np.linalg.lstsq(M, b, rcond=None)[0]
    np.testing.assert_allclose(new["w"], w_ls, rtol=1e-6)
    np.testing.assert_allclose(value, b @ b)
    assert float(state["mu"]) <= 1e-12  # accepted with rho ~ 1: the damping falls (to its floor)


def test_rejected_step_keeps_the_parameters():
    def residuals(p, x):  # Gauss-Newton overshoots on r = w^3 - 1 from w = 0.1 (the linear model is poor)
        return p["w"] ** 3 - x

    gn = GaussNewton(residuals, cg_iterations=5, damping=1e-12)
    params = {"w": jnp.full(1, 0.1)}
    new, state, _ = gn.update(params, gn.init(params), jnp.ones(1), jax.random.PRNGKey(0))
    np.testing.assert_array_equal(new["w"], params["w"])
    assert float(state["mu"]) == 4e-12


def test_batch_residuals_sum_to_the_mean_cost():
    cfg = load_config(ROOT / "configs/planar_minjerk.toml")
    problem = build_problem(cfg)
    params = init_params(jax.random.PRNGKey(1), problem.horizon, problem.n, problem.m, 8, "float64")
    scale = jnp.ones((problem.horizon, problem.n))
    x0 = problem.sample_x0(jax.random.PRNGKey(2), 16)
    rollout = make_rollout(problem, "float64")
    r = batch_residuals(problem, rollout, scale, lambda x: x)(params, x0)  # one device: no split
    cost = jax.vmap(rollout, (None, None, 0))(params, scale, x0)[2]
    np.testing.assert_allclose(jnp.sum(r**2), jnp.mean(cost), rtol=1e-12)
