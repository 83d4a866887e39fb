"""Foundation benchmark: time to the Riccati optimum (LQ variant), paper's SGD against Adam, tracking per motion.

Writes ``benchmarks/results/foundation.json``, ``foundation.md`` and
``foundation_optimizers.png``, and rebuilds ``benchmarks/RESULTS.md``.

    python benchmarks/bench_foundation.py            # full budgets (a few minutes)
    python benchmarks/bench_foundation.py --quick    # small budgets (under a minute)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, write_result  # noqa: E402
from rhnc.analysis.plots import save_figure  # noqa: E402
from rhnc.arms import planar_arm  # noqa: E402
from rhnc.config import load_config, with_overrides  # noqa: E402
from rhnc.online.loop import simulate  # noqa: E402
from rhnc.online.targets import MOTIONS, target_trajectory  # noqa: E402
from rhnc.policy.runtime import Controller  # noqa: E402
from rhnc.training.trainer import train  # noqa: E402

CONFIG = Path(__file__).resolve().parent.parent / "configs" / "planar_track.toml"
# The linear-quadratic variant of the first planar task (position weight 1, constant-velocity predictor), whose bound
# never binds: its exact optimum is the Riccati law.
LQ = {
    "cost.energy": "quadratic",
    "bounds.u_max": 20.0,
    "cost.q_pos": 1.0,
    "dynamics.predictor": "constant_velocity",
    "estimator.kind": "kalman",
}
OPTIMIZERS = {
    "adam": {"train.optimizer": "adam", "train.learning_rate": 0.01},
    "sgd": {"train.optimizer": "sgd", "train.learning_rate": 0.05, "train.momentum": 0.9, "train.rm_c": 2000.0},
}


def time_to(history: dict, reference: float, gap: float) -> float | None:
    """Wall time of the first validation within ``gap`` of the reference (None if never)."""
    for t, v in zip(history["time_s"], history["val_cost"]):
        if v <= (1.0 + gap) * reference:
            return float(t)
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="small budgets")
    ap.add_argument("--seeds", type=int, default=3, help="seeds per target motion")
    args = ap.parse_args()
    base = load_config(CONFIG)
    steps = 1500 if args.quick else 12000

    runs = {}
    for name, over in OPTIMIZERS.items():
        cfg = with_overrides(base, {**LQ, **over, "train.steps": steps, "train.eval_every": 100})
        tr = train(cfg)
        runs[name] = {
            "history": tr.history,
            "reference_cost": tr.reference_cost,
            "final_gap": tr.val_cost / tr.reference_cost - 1,
            "time_to_1pct_s": time_to(tr.history, tr.reference_cost, 0.01),
            "time_to_0.1pct_s": time_to(tr.history, tr.reference_cost, 0.001),
            "wall_time_s": tr.wall_time_s,
            "steps": steps,
        }
        print(f"{name}: gap {100 * runs[name]['final_gap']:.3f}% after {tr.wall_time_s:.1f} s")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4))
    for name, r in runs.items():
        gap = np.array(r["history"]["val_cost"]) / r["reference_cost"] - 1
        ax.plot(
            r["history"]["time_s"],
            np.maximum(gap, 1e-6),
            label={"adam": "Adam, decaying step", "sgd": "paper: SGD + momentum, Robbins-Monro"}[name],
        )
    for g in (0.01, 0.001):
        ax.axhline(g, color="0.5", ls=":", lw=1)
    ax.set_yscale("log")
    ax.set_xlabel("wall time [s] (2 CPU cores, compilation included)")
    ax.set_ylabel("validation cost / Riccati optimum - 1")
    ax.legend()
    ax.grid(alpha=0.3, which="both")
    RESULTS.mkdir(parents=True, exist_ok=True)
    save_figure(fig, RESULTS / "foundation_optimizers.png", dpi=110)

    # Closed-loop tracking with the shipped task at its default budget.
    cfg = base if not args.quick else with_overrides(base, {"train.steps": 1000})
    tr = train(cfg)
    ctrl = Controller.from_trained(tr)
    arm = planar_arm()
    tracking = {}
    for kind in MOTIONS:
        rows = []
        for seed in range(args.seeds):
            _, target = target_trajectory(cfg, arm, kind=kind, seed=seed, duration=10.0)
            rows.append(simulate(ctrl, arm, cfg, target, seed=seed).metrics)
        tracking[kind] = {k: float(np.mean([r[k] for r in rows])) for k in rows[0]}
        tracking[kind]["joint_limit_violations"] = int(sum(r["joint_limit_violations"] for r in rows))
        tracking[kind]["max_error_m"] = float(max(r["max_error_m"] for r in rows))

    def fmt(t):
        return "not reached" if t is None else f"{t:.1f} s"

    lines = [
        "## Foundation: planar arm, energy + proximity cost (issue 2)\n",
        f"**Time to the exact optimum.** Linear-quadratic variant of `configs/planar_track.toml` (quadratic `c(u)`, "
        f"`U = 20` never binds, so the Riccati recursion is the exact optimum); validation set of "
        f"{cfg.train.validation} held-out initial states; T = {cfg.dynamics.horizon}, nu = {cfg.policy.hidden}, batch "
        f"{cfg.train.batch}; wall time includes JIT compilation.\n",
        "| optimiser | steps | to within 1% | to within 0.1% | final gap | wall time |",
        "|---|---|---|---|---|---|",
    ]
    for name, r in runs.items():
        lines.append(
            f"| {name} | {r['steps']} | {fmt(r['time_to_1pct_s'])} | {fmt(r['time_to_0.1pct_s'])} | "
            f"{100 * r['final_gap']:.3f}% | {r['wall_time_s']:.1f} s |"
        )
    lines += [
        "",
        "![optimisers](results/foundation_optimizers.png)",
        "",
        f"**Closed-loop tracking** (`configs/planar_track.toml`, {cfg.train.steps} training steps in "
        f"{tr.wall_time_s:.1f} s; 10 s runs, {args.seeds} seeds per motion, kinematic plant with servo lag "
        f"{cfg.plant.servo_tau} s; mean over seeds, max error the worst seed).\n",
        "| target motion | RMS error | RMS after 1 s | max error | effort | joint-limit violations | step time median / p99 |",
        "|---|---|---|---|---|---|---|",
    ]
    for kind, m in tracking.items():
        lines.append(
            f"| {kind} | {1e3 * m['rms_error_m']:.2f} mm | {1e3 * m['rms_error_after_1s_m']:.2f} mm | "
            f"{1e3 * m['max_error_m']:.1f} mm | {m['effort']:.3f} | {m['joint_limit_violations']} | "
            f"{m['step_time_us_median']:.1f} / {m['step_time_us_p99']:.1f} us |"
        )
    data = {
        "quick": args.quick,
        "optimizers": runs,
        "tracking": tracking,
        "tracking_training": {
            "steps": cfg.train.steps,
            "wall_time_s": tr.wall_time_s,
            "val_cost": tr.val_cost,
            "reference_cost": tr.reference_cost,
        },
    }
    print(write_result("foundation", data, "\n".join(lines)))


if __name__ == "__main__":
    main()
