"""Joint-space NMPC and the per-sample optimum against rhnc.problems.joint's own cost, the arms' kinematics and JAX."""

from pathlib import Path

import numpy as np
import pytest

from rhnc._xp import symbols
from rhnc.baselines.nmpc.joint import JointNMPC, joint_optimum
from rhnc.baselines.nmpc.transcription import cost_function
from rhnc.config import load_config, with_overrides
from rhnc.problems.joint import build_joint_problem

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def _problem(name: str, **overrides):
    return build_joint_problem(with_overrides(load_config(CONFIGS / f"{name}.toml"), overrides))


@pytest.fixture(scope="module")
def planar_short():
    """The planar joint task with a short horizon: small instances that every solver handles quickly."""
    return _problem("planar_joint", **{"dynamics.horizon": 8})


def _rollout(problem, x0, us):
    xs = [x0]
    for t in range(problem.horizon):
        xs.append(problem.step(xs[-1], us[..., t, :]))
    return np.stack(xs, axis=-2)


def _states(problem, count: int, seed: int) -> np.ndarray:
    """Feasible joints, servo velocities, errors up to 5 cm and target velocities (NumPy: no JAX compilation)."""
    rng, arm = np.random.default_rng(seed), problem.arm
    q = rng.uniform(arm.q_min, arm.q_max, (20 * count, problem.nq))
    if hasattr(arm, "feasible"):
        q = q[arm.feasible(q)]
    q = q[:count]
    qd = 0.5 * problem.u_max * rng.uniform(-1, 1, q.shape)
    e, w = rng.uniform(-0.05, 0.05, (count, problem.nc)), rng.uniform(-0.2, 0.2, (count, problem.nc))
    return problem.state(q, qd, e, w)


