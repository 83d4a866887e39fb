"""Visual feedback: the camera model, the rendered scene's ball found by the detector (or reported not seen
when the arm hides it), and the estimators' latency compensation."""

from pathlib import Path

import numpy as np
import pytest

from conftest import require_module
from rhnc.arms import icub_left_arm
from rhnc.config import load_config
from rhnc.factory import arm_for
from rhnc.online.estimate import AlphaBetaFilter, ConstantAccelerationKalman, KalmanFilter
from rhnc.online.targets import circle_target
from rhnc.vision.camera import ICUB_EYE_BASELINE, Camera, StereoRig, fixed_stereo, icub_eyes, look_at

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
BALL = 0.02  # [m]


def _scene(arm, rig, **kwargs):
    """The rendered scene, or a failure (never a skip) saying what to install."""
    require_module("mujoco", "physics")
    require_module("cv2", "vision")
    from rhnc.vision.render import RenderError, Scene

    try:
        return Scene(arm, rig, **kwargs)
    except RenderError as err:
        pytest.fail(str(err), pytrace=False)


@pytest.fixture(scope="module")
def icub():
    arm = icub_left_arm()
    rig = icub_eyes(arm)
    scene = _scene(arm, rig, ball_radius=BALL)
    yield arm, rig, scene
    scene.close()


def test_a_point_projects_to_the_pixel_of_the_intrinsics_and_triangulates_back(rng):
    pose = look_at([0.1, -0.2, 0.5], [0.3, 0.1, 0.0], [0.0, 0.0, -1.0])
    cam = Camera(300.0, 310.0, 161.0, 118.0, 320, 240, pose)
    p = np.array([0.32, 0.05, 0.03])
    x, y, z = pose[:3, :3].T @ (p - pose[:3, 3])  # the point in the camera's frame, by hand
    np.testing.assert_allclose(cam.project(p), [300.0 * x / z + 161.0, 310.0 * y / z + 118.0], rtol=1e-12)
    np.testing.assert_allclose(cam.project(pose[:3, 3] + pose[:3, 2]), [161.0, 118.0], atol=1e-12)  # the axis
    assert np.isnan(cam.project(pose[:3, 3] - pose[:3, 2])).all()  # behind the camera
    right = Camera(300.0, 310.0, 161.0, 118.0, 320, 240, look_at([0.25, -0.25, 0.5], [0.3, 0.1, 0.0], [0, 0, -1]))
    rig = StereoRig(cam, right)
    uv = [c.project(p) for c in rig.cameras]
    np.testing.assert_allclose(rig.triangulate(*uv), p, atol=1e-12)
    # pixel noise: the triangulated points scatter as the first-order covariance says
    std = 0.3
    pts = np.array([rig.triangulate(*(u + rng.normal(0.0, std, 2) for u in uv)) for _ in range(2000)])
    np.testing.assert_allclose(np.cov(pts.T), rig.covariance(p, std), rtol=0.15, atol=1e-10)
    assert np.all(np.abs(pts.mean(0) - p) < 4 * np.sqrt(np.diag(rig.covariance(p, std)) / 2000))


def test_icub_eyes_are_its_baseline_apart_and_fixate_the_workspace():
    arm = icub_left_arm()
    rig = icub_eyes(arm)
    assert rig.baseline == pytest.approx(ICUB_EYE_BASELINE, abs=1e-12)
    assert rig.left.center[1] < rig.right.center[1]  # iCub's y points to its right
    assert rig.left.center[2] > arm.workspace_center[2] + 0.2  # the head is above the arm's workspace
    for cam in rig.cameras:
        np.testing.assert_allclose(cam.project(arm.workspace_center), [cam.cx, cam.cy], atol=1e-9)


def _centre_errors(rig, images, p):
    from rhnc.vision.detect import find_ball

    errors = []
    for cam, image in zip(rig.cameras, images):
        blob = find_ball(image)
        assert blob is not None
        errors.append((np.subtract(blob.uv, cam.project(p)), np.subtract(blob.uv, cam.sphere_image(p, BALL)[0])))
    return errors


