"""``rhnc track FILE -o DIR``: run the receding-horizon loop against a moving target."""

from __future__ import annotations

from rhnc.cli.args import DefaultsHelpFormatter, nonneg_float, nonneg_int, positive_float
from rhnc.config import PLANT_MODELS
from rhnc.online.targets import MOTIONS

HELP = "track a moving target in closed loop with a trained controller"


def register(sub) -> None:
    p = sub.add_parser(
        "track",
        help=HELP,
        description=HELP + ". Writes DIR/trajectory.csv, DIR/metrics.json, "
        "DIR/tracking.png (and DIR/tracking.gif with --gif).",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("controller", help="controller file written by rhnc train")
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--target",
        choices=MOTIONS,
        default=None,
        help="generated target motion (default: track.target of the controller's config)",
    )
    src.add_argument(
        "--target-file",
        default=None,
        metavar="CSV",
        help="target positions from a CSV file with header t,x,y (t,x,y,z in 3-D), seconds and metres",
    )
    p.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        help="run length [s] (default: track.duration, or the CSV's length)",
    )
    p.add_argument("--seed", type=nonneg_int, default=None, help="seed of the target motion and the noise")
    p.add_argument("--noise", type=nonneg_float, default=None, help="std of the target measurement noise [m]")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output directory")
    p.add_argument("--gif", action="store_true", help="also write an animated GIF of the arm")
    p.add_argument(
        "--plant",
        choices=PLANT_MODELS,
        default=None,
        help="simulated plant: velocity servos on the kinematic model, or MuJoCo physics "
        "(default: plant.model of the controller's config)",
    )
    vision = p.add_argument_group(
        "vision",
        "the target seen by a stereo rig in the arm's MuJoCo scene, rendered off screen, detected, late "
        "(the [vision] config section; needs the extras physics and vision)",
    )
    vision.add_argument(
        "--vision",
        action="store_true",
        help="measure the target by the cameras (vision.source = 'stereo'), not its true position",
    )
    vision.add_argument(
        "--camera-rate",
        type=positive_float,
        default=None,
        metavar="HZ",
        help="frames per second (default: vision.camera_rate, 30)",
    )
    vision.add_argument(
        "--latency",
        type=nonneg_float,
        default=None,
        metavar="S",
        help="capture-to-estimator latency [s] (default: vision.latency, 0.05)",
    )
    vision.add_argument(
        "--ball-offset",
        type=nonneg_float,
        default=None,
        metavar="M",
        help="the hand tracks the point this far behind the ball, seen from the cameras [m] (0: the ball "
        "itself, which the hand then hides; default: vision.ball_offset, 0.06)",
    )
    vision.add_argument(
        "--occlusion",
        default=None,
        metavar="START,DURATION",
        help="hide the ball from the cameras from START for DURATION seconds",
    )
    faults = p.add_argument_group(
        "faults", "injected in the loop, not told to the controller (range checks as for the [faults] config section)"
    )
    faults.add_argument(
        "--dropout", type=float, default=None, metavar="P", help="probability a target measurement is lost (0-0.9)"
    )
    faults.add_argument(
        "--extra-delay", type=int, default=None, metavar="STEPS", help="actuation delay beyond the model's (0-50 steps)"
    )
    faults.add_argument(
        "--servo-tau-scale", type=float, default=None, metavar="S", help="actual servo lag / modelled lag"
    )
    faults.add_argument("--gain-error", type=float, default=None, metavar="E", help="joint servo gain error (-0.5-0.5)")
    faults.add_argument(
        "--jitter", type=float, default=None, metavar="J", help="control period jitter, fraction of dt (0-0.5)"
    )
    faults.add_argument(
        "--q0",
        default=None,
        metavar="DEG,DEG,...",
        help="start joint angles [deg] (default: the arm's home); write --q0=-30,45 when the first is negative",
    )
    p.set_defaults(func=run)


