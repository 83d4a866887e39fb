"""JAX's persistent compilation cache as training turns it on (rhnc.training.compile_cache): where, when not, and
that a run from the cache trains the same networks."""

import os
import subprocess
import sys

import numpy as np

# a small residual training of the planar joint task: compilations long enough (> 1 s) for JAX to cache them
TRAIN = """
import sys, numpy as np
from rhnc.config import load_config, with_overrides
from rhnc.training import compile_cache
from rhnc.training.trainer import train
cfg = with_overrides(load_config("configs/planar_joint.toml"), {"policy.hidden": [16], "policy.residual": "dls",
    "train.steps": 10, "train.eval_every": 10, "train.batch": 32, "train.validation": 32})
t = train(cfg)
np.savez(sys.argv[1], **t.params)
import jax
print(jax.config.jax_compilation_cache_dir)
"""


def _run(tmp_path, out: str, **env) -> str:
    full = {**os.environ, **env}
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    done = subprocess.run(
        [sys.executable, "-c", TRAIN, str(tmp_path / out)], env=full, cwd=root, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    return done.stdout.strip().splitlines()[-1]


def test_training_fills_the_cache_and_a_cached_run_trains_the_same_networks(tmp_path):
    cache = tmp_path / "cache"
    # every compilation cached, however long it took (JAX's threshold, 1 s, would make the set depend on the load)
    every = {"RHNC_JAX_CACHE": str(cache), "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0"}
    assert _run(tmp_path, "a.npz", **every) == str(cache)
    entries = sorted(p.name for p in cache.iterdir())
    assert any(name.startswith("jit_run-") for name in entries)  # the training step
    assert _run(tmp_path, "b.npz", **every) == str(cache)
    assert sorted(p.name for p in cache.iterdir()) == entries  # every program found: nothing compiled anew
    a, b = np.load(tmp_path / "a.npz"), np.load(tmp_path / "b.npz")
    for k in a.files:
        np.testing.assert_array_equal(a[k], b[k])


def test_off_or_the_users_own_cache(tmp_path):
    assert _run(tmp_path, "c.npz", RHNC_JAX_CACHE="off") == "None"
    own = tmp_path / "own"
    assert _run(tmp_path, "d.npz", RHNC_JAX_CACHE=str(tmp_path / "unused"), JAX_COMPILATION_CACHE_DIR=str(own)) == str(
        own
    )
    assert any(own.iterdir()) and not (tmp_path / "unused").exists()
