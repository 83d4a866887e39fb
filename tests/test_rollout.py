"""The one rollout: NumPy and ``lax.scan`` twins against the closed form of a linear closed loop and each other."""

import jax
import jax.numpy as jnp
import numpy as np

from rhnc.policy.network import mlp
from rhnc.problems.cartesian import build_problem
from rhnc.problems.rollout import finite_horizon_cost, rollout, scan_rollout


def test_linear_closed_loop_matches_matrix_powers(rng):
    A, B, K = rng.normal(size=(3, 3)) * 0.5, rng.normal(size=(3, 2)), rng.normal(size=(2, 3)) * 0.1
    x0 = rng.normal(size=(5, 3))
    xs, us = rollout(lambda x, u: x @ A.T + u @ B.T, lambda t, x: -(t + 1) * x @ K.T, x0, 4)
    assert xs.shape == (5, 5, 3) and us.shape == (5, 4, 2)
    np.testing.assert_array_equal(xs[:, 0], x0)  # x_0 comes first
    x = x0.T
    for t in range(4):
        M = A - (t + 1) * B @ K
        np.testing.assert_allclose(us[:, t], (-(t + 1) * K @ x).T, rtol=1e-12)
        x = M @ x
        np.testing.assert_allclose(xs[:, t + 1], x.T, rtol=1e-12, atol=1e-14)


def test_scan_twin_equals_the_numpy_rollout(planar_cfg, rng):
    problem = build_problem(planar_cfg)
    T, n, m, nu = problem.horizon, problem.n, problem.m, 6
    params = {
        "W1": rng.normal(size=(T, nu, n)),
        "b1": rng.normal(size=(T, nu)),
        "W2": rng.normal(size=(T, m, nu)),
        "b2": rng.normal(size=(T, m)),
    }
    scale = rng.uniform(0.5, 2.0, (T, n))
    x0 = rng.normal(size=(7, n)) * 0.1
    U = problem.u_max

    def stage(t, x):
        return mlp(params["W1"][t], params["b1"][t], params["W2"][t], params["b2"][t], scale[t], x, U)

    xs, us = rollout(problem.step, stage, x0, T)
    jp = jax.tree_util.tree_map(jnp.asarray, (params, scale))

    def one(x):  # one state at a time, vmapped, as training runs it
        return scan_rollout(
            problem.step, lambda p, x: mlp(p[0]["W1"], p[0]["b1"], p[0]["W2"], p[0]["b2"], p[1], x, U), jp, x
        )

    xj, uj = jax.vmap(one)(jnp.asarray(x0))
    np.testing.assert_allclose(np.asarray(xj), xs, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(np.asarray(uj), us, rtol=1e-12, atol=1e-14)
    cost = finite_horizon_cost(problem, stage, x0)
    np.testing.assert_allclose(cost, problem.rollout_cost(xs, us), rtol=1e-14)
    np.testing.assert_allclose(np.asarray(jax.vmap(problem.rollout_cost)(xj, uj)), cost, rtol=1e-12)
    # the cost is eq. (2) summed by hand
    w = problem.state_weights()
    direct = sum(problem.control_cost(us[:, t]) + np.sum(w[t] * xs[:, t + 1] ** 2, axis=1) for t in range(T))
    np.testing.assert_allclose(cost, direct, rtol=1e-12)
