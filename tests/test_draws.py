"""What a training run draws once from its seed (rhnc.training.draws): the same draws for the same seed, other
ones for another, and the reference cost the pseudo-inverse law's mean closed-loop cost on the validation set
(rolled out here by the generic NumPy rollout, not the problem's own)."""

import jax
import numpy as np
import pytest

from rhnc.analysis.bench.loops import PinvLaw
from rhnc.config import load_config, with_overrides
from rhnc.problems.factory import problem_for
from rhnc.problems.rollout import rollout
from rhnc.training.draws import draws

CONFIGS = __import__("pathlib").Path(__file__).resolve().parents[1] / "configs"


@pytest.fixture(scope="module")
def joint():
    cfg = with_overrides(load_config(CONFIGS / "planar_joint.toml"), {"train.validation": 16})
    return cfg, problem_for(cfg)


def test_the_seed_fixes_the_draws(joint):
    cfg, problem = joint
    a, b = draws(problem, cfg.train), draws(problem, cfg.train)
    other = draws(problem, with_overrides(cfg, {"train.seed": cfg.train.seed + 1}).train)
    np.testing.assert_array_equal(np.asarray(a.x_val), np.asarray(b.x_val))
    np.testing.assert_array_equal(a.scale, b.scale)
    assert np.asarray(a.x_val).shape == (16, problem.n) and np.all(np.isfinite(a.scale))
    assert not np.allclose(np.asarray(a.x_val), np.asarray(other.x_val))
    np.testing.assert_array_equal(np.asarray(a.k_probe), np.asarray(jax.random.fold_in(a.key, 7)))


def test_the_reference_is_the_laws_mean_cost(joint):
    cfg, problem = joint
    d = draws(problem, cfg.train)
    law = PinvLaw(problem)
    xs, us = rollout(problem.step, lambda t, x: law(x), np.asarray(d.x_val, dtype=float), problem.horizon)
    assert d.reference == pytest.approx(float(np.mean(problem.rollout_cost(xs, us))), rel=1e-6)
