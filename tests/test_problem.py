"""Error dynamics, discretisations and the initial-state distribution."""

from pathlib import Path

import jax
import numpy as np
import pytest
from scipy.linalg import expm

from rhnc.arms import planar_arm
from rhnc.config import with_overrides
from rhnc.problems.cartesian import build_problem, chain_matrices


@pytest.mark.parametrize("order", [2, 3])
def test_exact_discretisation_is_the_matrix_exponential(order):
    dt, nc = 0.037, 2
    A, B = chain_matrices(order, nc, dt, "exact")
    Ac = np.kron(np.eye(order, k=1), np.eye(nc))
    Bc = np.kron(np.eye(order)[:, -1:], np.eye(nc))
    # expm of the augmented matrix gives A and the zero-order-hold integral B at once
    M = expm(np.block([[Ac, Bc], [np.zeros((nc, order * nc + nc))]]) * dt)
    np.testing.assert_allclose(A, M[: order * nc, : order * nc], atol=1e-14)
    np.testing.assert_allclose(B, M[: order * nc, order * nc :], atol=1e-14)


def test_euler_discretisation():
    A, B = chain_matrices(2, 1, 0.1, "euler")
    np.testing.assert_allclose(A, [[1.0, 0.1], [0.0, 1.0]])
    np.testing.assert_allclose(B, [[0.0], [0.1]])


def test_error_dynamics_match_target_minus_double_integrator(cv_cfg, rng):
    """x' = A x - B u equals (target moving at constant velocity) - (end effector accelerated by u)."""
    p = build_problem(cv_cfg)
    dt = p.dt
    pg, vg, pe, ve, u = (rng.normal(size=2) for _ in range(5))
    pe1, ve1 = pe + dt * ve + 0.5 * dt**2 * u, ve + dt * u
    pg1 = pg + dt * vg
    x = np.concatenate([pg - pe, vg - ve])
    np.testing.assert_allclose(p.step(x, u), np.concatenate([pg1 - pe1, vg - ve1]), atol=1e-14)


def test_samples_lie_in_the_reachable_workspace(planar_cfg):
    p = build_problem(planar_cfg)
    arm = planar_arm()
    x = np.asarray(p.sample_x0(jax.random.PRNGKey(0), 4000))[:, :4]  # (e_p, e_v; the target's acceleration)
    # Differences of two reachable points: bounded by the workspace diameter, and not a box (corners empty).
    assert np.max(np.linalg.norm(x[:, :2], axis=1)) <= 2 * (arm.l1 + arm.l2) + 1e-9
    far = np.asarray(
        build_problem(with_overrides(planar_cfg, {"sampling.near_fraction": 0.0})).sample_x0(
            jax.random.PRNGKey(4), 20000
        )
    )[:, :2]
    u = (far - far.min(0)) / (far.max(0) - far.min(0))  # position errors in their bounding box
    corners = ((u[:, 0] < 0.15) | (u[:, 0] > 0.85)) & ((u[:, 1] < 0.15) | (u[:, 1] > 0.85))
    assert corners.mean() < 0.01  # a uniform box would put 9% there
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
    direct = sum(
        p.control_cost(us[t]) + np.sum((p.q if t < p.horizon - 1 else p.qf) * xs[t + 1] ** 2) for t in range(p.horizon)
    )
    assert p.rollout_cost(xs, us) == pytest.approx(direct, rel=1e-12)


def _ca(cfg, **extra):
    return with_overrides(cfg, {"dynamics.predictor": "constant_acceleration", "estimator.kind": "kalman_ca", **extra})


