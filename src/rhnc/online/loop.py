"""Closed-loop simulation of the receding-horizon controller on an arm.

At every control step ``k`` (period ``dt``):

1. the target is measured (position only, optionally noisy) and the estimator
   gives its position and velocity; the position is replaced by the nearest
   reachable point;
2. the state ``x`` is formed by the problem's layout
   (:meth:`rhnc.problems.layout.StateLayout.observe`) from the measured joints,
   the target estimate and the loop's memory of its commands. Cartesian: the
   end-effector state ``p = f(q)``, ``v = J(q) qdot`` (plus the part of the last
   command's velocity ramp that a velocity servo, holding one velocity per
   step, has not yet shown), and the error state as the predictor says (``hold``: target
   velocity taken as zero; ``constant_acceleration``: the estimated target
   acceleration appended, its norm clipped to the ``sampling.target_accel_max``
   trained on, so that a jump, which the filter first reads as a huge
   acceleration, stays within what the networks know); joint space:
   ``x = (q, qd, e, w)``;
3. only the first network is applied, ``u = mu_0(x)`` (the NumPy runtime);
4. the actuation (:mod:`rhnc.online.actuation`) makes it a joint velocity
   command within joint-limit-safe bounds: ``u`` integrated into a Cartesian
   velocity command (with the midpoint of the step for the exact
   discretisation) and mapped to joint velocities by damped least squares,
   re-synchronised to what the joints can do (no wind-up); or, for a
   joint-space controller (:mod:`rhnc.problems.joint`), ``u`` itself, behind
   the joint-limit guard;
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

from rhnc.arms.resolved_rate import JointConstraints, constraint_velocity_bounds
from rhnc.config import TaskConfig
from rhnc.errors import InputError
from rhnc.online.actuation import actuation_for
from rhnc.online.estimate import KalmanFilter, fold_detections, make_estimator, vision_noise_scale
from rhnc.online.metrics import ClosedLoop, VisionRecorder
from rhnc.plants.kinematic import make_plant
from rhnc.problems.factory import layout_for
from rhnc.problems.layout import TargetEstimate

__all__ = [
    "LIMIT_MARGIN",
    "LoopStep",
    "Loop",
    "make_loop",
    "simulate",
    "ClosedLoop",
]  # ClosedLoop: what simulate returns

LIMIT_MARGIN = np.radians(1.0)  # the command keeps this far from the joint limits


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
    arrivals
        With a camera: the detections folded in at this step (:class:`rhnc.vision.source.Arrival`: position,
        std, capture and arrival times), none when nothing arrived.
    estimate_std
        With a camera: the std [m] of the target position estimate predicted to this instant, along its
        least certain direction (:meth:`~rhnc.online.estimate.KalmanFilter.position_std`; NaN for the
        alpha-beta filter, which keeps none, or before the first detection).
    """

    goal: np.ndarray
    ee: np.ndarray
    u: np.ndarray
    control_time_s: float
    period_s: float
    arrivals: tuple = ()
    estimate_std: float = float("nan")


