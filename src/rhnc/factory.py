"""What needs both a task config and the arms: the arm a config describes, and the config rules that need it.

The layer above :mod:`rhnc.config` and :mod:`rhnc.arms` (neither imports the other). Imported, it adds to the
config's rule table (:func:`rhnc.config.rules.register`) the rules that build the arm: an ``[arm]`` section
whose chain does not build, and a list of joint bounds that does not match the arm's joints, are refused by
:func:`~rhnc.config.config_from_dict` (so by :func:`~rhnc.config.load_config` and
:func:`~rhnc.config.with_overrides`) with a :class:`~rhnc.errors.ConfigError` naming the field. ``import rhnc``
imports this module.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rhnc.arms import from_urdf, icub_left_arm, planar_arm
from rhnc.arms.urdf import UrdfArm, UrdfError
from rhnc.config import ArmSection, TaskConfig, with_overrides
from rhnc.config.rules import Rule, register
from rhnc.errors import ConfigError
from rhnc.interfaces import Arm

__all__ = ["ARM_RULES", "arm_for", "check_arm_section", "make_arm", "pin_workspace"]


def make_arm(name: str, **kwargs) -> Arm:
    """The arm named in a task config (``"planar"`` or ``"icub"``; ``kwargs`` go to :func:`icub_left_arm`)."""
    if name == "planar":
        return planar_arm()
    if name == "icub":
        return icub_left_arm(**kwargs)
    raise ValueError(f"unknown arm {name!r}; allowed: 'planar', 'icub'")


def _urdf_arm(s: ArmSection) -> UrdfArm:
    """The arm of an ``[arm]`` section."""
    return from_urdf(
        s.urdf,
        s.base_link or None,
        s.tip_link or None,
        s.locked,
        s.tool_offset or None,
        q_home=s.q_home or None,
        q_min=s.q_min,
        q_max=s.q_max,
        qd_max=s.qd_max,
        workspace=(s.workspace_center, s.workspace_radius) if s.workspace_radius > 0 else None,
    )


def check_arm_section(section: ArmSection) -> None:
    """Build the arm of an ``[arm]`` section to check it.

    Raises
    ------
    ConfigError
        Naming the field at fault (``arm.tip_link: no link 'hand'; links: ...``).
    """
    try:
        _urdf_arm(section)
    except UrdfError as exc:
        raise ConfigError(f"arm.{'urdf' if exc.field == 'source' else exc.field}: {exc}") from None


def arm_for(cfg: TaskConfig) -> Arm:
    """The arm a task config describes (``task.arm``, ``task.end_effector`` for the iCub, ``[arm]`` for a URDF)."""
    if cfg.task.arm == "urdf":
        assert cfg.arm is not None  # a validated config has [arm] exactly with task.arm = 'urdf'
        return _urdf_arm(cfg.arm)
    if cfg.task.arm == "icub":
        return make_arm("icub", end_effector=cfg.task.end_effector)
    return make_arm(cfg.task.arm)


def pin_workspace(cfg: TaskConfig) -> TaskConfig:
    """``cfg`` with the URDF arm's computed workspace ball written into ``[arm]`` (so a controller file keeps
    the ball its controller was trained and tracked in); other configs unchanged."""
    if cfg.arm is None or cfg.arm.workspace_radius > 0:
        return cfg
    arm = arm_for(cfg)
    return with_overrides(
        cfg,
        {
            "arm.workspace_center": [float(v) for v in arm.workspace_center],
            "arm.workspace_radius": arm.workspace_radius,
        },
    )


def _arm_section_builds(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    if cfg.arm is not None:
        check_arm_section(cfg.arm)


def _joint_bounds_per_joint(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    u_max = cfg.joint.u_max
    if cfg.task.space == "joint" and isinstance(u_max, tuple):
        count = arm_for(cfg).n_joints
        if len(u_max) != count:
            raise ConfigError(
                f"joint.u_max: needs one bound per joint ({count} for the {cfg.task.arm} arm) or one "
                f"value for all, got {len(u_max)}"
            )


ARM_RULES = (
    Rule("the [arm] chain builds", _arm_section_builds),
    Rule("a list of joint bounds has one per joint", _joint_bounds_per_joint),
)
for _rule in ARM_RULES:
    register(_rule)
