"""Arithmetic traced once and compiled into one straight-line Python function of floats.

For one configuration the kinematics of :mod:`rhnc.arms.chain` cost tens to hundreds of microseconds, nearly
all of it the overhead of NumPy calls on ``(4, 4)`` arrays and of the generic code's bookkeeping; the arithmetic
itself is a few hundred multiplications and additions. A :class:`Tape` records that arithmetic: its symbols
(:class:`Symbol`) go through the same code as the arrays do (``a * b``, ``a + b``, ``a - b``, ``a / b``,
``cos(a)``, the constants folded by that code as it folds them for symbolic inputs), and :meth:`Tape.function`
compiles what the outputs need into a function of plain floats: a value read once is written into the
expression that reads it, the others are bound to local names. Python floats are IEEE doubles and each recorded
operation is one operation of the function, so each rounds as NumPy's does on an array.

>>> tape = Tape()
>>> x, y = tape.inputs(2)
>>> f = tape.function([x, y], [x * y + 1.0, [tape.call("cos")(x) - tape.call("max")(x, y)]])
>>> f([0.0, 2.0])
(1.0, (-1.0,))
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any

__all__ = ["Symbol", "Tape"]

_FUNCTIONS = {"cos": math.cos, "sin": math.sin, "sqrt": math.sqrt}
# min and max as the builtins pick (the first argument unless the second is strictly beyond it), written as
# conditional expressions: a third of the time of a call
_PICKS = {"min": ("{1} if {1} < {0} else {0}", min), "max": ("{1} if {1} > {0} else {0}", max)}
_MAX_NESTING = 40  # inlined expressions deeper than this get a name (Python's parser limits nesting)


class Symbol:
    """A value the tape computes: a named intermediate (or an input) of the traced arithmetic."""

    __slots__ = ("name", "tape")
    __array_ufunc__ = None  # a NumPy scalar on the left defers to the reflected operator below

    def __init__(self, name: str, tape: Tape):
        self.name, self.tape = name, tape

    def _op(self, a, op: str, b):
        return self.tape.binary(a, op, b)

    def __add__(self, other):
        return self._op(self, "+", other)

    def __radd__(self, other):
        return self._op(other, "+", self)

    def __sub__(self, other):
        return self._op(self, "-", other)

    def __rsub__(self, other):
        return self._op(other, "-", self)

    def __mul__(self, other):
        return self._op(self, "*", other)

    def __rmul__(self, other):
        return self._op(other, "*", self)

    def __truediv__(self, other):
        return self._op(self, "/", other)

    def __rtruediv__(self, other):
        return self._op(other, "/", self)


def _is(v, c: float) -> bool:
    """Whether ``v`` is the constant ``c`` (a symbol never is)."""
    return isinstance(v, float) and v == c


def _nested(o) -> bool:
    return isinstance(o, (list, tuple))


class Tape:
    """The recorded operations, in order: each a template (``"{0} * {1}"``) and its operands."""

    def __init__(self):
        self.ops: dict[str, tuple[str, tuple]] = {}
        self._seen: dict[tuple, Symbol] = {}  # an operation already recorded on the same operands is reused

    def emit(self, template: str, *operands) -> Symbol:
        """The operation ``template`` of ``operands`` (the one already recorded on the same operands if any)."""
        key = (template, *(o.name if isinstance(o, Symbol) else repr(float(o)) for o in operands))
        if key not in self._seen:
            name = f"t{len(self.ops)}"
            self.ops[name] = (template, operands)
            self._seen[key] = Symbol(name, self)
        return self._seen[key]

    def binary(self, a, op: str, b):
        """``a op b`` (``op`` one of ``+ - * /``) recorded, simplified where the result is exactly the same: the
        constants 0 and 1 that leave an operand as it is fold away (for the finite values the functions are called
        on), and signs move: ``-1 a = -a``, ``a + (-b) = a - b``, ``a - (-b) = a + b``, ``(-a) c = a (-c)``."""
        if op in "+-" and _is(b, 0.0) or op in "*/" and _is(b, 1.0):
            return a
        if op == "+" and _is(a, 0.0) or op == "*" and _is(a, 1.0):
            return b
        if op == "*" and (_is(a, 0.0) or _is(b, 0.0)):
            return 0.0
        if op == "*" and _is(a, -1.0) or op in "*/" and _is(b, -1.0):
            return self.negate(b if _is(a, -1.0) else a)
        na, nb = self._negated(a), self._negated(b)
        if nb is not None and op in "+-":
            return self.binary(a, "-" if op == "+" else "+", nb)
        if na is not None and op == "+":
            return self.binary(b, "-", na)
        if na is not None and op in "*/" and isinstance(b, float):
            return self.binary(na, op, -b)
        if nb is not None and op == "*" and isinstance(a, float):
            return self.binary(-a, op, nb)
        return self.emit("{0} " + op + " {1}", a, b)

    def negate(self, v):
        """``-v`` (``a`` for ``v = -a``)."""
        if not isinstance(v, Symbol):
            return -float(v)
        n = self._negated(v)
        return self.emit("-{0}", v) if n is None else n

    def _negated(self, v) -> Symbol | None:
        """``a`` if ``v`` is the recorded ``-a``, else ``None``."""
        if isinstance(v, Symbol) and v.name in self.ops and self.ops[v.name][0] == "-{0}":
            return self.ops[v.name][1][0]
        return None

    def inputs(self, n: int) -> list[Symbol]:
        """``n`` input symbols (``x0 .. x{n-1}``)."""
        return [Symbol(f"x{i}", self) for i in range(n)]

    def call(self, fn: str) -> Callable[..., Any]:
        """The function ``fn`` (``"cos"``, ``"sin"``, ``"sqrt"``; ``"min"``, ``"max"`` of two) of symbols
        (recorded) or of constants (evaluated)."""
        template, f = _PICKS[fn] if fn in _PICKS else (fn + "({0})", _FUNCTIONS[fn])

        def apply(*args):
            if any(isinstance(a, Symbol) for a in args):
                return self.emit(template, *args)
            return f(*(float(a) for a in args))

        return apply

    def function(self, inputs: Sequence[Symbol], outputs) -> Callable[[Sequence[float]], Any]:
        """``f(values)`` of the ``inputs``' values returning ``outputs`` (nested lists of symbols and constants,
        returned as nested tuples of floats); only the operations the outputs need are kept."""

        def leaves(o):
            return [v for x in o for v in leaves(x)] if _nested(o) else [o]

        uses: Counter = Counter(v.name for v in leaves(outputs) if isinstance(v, Symbol))
        for name in reversed(self.ops):  # operands come before the operations reading them
            if uses[name]:
                template, operands = self.ops[name]
                for k, v in enumerate(operands):  # an operand a template reads twice is read twice
                    if isinstance(v, Symbol):
                        uses[v.name] += template.count("{" + str(k) + "}")
        text: dict[str, tuple[str, int]] = {}  # name: (its expression or name, nesting)
        body = [f"    {''.join(s.name + ', ' for s in inputs)}= values"]
        for name, (template, operands) in self.ops.items():
            if not uses[name]:
                continue
            parts = [
                text.get(v.name, (v.name, 0)) if isinstance(v, Symbol) else (f"({float(v)!r})", 0) for v in operands
            ]
            depth = 1 + max(d for _, d in parts)
            expr = template.format(*(p for p, _ in parts))
            if uses[name] == 1 and depth < _MAX_NESTING:
                text[name] = (f"({expr})", depth)
            else:
                body.append(f"    {name} = {expr}")
                text[name] = (name, 0)

        def render(o):
            if _nested(o):
                return "(" + "".join(render(v) + ", " for v in o) + ")"
            return text.get(o.name, (o.name, 0))[0] if isinstance(o, Symbol) else repr(float(o))

        source = "\n".join(["def traced(values):", *body, f"    return {render(outputs)}"])
        scope: dict[str, Any] = dict(_FUNCTIONS)
        exec(compile(source, "<rhnc.arms.straight>", "exec"), scope)  # noqa: S102 (the source is generated above)
        return scope["traced"]