class Loop:
    """The receding-horizon loop's state, advanced one control step per :meth:`step`.

    The state is formed by the problem's layout (:func:`rhnc.problems.factory.layout_for`), the command
    sent by the actuation of the task's command space (:func:`rhnc.online.actuation.actuation_for`).

    Parameters
    ----------
    controller
        A :class:`rhnc.policy.runtime.Controller` (anything with ``control(x)``).
    arm
        The arm model (see :mod:`rhnc.arms`).
    cfg
        Task config: ``task.space`` (Cartesian or joint commands), ``dynamics`` (period, predictor,
        discretisation, delay the controller was trained for), ``plant`` (the servo model the controller
        assumes, limits), ``estimator`` and ``faults``.
    plant
        The simulated plant; default the one ``cfg`` describes (:func:`rhnc.plants.kinematic.make_plant`).
    q0
        Start configuration (default ``arm.q_home``).
    seed
        Seed of the measurement dropouts and the period jitter.
    camera
        A measurement source in place of the measured positions handed to :meth:`step`: an object with
        ``observe(t, q, target)`` returning the measurements that have arrived by the control instant ``t``
        (each with ``position``, ``std``, ``t_capture``), given the joint angles and the true target there
        (:class:`rhnc.vision.source.CameraSource`: rendered, detected, late). Each is folded in with the
        estimator's ``update_at`` at its capture time (``vision.compensation = "predict"``) or its arrival
        (``"none"``), and the estimate predicted to the control instant, extrapolated for at most
        ``vision.hold_after`` after the last detection (then held); a lost one (``faults.dropout``) is
        dropped. Default: none.
    """

    def __init__(self, controller, arm, cfg: TaskConfig, *, plant=None, q0=None, seed: int = 0, camera=None):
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
        # a camera's noisy detections call for a smoother estimate than perfect measurements
        self.estimator = make_estimator(cfg.estimator, self.dt, 1.0 if camera is None else vision_noise_scale(cfg))
        self.layout = layout_for(cfg, arm)
        self.actuation = actuation_for(arm, cfg, self.cons)
        self.rng = np.random.default_rng(seed)
        # joint commands sent: the last delay_steps are in flight, the guard_steps before may be (unmodelled delay)
        self.sent = deque(
            (np.zeros(arm.n_joints) for _ in range(pc.delay_steps + pc.guard_steps)),
            maxlen=pc.delay_steps + pc.guard_steps,
        )
        self.time = 0.0
        self.camera = camera
        if camera is not None:  # a camera's detections come late and may stop for long: bound the extrapolation
            self.estimator.hold_after = cfg.vision.hold_after

    @property
    def guard_activations(self) -> int | None:
        """How often the joint-limit guard changed a joint command (``None``: Cartesian commands, no guard)."""
        return self.actuation.activations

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
        q, qd = self.plant.q, self.plant.qd
        arrivals: tuple = ()
        if self.camera is None:
            if f.dropout and self.rng.uniform() < f.dropout:
                measurement = None
            p_g, v_g = self.estimator.update(measurement)
        else:
            p_g, v_g, arrivals = self._see(q, measurement)
        p = self.arm.position(q)
        if p_g is None:  # no target seen yet: hold still
            p_g, v_g = p, np.zeros_like(p)
        goal = self.arm.project_reachable(p_g)
        # only an acceleration estimator has an acceleration (the constant_acceleration predictor needs one)
        target = TargetEstimate(goal, v_g, getattr(self.estimator, "acceleration", None))
        x = self.layout.observe(self.arm, q, qd, target, self.actuation.memory())
        tic = time.perf_counter()
        u = self.controller.control(x)
        elapsed = time.perf_counter() - tic
        period = 0.0
        if advance:
            qd_cmd, u = self.actuation.command(q, qd, u, *self._safe_bounds(q, qd))
            period = self._advance(qd_cmd)
        std = self._estimate_std() if self.camera is not None else float("nan")
        return LoopStep(
            goal=goal, ee=p, u=u, control_time_s=elapsed, period_s=period, arrivals=arrivals, estimate_std=std
        )

    def _see(self, q: np.ndarray, truth) -> tuple:
        """``(position, velocity, arrivals)``: the camera's measurements arrived by now folded into the
        estimator, and its estimate predicted to now (``(None, None, ...)`` before the first)."""
        if truth is None:
            raise InputError("a loop with a camera needs the true target position at every step (what it renders)")
        f, now = self.cfg.faults, self.time
        arrivals = tuple(
            a for a in self.camera.observe(now, q, truth) if not (f.dropout and self.rng.uniform() < f.dropout)
        )
        v = self.cfg.vision
        p_g, v_g = fold_detections(
            self.estimator, arrivals, now, compensate=v.compensation == "predict", full=v.covariance == "full"
        )
        return p_g, v_g, arrivals

    def _estimate_std(self) -> float:
        """The std [m] of the position estimate predicted to now (NaN: no covariance, or no estimate yet)."""
        est = self.estimator
        if not isinstance(est, KalmanFilter) or est.t is None:
            return float("nan")
        return est.position_std(self.time)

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
    """The :class:`Loop` of the task (its actuation follows ``task.space``); ``kwargs`` as for :class:`Loop`."""
    return Loop(controller, arm, cfg, **kwargs)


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
    camera=None,
) -> ClosedLoop:
    """Run the receding-horizon loop against a target trajectory and record every control instant.

    Parameters
    ----------
    controller, arm, cfg, plant, q0, camera
        As for :class:`Loop`; with a camera the run records what it saw (``ClosedLoop.vision``).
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
    loop = make_loop(controller, arm, cfg, plant=plant, q0=q0, seed=seed + 1, camera=camera)
    target = np.asarray(target, float)
    grid = dt * np.arange(rows)
    t, truth, meas = np.empty(rows), np.empty((rows, nc)), np.empty((rows, nc))
    est, ee, times = np.empty((rows, nc)), np.empty((rows, nc)), np.empty(rows)
    qs, qds = np.empty((rows, arm.n_joints)), np.empty((rows, arm.n_joints))
    u_rows: list[np.ndarray] = []  # (rows, m): m = nc for Cartesian tasks, n_joints for joint-space ones
    seen = VisionRecorder(rows, nc, t0) if camera is not None else None
    for k in range(rows):
        t[k] = loop.time
        truth[k] = target[k] if not cfg.faults.jitter else [np.interp(loop.time, grid, target[:, j]) for j in range(nc)]
        meas[k] = truth[k] + noise * rng.normal(size=nc)
        qs[k], qds[k] = loop.plant.q, loop.plant.qd
        # a camera renders the true target (its own errors are the measurement noise)
        s = loop.step(meas[k] if camera is None else truth[k], advance=k < rows - 1)
        est[k], ee[k], times[k] = s.goal, s.ee, s.control_time_s
        u_rows.append(s.u)
        if seen is not None:
            seen.record(k, s, camera)
    us = np.array(u_rows, dtype=float)
    joint = loop.actuation.joint_commands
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
        guard_activations=loop.guard_activations,
        u_cartesian=np.einsum("kij,kj->ki", arm.jacob0(qs), us) if joint else None,
        vision=None if seen is None else seen.trace(camera, cfg.vision),
    )
