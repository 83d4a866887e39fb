"""Joint-space networks against joint-space online NMPC: solver survey, suboptimality, closed loops, step times.

Used by ``rhnc bench`` for joint-space tasks and by ``benchmarks/bench_joint.py``. For one task
(:class:`rhnc.joint.JointProblem`) and its trained controller:

1. **Solver survey**: the states of one closed-loop run ('jumps', on the problem's own model) under IPOPT
   NMPC are replayed, in order, by every configuration of :data:`rhnc.baselines.nmpc_joint.SOLVERS` at every
   tolerance, interleaved state by state, each warm-starting itself; each solve is timed and its cost compared with the exact optimum there (:func:`joint_optimum`,
   started also from the replayed solution and the networks' rollout). A configuration is *correct* when
   every one of its costs is within ``correct_rtol`` of the optimum, relative to ``max(J_opt, 1)`` (so absolute
   below a cost of 1, where a state at rest on the target has ``J_opt = 0`` exactly), and no solve failed; the
   fastest correct one is the NMPC baseline. A configuration that exceeds its time budget is stopped and
   reported with the states it solved (not correct; its first states are the hardest, from rest). Real-time iterations (``rti-*``) are not meant to
   converge: their closed-loop cost is reported instead.
2. **Suboptimality** on held-out states (the training law, a key training never uses): ``J_nn`` of the
   ``T`` stage networks applied in turn against ``J_opt``, the per-sample optimum started from zero
   commands, the reference law's rollout and the networks' own rollout (so ``J_opt <= J_nn``): the
   distribution of ``J_nn / J_opt - 1``, ``E[J_nn] / E[J_opt] - 1``, and the ratio per decile of ``J_opt``
   (states whose optimum is near zero give large ratios of small costs).
3. **Step time of the generated C** (:mod:`rhnc.export`), called in a loop by a timing harness compiled with
   the export's flags, for ``step_time_ratio_c`` (NMPC over C, medians of the same run).

The closed-loop comparison runs every controller on the same targets, seeds and plants; its accumulated cost
(:func:`joint_closed_loop_cost`) is the joint problem's stage cost on the true states of the run.
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .arms.reach import feasible_draw
from .baselines.nmpc_joint import SOLVERS, JointNMPC, joint_optimum
from .bench import Log, _quantiles, suboptimality_summary
from .rollout import rollout

__all__ = [
    "JointBenchOptions",
    "JOINT_FULL",
    "JOINT_QUICK",
    "PinvLaw",
    "joint_suboptimality",
    "survey_joint_solvers",
    "model_loop_states",
    "joint_closed_loop_cost",
    "c_step_time_us",
]


@dataclass(frozen=True)
class JointBenchOptions:
    """What one joint-space benchmark run covers.

    Attributes
    ----------
    samples
        Held-out states for the suboptimality.
    motions, seeds, duration, plants
        Closed-loop runs: every motion with every seed on every plant, ``duration`` seconds each.
    solvers, tols, correct_rtol
        Configurations surveyed (keys of :data:`SOLVERS`, ``+jit`` compiled), the tolerances each is
        surveyed at, and the largest relative cost excess over the optimum a correct solve may have.
    survey_duration, survey_budget_s
        Length [s] of the run whose states the survey replays; time after which a configuration is stopped.
    """

    samples: int = 500
    motions: tuple[str, ...] = ("lissajous", "random_accel", "jumps")
    seeds: tuple[int, ...] = (0, 1)
    duration: float = 6.0
    plants: tuple[str, ...] = ("kinematic", "mujoco")
    solvers: tuple[str, ...] = tuple(SOLVERS)
    tols: tuple[float, ...] = (1e-6, 1e-8)
    correct_rtol: float = 1e-6
    survey_duration: float = 1.5
    survey_budget_s: float = 15.0


# Compiled variants of the kinds that are fastest uncompiled (each takes minutes to compile for the 7-DOF arm).
_JIT = ("fatrop+jit", "sqp-hpipm+jit") if shutil.which("gcc") else ()
JOINT_FULL = JointBenchOptions(solvers=tuple(SOLVERS) + _JIT)
JOINT_QUICK = JointBenchOptions(
    samples=100,
    motions=("lissajous", "jumps"),
    seeds=(0,),
    duration=4.0,
    plants=("kinematic",),
    solvers=("ipopt", "ipopt-ms", "fatrop", "sqp-hpipm", "rti-hpipm"),
    tols=(1e-8,),
    survey_duration=1.0,
    survey_budget_s=10.0,
)


class PinvLaw:
    """The floor: the joint problem's damped pseudo-inverse law ``clip(J^# (k e + w), -U, U)`` at its reference gain."""

    def __init__(self, problem, gain: float | None = None):
        from .joint import REFERENCE_GAIN

        self.problem, self.gain = problem, REFERENCE_GAIN if gain is None else gain
        self.n, self.m = problem.n, problem.nq

    def control(self, x, stage: int = 0) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return self.problem.pinv_command(np.where(np.isfinite(x), x, 0.0), self.gain)

    __call__ = control


