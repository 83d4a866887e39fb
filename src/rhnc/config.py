"""Task configuration: a TOML file validated into frozen dataclasses.

A task file has the sections below; ``[task]``, ``[dynamics]``, ``[cost]`` and
``[bounds]`` are required, the others fall back to the defaults documented on
each field. Every field is checked for type and range, and an unknown or
missing field is refused with a :class:`~rhnc.errors.ConfigError` naming it
(``cost.r: must be >= 0, got -1``). Units are SI: metres, seconds, radians.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import MISSING, dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping

from .costs import ENERGY_KINDS
from .errors import ConfigError
from .targets import MOTIONS

__all__ = [
    "TaskSection",
    "DynamicsSection",
    "CostSection",
    "BoundsSection",
    "SamplingSection",
    "JointSection",
    "PolicySection",
    "TrainSection",
    "PlantSection",
    "EstimatorSection",
    "TrackSection",
    "FaultsSection",
    "ArmSection",
    "TaskConfig",
    "ProblemConfig",
    "RunConfig",
    "PROBLEM_SECTIONS",
    "TRAINING_SECTIONS",
    "RUN_SECTIONS",
    "DISCRETISATIONS",
    "OPTIMIZERS",
    "PLANT_MODELS",
    "load_config",
    "config_from_dict",
    "config_to_dict",
    "check_field",
    "read_toml",
    "with_overrides",
]


# Registries of allowed values that no other module owns (the control costs are costs.ENERGY_KINDS, the target
# motions targets.MOTIONS); the fields below and the command line's choices read them.
DISCRETISATIONS = ("exact", "euler")
OPTIMIZERS = ("adam", "sgd", "gauss_newton")
PLANT_MODELS = ("kinematic", "mujoco")


def _f(
    default: Any = MISSING,
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    choices: tuple | None = None,
    doc: str = "",
) -> Any:
    """A config field with its allowed range or choices kept as metadata (a list or table default is copied)."""
    meta = {"ge": ge, "gt": gt, "le": le, "choices": choices, "doc": doc}
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: type(default)(default), metadata=meta)
    return field(default=default, metadata=meta)


def _allowed(meta: Mapping[str, Any]) -> str:
    if meta["choices"] is not None:
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    parts = []
    if meta["gt"] is not None:
        parts.append(f"> {meta['gt']}")
    if meta["ge"] is not None:
        parts.append(f">= {meta['ge']}")
    if meta["le"] is not None:
        parts.append(f"<= {meta['le']}")
    return " and ".join(parts) if parts else "any value"


def _check(section: str, obj: Any) -> None:
    """Validate every field of a section dataclass against its metadata."""
    for f in fields(obj):
        name, value, meta = f"{section}.{f.name}", getattr(obj, f.name), f.metadata
        if f.type in ("list", "dict"):
            object.__setattr__(obj, f.name, _numbers(name, f.type, value))
            continue
        if f.type.endswith(" | tuple"):  # a number or a non-empty list of numbers, each checked alike
            item = f.type.split(" ")[0]
            if isinstance(value, (list, tuple)):
                if not value:
                    raise ConfigError(f"{name}: must be a {item} or a non-empty list of them, got []")
                value = tuple(_checked_value(f"{name}[{i}]", item, v, meta) for i, v in enumerate(value))
            else:
                value = _checked_value(name, item, value, meta)
            object.__setattr__(obj, f.name, value)
            continue
        if f.type == "int | str" and value == "all":  # a count, or every one there is
            continue
        if f.type == "int | str" and not (isinstance(value, int) and not isinstance(value, bool)):
            raise ConfigError(f"{name}: must be a whole number ({_allowed(meta)}) or 'all', got {value!r}")
        object.__setattr__(obj, f.name, _checked_value(name, str(f.type).split(" ")[0], value, meta))


def _checked_value(name: str, type_name: str, value: Any, meta: Mapping[str, Any]) -> Any:
    """``value`` checked against a field's type and metadata (ints given for floats become floats)."""
    kind = {"int": int, "float": float, "str": str}[type_name]
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise ConfigError(f"{name}: must be a {type_name} ({_allowed(meta)}), got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{name}: must be a finite number, got {value}")
    bad = (
        (meta["choices"] is not None and value not in meta["choices"])
        or (meta["gt"] is not None and not value > meta["gt"])
        or (meta["ge"] is not None and not value >= meta["ge"])
        or (meta["le"] is not None and not value <= meta["le"])
    )
    if bad:
        raise ConfigError(f"{name}: must be {_allowed(meta)}, got {value!r}")
    return value


