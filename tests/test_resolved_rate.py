"""Resolved-rate control: DLS bounds, null-space motion, speed scaling, constraints over long random runs."""

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from rhnc.arms import icub_left_arm, planar_arm
from rhnc.arms.resolved_rate import (
    BOUND_TOL,
    JointConstraints,
    constraint_velocity_bounds,
    dls_pinv,
    joint_velocity_bounds,
    resolved_rate,
    secondary_velocity,
)
from rhnc.plants.kinematic import KinematicPlant

DAMPING = 0.02


def test_dls_is_the_pseudo_inverse_away_from_singularities(rng):
    J = icub_left_arm().jacob0(icub_left_arm().q_home)
    assert np.linalg.svd(J, compute_uv=False).min() > 2 * DAMPING
    np.testing.assert_allclose(dls_pinv(J, DAMPING), np.linalg.pinv(J), atol=1e-12)


def test_dls_bounded_at_exact_singularities(rng):
    # Exactly singular Jacobians: the planar arm stretched out and folded, the iCub wrist with the elbow straight.
    arm, wrist = planar_arm(), icub_left_arm("wrist")

    def wrist_at(elbow):
        return wrist.jacob0(np.array([-0.3, 0.5, 0.2, elbow, 0.0, 0.0, 0.0]))

    # The elbow angle (near 0, the link offsets shift it) where the wrist loses its radial motion.
    elbow = minimize_scalar(
        lambda e: np.linalg.svd(wrist_at(e), compute_uv=False)[-1],
        bounds=(-0.3, 0.3),
        method="bounded",
        options={"xatol": 1e-13},
    ).x
    Js = [arm.jacob0(np.array([0.4, 0.0])), arm.jacob0(np.array([0.4, np.pi])), wrist_at(elbow)]
    for _ in range(20):  # and random rank-deficient ones, with singular values near the damping threshold
        U, _, Vt = np.linalg.svd(rng.normal(size=(3, 7)))
        s = np.array([1.0, rng.uniform(0, 3 * DAMPING), 0.0])
        Js.append((U * s) @ Vt[:3])
    assert all(np.linalg.svd(J, compute_uv=False)[-1] < 1e-10 for J in Js)
    for J in Js:
        # Closed form: with lambda^2 = d^2 - s^2/4 below eps = 2d, s/(s^2+lambda^2) peaks at 1/(sqrt(3) d).
        assert np.linalg.norm(dls_pinv(J, DAMPING), 2) <= 1.0 / (np.sqrt(3.0) * DAMPING) + 1e-9
        qd = resolved_rate(
            J, rng.normal(size=J.shape[0]), np.full(J.shape[1], -np.inf), np.full(J.shape[1], np.inf), damping=DAMPING
        )
        assert np.all(np.isfinite(qd))
    # Along the lost direction of an exact singularity the command gives no joint motion at all.
    J = Js[0]
    U, s, _ = np.linalg.svd(J)
    np.testing.assert_allclose(dls_pinv(J, DAMPING) @ U[:, -1], 0.0, atol=1e-12)


@pytest.mark.parametrize("ee", ["palm", "wrist"])
def test_null_space_motion_leaves_the_end_effector_still(ee, rng):
    arm = icub_left_arm(ee)
    cons = JointConstraints.of_arm(arm)
    q, p0, h = arm.q_home.copy(), arm.position(arm.q_home), 1e-3
    free = np.full(7, np.inf)
    for _ in range(1000):  # 1 s of pure null-space motion towards a random posture
        J = arm.jacob0(q)
        qd = resolved_rate(J, np.zeros(3), -free, free, qd_null=secondary_velocity(q, cons, arm.q_home + 0.3))
        np.testing.assert_allclose(J @ qd, 0.0, atol=1e-12)
        q = q + h * qd
    assert np.linalg.norm(q - arm.q_home) > 0.1  # the joints moved ...
    assert np.linalg.norm(arm.position(q) - p0) < 5e-4  # ... the end effector only by the second-order drift


def test_speed_limit_scales_the_whole_command(rng):
    arm = icub_left_arm()
    J = arm.jacob0(arm.q_home)
    free = np.full(7, np.inf)
    xdot = np.array([2.0, -1.0, 0.5])
    full = resolved_rate(J, xdot, -free, free)
    slow = resolved_rate(J, xdot, -free, free, speed_max=0.5)
    assert np.max(np.abs(slow)) == pytest.approx(0.5)
    np.testing.assert_allclose(slow / np.linalg.norm(slow), full / np.linalg.norm(full), atol=1e-12)
    np.testing.assert_allclose(J @ slow / np.linalg.norm(J @ slow), xdot / np.linalg.norm(xdot), atol=1e-9)


def test_planar_without_active_bounds_is_plain_dls(rng):
    arm = planar_arm()
    q = arm.q_home
    lo, hi = joint_velocity_bounds(q, np.zeros(2), np.zeros(2), arm.q_min, arm.q_max, 0.02, 0.02, 0.0, 3.0)
    xdot = np.array([0.05, -0.02])
    np.testing.assert_allclose(
        resolved_rate(arm.jacob0(q), xdot, lo, hi), np.linalg.solve(arm.jacob0(q), xdot), atol=1e-12
    )


