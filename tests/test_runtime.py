"""NumPy runtime: against a plain-Python transcription of eq. (7) and against JAX; safety; no JAX import."""

import math
import subprocess
import sys
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rhnc.errors import InputError
from rhnc.policy import runtime
from rhnc.policy.network import INPUT_CLIP
from rhnc.problems.factory import dimensions


@pytest.fixture(scope="module")
def ctrl(small_controller_file):
    return runtime.load(small_controller_file)


def reference(ctrl, x, stage):
    """mu_stage(x) in plain Python floats: the clip, two tanh layers, the bound; zero for a non-finite state."""
    if not all(math.isfinite(v) for v in x):
        return [0.0] * ctrl.m
    W1, b1, W2, b2 = (ctrl.params[k][stage].tolist() for k in ("W1", "b1", "W2", "b2"))
    s = ctrl.scale[stage].tolist()
    z = [
        min(max(si * xi if abs(xi) < 1e300 else math.copysign(math.inf, si * xi), -INPUT_CLIP), INPUT_CLIP)
        for si, xi in zip(s, x)
    ]
    h = [math.tanh(math.fsum(w * zj for w, zj in zip(row, z)) + b) for row, b in zip(W1, b1)]
    return [U * math.tanh(math.fsum(w * hj for w, hj in zip(row, h)) + b) for row, b, U in zip(W2, b2, ctrl.u_max)]


def test_attributes(ctrl, small_trained):
    cfg = small_trained.config
    assert (ctrl.n, ctrl.m, ctrl.stages, ctrl.hidden) == (*dimensions(cfg), cfg.dynamics.horizon, cfg.policy.hidden)
    np.testing.assert_array_equal(ctrl.u_max, np.full(cfg.nc, cfg.bounds.u_max))
    assert ctrl.dt == cfg.dynamics.dt


