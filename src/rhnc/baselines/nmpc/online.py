"""The online NMPC controller over one transcription, with or without a per-step deadline.

:class:`OnlineNMPC` solves the problem of :mod:`rhnc.baselines.nmpc.transcription` from the current state at
every control step and applies ``u_0``; each solve is warm-started from the previous solution shifted by
one stage (primal and dual values, the last stage repeated).

Under a :class:`Deadline` (a per-step budget in wall time, in iterations, or both):

- *iterations*: the solver's iteration cap (IPOPT/fatrop ``max_iter``, the SQP method's ``max_iter``;
  1 is the real-time iteration). Stopping there is by design, not a miss.
- *seconds*: the step's time, wall or CPU (:class:`Deadline`), measured around the whole solve. IPOPT is
  told a share of it as its own limit (it checks it between iterations); the SQP method runs one iteration per call,
  warm-started from the last iterate with its multipliers, and stops before an iteration that the last
  one's duration says would overrun; fatrop has no time limit of its own and is only checked afterwards.
  A step that ends without a converged solution is a **deadline miss** (counted in ``deadline_misses``):
  the controller then applies the best plan it has, by the problem's cost: the solver's last iterate (its
  commands within the bounds, so feasible) or the shifted previous plan; and when the solve came back
  after the budget, the shifted previous plan (the command a real-time loop holds at its deadline), counted
  in ``fallbacks`` too.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any, Mapping

import numpy as np

from rhnc.baselines.nmpc.transcription import SolverConfig, cost_function, parse_solver, solver_options, transcribe
from rhnc.errors import InputError
from rhnc.problems.rollout import rollout

__all__ = ["Deadline", "OnlineNMPC", "Solution", "plan_cost"]


@dataclass(frozen=True)
class Deadline:
    """A per-step budget: ``seconds`` by ``clock`` and/or ``iterations`` of the solver (``None``: no limit).

    ``clock`` is ``"wall"`` (:func:`time.perf_counter`, what a real-time loop sees) or ``"cpu"`` (the
    calling thread's CPU time, :func:`time.thread_time`: the same on a dedicated core, and not charged for
    the time another process holds a shared one). IPOPT is told ``solver_share * seconds`` as its own limit
    (``max_wall_time`` or ``max_cpu_time``), leaving the rest for its last iteration and CasADi's overhead.
    """

    seconds: float | None = None
    iterations: int | None = None
    clock: str = "wall"
    solver_share: float = 0.5

    def __post_init__(self):
        if self.seconds is not None and not self.seconds > 0:
            raise InputError(f"deadline seconds must be positive, got {self.seconds}")
        if self.iterations is not None and self.iterations < 1:
            raise InputError(f"deadline iterations must be at least 1, got {self.iterations}")
        if self.clock not in ("wall", "cpu"):
            raise InputError(f"deadline clock must be 'wall' or 'cpu', got {self.clock!r}")

    def now(self) -> float:
        """The current time on the deadline's clock [s]."""
        return time.perf_counter() if self.clock == "wall" else time.thread_time()


@dataclass(frozen=True)
class Solution:
    """One finite-horizon solve: commands ``(T, m)``, states ``(T+1, n)`` (their rollout), cost (the problem's
    ``rollout_cost`` of that rollout), and the solver's record."""

    us: np.ndarray
    xs: np.ndarray
    cost: float
    success: bool
    iterations: int


def plan_cost(problem, x0: np.ndarray, us: np.ndarray) -> float:
    """The problem's ``rollout_cost`` of the commands ``us`` ``(T, m)`` rolled out from ``x0`` ``(n,)``."""
    xs, _ = rollout(problem.step, lambda t, x: us[t], x0, len(us))
    return float(problem.rollout_cost(xs, us))


def _capped(cfg: SolverConfig, deadline: Deadline | None) -> SolverConfig:
    """``cfg`` with the deadline's iteration cap (and one SQP iteration per call under a wall-time budget)."""
    if deadline is None:
        return cfg
    cap = deadline.iterations
    if cfg.plugin == "sqpmethod":
        per_call = 1 if deadline.seconds is not None else cap
        return replace(cfg, max_iter=per_call or cfg.max_iter)
    extra: dict[str, Any] = {}
    if cap is not None:
        extra[f"{cfg.plugin}.max_iter"] = cap
    if deadline.seconds is not None and cfg.plugin == "ipopt":
        extra[f"ipopt.max_{deadline.clock}_time"] = deadline.solver_share * deadline.seconds
    return replace(cfg, options={**cfg.options, **extra})