@pytest.mark.parametrize("scale", [0.7, 1.0, 1.5, 2.0, 3.0])
def test_detector_finds_the_ball_within_a_pixel_at_several_distances(icub, scale):
    """The ball's centroid is within a pixel of its centre's projection (0.25 px of its image's centre) in
    both eyes, 0.17 to 0.74 m away, and the triangulated point within its stated uncertainty."""
    from rhnc.vision.detect import detect

    arm, rig, scene = icub
    mid = 0.5 * (rig.left.center + rig.right.center)
    p = mid + scale * (arm.workspace_center - mid) + scale * np.array([0.03, 0.04, 0.0])  # clear of the arm
    scene.set_state(arm.q_home, p)
    images = [scene.render(c) for c in rig.cameras]
    for to_centre, to_image_centre in _centre_errors(rig, images, p):
        assert np.linalg.norm(to_centre) < 1.0
        assert np.linalg.norm(to_image_centre) < 0.25
    d = detect(rig, images, 0.5, BALL)
    assert d is not None and d.t_capture == 0.5
    e = d.position - p
    assert e @ np.linalg.solve(d.covariance, e) < 3.0**2


def test_the_panda_pair_sees_the_circle_from_home_and_not_a_ball_behind_the_hand():
    """The assumed placement: from the home posture the pair sees the circle about the workspace centre (as
    the loop draws it: offset towards the cameras) and detects it within 3 mm; a ball behind the hand, as the
    cameras look, is hidden and not seen."""
    from rhnc.vision.detect import detect

    arm = arm_for(load_config(CONFIGS / "panda_track.toml"))
    rig = fixed_stereo(arm)
    scene = _scene(arm, rig, ball_radius=BALL)
    towards = 0.5 * (rig.left.center + rig.right.center) - arm.workspace_center
    towards /= np.linalg.norm(towards)
    try:
        for p in circle_target(arm, 4.0, 0.5)[:-1] + 0.06 * towards:
            scene.set_state(arm.q_home, p)
            assert min(scene.visible_fraction(c) for c in rig.cameras) > 0.99
            d = detect(rig, [scene.render(c) for c in rig.cameras], 0.0, BALL)
            assert d is not None and np.linalg.norm(d.position - p) < 3e-3
        hand = arm.position(arm.q_home)
        scene.set_state(arm.q_home, hand - 0.1 * towards)
        assert min(scene.visible_fraction(c) for c in rig.cameras) < 0.5
        assert detect(rig, [scene.render(c) for c in rig.cameras], 0.0, BALL) is None
    finally:
        scene.close()


def test_a_ball_behind_the_forearm_is_not_seen_and_a_partly_hidden_one_never_misplaced(icub):
    """Moved across behind the forearm (as the left eye sees it): hidden, it is not seen; a detection, when
    there is one, is within its stated uncertainty; clear of the arm it is seen again."""
    from rhnc.vision.detect import detect

    arm, rig, scene = icub
    q = arm.q_home
    elbow, wrist = arm.link_points(q)[-4], arm.link_points(q)[-3]
    middle = 0.5 * (elbow + wrist)
    ray = (middle - rig.left.center) / np.linalg.norm(middle - rig.left.center)
    side = np.cross(ray, wrist - elbow)
    side /= np.linalg.norm(side)
    seen, visible = [], []
    for offset in np.linspace(-0.05, 0.08, 27):
        p = middle + 0.08 * ray + offset * side
        scene.set_state(q, p)
        d = detect(rig, [scene.render(c) for c in rig.cameras], 0.0, BALL)
        seen.append(d is not None)
        visible.append(min(scene.visible_fraction(c) for c in rig.cameras))  # the truth, from segmentation
        if visible[-1] < 0.9:  # hidden or mostly hidden in an eye
            assert d is None
        if d is not None:
            e = d.position - p
            assert e @ np.linalg.solve(d.covariance, e) < 3.0**2
    assert min(visible) == 0.0  # the sweep does pass behind the forearm (in one eye at least)
    assert seen[-1] and seen[-2] and visible[-1] == visible[-2] == 1.0  # clear of the forearm


