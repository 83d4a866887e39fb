"""The optimisers of train.optimizer (rhnc.training.optimizers): Adam's step, held in its state, is optax's
decaying Adam bit for bit, and phases of different steps compile to one program."""

import jax
import jax.numpy as jnp
import numpy as np
import optax

from rhnc.config import TrainSection
from rhnc.training.optimizers import make_optimizer

PARAMS = {"W": jnp.linspace(-1.0, 1.0, 12, dtype=jnp.float32).reshape(3, 4), "b": jnp.ones(4, jnp.float32)}


def _grads(k: int):
    key = jax.random.PRNGKey(k)
    return {name: jax.random.normal(jax.random.fold_in(key, i), v.shape) for i, (name, v) in enumerate(PARAMS.items())}


def _updates(opt, steps: int):
    params, state, out = PARAMS, opt.init(PARAMS), []
    update = jax.jit(opt.update)
    for k in range(steps):
        u, state = update(_grads(k), state, params)
        params = optax.apply_updates(params, u)
        out.append(u)
    return out


def test_adam_is_optax_decaying_adam_bit_for_bit():
    tc = TrainSection(learning_rate=3e-3, lr_final=0.01)
    ours = _updates(make_optimizer(tc, 20), 20)
    theirs = _updates(optax.adam(optax.exponential_decay(3e-3, 20, 0.01)), 20)
    for a, b in zip(ours, theirs):
        for k in PARAMS:
            np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]))


def test_steps_of_one_length_compile_to_one_program():
    def program(lr: float, steps: int = 300) -> str:
        opt = make_optimizer(TrainSection(learning_rate=lr), steps)
        return jax.jit(opt.update).lower(_grads(0), opt.init(PARAMS), PARAMS).as_text()

    assert program(3e-4) == program(3e-3)
    assert program(3e-4) != program(3e-4, steps=600)  # the decay's length stays a constant of the program
