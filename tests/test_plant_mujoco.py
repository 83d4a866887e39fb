"""The MuJoCo plant: the generated model against the DH kinematics, its velocity loops against the kinematic plant."""

import numpy as np
import pytest

from conftest import require_module  # noqa: E402

require_module("mujoco", "physics")

from rhnc.arms import icub_left_arm, planar_arm  # noqa: E402
from rhnc.plants.kinematic import KinematicPlant  # noqa: E402
from rhnc.plants.physics import MujocoPlant  # noqa: E402

DT, TAU = 0.02, 0.02


@pytest.mark.parametrize("ee", ["palm", "wrist"])
def test_model_end_effector_and_jacobian_match_fkine(ee, rng):
    arm = icub_left_arm(ee)
    plant = MujocoPlant(arm, DT, TAU, 0)
    for q in rng.uniform(arm.q_min, arm.q_max, (20, 7)):
        plant.reset(q)
        np.testing.assert_allclose(plant.ee_position(), arm.position(q), atol=1e-12)
        np.testing.assert_allclose(plant.ee_jacobian(), arm.jacob0(q), atol=1e-12)


def test_planar_model_matches_the_planar_arm(rng):
    arm = planar_arm()
    plant = MujocoPlant(arm, DT, TAU, 0)
    for q in rng.uniform(arm.q_min, arm.q_max, (10, 2)):
        plant.reset(q)
        np.testing.assert_allclose(plant.ee_position(), np.append(arm.position(q), 0.0), atol=1e-12)
        np.testing.assert_allclose(plant.ee_jacobian()[:2], arm.jacob0(q), atol=1e-12)


def test_model_masses_limits_gravity_and_cable_tendons(rng):
    arm = icub_left_arm()
    plant = MujocoPlant(arm, DT, TAU, 0)
    m = plant.model
    assert m.body_mass.sum() == pytest.approx(arm.link_masses.sum())
    assert np.all(m.body_inertia[1:] > 0)
    np.testing.assert_allclose(m.opt.gravity, [0, 0, -9.81])
    np.testing.assert_allclose(m.jnt_range, np.stack([arm.q_min, arm.q_max], 1))
    assert m.ntendon == 4 and np.all(m.tendon_limited)
    C = arm.coupled_constraints[0]
    for q in rng.uniform(arm.q_min, arm.q_max, (5, 7)):
        plant.reset(q)
        np.testing.assert_allclose(plant.data.ten_length, C @ q, atol=1e-12)


def test_velocity_loops_follow_the_command_and_carry_gravity():
    arm = icub_left_arm()
    c = np.radians([20.0, 15.0, -10.0, 25.0, 20.0, -15.0, 10.0])
    steps = 20
    runs = {}
    for comp in (False, True):
        plant = MujocoPlant(arm, DT, TAU, 0, gravity_compensation=comp)
        plant.reset(arm.q_home)
        for _ in range(steps):
            plant.step(np.zeros(7))
        sag = plant.q - arm.q_home
        for _ in range(steps):
            plant.step(c)
        runs[comp] = (sag, plant.q - arm.q_home, plant.qd)
    sag, moved, qd = runs[False]
    assert 1e-4 < np.abs(sag).max() < np.radians(0.5)  # gravity acts, the loops hold the arm within half a degree
    assert np.abs(runs[True][0]).max() < 1e-6  # and none with the weight compensated
    np.testing.assert_allclose(qd, c, rtol=0.02, atol=1e-3)
    # The first-order servo's response to a velocity step, to the sag and the velocity loops' own lag.
    lag = TAU * (1.0 - np.exp(-steps * DT / TAU))
    np.testing.assert_allclose(moved, (steps * DT - lag) * c, atol=np.radians(0.3))


def test_same_commands_give_the_kinematic_plants_motion(rng):
    arm = icub_left_arm()
    mj, kin = MujocoPlant(arm, DT, TAU, 1, gravity_compensation=True), KinematicPlant(arm, DT, TAU, 1)
    for p in (mj, kin):
        p.reset(arm.q_home)
    gap = 0.0
    for k in range(100):
        cmd = 0.2 * np.sin(0.05 * k + np.arange(7))  # swings of 0.08 rad: within every limit
        np.testing.assert_allclose(mj.in_flight(), kin.in_flight())
        mj.step(cmd)
        kin.step(cmd)
        gap = max(gap, np.abs(mj.q - kin.q).max())
    assert gap < np.radians(0.5)
    assert mj.violations == 0 and kin.violations == 0


def test_jittered_periods_follow_the_kinematic_plant():
    """A period other than dt (the jitter fault) runs the nearest whole number of physics steps: over periods of
    1.5 dt the motion stays with the kinematic plant's advanced by the same durations (one dt each would leave
    it a third behind)."""
    arm = icub_left_arm()
    mj, kin = MujocoPlant(arm, DT, TAU, 0, gravity_compensation=True), KinematicPlant(arm, DT, TAU, 0)
    for p in (mj, kin):
        p.reset(arm.q_home)
    cmd = 0.1 * np.where(np.arange(7) % 2, 1.0, -1.0)
    for _ in range(40):
        mj.step(cmd, 1.5 * DT)
        kin.step(cmd, 1.5 * DT)
    moved = np.abs(kin.q - arm.q_home).max()
    assert np.abs(mj.q - kin.q).max() < 0.05 * moved
    assert mj.violations == 0


def test_delay_holds_commands_in_flight():
    arm = icub_left_arm()
    plant = MujocoPlant(arm, DT, TAU, 2, gravity_compensation=True)
    plant.reset(arm.q_home)
    plant.step(np.full(7, 0.3))
    plant.step(np.full(7, 0.1))
    np.testing.assert_allclose(plant.in_flight(), np.full(7, 0.4))
    assert np.abs(plant.q - arm.q_home).max() < 1e-6
    plant.step(np.zeros(7))
    assert np.all(plant.qd > 0.05)


def test_a_joint_pushed_through_its_limit_is_counted():
    arm = icub_left_arm()
    plant = MujocoPlant(arm, DT, TAU, 0)
    q0 = arm.q_home.copy()
    q0[3] = arm.q_max[3] - 0.01
    plant.reset(q0)
    plant.data.qvel[3] = 5.0  # thrown against the stop
    plant.step(np.zeros(7))
    assert plant.violations == 1
