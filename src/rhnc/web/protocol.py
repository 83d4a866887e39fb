"""The page's WebSocket messages: JSON objects, checked strictly before anything acts on them.

From the page (each may carry an ``"id"``, a short string or an integer, echoed in the reply):

========================================  ==========================================================
``{"type": "target", "p": [x, y(, z)]}``   put the user's target there [m, arm base frame]
``{"type": "settings", NAME: VALUE, ...}`` change settings (:data:`rhnc.web.session.SETTINGS`)
``{"type": "reset"}``                      start the loop anew from the home posture
``{"type": "step", "steps": K}``           advance a paused session ``K`` steps (1 to :data:`MAX_STEPS`)
``{"type": "state"}``                      ask for the current state
========================================  ==========================================================

Each is answered by ``{"type": "ack", "of": TYPE, "id": ...}`` once done, or ``{"type": "error",
"message": ..., "id": ...}`` with nothing changed. Refused: a frame that is not text, longer than
:data:`MAX_MESSAGE` bytes, not JSON, with NaN or infinite numbers (JSON has none; Python's parser
would take ``NaN``), not an object, of an unknown type, with a field the type does not have or without
one it needs.
"""

from __future__ import annotations

import json
import math

from rhnc.errors import InputError

__all__ = ["MAX_MESSAGE", "MAX_STEPS", "FIELDS", "ProtocolError", "is_number", "parse_message"]

MAX_MESSAGE = 4096  # bytes of one message from the page
MAX_STEPS = 500  # steps one step message may ask for (10 s at 50 Hz)
# type: (required fields, optional fields); settings take any of SETTINGS' names, checked by the session
FIELDS: dict[str, tuple[frozenset, frozenset]] = {
    "target": (frozenset({"p"}), frozenset()),
    "settings": (frozenset(), frozenset()),
    "reset": (frozenset(), frozenset()),
    "step": (frozenset({"steps"}), frozenset()),
    "state": (frozenset(), frozenset()),
}


class ProtocolError(InputError):
    """A message the server refuses; ``id`` is the message's id when it could be read (for the reply)."""

    def __init__(self, message: str, msg_id=None):
        super().__init__(message)
        self.id = msg_id


def _no_constant(name: str):
    raise ValueError(f"{name} is not a JSON number")


def _check_id(value):
    if isinstance(value, bool) or not isinstance(value, (int, str)) or (isinstance(value, str) and len(value) > 64):
        raise ProtocolError("id: expected an integer or a string of up to 64 characters")
    if isinstance(value, int) and not -(2**53) <= value <= 2**53:
        raise ProtocolError("id: an integer beyond 2**53")
    return value


def _finite_tree(value, depth: int = 0) -> bool:
    """Whether every number in a parsed JSON value is finite (huge literals such as 1e999 parse to inf)."""
    if depth > 8:
        return False
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, list):
        return all(_finite_tree(v, depth + 1) for v in value)
    if isinstance(value, dict):
        return all(_finite_tree(v, depth + 1) for v in value.values())
    return True


def parse_message(data) -> tuple[str, dict, object]:
    """``(type, fields, id)`` of a page message, or :class:`ProtocolError` saying what is wrong."""
    if not isinstance(data, str):
        raise ProtocolError("binary frames are not accepted: send JSON text")
    if len(data.encode("utf-8", "surrogatepass")) > MAX_MESSAGE:
        raise ProtocolError(f"message longer than {MAX_MESSAGE} bytes")
    try:
        msg = json.loads(data, parse_constant=_no_constant)
    except (ValueError, RecursionError) as exc:
        raise ProtocolError(f"not JSON: {exc}") from None
    if not isinstance(msg, dict):
        raise ProtocolError("expected a JSON object with a 'type'")
    msg_id = _check_id(msg.pop("id")) if "id" in msg else None
    kind = msg.pop("type", None)
    if kind not in FIELDS:
        raise ProtocolError(f"unknown message type {kind!r}; known: {', '.join(FIELDS)}", msg_id)
    if not _finite_tree(msg):
        raise ProtocolError("numbers must be finite (and nesting shallow)", msg_id)
    need, may = FIELDS[kind]
    if kind != "settings":
        if missing := sorted(need - set(msg)):
            raise ProtocolError(f"{kind}: missing field(s) {', '.join(missing)}", msg_id)
        if extra := sorted(set(msg) - need - may):
            raise ProtocolError(f"{kind}: unknown field(s) {', '.join(extra)}", msg_id)
    if kind == "target":
        p = msg["p"]
        if not isinstance(p, list) or not 2 <= len(p) <= 3 or not all(is_number(v) for v in p):
            raise ProtocolError("target: p must be a list of 2 or 3 finite numbers [m]", msg_id)
    if kind == "step":
        k = msg["steps"]
        if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= MAX_STEPS:
            raise ProtocolError(f"step: steps must be an integer in 1..{MAX_STEPS}", msg_id)
    return kind, msg, msg_id


def is_number(v) -> bool:
    """Whether ``v`` is a finite JSON number (an integer too large for a float is not)."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return False
    try:
        return math.isfinite(float(v))
    except OverflowError:
        return False
