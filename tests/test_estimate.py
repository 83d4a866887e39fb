"""Target estimators recover the velocity from positions and predict through dropouts."""

import numpy as np
import pytest

from rhnc.online.estimate import (
    AlphaBetaFilter,
    ConstantAccelerationKalman,
    KalmanFilter,
    ca_latency,
    ca_steady_gains,
)


@pytest.mark.parametrize("make", [lambda: KalmanFilter(0.02, 3.0, 0.002), lambda: AlphaBetaFilter(0.02, 0.5, 0.1)])
def test_constant_velocity_is_recovered_through_dropouts(make, rng):
    f, v = make(), np.array([0.1, -0.05])
    for k in range(300):
        z = np.array([0.1, 0.2]) + 0.02 * k * v
        if 100 <= k < 130 or rng.uniform() < 0.2:
            z = None if k % 2 else np.array([np.nan, 0.0])
        p_est, v_est = f.update(z)
        assert np.all(np.isfinite(p_est)) and np.all(np.isfinite(v_est))
    np.testing.assert_allclose(v_est, v, atol=1e-3)
    np.testing.assert_allclose(p_est, np.array([0.1, 0.2]) + 0.02 * 299 * v, atol=1e-3)


def test_kalman_matches_a_direct_covariance_computation():
    """Two measurements: the filter's estimate equals the weighted least-squares fit of the motion."""
    dt, r = 0.1, 0.01**2
    f = KalmanFilter(dt, 1e-9, 0.01)
    f.update(np.array([0.0]))
    p, v = f.update(np.array([0.05]))
    # prior: p0 ~ (z0, r), v0 ~ (0, 1); information form of the same two-measurement problem
    H = np.array([[1.0, 0.0], [1.0, dt]])
    info = H.T @ H / r + np.diag([0.0, 1.0])
    mean0 = np.linalg.solve(info, H.T @ np.array([0.0, 0.05]) / r)
    np.testing.assert_allclose([p[0], v[0]], [mean0[0] + dt * mean0[1], mean0[1]], rtol=1e-6)


@pytest.mark.parametrize("jerk_std, meas_std", [(30.0, 0.001), (3.0, 0.002), (1000.0, 0.0005)])
def test_constant_acceleration_kalman_gain_is_the_alpha_beta_gamma_closed_form(jerk_std, meas_std, rng):
    """The filter's steady-state gain equals the alpha-beta-gamma gains of the closed form."""
    dt = 0.02
    f = ConstantAccelerationKalman(dt, jerk_std, meas_std)
    for _ in range(3000):
        f.update(rng.normal(size=1))
    P = f.F @ f.P @ f.F.T + f.Q  # the prior covariance of the next step
    np.testing.assert_allclose(P[:, 0] / (P[0, 0] + f.r), ca_steady_gains(dt, jerk_std, meas_std), rtol=1e-9)
    a, b, g = ca_steady_gains(dt, jerk_std, meas_std) * np.array([1.0, dt, dt**2])
    lam = jerk_std * dt**3 / meas_std
    np.testing.assert_allclose(
        [b, g, g * g / (1 - a)], [2 * (2 - a) - 4 * np.sqrt(1 - a), b * b / (2 * a), lam**2], rtol=1e-9
    )


@pytest.mark.parametrize("freq", [0.3, 1.0, 3.0])
def test_constant_acceleration_kalman_lag_is_its_transfer_function(freq):
    """Estimates of a sinusoid lag it by the closed-form phase of the steady-state filter (fitted after the start)."""
    dt, w = 0.02, 2 * np.pi * freq
    f = ConstantAccelerationKalman(dt, 30.0, 0.001)
    t = dt * np.arange(3000)
    est = np.array([np.concatenate([*f.update(np.array([np.sin(w * tk)])), f.acceleration]) for tk in t])[t > 20.0]
    tt = t[t > 20.0]
    lags = []
    for y, shift in ((est[:, 0], 0.0), (est[:, 1] / w, np.pi / 2), (-est[:, 2] / w**2, 0.0)):
        c = np.linalg.lstsq(np.stack([np.sin(w * tt + shift), np.cos(w * tt + shift)], 1), y, rcond=None)[0]
        lags.append(-np.arctan2(c[1], c[0]) / w)
    np.testing.assert_allclose(lags, ca_latency(dt, 30.0, 0.001, freq), atol=1e-6)


def test_constant_acceleration_kalman_recovers_a_parabola_through_dropouts(rng):
    f, a = ConstantAccelerationKalman(0.02, 30.0, 0.001), np.array([0.4, -0.2])
    for k in range(400):
        t = 0.02 * k
        z = np.array([0.1, 0.2]) + 0.05 * t + 0.5 * a * t**2
        if 200 <= k < 220 or rng.uniform() < 0.1:
            z = None
        _, v = f.update(z)
        acc = f.acceleration
    np.testing.assert_allclose(acc, a, atol=1e-3)
    np.testing.assert_allclose(v, 0.05 + a * t, atol=1e-4)
