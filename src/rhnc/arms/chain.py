"""A serial kinematic chain as data, with forward kinematics for NumPy, JAX and CasADi.

Joint ``i`` sits at a fixed transform ``origin_i`` from the frame of the joint
before it and moves about (revolute) or along (prismatic) a unit ``axis_i`` of
its own frame, as a URDF joint does::

    FK(q) = base  origin_0 M_0(q_0)  origin_1 M_1(q_1) ... origin_{n-1} M_{n-1}(q_{n-1})  tool

with ``M_i`` the rotation by ``q_i`` about ``axis_i`` (Rodrigues' formula) or
the translation by ``q_i axis_i``. Lengths in metres, angles in radians.

One product of transforms serves every array kind: the transforms are kept as
nested lists of entries, each entry a constant (a Python float, folded at
once: a multiplication by 0 or 1 costs nothing) or an expression of ``q``
(a NumPy array over the leading batch axes, a Python float for a single NumPy
configuration, a JAX array or tracer, a CasADi ``SX``/``MX`` scalar), and turned into an array of the input's kind at the
end; constant transforms (the origins, and every joint's for a single NumPy
configuration) are multiplied as ``(4, 4)`` arrays. So the same code is traceable and ``vmap``-able under JAX and builds the
small symbolic expressions an NMPC solver wants under CasADi (an object array of CasADi scalars in, one
out, :mod:`rhnc._xp`; a CasADi column in, CasADi matrices out).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from types import SimpleNamespace

import numpy as np

from rhnc._xp import array_namespace, is_casadi
from rhnc.arms.straight import Tape

__all__ = ["JOINT_KINDS", "SerialChain", "chain_of"]

JOINT_KINDS = ("revolute", "prismatic")


def _is_const(a) -> bool:
    return isinstance(a, float)  # np.float64 is a float too


def _mul(a, b):
    for x, y in ((a, b), (b, a)):
        if _is_const(x):
            if x == 0.0:
                return 0.0
            if x == 1.0:
                return y
    return a * b


def _add(*terms):
    out = 0.0
    for t in terms:
        if not (_is_const(t) and t == 0.0):
            out = t if _is_const(out) and out == 0.0 else out + t
    return out


def _compose(A, B):
    """``A @ B`` of two affine transforms: ``(4, 4)`` arrays of numbers, or 3 rows of 4 entries (the last row
    ``0 0 0 1`` implied)."""
    if isinstance(A, np.ndarray) and isinstance(B, np.ndarray):  # two constants: one matrix product
        return A @ B
    return [
        [_add(*(_mul(A[i][k], B[k][j]) for k in range(3)), A[i][3] if j == 3 else 0.0) for j in range(4)]
        for i in range(3)
    ]


def _const(T: np.ndarray) -> np.ndarray:
    return np.asarray(T, dtype=float)


def _motion(kind: str, axis: np.ndarray, qi, xp):
    """``M(q_i)``: rotation by ``q_i`` about the unit ``axis`` (Rodrigues) or translation by ``q_i axis``."""
    x, y, z = (float(a) for a in axis)
    if kind == "prismatic":
        rows = [[1.0, 0.0, 0.0, _mul(x, qi)], [0.0, 1.0, 0.0, _mul(y, qi)], [0.0, 0.0, 1.0, _mul(z, qi)]]
        return np.array(rows + [[0.0, 0.0, 0.0, 1.0]]) if _is_const(qi) else rows
    c, s = xp.cos(qi), xp.sin(qi)
    v = 1.0 - c
    k = (x, y, z)
    # R = c I + s [k]x + (1 - c) k k^T
    skew = ((0.0, -z, y), (z, 0.0, -x), (-y, x, 0.0))
    rows = [
        [_add(c if i == j else 0.0, _mul(skew[i][j], s), _mul(k[i] * k[j], v)) for j in range(3)] + [0.0]
        for i in range(3)
    ]
    return np.array(rows + [[0.0, 0.0, 0.0, 1.0]]) if _is_const(qi) else rows


def _backend(q):
    """``(q, ops)``: the input as an array of its kind, and how to index it, take cos/sin and build arrays."""
    xp = array_namespace(q)
    if is_casadi(q):  # CasADi symbols (rhnc._xp): an object array out of one in, else a CasADi matrix
        as_is = isinstance(q, np.ndarray)

        def build(rows, _):
            a = np.array(rows, dtype=object)
            return a if as_is else xp.to_casadi(a)

        q = [q[i] for i in range(q.shape[0])]
        return q, SimpleNamespace(cos=xp.cos, sin=xp.sin, item=lambda q, i: q[i], matrix=build, vector=build, n=len(q))
    if xp is np and np.ndim(q) == 1:  # one configuration: Python floats, far faster than 0-d arrays
        q = [float(v) for v in q]

        def build(rows, _):
            return np.array(rows, dtype=float)

        return q, SimpleNamespace(
            cos=math.cos, sin=math.sin, item=lambda q, i: q[i], matrix=build, vector=build, n=len(q)
        )
    q = xp.asarray(q, dtype=float) if xp is np else q

    def matrix(rows, q):
        return xp.stack([vector(row, q) for row in rows], axis=-2)

    def vector(entries, q):
        z = 0.0 * q[..., 0]  # the batch shape, dtype of q
        return xp.stack([z + e for e in entries], axis=-1)

    return q, SimpleNamespace(
        cos=xp.cos, sin=xp.sin, item=lambda q, i: q[..., i], matrix=matrix, vector=vector, n=q.shape[-1]
    )


@dataclass(frozen=True, eq=False)
class SerialChain:
    """A serial chain of revolute and prismatic joints.

    Parameters
    ----------
    origins
        ``(n, 4, 4)``: the fixed transform of each joint's frame in the frame of the joint before it (the
        first one's in the base frame).
    kinds
        ``n`` joint types, ``"revolute"`` or ``"prismatic"``.
    axes
        ``(n, 3)``: unit joint axes, each in its joint's frame.
    base, tool
        Fixed transforms ``(4, 4)`` before the first joint and after the last.
    n_q
        Length of ``q`` (default ``n``). Entries past the first ``n`` belong to joints beyond the tool frame:
        they do not move it and their Jacobian columns are zero.

    Examples
    --------
    >>> reach = np.eye(4); reach[0, 3] = 1.0
    >>> two = SerialChain(origins=np.stack([np.eye(4), reach]), kinds=("revolute", "revolute"),
    ...                   axes=np.array([[0, 0, 1.0], [0, 0, 1.0]]), tool=reach)
    >>> two.position(np.array([0.0, np.pi / 2])).round(6)
    array([1., 1., 0.])
    """

    origins: np.ndarray
    kinds: tuple[str, ...]
    axes: np.ndarray
    base: np.ndarray = field(default_factory=lambda: np.eye(4))
    tool: np.ndarray = field(default_factory=lambda: np.eye(4))
    n_q: int | None = None

    def __post_init__(self):
        n = len(self.kinds)
        if np.shape(self.origins) != (n, 4, 4) or np.shape(self.axes) != (n, 3):
            raise ValueError(f"origins must be ({n}, 4, 4) and axes ({n}, 3) for {n} joints")
        if any(k not in JOINT_KINDS for k in self.kinds):
            raise ValueError(f"joint kinds must be among {JOINT_KINDS}, got {self.kinds}")
        if not np.allclose(np.linalg.norm(self.axes, axis=1), 1.0, atol=1e-9):
            raise ValueError("joint axes must be unit vectors")
        if self.n_q is not None and self.n_q < n:
            raise ValueError(f"n_q = {self.n_q} is fewer than the chain's {n} joints")

    @property
    def n(self) -> int:
        """Number of joints that move the tool."""
        return len(self.kinds)

    @property
    def n_joints(self) -> int:
        """Length of ``q``."""
        return self.n if self.n_q is None else self.n_q

    def _frames(self, q, ops):
        """Each joint's frame (before its motion), then the tool frame, as nested entries."""
        if ops.n != self.n_joints:
            raise ValueError(f"q has {ops.n} entries, the chain {self.n_joints}")
        T, out = _const(self.base), []
        for i, kind in enumerate(self.kinds):
            T = _compose(T, _const(self.origins[i]))
            out.append(T)
            T = _compose(T, _motion(kind, self.axes[i], ops.item(q, i), ops))
        out.append(_compose(T, _const(self.tool)))
        return out

    def fkine(self, q):
        """Transform ``(..., 4, 4)`` of the tool frame in the base frame (``(4, 4)`` for CasADi symbols: an object
        array, or a CasADi matrix for a CasADi ``q``)."""
        q, ops = _backend(q)
        T = self._frames(q, ops)[-1]
        return ops.matrix([list(T[i]) for i in range(3)] + [[0.0, 0.0, 0.0, 1.0]], q)

    def position(self, q):
        """Origin ``(..., 3)`` of the tool frame (for CasADi symbols an object array ``(3,)``, or a column
        ``(3, 1)`` for a CasADi ``q``)."""
        q, ops = _backend(q)
        T = self._frames(q, ops)[-1]
        return ops.vector([T[i][3] for i in range(3)], q)

    def points(self, q):
        """Origins ``(..., n + 1, 3)`` of the joint frames and the tool frame, in the base frame."""
        q, ops = _backend(q)
        return ops.matrix([[T[r][3] for r in range(3)] for T in self._frames(q, ops)], q)

    def jacob0(self, q):
        """Position Jacobian ``(..., 3, n_joints)`` of the tool frame's origin, in the base frame.

        Column ``i`` is ``w_i x (p - o_i)`` for a revolute joint and ``w_i`` for a prismatic one, with
        ``w_i`` the joint's axis and ``o_i`` its origin in the base frame.
        """
        q, ops = _backend(q)
        cols = self._columns(self._frames(q, ops))
        return ops.matrix([[c[r] for c in cols] for r in range(3)], q)

    def _columns(self, F) -> list:
        """The Jacobian's ``n_joints`` columns (3 entries each) from the frames of :meth:`_frames`."""
        p = [F[-1][r][3] for r in range(3)]
        cols = []
        for i, kind in enumerate(self.kinds):
            R, o = F[i], [F[i][r][3] for r in range(3)]
            w = [_add(*(_mul(R[r][k], float(self.axes[i][k])) for k in range(3))) for r in range(3)]
            if kind == "prismatic":
                cols.append(w)
                continue
            d = [_add(p[r], _mul(-1.0, o[r])) for r in range(3)]
            cols.append(
                [
                    _add(_mul(w[(r + 1) % 3], d[(r + 2) % 3]), _mul(-1.0, _mul(w[(r + 2) % 3], d[(r + 1) % 3])))
                    for r in range(3)
                ]
            )
        return cols + [[0.0, 0.0, 0.0]] * (self.n_joints - self.n)

    def trace(self, tape: Tape, q: Sequence) -> tuple[list, list[list]]:
        """The tool's origin (3 entries) and the rows of its position Jacobian (3 lists of ``n_joints``) of the
        symbols ``q`` of ``tape`` (:class:`rhnc.arms.straight.Tape`): this chain's product, recorded."""
        ops = SimpleNamespace(cos=tape.call("cos"), sin=tape.call("sin"), item=lambda q, i: q[i], n=len(q))
        F = self._frames(q, ops)
        cols = self._columns(F)
        return [F[-1][r][3] for r in range(3)], [[c[r] for c in cols] for r in range(3)]

    @cached_property
    def kinematics_one(self) -> Callable[[Sequence[float]], tuple[tuple[float, ...], tuple[tuple[float, ...], ...]]]:
        """``f(q) -> (p, J)`` for one configuration ``q`` (a sequence of ``n_joints`` floats): the tool's origin
        ``p`` (3 floats) and the rows of its position Jacobian (3 tuples of ``n_joints`` floats).

        The same sums as :meth:`position` and :meth:`jacob0` on a batch (the constant zeros and ones folded
        away), as one straight-line Python function of floats compiled once per chain from :meth:`trace`: a few
        microseconds a call, where the NumPy products of one configuration take tens to hundreds.
        """
        tape = Tape()
        q = tape.inputs(self.n_joints)
        return tape.function(q, list(self.trace(tape, q)))


def chain_of(arm) -> SerialChain:
    """The :class:`SerialChain` of any rhnc arm (its ``chain``), of a :class:`~rhnc.arms.dh.DHChain`, or the
    chain itself.

    Examples
    --------
    >>> from rhnc.arms import planar_arm
    >>> arm = planar_arm()
    >>> q = np.array([0.3, 1.2])
    >>> bool(np.allclose(chain_of(arm).position(q)[:2], arm.position(q)))
    True
    """
    chain = arm if isinstance(arm, SerialChain) else getattr(arm, "chain", None)
    if not isinstance(chain, SerialChain):
        raise TypeError(f"no serial chain known for {type(arm).__name__}")
    return chain
