"""The neural receding horizon against online NMPC: suboptimality, closed loops, controller time.

Used by ``rhnc bench`` and ``benchmarks/bench_nmpc.py``. For one task:

1. **Solver survey**: every NMPC configuration of
   :data:`rhnc.baselines.nmpc.cartesian.SOLVERS` replays, warm-started step after step,
   the states of one closed-loop run; each solve is timed and its cost compared
   with the exact optimum at that state. The fastest configuration whose costs
   all lie within ``correct_rtol`` of the optimum, with no failed solve, is the
   NMPC baseline ("nmpc"); IPOPT is kept beside it ("nmpc_ipopt").
2. **Suboptimality** of the networks on held-out initial states (not the
   training or validation ones): per sample ``J_nn(x0) / J_opt(x0) - 1`` with
   ``J_nn`` the finite-horizon cost of the ``T`` stage networks applied in turn
   (:func:`rhnc.problems.rollout.finite_horizon_cost`, NumPy runtime, float64) and ``J_opt`` the exact optimum
   (:func:`rhnc.baselines.nmpc.cartesian.optimum`); and ``E[J_nn] / E[J_opt] - 1``.
3. **Closed loops**: the neural RH law, NMPC, IPOPT NMPC and a clipped PD law
   (:class:`rhnc.baselines.pd.PDController`) on the same target motions and seeds, interleaved
   in one process so their step times are comparable. Accumulated cost of a
   run (:func:`closed_loop_cost`)::

       J_cl = sum_{k=0}^{K-1} c(u_k) + ||x_{k+1}||^2_Q

   on the *true* error states ``x_k = (p_target - p_ee, v_target - v_ee)``
   (target velocity by central differences of the true positions, end-effector
   velocity ``J(q) qdot``), with the task's ``c`` and the position and
   velocity entries of its stage weight ``Q``.
"""

from __future__ import annotations

import shutil
import time
from dataclasses import asdict, dataclass
from typing import Callable

import numpy as np

from rhnc.baselines.nmpc.cartesian import NMPC, SOLVERS, optimum
from rhnc.baselines.pd import pd_from_problem
from rhnc.config import TaskConfig
from rhnc.interfaces import Problem as ProblemInterface
from rhnc.online.loop import ClosedLoop, simulate
from rhnc.online.targets import MOTIONS, target_trajectory
from rhnc.problems.cartesian import Problem, build_problem
from rhnc.problems.rollout import finite_horizon_cost

__all__ = [
    "BenchOptions",
    "QUICK",
    "FULL",
    "held_out_states",
    "suboptimality",
    "closed_loop_cost",
    "survey_solvers",
    "compare_closed_loop",
    "BenchResult",
    "bench_task",
]

Log = Callable[[str], None]


@dataclass(frozen=True)
class BenchOptions:
    """What one benchmark run covers.

    Attributes
    ----------
    samples
        Held-out initial states for the suboptimality.
    motions, seeds, duration
        Closed-loop runs: every motion with every seed, ``duration`` seconds each.
    solvers
        NMPC configurations surveyed (keys of :data:`~rhnc.baselines.nmpc.cartesian.SOLVERS`).
    survey_duration
        Length [s] of the closed-loop run whose states the survey replays.
    tols
        Tolerances every solver is surveyed at; ``correct_rtol`` the largest
        relative cost excess over the exact optimum a solve may have to count as correct.
    """

    samples: int = 1000
    motions: tuple[str, ...] = MOTIONS
    seeds: tuple[int, ...] = (0, 1, 2)
    duration: float = 10.0
    solvers: tuple[str, ...] = tuple(SOLVERS)
    survey_duration: float = 4.0
    tols: tuple[float, ...] = (1e-6, 1e-8)
    correct_rtol: float = 1e-6


