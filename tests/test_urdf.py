"""Arms from URDF: shipped robots against Pinocchio, a hand-written URDF, refusals, [arm] sections, reachability."""

import tomllib
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pinocchio as pin
import pytest
from scipy.spatial.transform import Rotation

from rhnc.arms import chain_of, from_urdf
from rhnc.arms.urdf import UrdfError, robot_names
from rhnc.baselines.lq import lq_from_problem
from rhnc.config import config_from_dict, load_config, with_overrides
from rhnc.errors import ConfigError, InputError
from rhnc.factory import arm_for, pin_workspace
from rhnc.online.loop import simulate
from rhnc.problems.cartesian import build_problem

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
SHIPPED = ["panda_track", "ur5_track", "so101_track", "icub_urdf_track"]


@pytest.fixture(scope="module", params=SHIPPED)
def shipped(request):
    cfg = load_config(CONFIGS / f"{request.param}.toml")
    return cfg, arm_for(cfg)


def _pinocchio(arm):
    """Pinocchio's model of the arm's URDF and ``(fkine, jacob0)`` of the chain computed by it, in the base frame."""
    model = pin.buildModelFromUrdf(str(arm.source))
    data = model.createData()
    base, tip = model.getFrameId(arm.base_link), model.getFrameId(arm.tip_link)

    def config(q):
        qp = pin.neutral(model)
        for name, v in [*zip(arm.joint_names, q), *arm.locked.items()]:
            j = model.joints[model.getJointId(name)]
            qp[j.idx_q : j.idx_q + j.nq] = [np.cos(v), np.sin(v)] if j.nq == 2 else [v]  # continuous: (cos, sin)
        return qp

    def kinematics(q):
        qp = config(q)
        pin.framesForwardKinematics(model, data, qp)
        Tb, Tt = data.oMf[base].homogeneous, data.oMf[tip].homogeneous
        J = pin.computeFrameJacobian(model, data, qp, tip, pin.LOCAL_WORLD_ALIGNED)[:3]
        cols = [model.joints[model.getJointId(n)].idx_v for n in arm.joint_names]
        return np.linalg.inv(Tb) @ Tt, Tb[:3, :3].T @ J[:, cols]

    return kinematics


def test_shipped_robots_match_pinocchio(shipped, rng):
    _, arm = shipped
    ref = _pinocchio(arm)
    for q in rng.uniform(arm.q_min, arm.q_max, (25, arm.n_joints)):
        T, J = ref(q)
        np.testing.assert_allclose(arm.fkine(q), T, atol=1e-9)
        np.testing.assert_allclose(arm.jacob0(q), J, atol=1e-9)


def test_shipped_chains_are_the_documented_ones(shipped):
    cfg, arm = shipped
    expected = {
        "panda_track": ("panda_joint1", 7),
        "ur5_track": ("shoulder_pan_joint", 6),
        "so101_track": ("shoulder_pan", 5),
        "icub_urdf_track": ("l_shoulder_pitch", 7),
    }[cfg.task.name]
    assert (arm.joint_names[0], arm.n_joints) == expected
    assert np.all(arm.q_min <= arm.q_home) and np.all(arm.q_home <= arm.q_max)
    assert arm.nc == 3 and arm.coupled_constraints is None and np.all(arm.qd_max > 0)
    assert chain_of(arm) is arm.chain  # what the joint-space NMPC builds its CasADi kinematics from


def test_jacobian_against_central_differences_and_jax(shipped, rng):
    _, arm = shipped
    h = 1e-6
    Q = rng.uniform(arm.q_min, arm.q_max, (4, arm.n_joints))
    for q in Q:
        num = np.stack([(arm.position(q + h * e) - arm.position(q - h * e)) / (2 * h) for e in np.eye(arm.n_joints)], 1)
        np.testing.assert_allclose(arm.jacob0(q), num, atol=1e-8)
    np.testing.assert_allclose(np.asarray(jax.jit(jax.vmap(arm.position))(jnp.asarray(Q))), arm.position(Q), atol=1e-12)


