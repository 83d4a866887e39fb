"""The interfaces the layers meet at: arms, problems, controllers, plants and estimators.

Structural types (:class:`typing.Protocol`): anything with these attributes
fits, no inheritance needed. A class may still inherit from :class:`Problem`
to take its default :meth:`Problem.reference_rollout`,
:meth:`Problem.scaling_states` and :meth:`Problem.rollout_residuals`.
Shapes follow the project's notation: state ``x`` ``(n,)``, command ``u``
``(m,)``, rollouts ``(T+1, n)`` states and ``(T, m)`` commands, a batch adds
leading axes; an arm has ``n_joints`` joints and a task space of dimension ``nc``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

__all__ = ["IKResult", "Arm", "Problem", "FeedbackLaw", "Plant", "Estimator", "AccelerationEstimator"]


@dataclass(frozen=True)
class IKResult:
    """The answer of :meth:`Arm.ik`.

    Attributes
    ----------
    q
        Joint angles ``(n_joints,)`` within the limits (and coupled
        constraints): the solution, or the nearest the solver reached when it failed.
    success
        Whether ``position(q)`` reaches the point (within the solver's tolerance).
    error
        ``|position(q) - p|`` [m].
    """

    q: np.ndarray
    success: bool
    error: float


@runtime_checkable
class Arm(Protocol):
    """A serial arm: joint limits, kinematics of its end-effector position, reachable set.

    Attributes
    ----------
    name
        Its name in task configs.
    n_joints, nc
        Number of joints and task-space dimension (2 planar, 3 spatial).
    joint_names
        One name per joint.
    q_min, q_max, q_home
        Joint limits and the start (and preferred) posture [rad], ``(n_joints,)``.
    qd_max
        Joint speed limits [rad/s] ``(n_joints,)``.
    coupled_constraints
        ``(C (k, n_joints), lo (k,), hi (k,))`` with ``lo <= C q <= hi`` beyond the
        joint limits (iCub's shoulder cables), or ``None``.
    workspace_center, workspace_radius
        A ball inside the reachable set where generated target motions live.
    kind
        The ``task.arm`` name of its model (``"planar"``, ``"icub"``, ``"urdf"``).
    chain
        Its kinematics as a :class:`rhnc.arms.chain.SerialChain` (what CasADi and MuJoCo models are built from).
    """

    @property
    def name(self) -> str: ...

    @property
    def kind(self) -> str: ...

    @property
    def chain(self) -> Any: ...

    @property
    def n_joints(self) -> int: ...

    @property
    def nc(self) -> int: ...

    @property
    def joint_names(self) -> tuple[str, ...]: ...

    @property
    def q_min(self) -> np.ndarray: ...

    @property
    def q_max(self) -> np.ndarray: ...

    @property
    def q_home(self) -> np.ndarray: ...

    @property
    def qd_max(self) -> np.ndarray: ...

    @property
    def coupled_constraints(self) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None: ...

    @property
    def workspace_center(self) -> np.ndarray: ...

    @property
    def workspace_radius(self) -> float: ...

    def fkine(self, q: Any) -> Any:
        """End-effector transform ``(4, 4)`` in the arm's base frame (NumPy or JAX ``q``)."""
        ...

    def position(self, q: Any) -> Any:
        """End-effector position ``(nc,)`` (NumPy or JAX ``q``, traceable)."""
        ...

    def jacob0(self, q: Any) -> Any:
        """Position Jacobian ``(nc, n_joints)`` in the base frame (NumPy or JAX ``q``)."""
        ...

    def link_points(self, q: Any) -> np.ndarray:
        """Joint and end-effector positions ``(k, nc)`` from the base, for drawing the arm."""
        ...

    def description(self) -> dict:
        """What the browser page draws (and inverts) it from: its ``kind`` of geometry and the geometry."""
        ...

    def project_reachable(self, p: np.ndarray) -> np.ndarray:
        """The reachable point nearest ``p`` (``p`` itself when reachable)."""
        ...

    def sample_joints(self, key: Any, count: int) -> Any:
        """``(count, n_joints)`` configurations drawn uniformly over the feasible set (JAX key, traceable)."""
        ...

    def ik(self, p: np.ndarray, q0: np.ndarray | None = None) -> IKResult:
        """Feasible joint angles placing the end effector at ``p`` (from the start ``q0`` when the solver is local)."""
        ...


class Problem(Protocol):
    """A finite-horizon optimal control problem the stage networks are trained on.

    The state's meaning is the problem's own (a Cartesian error, joint angles
    and a target, ...); training sees only these members.

    Attributes
    ----------
    n, m
        State and command dimensions.
    horizon, dt
        Number of stages ``T`` and their length [s].
    u_max
        Bound on the commands, ``|u_j| <= u_max_j``: a float (every component) or an ``(m,)`` array.
    input_angles
        Leading state entries that are angles: the networks also see their cos and sin
        (:func:`rhnc.policy.network.input_map`); 0 for none.
    layout
        The state's layout (:class:`rhnc.problems.layout.StateLayout`: names, units, slices, and the state the
        closed loop observes); the loop, the NMPC, the exports and the benchmarks read the state through it.
    """

    @property
    def n(self) -> int: ...

    @property
    def layout(self) -> Any: ...

    @property
    def m(self) -> int: ...

    @property
    def horizon(self) -> int: ...

    @property
    def dt(self) -> float: ...

    @property
    def u_max(self) -> Any: ...

    @property
    def input_angles(self) -> int: ...

    def step(self, x: Any, u: Any) -> Any:
        """``x_{t+1}`` from ``x_t`` ``(..., n)`` and ``u_t`` ``(..., m)`` (NumPy or JAX, batched over leading axes)."""
        ...

    def rollout_cost(self, xs: Any, us: Any) -> Any:
        """Cost of rollouts: states ``(..., T+1, n)`` then commands ``(..., T, m)`` -> ``(...)`` (NumPy or JAX)."""
        ...

    def sample_x0(self, key: Any, batch: int) -> Any:
        """``(batch, n)`` initial states of the training distribution (JAX, traceable)."""
        ...

    def reference_rollout(self, x0: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """Rollouts ``(xs, us)`` of a reference law from ``x0`` ``(N, n)`` to judge training by, or ``None``."""
        return None

    def scaling_states(self, x0: np.ndarray) -> np.ndarray:
        """States ``(N, T+1, n)`` the networks' input scaling is taken from; default ``x0`` at every stage."""
        return np.repeat(np.asarray(x0, dtype=float)[:, None, :], self.horizon + 1, axis=1)

    def rollout_residuals(self, xs: Any, us: Any) -> Any:
        """Residuals ``(..., k)`` whose sum of squares is :meth:`rollout_cost`, or ``None`` (no Gauss-Newton)."""
        return None


class FeedbackLaw(Protocol):
    """A feedback law, ``u = control(x, stage)``: the receding-horizon law is stage 0.

    Every command is finite and within ``|u_j| <= u_max_j``.
    """

    @property
    def n(self) -> int: ...

    @property
    def m(self) -> int: ...

    def control(self, x: Any, stage: int = 0) -> np.ndarray:
        """Command ``(m,)`` for the state ``x`` ``(n,)``."""
        ...


class Plant(Protocol):
    """Simulated joints under joint-velocity commands.

    Attributes
    ----------
    q, qd
        Measured joint angles and velocities ``(n_joints,)``.
    violations
        Steps in which a joint limit was hit since :meth:`reset`.
    """

    @property
    def q(self) -> np.ndarray: ...

    @property
    def qd(self) -> np.ndarray: ...

    @property
    def violations(self) -> int: ...

    def reset(self, q0: np.ndarray) -> None:
        """Start at rest at ``q0``."""
        ...

    def step(self, command: np.ndarray, duration: float | None = None) -> None:
        """Apply a joint velocity command ``(n_joints,)`` for one control period (or ``duration`` seconds)."""
        ...


@runtime_checkable
class Estimator(Protocol):
    """Target position and velocity from measured positions."""

    def update(self, z: np.ndarray | None) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
        """Fold in one measurement ``(nc,)`` (``None`` or non-finite: lost); the estimate or ``(None, None)``."""
        ...


@runtime_checkable
class AccelerationEstimator(Estimator, Protocol):
    """An :class:`Estimator` that also estimates the target's acceleration (the ``constant_acceleration``
    predictor's tasks need it, :class:`rhnc.online.estimate.ConstantAccelerationKalman`)."""

    @property
    def acceleration(self) -> np.ndarray | None:
        """The estimated acceleration ``(nc,)`` after the last update (``None`` before the first measurement)."""
        ...