def _numbers(name: str, kind: str, value: Any) -> Any:
    """A list of finite numbers, or a table of them by name, as floats (``kind`` ``"list"`` or ``"dict"``)."""
    items = (
        value.items()
        if kind == "dict" and isinstance(value, dict)
        else enumerate(value)
        if (kind == "list" and isinstance(value, list))
        else None
    )
    what = "a list of numbers" if kind == "list" else "a table of numbers by joint name (name = value)"
    if items is None:
        raise ConfigError(f"{name}: must be {what}, got {value!r}")
    out = {}
    for k, v in items:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{name}: must be {what}; {k!r} is {v!r}, not a finite number")
        out[k] = float(v)
    return list(out.values()) if kind == "list" else out


@dataclass(frozen=True)
class TaskSection:
    name: str = _f(doc="short task name, used in file names")
    arm: str = _f(choices=("planar", "icub", "urdf"), doc="arm model ('urdf': the chain of the [arm] section)")
    order: int = _f(2, choices=(2, 3), doc="2: state (p, v), command = acceleration; 3: (p, v, a), command = jerk")
    end_effector: str = _f("palm", choices=("palm", "wrist"), doc="iCub end-effector frame (ignored by the planar arm)")
    space: str = _f(
        "cartesian",
        choices=("cartesian", "joint"),
        doc="cartesian: the networks command the end effector's acceleration, mapped to the joints by "
        "resolved rate; joint: they command the joint velocities directly ([joint] section)",
    )


@dataclass(frozen=True)
class DynamicsSection:
    dt: float = _f(gt=0.0, le=1.0, doc="control period [s]")
    horizon: int = _f(ge=1, le=2000, doc="number of stages T of the finite-horizon problem")
    discretisation: str = _f(
        "exact", choices=DISCRETISATIONS, doc="zero-order hold (exact) or explicit Euler (the paper's)"
    )
    predictor: str = _f(
        "constant_velocity",
        choices=("hold", "constant_velocity", "constant_acceleration"),
        doc="target prediction over the horizon: stays put (paper), keeps its estimated velocity, or "
        "keeps its estimated acceleration (an exogenous state; needs an estimator of it)",
    )
    delay_steps: int = _f(
        0,
        ge=0,
        le=20,
        doc="delay-aware training: commands act this many steps late; the state "
        "is augmented with the commands in flight (set it to plant.delay_steps)",
    )


@dataclass(frozen=True)
class CostSection:
    kind: str = _f(choices=("energy", "minjerk"), doc="eq. (2) energy + proximity, or eq. (1) minimum jerk")
    energy: str = _f("quadratic_quartic", choices=ENERGY_KINDS, doc="convex control cost c(u) per axis (energy kind)")
    r: float = _f(0.01, ge=0.0, le=1e6, doc="weight of c(u) (energy kind; minjerk uses dt)")
    shape: float = _f(
        0.5, gt=0.0, le=1e3, doc="quartic weight kappa in r(u^2 + kappa u^4/U^2), or log-cosh scale as a fraction of U"
    )
    q_pos: float = _f(1.0, ge=0.0, le=1e9, doc="stage weight on the position error [1/m^2] (energy kind)")
    q_vel: float = _f(0.0, ge=0.0, le=1e9, doc="stage weight on the velocity error [s^2/m^2] (energy kind)")
    q_acc: float = _f(0.0, ge=0.0, le=1e9, doc="stage weight on the acceleration error (order 3, energy kind)")
    terminal_pos: float = _f(1.0, ge=0.0, le=1e9, doc="terminal weight on the position error")
    terminal_vel: float = _f(0.0, ge=0.0, le=1e9, doc="terminal weight on the velocity error")
    terminal_acc: float = _f(0.0, ge=0.0, le=1e9, doc="terminal weight on the acceleration error (order 3)")


