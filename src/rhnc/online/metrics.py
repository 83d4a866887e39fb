"""A closed-loop run's record and its metrics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["ClosedLoop", "tracking_metrics"]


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
