"""Target estimators recover the velocity from positions and predict through dropouts."""

import numpy as np
import pytest

from rhnc.estimate import AlphaBetaFilter, KalmanFilter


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