@dataclass(frozen=True)
class BoundsSection:
    u_max: float = _f(gt=0.0, le=1e8, doc="bound U on every command component (m/s^2 for order 2, m/s^3 for order 3)")


@dataclass(frozen=True)
class SamplingSection:
    ee_speed_max: float = _f(
        0.3, ge=0.0, le=10.0, doc="end-effector speeds of the initial states drawn up to this [m/s] (order 2)"
    )
    target_speed_max: float = _f(
        0.3,
        ge=0.0,
        le=10.0,
        doc="target speeds drawn up to this [m/s] (constant_velocity and constant_acceleration predictors)",
    )
    target_accel_max: float = _f(
        1.0, ge=0.0, le=100.0, doc="target accelerations drawn up to this [m/s^2] (constant_acceleration predictor)"
    )
    amplitude_min: float = _f(0.02, ge=0.0, le=10.0, doc="smallest start-goal distance [m] (order 3)")
    amplitude_max: float = _f(0.25, gt=0.0, le=10.0, doc="largest start-goal distance [m] (order 3)")
    near_fraction: float = _f(
        0.0,
        ge=0.0,
        le=1.0,
        doc="share of order-2 initial states whose error is shrunk by a "
        "log-uniform factor in [near_scale_min, 1]: the small errors of closed-loop tracking",
    )
    near_scale_min: float = _f(0.01, gt=0.0, le=1.0, doc="smallest shrink factor of the near states")


@dataclass(frozen=True)
class JointSection:
    """Joint-space tasks (``task.space = "joint"``): command bound, network input and cost (see :mod:`rhnc.joint`)."""

    u_max: float | tuple = _f(
        0.0,
        ge=0.0,
        le=100.0,
        doc="bound U_j on each joint velocity command [rad/s]: one "
        "value for every joint or a list with one per joint; 0: the arm's speed limits qd_max within plant.joint_speed_max",
    )
    features: str = _f(
        "trig",
        choices=("trig", "state"),
        doc="network input: the state and the cos and sin of the joint angles (trig), or the state only",
    )
    q_e: float = _f(1000.0, ge=0.0, le=1e9, doc="stage weight on the Cartesian error ||e_{t+1}||^2 [1/m^2]")
    terminal_e: float = _f(
        1000.0, ge=0.0, le=1e9, doc="terminal weight on ||e_T||^2, added to the last stage's [1/m^2]"
    )
    r: float = _f(0.01, ge=0.0, le=1e6, doc="weight of the effort sum_j (u_j / U_j)^2")
    q_post: float = _f(0.01, ge=0.0, le=1e6, doc="redundant arms: weight on ||q_{t+1} - q_home||^2 [1/rad^2]")
    q_lim: float = _f(100.0, ge=0.0, le=1e9, doc="weight of the barrier on the joint limits and coupled constraints")
    limit_margin: float = _f(
        0.0873,
        gt=0.0,
        le=1.0,
        doc="the barrier starts this far inside each limit [rad] (scaled by the row norm for coupled constraints)",
    )
    speed_fraction: float = _f(
        0.5, ge=0.0, le=1.0, doc="initial servo velocities drawn uniformly within this fraction of +-U_j"
    )


