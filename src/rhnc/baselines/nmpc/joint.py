"""Online joint-space NMPC and the exact per-sample optimum of the joint-space problem, with CasADi.

The problem is the one the joint-space networks are trained on
(:class:`rhnc.problems.joint.JointProblem`): ``nq`` joint velocity commands
``|u_j| <= U_j`` to velocity servos with lag ``tau`` (integrated exactly over
a step), the target predicted at constant velocity (``p_t = p + t dt w``), and
the cost, a sum of squares::

    J = sum_{t<T} [ q_e ||e_{t+1}||^2 + r sum_j (u_tj / U_j)^2 + q_post ||q_{t+1} - q_home||^2
                    + q_lim B(q_{t+1}) ] + terminal_e ||e_T||^2,     e_t = p_t - f(q_t),

with ``B`` the squared ramp barrier on the joint limits and the arm's coupled
rows (iCub's shoulder cables) and ``f`` the forward kinematics. The NLP is the
problem's own ``step`` and ``rollout_cost`` evaluated on CasADi symbols
(:mod:`rhnc.baselines.nmpc.transcription`, the kinematics those of
:func:`rhnc.arms.chain.chain_of`); the state ``x = (q, qd, e, w)`` is the
parameter of every solve.

The online controller solves exactly this problem, the limits entering through
the barrier as for the networks (no hard joint constraints: the costs then
compare, and the closed loop's joint-limit guard stays the last line of
defence); only the command bound is a hard constraint. The dynamics are linear
in ``(q, qd, u)``, the forward kinematics make the cost non-convex.

Transcriptions: ``single`` shooting (the ``T nq`` commands are the unknowns,
bounds only) and ``multiple`` shooting (unknowns ``(x_0, u_0, x_1, ..., x_T)``
ordered stage by stage with the dynamics as equality constraints, the
structure fatrop and hpipm exploit). Hessians: ``exact`` or ``gauss-newton``
(``2 J_r^T J_r`` of the problem's residuals ``r``, ``J = ||r||^2``, positive
semidefinite and free of the kinematics' second derivatives in the cost).
:data:`SOLVERS` lists the configurations surveyed; ``rti-*`` stop after one
SQP iteration per control step (the real-time iteration: the solution is
refined along the closed loop instead of converged at every step).

Every solve is warm-started from the previous solution shifted by one stage
(primal and dual values), the last stage repeated; a per-step deadline is a
:class:`~rhnc.baselines.nmpc.online.Deadline` (:mod:`rhnc.baselines.nmpc.online`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rhnc.baselines.nmpc.online import Deadline, OnlineNMPC, plan_cost
from rhnc.baselines.nmpc.transcription import SolverConfig

__all__ = ["SOLVERS", "JointNMPC", "JointOptimum", "joint_optimum"]


def _sqp(qp: str, form: str, hessian: str = "gauss-newton", max_iter: int | None = None) -> SolverConfig:
    """An SQP configuration; sqpmethod stops with "search direction too small" when the step underflows at a
    converged point (the Gauss-Newton steps near a solution with nonzero residuals)."""
    tuning: dict = {
        # hpipm's warm start and tight residual targets each made a step 10-20x slower here: the SQP's
        # tolerance decides
        "hpipm": {"qp_options": {"mode": "robust", "warm_start": 0, "iter_max": 50}, "stages": True},
        "osqp": {"qp_options": {"max_iter": 4000}, "qp_tol": 1.0},
    }.get(qp, {})
    return SolverConfig(
        "sqpmethod",
        qp,
        form,
        hessian,
        max_iter,
        options={"error_on_fail": False},
        accept=("Search_Direction_Becomes_Too_Small",),
        **tuning,
    )


_CAP = 500  # IPOPT's and fatrop's iteration cap
SOLVERS: dict[str, SolverConfig] = {
    "ipopt": SolverConfig("ipopt", None, "single", options={"ipopt.max_iter": _CAP}),
    "ipopt-ms": SolverConfig("ipopt", None, "multiple", options={"ipopt.max_iter": _CAP}),
    "ipopt-gn-ms": SolverConfig("ipopt", None, "multiple", "gauss-newton", options={"ipopt.max_iter": _CAP}),
    "fatrop": SolverConfig("fatrop", None, "multiple", options={"fatrop.max_iter": _CAP}),
    "sqp-qrqp": _sqp("qrqp", "multiple"),
    "sqp-osqp": _sqp("osqp", "multiple"),
    "sqp-hpipm": _sqp("hpipm", "multiple"),
    # qpOASES is a dense active-set solver: the condensed problem (T nq commands, bounds only) suits it; on the
    # stage-wise one a single step of the iCub arm took about a minute here
    "sqp-qpoases": _sqp("qpoases", "single", "exact"),
    "rti-qrqp": _sqp("qrqp", "multiple", max_iter=1),
    "rti-hpipm": _sqp("hpipm", "multiple", max_iter=1),
}


class JointNMPC(OnlineNMPC):
    """Receding-horizon controller solving the joint-space finite-horizon problem on line at every step.

    Parameters
    ----------
    problem
        The task's joint-space problem (:func:`rhnc.problems.joint.build_joint_problem`).
    solver
        A key of :data:`SOLVERS`; with the suffix ``+jit`` the NLP's functions are compiled to C at
        construction (needs a C compiler; a minute or so for the 7-DOF arm).
    tol
        Solver tolerance (IPOPT/fatrop ``tol``; SQP primal and dual tolerances).
    warm_start
        Start each solve from the previous solution shifted by one stage.
    deadline
        A per-step budget (:class:`~rhnc.baselines.nmpc.online.Deadline`); ``None``: solve to convergence.

    Attributes
    ----------
    failures, solves, deadline_misses, fallbacks
        As :class:`~rhnc.baselines.nmpc.online.OnlineNMPC`'s; a real-time iteration (``rti-*``) stops after
        one iteration by design and is not counted as failed for that.

    Examples
    --------
    >>> ctrl = JointNMPC(build_joint_problem(cfg), "fatrop")        # doctest: +SKIP
    >>> u = ctrl.control(x)                                         # doctest: +SKIP
    """

    _what = "joint NMPC"
    _prefix = "jnmpc"

    def __init__(
        self,
        problem,
        solver: str = "fatrop",
        *,
        tol: float = 1e-8,
        warm_start: bool = True,
        deadline: Deadline | None = None,
    ):
        super().__init__(problem, solver, SOLVERS, tol=tol, warm_start=warm_start, deadline=deadline)


@dataclass(frozen=True)
class JointOptimum:
    """Per-sample optima from ``N`` states: costs ``(N,)``, commands ``(N, T, nq)``, success ``(N,)`` and which
    start gave the best (``(N,)``, an index into the starts; success: some solve from that state converged)."""

    cost: np.ndarray
    us: np.ndarray
    success: np.ndarray
    best_start: np.ndarray


def joint_optimum(
    problem,
    x0: np.ndarray,
    starts: dict[str, np.ndarray] | None = None,
    *,
    tol: float = 1e-10,
    solver: str = "ipopt-ms",
) -> JointOptimum:
    """The per-sample optimum of the joint-space problem from each ``x0`` ``(N, n)``, best of several starts.

    IPOPT over the whole command sequence (multiple shooting, exact Hessian) to tolerance ``tol``, from
    zero commands and from each entry of ``starts`` (name -> commands ``(N, T, nq)``, for example the
    networks' own rollout: the optimum is then never worse than it). Each start's solution is scored by
    the problem's ``rollout_cost``; the start commands themselves are candidates too, so a start the solver
    could only make worse is kept as it is.
    """
    x0 = np.atleast_2d(np.asarray(x0, dtype=float))
    N, T, nq = len(x0), problem.horizon, problem.nq
    guesses = {"zero": np.zeros((N, T, nq)), **(starts or {})}
    ctrl = JointNMPC(problem, solver, tol=tol, warm_start=False)
    best_j, best_u = np.full(N, np.inf), np.zeros((N, T, nq))
    ok, which = np.zeros(N, bool), np.zeros(N, int)
    for k, us_all in enumerate(guesses.values()):
        for i in range(N):
            cands = [(plan_cost(problem, x0[i], np.clip(us_all[i], -ctrl.u_max, ctrl.u_max)), us_all[i])]
            sol = ctrl.solve(x0[i], us_guess=us_all[i])
            cands.append((sol.cost, sol.us))
            ok[i] |= sol.success
            for j, us in cands:
                if j < best_j[i]:
                    best_j[i], best_u[i], which[i] = j, us, k
    return JointOptimum(cost=best_j, us=best_u, success=ok, best_start=which)
