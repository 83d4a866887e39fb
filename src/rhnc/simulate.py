"""Closed-loop simulation of the receding-horizon controller on an arm.

At every control step ``k`` (period ``dt``):

1. the target is measured (position only, optionally noisy) and the estimator
   gives its position and velocity; the position is replaced by the nearest
   reachable point;
2. the end-effector state comes from the measured joints, ``p = f(q)``,
   ``v = J(q) qdot`` (plus the part of the last command's velocity ramp that a
   velocity servo, holding one velocity per step, has not yet shown), and the
   error state ``x`` is formed as the predictor says (``hold``: target
   velocity taken as zero);
3. only the first network is applied, ``u = mu_0(x)`` (the NumPy runtime);
4. ``u`` is integrated into a Cartesian velocity command (with the midpoint
   of the step for the exact discretisation), mapped to joint velocities by
   damped least squares within joint-limit-safe bounds, and re-synchronised
   to what the joints can do (no wind-up);
5. the plant (velocity servos: first-order lag and a delay of whole steps, or
   a physics engine) moves the joints.

Rollout arrays have ``K+1`` rows, one per control instant; the command on a
row is the one computed at that instant (the last is computed, not applied).
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from .config import TaskConfig
from .errors import InputError
from .estimate import make_estimator
from .resolved_rate import JointConstraints, constraint_velocity_bounds, resolved_rate, secondary_velocity

__all__ = ["KinematicPlant", "ClosedLoop", "make_plant", "simulate", "tracking_metrics"]

LIMIT_MARGIN = np.radians(1.0)  # the command keeps this far from the joint limits


class KinematicPlant:
    """Joints driven by velocity servos: a first-order lag ``tau`` after a delay of ``delay`` steps.

    The lag is integrated exactly over the step. The joint stops are hard: a
    joint that would pass its limit is stopped there, and the step is counted
    in ``violations`` (the controller's bounds keep that at zero when its
    servo model is right).
    """

    def __init__(self, arm, dt: float, tau: float, delay: int):
        self.arm, self.dt, self.tau, self.delay = arm, dt, tau, delay
        self.a = 1.0 - np.exp(-dt / tau) if tau > 0 else 1.0
        self.reset(arm.q_home)

    def reset(self, q0: np.ndarray) -> None:
        self.q, self.qd = np.array(q0, float), np.zeros(len(q0))
        self.queue: deque = deque(np.zeros(len(q0)) for _ in range(self.delay))
        self.violations = 0

    def step(self, command: np.ndarray) -> None:
        """Apply one joint velocity command (after the delay) for one period."""
        self.queue.append(np.asarray(command, float))
        c = self.queue.popleft()
        q = self.q + self.dt * c + (self.qd - c) * self.tau * self.a
        self.qd = self.qd + self.a * (c - self.qd)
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
    """The plant ``cfg.plant.model`` names: a :class:`KinematicPlant` or a MuJoCo one (imported only then)."""
    dt, pc = cfg.dynamics.dt, cfg.plant
    if pc.model == "mujoco":
        try:
            from .plant_mujoco import MujocoPlant
            return MujocoPlant(arm, dt, pc.servo_tau, pc.delay_steps)
        except ImportError as exc:
            raise InputError("the MuJoCo plant needs mujoco: pip install 'rhnc[physics]'") from exc
    return KinematicPlant(arm, dt, pc.servo_tau, pc.delay_steps)


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """A closed-loop run: arrays with ``K+1`` rows and its metrics."""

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
        "step_time_us_median": float(np.median(us)),
        "step_time_us_p99": float(np.percentile(us, 99)),
        "step_time_us_max": float(us.max()),
        "steps": int(len(run.t) - 1),
        "duration_s": float(run.t[-1] - run.t[0]),
    }


def simulate(controller, arm, cfg: TaskConfig, target: np.ndarray, *, plant=None, t0: float = 0.0,
             measurement_noise: float | None = None, seed: int | None = None, q0: np.ndarray | None = None) -> ClosedLoop:
    """Run the receding-horizon loop against a target trajectory.

    Parameters
    ----------
    controller
        A :class:`rhnc.runtime.Controller` (anything with ``control(x)``).
    arm
        The arm model (see :mod:`rhnc.arms`).
    cfg
        Task config: ``dynamics`` (period, predictor, discretisation),
        ``plant`` (servo model, limits) and ``estimator``.
    target
        True target positions ``(K+1, nc)`` at the control instants.
    plant
        The simulated plant; default the one ``cfg.plant`` describes (:func:`make_plant`).
    measurement_noise, seed
        Std of the position measurement noise [m] and its seed (default from ``cfg.track``).

    Returns
    -------
    ClosedLoop
    """
    dt, pc = cfg.dynamics.dt, cfg.plant
    nc, K = arm.nc, len(target) - 1
    noise = cfg.track.measurement_noise if measurement_noise is None else measurement_noise
    rng = np.random.default_rng(cfg.track.seed if seed is None else seed)
    plant = make_plant(arm, cfg) if plant is None else plant
    plant.reset(arm.q_home if q0 is None else q0)
    estimator = make_estimator(cfg.estimator, dt)
    cons = JointConstraints.of_arm(arm)  # joint limits and coupled (cable) constraints
    gamma = 0.5 if cfg.dynamics.discretisation == "exact" else 0.0  # share of u dt sent within the step
    use_velocity = cfg.dynamics.predictor == "constant_velocity"

    rows = K + 1
    meas = target + noise * rng.normal(size=target.shape)
    est, ee = np.empty((rows, nc)), np.empty((rows, nc))
    qs, qds = np.empty((rows, arm.n_joints)), np.empty((rows, arm.n_joints))
    us, times = np.empty((rows, nc)), np.empty(rows)
    xdot, u_prev = np.zeros(nc), np.zeros(nc)
    for k in range(rows):
        q, qd = plant.q.copy(), plant.qd.copy()
        p_g, v_g = estimator.update(meas[k])
        goal = arm.project_reachable(p_g)
        J = arm.jacob0(q)
        # The joints held the last command through the step; the model's velocity is that plus the rest of u's ramp.
        p, v = arm.position(q), J @ qd + (1.0 - gamma) * dt * u_prev
        x = np.concatenate([goal - p, (v_g if use_velocity else 0.0) - v])
        tic = time.perf_counter()
        u = controller.control(x)
        times[k] = time.perf_counter() - tic
        est[k], ee[k], qs[k], qds[k], us[k] = goal, p, q, qd, u
        u_prev = u
        if k == K:
            break
        lo, hi = constraint_velocity_bounds(q, qd, plant.in_flight(), cons, dt, pc.servo_tau, LIMIT_MARGIN)
        qd_null = (secondary_velocity(q, cons, arm.q_home, posture_gain=pc.posture_gain, limit_gain=pc.limit_gain)
                   if arm.n_joints > nc else None)
        qd_cmd = resolved_rate(J, xdot + gamma * dt * u, lo, hi, G=cons.G, damping=pc.damping,
                               speed_max=pc.joint_speed_max, qd_null=qd_null)
        xdot = J @ qd_cmd + (1.0 - gamma) * dt * u
        plant.step(qd_cmd)
    return ClosedLoop(t=t0 + dt * np.arange(rows), target=np.asarray(target, float), target_measured=meas,
                      target_estimate=est, ee=ee, q=qs, qd=qds, u=us, step_time_s=times,
                      joint_limit_violations=plant.violations, dt=dt)
