"""Every built-in arm implements the whole :class:`rhnc.interfaces.Arm`; the problem and runtime fit theirs."""

from pathlib import Path

import jax
import numpy as np
import pytest

from rhnc.arms import icub_left_arm, planar_arm
from rhnc.arms.resolved_rate import JointConstraints
from rhnc.config import load_config
from rhnc.factory import arm_for
from rhnc.interfaces import Arm, IKResult

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
ARMS = {
    "planar": planar_arm,
    "icub_palm": lambda: icub_left_arm("palm"),
    "icub_wrist": lambda: icub_left_arm("wrist"),
    "panda_urdf": lambda: arm_for(load_config(CONFIGS / "panda_track.toml")),
}


@pytest.fixture(params=list(ARMS), scope="module")
def arm(request):
    return ARMS[request.param]()


def test_arm_has_every_member(arm):
    assert isinstance(arm, Arm)
    nq = arm.n_joints
    assert len(arm.joint_names) == nq and all(isinstance(s, str) for s in arm.joint_names)
    for a in (arm.q_min, arm.q_max, arm.q_home, arm.qd_max):
        assert np.shape(a) == (nq,)
    assert np.all(arm.q_min <= arm.q_home) and np.all(arm.q_home <= arm.q_max) and np.all(arm.qd_max > 0)
    if arm.coupled_constraints is not None:
        C, lo, hi = arm.coupled_constraints
        assert C.shape == (len(lo), nq) and np.all(lo < hi)
    assert np.shape(arm.link_points(arm.q_home))[1] in (2, 3)
    T = np.asarray(arm.fkine(arm.q_home))
    assert T.shape == (4, 4)
    np.testing.assert_allclose(T[: arm.nc, 3], arm.position(arm.q_home), atol=1e-12)
    assert np.shape(arm.jacob0(arm.q_home)) == (arm.nc, nq)


def test_ik_reaches_a_reachable_point_and_reports_an_unreachable_one(arm, rng):
    cons = JointConstraints.of_arm(arm)
    for q in np.asarray(arm.sample_joints(jax.random.PRNGKey(3), 5)):
        p = arm.position(q)
        res = arm.ik(p)
        assert isinstance(res, IKResult) and res.success
        assert res.error < 1e-6 and np.linalg.norm(arm.position(res.q) - p) == pytest.approx(res.error, abs=1e-12)
        assert cons.violation(res.q).max() < 1e-9
    far = arm.workspace_center + 10.0 * np.eye(arm.nc)[0]
    res = arm.ik(far)
    assert not res.success and res.error > 9.0
    assert cons.violation(res.q).max() < 1e-9  # the best feasible answer, still within the constraints


def test_sample_joints_is_feasible_and_fills_the_joint_range(arm):
    q = np.asarray(arm.sample_joints(jax.random.PRNGKey(0), 2000))
    assert q.shape == (2000, arm.n_joints)
    assert JointConstraints.of_arm(arm).violation(q).max() < 1e-9
    span = (q.max(0) - q.min(0)) / (arm.q_max - arm.q_min)
    assert span.min() > 0.55  # spread over each joint's range, not stuck at one corner


def test_estimators_meet_their_protocols():
    """Every estimator kind is an Estimator; the constant-acceleration Kalman filter also an AccelerationEstimator,
    and its acceleration follows a target that accelerates."""
    from rhnc.config import EstimatorSection
    from rhnc.interfaces import AccelerationEstimator, Estimator
    from rhnc.online.estimate import make_estimator

    dt = 0.02
    kinds = {kind: make_estimator(EstimatorSection(kind=kind), dt) for kind in ("kalman", "alpha_beta", "kalman_ca")}
    assert all(isinstance(e, Estimator) for e in kinds.values())
    assert [k for k, e in kinds.items() if isinstance(e, AccelerationEstimator)] == ["kalman_ca"]
    ca = kinds["kalman_ca"]
    for k in range(200):
        ca.update(np.array([0.5 * 0.4 * (k * dt) ** 2, 0.0]))
    np.testing.assert_allclose(ca.acceleration, [0.4, 0.0], atol=0.02)