@dataclass(frozen=True)
class PolicySection:
    hidden: int | tuple = _f(
        32,
        ge=1,
        le=4096,
        doc="hidden units nu of every stage network: one number (one hidden "
        "layer, the paper's) or a list, one entry per hidden layer",
    )
    residual: str = _f(
        "none",
        choices=("none", "dls"),
        doc="joint tasks: 'dls' makes the networks a residual on the damped-least-squares law, "
        "u = clip(u_law + residual_scale U tanh(net)) (rhnc.policy_residual); 'none': the networks are the command",
    )
    residual_scale: float = _f(1.0, gt=0.0, le=2.0, doc="residual: its largest share rho of the bound U")
    residual_gate: float = _f(
        0.0,
        ge=0.0,
        le=1.0,
        doc="residual: shrinks it near the target by ||e|| / sqrt(||e||^2 + gate^2) [m]; 0: no shrinking",
    )

    @property
    def layers(self) -> tuple[int, ...]:
        """Hidden-layer widths, first to last."""
        return self.hidden if isinstance(self.hidden, tuple) else (self.hidden,)


@dataclass(frozen=True)
class TrainSection:
    steps: int = _f(3000, ge=1, doc="optimisation steps")
    batch: int = _f(256, ge=1, doc="initial states drawn afresh at every step")
    optimizer: str = _f(
        "adam",
        choices=OPTIMIZERS,
        doc="adam with a decaying step, the paper's stochastic gradient, or Gauss-Newton "
        "(Levenberg-Marquardt, for stiff sum-of-squares costs such as minimum jerk)",
    )
    learning_rate: float = _f(0.003, gt=0.0, le=10.0, doc="initial step size (alpha0 for sgd)")
    lr_final: float = _f(0.01, gt=0.0, le=1.0, doc="adam: final step size as a fraction of the initial one")
    momentum: float = _f(0.9, ge=0.0, le=1.0, doc="sgd: momentum eta of eq. (10)")
    rm_c: float = _f(1000.0, gt=0.0, le=1e9, doc="sgd: Robbins-Monro step alpha0 * c / (c + k)")
    loss: str = _f(
        "mean",
        choices=("mean", "log"),
        doc="training objective: the mean cost E[J] (eq. 8), or the mean log cost E[log(J + eps)], which "
        "weighs every sample by its own scale (the per-sample optimum is the same; small-cost states count)",
    )
    loss_eps: float = _f(1e-4, gt=0.0, le=1e6, doc="log loss: eps of log(J + eps)")
    pretrain_steps: int = _f(
        0,
        ge=0,
        le=1000000,
        doc="joint tasks: imitation steps on the batch optimiser's optimal commands (rhnc.training.teacher) "
        "before the ERIM objective; 0: none",
    )
    pretrain_learning_rate: float = _f(0.003, gt=0.0, le=10.0, doc="pretraining: Adam's initial step size")
    teacher_states: int = _f(2048, ge=16, le=1000000, doc="pretraining: states solved by the batch optimiser")
    teacher_iterations: int = _f(30, ge=1, le=10000, doc="pretraining: Levenberg-Marquardt iterations per state")
    onpolicy_fraction: float = _f(
        0.0,
        ge=0.0,
        le=0.95,
        doc="joint tasks: share of every batch drawn from the states the current networks' closed loops visit "
        "on generated target motions (rhnc.training.onpolicy), re-collected every onpolicy_every steps; 0: none",
    )
    onpolicy_every: int = _f(500, ge=1, le=1000000, doc="on-policy states re-collected every this many steps")
    validation: int = _f(2048, ge=1, doc="size of the fixed validation set")
    eval_every: int = _f(100, ge=1, doc="validation cost computed every this many steps")
    seed: int = _f(0, ge=0, doc="seed of initialisation and sampling")
    dtype: str = _f(
        "float32",
        choices=("float32", "float64"),
        doc="floating-point type of training (float64 turns on JAX's x64 mode for the whole process)",
    )
    cg_iterations: int = _f(100, ge=1, doc="gauss_newton: conjugate-gradient iterations per step")
    lm_damping: float = _f(1.0, gt=0.0, doc="gauss_newton: initial damping, a multiple of the mean curvature")
    devices: int | str = _f(
        1,
        ge=1,
        le=4096,
        doc="devices one training is split across (the batch and the validation "
        "set are divided among them; both must be multiples of the count), or 'all' JAX sees",
    )


