"""JAX's persistent compilation cache for training runs.

A training run compiles its step function, the on-policy closed loops and the selection's scoring once for
each structure of phase (phases of one structure share them within a run: :func:`rhnc.training.trainer.train`),
about 90 s on the iCub joint task on 2 cores. With the cache on, every later run of the same task, or a phase of
a structure compiled before, loads the compiled program instead (measured: a 50-step phase after the shipped
iCub phases, 139 s cold, 48 s from the cache). The programs are the same, so are the results.

:func:`enable` is called by :func:`rhnc.training.trainer.train`: the cache is ``~/.cache/rhnc/jax`` (or
``$RHNC_JAX_CACHE``), unless JAX's own ``JAX_COMPILATION_CACHE_DIR`` / ``jax_compilation_cache_dir`` is set
(then that one is used) or ``RHNC_JAX_CACHE=off``.
"""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path

import jax

__all__ = ["DEFAULT", "MAX_BYTES", "enable"]

DEFAULT = Path.home() / ".cache" / "rhnc" / "jax"
MAX_BYTES = 2 * 1024**3  # least recently used entries go beyond this (the iCub joint task's run writes 18 MB)


def enable() -> Path | None:
    """Point JAX's persistent compilation cache at rhnc's directory (module docstring); the directory in use, or
    ``None`` when turned off. Takes effect if called before the process's first compilation (JAX reads the
    setting once); later it changes nothing."""
    choice = os.environ.get("RHNC_JAX_CACHE", "")
    if choice.lower() == "off":
        return None
    own = jax.config.jax_compilation_cache_dir  # type: ignore[attr-defined]  # a flag the stubs do not list
    if own:  # the user's own JAX setting wins
        return Path(own)
    path = Path(choice) if choice else DEFAULT
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    if importlib.util.find_spec("filelock") is not None:
        # a bounded cache: JAX then locks each read and write, so that parallel trainings (a Ray sweep's
        # workers, which bring filelock) never read an entry another is writing
        jax.config.update("jax_compilation_cache_max_size", MAX_BYTES)
    return path
