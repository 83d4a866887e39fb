"""Pick the array module of the inputs, so the same problem code runs under NumPy, JAX and CasADi.

Three kinds of arrays:

- NumPy arrays (and Python numbers): ``numpy``;
- JAX arrays and tracers: ``jax.numpy``;
- CasADi symbols, held as NumPy *object* arrays of CasADi scalars (``SX``/``MX`` entries; a bare ``SX``/``MX``
  counts too): :class:`CasadiNamespace`, which is NumPy itself (shapes, slicing, ``@``, ``concatenate``,
  ``reshape`` and the ufuncs work on object arrays entry by entry, through each entry's own ``cos``, ``sqrt``,
  ...) with the functions NumPy would evaluate to a Python ``bool`` (``maximum``, ``minimum``, ``where``,
  ``clip``) replaced by CasADi's symbolic ones. So a problem's ``step`` and ``rollout_cost`` build the CasADi
  expressions an NMPC solver needs (:mod:`rhnc.baselines.nmpc.transcription`) without a line of CasADi.

Neither JAX nor CasADi is imported here for NumPy inputs: a JAX or CasADi value can only exist once its
package is loaded.
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

__all__ = ["CasadiNamespace", "array_namespace", "is_casadi", "symbols"]


def _is_casadi_value(a: object) -> bool:
    return type(a).__module__.startswith("casadi")


def is_casadi(a: object) -> bool:
    """Whether ``a`` is a CasADi value or an object array of them (its first entry decides)."""
    if isinstance(a, np.ndarray):
        return a.dtype == object and a.size > 0 and _is_casadi_value(a.flat[0])
    return _is_casadi_value(a)


def _objects(a):
    """``a`` as NumPy takes it: a bare CasADi scalar becomes a 0-d object array (NumPy would convert it)."""
    if _is_casadi_value(a):
        box = np.empty((), dtype=object)
        box[()] = a
        return box
    return a


def _entrywise(f):
    def g(*args, **kwargs):
        return f(*(_objects(a) for a in args), **kwargs)

    return g


class CasadiNamespace:
    """NumPy on object arrays of CasADi scalars, with CasADi's symbolic ``fmax``, ``fmin`` and ``if_else``.

    Every attribute not defined here is NumPy's (a ufunc wrapped so that a bare CasADi scalar is taken as
    one entry).
    """

    def __init__(self, ca: Any):
        self._ca = ca
        self.maximum = _entrywise(np.frompyfunc(ca.fmax, 2, 1))
        self.minimum = _entrywise(np.frompyfunc(ca.fmin, 2, 1))
        self.where = _entrywise(np.frompyfunc(ca.if_else, 3, 1))

    def to_casadi(self, a):
        """The object array ``a`` as one CasADi matrix (a 1-D array as a column)."""
        a = np.asarray(a, dtype=object)
        rows = a.reshape(-1, 1) if a.ndim < 2 else a
        return self._ca.vertcat(*[self._ca.horzcat(*row) for row in rows])

    def clip(self, a, lo, hi):
        """``min(max(a, lo), hi)`` entry by entry."""
        return self.minimum(self.maximum(a, lo), hi)

    def __getattr__(self, name: str):
        f = getattr(np, name)
        return _entrywise(f) if isinstance(f, np.ufunc) else f


_CASADI: list[CasadiNamespace] = []  # built once, at the first CasADi input


def array_namespace(*arrays: object) -> Any:
    """``jax.numpy`` if any input is a JAX array or tracer, :class:`CasadiNamespace` if any is a CasADi value
    (or an object array of them), else ``numpy``."""
    for a in arrays:
        if type(a).__module__.startswith("jax"):
            return sys.modules["jax.numpy"]  # loaded with JAX, which made ``a``
        if is_casadi(a):
            if not _CASADI:
                _CASADI.append(CasadiNamespace(sys.modules["casadi"]))
            return _CASADI[0]
    return np


def symbols(name: str, size: int) -> tuple[Any, np.ndarray]:
    """A CasADi ``SX`` column of ``size`` symbols and the same as a NumPy object array ``(size,)`` of its entries
    (what the problems' NumPy code runs on)."""
    import casadi as ca

    s = ca.SX.sym(name, size)
    return s, np.array([s[i] for i in range(size)], dtype=object)
