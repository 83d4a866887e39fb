"""Online NMPC and the exact optimum against independent references; ``rhnc bench`` on a tiny budget."""

import json

import numpy as np
import pytest

from conftest import require_module  # noqa: E402

require_module("casadi", "mpc")

from conftest import ROOT  # noqa: E402
from rhnc.analysis.bench import closed_loop_cost, held_out_states  # noqa: E402
from rhnc.baselines.lq import lq_from_problem  # noqa: E402
from rhnc.baselines.nmpc.cartesian import NMPC, optimum  # noqa: E402
from rhnc.baselines.pd import pd_from_problem  # noqa: E402
from rhnc.config import with_overrides  # noqa: E402
from rhnc.errors import InputError  # noqa: E402
from rhnc.online.loop import ClosedLoop  # noqa: E402
from rhnc.policy.runtime import Controller  # noqa: E402
from rhnc.problems.cartesian import build_problem  # noqa: E402
from rhnc.problems.rollout import finite_horizon_cost  # noqa: E402

SOLVERS = ("ipopt", "ipopt-shooting", "fatrop", "sqp-qrqp", "sqp-osqp")


@pytest.fixture(scope="module")
def lq_problem(lq_cfg):
    return build_problem(lq_cfg)


@pytest.mark.parametrize("solver", SOLVERS)
def test_nmpc_matches_riccati_on_lq_instance(lq_problem, solver):
    x0 = held_out_states(lq_problem, 6, seed=3)
    lq = lq_from_problem(lq_problem)
    _, us_ref = lq.rollout(x0)
    assert np.abs(us_ref).max() < lq_problem.u_max  # the bound never binds: Riccati is the exact optimum
    ctrl = NMPC(lq_problem, solver, tol=1e-10)
    for x, u_ref, j_ref in zip(x0, us_ref, lq.cost(x0)):
        sol = ctrl.solve(x)
        assert sol.success
        np.testing.assert_allclose(sol.cost, j_ref, rtol=1e-7)
        np.testing.assert_allclose(sol.us, u_ref, atol=1e-5 * lq_problem.u_max)


@pytest.mark.parametrize(
    "path, overrides, dims",
    [
        (
            "configs/icub_track.toml",
            {"cost.energy": "quadratic", "bounds.u_max": 50.0, "cost.q_pos": 1.0},
            (9, 3),
        ),  # 3-D, with the target's acceleration (constant_acceleration predictor)
        ("configs/planar_minjerk.toml", {}, (6, 2)),  # order 3, minimum jerk: LQ with stiff terminal weights
        (
            "configs/planar_track.toml",
            {"cost.energy": "quadratic", "bounds.u_max": 20.0, "dynamics.delay_steps": 2, "cost.q_pos": 1.0},
            (10, 2),
        ),  # delay-aware: the state carries the target's acceleration and the 2 commands in flight
    ],
)
def test_nmpc_matches_riccati_on_other_tasks(path, overrides, dims, rng):
    from rhnc.config import load_config

    problem = build_problem(with_overrides(load_config(ROOT / path), overrides))
    assert (problem.n, problem.m) == dims
    lq = lq_from_problem(problem)
    x0 = 0.1 * rng.normal(size=(3, problem.n))
    assert np.abs(lq.rollout(x0)[1]).max() < problem.u_max
    for solver in ("sqp-qrqp", "fatrop"):
        ctrl = NMPC(problem, solver, tol=1e-10)
        np.testing.assert_allclose([ctrl.solve(x).cost for x in x0], lq.cost(x0), rtol=1e-7)


def test_receding_horizon_commands_follow_riccati_gain(lq_problem):
    """Warm-started along a closed loop, every first command is the Riccati law's ``-K_0 x``."""
    K0 = lq_from_problem(lq_problem).K[0]
    ctrl = NMPC(lq_problem, "sqp-qrqp", tol=1e-10)
    x = held_out_states(lq_problem, 1, seed=5)[0]
    for _ in range(15):
        u = ctrl.control(x)
        np.testing.assert_allclose(u, -K0 @ x, atol=1e-7 * lq_problem.u_max)
        x = lq_problem.step(x, u)


def _numerical_grad(f, u, h=1e-6):
    g = np.zeros_like(u)
    for i in np.ndindex(u.shape):
        e = np.zeros_like(u)
        e[i] = h
        g[i] = (f(u + e) - f(u - e)) / (2 * h)
    return g


@pytest.mark.parametrize("energy", ["quadratic", "quadratic_quartic", "logcosh"])
@pytest.mark.parametrize("solver", ["ipopt", "fatrop", "sqp-qrqp"])
def test_bounded_optimum_meets_kkt_conditions(planar_cfg, energy, solver):
    """With the bound active, the solution is a KKT point of the NumPy cost (central differences)."""
    cfg = with_overrides(planar_cfg, {"cost.energy": energy, "bounds.u_max": 0.5, "dynamics.horizon": 10})
    problem = build_problem(cfg)
    x0 = held_out_states(problem, 3, seed=11)
    active = 0
    for x in x0:
        sol = NMPC(problem, solver, tol=1e-10, warm_start=False).solve(x)

        def cost(us, x=x):
            return float(finite_horizon_cost(problem, lambda t, _: us[t], x))

        g = _numerical_grad(cost, sol.us)
        # Box-constrained KKT residual: the projected gradient step moves nothing.
        assert np.abs(np.clip(sol.us - g, -problem.u_max, problem.u_max) - sol.us).max() < 1e-5
        active += int(np.sum(np.abs(sol.us) > problem.u_max - 1e-4))
        np.testing.assert_allclose(sol.cost, cost(sol.us), rtol=1e-12)
    assert active > 0  # the bound binds somewhere


