"""Solver surveys: every NMPC configuration (solver x tolerance) timed on the same warm-started states.

Each configuration replays, in order and warm-starting itself, the states of one closed-loop 'jumps' run
(the bound becomes active); each solve is timed and its cost compared with the exact optimum there. The
fastest configuration whose costs all lie within ``correct_rtol`` of the optimum, with no failed solve, is
the NMPC baseline ("nmpc"); the fastest IPOPT one is kept beside it ("nmpc_ipopt").

- Cartesian (:func:`survey_solvers`): the states are those of a run under IPOPT NMPC in the Cartesian loop;
  one configuration after the other; the excess is relative to the optimum.
- Joint space (:func:`survey_joint_solvers`): the states are those of a run on the problem's own model
  (:func:`model_loop_states`), replayed by every configuration interleaved state by state (a change of load
  on a shared machine touches all alike); the excess is relative to ``max(J_opt, 1)`` (absolute below a
  cost of 1, where a state at rest on the target has ``J_opt = 0`` exactly); a configuration that exceeds
  its time budget is stopped and reported with the states it solved (not correct; its first states are
  the hardest, from rest); real-time iterations (``rti-*``) are not meant to converge.
"""

from __future__ import annotations

import time

import numpy as np

from rhnc.analysis.bench.metrics import quantiles
from rhnc.analysis.bench.suboptimality import SURVEY_FLOOR, Log
from rhnc.baselines.nmpc.cartesian import NMPC, optimum
from rhnc.baselines.nmpc.joint import SOLVERS as JOINT_SOLVERS
from rhnc.baselines.nmpc.joint import JointNMPC, joint_optimum
from rhnc.online.loop import simulate
from rhnc.online.targets import target_trajectory

__all__ = ["survey_solvers", "survey_joint_solvers", "model_loop_states", "is_real_time_iteration"]


class _Recorder:
    """Wraps a controller and keeps the states it was asked about."""

    def __init__(self, inner):
        self.inner, self.states = inner, []

    def control(self, x, stage: int = 0):
        self.states.append(np.array(x, dtype=float))
        return self.inner.control(x)


def _fastest(configs: dict, keys) -> dict | None:
    """``{"solver", "tol"}`` of the fastest correct configuration among ``keys`` (median step time), or ``None``."""
    keys = [k for k in keys if configs[k]["correct"]]
    k = min(keys, key=lambda k: configs[k]["step_time_us_median"]) if keys else None
    return {"solver": configs[k]["solver"], "tol": configs[k]["tol"]} if k else None


def _ipopt_keys(configs: dict) -> list[str]:
    return [k for k in configs if configs[k]["solver"].startswith("ipopt")]


def _timed(ctrl, states: np.ndarray) -> tuple[list[float], list[float]]:
    """Step times [s] and solution costs of ``ctrl`` on ``states`` in order."""
    times, costs = [], []
    for x in states:
        tic = time.perf_counter()
        ctrl.control(x)
        times.append(time.perf_counter() - tic)
        costs.append(ctrl.last_solution().cost)
    return times, costs


def survey_solvers(problem, cfg, arm, solvers, *, duration: float, tols, correct_rtol: float, log: Log = print) -> dict:
    """Time every Cartesian NMPC configuration on the same warm-started states; pick the fastest correct.

    Returns
    -------
    dict
        ``configs`` (per configuration: step-time quantiles in us, largest relative cost excess,
        failures, ``correct``), ``fastest`` and ``fastest_ipopt`` (each ``{"solver", "tol"}``; IPOPT at the
        tightest tolerance when none is correct), and the ``states``.
    """
    rec = _Recorder(NMPC(problem, "ipopt", tol=min(tols)))
    _, target = target_trajectory(cfg, arm, kind="jumps", duration=duration, seed=0)
    simulate(rec, arm, cfg, target)
    states = np.stack(rec.states)
    best = optimum(problem, states).cost
    out = {}
    for name in solvers:
        for tol in tols:
            ctrl = NMPC(problem, name, tol=tol)
            times, costs = _timed(ctrl, states)
            excess = np.array(costs) / best - 1.0
            key = f"{name} tol={tol:g}"
            out[key] = {
                "solver": name,
                "tol": tol,
                **quantiles(1e6 * np.array(times), "step_time_us_"),
                "max_cost_excess": float(excess.max()),
                "failures": ctrl.failures,
                "correct": bool(ctrl.failures == 0 and excess.max() <= correct_rtol),
            }
            log(
                f"  {key:22s} {out[key]['step_time_us_median']:9.1f} us/step (median)  "
                f"cost excess <= {excess.max():.1e}  failures {ctrl.failures}"
            )
    fallback = {"solver": "ipopt", "tol": min(tols)}
    return {
        "configs": out,
        "fastest": _fastest(out, list(out)) or fallback,
        "fastest_ipopt": _fastest(out, _ipopt_keys(out)) or fallback,
        "states": states,
    }


