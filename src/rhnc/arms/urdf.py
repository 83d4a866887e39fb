"""Any serial chain of a URDF robot model as an rhnc arm.

:func:`from_urdf` reads a URDF (a file, or ``"example-robot-data:<robot>"``
for a model of the ``example-robot-data`` package) with ``yourdfpy``, without
its meshes, and keeps the chain of joints from ``base_link`` to ``tip_link``
as a :class:`~rhnc.arms.chain.SerialChain`: fixed joints and ``locked`` joints
(held at given values) fold into the link transforms; revolute, continuous
and prismatic joints about any axis stay. Positions are in metres in the
base link's frame, joint values in radians (metres for prismatic joints), in
the order of :attr:`UrdfArm.joint_names` (the chain's order from the base).

Limits: a continuous joint takes the URDF's ``lower``/``upper`` when its
``<limit>`` gives them, else :data:`CONTINUOUS_RANGE` ``[-pi, pi]`` (a full
turn; every position it can reach is reached in it) with a warning unless
``q_min``/``q_max`` set it; a joint without a velocity limit is given
:data:`DEFAULT_QD_MAX` with a warning. Any limit can be overridden. A home
posture near a singularity is warned of (:func:`~rhnc.arms.reach.check_posture`).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from rhnc.arms.chain import SerialChain
from rhnc.arms.reach import (
    IKResult,
    check_posture,
    joint_table,
    nearest_reachable,
    reach_ik,
    uniform_joints,
    workspace_ball,
)
from rhnc.arms.urdf_source import (
    ERD_PREFIX,
    MOVING,
    UrdfError,
    _check_link,
    _default_tip,
    _load,
    _path_to,
    _tree,
    resolve_source,
    robot_names,
)

__all__ = [
    "CONTINUOUS_RANGE",
    "DEFAULT_QD_MAX",
    "ERD_PREFIX",
    "UrdfArm",
    "UrdfError",
    "from_urdf",
    "resolve_source",
    "robot_names",
]

DEFAULT_QD_MAX = {"revolute": 2.0, "prismatic": 0.5}  # [rad/s], [m/s]
# A continuous joint without a range: one full turn, in which every position it can reach is reached.
CONTINUOUS_RANGE = (-np.pi, np.pi)


def _per_joint(name: str, values: Mapping[str, float] | None, names: Sequence[str]) -> dict[str, float]:
    """``values`` checked to name chain joints (``name`` is the argument, for messages)."""
    values = dict(values or {})
    for k, v in values.items():
        if k not in names:
            raise UrdfError(name, f"no joint {k!r} on the chain; its joints: {', '.join(names)}")
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not np.isfinite(v):
            raise UrdfError(name, f"{k}: must be a finite number, got {v!r}")
    return {k: float(v) for k, v in values.items()}


def _limits(j) -> tuple[float, float, float | None, bool]:
    """``(lower, upper, velocity or None, range defaulted)`` of a moving joint; a continuous joint takes the
    URDF's lower/upper when it gives an interval, else :data:`CONTINUOUS_RANGE`."""
    lim = j.limit
    lo, hi = (None, None) if lim is None else (lim.lower, lim.upper)
    defaulted = False
    if j.type == "continuous" and (lo is None or hi is None or not lo < hi):
        (lo, hi), defaulted = CONTINUOUS_RANGE, True
    elif lo is None or hi is None:
        raise UrdfError("source", f"joint {j.name!r} ({j.type}) has no lower/upper limit")
    vel = None if lim is None or lim.velocity is None or not lim.velocity > 0 else float(lim.velocity)
    return float(lo), float(hi), vel, defaulted


def _tool(tool_offset) -> np.ndarray:
    T = np.eye(4)
    if tool_offset is None:
        return T
    a = np.asarray(tool_offset, dtype=float)
    if a.shape == (3,):
        T[:3, 3] = a
    elif a.shape == (4, 4):
        T = a
    else:
        raise UrdfError(
            "tool_offset", f"must be a point (3,) or a transform (4, 4) in the tip link's frame, got shape {a.shape}"
        )
    if not np.all(np.isfinite(T)):
        raise UrdfError("tool_offset", "must be finite")
    return T


