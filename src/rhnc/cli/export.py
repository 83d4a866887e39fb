"""``rhnc export FILE --format c|onnx|json -o DIR``: the controller in a deployable form."""

from __future__ import annotations

from rhnc.cli.args import DefaultsHelpFormatter
from rhnc.errors import InputError

HELP = "export a trained controller as C99 source, an ONNX graph or JSON"


def register(sub) -> None:
    from rhnc.export import FORMATS, PRECISIONS

    p = sub.add_parser(
        "export",
        help=HELP,
        formatter_class=DefaultsHelpFormatter,
        description=HELP + ". c: DIR/NAME.h, DIR/NAME.c (the receding-horizon law mu_0, "
        "int NAME_control(const T x[N], T u[M])), DIR/main.c and DIR/Makefile; onnx: DIR/NAME.onnx "
        "(mu_0, input x (batch, n), outputs u and ok); json: DIR/NAME.json (every stage, config, layout).",
    )
    p.add_argument("controller", help="controller file written by rhnc train")
    p.add_argument("--format", required=True, choices=FORMATS, help="what to write")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output directory")
    p.add_argument("--name", default="rhnc_policy", help="file name stem and C prefix (a C identifier)")
    p.add_argument(
        "--precision",
        default="double",
        choices=PRECISIONS,
        help="number type of the C code and the ONNX graph (JSON always holds doubles)",
    )
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    import numpy as np

    from rhnc.export import export
    from rhnc.policy.runtime import load

    ctrl = load(args.controller)
    try:
        paths = export(
            ctrl, args.format, args.output, name=args.name, precision=args.precision, source=Path(args.controller).name
        )
    except OSError as exc:
        raise InputError(f"cannot write to {args.output}: {exc.strerror or exc}") from None
    what = f"all {ctrl.stages} stages" if args.format == "json" else f"stage 0 of {ctrl.stages}"
    u = ctrl.u_max
    bounds = f"{u[0]:g}" if np.all(u == u[0]) else "(" + ", ".join(f"{b:g}" for b in u) + ")"
    print(f"wrote {', '.join(str(p) for p in paths)} ({what}, n = {ctrl.n}, m = {ctrl.m}, |u| <= {bounds})")
    return 0
