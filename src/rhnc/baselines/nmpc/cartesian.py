"""Online nonlinear MPC (the classical receding horizon) and the exact finite-horizon optimum, with CasADi.

At every control step the finite-horizon problem the networks are trained on
is solved from the current state ``x``::

    min_{u_0..u_{T-1}}  sum_{t<T} c(u_t) + ||x_{t+1}||^2_{W_{t+1}}
    s.t.  x_{t+1} = A x_t - B u_t,  x_0 = x,  |u_t,j| <= U_j

with the :class:`~rhnc.problems.cartesian.Problem`'s own ``A``, ``B``, weights, ``c(u)``
(built by :func:`rhnc.problems.costs.control_cost` itself, evaluated on CasADi symbols)
and bound, and ``u_0`` is applied. The target predictor enters, as for the
networks, through the state ``x`` the closed loop forms (``hold``: target
velocity zero), the error dynamics being the same for both predictors
(:mod:`rhnc.problems.cartesian`). The problem is convex (``c`` convex, linear
dynamics, quadratic state cost, box bounds), so every local solution is the
global one. Two transcriptions:

- ``condensed``: the commands are the only unknowns (``T m`` of them, bounds
  only), the states eliminated through the linear dynamics;
- ``shooting``: unknowns ``(x_0, u_0, x_1, u_1, ..., x_T)`` stage by stage with
  the dynamics as equality constraints, the sparse stage structure that
  fatrop and hpipm exploit.

:data:`SOLVERS` lists the configurations (solver, QP solver, transcription).
Each step is warm-started from the previous solution shifted by one stage
(primal and dual values), the last stage repeated.

The joint-space problem (forward kinematics inside the cost) has its own
transcriptions and solver survey in :mod:`rhnc.baselines.nmpc.joint`, whose
:class:`JointNMPC` and :func:`joint_optimum` are re-exported here.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from rhnc.baselines.nmpc.joint import JointNMPC, joint_optimum
from rhnc.baselines.nmpc.warm import IPOPT_WARM, WarmStarts
from rhnc.errors import InputError
from rhnc.problems.cartesian import Problem
from rhnc.problems.rollout import rollout

__all__ = ["SOLVERS", "NMPC", "Optimum", "optimum", "JointNMPC", "joint_optimum"]

# name -> (CasADi nlpsol plugin, QP solver of the SQP method, transcription)
SOLVERS: dict[str, tuple[str, str | None, str]] = {
    "ipopt": ("ipopt", None, "condensed"),
    "ipopt-shooting": ("ipopt", None, "shooting"),
    "fatrop": ("fatrop", None, "shooting"),
    "sqp-qrqp": ("sqpmethod", "qrqp", "condensed"),
    "sqp-qpoases": ("sqpmethod", "qpoases", "condensed"),
    "sqp-osqp": ("sqpmethod", "osqp", "condensed"),
    "sqp-hpipm": ("sqpmethod", "hpipm", "shooting"),
}


def _symbols(ca, name: str, size: int) -> tuple[Any, np.ndarray]:
    """A CasADi symbol vector and the same as a NumPy object array, so rhnc's NumPy cost code runs on it."""
    s = ca.SX.sym(name, size)
    return s, np.array([s[i] for i in range(size)], dtype=object)


def _transcribe(problem: Problem, form: str):
    """The NLP (``x``, ``p``, ``f``, ``g``), bounds, equality flags and warm-start shift permutations."""
    import casadi as ca

    T, n, m = problem.horizon, problem.n, problem.m
    U = np.broadcast_to(np.asarray(problem.u_max, dtype=float), (m,))  # one bound per command component
    p, x0 = _symbols(ca, "x0", n)
    if form == "condensed":
        w, u = _symbols(ca, "u", T * m)
        us = u.reshape(T, m)
        xs, _ = rollout(problem.step, lambda t, x: us[t], x0, T)
        f = problem.rollout_cost(xs, us)
        lbx, ubx = np.tile(-U, T), np.tile(U, T)
        blocks = np.arange(T * m).reshape(T, m)
        shift_w = np.concatenate([blocks[1:], blocks[-1:]]).ravel()
        return {"x": w, "p": p, "f": f, "g": ca.SX(0, 1)}, lbx, ubx, [], shift_w, np.zeros(0, int)
    # Shooting, ordered stage by stage as fatrop's structure detection wants: variables
    # x_0, u_0, x_1, ..., x_T; constraints per stage the dynamics gap, with x_0 = p at stage 0.
    xsym, ex = _symbols(ca, "x", (T + 1) * n)
    usym, eu = _symbols(ca, "u", T * m)
    xs, us = ex.reshape(T + 1, n), eu.reshape(T, m)
    parts: list = []
    gaps: list = []
    lo: list[float] = []
    hi: list[float] = []
    for t in range(T):
        parts += [xsym[t * n : (t + 1) * n], usym[t * m : (t + 1) * m]]
        lo += [-np.inf] * n + list(-U)
        hi += [np.inf] * n + list(U)
        gaps.append(ca.vertcat(*(xs[t + 1] - problem.step(xs[t], us[t]))))
        if t == 0:
            gaps.append(ca.vertcat(*(xs[0] - x0)))
    parts.append(xsym[T * n :])
    lo += [-np.inf] * n
    hi += [np.inf] * n
    f = problem.rollout_cost(xs, us)
    stage = n + m
    vblocks = np.arange(T * stage).reshape(T, stage)
    shift_w = np.concatenate([vblocks[1:].ravel(), vblocks[-1], T * stage + np.arange(n)])
    # Constraint rows: [gap_0, init, gap_1, ..., gap_{T-1}] (n each).
    gap_rows = [np.arange(n)] + [2 * n + t * n + np.arange(n) for t in range(T - 1)]
    shifted = gap_rows[1:] + gap_rows[-1:]
    shift_g = np.concatenate([shifted[0], n + np.arange(n), *shifted[1:]])
    nlp = {"x": ca.vertcat(*parts), "p": p, "f": f, "g": ca.vertcat(*gaps)}
    return nlp, np.array(lo), np.array(hi), [True] * ((T + 1) * n), shift_w, shift_g


