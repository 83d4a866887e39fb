"""``rhnc train CONFIG -o FILE``: train the stage networks of a task."""

from __future__ import annotations

from pathlib import Path

from rhnc.cli.args import DefaultsHelpFormatter, nonneg_int, positive_int, progress_bar
from rhnc.config import OPTIMIZERS

HELP = "train a controller from a task config (TOML) and save it"


def register(sub) -> None:
    p = sub.add_parser(
        "train",
        help=HELP,
        description=HELP + ". The file is also a checkpoint: "
        "rhnc train CONFIG --resume FILE --steps N continues a run.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("config", help="task file, e.g. configs/planar_track.toml")
    p.add_argument("-o", "--output", default=None, help="controller file to write (default: <task name>.npz)")
    p.add_argument(
        "--steps", type=positive_int, default=None, help="optimisation steps (default: train.steps of the config)"
    )
    p.add_argument("--seed", type=nonneg_int, default=None, help="seed (default: train.seed of the config)")
    p.add_argument(
        "--optimizer",
        choices=OPTIMIZERS,
        default=None,
        help="adam, the paper's stochastic gradient, or gauss_newton (quadratic c(u) only)",
    )
    p.add_argument("--resume", default=None, metavar="FILE", help="continue from this controller file / checkpoint")
    p.add_argument(
        "--checkpoint-every",
        type=nonneg_int,
        default=500,
        metavar="N",
        help="save the output file (with optimiser state) every N steps; 0: only at the end",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from rhnc.config import load_config, with_overrides
    from rhnc.errors import InputError
    from rhnc.policy.files import load_controller, save_controller
    from rhnc.training.trainer import check_resume, train

    cfg = load_config(args.config)
    cfg = with_overrides(cfg, {"train.steps": args.steps, "train.seed": args.seed, "train.optimizer": args.optimizer})
    out = Path(args.output or f"{cfg.task.name}.npz")
    if out.is_dir():
        raise InputError(
            f"{out}: is a directory; give a file name for the controller, e.g. {out / (cfg.task.name + '.npz')}"
        )
    resume = None
    if args.resume:
        resume = load_controller(args.resume)
        try:
            check_resume(resume, cfg)
        except InputError as exc:
            raise InputError(f"{args.resume}: {exc}") from None
    bar, update = (None, None) if args.quiet else progress_bar(cfg.train.steps, f"train {cfg.task.name}")
    last_saved = [resume.steps_done if resume else 0]

    def checkpoint(trained) -> None:
        if args.checkpoint_every and trained.steps_done - last_saved[0] >= args.checkpoint_every:
            save_controller(out, trained, with_optimizer=True)
            last_saved[0] = trained.steps_done

    try:
        trained = train(cfg, progress=update, resume=resume, checkpoint=checkpoint)
    finally:
        if bar is not None:
            bar.close()
    save_controller(out, trained, with_optimizer=True)
    against = (
        ""
        if trained.reference_cost is None
        else f" ({100 * (trained.val_cost / trained.reference_cost - 1):+.2f}% "
        f"against the reference {trained.reference_cost:.6g})"
    )
    print(
        f"wrote {out}: {trained.steps_done} steps in {trained.wall_time_s:.1f} s, validation cost "
        f"{trained.val_cost:.6g}{against}"
    )
    return 0
