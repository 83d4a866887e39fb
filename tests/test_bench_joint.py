"""The joint-space benchmark's pieces: closed-loop cost, solver survey, targets of the hard cases."""

from pathlib import Path

import numpy as np
import pytest

from rhnc.analysis.joint_benchmark import (
    PinvLaw,
    circle_target,
    hard_cases,
    joint_closed_loop_cost,
    model_loop_states,
    survey_joint_solvers,
)
from rhnc.baselines.nmpc.joint import JointNMPC
from rhnc.config import load_config, with_overrides
from rhnc.problems.joint import build_joint_problem

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


@pytest.fixture(scope="module")
def planar():
    return build_joint_problem(with_overrides(load_config(CONFIGS / "planar_joint.toml"), {"dynamics.horizon": 8}))


def test_closed_loop_cost_is_the_stage_cost_of_a_model_rollout(planar, rng):
    """On the model with a target at constant velocity, the cost rebuilt from joints, target and commands is the
    rollout's stage cost (the velocity by differences is then exact)."""
    p = planar
    q0 = np.array(p.arm.q_home)
    x0 = p.state(q0, 0.3 * p.u_max * rng.uniform(-1, 1, p.nq), np.array([0.02, -0.01]), np.array([0.05, 0.08]))
    us = p.u_max * rng.uniform(-1, 1, (p.horizon, p.nq))
    xs = [x0]
    for u in us:
        xs.append(p.step(xs[-1], u))
    xs = np.stack(xs)
    q, qd, e, _ = p.split(xs)
    target = e + p.arm.position(q)
    expected = p.rollout_cost(xs=xs, us=us) - p.terminal_cost(xs[-1])
    np.testing.assert_allclose(joint_closed_loop_cost(p, q, qd, target, us, p.dt), expected, rtol=1e-10)


def test_survey_keeps_the_fastest_correct_configuration(planar):
    target = circle_target(planar.arm, 0.2, planar.dt)
    states = model_loop_states(planar, JointNMPC(planar, "ipopt-ms", tol=1e-10), target)
    r = survey_joint_solvers(
        planar,
        states,
        ("ipopt-ms", "fatrop", "rti-hpipm"),
        tols=(1e-8,),
        correct_rtol=1e-6,
        budget_s=60.0,
        log=lambda s: None,
    )
    configs = r["configs"]
    assert configs["ipopt-ms tol=1e-08"]["correct"] and configs["fatrop tol=1e-08"]["correct"]
    assert not configs["rti-hpipm tol=1e-08"]["correct"]  # one iteration from rest is not the optimum
    assert configs["rti-hpipm tol=1e-08"]["max_cost_excess"] > 1e-4  # far from the 1e-6 of a converged solve
    fastest = min(("ipopt-ms", "fatrop"), key=lambda s: configs[f"{s} tol=1e-08"]["step_time_us_median"])
    assert r["fastest"] == {"solver": fastest, "tol": 1e-8}


def test_circle_and_hard_cases(planar):
    arm, dt = planar.arm, planar.dt
    c = circle_target(arm, 4.0, dt)
    np.testing.assert_allclose(np.linalg.norm(c - arm.workspace_center, axis=1), 0.03)
    np.testing.assert_allclose(c[0], c[-1], atol=1e-12)  # one period of 4 s
    cases = hard_cases(planar, 6.0, dt)
    q0 = cases["near_singular"]["q0"]
    smin = np.linalg.svd(arm.jacob0(q0), compute_uv=False)[-1]
    assert smin == pytest.approx(cases["near_singular"]["smallest_singular_value"])
    assert smin < 0.2 * np.linalg.svd(arm.jacob0(arm.q_home), compute_uv=False)[-1]
    far = cases["beyond_reach"]["target"]
    assert not arm.is_reachable(far[np.argmax(np.linalg.norm(far - arm.workspace_center, axis=1))])


def test_pinv_law_is_the_problem_reference_law(planar, rng):
    law = PinvLaw(planar)
    x = planar.state(np.array(planar.arm.q_home), np.zeros(2), np.array([0.01, 0.02]), np.zeros(2))
    np.testing.assert_allclose(law.control(x), planar.reference_rollout(x[None])[1][0, 0])


@pytest.mark.slow
def test_bench_cli_on_a_joint_task(tmp_path):
    """``rhnc bench`` on a joint-space controller: the Cartesian task's keys plus ``step_time_ratio_c``, finite,
    the per-sample optimum never worse than the networks, one step time per closed-loop step, the figures."""
    import dataclasses
    import json

    from rhnc.analysis.benchmark import BenchResult
    from rhnc.cli.main import main
    from rhnc.policy.files import save_controller
    from rhnc.training.trainer import train

    cfg = with_overrides(
        load_config(CONFIGS / "planar_joint.toml"),
        {
            "dynamics.horizon": 8,
            "policy.hidden": 8,
            "train.steps": 30,
            "train.batch": 32,
            "train.eval_every": 30,
            "train.validation": 64,
        },
    )
    path = save_controller(tmp_path / "small.npz", train(cfg))
    out = tmp_path / "bench"
    argv = ["bench", "--quick", "--controller", str(path), "-o", str(out), "--samples", "6", "--duration", "0.4"]
    argv += ["--seeds", "1", "--motions", "lissajous", "--solvers", "ipopt-ms", "--survey-duration", "0.2"]
    assert main(argv) == 0
    r = json.loads((out / "bench.json").read_text())["tasks"]["planar_joint"]
    assert {f.name for f in dataclasses.fields(BenchResult)} - {"step_time_ratio_ipopt"} <= set(r)
    for key in ("closed_loop_cost_ratio", "step_time_ratio", "step_time_ratio_c"):
        assert np.isfinite(r[key]) and r[key] > 0
    assert (
        np.isfinite(r["suboptimality_median"]) and r["suboptimality"]["min"] >= -1e-9
    )  # J_opt is started from the networks' own rollout too
    assert r["nmpc_solver"] == "ipopt-ms"
    steps = round(0.4 / cfg.dynamics.dt) + 1
    assert len(r["step_times_us"]["neural"]) == len(r["step_times_us"]["nmpc"]) == steps
    for suffix in ("suboptimality", "step_time", "closed_loop_cost"):
        assert (out / f"planar_joint_{suffix}.png").stat().st_size > 0