@dataclass(frozen=True, eq=False)
class UrdfArm:
    """A serial chain of a URDF as an arm (build it with :func:`from_urdf`).

    Attributes
    ----------
    name
        The robot's name in the URDF.
    chain
        The kinematics (:class:`~rhnc.arms.chain.SerialChain`), base link frame to tip (and tool offset).
    joint_names
        The moving joints, from the base.
    q_min, q_max, q_home, qd_max
        Joint limits, start posture and velocity limits ``(n_joints,)`` [rad, rad/s; m, m/s for prismatic].
    source, base_link, tip_link, locked
        Where the chain comes from: URDF file, end links, joints held (name: value).
    workspace
        ``(center (3,), radius)`` of a ball inside the reachable set where generated target motions live;
        ``None``: computed on first use by :func:`~rhnc.arms.reach.workspace_ball` and kept.
    """

    name: str
    chain: SerialChain
    joint_names: tuple[str, ...]
    q_min: np.ndarray
    q_max: np.ndarray
    q_home: np.ndarray
    qd_max: np.ndarray
    source: Path
    base_link: str
    tip_link: str
    locked: dict = field(default_factory=dict)
    workspace: tuple | None = None
    nc: int = 3
    kind: str = "urdf"
    coupled_constraints: None = None
    _memo: dict = field(default_factory=dict, repr=False)

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    def _ball(self) -> tuple[np.ndarray, float]:
        if "ball" not in self._memo:
            c, r = self.workspace if self.workspace is not None else workspace_ball(self)
            self._memo["ball"] = (np.asarray(c, float), float(r))
        return self._memo["ball"]

    @property
    def workspace_center(self) -> np.ndarray:
        return self._ball()[0].copy()

    @property
    def workspace_radius(self) -> float:
        return self._ball()[1]

    def description(self) -> dict:
        """What the browser page draws and inverts it from: ``kind`` ``"chain"``, the serial chain, and the
        table of feasible configurations :meth:`project_reachable` starts from."""
        table_q, table_p = joint_table(self, self._memo)
        sc = self.chain
        return {
            "ik_table": {"q": table_q.tolist(), "p": table_p.tolist()},
            "kind": "chain",
            "chain": {
                "origins": np.asarray(sc.origins, np.float64).tolist(),
                "kinds": list(sc.kinds),
                "axes": np.asarray(sc.axes, np.float64).tolist(),
                "base": np.asarray(sc.base, np.float64).tolist(),
                "tool": np.asarray(sc.tool, np.float64).tolist(),
            },
        }

    def fkine(self, q):
        """Transform ``(..., 4, 4)`` of the tip (with the tool offset) in the base link's frame (NumPy, JAX, CasADi)."""
        return self.chain.fkine(q)

    def position(self, q):
        """Tip position ``(..., 3)`` in the base link's frame (traceable under JAX)."""
        return np.array(self.chain.kinematics_one(q.tolist())[0]) if self._one(q) else self.chain.position(q)

    def jacob0(self, q):
        """Position Jacobian ``(..., 3, n_joints)`` in the base link's frame."""
        return np.array(self.chain.kinematics_one(q.tolist())[1]) if self._one(q) else self.chain.jacob0(q)

    def _one(self, q) -> bool:
        """One NumPy configuration (what a closed loop asks every step): the chain's straight-line function, the
        same sums to rounding at a hundredth of the time of the product of transforms."""
        return isinstance(q, np.ndarray) and q.shape == (self.n_joints,) and q.dtype.kind in "fiu"

    def link_points(self, q) -> np.ndarray:
        """Base, joint origins and tip ``(n_joints + 2, 3)``, for drawing the arm."""
        return np.vstack([self.chain.base[:3, 3], self.chain.points(np.asarray(q, float))])

    def feasible(self, q, tol: float = 1e-9):
        """Whether ``q`` ``(..., n_joints)`` is within the joint limits."""
        return np.all((q >= self.q_min - tol) & (q <= self.q_max + tol), axis=-1)

    def sample_joints(self, key, count: int):
        """``count`` configurations drawn uniformly within the joint limits (JAX, traceable)."""
        return uniform_joints(key, count, self.q_min, self.q_max)

    def ik(self, p: np.ndarray, q0: np.ndarray | None = None) -> IKResult:
        """Joint angles within the limits whose tip is nearest ``p`` (see :func:`~rhnc.arms.reach.reach_ik`)."""
        return reach_ik(self, p, self._memo, q0)

    def project_reachable(self, p: np.ndarray) -> np.ndarray:
        """The nearest reachable point to ``p`` (see :func:`~rhnc.arms.reach.nearest_reachable`)."""
        return nearest_reachable(self, p, self._memo)