# Compiled (+jit) variants join the survey where a C compiler is installed.
_JIT = ("ipopt+jit", "fatrop+jit", "sqp-qrqp+jit") if shutil.which("gcc") else ()
FULL = BenchOptions(solvers=tuple(SOLVERS) + _JIT)
QUICK = BenchOptions(
    samples=500,
    motions=("lissajous", "random_accel", "jumps"),
    seeds=(0, 1),
    duration=5.0,
    solvers=("ipopt", "fatrop", "sqp-qrqp", "sqp-osqp") + _JIT[-1:],
    survey_duration=2.0,
)


def held_out_states(problem: ProblemInterface, count: int, seed: int) -> np.ndarray:
    """``(count, n)`` initial states from the training law, on a key training never uses."""
    import jax

    key = jax.random.fold_in(jax.random.PRNGKey(seed), 0x0B5E7)  # training splits PRNGKey(seed); this folds in
    return np.asarray(problem.sample_x0(key, count), dtype=float)


def _quantiles(v: np.ndarray, prefix: str = "", top: str = "max") -> dict:
    return {
        f"{prefix}median": float(np.median(v)),
        f"{prefix}p95": float(np.percentile(v, 95)),
        f"{prefix}p99": float(np.percentile(v, 99)),
        f"{prefix}{top}": float(np.max(v)),
    }


def suboptimality_summary(j_nn: np.ndarray, j_opt: np.ndarray, success: np.ndarray, floor: float = 0.0) -> dict:
    """The distribution of the per-sample excess ``(J_nn - J_opt) / max(J_opt, floor)`` and ``E[J_nn] / E[J_opt] - 1``."""
    s = (j_nn - j_opt) / np.maximum(j_opt, floor)
    return {
        "samples": int(len(j_nn)),
        **_quantiles(s, top="worst"),
        "min": float(s.min()),
        "mean_ratio": float(np.mean(j_nn) / np.mean(j_opt) - 1.0),
        "optimum_failures": int(np.sum(~success)),
        "j_nn_mean": float(np.mean(j_nn)),
        "j_opt_mean": float(np.mean(j_opt)),
        "per_sample": s.tolist(),
    }


def suboptimality(controller, problem: Problem, x0: np.ndarray) -> dict:
    """Per-sample ``J_nn / J_opt - 1`` on ``x0`` ``(N, n)``: its distribution and ``E[J_nn] / E[J_opt] - 1``."""
    opt = optimum(problem, x0)
    return suboptimality_summary(finite_horizon_cost(problem, controller.policy, x0), opt.cost, opt.success)


def closed_loop_cost(run: ClosedLoop, problem: Problem, arm) -> float:
    """Accumulated cost of a closed-loop run on its true error states (see the module docstring)."""
    v_target = np.gradient(run.target, run.dt, axis=0)
    v_ee = np.einsum("kij,kj->ki", np.stack([arm.jacob0(q) for q in run.q]), run.qd)
    x = np.concatenate([run.target - run.ee, v_target - v_ee], axis=1)
    q = problem.q[: problem.layout.slice("e_v").stop]  # position and velocity weights (a_T, w weigh nothing)
    return float(np.sum(problem.control_cost(run.u[:-1])) + np.sum(x[1:] ** 2 * q))


class _Recorder:
    """Wraps a controller and keeps the states it was asked about."""

    def __init__(self, inner):
        self.inner, self.states = inner, []

    def control(self, x, stage: int = 0):
        self.states.append(np.array(x, dtype=float))
        return self.inner.control(x)


