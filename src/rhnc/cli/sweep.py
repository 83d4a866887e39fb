"""``rhnc sweep SWEEP.toml -o DIR``: train and compare many controllers, each point a Ray task."""

from __future__ import annotations

from rhnc.cli.args import DefaultsHelpFormatter, new_bar, positive_int

HELP = "train and compare many controllers (a grid and/or a list of config overrides), each point a Ray task"


def register(sub) -> None:
    p = sub.add_parser(
        "sweep",
        help=HELP,
        description=HELP + ". Writes DIR/sweep.csv (one row per point), "
        "DIR/sweep.json, DIR/points/<key>/controller.npz, DIR/sweep_fields.png and "
        "DIR/sweep_tradeoff.png. The sweep file is described in rhnc.analysis.sweep (and the README).",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument("sweep", help="sweep file, e.g. configs/sweep_planar.toml")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output directory")
    p.add_argument(
        "--address",
        default=None,
        metavar="ADDR",
        help="a running Ray cluster (host:port of its head, or 'auto'); default: start Ray on this machine",
    )
    p.add_argument(
        "--max-parallel",
        type=positive_int,
        default=None,
        metavar="N",
        help="at most N points at a time (default: as many as the cluster's CPUs allow)",
    )
    p.add_argument("--resume", action="store_true", help="skip the points whose results are already in DIR")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from rhnc.analysis.sweep import load_sweep, run_sweep

    sweep = load_sweep(args.sweep)
    bar = None if args.quiet else new_bar(len(sweep.points), f"sweep {sweep.path.stem}", "point")

    failed = [0]

    def progress(point, result, best) -> None:
        if bar is None:
            return
        failed[0] += result["status"] == "failed"
        best_text = f"best {sweep.objective} {best[sweep.objective]:.4g} ({best['label']})" if best else "no best yet"
        bar.set_postfix_str(f"{best_text}, {failed[0]} failed", refresh=False)
        bar.update(1)

    try:
        summary = run_sweep(
            sweep,
            args.output,
            address=args.address,
            max_parallel=args.max_parallel,
            resume=args.resume,
            progress=progress,
        )
    finally:
        if bar is not None:
            bar.close()
    print(
        f"wrote {args.output}/sweep.csv and sweep.json: {summary['ok']} points ok, {summary['failed']} failed, "
        f"{summary['resumed']} resumed, in {summary['wall_time_s']:.1f} s"
    )
    for row in summary["rows"]:
        if row["status"] == "failed":
            print(f"  point {row['point']} failed: {row['error']}")
    best = summary["best"]
    if best is not None:
        print(
            f"best {sweep.objective} = {best[sweep.objective]:.6g} at point {best['point']} ({best['label']}), "
            f"controller {args.output}/{best['controller']}"
        )
    return 0 if summary["ok"] else 1