def _options(solver: str, tol: float, equality: list, warm: bool) -> dict:
    """Quiet, tolerance-``tol`` options of a :data:`SOLVERS` entry."""
    plugin, qp, _ = SOLVERS[solver]
    if plugin == "ipopt":
        opts: dict[str, Any] = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": tol}
        if warm:
            opts.update(IPOPT_WARM)
        return opts
    if plugin == "fatrop":
        return {
            "print_time": False,
            "structure_detection": "auto",
            "equality": equality,
            "fatrop.print_level": 0,
            "fatrop.tol": tol,
        }
    assert qp is not None  # the SQP entries name their QP solver
    by_qp: dict[str, dict[str, Any]] = {
        "qrqp": {"print_iter": False, "print_header": False, "print_info": False},
        "qpoases": {"printLevel": "none"},
        "osqp": {"osqp": {"verbose": False, "eps_abs": 0.01 * tol, "eps_rel": 0.01 * tol, "polish": True}},
        "hpipm": {
            "hpipm": {
                "res_g_max": 0.01 * tol,
                "res_b_max": 0.01 * tol,
                "res_d_max": 0.01 * tol,
                "res_m_max": 0.01 * tol,
                "warm_start": 1,
                "iter_max": 100,
            }
        },
    }
    qp_opts = by_qp[qp]
    return {
        "print_time": False,
        "print_header": False,
        "print_iteration": False,
        "print_status": False,
        "qpsol": qp,
        "qpsol_options": {**qp_opts, "error_on_fail": False},
        "tol_pr": tol,
        "tol_du": tol,
        "max_iter": 100,
    }


@dataclass(frozen=True)
class Solution:
    """One finite-horizon solve: commands ``(T, m)``, states ``(T+1, n)``, cost and solver record."""

    us: np.ndarray
    xs: np.ndarray
    cost: float
    success: bool
    iterations: int


def _parse(solver: str) -> tuple[str, bool]:
    """``"name"`` or ``"name+jit"`` -> (:data:`SOLVERS` key, jit)."""
    key, jit = (solver[:-4], True) if solver.endswith("+jit") else (solver, False)
    if key not in SOLVERS:
        raise InputError(f"unknown NMPC solver {solver!r}; allowed: {', '.join(SOLVERS)} (each also with '+jit')")
    return key, jit


