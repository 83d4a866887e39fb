"""The rules across sections of a task config, as a table of named checks.

A field's own range is checked by its section (:mod:`rhnc.config.fields`); what ties fields of several
sections together is a :class:`Rule` of :data:`RULES`, run in order by :func:`apply_rules` on the built
config and the raw tables it came from (some rules ask whether a field was given at all). A rule raises a
:class:`~rhnc.errors.ConfigError` naming the field at fault, or returns the config with a default it implies
filled in.

Rules that need the arm (a URDF chain that must build, a list of joint bounds that must match the arm's
joints) cannot live here: the config knows no arm. :mod:`rhnc.factory`, the layer above the config and the
arms, adds them with :func:`register` when it is imported (``import rhnc`` imports it), and
:func:`apply_rules` runs them after the config's own.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from rhnc.errors import ConfigError

if TYPE_CHECKING:
    from rhnc.config.task import TaskConfig

__all__ = ["ENERGY_ONLY", "RULES", "Rule", "apply_rules", "register"]

ENERGY_ONLY = ("energy", "r", "shape", "q_pos", "q_vel", "q_acc")  # [cost] fields the minjerk kind refuses


@dataclass(frozen=True)
class Rule:
    """A named check across sections.

    Attributes
    ----------
    name
        What it checks, for the table and its tests.
    check
        ``check(cfg, data)`` with ``data`` the raw tables: raises :class:`~rhnc.errors.ConfigError`, or
        returns ``cfg`` with an implied default filled in (``None``: unchanged).
    """

    name: str
    check: Callable[[TaskConfig, Mapping[str, Any]], TaskConfig | None]


def _joint(cfg: TaskConfig) -> bool:
    return cfg.task.space == "joint"


def _fail(message: str) -> None:
    raise ConfigError(message)


def _joint_order(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    if _joint(cfg) and cfg.task.order != 2:
        _fail("task.order: must be 2 with task.space = 'joint' (the command is a joint velocity)")


def _joint_no_delay(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    if _joint(cfg) and cfg.dynamics.delay_steps:
        _fail(
            "dynamics.delay_steps: delay-aware training is for Cartesian tasks; use 0 with "
            "task.space = 'joint' (the joint-limit guard covers the plant's delay)"
        )


def _joint_bounds_positive(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    u_max = cfg.joint.u_max
    if _joint(cfg) and isinstance(u_max, tuple) and min(u_max) <= 0:
        _fail(f"joint.u_max: every bound of a list must be > 0, got {list(u_max)}")


def _joint_section_only_joint(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    if not _joint(cfg) and "joint" in data:
        _fail("[joint]: only used with task.space = 'joint'; remove it")


def _minjerk_no_energy_fields(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    if cfg.cost is not None and cfg.cost.kind == "minjerk":
        for key in ENERGY_ONLY:
            if key in data["cost"]:
                _fail(f"cost.{key}: not used with cost.kind = 'minjerk' (its control weight is dt); remove it")


def _minjerk_order(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    if cfg.cost is not None and cfg.cost.kind == "minjerk" and cfg.task.order != 3:
        _fail("task.order: must be 3 with cost.kind = 'minjerk' (the control is the jerk)")


def _arm_section_with_urdf(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    if (cfg.task.arm == "urdf") != (cfg.arm is not None):
        _fail(
            "[arm]: required with task.arm = 'urdf'"
            if cfg.arm is None
            else f"[arm]: only used with task.arm = 'urdf' (task.arm is {cfg.task.arm!r})"
        )


def _arm_tool_offset_point(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    if cfg.arm is not None and len(cfg.arm.tool_offset) not in (0, 3):
        _fail(f"arm.tool_offset: must be [x, y, z] in metres, got {cfg.arm.tool_offset}")


def _arm_workspace_ball(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    arm = cfg.arm
    if arm is not None and (
        len(arm.workspace_center) not in (0, 3) or (arm.workspace_radius > 0) != bool(arm.workspace_center)
    ):
        _fail("arm.workspace_center: give [x, y, z] together with arm.workspace_radius > 0, or neither")


def _vision_occlusion(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    o = cfg.vision.occlusion
    if o and (len(o) != 2 or o[0] < 0.0 or o[1] <= 0.0):
        _fail(f"vision.occlusion: must be [start, duration] in seconds, start >= 0, duration > 0, got {o}")


def _vision_training_onpolicy(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    if cfg.vision.training == "camera" and cfg.train.onpolicy_fraction == 0:
        _fail(
            "vision.training: 'camera' sees the on-policy states' target motions through the camera; it needs "
            "train.onpolicy_fraction > 0 (a joint task)"
        )


def _amplitudes_ordered(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    if cfg.sampling.amplitude_min > cfg.sampling.amplitude_max:
        _fail("sampling.amplitude_min: must be <= sampling.amplitude_max")


def _acceleration_predictor_task(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    if cfg.dynamics.predictor == "constant_acceleration" and (cfg.task.order != 2 or _joint(cfg)):
        _fail("dynamics.predictor: 'constant_acceleration' is for Cartesian tasks of order 2")


def _acceleration_predictor_estimator(cfg: TaskConfig, data: Mapping[str, Any]) -> TaskConfig | None:
    if cfg.dynamics.predictor != "constant_acceleration":
        return None
    if "kind" not in data.get("estimator", {}):  # the estimator it needs is the default
        cfg = dataclasses.replace(cfg, estimator=dataclasses.replace(cfg.estimator, kind="kalman_ca"))
    if cfg.estimator.kind != "kalman_ca":
        _fail("estimator.kind: the 'constant_acceleration' predictor needs the target's acceleration: use 'kalman_ca'")
    return cfg


def _gauss_newton_sum_of_squares(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    cost = cfg.cost
    if (
        cfg.train.optimizer == "gauss_newton"
        and cost is not None
        and cost.kind == "energy"
        and cost.energy != "quadratic"
    ):
        _fail(
            "train.optimizer: 'gauss_newton' needs a sum-of-squares cost "
            "(cost.energy = 'quadratic' or cost.kind = 'minjerk')"
        )


def _gauss_newton_mean_loss(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    if cfg.train.optimizer == "gauss_newton" and cfg.train.loss != "mean":
        _fail("train.loss: 'gauss_newton' minimises the mean cost (a sum of squares); use loss = 'mean'")


def _one_gate(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    pc = cfg.policy
    if pc.deploy_gate > 0 and (pc.residual == "none" or pc.residual_gate > 0):
        _fail(
            "policy.deploy_gate: a gate set after training is on a residual (policy.residual = 'dls') that has no "
            f"gate of its own (policy.residual_gate = 0); here residual = {pc.residual!r}, residual_gate = "
            f"{pc.residual_gate:g}: set policy.deploy_gate = 0 with them (configs/icub_joint.toml sets one)"
        )


def _joint_training_aids(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    if _joint(cfg):
        return
    if cfg.policy.residual != "none":
        _fail(f"policy.residual: {cfg.policy.residual!r} needs a joint-space task (task.space = 'joint')")
    if cfg.train.pretrain_steps > 0 or cfg.train.onpolicy_fraction > 0 or cfg.train.imitation_weight > 0:
        _fail(
            "train.pretrain_steps, train.onpolicy_fraction, train.imitation_weight: the teacher and on-policy "
            "states are for joint tasks"
        )
    if cfg.train.closed_loop_weight > 0 or cfg.train.finetune_phases:
        _fail(
            "train.closed_loop_weight, train.finetune_steps: the closed-loop objective (on-policy bank) is for "
            "joint tasks"
        )
    if cfg.train.select != "last":
        _fail(f"train.select: {cfg.train.select!r} (closed-loop model selection) needs a joint-space task")


def _one_step_size_per_phase(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    tc = cfg.train
    lr, steps = tc.finetune_learning_rate, tc.finetune_steps
    # no phase (0 steps) reads no step size: a task that turns its phases off keeps its list
    if isinstance(lr, tuple) and steps != 0 and len(lr) != (len(steps) if isinstance(steps, tuple) else 1):
        _fail(
            f"train.finetune_learning_rate: {len(lr)} step sizes for the phases of train.finetune_steps = "
            f"{steps!r}: give one per phase, or one number for all"
        )


def _imitation_has_labels(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    tc = cfg.train
    if tc.imitation_weight > 0 and tc.pretrain_steps == 0 and tc.onpolicy_labels == 0:
        _fail("train.imitation_weight: the imitation term needs labels (train.pretrain_steps or onpolicy_labels > 0)")
    if tc.onpolicy_labels > 0 and (tc.imitation_weight == 0 or tc.onpolicy_fraction == 0):
        _fail(
            "train.onpolicy_labels: labels the on-policy states for the imitation term (needs imitation_weight "
            "> 0 and onpolicy_fraction > 0)"
        )


def _tail_has_stages(cfg: TaskConfig, data: Mapping[str, Any]) -> None:
    if cfg.train.tail_steps > 0 and cfg.dynamics.horizon < 2:
        _fail(
            "train.tail_steps: the tail phase trains stages 1..T-1, and with dynamics.horizon = 1 there are none "
            "(stage 0 is frozen)"
        )


RULES: tuple[Rule, ...] = (
    Rule("joint tasks are of order 2", _joint_order),
    Rule("joint tasks have no delay-aware training", _joint_no_delay),
    Rule("a list of joint bounds is positive", _joint_bounds_positive),
    Rule("[joint] only with task.space = 'joint'", _joint_section_only_joint),
    Rule("minjerk takes no energy-cost field", _minjerk_no_energy_fields),
    Rule("minjerk is of order 3", _minjerk_order),
    Rule("[arm] exactly with task.arm = 'urdf'", _arm_section_with_urdf),
    Rule("arm.tool_offset is a point", _arm_tool_offset_point),
    Rule("arm.workspace_center comes with a radius", _arm_workspace_ball),
    Rule("sampling amplitudes in order", _amplitudes_ordered),
    Rule("vision.occlusion is an interval", _vision_occlusion),
    Rule("delay-aware vision training acts on the on-policy states", _vision_training_onpolicy),
    Rule("the acceleration predictor is for Cartesian order-2 tasks", _acceleration_predictor_task),
    Rule("the acceleration predictor has its estimator", _acceleration_predictor_estimator),
    Rule("gauss_newton needs a sum of squares", _gauss_newton_sum_of_squares),
    Rule("gauss_newton minimises the mean", _gauss_newton_mean_loss),
    Rule("the residual, teacher and on-policy states are for joint tasks", _joint_training_aids),
    Rule("one gate on the residual", _one_gate),
    Rule("the imitation term has labels", _imitation_has_labels),
    Rule("one fine-tune step size per phase", _one_step_size_per_phase),
    Rule("the tail phase has stages to train", _tail_has_stages),
)

_REGISTERED: dict[str, Rule] = {}


def register(rule: Rule) -> None:
    """Add a rule that needs more than the config (the factory's arm rules); one rule per name."""
    _REGISTERED[rule.name] = rule


def apply_rules(cfg: TaskConfig, data: Mapping[str, Any]) -> TaskConfig:
    """``cfg`` through every rule of :data:`RULES`, then the registered ones, in order.

    Raises
    ------
    ConfigError
        From the first rule that fails.
    """
    for rule in RULES + tuple(_REGISTERED.values()):
        cfg = rule.check(cfg, data) or cfg
    return cfg
