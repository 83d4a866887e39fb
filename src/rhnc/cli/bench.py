"""``rhnc bench [--quick] -o DIR``: the neural receding horizon against online NMPC, side by side."""

from __future__ import annotations

import argparse
from pathlib import Path

from rhnc.cli.args import DefaultsHelpFormatter, nonneg_int, positive_float, positive_int
from rhnc.errors import InputError

HELP = "compare the trained networks with online NMPC (CasADi): suboptimality, closed loops, controller time"


def _names(allowed):
    def parse(text: str) -> tuple[str, ...]:
        names = tuple(s.strip() for s in text.split(",") if s.strip())
        bad = [s for s in names if s not in allowed]
        if bad or not names:
            raise argparse.ArgumentTypeError(f"must be a comma-separated list of {', '.join(allowed)}; got {text!r}")
        return names

    return parse


def register(sub) -> None:
    from rhnc.baselines.nmpc.cartesian import SOLVERS
    from rhnc.baselines.nmpc.joint import SOLVERS as JOINT_SOLVERS
    from rhnc.online.targets import MOTIONS

    p = sub.add_parser(
        "bench",
        help=HELP,
        description=HELP + ". Trains each task (or loads --controller), surveys "
        "the NMPC solvers and keeps the fastest correct one, measures the suboptimality on held-out "
        "initial states against the exact optimum, runs neural, NMPC, IPOPT NMPC and PD in closed loop "
        "on the same targets, and writes DIR/bench.json and DIR/<task>_*.png. A joint-space task "
        "(task.space = 'joint') is compared with joint-space NMPC (rhnc.baselines.nmpc.joint) on the "
        "kinematic and MuJoCo plants, its simple baseline is the pseudo-inverse law (closed_loop_cost_ratio_pinv; "
        "a Cartesian task's PD law: closed_loop_cost_ratio_pd), and its entry adds step_time_ratio_c (NMPC over "
        "the generated C call). --quick takes a couple of minutes.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output directory")
    p.add_argument("--quick", action="store_true", help="fewer motions, seeds and solvers, shorter runs")
    src = p.add_mutually_exclusive_group()
    src.add_argument(
        "--config",
        action="append",
        default=None,
        metavar="FILE",
        help="task file to train and benchmark (repeatable; default configs/planar_track.toml)",
    )
    src.add_argument(
        "--controller",
        action="append",
        default=None,
        metavar="FILE",
        help="benchmark this trained controller file instead of training (repeatable)",
    )
    p.add_argument("--steps", type=positive_int, default=None, help="training steps (default: the config's)")
    p.add_argument("--samples", type=positive_int, default=None, help="held-out initial states for the suboptimality")
    p.add_argument("--duration", type=positive_float, default=None, help="length of each closed-loop run [s]")
    p.add_argument("--seeds", type=positive_int, default=None, help="seeds per target motion (0..N-1)")
    p.add_argument("--motions", type=_names(MOTIONS), default=None, help="comma-separated target motions")
    names = tuple(dict.fromkeys([*SOLVERS, *JOINT_SOLVERS]))
    p.add_argument(
        "--solvers",
        type=_names(names + tuple(f"{k}+jit" for k in names)),
        default=None,
        help="comma-separated NMPC solvers to survey (+jit: compiled to C); Cartesian tasks: "
        f"{', '.join(SOLVERS)}; joint-space tasks: {', '.join(JOINT_SOLVERS)}",
    )
    p.add_argument("--survey-duration", type=positive_float, default=None, help="length of the survey run [s]")
    p.add_argument("--seed", type=nonneg_int, default=None, help="training seed (default: the config's)")
    p.set_defaults(func=run)


def run(args) -> int:
    from dataclasses import replace

    from rhnc.analysis.bench import bench_task, options_for
    from rhnc.analysis.outputs import write_json
    from rhnc.analysis.plots import plot_bench
    from rhnc.config import load_config, with_overrides
    from rhnc.policy.runtime import Controller, load
    from rhnc.training.trainer import train

    try:
        import casadi  # noqa: F401
    except ImportError:
        raise InputError("rhnc bench needs CasADi: pip install 'rhnc[mpc]'") from None
    given = {
        "samples": args.samples,
        "duration": args.duration,
        "motions": args.motions,
        "solvers": args.solvers,
        "survey_duration": args.survey_duration,
        "seeds": tuple(range(args.seeds)) if args.seeds else None,
    }
    given = {k: v for k, v in given.items() if v is not None}
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)

    controllers = []
    if args.controller:
        controllers = [load(path) for path in args.controller]
    else:
        for path in args.config or ["configs/planar_track.toml"]:
            cfg = load_config(path)
            cfg = with_overrides(cfg, {"train.steps": args.steps, "train.seed": args.seed})
            print(f"training {cfg.task.name} ({cfg.train.steps} steps)")
            trained = train(cfg)
            print(f"  {trained.wall_time_s:.1f} s, validation cost {trained.val_cost:.5g}")
            controllers.append(Controller.from_trained(trained))
    results = {}
    for ctrl in controllers:
        cfg = ctrl.config
        res = bench_task(cfg, ctrl, replace(options_for(cfg.task.space, args.quick), **given))
        plot_bench(res, out)
        results[cfg.task.name] = {**res.to_dict(), "training": ctrl.training}
    write_json({"tasks": results}, out / "bench.json")
    print(
        f"wrote {out / 'bench.json'} and figures {out}/<task>_suboptimality.png, _step_time.png, _closed_loop_cost.png"
    )
    return 0
