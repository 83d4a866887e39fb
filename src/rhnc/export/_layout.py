"""What every export documents: the state layout and units, the command, the bound, the scaling, the formula."""

from __future__ import annotations

import re

import numpy as np

from rhnc.errors import InputError
from rhnc.factory import arm_for
from rhnc.policy.files import check_arrays
from rhnc.policy.network import INPUT_CLIP, param_names
from rhnc.problems.factory import layout_for

__all__ = ["FORMULA", "state_layout", "command_layout", "checked", "stage_arrays", "bound", "check_name"]

FORMULA = (
    "z = clip(s * phi(x), -C, C);  h1 = tanh(W1 z + b1);  ..;  hL = tanh(WL h(L-1) + bL);  "
    "u = U * tanh(W(L+1) hL + b(L+1))  (phi(x) = (x, cos x[0..K-1], sin x[0..K-1]) with K the number of "
    "angle features, phi(x) = x when K = 0; L the number of hidden layers; s the input scaling, C = %g the "
    "input clip, U the bounds, one per command component; a state with a non-finite component gets u = 0)" % INPUT_CLIP
)

_COMMANDS = {2: ("acceleration", "m/s^2"), 3: ("jerk", "m/s^3")}
# C keywords, and "main", which would overwrite the example main.c
_RESERVED = frozenset(
    "auto break case char const continue default do double else enum extern float for goto if "
    "inline int long register restrict return short signed sizeof static struct switch typedef "
    "union unsigned void volatile while main".split()
)


def state_layout(cfg) -> list[dict]:
    """One entry per state component: ``index``, ``name``, ``unit``, ``meaning``, as the problem lays the state out
    (:meth:`rhnc.problems.layout.StateLayout.entries`)."""
    return layout_for(cfg).entries()


def command_layout(cfg) -> list[dict]:
    """One entry per command component: ``index``, ``name``, ``unit``, ``meaning``."""
    if cfg.task.space == "joint":
        return [
            {"index": j, "name": f"u_{name}", "unit": "rad/s", "meaning": f"velocity command of joint {name}"}
            for j, name in enumerate(arm_for(cfg).joint_names)
        ]
    word, unit = _COMMANDS[cfg.task.order]
    return [
        {"index": j, "name": f"u_{ax}", "unit": unit, "meaning": f"Cartesian {word} command along {ax}"}
        for j, ax in enumerate("xyz"[: cfg.nc])
    ]


def checked(ctrl):
    """``ctrl`` after the checks of a controller file (shapes, finite, ``|w| <= MAX_ABS``): exports never hold NaN."""
    check_arrays("controller", ctrl.config, dict(ctrl.params, scale=ctrl.scale, u_max=ctrl.u_max))
    return ctrl


def stage_arrays(ctrl, stage: int = 0) -> dict[str, np.ndarray]:
    """``W1 (nu_1, n_in)``, ``b1 (nu_1,)``, .., ``W{L+1} (m, nu_L)``, ``b{L+1} (m,)``, ``scale (n_in,)`` of one
    stage (:mod:`rhnc.policy.network`), float64, checked."""
    checked(ctrl)
    out = {k: np.asarray(ctrl.params[k][stage], np.float64) for k in param_names(ctrl.depth)}
    out["scale"] = np.asarray(ctrl.scale[stage], np.float64)
    return out


def bound(u_max, precision: str) -> np.ndarray:
    """The bounds ``U_j`` (float or ``(m,)``) in ``precision`` (``"double"`` or ``"float"``), as float64.

    In float each is rounded down, so that ``|u_j| <= U_j`` holds in double too.
    """
    u = np.asarray(u_max, dtype=np.float64)
    if precision == "double":
        return u
    if not np.all(u <= float(np.finfo(np.float32).max)):
        raise InputError(f"the bound U = {u.max():g} does not fit in a float: export with --precision double")
    b = u.astype(np.float32)
    return np.where(b.astype(np.float64) <= u, b, np.nextafter(b, np.float32(0))).astype(np.float64)


def check_name(name: str) -> str:
    """``name`` if it can prefix C identifiers and file names, else an :class:`InputError`."""
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,39}", name) or name in _RESERVED:
        raise InputError(
            f"--name must be a C identifier of at most 40 letters, digits and '_' "
            f"(not a C keyword nor 'main'), got {name!r}"
        )
    return name
