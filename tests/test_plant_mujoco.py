"""The MuJoCo plant: the generated model against the DH kinematics, its velocity loops against the kinematic plant."""

import numpy as np
import pytest

from conftest import ROOT, require_module  # noqa: E402

require_module("mujoco", "physics")

from rhnc.arms import icub_left_arm, planar_arm  # noqa: E402
from rhnc.config import load_config  # noqa: E402
from rhnc.factory import arm_for  # noqa: E402
from rhnc.plants.kinematic import KinematicPlant  # noqa: E402
from rhnc.plants.physics import MujocoPlant  # noqa: E402
from rhnc.problems.factory import problem_for  # noqa: E402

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


def test_a_broken_cable_constraint_is_counted_inside_the_joint_limits(rng):
    arm = icub_left_arm()
    C, lo, hi = arm.coupled_constraints
    plant = MujocoPlant(arm, DT, TAU, 0)
    for q in rng.uniform(arm.q_min + 0.05, arm.q_max - 0.05, (2000, 7)):
        g = C @ q
        if np.any(g < lo - 0.05) or np.any(g > hi + 0.05):  # well outside a cable constraint, not a joint limit
            break
    plant.reset(q)
    plant.step(np.zeros(7))
    assert plant.violations == 1
    plant.reset(arm.q_home)
    plant.step(np.zeros(7))
    assert plant.violations == 0


@pytest.fixture(scope="module")
def joint_tasks():
    """The arm, servo lag and joint speed bounds of the shipped joint-space tasks, and feasible postures."""
    import jax

    out = {}
    for name in ("icub_joint", "panda_joint"):
        cfg = load_config(ROOT / "configs" / f"{name}.toml")
        arm = arm_for(cfg)
        postures = np.vstack([arm.q_home, np.asarray(arm.sample_joints(jax.random.PRNGKey(1), 4))])
        out[name] = (arm, cfg.plant.servo_tau, problem_for(cfg).u_max, postures)
    return out


@pytest.mark.parametrize("name", ["icub_joint", "panda_joint"])
def test_step_response_has_the_tasks_servo_lag(name, joint_tasks):
    """A 0.5 rad/s velocity step on one joint at a time, from home and four random postures, sampled every physics
    step: the velocity reaches 63% of the step within [0.9, 1.4] tau (the first-order lag of the task: tau; the
    velocity loop inside it adds about 10%, 40% where a joint's inertia is 2.5 times its home value), overshoots
    by at most 8% and settles within 1.5%; the joint trails the integrated command by ``c tau`` within 10% (the
    ramp error of the lag, whatever the loop inside; the loop's setpoint, one physics step old, adds 5%). Steps during which the motor meets its torque limit (the
    Panda's shoulder carrying the extended arm) are torque-bound, not the servo's lag: at most 1 in 10."""
    arm, tau, _, postures = joint_tasks[name]
    plant = MujocoPlant(arm, DT, tau, 0)
    h, nj, n = DT / plant.substeps, arm.n_joints, round(6 * tau / (DT / plant.substeps))
    bound, checked = 0, 0
    for q0 in postures:
        for j in range(nj):
            plant.reset(q0)
            for _ in range(200):  # settle under gravity
                plant.step(np.zeros(nj), duration=h)
            qj0, qd0 = plant.q[j], plant.qd[j]
            c = np.zeros(nj)
            c[j] = 0.5 if q0[j] < 0.5 * (arm.q_min[j] + arm.q_max[j]) else -0.5  # towards the middle
            v, saturated = np.empty(n), False
            for k in range(n):
                plant.step(c, duration=h)
                v[k] = (plant.qd[j] - qd0) / c[j]
                lo, hi = plant.model.jnt_actfrcrange[j]
                f = plant.data.qfrc_actuator[j]
                saturated |= bool(plant.model.jnt_actfrclimited[j]) and not lo + 1e-6 < f < hi - 1e-6
            if saturated:
                bound += 1
                continue
            checked += 1
            t63 = h * (1 + np.argmax(v >= 1 - np.exp(-1)))
            assert 0.9 * tau <= t63 <= 1.4 * tau, (j, q0, t63 / tau)
            assert v.max() <= 1.08 and abs(v[-n // 6 :].mean() - 1.0) <= 0.015, (j, q0, v.max(), v[-10:])
            trail = c[j] * n * h - (plant.q[j] - qj0)
            assert abs(trail / (c[j] * tau) - 1.0) <= 0.1, (j, q0, trail / (c[j] * tau))
    assert bound <= 0.1 * (bound + checked)
    assert bound == 0 or name == "panda_joint"  # the iCub's motors have no torque limit in the model


def test_a_torque_bound_joint_does_not_wind_up(joint_tasks):
    """Full-speed steps of one Panda joint at a time from home, reversed after 0.3 s and stopped after 0.1 s more:
    where the motor meets its torque limit the servo's reference waits for the joint, so the joint never runs
    faster than the command (a reference integrated on would make it catch up afterwards: 1.7 U on the shoulder)
    and the joint comes to rest."""
    arm, tau, U, _ = joint_tasks["panda_joint"]
    plant = MujocoPlant(arm, DT, tau, 0)
    saturated = 0
    for j in range(arm.n_joints):
        plant.reset(arm.q_home)
        c = np.zeros(arm.n_joints)
        c[j] = U[j] if arm.q_home[j] < 0.5 * (arm.q_min[j] + arm.q_max[j]) else -U[j]
        fastest = 0.0
        for k in range(40):
            plant.step(c if k < 15 else -c if k < 20 else 0.0 * c)
            fastest = max(fastest, float(np.abs(plant.qd).max() / U[j]))
            saturated += int(np.any(np.abs(plant.data.qfrc_actuator) >= plant.model.jnt_actfrcrange[:, 1] - 1e-6))
        assert fastest <= 1.06, (j, fastest)
        assert np.abs(plant.qd).max() < 0.01
    assert saturated > 0  # the torque limits were met
