"""Property tests (hypothesis): finite, bounded commands for any input; the estimator recovers."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from rhnc.arms import planar_arm
from rhnc.arms.resolved_rate import JointConstraints, constraint_velocity_bounds, resolved_rate
from rhnc.online.estimate import AlphaBetaFilter, KalmanFilter

ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=64)
SETTINGS = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def controller(small_controller_file):
    from rhnc.policy.runtime import load

    return load(small_controller_file)


@SETTINGS
@given(x=arrays(np.float64, st.tuples(st.integers(1, 6), st.just(6)), elements=ANY_FLOAT))
def test_runtime_command_is_finite_and_bounded_for_any_state(controller, x):
    u, ok = controller.control(x, return_status=True)
    assert u.shape == (len(x), 2)
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= controller.u_max)
    np.testing.assert_array_equal(ok, np.isfinite(x).all(axis=1))
    assert np.all(u[~ok] == 0.0)  # an invalid state gets the zero command
    single = np.array([controller.control(row) for row in x])
    np.testing.assert_allclose(single, u, rtol=1e-12, atol=1e-15)


@SETTINGS
@given(
    q=arrays(np.float64, 2, elements=st.floats(0, 1)),
    qd=arrays(np.float64, 2, elements=st.floats(-3, 3)),
    xdot=arrays(np.float64, 2, elements=ANY_FLOAT),
)
def test_resolved_rate_is_finite_and_within_its_bounds(q, qd, xdot):
    arm = planar_arm()
    q = arm.q_min + q * (arm.q_max - arm.q_min)
    cons = JointConstraints.of_arm(arm)
    lo, hi = constraint_velocity_bounds(q, qd, np.zeros(2), cons, 0.02, 0.02, np.radians(1.0))
    out = resolved_rate(arm.jacob0(q), xdot, lo, hi, G=cons.G, damping=0.02, speed_max=3.0)
    assert np.all(np.isfinite(out)) and np.all(np.abs(out) <= 3.0 + 1e-12)
    g = cons.G @ out
    # every bound that admits the zero command is met (one that excludes it only arises inside the margin)
    assert np.all(g >= np.minimum(lo, 0.0) - 1e-9) and np.all(g <= np.maximum(hi, 0.0) + 1e-9)


@SETTINGS
@given(
    bad=st.lists(st.one_of(st.none(), arrays(np.float64, 2, elements=ANY_FLOAT)), min_size=0, max_size=60),
    kind=st.sampled_from(["kalman", "alpha_beta"]),
)
def test_estimator_recovers_after_bad_measurements(bad, kind):
    f = KalmanFilter(0.02, 3.0, 0.002) if kind == "kalman" else AlphaBetaFilter(0.02, 0.5, 0.1)
    f.update(np.array([0.1, 0.1]))
    for z in bad:
        p, v = f.update(z)
        assert p is not None and np.all(np.isfinite(p)) and np.all(np.isfinite(v))
    target_v = np.array([0.05, -0.02])
    for k in range(400):
        p, v = f.update(np.array([0.12, 0.08]) + 0.02 * k * target_v)
    np.testing.assert_allclose(v, target_v, atol=2e-3)
    np.testing.assert_allclose(p, np.array([0.12, 0.08]) + 0.02 * 399 * target_v, atol=2e-3)
