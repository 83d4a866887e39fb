"""The neural receding horizon against online NMPC (CasADi): suboptimality, closed loops, controller time.

Trains ``configs/planar_track.toml`` with its default budget (and
``configs/icub_track.toml`` when it exists), then runs :func:`rhnc.analysis.bench.bench_task`:
a survey of every NMPC solver configuration (the fastest correct one becomes the
baseline, IPOPT is kept beside it), the suboptimality on held-out initial states
against the exact optimum, and neural / NMPC / IPOPT NMPC / PD in closed loop on
every target motion with several seeds, interleaved in one process.

Writes ``benchmarks/results/nmpc.json`` (with the raw per-step times),
``nmpc.md``, ``nmpc_<task>_*.png`` and rebuilds ``benchmarks/RESULTS.md``.

    python benchmarks/bench_nmpc.py            # full (a few minutes on 2 cores)
    python benchmarks/bench_nmpc.py --quick    # quick options of rhnc bench (about a minute)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, write_result  # noqa: E402
from rhnc.analysis.bench import FULL, QUICK, bench_task  # noqa: E402
from rhnc.analysis.plots import plot_bench  # noqa: E402
from rhnc.config import load_config  # noqa: E402
from rhnc.policy.runtime import Controller  # noqa: E402
from rhnc.training.trainer import train  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
CONFIGS = [ROOT / "configs" / "planar_track.toml", ROOT / "configs" / "icub_track.toml"]
GOALS = {"closed_loop_cost_ratio": 1.02, "step_time_ratio": 1000.0, "suboptimality_median": 0.01}


def section(results: dict) -> str:
    md = [
        "## Against online NMPC\n",
        "The same finite-horizon problem (dynamics, cost, bound, horizon, predictor) solved on line at every "
        "step by CasADi, warm-started from the shifted previous solution, against the trained first network "
        "(NumPy runtime). Suboptimality per held-out initial state `J_nn/J_opt - 1`, `J_opt` the exact optimum "
        "(IPOPT over the whole command sequence, tol 1e-10). Closed-loop cost `sum_k c(u_k) + ||x_{k+1}||^2_Q` on "
        "the true error states of each run; all controllers on the same targets, seeds and plant, interleaved "
        "in one process.\n",
    ]
    for name, r in results.items():
        sub, cl, sv = r["suboptimality"], r["closed_loop"]["summary"], r["survey"]
        loop = sub["closed_loop_states"]
        md += [
            f"### {name}\n",
            f"**Solver survey** ({loop['states']} warm-started states of a 'jumps' run; correct = "
            f"every cost within a relative {r['options']['correct_rtol']:g} of the optimum, no failure):\n",
            "| solver | tol | median [us] | p99 [us] | max [us] | max cost excess | failures | correct |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for _, v in sorted(sv["configs"].items(), key=lambda kv: kv[1]["step_time_us_median"]):
            chosen = v["solver"] == r["nmpc_solver"] and v["tol"] == r["nmpc_tol"]
            md.append(
                f"| {v['solver']}{' (chosen)' if chosen else ''} | {v['tol']:g} | {v['step_time_us_median']:.0f} | "
                f"{v['step_time_us_p99']:.0f} | {v['step_time_us_max']:.0f} | {v['max_cost_excess']:.1e} | "
                f"{v['failures']} | {'yes' if v['correct'] else 'no'} |"
            )
        md += [
            "",
            f"**Suboptimality** on {sub['samples']} held-out x0: median {100 * sub['median']:.3f}%, "
            f"p95 {100 * sub['p95']:.3f}%, p99 {100 * sub['p99']:.3f}%, worst {100 * sub['worst']:.3f}%, "
            f"`E[J_nn]/E[J_opt] - 1` = {100 * sub['mean_ratio']:.3f}%. On the survey's closed-loop states "
            f"(small tracking errors, rarely drawn by the training law): median {100 * loop['median']:.2f}%, "
            f"p95 {100 * loop['p95']:.1f}% (the largest ratios are states at rest near the target, where "
            "`J_opt` is nearly zero).\n",
            f"**Closed loop** (motions {', '.join(r['options']['motions'])}; seeds {r['options']['seeds']}; "
            f"{r['options']['duration']:g} s each):\n",
            "| controller | RMS error [mm] | max error [mm] | effort | cost (sum) | cost / NMPC | "
            "median [us] | p99 [us] | max [us] |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for c, v in cl.items():
            label = {
                "nmpc": f"nmpc ({r['nmpc_solver']}, tol {r['nmpc_tol']:g})",
                "nmpc_ipopt": f"nmpc (ipopt, tol {r['nmpc_ipopt']['tol']:g})",
            }.get(c, c)
            md.append(
                f"| {label} | {1e3 * v['rms_error_m']:.2f} | {1e3 * v['max_error_m']:.2f} | {v['effort']:.3f} | "
                f"{v['cost_total']:.4f} | {v['cost_total'] / cl['nmpc']['cost_total']:.4f} | "
                f"{v['step_time_us_median']:.1f} | {v['step_time_us_p99']:.1f} | {v['step_time_us_max']:.1f} |"
            )
        ratio_ipopt = r.get("step_time_ratio_ipopt")
        md += [
            "",
            "**Goals**:\n",
            f"- closed-loop cost within 2% of NMPC: neural/NMPC = {r['closed_loop_cost_ratio']:.4f} "
            f"({'met' if r['closed_loop_cost_ratio'] <= GOALS['closed_loop_cost_ratio'] else 'not met'}; per run "
            f"{r['closed_loop_cost_ratio_runs']['min']:.3f} to {r['closed_loop_cost_ratio_runs']['max']:.3f}, "
            f"median {r['closed_loop_cost_ratio_runs']['median']:.3f}; PD/NMPC {r['closed_loop_cost_ratio_pd']:.4f})",
            f"- per-step time >= 1000x shorter (NumPy runtime): NMPC ({r['nmpc_solver']})/neural = "
            f"{r['step_time_ratio']:.0f}x ({'met' if r['step_time_ratio'] >= GOALS['step_time_ratio'] else 'not met'})"
            + (f"; IPOPT/neural = {ratio_ipopt:.0f}x" if ratio_ipopt else ""),
            f"- suboptimality median < 1%: {100 * r['suboptimality_median']:.3f}% "
            f"({'met' if r['suboptimality_median'] < GOALS['suboptimality_median'] else 'not met'})",
            "",
            " ".join(
                f"![{name} {kind}](results/nmpc_{name}_{kind}.png)"
                for kind in ("suboptimality", "closed_loop_cost", "step_time")
            ),
            "",
        ]
    return "\n".join(md)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="the quick options of rhnc bench")
    args = ap.parse_args()
    options = QUICK if args.quick else FULL
    results = {}
    for path in CONFIGS:
        if not path.exists():
            print(f"{path.relative_to(ROOT)} not found: skipped")
            continue
        cfg = load_config(path)
        trained = train(cfg)
        print(f"trained {cfg.task.name}: {trained.steps_done} steps in {trained.wall_time_s:.1f} s")
        ctrl = Controller.from_trained(trained)
        res = bench_task(cfg, ctrl, options)
        r = res.to_dict()
        r["training"] = {"steps": trained.steps_done, "wall_time_s": trained.wall_time_s}
        for p in plot_bench(res, RESULTS):
            p.rename(RESULTS / f"nmpc_{p.name}")
        results[cfg.task.name] = r
    write_result("nmpc", {"quick": args.quick, "goals": GOALS, "tasks": results}, section(results))


if __name__ == "__main__":
    main()