def test_workspace_ball_is_reachable_and_home_inside_limits(shipped, rng):
    _, arm = shipped
    c, r = arm.workspace_center, arm.workspace_radius
    assert r > 0.02
    for _ in range(10):
        d = rng.normal(size=3)
        res = arm.ik(c + r * d / np.linalg.norm(d))
        assert res.success, res
        assert np.all(res.q >= arm.q_min - 1e-9) and np.all(res.q <= arm.q_max + 1e-9)


def test_project_reachable_and_sampling(shipped):
    _, arm = shipped
    q = np.asarray(jax.jit(lambda k: arm.sample_joints(k, 2000))(jax.random.PRNGKey(0)))
    assert q.shape == (2000, arm.n_joints) and np.all(arm.feasible(q))
    far = arm.workspace_center + np.array([5.0, 0.0, 0.0])
    proj = arm.project_reachable(far)
    reach = arm.position(q)
    assert np.linalg.norm(proj - far) <= np.min(np.linalg.norm(reach - far, axis=1)) + 1e-9
    np.testing.assert_allclose(arm.project_reachable(proj), proj, atol=1e-6)
    inside = arm.workspace_center + 0.5 * arm.workspace_radius * np.array([0.0, 0.6, 0.8])
    np.testing.assert_array_equal(arm.project_reachable(inside), inside)


def test_closed_loop_reaches_a_static_target(rng):
    """The Riccati law of the task, applied through the URDF arm's resolved rate, brings the tool onto a goal."""
    cfg = load_config(CONFIGS / "so101_track.toml")
    arm = arm_for(cfg)
    K = lq_from_problem(build_problem(cfg, arm)).K[0]

    class Law:
        def control(self, x):
            return np.clip(-K @ x, -cfg.bounds.u_max, cfg.bounds.u_max)

    goal = arm.workspace_center + 0.5 * arm.workspace_radius * np.array([0.6, -0.8, 0.0])
    run = simulate(Law(), arm, cfg, np.tile(goal, (151, 1)))
    assert np.linalg.norm(run.ee[-1] - goal) < 1e-3
    assert run.joint_limit_violations == 0
    assert np.all(np.abs(run.qd) <= arm.qd_max + 1e-9)


# A three-joint arm written out: a prismatic joint along a skew axis, a fixed joint, a continuous joint about
# another skew axis (no limit element), and a revolute one; a side branch; numbers checked by hand below.
THREE = """<?xml version="1.0"?>
<robot name="three">
  <link name="base"/><link name="slider"/><link name="bracket"/><link name="rotor"/><link name="tip"/>
  <link name="side"/>
  <joint name="slide" type="prismatic">
    <parent link="base"/><child link="slider"/>
    <origin xyz="0.1 0 0.2" rpy="0 0 0.5"/><axis xyz="1 1 0"/>
    <limit lower="-0.1" upper="0.3" velocity="0.4" effort="10"/>
  </joint>
  <joint name="mount" type="fixed">
    <parent link="slider"/><child link="bracket"/><origin xyz="0 0.05 0" rpy="0.3 0 0"/>
  </joint>
  <joint name="spin" type="continuous">
    <parent link="bracket"/><child link="rotor"/><origin xyz="0 0 0.1"/><axis xyz="0 0.6 0.8"/>
  </joint>
  <joint name="bend" type="revolute">
    <parent link="rotor"/><child link="tip"/><origin xyz="0.2 0 0" rpy="0 0.2 0"/><axis xyz="0 0 1"/>
    <limit lower="-1" upper="1.5" velocity="1.5" effort="1"/>
  </joint>
  <joint name="branch" type="fixed"><parent link="base"/><child link="side"/></joint>
</robot>
"""


