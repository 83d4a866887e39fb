"""One training on several devices: each batch of initial states split across them (``train.devices``).

The stage networks' parameters are replicated; the batch's leading axis is laid
across a one-dimensional device mesh with :func:`jax.lax.with_sharding_constraint`,
so XLA's SPMD partitioner runs each device's share of the rollouts and sums the
gradient across devices. The result is the single-device one up to the order of
floating-point summation. On CPU, ``XLA_FLAGS=--xla_force_host_platform_device_count=N``
(set before JAX starts) makes ``N`` host devices.
"""

from __future__ import annotations

from typing import Callable

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from rhnc.errors import ConfigError

__all__ = ["batch_splitter"]


def batch_splitter(devices: int | str, sizes: dict[str, int]) -> Callable:
    """A function laying a batch ``(N, n)`` across ``devices`` (``"all"``: every device JAX sees); identity for one.

    Parameters
    ----------
    devices
        ``train.devices``.
    sizes
        Batch sizes the training uses, by config field name (``{"batch": 256, "validation": 2048}``);
        each must be a multiple of the device count.

    Raises
    ------
    ConfigError
        If JAX sees fewer devices than asked, or a size is not a multiple of their count.
    """

    available = jax.devices()
    count = len(available) if devices == "all" else int(devices)
    if count > len(available):
        raise ConfigError(
            f"train.devices: {count} asked, but JAX sees {len(available)} {available[0].platform} "
            "device(s) (on CPU, XLA_FLAGS=--xla_force_host_platform_device_count=N makes N)"
        )
    if count == 1:
        return lambda x: x
    for name, size in sizes.items():
        if size % count:
            raise ConfigError(f"train.{name}: must be a multiple of the {count} devices of train.devices, got {size}")
    split = NamedSharding(Mesh(np.array(available[:count]), ("batch",)), PartitionSpec("batch"))
    return lambda x: jax.lax.with_sharding_constraint(x, split)