def test_held_joint_is_compensated_by_the_others():
    arm = icub_left_arm()
    q = arm.q_home
    J = arm.jacob0(q)
    lo, hi = np.full(7, -np.inf), np.full(7, np.inf)
    xdot = np.array([0.1, 0.05, -0.05])
    qd = resolved_rate(J, xdot, lo, hi)
    # Hold the fastest joint whose loss leaves the others well conditioned (no damping needed).
    ok = [np.linalg.svd(np.delete(J, i, 1), compute_uv=False)[-1] > 2 * DAMPING for i in range(7)]
    j = int(np.argmax(np.where(ok, np.abs(qd), -1.0)))
    hi[j], lo[j] = 0.2 * abs(qd[j]), -0.2 * abs(qd[j])
    held = resolved_rate(J, xdot, lo, hi)
    assert lo[j] - 1e-12 <= held[j] <= hi[j] + 1e-12
    np.testing.assert_allclose(J @ held, xdot, atol=1e-10)  # redundancy keeps the Cartesian motion exact


def test_secondary_velocity_pushes_away_from_a_near_bound():
    arm = icub_left_arm()
    cons = JointConstraints.of_arm(arm)
    q = 0.5 * (arm.q_min + arm.q_max)  # every constraint more than the 15 deg zone away ...
    q[3] = arm.q_max[3] - np.radians(2.0)  # ... but the elbow, near its upper limit
    v = secondary_velocity(q, cons, q, posture_gain=0.0, limit_gain=1.0)
    assert v[3] < -0.8 and np.all(np.abs(np.delete(v, 3)) < 1e-12)


@pytest.mark.parametrize("tau, delay", [(0.02, 0), (0.05, 2)])
def test_limits_and_cable_constraints_hold_over_long_random_runs(tau, delay, rng):
    arm = icub_left_arm()
    cons = JointConstraints.of_arm(arm)
    dt, margin, speed = 0.01, np.radians(1.0), 2.0
    plant = KinematicPlant(arm, dt, tau, delay)
    plant.reset(arm.q_home)
    worst, top, near_joint, near_cable = 0.0, 0.0, np.inf, np.inf
    xdot = np.zeros(3)
    for k in range(6000):  # 60 s of random Cartesian velocity commands that keep pushing outwards
        if k % 50 == 0:
            xdot = rng.normal(scale=0.4, size=3)
        q, qd = plant.q, plant.qd
        lo, hi = constraint_velocity_bounds(q, qd, plant.in_flight(), cons, dt, tau, margin)
        cmd = resolved_rate(
            arm.jacob0(q), xdot, lo, hi, G=cons.G, speed_max=speed, qd_null=secondary_velocity(q, cons, arm.q_home)
        )
        plant.step(cmd)
        worst = max(worst, cons.violation(plant.q).max())
        top = max(top, np.max(np.abs(cmd)))
        g = cons.G @ plant.q
        slack = np.minimum(g - cons.lo, cons.hi - g) / np.linalg.norm(cons.G, axis=1)
        near_joint, near_cable = min(near_joint, slack[:7].min()), min(near_cable, slack[7:].min())
    assert plant.violations == 0 and worst == 0.0
    assert top <= speed + 1e-12
    assert near_joint < np.radians(1.5) and near_cable < np.radians(3.0)  # the runs did press on the bounds


def test_scaling_into_the_bounds_is_continuous_at_a_bound_of_zero():
    """A coupled row's upper bound swept over [-1e-15, 1e-15] (zero to rounding: a joint resting at its limit):
    the command changes by rounding only. Before BOUND_TOL the final scaling divided by the bound itself, so
    as it crossed 0, or as G qd (its row held at the bound) came out 1e-17 above it, the whole command was
    scaled by 0 or by bound / (G qd) instead of 1: jumps of up to 1.7 rad/s in these cases. Each row is still
    met to within BOUND_TOL."""
    rng = np.random.default_rng(0)
    worst = 0.0
    for _ in range(100):
        n = 4
        J = rng.normal(size=(2, n))
        G = np.vstack([np.eye(n), rng.normal(size=(2, n))])
        x = rng.normal(size=2)
        lo = -np.abs(rng.normal(size=len(G))) - 0.5
        hi = np.abs(rng.normal(size=len(G))) + 0.5
        outs = []
        for h in np.linspace(-1e-15, 1e-15, 41):
            hi[n] = h
            qd = resolved_rate(J, x, lo, hi, G=G)
            g = G @ qd  # each row met to within BOUND_TOL (and rounding)
            assert np.all(g <= np.maximum(hi, 0.0) + 1.01 * BOUND_TOL) and np.all(
                g >= np.minimum(lo, 0.0) - 1.01 * BOUND_TOL
            )
            outs.append(qd)
        worst = max(worst, float(np.abs(np.diff(outs, axis=0)).max()))
    assert worst < 1e-12, worst
