"""The joint-space problem: model against the plant and the arm's kinematics, cost, gradients, sampler."""

from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from conftest import require_module
from rhnc.arms.resolved_rate import JointConstraints
from rhnc.config import load_config, with_overrides
from rhnc.plants.kinematic import KinematicPlant
from rhnc.problems.joint import build_joint_problem
from rhnc.problems.servo import servo_lag

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
TASKS = ["icub_joint.toml", "planar_joint.toml"]


@pytest.fixture(scope="module", params=TASKS)
def problem(request):
    return build_joint_problem(load_config(CONFIGS / request.param))


def _states(problem, count=64, seed=0):
    return np.asarray(problem.sample_x0(jax.random.PRNGKey(seed), count), dtype=float)


def test_step_moves_the_joints_as_the_plant_and_the_error_by_fkine(problem, rng):
    """q, qd follow KinematicPlant; e' = p + dt w - fkine(q') with p = e + fkine(q) (the arm's own fkine)."""
    arm = problem.arm
    x = _states(problem, 8)
    u = problem.u_max * rng.uniform(-1, 1, (8, problem.nq))
    x1 = problem.step(x, u)
    q, qd, e, w = problem.split(x)
    for i in range(8):
        plant = KinematicPlant(arm, problem.dt, problem.tau, 0)
        plant.q, plant.qd = q[i].copy(), qd[i].copy()
        plant.step(u[i])
        q1 = x1[i, : problem.nq]
        if not plant.violations:  # the plant's hard stops aside, the model is the plant
            np.testing.assert_allclose(q1, plant.q, atol=1e-13)
            np.testing.assert_allclose(x1[i, problem.nq : 2 * problem.nq], plant.qd, atol=1e-13)
        p = e[i] + np.asarray(arm.fkine(q[i]))[: arm.nc, 3]
        np.testing.assert_allclose(
            x1[i, -2 * arm.nc : -arm.nc], p + problem.dt * w[i] - np.asarray(arm.fkine(q1))[: arm.nc, 3], atol=1e-13
        )
        np.testing.assert_array_equal(x1[i, -arm.nc :], w[i])


def test_ideal_servos_drop_the_velocity_state():
    cfg = with_overrides(load_config(CONFIGS / "planar_joint.toml"), {"plant.servo_tau": 0.0})
    p = build_joint_problem(cfg)
    assert p.n == p.nq + 2 * p.nc
    x = _states(p, 4)
    u = np.full((4, p.nq), 0.5)
    np.testing.assert_allclose(p.step(x, u)[:, : p.nq], x[:, : p.nq] + p.dt * u, atol=1e-15)


def test_residuals_give_the_cost_and_the_terms_by_hand(problem, rng):
    x0 = _states(problem, 16)
    us = problem.u_max * rng.uniform(-1, 1, (16, problem.horizon, problem.nq))
    xs = [x0]
    for t in range(problem.horizon):
        xs.append(problem.step(xs[-1], us[:, t]))
    xs = np.stack(xs, 1)
    J = problem.rollout_cost(xs, us)
    np.testing.assert_allclose(np.sum(problem.rollout_residuals(xs, us) ** 2, -1), J, rtol=1e-12)
    # the same cost term by term, written out independently
    arm, cons = problem.arm, JointConstraints.of_arm(problem.arm)
    q, e = xs[:, 1:, : problem.nq], xs[:, 1:, -2 * problem.nc : -problem.nc]
    g = q @ cons.G.T
    delta = load_config(CONFIGS / f"{arm.name}_joint.toml").joint.limit_margin * np.linalg.norm(cons.G, axis=1)
    with np.errstate(invalid="ignore"):
        over = np.nan_to_num(np.maximum(g - (cons.hi - delta), 0) / delta) ** 2
        under = np.nan_to_num(np.maximum((cons.lo + delta) - g, 0) / delta) ** 2
    stage = (
        problem.q_e * np.sum(e**2, -1)
        + problem.r * np.sum((us / problem.u_max) ** 2, -1)
        + problem.q_lim * np.sum(over + under, -1)
    )
    if arm.n_joints > arm.nc:
        stage = stage + problem.q_post * np.sum((q - arm.q_home) ** 2, -1)
    expected = stage.sum(-1) + problem.terminal_e * np.sum(xs[:, -1, -2 * problem.nc : -problem.nc] ** 2, -1)
    np.testing.assert_allclose(J, expected, rtol=1e-12)


def test_barrier_is_zero_inside_the_margin_and_grows_beyond():
    p = build_joint_problem(load_config(CONFIGS / "planar_joint.toml"))
    arm = p.arm
    mid = 0.5 * (arm.q_min + arm.q_max)
    assert np.all(p.barrier_residuals(mid) == 0.0)
    q = mid.copy()
    q[1] = arm.q_max[1]  # at the limit: one margin beyond the barrier's start
    np.testing.assert_allclose(np.sum(p.barrier_residuals(q) ** 2), 1.0, rtol=1e-12)


