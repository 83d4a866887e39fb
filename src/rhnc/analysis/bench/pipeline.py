"""The benchmark pipeline: one task's trained networks against online NMPC, in either task space.

For one task and its trained controller (:func:`bench_task`):

1. **Solver survey** (:mod:`~rhnc.analysis.bench.survey`): every NMPC configuration replays, warm-started,
   the states of one closed-loop run; the fastest correct one is the NMPC baseline ("nmpc"), the fastest
   correct IPOPT one is kept beside it ("nmpc_ipopt").
2. **Suboptimality** (:mod:`~rhnc.analysis.bench.suboptimality`) on held-out initial states (the training
   law, a key training never uses), and on the survey's closed-loop states.
3. **Closed loops** (:mod:`~rhnc.analysis.bench.loops`): the neural law, NMPC, IPOPT NMPC and a simple law
   on the same targets and seeds, interleaved in one process so that their step times compare. The simple
   law has its own key: ``pd`` is the clipped PD law of a Cartesian task, ``pinv`` the damped
   pseudo-inverse law of a joint-space task (with ``rti``, the fastest real-time iteration, and
   ``cartesian``, a Cartesian controller of the same arm through resolved rate, when given).
4. Joint space only: the circle and the hard cases (:mod:`~rhnc.analysis.bench.cases`) and the step time of
   the generated C (:mod:`~rhnc.analysis.bench.ctiming`).

The result is a :class:`~rhnc.analysis.bench.result.BenchResult`.
"""

from __future__ import annotations

import time
from dataclasses import asdict

import numpy as np

from rhnc.analysis.bench.cases import run_cases
from rhnc.analysis.bench.ctiming import c_step_time_us
from rhnc.analysis.bench.loops import PinvLaw, compare_closed_loop, compare_joint_closed_loop
from rhnc.analysis.bench.metrics import quantiles
from rhnc.analysis.bench.options import FULL, JOINT_FULL, BenchOptions, JointBenchOptions
from rhnc.analysis.bench.result import BenchResult
from rhnc.analysis.bench.suboptimality import (
    SURVEY_FLOOR,
    Log,
    held_out_states,
    joint_suboptimality,
    suboptimality,
)
from rhnc.analysis.bench.survey import is_real_time_iteration, model_loop_states, survey_joint_solvers, survey_solvers
from rhnc.baselines.nmpc.cartesian import NMPC, optimum
from rhnc.baselines.nmpc.joint import JointNMPC
from rhnc.baselines.pd import pd_from_problem
from rhnc.config import TaskConfig
from rhnc.errors import InputError
from rhnc.factory import arm_for
from rhnc.online.targets import target_trajectory
from rhnc.problems.cartesian import build_problem
from rhnc.problems.joint import build_joint_problem
from rhnc.problems.rollout import finite_horizon_cost, rollout

__all__ = ["bench_task"]


def bench_task(
    cfg: TaskConfig,
    controller,
    options: BenchOptions | None = None,
    *,
    arm=None,
    cartesian: tuple | None = None,
    log: Log = print,
) -> BenchResult:
    """The whole comparison for one task and its trained ``controller`` (a :class:`rhnc.policy.runtime.Controller`).

    Parameters
    ----------
    cfg, controller
        The task (its ``task.space`` picks the pipeline) and its trained controller (NumPy runtime).
    options
        What the run covers; default :data:`~rhnc.analysis.bench.options.FULL` (Cartesian) or
        :data:`~rhnc.analysis.bench.options.JOINT_FULL` (a :class:`JointBenchOptions`, joint space).
    arm
        Cartesian tasks: the arm (default the task's).
    cartesian
        Joint-space tasks: an optional ``(controller, cfg)`` of a Cartesian task on the same arm, run in the
        closed loops and the cases as ``"cartesian"``.
    log
        Receives one line per stage (``print`` by default).
    """
    if cfg.task.space == "joint":
        options = JOINT_FULL if options is None else options
        if not isinstance(options, JointBenchOptions):
            raise InputError(f"{cfg.task.name}: a joint-space task is benchmarked with JointBenchOptions")
        return _bench_joint(cfg, controller, options, cartesian=cartesian, log=log)
    return _bench_cartesian(cfg, controller, FULL if options is None else options, arm=arm, log=log)


def _head(cfg: TaskConfig, fastest: dict, ipopt: dict, options: BenchOptions, sub: dict) -> dict:
    """The fields every result starts with: task, NMPC configurations, options, suboptimality figures."""
    return {
        "task": cfg.task.name,
        "space": cfg.task.space,
        "nmpc_solver": fastest["solver"],
        "nmpc_tol": fastest["tol"],
        "nmpc_ipopt": ipopt,
        "options": asdict(options),
        "suboptimality_median": sub["median"],
        "suboptimality_p95": sub["p95"],
        "suboptimality_worst": sub["worst"],
        "suboptimality_mean_ratio": sub["mean_ratio"],
    }


