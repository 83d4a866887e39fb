"""MuJoCo models read from the robots' URDFs: same kinematics as the chain, URDF masses, locked joints, closed loop."""

import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from rhnc.arms import from_urdf
from rhnc.baselines.lq import lq_from_problem
from rhnc.config import load_config, with_overrides
from rhnc.factory import arm_for
from rhnc.online.loop import simulate
from rhnc.plants.mjcf import rpy
from rhnc.plants.physics import MujocoPlant
from rhnc.problems.cartesian import build_problem
from test_urdf import THREE

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


@pytest.mark.parametrize("name", ["panda_track", "ur5_track", "so101_track", "icub_urdf_track"])
def test_mujoco_site_is_the_chain_tip_and_masses_are_the_urdf(name, rng):
    import yourdfpy

    arm = arm_for(load_config(CONFIGS / f"{name}.toml"))
    plant = MujocoPlant(arm, 0.02, 0.02, 0)
    assert plant.model.nq == arm.n_joints
    for q in rng.uniform(arm.q_min, arm.q_max, (10, arm.n_joints)):
        plant.data.qpos[:] = q
        np.testing.assert_allclose(plant.ee_position(), arm.position(q), atol=1e-9)
        np.testing.assert_allclose(plant.ee_jacobian(), arm.jacob0(q), atol=1e-9)
    robot = yourdfpy.URDF.load(str(arm.source), load_meshes=False, build_scene_graph=False).robot
    urdf_mass = sum(link.inertial.mass for link in robot.links if link.inertial is not None and link.inertial.mass)
    assert plant.model.body_mass.sum() == pytest.approx(urdf_mass, abs=1e-4)


def test_locked_joint_is_folded_into_the_mujoco_body(tmp_path, rng):
    path = tmp_path / "three.urdf"
    path.write_text(THREE)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        arm = from_urdf(path, tip_link="tip", locked={"spin": 0.7}, tool_offset=[0.0, 0.02, 0.05])
    plant = MujocoPlant(arm, 0.02, 0.02, 0)
    assert plant.model.nq == 2
    for q in rng.uniform(arm.q_min, arm.q_max, (5, 2)):
        plant.data.qpos[:] = q
        np.testing.assert_allclose(plant.ee_position(), arm.position(q), atol=1e-9)


def test_rpy_inverts_urdf_rotations(rng):
    for R in [
        *Rotation.random(20, random_state=3).as_matrix(),
        Rotation.from_euler("xyz", [0.3, np.pi / 2, -0.4]).as_matrix(),
    ]:
        np.testing.assert_allclose(Rotation.from_euler("xyz", rpy(R)).as_matrix(), R, atol=1e-12)


def test_mujoco_closed_loop_reaches_a_static_target():
    cfg = with_overrides(load_config(CONFIGS / "so101_track.toml"), {"plant.model": "mujoco"})
    arm = arm_for(cfg)
    K = lq_from_problem(build_problem(cfg, arm)).K[0]

    class Law:
        def control(self, x):
            return np.clip(-K @ x, -cfg.bounds.u_max, cfg.bounds.u_max)

    goal = arm.workspace_center + 0.5 * arm.workspace_radius * np.array([0.0, 0.6, -0.8])
    run = simulate(Law(), arm, cfg, np.tile(goal, (151, 1)))
    assert np.linalg.norm(run.ee[-1] - goal) < 2e-3  # gravity leaves a small following error
    assert run.joint_limit_violations == 0
