"""Online nonlinear MPC (the classical receding horizon) and the exact finite-horizon optimum, with CasADi.

At every control step the finite-horizon problem the networks are trained on
is solved from the current state ``x``::

    min_{u_0..u_{T-1}}  sum_{t<T} c(u_t) + ||x_{t+1}||^2_{W_{t+1}}
    s.t.  x_{t+1} = A x_t - B u_t,  x_0 = x,  |u_t,j| <= U_j

with the :class:`~rhnc.problems.cartesian.CartesianProblem`'s own ``A``, ``B``, weights, ``c(u)``
(built by :func:`rhnc.problems.costs.control_cost` itself, evaluated on CasADi symbols)
and bound, and ``u_0`` is applied. The target predictor enters, as for the
networks, through the state ``x`` the closed loop forms (``hold``: target
velocity zero), the error dynamics being the same for both predictors
(:mod:`rhnc.problems.cartesian`). The problem is convex (``c`` convex, linear
dynamics, quadratic state cost, box bounds), so every local solution is the
global one. The transcription is the one of every problem
(:mod:`rhnc.baselines.nmpc.transcription`: ``single`` shooting, the states
eliminated through the dynamics, or ``multiple`` shooting, stage by stage), and
so is the controller (:class:`rhnc.baselines.nmpc.online.OnlineNMPC`: warm
starts from the shifted solution, per-step deadlines); :data:`SOLVERS` lists
the configurations surveyed on this problem. The joint-space problem has its
own in :mod:`rhnc.baselines.nmpc.joint`, whose :class:`JointNMPC` and
:func:`joint_optimum` are re-exported here.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rhnc.baselines.nmpc.joint import JointNMPC, joint_optimum
from rhnc.baselines.nmpc.online import Deadline, OnlineNMPC, Solution
from rhnc.baselines.nmpc.transcription import SolverConfig
from rhnc.problems.cartesian import CartesianProblem

__all__ = ["SOLVERS", "NMPC", "Deadline", "Optimum", "Solution", "optimum", "JointNMPC", "joint_optimum"]

SOLVERS: dict[str, SolverConfig] = {
    "ipopt": SolverConfig("ipopt", None, "single"),
    "ipopt-shooting": SolverConfig("ipopt", None, "multiple"),
    "fatrop": SolverConfig("fatrop", None, "multiple"),
    "sqp-qrqp": SolverConfig("sqpmethod", "qrqp", "single"),
    "sqp-qpoases": SolverConfig("sqpmethod", "qpoases", "single"),
    "sqp-osqp": SolverConfig("sqpmethod", "osqp", "single", qp_tol=0.01),
    "sqp-hpipm": SolverConfig(
        "sqpmethod", "hpipm", "multiple", qp_options={"warm_start": 1, "iter_max": 100}, qp_tol=0.01
    ),
}


class NMPC(OnlineNMPC):
    """Receding-horizon controller that solves the finite-horizon problem on line at every step.

    Parameters
    ----------
    problem
        The task's :class:`~rhnc.problems.cartesian.CartesianProblem` (dynamics, cost, bound, horizon).
    solver
        A key of :data:`SOLVERS`; with the suffix ``+jit`` the NLP's functions
        (cost, gradient, Hessian) are compiled to C at construction (needs a C compiler).
    tol
        Solver tolerance (IPOPT ``tol``; SQP primal and dual tolerances).
    warm_start
        Start each solve from the previous solution shifted by one stage.
    deadline
        A per-step budget (:class:`~rhnc.baselines.nmpc.online.Deadline`); ``None``: solve to convergence.
        ``NMPC(problem, "sqp-hpipm", deadline=Deadline(iterations=1))`` is the real-time iteration.

    Attributes
    ----------
    failures, solves, deadline_misses, fallbacks
        As :class:`~rhnc.baselines.nmpc.online.OnlineNMPC`'s.

    Examples
    --------
    >>> ctrl = NMPC(build_problem(cfg), "sqp-qrqp")     # doctest: +SKIP
    >>> run = simulate(ctrl, arm, cfg, target)          # doctest: +SKIP
    """

    def __init__(
        self,
        problem: CartesianProblem,
        solver: str = "sqp-qrqp",
        *,
        tol: float = 1e-8,
        warm_start: bool = True,
        deadline: Deadline | None = None,
    ):
        super().__init__(problem, solver, SOLVERS, tol=tol, warm_start=warm_start, deadline=deadline)


@dataclass(frozen=True)
class Optimum:
    """Exact finite-horizon optima from ``N`` initial states: costs ``(N,)``, commands ``(N, T, m)``."""

    cost: np.ndarray
    us: np.ndarray
    success: np.ndarray


def optimum(problem: CartesianProblem, x0: np.ndarray, *, tol: float = 1e-10) -> Optimum:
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
