"""Real time: closed-loop cost against the time per step a controller may use (issue 20, item 2).

For each task, every online optimiser runs under a per-step wall-time budget of 0.05, 0.1, 0.3, 1, 3, 10 and
20 ms, and at the networks' own step times (NumPy and generated C, measured before the loops): IPOPT stopped
at the budget (told half of it as ``max_wall_time``), SQP one iteration at a time until the next would overrun,
and the real-time iteration (one SQP iteration per step; HPIPM in joint space, qrqp for the Cartesian task). A step without a converged solution is
a deadline miss; it applies the best plan found, or the shifted previous plan when the solve came back late
(:mod:`rhnc.baselines.nmpc.online`). All of them, the network and the unlimited NMPC (the fastest correct
configuration of the ``bench_joint.py`` / ``bench_nmpc.py`` survey, read from their results) run interleaved
on the same motions, seeds and duration as ``bench_joint.py`` (:mod:`rhnc.analysis.bench.realtime`, built on
the pipeline's runners and metrics). Per point: closed-loop cost over unlimited NMPC's, RMS after 1 s,
deadline misses, fallbacks, p99 step time; and the two headline figures of the run.

Tasks: ``icub_joint`` and ``panda_joint`` (joint space) and ``planar_track`` (Cartesian) (``--tasks`` takes any
joint or Cartesian config of ``configs/``). Controllers are the shipped ones where committed trained
(``benchmarks/results/joint_<task>.npz``: the joint tasks' residual controllers, timed in C with their law),
else this script's cache ``benchmarks/results/realtime_<task>.npz``; a file whose config differs from
``configs/<task>.toml`` is refused, and without a fitting one the shipped config is trained into the cache.

``--clock cpu`` puts the deadlines on the thread's CPU time instead of the wall clock: time the machine's other
jobs take from this process then does not count against a budget. Its results are kept beside the wall-clock
ones (as ``<task>_cpu``), and the section compares the two: where they agree, the load does not drive the
frontier.

Writes ``benchmarks/results/realtime.json``, ``realtime.md``, ``realtime.png`` and rebuilds
``benchmarks/RESULTS.md``.

    python benchmarks/bench_realtime.py             # both tasks, bench_joint's full motions and seeds, kinematic
    python benchmarks/bench_realtime.py --quick     # bench_joint's quick options (2 motions, 1 seed, 4 s)
    python benchmarks/bench_realtime.py --plants kinematic,mujoco
    python benchmarks/bench_realtime.py --tasks icub_joint --seeds 0   # a reduced run (said in the section)
    python benchmarks/bench_realtime.py --clock cpu --tasks icub_joint   # the cross-check of the clock
    python benchmarks/bench_realtime.py --from-json # the section and figure again from realtime.json
    python benchmarks/bench_realtime.py --network-only --tasks icub_joint --plants kinematic,mujoco
                                                    # the network's points alone, into the stored runs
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
from rhnc.analysis.bench import JOINT_FULL, JOINT_QUICK, held_out_states  # noqa: E402
from rhnc.analysis.bench.ctiming import c_step_time_us  # noqa: E402
from rhnc.analysis.bench.realtime import (  # noqa: E402
    BUDGETS_MS,
    Primed,
    deadline_controller,
    fitting_controller,
    frontier_loops,
    headlines,
)
from rhnc.config import load_config  # noqa: E402
from rhnc.factory import arm_for, pin_workspace  # noqa: E402
from rhnc.policy.files import save_controller  # noqa: E402
from rhnc.policy.runtime import Controller, load  # noqa: E402
from rhnc.problems.cartesian import build_problem  # noqa: E402
from rhnc.problems.joint import build_joint_problem  # noqa: E402
from rhnc.training.trainer import train  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
TASKS = ("icub_joint", "panda_joint", "planar_track")
# The optimisers of the frontier per space: the fastest correct IPOPT configuration of the surveys
# (uncompiled), the SQP method with the QP solver of the fastest correct SQP configuration, the real-time
# iteration with that QP solver (Cartesian: qrqp; the stage-wise, warm-started HPIPM configuration of the
# Cartesian table took 20-30 ms per iteration on the iCub Cartesian task here, qrqp about 1 ms).
OPTIMISERS = {"joint": ("ipopt-gn-ms", "sqp-hpipm", "rti-hpipm"), "cartesian": ("ipopt", "sqp-qrqp", "rti-qrqp")}
# Unlimited NMPC when the survey's results are absent (the configurations they chose).
REFERENCE = {"joint": ("sqp-hpipm", 1e-6), "cartesian": ("sqp-qrqp", 1e-8)}


def controller_for(task: str) -> Controller:
    """The task's controller: the shipped one (``results/joint_<task>.npz``, committed trained by the joint
    benchmark's issue) or this script's cache (``results/realtime_<task>.npz``), the first present whose config
    equals ``configs/<task>.toml`` section by section; a stale file is refused (said, never used), and when no
    file fits, the shipped config is trained and the cache written."""
    # a URDF arm's file keeps the workspace ball it was trained in ([arm], rhnc.factory.pin_workspace)
    cfg = pin_workspace(load_config(ROOT / "configs" / f"{task}.toml"))
    cache = RESULTS / f"realtime_{task}.npz"
    ctrl = fitting_controller((RESULTS / f"joint_{task}.npz", cache), cfg)
    if ctrl is not None:
        return ctrl
    trained = train(cfg)
    print(f"trained {task}: {trained.steps_done} steps in {trained.wall_time_s:.1f} s -> {cache}")
    save_controller(cache, trained)
    return load(cache)


def reference(task: str, space: str) -> tuple[str, float]:
    """Unlimited NMPC: the configuration the survey of bench_joint.py / bench_nmpc.py chose for ``task``."""
    path = RESULTS / ("joint.json" if space == "joint" else "nmpc.json")
    stored = json.loads(path.read_text()).get("tasks", {}).get(task) if path.is_file() else None
    return (stored["nmpc_solver"], stored["nmpc_tol"]) if stored else REFERENCE[space]


def network_times(ctrl, problem, cfg, arm, space: str, motion: str, duration: float, plant: str) -> dict:
    """The network's step times [s] before the loops (the budgets of the cost ratio at equal time): NumPy, the
    median of a closed loop; C, the median call of the pipeline's timing harness (``None`` without gcc)."""
    frontier = frontier_loops(
        {"neural": ctrl},
        problem,
        cfg,
        arm,
        space=space,
        motions=(motion,),
        seeds=(0,),
        duration=duration,
        plant=plant,
        log=lambda s: None,
    )
    c = c_step_time_us(ctrl, held_out_states(problem, 256, cfg.train.seed))
    return {
        "numpy": 1e-6 * frontier["summary"]["neural"]["step_time_us_median"],
        "c": 1e-6 * c["median"] if c else None,
    }


