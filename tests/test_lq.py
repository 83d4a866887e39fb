"""The Riccati reference: against a direct least-squares solve, against the minimum-jerk closed form, and as the
target of training (the minimum-jerk networks within 1% of its cost)."""

import numpy as np
import pytest

from conftest import ROOT
from rhnc.baselines.lq import lq_from_problem, riccati
from rhnc.baselines.minjerk import minimum_jerk, minimum_jerk_cost
from rhnc.config import load_config, with_overrides
from rhnc.problems.cartesian import build_problem, chain_matrices

MINJERK = ROOT / "configs" / "planar_minjerk.toml"


def least_squares_optimum(problem, x0):
    """The same discrete problem solved directly: states as affine functions of the stacked commands.

    ``x_k = A^k x0 - sum_{j<k} A^{k-1-j} B u_j``; the cost ``sum_j r |u_j|^2 + sum_k |x_k|^2_{W_k}``
    is then one linear least-squares problem in ``(u_0, ..., u_{T-1})``.
    """
    A, B, T, n, m = problem.A, problem.B, problem.horizon, problem.n, problem.m
    W = problem.state_weights()
    powers = [np.linalg.matrix_power(A, k) for k in range(T + 1)]
    rows, rhs = [np.sqrt(problem.r) * np.eye(T * m)], [np.zeros(T * m)]
    for k in range(1, T + 1):
        G = np.zeros((n, T * m))
        for j in range(k):
            G[:, j * m : (j + 1) * m] = -powers[k - 1 - j] @ B
        sw = np.sqrt(W[k - 1])[:, None]
        rows.append(sw * G)
        rhs.append(-(sw[:, 0] * (powers[k] @ x0)))
    M, b = np.vstack(rows), np.concatenate(rhs)
    u = np.linalg.lstsq(M, b, rcond=None)[0]
    return u.reshape(T, m), float(np.sum((M @ u - b) ** 2))


@pytest.mark.parametrize("which", ["minjerk", "minjerk_euler", "tracking"])
def test_riccati_matches_direct_least_squares(which, lq_cfg, rng):
    if which == "tracking":
        cfg = lq_cfg
        x0 = np.concatenate([rng.uniform(-0.1, 0.1, 2), rng.uniform(-0.3, 0.3, 2)])
    else:
        cfg = with_overrides(
            load_config(MINJERK),
            {
                "dynamics.horizon": 25,
                "dynamics.dt": 0.04,
                "dynamics.discretisation": "euler" if which.endswith("euler") else "exact",
            },
        )
        x0 = np.concatenate([rng.uniform(-0.2, 0.2, 2), np.zeros(4)])
    problem = build_problem(cfg)
    lq = lq_from_problem(problem)
    xs, us = lq.rollout(x0)
    u_ls, cost_ls = least_squares_optimum(problem, x0)
    np.testing.assert_allclose(us, u_ls, rtol=1e-6, atol=1e-8 * np.abs(u_ls).max())
    np.testing.assert_allclose(lq.cost(x0), cost_ls, rtol=1e-8)
    np.testing.assert_allclose(problem.rollout_cost(xs, us), cost_ls, rtol=1e-8)


def _optimum_deviation(T, discretisation, D=1.0, weight=1e12):
    """RMS deviation (fraction of the amplitude) of the discrete optimum from the closed form, and its cost."""
    dt = D / T
    A, B = chain_matrices(3, 1, dt, discretisation)
    lq = riccati(A, -B, dt * np.eye(1), np.zeros((3, 3)), np.diag([weight, weight, weight]), T)
    x0 = np.array([1.0, 0.0, 0.0])  # unit amplitude, one axis (the axes are independent)
    xs, _ = lq.rollout(x0)
    ref = minimum_jerk(dt * np.arange(T + 1), [0.0], [1.0], D).p[:, 0]
    return float(np.sqrt(np.mean((1.0 - xs[:, 0] - ref) ** 2))), float(lq.cost(x0))


def test_discrete_optimum_approaches_the_closed_form_as_dt_shrinks():
    steps = (10, 20, 40, 80, 160)
    for disc, order in (("exact", 2), ("euler", 1)):
        devs, costs = zip(*(_optimum_deviation(T, disc) for T in steps))
        assert all(a > b for a, b in zip(devs, devs[1:]))
        rates = np.log2(np.array(devs[:-1]) / np.array(devs[1:]))
        np.testing.assert_allclose(rates[-2:], order, atol=0.15)  # second order (ZOH), first order (Euler)
        cost_err = np.array(costs) / minimum_jerk_cost(1.0, 1.0) - 1.0
        assert np.all(cost_err > 0) and cost_err[-1] < 3e-4  # the discrete optimum costs more: jerk held per step
        np.testing.assert_allclose(np.log2(cost_err[:-1] / cost_err[1:])[-2:], 2.0, atol=0.1)
    # 50 steps: Euler ~2.4% RMS from the closed form, the exact chain ~0.007%
    np.testing.assert_allclose(_optimum_deviation(50, "euler")[0], 0.0237, rtol=0.02)
    np.testing.assert_allclose(_optimum_deviation(50, "exact")[0], 7.1e-5, rtol=0.05)


@pytest.mark.slow
def test_trained_minjerk_networks_within_one_percent_of_riccati():
    """A small budget (a shorter chain, small networks, few Gauss-Newton steps) on held-out start/goal pairs."""
    import jax

    from rhnc.policy.runtime import Controller
    from rhnc.problems.rollout import finite_horizon_cost
    from rhnc.training.trainer import train

    cfg = with_overrides(
        load_config(MINJERK),
        {
            "dynamics.horizon": 20,
            "dynamics.dt": 0.05,
            "policy.hidden": 16,
            "train.steps": 60,
            "train.batch": 256,
            "train.cg_iterations": 60,
            "train.validation": 256,
            "train.eval_every": 60,
        },
    )
    trained = train(cfg)
    problem = build_problem(cfg)
    x0 = np.asarray(problem.sample_x0(jax.random.PRNGKey(987), 1000))
    cost = finite_horizon_cost(problem, Controller.from_trained(trained).policy, x0)
    optimum = lq_from_problem(problem).cost(x0)
    gap = cost.mean() / optimum.mean() - 1.0
    assert 0.0 <= gap < 0.01
