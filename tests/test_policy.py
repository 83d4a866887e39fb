"""Stage networks: eq. (7), the bound for any input, NumPy and JAX agree."""

import jax
import jax.numpy as jnp
import numpy as np

from rhnc.policy.network import init_params, input_scale, mlp


def test_bound_holds_for_any_input(rng):
    p = {k: np.array(v) for k, v in init_params(jax.random.PRNGKey(0), 3, 4, 2, 16, "float64").items()}
    p["W2"] *= 100.0  # push the output layer into saturation
    x = np.concatenate(
        [
            rng.normal(size=(200, 4)) * 10.0 ** rng.integers(-3, 300, size=(200, 1)),
            np.full((1, 4), 1e308),
            np.full((1, 4), -1e308),
        ]
    )
    u = mlp(p["W1"][0], p["b1"][0], p["W2"][0], p["b2"][0], np.ones(4), x, 2.5)
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 2.5)


def test_numpy_and_jax_agree_and_match_eq7(rng):
    p = {k: np.asarray(v) for k, v in init_params(jax.random.PRNGKey(1), 2, 4, 2, 8, "float64").items()}
    s, x = rng.uniform(0.5, 2, 4), rng.normal(size=(10, 4))
    args = (p["W1"][1], p["b1"][1], p["W2"][1], p["b2"][1], s)
    u_np = mlp(*args, x, 3.0)
    u_jax = np.asarray(jax.vmap(lambda xi: mlp(*(jnp.asarray(a) for a in args), xi, 3.0))(jnp.asarray(x)))
    np.testing.assert_allclose(u_np, u_jax, rtol=1e-12)
    # eq. (7) written out for one sample: sum_i c_ij tanh(k_i . x + k_i0) + b_j, then U tanh
    z = s * x[0]
    hidden = [np.tanh(p["W1"][1][i] @ z + p["b1"][1][i]) for i in range(8)]
    out = [3.0 * np.tanh(sum(p["W2"][1][j, i] * hidden[i] for i in range(8)) + p["b2"][1][j]) for j in range(2)]
    np.testing.assert_allclose(u_np[0], out, rtol=1e-12)


def test_input_scale_is_inverse_std_with_floor(rng):
    states = rng.normal(size=(5000, 4, 3)) * np.array([1.0, 0.5, 1e-9, 0.0])[None, :, None]
    s = input_scale(states, floor=0.05)
    np.testing.assert_allclose(1 / s[0], states[:, 0].std(0), rtol=1e-12)
    np.testing.assert_allclose(1 / s[2], 0.05 * states[:, 0].std(0), rtol=1e-12)  # floored