def _urdf(tmp_path, text, name="robot.urdf"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _hom(rotvec=(0, 0, 0), t=(0, 0, 0), rpy=None):
    T = np.eye(4)
    R = Rotation.from_euler("xyz", rpy) if rpy is not None else Rotation.from_rotvec(rotvec)
    T[:3, :3], T[:3, 3] = R.as_matrix(), t
    return T


def test_hand_written_three_joint_urdf(tmp_path, rng):
    path = _urdf(tmp_path, THREE)
    with pytest.warns(UserWarning, match="no velocity limit for spin"):
        arm = from_urdf(path, tip_link="tip")
    assert arm.joint_names == ("slide", "spin", "bend") and arm.base_link == "base"
    np.testing.assert_allclose(arm.q_min, [-0.1, -np.pi, -1.0])
    np.testing.assert_allclose(arm.q_max, [0.3, np.pi, 1.5])
    np.testing.assert_allclose(arm.qd_max, [0.4, 2.0, 1.5])
    np.testing.assert_allclose(arm.q_home, [0.1, 0.0, 0.25])
    a1, a2 = np.array([1.0, 1.0, 0.0]) / np.sqrt(2.0), np.array([0.0, 0.6, 0.8])
    ref = _pinocchio(arm)
    for q in rng.uniform(arm.q_min, arm.q_max, (10, 3)):
        T = (
            _hom(t=(0.1, 0, 0.2), rpy=(0, 0, 0.5))
            @ _hom(t=q[0] * a1)
            @ _hom(t=(0, 0.05, 0), rpy=(0.3, 0, 0))
            @ _hom(t=(0, 0, 0.1))
            @ _hom(q[1] * a2)
            @ _hom(t=(0.2, 0, 0), rpy=(0, 0.2, 0))
            @ _hom((0, 0, q[2]))
        )
        np.testing.assert_allclose(arm.fkine(q), T, atol=1e-13)
        T_pin, J_pin = ref(q)
        np.testing.assert_allclose(arm.fkine(q), T_pin, atol=1e-12)
        np.testing.assert_allclose(arm.jacob0(q), J_pin, atol=1e-12)
    # a prismatic joint's column is its axis in the base frame; the tool offset is a point in the tip frame
    np.testing.assert_allclose(arm.jacob0(np.zeros(3))[:, 0], _hom(rpy=(0, 0, 0.5))[:3, :3] @ a1, atol=1e-15)
    with pytest.warns(UserWarning):
        tool = from_urdf(path, tip_link="tip", tool_offset=[0.0, 0.0, 0.05])
    q = rng.uniform(arm.q_min, arm.q_max)
    np.testing.assert_allclose(tool.position(q), arm.fkine(q)[:3, :3] @ [0, 0, 0.05] + arm.position(q), atol=1e-14)


def test_locked_joints_fold_into_the_chain(tmp_path, rng):
    path = _urdf(tmp_path, THREE)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        full = from_urdf(path, tip_link="tip")
        held = from_urdf(path, tip_link="tip", locked={"spin": 0.7}, q_home={"bend": 0.5}, qd_max={"bend": 0.9})
    assert held.joint_names == ("slide", "bend") and held.locked == {"spin": 0.7}
    np.testing.assert_allclose(held.q_home, [0.1, 0.5])
    np.testing.assert_allclose(held.qd_max, [0.4, 0.9])
    for q in rng.uniform(held.q_min, held.q_max, (5, 2)):
        np.testing.assert_allclose(held.fkine(q), full.fkine(np.array([q[0], 0.7, q[1]])), atol=1e-14)


@pytest.mark.parametrize(
    "text, message",
    [
        ("<robot name='x'><link name='a'/>", "not a valid URDF"),
        ("this is not XML", "not a valid URDF"),
        (
            (
                "<robot name='x'><link name='a'/><link name='b'/><joint name='j' type='fixed'><parent link='a'/>"
                "<child link='c'/></joint></robot>"
            ),
            "unknown link 'c'",
        ),
        (
            (
                "<robot name='x'><link name='a'/><link name='b'/><link name='c'/>"
                "<joint name='j1' type='fixed'><parent link='a'/><child link='c'/></joint>"
                "<joint name='j2' type='fixed'><parent link='b'/><child link='c'/></joint>"
                "<joint name='j3' type='fixed'><parent link='a'/><child link='b'/></joint></robot>"
            ),
            "closed kinematic chain",
        ),
        (
            (
                "<robot name='x'><link name='a'/><link name='b'/>"
                "<joint name='j1' type='fixed'><parent link='a'/><child link='b'/></joint>"
                "<joint name='j2' type='fixed'><parent link='b'/><child link='a'/></joint></robot>"
            ),
            "closed kinematic chain",
        ),
        (
            (
                "<robot name='x'><link name='a'/><link name='b'/>"
                "<joint name='j' type='floating'><parent link='a'/><child link='b'/></joint></robot>"
            ),
            "floating",
        ),
    ],
)
def test_malformed_urdfs_are_refused(tmp_path, text, message):
    with pytest.raises(InputError, match=message):
        from_urdf(_urdf(tmp_path, text))


def test_bad_chain_requests_are_refused_with_the_names(tmp_path):
    path = _urdf(tmp_path, THREE)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        with pytest.raises(UrdfError, match="has 2 end links; choose tip_link among: tip, side") as err:
            from_urdf(path)
        assert err.value.field == "tip_link"
        with pytest.raises(UrdfError, match=r"no link 'hand'; links: base, slider, bracket, rotor, tip, side"):
            from_urdf(path, tip_link="hand")
        with pytest.raises(UrdfError, match="no link 'nowhere'"):
            from_urdf(path, base_link="nowhere", tip_link="tip")
        with pytest.raises(UrdfError, match="'side' is not below 'rotor'"):
            from_urdf(path, base_link="rotor", tip_link="side")
        with pytest.raises(UrdfError, match="no joint 'elbow' on the chain; its joints: slide, spin, bend"):
            from_urdf(path, tip_link="tip", locked={"elbow": 0.0})
        with pytest.raises(UrdfError, match=r"slide = 0.5 is outside its limits \[-0.1, 0.3\]"):
            from_urdf(path, tip_link="tip", locked={"slide": 0.5})
        with pytest.raises(UrdfError, match="must be inside the joint limits: bend = 2"):
            from_urdf(path, tip_link="tip", q_home=[0.0, 0.0, 2.0])
        with pytest.raises(UrdfError, match="must be 3 finite values"):
            from_urdf(path, tip_link="tip", q_home=[0.0, 0.0])
        with pytest.raises(UrdfError, match="no moving joint"):
            from_urdf(path, tip_link="side")
    with pytest.raises(UrdfError, match="no such URDF file"):
        from_urdf(tmp_path / "missing.urdf")
    with pytest.raises(UrdfError, match="no robot 'pandas' in example-robot-data; available: .*panda, "):
        from_urdf("example-robot-data:pandas")
    assert {"panda", "ur5_robot", "so101", "icub"} <= set(robot_names())


def _cfg_data():
    return tomllib.loads((CONFIGS / "so101_track.toml").read_text())


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("tip_link", "hand", "arm.tip_link: no link 'hand'; links: base_link, "),
        ("base_link", "world", "arm.base_link: no link 'world'"),
        ("locked", {"elbow": 0.0}, "arm.locked: no joint 'elbow' on the chain; its joints: shoulder_pan, "),
        ("locked", {"elbow_flex": "up"}, "arm.locked: must be a table of numbers .* 'elbow_flex' is 'up'"),
        ("locked", 3, "arm.locked: must be a table of numbers"),
        ("q_home", [0.0, 0.0], "arm.q_home: must be 5 finite values"),
        ("q_home", [9.0, 0.0, 0.0, 0.0, 0.0], "arm.q_home: must be inside the joint limits: shoulder_pan = 9"),
        ("qd_max", {"wrist_roll": -1.0}, "arm.qd_max: velocity limits must be > 0"),
        ("q_max", {"shoulder_pan": -3.0}, "arm.q_min: lower limit not below the upper one for shoulder_pan"),
        ("urdf", "example-robot-data:nope", "arm.urdf: no robot 'nope' in example-robot-data; available: "),
        ("tool_offset", [0.0, 0.1], r"arm.tool_offset: must be \[x, y, z\]"),
        ("workspace_radius", 0.1, "arm.workspace_center: give"),
        ("colour", "red", "arm.colour: unknown field"),
    ],
)
def test_bad_arm_sections_are_refused(field, value, message):
    data = _cfg_data()
    data["arm"][field] = value
    with pytest.raises(ConfigError, match=message):
        config_from_dict(data)


