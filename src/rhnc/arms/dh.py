"""Serial chains of revolute joints in the standard Denavit-Hartenberg convention.

Link ``i`` contributes ``A_i(q_i) = Rz(q_i + offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``
and the chain is ``FK(q) = base A_0(q_0) ... A_{n-1}(q_{n-1})`` (lengths in
metres, angles in radians). Frame ``i`` (``i = 0..n``) is ``base A_0 ... A_{i-1}``;
joint ``i`` turns about the z axis of frame ``i``. One implementation serves
NumPy and JAX (traceable, ``vmap``-able): the array module follows the input.

The table is data (:class:`DHChain`), the kinematics are functions of it, as
in the Robotics Toolbox's ``DHRobot``; frames are stated in the chain's base
frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rhnc._xp import array_namespace
from rhnc.arms.chain import SerialChain

__all__ = ["DHChain", "dh_transform"]


def dh_transform(theta, d, a, alpha):
    """``Rz(theta) Tz(d) Tx(a) Rx(alpha)``, shape ``theta.shape + (4, 4)`` (NumPy or JAX ``theta``).

    ``d``, ``a``, ``alpha`` are scalars or arrays of the last axis of ``theta``
    (one link per entry), so a whole chain's links are built at once.
    """
    xp = array_namespace(theta)
    ct, st = xp.cos(theta), xp.sin(theta)
    lead = (1,) * (xp.ndim(theta) - np.ndim(alpha))  # explicit broadcasting (JAX may forbid rank promotion)
    ca, sa = np.cos(alpha).reshape(lead + np.shape(alpha)), np.sin(alpha).reshape(lead + np.shape(alpha))
    d, a = np.reshape(d, lead + np.shape(d)), np.reshape(a, lead + np.shape(a))
    z = 0.0 * ct
    flat = [ct, -st * ca, st * sa, a * ct, st, ct * ca, -ct * sa, a * st, z, z + sa, z + ca, z + d, z, z, z, z + 1.0]
    return xp.stack(flat, axis=-1).reshape(xp.shape(theta) + (4, 4))


def _snap(T: np.ndarray) -> np.ndarray:
    """``T`` with the round-off of right-angle sines and cosines (|x| < 1e-15 off 0 or +-1) removed."""
    for v in (0.0, 1.0, -1.0):
        T = np.where(np.abs(T - v) < 1e-15, v, T)
    return T


@dataclass(frozen=True, eq=False)
class DHChain:
    """A standard-DH chain of ``n`` revolute joints.

    Parameters
    ----------
    a, d, alpha, offset
        The DH table, arrays ``(n,)`` (``alpha`` and ``offset`` in radians).
    base
        Fixed transform ``(4, 4)`` before the first link.

    Examples
    --------
    >>> two = DHChain(a=np.array([1.0, 1.0]), d=np.zeros(2), alpha=np.zeros(2), offset=np.zeros(2))
    >>> two.position(np.array([0.0, np.pi / 2])).round(6)
    array([1., 1., 0.])
    """

    a: np.ndarray
    d: np.ndarray
    alpha: np.ndarray
    offset: np.ndarray
    base: np.ndarray = field(default_factory=lambda: np.eye(4))

    @property
    def n(self) -> int:
        return len(self.a)

    @property
    def chain(self) -> SerialChain:
        """The whole table as a :class:`~rhnc.arms.chain.SerialChain` (see :meth:`serial`)."""
        return self.serial()

    def serial(self, links: int | None = None) -> SerialChain:
        """Links ``0..links-1`` (default all) as a :class:`~rhnc.arms.chain.SerialChain` of ``n`` joints.

        ``Rz(q_i + offset_i) Tz(d_i) Tx(a_i) Rx(alpha_i)`` is a joint rotation ``Rz(offset_i) Rz(q_i)``
        then the fixed ``Tz Tx Rx``, which becomes the next joint's origin (or the tool); the joints past
        ``links`` do not move the tool.
        """
        k = self.n if links is None else links
        turn = [dh_transform(np.float64(self.offset[i]), 0.0, 0.0, 0.0) for i in range(k)]
        fixed = [dh_transform(np.float64(0.0), self.d[i], self.a[i], self.alpha[i]) for i in range(k)]
        origins = [turn[0]] + [fixed[i - 1] @ turn[i] for i in range(1, k)]
        return SerialChain(
            origins=_snap(np.stack(origins)),
            kinds=("revolute",) * k,
            axes=np.tile([0.0, 0.0, 1.0], (k, 1)),
            base=np.asarray(self.base, float),
            tool=_snap(fixed[-1]),
            n_q=self.n,
        )

    def links(self, q, links: int | None = None):
        """``A_0(q_0) .. A_{links-1}``, shape ``(..., links, 4, 4)`` (default all ``n``)."""
        k = self.n if links is None else links
        offset = self.offset[:k].reshape((1,) * (q.ndim - 1) + (k,))
        return dh_transform(q[..., :k] + offset, self.d[:k], self.a[:k], self.alpha[:k])

    def frames(self, q, links: int | None = None):
        """Frames ``0..links`` of ``q`` ``(..., n)``, shape ``(..., links + 1, 4, 4)``: ``base``, ``base A_0``, ..."""
        xp = array_namespace(q)
        A = self.links(q, links)
        T = xp.asarray(self.base).reshape((1,) * (q.ndim - 1) + (4, 4)) + 0.0 * A[..., 0, :, :]  # (..., 4, 4)
        out = [T]
        for i in range(A.shape[-3]):
            T = T @ A[..., i, :, :]
            out.append(T)
        return xp.stack(out, axis=-3)

    def fkine(self, q, links: int | None = None):
        """Transform ``(..., 4, 4)`` of frame ``links`` (default the last) in the base frame."""
        return self.frames(q, links)[..., -1, :, :]

    def position(self, q, links: int | None = None):
        """Origin ``(..., 3)`` of frame ``links`` (default the last).

        The same product as :meth:`fkine`, written out entry by entry (rotation ``R`` and origin ``p``,
        ``p += R (a cos, a sin, d)``, ``R = R Rz(theta) Rx(alpha)``) on arrays of the batch shape: under
        JAX the whole chain fuses into a few elementwise kernels instead of many tiny batched matrix
        products, which makes training through the kinematics tens of times faster.
        """
        xp = array_namespace(q)
        R = [[float(v) for v in row[:3]] for row in np.asarray(self.base)[:3]]
        p = [float(v) for v in np.asarray(self.base)[:3, 3]]
        for i in range(self.n if links is None else links):
            th = q[..., i] + self.offset[i]
            c, s = xp.cos(th), xp.sin(th)
            ca, sa, a, d = math.cos(self.alpha[i]), math.sin(self.alpha[i]), float(self.a[i]), float(self.d[i])
            p = [p[r] + a * (R[r][0] * c + R[r][1] * s) + d * R[r][2] for r in range(3)]
            M = ((c, -s * ca, s * sa), (s, c * ca, -c * sa), (0.0, sa, ca))  # Rz(theta) Rx(alpha)
            R = [[R[r][0] * M[0][j] + R[r][1] * M[1][j] + R[r][2] * M[2][j] for j in range(3)] for r in range(3)]
        return xp.stack([xp.asarray(v) + 0.0 * q[..., 0] for v in p], axis=-1)

    def jacob0(self, q, links: int | None = None):
        """Position Jacobian ``(..., 3, n)`` of frame ``links``'s origin: ``z_i x (p - o_i)``, zero beyond ``links``."""
        xp = array_namespace(q)
        F = self.frames(q, links)
        p = F[..., -1:, :3, 3]
        cols = xp.cross(F[..., :-1, :3, 2], p - F[..., :-1, :3, 3])  # (..., links, 3)
        pad = xp.zeros(cols.shape[:-2] + (self.n - cols.shape[-2], 3), dtype=cols.dtype)
        return xp.swapaxes(xp.concatenate([cols, pad], axis=-2), -1, -2)