def test_cost_gradient_matches_finite_differences(problem):
    """d J / d u of a whole rollout (JAX autodiff through the kinematics) against central differences."""
    x0 = jnp.asarray(_states(problem, 1, seed=3)[0])
    us = (
        0.3
        * jnp.asarray(problem.u_max)[None, :]
        * jnp.sin(jnp.arange(problem.horizon * problem.nq).reshape(problem.horizon, -1))
    )

    @jax.jit  # traced once for the 24 differences (an eager scan traces and compiles its body at every call)
    def cost(us):
        def body(x, u):
            x1 = problem.step(x, u)
            return x1, (x1, problem.stage_cost(x1, u))

        xT, (_, c) = jax.lax.scan(body, x0, us)
        return c.sum() + problem.terminal_cost(xT)

    g = np.asarray(jax.grad(cost)(us))
    eps, flat = 1e-6, np.asarray(us).ravel()
    rng = np.random.default_rng(0)
    for i in rng.choice(flat.size, 12, replace=False):
        d = np.zeros_like(flat)
        d[i] = eps
        fd = (cost(jnp.asarray((flat + d).reshape(us.shape))) - cost(jnp.asarray((flat - d).reshape(us.shape)))) / (
            2 * eps
        )
        assert g.ravel()[i] == pytest.approx(float(fd), rel=1e-5, abs=1e-6)


def test_samples_are_feasible_and_in_range(problem):
    x = _states(problem, 2000)
    q, qd, e, w = problem.split(x)
    cons = JointConstraints.of_arm(problem.arm)
    assert np.all(cons.violation(q) <= 1e-12)
    assert np.all(np.abs(qd) <= problem.speed_fraction * problem.u_max + 1e-12)
    assert np.all(np.linalg.norm(w, axis=1) <= problem.sampling.target_speed_max + 1e-12)
    # the same draw without near states: the near ones are the far ones shrunk by factors in [near_scale_min, 1]
    far = build_joint_problem(
        with_overrides(load_config(CONFIGS / f"{problem.arm.name}_joint.toml"), {"sampling.near_fraction": 0.0})
    )
    q_far, _, e_far, _ = far.split(_states(far, 2000))
    # those targets are end effectors of feasible configurations: the reachable set holds them as they are
    arm = problem.arm
    targets = arm.position(q_far[:200]) + e_far[:200]
    assert max(np.linalg.norm(arm.project_reachable(t) - t) for t in targets) < 1e-9
    beyond = targets[0] * (1.0 + 1.0 / np.linalg.norm(targets[0]))  # 1 m further out: the oracle can fail
    assert np.linalg.norm(arm.project_reachable(beyond) - beyond) > 0.1
    ratio = np.linalg.norm(e, axis=1) / np.linalg.norm(e_far, axis=1)
    assert np.all((ratio >= problem.sampling.near_scale_min - 1e-12) & (ratio <= 1 + 1e-12))
    assert np.mean(ratio < 1 - 1e-12) == pytest.approx(problem.sampling.near_fraction, abs=0.04)


def test_small_training_beats_the_pseudo_inverse_law():
    """A small budget of train() on the joint problem already beats the clipped proportional law through the
    pseudo-inverse (kept inside the limit margins, best of several gains) on the training cost."""
    from rhnc.policy.runtime import Controller
    from rhnc.problems.rollout import finite_horizon_cost
    from rhnc.training.trainer import train

    cfg = with_overrides(
        load_config(CONFIGS / "planar_joint.toml"),
        {
            "dynamics.horizon": 10,
            "policy.hidden": 16,
            "train.steps": 400,
            "train.batch": 128,
            "train.eval_every": 400,
            "train.validation": 256,
            "train.learning_rate": 0.01,
            "train.loss": "mean",  # the training cost the comparison is on
        },
    )
    problem = build_joint_problem(cfg)
    ctrl = Controller.from_trained(train(cfg))
    x0 = _states(problem, 1000, seed=99)
    nn = finite_horizon_cost(problem, ctrl.policy, x0).mean()
    baseline = min(
        problem.rollout_cost(*problem.rollout_law(lambda x, g=g: problem.pinv_command(x, g), x0)).mean()
        for g in (2.0, 5.0, 10.0, 20.0, 50.0)
    )
    assert nn < 0.97 * baseline


def test_servo_lag_is_the_exact_solution_on_every_back_end():
    """The one servo model: the closed-form lag response on NumPy, the same numbers under JAX and on CasADi
    symbols, and the command itself without lag."""
    ca = require_module("casadi", "nmpc")
    q, qd, c = np.array([0.1, -0.4]), np.array([0.5, 0.0]), np.array([-0.2, 1.0])
    dt, tau = 0.01, 0.03
    a = 1.0 - np.exp(-dt / tau)
    # qd(t) = c + (qd0 - c) e^{-t/tau}; q(t) = q0 + c t + (qd0 - c) tau (1 - e^{-t/tau})
    q1, qd1 = servo_lag(q, qd, c, dt, tau)
    np.testing.assert_allclose(qd1, c + (qd - c) * np.exp(-dt / tau), rtol=1e-14)
    np.testing.assert_allclose(q1, q + c * dt + (qd - c) * tau * a, rtol=1e-14)
    jq, jqd = servo_lag(jnp.asarray(q), jnp.asarray(qd), jnp.asarray(c), dt, tau)
    np.testing.assert_allclose(np.asarray(jq), q1, rtol=1e-14)
    np.testing.assert_allclose(np.asarray(jqd), qd1, rtol=1e-14)
    s = [ca.SX.sym(k, 2) for k in "qvc"]
    f = ca.Function("lag", s, list(servo_lag(*s, dt, tau)))
    np.testing.assert_allclose(np.asarray(f(q, qd, c)[0]).ravel(), q1, rtol=1e-14)
    np.testing.assert_array_equal(servo_lag(q, qd, c, dt, 0.0)[1], c)
