"""Two-link planar arm (the paper's first model), link lengths of the iCub arm.

Joint angles ``q = (shoulder, elbow)`` in radians, positions in metres in the
base frame (x forward, y to the side). The elbow is kept within
``[10 deg, 160 deg]``, away from the singular configurations 0 and pi, so the
reachable set (the image of the joint box) has no singular point inside.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from rhnc._xp import array_namespace
from rhnc.arms.chain import SerialChain
from rhnc.arms.dh import DHChain
from rhnc.arms.reach import uniform_joints
from rhnc.interfaces import IKResult

__all__ = ["PlanarArm", "planar_arm"]


def _nearest_on_arc(p: np.ndarray, center: np.ndarray, radius: float, lo: float, hi: float) -> np.ndarray:
    """Nearest point to ``p`` on the circle arc of angles ``[lo, hi]`` (``hi - lo < 2 pi``)."""
    d = p - center
    ang = np.arctan2(d[1], d[0])
    mid = 0.5 * (lo + hi)
    ang = mid + (ang - mid + np.pi) % (2 * np.pi) - np.pi  # the angle's copy nearest the arc's middle
    if ang < lo or ang > hi:
        ends = [center + radius * np.array([np.cos(a), np.sin(a)]) for a in (lo, hi)]
        return min(ends, key=lambda e: float(np.sum((e - p) ** 2)))
    return center + radius * np.array([np.cos(ang), np.sin(ang)])


@dataclass(frozen=True)
class PlanarArm:
    """Two-link planar arm.

    Parameters
    ----------
    l1, l2
        Upper-arm and forearm (to wrist) lengths [m].
    q_min, q_max
        Joint limits [rad].
    q_home
        Start configuration of closed-loop runs [rad].
    qd_max
        Joint speed limits [rad/s]: 2 rad/s, the bound joint-space tasks
        command within (a chosen figure, not a motor's rating).
    link_masses, link_radii
        Masses [kg] (Li & Todorov's iLQR arm, Li & Todorov 2004) and radii [m] of the links, for the
        MuJoCo model (:attr:`dh`, in the horizontal plane: gravity along -z loads no joint).

    Examples
    --------
    >>> arm = planar_arm()
    >>> arm.position(np.zeros(2)).round(3)
    array([0.289, 0.   ])
    """

    l1: float = 0.152
    l2: float = 0.137
    q_min: np.ndarray = field(default_factory=lambda: np.radians([-90.0, 10.0]))
    q_max: np.ndarray = field(default_factory=lambda: np.radians([90.0, 160.0]))
    q_home: np.ndarray = field(default_factory=lambda: np.radians([-10.0, 95.0]))
    qd_max: np.ndarray = field(default_factory=lambda: np.full(2, 2.0))
    workspace_center: np.ndarray = field(default_factory=lambda: np.array([0.12, 0.10]))
    workspace_radius: float = 0.09
    link_masses: np.ndarray = field(default_factory=lambda: np.array([1.4, 1.0]))
    link_radii: np.ndarray = field(default_factory=lambda: np.array([0.03, 0.025]))
    name: str = "planar"
    kind: str = "planar"
    ee_links: int = 2
    n_joints: int = 2
    nc: int = 2
    joint_names: tuple[str, ...] = ("shoulder", "elbow")
    coupled_constraints: None = None

    @property
    def dh(self) -> DHChain:
        """The two links as a DH table, ``a = (l1, l2)`` about parallel z axes."""
        return DHChain(a=np.array([self.l1, self.l2]), d=np.zeros(2), alpha=np.zeros(2), offset=np.zeros(2))

    @cached_property
    def chain(self) -> SerialChain:
        """Two revolute joints about z in the plane (its positions are the first two of the chain's three
        coordinates); made once."""
        reach = [np.eye(4), np.eye(4)]
        reach[0][0, 3], reach[1][0, 3] = self.l1, self.l2
        return SerialChain(
            origins=np.stack([np.eye(4), reach[0]]),
            kinds=("revolute", "revolute"),
            axes=np.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]),
            tool=reach[1],
        )

    def description(self) -> dict:
        """What the browser page draws it from: ``kind`` ``"planar"`` and the link lengths."""
        return {"kind": "planar", "l1": self.l1, "l2": self.l2}

    def position(self, q):
        """End-effector position ``(..., 2)`` for joint angles ``q`` ``(..., 2)`` (NumPy or JAX)."""
        xp = array_namespace(q)
        a, b = q[..., 0], q[..., 0] + q[..., 1]
        return xp.stack([self.l1 * xp.cos(a) + self.l2 * xp.cos(b), self.l1 * xp.sin(a) + self.l2 * xp.sin(b)], axis=-1)

    def jacob0(self, q):
        """Position Jacobian ``d position / dq``, shape ``(..., 2, 2)``."""
        xp = array_namespace(q)
        a, b = q[..., 0], q[..., 0] + q[..., 1]
        s1, c1, s12, c12 = xp.sin(a), xp.cos(a), xp.sin(b), xp.cos(b)
        return xp.stack(
            [
                xp.stack([-self.l1 * s1 - self.l2 * s12, -self.l2 * s12], axis=-1),
                xp.stack([self.l1 * c1 + self.l2 * c12, self.l2 * c12], axis=-1),
            ],
            axis=-2,
        )

    def fkine(self, q):
        """Homogeneous transform ``(4, 4)`` of the end effector in the base frame (rotation about z)."""
        xp = array_namespace(q)
        p, th = self.position(q), q[0] + q[1]
        c, s, z, o = xp.cos(th), xp.sin(th), xp.zeros(()), xp.ones(())
        return xp.stack(
            [
                xp.stack([c, -s, z, p[0]]),
                xp.stack([s, c, z, p[1]]),
                xp.stack([z, z, o, z]),
                xp.stack([z, z, z, o]),
            ]
        )

    def elbow_position(self, q) -> np.ndarray:
        """Position of the elbow ``(2,)``."""
        return np.array([self.l1 * np.cos(q[0]), self.l1 * np.sin(q[0])])

    def link_points(self, q) -> np.ndarray:
        """Base, elbow and end-effector positions ``(3, 2)``, for drawing the arm."""
        return np.stack([np.zeros(2), self.elbow_position(q), self.position(np.asarray(q, float))])

    def _reach(self, elbow: float) -> float:
        return float(np.sqrt(self.l1**2 + self.l2**2 + 2 * self.l1 * self.l2 * np.cos(elbow)))

    def _beta(self, elbow: float) -> float:
        return float(np.arctan2(self.l2 * np.sin(elbow), self.l1 + self.l2 * np.cos(elbow)))

    def _elbow_up(self, p: np.ndarray) -> np.ndarray | None:
        """Joint angles (elbow positive) placing the end effector at ``p``, or ``None`` if out of reach."""
        r2 = float(p[0] ** 2 + p[1] ** 2)
        c2 = (r2 - self.l1**2 - self.l2**2) / (2 * self.l1 * self.l2)
        if not -1.0 <= c2 <= 1.0:
            return None
        q2 = float(np.arccos(c2))
        q1 = float(np.arctan2(p[1], p[0])) - self._beta(q2)
        q1 = (q1 + np.pi) % (2 * np.pi) - np.pi
        return np.array([q1, q2])

    def is_reachable(self, p: np.ndarray, tol: float = 1e-12) -> bool:
        """Whether ``p`` is the image of a configuration within the joint limits."""
        q = self._elbow_up(p)
        return q is not None and bool(np.all(q >= self.q_min - tol) and np.all(q <= self.q_max + tol))

    def ik(self, p: np.ndarray, q0: np.ndarray | None = None) -> IKResult:
        """The joint angles within the limits whose end effector is nearest ``p`` (closed form; ``q0`` is unused).

        The elbow-positive solution of the nearest reachable point
        (:meth:`project_reachable`); ``success`` when that is ``p`` itself.
        """
        p = np.asarray(p, dtype=float)
        q = self._elbow_up(self.project_reachable(p))
        assert q is not None  # a reachable point has a solution
        q = np.clip(q, self.q_min, self.q_max)
        error = float(np.linalg.norm(self.position(q) - p))
        return IKResult(q=q, success=error <= 1e-9, error=error)

    def sample_joints(self, key, count: int):
        """``count`` configurations uniform in the joint box (JAX, traceable): the feasible set."""
        return uniform_joints(key, count, self.q_min, self.q_max)

    def project_reachable(self, p: np.ndarray) -> np.ndarray:
        """The nearest reachable point to ``p`` (``p`` itself when reachable).

        The reachable set is the image of the joint box; with no singularity
        inside, its boundary lies on the images of the box's four edges, each a
        circle arc, so the nearest point is the nearest of four arc projections.
        """
        p = np.asarray(p, dtype=float)
        if self.is_reachable(p):
            return p.copy()
        (a_lo, e_lo), (a_hi, e_hi) = self.q_min, self.q_max
        candidates = []
        for a in (a_lo, a_hi):  # shoulder at a limit: the hand circles the elbow
            candidates.append(_nearest_on_arc(p, self.elbow_position([a, 0.0]), self.l2, a + e_lo, a + e_hi))
        for e in (e_lo, e_hi):  # elbow at a limit: the hand circles the base
            beta = self._beta(e)
            candidates.append(_nearest_on_arc(p, np.zeros(2), self._reach(e), a_lo + beta, a_hi + beta))
        return min(candidates, key=lambda c: float(np.sum((c - p) ** 2)))


def planar_arm() -> PlanarArm:
    """The planar two-link arm with the iCub arm's upper-arm and forearm lengths (``l1 = 0.152 m``, ``l2 = 0.137 m``)."""
    return PlanarArm()
