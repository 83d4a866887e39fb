"""The cost-versus-time frontier: online optimisers under a per-step deadline against the networks.

Every optimiser (a key of the task space's NMPC ``SOLVERS``) runs at every budget of a grid as an
:class:`~rhnc.baselines.nmpc.online.OnlineNMPC` with a :class:`~rhnc.baselines.nmpc.online.Deadline` (wall
time by default; a real-time iteration also capped at one iteration), interleaved with the networks and the
unlimited NMPC on the same targets, seeds and plant (:func:`frontier_loops`, the runners and metrics of
:mod:`~rhnc.analysis.bench.loops` and :mod:`~rhnc.analysis.bench.metrics`). :func:`headlines` turns the
pooled figures into the two headline figures: the time ratio at equal closed-loop cost and the cost ratio at
equal time.
"""

from __future__ import annotations

import numpy as np

from rhnc.analysis.bench.loops import run_cartesian, run_joint
from rhnc.analysis.bench.metrics import closed_loop_cost, loop_metrics, quantiles
from rhnc.analysis.bench.suboptimality import Log
from rhnc.baselines.nmpc.cartesian import NMPC
from rhnc.baselines.nmpc.joint import JointNMPC
from rhnc.baselines.nmpc.online import Deadline
from rhnc.config import TaskConfig, config_to_dict
from rhnc.online.targets import target_trajectory
from rhnc.policy.runtime import Controller, load

__all__ = [
    "BUDGETS_MS",
    "Primed",
    "fitting_controller",
    "deadline_controller",
    "frontier_loops",
    "cheapest_matching_budget",
    "cost_at_budget",
    "headlines",
]

BUDGETS_MS = (0.05, 0.1, 0.3, 1.0, 3.0, 10.0, 20.0)

# The real-time iterations of a Cartesian problem: the SQP method with that QP solver, one iteration per step
# (the joint table has its own ``rti-*`` entries).
_CARTESIAN_RTI = {"rti-hpipm": "sqp-hpipm", "rti-qrqp": "sqp-qrqp"}


def fitting_controller(paths, cfg: TaskConfig, log: Log = print) -> Controller | None:
    """The controller of the first present file of ``paths`` whose task config equals ``cfg`` in every section
    (``None`` if none does): a file trained with other settings is refused, with the sections that differ
    logged, so a stale controller is never benchmarked as the shipped one."""
    want = config_to_dict(cfg)
    for path in paths:
        if not path.is_file():
            continue
        ctrl = load(path)
        have = config_to_dict(ctrl.config)
        stale = sorted(k for k in {*want, *have} if want.get(k) != have.get(k))
        if not stale:
            return ctrl
        log(f"{path} refused: its [{'], ['.join(stale)}] differ from the config's")
    return None


def deadline_controller(problem, space: str, solver: str, seconds: float | None, *, tol: float, clock: str = "wall"):
    """The NMPC of ``space`` (``"joint"`` or ``"cartesian"``) with ``solver`` under a budget of ``seconds``
    (``None``: unlimited); ``rti-*`` solvers are also capped at one iteration per step."""
    rti = solver.startswith("rti-")
    deadline = None if seconds is None and not rti else Deadline(seconds, 1 if rti else None, clock)
    if space == "joint":
        return JointNMPC(problem, solver, tol=tol, deadline=deadline)
    return NMPC(problem, _CARTESIAN_RTI.get(solver, solver), tol=tol, deadline=deadline)


class Primed:
    """A controller under a deadline whose every run starts from a converged plan, as a real-time loop is
    initialised before its clock starts.

    At the first step after :meth:`reset`, ``primer`` (an unlimited NMPC of the same problem) solves from the
    initial state; that plan becomes the fallback and the warm start of ``ctrl`` (one solve from it), and the
    counters restart at zero, so the deadline figures count the steps of the run only. The first step's
    time, which the loop measures, includes the priming.
    """

    def __init__(self, ctrl, primer):
        self.ctrl, self.primer, self._fresh = ctrl, primer, True

    def reset(self) -> None:
        self.ctrl.reset()
        self._fresh = True

    def control(self, x, stage: int = 0) -> np.ndarray:
        if self._fresh and np.all(np.isfinite(x)):
            self._fresh = False
            us = self.primer.solve(x, warm=False).us
            self.ctrl.reset(plan=us)
            self.ctrl.solve(x, us_guess=us)
            self.ctrl.failures = self.ctrl.solves = self.ctrl.deadline_misses = self.ctrl.fallbacks = 0
        return self.ctrl.control(x, stage)

    __call__ = control

    def __getattr__(self, name):  # the counters and the plan are the wrapped controller's
        return getattr(self.ctrl, name)


def _one_run(space: str, ctrl, problem, cfg, arm, target, *, plant: str, seed: int) -> tuple[dict, np.ndarray]:
    """One closed loop of a controller in its space: cost, RMS after 1 s, and the step times [us]."""
    if space == "joint":
        run, commands = run_joint(ctrl, cfg, arm, target, plant=plant, seed=seed)
        m = loop_metrics(run, commands, problem)
        cost, rms = m["cost"], m["rms_error_after_1s_m"]
    else:
        run, _ = run_cartesian(ctrl, cfg, arm, target, plant=plant, seed=seed)
        cost, rms = closed_loop_cost(run, problem, arm), run.metrics["rms_error_after_1s_m"]
    row = {
        "cost": cost,
        "rms_error_after_1s_m": rms,
        "steps": len(run.step_time_s),
        "deadline_misses": getattr(ctrl, "deadline_misses", 0),
        "fallbacks": getattr(ctrl, "fallbacks", 0),
        "solver_failures": getattr(ctrl, "failures", 0),
    }
    return row, 1e6 * np.asarray(run.step_time_s)