def _solver_kind(solver: str) -> str:
    return solver[:-4] if solver.endswith("+jit") else solver


def is_real_time_iteration(solver: str) -> bool:
    """Whether a joint configuration stops after one iteration per step (``rti-*``)."""
    return JOINT_SOLVERS[_solver_kind(solver)].max_iter is not None


def _interleaved(ctrls: dict, states: np.ndarray, budget_s: float) -> tuple[dict, dict]:
    """Each state solved by every configuration in turn (each warm-starting itself), until its budget is spent."""
    times: dict = {k: [] for k in ctrls}
    costs: dict = {k: [] for k in ctrls}
    for x in states:
        for k, ctrl in ctrls.items():
            if sum(times[k]) > budget_s:
                continue
            tic = time.perf_counter()
            ctrl.control(x)
            times[k].append(time.perf_counter() - tic)
            costs[k].append(ctrl.last_solution().cost)
    return times, costs


def survey_joint_solvers(
    problem,
    states: np.ndarray,
    solvers,
    *,
    tols,
    correct_rtol: float,
    budget_s: float,
    starts: dict[str, np.ndarray] | None = None,
    log: Log = print,
) -> dict:
    """Time every joint configuration (solver x tolerance) on the same warm-started ``states`` ``(S, n)``.

    Compiled (``+jit``) configurations are surveyed at the tightest tolerance only (their compilation takes
    about a minute each for the 7-DOF arm; the tolerance does not change the compiled code).
    ``starts`` (name -> ``(S, T, nq)``) are extra starts of the exact optimum at the states.

    Returns
    -------
    dict
        ``configs`` (per configuration: step-time quantiles [us], build time, largest relative cost
        excess, failures, states solved, ``correct``), ``fastest`` and ``fastest_ipopt``
        (``{"solver", "tol"}`` or ``None``), ``optimum_cost`` ``(S,)``.
    """
    best = joint_optimum(problem, states, starts).cost
    ctrls, build = {}, {}
    for name in solvers:
        for tol in tols if not name.endswith("+jit") else (min(tols),):  # compiled: a minute each, once
            tic = time.perf_counter()
            ctrls[(name, tol)] = JointNMPC(problem, name, tol=tol)
            build[(name, tol)] = time.perf_counter() - tic
    times, costs = _interleaved(ctrls, states, budget_s)
    out = {}
    for (name, tol), ctrl in ctrls.items():
        c = np.array(costs[(name, tol)])
        excess = (c - best[: len(c)]) / np.maximum(best[: len(c)], SURVEY_FLOOR)
        complete = len(c) == len(states)
        key = f"{name} tol={tol:g}"
        out[key] = {
            "solver": name,
            "tol": tol,
            **quantiles(1e6 * np.array(times[(name, tol)]), "step_time_us_"),
            "build_s": build[(name, tol)],
            "states": len(c),
            "complete": complete,
            "max_cost_excess": float(excess.max()),
            "median_cost_excess": float(np.median(excess)),
            "failures": ctrl.failures,
            "real_time_iteration": is_real_time_iteration(name),
            "correct": bool(complete and ctrl.failures == 0 and excess.max() <= correct_rtol),
        }
        log(
            f"  {key:24s} {1e-3 * out[key]['step_time_us_median']:9.2f} ms/step (median, {len(c)} states)"
            f"  cost excess <= {excess.max():.1e}  failures {ctrl.failures}  build {build[(name, tol)]:.0f} s"
        )
    return {
        "configs": out,
        "fastest": _fastest(out, list(out)),
        "fastest_ipopt": _fastest(out, _ipopt_keys(out)),
        "optimum_cost": best.tolist(),
    }


def model_loop_states(problem, controller, target: np.ndarray) -> np.ndarray:
    """States ``(K+1, n)`` met by ``controller`` tracking ``target`` ``(K+1, nc)`` on the problem's own model
    (the servo model as plant, the target's velocity by differences of its positions): the survey's states."""
    w = np.gradient(np.asarray(target, float), problem.dt, axis=0)
    q, qd = np.array(problem.arm.q_home, float), np.zeros(problem.nq)
    x = problem.state(q, qd, target[0] - problem.arm.position(q), w[0])
    states = []
    for k in range(len(target)):
        x = problem.state(*problem.split(x)[:2], target[k] - problem.arm.position(problem.split(x)[0]), w[k])
        states.append(x)
        x = problem.step(x, controller.control(x))
    return np.stack(states)
