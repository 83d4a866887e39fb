"""Forward kinematics and the position Jacobian of a :class:`rhnc.arms.chain.SerialChain` (a URDF arm) in C.

The generated code is the product of :meth:`rhnc.arms.chain.SerialChain.position` written out: the fixed
transforms (the base, each joint's origin, the tool) are literals, each joint's motion is Rodrigues' rotation
about its axis (the cosines and sines of all the angles first, in one loop: ``<name>_sincos``, which the including
file defines, :mod:`rhnc.export.c_trig`) or a translation along it, and a product with a constant entry of 0 or 1 is folded away while
generating, as the chain folds it for symbolic inputs (``rhnc.arms.chain._mul``, ``_add``): the same sums as
the NumPy chain's ``(4, 4)`` products without their terms that are zero, so the two agree to rounding. Two more
folds than the NumPy chain's: a fixed rotation's entries within ``ROUND_TO_AXIS`` of 0 or +-1 are taken as exactly
that (a DH table's ``cos(pi/2)`` is 6e-17; the Panda's URDF has them on six joints), and a rotation about a
coordinate axis keeps that axis's diagonal entry 1 (where Rodrigues' formula sums ``c + (1 - c)``): each was a
product on the walk's chain of dependent operations, and they change the result by about one rounding. The code
is straight-line, one temporary per entry that depends on ``q``: no loops, no tables, no multiplications by
the zeros of the axes and origins.
"""

from __future__ import annotations

import re

import numpy as np

from rhnc.export.cstep.literals import lit

__all__ = ["chain_fk_source", "chain_jacobian_source"]

ROUND_TO_AXIS = 1e-15  # a fixed rotation's entry this close to 0 or +-1 is taken as exactly that (_fixed)
Entry = float | str  # a constant (folded while generating) or the name of a C value that depends on q


class _Writer:
    """Straight-line C statements, each non-constant entry bound once to a fresh ``const T`` temporary."""

    def __init__(self, T: str):
        self.T, self.count = T, 0
        self.defs: list[tuple[str, str]] = []  # (temporary, its expression), in order

    def body(self, outputs: list[str]) -> str:
        """The definitions the ``outputs`` (C statements) need, in order, then the outputs: a temporary nothing
        reads (the rotation of the last joint, say, when only the position is wanted) is left out."""
        needed = set(re.findall(r"[A-Za-z_]\w*", " ".join(outputs)))
        kept = []
        for tmp, expr in reversed(self.defs):
            if tmp in needed:
                kept.append(f"    const {self.T} {tmp} = {expr};")
                needed |= set(re.findall(r"[A-Za-z_]\w*", expr))
        return "\n".join(kept[::-1] + outputs)

    def define(self, tmp: str, expr: str) -> str:
        self.defs.append((tmp, expr))
        return tmp

    def c(self, v: Entry) -> str:
        return v if isinstance(v, str) else lit(float(v), self.T)

    def mul(self, a: Entry, b: Entry) -> Entry:
        for x, y in ((a, b), (b, a)):  # as rhnc.arms.chain._mul: a constant 0 or 1 folds away
            if not isinstance(x, str):
                if x == 0.0:
                    return 0.0
                if x == 1.0:
                    return y
        if not isinstance(a, str) and not isinstance(b, str):
            return float(a) * float(b)
        return f"{self.c(a)} * {self.c(b)}"

    def add(self, *terms: Entry) -> Entry:
        out: Entry = 0.0  # as rhnc.arms.chain._add: left to right, constant zeros skipped
        for t in terms:
            if isinstance(t, str) or t != 0.0:
                if not isinstance(out, str) and out == 0.0:
                    out = t
                elif isinstance(out, str) or isinstance(t, str):
                    out = f"{self.c(out)} + {self.c(t)}"
                else:
                    out = float(out) + float(t)
        return out

    def bind(self, v: Entry) -> Entry:
        """A constant stays; an expression gets a temporary (so later products refer to it, not repeat it)."""
        if not isinstance(v, str) or v.isidentifier():
            return v
        self.count += 1
        return self.define(f"t{self.count}", v)

    def compose(self, A, B) -> list[list[Entry]]:
        """``A @ B`` of two affine transforms as 3 rows of 4 entries (as ``rhnc.arms.chain._compose``)."""
        if all(not isinstance(e, str) for row in A for e in row) and isinstance(B, np.ndarray):
            return [list(r) for r in (np.array(A, dtype=float) @ B)[:3]]  # two constants: one matrix product
        return [
            [
                self.bind(self.add(*(self.mul(A[i][k], B[k][j]) for k in range(3)), A[i][3] if j == 3 else 0.0))
                for j in range(4)
            ]
            for i in range(3)
        ]


