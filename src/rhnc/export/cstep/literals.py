"""C literals and initialisers of the step's sources (``HUGE_VAL`` for the infinite bounds of an arm without
speed limits).
"""

from __future__ import annotations

import math

import numpy as np

from rhnc.export.c_code import literal

__all__ = ["arr", "lit"]


def lit(v: float, T: str) -> str:
    """The C literal of ``v`` in ``T`` (``"double"`` or ``"float"``), infinities as ``HUGE_VAL``/``HUGE_VALF``."""
    if math.isinf(v):
        return ("" if v > 0 else "-") + ("HUGE_VALF" if T == "float" else "HUGE_VAL")
    return literal(float(v), T)


def arr(a, T: str) -> str:
    """Brace initialiser of a 1-D or 2-D array (nested braces, on one line)."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 1:
        return "{" + ", ".join(lit(v, T) for v in a) + "}"
    return "{" + ", ".join(arr(r, T) for r in a) + "}"
