"""Target state estimators: velocity (and acceleration) from measured positions only.

Every filter takes one measured position ``(nc,)`` per control step and gives
the estimated position and velocity; :class:`ConstantAccelerationKalman` also
keeps the acceleration (its ``acceleration``), which the
``constant_acceleration`` predictor holds over the horizon. A non-finite or missing measurement
(``None``, NaN) is skipped: the filter predicts through it and recovers at
the next good one. A position farther than ``MAX_POSITION`` from the origin is
no measurement of an arm's target and is skipped likewise. Until the first
good measurement there is no estimate (``(None, None)``).

Time-stamped measurements (a camera's: late, at its own rate, sometimes missing) go to
:meth:`KalmanFilter.update_at` (and :class:`AlphaBetaFilter`'s): the measurement of time ``t_meas`` is folded
in at ``t_meas``, and the estimate is predicted to the control instant ``t_now`` (latency compensation). A
filter is fed either by ``update`` (one call per control period) or by ``update_at``, not both. A
measurement there may come with its own noise: a scalar ``meas_std`` (the axes keep sharing one covariance)
or a full covariance ``meas_cov`` ``(nc, nc)`` (a stereo detection's: its depth much less certain than its
lateral position), from which on the filter keeps the full covariance of all the axes' states (coupled). A
filter's ``hold_after`` [s] (default ``None``: no bound) bounds that prediction: longer than ``hold_after``
after the last measurement, the estimate stops extrapolating and holds the position predicted at
``hold_after``, with zero velocity (and acceleration), while its uncertainty keeps growing as the motion model
says; so a target unseen for long is not extrapolated off course (a constant-acceleration prediction grows
quadratically with the time unseen).
"""

from __future__ import annotations

import numpy as np

from rhnc.errors import InputError

