"""The benchmark's pieces: closed-loop cost, solver survey, targets of the hard cases, the pseudo-inverse baseline
and the typed result of both task spaces."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from rhnc.analysis.bench import BenchResult, joint_closed_loop_cost
from rhnc.analysis.bench.cases import hard_cases
from rhnc.analysis.bench.loops import PinvLaw
from rhnc.analysis.bench.survey import model_loop_states, survey_joint_solvers
from rhnc.baselines.nmpc.joint import JointNMPC
from rhnc.config import load_config, with_overrides
from rhnc.online.targets import circle_target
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
    cases = hard_cases(arm, 6.0, dt)
    q0 = cases["near_singular"]["q0"]
    smin = np.linalg.svd(arm.jacob0(q0), compute_uv=False)[-1]
    assert smin == pytest.approx(cases["near_singular"]["smallest_singular_value"])
    assert smin < 0.2 * np.linalg.svd(arm.jacob0(arm.q_home), compute_uv=False)[-1]
    far = cases["beyond_reach"]["target"]
    assert not arm.is_reachable(far[np.argmax(np.linalg.norm(far - arm.workspace_center, axis=1))])


def _jacobian_fd(arm, q: np.ndarray, h: float = 1e-6) -> np.ndarray:
    """The position Jacobian by central differences of the forward kinematics (not the arm's own ``jacob0``)."""
    cols = [(arm.position(q + h * d) - arm.position(q - h * d)) / (2 * h) for d in np.eye(len(q))]
    return np.stack(cols, axis=1)


def _damped_least_squares(J: np.ndarray, v: np.ndarray, damping: float) -> np.ndarray:
    """``argmin |J u - v|^2 + damping^2 |u|^2``, by a least-squares solve of the stacked system."""
    A = np.vstack([J, damping * np.eye(J.shape[1])])
    return np.linalg.lstsq(A, np.concatenate([v, np.zeros(J.shape[1])]), rcond=None)[0]


@pytest.mark.parametrize("error", [(0.005, 0.004), (0.3, -0.4)])
def test_pinv_law_is_the_clipped_damped_least_squares_command(planar, error):
    """The 'pinv' baseline against an oracle built apart: the damped least-squares solution for the velocity
    ``gain e + w`` on a finite-difference Jacobian, clipped to the command bound (a small error: inside it;
    a large one: on it). Home pose, at rest: the joint-limit margins are far."""
    q = np.array(planar.arm.q_home, float)
    e, w = np.array(error), np.array([0.01, -0.005])
    x = planar.state(q, np.zeros(planar.nq), e, w)
    law = PinvLaw(planar)
    u_free = _damped_least_squares(_jacobian_fd(planar.arm, q), law.gain * e + w, 0.01)
    U = np.asarray(planar.u_max, float)
    expected = np.clip(u_free, -U, U)
    assert (np.abs(u_free) < U).all() if error[0] < 0.1 else (np.abs(u_free) > U).any()  # both regimes are met
    np.testing.assert_allclose(law.control(x), expected, rtol=1e-6, atol=1e-9)


def _record(space: str) -> BenchResult:
    """A result with placeholder values: the keys are the point."""
    common = dict(
        task="t",
        space=space,
        nmpc_solver="ipopt",
        nmpc_tol=1e-8,
        nmpc_ipopt={"solver": "ipopt", "tol": 1e-8},
        options={},
        suboptimality_median=0.1,
        suboptimality_p95=0.2,
        suboptimality_worst=0.3,
        suboptimality_mean_ratio=0.1,
        closed_loop_cost_ratio=1.0,
        closed_loop_cost_ratio_runs={"median": 1.0, "min": 1.0, "max": 1.0},
        step_time_ratio=10.0,
        step_time_ratio_ipopt=None,
        closed_loop={},
        suboptimality={},
        survey={},
        step_times_us={},
    )
    if space == "cartesian":
        return BenchResult(**common, closed_loop_cost_ratio_pd=1.1)
    return BenchResult(
        **common,
        closed_loop_cost_ratio_pinv=1.2,
        closed_loop_cost_ratio_by_plant={"kinematic": {"neural": 1.0}},
        step_time_ratio_c=None,
        c_step_time_us=None,
        cases={},
    )


SHARED = {
    "task",
    "space",
    "nmpc_solver",
    "nmpc_tol",
    "nmpc_ipopt",
    "options",
    "suboptimality_median",
    "suboptimality_p95",
    "suboptimality_worst",
    "suboptimality_mean_ratio",
    "closed_loop_cost_ratio",
    "closed_loop_cost_ratio_runs",
    "step_time_ratio",
    "closed_loop",
    "suboptimality",
    "survey",
    "step_times_us",
}


def test_result_keys_of_both_spaces():
    """Each baseline under its own key: the Cartesian PD law as ``_pd``, the joint pseudo-inverse law as
    ``_pinv``; the joint-only records only in a joint result; ``step_time_ratio_ipopt`` only when measured,
    ``step_time_ratio_c`` always in a joint result (``None``: no C compiler)."""
    cart, joint = _record("cartesian").to_dict(), _record("joint").to_dict()
    assert set(cart) == SHARED | {"closed_loop_cost_ratio_pd"}
    joint_only = {"closed_loop_cost_ratio_by_plant", "step_time_ratio_c", "c_step_time_us", "cases"}
    assert set(joint) == SHARED | {"closed_loop_cost_ratio_pinv"} | joint_only
    assert set(BenchResult.keys("cartesian")) == set(cart) | {"step_time_ratio_ipopt"}
    with_ipopt = dataclasses.replace(_record("joint"), step_time_ratio_ipopt=30.0).to_dict()
    assert with_ipopt["step_time_ratio_ipopt"] == 30.0 and with_ipopt["closed_loop_cost_ratio_pinv"] == 1.2
    with pytest.raises(ValueError, match="space"):
        dataclasses.replace(_record("joint"), space="task")


@pytest.mark.slow
def test_bench_cli_on_a_joint_task(tmp_path):
    """``rhnc bench`` on a joint-space controller: the joint result's keys (``step_time_ratio_c``, the pinv law's
    ratio), finite,
    the per-sample optimum never worse than the networks, one step time per closed-loop step, the figures."""
    import json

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
    assert set(r) == BenchResult.keys("joint") - {"step_time_ratio_ipopt"} | {"training"}
    assert set(r["closed_loop"]["summary"]["kinematic"]) == {"neural", "nmpc", "pinv"}  # the baseline's own key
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
