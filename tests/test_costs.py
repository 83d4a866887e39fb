"""Control costs: convex, curvature 2r at zero, gradients against finite differences."""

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


def test_logcosh_does_not_overflow():
    assert np.isfinite(control_cost(np.array([1e6]), "logcosh", 1.0, 0.5, 1.0))
