"""The joint-space finite-horizon problem: the networks command the joint velocities, no pseudo-inverse on line.

Notation: ``nq`` joints, task-space dimension ``nc``. The command ``u`` ``(m,) = (nq,)`` is a joint velocity
command, ``|u_j| <= U_j`` per joint. The state is::

    x = (q, qd, e, w)      n = 2 nq + 2 nc        (servo lag tau > 0)
    x = (q, e, w)          n = nq + 2 nc          (tau = 0: ideal servos, no velocity state)

with ``q`` the joint angles [rad], ``qd`` the servo velocities [rad/s], ``e = p - f(q)`` the Cartesian error
of the end effector ``f(q)`` to the target ``p`` [m] and ``w`` the target's velocity [m/s], both as the
target estimator gives them.

Plant model: velocity servos with a first-order lag ``tau``, integrated exactly over the step
(:func:`rhnc.problems.servo.servo_lag`, as :class:`rhnc.plants.kinematic.KinematicPlant` has them), and the
target predicted at constant velocity (certainty equivalence)::

    a   = 1 - exp(-dt / tau)
    q'  = q + dt u + (qd - u) tau a          (tau = 0: q' = q + dt u)
    qd' = qd + a (u - qd)
    e'  = e + dt w - (f(q') - f(q))
    w'  = w

Cost of a rollout, every term a square (so Gauss-Newton applies, :meth:`JointProblem.rollout_residuals`)::

    J = sum_{t<T} l(x_{t+1}, u_t) + l_T(x_T)
    l(x', u) = q_e ||e'||^2 + r sum_j (u_j / U_j)^2 + q_post ||q' - q_home||^2 + q_lim B(q')
    l_T(x)   = terminal_e ||e||^2
    B(q)     = sum_i (relu(a_i q - b_i + d_i) / d_i)^2

where the rows ``a_i q <= b_i`` are the joint limits (``q_j <= q_max_j``, ``-q_j <= -q_min_j``) and the
arm's coupled constraints ``lo <= C q <= hi`` (iCub's shoulder cables), each finite bound one row, and
``d_i = delta ||a_i||`` the margin at which the barrier starts (``delta`` = ``joint.limit_margin`` rad).
The posture term is used by redundant arms only (``nq > nc``).

Every function here is pure and works on NumPy or JAX arrays (JAX: traceable; the kinematics are batched
over leading axes, constants are reshaped explicitly, so JAX's strict rank promotion holds); ``step`` and
the costs also run on CasADi symbols (:mod:`rhnc._xp`), for the NMPC transcription.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from rhnc._xp import array_namespace, is_casadi
from rhnc.config import SamplingSection, TaskConfig
from rhnc.errors import ConfigError
from rhnc.factory import arm_for
from rhnc.interfaces import Arm
from rhnc.problems.layout import JointLayout
from rhnc.problems.servo import servo_lag
from rhnc.sampling import uniform_in_ball

__all__ = ["REFERENCE_GAIN", "JointProblem", "barrier_rows", "build_joint_problem", "joint_layout"]

REFERENCE_GAIN = 10.0  # [1/s]: the reference law closes the Cartesian error with this rate (5 steps at 50 Hz)


def _lead(c, like):
    """Constant ``c`` ``(k,)`` reshaped to broadcast against ``like`` ``(..., k')`` without rank promotion."""
    return np.reshape(np.asarray(c), (1,) * (like.ndim - 1) + np.shape(c))


def barrier_rows(arm, margin: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rows ``a_i q <= b_i`` of the joint limits and coupled constraints, and their margins ``d_i``.

    Returns ``A (k, nq)``, ``b (k,)``, ``d (k,)``: ``q_j <= q_max_j``, then ``-q_j <= -q_min_j``, then
    ``C q <= hi`` and ``-C q <= -lo`` for the finite bounds of ``arm.coupled_constraints``.
    """
    nq = arm.n_joints
    rows, rhs = [np.eye(nq), -np.eye(nq)], [np.asarray(arm.q_max, float), -np.asarray(arm.q_min, float)]
    coupled = arm.coupled_constraints
    if coupled is not None:
        C, lo, hi = (np.asarray(v, float) for v in coupled)
        up, down = np.isfinite(hi), np.isfinite(lo)
        rows += [C[up], -C[down]]
        rhs += [hi[up], -lo[down]]
    A, b = np.concatenate(rows), np.concatenate(rhs)
    return A, b, margin * np.linalg.norm(A, axis=1)


@dataclass(frozen=True, eq=False)
class JointProblem:
    """Joint-velocity commands, servo lag, forward kinematics inside the cost (see the module docstring).

    Attributes
    ----------
    arm
        The arm (:mod:`rhnc.arms`): ``n_joints``, ``nc``, limits, ``position``, ``jacob0``, ``q_home``.
    dt, horizon, tau
        Control period [s], number of stages ``T``, servo lag [s].
    u_max
        Per-joint bounds ``U`` ``(nq,)`` [rad/s].
    q_e, terminal_e, r, q_post, q_lim
        Cost weights.
    A_lim, b_lim, d_lim
        Barrier rows, bounds and margins (:func:`barrier_rows`).
    features
        ``"trig"``: the networks also see ``cos q`` and ``sin q``; ``"state"``: the state only.
    sampling, speed_fraction
        The initial-state law (:meth:`sample_x0`).
    predictor
        How the loop forms ``w`` (:class:`rhnc.problems.layout.JointLayout`).
    """

    arm: Arm
    dt: float
    horizon: int
    tau: float
    u_max: np.ndarray
    q_e: float
    terminal_e: float
    r: float
    q_post: float
    q_lim: float
    A_lim: np.ndarray
    b_lim: np.ndarray
    d_lim: np.ndarray
    features: str
    sampling: SamplingSection
    speed_fraction: float
    predictor: str = "constant_velocity"

    @property
    def nq(self) -> int:
        return self.arm.n_joints

    @property
    def nc(self) -> int:
        return self.arm.nc

    @cached_property
    def layout(self) -> JointLayout:
        """The state's components (:class:`rhnc.problems.layout.JointLayout`)."""
        return JointLayout.build(self.arm.joint_names, self.nc, self.tau > 0, self.predictor)

    @property
    def n(self) -> int:
        return self.layout.n

    @property
    def m(self) -> int:
        return self.nq

    @property
    def input_angles(self) -> int:
        """Leading state entries whose cos and sin the networks also see (0 without trig features)."""
        return self.nq if self.features == "trig" else 0

    @property
    def redundant(self) -> bool:
        return self.nq > self.nc

    def split(self, x):
        """``(q, qd, e, w)`` of ``x`` ``(..., n)`` (``qd`` is ``None`` when ``tau = 0``)."""
        return self.layout.split(x)

    def state(self, q, qd, e, w):
        """The state ``x`` ``(..., n)`` from its parts (``qd`` ignored when ``tau = 0``)."""
        return self.layout.state(q, qd, e, w)

    def step(self, x, u):
        """One step of the model, ``x (..., n)``, ``u (..., nq)`` -> ``x' (..., n)``."""
        q, qd, e, w = self.split(x)
        q1, qd1 = servo_lag(q, qd, u, self.dt, self.tau)
        e1 = e + self.dt * w - (self.position(q1) - self.position(q))
        return self.state(q1, qd1, e1, w)

    @property
    def shooting_size(self) -> int:
        """Leading state entries, the servo state ``z = (q, qd)``, that a multiple-shooting NMPC keeps as unknowns:
        the rest follows from them and the initial state (:meth:`stage_state`)."""
        return self.layout.slice("e").start

    def stage_state(self, x0, z, t: int):
        """The state at stage ``t`` from the initial state ``x0`` and the servo state ``z`` at ``t``: the model of
        :meth:`step` summed over ``t`` steps, ``e_t = e_0 + t dt w - (f(q_t) - f(q_0))``, ``w_t = w``."""
        q0, _, e0, w = self.split(x0)
        q, qd = z[..., : self.nq], (z[..., self.nq :] if self.tau > 0 else None)
        return self.state(q, qd, e0 + t * self.dt * w - (self.position(q) - self.position(q0)), w)

    def position(self, q):
        """End effector ``f(q)`` ``(..., nc)``: the arm's own kinematics, its serial chain's on CasADi symbols."""
        return self.arm.chain.position(q)[..., : self.nc] if is_casadi(q) else self.arm.position(q)

    def barrier_residuals(self, q):
        """``relu(a_i q - b_i + d_i) / d_i`` per barrier row, ``(..., k)``; ``B(q)`` is their sum of squares."""
        xp = array_namespace(q)
        g = q @ xp.asarray(self.A_lim.T)
        return xp.maximum(g - _lead(self.b_lim - self.d_lim, g), 0.0) / _lead(self.d_lim, g)

    def stage_residuals(self, x1, u):
        """Residuals ``(..., k)`` of the stage cost ``l(x_{t+1}, u_t)`` (its value is their sum of squares)."""
        xp = array_namespace(x1, u)
        q1, _, e1, _ = self.split(x1)
        parts = [math.sqrt(self.q_e) * e1, math.sqrt(self.r) * u / _lead(self.u_max, u)]
        if self.redundant:
            parts.append(math.sqrt(self.q_post) * (q1 - _lead(self.arm.q_home, q1)))
        parts.append(math.sqrt(self.q_lim) * self.barrier_residuals(q1))
        return xp.concatenate(parts, axis=-1)

    def terminal_residuals(self, x):
        """Residuals ``(..., nc)`` of the terminal cost ``l_T(x_T) = terminal_e ||e_T||^2``."""
        return math.sqrt(self.terminal_e) * self.split(x)[2]

    def stage_cost(self, x1, u):
        """``l(x_{t+1}, u_t)``, shape ``(...)``."""
        xp = array_namespace(x1, u)
        return xp.sum(self.stage_residuals(x1, u) ** 2, axis=-1)

    def terminal_cost(self, x):
        """``l_T(x_T)``, shape ``(...)``."""
        xp = array_namespace(x)
        return xp.sum(self.terminal_residuals(x) ** 2, axis=-1)

    def rollout_residuals(self, xs, us):
        """All residuals of a rollout, states ``(..., T+1, n)``, commands ``(..., T, m)`` -> ``(..., R)``: ``J = sum r^2``."""
        xp = array_namespace(xs, us)
        stage = self.stage_residuals(xs[..., 1:, :], us)
        flat = xp.reshape(stage, stage.shape[:-2] + (-1,))
        return xp.concatenate([flat, self.terminal_residuals(xs[..., -1, :])], axis=-1)

    def rollout_cost(self, xs, us):
        """Cost ``J`` of a rollout, states ``(..., T+1, n)``, commands ``(..., T, m)`` -> ``(...)``."""
        xp = array_namespace(xs, us)
        return xp.sum(self.stage_cost(xs[..., 1:, :], us), axis=-1) + self.terminal_cost(xs[..., -1, :])

    def joints(self, key, count: int):
        """``count`` joint configurations uniform over the feasible set (JAX): limits and coupled constraints."""
        return self.arm.sample_joints(key, count)

    def sample_x0(self, key, batch: int):
        """Draw ``(batch, n)`` initial states (JAX, traceable).

        Joints uniform over the feasible set, servo velocities uniform within ``speed_fraction * U``, the
        target at the end effector of an independent feasible configuration (so in the workspace), its
        velocity uniform in a ball of radius ``sampling.target_speed_max``; a share ``near_fraction`` of
        the errors is shrunk by ``near_scale_min ** U(0, 1)`` (the small errors of closed-loop tracking).
        """
        import jax
        import jax.numpy as jnp

        s, nc = self.sampling, self.nc
        k1, k2, k3, k4, k5, k6 = jax.random.split(key, 6)
        q = self.joints(k1, batch)
        U = jnp.asarray(self.u_max).reshape(1, -1)
        qd = self.speed_fraction * U * jax.random.uniform(k2, (batch, self.nq), minval=-1.0)
        e = self.arm.position(self.joints(k3, batch)) - self.arm.position(q)
        shrink = s.near_scale_min ** jax.random.uniform(k4, (batch, 1))
        e = jnp.where(jax.random.uniform(k5, (batch, 1)) < s.near_fraction, shrink * e, e)
        w = uniform_in_ball(k6, batch, nc, s.target_speed_max)
        return self.state(q, qd, e, w)

    def pinv_command(self, x, gain: float, damping: float = 0.01):
        """A simple law: ``J(q)^# (gain e + w)`` (damped least squares), clipped per joint to ``+-U`` and so
        that the next joint angles stay inside the barrier's margin; ``x (..., n)`` -> ``(..., nq)``.

        The reference the trained networks must beat, and the law whose rollouts set the input scaling.
        """
        xp = array_namespace(x)
        q, qd, e, w = self.split(x)
        u = self.dls(q, gain * e + w, damping)
        # q' = z + (dt - tau a) u with z where the servo's lag carries the joints on its own
        z = servo_lag(q, qd, 0.0, self.dt, self.tau)[0]
        gain_u = servo_lag(0.0, 0.0, 1.0, self.dt, self.tau)[0]
        margin = self.d_lim[: self.nq]
        hi = (_lead(self.arm.q_max - margin, z) - z) / gain_u
        lo = xp.minimum((_lead(self.arm.q_min + margin, z) - z) / gain_u, hi)
        U = _lead(self.u_max, u)
        return xp.clip(xp.clip(u, lo, hi), -U, U)

    def dls(self, q, v, damping: float = 0.01):
        """``J^# v = J^T (J J^T + damping^2 I)^{-1} v``: the damped least-squares joint velocity ``(..., nq)`` for
        the task velocity ``v`` ``(..., nc)`` at joints ``q`` ``(..., nq)`` (``J`` the position Jacobian)."""
        xp = array_namespace(q, v)
        J = self.arm.jacob0(q)
        JJt = J @ xp.swapaxes(J, -1, -2) + damping**2 * xp.eye(self.nc).reshape(
            (1,) * (J.ndim - 2) + (self.nc, self.nc)
        )
        return (xp.swapaxes(J, -1, -2) @ xp.linalg.solve(JJt, v[..., None]))[..., 0]

    def task_part(self, q, z, damping: float = 0.01):
        """``J^# J z`` ``(..., nq)``: the part of the joint velocity ``z`` that moves the end effector (``z`` minus
        its projection on the damped null space of ``J``)."""
        return self.dls(q, (self.arm.jacob0(q) @ z[..., None])[..., 0], damping)

    def rollout_law(self, law, x0):
        """Closed loop of a time-invariant ``law(x) -> u`` from ``x0`` ``(..., n)``: states ``(..., T+1, n)``, commands ``(..., T, m)``."""
        xp = array_namespace(x0)
        xs, us = [x0], []
        for _ in range(self.horizon):
            us.append(law(xs[-1]))
            xs.append(self.step(xs[-1], us[-1]))
        return xp.stack(xs, axis=-2), xp.stack(us, axis=-2)

    def reference_rollout(self, x0):
        """Rollouts ``(xs, us)`` from ``x0`` ``(N, n)`` of the reference law :meth:`pinv_command` (gain ``REFERENCE_GAIN``)."""
        return self.rollout_law(lambda x: self.pinv_command(x, REFERENCE_GAIN), np.asarray(x0, dtype=float))

    def scaling_states(self, x0):
        """States ``(N, T+1, n)`` the input scaling is taken from: the reference law's rollouts from ``x0``."""
        return self.reference_rollout(x0)[0]


def joint_layout(cfg: TaskConfig, arm: Arm) -> JointLayout:
    """The state layout of a joint-space task config on ``arm`` (without building its problem)."""
    return JointLayout.build(arm.joint_names, cfg.nc, cfg.plant.servo_tau > 0, cfg.dynamics.predictor)


def build_joint_problem(cfg: TaskConfig, arm: Arm | None = None) -> JointProblem:
    """The :class:`JointProblem` of a joint-space task config (``arm`` defaults to the config's arm)."""
    if cfg.task.space != "joint":
        raise ConfigError(f"task.space: the task {cfg.task.name!r} is {cfg.task.space!r}, not 'joint'")
    arm = arm_for(cfg) if arm is None else arm
    j = cfg.joint
    u_max = np.asarray(j.u_max, float)
    if u_max.ndim == 0:
        u_max = (
            np.minimum(np.asarray(arm.qd_max, float), cfg.plant.joint_speed_max)
            if u_max == 0
            else np.full(arm.n_joints, float(u_max))
        )
    if u_max.shape != (arm.n_joints,):
        raise ConfigError(f"joint.u_max: needs one bound per joint ({arm.n_joints}) or one value, got {len(u_max)}")
    A, b, d = barrier_rows(arm, j.limit_margin)
    return JointProblem(
        arm=arm,
        dt=cfg.dynamics.dt,
        horizon=cfg.dynamics.horizon,
        tau=cfg.plant.servo_tau,
        u_max=u_max,
        q_e=j.q_e,
        terminal_e=j.terminal_e,
        r=j.r,
        q_post=j.q_post,
        q_lim=j.q_lim,
        A_lim=A,
        b_lim=b,
        d_lim=d,
        features=j.features,
        sampling=cfg.sampling,
        speed_fraction=j.speed_fraction,
        predictor=cfg.dynamics.predictor,
    )