def test_arm_section_needs_task_arm_urdf_and_back():
    data = _cfg_data()
    data["task"]["arm"] = "icub"
    with pytest.raises(ConfigError, match=r"\[arm\]: only used with task.arm = 'urdf'"):
        config_from_dict(data)
    data = _cfg_data()
    del data["arm"]
    with pytest.raises(ConfigError, match=r"\[arm\]: required with task.arm = 'urdf'"):
        config_from_dict(data)


def test_relative_urdf_is_next_to_the_config(tmp_path):
    (tmp_path / "robots").mkdir()
    _urdf(tmp_path / "robots", THREE, "three.urdf")
    text = (CONFIGS / "so101_track.toml").read_text()
    start, end = text.index("\n[arm]\n"), text.index("\n[dynamics]\n")
    text = text[:start] + '\n[arm]\nurdf = "robots/three.urdf"\ntip_link = "tip"\n\n' + text[end:]
    (tmp_path / "three.toml").write_text(text)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cfg = load_config(tmp_path / "three.toml")
        assert arm_for(cfg).joint_names == ("slide", "spin", "bend")


def test_workspace_is_pinned_into_the_config():
    cfg = load_config(CONFIGS / "ur5_track.toml")
    arm = arm_for(cfg)
    pinned = pin_workspace(cfg)
    assert pinned.arm.workspace_radius == pytest.approx(arm.workspace_radius)
    again = arm_for(pinned)
    assert again.workspace is not None
    np.testing.assert_allclose(again.workspace_center, arm.workspace_center)
    assert pin_workspace(pinned) is pinned
    moved = with_overrides(cfg, {"arm.workspace_center": [0.3, 0.0, 0.3], "arm.workspace_radius": 0.05})
    np.testing.assert_allclose(arm_for(moved).workspace_center, [0.3, 0.0, 0.3])