@dataclass(frozen=True)
class PlantSection:
    model: str = _f("kinematic", choices=PLANT_MODELS, doc="plant simulated in closed loop")
    servo_tau: float = _f(0.02, ge=0.0, le=1.0, doc="time constant of the joint velocity servos [s] (0: ideal)")
    delay_steps: int = _f(0, ge=0, le=50, doc="transport delay of the joint commands [control steps]")
    joint_speed_max: float = _f(3.0, gt=0.0, le=100.0, doc="joint velocity limit [rad/s]")
    damping: float = _f(0.02, gt=0.0, le=1.0, doc="damped-least-squares lambda_max near singularities")
    guard_steps: int = _f(
        5,
        ge=0,
        le=50,
        doc="the joint-limit guard also treats the last this-many applied commands "
        "as possibly still in flight (towards a limit only): covers an unmodelled delay that long",
    )
    posture_gain: float = _f(
        0.5, ge=0.0, le=100.0, doc="redundant arms: null-space pull towards the home posture [1/s]"
    )
    limit_gain: float = _f(
        1.0,
        ge=0.0,
        le=100.0,
        doc="redundant arms: null-space push away from joint limits and cable constraints [rad/s]",
    )


@dataclass(frozen=True)
class EstimatorSection:
    kind: str = _f(
        "kalman",
        choices=("kalman", "kalman_ca", "alpha_beta"),
        doc="target estimator: Kalman filter on a constant-velocity model (velocity), on a "
        "constant-acceleration model (velocity and acceleration), or an alpha-beta filter",
    )
    accel_std: float = _f(3.0, gt=0.0, le=1e3, doc="kalman: target acceleration noise [m/s^2]")
    jerk_std: float = _f(
        30.0, gt=0.0, le=1e5, doc="kalman_ca: target jerk noise [m/s^3] (larger: less lag, more noise)"
    )
    meas_std: float = _f(0.002, gt=0.0, le=10.0, doc="kalman, kalman_ca: position measurement noise assumed [m]")
    alpha: float = _f(0.5, gt=0.0, le=1.0, doc="alpha_beta: position gain")
    beta: float = _f(0.1, gt=0.0, le=2.0, doc="alpha_beta: velocity gain")


@dataclass(frozen=True)
class TrackSection:
    duration: float = _f(10.0, gt=0.0, le=1e6, doc="closed-loop run length [s]")
    target: str = _f("lissajous", choices=MOTIONS, doc="target motion")
    target_speed: float = _f(0.15, ge=0.0, le=10.0, doc="typical target speed of the generated motions [m/s]")
    measurement_noise: float = _f(0.0, ge=0.0, le=0.1, doc="std of the noise on the measured target position [m]")
    seed: int = _f(0, ge=0, doc="seed of the target motion and the noise")


@dataclass(frozen=True)
class FaultsSection:
    """Faults injected in closed loop (all off by default); the controller is not told of them."""

    dropout: float = _f(0.0, ge=0.0, le=0.9, doc="probability that a target measurement is lost")
    extra_delay_steps: int = _f(0, ge=0, le=50, doc="actuation delay beyond plant.delay_steps [control steps]")
    servo_tau_scale: float = _f(1.0, gt=0.0, le=20.0, doc="actual servo lag as a multiple of plant.servo_tau")
    gain_error: float = _f(0.0, ge=-0.5, le=0.5, doc="relative error of the joint velocity servos' gain")
    jitter: float = _f(0.0, ge=0.0, le=0.5, doc="control period drawn uniformly in dt * [1 - jitter, 1 + jitter]")


