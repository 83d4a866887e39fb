"""Error dynamics, discretisations and the initial-state distribution."""

import jax
import numpy as np
import pytest
from scipy.linalg import expm

from rhnc.arms import planar_arm
from rhnc.config import with_overrides
from rhnc.problem import build_problem, chain_matrices


@pytest.mark.parametrize("order", [2, 3])
def test_exact_discretisation_is_the_matrix_exponential(order):
    dt, nc = 0.037, 2
    A, B = chain_matrices(order, nc, dt, "exact")
    Ac = np.kron(np.eye(order, k=1), np.eye(nc))
    Bc = np.kron(np.eye(order)[:, -1:], np.eye(nc))
    # expm of the augmented matrix gives A and the zero-order-hold integral B at once
    M = expm(np.block([[Ac, Bc], [np.zeros((nc, order * nc + nc))]]) * dt)
    np.testing.assert_allclose(A, M[: order * nc, : order * nc], atol=1e-14)
    np.testing.assert_allclose(B, M[: order * nc, order * nc:], atol=1e-14)


def test_euler_discretisation():
    A, B = chain_matrices(2, 1, 0.1, "euler")
    np.testing.assert_allclose(A, [[1.0, 0.1], [0.0, 1.0]])
    np.testing.assert_allclose(B, [[0.0], [0.1]])


def test_error_dynamics_match_target_minus_double_integrator(planar_cfg, rng):
    """x' = A x - B u equals (target moving at constant velocity) - (end effector accelerated by u)."""
    p = build_problem(planar_cfg)
    dt = p.dt
    pg, vg, pe, ve, u = (rng.normal(size=2) for _ in range(5))
    pe1, ve1 = pe + dt * ve + 0.5 * dt**2 * u, ve + dt * u
    pg1 = pg + dt * vg
    x = np.concatenate([pg - pe, vg - ve])
    np.testing.assert_allclose(p.step(x, u), np.concatenate([pg1 - pe1, vg - ve1]), atol=1e-14)


def test_samples_lie_in_the_reachable_workspace(planar_cfg):
    p = build_problem(planar_cfg)
    arm = planar_arm()
    x = np.asarray(p.sample_x0(jax.random.PRNGKey(0), 4000))
    assert x.shape == (4000, 4)
    # Differences of two reachable points: bounded by the workspace diameter, and not a box (corners empty).
    assert np.max(np.linalg.norm(x[:, :2], axis=1)) <= 2 * (arm.l1 + arm.l2) + 1e-9
    speeds = np.linalg.norm(x[:, 2:], axis=1)
    assert speeds.max() <= planar_cfg.sampling.ee_speed_max + planar_cfg.sampling.target_speed_max + 1e-6
    # The end-effector points themselves come from forward kinematics within the limits.
    q = jax.random.uniform(jax.random.PRNGKey(1), (500, 2), minval=arm.q_min, maxval=arm.q_max)
    pts = np.asarray(jax.vmap(arm.position)(q))
    assert all(arm.is_reachable(pt, tol=1e-9) for pt in pts)


def test_hold_predictor_samples_a_target_at_rest(planar_cfg):
    cfg = with_overrides(planar_cfg, {"dynamics.predictor": "hold", "sampling.ee_speed_max": 0.0})
    x = np.asarray(build_problem(cfg).sample_x0(jax.random.PRNGKey(0), 100))
    np.testing.assert_allclose(x[:, 2:], 0.0)


def test_rollout_cost_is_eq2(planar_cfg, rng):
    p = build_problem(planar_cfg)
    xs, us = rng.normal(size=(p.horizon + 1, p.n)), rng.normal(size=(p.horizon, p.m))
    direct = sum(p.control_cost(us[t]) + np.sum((p.q if t < p.horizon - 1 else p.qf) * xs[t + 1] ** 2)
                 for t in range(p.horizon))
    assert p.rollout_cost(xs, us) == pytest.approx(direct, rel=1e-12)
