"""Target state estimators: velocity from measured positions only.

Both filters take one measured position ``(nc,)`` per control step and give
the estimated position and velocity. A non-finite or missing measurement
(``None``, NaN) is skipped: the filter predicts through it and recovers at
the next good one. A position farther than ``MAX_POSITION`` from the origin is
no measurement of an arm's target and is skipped likewise. Until the first
good measurement there is no estimate (``(None, None)``).
"""

from __future__ import annotations

import numpy as np

__all__ = ["KalmanFilter", "AlphaBetaFilter", "make_estimator", "MAX_POSITION"]

MAX_POSITION = 1.0e3  # [m]


def _usable(z) -> bool:
    return z is not None and bool(np.all(np.isfinite(z))) and bool(np.all(np.abs(z) <= MAX_POSITION))


class KalmanFilter:
    """Constant-velocity Kalman filter, one per axis with a shared covariance.

    Parameters
    ----------
    dt
        Control period [s].
    accel_std
        Standard deviation of the target's (white) acceleration [m/s^2].
    meas_std
        Standard deviation of the position measurement [m].
    """

    def __init__(self, dt: float, accel_std: float, meas_std: float):
        self.dt, self.r = dt, meas_std**2
        self.F = np.array([[1.0, dt], [0.0, 1.0]])
        self.Q = accel_std**2 * np.array([[dt**4 / 4, dt**3 / 2], [dt**3 / 2, dt**2]])
        self.s: np.ndarray | None = None  # (2, nc): position and velocity rows
        self.P: np.ndarray | None = None

    def update(self, z) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
        """Fold in one measurement; return the estimated ``(position, velocity)``."""
        good = _usable(z)
        if self.s is None:
            if not good:
                return None, None
            self.s = np.stack([np.asarray(z, float), np.zeros(len(z))])
            self.P = np.diag([self.r, 1.0])
            return self.s[0].copy(), self.s[1].copy()
        assert self.P is not None  # set with s
        self.s = self.F @ self.s
        self.P = self.F @ self.P @ self.F.T + self.Q
        if good:
            k = self.P[:, 0] / (self.P[0, 0] + self.r)
            self.s = self.s + np.outer(k, np.asarray(z, float) - self.s[0])
            self.P = self.P - np.outer(k, self.P[0])
        return self.s[0].copy(), self.s[1].copy()


class AlphaBetaFilter:
    """Alpha-beta filter: ``p += alpha r``, ``v += beta r / dt`` on the residual ``r``."""

    def __init__(self, dt: float, alpha: float, beta: float):
        self.dt, self.alpha, self.beta = dt, alpha, beta
        self.p: np.ndarray | None = None
        self.v: np.ndarray | None = None

    def update(self, z) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
        """Fold in one measurement; return the estimated ``(position, velocity)``."""
        good = _usable(z)
        if self.p is None:
            if not good:
                return None, None
            self.p, self.v = np.asarray(z, float).copy(), np.zeros(len(z))
            return self.p.copy(), self.v.copy()
        assert self.v is not None  # set with p
        self.p = self.p + self.dt * self.v
        if good:
            res = np.asarray(z, float) - self.p
            self.p = self.p + self.alpha * res
            self.v = self.v + self.beta / self.dt * res
        return self.p.copy(), self.v.copy()


def make_estimator(cfg, dt: float):
    """The estimator an ``[estimator]`` config section describes."""
    if cfg.kind == "kalman":
        return KalmanFilter(dt, cfg.accel_std, cfg.meas_std)
    return AlphaBetaFilter(dt, cfg.alpha, cfg.beta)