def test_one_bound_per_component(small_trained, rng):
    """A per-component bound scales each output of the same networks: within it and against plain Python."""
    from dataclasses import replace

    ctrl = runtime.Controller.from_trained(replace(small_trained, u_max=np.array([0.3, 7.0])))
    X = rng.normal(size=(100, ctrl.n)) / ctrl.scale[0] * 10.0
    u = ctrl.control(X)
    assert np.all(np.abs(u) <= ctrl.u_max) and np.abs(u[:, 0]).max() > 0.25 and np.abs(u[:, 1]).max() > 5.0
    np.testing.assert_allclose(u, [reference(ctrl, x, 0) for x in X.tolist()], rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(
        u / ctrl.u_max,
        runtime.Controller.from_trained(small_trained).control(X) / small_trained.u_max,
        rtol=1e-12,
        atol=1e-13,
    )


@pytest.mark.parametrize("stage", [0, 7, -1])
def test_against_plain_python(ctrl, rng, stage):
    stage = stage % ctrl.stages
    X = rng.normal(size=(200, ctrl.n)) / ctrl.scale[stage] * rng.choice([0.1, 1.0, 10.0], size=(200, 1))
    ref = np.array([reference(ctrl, x, stage) for x in X.tolist()])
    batch = ctrl.control(X, stage=stage)
    single = np.array([ctrl.control(x, stage=stage) for x in X])
    np.testing.assert_allclose(batch, ref, rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(single, ref, rtol=1e-12, atol=1e-13)
    assert np.all(np.abs(batch) < ctrl.u_max)


def test_against_jax(ctrl, small_trained, rng):
    import jax
    import jax.numpy as jnp

    from rhnc.policy.network import mlp

    X = rng.normal(size=(64, ctrl.n)) / ctrl.scale[0]
    p = {k: jnp.asarray(np.asarray(small_trained.params[k], np.float64)) for k in ("W1", "b1", "W2", "b2")}
    s = jnp.asarray(np.asarray(small_trained.scale, np.float64))
    for t in (0, ctrl.stages - 1):
        one = jax.jit(jax.vmap(lambda x, t=t: mlp(p["W1"][t], p["b1"][t], p["W2"][t], p["b2"][t], s[t], x, ctrl.u_max)))
        u_jax = np.asarray(one(jnp.asarray(X)))
        np.testing.assert_allclose(ctrl.control(X, stage=t), u_jax, rtol=1e-12, atol=1e-13)


def test_short_path_meets_clip(ctrl):
    """Around the norm where the single-state short path hands over to the clipped one, both agree with eq. (7)."""
    limit = INPUT_CLIP / np.abs(ctrl.scale[0]).max()
    direction = np.eye(ctrl.n)[int(np.argmax(ctrl.scale[0]))]
    for factor in (0.999999, 1.0, 1.000001, 2.0, 1e100):
        x = factor * limit * direction
        np.testing.assert_allclose(ctrl.control(x), reference(ctrl, x.tolist(), 0), rtol=1e-12, atol=1e-13)


def test_non_finite_and_huge_states(ctrl):
    bad = [np.nan, np.inf, -np.inf]
    X = np.zeros((6, ctrl.n))
    X[0, 0], X[1, -1], X[2, 1] = bad
    X[3] = 1e308
    X[4] = -1e308
    X[5] = 5e-324
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # huge states must not warn (overflow is handled by the clip)
        u, ok = ctrl.control(X, return_status=True)
        singles = [ctrl.control(x, return_status=True) for x in X]
    np.testing.assert_array_equal(ok, [False, False, False, True, True, True])
    np.testing.assert_array_equal(u[:3], 0.0)
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= ctrl.u_max)
    for (us, oks), row, ub, okb in zip(singles, X, u, ok):
        assert oks is bool(okb)
        np.testing.assert_allclose(us, ub, rtol=1e-13, atol=1e-14)
        np.testing.assert_allclose(us, reference(ctrl, row.tolist(), 0), rtol=1e-12, atol=1e-13)


def test_residual_controller_is_bounded_on_absurd_states():
    """A residual controller (icub_joint's, random networks): finite, bounded commands, zero only where the state
    is non-finite or the damped-least-squares law has no finite value (an error of 1e308 m overflows it)."""
    import jax

    from conftest import ROOT
    from rhnc.config import load_config
    from rhnc.policy.files import expected_shapes
    from rhnc.policy.network import init_params
    from rhnc.policy.record import Trained
    from rhnc.problems.factory import problem_for

    cfg = load_config(ROOT / "configs" / "icub_joint.toml")
    T, n_in = expected_shapes(cfg)["scale"]
    m = dimensions(cfg)[1]  # the task's bounds, as training writes them: the law clips to those
    params = {k: np.asarray(v) for k, v in init_params(jax.random.PRNGKey(0), T, n_in, m, (8,), "float64").items()}
    ctrl = runtime.Controller.from_trained(
        Trained(config=cfg, params=params, scale=np.ones((T, n_in)), u_max=np.asarray(problem_for(cfg).u_max))
    )
    assert ctrl.residual is not None
    X = np.random.default_rng(0).uniform(-1, 1, (5, ctrl.n))
    X[1], X[2], X[3, 0], X[4] = 1e308, -1e300, np.nan, 1e150
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        u, ok = ctrl.control(X, return_status=True)
        singles = [ctrl.control(x) for x in X]
    np.testing.assert_array_equal(ok, [True, True, True, False, True])
    assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= ctrl.u_max)
    assert np.any(u[0] != 0.0) and np.all(u[3] == 0.0)
    np.testing.assert_allclose(np.array(singles), u, rtol=1e-13, atol=1e-14)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=6, max_size=6))
def test_any_state_gives_a_bounded_command(ctrl, x):
    u, ok = ctrl.control(np.array(x), return_status=True)
    assert ok == all(math.isfinite(v) for v in x)
    assert u.shape == (ctrl.m,) and np.all(np.isfinite(u)) and np.all(np.abs(u) <= ctrl.u_max)
    if not ok:
        assert np.all(u == 0.0)


def test_bad_arguments(ctrl):
    with pytest.raises(InputError, match="stage must be in 0..24"):
        ctrl.control(np.zeros(ctrl.n), stage=ctrl.stages)
    with pytest.raises(InputError, match="stage must be"):
        ctrl.control(np.zeros(ctrl.n), stage=-1)
    for shape in [(ctrl.n + 1,), (3, ctrl.n, 1), (2, ctrl.n - 1), ()]:
        with pytest.raises(InputError, match="state must have shape"):
            ctrl.control(np.zeros(shape))


def test_import_does_not_load_jax(small_controller_file):
    code = (
        "import sys, numpy as np\n"
        "import rhnc.policy.runtime, rhnc.export\n"
        f"c = rhnc.policy.runtime.load({str(small_controller_file)!r})\n"
        "u = c.control(np.zeros(c.n)); U = c.control(np.zeros((3, c.n)))\n"
        "rhnc.export.c.c_sources(c); rhnc.export.json.policy_json(c)\n"
        "loaded = sorted(m for m in sys.modules if m == 'jax' or m.startswith(('jax.', 'jaxlib')))\n"
        "assert not loaded, loaded\n"
        "print('ok', u.shape, U.shape)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["ok", "(2,)", "(3,", "2)"]