def bench_one(task: str, options, plant: str, clock: str, quick: bool) -> dict:
    ctrl = controller_for(task)
    cfg = ctrl.config
    space = cfg.task.space
    problem = build_joint_problem(cfg) if space == "joint" else build_problem(cfg)
    arm = problem.arm if space == "joint" else arm_for(cfg)
    solver, tol = reference(task, space)
    times = network_times(ctrl, problem, cfg, arm, space, options.motions[0], options.duration, plant)
    print(
        f"{task} ({plant}): unlimited NMPC {solver} tol {tol:g}; network step NumPy "
        f"{1e6 * times['numpy']:.1f} us, C {1e6 * (times['c'] or np.nan):.2f} us"
    )
    budgets = sorted({1e-3 * b for b in BUDGETS_MS} | {t for t in times.values() if t})
    controllers = {"neural": ctrl, "nmpc": deadline_controller(problem, space, solver, None, tol=tol)}
    primer = deadline_controller(problem, space, solver, None, tol=tol)
    for opt in OPTIMISERS[space]:
        for b in budgets:
            timed = deadline_controller(problem, space, opt, b, tol=tol, clock=clock)
            controllers[f"{opt}@{b:.6g}"] = Primed(timed, primer)
    loops = frontier_loops(
        controllers,
        problem,
        cfg,
        arm,
        space=space,
        motions=options.motions,
        seeds=options.seeds,
        duration=options.duration,
        plant=plant,
    )
    s = loops["summary"]
    ref = s["nmpc"]["cost_total"]
    frontier = {o: {b: s[f"{o}@{b:.6g}"]["cost_total"] / ref for b in budgets} for o in OPTIMISERS[space]}
    neural = s["neural"]["cost_total"] / ref
    head = headlines(frontier, neural, times)
    return {
        "space": space,
        "plant": plant,
        "clock": clock,
        "command": " ".join(["python"] + sys.argv),
        "options": {"quick": quick, "motions": options.motions, "seeds": options.seeds, "duration": options.duration},
        "reference": {"solver": solver, "tol": tol},
        "optimisers": list(OPTIMISERS[space]),
        "budgets_s": budgets,
        "network_step_s": times,
        "cost_ratio": {n: v["cost_total"] / ref for n, v in s.items()},
        "summary": s,
        "headlines": head,
        "runs": loops["runs"],
    }