# Relative excesses are taken over max(J_opt, this): a state at rest on the target of a non-redundant arm has
# J_opt = 0 exactly, where any ratio is meaningless.
_J_FLOOR = 1e-12
# The survey's correctness is relative above a cost of 1, absolute below (a tracking error of about 6 um over
# the horizon at the shipped weights costs 1e-6): a relative test would fail exact solves of J_opt = 0.
_SURVEY_FLOOR = 1.0


def _by_decile(j_opt: np.ndarray, j_nn: np.ndarray) -> list[dict]:
    """The suboptimality per decile of ``J_opt``: where the large ratios live, and what they weigh."""
    edges = np.quantile(j_opt, np.linspace(0, 1, 11))
    rows = []
    for i in range(10):
        sel = (j_opt >= edges[i]) & ((j_opt <= edges[i + 1]) if i == 9 else (j_opt < edges[i + 1]))
        if not sel.any():
            continue
        s = j_nn[sel] / j_opt[sel] - 1.0
        rows.append(
            {
                "j_opt_min": float(edges[i]),
                "j_opt_max": float(edges[i + 1]),
                "samples": int(sel.sum()),
                "median": float(np.median(s)),
                "p95": float(np.percentile(s, 95)),
                "worst": float(s.max()),
                "mean_excess": float(np.mean(j_nn[sel] - j_opt[sel])),
                "mean_ratio": float(np.mean(j_nn[sel]) / np.mean(j_opt[sel]) - 1.0),
            }
        )
    return rows


