"""Arm models. Every arm offers the same interface (:class:`rhnc.interfaces.Arm`).

``n_joints``, ``nc`` (task-space dimension), ``q_min``/``q_max`` (rad, arrays
``(n_joints,)``), ``q_home``, ``position(q) -> (nc,)`` and ``jacob0(q) -> (nc,
n_joints)`` (NumPy or JAX inputs, batched over leading axes of ``q``), ``fkine(q) -> (4, 4)`` homogeneous transform
of the end effector in the arm's base frame, ``project_reachable(p)`` (the
nearest reachable point), ``workspace_center``/``workspace_radius`` (a ball
inside the reachable set where generated target motions live), ``chain`` (its
kinematics as a :class:`~rhnc.arms.chain.SerialChain`), ``kind`` (the
``task.arm`` name of its model: ``"planar"``, ``"icub"``, ``"urdf"``) and
``description()`` (what the browser page draws it from).

The arm of a task config is built by :func:`rhnc.factory.arm_for`, above both the config and the arms.
"""

from rhnc.arms.chain import SerialChain, chain_of
from rhnc.arms.dh import DHChain
from rhnc.arms.icub import ICubArm, icub_left_arm
from rhnc.arms.planar import PlanarArm, planar_arm
from rhnc.arms.reach import SingularPostureWarning, check_posture
from rhnc.arms.urdf import UrdfArm, from_urdf

__all__ = [
    "DHChain",
    "ICubArm",
    "PlanarArm",
    "SerialChain",
    "SingularPostureWarning",
    "UrdfArm",
    "chain_of",
    "check_posture",
    "from_urdf",
    "icub_left_arm",
    "planar_arm",
]