def from_urdf(
    source: str | Path,
    base_link: str | None = None,
    tip_link: str | None = None,
    locked: Mapping[str, float] | None = None,
    tool_offset=None,
    *,
    q_home: Sequence[float] | Mapping[str, float] | None = None,
    q_min: Mapping[str, float] | None = None,
    q_max: Mapping[str, float] | None = None,
    qd_max: Mapping[str, float] | None = None,
    workspace: tuple | None = None,
) -> UrdfArm:
    """The serial chain of a URDF from ``base_link`` to ``tip_link`` as an arm.

    Parameters
    ----------
    source
        A ``.urdf`` file, or ``"example-robot-data:<robot>"`` (e.g. ``"example-robot-data:panda"``).
    base_link, tip_link
        The chain's ends; defaults: the root link, and the only end link below ``base_link``.
    locked
        Chain joints held at a value (``{"torso_pitch": 0.0}``): they fold into the link transforms.
    tool_offset
        A point ``(3,)`` or a transform ``(4, 4)`` in the tip link's frame [m]: the end effector.
    q_home
        Start posture, in the order of ``joint_names`` or by name (default the middle of the limits).
    q_min, q_max, qd_max
        Limits overriding the URDF's, by joint name.
    workspace
        ``(center, radius)`` of the target ball, when known (default: computed on first use).

    Raises
    ------
    UrdfError
        (an :class:`~rhnc.errors.InputError`) naming the argument at fault: an unreadable or malformed
        URDF, a closed chain, an unknown link or joint (the existing ones are listed), several candidate
        tips (named), a locked value or home posture outside the limits.

    Examples
    --------
    >>> arm = from_urdf("example-robot-data:panda", tip_link="panda_hand")  # doctest: +SKIP
    >>> arm.joint_names[0], arm.n_joints  # doctest: +SKIP
    ('panda_joint1', 7)
    """
    path = resolve_source(source)
    robot = _load(path)
    base, tip, path_joints = _chain_joints(robot, path, base_link, tip_link)
    chain_names = [j.name for j in path_joints if j.type in MOVING]
    held = _per_joint("locked", locked, chain_names)
    for j in path_joints:
        if j.type in MOVING and j.name not in held and j.mimic is not None:
            raise UrdfError(
                "locked", f"joint {j.name!r} mimics {j.mimic.joint!r}; lock it (mimic joints are not supported)"
            )
    names = [j.name for j in path_joints if j.type in MOVING and j.name not in held]
    if not names:
        raise UrdfError("tip_link", f"no moving joint between {base!r} and {tip!r}")
    origins, kinds, axes, bounds, T = _fold(path_joints, held, path)
    lo, hi, vel = (np.array(c, dtype=float) for c in list(zip(*bounds))[:3])
    for arg, override, arr in (("q_min", q_min, lo), ("q_max", q_max, hi), ("qd_max", qd_max, vel)):
        for k, v in _per_joint(arg, override, names).items():
            arr[names.index(k)] = v
    if np.any(vel <= 0):
        raise UrdfError("qd_max", f"velocity limits must be > 0, got {dict(zip(names, vel.tolist()))}")
    if np.any(lo >= hi):
        bad = [k for k, a, b in zip(names, lo, hi) if a >= b]
        raise UrdfError("q_min", f"lower limit not below the upper one for {', '.join(bad)}")
    chain = SerialChain(origins=np.stack(origins), kinds=tuple(kinds), axes=np.stack(axes), tool=T @ _tool(tool_offset))
    arm = UrdfArm(
        name=robot.name or path.stem,
        chain=chain,
        joint_names=tuple(names),
        q_min=lo,
        q_max=hi,
        q_home=_home(q_home, names, lo, hi),
        qd_max=vel,
        source=path,
        base_link=base,
        tip_link=tip,
        locked=held,
        workspace=workspace,
    )
    defaulted = [k for k, (*_, d) in zip(names, bounds) if d and k not in (q_min or {}) and k not in (q_max or {})]
    if defaulted:
        warnings.warn(
            f"{path.name}: continuous joint(s) {', '.join(defaulted)} have no range in the URDF; using "
            f"[{CONTINUOUS_RANGE[0]:.4g}, {CONTINUOUS_RANGE[1]:.4g}] rad (one full turn); set another with "
            "[arm] q_min / q_max",
            stacklevel=2,
        )
    check_posture(arm, arm.q_home, "q_home" if q_home is not None else "q_home (default: the middle of the limits)")
    return arm