def rerun_network(task: str, r: dict, plant: str) -> dict:
    """``r`` (a stored run of ``task`` on ``plant``) with the network's points measured again: its closed loops on
    the run's motions, seeds and duration, its NumPy step and C call before them, and the headlines from the stored
    optimisers' costs (which do not depend on the network: they and unlimited NMPC are not rerun). The equal-time
    rows stay at the budgets the optimisers were run at (the network's step times of the run before); the time
    ratio at equal cost is over the new C call."""
    ctrl = controller_for(task)
    cfg, space, o = ctrl.config, r["space"], r["options"]
    problem = build_joint_problem(cfg) if space == "joint" else build_problem(cfg)
    arm = problem.arm if space == "joint" else arm_for(cfg)
    times = network_times(ctrl, problem, cfg, arm, space, o["motions"][0], o["duration"], plant)
    loops = frontier_loops(
        {"neural": ctrl},
        problem,
        cfg,
        arm,
        space=space,
        motions=o["motions"],
        seeds=o["seeds"],
        duration=o["duration"],
        plant=plant,
    )
    summary = {**r["summary"], "neural": loops["summary"]["neural"]}
    neural = summary["neural"]["cost_total"] / summary["nmpc"]["cost_total"]
    frontier = {opt: {b: r["cost_ratio"][f"{opt}@{b:.6g}"] for b in r["budgets_s"]} for opt in r["optimisers"]}
    head = headlines(frontier, neural, r["network_step_s"])
    basis = "c" if times["c"] else "numpy"
    if head["matching_budget_s"] is not None:
        head.update(time_ratio_at_equal_cost=head["matching_budget_s"] / times[basis], time_ratio_basis=basis)
    print(f"{task} ({plant}): network rerun, cost / NMPC {neural:.3f} (was {r['cost_ratio']['neural']:.3f})")
    return {
        **r,
        "summary": summary,
        "cost_ratio": {**r["cost_ratio"], "neural": neural},
        "runs": {**r["runs"], "neural": loops["runs"]["neural"]},
        "headlines": head,
        "network_rerun": {"command": " ".join(["python"] + sys.argv), "network_step_s": times},
    }


def _network_s(r: dict) -> dict:
    """The network's step times of its last measurement (a network-only rerun's, else the run's)."""
    return r.get("network_rerun", {}).get("network_step_s", r["network_step_s"])


def _ms(us: float) -> str:
    return f"{1e-3 * us:.3g}"