@dataclass(frozen=True)
class ArmSection:
    """A serial chain of a URDF robot model, the arm of ``task.arm = "urdf"`` (see :func:`rhnc.arms.from_urdf`).

    Joint values are radians (metres for prismatic joints), tables are by joint name.
    """

    urdf: str = _f(doc="URDF file (relative to the config file) or 'example-robot-data:<robot>'")
    base_link: str = _f("", doc="first link of the chain (default: the URDF's root link)")
    tip_link: str = _f("", doc="end-effector link (default: the only end link below base_link)")
    locked: dict = _f({}, doc="chain joints held at a value, e.g. { torso_pitch = 0.0 }")
    tool_offset: list = _f([], doc="end-effector point [x, y, z] in the tip link's frame [m] (default: its origin)")
    q_home: list = _f([], doc="start posture, one value per moving joint in chain order (default: mid-limits)")
    q_min: dict = _f({}, doc="lower joint limits overriding the URDF's")
    q_max: dict = _f({}, doc="upper joint limits overriding the URDF's")
    qd_max: dict = _f({}, doc="joint velocity limits overriding the URDF's [rad/s, m/s]")
    workspace_center: list = _f(
        [],
        doc="centre [x, y, z] of the generated target motions [m] (default: computed "
        "from the reachable set when training and stored in the controller file)",
    )
    workspace_radius: float = _f(0.0, ge=0.0, le=10.0, doc="their radius [m] (0: computed with the centre)")


_SECTIONS = {
    "task": TaskSection,
    "dynamics": DynamicsSection,
    "cost": CostSection,
    "bounds": BoundsSection,
    "sampling": SamplingSection,
    "joint": JointSection,
    "policy": PolicySection,
    "train": TrainSection,
    "plant": PlantSection,
    "estimator": EstimatorSection,
    "track": TrackSection,
    "faults": FaultsSection,
    "arm": ArmSection,
}
_REQUIRED = ("task", "dynamics", "cost", "bounds")
_CARTESIAN_ONLY = ("cost", "bounds")
_JOINT_COUNT = {"planar": 2, "icub": 7}
_ENERGY_ONLY = ("energy", "r", "shape", "q_pos", "q_vel", "q_acc")


@dataclass(frozen=True)
class TaskConfig:
    """A whole task: arm, dynamics, cost, bounds, sampling, network, training, closed loop."""

    task: TaskSection
    dynamics: DynamicsSection
    cost: CostSection | None = None  # None for joint-space tasks: their cost and bound are in [joint]
    bounds: BoundsSection | None = None
    sampling: SamplingSection = field(default_factory=SamplingSection)
    joint: JointSection = field(default_factory=JointSection)
    policy: PolicySection = field(default_factory=PolicySection)
    train: TrainSection = field(default_factory=TrainSection)
    plant: PlantSection = field(default_factory=PlantSection)
    estimator: EstimatorSection = field(default_factory=EstimatorSection)
    track: TrackSection = field(default_factory=TrackSection)
    faults: FaultsSection = field(default_factory=FaultsSection)
    arm: ArmSection | None = None

    @property
    def nc(self) -> int:
        """Task-space dimension: 2 for the planar arm, 3 for the others."""
        return 2 if self.task.arm == "planar" else 3

    @property
    def problem(self) -> ProblemConfig:
        """The sections that define the problem and the controller (:data:`PROBLEM_SECTIONS`)."""
        return ProblemConfig(**{name: getattr(self, name) for name in PROBLEM_SECTIONS})

    @property
    def run(self) -> RunConfig:
        """The sections only a closed-loop run reads (:data:`RUN_SECTIONS`)."""
        return RunConfig(**{name: getattr(self, name) for name in RUN_SECTIONS})


# The lifecycle of a task's settings: what defines the problem and the controller (a controller is only valid
# for these), what only training reads ([train]), and what only a closed-loop run reads. The joint-space
# problem takes its servo lag from plant.servo_tau, the servo model it is trained for.
PROBLEM_SECTIONS = ("task", "dynamics", "cost", "bounds", "joint", "sampling", "policy", "arm")
TRAINING_SECTIONS = ("train",)
RUN_SECTIONS = ("plant", "estimator", "track", "faults")


@dataclass(frozen=True)
class ProblemConfig:
    """The sections of a :class:`TaskConfig` that define the problem and the controller."""

    task: TaskSection
    dynamics: DynamicsSection
    cost: CostSection | None
    bounds: BoundsSection | None
    joint: JointSection
    sampling: SamplingSection
    policy: PolicySection
    arm: ArmSection | None


