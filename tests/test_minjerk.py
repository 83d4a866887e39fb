"""Minimum-jerk reaching: closed form, finite-horizon stage rollout, joint mapping, ``rhnc minjerk``."""

import csv
import json

import numpy as np
import pytest

from conftest import ROOT
from rhnc.analysis.reaching import compare, joint_trajectory, reach
from rhnc.arms import icub_left_arm, planar_arm
from rhnc.baselines.lq import lq_from_problem
from rhnc.baselines.minjerk import minimum_jerk, minimum_jerk_cost
from rhnc.cli.main import main
from rhnc.config import load_config, with_overrides
from rhnc.errors import InputError
from rhnc.policy.files import save_controller
from rhnc.policy.record import Trained
from rhnc.policy.runtime import Controller, load
from rhnc.problems.cartesian import build_problem
from rhnc.problems.rollout import rollout

MINJERK = ROOT / "configs" / "planar_minjerk.toml"
START, GOAL = np.array([0.16, -0.04]), np.array([0.08, 0.17])


@pytest.fixture(scope="module")
def minjerk_cfg():
    return load_config(MINJERK)


def riccati_trained(cfg):
    """Stage networks that reproduce the Riccati law ``u_t = -K_t x`` to ~1e-8.

    ``U tanh(W2 tanh(eps x))`` with ``W2 = -K_t / (eps U)`` is ``-K_t x`` up to
    relative terms of order ``eps^2 |x|^2`` and ``(K_t x / U)^2``: an independent
    reference for the stage indexing and everything downstream of the networks.
    """
    problem = build_problem(cfg)
    lq = lq_from_problem(problem)
    T, n, eps, U = problem.horizon, problem.n, 1e-5, cfg.bounds.u_max
    params = {
        "W1": np.tile(eps * np.eye(n), (T, 1, 1)),
        "b1": np.zeros((T, n)),
        "W2": -lq.K / (eps * U),
        "b2": np.zeros((T, problem.m)),
    }
    return Trained(
        config=cfg,
        params=params,
        scale=np.ones((T, n)),
        u_max=np.full(problem.m, U),
        steps_done=1,
        reference_cost=0.0,
        history={"step": [1], "train_cost": [0.0], "val_cost": [0.0], "time_s": [0.0]},
    )


@pytest.fixture(scope="module")
def riccati_file(minjerk_cfg, tmp_path_factory):
    """A controller file of :func:`riccati_trained` on the planar minimum-jerk task."""
    cfg = with_overrides(minjerk_cfg, {"policy.hidden": 6, "bounds.u_max": 1.0e7})
    return save_controller(tmp_path_factory.mktemp("mj") / "riccati.npz", riccati_trained(cfg))


def test_reach_on_the_icub_arm(minjerk_cfg):
    """The 3-D arm reaches too: the networks give the Riccati movement, the joints follow it within the limits."""
    cfg = with_overrides(minjerk_cfg, {"task.arm": "icub", "policy.hidden": 9, "bounds.u_max": 1.0e7})
    arm = icub_left_arm()
    start = arm.workspace_center + np.array([0.03, -0.02, 0.0])
    goal = arm.workspace_center + np.array([-0.03, 0.03, 0.02])
    r = reach(Controller.from_trained(riccati_trained(cfg)), start, goal, arm)
    assert abs(r.metrics["suboptimality"]) < 1e-9 and r.metrics["rms_dev_optimum_m"] < 1e-9
    assert r.metrics["joint_path_error_max_m"] < 1e-3
    np.testing.assert_allclose(r.ee_p[[0, -1]], np.stack([start, goal]), atol=5e-4)
    assert np.all(r.q >= arm.q_min - 1e-9) and np.all(r.q <= arm.q_max + 1e-9)
    with pytest.raises(InputError, match="outside the arm's reachable workspace"):
        reach(Controller.from_trained(riccati_trained(cfg)), start, start + np.array([1.0, 0.0, 0.0]), arm)


def test_closed_form_boundary_conditions_and_peak_speed():
    D, t = 1.3, np.linspace(0.0, 1.3, 1301)
    m = minimum_jerk(t, START, GOAL, D)
    d = GOAL - START
    np.testing.assert_allclose(m.p[0], START, atol=1e-15)
    np.testing.assert_allclose(m.p[-1], GOAL, atol=1e-15)
    for arr in (m.v, m.a):
        np.testing.assert_allclose(arr[[0, -1]], 0.0, atol=1e-12)
    speed = np.linalg.norm(m.v, axis=1)
    assert np.argmax(speed) == 650  # s = 1/2
    np.testing.assert_allclose(speed.max(), 1.875 * np.linalg.norm(d) / D, rtol=1e-12)
    # a straight line from start to goal
    along = (m.p - START) @ d / (d @ d)
    np.testing.assert_allclose(m.p, START + along[:, None] * d, atol=1e-14)