@pytest.mark.parametrize("delay", [0, 2])
def test_constant_acceleration_error_dynamics_match_a_direct_simulation(planar_cfg, rng, delay):
    """x = (e_p, e_v, a_T[, w]) under x' = A x - B u equals a target moving with constant acceleration a_T minus an
    end effector accelerated by u (d steps late), both integrated exactly."""
    p = build_problem(_ca(planar_cfg, **{"dynamics.delay_steps": delay}))
    dt, T = p.dt, 30
    assert p.n == (3 + delay) * 2
    pg, vg, a, pe, ve = (rng.normal(size=2) for _ in range(5))
    us = rng.normal(size=(T, 2))
    x = np.concatenate([pg - pe, vg - ve, a, np.zeros(2 * delay)])
    for k in range(T):
        x = p.step(x, us[k])
        u = us[k - delay] if k >= delay else np.zeros(2)
        pe, ve = pe + dt * ve + 0.5 * dt**2 * u, ve + dt * u
        t = dt * (k + 1)
        np.testing.assert_allclose(
            x[:6], np.concatenate([pg + vg * t + 0.5 * a * t**2 - pe, vg + a * t - ve, a]), atol=1e-12
        )


def test_constant_acceleration_samples_the_target_acceleration(planar_cfg):
    cfg = _ca(planar_cfg)
    x = np.asarray(build_problem(cfg).sample_x0(jax.random.PRNGKey(3), 4000))
    a = np.linalg.norm(x[:, 4:6], axis=1)
    assert a.max() <= cfg.sampling.target_accel_max + 1e-9 and a.max() > 0.9 * cfg.sampling.target_accel_max


# The state layout each problem owns (rhnc.problems.layout)


@pytest.mark.parametrize(
    "overrides, names",
    [
        ({}, ("e_p", "e_v", "a_T")),  # planar_track: constant_acceleration predictor
        ({"dynamics.predictor": "hold", "estimator.kind": "kalman", "estimator.accel_std": 3.0}, ("e_p", "e_v")),
        ({"dynamics.delay_steps": 3}, ("e_p", "e_v", "a_T", "w")),
    ],
)
def test_cartesian_layout_tiles_the_state_the_dynamics_move(planar_cfg, overrides, names):
    """Components in order, without gaps, as long as the state A acts on; the config's layout is the problem's."""
    from rhnc.problems.factory import dimensions, layout_for

    cfg = with_overrides(planar_cfg, overrides)
    problem = build_problem(cfg)
    layout = problem.layout
    assert layout.names == names and layout == layout_for(cfg)
    assert layout.n == problem.n == len(problem.A) == dimensions(cfg)[0]
    stops = [layout.slice(name) for name in names]
    assert [s.start for s in stops] == [0] + [s.stop for s in stops[:-1]] and stops[-1].stop == layout.n
    assert [e["name"] for e in layout.entries()][:4] == ["e_p_x", "e_p_y", "e_v_x", "e_v_y"]
    # only the errors are weighted: the target's acceleration and the commands in flight are not
    errors = slice(0, layout.slice("e_v").stop)
    assert np.all(problem.q[errors] > 0) and not np.any(problem.q[errors.stop :])


def test_joint_layout_splits_and_joins_the_state():
    """x = (q, qd, e, w): 2 nq + 2 nc entries with a servo lag, nq + 2 nc without; split inverts state."""
    from rhnc.config import load_config
    from rhnc.problems.joint import build_joint_problem

    cfg = load_config(Path(__file__).resolve().parents[1] / "configs" / "icub_joint.toml")
    for tau, n in ((0.02, 2 * 7 + 2 * 3), (0.0, 7 + 2 * 3)):
        problem = build_joint_problem(with_overrides(cfg, {"plant.servo_tau": tau}))
        layout = problem.layout
        assert layout.n == problem.n == n and layout.nq == 7
        x = np.arange(2.0 * n).reshape(2, n)
        q, qd, e, w = layout.split(x)
        np.testing.assert_array_equal(layout.state(q, qd, e, w), x)
        np.testing.assert_array_equal(e, x[:, layout.slice("e")])
        assert (qd is None) == (tau == 0) and w.shape == (2, 3)
