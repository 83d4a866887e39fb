"""The factory layer: the arm of a config, the config rules that need it, posture and continuous-joint warnings."""

import subprocess
import sys
import tomllib
import warnings
from pathlib import Path

import numpy as np
import pytest

from rhnc.arms import SingularPostureWarning, chain_of, check_posture, from_urdf, icub_left_arm, planar_arm
from rhnc.arms.reach import SINGULAR_FRACTION
from rhnc.config import config_from_dict, load_config, with_overrides
from rhnc.config.rules import RULES
from rhnc.errors import ConfigError
from rhnc.factory import ARM_RULES, arm_for, make_arm, pin_workspace

ROOT = Path(__file__).resolve().parents[1]
TASKS = sorted(p for p in (ROOT / "configs").glob("*.toml") if "[sweep]" not in p.read_text())
KINOVA = {"source": "example-robot-data:kinova", "tip_link": "j2s6s200_end_effector"}

CONTINUOUS = """<?xml version="1.0"?>
<robot name="wheel">
  <link name="base"/><link name="upper"/><link name="tip"/>
  <joint name="turn" type="continuous">
    <parent link="base"/><child link="upper"/><axis xyz="0 0 1"/>{limit}
  </joint>
  <joint name="bend" type="revolute">
    <parent link="upper"/><child link="tip"/><origin xyz="0.3 0 0"/><axis xyz="0 1 0"/>
    <limit lower="0.2" upper="1.5" velocity="1.0" effort="1"/>
  </joint>
</robot>
"""


TOOL = [0.2, 0.0, 0.0]  # off the bend axis, so that the home posture is not singular


def _wheel(tmp_path, limit=""):
    path = tmp_path / "wheel.urdf"
    path.write_text(CONTINUOUS.format(limit=limit))
    return path


def test_kinova_default_home_is_singular_and_says_its_smallest_singular_value():
    with pytest.warns(SingularPostureWarning, match=r"q_home .* smallest singular value .* is [0-9.e-]+ m/rad") as rec:
        arm = from_urdf(**KINOVA)
    sigma = np.linalg.svd(arm.jacob0(arm.q_home), compute_uv=False)[-1]
    assert sigma < 1e-9  # stretched straight up: the pose the user started from
    assert f"{sigma:.3g}" in str(rec[0].message)


def test_shipped_homes_are_not_near_singular():
    arms = [planar_arm(), icub_left_arm("palm"), icub_left_arm("wrist")]
    with warnings.catch_warnings():
        warnings.simplefilter("error", SingularPostureWarning)
        arms += [arm_for(load_config(path)) for path in TASKS]
        for arm in arms:
            assert check_posture(arm, arm.q_home) > SINGULAR_FRACTION * 0.2  # the shortest arm is 0.29 m


def test_a_singular_start_posture_is_warned_of_and_a_good_one_is_not():
    arm = planar_arm()
    with pytest.warns(SingularPostureWarning, match="--q0 is near a singularity"):
        assert check_posture(arm, np.array([0.3, 0.0]), "--q0") < 1e-12  # elbow straight
    with warnings.catch_warnings():
        warnings.simplefilter("error", SingularPostureWarning)
        s = check_posture(arm, np.radians([0.0, 90.0]), "--q0")
    # the planar Jacobian's singular values at a right-angle elbow, from its closed form
    l1, l2 = arm.l1, arm.l2
    J = np.array([[-l2, -l2], [l1, 0.0]])
    assert s == pytest.approx(np.linalg.svd(J, compute_uv=False)[-1], rel=1e-12)


def test_continuous_joint_without_range_gets_a_full_turn_and_a_message(tmp_path):
    with pytest.warns(UserWarning, match=r"continuous joint\(s\) turn have no range .* \[arm\] q_min / q_max"):
        arm = from_urdf(_wheel(tmp_path, '\n    <limit velocity="2.0" effort="1"/>'), tool_offset=TOOL)
    np.testing.assert_allclose([arm.q_min[0], arm.q_max[0]], [-np.pi, np.pi])


