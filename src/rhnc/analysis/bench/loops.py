"""Closed-loop comparisons: every controller on the same targets, seeds and plants, interleaved in one process
(so their step times compare), with metrics per run and pooled summaries.

- Cartesian (:func:`compare_closed_loop`): the neural law, NMPC, IPOPT NMPC and the clipped PD law
  (:func:`rhnc.baselines.pd.pd_from_problem`) in the Cartesian loop; accumulated cost
  :func:`~rhnc.analysis.bench.metrics.closed_loop_cost`.
- Joint space (:func:`compare_joint_closed_loop`): joint-space controllers (the neural law, NMPC, IPOPT
  NMPC, the real-time iteration, the pseudo-inverse law :class:`PinvLaw`) in the joint-space loop, and
  optionally a Cartesian controller of the same arm through the resolved-rate loop, on every plant;
  accumulated cost :func:`~rhnc.analysis.bench.metrics.joint_closed_loop_cost` of the joint commands sent.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from rhnc.analysis.bench.metrics import closed_loop_cost, loop_metrics, pooled, quantiles
from rhnc.analysis.bench.suboptimality import Log
from rhnc.online.loop import ClosedLoop, simulate
from rhnc.online.targets import target_trajectory
from rhnc.plants.kinematic import make_plant
from rhnc.problems.joint import REFERENCE_GAIN

__all__ = ["PinvLaw", "compare_closed_loop", "compare_joint_closed_loop", "run_any", "run_cartesian", "run_joint"]

# Per-run figures a Cartesian comparison keeps of :func:`rhnc.online.metrics.tracking_metrics`.
_CARTESIAN_METRICS = (
    "rms_error_m",
    "max_error_m",
    "effort",
    "joint_limit_violations",
    "step_time_us_median",
    "step_time_us_p99",
    "step_time_us_max",
)


class PinvLaw:
    """The joint-space floor: the joint problem's damped pseudo-inverse law ``clip(J^# (k e + w), -U, U)`` at
    its reference gain (:meth:`rhnc.problems.joint.JointProblem.pinv_command`)."""

    def __init__(self, problem, gain: float | None = None):
        self.problem, self.gain = problem, REFERENCE_GAIN if gain is None else gain
        self.n, self.m = problem.n, problem.nq

    def control(self, x, stage: int = 0) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        return self.problem.pinv_command(np.where(np.isfinite(x), x, 0.0), self.gain)

    __call__ = control


def _reset(ctrl) -> None:
    if hasattr(ctrl, "reset"):
        ctrl.reset()


def _cartesian_summary(r: list[dict], us: np.ndarray) -> dict:
    return {
        "rms_error_m": float(np.mean([x["rms_error_m"] for x in r])),
        "max_error_m": float(np.max([x["max_error_m"] for x in r])),
        "effort": float(np.mean([x["effort"] for x in r])),
        "cost_total": float(np.sum([x["cost"] for x in r])),
        "solver_failures": int(np.sum([x["solver_failures"] for x in r])),
        **quantiles(us, "step_time_us_"),
    }


def compare_closed_loop(
    controllers: dict, problem, cfg, arm, *, motions, seeds, duration: float, log: Log = print
) -> dict:
    """Every Cartesian controller on every (motion, seed), interleaved; metrics per run and pooled summaries."""
    runs: dict[str, list[dict]] = {name: [] for name in controllers}
    times: dict[str, list[np.ndarray]] = {name: [] for name in controllers}
    for motion in motions:
        for seed in seeds:
            _, target = target_trajectory(cfg, arm, kind=motion, duration=duration, seed=seed)
            for name, ctrl in controllers.items():
                _reset(ctrl)
                run = simulate(ctrl, arm, cfg, target, seed=seed)
                m = run.metrics
                runs[name].append(
                    {
                        "motion": motion,
                        "seed": seed,
                        **{k: m[k] for k in _CARTESIAN_METRICS},
                        "cost": closed_loop_cost(run, problem, arm),
                        "solver_failures": getattr(ctrl, "failures", 0),
                    }
                )
                times[name].append(1e6 * run.step_time_s)
            log(f"  {motion:13s} seed {seed}: " + "  ".join(f"{n} {runs[n][-1]['cost']:.5g}" for n in controllers))
    return {
        "runs": runs,
        "summary": {name: _cartesian_summary(runs[name], np.concatenate(times[name])) for name in controllers},
        "step_times_us": {n: np.round(np.concatenate(t), 3).tolist() for n, t in times.items()},
    }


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


def run_cartesian(controller, cfg, arm, target: np.ndarray, *, plant: str, seed: int, q0=None):
    """A Cartesian controller with the resolved-rate mapping on ``plant``: the run and the joint commands sent."""
    cfg = replace(cfg, plant=replace(cfg.plant, model=plant))
    rec = _RecordingPlant(make_plant(arm, cfg))
    run = simulate(controller, arm, cfg, target, plant=rec, seed=seed, q0=q0)
    return run, np.stack(rec.commands)


def run_joint(controller, cfg, arm, target: np.ndarray, *, plant: str, seed: int, q0=None):
    """A joint-space controller in the joint-space loop on ``plant``: the run and the joint commands sent."""
    cfg = replace(cfg, plant=replace(cfg.plant, model=plant))
    run: ClosedLoop = simulate(controller, arm, cfg, target, seed=seed, q0=q0)
    return run, run.u[:-1]


def run_any(name: str, ctrl, cfgs: dict, arm, target, *, plant: str, seed: int, q0=None):
    """Controller ``name`` in the loop of its space: ``"cartesian"`` through resolved rate, any other directly;
    ``cfgs`` the configs of both (``"joint"``, ``"cartesian"``)."""
    if name == "cartesian":
        return run_cartesian(ctrl, cfgs["cartesian"], arm, target, plant=plant, seed=seed, q0=q0)
    return run_joint(ctrl, cfgs["joint"], arm, target, plant=plant, seed=seed, q0=q0)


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
    everyone = {**controllers, **({"cartesian": cartesian[0]} if cartesian else {})}
    cfgs = {"joint": cfg, "cartesian": cartesian[1] if cartesian else None}
    runs: dict[str, dict[str, list[dict]]] = {p: {n: [] for n in everyone} for p in plants}
    times: dict[str, list[np.ndarray]] = {n: [] for n in everyone}
    for plant in plants:
        for motion in motions:
            for seed in seeds:
                _, target = target_trajectory(cfg, arm, kind=motion, duration=duration, seed=seed)
                for name, ctrl in everyone.items():
                    _reset(ctrl)
                    run, commands = run_any(name, ctrl, cfgs, arm, target, plant=plant, seed=seed)
                    m = loop_metrics(run, commands, problem)
                    runs[plant][name].append(
                        {"motion": motion, "seed": seed, **m, "solver_failures": getattr(ctrl, "failures", 0)}
                    )
                    times[name].append(1e6 * run.step_time_s)
                log(
                    f"  {plant:9s} {motion:12s} seed {seed}: cost "
                    + "  ".join(f"{n} {runs[plant][n][-1]['cost']:.4g}" for n in everyone)
                )
    steps = {n: np.concatenate(t) for n, t in times.items()}
    return {
        "runs": runs,
        "summary": {p: {n: pooled(runs[p][n]) for n in everyone} for p in plants},
        "step_time_us": {n: quantiles(t, "") for n, t in steps.items()},
        "step_times_us": {n: np.round(t, 3).tolist() for n, t in steps.items()},
    }
