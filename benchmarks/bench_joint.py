"""Joint-space control: the trained joint-space networks against joint-space online NMPC and the Cartesian
controller with the pseudo-inverse.

For ``configs/icub_joint.toml``, ``configs/planar_joint.toml`` and ``configs/panda_joint.toml`` (shipped
settings): the training time; the NMPC solver survey (every configuration of ``rhnc.baselines.nmpc.joint.SOLVERS`` at two tolerances, with
compiled ``+jit`` variants when gcc is present, on the same warm-started states; the fastest correct one is
the baseline); the suboptimality on held-out states against the multi-start per-sample optimum; closed loops
of neural, NMPC, IPOPT NMPC, the real-time iteration, the pseudo-inverse law and the Cartesian neural
controller (``configs/icub_track.toml`` / ``planar_track.toml`` / ``panda_track.toml``, trained here too) on
the same targets, seeds and plants (kinematic and MuJoCo); the slow 3 cm, 0.25 Hz circle, a start near a singular
configuration and a target beyond reach; the per-step times of the same run and the generated C call.
All of it is :func:`rhnc.analysis.bench.bench_task` (a joint-space task).

Writes ``benchmarks/results/joint.json``, ``joint.md``, ``joint_<task>_*.png`` and rebuilds
``benchmarks/RESULTS.md``.

    python benchmarks/bench_joint.py            # every task, full survey (about 15-20 minutes a task on 2 cores)
    python benchmarks/bench_joint.py --quick    # the quick options of rhnc bench
    python benchmarks/bench_joint.py --tasks planar_joint   # one task (the others' results in joint.json are kept)
    python benchmarks/bench_joint.py --quick --plants kinematic,mujoco   # quick options on both plants
    python benchmarks/bench_joint.py --tasks icub_joint --controller C.npz   # a trained controller, not trained here
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import RESULTS, write_result  # noqa: E402
from rhnc.analysis.bench import JOINT_FULL, JOINT_QUICK, bench_task  # noqa: E402
from rhnc.analysis.plots import plot_bench  # noqa: E402
from rhnc.config import load_config  # noqa: E402
from rhnc.policy.runtime import Controller, load  # noqa: E402
from rhnc.training.trainer import train  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
TASKS = {
    "icub_joint": ("icub_joint.toml", "icub_track.toml"),
    "planar_joint": ("planar_joint.toml", "planar_track.toml"),
    "panda_joint": ("panda_joint.toml", "panda_track.toml"),
}
# issue 19's goals for the 7-DOF joint tasks (the planar task is held to the same table); the speed ratios are
# issue 10's
GOALS = {
    "suboptimality_median": 0.03,
    "suboptimality_mean_ratio": 0.02,
    "suboptimality_nearest_decile": 0.10,
    "closed_loop_cost_ratio": 1.05,
    "closed_loop_cost_ratio_per_run": 1.15,
    "step_time_ratio": 1000.0,
    "step_time_ratio_c": 10000.0,
    "circle_rms_after_1s_m": 0.001,
    "jump_settle_error_m": 0.005,
}


def trained_controller(path: Path) -> Controller:
    cfg = load_config(path)
    trained = train(cfg)
    print(f"trained {cfg.task.name}: {trained.steps_done} steps in {trained.wall_time_s:.1f} s")
    return Controller.from_trained(trained)


def _met(ok: bool) -> str:
    return "met" if ok else "not met"


def _mm(v) -> str:
    return "-" if v is None else f"{1e3 * v:.2f}"


def loop_excess(sub: dict, survey: dict) -> np.ndarray:
    """``(J_nn - J_opt) / max(J_opt, 1)`` on the survey's closed-loop states (runs before the floor was stored
    kept their ratios over ``max(J_opt, 1e-12)``: converted)."""
    cl, best = sub["closed_loop_states"], np.array(survey["optimum_cost"])
    floor = cl.get("floor", 1e-12)
    return np.array(cl["per_sample"]) * np.maximum(best, floor) / np.maximum(best, 1.0)


def task_section(name: str, r: dict) -> list[str]:
    sub, sv, st = r["suboptimality"], r["survey"], r["closed_loop"]["step_time_us"]
    loop = loop_excess(sub, sv)
    md = [
        f"### {name}\n",
        f"Training: {r['training']['steps']} steps in {r['training']['wall_time_s']:.0f} s "
        + (
            f"(the Cartesian controller compared below: {r['cartesian_training']['wall_time_s']:.0f} s).\n"
            if r.get("cartesian_training")
            else "(no Cartesian controller compared: --no-cartesian).\n"
        ),
        f"**Solver survey** ({len(sv['optimum_cost'])} warm-started states of a 'jumps' run, interleaved; correct "
        f"= every cost within {r['options']['correct_rtol']:g} of the per-sample optimum, relative to max(J_opt, 1), "
        "and no failed "
        f"solve; a configuration is stopped after {r['options']['survey_budget_s']:g} s of solving):\n",
        "| configuration | tol | median [ms] | p99 [ms] | max [ms] | states | max cost excess | failures | correct |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for v in sorted(sv["configs"].values(), key=lambda v: v["step_time_us_median"]):
        chosen = v["solver"] == r["nmpc_solver"] and v["tol"] == r["nmpc_tol"]
        kind = " (one iteration per step)" if v["real_time_iteration"] else ""
        md.append(
            f"| {v['solver']}{kind}{' **chosen**' if chosen else ''} | {v['tol']:g} | "
            f"{1e-3 * v['step_time_us_median']:.2f} | {1e-3 * v['step_time_us_p99']:.2f} | "
            f"{1e-3 * v['step_time_us_max']:.2f} | {v['states']} | {v['max_cost_excess']:.1e} | {v['failures']} | "
            f"{'yes' if v['correct'] else 'no'} |"
        )
    md += [
        "",
        f"**Suboptimality** on {sub['samples']} held-out states (the training law, a key training never "
        f"uses), `J_opt` the best of IPOPT (tol 1e-10, multiple shooting) from zero commands, the reference "
        f"law's rollout and the networks' rollout: median {100 * sub['median']:.2f}%, p95 "
        f"{100 * sub['p95']:.1f}%, worst {100 * sub['worst']:.0f}%, `E[J_nn]/E[J_opt] - 1` = "
        f"{100 * sub['mean_ratio']:.2f}% (best start: {sub['best_start']}). On the survey's "
        f"{len(loop)} closed-loop states (near the target, `J_opt` near 0), `(J_nn - J_opt) / max(J_opt, 1)`: "
        f"median {np.median(loop):.3g}, p95 {np.percentile(loop, 95):.3g}. "
        + _applied(sub)
        + "Per decile of `J_opt` (the large ratios are states whose optimum is nearly zero):\n",
        "| J_opt range | median | p95 | worst | E-ratio | mean J_nn - J_opt |",
        "|---|---|---|---|---|---|",
    ]
    for b in sub["by_j_opt_decile"]:
        md.append(
            f"| {b['j_opt_min']:.3g} - {b['j_opt_max']:.3g} | {100 * b['median']:.2f}% | {100 * b['p95']:.1f}% | "
            f"{100 * b['worst']:.0f}% | {100 * b['mean_ratio']:.2f}% | {b['mean_excess']:.3g} |"
        )
    o = r["options"]
    for plant, summary in r["closed_loop"]["summary"].items():
        md += [
            "",
            f"**Closed loop, {plant} plant** (motions {', '.join(o['motions'])}; seeds {o['seeds']}; "
            f"{o['duration']:g} s each; cost = the joint problem's stage cost summed on the true states; effort "
            "= dt sum ||qdot_cmd||^2):\n",
            "| controller | RMS [mm] | RMS after 1 s [mm] | max [mm] | effort | cost (sum) | cost / NMPC | "
            "limit violations | guard activations |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for c, v in summary.items():
            md.append(
                f"| {_label(c, r)} | {_mm(v['rms_error_m'])} | {_mm(v['rms_error_after_1s_m'])} | "
                f"{_mm(v['max_error_m'])} | {v['effort']:.3f} | {v['cost_total']:.4g} | "
                f"{v['cost_total'] / summary['nmpc']['cost_total']:.3f} | {v['joint_limit_violations']} | "
                f"{'-' if v['guard_activations'] is None else int(v['guard_activations'])} |"
            )
    md += [
        "",
        "**Per-step controller time** (all closed loops of this task, the same run):\n",
        "| controller | median [us] | p99 [us] | max [us] |",
        "|---|---|---|---|",
    ]
    for c, v in st.items():
        md.append(f"| {_label(c, r)} | {v['median']:.1f} | {v['p99']:.1f} | {v['max']:.1f} |")
    if r.get("c_step_time_us"):
        c = r["c_step_time_us"]
        md.append(f"| generated C (harness, per call) | {c['median']:.2f} | {c['p99']:.2f} | {c['max']:.2f} |")
    md += [
        "",
        "**Hard cases** (kinematic plant):\n",
        "| case | controller | RMS after 1 s [mm] | max [mm] | peak joint speed [rad/s] | limit violations | guard |",
        "|---|---|---|---|---|---|---|",
    ]
    for case, rows in r["cases"].items():
        for c, v in rows.items():
            if not isinstance(v, dict):
                continue
            rms = v.get("rms_error_to_reachable_m", v["rms_error_after_1s_m"])
            md.append(
                f"| {case}{' (RMS to the nearest reachable point)' if 'rms_error_to_reachable_m' in v else ''} | "
                f"{_label(c, r)} | {_mm(rms)} | {_mm(v['max_error_m'])} | {v['peak_joint_speed']:.2f} | "
                f"{v['joint_limit_violations']} | {'-' if v['guard_activations'] is None else v['guard_activations']} |"
            )
    circle = r["cases"]["circle"]["neural"]["rms_error_after_1s_m"]
    violations = sum(v["joint_limit_violations"] for p in r["closed_loop"]["summary"].values() for v in p.values())
    violations += sum(
        v["joint_limit_violations"] for rows in r["cases"].values() for v in rows.values() if isinstance(v, dict)
    )
    ratio_c = r.get("step_time_ratio_c")
    nearest = sub["by_j_opt_decile"][0]["median"]
    md += ["", "**Goals** (issue 19's):\n", *_goals(r, circle, nearest, violations, ratio_c)]
    md += [
        "",
        " ".join(
            f"![{name} {kind}](results/joint_{name}_{kind}.png)"
            for kind in ("suboptimality", "closed_loop_cost", "step_time")
        ),
        "",
    ]
    return md


def _applied(sub: dict) -> str:
    """The sentence on the first command's own excess (records before it was measured: none)."""
    a = sub.get("applied")
    if a is None:
        return ""
    return (
        "The first command alone (the network that acts on line, then the optimal remaining stages from the state "
        f"it leads to; `rhnc.analysis.bench.suboptimality.applied_command_excess`): median {100 * a['median']:.2f}%, "
        f"p95 {100 * a['p95']:.1f}%, `E[J_first]/E[J_opt] - 1` = {100 * a['mean_ratio']:.2f}%, the decile nearest "
        f"the target {100 * a['decile_near']:.1f}%; the later stages, which the closed loop never runs, carry "
        f"{100 * a['later_stages_share']:.0f}% of the networks' excess over the optimum. "
    )


