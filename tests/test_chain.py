"""Serial chains: the built-in arms as chains, one product of transforms under NumPy, JAX and CasADi."""

import casadi as ca
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from conftest import ROOT
from rhnc.arms import icub_left_arm, planar_arm
from rhnc.arms.chain import SerialChain, chain_of
from rhnc.config import load_config
from rhnc.factory import arm_for

ARMS = {"planar": planar_arm, "icub_palm": lambda: icub_left_arm("palm"), "icub_wrist": lambda: icub_left_arm("wrist")}


def _hom(R=None, t=(0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.eye(3) if R is None else R, t
    return T


@pytest.fixture(scope="module")
def mixed():
    """Four joints: revolute about a skew axis, prismatic along a skew axis, revolute about -y and x."""
    rng = np.random.default_rng(7)
    axes = np.array([[1.0, 2.0, -0.5], [0.3, -1.0, 0.4], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])
    origins = np.stack(
        [_hom(Rotation.random(random_state=rng.integers(1 << 30)).as_matrix(), rng.normal(0, 0.2, 3)) for _ in range(4)]
    )
    return SerialChain(
        origins=origins,
        kinds=("revolute", "prismatic", "revolute", "revolute"),
        axes=axes / np.linalg.norm(axes, axis=1, keepdims=True),
        base=_hom(Rotation.from_euler("z", 0.4).as_matrix(), (0.1, 0, 0.2)),
        tool=_hom(t=(0.05, 0.0, 0.1)),
    )


def _reference_fkine(chain: SerialChain, q: np.ndarray) -> np.ndarray:
    """The chain's product written out with SciPy's rotation vectors."""
    T = chain.base.copy()
    for i, kind in enumerate(chain.kinds):
        a = chain.axes[i]
        M = _hom(Rotation.from_rotvec(q[i] * a).as_matrix()) if kind == "revolute" else _hom(t=q[i] * a)
        T = T @ chain.origins[i] @ M
    return T @ chain.tool


@pytest.mark.parametrize("name", ARMS)
def test_chain_of_an_arm_is_the_arm(name, rng):
    arm = ARMS[name]()
    chain = chain_of(arm)
    assert chain.n_joints == arm.n_joints
    Q = rng.uniform(arm.q_min, arm.q_max, (30, arm.n_joints))
    for q in Q:
        np.testing.assert_allclose(chain.fkine(q), arm.fkine(q), atol=1e-12)
        np.testing.assert_allclose(chain.jacob0(q)[: arm.nc], arm.jacob0(q), atol=1e-12)
        np.testing.assert_allclose(chain.position(q)[: arm.nc], arm.position(q), atol=1e-12)
    np.testing.assert_allclose(chain.fkine(Q), np.stack([arm.fkine(q) for q in Q]), atol=1e-12)  # batched


def test_planar_chain_stays_in_the_plane(rng):
    chain = chain_of(planar_arm())
    J = chain.jacob0(rng.uniform(-1, 1, (10, 2)))
    np.testing.assert_array_equal(J[:, 2], 0.0)


def test_product_against_scipy_rotations(mixed, rng):
    for q in rng.uniform(-2, 2, (20, 4)):
        np.testing.assert_allclose(mixed.fkine(q), _reference_fkine(mixed, q), atol=1e-13)


def test_jacobian_against_central_differences(mixed, rng):
    h = 1e-6
    for q in rng.uniform(-2, 2, (10, 4)):
        num = np.stack([(mixed.position(q + h * e) - mixed.position(q - h * e)) / (2 * h) for e in np.eye(4)], axis=1)
        np.testing.assert_allclose(mixed.jacob0(q), num, atol=1e-9)


def test_jax_traced_vmapped_and_differentiated(mixed, rng):
    Q = rng.uniform(-2, 2, (6, 4))
    fk = jax.jit(jax.vmap(mixed.fkine))(jnp.asarray(Q))
    np.testing.assert_allclose(np.asarray(fk), mixed.fkine(Q), atol=1e-13)
    J = jax.jit(jax.jacfwd(mixed.position))(jnp.asarray(Q[0]))
    np.testing.assert_allclose(np.asarray(J), mixed.jacob0(Q[0]), atol=1e-12)
    np.testing.assert_allclose(np.asarray(jax.jit(mixed.jacob0)(jnp.asarray(Q[0]))), mixed.jacob0(Q[0]), atol=1e-13)


@pytest.mark.parametrize("sym", [ca.SX, ca.MX])
def test_casadi_symbols(mixed, sym, rng):
    x = sym.sym("q", 4)
    f = ca.Function("f", [x], [mixed.fkine(x), mixed.position(x), mixed.jacob0(x), ca.jacobian(mixed.position(x), x)])
    for q in rng.uniform(-2, 2, (5, 4)):
        T, p, J, J_ad = (np.array(v) for v in f(q))
        np.testing.assert_allclose(T, mixed.fkine(q), atol=1e-13)
        np.testing.assert_allclose(p.ravel(), mixed.position(q), atol=1e-13)
        np.testing.assert_allclose(J, mixed.jacob0(q), atol=1e-13)
        np.testing.assert_allclose(J_ad, J, atol=1e-12)


def test_icub_casadi_chain_matches_numpy(rng):
    arm = icub_left_arm()
    x = ca.SX.sym("q", 7)
    f = ca.Function("p", [x], [chain_of(arm).position(x)])
    for q in rng.uniform(arm.q_min, arm.q_max, (5, 7)):
        np.testing.assert_allclose(np.array(f(q)).ravel(), arm.position(q), atol=1e-12)


@pytest.mark.parametrize("name", [*ARMS, "mixed", "panda"])
def test_one_configuration_straight_line_is_the_batch(name, mixed, rng):
    """SerialChain.kinematics_one (the product traced into straight-line Python) against the batched product, on
    the built-in arms, a chain with a prismatic joint and oblique axes, and the Panda's URDF chain."""
    if name == "panda":
        chain = chain_of(arm_for(load_config(ROOT / "configs" / "panda_joint.toml")))
    else:
        chain = mixed if name == "mixed" else chain_of(ARMS[name]())
    Q = rng.uniform(-2.5, 2.5, (50, chain.n_joints))
    p, J = (np.array(v) for v in zip(*(chain.kinematics_one(q.tolist()) for q in Q)))
    np.testing.assert_allclose(p, chain.position(Q), rtol=0, atol=1e-15)
    np.testing.assert_allclose(J, chain.jacob0(Q), rtol=0, atol=1e-15)
    assert chain.kinematics_one is chain.kinematics_one  # compiled once per chain


def test_trailing_joints_do_not_move_the_tool(rng):
    wrist = chain_of(icub_left_arm("wrist"))
    assert (wrist.n, wrist.n_joints) == (5, 7)
    q = rng.uniform(-1, 1, 7)
    np.testing.assert_array_equal(wrist.jacob0(q)[:, 5:], 0.0)
    np.testing.assert_allclose(wrist.position(q), wrist.position(np.r_[q[:5], 0.0, 0.0]), atol=0)


def test_refuses_malformed_chains_and_inputs(mixed):
    with pytest.raises(ValueError, match="kinds"):
        SerialChain(origins=np.eye(4)[None], kinds=("spherical",), axes=np.array([[0, 0, 1.0]]))
    with pytest.raises(ValueError, match="unit"):
        SerialChain(origins=np.eye(4)[None], kinds=("revolute",), axes=np.array([[0, 0, 2.0]]))
    with pytest.raises(ValueError, match=r"\(1, 4, 4\)"):
        SerialChain(origins=np.eye(4), kinds=("revolute",), axes=np.array([[0, 0, 1.0]]))
    with pytest.raises(ValueError, match="q has 3 entries, the chain 4"):
        mixed.fkine(np.zeros(3))
    with pytest.raises(TypeError, match="no serial chain"):
        chain_of(object())