def _ratios(runs: dict, summary: dict, step_median: dict, simple: str) -> dict:
    """Accumulated cost neural (and the ``simple`` law) over NMPC; NMPC (and IPOPT NMPC) over neural step times."""
    per_run = np.array([a["cost"] / b["cost"] for a, b in zip(runs["neural"], runs["nmpc"])])
    nmpc_cost, neural_time = summary["nmpc"]["cost_total"], step_median["neural"]
    return {
        "closed_loop_cost_ratio": summary["neural"]["cost_total"] / nmpc_cost,
        "closed_loop_cost_ratio_runs": {
            "median": float(np.median(per_run)),
            "min": float(per_run.min()),
            "max": float(per_run.max()),
        },
        f"closed_loop_cost_ratio_{simple}": summary[simple]["cost_total"] / nmpc_cost,
        "step_time_ratio": step_median["nmpc"] / neural_time,
        "step_time_ratio_ipopt": step_median["nmpc_ipopt"] / neural_time if "nmpc_ipopt" in step_median else None,
    }


def _loop_states_summary(on_loop: np.ndarray, **extra) -> dict:
    return {"states": int(len(on_loop)), **extra, **quantiles(on_loop, top="worst"), "per_sample": on_loop.tolist()}


def _bench_cartesian(cfg: TaskConfig, controller, options: BenchOptions, *, arm, log: Log) -> BenchResult:
    problem = build_problem(cfg)
    arm = arm if arm is not None else arm_for(cfg)
    log(f"{cfg.task.name}: NMPC solver survey ({options.survey_duration:g} s of 'jumps', warm-started)")
    survey = survey_solvers(
        problem,
        cfg,
        arm,
        options.solvers,
        duration=options.survey_duration,
        tols=options.tols,
        correct_rtol=options.correct_rtol,
        log=log,
    )
    fastest, ipopt = survey["fastest"], survey["fastest_ipopt"]
    log(f"  fastest correct: {fastest['solver']} (tol {fastest['tol']:g}); IPOPT: tol {ipopt['tol']:g}")
    states = survey.pop("states")
    on_loop = finite_horizon_cost(problem, controller.policy, states) / optimum(problem, states).cost - 1.0
    tic = time.perf_counter()
    sub = suboptimality(controller, problem, held_out_states(problem, options.samples, cfg.train.seed))
    log(
        f"suboptimality on {options.samples} held-out x0: median {100 * sub['median']:.3f}%  "
        f"p95 {100 * sub['p95']:.3f}%  worst {100 * sub['worst']:.3f}%  E-ratio {100 * sub['mean_ratio']:.3f}%  "
        f"({time.perf_counter() - tic:.1f} s); on the {len(states)} closed-loop states of the survey: median "
        f"{100 * np.median(on_loop):.3f}%  p95 {100 * np.percentile(on_loop, 95):.3f}%"
    )
    sub["closed_loop_states"] = _loop_states_summary(on_loop)
    controllers = {"neural": controller, "nmpc": NMPC(problem, fastest["solver"], tol=fastest["tol"])}
    if fastest != ipopt:
        controllers["nmpc_ipopt"] = NMPC(problem, ipopt["solver"], tol=ipopt["tol"])
    controllers["pd"] = pd_from_problem(problem)
    log(
        f"closed loops: {len(options.motions)} motions x {len(options.seeds)} seeds x {options.duration:g} s "
        f"({', '.join(controllers)}); accumulated cost:"
    )
    cl = compare_closed_loop(
        controllers, problem, cfg, arm, motions=options.motions, seeds=options.seeds, duration=options.duration, log=log
    )
    s = cl["summary"]
    ratios = _ratios(cl["runs"], s, {n: v["step_time_us_median"] for n, v in s.items()}, "pd")
    result = BenchResult(
        **_head(cfg, fastest, ipopt, options, sub),
        **ratios,
        closed_loop={"summary": s, "runs": cl["runs"]},
        suboptimality=sub,
        survey=survey,
        step_times_us=cl["step_times_us"],
    )
    runs = result.closed_loop_cost_ratio_runs
    log(
        f"closed-loop cost neural/NMPC {result.closed_loop_cost_ratio:.4f} (per run {runs['min']:.3f}.."
        f"{runs['max']:.3f}), PD/NMPC {result.closed_loop_cost_ratio_pd:.4f}; step time NMPC "
        f"({fastest['solver']})/neural {result.step_time_ratio:.0f}x"
    )
    return result