def test_resume_refuses_a_checkpoint_of_another_chain():
    from rhnc.policy.record import Trained
    from rhnc.training.trainer import check_resume

    cfg = load_config(CONFIGS / "so101_track.toml")
    ckpt = Trained(
        config=pin_workspace(cfg),
        params={},
        scale=np.ones(1),
        u_max=np.ones(3),
        history={"step": [5]},
        steps_done=5,
        opt_state=[np.zeros(1)],
    )
    check_resume(ckpt, cfg)  # the pinned workspace ball is no difference
    with pytest.raises(InputError, match="different task"):
        check_resume(ckpt, with_overrides(cfg, {"arm.tip_link": "gripper_link"}))


def test_one_configuration_is_the_chains_product_to_rounding(shipped, rng):
    """A closed loop's one NumPy configuration goes through the chain's straight-line function
    (``kinematics_one``): the product of transforms' numbers to rounding, arrays of the same shapes, and the
    same refusal of a wrong length."""
    _, arm = shipped
    Q = rng.uniform(arm.q_min, arm.q_max, (20, arm.n_joints))
    for q in Q:
        p, J = arm.position(q), arm.jacob0(q)
        assert p.shape == (3,) and J.shape == (3, arm.n_joints)
        np.testing.assert_allclose(p, arm.chain.position(q), rtol=0, atol=1e-15)
        np.testing.assert_allclose(J, arm.chain.jacob0(q), rtol=0, atol=1e-15)
    np.testing.assert_allclose(np.array([arm.position(q) for q in Q]), arm.position(Q), rtol=0, atol=1e-15)
    np.testing.assert_allclose(arm.position(Q[0].astype(np.float32)), arm.position(Q[0]), atol=1e-6)
    with pytest.raises(ValueError, match="entries"):
        arm.position(np.zeros(arm.n_joints + 1))