def test_closed_form_derivatives_and_cost():
    D, h = 0.8, 1e-5
    t = np.linspace(0.05, 0.75, 15)
    m, mp, mm = (minimum_jerk(t + s, START, GOAL, D) for s in (0.0, h, -h))
    for f, df in ((mp.p - mm.p, m.v), (mp.v - mm.v, m.a), (mp.a - mm.a, m.j)):
        np.testing.assert_allclose(f / (2 * h), df, rtol=1e-6, atol=1e-9)
    tq = np.linspace(0.0, D, 200001)
    jerk2 = np.sum(minimum_jerk(tq, START, GOAL, D).j ** 2, axis=1)
    integral = np.sum(0.5 * (jerk2[1:] + jerk2[:-1]) * np.diff(tq))
    np.testing.assert_allclose(integral, minimum_jerk_cost(np.linalg.norm(GOAL - START), D), rtol=1e-8)
    outside = minimum_jerk(np.array([-0.5, D + 0.5]), START, GOAL, D)
    np.testing.assert_allclose(outside.p, np.stack([START, GOAL]))
    assert not np.any(outside.v) and not np.any(outside.a) and not np.any(outside.j)


def test_rollout_applies_every_stage_in_turn(riccati_file, rng):
    ctrl = load(riccati_file)
    problem = build_problem(ctrl.config)
    lq = lq_from_problem(problem)
    x0 = np.concatenate([rng.uniform(-0.2, 0.2, (64, 2)), np.zeros((64, 4))], axis=1)
    xs, us = rollout(problem.step, ctrl.policy, x0, problem.horizon)
    xo, uo = lq.rollout(x0)
    assert xs.shape == (64, problem.horizon + 1, problem.n) and us.shape == (64, problem.horizon, problem.m)
    np.testing.assert_allclose(us, uo, rtol=1e-7, atol=1e-9)
    np.testing.assert_allclose(xs, xo, rtol=1e-7, atol=1e-9)
    # stage 0's law used throughout (the receding-horizon one) is a different, worse movement
    x_rh = [x0]
    for _ in range(problem.horizon):
        x_rh.append(problem.step(x_rh[-1], ctrl.control(x_rh[-1])))
    assert np.abs(np.stack(x_rh, 1) - xo).max() > 1e-2


def test_compare_against_independent_references(riccati_file):
    ctrl = load(riccati_file)
    problem = build_problem(ctrl.config)
    d = np.array([[0.1, -0.05], [0.02, 0.0]])
    res = compare(ctrl, problem, np.concatenate([d, np.zeros((2, 4))], axis=1))
    np.testing.assert_allclose(res.amplitude_m, np.linalg.norm(d, axis=1))
    np.testing.assert_allclose(res.suboptimality, 0.0, atol=1e-9)
    np.testing.assert_allclose(res.rms_dev_optimum_m, 0.0, atol=1e-9)
    # the exact optimum of the penalised 50-step problem lies within 0.1% of the amplitude of the closed form
    rel = res.rms_dev_closed_form_m / res.amplitude_m
    assert np.all(rel < 1e-3) and np.all(rel > 1e-6)
    np.testing.assert_allclose(res.optimum_rms_dev_closed_form_m, res.rms_dev_closed_form_m, rtol=1e-6)
    np.testing.assert_allclose(res.closed_form_cost, 720 * res.amplitude_m**2, rtol=1e-12)
    np.testing.assert_allclose(res.optimal_cost, res.closed_form_cost, rtol=2e-2)
    assert np.all(np.abs(res.peak_speed_error) < 2e-3)


def test_joint_trajectory_follows_the_path():
    arm = planar_arm()
    t = np.linspace(0.0, 1.0, 51)
    m = minimum_jerk(t, START, GOAL, 1.0)
    q, qd = joint_trajectory(arm, m.p, m.v, 0.02)
    fk = np.array([arm.position(qk) for qk in q])
    assert np.abs(fk - m.p).max() < 1e-4
    assert np.all(q >= arm.q_min) and np.all(q <= arm.q_max)
    for k in (0, 10, 25, 40):
        np.testing.assert_allclose(arm.jacob0(q[k]) @ qd[k], m.v[k], atol=1e-9)


