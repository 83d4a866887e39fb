"""Closed loop: golden traces, exactness against the Cartesian model, servo plant, reachability, joint limits."""

from pathlib import Path

import numpy as np
import pytest

from loop_golden import CASES, GOLDEN, run_case
from rhnc.arms import planar_arm
from rhnc.baselines.lq import lq_from_problem
from rhnc.config import with_overrides
from rhnc.online.loop import simulate
from rhnc.online.metrics import ClosedLoop, jump_settling
from rhnc.online.targets import generate_motion
from rhnc.plants.kinematic import KinematicPlant
from rhnc.problems.cartesian import build_problem
from rhnc.problems.factory import problem_for


@pytest.fixture(scope="module")
def golden():
    with np.load(GOLDEN) as data:
        return {k: data[k] for k in data.files}


@pytest.mark.parametrize("case", sorted(CASES))
def test_loop_reproduces_its_golden_traces(golden, case):
    """The loop's every recorded array equals the traces recorded before the Cartesian and joint-space loops
    were made one (:mod:`loop_golden`), to float rounding; the violation and guard counts exactly."""
    got = run_case(case)
    assert sorted(got) == sorted(k.split("/", 1)[1] for k in golden if k.startswith(case + "/"))
    for key, value in got.items():
        want = golden[f"{case}/{key}"]
        if key in ("violations", "guard"):
            assert int(value) == int(want), key
        else:
            np.testing.assert_allclose(value, want, rtol=1e-9, atol=1e-12, err_msg=key)


class LinearLaw:
    """u = clip(-K x): the Riccati law's first gain as a time-invariant controller."""

    def __init__(self, K, u_max):
        self.K, self.u_max = K, u_max

    def control(self, x):
        return np.clip(-self.K @ x, -self.u_max, self.u_max)


def _ideal(cfg, **extra):
    return with_overrides(
        cfg, {"plant.servo_tau": 0.0, "plant.delay_steps": 0, "track.measurement_noise": 0.0, **extra}
    )


@pytest.mark.parametrize("discretisation", ["exact", "euler"])
def test_ideal_servos_reproduce_the_cartesian_model(cv_cfg, discretisation):
    """With ideal servos the end effector follows the error dynamics x' = A x - B u the controller was designed on."""
    # q_pos = 1: a gentle move, so that the arm's curvature within a step stays below the tolerance
    cfg = _ideal(cv_cfg, **{"dynamics.discretisation": discretisation, "bounds.u_max": 50.0, "cost.q_pos": 1.0})
    p, arm = build_problem(cfg), planar_arm()
    law = LinearLaw(lq_from_problem(p).K[0], cfg.bounds.u_max)
    goal = arm.position(arm.q_home) + np.array([0.04, -0.03])
    run = simulate(law, arm, cfg, np.tile(goal, (101, 1)))
    x = np.concatenate([goal - run.ee[0], np.zeros(2)])
    model = [x]
    for _ in range(100):
        model.append(p.step(model[-1], law.control(model[-1])))
    model_ee = goal - np.array(model)[:, :2]
    assert np.max(np.linalg.norm(run.ee - model_ee, axis=1)) < 2e-4  # only the arm's curvature within a step
    np.testing.assert_allclose(run.u[:20], [law.control(m) for m in model[:20]], atol=0.05)


def test_servo_lag_and_delay_match_the_exact_solution():
    arm = planar_arm()
    dt, tau, d = 0.01, 0.05, 3
    plant = KinematicPlant(arm, dt, tau, d)
    q0 = plant.q.copy()
    c = np.array([0.3, -0.2])
    for _ in range(40):
        plant.step(c)
    t = (40 - d) * dt  # the command arrives after d steps
    np.testing.assert_allclose(plant.qd, c * (1 - np.exp(-t / tau)), rtol=1e-12)
    np.testing.assert_allclose(plant.q, q0 + c * (t - tau * (1 - np.exp(-t / tau))), rtol=1e-10)


def test_unreachable_target_is_followed_to_the_nearest_reachable_point(planar_cfg, small_controller_file):
    from rhnc.policy.runtime import load

    arm = planar_arm()
    far = np.array([0.5, 0.3])
    run = simulate(load(small_controller_file), arm, planar_cfg, np.tile(far, (301, 1)))
    nearest = arm.project_reachable(far)
    assert np.linalg.norm(run.ee[-1] - nearest) < 2e-3
    assert run.metrics["final_error_m"] == pytest.approx(np.linalg.norm(far - nearest), abs=2e-3)
    assert run.joint_limit_violations == 0


