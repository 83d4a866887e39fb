"""The joint-space training ablation's measurements (``bench_joint_train.py --ablation``): per-state excess over
the exact optimum, closed-loop cost against cached joint-space NMPC and the pseudo-inverse law, circles in the
three coordinate planes. NMPC's runs do not depend on the networks: they are computed once per task and
options and cached in ``benchmarks/results/joint_ablation_nmpc_<task>.json``."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np

from rhnc.bench import held_out_states
from rhnc.bench_joint import PinvLaw, _target, loop_metrics, run_joint
from rhnc.joint import build_joint_problem

RESULTS = Path(__file__).resolve().parent / "results"
MOTIONS = ("lissajous", "random_accel", "jumps")
SEEDS = (0, 1)
DURATION = 6.0
PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


def circle_plane(arm, duration: float, dt: float, plane: str, radius: float = 0.03, hz: float = 0.25) -> np.ndarray:
    t = dt * np.arange(int(round(duration / dt)) + 1)
    p = np.tile(np.asarray(arm.workspace_center, float), (len(t), 1))
    a, b = PLANES[plane]
    p[:, a] += radius * np.cos(2 * np.pi * hz * t)
    p[:, b] += radius * np.sin(2 * np.pi * hz * t)
    return p


def runs_of(ctrl, cfg, problem, plant="kinematic", motions=MOTIONS, seeds=SEEDS, duration=DURATION) -> dict:
    out = {}
    for motion in motions:
        for seed in seeds:
            _, target = _target(cfg, problem.arm, motion, duration, seed)
            if hasattr(ctrl, "reset"):
                ctrl.reset()
            m = loop_metrics(run_joint(ctrl, cfg, problem.arm, target, plant=plant, seed=seed), problem)
            out[f"{motion}/{seed}"] = {
                k: m[k] for k in ("cost", "rms_error_after_1s_m", "guard_activations", "joint_limit_violations")
            }
    for plane in PLANES if problem.nc == 3 else ("xy",):
        if hasattr(ctrl, "reset"):
            ctrl.reset()
        target = circle_plane(problem.arm, duration, problem.dt, plane)
        m = loop_metrics(run_joint(ctrl, cfg, problem.arm, target, plant=plant, seed=0), problem)
        out[f"circle_{plane}"] = {
            k: m[k] for k in ("cost", "rms_error_after_1s_m", "guard_activations", "joint_limit_violations")
        }
    return out


def nmpc_runs(cfg, plant="kinematic", solver="sqp-hpipm", tol=1e-6, log=print) -> dict:
    """NMPC's and the pseudo-inverse law's runs, cached."""
    from rhnc.baselines.nmpc_joint import JointNMPC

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


def excess(ctrl, problem, samples: int, seed: int, optimum=None) -> dict:
    """Per-state excess ``J_nn / J_opt - 1`` on held-out states; ``optimum(x0, starts) -> J_opt`` (default
    IPOPT's multi-start :func:`joint_optimum`)."""
    from rhnc.rollout import rollout

    x0 = held_out_states(problem, samples, seed)
    xs, us = rollout(problem.step, ctrl.policy, x0, problem.horizon)
    j_nn = problem.rollout_cost(xs, us)
    if optimum is None:
        from rhnc.baselines.nmpc_joint import joint_optimum

        j_opt = joint_optimum(problem, x0, {"reference": problem.reference_rollout(x0)[1], "network": us}).cost
    else:
        j_opt = np.minimum(optimum(x0, us), j_nn)
    r = j_nn / np.maximum(j_opt, 1e-12) - 1.0
    near = j_opt <= np.quantile(j_opt, 0.1)
    return {
        "median": float(np.median(r)),
        "mean_ratio": float(np.mean(j_nn) / np.mean(j_opt) - 1.0),
        "decile_near": float(np.median(r[near])),
        "mean_cost": float(np.mean(j_nn)),
        "mean_opt": float(np.mean(j_opt)),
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
