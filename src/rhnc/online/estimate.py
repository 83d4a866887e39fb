"""Target state estimators: velocity (and acceleration) from measured positions only.

Every filter takes one measured position ``(nc,)`` per control step and gives
the estimated position and velocity; :class:`ConstantAccelerationKalman` also
keeps the acceleration (its ``acceleration``), which the
``constant_acceleration`` predictor holds over the horizon. A non-finite or missing measurement
(``None``, NaN) is skipped: the filter predicts through it and recovers at
the next good one. A position farther than ``MAX_POSITION`` from the origin is
no measurement of an arm's target and is skipped likewise. Until the first
good measurement there is no estimate (``(None, None)``).
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "MAX_POSITION",
    "AlphaBetaFilter",
    "ConstantAccelerationKalman",
    "KalmanFilter",
    "ca_latency",
    "ca_steady_gains",
    "ca_transition",
    "make_estimator",
]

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
        self.P0 = np.diag([self.r, 1.0])  # covariance at the first measurement: at rest, give or take 1 m/s
        self.s: np.ndarray | None = None  # (2, nc): position and velocity rows
        self.P: np.ndarray | None = None

    def update(self, z) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
        """Fold in one measurement; return the estimated ``(position, velocity)``."""
        good = _usable(z)
        if self.s is None:
            if not good:
                return None, None
            self.s = np.vstack([np.asarray(z, float), np.zeros((len(self.F) - 1, len(z)))])  # at rest
            self.P = self.P0.copy()
            return self.s[0].copy(), self.s[1].copy()
        assert self.P is not None  # set with s
        self.s = self.F @ self.s
        self.P = self.F @ self.P @ self.F.T + self.Q
        if good:
            k = self.P[:, 0] / (self.P[0, 0] + self.r)
            self.s = self.s + np.outer(k, np.asarray(z, float) - self.s[0])
            self.P = self.P - np.outer(k, self.P[0])
        return self.s[0].copy(), self.s[1].copy()


class ConstantAccelerationKalman(KalmanFilter):
    """Kalman filter on a constant-acceleration model, one per axis with a shared covariance.

    State per axis ``(p, v, a)``, ``F = [[1, dt, dt^2/2], [0, 1, dt], [0, 0, 1]]``; the acceleration changes by
    a white increment ``dt * jerk_std * w`` per step, entering through ``(dt^2/2, dt, 1)`` (the discrete Wiener
    process acceleration model, Bar-Shalom, Li and Kirubarajan, *Estimation with Applications to Tracking and
    Navigation*, 2001, sec. 6.3.3). Its steady state is the alpha-beta-gamma filter of :func:`ca_steady_gains`;
    ``jerk_std`` trades noise for lag (:func:`ca_latency`).

    Parameters
    ----------
    dt
        Control period [s].
    jerk_std
        Standard deviation of the target's jerk [m/s^3] (the process noise).
    meas_std
        Standard deviation of the position measurement [m].
    """

    def __init__(self, dt: float, jerk_std: float, meas_std: float):
        self.dt, self.r = dt, meas_std**2
        self.F = ca_transition(dt)
        g = jerk_std * dt * np.array([dt**2 / 2, dt, 1.0])
        self.Q = np.outer(g, g)
        self.P0 = np.diag([self.r, 1.0, 100.0])  # at rest, give or take 1 m/s and 10 m/s^2
        self.s: np.ndarray | None = None  # (3, nc): position, velocity and acceleration rows
        self.P: np.ndarray | None = None

    @property
    def acceleration(self) -> np.ndarray | None:
        """The estimated acceleration ``(nc,)`` after the last :meth:`update` (None before the first measurement)."""
        return None if self.s is None else self.s[2].copy()


def ca_transition(dt: float) -> np.ndarray:
    """``F`` of the constant-acceleration model, state ``(p, v, a)``."""
    return np.array([[1.0, dt, dt**2 / 2], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])


def ca_steady_gains(dt: float, jerk_std: float, meas_std: float) -> np.ndarray:
    """Steady-state gain ``K = (alpha, beta / dt, gamma / dt^2)`` of :class:`ConstantAccelerationKalman`.

    Closed form (Bar-Shalom et al. 2001, sec. 6.5; Gray and Murray, IEEE TAES 29(3), 1993): with the tracking
    index ``lambda = jerk_std dt^3 / meas_std``, the gains satisfy ``beta = 2 (2 - alpha) - 4 sqrt(1 - alpha)``,
    ``gamma = beta^2 / (2 alpha)`` and ``gamma^2 / (1 - alpha) = lambda^2``; the last is increasing in
    ``alpha`` and is solved by bisection.
    """
    lam2 = (jerk_std * dt**3 / meas_std) ** 2

    def gains(a):
        b = 2.0 * (2.0 - a) - 4.0 * np.sqrt(1.0 - a)
        return b, b * b / (2.0 * a)

    lo, hi = 1e-12, 1.0 - 1e-16
    for _ in range(200):
        a = 0.5 * (lo + hi)
        g = gains(a)[1]
        lo, hi = (a, hi) if g * g / (1.0 - a) < lam2 else (lo, a)
    b, g = gains(a)
    return np.array([a, b / dt, g / dt**2])


def ca_latency(dt: float, jerk_std: float, meas_std: float, freq: float) -> np.ndarray:
    """Lag [s] of the steady-state estimates of position, velocity and acceleration behind a sinusoid of
    ``freq`` Hz (phase lag over angular frequency, from the filter's transfer function)."""
    F, K = ca_transition(dt), ca_steady_gains(dt, jerk_std, meas_std)
    A = (np.eye(3) - np.outer(K, [1.0, 0.0, 0.0])) @ F
    w = 2.0 * np.pi * freq
    z = np.exp(1j * w * dt)
    est = np.linalg.solve(z * np.eye(3) - A, z * K)  # estimate per unit measurement z^k
    truth = np.array([1.0, 1j * w, -(w**2)])  # p, v, a of e^{j w t}
    return -np.angle(est / truth) / w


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
    if cfg.kind == "kalman_ca":
        return ConstantAccelerationKalman(dt, cfg.jerk_std, cfg.meas_std)
    return AlphaBetaFilter(dt, cfg.alpha, cfg.beta)
