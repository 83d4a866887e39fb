"""Closed-loop simulation of the receding-horizon controller on an arm.

At every control step ``k`` (period ``dt``):

1. the target is measured (position only, optionally noisy) and the estimator
   gives its position and velocity; the position is replaced by the nearest
   reachable point;
2. the end-effector state comes from the measured joints, ``p = f(q)``,
   ``v = J(q) qdot`` (plus the part of the last command's velocity ramp that a
   velocity servo, holding one velocity per step, has not yet shown), and the
   error state ``x`` is formed as the predictor says (``hold``: target
   velocity taken as zero; ``constant_acceleration``: the estimated target
   acceleration appended, its norm clipped to the ``sampling.target_accel_max``
   trained on, so that a jump, which the filter first reads as a huge
   acceleration, stays within what the networks know);
3. only the first network is applied, ``u = mu_0(x)`` (the NumPy runtime);
4. ``u`` is integrated into a Cartesian velocity command (with the midpoint
   of the step for the exact discretisation), mapped to joint velocities by
   damped least squares within joint-limit-safe bounds, and re-synchronised
   to what the joints can do (no wind-up);
5. the plant (velocity servos: first-order lag and a delay of whole steps, or
   a physics engine) moves the joints.

Rollout arrays have ``K+1`` rows, one per control instant; the command on a
row is the one computed at that instant (the last is computed, not applied).

:class:`Loop` holds the loop's state and advances it one control step per
call to :meth:`Loop.step`, in constant memory (long soaks); :func:`simulate` runs it over a target
trajectory and records every row. Faults (``[faults]``: lost measurements,
unmodelled delay, servo lag and gain errors, period jitter) are injected in
the plant and the measurements, never told to the controller. With
delay-aware training (``dynamics.delay_steps = d``) the controller's state
carries its last ``d`` commands, as the training model did.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from rhnc.arms.resolved_rate import JointConstraints, constraint_velocity_bounds, resolved_rate, secondary_velocity
from rhnc.config import TaskConfig
from rhnc.errors import InputError
from rhnc.online.estimate import make_estimator

__all__ = [
    "KinematicPlant",
    "ClosedLoop",
    "LoopStep",
    "Loop",
    "JointLoop",
    "make_loop",
    "make_plant",
    "simulate",
    "tracking_metrics",
]

LIMIT_MARGIN = np.radians(1.0)  # the command keeps this far from the joint limits


class KinematicPlant:
    """Joints driven by velocity servos: a first-order lag ``tau`` after a delay of ``delay`` steps.

    The lag is integrated exactly over the step. The joint stops are hard: a
    joint that would pass its limit is stopped there, and the step is counted
    in ``violations`` (the controller's bounds keep that at zero when its
    servo model is right).
    """

    def __init__(self, arm, dt: float, tau: float, delay: int, gain: float = 1.0):
        self.arm, self.dt, self.tau, self.delay, self.gain = arm, dt, tau, delay, gain
        self.reset(arm.q_home)

    def reset(self, q0: np.ndarray) -> None:
        self.q, self.qd = np.array(q0, float), np.zeros(len(q0))
        self.queue: deque = deque(np.zeros(len(q0)) for _ in range(self.delay))
        self.violations = 0

    def step(self, command: np.ndarray, duration: float | None = None) -> None:
        """Apply one joint velocity command (after the delay) for one period (or ``duration`` seconds)."""
        dt = self.dt if duration is None else duration
        self.queue.append(self.gain * np.asarray(command, float))
        c = self.queue.popleft()
        a = 1.0 - np.exp(-dt / self.tau) if self.tau > 0 else 1.0
        q = self.q + dt * c + (self.qd - c) * self.tau * a
        self.qd = self.qd + a * (c - self.qd)
        out = (q < self.arm.q_min - 1e-9) | (q > self.arm.q_max + 1e-9)
        if out.any():
            self.violations += 1
            q = np.clip(q, self.arm.q_min, self.arm.q_max)
            self.qd[out] = 0.0
        self.q = q

    def in_flight(self) -> np.ndarray:
        """Sum of the commands issued but not yet applied."""
        return np.sum(list(self.queue), axis=0) if self.queue else np.zeros(len(self.q))


def make_plant(arm, cfg: TaskConfig):
    """The plant ``cfg.plant.model`` names, with the faults of ``cfg.faults``: a :class:`KinematicPlant`
    or a MuJoCo one (imported only then)."""
    dt, pc, f = cfg.dynamics.dt, cfg.plant, cfg.faults
    tau, delay = pc.servo_tau * f.servo_tau_scale, pc.delay_steps + f.extra_delay_steps
    if pc.model == "mujoco":
        if f.gain_error or f.jitter:
            raise InputError("faults.gain_error and faults.jitter are simulated on the kinematic plant only")
        try:
            from rhnc.plants.physics import MujocoPlant
        except ImportError as exc:
            raise InputError("the MuJoCo plant needs mujoco: pip install 'rhnc[physics]'") from exc
        return MujocoPlant(arm, dt, tau, delay)
    return KinematicPlant(arm, dt, tau, delay, gain=1.0 + f.gain_error)


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """A closed-loop run: arrays with ``K+1`` rows and its metrics.

    ``u`` holds the controller's commands ``(K+1, m)``: Cartesian accelerations, or joint velocities for a
    joint-space task, which also records ``u_cartesian = J(q) u`` (the end-effector velocity each joint
    command asks for, ``(K+1, nc)``) and how often the joint-limit guard changed a command
    (``guard_activations``).
    """

    t: np.ndarray
    target: np.ndarray
    target_measured: np.ndarray
    target_estimate: np.ndarray
    ee: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    u: np.ndarray
    step_time_s: np.ndarray
    joint_limit_violations: int
    dt: float
    guard_activations: int | None = None
    u_cartesian: np.ndarray | None = None

    @property
    def metrics(self) -> dict:
        return tracking_metrics(self)


def tracking_metrics(run: ClosedLoop) -> dict:
    """Tracking error, effort, joint-limit violations and controller time of a run."""
    err = np.linalg.norm(run.target - run.ee, axis=1)
    settled = run.t - run.t[0] >= 1.0
    us = 1e6 * run.step_time_s
    return {
        "rms_error_m": float(np.sqrt(np.mean(err**2))),
        "rms_error_after_1s_m": float(np.sqrt(np.mean(err[settled] ** 2))) if settled.any() else float("nan"),
        "max_error_m": float(err.max()),
        "final_error_m": float(err[-1]),
        "effort": float(run.dt * np.sum(run.u[:-1] ** 2)),
        "joint_limit_violations": int(run.joint_limit_violations),
        **({} if run.guard_activations is None else {"guard_activations": int(run.guard_activations)}),
        "step_time_us_median": float(np.median(us)),
        "step_time_us_p99": float(np.percentile(us, 99)),
        "step_time_us_max": float(us.max()),
        "steps": int(len(run.t) - 1),
        "duration_s": float(run.t[-1] - run.t[0]),
    }


@dataclass(frozen=True)
class LoopStep:
    """One control step of a :class:`Loop`.

    Attributes
    ----------
    goal
        The reachable target estimate the state was formed with ``(nc,)``.
    ee
        The end-effector position at the step's start ``(nc,)``.
    u
        The command ``(m,)``: the controller's (Cartesian loop), or the joint command sent after the
        joint-limit guard (joint loop; the controller's own when the guard left it alone).
    control_time_s
        The controller's evaluation time [s].
    period_s
        The period the plant was advanced by [s] (0 when the step did not advance it).
    """

    goal: np.ndarray
    ee: np.ndarray
    u: np.ndarray
    control_time_s: float
    period_s: float


class Loop:
    """The receding-horizon loop's state, advanced one control step per :meth:`step`.

    Parameters
    ----------
    controller
        A :class:`rhnc.policy.runtime.Controller` (anything with ``control(x)``).
    arm
        The arm model (see :mod:`rhnc.arms`).
    cfg
        Task config: ``dynamics`` (period, predictor, discretisation, delay
        the controller was trained for), ``plant`` (the servo model the
        controller assumes, limits), ``estimator`` and ``faults``.
    plant
        The simulated plant; default the one ``cfg`` describes (:func:`make_plant`).
    q0
        Start configuration (default ``arm.q_home``).
    seed
        Seed of the measurement dropouts and the period jitter.
    """

    def __init__(self, controller, arm, cfg: TaskConfig, *, plant=None, q0=None, seed: int = 0):
        if cfg.task.order != 2:
            raise InputError(
                f"task {cfg.task.name!r} is a minimum-jerk (order {cfg.task.order}) controller: "
                "it reaches by its T stage networks in turn (rhnc minjerk), it does not track"
            )
        self.controller, self.arm, self.cfg = controller, arm, cfg
        self.dt, pc = cfg.dynamics.dt, cfg.plant
        self.plant = make_plant(arm, cfg) if plant is None else plant
        self.cons = JointConstraints.of_arm(arm)  # joint limits and coupled (cable) constraints
        self.plant.reset(arm.q_home if q0 is None else _start(arm, self.cons, q0))
        self.estimator = make_estimator(cfg.estimator, self.dt)
        self.gamma = 0.5 if cfg.dynamics.discretisation == "exact" else 0.0  # share of u dt sent within the step
        self.use_velocity = cfg.dynamics.predictor != "hold"
        self.accel_max = cfg.sampling.target_accel_max if cfg.dynamics.predictor == "constant_acceleration" else None
        self.rng = np.random.default_rng(seed)
        nc, nq = arm.nc, arm.n_joints
        self.xdot, self.u_applied = np.zeros(nc), np.zeros(nc)
        self.in_flight = deque(np.zeros(nc) for _ in range(cfg.dynamics.delay_steps))  # the model's commands in flight
        # joint commands sent: the last delay_steps are in flight, the guard_steps before may be (unmodelled delay)
        self.sent = deque(
            (np.zeros(nq) for _ in range(pc.delay_steps + pc.guard_steps)), maxlen=pc.delay_steps + pc.guard_steps
        )
        self.time = 0.0

    def step(self, measurement, *, advance: bool = True) -> LoopStep:
        """One control step: fold in a target measurement, compute the command, send it and advance the plant.

        Parameters
        ----------
        measurement
            The measured target position ``(nc,)``, or ``None`` (lost).
        advance
            Send the command and advance the plant (``False``: only compute it, as at a run's last instant).
        """
        f = self.cfg.faults
        if f.dropout and self.rng.uniform() < f.dropout:
            measurement = None
        q, qd = self.plant.q, self.plant.qd
        J = self.arm.jacob0(q)
        # The joints held the last command through the step; the model's velocity is that plus the rest of u's ramp.
        p, v = self.arm.position(q), J @ qd + (1.0 - self.gamma) * self.dt * self.u_applied
        p_g, v_g = self.estimator.update(measurement)
        if p_g is None:  # no target seen yet: hold still
            p_g, v_g = p, np.zeros_like(p)
        goal = self.arm.project_reachable(p_g)
        parts = [goal - p, (v_g if self.use_velocity else 0.0) - v]
        if self.accel_max is not None:
            a = self.estimator.acceleration
            a = np.zeros_like(p) if a is None else a
            parts.append(a * min(1.0, self.accel_max / max(float(np.linalg.norm(a)), 1e-300)))
        x = np.concatenate([*parts, *self.in_flight])
        tic = time.perf_counter()
        u = self.controller.control(x)
        elapsed = time.perf_counter() - tic
        period = self._send(q, qd, J, u) if advance else 0.0
        return LoopStep(goal=goal, ee=p, u=u, control_time_s=elapsed, period_s=period)

    def _send(self, q: np.ndarray, qd: np.ndarray, J: np.ndarray, u: np.ndarray) -> float:
        """Map ``u`` to joint velocities within the bounds, send them and advance the plant; the period used [s]."""
        pc, dt = self.cfg.plant, self.dt
        lo, hi = self._safe_bounds(q, qd)
        qd_null = (
            secondary_velocity(q, self.cons, self.arm.q_home, posture_gain=pc.posture_gain, limit_gain=pc.limit_gain)
            if self.arm.n_joints > self.arm.nc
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
        return self._advance(qd_cmd)

    def _safe_bounds(self, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bounds ``(lo, hi)`` on ``G @ command`` that keep the joints inside their constraints (the guard)."""
        pc = self.cfg.plant
        sent = list(self.sent)
        in_flight = np.sum(sent[pc.guard_steps :], axis=0) if pc.delay_steps else np.zeros(len(q))
        lo, hi = constraint_velocity_bounds(
            q,
            qd,
            in_flight,
            self.cons,
            self.dt,
            pc.servo_tau,
            LIMIT_MARGIN,
            guard=np.array(sent[: pc.guard_steps]) if pc.guard_steps else None,
        )
        qd_max = self.arm.qd_max
        if np.isfinite(qd_max).any():  # per-joint velocity limits (a URDF's): bounds on the identity rows of G
            n = len(q)
            hi[:n] = np.minimum(hi[:n], qd_max)
            lo[:n] = np.minimum(np.maximum(lo[:n], -qd_max), hi[:n])
        return lo, hi

    def _advance(self, qd_cmd: np.ndarray) -> float:
        """Send a joint velocity command and advance the plant one period (with jitter); returns the period [s]."""
        f, dt = self.cfg.faults, self.dt
        if self.sent.maxlen:
            self.sent.append(qd_cmd)
        period = dt * (1.0 + f.jitter * self.rng.uniform(-1.0, 1.0)) if f.jitter else dt
        if f.jitter:
            self.plant.step(qd_cmd, period)
        else:
            self.plant.step(qd_cmd)
        self.time += period
        return period


class JointLoop(Loop):
    """The loop of a joint-space controller (:mod:`rhnc.problems.joint`): the network commands the joints directly.

    The state is formed from the measured joints and the target estimate as the training model has it,
    ``x = (q, qd, e, w)`` (``qd`` only with a servo lag), ``e = goal - f(q)`` with the goal the reachable
    point nearest the estimated target position and ``w`` its estimated velocity (zero under the ``hold``
    predictor); no pseudo-inverse is involved. The joint-limit guard of :class:`Loop` stays as the last line
    of defence: a command that would break the joint limits or the coupled constraints (or exceed
    ``plant.joint_speed_max``) is replaced by the nearest one that does not, found by
    :func:`rhnc.arms.resolved_rate.resolved_rate` on the identity task, and the step is counted in
    ``guard_activations``.
    """

    def __init__(self, controller, arm, cfg: TaskConfig, *, plant=None, q0=None, seed: int = 0):
        super().__init__(controller, arm, cfg, plant=plant, q0=q0, seed=seed)
        self.guard_activations = 0
        self._eye = np.eye(arm.n_joints)

    def step(self, measurement, *, advance: bool = True) -> LoopStep:
        """One control step of the joint-space loop (see :meth:`Loop.step`)."""
        f = self.cfg.faults
        if f.dropout and self.rng.uniform() < f.dropout:
            measurement = None
        q, qd = self.plant.q, self.plant.qd
        p = self.arm.position(q)
        p_g, v_g = self.estimator.update(measurement)
        if p_g is None:  # no target seen yet: hold still
            p_g, v_g = p, np.zeros_like(p)
        goal = self.arm.project_reachable(p_g)
        w = v_g if self.use_velocity else np.zeros_like(p)
        x = np.concatenate([q, qd, goal - p, w] if self.cfg.plant.servo_tau > 0 else [q, goal - p, w])
        tic = time.perf_counter()
        u = self.controller.control(x)
        elapsed = time.perf_counter() - tic
        period, u = self._guarded(q, qd, u) if advance else (0.0, u)
        return LoopStep(goal=goal, ee=p, u=u, control_time_s=elapsed, period_s=period)

    def _guarded(self, q: np.ndarray, qd: np.ndarray, u: np.ndarray) -> tuple[float, np.ndarray]:
        """Send ``u`` through the guard and advance the plant: the period used [s] and the command sent."""
        G = self.cons.G
        lo, hi = self._safe_bounds(q, qd)
        g, speed = G @ u, self.cfg.plant.joint_speed_max
        if np.any(g < lo - 1e-12) or np.any(g > hi + 1e-12) or np.max(np.abs(u)) > speed:
            self.guard_activations += 1
            u = resolved_rate(self._eye, u, lo, hi, G=G, damping=self.cfg.plant.damping, speed_max=speed)
        return self._advance(u), u


def _start(arm, cons: JointConstraints, q0) -> np.ndarray:
    """``q0`` as a start configuration: ``n_joints`` finite angles inside the limits and coupled constraints."""
    q = np.asarray(q0, dtype=float)
    if q.shape != (arm.n_joints,) or not np.all(np.isfinite(q)):
        raise InputError(f"q0: expected {arm.n_joints} finite joint angles [rad], got {np.array2string(q)}")
    if np.any(cons.violation(q) > 1e-9):
        lims = ", ".join(f"[{a:.1f}, {b:.1f}]" for a, b in zip(np.degrees(arm.q_min), np.degrees(arm.q_max)))
        extra = " and the coupled (cable) constraints" if arm.coupled_constraints is not None else ""
        raise InputError(f"q0: outside the joint limits {lims} deg{extra}")
    return q


def make_loop(controller, arm, cfg: TaskConfig, **kwargs) -> Loop:
    """The loop of the task's space: :class:`Loop` (Cartesian) or :class:`JointLoop` (``task.space = "joint"``)."""
    return (JointLoop if cfg.task.space == "joint" else Loop)(controller, arm, cfg, **kwargs)


def simulate(
    controller,
    arm,
    cfg: TaskConfig,
    target: np.ndarray,
    *,
    plant=None,
    t0: float = 0.0,
    measurement_noise: float | None = None,
    seed: int | None = None,
    q0: np.ndarray | None = None,
) -> ClosedLoop:
    """Run the receding-horizon loop against a target trajectory and record every control instant.

    Parameters
    ----------
    controller, arm, cfg, plant, q0
        As for :class:`Loop`.
    target
        True target positions ``(K+1, nc)`` at the nominal control instants
        ``t0 + k dt``; with period jitter the target is interpolated at the actual instants.
    measurement_noise, seed
        Std of the position measurement noise [m] and the seed of noise and
        faults (default from ``cfg.track``).

    Returns
    -------
    ClosedLoop
    """
    dt = cfg.dynamics.dt
    nc, rows = arm.nc, len(target)
    noise = cfg.track.measurement_noise if measurement_noise is None else measurement_noise
    seed = cfg.track.seed if seed is None else seed
    rng = np.random.default_rng(seed)
    loop = make_loop(controller, arm, cfg, plant=plant, q0=q0, seed=seed + 1)
    target = np.asarray(target, float)
    grid = dt * np.arange(rows)
    t, truth, meas = np.empty(rows), np.empty((rows, nc)), np.empty((rows, nc))
    est, ee, times = np.empty((rows, nc)), np.empty((rows, nc)), np.empty(rows)
    qs, qds = np.empty((rows, arm.n_joints)), np.empty((rows, arm.n_joints))
    u_rows: list[np.ndarray] = []  # (rows, m): m = nc for Cartesian tasks, n_joints for joint-space ones
    for k in range(rows):
        t[k] = loop.time
        truth[k] = target[k] if not cfg.faults.jitter else [np.interp(loop.time, grid, target[:, j]) for j in range(nc)]
        meas[k] = truth[k] + noise * rng.normal(size=nc)
        qs[k], qds[k] = loop.plant.q, loop.plant.qd
        s = loop.step(meas[k], advance=k < rows - 1)
        est[k], ee[k], times[k] = s.goal, s.ee, s.control_time_s
        u_rows.append(s.u)
    us = np.array(u_rows, dtype=float)
    joint = isinstance(loop, JointLoop)
    return ClosedLoop(
        t=t0 + t,
        target=truth,
        target_measured=meas,
        target_estimate=est,
        ee=ee,
        q=qs,
        qd=qds,
        u=us,
        step_time_s=times,
        joint_limit_violations=loop.plant.violations,
        dt=dt,
        guard_activations=loop.guard_activations if isinstance(loop, JointLoop) else None,
        u_cartesian=np.einsum("kij,kj->ki", arm.jacob0(qs), us) if joint else None,
    )
