"""``rhnc demo``: train the planar tracking controller, track every target motion, write figures."""

from __future__ import annotations

from pathlib import Path

from rhnc.cli.args import DefaultsHelpFormatter, positive_int, progress_bar

HELP = "train a planar tracking controller, track moving targets, write figures and a GIF"


def register(sub) -> None:
    p = sub.add_parser(
        "demo",
        help=HELP,
        description=HELP + " (about a minute on 2 cores).",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("-o", "--output", default="out/demo", metavar="DIR", help="output directory")
    p.add_argument("--config", default="configs/planar_track.toml", help="task file")
    p.add_argument("--steps", type=positive_int, default=None, help="training steps (default: the config's)")
    p.set_defaults(func=run)


def run(args) -> int:
    from rhnc.analysis.outputs import write_json, write_run
    from rhnc.analysis.plots import plot_training
    from rhnc.config import load_config, with_overrides
    from rhnc.errors import InputError
    from rhnc.factory import arm_for
    from rhnc.online.loop import simulate
    from rhnc.online.targets import MOTIONS, target_trajectory
    from rhnc.policy.files import save_controller
    from rhnc.policy.runtime import Controller
    from rhnc.training.trainer import train

    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    if not Path(args.config).is_file():
        raise InputError(f"{args.config}: no such config file (run from the repository root, or pass --config FILE)")
    cfg = load_config(args.config)
    if args.steps:
        cfg = with_overrides(cfg, {"train.steps": args.steps})
    bar, update = progress_bar(cfg.train.steps, f"train {cfg.task.name}")
    try:
        trained = train(cfg, progress=update)
    finally:
        bar.close()
    path = save_controller(out / f"{cfg.task.name}.npz", trained)
    plot_training(trained.history, out / "training.png", reference=trained.reference_cost)
    print(
        f"trained in {trained.wall_time_s:.1f} s: validation cost {trained.val_cost:.5g} "
        f"(Riccati reference {trained.reference_cost:.5g}); wrote {path}"
    )
    ctrl = Controller.from_trained(trained)
    arm = arm_for(cfg)
    summary = {}
    for kind in MOTIONS:
        _, target = target_trajectory(cfg, arm, kind=kind)
        run_ = simulate(ctrl, arm, cfg, target)
        m = write_run(run_, arm, out / kind, title=f"{cfg.task.name}: {kind}", gif=kind == cfg.track.target)
        summary[kind] = m
        print(
            f"  {kind:13s} RMS {1e3 * m['rms_error_m']:6.2f} mm  max {1e3 * m['max_error_m']:6.2f} mm  "
            f"violations {m['joint_limit_violations']}  {m['step_time_us_median']:.1f} us/step"
        )
    write_json(summary, out / "summary.json")
    print(f"figures in {out}/<motion>/tracking.png, animation {out}/{cfg.track.target}/tracking.gif")
    print(f"play with it in the browser: rhnc serve {path}")
    return 0
