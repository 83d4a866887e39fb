"""The paper's explicit backward recursion, eqs. (12)-(13), gives the autodiff gradient."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rhnc.config import with_overrides
from rhnc.policy.network import init_params
from rhnc.problems.cartesian import build_problem
from rhnc.training.adjoint import expected_cost_gradient
from rhnc.training.trainer import make_rollout


@pytest.mark.parametrize("energy", ["quadratic", "quadratic_quartic", "logcosh"])
@pytest.mark.parametrize("discretisation", ["exact", "euler"])
def test_recursion_equals_autodiff(planar_cfg, energy, discretisation, rng):
    cfg = with_overrides(
        planar_cfg,
        {
            "cost.energy": energy,
            "dynamics.discretisation": discretisation,
            "dynamics.horizon": 8,
            "policy.hidden": 6,
            "cost.q_vel": 0.3,
        },
    )
    p = build_problem(cfg)
    params = init_params(jax.random.PRNGKey(3), p.horizon, p.n, p.m, 6, "float64")
    params = {k: v * 3.0 for k, v in params.items()}  # away from the linear regime, commands near the bound
    scale = rng.uniform(1.0, 10.0, size=(p.horizon, p.n))
    x0 = np.asarray(p.sample_x0(jax.random.PRNGKey(4), 16), dtype=float)

    rollout = make_rollout(p, "float64")

    def loss(prm):
        return jnp.mean(jax.vmap(rollout, (None, None, 0))(prm, jnp.asarray(scale), jnp.asarray(x0))[2])

    value, auto = jax.value_and_grad(loss)(params)
    cost, explicit = expected_cost_gradient(p, {k: np.asarray(v) for k, v in params.items()}, scale, x0)
    assert cost == pytest.approx(float(value), rel=1e-12)
    flat_a = np.concatenate([np.ravel(auto[k]) for k in sorted(auto)])
    flat_e = np.concatenate([np.ravel(explicit[k]) for k in sorted(explicit)])
    assert np.linalg.norm(flat_e - flat_a) / np.linalg.norm(flat_a) <= 1e-6
    assert np.max(np.abs(flat_e - flat_a)) <= 1e-9 * np.max(np.abs(flat_a)) + 1e-15