def _chain_joints(robot, path: Path, base_link: str | None, tip_link: str | None) -> tuple[str, str, list]:
    """``(base, tip, joints from base to tip)`` of the chain asked for, its ends checked."""
    parent_joint, root = _tree(robot, str(path))
    links = [link.name for link in robot.links]
    base = root if base_link is None else base_link
    _check_link("base_link", base, links)
    tip = _default_tip(parent_joint, base, links) if tip_link is None else tip_link
    _check_link("tip_link", tip, links)
    path_joints = _path_to(parent_joint, base, tip)
    if path_joints is None:
        raise UrdfError(
            "tip_link",
            f"link {tip!r} is not below {base!r} in the URDF tree "
            f"(the links below {base!r}: "
            + ", ".join(k for k in links if k != base and _path_to(parent_joint, base, k) is not None)
            + ")",
        )
    for j in path_joints:
        if j.type not in MOVING and j.type != "fixed":
            raise UrdfError(
                "source",
                f"joint {j.name!r} is {j.type}; a chain holds revolute, continuous, prismatic and fixed joints",
            )
    return base, tip, path_joints


def _fold(path_joints: list, held: dict[str, float], path: Path) -> tuple[list, list, list, list, np.ndarray]:
    """``(origins, kinds, axes, bounds, T)`` of the moving joints, the fixed and locked joints folded in: each
    moving joint's origin is the product since the previous moving joint, ``T`` the rest up to the tip;
    ``bounds`` ``(lower, upper, velocity, range defaulted)`` per joint."""
    T, origins, kinds, axes, bounds, missing_vel = np.eye(4), [], [], [], [], []
    for j in path_joints:
        T = T @ np.asarray(j.origin if j.origin is not None else np.eye(4), float)
        if j.type == "fixed":
            continue
        kind, axis = MOVING[j.type], np.asarray(j.axis if j.axis is not None else [1.0, 0.0, 0.0], float)
        if not np.linalg.norm(axis) > 1e-9:
            raise UrdfError("source", f"joint {j.name!r} has a zero axis")
        axis = axis / np.linalg.norm(axis)
        j_lo, j_hi, j_vel, defaulted = _limits(j)
        if j.name in held:
            v = held[j.name]
            if not j_lo - 1e-12 <= v <= j_hi + 1e-12:
                raise UrdfError("locked", f"{j.name} = {v:g} is outside its limits [{j_lo:g}, {j_hi:g}]")
            one = SerialChain(origins=np.eye(4)[None], kinds=(kind,), axes=axis[None])
            T = T @ one.fkine(np.array([v]))
            continue
        origins.append(T)
        kinds.append(kind)
        axes.append(axis)
        T = np.eye(4)
        if j_vel is None:
            missing_vel.append(j.name)
            j_vel = DEFAULT_QD_MAX[kind]
        bounds.append((j_lo, j_hi, j_vel, defaulted))
    if missing_vel:
        warnings.warn(
            f"{path.name}: no velocity limit for {', '.join(missing_vel)}; using "
            f"{DEFAULT_QD_MAX['revolute']} rad/s ({DEFAULT_QD_MAX['prismatic']} m/s prismatic)",
            stacklevel=3,
        )
    return origins, kinds, axes, bounds, T


def _home(q_home, names: list[str], lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    if q_home is None:
        return 0.5 * (lo + hi)
    if isinstance(q_home, Mapping):
        home = 0.5 * (lo + hi)
        for k, v in _per_joint("q_home", q_home, names).items():
            home[names.index(k)] = v
    else:
        home = np.asarray(q_home, dtype=float)
        if home.shape != (len(names),) or not np.all(np.isfinite(home)):
            raise UrdfError("q_home", f"must be {len(names)} finite values (joints {', '.join(names)}), got {q_home!r}")
    out = [f"{k} = {v:g} not in [{a:g}, {b:g}]" for k, v, a, b in zip(names, home, lo, hi) if not a <= v <= b]
    if out:
        raise UrdfError("q_home", "must be inside the joint limits: " + "; ".join(out))
    return home