@pytest.mark.parametrize(
    "tau, delay, faults",
    [
        (0.0, 0, {}),
        (0.03, 0, {}),
        (0.03, 3, {}),
        (0.02, 0, {"faults.extra_delay_steps": 5}),  # unmodelled delay: the guard covers it
        (0.02, 1, {"faults.extra_delay_steps": 3, "faults.servo_tau_scale": 3.0}),
    ],
)
def test_joint_limits_are_never_exceeded(planar_cfg, small_controller_file, tau, delay, faults):
    """Targets swept across and beyond the workspace edges, with lag, delay and faults: the joints never hit a stop."""
    from rhnc.policy.runtime import load

    cfg = with_overrides(planar_cfg, {"plant.servo_tau": tau, "plant.delay_steps": delay, **faults})
    arm = planar_arm()
    target = generate_motion("jumps", 20.0, cfg.dynamics.dt, 7, np.array([0.0, 0.0]), 0.4, 0.0)
    run = simulate(load(small_controller_file), arm, cfg, target)
    assert run.joint_limit_violations == 0
    assert np.all(run.q >= arm.q_min - 1e-12) and np.all(run.q <= arm.q_max + 1e-12)
    assert np.all(np.abs(run.qd) <= cfg.plant.joint_speed_max + 1e-9)


def test_jump_settling_reads_the_error_a_fixed_time_after_each_jump():
    """A target jumping 5 cm along x at 1 s and 3 cm along y at 2 s, an end effector whose error shrinks by
    ``f`` per step: the error 1.5 s after the first jump is known in closed form and is the larger; 3 s after,
    only the first jump has run left; a smooth target at 1 m/s has no jumps."""
    dt, rows = 0.01, 401
    t = dt * np.arange(rows)
    target = np.zeros((rows, 3))
    target[100:, 0], target[200:, 1] = 0.05, 0.03
    f = 0.5 ** (dt / 0.5)
    ee = np.zeros_like(target)
    for k in range(1, rows):
        ee[k] = target[k] + (ee[k - 1] - target[k]) * f
    zeros = np.zeros((rows, 3))
    run = ClosedLoop(t, target, target, target, ee, zeros, zeros, zeros, np.zeros(rows), 0, dt)
    m = run.metrics
    assert m["jumps"] == 2
    assert m["jump_settle_error_m"] == pytest.approx(np.hypot(0.05 * f**151, 0.03 * f**51), rel=1e-9)
    assert jump_settling(run, after=3.0)["jumps"] == 1
    smooth = np.column_stack([0.1 * np.sin(10 * t), 0.1 * np.cos(10 * t), zeros[:, 0]])
    assert "jumps" not in ClosedLoop(t, smooth, smooth, smooth, smooth, zeros, zeros, zeros, zeros[:, 0], 0, dt).metrics


def test_metrics_of_a_run_with_known_answers():
    """A hand-made run: the error is 3 cm for 1 s and 4 cm after, the command (1, 2) then 0, the controller
    time 1 us but for one 5 us step; every metric is known without its formula."""
    dt, rows = 0.01, 301
    t = 0.5 + dt * np.arange(rows)
    target = np.zeros((rows, 2))
    ee = np.where(t[:, None] - t[0] < 1.0 - 1e-9, [0.03, 0.0], [0.0, 0.04])
    u = np.zeros((rows, 2))
    u[:100] = [1.0, 2.0]
    u[-1] = [100.0, 100.0]  # the last row is computed, not applied: no effort
    times = np.full(rows, 1e-6)
    times[7] = 5e-6
    run = ClosedLoop(t, target, target, target, ee, np.zeros((rows, 2)), np.zeros((rows, 2)), u, times, 2, dt)
    m = run.metrics
    assert m["steps"] == 300 and m["duration_s"] == pytest.approx(3.0)
    assert m["rms_error_m"] == pytest.approx(np.sqrt((100 * 0.03**2 + 201 * 0.04**2) / 301))
    assert m["rms_error_after_1s_m"] == pytest.approx(0.04)
    assert m["max_error_m"] == pytest.approx(0.04) and m["final_error_m"] == pytest.approx(0.04)
    assert m["effort"] == pytest.approx(0.01 * 100 * 5.0)
    assert m["joint_limit_violations"] == 2 and "guard_activations" not in m
    assert m["step_time_us_median"] == pytest.approx(1.0) and m["step_time_us_max"] == pytest.approx(5.0)
    assert (
        ClosedLoop(t, target, target, target, ee, u, u, u, times, 0, dt, guard_activations=4).metrics[
            "guard_activations"
        ]
        == 4
    )