def _reduced(options: dict) -> str:
    """How a run's motions, seeds and duration differ from bench_joint.py's full ones ('' when they do not)."""
    if options["quick"]:
        return " (bench_joint.py's quick options)"
    full = {"motions": list(JOINT_FULL.motions), "seeds": list(JOINT_FULL.seeds), "duration": JOINT_FULL.duration}
    mine = {k: list(v) if k != "duration" else v for k, v in options.items() if k in full}
    cut = [f"{k} {mine[k]} of bench_joint.py's {v}" for k, v in full.items() if mine[k] != v]
    return f" (a reduced run: {'; '.join(cut)})" if cut else ""


def task_section(name: str, r: dict) -> list[str]:
    s, ratio, t, budget_t = r["summary"], r["cost_ratio"], _network_s(r), r["network_step_s"]
    rerun = r.get("network_rerun")
    md = [
        f"### {name} ({r['space']} space, {r['plant']} plant)\n",
        f"Motions {', '.join(r['options']['motions'])}; seeds {list(r['options']['seeds'])}; "
        f"{r['options']['duration']:g} s each{_reduced(r['options'])}; {r['clock']} "
        f"clock; measured by `{r['command']}`.",
        f"Unlimited NMPC: {r['reference']['solver']} (tol {r['reference']['tol']:g}), median "
        f"{_ms(s['nmpc']['step_time_us_median'])} ms, p99 {_ms(s['nmpc']['step_time_us_p99'])} ms, max "
        f"{_ms(s['nmpc']['step_time_us_max'])} ms per step. Network: cost / NMPC {ratio['neural']:.3f}, RMS after 1 s "
        f"{1e3 * s['neural']['rms_error_after_1s_m']:.2f} mm, NumPy step {s['neural']['step_time_us_median']:.1f} us "
        f"(median in the loops; {1e6 * t['numpy']:.1f} us measured before them"
        + ("), " if rerun else ", the budget of the equal-time row), ")
        + (f"C call {1e6 * t['c']:.2f} us." if t["c"] else "no C timing (no gcc).")
        + (
            f" The network's points were measured again by `{rerun['command']}` (its closed loops, NumPy step and C "
            "call); the optimisers' and unlimited NMPC's are the run's above, so the equal-time rows stay at that "
            f"run's network step times ({1e6 * budget_t['numpy']:.1f} us NumPy"
            + (f", {1e6 * budget_t['c']:.2f} us C" if budget_t["c"] else "")
            + ")."
            if rerun
            else ""
        ),
        "",
        "| optimiser | budget [ms] | cost / NMPC | RMS after 1 s [mm] | deadline misses | fallbacks | "
        "median step [ms] | p99 step [ms] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for opt in r["optimisers"]:
        for b in r["budgets_s"]:
            v = s[f"{opt}@{b:.6g}"]
            at = " (= C call)" if b == budget_t["c"] else " (= NumPy step)" if b == budget_t["numpy"] else ""
            md.append(
                f"| {opt} | {1e3 * b:.4g}{at} | {ratio[f'{opt}@{b:.6g}']:.3g} | {1e3 * v['rms_error_after_1s_m']:.2f} | "
                f"{v['deadline_misses']} / {v['steps']} | {v['fallbacks']} | {_ms(v['step_time_us_median'])} | "
                f"{_ms(v['step_time_us_p99'])} |"
            )
    h = r["headlines"]
    if h["matching_budget_s"] is not None:
        eq_cost = (
            f"the cheapest budget at which an optimiser matches the network's cost is {1e3 * h['matching_budget_s']:g} "
            f"ms ({h['matching_optimiser']}), {h['time_ratio_at_equal_cost']:.0f}x the network's "
            f"{'C call' if h['time_ratio_basis'] == 'c' else 'NumPy step'}"
        )
    else:
        top = max(r["budgets_s"])
        eq_cost = (
            f"no optimiser matches the network's cost at any budget up to {1e3 * top:g} ms: the ratio is above "
            f"{top / t[h['time_ratio_basis']]:.0f}x the network's {h['time_ratio_basis']} step"
        )
    eq_time = "; ".join(
        f"at the {kind} step ({1e6 * v['budget_s']:.2f} us): "
        + ", ".join(f"{o} {c:.3g}x" for o, c in v.items() if o != "budget_s")
        for kind, v in h["cost_ratio_at_equal_time"].items()
    )
    md += [
        "",
        f"**Time ratio at equal closed-loop cost**: {eq_cost}.",
        "",
        f"**Cost ratio at equal time** (optimiser's cost over the network's): {eq_time}.",
        "",
    ]
    return md


def plot(results: dict, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = min(2, len(results))
    rows = -(-len(results) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6.5 * cols, 4.5 * rows), squeeze=False)
    for ax in axes.flat[len(results) :]:
        ax.set_visible(False)
    for ax, (name, r) in zip(axes.flat, results.items()):
        ratio, s = r["cost_ratio"], r["summary"]
        for opt in r["optimisers"]:
            ax.plot(
                [1e3 * b for b in r["budgets_s"]],
                [ratio[f"{opt}@{b:.6g}"] for b in r["budgets_s"]],
                "o-",
                label=f"{opt} under a deadline",
            )
        ax.plot(1e-3 * s["neural"]["step_time_us_median"], ratio["neural"], "k*", ms=12, label="network, NumPy")
        if _network_s(r)["c"]:
            ax.plot(1e3 * _network_s(r)["c"], ratio["neural"], "kP", ms=10, label="network, generated C")
        ax.plot(1e-3 * s["nmpc"]["step_time_us_median"], 1.0, "ks", mfc="none", label="unlimited NMPC (median step)")
        ax.axhline(1.0, color="0.6", ls="--", lw=0.8)
        ax.set(
            xscale="log",
            yscale="log",
            title=f"{name} ({r['plant']})",
            xlabel="time per step allowed [ms]",
            ylabel="closed-loop cost / unlimited NMPC",
        )
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def clock_section(results: dict) -> list[str]:
    """The cross-check of the clock: each run on the CPU clock beside its wall-clock run, budget by budget."""
    pairs = [(k[: -len("_cpu")], k) for k in results if k.endswith("_cpu") and k[: -len("_cpu")] in results]
    if not pairs:
        return []
    md = [
        "### The clock: wall time against CPU time\n",
        "The same frontier with the deadlines on the thread's CPU time (`--clock cpu`: what the machine's other jobs "
        "take from this process does not count) beside the wall-clock run above: closed-loop cost / unlimited NMPC "
        "and deadline misses per budget. Where the two agree, the load does not drive the result.\n",
        "| task | optimiser | budget [ms] | cost / NMPC, wall | cost / NMPC, CPU | misses, wall | misses, CPU |",
        "|---|---|---|---|---|---|---|",
    ]
    for wall, cpu in pairs:
        w, c = results[wall], results[cpu]
        for opt in w["optimisers"]:
            for b in BUDGETS_MS:
                key = f"{opt}@{1e-3 * b:.6g}"
                if key in w["summary"] and key in c["summary"]:
                    md.append(
                        f"| {wall} | {opt} | {b:g} | {w['cost_ratio'][key]:.3g} | {c['cost_ratio'][key]:.3g} | "
                        f"{w['summary'][key]['deadline_misses']} | {c['summary'][key]['deadline_misses']} |"
                    )
        hw, hc = w["headlines"]["matching_budget_s"], c["headlines"]["matching_budget_s"]
        md.append(
            f"| {wall} | cheapest matching budget | | {'none' if hw is None else f'{1e3 * hw:g} ms'} | "
            f"{'none' if hc is None else f'{1e3 * hc:g} ms'} | | |"
        )
    return md + [""]


def section(results: dict) -> str:
    md = [
        "## Real time: online optimisers under a deadline (issue 20)\n",
        "Closed-loop cost against the time per step a controller may use. Each optimiser runs under a wall-time "
        "budget per step (a step without a converged solution is a deadline miss and applies the best plan found, "
        "or the shifted previous plan when the solve came back late: a fallback), interleaved with the network and "
        "unlimited NMPC in one process on bench_joint.py's motions and seeds (each task's below). Every run under a deadline starts from the converged plan at its "
        "initial state (computed before the clock starts, as a real-time loop is initialised). Cost = the task's "
        "closed-loop cost summed over the runs, over unlimited NMPC's. The machine's 2 cores are shared with other jobs: the wall-clock budgets see that "
        "load (the CPU-clock cross-check below, where run, shows how much). The iCub joint task's network is its "
        "shipped residual controller (benchmarks/results/joint_icub_joint.npz, the damped-least-squares law plus a "
        "network), its C call timed with the law; the Panda joint task's (benchmarks/results/joint_panda_joint.npz) is "
        "the same kind, its network trained with the closed-loop objective (configs/panda_joint.toml).\n",
        "![cost against time per step](results/realtime.png)\n",
    ]
    for name, r in results.items():
        if r["clock"] == "wall":
            md += task_section(name, r)
    return "\n".join(md + clock_section(results))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="bench_joint.py's quick motions, seeds and duration")
    ap.add_argument("--tasks", default=",".join(TASKS), help="comma-separated config names (default: %(default)s)")
    ap.add_argument("--plants", default="kinematic", help="comma-separated plants (default: %(default)s)")
    ap.add_argument("--clock", default="wall", choices=("wall", "cpu"), help="the deadline's clock")
    ap.add_argument("--motions", help="comma-separated motions instead of the options' (a reduced run: stated)")
    ap.add_argument("--seeds", help="comma-separated integer seeds instead of the options' (a reduced run: stated)")
    ap.add_argument(
        "--from-json", action="store_true", help="rebuild the section and figure from realtime.json (no new run)"
    )
    ap.add_argument(
        "--network-only",
        action="store_true",
        help="measure only the network's points again (its loops, NumPy step and C call: minutes, not the hour of "
        "the optimisers) into the stored runs of --tasks x --plants, on their motions and seeds; the optimisers' "
        "points stay (they do not depend on the network), and the section says so",
    )
    args = ap.parse_args()
    if args.from_json:
        data = json.loads((RESULTS / "realtime.json").read_text())
        plot({k: v for k, v in data["tasks"].items() if v["clock"] == "wall"}, RESULTS / "realtime.png")
        write_result("realtime", {k: data[k] for k in ("budgets_ms", "tasks")}, section(data["tasks"]))
        return
    options = JOINT_QUICK if args.quick else JOINT_FULL
    if args.motions:
        options = replace(options, motions=tuple(args.motions.split(",")))
    if args.seeds:
        try:
            options = replace(options, seeds=tuple(int(v) for v in args.seeds.split(",")))
        except ValueError:
            ap.error(f"--seeds: comma-separated integers expected, got {args.seeds!r}")
    results = {}
    # Tasks and plants may run in separate processes: the others' results already written are kept.
    path = RESULTS / "realtime.json"
    written = json.loads(path.read_text()).get("tasks", {}) if path.is_file() else {}
    for task in args.tasks.split(","):
        for plant in args.plants.split(","):
            key = (task if plant == "kinematic" else f"{task}_{plant}") + ("_cpu" if args.clock == "cpu" else "")
            if not args.network_only:
                results[key] = bench_one(task, options, plant, args.clock, args.quick)
            elif key in written:
                results[key] = rerun_network(task, written[key], plant)
            else:
                ap.error(f"--network-only: no stored run {key!r} in {path} to put the network's points into")
    results = {**{k: v for k, v in written.items() if k not in results}, **results}
    plot({k: v for k, v in results.items() if v["clock"] == "wall"}, RESULTS / "realtime.png")
    write_result("realtime", {"budgets_ms": list(BUDGETS_MS), "tasks": results}, section(results))


if __name__ == "__main__":
    main()
