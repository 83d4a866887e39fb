"""rhnc.arms.straight: arithmetic traced on a Tape and compiled gives the very floats of the same code run on floats."""

import math

import numpy as np
import pytest

from rhnc.arms.straight import Symbol, Tape


def _mixed(v, fn):
    """Arithmetic of every kind the tape records, with the constants and signs its rules fold (written on purpose
    with ``-1 * a``, ``a + (-b)``, ``0 * a``, ``1 * a``, ``(-a) / c``, NumPy scalars and a repeated operation)."""
    a, b, c = v
    s = a * b + np.float64(0.25) * c
    d = s - (-1.0) * b * c  # a - (-b)
    e = -1.0 * d + 0.0 * a + 1.0 * c  # -d + c
    f = (a + (-1.0 * e)) / (fn["sqrt"](b * b + 1.0) + 0.0)
    g = ((-1.0 * f) / 3.0 + fn["cos"](a) * fn["sin"](c)) * (a * b)
    h = fn["max"](fn["min"](g, 0.5), -0.5)
    return [s, [d, e, f], g, h, fn["min"](a, a), (-1.0 * a) * (-1.0 * b), 2.0 - f]


def test_traced_function_gives_the_floats_of_the_same_code(rng):
    tape = Tape()
    x = tape.inputs(3)
    traced = tape.function(x, _mixed(x, {fn: tape.call(fn) for fn in ("sqrt", "cos", "sin", "min", "max")}))
    floats = {"sqrt": math.sqrt, "cos": math.cos, "sin": math.sin, "min": min, "max": max}
    for v in rng.normal(0.0, 2.0, (200, 3)).tolist():

        def nest(o):
            return tuple(nest(i) for i in o) if isinstance(o, list) else o

        assert traced(v) == nest(_mixed(v, floats))  # the very same floats, bit for bit


def test_folding_and_reuse_leave_only_what_the_outputs_need():
    tape = Tape()
    a, b = tape.inputs(2)
    assert a * 1.0 is a and 0.0 + a is a and a - 0.0 is a and a / 1.0 is a and a * 0.0 == 0.0
    assert (-1.0 * (-1.0 * a)) is a  # -(-a)
    assert a * b is a * b  # the same operation on the same operands is recorded once
    _ = a * a * a  # recorded, not needed
    f = tape.function([a, b], [a * b, 2.0])
    assert f([3.0, 4.0]) == (12.0, 2.0)
    assert f.__code__.co_nlocals <= 3  # the inputs and the product (inlined: read once)


def test_constants_are_evaluated_and_symbols_are_symbols():
    tape = Tape()
    assert tape.call("cos")(0.0) == 1.0 and tape.call("max")(1.0, 2.0) == 2.0
    assert isinstance(tape.call("sin")(tape.inputs(1)[0]), Symbol)
    with pytest.raises(KeyError):
        tape.call("tan")