def joint_suboptimality(controller, problem, x0: np.ndarray, *, log: Log = print) -> dict:
    """``J_nn / J_opt - 1`` on ``x0`` ``(N, n)`` against the multi-start per-sample optimum (module docstring)."""
    xs, us = rollout(problem.step, controller.policy, x0, problem.horizon)
    j_nn = problem.rollout_cost(xs=xs, us=us)
    tic = time.perf_counter()
    opt = joint_optimum(problem, x0, {"reference": problem.reference_rollout(x0)[1], "network": us})
    log(f"  per-sample optimum of {len(x0)} states, 3 starts each: {time.perf_counter() - tic:.0f} s")
    starts = ("zero", "reference", "network")
    return {
        **suboptimality_summary(j_nn, opt.cost, opt.success, _J_FLOOR),
        "by_j_opt_decile": _by_decile(opt.cost, j_nn),
        "best_start": {k: int(np.sum(opt.best_start == i)) for i, k in enumerate(starts)},
        "j_opt": opt.cost.tolist(),
        "j_nn": j_nn.tolist(),
    }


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
    """Time every configuration (solver x tolerance) on the same warm-started ``states`` ``(S, n)``.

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
    # Interleaved: each state is solved by every configuration in turn (each warm-starting itself), so a
    # change of load on a shared machine touches all of them alike.
    ctrls, build = {}, {}
    for name in solvers:
        for tol in tols if not name.endswith("+jit") else (min(tols),):  # compiled: a minute each, once
            tic = time.perf_counter()
            ctrls[(name, tol)] = JointNMPC(problem, name, tol=tol)
            build[(name, tol)] = time.perf_counter() - tic
    times: dict[tuple[str, float], list[float]] = {k: [] for k in ctrls}
    costs: dict[tuple[str, float], list[float]] = {k: [] for k in ctrls}
    for x in states:
        for k, ctrl in ctrls.items():
            if sum(times[k]) > budget_s:
                continue
            tic = time.perf_counter()
            ctrl.control(x)
            times[k].append(time.perf_counter() - tic)
            costs[k].append(ctrl.last_solution().cost)
    out = {}
    for (name, tol), ctrl in ctrls.items():
        c = np.array(costs[(name, tol)])
        excess = (c - best[: len(c)]) / np.maximum(best[: len(c)], _SURVEY_FLOOR)
        complete = len(c) == len(states)
        key = f"{name} tol={tol:g}"
        out[key] = {
            "solver": name,
            "tol": tol,
            **_quantiles(1e6 * np.array(times[(name, tol)]), "step_time_us_"),
            "build_s": build[(name, tol)],
            "states": len(c),
            "complete": complete,
            "max_cost_excess": float(excess.max()),
            "median_cost_excess": float(np.median(excess)),
            "failures": ctrl.failures,
            "real_time_iteration": SOLVERS[_key(name)].max_iter is not None,
            "correct": bool(complete and ctrl.failures == 0 and excess.max() <= correct_rtol),
        }
        log(
            f"  {key:24s} {1e-3 * out[key]['step_time_us_median']:9.2f} ms/step (median, {len(c)} states)"
            f"  cost excess <= {excess.max():.1e}  failures {ctrl.failures}  build {build[(name, tol)]:.0f} s"
        )

    def fastest(keys):
        keys = [k for k in keys if out[k]["correct"]]
        k = min(keys, key=lambda k: out[k]["step_time_us_median"]) if keys else None
        return {"solver": out[k]["solver"], "tol": out[k]["tol"]} if k else None

    return {
        "configs": out,
        "fastest": fastest(list(out)),
        "fastest_ipopt": fastest([k for k in out if out[k]["solver"].startswith("ipopt")]),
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


def _key(solver: str) -> str:
    return solver[:-4] if solver.endswith("+jit") else solver


def joint_closed_loop_cost(
    problem, q: np.ndarray, qd: np.ndarray, target: np.ndarray, commands: np.ndarray, dt: float
) -> float:
    """Accumulated stage cost of a run, ``sum_k l(x_{k+1}, u_k)``, on its true states.

    ``q``, ``qd`` ``(K+1, nq)`` the measured joints, ``target`` ``(K+1, nc)`` the true target (its velocity
    by central differences), ``commands`` ``(K, nq)`` the joint velocity commands sent. The same for every
    controller, whatever its own model or state.
    """
    q, qd, target = (np.asarray(a, float) for a in (q, qd, target))
    w = np.gradient(target, dt, axis=0)
    e = target - problem.arm.position(q)
    x = problem.state(q, qd, e, w)
    return float(np.sum(problem.stage_cost(x[1:], np.asarray(commands, float))))


_TIMING_DRIVER = r"""
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "NAME.h"

#define K 64
static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec * 1e9 + t.tv_nsec; }
static int cmp(const void *a, const void *b) { double d = *(const double *)a - *(const double *)b; return (d > 0) - (d < 0); }