def _numbers(text: str | None, option: str, count: int):
    """``count`` comma-separated numbers, or ``None`` for no text."""
    from rhnc.errors import InputError

    if text is None:
        return None
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) != count:
        raise InputError(f"{option}: expected {count} comma-separated numbers, got {text!r}")
    return values


def _q0(text: str | None, arm):
    """Start configuration from comma-separated degrees (a posture near a singularity is warned of)."""
    import numpy as np

    from rhnc.arms.reach import check_posture
    from rhnc.errors import InputError

    if text is None:
        return None
    try:
        q = np.radians([float(v) for v in text.split(",")])
    except ValueError:
        raise InputError(f"--q0: expected {arm.n_joints} comma-separated angles in degrees, got {text!r}") from None
    if q.shape != (arm.n_joints,) or not np.all(np.isfinite(q)):
        raise InputError(f"--q0: expected {arm.n_joints} finite angles in degrees, got {text!r}")
    check_posture(arm, q, "--q0")
    return q  # the loop checks it against the limits and coupled constraints (rhnc.online.loop.Loop)


def run(args) -> int:
    from rhnc.analysis.outputs import write_run
    from rhnc.config import with_overrides
    from rhnc.factory import arm_for
    from rhnc.online.loop import simulate
    from rhnc.online.targets import target_trajectory
    from rhnc.policy.runtime import load

    ctrl = load(args.controller)
    cfg = with_overrides(
        ctrl.config,
        {
            "plant.model": args.plant,
            "faults.dropout": args.dropout,
            "faults.extra_delay_steps": args.extra_delay,
            "faults.servo_tau_scale": args.servo_tau_scale,
            "faults.gain_error": args.gain_error,
            "faults.jitter": args.jitter,
            "track.measurement_noise": args.noise,
            "vision.source": "stereo" if args.vision else None,
            "vision.camera_rate": args.camera_rate,
            "vision.latency": args.latency,
            "vision.ball_offset": args.ball_offset,
            "vision.occlusion": _numbers(args.occlusion, "--occlusion", 2),
        },
    )
    arm = arm_for(cfg)
    t0, target = target_trajectory(
        cfg, arm, kind=args.target, csv_path=args.target_file, duration=args.duration, seed=args.seed
    )
    camera = _camera(cfg, arm, args.gif)
    try:
        run_ = simulate(ctrl, arm, cfg, target, t0=t0, seed=args.seed, q0=_q0(args.q0, arm), camera=camera)
    finally:
        if camera is not None:
            camera.close()
    label = args.target_file or args.target or cfg.track.target
    m = write_run(
        run_,
        arm,
        args.output,
        title=f"{cfg.task.name}: {label} ({cfg.plant.model} plant)",
        gif=args.gif,
        extra={"plant": cfg.plant.model, **({"vision": cfg.vision.source} if camera is not None else {})},
    )
    print(
        f"wrote {args.output}: RMS error {1e3 * m['rms_error_m']:.2f} mm, max {1e3 * m['max_error_m']:.2f} mm, "
        f"{m['steps']} steps, joint-limit violations {m['joint_limit_violations']}, "
        f"controller {m['step_time_us_median']:.1f} us/step (median)"
        + (
            f"; camera {m['camera_rate_hz']:g} Hz, {1e3 * m['vision_latency_s']:g} ms late, ball detected in "
            f"{100 * m['detection_rate']:.1f} % of {m['vision_frames']} frames"
            if camera is not None
            else ""
        )
    )
    return 0


def _camera(cfg, arm, keep_images: bool):
    """The task's camera (``None`` unless ``vision.source`` asks for one); a missing extra or OpenGL is a
    user error naming what to install."""
    from rhnc.errors import InputError

    if cfg.vision.source == "perfect":
        return None
    try:
        from rhnc.vision.render import RenderError
        from rhnc.vision.source import camera_source
    except ImportError as err:
        raise InputError(
            f"--vision needs the extras physics and vision: pip install 'rhnc[physics,vision]' ({err})"
        ) from None
    try:
        return camera_source(cfg, arm, keep_images=keep_images)
    except RenderError as err:
        raise InputError(str(err)) from None
