"""Draws uniform in a ball: the one sampler of the problems' training states and of the generated targets.

The training laws (:meth:`rhnc.problems.cartesian.CartesianProblem.sample_x0`,
:meth:`rhnc.problems.joint.JointProblem.sample_x0`) draw velocities and accelerations in a ball from a JAX
key, traceably; the target motions (:mod:`rhnc.online.targets`) draw points in the workspace ball from a
NumPy generator, and must not load JAX. Both go through :func:`uniform_in_ball`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from rhnc._xp import array_namespace

__all__ = ["uniform_in_ball"]


def uniform_in_ball(source, count: int, dim: int, radius=1.0):
    """``(count, dim)`` points uniform in the ball of ``radius`` about the origin.

    Parameters
    ----------
    source
        A :class:`numpy.random.Generator` (the radii ``(count, 1)`` are drawn first, then the directions
        ``(count, dim)``), or a JAX PRNG key (the directions from the key, the radii from
        ``fold_in(key, 1)``; traceable).
    count, dim
        Number of points and dimension.
    radius
        The ball's radius (a number, or an array broadcasting against ``(count, 1)``).

    Returns
    -------
    array
        NumPy for a generator, JAX for a key: ``(radius u^(1/dim)) d / |d|`` with ``u`` uniform in
        ``[0, 1)`` and ``d`` standard normal.
    """
    u: Any
    d: Any
    if isinstance(source, np.random.Generator):
        u = source.uniform(size=(count, 1))
        d = source.normal(size=(count, dim))
    else:
        import jax  # only for a key: the NumPy callers (generated targets) must not load JAX

        d = jax.random.normal(source, (count, dim))
        u = jax.random.uniform(jax.random.fold_in(source, 1), (count, 1))
    xp = array_namespace(d)
    return (radius * u ** (1.0 / dim)) * (d / xp.linalg.norm(d, axis=1, keepdims=True))
