"""The iCub left arm (the DH table of iKin's ``iCubArm("left")``, version 1), torso held at zero: 7 arm joints in 3-D.

Joint angles ``q = (shoulder pitch, roll, yaw, elbow, wrist pronosupination,
pitch, yaw)`` in radians; positions in metres in iCub's root frame (the torso
base: x backwards, y to the right, z up), ``H0`` included. The torso links
0-2 are blocked at 0, so they fold into a constant base transform. The end
effector is the palm frame after link 9 (iCub's default; all seven joints
move it) or the wrist after link 7 (the paper's; only the first four move it,
the wrist joints then only serve the posture).

Besides the joint limits, the shoulder is bounded by iCub's cable constraints,
linear in (pitch, roll, yaw): exposed as ``coupled_constraints = (C, lo, hi)``
with ``lo <= C q <= hi`` (radians), used by :mod:`rhnc.arms.resolved_rate`, the
training sampler and the MuJoCo model (fixed tendons).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from rhnc._xp import array_namespace
from rhnc.arms.chain import SerialChain
from rhnc.arms.dh import DHChain
from rhnc.arms.reach import IKResult, joint_table, nearest_reachable, reach_ik, uniform_joints

__all__ = ["ICubArm", "icub_left_arm", "ICUB_LEFT_ARM_DH", "H0"]

# a, d [m]; alpha, offset, min, max [deg]: iKin's iCubArm("left"), version 1.
ICUB_LEFT_ARM_DH = np.array(
    [
        [0.032, 0.0, 90.0, 0.0, -22.0, 84.0],  # 0 torso pitch
        [0.0, -0.0055, 90.0, -90.0, -39.0, 39.0],  # 1 torso roll
        [0.0233647, -0.1433, -90.0, 105.0, -59.0, 59.0],  # 2 torso yaw
        [0.0, 0.10774, -90.0, 90.0, -95.5, 5.0],  # 3 shoulder pitch
        [0.0, 0.0, 90.0, -90.0, 0.0, 160.8],  # 4 shoulder roll
        [0.015, 0.15228, -90.0, 75.0, -37.0, 100.0],  # 5 shoulder yaw
        [-0.015, 0.0, 90.0, 0.0, 5.5, 106.0],  # 6 elbow
        [0.0, 0.1373, 90.0, -90.0, -50.0, 50.0],  # 7 wrist pronosupination
        [0.0, 0.0, 90.0, 90.0, -65.0, 10.0],  # 8 wrist pitch
        [0.0625, -0.016, 0.0, 0.0, -25.0, 25.0],  # 9 wrist yaw
    ]
)
H0 = np.array([[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
TORSO = 3  # links 0-2, held at 0

# Shoulder cable constraints on (pitch, roll, yaw) in degrees: lo <= C q <= hi.
_CABLE_C = np.array([[1.71, -1.71, 0.0], [1.71, -1.71, -1.71], [0.0, 1.0, 1.0], [0.0, 1.0, 0.0]])
_CABLE_LO = np.array([-347.0, -366.57, -66.6, -np.inf])
_CABLE_HI = np.array([np.inf, 112.42, 213.3, 100.0])

_EE_LINKS = {"palm": 7, "wrist": 5}  # arm links up to link 9 (palm) or link 7 (wrist)
# Balls inside the reachable set, checked by inverse kinematics (tests/test_icub.py). The wrist's
# reachable set is a shell 0.199-0.291 m around the shoulder, so its ball is small.
_WORKSPACE = {"palm": ((-0.264, -0.121, 0.070), 0.07), "wrist": ((-0.2075, -0.196, 0.0576), 0.04)}


def _chain() -> tuple[DHChain, np.ndarray]:
    """The 7-link arm chain with the blocked torso folded into its base, and the torso frames' origins."""
    tab = ICUB_LEFT_ARM_DH
    torso = DHChain(
        a=tab[:TORSO, 0], d=tab[:TORSO, 1], alpha=np.radians(tab[:TORSO, 2]), offset=np.radians(tab[:TORSO, 3]), base=H0
    )
    frames = torso.frames(np.zeros(TORSO))
    arm = DHChain(
        a=tab[TORSO:, 0],
        d=tab[TORSO:, 1],
        alpha=np.radians(tab[TORSO:, 2]),
        offset=np.radians(tab[TORSO:, 3]),
        base=frames[-1],
    )
    return arm, np.vstack([np.zeros(3), frames[:, :3, 3]])


