"""The Riccati baseline: the exact optimum of the linear-quadratic problem (:mod:`rhnc.problems.riccati`).

The problems use it as their reference law and input scaling, so it lives below them; the baselines
re-export it here, where the other baselines are.
"""

from rhnc.problems.riccati import LQSolution, lq_from_problem, riccati

__all__ = ["LQSolution", "riccati", "lq_from_problem"]