def test_continuous_joint_takes_the_urdf_range_or_the_override_silently(tmp_path):
    limit = '\n    <limit lower="-6.2832" upper="6.2832" velocity="2.0" effort="1"/>'
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        arm = from_urdf(_wheel(tmp_path, limit), tool_offset=TOOL)
        np.testing.assert_allclose([arm.q_min[0], arm.q_max[0]], [-6.2832, 6.2832])
        bare = _wheel(tmp_path, '\n    <limit velocity="2.0" effort="1"/>')
        arm = from_urdf(bare, tool_offset=TOOL, q_min={"turn": -1.0}, q_max={"turn": 4.0})
        np.testing.assert_allclose([arm.q_min[0], arm.q_max[0]], [-1.0, 4.0])


def test_arm_for_builds_the_arm_of_each_task_with_its_chain():
    for path in TASKS:
        cfg = load_config(path)
        arm = arm_for(cfg)
        assert arm.kind == cfg.task.arm and chain_of(arm) is arm.chain
        q = 0.5 * (arm.q_min + arm.q_max)
        np.testing.assert_allclose(np.asarray(arm.chain.position(q))[: arm.nc], arm.position(q), atol=1e-12)
    assert make_arm("icub", end_effector="wrist").end_effector == "wrist"
    with pytest.raises(ValueError, match="unknown arm 'scara'"):
        make_arm("scara")


def test_pin_workspace_leaves_the_built_in_arms_alone():
    cfg = load_config(ROOT / "configs" / "planar_track.toml")
    assert pin_workspace(cfg) is cfg


def test_joint_bounds_are_counted_against_the_arm():
    data = tomllib.loads((ROOT / "configs" / "planar_joint.toml").read_text())
    data["joint"]["u_max"] = [1.0, 1.0, 1.0]
    with pytest.raises(ConfigError, match=r"joint.u_max: needs one bound per joint \(2 for the planar arm\)"):
        config_from_dict(data)
    data["joint"]["u_max"] = [1.0, 1.5]
    assert config_from_dict(data).joint.u_max == (1.0, 1.5)


def test_arm_rules_follow_the_config_rules_and_are_named_once():
    names = [r.name for r in RULES + ARM_RULES]
    assert len(set(names)) == len(names)
    cfg = load_config(ROOT / "configs" / "so101_track.toml")
    with pytest.raises(ConfigError, match="arm.tip_link: no link 'hand'"):
        with_overrides(cfg, {"arm.tip_link": "hand"})


def test_importing_the_config_alone_brings_the_arm_rules(tmp_path):
    """``from rhnc.config import ...`` runs ``rhnc/__init__``, which imports the factory and its rules."""
    code = (
        "import tomllib, sys; from rhnc.config import config_from_dict; from rhnc.errors import ConfigError\n"
        f"data = tomllib.loads(open({str(ROOT / 'configs' / 'so101_track.toml')!r}).read())\n"
        "data['arm']['tip_link'] = 'hand'\n"
        "try:\n    config_from_dict(data)\nexcept ConfigError as exc:\n    print(exc)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.startswith("arm.tip_link: no link 'hand'")


def test_no_code_below_the_cli_tests_an_arm_class():
    """Callers ask an arm for its ``chain``, ``kind`` or ``description()``, never which class it is."""
    import ast

    arm_classes = {"PlanarArm", "ICubArm", "UrdfArm", "DHChain"}
    offenders = []
    for path in (ROOT / "src" / "rhnc").rglob("*.py"):
        if "cli" in path.parts:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) in ("isinstance", "issubclass"):
                named = {n.id for n in ast.walk(node.args[1]) if isinstance(n, ast.Name)}
                if named & arm_classes:
                    offenders.append(f"{path.name}:{node.lineno}")
    assert offenders == []
