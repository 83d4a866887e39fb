"""The damped-least-squares law of a residual controller as ONNX nodes (``policy.residual = "dls"``).

:func:`law_nodes` appends to the graph of :mod:`rhnc.export.onnx`, batched, what
:class:`rhnc.policy.residual.ResidualOutput` computes from the network's output: the arm's forward kinematics and
position Jacobian from its DH table or its serial chain (:class:`rhnc.arms.chain.SerialChain`: each joint's
constant transform, then its motion ``M_i = K0 + cos q_i K1 + sin q_i K2`` (Rodrigues) or ``K0 + q_i K1``
(prismatic), as batched 4x4 ``MatMul``; columns ``z_i x (p - o_i)``, or ``z_i`` for a prismatic joint), ``A = J J^T + lambda^2 I``, its solve in
closed form (``A^-1 = adj(A) / det A``, ``nc`` 2 or 3: rows of cross products), ``J^T y``, the clips to the joint
bounds of the next step and to ``+-U``, the gate and the residual. Standard opset-17 operators only (Sin, Cos,
MatMul, Gather, Min, Max, ...), so any ONNX runtime evaluates it.
"""

from __future__ import annotations

import numpy as np

from rhnc.errors import InputError
from rhnc.export._law import kinematic_links
from rhnc.export._layout import bound

__all__ = ["law_nodes"]


class _Graph:
    """Nodes and initialisers under a name prefix; constants in the graph's float type."""

    def __init__(self, helper, numpy_helper, dtype, prefix: str = "law_"):
        self.helper, self.numpy_helper, self.dtype, self.prefix = helper, numpy_helper, dtype, prefix
        self.nodes: list = []
        self.inits: list = []
        self._count = 0

    def const(self, value, kind=None) -> str:
        """An initialiser of ``value`` in the graph's float type, or in ``kind`` (``np.int64``, ``np.bool_``)."""
        name = f"{self.prefix}c{len(self.inits)}"
        arr = np.asarray(value, self.dtype if kind is None else kind)
        self.inits.append(self.numpy_helper.from_array(np.ascontiguousarray(arr), name))
        return name

    def op(self, kind: str, *inputs: str, **attrs) -> str:
        self._count += 1
        out = f"{self.prefix}{kind.lower()}{self._count}"
        self.nodes.append(self.helper.make_node(kind, list(inputs), [out], **attrs))
        return out

    def slice(self, x: str, start: int, stop: int, axis: int) -> str:
        return self.op(
            "Slice", x, self.const([start], np.int64), self.const([stop], np.int64), self.const([axis], np.int64)
        )

    def gather(self, x: str, index, axis: int) -> str:
        return self.op("Gather", x, self.const(index, np.int64), axis=axis)

    def cross(self, a: str, b: str, axis: int) -> str:
        """``a x b`` along ``axis`` (length 3)."""
        a1, a2 = self.gather(a, [1, 2, 0], axis), self.gather(a, [2, 0, 1], axis)
        b1, b2 = self.gather(b, [1, 2, 0], axis), self.gather(b, [2, 0, 1], axis)
        return self.op("Sub", self.op("Mul", a1, b2), self.op("Mul", a2, b1))

    def clip(self, x: str, lo: str, hi: str) -> str:
        """``min(max(x, lo), hi)``: NumPy's clip, with per-element bounds (ONNX ``Clip`` takes scalars only)."""
        return self.op("Min", self.op("Max", x, lo), hi)