@dataclass(frozen=True, eq=False)
class ICubArm:
    """The iCub left arm with the torso blocked (build it with :func:`icub_left_arm`).

    Attributes
    ----------
    dh
        The 7 arm links as a :class:`~rhnc.arms.dh.DHChain` whose base holds ``H0`` and the torso.
    end_effector
        ``"palm"`` or ``"wrist"``.
    q_min, q_max, q_home
        Joint limits and the start (and preferred) posture [rad], ``(7,)``.
    qd_max
        Joint speed limits [rad/s]: 2 rad/s, the bound joint-space tasks
        command within (a chosen figure, not a motor's rating).
    coupled_constraints
        ``(C (4, 7), lo (4,), hi (4,))``: the shoulder cable constraints [rad].
    workspace_center, workspace_radius
        A ball inside the reachable set (limits and cables respected) where generated motions live.
    link_masses, link_radii
        Masses [kg] (after iCub's iDyn model) and radii [m] of the links, for the MuJoCo model.
    """

    dh: DHChain
    torso_points: np.ndarray
    end_effector: str = "palm"
    q_min: np.ndarray = field(default_factory=lambda: np.radians(ICUB_LEFT_ARM_DH[TORSO:, 4]))
    q_max: np.ndarray = field(default_factory=lambda: np.radians(ICUB_LEFT_ARM_DH[TORSO:, 5]))
    q_home: np.ndarray = field(default_factory=lambda: np.radians([-30.0, 30.0, 0.0, 45.0, 0.0, 0.0, 0.0]))
    coupled_constraints: tuple = field(
        default_factory=lambda: (np.hstack([_CABLE_C, np.zeros((4, 4))]), np.radians(_CABLE_LO), np.radians(_CABLE_HI))
    )
    workspace_center: np.ndarray = field(default_factory=lambda: np.array(_WORKSPACE["palm"][0]))
    workspace_radius: float = _WORKSPACE["palm"][1]
    link_masses: np.ndarray = field(default_factory=lambda: np.array([0.189, 0.179, 0.884, 0.074, 0.525, 0.05, 0.213]))
    link_radii: np.ndarray = field(default_factory=lambda: np.array([0.03, 0.03, 0.03, 0.025, 0.025, 0.02, 0.02]))
    qd_max: np.ndarray = field(default_factory=lambda: np.full(7, 2.0))
    name: str = "icub"
    kind: str = "icub"
    n_joints: int = 7
    nc: int = 3
    joint_names: tuple[str, ...] = (
        "shoulder_pitch",
        "shoulder_roll",
        "shoulder_yaw",
        "elbow",
        "wrist_prosup",
        "wrist_pitch",
        "wrist_yaw",
    )
    _memo: dict = field(default_factory=dict, repr=False)

    @property
    def ee_links(self) -> int:
        return _EE_LINKS[self.end_effector]

    @property
    def chain(self) -> SerialChain:
        """The DH table up to the end effector as a :class:`~rhnc.arms.chain.SerialChain` (made once)."""
        if "chain" not in self._memo:
            self._memo["chain"] = self.dh.serial(self.ee_links)
        return self._memo["chain"]

    def description(self) -> dict:
        """What the browser page draws and inverts it from: ``kind`` ``"icub"``, the DH chain, the torso and
        the table of feasible configurations :meth:`project_reachable` starts from."""
        table_q, table_p = joint_table(self, self._memo)
        ch = self.dh
        return {
            "ik_table": {"q": table_q.tolist(), "p": table_p.tolist()},
            "kind": "icub",
            "end_effector": self.end_effector,
            "ee_links": self.ee_links,
            "chain": {
                "a": ch.a.tolist(),
                "d": ch.d.tolist(),
                "alpha": ch.alpha.tolist(),
                "offset": ch.offset.tolist(),
                "base": ch.base.tolist(),
            },
            "torso_points": np.asarray(self.torso_points, float).tolist(),
        }

    def fkine(self, q):
        """Transform ``(4, 4)`` of the end effector in the root frame (``H0`` and the torso included)."""
        return self.dh.fkine(q, self.ee_links)

    def position(self, q):
        """End-effector position ``(3,)`` (NumPy or JAX ``q`` ``(7,)``; traceable)."""
        return self.dh.position(q, self.ee_links)

    def jacob0(self, q):
        """Position Jacobian ``(3, 7)`` in the root frame (zero columns for the joints that cannot move the end effector)."""
        return self.dh.jacob0(q, self.ee_links)

    def link_points(self, q) -> np.ndarray:
        """Root, torso, shoulder, elbow, wrist (and palm) positions ``(k, 3)``, for drawing the arm."""
        pts = self.dh.frames(np.asarray(q, float), self.ee_links)[:, :3, 3]
        return np.vstack([self.torso_points, pts[1:]])

    def feasible(self, q, tol: float = 1e-9):
        """Whether ``q`` ``(..., 7)`` is within the joint limits and the cable constraints."""
        C, lo, hi = self.coupled_constraints
        xp = array_namespace(q)
        lead = (1,) * (q.ndim - 1)  # explicit broadcasting (JAX may forbid rank promotion)
        g = q @ xp.asarray(C.T)
        ok = xp.all(
            (q >= (self.q_min - tol).reshape(lead + (-1,))) & (q <= (self.q_max + tol).reshape(lead + (-1,))), axis=-1
        )
        return ok & xp.all((g >= (lo - tol).reshape(lead + (-1,))) & (g <= (hi + tol).reshape(lead + (-1,))), axis=-1)

    def sample_joints(self, key, count: int):
        """``count`` joint configurations drawn uniformly over the feasible set (JAX, traceable).

        Uniform in the joint box, with the configurations that break a cable
        constraint replaced by feasible ones of an oversampled draw (about 60%
        of the box is feasible, so 4x oversampling leaves a shortfall with
        negligible probability; a shortfall would repeat box samples).
        """
        q = uniform_joints(key, 4 * count, self.q_min, self.q_max)
        return q[(~self.feasible(q)).argsort(stable=True)[:count]]

    def ik(self, p: np.ndarray, q0: np.ndarray | None = None) -> IKResult:
        """Joint angles within the constraints whose end effector is nearest ``p`` (see :func:`~rhnc.arms.reach.reach_ik`)."""
        return reach_ik(self, p, self._memo, q0)

    def project_reachable(self, p: np.ndarray) -> np.ndarray:
        """The nearest reachable point to ``p`` (``p`` itself when reachable), found numerically
        (see :func:`~rhnc.arms.reach.nearest_reachable`)."""
        return nearest_reachable(self, p, self._memo)


def icub_left_arm(end_effector: str = "palm") -> ICubArm:
    """The iCub left arm (iKin's ``iCubArm("left")``), torso at 0, end effector ``"palm"`` (link 9) or ``"wrist"`` (link 7).

    Examples
    --------
    >>> arm = icub_left_arm()
    >>> arm.fkine(np.zeros(7)).shape
    (4, 4)
    """
    if end_effector not in _EE_LINKS:
        raise ValueError(f"unknown end effector {end_effector!r}; allowed: 'palm', 'wrist'")
    chain, torso_points = _chain()
    center, radius = _WORKSPACE[end_effector]
    return ICubArm(
        dh=chain,
        torso_points=torso_points,
        end_effector=end_effector,
        workspace_center=np.array(center),
        workspace_radius=radius,
    )
