"""NumPy-only controller runtime: evaluates the trained stage networks without JAX.

>>> ctrl = load("planar.npz")              # doctest: +SKIP
>>> u = ctrl.control(x)                    # mu_0(x): the receding-horizon law
>>> u_t = ctrl.control(x, stage=t)         # mu_t(x): finite-horizon use

``x`` is one state ``(n,)`` or a batch ``(N, n)`` laid out as in
:mod:`rhnc.problem`. Every command returned is finite and within ``[-U, U]``:
a state with a non-finite component gets the zero command (the safe choice for
an acceleration or jerk), and ``return_status=True`` reports which rows were valid.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .errors import InputError
from .io import ControllerData, load_controller
from .policy import mlp

__all__ = ["Controller", "load"]


class Controller:
    """The stage networks of a controller file, evaluated with NumPy.

    Attributes
    ----------
    n, m
        State and command dimensions.
    u_max
        Bound ``U`` on every command component.
    stages
        Number ``T`` of stage networks.
    config
        The task config it was trained for.
    """

    def __init__(self, data: ControllerData):
        self.config = data.config
        self.training = data.training
        p = {k: np.ascontiguousarray(v, dtype=np.float64) for k, v in data.params.items()}
        self._stages = [(p["W1"][t], p["b1"][t], p["W2"][t], p["b2"][t], np.asarray(data.scale[t], np.float64))
                        for t in range(p["W1"].shape[0])]
        self.params, self.scale = p, np.asarray(data.scale, np.float64)
        self.stages, self.hidden = p["W1"].shape[0], p["W1"].shape[1]
        self.n, self.m = p["W1"].shape[2], p["W2"].shape[1]
        self.u_max = float(self.config.bounds.u_max)
        self.dt = float(self.config.dynamics.dt)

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
            ``(m,)`` or ``(N, m)``, finite, ``|u_j| <= U``.
        """
        if not 0 <= stage < self.stages:
            raise InputError(f"stage must be in 0..{self.stages - 1}, got {stage}")
        x = np.asarray(x, dtype=np.float64)
        if x.shape[-1:] != (self.n,) or x.ndim not in (1, 2):
            raise InputError(f"state must have shape ({self.n},) or (N, {self.n}), got {x.shape}")
        ok = np.isfinite(x).all(axis=-1)
        if np.all(ok):
            u = mlp(*self._stages[stage][:4], self._stages[stage][4], x, self.u_max)
        else:
            u = mlp(*self._stages[stage][:4], self._stages[stage][4], np.where(np.isfinite(x), x, 0.0), self.u_max)
            u = np.where(ok[..., None], u, 0.0)
        return (u, ok) if return_status else u

    __call__ = control


def load(path: str | Path) -> Controller:
    """Load a controller file (see :mod:`rhnc.io`) for NumPy evaluation."""
    return Controller(load_controller(path))