def _pool(rows: list[dict], us: np.ndarray) -> dict:
    return {
        "cost_total": float(sum(r["cost"] for r in rows)),
        "rms_error_after_1s_m": float(np.mean([r["rms_error_after_1s_m"] for r in rows])),
        "steps": int(sum(r["steps"] for r in rows)),
        "deadline_misses": int(sum(r["deadline_misses"] for r in rows)),
        "fallbacks": int(sum(r["fallbacks"] for r in rows)),
        "solver_failures": int(sum(r["solver_failures"] for r in rows)),
        **quantiles(us, "step_time_us_"),
    }


def frontier_loops(
    controllers: dict,
    problem,
    cfg,
    arm,
    *,
    space: str,
    motions,
    seeds,
    duration: float,
    plant: str = "kinematic",
    log: Log = print,
) -> dict:
    """Every controller (name -> controller) on every (motion, seed) of ``plant``, interleaved in one process.

    Returns
    -------
    dict
        ``runs`` (per controller, per run: cost, RMS after 1 s, steps, deadline misses, fallbacks, failures)
        and ``summary`` (per controller pooled: summed cost, mean RMS after 1 s, summed counts, step-time
        quantiles over every step [us]).
    """
    runs: dict[str, list[dict]] = {n: [] for n in controllers}
    times: dict[str, list[np.ndarray]] = {n: [] for n in controllers}
    for motion in motions:
        for seed in seeds:
            _, target = target_trajectory(cfg, arm, kind=motion, duration=duration, seed=seed)
            for name, ctrl in controllers.items():
                if hasattr(ctrl, "reset"):
                    ctrl.reset()
                row, us = _one_run(space, ctrl, problem, cfg, arm, target, plant=plant, seed=seed)
                runs[name].append({"motion": motion, "seed": seed, **row})
                times[name].append(us)
            ref = runs["nmpc"][-1]["cost"] if "nmpc" in runs else 1.0
            log(
                f"  {plant:9s} {motion:12s} seed {seed}: cost/NMPC "
                + "  ".join(f"{n} {runs[n][-1]['cost'] / ref:.3g}" for n in controllers if n != "nmpc")
            )
    return {"runs": runs, "summary": {n: _pool(runs[n], np.concatenate(times[n])) for n in controllers}}


def cheapest_matching_budget(frontier: dict[str, dict[float, float]], cost: float) -> tuple[float, str] | None:
    """The smallest budget at which some optimiser's cost is at most ``cost``, and that optimiser.

    ``frontier`` maps each optimiser to ``{budget: cost}``; ``None`` when no point matches. Ties between
    optimisers at one budget go to the cheaper cost.
    """
    hits = [(b, c, name) for name, pts in frontier.items() for b, c in pts.items() if c <= cost]
    if not hits:
        return None
    b, _, name = min(hits)
    return b, name


def cost_at_budget(frontier: dict[str, dict[float, float]], budget: float) -> dict[str, float]:
    """Each optimiser's cost at ``budget`` (a budget it was run at; optimisers without that point are left out)."""
    return {name: pts[budget] for name, pts in frontier.items() if budget in pts}


def headlines(frontier: dict[str, dict[float, float]], network_cost: float, network_s: dict[str, float]) -> dict:
    """The two headline figures of one run.

    Parameters
    ----------
    frontier
        Per optimiser ``{budget [s]: closed-loop cost}`` (any common scale, e.g. relative to unlimited NMPC).
    network_cost
        The network's closed-loop cost on the same scale.
    network_s
        The network's step times [s]: ``"c"`` (the generated C call; ``None`` if not measured) and
        ``"numpy"``; the optimisers must have been run at these budgets for the cost ratios at equal time.

    Returns
    -------
    dict
        ``matching_budget_s`` and ``matching_optimiser`` (the cheapest budget at which an optimiser's cost
        is at most the network's; ``None`` if none), ``time_ratio_at_equal_cost`` (that budget over the C
        step, else over the NumPy step; ``None`` without a match) and ``time_ratio_basis``; and
        ``cost_ratio_at_equal_time``: per network time, each optimiser's cost at that budget over the
        network's cost.
    """
    match = cheapest_matching_budget(frontier, network_cost)
    basis = "c" if network_s.get("c") else "numpy"
    out: dict = {
        "matching_budget_s": match[0] if match else None,
        "matching_optimiser": match[1] if match else None,
        "time_ratio_at_equal_cost": match[0] / network_s[basis] if match else None,
        "time_ratio_basis": basis,
        "cost_ratio_at_equal_time": {},
    }
    for kind, t in network_s.items():
        if t:
            out["cost_ratio_at_equal_time"][kind] = {
                "budget_s": t,
                **{n: c / network_cost for n, c in cost_at_budget(frontier, t).items()},
            }
    return out
