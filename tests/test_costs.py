"""Control costs: convex, curvature 2r at zero, gradients against finite differences."""

import math

import numpy as np
import pytest

from rhnc.problems.costs import ENERGY_KINDS, control_cost, control_cost_grad


@pytest.mark.parametrize("kind", ENERGY_KINDS)
def test_gradient_matches_finite_differences(kind, rng):
    u = rng.uniform(-3, 3, size=(50, 2))
    h = 1e-6
    for j in range(2):
        e = np.zeros(2)
        e[j] = h
        fd = (control_cost(u + e, kind, 0.3, 0.5, 3.0) - control_cost(u - e, kind, 0.3, 0.5, 3.0)) / (2 * h)
        np.testing.assert_allclose(control_cost_grad(u, kind, 0.3, 0.5, 3.0)[:, j], fd, rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("kind", ENERGY_KINDS)
def test_convex_and_quadratic_near_zero(kind):
    u = np.linspace(-5, 5, 2001)[:, None]
    c = control_cost(u, kind, 0.3, 0.5, 3.0)
    assert np.all(np.diff(c, 2) >= -1e-12)  # convex
    small = 1e-4
    assert control_cost(np.array([small]), kind, 0.3, 0.5, 3.0) == pytest.approx(0.3 * small**2, rel=1e-6)


def test_costs_at_known_points():
    """Values by hand: r u^2, r (u^2 + kappa u^4 / U^2), 2 r s^2 log cosh(u / s) (s = shape U), summed over axes."""
    u = np.array([2.0, -1.0])
    assert control_cost(u, "quadratic", 0.3, 0.5, 3.0) == pytest.approx(0.3 * 5.0, rel=1e-14)
    assert control_cost(u, "quadratic_quartic", 0.3, 0.5, 3.0) == pytest.approx(
        0.3 * (5.0 + 0.5 * 17.0 / 9.0), rel=1e-14
    )
    s = 1.5  # shape 0.5 of U = 3
    want = 2 * 0.3 * s**2 * (math.log(math.cosh(2.0 / s)) + math.log(math.cosh(1.0 / s)))
    assert control_cost(u, "logcosh", 0.3, 0.5, 3.0) == pytest.approx(want, rel=1e-14)


def test_logcosh_is_linear_far_out_without_overflow():
    """log cosh z = |z| - log 2 + log1p(exp(-2|z|)): at u = 1e6 (cosh overflows) c = 2 s^2 (u / s - log 2)."""
    s = 0.5
    for u in (1e6, -1e6):
        assert control_cost(np.array([u]), "logcosh", 1.0, s, 1.0) == pytest.approx(
            2 * s**2 * (abs(u) / s - math.log(2.0)), rel=1e-15
        )
