"""Arm models. Every arm offers the same interface.

``n_joints``, ``nc`` (task-space dimension), ``q_min``/``q_max`` (rad, arrays
``(n_joints,)``), ``q_home``, ``position(q) -> (nc,)`` and ``jacob0(q) -> (nc,
n_joints)`` (NumPy or JAX inputs, batched over leading axes of ``q``), ``fkine(q) -> (4, 4)`` homogeneous transform
of the end effector in the arm's base frame, ``project_reachable(p)`` (the
nearest reachable point), and ``workspace_center``/``workspace_radius`` (a ball
inside the reachable set where generated target motions live).
"""

from .chain import SerialChain, chain_of
from .dh import DHChain
from .icub import ICubArm, icub_left_arm
from .planar import PlanarArm, planar_arm

__all__ = ["DHChain", "ICubArm", "PlanarArm", "SerialChain", "arm_for", "chain_of", "icub_left_arm", "make_arm", "planar_arm"]


def make_arm(name: str, **kwargs):
    """The arm named in a task config (``"planar"`` or ``"icub"``)."""
    if name == "planar":
        return planar_arm()
    if name == "icub":
        return icub_left_arm(**kwargs)
    raise ValueError(f"unknown arm {name!r}; allowed: 'planar', 'icub'")


def arm_for(cfg):
    """The arm a task config describes (``task.arm``, and ``task.end_effector`` for the iCub)."""
    if cfg.task.arm == "icub":
        return make_arm("icub", end_effector=cfg.task.end_effector)
    return make_arm(cfg.task.arm)
