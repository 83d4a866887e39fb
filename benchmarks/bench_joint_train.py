"""Joint-space tasks: training time and validation cost with the shipped settings, and closed-loop tracking.

For ``configs/planar_joint.toml`` and ``configs/icub_joint.toml``: train with the shipped settings (the
wall time includes JAX's compilation), then track, on the kinematic and the MuJoCo plants, a slow circle
(3 cm radius, 0.25 Hz, around the centre of the arm's workspace ball, in its first two axes) and the task's
Lissajous motion; and the same budget on the mean objective E[J] (``train.loss = "mean"``), tracked on the
kinematic plant, to show what the shipped log objective buys. Writes ``benchmarks/results/joint_train.json``
and ``.md``. The comparison with online NMPC and the suboptimality against the per-sample optimum are
``benchmarks/bench_joint.py``'s.

    python benchmarks/bench_joint_train.py [--quick]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import write_result  # noqa: E402
from rhnc.config import load_config, with_overrides  # noqa: E402
from rhnc.factory import arm_for  # noqa: E402
from rhnc.online.loop import simulate  # noqa: E402
from rhnc.online.targets import circle_target, target_trajectory  # noqa: E402
from rhnc.policy.runtime import Controller  # noqa: E402
from rhnc.training.trainer import train  # noqa: E402

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
KEYS = (
    "rms_error_m",
    "rms_error_after_1s_m",
    "max_error_m",
    "joint_limit_violations",
    "guard_activations",
    "step_time_us_median",
    "step_time_us_p99",
)


def train_and_track(name: str, cfg, plants: tuple[str, ...], label: str, rows: list[str]) -> dict:
    """Train ``cfg``, then track the circle and the Lissajous motion on ``plants``; table rows go to ``rows``."""
    t0 = time.perf_counter()
    trained = train(cfg)
    total = time.perf_counter() - t0
    ctrl, arm = Controller.from_trained(trained), arm_for(cfg)
    task = {
        "steps": trained.steps_done,
        "hidden": cfg.policy.hidden,
        "batch": cfg.train.batch,
        "loss": cfg.train.loss,
        "train_wall_s": total,
        "val_cost": trained.val_cost,
        "reference_cost": trained.reference_cost,
        "runs": {},
    }
    print(
        f"{name} ({label}): {trained.steps_done} steps in {total:.0f} s, validation cost {trained.val_cost:.4g} "
        f"(reference law {trained.reference_cost:.4g})",
        flush=True,
    )
    for plant in plants:
        pcfg = with_overrides(cfg, {"plant.model": plant})
        motions = {
            "circle": (0.0, circle_target(arm, 8.0, cfg.dynamics.dt, axes=(0, 1))),
            "lissajous": target_trajectory(pcfg, arm, kind="lissajous"),
        }
        for motion, (start, target) in motions.items():
            m = simulate(ctrl, arm, pcfg, target, t0=start).metrics
            task["runs"][f"{motion}/{plant}"] = {k: m[k] for k in KEYS}
            rows.append(
                f"| {name} | {label} | {motion} | {plant} | {1e3 * m['rms_error_after_1s_m']:.1f} | "
                f"{1e3 * m['max_error_m']:.1f} | {m['joint_limit_violations']} | {m['guard_activations']} | "
                f"{m['step_time_us_median']:.1f} |"
            )
            print(rows[-1], flush=True)
    return task


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="300 training steps, kinematic plant only")
    args = ap.parse_args()
    data, rows = {"quick": args.quick, "tasks": {}, "mean_objective": {}}, []
    plants = ("kinematic",) if args.quick else ("kinematic", "mujoco")
    for name in ("planar_joint", "icub_joint"):
        cfg = load_config(CONFIGS / f"{name}.toml")
        if args.quick:
            cfg = with_overrides(cfg, {"train.steps": 300, "train.eval_every": 100})
        data["tasks"][name] = train_and_track(name, cfg, plants, "shipped", rows)
        # the same budget on the mean cost E[J]: what the log objective buys
        mean = with_overrides(cfg, {"train.loss": "mean"})
        data["mean_objective"][name] = train_and_track(name, mean, ("kinematic",), "loss = mean", rows)
    md = [
        "## Joint-space control: training and tracking",
        "",
        "Shipped settings, and the same budget with the mean objective `E[J]` instead of the shipped "
        "`E[log(J + eps)]` (`train.loss`):",
        "",
        "| task | objective | steps | batch | hidden | wall time [s] | validation cost (mean J) | reference law's cost |",
        "|---|---|---|---|---|---|---|---|",
    ]
    md += [
        f"| {k} | {v['loss']} | {v['steps']} | {v['batch']} | {v['hidden']} | {v['train_wall_s']:.0f} | "
        f"{v['val_cost']:.4g} | {v['reference_cost']:.4g} |"
        for group in ("tasks", "mean_objective")
        for k, v in data[group].items()
    ]
    md += [
        "",
        "Closed loop (circle: 3 cm radius, 0.25 Hz; RMS after the first second):",
        "",
        "| task | training | motion | plant | RMS [mm] | max [mm] | violations | guard activations | step [us] |",
        "|---|---|---|---|---|---|---|---|---|",
        *rows,
    ]
    write_result("joint_train", data, "\n".join(md))


if __name__ == "__main__":
    main()
