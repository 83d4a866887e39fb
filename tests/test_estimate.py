"""Target estimators recover the velocity from positions and predict through dropouts."""

import hashlib

import numpy as np
import pytest

from rhnc.errors import InputError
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


FILTERS = {
    "kalman": lambda: KalmanFilter(0.02, 3.0, 0.002),
    "kalman_ca": lambda: ConstantAccelerationKalman(0.02, 30.0, 0.001),
}


def _late_irregular_run(f, cov=None) -> np.ndarray:
    """Camera-like measurements (every third step, 50 ms late, a gap) through ``update_at``; the outputs."""
    rng = np.random.default_rng(7)
    f.hold_after = 0.2
    for k in range(60):
        t_now = 0.02 * k
        if k % 3 == 0 and not 30 <= k < 45:
            tm = t_now - 0.05 + 0.001 * rng.uniform()
            z = np.array([0.1, -0.2, 0.3]) + 0.05 * np.sin(tm) + 1e-3 * rng.normal(size=3)
            std = None if k % 2 else 1e-3 * (1 + rng.uniform())
            extra = {"meas_std": std} if cov is None else {"meas_cov": cov * (f.r if std is None else std**2)}
            p, v = f.update_at(z, tm, t_now, **extra)
        else:
            p, v = f.update_at(None, None, t_now)
    return np.concatenate([p, v, f.s.ravel(), f.P.ravel(), f.predict(t_now + 0.1)[1].ravel()])


@pytest.mark.parametrize(
    "kind, digest", [("kalman", "53bd06d566c27c7361551b8d1f164766"), ("kalman_ca", "3f03b6d549b8aa0e6402de9a7dff3959")]
)
def test_scalar_noise_path_of_update_at_is_unchanged_bit_for_bit(kind, digest):
    """Golden values (recorded before the full measurement covariance came): the scalar path is the same."""
    out = _late_irregular_run(FILTERS[kind]())
    assert hashlib.sha256(out.tobytes()).hexdigest()[:32] == digest


def _rotation(rng) -> np.ndarray:
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return q * np.sign(np.linalg.det(q))


@pytest.mark.parametrize("kind", sorted(FILTERS))
def test_full_covariance_is_three_one_axis_filters_in_its_principal_frame(kind, rng):
    """A diagonal ``R`` in a rotated frame: the motion model being the same on every axis, the coupled filter
    is three independent one-axis filters in that frame (each with its own scalar noise), rotated back."""
    rot, stds = _rotation(rng), np.array([2e-4, 5e-4, 3e-3])  # lateral, lateral, depth
    R = rot @ np.diag(stds**2) @ rot.T
    full, axes = FILTERS[kind](), [FILTERS[kind]() for _ in range(3)]
    for k in range(80):
        t_now = 0.02 * k
        tm = t_now - 0.05 + 0.01 * rng.uniform()
        z = (
            np.array([0.1, -0.2, 0.3])
            + 0.05 * np.array([np.sin(3 * tm), np.cos(2 * tm), tm])
            + rot @ (stds * rng.normal(size=3))
        )
        seen = k % 3 == 0 and not 30 <= k < 50
        p, v = full.update_at(z if seen else None, tm, t_now, meas_cov=R)
        one = [
            f.update_at((rot.T @ z)[i : i + 1] if seen else None, tm, t_now, meas_std=stds[i])
            for i, f in enumerate(axes)
        ]
        np.testing.assert_allclose(p, rot @ np.concatenate([o[0] for o in one]), rtol=0, atol=1e-12)
        np.testing.assert_allclose(v, rot @ np.concatenate([o[1] for o in one]), rtol=0, atol=1e-10)
    assert full.coupled
    P_pos = full.predict(t_now)[1][:3, :3]
    np.testing.assert_allclose(rot.T @ P_pos @ rot, np.diag([f.predict(t_now)[1][0, 0] for f in axes]), atol=1e-15)
    assert full.position_std(t_now) == pytest.approx(np.sqrt(np.linalg.eigvalsh(P_pos)[-1]), rel=1e-12)


def test_full_covariance_update_is_the_information_form_least_squares(rng):
    """Three measurements of a constant-velocity target (no process noise), each with its own full ``R``: the
    estimate and covariance equal the information-form (weighted least-squares) solution with the prior."""
    f, ts, nc = KalmanFilter(0.02, 1e-12, 0.01), np.array([0.0, 0.07, 0.19]), 3
    Rs = [(lambda a: a @ a.T + 1e-6 * np.eye(nc))(1e-2 * rng.normal(size=(nc, nc))) for _ in ts]
    zs = [rng.normal(size=nc) * 0.1 for _ in ts]
    for t, z, R in zip(ts, zs, Rs):
        p, v = f.update_at(z, t, 0.25, meas_cov=R)
    # unknowns x = (p0, v) (6,); the first measurement is the prior's position, the velocity's prior N(0, 1 I)
    info, vec = np.zeros((6, 6)), np.zeros(6)
    for t, z, R in zip(ts, zs, Rs):
        H = np.hstack([np.eye(nc), (t - ts[0]) * np.eye(nc)])
        info += H.T @ np.linalg.solve(R, H)
        vec += H.T @ np.linalg.solve(R, z)
    info[3:, 3:] += np.eye(nc)
    x, cov = np.linalg.solve(info, vec), np.linalg.inv(info)
    A = np.hstack([np.eye(nc), (0.25 - ts[0]) * np.eye(nc)])  # to the position at t_now = 0.25
    np.testing.assert_allclose(p, A @ x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(v, x[3:], rtol=0, atol=1e-7)
    P = f.predict(ts[-1])[1]  # at the last measurement; states ordered (p_x, p_y, p_z, v_x, v_y, v_z)
    B = np.vstack([np.hstack([np.eye(nc), (ts[-1] - ts[0]) * np.eye(nc)]), np.hstack([np.zeros((nc, nc)), np.eye(nc)])])
    np.testing.assert_allclose(P, B @ cov @ B.T, rtol=1e-6, atol=1e-14)


@pytest.mark.parametrize("kind", sorted(FILTERS))
def test_isotropic_full_covariance_is_the_scalar_noise(kind):
    """``meas_cov = std^2 I`` gives the scalar ``meas_std`` path's estimates to rounding."""
    a = _late_irregular_run(FILTERS[kind]())
    f = FILTERS[kind]()
    b = _late_irregular_run(f, cov=np.eye(3))
    assert f.coupled
    n = 6 + f.s.size  # position, velocity and the state (the covariances differ in shape)
    np.testing.assert_allclose(b[:n], a[:n], rtol=1e-12, atol=1e-15)


def test_bad_measurement_covariance_is_refused():
    f = KalmanFilter(0.02, 3.0, 0.002)
    z = np.zeros(3)
    for bad in (np.eye(2), np.diag([1.0, -1.0, 1.0]), np.array([[1.0, 0.5, 0], [0, 1, 0], [0, 0, 1]])):
        with pytest.raises(InputError):
            f.update_at(z, 0.0, 0.0, meas_cov=bad)
    with pytest.raises(InputError):
        f.update_at(z, 0.0, 0.0, meas_std=0.001, meas_cov=np.eye(3))
