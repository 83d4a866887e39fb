"""Minimum-jerk reaching: the finite-horizon neural solution against the Riccati optimum and the closed form.

Trains ``configs/planar_minjerk.toml`` (exact discretisation) and its Euler
variant, applies all ``T`` stage networks in turn (the NumPy runtime) to
held-out start/goal pairs drawn in the planar arm's reachable workspace by a
generator independent of training, and reports against the issue's goals:
mean cost within 0.1% of the Riccati optimum, RMS deviation from the Riccati
trajectory at most 0.5% of the amplitude, from the closed form at most 1%
(exact discretisation), the share of the latter that is the discretisation
(and terminal penalty) itself, the training time, and the worst pair. An
Adam run of the same task shows why the default optimiser is Gauss-Newton.

Run ``python benchmarks/bench_minjerk.py`` (``--quick`` for a short run).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, write_result  # noqa: E402

CONFIG = Path(__file__).resolve().parents[1] / "configs" / "planar_minjerk.toml"
GOALS = {"cost_gap": 1e-3, "rms_dev_optimum_rel": 5e-3, "rms_dev_closed_form_rel": 1e-2}


def held_out_pairs(arm, count: int, amp_min: float, amp_max: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Start/goal pairs ``(count, 2)`` in the reachable workspace with amplitude in range (NumPy generator)."""
    rng = np.random.default_rng(seed)
    starts, goals = [], []
    while len(starts) < count:
        q = rng.uniform(arm.q_min, arm.q_max, (2 * count, 2, arm.n_joints))
        a = np.array([arm.position(qi) for qi in q[:, 0]])
        b = np.array([arm.position(qi) for qi in q[:, 1]])
        amp = np.linalg.norm(b - a, axis=1)
        ok = (amp >= amp_min) & (amp <= amp_max)
        starts += list(a[ok])
        goals += list(b[ok])
    return np.array(starts[:count]), np.array(goals[:count])


def stats(values: np.ndarray) -> dict:
    return {"mean": float(values.mean()), "p99": float(np.quantile(values, 0.99)), "max": float(values.max())}


def evaluate(trained, starts: np.ndarray, goals: np.ndarray) -> tuple[dict, object, dict]:
    """Per-pair comparison of a trained controller, its summary and the NumPy runtime controller."""
    from rhnc.analysis.reaching import compare
    from rhnc.policy.runtime import Controller
    from rhnc.problems.cartesian import build_problem

    ctrl = Controller.from_trained(trained)
    problem = build_problem(ctrl.config)
    x0 = np.concatenate([goals - starts, np.zeros((len(starts), 2 * problem.nc))], axis=1)
    r = compare(ctrl, problem, x0)
    amp = r.amplitude_m
    rel = {
        k: getattr(r, k) / amp for k in ("rms_dev_optimum_m", "rms_dev_closed_form_m", "optimum_rms_dev_closed_form_m")
    }
    worst = int(np.argmax(rel["rms_dev_optimum_m"]))
    summary = {
        "pairs": len(starts),
        "cost_gap": float(r.cost.mean() / r.optimal_cost.mean() - 1.0),
        "suboptimality_per_pair": stats(r.suboptimality),
        "rms_dev_optimum_rel": stats(rel["rms_dev_optimum_m"]),
        "rms_dev_closed_form_rel": stats(rel["rms_dev_closed_form_m"]),
        "optimum_rms_dev_closed_form_rel": stats(rel["optimum_rms_dev_closed_form_m"]),
        "peak_speed_error_abs": stats(np.abs(r.peak_speed_error)),
        "optimal_over_closed_form_cost": float(r.optimal_cost.mean() / r.closed_form_cost.mean()),
        "worst_pair": {
            "start": starts[worst].tolist(),
            "goal": goals[worst].tolist(),
            "amplitude_m": float(amp[worst]),
            "suboptimality": float(r.suboptimality[worst]),
            "rms_dev_optimum_rel": float(rel["rms_dev_optimum_m"][worst]),
            "rms_dev_closed_form_rel": float(rel["rms_dev_closed_form_m"][worst]),
            "peak_speed_error": float(r.peak_speed_error[worst]),
        },
    }
    return summary, ctrl, {"amplitude": amp, **rel}


def train_timed(cfg) -> tuple[object, float]:
    from rhnc.training.trainer import train

    t0, c0 = time.perf_counter(), time.process_time()
    trained = train(cfg)
    return trained, (time.perf_counter() - t0, time.process_time() - c0)