def test_warm_start_does_not_change_the_solution(planar_cfg):
    """Shifted warm starts (condensed and stage-wise layouts) give the cold-start optimum at every step."""
    problem = build_problem(planar_cfg)
    x = held_out_states(problem, 1, seed=2)[0]
    states = []
    for _ in range(8):
        states.append(x)
        x = problem.step(x, np.clip(5.0 * x[:2], -problem.u_max, problem.u_max))  # some motion, bounds active
    cold = optimum(problem, np.stack(states))
    for solver in ("sqp-qrqp", "ipopt-shooting", "fatrop"):
        ctrl = NMPC(problem, solver, tol=1e-10)
        for s, j in zip(states, cold.cost):
            assert ctrl.solve(s).cost == pytest.approx(j, rel=1e-7)
        assert ctrl.failures == 0


def test_optimum_is_never_worse_than_the_networks(small_trained):
    cfg = small_trained.config
    problem = build_problem(cfg)
    ctrl = Controller.from_trained(small_trained)
    x0 = held_out_states(problem, 40, seed=cfg.train.seed)
    j_nn = finite_horizon_cost(problem, ctrl.policy, x0)
    opt = optimum(problem, x0)
    assert opt.success.all()
    assert np.all(opt.cost <= j_nn * (1 + 1e-9))
    # The networks' rollout cost is the training objective: same as the JAX rollout training differentiates.
    import jax

    from rhnc.training.trainer import make_rollout

    j_jax = jax.vmap(make_rollout(problem, "float64"), (None, None, 0))(small_trained.params, small_trained.scale, x0)[
        2
    ]
    np.testing.assert_allclose(j_nn, np.asarray(j_jax), rtol=1e-6)


def test_pd_floor_is_first_riccati_gain_when_unsaturated(planar_cfg):
    problem = build_problem(planar_cfg)
    pd = pd_from_problem(problem)
    K0 = lq_from_problem(problem).K[0]
    x = np.array([0.001, -0.002, 0.005, 0.003, 0.02, -0.01])[: problem.n]
    np.testing.assert_allclose(pd.control(x), -K0 @ x, rtol=1e-12)
    assert np.all(np.abs(pd.control(100 * x)) <= problem.u_max)


def test_closed_loop_cost_of_a_still_arm(planar_cfg):
    """Arm at rest, static target at distance d, zero command: cost = K q_pos d^2."""
    from rhnc.factory import make_arm

    problem, arm = build_problem(planar_cfg), make_arm("planar")
    K, q = 20, arm.q_home
    p = arm.position(q)
    target = np.tile(p + np.array([0.03, -0.04]), (K + 1, 1))
    z = np.zeros((K + 1, 2))
    run = ClosedLoop(
        t=0.02 * np.arange(K + 1),
        target=target,
        target_measured=target,
        target_estimate=target,
        ee=np.tile(p, (K + 1, 1)),
        q=np.tile(q, (K + 1, 1)),
        qd=z,
        u=z,
        step_time_s=np.zeros(K + 1),
        joint_limit_violations=0,
        dt=0.02,
    )
    assert closed_loop_cost(run, problem, arm) == pytest.approx(K * planar_cfg.cost.q_pos * 0.05**2, rel=1e-12)


def test_unknown_solver_is_refused(planar_cfg):
    with pytest.raises(InputError, match="unknown NMPC solver"):
        NMPC(build_problem(planar_cfg), "snopt")


@pytest.mark.slow
def test_bench_quick_cli_tiny_budget(tmp_path, capsys):
    from rhnc.cli.main import main

    out = tmp_path / "bench"
    argv = [
        "bench",
        "--quick",
        "-o",
        str(out),
        "--steps",
        "30",
        "--samples",
        "12",
        "--duration",
        "0.4",
        "--seeds",
        "1",
        "--motions",
        "lissajous",
        "--solvers",
        "sqp-qrqp,ipopt",
        "--survey-duration",
        "0.2",
    ]
    assert main(argv) == 0
    data = json.loads((out / "bench.json").read_text())
    r = data["tasks"]["planar_track"]
    for key in ("suboptimality_median", "suboptimality_p95", "closed_loop_cost_ratio", "step_time_ratio"):
        assert np.isfinite(r[key])
    assert r["suboptimality_median"] >= 0.0  # J_opt is the optimum
    steps = round(0.4 / 0.02) + 1
    assert len(r["step_times_us"]["neural"]) == len(r["step_times_us"]["nmpc"]) == steps
    assert r["nmpc_solver"] in ("sqp-qrqp", "ipopt")
    for suffix in ("suboptimality", "step_time", "closed_loop_cost"):
        assert (out / f"planar_track_{suffix}.png").stat().st_size > 0


def test_bench_cli_rejects_unknown_solver(tmp_path):
    from rhnc.cli.main import main

    with pytest.raises(SystemExit) as exc:
        main(["bench", "-o", str(tmp_path), "--solvers", "snopt"])
    assert exc.value.code == 2
