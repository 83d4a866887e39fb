"""The embedded MPC peers: the condensed QP against the Riccati optimum, and each compiled peer (DAQP, OSQP,
TinyMPC) against it where the bound does not bind, against bounded least squares (SciPy's BVLS) where it does,
and the generated ``mu_0`` in the same harness against the NumPy runtime.

The peers are benchmark code (``benchmarks/peers/``). Building them downloads the DAQP and TinyMPC source
distributions from PyPI once and compiles them (about 3.5 minutes on 2 busy cores, then cached in
``~/.cache/rhnc/peers``); it needs gcc and g++, and a failure says what is missing. The tests that build them are
``slow`` (``make test-all``); the QP formulation tests run in ``make test``."""

import sys

import numpy as np
import pytest

from conftest import PLANAR, ROOT
from rhnc.baselines.lq import lq_from_problem, riccati
from rhnc.config import load_config, with_overrides
from rhnc.policy.runtime import load
from rhnc.problems.cartesian import build_problem

sys.path.insert(0, str(ROOT / "benchmarks"))
from peers import embedded  # noqa: E402


@pytest.fixture(scope="module")
def problem():
    """The linear-quadratic variant of the planar task with its box |u_j| <= 3 m/s^2."""
    return build_problem(with_overrides(load_config(PLANAR), embedded.LQ_VARIANT))


def _free_states(problem, rng, count):
    """Consecutive states of a smooth motion, small enough that no optimal command reaches the bound."""
    t = np.arange(count) * problem.dt
    X = np.stack(
        [
            0.02 * np.sin(2.0 * t),
            0.015 * np.cos(2.6 * t),
            0.04 * np.cos(2.0 * t),
            -0.039 * np.sin(2.6 * t),
            -0.08 * np.sin(2.0 * t),
            -0.1 * np.cos(2.6 * t),
        ],
        axis=1,
    )
    return 0.25 * (X + 0.002 * rng.normal(size=X.shape))[:, : problem.n]


def test_condensed_qp_minimiser_is_the_riccati_optimum(problem, rng):
    H, F = embedded.condensed_qp(problem)
    lq = lq_from_problem(problem)
    np.testing.assert_allclose(H, H.T, atol=1e-14)
    assert np.linalg.eigvalsh(H).min() > 0
    for x0 in rng.uniform(-0.01, 0.01, (5, problem.n)):
        _, us = lq.rollout(x0)
        np.testing.assert_allclose(-np.linalg.solve(H, F @ x0), us.ravel(), rtol=1e-7, atol=1e-10)
        # the box does not bind here: the bounded least-squares optimum is the same
        np.testing.assert_allclose(embedded.box_qp_optimum(problem, x0), us, rtol=1e-7, atol=1e-10)


def test_box_optimum_satisfies_the_kkt_conditions(problem):
    x0 = np.array([0.12, -0.08, 0.3, 0.1, 0.5, 0.0])[: problem.n]  # far off: the first commands saturate
    U = embedded.box_qp_optimum(problem, x0).ravel()
    H, F = embedded.condensed_qp(problem)
    g, b = H @ U + F @ x0, problem.u_max
    upper, lower = np.isclose(U, b), np.isclose(U, -b)
    assert upper.sum() + lower.sum() >= 2
    assert np.all(g[upper] <= 1e-9) and np.all(g[lower] >= -1e-9)  # multipliers of the right sign
    np.testing.assert_allclose(g[~(upper | lower)], 0.0, atol=1e-9)


@pytest.fixture(scope="module")
def harness(problem, small_controller_file, tmp_path_factory):
    ctrl = load(small_controller_file)
    return embedded.build_harness(problem, tmp_path_factory.mktemp("peers"), controller=ctrl), ctrl


@pytest.mark.slow
def test_peers_equal_the_riccati_optimum_where_the_bound_does_not_bind(problem, harness, rng):
    exe, _ = harness
    X = _free_states(problem, rng, 200)
    runs, meta = embedded.run_harness(exe, X, repeat=1)
    lq = lq_from_problem(problem)
    u_opt = -X @ lq.K[0].T
    assert np.abs(u_opt).max() < 0.9 * problem.u_max
    for name in ("daqp", "osqp"):
        assert np.all(runs[name].iterations > 0), name
        np.testing.assert_allclose(runs[name].u, u_opt, atol=1e-5 * problem.u_max, err_msg=name)
    # TinyMPC solves the problem with its own terminal weight: equal to that problem's Riccati optimum
    settings = embedded.PeerSettings()
    Qf = embedded.tinympc_terminal_weight(meta["tinympc_terminal"], settings.tinympc_rho, problem.r)
    tiny = riccati(problem.A, -problem.B, problem.r * np.eye(problem.m), np.diag(problem.q), Qf, problem.horizon)
    assert np.all(runs["tinympc"].iterations > 0)
    np.testing.assert_allclose(runs["tinympc"].u, -X @ tiny.K[0].T, atol=2e-4 * problem.u_max)


@pytest.mark.slow
def test_active_set_and_admm_peers_equal_the_bounded_optimum_where_it_binds(problem, harness):
    exe, _ = harness
    t = np.arange(40) * problem.dt
    X = np.stack([0.1 * np.exp(-t), -0.06 * np.exp(-t), 0.2 + 0 * t, 0.1 + 0 * t, 0 * t, 0 * t], axis=1)[
        :, : problem.n
    ]  # saturating
    runs, _ = embedded.run_harness(exe, X, repeat=1)
    u_opt = np.array([embedded.box_qp_optimum(problem, x)[0] for x in X])
    assert np.sum(np.isclose(np.abs(u_opt), problem.u_max)) > 10
    for name in ("daqp", "osqp"):
        assert np.all(np.abs(runs[name].u) <= problem.u_max * (1 + 1e-9)), name
        np.testing.assert_allclose(runs[name].u, u_opt, atol=1e-4 * problem.u_max, err_msg=name)
    assert np.all(np.abs(runs["tinympc"].u) <= problem.u_max * (1 + 1e-9))


@pytest.mark.slow
def test_mu0_in_the_harness_equals_the_numpy_runtime(problem, harness, rng):
    exe, ctrl = harness
    X = _free_states(problem, rng, 50)
    runs, _ = embedded.run_harness(exe, X, repeat=2)
    np.testing.assert_allclose(runs["mu0"].u, ctrl.control(X), rtol=1e-12, atol=1e-14)
    assert runs["timer"].times_ns.shape == (2, 50)
