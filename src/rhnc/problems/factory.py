"""The problem, its state layout and its dimensions from a task config, whatever its space.

Above both problems (:mod:`rhnc.problems.cartesian`, :mod:`rhnc.problems.joint`): the one place that
dispatches on ``task.space``.
"""

from __future__ import annotations

from rhnc.config import TaskConfig
from rhnc.factory import arm_for
from rhnc.interfaces import Arm, Problem
from rhnc.problems.cartesian import build_problem, cartesian_layout
from rhnc.problems.joint import build_joint_problem, joint_layout
from rhnc.problems.layout import StateLayout

__all__ = ["problem_for", "layout_for", "dimensions", "input_angles"]


def problem_for(cfg: TaskConfig, arm: Arm | None = None) -> Problem:
    """The problem a task config describes, whatever its space (``arm`` defaults to the config's arm).

    A Cartesian task gives a :class:`rhnc.problems.cartesian.CartesianProblem` (:func:`build_problem`); a joint-space one
    (``task.space = 'joint'``) a :class:`rhnc.problems.joint.JointProblem`.
    """
    if cfg.task.space == "joint":
        return build_joint_problem(cfg, arm)
    return build_problem(cfg, arm)


def layout_for(cfg: TaskConfig, arm: Arm | None = None) -> StateLayout:
    """The state layout of the problem a task config describes, without building the problem.

    ``arm`` (default the config's) names the joints of a joint-space state; a Cartesian one does not read it.
    """
    if cfg.task.space == "joint":
        return joint_layout(cfg, arm_for(cfg) if arm is None else arm)
    return cartesian_layout(cfg)


def dimensions(cfg: TaskConfig) -> tuple[int, int]:
    """State and command dimensions ``(n, m)`` of the problem a config describes (without building it)."""
    if cfg.task.space == "joint":
        layout = joint_layout(cfg, arm_for(cfg))
        return layout.n, layout.nq
    return cartesian_layout(cfg).n, cfg.nc


def input_angles(cfg: TaskConfig) -> int:
    """Leading state entries whose cos and sin the networks also see (:func:`rhnc.policy.network.input_map`)."""
    if cfg.task.space == "joint" and cfg.joint.features == "trig":
        return dimensions(cfg)[1]  # the joint angles, one per joint command
    return 0
