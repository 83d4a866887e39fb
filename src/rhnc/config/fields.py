"""The field machinery of the task config: a field's range or choices as metadata, and the check of a value.

A section is a frozen dataclass whose fields are made with :func:`_f`; :func:`_check` validates every field
of a section against its type (``int``, ``float``, ``str``, ``list``, ``dict``, ``"int | tuple"`` a number or
a list of them, ``"int | str"`` a count or ``'all'``) and its metadata, raising a
:class:`~rhnc.errors.ConfigError` that names the field (``cost.r: must be >= 0, got -1``).
"""

from __future__ import annotations

import math
from dataclasses import MISSING, field, fields
from typing import Any, Mapping

from rhnc.errors import ConfigError

__all__ = ["DISCRETISATIONS", "OPTIMIZERS", "PLANT_MODELS"]

# Registries of allowed values that no other module owns (the control costs are costs.ENERGY_KINDS, the target
# motions targets.MOTIONS); the fields below and the command line's choices read them.
DISCRETISATIONS = ("exact", "euler")
OPTIMIZERS = ("adam", "sgd", "gauss_newton")
PLANT_MODELS = ("kinematic", "mujoco")


def _f(
    default: Any = MISSING,
    *,
    ge: float | None = None,
    gt: float | None = None,
    le: float | None = None,
    choices: tuple | None = None,
    doc: str = "",
) -> Any:
    """A config field with its allowed range or choices kept as metadata (a list or table default is copied)."""
    meta = {"ge": ge, "gt": gt, "le": le, "choices": choices, "doc": doc}
    if isinstance(default, (list, dict)):
        return field(default_factory=lambda: type(default)(default), metadata=meta)
    return field(default=default, metadata=meta)


def _allowed(meta: Mapping[str, Any]) -> str:
    if meta["choices"] is not None:
        return "one of " + ", ".join(repr(c) for c in meta["choices"])
    parts = []
    if meta["gt"] is not None:
        parts.append(f"> {meta['gt']}")
    if meta["ge"] is not None:
        parts.append(f">= {meta['ge']}")
    if meta["le"] is not None:
        parts.append(f"<= {meta['le']}")
    return " and ".join(parts) if parts else "any value"


def _check(section: str, obj: Any) -> None:
    """Validate every field of a section dataclass against its metadata."""
    for f in fields(obj):
        name, value, meta = f"{section}.{f.name}", getattr(obj, f.name), f.metadata
        if f.type in ("list", "dict"):
            object.__setattr__(obj, f.name, _numbers(name, f.type, value))
            continue
        if f.type.endswith(" | tuple"):  # a number or a non-empty list of numbers, each checked alike
            item = f.type.split(" ")[0]
            if isinstance(value, (list, tuple)):
                if not value:
                    raise ConfigError(f"{name}: must be a {item} or a non-empty list of them, got []")
                value = tuple(_checked_value(f"{name}[{i}]", item, v, meta) for i, v in enumerate(value))
            else:
                value = _checked_value(name, item, value, meta)
            object.__setattr__(obj, f.name, value)
            continue
        if f.type == "int | str" and value == "all":  # a count, or every one there is
            continue
        if f.type == "int | str" and not (isinstance(value, int) and not isinstance(value, bool)):
            raise ConfigError(f"{name}: must be a whole number ({_allowed(meta)}) or 'all', got {value!r}")
        object.__setattr__(obj, f.name, _checked_value(name, str(f.type).split(" ")[0], value, meta))


def _checked_value(name: str, type_name: str, value: Any, meta: Mapping[str, Any]) -> Any:
    """``value`` checked against a field's type and metadata (ints given for floats become floats)."""
    kind = {"int": int, "float": float, "str": str}[type_name]
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or (kind is int and isinstance(value, bool)):
        raise ConfigError(f"{name}: must be a {type_name} ({_allowed(meta)}), got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{name}: must be a finite number, got {value}")
    bad = (
        (meta["choices"] is not None and value not in meta["choices"])
        or (meta["gt"] is not None and not value > meta["gt"])
        or (meta["ge"] is not None and not value >= meta["ge"])
        or (meta["le"] is not None and not value <= meta["le"])
    )
    if bad:
        raise ConfigError(f"{name}: must be {_allowed(meta)}, got {value!r}")
    return value


def _numbers(name: str, kind: str, value: Any) -> Any:
    """A list of finite numbers, or a table of them by name, as floats (``kind`` ``"list"`` or ``"dict"``)."""
    items = (
        value.items()
        if kind == "dict" and isinstance(value, dict)
        else enumerate(value)
        if (kind == "list" and isinstance(value, list))
        else None
    )
    what = "a list of numbers" if kind == "list" else "a table of numbers by joint name (name = value)"
    if items is None:
        raise ConfigError(f"{name}: must be {what}, got {value!r}")
    out = {}
    for k, v in items:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"{name}: must be {what}; {k!r} is {v!r}, not a finite number")
        out[k] = float(v)
    return list(out.values()) if kind == "list" else out