@dataclass(frozen=True)
class RunConfig:
    """The sections of a :class:`TaskConfig` that only a closed-loop run reads: plant, estimator, target, faults."""

    plant: PlantSection
    estimator: EstimatorSection
    track: TrackSection
    faults: FaultsSection


def _section(name: str, table: Any) -> Any:
    cls = _SECTIONS[name]
    if not isinstance(table, dict):
        raise ConfigError(f"[{name}]: must be a table of fields, got {table!r}")
    known = {f.name: f for f in fields(cls)}
    for key in table:
        if key not in known:
            raise ConfigError(f"{name}.{key}: unknown field; allowed: {', '.join(known)}")
    for key, f in known.items():
        if key not in table and f.default is MISSING and f.default_factory is MISSING:
            raise ConfigError(f"{name}.{key}: missing required field ({f.metadata['doc']}; {_allowed(f.metadata)})")
    obj = cls(**table)
    _check(name, obj)
    return obj


def config_from_dict(data: Mapping[str, Any]) -> TaskConfig:
    """Build and validate a :class:`TaskConfig` from a nested mapping (a parsed TOML file).

    Raises
    ------
    ConfigError
        Naming the first field that is unknown, missing or out of range.
    """
    for key in data:
        if key not in _SECTIONS:
            raise ConfigError(f"[{key}]: unknown section; allowed: {', '.join(_SECTIONS)}")
    joint = isinstance(data.get("task"), dict) and data["task"].get("space") == "joint"
    for key in _REQUIRED:
        if joint and key in _CARTESIAN_ONLY:
            if key in data:
                raise ConfigError(
                    f"[{key}]: not used with task.space = 'joint' (the cost and the command bound "
                    "are in [joint]); remove it"
                )
        elif key not in data:
            raise ConfigError(f"[{key}]: missing required section")
    sections = {name: _section(name, data[name]) for name in _SECTIONS if name in data}
    cfg = TaskConfig(**sections)
    if joint:
        _check_joint(cfg)
    elif "joint" in data:
        raise ConfigError("[joint]: only used with task.space = 'joint'; remove it")
    if cfg.cost is not None and cfg.cost.kind == "minjerk":
        for key in _ENERGY_ONLY:
            if key in data["cost"]:
                raise ConfigError(
                    f"cost.{key}: not used with cost.kind = 'minjerk' (its control weight is dt); remove it"
                )
        if cfg.task.order != 3:
            raise ConfigError("task.order: must be 3 with cost.kind = 'minjerk' (the control is the jerk)")
    if (cfg.task.arm == "urdf") != (cfg.arm is not None):
        raise ConfigError(
            "[arm]: required with task.arm = 'urdf'"
            if cfg.arm is None
            else f"[arm]: only used with task.arm = 'urdf' (task.arm is {cfg.task.arm!r})"
        )
    if cfg.arm is not None:
        from .arms import check_arm_section

        check_arm_section(cfg.arm)
    if cfg.sampling.amplitude_min > cfg.sampling.amplitude_max:
        raise ConfigError("sampling.amplitude_min: must be <= sampling.amplitude_max")
    if cfg.dynamics.predictor == "constant_acceleration":
        if cfg.task.order != 2 or joint:
            raise ConfigError("dynamics.predictor: 'constant_acceleration' is for Cartesian tasks of order 2")
        if "kind" not in data.get("estimator", {}):  # the estimator it needs is the default
            cfg = dataclasses.replace(cfg, estimator=dataclasses.replace(cfg.estimator, kind="kalman_ca"))
        if cfg.estimator.kind != "kalman_ca":
            raise ConfigError(
                "estimator.kind: the 'constant_acceleration' predictor needs the target's acceleration: use 'kalman_ca'"
            )
    if (
        cfg.train.optimizer == "gauss_newton"
        and cfg.cost is not None
        and cfg.cost.kind == "energy"
        and cfg.cost.energy != "quadratic"
    ):
        raise ConfigError(
            "train.optimizer: 'gauss_newton' needs a sum-of-squares cost "
            "(cost.energy = 'quadratic' or cost.kind = 'minjerk')"
        )
    if cfg.train.optimizer == "gauss_newton" and cfg.train.loss != "mean":
        raise ConfigError("train.loss: 'gauss_newton' minimises the mean cost (a sum of squares); use loss = 'mean'")
    return cfg


