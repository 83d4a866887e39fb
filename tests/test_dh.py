"""The generic standard-DH chain against explicit matrix products, the planar closed form and numerical Jacobians."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rhnc.arms import planar_arm
from rhnc.arms.dh import DHChain, dh_transform


def _rz(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def _rx(t):
    c, s = np.cos(t), np.sin(t)
    return np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])


def _tz(d):
    T = np.eye(4)
    T[2, 3] = d
    return T


def _tx(a):
    T = np.eye(4)
    T[0, 3] = a
    return T


@pytest.fixture
def chain(rng):
    n = 5
    base = _rz(0.3) @ _rx(-0.7) @ _tz(0.1)
    return DHChain(
        a=rng.uniform(-0.2, 0.2, n),
        d=rng.uniform(-0.2, 0.2, n),
        alpha=rng.uniform(-np.pi, np.pi, n),
        offset=rng.uniform(-np.pi, np.pi, n),
        base=base,
    )


def _explicit_fk(chain, q, links=None):
    T = chain.base.copy()
    for i in range(chain.n if links is None else links):
        T = T @ _rz(q[i] + chain.offset[i]) @ _tz(chain.d[i]) @ _tx(chain.a[i]) @ _rx(chain.alpha[i])
    return T


def test_link_transform_is_the_product_rz_tz_tx_rx(rng):
    for _ in range(5):
        th, d, a, al = rng.uniform(-3, 3, 4)
        np.testing.assert_allclose(dh_transform(th, d, a, al), _rz(th) @ _tz(d) @ _tx(a) @ _rx(al), atol=1e-15)


def test_fkine_matches_explicit_products(chain, rng):
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, chain.n)
        np.testing.assert_allclose(chain.fkine(q), _explicit_fk(chain, q), atol=1e-14)
        np.testing.assert_allclose(chain.fkine(q, links=3), _explicit_fk(chain, q, links=3), atol=1e-14)
        R = chain.fkine(q)[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-14)


def test_batched_equals_one_at_a_time(chain, rng):
    q = rng.uniform(-np.pi, np.pi, (4, 3, chain.n))
    P, J = chain.position(q), chain.jacob0(q)
    assert P.shape == (4, 3, 3) and J.shape == (4, 3, 3, chain.n)
    np.testing.assert_allclose(P[2, 1], chain.position(q[2, 1]), atol=1e-15)
    np.testing.assert_allclose(J[3, 0], chain.jacob0(q[3, 0]), atol=1e-15)


def test_two_link_chain_is_the_planar_arm(rng):
    arm = planar_arm()
    two = DHChain(a=np.array([arm.l1, arm.l2]), d=np.zeros(2), alpha=np.zeros(2), offset=np.zeros(2))
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 2)
        np.testing.assert_allclose(two.position(q)[:2], arm.position(q), atol=1e-15)
        np.testing.assert_allclose(two.jacob0(q)[:2], arm.jacob0(q), atol=1e-15)
        np.testing.assert_allclose(two.fkine(q), arm.fkine(q), atol=1e-15)


def test_jacobian_against_central_differences(chain, rng):
    h = 1e-6
    for links in (None, 3):
        q = rng.uniform(-np.pi, np.pi, chain.n)
        num = np.stack(
            [(chain.position(q + h * e, links) - chain.position(q - h * e, links)) / (2 * h) for e in np.eye(chain.n)],
            axis=1,
        )
        np.testing.assert_allclose(chain.jacob0(q, links), num, atol=1e-9)
    assert np.all(chain.jacob0(q, 3)[:, 3:] == 0.0)


def test_jax_traceable_and_equal_to_numpy(chain, rng):
    q = rng.uniform(-np.pi, np.pi, (6, chain.n))
    np.testing.assert_allclose(jax.jit(jax.vmap(chain.position))(jnp.asarray(q)), chain.position(q), atol=1e-13)
    np.testing.assert_allclose(jax.jacfwd(chain.position)(jnp.asarray(q[0])), chain.jacob0(q[0]), atol=1e-13)
    np.testing.assert_allclose(chain.jacob0(jnp.asarray(q)), chain.jacob0(q), atol=1e-13)
