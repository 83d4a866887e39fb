"""The sections of a task file, one frozen dataclass each, their fields' ranges and documentation kept as
metadata (:func:`rhnc.config.fields._f`). Units are SI: metres, seconds, radians."""

from __future__ import annotations

from dataclasses import dataclass

from rhnc.config.fields import DISCRETISATIONS, PLANT_MODELS, _f
from rhnc.config.training import PolicySection, TrainSection
from rhnc.online.targets import MOTIONS
from rhnc.problems.costs import ENERGY_KINDS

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
    "VisionSection",
    "ArmSection",
]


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
    """Joint-space tasks (``task.space = "joint"``): command bound, network input and cost (see :mod:`rhnc.problems.joint`)."""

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
class VisionSection:
    """The target as cameras see it (:mod:`rhnc.vision`): rendered, detected, late; off by default."""

    source: str = _f(
        "perfect",
        choices=("perfect", "stereo"),
        doc="target measurements: its true position every control step (plus track.measurement_noise), or "
        "a stereo rig's detections of a ball rendered in the arm's MuJoCo scene, at camera_rate, latency late",
    )
    rig: str = _f(
        "auto",
        choices=("auto", "icub_eyes", "fixed_stereo"),
        doc="the cameras: the iCub's eyes (auto for the iCub) or a fixed stereo pair beside and in front of "
        "the robot (auto for the other arms)",
    )
    camera_rate: float = _f(30.0, gt=0.0, le=1000.0, doc="frames per second [Hz]")
    latency: float = _f(0.05, ge=0.0, le=1.0, doc="exposure-plus-processing latency: capture to estimator [s]")
    compensation: str = _f(
        "predict",
        choices=("predict", "none"),
        doc="latency compensation: fold each detection in at its capture time and predict to the control "
        "instant, or take it as a measurement of its arrival time",
    )
    hold_after: float = _f(0.2, ge=0.0, le=60.0, doc="unseen for longer, the estimate holds its position [s]")
    covariance: str = _f("full", choices=("full", "largest"), doc="detection noise: its 3x3 covariance, or largest std")
    process_noise_scale: float = _f(0.0, ge=0.0, le=10.0, doc="with a camera, estimator process noise x this (0: auto)")
    training: str = _f("off", choices=("off", "camera"), doc="joint tasks' on-policy targets seen through this camera")
    ball_radius: float = _f(0.02, ge=0.005, le=0.2, doc="the target ball's radius [m]")
    ball_color: str = _f(
        "orange", choices=("orange", "green", "blue"), doc="the ball's colour (the detector's hue range follows)"
    )
    ball_offset: float = _f(
        0.06, ge=0.0, le=0.5, doc="the hand tracks the point this far behind the ball, towards the cameras [m]"
    )
    occlusion: list = _f([], doc="[start, duration] [s]: the ball hidden from the cameras (default: never)")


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
    "vision": VisionSection,
    "arm": ArmSection,
}
