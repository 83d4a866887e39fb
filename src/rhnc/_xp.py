"""Pick the array module of the inputs, so kinematics run under NumPy and under JAX."""

from types import ModuleType

import numpy as np


def array_namespace(*arrays: object) -> ModuleType:
    """``jax.numpy`` if any input is a JAX array or tracer, else ``numpy``.

    JAX is imported only when a JAX array is seen, so NumPy callers never load it.
    """
    for a in arrays:
        if type(a).__module__.startswith("jax"):
            import jax.numpy as jnp

            return jnp
    return np