def _joint_survey(problem, controller, cfg: TaskConfig, options: JointBenchOptions, log: Log):
    """The survey on the states of a 'jumps' run on the model; the states and the networks' rollout from them."""
    log(f"{cfg.task.name}: NMPC solver survey ({options.survey_duration:g} s of 'jumps' on the model, warm-started)")
    _, target = target_trajectory(cfg, problem.arm, kind="jumps", duration=options.survey_duration, seed=0)
    states = model_loop_states(problem, JointNMPC(problem, "ipopt-ms", tol=1e-10), target)
    xs_nn, us_nn = rollout(problem.step, controller.policy, states, problem.horizon)
    survey = survey_joint_solvers(
        problem,
        states,
        options.solvers,
        tols=options.tols,
        correct_rtol=options.correct_rtol,
        budget_s=options.survey_budget_s,
        starts={"network": us_nn},
        log=log,
    )
    # closed-loop states sit on the target, J_opt near 0: relative above a cost of 1, absolute below (as the survey)
    best = np.array(survey["optimum_cost"])
    on_loop = (problem.rollout_cost(xs=xs_nn, us=us_nn) - best) / np.maximum(best, SURVEY_FLOOR)
    return survey, states, on_loop


def _joint_controllers(problem, controller, options: JointBenchOptions, survey: dict, fastest: dict, ipopt: dict):
    """neural, NMPC, IPOPT NMPC (when another configuration), the fastest real-time iteration, the pinv law."""
    controllers = {"neural": controller, "nmpc": JointNMPC(problem, fastest["solver"], tol=fastest["tol"])}
    if ipopt != fastest:
        controllers["nmpc_ipopt"] = JointNMPC(problem, ipopt["solver"], tol=ipopt["tol"])
    rti = [s for s in options.solvers if is_real_time_iteration(s)]
    if rti:
        fast_rti = min(rti, key=lambda s: survey["configs"][f"{s} tol={min(options.tols):g}"]["step_time_us_median"])
        controllers["rti"] = JointNMPC(problem, fast_rti, tol=min(options.tols))
    controllers["pinv"] = PinvLaw(problem)
    return controllers


def _bench_joint(cfg: TaskConfig, controller, options: JointBenchOptions, *, cartesian, log: Log) -> BenchResult:
    problem = build_joint_problem(cfg)
    survey, states, on_loop = _joint_survey(problem, controller, cfg, options, log)
    fastest = survey["fastest"] or {"solver": "ipopt-ms", "tol": min(options.tols)}
    ipopt = survey["fastest_ipopt"] or {"solver": "ipopt-ms", "tol": min(options.tols)}
    log(
        f"  fastest correct: {fastest['solver']} (tol {fastest['tol']:g}); IPOPT: {ipopt['solver']} "
        f"(tol {ipopt['tol']:g})"
    )
    log(f"suboptimality on {options.samples} held-out states")
    sub = joint_suboptimality(controller, problem, held_out_states(problem, options.samples, cfg.train.seed), log=log)
    sub["closed_loop_states"] = _loop_states_summary(on_loop, floor=SURVEY_FLOOR)
    log(
        f"  median {100 * sub['median']:.3f}%  p95 {100 * sub['p95']:.2f}%  worst {100 * sub['worst']:.1f}%  "
        f"E-ratio {100 * sub['mean_ratio']:.3f}%"
    )
    controllers = _joint_controllers(problem, controller, options, survey, fastest, ipopt)
    log(
        f"closed loops: {len(options.plants)} plants x {len(options.motions)} motions x {len(options.seeds)} seeds x "
        f"{options.duration:g} s ({', '.join(list(controllers) + (['cartesian'] if cartesian else []))})"
    )
    cl = compare_joint_closed_loop(
        controllers,
        problem,
        cfg,
        motions=options.motions,
        seeds=options.seeds,
        duration=options.duration,
        plants=options.plants,
        cartesian=cartesian,
        log=log,
    )
    everyone = {**controllers, **({"cartesian": cartesian[0]} if cartesian else {})}
    cfgs = {"joint": cfg, "cartesian": cartesian[1] if cartesian else None}
    cases = run_cases(everyone, problem, cfgs, options.duration, log=log)
    log("generated C: timing harness")
    c_time = c_step_time_us(controller, states)
    first, st = options.plants[0], cl["step_time_us"]
    result = BenchResult(
        **_head(cfg, fastest, ipopt, options, sub),
        **_ratios(cl["runs"][first], cl["summary"][first], {n: v["median"] for n, v in st.items()}, "pinv"),
        closed_loop_cost_ratio_by_plant={
            p: {n: v["cost_total"] / cl["summary"][p]["nmpc"]["cost_total"] for n, v in cl["summary"][p].items()}
            for p in options.plants
        },
        step_time_ratio_c=st["nmpc"]["median"] / c_time["median"] if c_time else None,
        c_step_time_us=c_time,
        closed_loop={"summary": cl["summary"], "runs": cl["runs"], "step_time_us": st},
        cases=cases,
        suboptimality=sub,
        survey=survey,
        step_times_us=cl["step_times_us"],
    )
    log(
        f"closed-loop cost neural/NMPC {result.closed_loop_cost_ratio:.4f} ({first}); step time NMPC "
        f"({fastest['solver']})/neural {result.step_time_ratio:.0f}x, NMPC/C "
        f"{result.step_time_ratio_c or float('nan'):.0f}x"
    )
    return result