def _per_run(r: dict, plant: str) -> dict[str, list[float]]:
    """Each controller's cost on every run of ``plant``, in the runs' order."""
    return {c: [v["cost"] for v in runs] for c, runs in r["closed_loop"]["runs"][plant].items()}


def _goals(r: dict, circle: float, nearest: float, violations: int, ratio_c: float | None) -> list[str]:
    """The goal lines of a task's section, each with what was measured and whether it is met."""
    summary = r["closed_loop"]["summary"]
    by_plant = r["closed_loop_cost_ratio_by_plant"]
    lines = [
        f"- median per-sample excess < 3%: {100 * r['suboptimality_median']:.2f}% "
        f"({_met(r['suboptimality_median'] < GOALS['suboptimality_median'])}); `E[J_nn]/E[J_opt] - 1` < 2%: "
        f"{100 * r['suboptimality_mean_ratio']:.2f}% "
        f"({_met(r['suboptimality_mean_ratio'] < GOALS['suboptimality_mean_ratio'])}); the decile nearest the "
        f"target < 10%: {100 * nearest:.1f}% ({_met(nearest < GOALS['suboptimality_nearest_decile'])})",
    ]
    a = r["suboptimality"].get("applied")
    if a is not None:
        lines.append(
            f"- the same three for the first command alone (then the optimal tail): {100 * a['median']:.2f}% "
            f"({_met(a['median'] < GOALS['suboptimality_median'])}), {100 * a['mean_ratio']:.2f}% "
            f"({_met(a['mean_ratio'] < GOALS['suboptimality_mean_ratio'])}), {100 * a['decile_near']:.1f}% "
            f"({_met(a['decile_near'] < GOALS['suboptimality_nearest_decile'])})"
        )
    for plant, costs in ((p, _per_run(r, p)) for p in summary):
        worst = max(a / b for a, b in zip(costs["neural"], costs["nmpc"]))
        below = {c: sum(a < b for a, b in zip(costs["neural"], costs[c])) for c in ("pinv", "rti") if c in costs}
        n = len(costs["neural"])
        lines.append(
            f"- {plant} plant: closed-loop cost within 5% of NMPC: {by_plant[plant]['neural']:.3f} "
            f"({_met(by_plant[plant]['neural'] <= GOALS['closed_loop_cost_ratio'])}), per run at most 1.15: "
            f"{worst:.3f} ({_met(worst <= GOALS['closed_loop_cost_ratio_per_run'])}); below the pseudo-inverse law "
            "and the real-time iteration on every run: "
            + ", ".join(f"{_label(c, r)} {k} of {n} ({_met(k == n)})" for c, k in below.items())
            + f"; guard activations {summary[plant]['neural']['guard_activations']:.0f} against NMPC's "
            f"{summary[plant]['nmpc']['guard_activations']:.0f} "
            f"({_met(summary[plant]['neural']['guard_activations'] <= summary[plant]['nmpc']['guard_activations'])})"
        )
        settle = summary[plant]["neural"].get("jump_settle_error_m")  # older records: not kept
        if settle is not None:
            lines.append(
                f"- {plant} plant: jumps settled within 5 mm 1.5 s after each jump: {_mm(settle)} mm "
                f"({_met(settle <= GOALS['jump_settle_error_m'])}; NMPC "
                f"{_mm(summary[plant]['nmpc']['jump_settle_error_m'])} mm, the pseudo-inverse law "
                f"{_mm(summary[plant]['pinv']['jump_settle_error_m'])} mm)"
            )
    lines += [
        f"- per-step time >= 1000x shorter with the NumPy runtime: NMPC ({r['nmpc_solver']})/neural = "
        f"{r['step_time_ratio']:.0f}x ({_met(r['step_time_ratio'] >= GOALS['step_time_ratio'])}; issue 10's goal)",
        "- >= 10000x with the generated C: NMPC/C = "
        + (f"{ratio_c:.0f}x ({_met(ratio_c >= GOALS['step_time_ratio_c'])})" if ratio_c else "not measured (no gcc)"),
        f"- 3 cm, 0.25 Hz circle within 1 mm RMS after the first second: {1e3 * circle:.2f} mm "
        f"({_met(circle <= GOALS['circle_rms_after_1s_m'])}; this section's one plane, the ablation has all three)",
        f"- 0 joint-limit violations (every run above): {violations} ({_met(violations == 0)})",
        f"- training: {r['training']['wall_time_s']:.0f} s wall in the controller file's training record (the "
        "15-minute goal is for the idle machine, README; a record written beside other jobs counts their load)",
    ]
    return lines


