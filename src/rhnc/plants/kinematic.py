"""The kinematic plant: joints driven by velocity servos (:mod:`rhnc.problems.servo`), and the plant factory."""

from __future__ import annotations

import importlib.util
from collections import deque

import numpy as np

from rhnc.config import TaskConfig
from rhnc.errors import InputError
from rhnc.plants.physics import MujocoPlant
from rhnc.problems.servo import servo_lag

__all__ = ["KinematicPlant", "make_plant"]


class KinematicPlant:
    """Joints driven by velocity servos: a first-order lag ``tau`` after a delay of ``delay`` steps.

    The lag is integrated exactly over the step (:func:`rhnc.problems.servo.servo_lag`). The joint stops
    are hard: a joint that would pass its limit is stopped there, and the step is counted in
    ``violations`` (the controller's bounds keep that at zero when its servo model is right).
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
        q, qd = servo_lag(self.q, self.qd, self.queue.popleft(), dt, self.tau)
        self.qd = np.array(qd, float)  # a copy: without a lag the new velocity is the command itself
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
    or a :class:`rhnc.plants.physics.MujocoPlant` (which needs the ``physics`` extra)."""
    dt, pc, f = cfg.dynamics.dt, cfg.plant, cfg.faults
    tau, delay = pc.servo_tau * f.servo_tau_scale, pc.delay_steps + f.extra_delay_steps
    if pc.model == "mujoco":
        if f.gain_error or f.jitter:
            raise InputError("faults.gain_error and faults.jitter are simulated on the kinematic plant only")
        if importlib.util.find_spec("mujoco") is None:
            raise InputError("the MuJoCo plant needs mujoco: pip install 'rhnc[physics]'")
        return MujocoPlant(arm, dt, tau, delay)
    return KinematicPlant(arm, dt, tau, delay, gain=1.0 + f.gain_error)