def training_record(trained, total: tuple[float, float]) -> dict:
    h = trained.history
    return {
        "steps": trained.steps_done,
        "optimizer": trained.config.train.optimizer,
        "train_s": total[0],
        "train_cpu_s": total[1],
        "loop_s": trained.wall_time_s,
        "val_gap": trained.val_cost / trained.reference_cost - 1.0,
        "time_to_goal_s": next(
            (t for t, v in zip(h["time_s"], h["val_cost"]) if v / trained.reference_cost - 1.0 <= GOALS["cost_gap"]),
            None,
        ),
        "curve": {"time_s": h["time_s"], "val_gap": [v / trained.reference_cost - 1.0 for v in h["val_cost"]]},
    }


def figure(runs: dict, rels: dict, path: Path) -> None:
    from rhnc.analysis.plots import pyplot, save_figure

    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.3))
    ax = axes[0]
    for name, rec in runs.items():
        c = rec["training"]["curve"]
        ax.semilogy(c["time_s"], np.maximum(np.abs(c["val_gap"]), 1e-6), "-o", ms=3, label=name)
    ax.axhline(GOALS["cost_gap"], color="k", ls="--", lw=1, label="goal 0.1%")
    ax.set_xlabel("training time [s]")
    ax.set_ylabel("validation cost / Riccati - 1")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    for ax, key, title, goal in (
        (axes[1], "rms_dev_optimum_m", "from the Riccati optimum", 5e-3),
        (axes[2], "rms_dev_closed_form_m", "from the closed form", 1e-2),
    ):
        for name, rel in rels.items():
            ax.scatter(1e3 * rel["amplitude"], 100 * rel[key], s=4, alpha=0.5, label=name)
        if key == "rms_dev_closed_form_m":
            for name, rel in rels.items():
                ax.scatter(
                    1e3 * rel["amplitude"],
                    100 * rel["optimum_rms_dev_closed_form_m"],
                    s=2,
                    marker="x",
                    alpha=0.4,
                    label=f"{name}: optimum itself",
                )
        ax.axhline(100 * goal, color="k", ls="--", lw=1, label=f"goal {100 * goal:g}%")
        ax.set_yscale("log")
        ax.set_xlabel("amplitude [mm]")
        ax.set_ylabel("RMS position deviation [% of amplitude]")
        ax.set_title(f"neural trajectory {title}", fontsize=10)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, markerscale=3)
    save_figure(fig, path, dpi=110)


def pct(x: float) -> str:
    return f"{100 * x:.3f}%"