class NMPC(WarmStarts):
    """Receding-horizon controller that solves the finite-horizon problem on line at every step.

    Parameters
    ----------
    problem
        The task's :class:`~rhnc.problems.cartesian.Problem` (dynamics, cost, bound, horizon).
    solver
        A key of :data:`SOLVERS`; with the suffix ``+jit`` the NLP's functions
        (cost, gradient, Hessian) are compiled to C at construction (needs a C compiler).
    tol
        Solver tolerance (IPOPT ``tol``; SQP primal and dual tolerances).
    warm_start
        Start each solve from the previous solution shifted by one stage.

    Attributes
    ----------
    failures, solves
        Solves the solver did not report as successful (their command is still
        applied), and all solves, since the last :meth:`reset`.

    Examples
    --------
    >>> ctrl = NMPC(build_problem(cfg), "sqp-qrqp")     # doctest: +SKIP
    >>> run = simulate(ctrl, arm, cfg, target)          # doctest: +SKIP
    """

    def __init__(self, problem: Problem, solver: str = "sqp-qrqp", *, tol: float = 1e-8, warm_start: bool = True):
        import casadi as ca

        key, jit = _parse(solver)
        plugin, _, form = SOLVERS[key]
        self.problem, self.solver, self.tol, self.warm_start = problem, solver, tol, warm_start
        self.n, self.m, self.u_max, self.stages = problem.n, problem.m, problem.u_max, problem.horizon
        nlp, lbx, ubx, equality, self._shift_w, self._shift_g = _transcribe(problem, form)
        opts = _options(key, tol, equality, warm_start)
        if jit:
            opts.update({"jit": True, "compiler": "shell", "jit_options": {"flags": ["-O2"], "verbose": False}})
        self._nlp = ca.nlpsol(f"nmpc_{key}".replace("-", "_"), plugin, nlp, opts)
        # The constant arguments are converted to CasADi matrices once: converting NumPy arrays on every call
        # costs tens of microseconds each, a fair share of a warm-started solve.
        ng = nlp["g"].shape[0]
        self._const = {
            "lbx": ca.DM(lbx),
            "ubx": ca.DM(ubx),
            **({"lbg": ca.DM.zeros(ng), "ubg": ca.DM.zeros(ng)} if ng else {}),
        }
        self._ng, self._form = ng, form
        self.reset()

    def _commands(self, w: np.ndarray) -> np.ndarray:
        T, n, m = self.stages, self.n, self.m
        if self._form == "condensed":
            return w.reshape(T, m)
        return w[: T * (n + m)].reshape(T, n + m)[:, n:]

    def _solve(self, x0: np.ndarray, warm: bool) -> np.ndarray:
        """Solve from ``x0``; keep the shifted solution for the next warm start; return the commands ``(T, m)``."""
        sol = self._nlp(p=x0, **self._const, **(self._guess if warm else {}))
        stats = self._nlp.stats()
        w = sol["x"].full().ravel()
        self._guess = {"x0": w[self._shift_w], "lam_x0": sol["lam_x"].full().ravel()[self._shift_w]}
        if self._ng:
            self._guess["lam_g0"] = sol["lam_g"].full().ravel()[self._shift_g]
        success = bool(stats["success"])
        self.solves += 1
        self.failures += not success
        us = np.clip(self._commands(w), -self.u_max, self.u_max)
        self._last = (x0, us, success, int(stats.get("iter_count", -1)))
        return us

    def solve(self, x0: np.ndarray, *, warm: bool | None = None) -> Solution:
        """Solve the finite-horizon problem from ``x0`` ``(n,)`` (warm-started if ``warm``, default ``warm_start``)."""
        x0 = np.asarray(x0, dtype=float)
        if x0.shape != (self.n,):
            raise InputError(f"state must have shape ({self.n},), got {x0.shape}")
        self._solve(x0, self.warm_start if warm is None else warm)
        return self.last_solution()

    def last_solution(self) -> Solution:
        """The latest solve, its cost recomputed from the commands by :meth:`rhnc.problems.cartesian.Problem.rollout_cost`."""
        if self._last is None:
            raise InputError("no solve yet: call solve() or control() first")
        x0, us, success, iterations = self._last
        xs, _ = rollout(self.problem.step, lambda t, x: us[t], x0, self.stages)
        return Solution(
            us=us, xs=xs, cost=float(self.problem.rollout_cost(xs, us)), success=success, iterations=iterations
        )

    def control(self, x, stage: int = 0) -> np.ndarray:
        """The receding-horizon command: ``u_0`` of the problem solved from ``x`` ``(n,)``.

        A state with a non-finite component gets the zero command, as in
        :class:`rhnc.policy.runtime.Controller`.
        """
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n,):
            raise InputError(f"state must have shape ({self.n},), got {x.shape}")
        if not np.all(np.isfinite(x)):
            return np.zeros(self.m)
        return self._solve(x, self.warm_start)[stage]

    __call__ = control


@dataclass(frozen=True)
class Optimum:
    """Exact finite-horizon optima from ``N`` initial states: costs ``(N,)``, commands ``(N, T, m)``."""

    cost: np.ndarray
    us: np.ndarray
    success: np.ndarray


def optimum(problem: Problem, x0: np.ndarray, *, tol: float = 1e-10) -> Optimum:
    """The exact optimum of the finite-horizon problem from each ``x0`` ``(N, n)`` (IPOPT, cold start).

    IPOPT solves the condensed problem over the whole command sequence to
    tolerance ``tol``; the problem is convex, so this is the global optimum.
    """
    solver = NMPC(problem, "ipopt", tol=tol, warm_start=False)
    sols = [solver.solve(x) for x in np.atleast_2d(np.asarray(x0, dtype=float))]
    return Optimum(
        cost=np.array([s.cost for s in sols]),
        us=np.stack([s.us for s in sols]),
        success=np.array([s.success for s in sols]),
    )
