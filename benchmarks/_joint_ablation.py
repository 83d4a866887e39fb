"""The joint-space training ablation's measurements (``bench_joint_train.py --ablation``): per-state excess over
the exact optimum, closed-loop cost against cached joint-space NMPC and the pseudo-inverse law, circles in the
three coordinate planes, the generated C call of the variant's structure. NMPC's runs do not depend on the networks: they are computed once per task and
options and cached in ``benchmarks/results/joint_ablation_nmpc_<task>.json``."""

from __future__ import annotations

import json
import time
from pathlib import Path

import jax
import numpy as np

from rhnc.analysis.bench.ctiming import c_step_time_us
from rhnc.analysis.bench.loops import PinvLaw, run_joint
from rhnc.analysis.bench.metrics import loop_metrics
from rhnc.analysis.bench.suboptimality import applied_command_excess, held_out_states
from rhnc.baselines.nmpc.joint import JointNMPC, joint_optimum
from rhnc.online.targets import circle_target, target_trajectory
from rhnc.policy.files import expected_shapes
from rhnc.policy.network import init_params
from rhnc.policy.record import Trained
from rhnc.policy.runtime import Controller
from rhnc.problems.joint import build_joint_problem
from rhnc.problems.rollout import rollout

RESULTS = Path(__file__).resolve().parent / "results"
MOTIONS = ("lissajous", "random_accel", "jumps")
SEEDS = (0, 1)
DURATION = 6.0
PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


def _kept(ctrl, cfg, problem, target, plant: str, seed: int) -> dict:
    """The figures of one run the ablation keeps."""
    if hasattr(ctrl, "reset"):
        ctrl.reset()
    m = loop_metrics(*run_joint(ctrl, cfg, problem.arm, target, plant=plant, seed=seed), problem)
    return {k: m[k] for k in ("cost", "rms_error_after_1s_m", "guard_activations", "joint_limit_violations")}


def runs_of(ctrl, cfg, problem, plant="kinematic", motions=MOTIONS, seeds=SEEDS, duration=DURATION) -> dict:
    """Runs of ``ctrl`` on ``motions`` x ``seeds`` and on the 3 cm, 0.25 Hz circle in each coordinate plane."""
    out = {}
    for motion in motions:
        for seed in seeds:
            _, target = target_trajectory(cfg, problem.arm, kind=motion, duration=duration, seed=seed)
            out[f"{motion}/{seed}"] = _kept(ctrl, cfg, problem, target, plant, seed)
    for plane in PLANES if problem.nc == 3 else ("xy",):
        target = circle_target(problem.arm, duration, problem.dt, axes=PLANES[plane])
        out[f"circle_{plane}"] = _kept(ctrl, cfg, problem, target, plant, 0)
    return out


def nmpc_runs(cfg, plant="kinematic", solver="sqp-hpipm", tol=1e-6, log=print) -> dict:
    """NMPC's and the pseudo-inverse law's runs, cached."""
    path = RESULTS / f"joint_ablation_nmpc_{cfg.task.name}_{plant}.json"
    if path.exists():
        return json.loads(path.read_text())
    problem = build_joint_problem(cfg)
    tic = time.perf_counter()
    data = {
        "nmpc": runs_of(JointNMPC(problem, solver, tol=tol), cfg, problem, plant),
        "pd": runs_of(PinvLaw(problem), cfg, problem, plant),
        "solver": solver,
        "tol": tol,
    }
    log(f"NMPC and pseudo-inverse runs of {cfg.task.name} ({plant}): {time.perf_counter() - tic:.0f} s")
    path.parent.mkdir(exist_ok=True)
    path.write_text(json.dumps(data, indent=1))
    return data