int main(int argc, char **argv)
{
    long ns, r, k, R;
    TYPE *x, u[UPPER_M];
    double *t;
    volatile TYPE sink = 0;
    FILE *in;
    if (argc != 4) return 2;
    ns = atol(argv[1]);
    R = atol(argv[2]);
    x = malloc((size_t)(ns * UPPER_N) * sizeof *x);
    t = malloc((size_t)R * sizeof *t);
    in = fopen(argv[3], "rb");
    if (!x || !t || !in || fread(x, sizeof *x, (size_t)(ns * UPPER_N), in) != (size_t)(ns * UPPER_N)) return 3;
    fclose(in);
    for (r = 0; r < R; ++r) {
        double t0 = now();
        for (k = 0; k < K; ++k) {
            NAME_control(x + ((r * K + k) % ns) * UPPER_N, u);
            sink += u[0];
        }
        t[r] = (now() - t0) / K;
    }
    qsort(t, (size_t)R, sizeof *t, cmp);
    printf("%.4f %.4f %.4f\n", t[R / 2], t[(R * 99) / 100], t[R - 1]);
    free(x);
    free(t);
    return 0;
}
"""


def c_step_time_us(controller, states: np.ndarray, *, repeat: int = 2000) -> dict | None:
    """Per-call time [us] of the generated C (double) on ``states`` ``(S, n)``: median, p99 and max over
    ``repeat`` passes of 64 calls (per-call means of a pass); ``None`` without a C compiler."""
    from .export import export_c
    from .export.c_harness import compile_driver

    if shutil.which("gcc") is None or getattr(controller, "residual", None) is not None:
        return None  # no compiler, or a residual controller (rhnc.policy_residual: no export)
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        export_c(controller, tmp, name="rhnc_joint", precision="double")
        exe = compile_driver(tmp, "rhnc_joint", "double", tmp / "timing", driver=_TIMING_DRIVER)
        X = np.ascontiguousarray(states, np.float64)
        (tmp / "states.bin").write_bytes(X.tobytes())
        out = subprocess.run(
            [str(exe), str(len(X)), str(repeat), str(tmp / "states.bin")],
            check=True,
            capture_output=True,
            text=True,
            timeout=600,
        ).stdout.split()
    med, p99, worst = (1e-3 * float(v) for v in out)
    return {"median": med, "p99": p99, "max": worst}


class _RecordingPlant:
    """A plant that keeps the joint commands it is sent (the Cartesian loop's resolved-rate output)."""

    def __init__(self, plant):
        self.plant, self.commands = plant, []

    def reset(self, q0) -> None:
        self.commands = []
        self.plant.reset(q0)

    def step(self, command, duration: float | None = None) -> None:
        self.commands.append(np.array(command, float))
        self.plant.step(command, duration)

    def __getattr__(self, name):
        return getattr(self.plant, name)


@dataclass(frozen=True, eq=False)
class LoopRun:
    """What the comparison needs of a closed-loop run: ``K+1`` rows of joints, targets and end effector, the
    ``K`` joint commands sent, controller times, plant violations and guard activations (``None``: not counted)."""

    q: np.ndarray
    qd: np.ndarray
    target: np.ndarray
    ee: np.ndarray
    commands: np.ndarray
    step_time_s: np.ndarray
    violations: int
    guard_activations: int | None
    dt: float


def run_cartesian(controller, cfg, arm, target: np.ndarray, *, plant: str, seed: int, q0=None) -> LoopRun:
    """The Cartesian controller with the resolved-rate (pseudo-inverse) mapping, on ``plant``."""
    from dataclasses import replace

    from .simulate import make_plant, simulate

    cfg = replace(cfg, plant=replace(cfg.plant, model=plant))
    rec = _RecordingPlant(make_plant(arm, cfg))
    run = simulate(controller, arm, cfg, target, plant=rec, seed=seed, q0=q0)
    return LoopRun(
        q=run.q,
        qd=run.qd,
        target=run.target,
        ee=run.ee,
        commands=np.stack(rec.commands),
        step_time_s=run.step_time_s,
        violations=run.joint_limit_violations,
        guard_activations=None,
        dt=run.dt,
    )


def loop_metrics(run: LoopRun, problem) -> dict:
    """Tracking error, joint effort, accumulated cost, violations, guard activations and controller time."""
    err = np.linalg.norm(run.target - run.ee, axis=1)
    settled = np.arange(len(err)) * run.dt >= 1.0
    us = 1e6 * run.step_time_s
    return {
        "rms_error_m": float(np.sqrt(np.mean(err**2))),
        "rms_error_after_1s_m": float(np.sqrt(np.mean(err[settled] ** 2))) if settled.any() else float("nan"),
        "max_error_m": float(err.max()),
        "effort": float(run.dt * np.sum(run.commands**2)),
        "peak_joint_speed": float(np.abs(run.qd).max()),
        "cost": joint_closed_loop_cost(problem, run.q, run.qd, run.target, run.commands, run.dt),
        "joint_limit_violations": int(run.violations),
        "guard_activations": run.guard_activations,
        **_quantiles(us, "step_time_us_"),
    }


def compare_joint_closed_loop(
    controllers: dict,
    problem,
    cfg,
    *,
    motions,
    seeds,
    duration: float,
    plants,
    cartesian: tuple | None = None,
    log: Log = print,
) -> dict:
    """Every controller on every (plant, motion, seed), interleaved; metrics per run and pooled per plant.

    ``controllers`` are joint-space (name -> object with ``control(x)``); ``cartesian`` is an optional
    ``(controller, cfg)`` of a Cartesian task on the same arm, run through the resolved-rate loop.
    """
    arm = problem.arm
    names = list(controllers) + (["cartesian"] if cartesian else [])
    cart_ctrl, cart_cfg = cartesian if cartesian else (None, None)
    runs: dict[str, dict[str, list[dict]]] = {p: {n: [] for n in names} for p in plants}
    times: dict[str, list[np.ndarray]] = {n: [] for n in names}
    for plant in plants:
        for motion in motions:
            for seed in seeds:
                _, target = _target(cfg, arm, motion, duration, seed)
                for name in names:
                    ctrl = cart_ctrl if name == "cartesian" else controllers[name]
                    if hasattr(ctrl, "reset"):
                        ctrl.reset()
                    run = (
                        run_cartesian(ctrl, cart_cfg, arm, target, plant=plant, seed=seed)
                        if name == "cartesian"
                        else run_joint(ctrl, cfg, arm, target, plant=plant, seed=seed)
                    )
                    m = loop_metrics(run, problem)
                    runs[plant][name].append(
                        {"motion": motion, "seed": seed, **m, "solver_failures": getattr(ctrl, "failures", 0)}
                    )
                    times[name].append(1e6 * run.step_time_s)
                log(
                    f"  {plant:9s} {motion:12s} seed {seed}: cost "
                    + "  ".join(f"{n} {runs[plant][n][-1]['cost']:.4g}" for n in names)
                )
    summary = {p: {n: _pool(runs[p][n]) for n in names} for p in plants}
    steps = {n: np.concatenate(t) for n, t in times.items()}
    return {
        "runs": runs,
        "summary": summary,
        "step_time_us": {n: _quantiles(t, "") for n, t in steps.items()},
        "step_times_us": {n: np.round(t, 3).tolist() for n, t in steps.items()},
    }


def _pool(rows: list[dict]) -> dict:
    def agg(key, fn):
        vals = [r[key] for r in rows if r[key] is not None]
        return float(fn(vals)) if vals else None

    return {
        "rms_error_m": agg("rms_error_m", np.mean),
        "rms_error_after_1s_m": agg("rms_error_after_1s_m", np.mean),
        "max_error_m": agg("max_error_m", np.max),
        "effort": agg("effort", np.mean),
        "cost_total": agg("cost", np.sum),
        "joint_limit_violations": int(sum(r["joint_limit_violations"] for r in rows)),
        "guard_activations": agg("guard_activations", np.sum),
        "peak_joint_speed": agg("peak_joint_speed", np.max),
        "solver_failures": int(sum(r["solver_failures"] for r in rows)),
    }


def _target(cfg, arm, motion: str, duration: float, seed: int):
    from .targets import target_trajectory

    return target_trajectory(cfg, arm, kind=motion, duration=duration, seed=seed)


def circle_target(arm, duration: float, dt: float, radius: float = 0.03, frequency: float = 0.25) -> np.ndarray:
    """A circle ``(K+1, nc)`` of ``radius`` [m] at ``frequency`` [Hz] about the workspace centre (3-D: in the
    y-z plane, facing the robot)."""
    t = dt * np.arange(int(round(duration / dt)) + 1)
    c, s = np.cos(2 * np.pi * frequency * t), np.sin(2 * np.pi * frequency * t)
    plane = np.stack([c, s], 1) if arm.nc == 2 else np.stack([0 * c, c, s], 1)
    return np.asarray(arm.workspace_center, float) + radius * plane


def hard_cases(problem, duration: float, dt: float, seed: int = 0) -> dict:
    """Targets (and start configurations) of the hard cases: near a singular configuration, beyond reach.

    - ``near_singular``: the start is the feasible configuration (of 4000 drawn) with the smallest Jacobian
      singular value; the target circles (2 cm, 0.25 Hz) about its end effector;
    - ``beyond_reach``: the target moves at 0.1 m/s from the workspace centre straight away from the base to
      0.1 m beyond the farthest end effector of the drawn configurations in that direction, stays there a
      second and comes back.
    """
    arm = problem.arm
    rng = np.random.default_rng(seed)
    q = feasible_draw(arm, rng, 4000)
    smin = np.array([np.linalg.svd(arm.jacob0(qi), compute_uv=False)[-1] for qi in q])
    q_sing = q[int(np.argmin(smin))]
    t = dt * np.arange(int(round(duration / dt)) + 1)
    c, s = np.cos(2 * np.pi * 0.25 * t), np.sin(2 * np.pi * 0.25 * t)
    plane = np.stack([c - 1, s], 1) if arm.nc == 2 else np.stack([0 * c, c - 1, s], 1)
    center = np.asarray(arm.workspace_center, float)
    d = center / np.linalg.norm(center)  # away from the base
    far = float(np.max((arm.position(q) - center) @ d)) + 0.1  # the farthest end effector along d, and beyond
    s_path = np.minimum(0.1 * t, far)
    back = t > far / 0.1 + 1.0
    s_path = np.where(back, np.maximum(far - 0.1 * (t - far / 0.1 - 1.0), 0.0), s_path)
    return {
        "near_singular": {
            "target": arm.position(q_sing) + 0.02 * plane,
            "q0": q_sing,
            "smallest_singular_value": float(smin.min()),
        },
        "beyond_reach": {"target": center + s_path[:, None] * d, "q0": None, "beyond_m": 0.1},
    }


def run_joint(controller, cfg, arm, target: np.ndarray, *, plant: str, seed: int, q0=None) -> LoopRun:
    """A joint-space controller in the joint-space loop (:func:`rhnc.simulate.simulate`), on ``plant``."""
    from dataclasses import replace

    from .simulate import simulate

    cfg = replace(cfg, plant=replace(cfg.plant, model=plant))
    run = simulate(controller, arm, cfg, target, seed=seed, q0=q0)
    return LoopRun(
        q=run.q,
        qd=run.qd,
        target=run.target,
        ee=run.ee,
        commands=run.u[:-1],
        step_time_s=run.step_time_s,
        violations=run.joint_limit_violations,
        guard_activations=run.metrics.get("guard_activations"),
        dt=run.dt,
    )


def bench_joint_task(
    cfg, controller, options: JointBenchOptions = JOINT_FULL, *, cartesian: tuple | None = None, log: Log = print
) -> dict:
    """The whole comparison for one joint-space task and its trained ``controller`` (NumPy runtime).

    ``cartesian``: an optional ``(controller, cfg)`` of a Cartesian task on the same arm for the closed loops.

    Returns
    -------
    dict
        The keys of :func:`rhnc.bench.bench_task` (``suboptimality_*``, ``closed_loop_cost_ratio`` neural
        over NMPC on the first plant, ``closed_loop_cost_ratio_pd`` the pseudo-inverse law's,
        ``step_time_ratio`` NMPC over neural, medians) plus ``step_time_ratio_c`` (NMPC over the generated
        C call) and the records of the survey, the suboptimality, the closed loops and the hard cases.
    """
    from .bench import held_out_states
    from .joint import build_joint_problem

    problem = build_joint_problem(cfg)
    arm, dt = problem.arm, problem.dt
    log(f"{cfg.task.name}: NMPC solver survey ({options.survey_duration:g} s of 'jumps' on the model, warm-started)")
    _, target = _target(cfg, arm, "jumps", options.survey_duration, 0)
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
    fastest = survey["fastest"] or {"solver": "ipopt-ms", "tol": min(options.tols)}
    ipopt = survey["fastest_ipopt"] or {"solver": "ipopt-ms", "tol": min(options.tols)}
    log(
        f"  fastest correct: {fastest['solver']} (tol {fastest['tol']:g}); IPOPT: {ipopt['solver']} "
        f"(tol {ipopt['tol']:g})"
    )
    best = np.array(survey["optimum_cost"])
    # closed-loop states sit on the target, J_opt near 0: relative above a cost of 1, absolute below (as the survey)
    on_loop = (problem.rollout_cost(xs=xs_nn, us=us_nn) - best) / np.maximum(best, _SURVEY_FLOOR)
    log(f"suboptimality on {options.samples} held-out states")
    sub = joint_suboptimality(controller, problem, held_out_states(problem, options.samples, cfg.train.seed), log=log)
    sub["closed_loop_states"] = {
        "states": int(len(states)),
        "floor": _SURVEY_FLOOR,
        **_quantiles(on_loop, top="worst"),
        "per_sample": on_loop.tolist(),
    }
    log(
        f"  median {100 * sub['median']:.3f}%  p95 {100 * sub['p95']:.2f}%  worst {100 * sub['worst']:.1f}%  "
        f"E-ratio {100 * sub['mean_ratio']:.3f}%"
    )
    controllers = {"neural": controller, "nmpc": JointNMPC(problem, fastest["solver"], tol=fastest["tol"])}
    if ipopt != fastest:
        controllers["nmpc_ipopt"] = JointNMPC(problem, ipopt["solver"], tol=ipopt["tol"])
    rti = [s for s in options.solvers if SOLVERS[_key(s)].max_iter is not None]
    if rti:
        fast_rti = min(rti, key=lambda s: survey["configs"][f"{s} tol={min(options.tols):g}"]["step_time_us_median"])
        controllers["rti"] = JointNMPC(problem, fast_rti, tol=min(options.tols))
    controllers["pd"] = PinvLaw(problem)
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
    cases = {}
    cart_cfg = cartesian[1] if cartesian else None
    for case, spec in {
        "circle": {"target": circle_target(arm, options.duration, dt), "q0": None},
        **hard_cases(problem, options.duration, dt),
    }.items():
        cases[case] = {k: v for k, v in spec.items() if k not in ("target", "q0")}
        for name, ctrl in list(controllers.items()) + ([("cartesian", cartesian[0])] if cartesian else []):
            if hasattr(ctrl, "reset"):
                ctrl.reset()
            run = (
                run_cartesian(ctrl, cart_cfg, arm, spec["target"], plant="kinematic", seed=0, q0=spec["q0"])
                if name == "cartesian"
                else run_joint(ctrl, cfg, arm, spec["target"], plant="kinematic", seed=0, q0=spec["q0"])
            )
            m = loop_metrics(run, problem)
            if case == "beyond_reach":
                reach = np.array([arm.project_reachable(p) for p in run.target])
                m["rms_error_to_reachable_m"] = float(np.sqrt(np.mean(np.sum((reach - run.ee) ** 2, axis=1))))
            cases[case][name] = m
        log(
            f"  {case:14s} RMS after 1 s [mm]: "
            + "  ".join(
                f"{n} {1e3 * v['rms_error_after_1s_m']:.2f}" for n, v in cases[case].items() if isinstance(v, dict)
            )
        )
    log("generated C: timing harness")
    c_time = c_step_time_us(controller, states)
    first = options.plants[0]
    s, st = cl["summary"][first], cl["step_time_us"]
    per_run = np.array([a["cost"] / b["cost"] for a, b in zip(cl["runs"][first]["neural"], cl["runs"][first]["nmpc"])])
    result = {
        "task": cfg.task.name,
        "nmpc_solver": fastest["solver"],
        "nmpc_tol": fastest["tol"],
        "nmpc_ipopt": ipopt,
        "options": asdict(options),
        "suboptimality_median": sub["median"],
        "suboptimality_p95": sub["p95"],
        "suboptimality_worst": sub["worst"],
        "suboptimality_mean_ratio": sub["mean_ratio"],
        "closed_loop_cost_ratio": s["neural"]["cost_total"] / s["nmpc"]["cost_total"],
        "closed_loop_cost_ratio_runs": {
            "median": float(np.median(per_run)),
            "min": float(per_run.min()),
            "max": float(per_run.max()),
        },
        "closed_loop_cost_ratio_pd": s["pd"]["cost_total"] / s["nmpc"]["cost_total"],
        "closed_loop_cost_ratio_by_plant": {
            p: {n: v["cost_total"] / cl["summary"][p]["nmpc"]["cost_total"] for n, v in cl["summary"][p].items()}
            for p in options.plants
        },
        "step_time_ratio": st["nmpc"]["median"] / st["neural"]["median"],
        **(
            {"step_time_ratio_ipopt": st["nmpc_ipopt"]["median"] / st["neural"]["median"]} if "nmpc_ipopt" in st else {}
        ),
        "step_time_ratio_c": st["nmpc"]["median"] / c_time["median"] if c_time else None,
        "c_step_time_us": c_time,
        "closed_loop": {"summary": cl["summary"], "runs": cl["runs"], "step_time_us": st},
        "cases": cases,
        "suboptimality": sub,
        "survey": survey,
        "step_times_us": cl["step_times_us"],
    }
    log(
        f"closed-loop cost neural/NMPC {result['closed_loop_cost_ratio']:.4f} ({first}); step time NMPC "
        f"({fastest['solver']})/neural {result['step_time_ratio']:.0f}x, NMPC/C "
        f"{result['step_time_ratio_c'] or float('nan'):.0f}x"
    )
    return result


def plot_joint_bench(result: dict, outdir: str | Path) -> list[Path]:
    """Figures of one joint-space task: suboptimality (distribution, and against ``J_opt``), step times,
    closed-loop costs relative to NMPC."""
    from .plots import _plt, suboptimality_cdf
    from .plots import save_figure as _save

    plt, outdir, name = _plt(), Path(outdir), result["task"]
    sub, paths = result["suboptimality"], []
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(11, 4))
    suboptimality_cdf(
        ax,
        sub,
        f"{sub['samples']} held-out states",
        2.0,
        "2% (median goal)",
        "J_nn / J_opt - 1 [%] (floored at 1e-4 %)",
    )
    ax.set_title(f"{name}: median {100 * sub['median']:.2f}%, E-ratio {100 * sub['mean_ratio']:.2f}%")
    ax.legend(fontsize=8)
    bx.scatter(sub["j_opt"], np.maximum(100 * np.asarray(sub["per_sample"]), 1e-4), s=6, color="k")
    bx.set_xscale("log")
    bx.set_yscale("log")
    bx.set_xlabel("J_opt (per-sample optimum)")
    bx.set_ylabel("J_nn / J_opt - 1 [%]")
    bx.set_title("the large ratios are states with a small optimum")
    paths.append(_save(fig, outdir / f"{name}_suboptimality.png"))

    times = result["step_times_us"]
    fig, ax = plt.subplots(figsize=(8, 4))
    labels = list(times)
    ax.boxplot([times[k] for k in labels], whis=(1, 99), showfliers=False)
    ax.set_xticks(range(1, len(labels) + 1), [f"nmpc\n({result['nmpc_solver']})" if k == "nmpc" else k for k in labels])
    if result.get("c_step_time_us"):
        ax.axhline(result["c_step_time_us"]["median"], color="tab:green", ls="--", lw=1, label="generated C (median)")
        ax.legend(fontsize=8)
    ax.set_yscale("log")
    ax.set_ylabel("controller time per step [us]")
    ax.set_title(
        f"{name}: NMPC/NumPy {result['step_time_ratio']:.0f}x, NMPC/C "
        f"{result['step_time_ratio_c'] or float('nan'):.0f}x (medians)"
    )
    paths.append(_save(fig, outdir / f"{name}_step_time.png"))

    plants = list(result["closed_loop"]["runs"])
    fig, axes = plt.subplots(1, len(plants), figsize=(6 * len(plants), 4), squeeze=False)
    for ax, plant in zip(axes[0], plants):
        runs = result["closed_loop"]["runs"][plant]
        keys = [(r["motion"], r["seed"]) for r in runs["nmpc"]]
        width = 0.8 / len(runs)
        for i, (ctrl, rs) in enumerate(runs.items()):
            ax.bar(
                np.arange(len(keys)) + i * width,
                [r["cost"] / b["cost"] for r, b in zip(rs, runs["nmpc"])],
                width,
                label=ctrl,
            )
        ax.axhline(1.05, color="tab:red", ls="--", lw=1, label="+5% goal")
        ax.set_xticks(np.arange(len(keys)) + 0.4 - width / 2, [f"{m}\n{s}" for m, s in keys], fontsize=7)
        ax.set_yscale("log")
        ax.set_ylabel("accumulated cost / NMPC's")
        ax.set_title(f"{name}, {plant} plant")
        ax.legend(fontsize=7)
    paths.append(_save(fig, outdir / f"{name}_closed_loop_cost.png"))
    return paths
