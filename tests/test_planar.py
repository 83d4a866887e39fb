"""Planar arm kinematics against numerical differentiation and brute-force reachability."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rhnc.arms import planar_arm


def _random_q(arm, rng, n):
    return rng.uniform(arm.q_min, arm.q_max, size=(n, 2))


def test_jacobian_matches_central_differences(rng):
    arm = planar_arm()
    h = 1e-6
    for q in _random_q(arm, rng, 50):
        num = np.stack([(arm.position(q + h * e) - arm.position(q - h * e)) / (2 * h) for e in np.eye(2)], axis=1)
        np.testing.assert_allclose(arm.jacob0(q), num, atol=1e-9)


def test_numpy_and_jax_agree(rng):
    arm = planar_arm()
    q = _random_q(arm, rng, 1)[0]
    np.testing.assert_allclose(np.asarray(arm.position(jnp.asarray(q))), arm.position(q), rtol=1e-12)
    np.testing.assert_allclose(np.asarray(jax.jacfwd(arm.position)(jnp.asarray(q))), arm.jacob0(q), rtol=1e-10)
    T = arm.fkine(q)
    np.testing.assert_allclose(T[:2, 3], arm.position(q))
    np.testing.assert_allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)


def test_link_lengths_and_ik_round_trip(rng):
    arm = planar_arm()
    assert np.linalg.norm(arm.position(np.zeros(2))) == pytest.approx(0.152 + 0.137)
    for q in _random_q(arm, rng, 100):
        res = arm.ik(arm.position(q))
        assert res.success and res.error < 1e-12
        np.testing.assert_allclose(res.q, q, atol=1e-9)


def test_projection_is_the_nearest_reachable_point(rng):
    """Against a dense sampling of the joint box: no sampled point is nearer than the projection."""
    arm = planar_arm()
    g = np.linspace(0, 1, 400)
    qq = np.stack(
        np.meshgrid(arm.q_min[0] + g * (arm.q_max[0] - arm.q_min[0]), arm.q_min[1] + g * (arm.q_max[1] - arm.q_min[1])),
        -1,
    ).reshape(-1, 2)
    cloud = np.stack([arm.position(q) for q in qq[::7]])
    for p in rng.uniform(-0.35, 0.35, size=(60, 2)):
        proj = arm.project_reachable(p)
        assert arm.is_reachable(proj, tol=1e-9)
        d = np.linalg.norm(proj - p)
        assert d <= np.min(np.linalg.norm(cloud - p, axis=1)) + 1e-9
        if arm.is_reachable(p):
            np.testing.assert_allclose(proj, p)
