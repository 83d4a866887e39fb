"""The iCub left arm: FK against an independent iKin-convention chain, Jacobians, constraints, workspace, 3-D runs."""

import csv
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import ROOT
from rhnc.arms import icub_left_arm
from rhnc.arms.resolved_rate import JointConstraints
from rhnc.config import load_config, with_overrides
from rhnc.factory import make_arm
from rhnc.problems.cartesian import build_problem

# iKin iCubArm("left") v1 (iCub's iKin library, iKinFwd.cpp), typed again independently: a, d [m], alpha, offset [deg].
IKIN_LEFT = [
    (0.032, 0, 90, 0),
    (0, -0.0055, 90, -90),
    (0.0233647, -0.1433, -90, 105),
    (0, 0.10774, -90, 90),
    (0, 0, 90, -90),
    (0.015, 0.15228, -90, 75),
    (-0.015, 0, 90, 0),
    (0, 0.1373, 90, -90),
    (0, 0, 90, 90),
    (0.0625, -0.016, 0, 0),
]
IKIN_H0 = np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1.0]])


def _hom(rot: Rotation, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = rot.as_matrix(), t
    return T


def ikin_fkine(q_arm: np.ndarray, links: int = 10) -> np.ndarray:
    """iKin's convention: H0 * prod_i Rz(theta_i + offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i), torso angles 0."""
    theta = np.concatenate([np.zeros(3), q_arm])
    T = IKIN_H0.copy()
    for i in range(links):
        a, d, alpha, offset = IKIN_LEFT[i]
        T = (
            T
            @ _hom(Rotation.from_euler("z", np.radians(offset) + theta[i]))
            @ _hom(Rotation.identity(), (0, 0, d))
            @ _hom(Rotation.identity(), (a, 0, 0))
            @ _hom(Rotation.from_euler("x", alpha, degrees=True))
        )
    return T


@pytest.fixture(scope="module")
def palm():
    return icub_left_arm("palm")


@pytest.fixture(scope="module")
def wrist():
    return icub_left_arm("wrist")


def test_limits_are_the_table_and_home_is_feasible(palm):
    np.testing.assert_allclose(np.degrees(palm.q_min), [-95.5, 0, -37, 5.5, -50, -65, -25])
    np.testing.assert_allclose(np.degrees(palm.q_max), [5, 160.8, 100, 106, 50, 10, 25])
    cons = JointConstraints.of_arm(palm)
    g = cons.G @ palm.q_home
    margin = np.minimum(g - cons.lo, cons.hi - g) / np.linalg.norm(cons.G, axis=1)
    assert margin.min() > np.radians(5.0)
    assert make_arm("icub", end_effector="wrist").end_effector == "wrist"


@pytest.mark.parametrize("ee, links", [("palm", 10), ("wrist", 8)])
def test_fkine_matches_the_ikin_convention(ee, links, rng):
    arm = icub_left_arm(ee)
    for q in np.vstack([rng.uniform(arm.q_min, arm.q_max, (25, 7)), rng.uniform(-np.pi, np.pi, (5, 7))]):
        np.testing.assert_allclose(arm.fkine(q), ikin_fkine(q, links), atol=1e-13)


def test_palm_at_zero_hangs_below_the_shoulder(palm):
    # Arm stretched down (shoulder roll 0, elbow 0): the palm lies below the shoulder by upper arm + forearm + hand.
    shoulder = palm.link_points(np.zeros(7))[5]
    drop = shoulder[2] - palm.position(np.zeros(7))[2]
    assert drop == pytest.approx(0.15228 + 0.1373 + 0.0625, abs=1e-12)


@pytest.mark.parametrize("ee", ["palm", "wrist"])
def test_jacobian_against_central_differences_and_autodiff(ee, rng):
    arm, h = icub_left_arm(ee), 1e-6
    for q in rng.uniform(arm.q_min, arm.q_max, (5, 7)):
        num = np.stack([(arm.position(q + h * e) - arm.position(q - h * e)) / (2 * h) for e in np.eye(7)], axis=1)
        np.testing.assert_allclose(arm.jacob0(q), num, atol=1e-9)
        np.testing.assert_allclose(jax.jacfwd(arm.position)(jnp.asarray(q)), arm.jacob0(q), atol=1e-13)


def test_wrist_moves_with_the_first_four_joints_only(wrist, rng):
    q = rng.uniform(wrist.q_min, wrist.q_max, 7)
    np.testing.assert_allclose(wrist.jacob0(q)[:, 4:], 0.0, atol=1e-15)
    q2 = q.copy()
    q2[4:] = rng.uniform(wrist.q_min[4:], wrist.q_max[4:])
    np.testing.assert_allclose(wrist.position(q2), wrist.position(q), atol=1e-15)
    # The palm moves with all seven; the wrist joints turn it about the wrist centre (rank 2, no radial motion).
    J = icub_left_arm("palm").jacob0(q)
    assert np.linalg.norm(J, axis=0).min() > 1e-3 and np.linalg.matrix_rank(J[:, 4:], tol=1e-9) == 2


def test_sampled_joints_are_feasible_and_spread(palm):
    q = np.asarray(jax.jit(lambda k: palm.sample_joints(k, 4000))(jax.random.PRNGKey(3)))
    assert np.all(palm.feasible(q))
    assert JointConstraints.of_arm(palm).violation(q).max() == 0.0
    span = (q.max(0) - q.min(0)) / (palm.q_max - palm.q_min)
    assert span.min() > 0.55  # roll is cut to <= 100 deg of 160.8 by the abduction cable constraint
    assert len(np.unique(q[:, 0])) == len(q)


@pytest.mark.parametrize("ee", ["palm", "wrist"])
def test_workspace_ball_is_reachable(ee, rng):
    arm = icub_left_arm(ee)
    cons = JointConstraints.of_arm(arm)
    for _ in range(12):
        d = rng.normal(size=3)
        p = arm.workspace_center + arm.workspace_radius * rng.uniform(0.9, 1.0) * d / np.linalg.norm(d)
        res = arm.ik(p)
        assert res.success and res.error == pytest.approx(np.linalg.norm(arm.position(res.q) - p))
        assert np.linalg.norm(arm.position(res.q) - p) < 1e-6
        assert cons.violation(res.q).max() < 1e-9


def test_project_reachable_is_reachable_and_no_farther_than_any_sample(palm, rng):
    qs = np.asarray(palm.sample_joints(jax.random.PRNGKey(11), 20000))
    pts = palm.position(qs)
    reach_q = rng.uniform(palm.q_min, palm.q_max, (40, 7))
    reach_q = reach_q[palm.feasible(reach_q)][:5]
    for p in [np.array([-0.6, -0.2, 0.1]), np.array([0.2, 0.3, 0.5]), np.array([-0.05, -0.11, 0.17])]:
        proj = palm.project_reachable(p)
        assert np.linalg.norm(proj - p) <= np.min(np.linalg.norm(pts - p, axis=1)) + 1e-9
        np.testing.assert_allclose(palm.project_reachable(proj), proj, atol=1e-6)  # a reachable point
    for q in reach_q:  # reachable points come back unchanged
        p = palm.position(q)
        np.testing.assert_array_equal(palm.project_reachable(p), p)


def test_sampler_draws_errors_between_reachable_points():
    cfg = load_config(ROOT / "configs/icub_track.toml")
    problem = build_problem(cfg)
    x0 = np.asarray(jax.jit(lambda k: problem.sample_x0(k, 2000))(jax.random.PRNGKey(0)))
    assert x0.shape == (2000, 9) and problem.n == 9 and problem.m == 3  # (e_p, e_v, target acceleration)
    # The reachable set lies within the full arm length of the shoulder, so errors are within twice that.
    assert np.linalg.norm(x0[:, :3], axis=1).max() <= 2 * (0.10774 + 0.15228 + 0.1373 + 0.0625 + 0.03)
    assert np.linalg.norm(x0[:, 3:6], axis=1).max() <= cfg.sampling.ee_speed_max + cfg.sampling.target_speed_max
    assert np.linalg.norm(x0[:, 6:], axis=1).max() <= cfg.sampling.target_accel_max + 1e-9


@pytest.fixture(scope="module")
def icub_controller(tmp_path_factory):
    from rhnc.policy.files import save_controller
    from rhnc.training.trainer import train

    cfg = with_overrides(
        load_config(ROOT / "configs/icub_track.toml"),
        {"train.steps": 200, "train.batch": 64, "train.eval_every": 100, "train.validation": 256},
    )
    return save_controller(tmp_path_factory.mktemp("icub") / "icub.npz", train(cfg))


@pytest.mark.parametrize("plant", ["kinematic", "mujoco"])
def test_track_a_3d_csv_target_on_both_plants(icub_controller, plant, palm, tmp_path):
    from rhnc.cli.main import main

    t = np.linspace(0.0, 3.0, 61)
    c, r = palm.workspace_center, 0.8 * palm.workspace_radius
    path = tmp_path / "target.csv"
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["t", "x", "y", "z"])
        for ti in t:
            w.writerow([ti, c[0] + r * np.cos(2 * ti), c[1] + r * np.sin(2 * ti), c[2] + 0.5 * r * np.sin(3 * ti)])
    out = tmp_path / "run"
    assert main(["track", str(icub_controller), "--target-file", str(path), "--plant", plant, "-o", str(out)]) == 0
    with open(out / "trajectory.csv") as fh:
        header = fh.readline().strip().split(",")
    data = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    col = {name: data[:, i] for i, name in enumerate(header)}
    for name in ("target_z", "ee_z", "u_z", "q7", "qd7"):
        assert name in col
    err = np.linalg.norm(np.stack([col[f"target_{a}"] - col[f"ee_{a}"] for a in "xyz"], 1), axis=1)
    m = json.loads((out / "metrics.json").read_text())
    assert m["rms_error_m"] == pytest.approx(np.sqrt(np.mean(err**2)), rel=1e-6)
    assert m["plant"] == plant and m["joint_limit_violations"] == 0
    q = np.stack([col[f"q{i + 1}"] for i in range(7)], 1)
    assert JointConstraints.of_arm(palm).violation(q).max() == 0.0
    np.testing.assert_allclose(palm.position(q), np.stack([col[f"ee_{a}"] for a in "xyz"], 1), atol=1e-8)
    assert err[-20:].max() < 0.5 * err[0]  # it closes in on the target (a controller trained for seconds)
    assert (out / "joints.png").exists() and (out / "tracking.png").exists()
