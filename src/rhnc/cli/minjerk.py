"""``rhnc minjerk FILE --start x,y --goal x,y -o DIR``: one minimum-jerk reaching movement."""

from __future__ import annotations

import argparse
import math
import re
import sys

from rhnc.cli.args import DefaultsHelpFormatter

HELP = "make one minimum-jerk reaching movement with all stage networks and compare it with the references"


def point(text: str) -> tuple[float, ...]:
    """argparse type: comma-separated finite coordinates, e.g. ``0.15,0.05``."""
    try:
        values = tuple(float(c) for c in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be comma-separated numbers such as 0.15,0.05, got {text!r}") from None
    if not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"coordinates must be finite, got {text!r}")
    return values


def register(sub) -> None:
    p = sub.add_parser(
        "minjerk",
        help=HELP,
        description=HELP + " (the Flash-Hogan closed form and the exact "
        "Riccati optimum of the same discrete problem). Writes DIR/trajectory.csv, DIR/metrics.json "
        "and DIR/minjerk.png.",
        formatter_class=DefaultsHelpFormatter,
    )
    p.add_argument(
        "controller", help="controller file trained on a minimum-jerk task (e.g. configs/planar_minjerk.toml)"
    )
    p.add_argument("--start", type=point, required=True, metavar="X,Y", help="start point [m], at rest")
    p.add_argument(
        "--goal", type=point, required=True, metavar="X,Y", help="goal point [m], reached at rest after T*dt s"
    )
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="output directory")
    # Let "--goal -0.05,0.2" be a value, not an unknown option (argparse only knows plain negative numbers).
    p._negative_number_matcher = re.compile(r"^-\d*\.?\d+(e[-+]?\d+)?(,[-+]?\d*\.?\d+(e[-+]?\d+)?)*$", re.I)
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    import numpy as np

    from rhnc.analysis.outputs import write_json
    from rhnc.analysis.plots import plot_reach
    from rhnc.analysis.reaching import check_minjerk_controller, reach
    from rhnc.errors import InputError
    from rhnc.factory import arm_for
    from rhnc.policy.runtime import load

    ctrl = load(args.controller)
    problem = check_minjerk_controller(ctrl, planar=True)
    cfg = ctrl.config
    for name, value in (("--start", args.start), ("--goal", args.goal)):
        if len(value) != problem.nc:
            raise InputError(f"{name} must have {problem.nc} coordinates (x,y), got {len(value)}")
    arm = arm_for(cfg)
    r = reach(ctrl, args.start, args.goal, arm)
    m = r.metrics
    s = cfg.sampling
    if not s.amplitude_min <= m["amplitude_m"] <= s.amplitude_max:
        print(
            f"rhnc: warning: amplitude {m['amplitude_m']:.4g} m is outside the trained range "
            f"[{s.amplitude_min:g}, {s.amplitude_max:g}] m",
            file=sys.stderr,
        )
    if m["joint_path_error_max_m"] > 1e-4:
        print(
            f"rhnc: warning: the joints cannot follow the path within their limits (up to "
            f"{1e3 * m['joint_path_error_max_m']:.2f} mm off); the ee_* columns are the Cartesian movement",
            file=sys.stderr,
        )
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    nq = r.q.shape[1]
    cols = (
        ["t", "ee_x", "ee_y", "ee_vx", "ee_vy", "ref_x", "ref_y", "opt_x", "opt_y"]
        + [f"q{i + 1}" for i in range(nq)]
        + [f"qd{i + 1}" for i in range(nq)]
        + ["ref_vx", "ref_vy", "opt_vx", "opt_vy"]
    )
    data = np.column_stack([r.t, r.ee_p, r.ee_v, r.ref_p, r.opt_p, r.q, r.qd, r.ref_v, r.opt_v]) + 0.0  # no "-0"
    np.savetxt(out / "trajectory.csv", data, delimiter=",", header=",".join(cols), comments="", fmt="%.12g")
    write_json(m, out / "metrics.json")
    plot_reach(
        r,
        arm,
        out / "minjerk.png",
        title=f"{cfg.task.name}: {m['duration_s']:g} s, {problem.discretisation} discretisation",
    )
    print(
        f"wrote {out}: amplitude {1e3 * m['amplitude_m']:.1f} mm, cost {100 * m['suboptimality']:+.3f}% against the "
        f"Riccati optimum, RMS deviation {100 * m['rms_dev_optimum_rel']:.3f}% of the amplitude from the optimum, "
        f"{100 * m['rms_dev_closed_form_rel']:.3f}% from the closed form, peak speed {100 * m['peak_speed_error']:+.2f}%"
    )
    return 0