def _read_csv(path):
    with open(path) as fh:
        rows = list(csv.reader(fh))
    return rows[0], np.array(rows[1:], dtype=float)


def test_cli_minjerk_writes_trajectory_metrics_and_figure(riccati_file, tmp_path):
    out = tmp_path / "run"
    assert main(["minjerk", str(riccati_file), "--start", "0.16,-0.04", "--goal", "0.08,0.17", "-o", str(out)]) == 0
    header, data = _read_csv(out / "trajectory.csv")
    assert header[:9] == ["t", "ee_x", "ee_y", "ee_vx", "ee_vy", "ref_x", "ref_y", "opt_x", "opt_y"]
    assert {"q1", "q2", "qd1", "qd2"} <= set(header)
    col = {name: data[:, i] for i, name in enumerate(header)}
    t = col["t"]
    np.testing.assert_allclose(t, 0.02 * np.arange(51), atol=1e-12)
    ref = minimum_jerk(t, START, GOAL, 1.0)  # an independent closed form
    ee = np.stack([col["ee_x"], col["ee_y"]], 1)
    np.testing.assert_allclose(np.stack([col["ref_x"], col["ref_y"]], 1), ref.p, atol=1e-12)
    np.testing.assert_allclose(ee[[0, -1]], np.stack([START, GOAL]), atol=5e-4)  # terminal penalty
    metrics = json.loads((out / "metrics.json").read_text())
    for key in (
        "cost",
        "optimal_cost",
        "suboptimality",
        "rms_dev_closed_form_m",
        "rms_dev_optimum_m",
        "amplitude_m",
        "peak_speed_error",
    ):
        assert np.isfinite(metrics[key])
    rms = np.sqrt(np.mean(np.sum((ee - ref.p) ** 2, axis=1)))
    np.testing.assert_allclose(metrics["rms_dev_closed_form_m"], rms, rtol=1e-6)
    np.testing.assert_allclose(metrics["amplitude_m"], np.linalg.norm(GOAL - START))
    arm = planar_arm()
    fk = np.array([arm.position(q) for q in np.stack([col["q1"], col["q2"]], 1)])
    assert np.abs(fk - ee).max() < 1e-4
    assert (out / "minjerk.png").stat().st_size > 10000


def test_reach_matches_cli_metrics_definition(riccati_file):
    r = reach(load(riccati_file), START, GOAL)
    m = r.metrics
    np.testing.assert_allclose(m["rms_dev_optimum_m"], np.sqrt(np.mean(np.sum((r.ee_p - r.opt_p) ** 2, 1))), atol=1e-12)
    np.testing.assert_allclose(m["peak_speed_closed_form_m_s"], 1.875 * np.linalg.norm(GOAL - START), rtol=1e-12)


@pytest.mark.parametrize(
    "args, message",
    [
        (["--start", "0.5,0.5", "--goal", "0.08,0.17"], "outside the arm's reachable workspace"),
        (["--start", "0.16,-0.04", "--goal", "0.16,-0.04"], "coincide"),
        (["--start", "0.16,-0.04,0.1", "--goal", "0.08,0.17"], "must have 2 coordinates"),
    ],
)
def test_cli_minjerk_refuses_bad_points(riccati_file, tmp_path, capsys, args, message):
    assert main(["minjerk", str(riccati_file), *args, "-o", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("rhnc: error:") and message in err and "\n" not in err


def test_cli_minjerk_refuses_a_tracking_controller(small_controller_file, tmp_path, capsys):
    assert (
        main(
            [
                "minjerk",
                str(small_controller_file),
                "--start",
                "0.16,-0.04",
                "--goal",
                "0.08,0.17",
                "-o",
                str(tmp_path / "x"),
            ]
        )
        == 2
    )
    assert "cost.kind = 'minjerk'" in capsys.readouterr().err


def test_cli_minjerk_rejects_malformed_point(riccati_file, tmp_path):
    with pytest.raises(SystemExit) as exc:
        main(["minjerk", str(riccati_file), "--start", "a,b", "--goal", "0.08,0.17", "-o", str(tmp_path / "x")])
    assert exc.value.code == 2


def test_cli_minjerk_accepts_negative_coordinates():
    from rhnc.cli.main import build_parser

    args = build_parser().parse_args(["minjerk", "f.npz", "--start", "-0.02,0.25", "--goal", "-1e-2,-0.1", "-o", "x"])
    assert args.start == (-0.02, 0.25) and args.goal == (-0.01, -0.1)