def excess(ctrl, problem, samples: int, seed: int) -> dict:
    """Per-state excess ``J_nn / J_opt - 1`` on held-out states against IPOPT's multi-start
    :func:`joint_optimum`, and that of the first command alone (``applied_*``: the networks' first command, then
    the optimal remaining stages; :func:`applied_command_excess`)."""
    x0 = held_out_states(problem, samples, seed)
    xs, us = rollout(problem.step, ctrl.policy, x0, problem.horizon)
    j_nn = problem.rollout_cost(xs, us)
    j_opt = joint_optimum(problem, x0, {"reference": problem.reference_rollout(x0)[1], "network": us}).cost
    r = j_nn / np.maximum(j_opt, 1e-12) - 1.0
    near = j_opt <= np.quantile(j_opt, 0.1)
    applied = applied_command_excess(problem, xs, us, j_opt)
    return {
        "median": float(np.median(r)),
        "mean_ratio": float(np.mean(j_nn) / np.mean(j_opt) - 1.0),
        "decile_near": float(np.median(r[near])),
        "mean_cost": float(np.mean(j_nn)),
        "mean_opt": float(np.mean(j_opt)),
        **{f"applied_{k}": applied[k] for k in ("median", "mean_ratio", "decile_near", "later_stages_share")},
    }


def summarise(mine: dict, base: dict) -> dict:
    keys = [k for k in mine if not k.startswith("circle")]
    nn = sum(mine[k]["cost"] for k in keys)
    nm = sum(base["nmpc"][k]["cost"] for k in keys)
    pd = sum(base["pd"][k]["cost"] for k in keys)
    per_run = [mine[k]["cost"] / base["nmpc"][k]["cost"] for k in keys]
    return {
        "cost_vs_nmpc": nn / nm,
        "cost_vs_pd": nn / pd,
        "pd_vs_nmpc": pd / nm,
        "per_run_max": float(max(per_run)),
        "runs_beating_pd": int(sum(mine[k]["cost"] < base["pd"][k]["cost"] for k in keys)),
        "runs": len(keys),
        "rms_after_1s_mm": 1e3 * float(np.mean([mine[k]["rms_error_after_1s_m"] for k in keys])),
        "circle_mm": {k[7:]: 1e3 * v["rms_error_after_1s_m"] for k, v in mine.items() if k.startswith("circle")},
        "guard": int(sum(mine[k]["guard_activations"] or 0 for k in mine)),
        "guard_nmpc": int(sum(base["nmpc"][k]["guard_activations"] or 0 for k in mine)),
        "violations": int(sum(mine[k]["joint_limit_violations"] for k in mine)),
    }


def _untrained(cfg) -> Controller:
    """A controller of ``cfg``'s structure with untrained networks (the C's time does not depend on the weights)."""
    T, n_in = expected_shapes(cfg)["scale"]
    problem = build_joint_problem(cfg)
    params = init_params(jax.random.PRNGKey(0), T, n_in, problem.m, cfg.policy.hidden)
    return Controller.from_trained(
        Trained(
            config=cfg,
            params={k: np.asarray(v) for k, v in params.items()},
            scale=np.ones((T, n_in)),
            u_max=np.asarray(problem.u_max),
        )
    )


def c_calls_us(cfgs: dict, rounds: int = 10) -> dict:
    """Per-call time [us] of the generated C (double) of each config's stage-0 network (a residual's with its law)
    on 256 held-out states: the least median of :func:`rhnc.analysis.bench.ctiming.c_step_time_us` over
    ``rounds`` rounds that time every config in turn (the shared host's speed moves one median by up to 2x for
    seconds at a time; taking turns gives every structure the same chances); ``None`` without a C compiler.

    The networks are untrained ones of each structure: the generated C is branch free (its tanh too), so its time
    depends on the structure (layers, inputs, the law), not on the weights' values."""
    ctrls = {
        k: (_untrained(cfg), held_out_states(build_joint_problem(cfg), 256, cfg.train.seed)) for k, cfg in cfgs.items()
    }
    best: dict = dict.fromkeys(cfgs)
    for _ in range(rounds):
        for k, (ctrl, states) in ctrls.items():
            timed = c_step_time_us(ctrl, states, runs=2)
            if timed is not None:
                best[k] = timed["median"] if best[k] is None else min(best[k], timed["median"])
    return best
