"""How the loop turns the controller's command into joint velocity commands: one strategy per command space.

- :class:`ResolvedRate` (Cartesian commands, :mod:`rhnc.problems.cartesian`): ``u`` is integrated into a
  Cartesian velocity command (with the midpoint of the step for the exact discretisation), mapped to joint
  velocities by damped least squares within the joint-limit-safe bounds, and re-synchronised to what the
  joints can do (no wind-up); with delay-aware training it keeps the commands in flight the state carries.
- :class:`GuardedDirect` (joint commands, :mod:`rhnc.problems.joint`): ``u`` is sent as it is, unless it
  would break the joint limits or the coupled constraints (or exceed ``plant.joint_speed_max``): then the
  nearest command that does not is sent, found by :func:`rhnc.arms.resolved_rate.resolved_rate` on the
  identity task, and the step is counted in ``activations``.

Both take the bounds ``lo <= G qd <= hi`` of the loop's joint-limit guard and remember what the state
needs of their past commands (:meth:`memory`).
"""

from __future__ import annotations

from collections import deque

import numpy as np

from rhnc.arms.resolved_rate import JointConstraints, resolved_rate, secondary_velocity
from rhnc.config import TaskConfig
from rhnc.problems.layout import LoopMemory

__all__ = ["ResolvedRate", "GuardedDirect", "actuation_for"]


class ResolvedRate:
    """Cartesian commands through resolved rate (see the module docstring)."""

    joint_commands = False
    activations: int | None = None  # no guard of its own: the bounds are part of the mapping

    def __init__(self, arm, cfg: TaskConfig, cons: JointConstraints):
        self.arm, self.cons, self.pc, self.dt = arm, cons, cfg.plant, cfg.dynamics.dt
        self.gamma = 0.5 if cfg.dynamics.discretisation == "exact" else 0.0  # share of u dt sent within the step
        nc = arm.nc
        self.xdot, self.u_applied = np.zeros(nc), np.zeros(nc)
        self.in_flight = deque(np.zeros(nc) for _ in range(cfg.dynamics.delay_steps))  # the model's commands in flight

    def memory(self) -> LoopMemory:
        """The rest of the applied command's ramp within the step, and the commands in flight."""
        return LoopMemory(ramp=(1.0 - self.gamma) * self.dt * self.u_applied, in_flight=tuple(self.in_flight))

    def command(self, q: np.ndarray, qd: np.ndarray, u: np.ndarray, lo: np.ndarray, hi: np.ndarray):
        """The joint velocity command for ``u`` within ``lo <= G qd <= hi``, and ``u`` (the command reported)."""
        pc, dt, arm = self.pc, self.dt, self.arm
        J = arm.jacob0(q)
        qd_null = (
            secondary_velocity(q, self.cons, arm.q_home, posture_gain=pc.posture_gain, limit_gain=pc.limit_gain)
            if arm.n_joints > arm.nc
            else None
        )
        qd_cmd = resolved_rate(
            J,
            self.xdot + self.gamma * dt * u,
            lo,
            hi,
            G=self.cons.G,
            damping=pc.damping,
            speed_max=pc.joint_speed_max,
            qd_null=qd_null,
        )
        self.xdot = J @ qd_cmd + (1.0 - self.gamma) * dt * u
        if self.in_flight:  # delay-aware: u joins the queue, the oldest acts now
            self.in_flight.append(u)
            self.u_applied = self.in_flight.popleft()
        else:
            self.u_applied = u
        return qd_cmd, u


class GuardedDirect:
    """Joint commands sent directly, behind the joint-limit guard (see the module docstring)."""

    joint_commands = True

    def __init__(self, arm, cfg: TaskConfig, cons: JointConstraints):
        self.cons, self.pc = cons, cfg.plant
        self.activations = 0
        self._eye = np.eye(arm.n_joints)

    def memory(self) -> LoopMemory:
        """Nothing: the joint-space state holds no past command."""
        return LoopMemory()

    def command(self, q: np.ndarray, qd: np.ndarray, u: np.ndarray, lo: np.ndarray, hi: np.ndarray):
        """The command to send, ``u`` or the nearest one within the bounds, twice (it is also the one reported)."""
        G, speed = self.cons.G, self.pc.joint_speed_max
        g = G @ u
        if np.any(g < lo - 1e-12) or np.any(g > hi + 1e-12) or np.max(np.abs(u)) > speed:
            self.activations += 1
            u = resolved_rate(self._eye, u, lo, hi, G=G, damping=self.pc.damping, speed_max=speed)
        return u, u


def actuation_for(arm, cfg: TaskConfig, cons: JointConstraints) -> ResolvedRate | GuardedDirect:
    """The strategy of the task's command space: :class:`GuardedDirect` for ``task.space = "joint"``."""
    return (GuardedDirect if cfg.task.space == "joint" else ResolvedRate)(arm, cfg, cons)