def _label(c: str, r: dict) -> str:
    return {
        "nmpc": f"nmpc ({r['nmpc_solver']}, tol {r['nmpc_tol']:g})",
        "nmpc_ipopt": f"nmpc ({r['nmpc_ipopt']['solver']}, tol {r['nmpc_ipopt']['tol']:g})",
        "rti": "real-time iteration",
        "pinv": "pseudo-inverse law (joint)",
        "cartesian": "Cartesian neural + pseudo-inverse",
    }.get(c, c)


def section(results: dict) -> str:
    md = [
        "## Joint-space control (issue 10)\n",
        "The networks command the joint velocities (the forward kinematics inside the cost, the joint limits and "
        "cable constraints as a barrier, no pseudo-inverse on line); the same finite-horizon problem is solved on "
        "line at every step by CasADi (`rhnc.baselines.nmpc.joint`), warm-started from the shifted previous "
        "solution, the limits entering through the same barrier (only the command bound is a hard constraint), so "
        "the costs compare. All controllers run on the same targets, seeds and plants, interleaved in one "
        "process.\n",
    ]
    for name, r in results.items():
        md += task_section(name, r)
    return "\n".join(md)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="the quick options of rhnc bench")
    ap.add_argument("--tasks", default=",".join(TASKS), help="comma-separated tasks (default: all)")
    ap.add_argument("--samples", type=int, default=None, help="held-out states for the suboptimality")
    ap.add_argument("--plants", default=None, help="comma-separated plants (default: the options'; quick: kinematic)")
    ap.add_argument(
        "--controller",
        type=Path,
        default=None,
        help="with one task: its trained controller file (rhnc train -o), instead of training it here",
    )
    ap.add_argument("--no-cartesian", action="store_true", help="leave out the Cartesian controller (not trained)")
    args = ap.parse_args()
    options = JOINT_QUICK if args.quick else JOINT_FULL
    if args.samples:
        options = replace(options, samples=args.samples)
    if args.plants:
        options = replace(options, plants=tuple(args.plants.split(",")))
    if args.controller is not None and "," in args.tasks:
        ap.error("--controller: give one task (--tasks NAME)")
    results = {}
    for name in args.tasks.split(","):
        joint_file, cartesian_file = TASKS[name]
        if args.controller is not None:
            ctrl = load(args.controller)
        else:
            ctrl = trained_controller(ROOT / "configs" / joint_file)
        cart = None if args.no_cartesian else trained_controller(ROOT / "configs" / cartesian_file)
        res = bench_task(ctrl.config, ctrl, options, cartesian=None if cart is None else (cart, cart.config))
        for p in plot_bench(res, RESULTS):
            p.rename(RESULTS / f"joint_{p.name}")
        results[name] = {
            **res.to_dict(),
            "training": ctrl.training,
            "cartesian_training": None if cart is None else cart.training,
        }
    # Tasks may run in separate processes: the other tasks' results already written are kept.
    path = RESULTS / "joint.json"
    written = json.loads(path.read_text()).get("tasks", {}) if path.is_file() else {}
    results = {**{k: v for k, v in written.items() if k not in results}, **results}
    write_result("joint", {"quick": args.quick, "goals": GOALS, "tasks": results}, section(results))


if __name__ == "__main__":
    main()
