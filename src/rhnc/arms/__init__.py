"""Arm models. Every arm offers the same interface.

``n_joints``, ``nc`` (task-space dimension), ``q_min``/``q_max`` (rad, arrays
``(n_joints,)``), ``q_home``, ``position(q) -> (nc,)`` and ``jacob0(q) -> (nc,
n_joints)`` (NumPy or JAX inputs, batched over leading axes of ``q``), ``fkine(q) -> (4, 4)`` homogeneous transform
of the end effector in the arm's base frame, ``project_reachable(p)`` (the
nearest reachable point), and ``workspace_center``/``workspace_radius`` (a ball
inside the reachable set where generated target motions live).
"""

from rhnc.arms.chain import SerialChain, chain_of
from rhnc.arms.dh import DHChain
from rhnc.arms.icub import ICubArm, icub_left_arm
from rhnc.arms.planar import PlanarArm, planar_arm
from rhnc.arms.urdf import UrdfArm, from_urdf

__all__ = [
    "DHChain",
    "ICubArm",
    "PlanarArm",
    "SerialChain",
    "UrdfArm",
    "arm_for",
    "chain_of",
    "check_arm_section",
    "from_urdf",
    "icub_left_arm",
    "make_arm",
    "pin_workspace",
    "planar_arm",
]


def make_arm(name: str, **kwargs):
    """The arm named in a task config (``"planar"`` or ``"icub"``)."""
    if name == "planar":
        return planar_arm()
    if name == "icub":
        return icub_left_arm(**kwargs)
    raise ValueError(f"unknown arm {name!r}; allowed: 'planar', 'icub'")


def _urdf_arm(s) -> UrdfArm:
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


def check_arm_section(section) -> None:
    """Build the arm of an ``[arm]`` section to check it; a wrong field is a ConfigError naming it."""
    from rhnc.arms.urdf import UrdfError
    from rhnc.errors import ConfigError

    if len(section.tool_offset) not in (0, 3):
        raise ConfigError(f"arm.tool_offset: must be [x, y, z] in metres, got {section.tool_offset}")
    if len(section.workspace_center) not in (0, 3) or (section.workspace_radius > 0) != bool(section.workspace_center):
        raise ConfigError("arm.workspace_center: give [x, y, z] together with arm.workspace_radius > 0, or neither")
    try:
        _urdf_arm(section)
    except UrdfError as exc:
        raise ConfigError(f"arm.{'urdf' if exc.field == 'source' else exc.field}: {exc}") from None


def arm_for(cfg):
    """The arm a task config describes (``task.arm``, ``task.end_effector`` for the iCub, ``[arm]`` for a URDF)."""
    if cfg.task.arm == "urdf":
        return _urdf_arm(cfg.arm)
    if cfg.task.arm == "icub":
        return make_arm("icub", end_effector=cfg.task.end_effector)
    return make_arm(cfg.task.arm)


def pin_workspace(cfg):
    """``cfg`` with the URDF arm's computed workspace ball written into ``[arm]`` (so a controller file keeps
    the ball its controller was trained and tracked in); other configs unchanged."""
    if cfg.task.arm != "urdf" or cfg.arm.workspace_radius > 0:
        return cfg
    from rhnc.config import with_overrides

    arm = arm_for(cfg)
    return with_overrides(
        cfg,
        {
            "arm.workspace_center": [float(v) for v in arm.workspace_center],
            "arm.workspace_radius": arm.workspace_radius,
        },
    )