def _motion_terms(kind: str, axis) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(K0, K1, K2)`` with the joint's motion ``M(q) = K0 + cos q K1 + sin q K2`` (revolute) or ``K0 + q K1``
    (prismatic, ``K2 = 0``), each ``(4, 4)``, as :func:`rhnc.arms.chain._motion`."""
    k = np.asarray(axis, float)
    K0, K1, K2 = np.zeros((4, 4)), np.zeros((4, 4)), np.zeros((4, 4))
    K0[3, 3] = 1.0
    if kind == "prismatic":
        K0[:3, :3] = np.eye(3)
        K1[:3, 3] = k
        return K0, K1, K2
    K0[:3, :3] = np.outer(k, k)  # R = c I + s [k]x + (1 - c) k k^T
    K1[:3, :3] = np.eye(3) - np.outer(k, k)
    K2[:3, :3] = [[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]]
    return K0, K1, K2


def _times(g: _Graph, T, M: np.ndarray):
    """``T @ M`` for a constant ``M``: folded when ``T`` is a constant too, nothing when ``M`` is the identity."""
    if np.array_equal(M, np.eye(4)):
        return T
    return g.op("MatMul", T, g.const(M)) if isinstance(T, str) else T @ M


def _jacobian_t(g: _Graph, arm, q: str, ones: str, nq: int, nc: int) -> str:
    """``J^T`` ``(batch, nq, nc)`` of the end effector at ``q`` ``(batch, nq)``."""
    base, links, offsets, tool = kinematic_links(arm)
    theta = g.op("Add", q, g.const(offsets)) if offsets.any() else q
    c, s = g.op("Cos", theta), g.op("Sin", theta)
    T, frames, unsq = base, [], g.const([2], np.int64)
    for i, (pre, kind, axis, post) in enumerate(links):
        T = _times(g, T, pre)
        F = T if isinstance(T, str) else g.op("Mul", ones, g.const(T))  # (batch, 4, 4): joint i's frame
        pick = g.const(np.vstack([np.c_[axis, np.zeros(3)], [0.0, 1.0]]))  # F @ pick: its axis, its origin
        frames.append(g.op("Unsqueeze", g.slice(g.op("MatMul", F, pick), 0, 3, 1), g.const([1], np.int64)))
        K0, K1, K2 = (g.const(K) for K in _motion_terms(kind, axis))
        if kind == "prismatic":
            M = g.op("Add", K0, g.op("Mul", g.op("Unsqueeze", g.slice(theta, i, i + 1, 1), unsq), K1))
        else:
            ci = g.op("Unsqueeze", g.slice(c, i, i + 1, 1), unsq)
            si = g.op("Unsqueeze", g.slice(s, i, i + 1, 1), unsq)
            M = g.op("Add", K0, g.op("Add", g.op("Mul", ci, K1), g.op("Mul", si, K2)))
        T = _times(g, g.op("MatMul", F, M), post)
    assert isinstance(T, str)  # at least one joint moves the end effector
    end = g.op("MatMul", T, g.const(tool[:, 3:]))  # (batch, 4, 1): the end effector
    p = g.op("Transpose", g.slice(end, 0, 3, 1), perm=[0, 2, 1])  # (batch, 1, 3)
    F = g.op("Concat", *frames, axis=1)  # (batch, links, 3, 2)
    z = g.op("Squeeze", g.slice(F, 0, 1, 3), g.const([3], np.int64))
    o = g.op("Squeeze", g.slice(F, 1, 2, 3), g.const([3], np.int64))
    cols = g.cross(z, g.op("Sub", p, o), axis=2)  # (batch, links, 3)
    prismatic = [[link[1] == "prismatic"] for link in links]
    if any(row[0] for row in prismatic):
        cols = g.op("Where", g.const(prismatic, np.bool_), z, cols)
    if len(links) < nq:  # joints beyond the end effector: zero rows
        pad = g.op("Mul", g.slice(cols, 0, 1, 1), g.const(0.0))
        cols = g.op("Concat", cols, *([pad] * (nq - len(links))), axis=1)
    return g.slice(cols, 0, nc, 2)


def law_nodes(ctrl, arm, helper, numpy_helper, dtype, x: str, u_net: str, out: str) -> tuple[list, list]:
    """ONNX nodes and initialisers that compute ``out`` ``(batch, m)``, the residual controller's command, from the
    finite states ``x`` ``(batch, n)`` and the network's ``U tanh(.)`` ``u_net`` ``(batch, m)``."""
    p, nq, nc = ctrl.residual.parameters(), arm.n_joints, arm.nc
    if nc not in (2, 3) or (not hasattr(arm, "dh") and arm.chain.n_joints != nq):
        raise InputError(
            f"the ONNX graph holds the law for arms with a 2-D or 3-D end effector and one chain joint per joint; "
            f"arm {arm.kind!r} (nc = {nc}) is not one: export the controller with --format c (the whole step in C "
            "evaluates its law)"
        )
    g = _Graph(helper, numpy_helper, dtype)
    n = ctrl.n
    q = g.slice(x, 0, nq, 1)
    zero_row = g.op("Mul", g.slice(x, 0, 1, 1), g.const(0.0))  # (batch, 1) zeros: x is finite here
    ones = g.op("Unsqueeze", g.op("Add", zero_row, g.const(1.0)), g.const([2], np.int64))  # (batch, 1, 1)
    JT = _jacobian_t(g, arm, q, ones, nq, nc)  # (batch, nq, nc)
    A = g.op("Add", g.op("MatMul", g.op("Transpose", JT, perm=[0, 2, 1]), JT), g.const(p["damping"] ** 2 * np.eye(nc)))
    if nc == 3:  # the adjugate of a symmetric 3x3: rows A_{k+1} x A_{k+2}
        adj = g.cross(g.gather(A, [1, 2, 0], 1), g.gather(A, [2, 0, 1], 1), axis=2)
    else:
        adj = g.op("Mul", g.gather(g.gather(A, [1, 0], 1), [1, 0], 2), g.const([[1.0, -1.0], [-1.0, 1.0]]))
    det = g.op(
        "ReduceSum", g.op("Mul", g.slice(A, 0, 1, 1), g.slice(adj, 0, 1, 1)), g.const([2], np.int64), keepdims=1
    )  # (batch, 1, 1)
    e = g.slice(x, n - 2 * nc, n - nc, 1)
    v = g.op("Add", g.op("Mul", e, g.const(p["gain"])), g.slice(x, n - nc, n, 1))
    y = g.op("Div", g.op("MatMul", adj, g.op("Unsqueeze", v, g.const([2], np.int64))), det)  # (batch, nc, 1)
    law = g.op("Squeeze", g.op("MatMul", JT, y), g.const([2], np.int64))  # (batch, nq)
    z = q if not p["lag_qd"] else g.op("Add", q, g.op("Mul", g.slice(x, nq, 2 * nq, 1), g.const(p["lag_qd"])))
    gain_u = g.const(p["gain_u"])
    hi = g.op("Div", g.op("Sub", g.const(p["q_hi"]), z), gain_u)
    lo = g.op("Min", g.op("Div", g.op("Sub", g.const(p["q_lo"]), z), gain_u), hi)
    U = bound(p["u_max"], "double" if dtype == np.float64 else "float")
    U_hi, U_lo = g.const(U), g.const(-U)
    law = g.clip(g.clip(law, lo, hi), U_lo, U_hi)
    share = g.const(p["scale"])
    if p["gate"] > 0:
        e2 = g.op("ReduceSum", g.op("Mul", e, e), g.const([1], np.int64), keepdims=1)
        gate = g.op("Sqrt", g.op("Div", e2, g.op("Add", e2, g.const(p["gate"] ** 2))))
        if p["gate_space"] == "task":  # u_net -= (1 - g) J^T A^-1 J u_net: the gate on its task part only
            Ju = g.op("MatMul", g.op("Transpose", JT, perm=[0, 2, 1]), g.op("Unsqueeze", u_net, g.const([2], np.int64)))
            part = g.op(
                "Squeeze", g.op("MatMul", JT, g.op("Div", g.op("MatMul", adj, Ju), det)), g.const([2], np.int64)
            )
            u_net = g.op("Sub", u_net, g.op("Mul", g.op("Sub", g.const(1.0), gate), part))
        else:
            share = g.op("Mul", share, gate)
    u = g.clip(g.op("Add", law, g.op("Mul", share, u_net)), U_lo, U_hi)
    g.nodes.append(helper.make_node("Identity", [u], [out]))
    return g.nodes, g.inits