def test_no_false_detection_on_random_frames(icub, rng):
    """Random arm postures and ball positions: a ball mostly hidden in an eye (the truth from segmentation) is
    never seen, every detection is within its stated uncertainty, and a fully visible ball is seen."""
    from rhnc.vision.detect import detect

    arm, rig, scene = icub
    mid = 0.5 * (rig.left.center + rig.right.center)
    counts = {"visible": 0, "seen when visible": 0}
    for _ in range(40):
        p = mid + rng.uniform(0.6, 2.0) * (arm.workspace_center - mid) + rng.uniform(-0.1, 0.1, 3)
        scene.set_state(rng.uniform(arm.q_min, arm.q_max), p)
        d = detect(rig, [scene.render(c) for c in rig.cameras], 0.0, BALL)
        visible = min(scene.visible_fraction(c) for c in rig.cameras)
        if visible < 0.9:
            assert d is None
        if d is not None:
            e = d.position - p
            assert e @ np.linalg.solve(d.covariance, e) < 3.0**2
        inside = all(c.in_image(c.project(p), 0.15 * c.width) for c in rig.cameras)
        if visible == 1.0 and inside:
            counts["visible"] += 1
            counts["seen when visible"] += d is not None
    assert counts["visible"] >= 10 and counts["seen when visible"] >= 0.9 * counts["visible"]


@pytest.mark.parametrize(
    "make",
    [
        lambda: KalmanFilter(0.01, 0.5, 0.001),
        lambda: ConstantAccelerationKalman(0.01, 2.0, 0.001),
        lambda: AlphaBetaFilter(0.01, 0.5, 0.2),
    ],
)
def test_latency_compensation_predicts_a_constant_velocity_target_to_the_control_instant(make):
    """Measurements at 30 Hz reach the filter 50 ms late; its estimate at each 100 Hz control instant is the
    target's position then, p0 + v t (not the measured one, 50 ms behind), through a 0.5 s gap."""
    f, p0, v = make(), np.array([0.1, -0.2, 0.3]), np.array([0.2, 0.05, -0.1])
    rate, latency, dt = 30.0, 0.05, 0.01
    stamps = np.arange(0.0, 4.0, 1.0 / rate)
    errors = []
    for k in range(400):
        t_now = k * dt
        arrived = stamps[(stamps + latency <= t_now) & (stamps + latency > t_now - dt)]
        arrived = arrived[(arrived < 1.5) | (arrived >= 2.0)]  # nothing seen for 0.5 s
        p, vel = f.update_at(None, None, t_now) if len(arrived) == 0 else (None, None)
        for t_meas in arrived:
            p, vel = f.update_at(p0 + v * t_meas, t_meas, t_now)
        if t_now > 1.0 and p is not None:
            errors.append(np.abs(p - (p0 + v * t_now)).max())
            np.testing.assert_allclose(vel, v, atol=1e-3)
    assert max(errors) < 1e-3 and errors[-1] < 1e-6  # vs |v| latency = 11 mm without compensation


@pytest.mark.parametrize(
    "make", [lambda: KalmanFilter(0.02, 3.0, 0.002), lambda: ConstantAccelerationKalman(0.02, 30.0, 0.001)]
)
def test_update_at_on_the_control_clock_is_update_and_the_covariance_grows_while_unseen(make, rng):
    a, b = make(), make()
    for k in range(50):
        z = rng.normal(size=2)
        np.testing.assert_allclose(a.update(z), b.update_at(z, k * 0.02, k * 0.02), rtol=1e-9, atol=1e-12)
    _, P = b.predict(b.t + 0.3)
    F, Q = b.model(0.3)
    np.testing.assert_allclose(P, F @ b.P @ F.T + Q, rtol=1e-9)
    assert b.predict(b.t + 0.6)[1][0, 0] > P[0, 0] > b.P[0, 0]