def _motion(w: _Writer, kind: str, axis, i: int):
    """Joint ``i``'s motion ``M(q_i)`` as entries (``rhnc.arms.chain._motion``: Rodrigues, or a translation)."""
    x, y, z = (float(a) for a in axis)
    qi = f"q[{i}]"
    if kind == "prismatic":
        return [[1.0, 0.0, 0.0, w.bind(w.mul(x, qi))], [0.0, 1.0, 0.0, w.bind(w.mul(y, qi))],
                [0.0, 0.0, 1.0, w.bind(w.mul(z, qi))]]  # fmt: skip
    c, s = w.define(f"c{i}", f"cq[{i}]"), w.define(f"s{i}", f"sq[{i}]")  # <name>_sincos's, at the top
    v = w.define(f"v{i}", f"{lit(1.0, w.T)} - c{i}")
    k = (x, y, z)
    skew = ((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0))
    rows = [
        # about a coordinate axis its own diagonal entry c + (1 - c) is 1: a constant, not a sum on the walk's path
        [
            1.0
            if r == j and abs(k[r]) == 1.0
            else w.bind(w.add(c if r == j else 0.0, w.mul(skew[r][j], s), w.mul(k[r] * k[j], v)))
            for j in range(3)
        ]
        + [0.0]
        for r in range(3)
    ]
    return rows + [[0.0, 0.0, 0.0, 1.0]]


def _fixed(T) -> np.ndarray:
    """A constant transform with its rotation's entries within ``ROUND_TO_AXIS`` of 0 or +-1 made exact: a DH
    table's ``cos(pi/2)`` is 6e-17, not 0, so without this each such entry would be one more product on the walk
    (the NumPy chain keeps them; the two then differ by that much, relative, far below the tests' 1e-14)."""
    T = np.array(T, dtype=float)
    R = T[:3, :3]
    R[np.abs(R) <= ROUND_TO_AXIS] = 0.0
    unit = np.abs(np.abs(R) - 1.0) <= ROUND_TO_AXIS
    R[unit] = np.sign(R[unit])
    return T


def _frames(w: _Writer, chain) -> list:
    """Each joint's frame before its motion, then the tool frame (``SerialChain._frames``), as entries."""
    F: list = []
    T = _fixed(chain.base)[:3].tolist()
    for i, kind in enumerate(chain.kinds):
        T = w.compose(T, _fixed(chain.origins[i]))
        F.append(T)
        T = w.compose(T, _motion(w, kind, chain.axes[i], i))
    F.append(w.compose(T, _fixed(chain.tool)))
    return F


def chain_fk_source(arm, name: str, T: str) -> str:
    """``static void <name>_fk(const T q[NJ], T p[NC])``: the origin of the chain's tool frame."""
    w = _Writer(T)
    tip = _frames(w, arm.chain)[-1]
    body = w.body([f"    p[{r}] = {w.c(tip[r][3])};" for r in range(3)])
    return f"""/* the serial chain of rhnc.arms.chain.SerialChain.position, written out (constants folded as it folds them) */
static void {name}_fk(const {T} q[NJ], {T} p[NC])
{{
{_trig(name, T)}
{body}
}}"""


def chain_jacobian_source(arm, name: str, T: str, storage: str = "static") -> str:
    """``static void <name>_jac(const T q[NJ], T J[NC][NJ], T p[NC])``: the position Jacobian
    (:meth:`rhnc.arms.chain.SerialChain.jacob0`: ``w_i x (p - o_i)`` for a revolute joint, ``w_i`` for a prismatic
    one, zero columns for the joints beyond the tool) and the tool's position ``p``, as ``<name>_fk`` has it;
    ``storage`` replaces ``static``."""
    chain = arm.chain
    w = _Writer(T)
    F = _frames(w, chain)
    p = [F[-1][r][3] for r in range(3)]
    cols = []
    for i, kind in enumerate(chain.kinds):
        R, o = F[i], [F[i][r][3] for r in range(3)]
        ax = [float(a) for a in chain.axes[i]]
        wi = [w.bind(w.add(*(w.mul(R[r][k], ax[k]) for k in range(3)))) for r in range(3)]
        if kind == "prismatic":
            cols.append(wi)
            continue
        d = [w.bind(w.add(p[r], w.mul(-1.0, o[r]))) for r in range(3)]
        cols.append(
            [
                w.add(w.mul(wi[(r + 1) % 3], d[(r + 2) % 3]), w.mul(-1.0, w.mul(wi[(r + 2) % 3], d[(r + 1) % 3])))
                for r in range(3)
            ]
        )
    cols += [[0.0, 0.0, 0.0]] * (chain.n_joints - chain.n)
    out = [f"    J[{r}][{j}] = {w.c(col[r])};" for j, col in enumerate(cols) for r in range(3)]
    out += [f"    p[{r}] = {w.c(p[r])};" for r in range(3)]
    return f"""/* rhnc.arms.chain.SerialChain.jacob0 written out: column i is w_i x (p - o_i) (revolute) or w_i (prismatic) */
{storage} void {name}_jac(const {T} q[NJ], {T} J[NC][NJ], {T} p[NC])
{{
{_trig(name, T)}
{w.body(out)}
}}"""


def _trig(name: str, T: str) -> str:
    """The cosines and sines of every joint angle, in one loop (:func:`rhnc.export.c_trig.sincos_def`)."""
    return f"    {T} cq[NJ], sq[NJ];\n    {name}_sincos(q, cq, sq, NJ);"