__all__ = [
    "MAX_POSITION",
    "AlphaBetaFilter",
    "ConstantAccelerationKalman",
    "KalmanFilter",
    "ca_latency",
    "ca_steady_gains",
    "ca_transition",
    "fold_detections",
    "make_estimator",
    "vision_noise_scale",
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
        self.noise_std = accel_std
        self.t: float | None = None  # the time of s and P (update_at only)
        self.hold_after: float | None = None  # [s]: bound on the prediction's extrapolation (update_at only)
        self.held = False  # whether the last update_at's estimate was held (unseen for longer than hold_after)
        # P over all the axes' states (x = s.ravel(), (ns nc, ns nc)) once a full meas_cov came; else (ns, ns)
        self.coupled = False

    def model(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """``(F, Q)`` of the motion model over ``h`` seconds (``F`` and ``Q`` are ``model(dt)``)."""
        return np.array([[1.0, h], [0.0, 1.0]]), self.noise_std**2 * np.array([[h**4 / 4, h**3 / 2], [h**3 / 2, h**2]])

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

    def update_at(
        self, z, t_meas: float | None, t_now: float, meas_std: float | None = None, meas_cov=None
    ) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
        """Fold in the measurement ``z`` of time ``t_meas`` [s] and return ``(position, velocity)`` at ``t_now``.

        The filter's state stays at the time of its last measurement; the estimate returned is its
        prediction to ``t_now`` (:meth:`predict`), so a late measurement (``t_meas < t_now``) is compensated
        for its latency. ``z = None`` (nothing seen) only predicts, the uncertainty growing with the time
        since the last measurement; a measurement older than the last one folded in is skipped (out of
        order). ``meas_std`` [m] replaces the filter's measurement noise for this measurement (e.g. a
        detection's own); ``meas_cov`` ``(nc, nc)`` [m^2] (symmetric positive definite, not with
        ``meas_std``) replaces it by a full covariance, and the filter becomes :attr:`coupled`.
        """
        if meas_std is not None and meas_cov is not None:
            raise InputError("update_at takes meas_std or meas_cov, not both")
        if _usable(z) and t_meas is not None and (self.t is None or t_meas >= self.t):
            z = np.asarray(z, float)
            r = self.r if meas_std is None else meas_std**2
            R = None if meas_cov is None else _covariance(meas_cov, len(z))
            if self.s is None:
                self.s = np.vstack([z, np.zeros((len(self.F) - 1, len(z)))])  # at rest
                self.P = self.P0.copy()
                self.P[0, 0] = r
                if R is not None:
                    self.P, self.coupled = np.kron(self.P, np.eye(len(z))), True
                    self.P[: len(z), : len(z)] = R
            elif R is None and not self.coupled:
                s, P = self.predict(t_meas)
                k = P[:, 0] / (P[0, 0] + r)
                self.s, self.P = s + np.outer(k, z - s[0]), P - np.outer(k, P[0])
            else:
                self._fold_coupled(z, t_meas, r * np.eye(len(z)) if R is None else R)
            self.t = t_meas
        if self.s is None:
            return None, None
        assert self.t is not None  # set with s
        s, _ = self.predict(t_now)
        self.held = self.hold_after is not None and t_now - self.t > self.hold_after
        return s[0].copy(), s[1].copy()

    def _fold_coupled(self, z: np.ndarray, t_meas: float, R: np.ndarray) -> None:
        """The Kalman update with a full measurement covariance ``R`` over the coupled state ``s.ravel()``
        (``H`` picks its first ``nc`` entries, the position), a shared covariance first spread to the axes."""
        s, P = self.predict(t_meas)
        nc = len(z)
        if not self.coupled:
            P, self.coupled = np.kron(P, np.eye(nc)), True
        K = np.linalg.solve(P[:nc, :nc] + R, P[:nc]).T  # P H^T S^-1 (P and S symmetric)
        self.s = s + (K @ (z - s[0])).reshape(s.shape)
        P = P - K @ P[:nc]
        self.P = 0.5 * (P + P.T)  # the subtraction's rounding would make it drift from symmetric

    def position_std(self, t: float) -> float:
        """The std [m] of the position estimate predicted to ``t`` along its least certain direction (the
        square root of the largest eigenvalue of its covariance; the axes' common one while not coupled)."""
        P = self.predict(t)[1]
        if not self.coupled:
            return float(np.sqrt(P[0, 0]))
        nc = self.s.shape[1] if self.s is not None else 1
        return float(np.sqrt(np.linalg.eigvalsh(P[:nc, :nc])[-1]))

    def predict(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(state, covariance)`` predicted from the last measurement of :meth:`update_at` to time ``t`` (not
        before it: an earlier ``t`` gives the state at the measurement); beyond ``hold_after`` the state is
        held (see the module docstring), the covariance is the model's over the whole time (over the state
        ``s.ravel()`` once :attr:`coupled`)."""
        assert self.s is not None and self.P is not None and self.t is not None, "no measurement yet"
        h = max(t - self.t, 0.0)
        F, Q = self.model(h)
        if self.coupled:  # the same model on every axis, over the state s.ravel()
            eye = np.eye(self.s.shape[1])
            P = np.kron(F, eye) @ self.P @ np.kron(F, eye).T + np.kron(Q, eye)
        else:
            P = F @ self.P @ F.T + Q
        if self.hold_after is None or h <= self.hold_after:
            return F @ self.s, P
        s = self.model(self.hold_after)[0] @ self.s
        s[1:] = 0.0  # held: no velocity, no acceleration
        return s, P


def _covariance(cov, nc: int) -> np.ndarray:
    """``cov`` as a measurement covariance ``(nc, nc)``: symmetric positive definite, else an InputError."""
    R = np.asarray(cov, float)
    if R.shape != (nc, nc) or not np.all(np.isfinite(R)) or not np.allclose(R, R.T, rtol=1e-9, atol=0.0):
        raise InputError(f"meas_cov must be a finite symmetric ({nc}, {nc}) matrix, got {R.tolist()}")
    if np.linalg.eigvalsh(R)[0] <= 0.0:
        raise InputError(f"meas_cov must be positive definite, got eigenvalues {np.linalg.eigvalsh(R).tolist()}")
    return R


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
        self.noise_std = jerk_std
        self.t: float | None = None
        self.hold_after: float | None = None
        self.held = False
        self.coupled = False

    def model(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """``(F, Q)`` of the constant-acceleration model over ``h`` seconds."""
        g = self.noise_std * h * np.array([h**2 / 2, h, 1.0])
        return ca_transition(h), np.outer(g, g)

    @property
    def acceleration(self) -> np.ndarray | None:
        """The estimated acceleration ``(nc,)`` after the last :meth:`update` or :meth:`update_at` (None before
        the first measurement; zero while the estimate is held, see ``hold_after``)."""
        if self.s is None:
            return None
        return np.zeros_like(self.s[2]) if self.held else self.s[2].copy()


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
        self.t: float | None = None  # the time of p and v (update_at only)
        self.hold_after: float | None = None  # [s]: bound on the prediction's extrapolation (update_at only)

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

    def update_at(self, z, t_meas: float | None, t_now: float) -> tuple[np.ndarray, np.ndarray] | tuple[None, None]:
        """Fold in the measurement ``z`` of time ``t_meas`` and return ``(position, velocity)`` at ``t_now``
        (see :meth:`KalmanFilter.update_at`); the velocity gain is ``beta`` over the time since the last
        measurement, and a measurement not later than the last one is skipped; beyond ``hold_after`` the
        position is held with zero velocity."""
        if _usable(z) and t_meas is not None and (self.t is None or t_meas > self.t):
            z = np.asarray(z, float)
            if self.p is None or self.v is None or self.t is None:
                self.p, self.v = z.copy(), np.zeros(len(z))
            else:
                h = t_meas - self.t
                p = self._predict(t_meas)[0]
                res = z - p
                self.p = p + self.alpha * res
                self.v = self.v + self.beta / h * res
            self.t = t_meas
        if self.p is None or self.v is None or self.t is None:
            return None, None
        return self._predict(t_now)

    def _predict(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """``(position, velocity)`` predicted from the last measurement to ``t`` (held beyond ``hold_after``)."""
        assert self.p is not None and self.v is not None and self.t is not None, "no measurement yet"
        h = max(t - self.t, 0.0)
        if self.hold_after is not None and h > self.hold_after:
            return self.p + self.hold_after * self.v, np.zeros_like(self.v)
        return self.p + h * self.v, self.v.copy()


def vision_noise_scale(cfg) -> float:
    """The factor on the estimator's process noise with a camera: ``vision.process_noise_scale``, or when 0
    (auto) 0.1 for Cartesian tasks and 1 for joint tasks. Measured (``benchmarks/bench_vision.py``): the
    Cartesian controllers' vision error is mostly the detections' noise, which a smoother estimate halves on
    the Panda; the joint controllers' is mostly lag, which it adds to (``panda_joint`` 1.33 -> 1.93 mm)."""
    scale = cfg.vision.process_noise_scale
    return scale if scale > 0 else (0.1 if cfg.task.space == "cartesian" else 1.0)


def make_estimator(cfg, dt: float, noise_scale: float = 1.0):
    """The estimator an ``[estimator]`` config section describes, a Kalman filter's process noise
    (``accel_std``, ``jerk_std``) times ``noise_scale`` (with a camera: :func:`vision_noise_scale`)."""
    if cfg.kind == "kalman":
        return KalmanFilter(dt, noise_scale * cfg.accel_std, cfg.meas_std)
    if cfg.kind == "kalman_ca":
        return ConstantAccelerationKalman(dt, noise_scale * cfg.jerk_std, cfg.meas_std)
    return AlphaBetaFilter(dt, cfg.alpha, cfg.beta)


def fold_detections(estimator, arrivals, now: float, *, compensate: bool = True, full: bool = True):
    """Fold the time-stamped detections ``arrivals`` (each with ``position``, ``std``, ``t_capture`` and
    optionally ``covariance``) into ``estimator`` with its ``update_at`` and return its ``(position,
    velocity)`` predicted to ``now`` (``(None, None)`` before the first). ``compensate``: each at its capture
    time (else as if measured ``now``); a Kalman filter takes each detection's own noise, its full
    ``covariance`` when ``full`` and it has one, else its ``std`` (the alpha-beta filter has fixed gains)."""
    kalman = isinstance(estimator, KalmanFilter)
    p, v = estimator.update_at(None, None, now)
    for a in arrivals:
        cov = getattr(a, "covariance", None)
        extra = {} if not kalman else {"meas_cov": cov} if full and cov is not None else {"meas_std": a.std}
        p, v = estimator.update_at(a.position, a.t_capture if compensate else now, now, **extra)
    return p, v