def test_recorded_end_effector_is_the_kinematics_of_the_recorded_joints(planar_cfg, small_controller_file):
    from rhnc.policy.runtime import load

    arm = planar_arm()
    target = generate_motion(
        "lissajous", 3.0, planar_cfg.dynamics.dt, 1, arm.workspace_center, arm.workspace_radius, 0.1
    )
    run = simulate(load(small_controller_file), arm, planar_cfg, target)
    assert len(run.t) == 151 and run.metrics["steps"] == 150
    np.testing.assert_allclose(run.ee, [arm.position(q) for q in run.q], atol=1e-12)


def test_delay_augmentation_is_the_delayed_system(cv_cfg, rng):
    """x' = A x - B u on the augmented state equals the error dynamics driven by the command of d steps ago."""
    d = 3
    p0 = build_problem(cv_cfg)
    p = build_problem(with_overrides(cv_cfg, {"dynamics.delay_steps": d}))
    assert p.n == p0.n + d * p0.m
    us = rng.normal(size=(20, 2))
    xa = np.concatenate([rng.normal(size=4), np.zeros(2 * d)])
    x = xa[:4].copy()
    for k in range(20):
        xa = p.step(xa, us[k])
        x = p0.step(x, us[k - d] if k >= d else np.zeros(2))
        np.testing.assert_allclose(xa[:4], x, atol=1e-12)
        np.testing.assert_allclose(
            xa[4:],
            us[max(0, k - d + 1) : k + 1].ravel()
            if k >= d - 1
            else np.concatenate([np.zeros(2 * (d - 1 - k)), us[: k + 1].ravel()]),
            atol=1e-12,
        )


@pytest.mark.parametrize("delay", [1, 3])
def test_delay_aware_loop_reproduces_the_augmented_model(cv_cfg, delay):
    """Plant delayed by d steps, controller state carrying its d commands in flight: the arm follows the model."""
    cfg = _ideal(
        cv_cfg, **{"bounds.u_max": 50.0, "dynamics.delay_steps": delay, "plant.delay_steps": delay, "cost.q_pos": 1.0}
    )  # a gentle move, as above
    p, arm = build_problem(cfg), planar_arm()
    law = LinearLaw(lq_from_problem(p).K[0], cfg.bounds.u_max)
    goal = arm.position(arm.q_home) + np.array([0.03, 0.02])
    run = simulate(law, arm, cfg, np.tile(goal, (101, 1)))
    model = [np.concatenate([goal - run.ee[0], np.zeros(2 + 2 * delay)])]
    for _ in range(100):
        model.append(p.step(model[-1], law.control(model[-1])))
    model_ee = goal - np.array(model)[:, :2]
    assert np.max(np.linalg.norm(run.ee - model_ee, axis=1)) < 5e-4  # 1.4% of the move: curvature within steps


class _Recording(LinearLaw):
    """A LinearLaw that keeps the states it is given."""

    def __init__(self, K, u_max):
        super().__init__(K, u_max)
        self.states = []

    def control(self, x):
        self.states.append(np.array(x))
        return super().control(x)


def test_constant_acceleration_state_carries_the_clipped_target_acceleration(planar_cfg):
    """The loop appends the estimated target acceleration: the true one on a parabola, clipped to the range trained
    on after a jump."""
    cfg = _ideal(planar_cfg)
    assert cfg.dynamics.predictor == "constant_acceleration"
    p, arm = build_problem(cfg), planar_arm()
    law = _Recording(lq_from_problem(p).K[0], cfg.bounds.u_max)
    t = cfg.dynamics.dt * np.arange(151)
    a = np.array([0.02, 0.01])
    target = arm.workspace_center - [0.03, 0.0] + 0.5 * np.outer(t**2, a)
    target[t >= 2.0] += [0.0, 0.04]  # a jump at 2 s
    simulate(law, arm, cfg, target)
    x = np.array(law.states)
    np.testing.assert_allclose(x[(t > 1.5) & (t < 2.0), 4:6], np.tile(a, (24, 1)), atol=1e-3)
    norms = np.linalg.norm(x[:, 4:6], axis=1)
    assert norms.max() <= cfg.sampling.target_accel_max * (1 + 1e-12)
    np.testing.assert_allclose(norms[t >= 2.0].max(), cfg.sampling.target_accel_max)  # the jump saturates it


# Joint-space loop (task.space = "joint"): the network's joint command goes to the same plants.

JOINT_CONFIGS = Path(__file__).resolve().parents[1] / "configs"


