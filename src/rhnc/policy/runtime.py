"""NumPy-only controller runtime: evaluates the trained stage networks without JAX.

>>> ctrl = load("planar.npz")              # doctest: +SKIP
>>> u = ctrl.control(x)                    # mu_0(x): the receding-horizon law
>>> u_t = ctrl.control(x, stage=t)         # mu_t(x): finite-horizon use

``x`` is one state ``(n,)`` or a batch ``(N, n)`` laid out as in
:mod:`rhnc.problems.cartesian`. Every command returned is finite and within ``[-U_j, U_j]``:
a state with a non-finite component gets the zero command (the safe choice for
an acceleration or jerk), and ``return_status=True`` reports which rows were valid.

A single state of ordinary size takes a short path (a few microseconds, see
``benchmarks/bench_deploy.py``) that folds the input scaling into ``W1``; it
differs from :func:`rhnc.policy.network.network` only by rounding. States whose scaled
components could reach the input clip, and batches, go through
:func:`rhnc.policy.network.network` itself.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from rhnc.config import TaskConfig
from rhnc.errors import InputError
from rhnc.policy.files import load_controller
from rhnc.policy.network import INPUT_CLIP, depth, input_map, network
from rhnc.policy.record import Trained
from rhnc.policy.residual import residual_output
from rhnc.problems.factory import input_angles

__all__ = ["Controller", "load"]


class Controller:
    """Stage networks evaluated with NumPy; build one with :meth:`from_trained` (or :func:`load` a file).

    Attributes
    ----------
    n, m
        State and command dimensions.
    u_max
        Bound ``U_j`` of each command component ``(m,)``.
    stages
        Number ``T`` of stage networks.
    hidden, depth
        Hidden units ``nu`` per stage network (a tuple, one per layer, when there are several) and the
        number of hidden layers.
    angles
        Leading state entries whose cos and sin the networks also see (:func:`rhnc.policy.network.input_map`).
    dt
        Control period [s] the controller was trained for.
    config
        The task config it was trained for.
    params, scale
        Stacked float64 weights ``W1 b1 .. W{L+1} b{L+1}`` and input scaling ``(T, n_in)`` (:mod:`rhnc.policy.network`).
    training
        The training record (steps, wall time, validation and reference costs, history).
    """

    def __init__(self, config: TaskConfig, params: dict, scale: np.ndarray, u_max: Any, training: dict | None = None):
        self.config = config
        self.training = dict(training or {})
        p = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in params.items()}
        self.params, self.scale = p, np.ascontiguousarray(scale, dtype=np.float64)
        self.depth = depth(p)
        widths = tuple(p[f"W{i}"].shape[1] for i in range(1, self.depth + 1))
        self.hidden = widths[0] if self.depth == 1 else widths
        self.angles = input_angles(config)
        self.stages, self.m = p["W1"].shape[0], p[f"W{self.depth + 1}"].shape[1]
        self.n = p["W1"].shape[2] - 2 * self.angles
        self.u_max = np.ascontiguousarray(np.broadcast_to(np.asarray(u_max, dtype=np.float64), (self.m,)))
        self.dt = float(self.config.dynamics.dt)
        self._single = (self.n,)
        self.residual = residual_output(config)  # None, or the law the networks correct (rhnc.policy.residual)
        # Short path: W1 @ (s * phi(x)) == (W1 * s) @ phi(x) while no scaled component reaches the clip,
        # which ||phi(x)|| <= INPUT_CLIP / max s guarantees (cos^2 + sin^2 = 1 adds the number of angles to
        # the squared norm); NaN and inf fail that test and take the long path (math.hypot neither overflows
        # nor warns, unlike x @ x).
        self._stage = [{k: v[t] for k, v in p.items()} for t in range(self.stages)]
        self._folded = [
            [(p["W1"][t] * self.scale[t], p["b1"][t])]
            + [(p[f"W{i}"][t], p[f"b{i}"][t]) for i in range(2, self.depth + 2)]
            for t in range(self.stages)
        ]
        self._limit = [
            math.sqrt(max((INPUT_CLIP / max(float(np.abs(s).max()), 1e-300)) ** 2 - self.angles, 0.0))
            for s in self.scale
        ]

    @classmethod
    def from_trained(cls, trained: Trained) -> Controller:
        """The controller of a :class:`~rhnc.policy.record.Trained` (from :func:`rhnc.training.trainer.train` or a file)."""
        return cls(trained.config, trained.params, trained.scale, trained.u_max, trained.training)

    def policy(self, t: int, x) -> np.ndarray:
        """``mu_t(x)``: the stage networks in turn, as :func:`rhnc.problems.rollout.rollout` calls a policy."""
        return self.control(x, stage=t)

    def control(self, x, stage: int = 0, *, return_status: bool = False):
        """Command ``mu_stage(x)``.

        Parameters
        ----------
        x
            State ``(n,)`` or batch ``(N, n)``.
        stage
            Stage network to use; 0 (the default) is the receding-horizon law.
        return_status
            Also return whether each state was finite (bool or ``(N,)``).

        Returns
        -------
        u : ndarray
            ``(m,)`` or ``(N, m)``, finite, ``|u_j| <= U_j``; zero for a state with a non-finite component.
        ok : bool or ndarray
            Only with ``return_status``: ``True`` where the state was finite.
        """
        if isinstance(stage, bool) or not isinstance(stage, (int, np.integer)) or not 0 <= stage < self.stages:
            raise InputError(f"stage must be in 0..{self.stages - 1}, got {stage}")
        x = np.asarray(x, dtype=np.float64)
        if x.shape == self._single and math.hypot(*x.tolist()) <= self._limit[stage]:
            *hidden, (w, b) = self._folded[stage]
            h = input_map(x, self.angles)
            for wi, bi in hidden:
                h = np.tanh(wi @ h + bi)
            u = self.u_max * np.tanh(w @ h + b)
            if self.residual is not None:
                u = self.residual(x, u)
            return (u, True) if return_status else u
        if x.shape[-1:] != self._single or x.ndim not in (1, 2):
            raise InputError(f"state must have shape ({self.n},) or (N, {self.n}), got {x.shape}")
        finite = np.isfinite(x)
        ok = finite.all(axis=-1)
        with np.errstate(over="ignore"):  # huge states overflow x * scale to inf, which the clip in network bounds
            u = network(self._stage[stage], self.scale[stage], np.where(finite, x, 0.0), self.u_max, self.angles)
        if self.residual is not None:
            u = self.residual(np.where(finite, x, 0.0), u)
        u = np.where(ok[..., None], u, 0.0)
        if x.ndim == 1:
            ok = bool(ok)
        return (u, ok) if return_status else u

    __call__ = control


def load(path: str | Path) -> Controller:
    """Load a controller file (see :mod:`rhnc.policy.files`) for NumPy evaluation."""
    return Controller.from_trained(load_controller(path))
