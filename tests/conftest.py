"""Test setup: JAX strict (float64 available, no silent rank promotion), small fixtures."""

import os
from pathlib import Path

import jax
import numpy as np
import pytest

# JAX's persistent compilation cache (rhnc.training.compile_cache) stays off in the suite, and in the programs it
# starts: parallel workers do not share one cache (tests/test_compile_cache.py turns it on where it checks it)
os.environ.setdefault("RHNC_JAX_CACHE", "off")
jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_rank_promotion", "raise")

from rhnc.config import load_config, with_overrides  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PLANAR = ROOT / "configs" / "planar_track.toml"


def require_module(name: str, extra: str):
    """Import ``name``, or fail (never skip) with how to install it."""
    import importlib

    try:
        return importlib.import_module(name)
    except ImportError:
        pytest.fail(
            f"{name} is needed: pip install 'rhnc[{extra}]' (or make test, which installs .[all])", pytrace=False
        )


def require_program(name: str, package: str) -> str:
    """The path of program ``name``, or fail (never skip) with how to install it."""
    import shutil

    path = shutil.which(name)
    if path is None:
        pytest.fail(f"{name} is needed: apt-get install -y {package}", pytrace=False)
    return path


@pytest.fixture(scope="session")
def planar_cfg():
    """The shipped planar tracking task."""
    return load_config(PLANAR)


@pytest.fixture(scope="session")
def cv_cfg(planar_cfg):
    """The shipped planar task with the constant-velocity predictor and its estimator: the state (e_p, e_v)."""
    return with_overrides(planar_cfg, {"dynamics.predictor": "constant_velocity", "estimator.kind": "kalman"})


@pytest.fixture(scope="session")
def lq_cfg(cv_cfg):
    """The planar task (constant-velocity predictor) made linear-quadratic: quadratic c(u), and a position weight
    (1, the paper's scale) with which the bound U = 20 never binds."""
    return with_overrides(
        cv_cfg,
        {
            "cost.energy": "quadratic",
            "bounds.u_max": 20.0,
            "cost.q_pos": 1.0,
            "train.learning_rate": 0.01,
            "train.eval_every": 50,
            "train.validation": 1024,
        },
    )


@pytest.fixture(scope="session")
def small_trained(planar_cfg):
    """The planar task trained on a small budget (shared by runtime, CLI and closed-loop tests)."""
    from rhnc.training.trainer import train

    return train(with_overrides(planar_cfg, {"train.steps": 300, "train.eval_every": 100, "train.validation": 512}))


@pytest.fixture(scope="session")
def small_controller_file(small_trained, tmp_path_factory):
    from rhnc.policy.files import save_controller

    return save_controller(tmp_path_factory.mktemp("ctrl") / "planar.npz", small_trained, with_optimizer=True)


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


@pytest.fixture(scope="session")
def panda_joint_file(tmp_path_factory):
    """A joint-space Panda controller file (configs/panda_joint.toml) without training: a residual controller
    whose output layers are zero (as training starts them) is exactly the damped-least-squares law."""
    from rhnc.factory import pin_workspace
    from rhnc.policy.files import expected_shapes, save_controller
    from rhnc.policy.network import init_params
    from rhnc.policy.record import Trained
    from rhnc.problems.factory import problem_for
    from rhnc.training.residual import zero_last_layer

    cfg = pin_workspace(load_config(ROOT / "configs" / "panda_joint.toml"))  # the file keeps its target ball
    T, n_in = expected_shapes(cfg)["scale"]
    problem = problem_for(cfg)
    params = zero_last_layer(init_params(jax.random.PRNGKey(0), T, n_in, problem.m, cfg.policy.hidden, "float64"))
    trained = Trained(
        config=cfg,
        params={k: np.asarray(v) for k, v in params.items()},
        scale=np.ones((T, n_in)),
        u_max=np.asarray(problem.u_max),
    )
    return save_controller(tmp_path_factory.mktemp("ctrl") / "panda_joint.npz", trained)
