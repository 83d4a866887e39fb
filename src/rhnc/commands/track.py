"""``rhnc track FILE -o DIR``: run the receding-horizon loop against a moving target."""

from __future__ import annotations

import argparse

from . import nonneg_float, nonneg_int, positive_float
from ..targets import MOTIONS

HELP = "track a moving target in closed loop with a trained controller"


def register(sub) -> None:
    p = sub.add_parser("track", help=HELP, description=HELP + ". Writes DIR/trajectory.csv, DIR/metrics.json, "
                       "DIR/tracking.png (and DIR/tracking.gif with --gif).",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("controller", help="controller file written by rhnc train")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--target", choices=MOTIONS, default=None,
                     help="generated target motion (default: track.target of the controller's config)")
    src.add_argument("--target-file", default=None, metavar="CSV",
                     help="target positions from a CSV file with header t,x,y (t,x,y,z in 3-D), seconds and metres")
    p.add_argument("--duration", type=positive_float, default=None, help="run length [s] (default: track.duration, or the CSV's length)")
    p.add_argument("--seed", type=nonneg_int, default=None, help="seed of the target motion and the noise")
    p.add_argument("--noise", type=nonneg_float, default=None, help="std of the target measurement noise [m]")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output directory")
    p.add_argument("--gif", action="store_true", help="also write an animated GIF of the arm")
    p.add_argument("--plant", choices=("kinematic", "mujoco"), default=None,
                   help="simulated plant: velocity servos on the kinematic model, or MuJoCo physics "
                        "(default: plant.model of the controller's config)")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..arms import make_arm
    from ..config import with_overrides
    from ..outputs import write_run
    from ..runtime import load
    from ..simulate import simulate
    from ..targets import target_trajectory

    ctrl = load(args.controller)
    cfg = ctrl.config if args.plant is None else with_overrides(ctrl.config, {"plant.model": args.plant})
    arm = make_arm(cfg.task.arm, **({"end_effector": cfg.task.end_effector} if cfg.task.arm == "icub" else {}))
    t0, target = target_trajectory(cfg, arm, kind=args.target, csv_path=args.target_file, duration=args.duration, seed=args.seed)
    run_ = simulate(ctrl, arm, cfg, target, t0=t0, measurement_noise=args.noise, seed=args.seed)
    label = args.target_file or args.target or cfg.track.target
    m = write_run(run_, arm, args.output, title=f"{cfg.task.name}: {label} ({cfg.plant.model} plant)", gif=args.gif,
                  extra={"plant": cfg.plant.model})
    print(f"wrote {args.output}: RMS error {1e3 * m['rms_error_m']:.2f} mm, max {1e3 * m['max_error_m']:.2f} mm, "
          f"{m['steps']} steps, joint-limit violations {m['joint_limit_violations']}, "
          f"controller {m['step_time_us_median']:.1f} us/step (median)")
    return 0