def markdown(data: dict) -> str:
    ex, eu = data["runs"]["exact"], data["runs"]["euler"]
    rows = [
        ("mean cost / Riccati optimum - 1", "cost_gap", None, "<= 0.1%"),
        ("RMS deviation from Riccati, mean / max over pairs", "rms_dev_optimum_rel", "mean", "<= 0.5%"),
        ("RMS deviation from closed form, mean / max", "rms_dev_closed_form_rel", "mean", "<= 1% (exact)"),
        (
            "of which the optimum itself (discretisation + penalty), mean / max",
            "optimum_rms_dev_closed_form_rel",
            "mean",
            "",
        ),
        ("per-pair cost / optimum - 1, mean / max", "suboptimality_per_pair", "mean", ""),
        ("peak speed error, mean / max (abs)", "peak_speed_error_abs", "mean", ""),
    ]
    lines = [
        "## Minimum-jerk reaching (finite horizon)",
        "",
        f"Task `configs/planar_minjerk.toml`: planar arm, 1 s movement from rest to rest, T = {data['horizon']} stages "
        f"of {data['dt']} s, cost `sum dt u^2` + terminal penalty, amplitudes {data['amplitude_range_m'][0]}-"
        f"{data['amplitude_range_m'][1]} m. All {data['horizon']} stage networks applied in turn (NumPy runtime) on "
        f"**{ex['pairs']} held-out start/goal pairs** (drawn by a generator independent of training). Deviations: RMS "
        "over the T+1 instants of the position distance, as a fraction of each pair's amplitude.",
        "",
        "| | exact (ZOH) | Euler | goal |",
        "|---|---|---|---|",
    ]
    for label, key, sub, goal in rows:
        if sub is None:
            cells = [pct(r[key]) for r in (ex, eu)]
        else:
            cells = [f"{pct(r[key]['mean'])} / {pct(r[key]['max'])}" for r in (ex, eu)]
        lines.append(f"| {label} | {cells[0]} | {cells[1]} | {goal} |")
    cells = []
    for r in (ex, eu):
        t = r["training"]
        goal = "never" if t["time_to_goal_s"] is None else f"{t['time_to_goal_s']:.0f} s"
        cells.append(
            f"{t['steps']} {t['optimizer']} steps: {t['train_s']:.0f} s wall ({t['train_cpu_s']:.0f} s CPU); "
            f"validation within 0.1% after {goal}"
        )
    lines.append(f"| training | {cells[0]} | {cells[1]} | < 60 s |")
    w = ex["worst_pair"]
    lines += [
        "",
        f"Worst pair (exact, largest deviation from the optimum): start {np.round(w['start'], 4).tolist()}, goal "
        f"{np.round(w['goal'], 4).tolist()}, amplitude {1e3 * w['amplitude_m']:.1f} mm: {pct(w['rms_dev_optimum_rel'])} "
        f"from the optimum, {pct(w['rms_dev_closed_form_rel'])} from the closed form, cost {pct(w['suboptimality'])} above "
        "the optimum, peak speed "
        f"{pct(w['peak_speed_error'])}. "
        f"Figure: `benchmarks/results/minjerk.png` (training curves, deviation against amplitude), "
        "`benchmarks/results/minjerk_worst.png` (the worst pair, as the paper's Figure 2).",
        "",
        "![minjerk](results/minjerk.png)",
        "",
        "![worst pair](results/minjerk_worst.png)",
        "",
        *(
            [
                "Other seeds (exact): "
                + "; ".join(
                    f"seed {o['seed']}: cost {pct(o['cost_gap'])} above the optimum, worst RMS deviation "
                    f"{pct(o['rms_dev_optimum_rel_max'])} (optimum) / {pct(o['rms_dev_closed_form_rel_max'])} (closed form), "
                    f"{o['train_s']:.0f} s"
                    for o in data["other_seeds"]
                )
                + ".",
                "",
            ]
            if "other_seeds" in data
            else []
        ),
        f"The exact optimum's cost is {pct(ex['optimal_over_closed_form_cost'] - 1)} off the continuous closed form's "
        f"`720 A^2/D^5` (Euler: {pct(eu['optimal_over_closed_form_cost'] - 1)}).",
        "",
        "**What mattered.**",
        "",
    ]
    if "adam" in data:
        a = data["adam"]
        lines.append(
            f"- *The optimiser.* The terminal penalty that imposes the boundary conditions makes the cost "
            f"stiff (curvature along the few directions that move the terminal state ~1e6 times the rest), "
            f"and first-order methods stall: Adam on the same task, {a['steps']} steps in "
            f"{a['train_s']:.0f} s, ends {pct(a['val_gap'])} above the optimum (its held-out cost gap "
            f"{pct(a['cost_gap'])}, RMS deviation from the optimum up to "
            f"{pct(a['rms_dev_optimum_rel_max'])}). Gauss-Newton (Levenberg-Marquardt, matrix-free conjugate "
            "gradients with a diagonal preconditioner and warm starts, `train.optimizer = 'gauss_newton'`) "
            "gets there in tens of steps."
        )
    lines += [
        "- *The terminal weights* trade boundary-condition accuracy against stiffness: 1e6 (position, velocity) and "
        "1e5 (acceleration) put the exact optimum about 0.05% of the amplitude from the closed form, far inside the 1% "
        "goal, while Gauss-Newton still converges; with 1e4 even a linear policy trained by Adam stays 7% above the optimum.",
        "- *Gauss-Newton's budget* (measured once each on this task, seed 0, held-out cost above the optimum after "
        "100 steps): 100 conjugate-gradient iterations per step (50: 0.21% at batch 256, against 0.05% with 100); "
        "batch 128 (64: 0.32%, too noisy; 256: 0.05%, no better at twice the cost); the diagonal preconditioner and "
        "the warm start (an early version, batch 512, validation cost after 38 steps: 6.5% above the optimum with neither, "
        "2.5% with the preconditioner alone, 0.5% with both).",
        "- *Float64* training (`train.dtype`); float32 was not tried with Gauss-Newton.",
        "- *Output bound*: `u_max = 100` m/s^3 keeps the `tanh` output layer near its linear range (the largest "
        "movement needs 15 m/s^3), so the bound never binds and the Riccati solution is the exact optimum. With Adam "
        "the bound mattered (3000 steps: ~90% above the optimum with `u_max = 20`, 500-900% with 100, as it sets the "
        "output weights' scale against the step size); Gauss-Newton, invariant to such rescaling but for its "
        "damping, does not need it.",
        f"- *Discretisation*: with Euler the optimum itself lies {pct(eu['optimum_rms_dev_closed_form_rel']['mean'])} "
        f"RMS of the amplitude from the closed form (the network: {pct(eu['rms_dev_closed_form_rel']['mean'])}); "
        f"the exact (zero-order-hold) chain brings the optimum to {pct(ex['optimum_rms_dev_closed_form_rel']['mean'])}, "
        "most of which is the terminal penalty (with hard boundary conditions it would be 0.007%).",
    ]
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--quick", action="store_true", help="short run: fewer steps and pairs, no Adam comparison")
    parser.add_argument("--pairs", type=int, default=None, help="held-out start/goal pairs (default 2000, quick 300)")
    args = parser.parse_args(argv)

    import jax

    jax.config.update("jax_enable_x64", True)
    from rhnc.analysis.plots import plot_reach
    from rhnc.analysis.reaching import reach
    from rhnc.arms import planar_arm
    from rhnc.config import load_config, with_overrides

    cfg = load_config(CONFIG)
    if args.quick:
        cfg = with_overrides(cfg, {"train.steps": 30})
    n_pairs = args.pairs or (300 if args.quick else 2000)
    arm = planar_arm()
    starts, goals = held_out_pairs(arm, n_pairs, cfg.sampling.amplitude_min, cfg.sampling.amplitude_max, seed=2024)
    data = {
        "config": str(CONFIG.name),
        "quick": args.quick,
        "horizon": cfg.dynamics.horizon,
        "dt": cfg.dynamics.dt,
        "amplitude_range_m": [cfg.sampling.amplitude_min, cfg.sampling.amplitude_max],
        "goals": GOALS,
        "runs": {},
    }
    rels, ctrls = {}, {}
    for disc in ("exact", "euler"):
        c = with_overrides(cfg, {"dynamics.discretisation": disc})
        trained, total = train_timed(c)
        summary, ctrls[disc], rels[disc] = evaluate(trained, starts, goals)
        data["runs"][disc] = {**summary, "training": training_record(trained, total)}
        print(
            f"{disc}: trained in {total[0]:.1f} s, cost gap {pct(summary['cost_gap'])}, RMS dev from optimum max "
            f"{pct(summary['rms_dev_optimum_rel']['max'])}, from closed form max "
            f"{pct(summary['rms_dev_closed_form_rel']['max'])}",
            flush=True,
        )
    if not args.quick:
        data["other_seeds"] = []
        for seed in (1, 2):
            trained, total = train_timed(with_overrides(cfg, {"train.seed": seed}))
            summary, _, _ = evaluate(trained, starts, goals)
            data["other_seeds"].append(
                {
                    "seed": seed,
                    "train_s": total[0],
                    "cost_gap": summary["cost_gap"],
                    "rms_dev_optimum_rel_max": summary["rms_dev_optimum_rel"]["max"],
                    "rms_dev_closed_form_rel_max": summary["rms_dev_closed_form_rel"]["max"],
                }
            )
            print(f"seed {seed}: {total[0]:.1f} s, cost gap {pct(summary['cost_gap'])}", flush=True)
        c = with_overrides(
            cfg,
            {
                "train.optimizer": "adam",
                "train.steps": 3000,
                "train.batch": 256,
                "train.eval_every": 250,
                "train.learning_rate": 0.003,
            },
        )
        trained, total = train_timed(c)
        summary, _, _ = evaluate(trained, starts, goals)
        data["adam"] = {
            **training_record(trained, total),
            "cost_gap": summary["cost_gap"],
            "rms_dev_optimum_rel_max": summary["rms_dev_optimum_rel"]["max"],
        }
        print(f"adam: {total[0]:.1f} s, validation gap {pct(data['adam']['val_gap'])}", flush=True)
    runs = {f"{k} (gauss_newton)": v for k, v in data["runs"].items()}
    if "adam" in data:
        runs["exact (adam)"] = {"training": data["adam"]}
    RESULTS.mkdir(parents=True, exist_ok=True)
    figure(runs, rels, RESULTS / "minjerk.png")
    w = data["runs"]["exact"]["worst_pair"]
    r = reach(ctrls["exact"], w["start"], w["goal"], arm)
    plot_reach(r, arm, RESULTS / "minjerk_worst.png", title="worst held-out pair (exact discretisation)")
    ok = (
        data["runs"]["exact"]["cost_gap"] <= GOALS["cost_gap"]
        and data["runs"]["exact"]["rms_dev_optimum_rel"]["max"] <= GOALS["rms_dev_optimum_rel"]
        and data["runs"]["exact"]["rms_dev_closed_form_rel"]["max"] <= GOALS["rms_dev_closed_form_rel"]
    )
    data["goals_met"] = bool(ok)
    write_result("minjerk", data, markdown(data))
    print(f"goals met: {ok}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