class OnlineNMPC:
    """Receding-horizon controller solving the problem's finite-horizon problem on line at every step.

    Parameters
    ----------
    problem
        Any problem whose ``step`` and ``rollout_cost`` run on CasADi symbols (:mod:`rhnc._xp`).
    solver
        A key of ``table``; with the suffix ``+jit`` the NLP's functions are compiled to C at construction
        (needs a C compiler).
    table
        The configurations by name (:data:`rhnc.baselines.nmpc.cartesian.SOLVERS`, ``..joint.SOLVERS``).
    tol
        Solver tolerance (IPOPT/fatrop ``tol``; SQP primal and dual tolerances).
    warm_start
        Start each solve from the previous solution shifted by one stage.
    deadline
        A per-step budget (see the module docstring); ``None``: solve to convergence.

    Attributes
    ----------
    failures, solves
        Solves the solver did not report as successful (their command is still applied), and all solves,
        since the last :meth:`reset`. A real-time iteration stops after its iterations by design and is not
        counted as failed for that.
    deadline_misses, fallbacks
        Steps that ended without a converged solution within the deadline, and those of them whose command
        came from the shifted previous plan.
    plan
        The commands ``(T, m)`` applied at the last step (``u_0`` the command), shifted by one stage the
        fallback of the next.
    """

    _what = "NMPC"  # the error messages' and the solver functions' names
    _prefix = "nmpc"

    def __init__(
        self,
        problem,
        solver: str,
        table: Mapping[str, SolverConfig],
        *,
        tol: float = 1e-8,
        warm_start: bool = True,
        deadline: Deadline | None = None,
    ):
        import casadi as ca

        key, jit = parse_solver(solver, table, self._what)
        self.config = cfg = _capped(table[key], deadline)
        self.problem, self.solver, self.tol, self.warm_start, self.deadline = problem, solver, tol, warm_start, deadline
        self.n, self.m, self.stages = problem.n, problem.m, problem.horizon
        self.u_max = problem.u_max
        self._t = tr = transcribe(problem, cfg)
        opts = solver_options(cfg, tol, tr, warm_start, problem, jit)
        self._nlp = ca.nlpsol(f"{self._prefix}_{key}".replace("-", "_"), cfg.plugin, tr.nlp, opts)
        # an iteration cap reached by design (the real-time iteration, a deadline's iterations) is no failure
        self._by_design = table[key].real_time or (deadline is not None and deadline.iterations is not None)
        self._stepwise = cfg.plugin == "sqpmethod" and deadline is not None and deadline.seconds is not None
        self._cap = (deadline.iterations if deadline else None) or table[key].max_iter or 100
        self._cost = cost_function(problem) if deadline is not None and deadline.seconds is not None else None
        # Constant arguments converted to CasADi matrices once (a NumPy conversion per call costs tens of us).
        self._const = {
            "lbx": ca.DM(tr.lbx),
            "ubx": ca.DM(tr.ubx),
            **({"lbg": ca.DM.zeros(tr.ng), "ubg": ca.DM.zeros(tr.ng)} if tr.ng else {}),
        }
        self.reset()

    def reset(self, plan: np.ndarray | None = None) -> None:
        """Forget the warm start and the counters (call between independent runs); the previous plan becomes
        ``plan`` ``(T, m)`` (default zero commands), the first fallback under a deadline."""
        self._guess: dict = {}
        self._last: tuple | None = None
        self.plan = np.zeros((self.stages, self.m)) if plan is None else np.array(plan, dtype=float)
        if self.plan.shape != (self.stages, self.m):
            raise InputError(f"plan must have shape ({self.stages}, {self.m}), got {self.plan.shape}")
        self.failures = self.solves = self.deadline_misses = self.fallbacks = 0

    def initial_guess(self, x0: np.ndarray, us: np.ndarray) -> dict:
        """The unknowns of the commands ``us`` ``(T, m)`` from ``x0`` (with their rollout for multiple shooting)."""
        us = np.clip(np.asarray(us, float), -self.u_max, self.u_max)
        return {"x0": self._t.unknowns(self.problem, x0, us)}

    def _call(self, x0: np.ndarray, guess: dict) -> tuple[np.ndarray, str, int]:
        """One solver call from ``guess``, its solution kept shifted as the next warm start: the commands, how
        it ended (``converged``, ``capped`` by design, ``timeout``, ``failed``) and its iterations."""
        sol = self._nlp(p=x0, **self._const, **guess)
        stats = self._nlp.stats()
        w, lam_x = sol["x"].full().ravel(), sol["lam_x"].full().ravel()
        t = self._t
        self._guess = {"x0": w[t.shift_w], "lam_x0": lam_x[t.shift_w]}
        self._iterate = {"x0": w, "lam_x0": lam_x}
        if t.ng:
            lam_g = sol["lam_g"].full().ravel()
            self._guess["lam_g0"], self._iterate["lam_g0"] = lam_g[t.shift_g], lam_g
        status = stats.get("return_status")
        if stats["success"] or status in self.config.accept:
            state = "converged"
        elif status == "Maximum_Iterations_Exceeded" and (self._by_design or self._stepwise):
            state = "capped"
        else:
            state = "timeout" if status in ("Maximum_WallTime_Exceeded", "Maximum_CpuTime_Exceeded") else "failed"
        return np.clip(w[t.u_index], -self.u_max, self.u_max), state, int(stats.get("iter_count", -1))

    def _timed(self, x0: np.ndarray, guess: dict) -> tuple[np.ndarray, str, int]:
        """A solve under the wall-time budget: the plan to apply, how it ended (``late``: after the budget,
        the shifted previous plan applied) and the iterations."""
        assert self.deadline is not None and self.deadline.seconds is not None and self._cost is not None
        clock = self.deadline.now
        budget, start, done = self.deadline.seconds, clock(), 0
        while True:  # one call, or for the SQP method one iteration per call, the clock read between
            t0 = clock()
            us, state, k = self._call(x0, guess)
            done += k
            if not self._stepwise or state in ("converged", "failed") or k == 0:
                break
            if done >= self._cap:
                state = "capped" if self._by_design else "failed"
                break
            now = clock()
            if now - start + (now - t0) > budget:  # the next iteration, as long as the last, would overrun
                state = "timeout"
                break
            guess = self._iterate
        shifted = np.concatenate([self.plan[1:], self.plan[-1:]])
        if clock() - start > budget:
            self.fallbacks += 1
            return shifted, "late", done
        if state != "timeout":
            return us, state, done
        if float(self._cost(x0, us.T)) <= float(self._cost(x0, shifted.T)):  # the best plan found so far
            return us, state, done
        self.fallbacks += 1
        return shifted, state, done

    def _solve(self, x0: np.ndarray, guess: dict) -> np.ndarray:
        if self._cost is None:
            us, state, iterations = self._call(x0, guess)
        else:
            us, state, iterations = self._timed(x0, guess)
            self.deadline_misses += state in ("timeout", "late")
        self.solves += 1
        self.failures += state == "failed"
        self.plan = us
        self._last = (x0, us, state in ("converged", "capped"), iterations)
        return us

    def _check(self, x) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n,):
            raise InputError(f"state must have shape ({self.n},), got {x.shape}")
        return x

    def _start(self, x: np.ndarray, warm: bool) -> dict:
        return self._guess if warm and self._guess else self.initial_guess(x, np.zeros((self.stages, self.m)))

    def solve(self, x0, *, us_guess: np.ndarray | None = None, warm: bool | None = None) -> Solution:
        """Solve from ``x0`` ``(n,)``: from the commands ``us_guess`` ``(T, m)`` if given, else warm-started
        (if ``warm``, default ``warm_start``) or from zero commands."""
        x0 = self._check(x0)
        guess = (
            self.initial_guess(x0, us_guess)
            if us_guess is not None
            else self._start(x0, self.warm_start if warm is None else warm)
        )
        self._solve(x0, guess)
        return self.last_solution()

    def last_solution(self) -> Solution:
        """The latest solve, its cost recomputed from its commands by the problem's ``rollout_cost``."""
        if self._last is None:
            raise InputError("no solve yet: call solve() or control() first")
        x0, us, success, iterations = self._last
        xs, _ = rollout(self.problem.step, lambda t, x: us[t], x0, self.stages)
        return Solution(
            us=us, xs=xs, cost=float(self.problem.rollout_cost(xs, us)), success=success, iterations=iterations
        )

    def control(self, x, stage: int = 0) -> np.ndarray:
        """The receding-horizon command: ``u_0`` of the problem solved from ``x`` ``(n,)`` (zero for a state with
        a non-finite component, as :class:`rhnc.policy.runtime.Controller` gives)."""
        x = self._check(x)
        if not np.all(np.isfinite(x)):
            return np.zeros(self.m)
        return self._solve(x, self._start(x, self.warm_start))[stage]

    __call__ = control