class _Recorder:
    """A joint-space controller: a law of the state, recording every state it sees."""

    def __init__(self, law, m):
        self.law, self.m, self.states = law, m, []

    def control(self, x, stage=0):
        self.states.append(np.array(x))
        return self.law(x)


@pytest.mark.parametrize("name", ["planar_joint.toml", "icub_joint.toml"])
def test_joint_loop_forms_the_state_the_model_predicts(name):
    """Static reachable target, exact servo model: x_{k+1} seen by the controller = JointProblem.step(x_k, u_k)."""
    from rhnc.config import load_config
    from rhnc.factory import arm_for

    cfg = with_overrides(load_config(JOINT_CONFIGS / name), {"estimator.kind": "alpha_beta"})
    arm, problem = arm_for(cfg), problem_for(cfg)
    ctrl = _Recorder(lambda x: problem.pinv_command(x, 5.0), problem.m)  # keeps 5 deg off the limits
    goal = arm.position(arm.q_home + 0.2)
    run = simulate(ctrl, arm, cfg, np.tile(goal, (40, 1)))
    xs = np.array(ctrl.states)
    assert run.guard_activations == 0 and run.joint_limit_violations == 0
    np.testing.assert_allclose(xs[1:], problem.step(xs[:-1], run.u[:-1]), atol=1e-12)
    np.testing.assert_allclose(run.u_cartesian, np.einsum("kij,kj->ki", arm.jacob0(run.q), run.u), atol=1e-15)


@pytest.mark.parametrize("name", ["planar_joint.toml", "icub_joint.toml"])
@pytest.mark.parametrize("plant_delay", [0, 3])
def test_joint_loop_guard_keeps_the_limits_against_runaway_commands(name, plant_delay):
    """Full-speed commands towards every limit, beyond-workspace targets: never a violation; the guard counts."""
    from rhnc.arms.resolved_rate import JointConstraints
    from rhnc.config import load_config
    from rhnc.factory import arm_for

    cfg = with_overrides(load_config(JOINT_CONFIGS / name), {"plant.delay_steps": plant_delay})
    arm, problem = arm_for(cfg), problem_for(cfg)
    signs = np.where(np.arange(problem.nq) % 2, 1.0, -1.0)
    ctrl = _Recorder(lambda x: problem.u_max * signs * np.sign(np.sin(len(ctrl.states) / 25.0)), problem.m)
    far = arm.workspace_center + 2.0 * np.eye(arm.nc)[0]  # a target far outside the reach
    run = simulate(ctrl, arm, cfg, np.tile(far, (200, 1)))
    cons = JointConstraints.of_arm(arm)
    assert run.joint_limit_violations == 0
    assert np.all(cons.violation(run.q) <= 1e-9)
    assert run.guard_activations > 20
    assert run.metrics["guard_activations"] == run.guard_activations


@pytest.mark.parametrize("name", ["planar_joint.toml", "icub_joint.toml"])
def test_start_configuration_is_checked_by_the_loop(name):
    """A start outside the joint limits, against iCub's cable constraints, of the wrong length or not finite is
    refused with its reason; a feasible one is where the run starts."""
    from rhnc.arms.resolved_rate import JointConstraints
    from rhnc.config import load_config
    from rhnc.errors import InputError
    from rhnc.factory import arm_for

    cfg = load_config(JOINT_CONFIGS / name)
    arm, problem = arm_for(cfg), problem_for(cfg)
    ctrl = _Recorder(lambda x: np.zeros(problem.m), problem.m)
    target = np.tile(arm.position(arm.q_home), (3, 1))
    beyond = arm.q_home.copy()
    beyond[0] = arm.q_max[0] + 0.1
    with pytest.raises(InputError, match="outside the joint limits"):
        simulate(ctrl, arm, cfg, target, q0=beyond)
    for bad in (arm.q_home[:-1], np.full(arm.n_joints, np.nan)):
        with pytest.raises(InputError, match="finite joint angles"):
            simulate(ctrl, arm, cfg, target, q0=bad)
    if arm.coupled_constraints is not None:  # inside every joint's range, outside a cable constraint
        rng, cons = np.random.default_rng(0), JointConstraints.of_arm(arm)
        box = rng.uniform(arm.q_min, arm.q_max, (2000, arm.n_joints))
        cable = box[cons.violation(box).max(axis=1) > 1e-3][0]
        with pytest.raises(InputError, match="cable"):
            simulate(ctrl, arm, cfg, target, q0=cable)
    start = arm.q_home + 0.1
    np.testing.assert_allclose(simulate(ctrl, arm, cfg, target, q0=start).q[0], start)