def survey_solvers(
    problem: Problem, cfg: TaskConfig, arm, solvers, *, duration: float, tols, correct_rtol: float, log: Log = print
) -> dict:
    """Time every NMPC configuration (solver x tolerance) on the same warm-started states; pick the fastest correct.

    The states are those of a closed-loop 'jumps' run (the bound becomes active)
    under IPOPT NMPC; each configuration replays them in order, warm-starting
    itself, and each solve's cost is compared with the exact optimum there.

    Returns
    -------
    dict
        ``configs`` (per configuration: step-time quantiles in us, largest
        relative cost excess, failures, ``correct``), ``fastest`` and
        ``fastest_ipopt`` (each ``{"solver", "tol"}``), and the ``states``.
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
            times, costs = [], []
            for x in states:
                tic = time.perf_counter()
                ctrl.control(x)
                times.append(time.perf_counter() - tic)
                costs.append(ctrl.last_solution().cost)
            excess = np.array(costs) / best - 1.0
            key = f"{name} tol={tol:g}"
            out[key] = {
                "solver": name,
                "tol": tol,
                **_quantiles(1e6 * np.array(times), "step_time_us_"),
                "max_cost_excess": float(excess.max()),
                "failures": ctrl.failures,
                "correct": bool(ctrl.failures == 0 and excess.max() <= correct_rtol),
            }
            log(
                f"  {key:22s} {out[key]['step_time_us_median']:9.1f} us/step (median)  "
                f"cost excess <= {excess.max():.1e}  failures {ctrl.failures}"
            )

    def fastest(keys):
        keys = [k for k in keys if out[k]["correct"]]
        k = min(keys, key=lambda k: out[k]["step_time_us_median"]) if keys else None
        return {"solver": out[k]["solver"], "tol": out[k]["tol"]} if k else {"solver": "ipopt", "tol": min(tols)}

    return {
        "configs": out,
        "fastest": fastest(list(out)),
        "fastest_ipopt": fastest([k for k in out if out[k]["solver"].startswith("ipopt")]),
        "states": states,
    }


def compare_closed_loop(
    controllers: dict, problem: Problem, cfg: TaskConfig, arm, *, motions, seeds, duration: float, log: Log = print
) -> dict:
    """Every controller on every (motion, seed), interleaved; metrics per run and pooled summaries."""
    runs: dict[str, list[dict]] = {name: [] for name in controllers}
    times: dict[str, list[np.ndarray]] = {name: [] for name in controllers}
    for motion in motions:
        for seed in seeds:
            _, target = target_trajectory(cfg, arm, kind=motion, duration=duration, seed=seed)
            for name, ctrl in controllers.items():
                if hasattr(ctrl, "reset"):
                    ctrl.reset()
                run = simulate(ctrl, arm, cfg, target, seed=seed)
                m = run.metrics
                m = {
                    k: m[k]
                    for k in (
                        "rms_error_m",
                        "max_error_m",
                        "effort",
                        "joint_limit_violations",
                        "step_time_us_median",
                        "step_time_us_p99",
                        "step_time_us_max",
                    )
                }
                runs[name].append(
                    {
                        "motion": motion,
                        "seed": seed,
                        **m,
                        "cost": closed_loop_cost(run, problem, arm),
                        "solver_failures": getattr(ctrl, "failures", 0),
                    }
                )
                times[name].append(1e6 * run.step_time_s)
            log(f"  {motion:13s} seed {seed}: " + "  ".join(f"{n} {runs[n][-1]['cost']:.5g}" for n in controllers))
    summary = {}
    for name in controllers:
        r, us = runs[name], np.concatenate(times[name])
        summary[name] = {
            "rms_error_m": float(np.mean([x["rms_error_m"] for x in r])),
            "max_error_m": float(np.max([x["max_error_m"] for x in r])),
            "effort": float(np.mean([x["effort"] for x in r])),
            "cost_total": float(np.sum([x["cost"] for x in r])),
            "solver_failures": int(np.sum([x["solver_failures"] for x in r])),
            **_quantiles(us, "step_time_us_"),
        }
    return {
        "runs": runs,
        "summary": summary,
        "step_times_us": {n: np.round(np.concatenate(t), 3).tolist() for n, t in times.items()},
    }


@dataclass(frozen=True)
class BenchResult:
    """The comparison of one task (:func:`bench_task`); :meth:`to_dict` is its JSON record.

    Attributes
    ----------
    task, nmpc_solver, nmpc_tol, nmpc_ipopt
        Task name, the fastest correct NMPC configuration, and the fastest correct IPOPT one.
    options
        The :class:`BenchOptions` as a dict.
    suboptimality_median, suboptimality_p95, suboptimality_worst, suboptimality_mean_ratio
        ``J_nn / J_opt - 1`` on held-out initial states, and ``E[J_nn] / E[J_opt] - 1``.
    closed_loop_cost_ratio, closed_loop_cost_ratio_runs, closed_loop_cost_ratio_pd
        Accumulated cost neural over NMPC (summed over the runs; per run: median, min, max), PD over NMPC.
    step_time_ratio, step_time_ratio_ipopt
        NMPC (IPOPT NMPC, when it is another configuration) over neural, median step times.
    closed_loop, suboptimality, survey, step_times_us
        The records: per-run metrics and summaries, per-sample suboptimality, solver survey, raw step times [us].
    """

    task: str
    nmpc_solver: str
    nmpc_tol: float
    nmpc_ipopt: dict
    options: dict
    suboptimality_median: float
    suboptimality_p95: float
    suboptimality_worst: float
    suboptimality_mean_ratio: float
    closed_loop_cost_ratio: float
    closed_loop_cost_ratio_runs: dict
    closed_loop_cost_ratio_pd: float
    step_time_ratio: float
    step_time_ratio_ipopt: float | None
    closed_loop: dict
    suboptimality: dict
    survey: dict
    step_times_us: dict

    def to_dict(self) -> dict:
        """Plain values, for JSON (``step_time_ratio_ipopt`` only when there is one)."""
        d = asdict(self)
        if d["step_time_ratio_ipopt"] is None:
            del d["step_time_ratio_ipopt"]
        return d


def bench_task(cfg: TaskConfig, controller, options: BenchOptions = FULL, *, arm=None, log: Log = print) -> BenchResult:
    """The whole comparison for one task and its trained ``controller`` (a :class:`rhnc.policy.runtime.Controller`).

    ``log`` receives one line per stage of the comparison (``print`` by default).
    """
    from rhnc.arms import arm_for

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
    sub["closed_loop_states"] = {
        "states": int(len(states)),
        **_quantiles(on_loop, top="worst"),
        "per_sample": on_loop.tolist(),
    }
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
    per_run = np.array([a["cost"] / b["cost"] for a, b in zip(cl["runs"]["neural"], cl["runs"]["nmpc"])])
    result = BenchResult(
        task=cfg.task.name,
        nmpc_solver=fastest["solver"],
        nmpc_tol=fastest["tol"],
        nmpc_ipopt=ipopt,
        options=asdict(options),
        suboptimality_median=sub["median"],
        suboptimality_p95=sub["p95"],
        suboptimality_worst=sub["worst"],
        suboptimality_mean_ratio=sub["mean_ratio"],
        closed_loop_cost_ratio=s["neural"]["cost_total"] / s["nmpc"]["cost_total"],
        closed_loop_cost_ratio_runs={
            "median": float(np.median(per_run)),
            "min": float(per_run.min()),
            "max": float(per_run.max()),
        },
        closed_loop_cost_ratio_pd=s["pd"]["cost_total"] / s["nmpc"]["cost_total"],
        step_time_ratio=s["nmpc"]["step_time_us_median"] / s["neural"]["step_time_us_median"],
        step_time_ratio_ipopt=(
            s["nmpc_ipopt"]["step_time_us_median"] / s["neural"]["step_time_us_median"] if "nmpc_ipopt" in s else None
        ),
        closed_loop={"summary": s, "runs": cl["runs"]},
        suboptimality=sub,
        survey=survey,
        step_times_us=cl["step_times_us"],
    )
    log(
        f"closed-loop cost neural/NMPC {result.closed_loop_cost_ratio:.4f} (per run {per_run.min():.3f}.."
        f"{per_run.max():.3f}), PD/NMPC "
        f"{result.closed_loop_cost_ratio_pd:.4f}; step time NMPC ({fastest['solver']})/neural {result.step_time_ratio:.0f}x"
    )
    return result
