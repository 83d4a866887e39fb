"""The browser's session (``rhnc.web.session``): the loop of ``rhnc track``, stepped by the server, bit for bit."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from rhnc.errors import InputError, RhncError
from rhnc.online.loop import simulate

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def served(small_controller_file, tmp_path_factory):
    from rhnc.web.session import load_served

    path = shutil.copy(small_controller_file, tmp_path_factory.mktemp("session") / "planar.npz")
    return load_served([path])


def _target(arm, rows: int, dt: float) -> np.ndarray:
    """A path that leaves the reachable set (the nearest-point projection acts) and jumps once."""
    c, r, t = arm.workspace_center, arm.workspace_radius, dt * np.arange(rows)
    p = c + np.stack([2.2 * r * np.sin(0.9 * t), 2.0 * r * np.sin(1.3 * t + 0.4)], axis=1)
    p[rows // 2 :] += 0.3 * r
    return p


def _drive(session, target: np.ndarray) -> dict[str, np.ndarray]:
    rows = []
    for p in target:
        session.set_target(p)
        rows += session.step()
    return {k: np.array([r[k] for r in rows]) for k in ("t", "ee", "q", "qd", "u", "estimate", "measured")}


@pytest.mark.parametrize("noise_mm", [0.0, 1.0])
def test_session_rows_are_simulate_rows(served, noise_mm):
    """Same target sequence, same seeds: the session's rows are simulate's (the last row's command aside:
    simulate computes it without sending it)."""
    from rhnc.web.session import Session

    sv = served[0]
    target = _target(sv.arm, 301, sv.cfg.dynamics.dt)
    s = Session(served)
    s.configure(noise_mm=noise_mm)
    got = _drive(s, target)
    run = simulate(sv.controller, sv.arm, sv.cfg, target, measurement_noise=1e-3 * noise_mm)
    for key, want in (("t", run.t), ("ee", run.ee), ("q", run.q), ("qd", run.qd), ("estimate", run.target_estimate)):
        np.testing.assert_allclose(got[key], want, rtol=0, atol=1e-15, err_msg=key)
    np.testing.assert_allclose(got["measured"], run.target_measured, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(got["u"][:-1], run.u[:-1])
    assert np.abs(run.target_estimate - target).max() > 0.01  # the projection did act


def test_a_joint_space_panda_session_is_simulate_and_tracks(panda_joint_file):
    """The joint-space Panda (untrained residual networks: the damped-least-squares law), a 3-D target that
    leaves its ball: the session's rows are simulate's, and the hand follows the target."""
    from rhnc.web.session import Session, load_served

    (sv,) = load_served([panda_joint_file])
    ctrl, arm, dt = sv.controller, sv.arm, sv.cfg.dynamics.dt
    x = np.random.default_rng(0).normal(0.0, 0.3, (4, ctrl.n))
    np.testing.assert_array_equal(ctrl.control(x), np.clip(ctrl.residual.law(x), -ctrl.u_max, ctrl.u_max))
    t = dt * np.arange(201)
    c, r = arm.workspace_center, arm.workspace_radius
    target = c + r * np.stack([1.2 * np.cos(1.1 * t), 0.8 * np.sin(1.1 * t), 0.5 * np.sin(1.7 * t)], axis=1)
    got = _drive(Session([sv]), target)
    run = simulate(ctrl, arm, sv.cfg, target, measurement_noise=0.0)
    for key, want in (("t", run.t), ("ee", run.ee), ("q", run.q), ("qd", run.qd), ("estimate", run.target_estimate)):
        np.testing.assert_allclose(got[key], want, rtol=0, atol=1e-15, err_msg=key)
    np.testing.assert_array_equal(got["u"][:-1], run.u[:-1])
    late = np.linalg.norm(got["ee"][100:] - got["estimate"][100:], axis=1)
    assert late.max() < 0.02, late.max()  # it tracks: 7.7 mm at most, on a target swinging +-0.24 m


def test_reset_repeats_the_run_and_a_fault_changes_it(served):
    from rhnc.web.session import Session

    sv = served[0]
    target = _target(sv.arm, 101, sv.cfg.dynamics.dt)
    s = Session(served)
    first = _drive(s, target)
    s.reset()
    np.testing.assert_array_equal(_drive(s, target)["q"], first["q"])
    s.reset()
    s.configure(extra_delay_steps=3)
    delayed = _drive(s, target)
    run = simulate(sv.controller, sv.arm, s.cfg, target, measurement_noise=0.0)  # the config with the fault
    assert s.cfg.faults.extra_delay_steps == 3
    np.testing.assert_allclose(delayed["q"], run.q, rtol=0, atol=1e-15)
    assert np.abs(delayed["q"] - first["q"]).max() > 1e-3


def test_plan_starts_at_the_end_effector_and_ends_near_a_still_target(served):
    """The plan is rolled out over PLAN_EVERY steps from the state of the first; it starts where the end
    effector was then (e_p = goal - p) and closes in on the target."""
    from rhnc.web.session import PLAN_EVERY, Session

    s = Session(served)
    arm = s.arm
    goal = arm.workspace_center + np.array([0.3, -0.2]) * arm.workspace_radius
    s.set_target(goal)
    rows = s.step(PLAN_EVERY)
    while s.plan_step < 0:  # fewer stages per step when the machine is slow (PLAN_BUDGET)
        rows += s.step()
    assert s.plan_step >= PLAN_EVERY - 1 and s.state()["plan"] is not None
    plan = np.array(s.state()["plan"])
    assert plan.shape == (s.current.controller.stages + 1, 2)
    np.testing.assert_allclose(plan[0], rows[0]["ee"], atol=1e-12)
    assert np.linalg.norm(plan[-1] - goal) < 0.3 * np.linalg.norm(plan[0] - goal)
    first = s.plan_step
    rows = s.step(first + 1)
    assert s.plan_step > first  # the next one


def test_scripted_motion_and_camera_rate(served):
    from rhnc.web.session import Session

    s = Session(served)
    s.configure(motion="lissajous", camera_hz=10.0)
    rows = s.step(20)
    targets = np.array([r["target"] for r in rows])
    assert np.linalg.norm(np.diff(targets, axis=0), axis=1).min() > 0  # the script moves the target
    seen = [r["measured"] is not None for r in rows]
    assert seen == [k % 5 == 0 for k in range(20)]  # 10 Hz of 50 Hz: every fifth step measured


@pytest.mark.parametrize(
    "change, match",
    [
        ({"nope": 1}, "unknown setting 'nope'"),
        ({"noise_mm": float("nan")}, "finite number"),
        ({"noise_mm": 10**400}, "finite number"),
        ({"noise_mm": True}, "finite number"),
        ({"noise_mm": 50}, "0-20 mm"),
        ({"extra_delay_steps": 2.5}, "whole number"),
        ({"extra_delay_steps": 99}, "extra_delay_steps"),
        ({"motion": "teleport"}, "motion: expected"),
        ({"plant": "magic"}, "plant: expected"),
        ({"paused": "yes"}, "true or false"),
        ({"camera_hz": 0.5}, "camera_hz"),
        ({"controller": "other"}, "no controller 'other'"),
        ({"jitter": 0.9}, "jitter"),
    ],
)
def test_bad_settings_are_refused_and_change_nothing(served, change, match):
    from rhnc.web.session import Session

    s = Session(served)
    before, cfg = dict(s.settings), s.cfg
    with pytest.raises(RhncError, match=match):
        s.configure(**{"camera_hz": 10.0, **change})  # a good change alongside is not applied either
    assert s.settings == before and s.cfg is cfg


@pytest.mark.parametrize("p", [[0.1], [0.1, 0.2, 0.3], [np.nan, 0.1], [np.inf, 0.0], [1e6, 0.0]])
def test_bad_targets_are_refused(served, p):
    from rhnc.web.session import Session

    s = Session(served)
    before = s.target.copy()
    with pytest.raises(InputError, match="target"):
        s.set_target(p)
    np.testing.assert_array_equal(s.target, before)


def test_minimum_jerk_is_refused_and_names_are_unique(served, small_controller_file, tmp_path):
    from rhnc.config import load_config
    from rhnc.policy.files import expected_shapes, save_controller
    from rhnc.policy.record import Trained
    from rhnc.web.session import load_served

    names = [s.name for s in load_served([shutil.copy(small_controller_file, tmp_path / "a b.npz")] * 2)]
    assert names == ["a_b", "a_b-2"]
    cfg = load_config(ROOT / "configs/planar_minjerk.toml")  # untrained (ones): only its task matters here
    arrays = {k: np.ones(shape) for k, shape in expected_shapes(cfg).items()}
    mj = save_controller(
        tmp_path / "mj.npz",
        Trained(config=cfg, params=arrays, scale=arrays.pop("scale"), u_max=arrays.pop("u_max", np.ones(cfg.nc))),
    )
    with pytest.raises(InputError, match="minimum-jerk"):
        load_served([str(mj)])
