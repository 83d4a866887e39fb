"""The residual's command on one state (rhnc.policy.residual.ResidualOutput: its straight-line short path) against
the generic NumPy law on a batch (JointProblem.pinv_command), on the iCub (DH) and the Panda (URDF chain).

The two compute the same sums in different orders and solve ``J J^T + lambda^2 I`` differently (a traced
Cholesky, LAPACK's LU), so they agree to rounding amplified by that matrix's conditioning (up to 1e4 near a
singular posture): measured at most 1.2e-12 over 20,000 sampler states, 3e-13 in 99.9% of them.
"""

import jax
import numpy as np
import pytest

from conftest import ROOT
from rhnc.config import load_config, with_overrides
from rhnc.errors import ConfigError
from rhnc.policy.residual import SHORT_PATH_BOUND, ResidualOutput, residual_output
from rhnc.problems.factory import problem_for
from rhnc.problems.joint import REFERENCE_GAIN

TOL = 1e-12  # [rad/s]


@pytest.fixture(scope="module", params=["icub_joint", "panda_joint", "icub_joint tau=0"])
def problem(request):
    name, _, lag = request.param.partition(" ")
    cfg = load_config(ROOT / "configs" / f"{name}.toml")
    return problem_for(with_overrides(cfg, {"plant.servo_tau": 0.0}) if lag else cfg)


@pytest.fixture(scope="module")
def states(problem):
    """500 sampler states (one draw: each new count would compile the sampler again)."""
    return np.array(problem.sample_x0(jax.random.PRNGKey(0), 500), dtype=float)


def _one_by_one(res: ResidualOutput, x: np.ndarray, u_net: np.ndarray) -> np.ndarray:
    return np.array([res(a, b) for a, b in zip(x, u_net)])


@pytest.mark.parametrize(
    "gate, gain, space", [(0.0, 10.0, "all"), (0.01, 10.0, "all"), (0.005, 30.0, "all"), (0.01, 30.0, "task")]
)
def test_one_state_is_the_generic_law_on_sampler_states(problem, states, gate, gain, space, rng):
    res = ResidualOutput(problem, 0.5, gate, gain, space)
    x = states
    u_net = rng.uniform(-1.0, 1.0, (500, problem.nq)) * res.u_max
    batch = res(x, u_net)  # the generic NumPy code
    np.testing.assert_allclose(_one_by_one(res, x, u_net), batch, rtol=0, atol=TOL)
    # and the batch is the law plus the gated residual, clipped (the formula of the module docstring)
    law = problem.pinv_command(x, res.gain, res.damping)
    gated = res.shrink(x) * u_net
    if space == "task":  # only the part that moves the end effector shrinks: J^# J u_net by the pseudo-inverse
        J = problem.arm.jacob0(problem.split(x)[0])
        pinv = np.swapaxes(J, 1, 2) @ np.linalg.inv(J @ np.swapaxes(J, 1, 2) + res.damping**2 * np.eye(problem.nc))
        gated = u_net - (1.0 - res.shrink(x)) * np.einsum("kij,kjl,kl->ki", pinv, J, u_net)
    tol = 1e-15 if space == "all" else 1e-12  # the projection's solve: rounding amplified by its conditioning
    np.testing.assert_allclose(batch, np.clip(law + 0.5 * gated, -res.u_max, res.u_max), atol=tol)
    assert 0.05 < np.mean(np.abs(batch) == res.u_max) < 0.95  # the clip at +-U is met, and not always
    assert res.parameters()["gain"] == gain  # what the exports read
    if gain != 10.0:  # the gain is the law's: another gain commands otherwise on the states it does not clip
        assert np.abs(law - problem.pinv_command(x, 10.0, res.damping)).max() > 1e-3


def test_the_configs_gain_is_the_laws():
    """``policy.residual_gain`` reaches the law (default the pseudo-inverse baseline's REFERENCE_GAIN)."""
    cfg = load_config(ROOT / "configs" / "icub_joint.toml")
    assert residual_output(cfg).gain == REFERENCE_GAIN
    assert residual_output(with_overrides(cfg, {"policy.residual_gain": 30.0})).gain == 30.0


def test_the_deploy_gate_is_the_controllers_not_the_trainings():
    """``policy.deploy_gate``: the controller's output gets a task-space gate of that size (the exports read it),
    the output training optimises none; it needs a residual that has no gate of its own."""
    cfg = with_overrides(load_config(ROOT / "configs" / "icub_joint.toml"), {"policy.deploy_gate": 0.01})
    on, trained = residual_output(cfg), residual_output(cfg, deployed=False)
    assert (on.gate, on.space, on.parameters()["gate"]) == (0.01, "task", 0.01)
    assert trained.gate == 0.0 and trained.gain == on.gain == cfg.policy.residual_gain
    for bad in ({"policy.residual_gate": 0.005}, {"policy.residual": "none"}):
        with pytest.raises(ConfigError, match="deploy_gate"):
            with_overrides(cfg, bad)


def test_one_state_at_the_clips(problem, states):
    """States where each clip binds: the joints on the law's bounds (``q = q_hi``, ``q_lo``, servo velocity
    pushing further), errors the law saturates on, and residuals that take the sum past ``+-U``."""
    res = ResidualOutput(problem, 1.0)
    par = res.parameters()
    x = states[:64]
    q, qd, e, _ = (v if v is None else v.copy() for v in problem.split(x))
    q_hi, q_lo = np.asarray(par["q_hi"]), np.asarray(par["q_lo"])
    q[:16] = q_hi  # on the upper bound: hi = -lag qd / gain_u, exactly 0 when at rest
    q[16:32] = q_lo
    if qd is not None:
        qd[:8], qd[16:24] = 0.0, 0.0
        qd[8:16], qd[24:32] = res.u_max, -res.u_max  # moving out: the bound is behind the joint (lo > hi cut)
    e[32:48] *= 50.0 / np.linalg.norm(e[32:48], axis=1, keepdims=True)  # the law saturates at +-U
    x = problem.state(q, qd, e, problem.split(x)[3])
    u_net = np.tile(res.u_max, (64, 1)) * np.where(np.arange(64)[:, None] % 2, 1.0, -1.0)
    batch = res(x, u_net)
    np.testing.assert_allclose(_one_by_one(res, x, u_net), batch, rtol=0, atol=TOL)
    law = problem.pinv_command(x, res.gain, res.damping)
    np.testing.assert_array_equal(law[:8] <= 0.0, True)  # held at the upper bound: the law cannot push on
    assert np.mean(np.abs(law[32:48]) == res.u_max) > 0.3
    assert np.mean(np.abs(batch[48:]) == res.u_max) > 0.3


def test_one_state_off_the_short_path_is_the_generic_code(problem, states):
    """A non-finite state or network output, and a state too large for the straight-line arithmetic, take the
    generic code: the zero command where the law has no finite value, as the batch gives."""
    res = ResidualOutput(problem, 0.5)
    x = states[:4].copy()
    x[0, 0], x[1, -1], x[2, -4] = np.nan, np.inf, 10.0 * SHORT_PATH_BOUND
    u_net = np.zeros((4, problem.nq))
    u_net[3, 0] = np.inf
    one = _one_by_one(res, x, u_net)
    np.testing.assert_array_equal(one, res(x, u_net))
    np.testing.assert_array_equal(one[[0, 1, 3]], 0.0)
    assert np.all(np.isfinite(one)) and np.all(np.abs(one) <= res.u_max)