@pytest.mark.parametrize(
    "name, overrides", [("planar_joint", {}), ("icub_joint", {}), ("planar_joint", {"plant.servo_tau": 0.0})]
)  # ideal servos: x = (q, e, w)
def test_casadi_cost_is_the_joint_cost(name, overrides, rng):
    """The problem's own step and cost evaluated on CasADi symbols equal its NumPy evaluation."""
    import casadi as ca

    problem = _problem(name, **overrides)
    x0 = _states(problem, 6, seed=1)
    us = 1.5 * problem.u_max * rng.uniform(-1, 1, (6, problem.horizon, problem.nq))  # beyond the bound too
    expected = problem.rollout_cost(us=us, xs=_rollout(problem, x0, us))
    cost = cost_function(problem)
    got = np.array([float(cost(x, u.T)) for x, u in zip(x0, us)])
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    # one step and the Gauss-Newton residuals, entry by entry
    xs, es = symbols("x", problem.n)
    usym, eu = symbols("u", problem.nq)
    step = ca.Function("step", [xs, usym], [ca.vertcat(*problem.step(es, eu))])
    res = ca.Function("res", [xs, usym], [ca.vertcat(*problem.stage_residuals(problem.step(es, eu), eu))])
    for x, u in zip(x0, us[:, 0]):
        np.testing.assert_allclose(step(x, u).full().ravel(), problem.step(x, u), rtol=1e-13, atol=1e-15)
        x1 = problem.step(x, u)
        np.testing.assert_allclose(res(x, u).full().ravel(), problem.stage_residuals(x1, u), rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("name", ["planar_joint", "icub_joint"])
def test_casadi_kinematics_is_fkine(name, rng):
    import casadi as ca

    problem = _problem(name)
    arm = problem.arm
    q, entries = symbols("q", arm.n_joints)
    f = ca.Function("f", [q], [ca.vertcat(*problem.position(entries))])
    for qv in rng.uniform(arm.q_min, arm.q_max, (20, arm.n_joints)):
        np.testing.assert_allclose(f(qv).full().ravel(), arm.fkine(qv)[: arm.nc, 3], atol=1e-13)


def test_optimum_is_stationary_and_never_worse_than_its_starts(planar_short):
    """Projected gradient of rhnc.problems.joint's cost (finite differences) vanishes at the optimum; no start beats it."""
    problem = planar_short
    x0 = _states(problem, 8, seed=2)
    law = problem.reference_rollout(x0)[1]
    opt = joint_optimum(problem, x0, {"pinv": law})
    assert opt.success.all()
    start_cost = problem.rollout_cost(us=law, xs=_rollout(problem, x0, law))
    assert np.all(opt.cost <= start_cost + 1e-12)

    def J(us):
        return problem.rollout_cost(us=us, xs=_rollout(problem, x0, us))

    h, grad = 1e-6, np.zeros_like(opt.us)  # central differences of rhnc.problems.joint's NumPy cost, all states at once
    for t in range(problem.horizon):
        for j in range(problem.nq):
            d = np.zeros_like(opt.us)
            d[:, t, j] = h
            grad[:, t, j] = (J(opt.us + d) - J(opt.us - d)) / (2 * h)
    U = problem.u_max
    free = np.abs(opt.us) < U - 1e-6
    assert np.abs(grad[free]).max() < 1e-5
    at_bound = ~free  # a command at its bound may only be pushed further out by the gradient
    assert np.all(grad[at_bound] * np.sign(opt.us[at_bound]) <= 1e-6)


def test_optimum_is_never_worse_than_a_network(planar_short):
    """The networks' own rollout is one of the starts: the optimum is at most its cost, and below it here."""
    import jax

    from rhnc.policy.network import init_params
    from rhnc.policy.runtime import Controller
    from rhnc.problems.rollout import rollout

    problem = planar_short
    cfg = with_overrides(load_config(CONFIGS / "planar_joint.toml"), {"dynamics.horizon": 8})
    n_in = problem.n + 2 * problem.input_angles
    params = {k: np.asarray(v, float) for k, v in init_params(jax.random.PRNGKey(0), 8, n_in, problem.nq, 16).items()}
    params["W2"] = 30.0 * params["W2"]  # far from the zero commands another start uses
    net = Controller(cfg, params, np.ones((8, n_in)), problem.u_max)
    x0 = _states(problem, 8, seed=6)
    xs, us = rollout(problem.step, net.policy, x0, problem.horizon)
    j_nn = problem.rollout_cost(xs=xs, us=us)
    opt = joint_optimum(problem, x0, {"network": us})
    assert np.all(opt.cost <= j_nn)
    assert np.all(opt.cost < 0.99 * j_nn)


@pytest.mark.parametrize("solver", ["ipopt", "ipopt-ms", "fatrop", "sqp-qrqp", "sqp-hpipm"])
def test_nmpc_agrees_with_the_optimum(planar_short, solver):
    problem = planar_short
    x0 = _states(problem, 5, seed=3)
    opt = joint_optimum(problem, x0)
    ctrl = JointNMPC(problem, solver, tol=1e-10)
    for x, j_opt, us_opt in zip(x0, opt.cost, opt.us):
        sol = ctrl.solve(x, us_guess=np.zeros_like(us_opt))
        assert sol.success
        np.testing.assert_allclose(sol.cost, j_opt, rtol=1e-7)
        np.testing.assert_allclose(ctrl.control(x), us_opt[0], atol=1e-4 * problem.u_max.max())


def test_real_time_iteration_converges_along_a_fixed_state(planar_short):
    """One SQP iteration per call: repeated calls from the same state reach the optimum."""
    problem = planar_short
    x = _states(problem, 1, seed=4)[0]
    opt = joint_optimum(problem, x[None])
    ctrl = JointNMPC(problem, "rti-hpipm")
    us, costs = np.zeros((problem.horizon, problem.nq)), []
    for _ in range(12):
        sol = ctrl.solve(x, us_guess=us)  # the same problem again, from the last iterate
        us = sol.us
        costs.append(sol.cost)
    assert sol.iterations == 1 and ctrl.failures == 0
    assert costs[0] > 1.01 * opt.cost[0]  # one iteration is not enough from zero commands
    np.testing.assert_allclose(costs[-1], opt.cost[0], rtol=1e-6)


@pytest.mark.parametrize("solver", ["fatrop", "sqp-hpipm"])
def test_nmpc_with_ideal_servos(solver):
    """tau = 0: the stage state is the joints alone."""
    problem = _problem("planar_joint", **{"dynamics.horizon": 6, "plant.servo_tau": 0.0})
    x0 = _states(problem, 3, seed=5)
    opt = joint_optimum(problem, x0)
    ctrl = JointNMPC(problem, solver, tol=1e-10)
    for x, j_opt in zip(x0, opt.cost):
        np.testing.assert_allclose(ctrl.solve(x, us_guess=np.zeros((6, problem.nq))).cost, j_opt, rtol=1e-7)


@pytest.mark.parametrize("tau", [None, 0.0])
def test_stage_state_is_the_rollout(tau, rng):
    """The multiple-shooting transcription keeps z = (q, qd) and rebuilds the rest by stage_state: it must be the
    state step gives after t steps (NumPy here, the same code on CasADi symbols)."""
    problem = _problem("icub_joint", **({} if tau is None else {"plant.servo_tau": tau}))
    x0 = _states(problem, 4, seed=7)
    us = problem.u_max * rng.uniform(-1, 1, (4, problem.horizon, problem.nq))
    xs = _rollout(problem, x0, us)
    nz = problem.shooting_size
    assert nz == problem.n - 2 * problem.nc
    for t in range(problem.horizon + 1):
        np.testing.assert_allclose(problem.stage_state(x0, xs[:, t, :nz], t), xs[:, t], rtol=1e-12, atol=1e-14)


def test_the_applied_commands_excess_follows_the_principle_of_optimality(planar_short):
    """``applied_command_excess``: for the optimum's own commands the first command then the optimal tail is the
    optimum again (Bellman), an excess of zero; for another sequence (the law's) it is the first command's stage
    cost plus the optimum of the problem built with one stage fewer, between ``J_opt`` and ``J_nn``."""
    from rhnc.analysis.bench.suboptimality import applied_command_excess

    problem = planar_short
    x0 = _states(problem, 8, seed=3)
    law = problem.reference_rollout(x0)[1]
    opt = joint_optimum(problem, x0, {"pinv": law})
    exact = applied_command_excess(problem, _rollout(problem, x0, opt.us), opt.us, opt.cost)
    assert exact["worst"] < 1e-6 and exact["min"] > -1e-6
    xs = _rollout(problem, x0, law)
    j_law = problem.rollout_cost(xs, law)
    r = applied_command_excess(problem, xs, law, opt.cost)
    shorter = _problem("planar_joint", **{"dynamics.horizon": problem.horizon - 1})
    tail = joint_optimum(shorter, xs[:, 1], {"pinv": law[:, 1:]}).cost
    first = problem.rollout_cost(xs[:, :2], law[:, :1]) - problem.terminal_cost(xs[:, 1]) + tail
    best = np.minimum(opt.cost, first)
    np.testing.assert_allclose(r["per_sample"], first / best - 1.0, rtol=1e-6, atol=1e-9)
    assert np.all(best <= first) and np.all(first <= j_law + 1e-9) and np.mean(first) < np.mean(j_law)
    assert 0.0 < r["later_stages_share"] <= 1.0