def test_alpha_beta_update_at_on_the_control_clock_is_update(rng):
    a, b = AlphaBetaFilter(0.02, 0.5, 0.1), AlphaBetaFilter(0.02, 0.5, 0.1)
    for k in range(50):
        z = rng.normal(size=2)
        np.testing.assert_allclose(a.update(z), b.update_at(z, k * 0.02, k * 0.02), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize(
    "make", [lambda: ConstantAccelerationKalman(0.01, 30.0, 1e-3), lambda: KalmanFilter(0.01, 3.0, 1e-3)]
)
def test_beyond_hold_after_the_prediction_holds_its_position_and_its_uncertainty_keeps_growing(make):
    """An accelerating target seen for 1 s, then unseen: within ``hold_after`` the prediction is the filter's
    own (as without a bound); beyond it the position is the one predicted at ``hold_after``, the velocity and
    acceleration zero, and the covariance the unbounded filter's."""
    free, held = make(), make()
    held.hold_after = 0.2
    for k in range(51):
        t = 0.02 * k
        z = np.array([0.1 * t + 0.5 * t * t, -0.2 * t])
        free.update_at(z, t, t)
        held.update_at(z, t, t)
    t_last = 1.0
    for h in (0.1, 0.2):
        np.testing.assert_array_equal(held.update_at(None, None, t_last + h), free.update_at(None, None, t_last + h))
    p_hold = free.update_at(None, None, t_last + 0.2)[0]
    for h in (0.5, 3.0):
        p, v = held.update_at(None, None, t_last + h)
        np.testing.assert_allclose(p, p_hold, rtol=0, atol=1e-15)
        assert np.all(v == 0.0) and held.held
        assert np.linalg.norm(free.update_at(None, None, t_last + h)[0] - p_hold) > 0.1 * h  # it would drift
        np.testing.assert_array_equal(held.predict(t_last + h)[1], free.predict(t_last + h)[1])
    if isinstance(held, ConstantAccelerationKalman):
        assert np.all(held.acceleration == 0.0) and np.any(free.acceleration != 0.0)
    z = np.array([3.0, 0.0])  # a detection again: the estimate jumps to it (the held prior is very uncertain)
    p, _ = held.update_at(z, t_last + 3.0, t_last + 3.0)
    assert np.linalg.norm(p - z) < 1e-2 and not held.held


def test_alpha_beta_holds_beyond_hold_after():
    f = AlphaBetaFilter(0.02, 0.5, 0.1)
    f.hold_after = 0.1
    for k in range(20):
        f.update_at(np.array([0.02 * k]), 0.02 * k, 0.02 * k)
    p0, v0 = f.update_at(None, None, 0.38 + 0.1)
    p, v = f.update_at(None, None, 0.38 + 2.0)
    np.testing.assert_allclose(p, p0, atol=1e-15)
    assert v0[0] > 0.5 and v[0] == 0.0


def test_a_small_partly_hidden_disc_is_not_seen_on_the_panda_pair(rng):
    """The Panda pair images the ball to discs of 6-8 px radius, where a partly hidden ball's shape is still
    nearly round: random balls beside and behind the hand and postures near home; none under 88 % visible in an
    eye is reported seen (the blob's area against the area expected at the triangulated depth), and a fully
    visible one is."""
    from rhnc.vision.detect import detect

    arm = arm_for(load_config(CONFIGS / "panda_track.toml"))
    rig = fixed_stereo(arm)
    scene = _scene(arm, rig, ball_radius=BALL)
    towards = 0.5 * (rig.left.center + rig.right.center) - arm.workspace_center
    towards /= np.linalg.norm(towards)
    hand = arm.position(arm.q_home)
    partly, full = [], []
    try:
        for _ in range(150):
            side = rng.normal(size=3)
            side -= side @ towards * towards
            p = hand - rng.uniform(0.05, 0.25) * towards + rng.uniform(0.03, 0.09) * side / np.linalg.norm(side)
            scene.set_state(arm.q_home + rng.normal(0.0, 0.1, arm.n_joints), p)
            visible = min(scene.visible_fraction(c) for c in rig.cameras)
            if 0.3 < visible < 0.88 or visible == 1.0:
                seen = detect(rig, [scene.render(c) for c in rig.cameras], 0.0, BALL) is not None
                (full if visible == 1.0 else partly).append(seen)
    finally:
        scene.close()
    assert len(partly) >= 15 and len(full) >= 15, (len(partly), len(full))
    assert not any(partly) and np.mean(full) > 0.95, (sum(partly), np.mean(full))