def _check_joint(cfg: TaskConfig) -> None:
    """What a joint-space task needs beyond its fields' own ranges."""
    if cfg.task.order != 2:
        raise ConfigError("task.order: must be 2 with task.space = 'joint' (the command is a joint velocity)")
    if cfg.dynamics.delay_steps:
        raise ConfigError(
            "dynamics.delay_steps: delay-aware training is for Cartesian tasks; use 0 with "
            "task.space = 'joint' (the joint-limit guard covers the plant's delay)"
        )
    count = _JOINT_COUNT.get(cfg.task.arm)
    u_max = cfg.joint.u_max
    if isinstance(u_max, tuple):
        if count is not None and len(u_max) != count:
            raise ConfigError(
                f"joint.u_max: needs one bound per joint ({count} for the {cfg.task.arm} arm) or one "
                f"value for all, got {len(u_max)}"
            )
        if min(u_max) <= 0:
            raise ConfigError(f"joint.u_max: every bound of a list must be > 0, got {list(u_max)}")


def read_toml(path: Path, what: str) -> dict[str, Any]:
    """The tables of a TOML file; a missing, unreadable or malformed file raises ConfigError naming it as ``what``."""
    try:
        return tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such {what} file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read {what} ({exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML ({exc})") from None


def load_config(path: str | Path) -> TaskConfig:
    """Read and validate a task TOML file.

    Parameters
    ----------
    path
        A TOML file such as ``configs/planar_track.toml``.

    Returns
    -------
    TaskConfig

    Raises
    ------
    ConfigError
        If the file cannot be read or parsed, or any field is wrong.
    """
    path = Path(path)
    data = read_toml(path, "config")
    urdf = data.get("arm", {}).get("urdf") if isinstance(data.get("arm"), dict) else None
    if isinstance(urdf, str) and not urdf.startswith("example-robot-data:") and not Path(urdf).is_absolute():
        data["arm"]["urdf"] = str((path.parent / urdf).resolve())  # a URDF next to the config file
    try:
        return config_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def config_to_dict(cfg: TaskConfig) -> dict[str, dict[str, Any]]:
    """The config as a nested dict of plain values (inverse of :func:`config_from_dict`)."""
    data = {name: dataclasses.asdict(getattr(cfg, name)) for name in _SECTIONS if getattr(cfg, name) is not None}
    if cfg.task.space != "joint":
        del data["joint"]
    if (
        cfg.cost is not None and cfg.cost.kind == "minjerk"
    ):  # config_from_dict refuses the energy-only fields with this kind
        data["cost"] = {k: v for k, v in data["cost"].items() if k not in _ENERGY_ONLY}
    return data


def check_field(key: str) -> None:
    """Refuse a dotted field name such as ``"policy.hidden"`` that names no config field.

    Raises
    ------
    ConfigError
        Naming the key and what is allowed in its place.
    """
    section, _, name = key.partition(".")
    if section not in _SECTIONS or not name:
        raise ConfigError(f"{key}: unknown field; use section.field, sections: {', '.join(_SECTIONS)}")
    known = [f.name for f in fields(_SECTIONS[section])]
    if name not in known:
        raise ConfigError(f"{key}: unknown field; allowed in [{section}]: {', '.join(known)}")


def with_overrides(cfg: TaskConfig, overrides: Mapping[str, Any]) -> TaskConfig:
    """A new validated config with dotted fields replaced, e.g. ``{"train.steps": 100}``; ``None`` values are skipped."""
    data = config_to_dict(cfg)
    for key, value in overrides.items():
        if value is None:
            continue
        check_field(key)
        section, _, name = key.partition(".")
        data.setdefault(section, {})[name] = value  # a section the task lacks: config_from_dict says why
    return config_from_dict(data)
