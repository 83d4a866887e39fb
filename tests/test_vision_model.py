"""The camera model without images (rhnc.vision.model): its detections' timing and noise, and the target
estimates it gives the estimator (the delay-aware training's target bank)."""

from pathlib import Path

import numpy as np
import pytest

from conftest import require_module
from rhnc.config import load_config, with_overrides
from rhnc.errors import ConfigError
from rhnc.factory import arm_for
from rhnc.online.estimate import vision_noise_scale
from rhnc.online.targets import target_trajectory
from rhnc.training.onpolicy import MOTIONS, SEED_OFFSET, target_bank

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
require_module("cv2", "vision")  # the model camera is a CameraSource, whose module imports the detector
from rhnc.vision.model import model_camera, vision_estimates, vision_target_bank  # noqa: E402


@pytest.fixture(scope="module")
def icub():
    cfg = with_overrides(load_config(CONFIGS / "icub_track.toml"), {"vision.source": "stereo"})
    return cfg, arm_for(cfg)


def test_noise_free_model_detections_are_the_target_at_capture_late_by_the_latency(icub):
    """A target moving linearly between control instants: each detection is the target at its capture time
    (frames at n / rate), read at the first control instant at least ``latency`` after it, with the rig's
    covariance; the occlusion's frames deliver nothing."""
    cfg, arm = icub
    cfg = with_overrides(cfg, {"vision.camera_rate": 30.0, "vision.latency": 0.05, "vision.occlusion": [0.5, 0.2]})
    cam = model_camera(cfg, arm, noise=False)
    dt, p0, vel = cfg.dynamics.dt, np.asarray(arm.workspace_center), np.array([0.05, -0.02, 0.03])
    got = []
    for k in range(60):
        for a in cam.observe(k * dt, None, p0 + k * dt * vel):
            got.append((k * dt, a))
    caps = np.array([a.t_capture for _, a in got])
    expected = np.arange(0, 60 * dt - 0.05 + 1e-9, 1 / 30.0)
    expected = expected[(expected < 0.5) | (expected >= 0.7)]
    np.testing.assert_allclose(caps, expected[: len(caps)], atol=1e-12)
    assert len(caps) == len(expected[expected <= 59 * dt - 0.05 + 1e-12])
    for t_read, a in got:
        np.testing.assert_allclose(a.position, p0 + a.t_capture * vel, atol=1e-12)
        assert a.t_capture + 0.05 <= t_read + 1e-12 < a.t_capture + 0.05 + dt
        np.testing.assert_allclose(a.covariance, cam.rig.covariance(a.position + cam.offset, 0.25), rtol=1e-9)
        assert a.std == pytest.approx(np.sqrt(np.linalg.eigvalsh(a.covariance)[-1]))


def test_model_noise_has_the_rigs_covariance(icub):
    """The noise drawn at a fixed point: its sample covariance is the stated one (within sampling error),
    depth several times noisier than lateral."""
    cfg, arm = icub
    cam = model_camera(cfg, arm, seed=3)
    p = np.asarray(arm.workspace_center, float)
    errs = np.array([a.position - p for k in range(3000) for a in cam.observe(k / 30.0, None, p)])
    C = cam.rig.covariance(p + cam.offset, 0.25)
    w, V = np.linalg.eigh(C)
    sample = V.T @ np.cov(errs.T) @ V  # in the covariance's principal frame: diagonal w
    np.testing.assert_allclose(np.diag(sample), w, rtol=0.1)
    assert np.abs(sample - np.diag(np.diag(sample))).max() < 0.1 * w[-1]
    assert np.sqrt(w[-1] / w[0]) > 4.0


@pytest.mark.parametrize("compensation", ["predict", "none"])
def test_estimates_of_a_constant_velocity_target_are_exact_with_compensation(icub, compensation):
    """Noise-free detections of a constant-velocity target through the constant-velocity Kalman filter
    with latency compensation: the estimate at each control instant is the target there (the model is
    exact once converged); without compensation it lags by more than the latency."""
    cfg, arm = icub
    cfg = with_overrides(
        cfg,
        {
            "estimator.kind": "kalman",
            "estimator.accel_std": 3.0,
            "dynamics.predictor": "constant_velocity",
            "vision.process_noise_scale": 1.0,
            "vision.compensation": compensation,
        },
    )
    dt, vel = cfg.dynamics.dt, np.array([0.04, 0.01, -0.02])
    target = np.asarray(arm.workspace_center) + dt * np.arange(200)[:, None] * vel
    p, v, a = vision_estimates(cfg, model_camera(cfg, arm, noise=False), target)
    late = slice(150, None)
    assert not a.any()  # no acceleration in a constant-velocity filter
    np.testing.assert_array_equal(p[0], target[0])  # before the first detection arrives: the first point
    if compensation == "predict":
        np.testing.assert_allclose(v[late], np.broadcast_to(vel, v[late].shape), atol=1e-9)
        np.testing.assert_allclose(p[late], target[late], atol=1e-10)
    else:  # read at the control instants after arrival: stamped late by the latency and the wait for the read
        lag = (target[late] - p[late]) @ vel / (vel @ vel)
        assert lag.mean() > cfg.vision.latency


def test_vision_target_bank_is_the_estimates_projected_reachable(icub):
    """The bank's goals are the reachable points nearest the estimates, its velocities the estimates'."""
    cfg, arm = icub
    trajs = np.asarray(arm.workspace_center) + 0.03 * np.sin(np.linspace(0, 3, 100))[None, :, None] * np.ones((2, 1, 3))
    goals, vels = vision_target_bank(cfg, arm, trajs, seed=5)
    assert goals.shape == vels.shape == (2, 100, 3)
    p, v, _ = vision_estimates(cfg, model_camera(cfg, arm, seed=6), trajs[1])
    np.testing.assert_allclose(vels[1], v, atol=0.0)
    np.testing.assert_allclose(goals[1], np.stack([arm.project_reachable(x) for x in p]), atol=0.0)
    assert np.sqrt(np.mean((goals[1, 30:] - trajs[1, 30:]) ** 2)) > 1e-5  # noisy: not the true motion


def test_vision_training_needs_on_policy_states():
    with pytest.raises(ConfigError, match="onpolicy_fraction"):
        with_overrides(load_config(CONFIGS / "icub_track.toml"), {"vision.training": "camera"})
    cfg = with_overrides(load_config(CONFIGS / "icub_joint.toml"), {"vision.training": "camera"})
    assert cfg.vision.training == "camera"


def test_the_on_policy_bank_with_vision_training_is_the_vision_bank(icub):
    """The training hook: ``vision.training = 'camera'`` makes the on-policy bank the model camera's."""
    cfg = with_overrides(load_config(CONFIGS / "icub_joint.toml"), {"vision.training": "camera"})
    arm = arm_for(cfg)
    goals, vels, truth = target_bank(cfg, arm, 2, 1.0, seed=4)
    off = target_bank(with_overrides(cfg, {"vision.training": "off"}), arm, 2, 1.0, seed=4)
    trajs = [target_trajectory(cfg, arm, kind=MOTIONS[i], duration=1.0, seed=SEED_OFFSET + 4 + i)[1] for i in range(2)]
    g2, v2 = vision_target_bank(cfg, arm, trajs, seed=4 + SEED_OFFSET)
    np.testing.assert_array_equal(goals, g2)
    np.testing.assert_array_equal(vels, v2)
    np.testing.assert_array_equal(truth, off.truth)
    np.testing.assert_array_equal(truth, np.stack(trajs))
    assert goals.shape == off.goals.shape and not np.allclose(goals, off.goals)
    # a bank with its noise given (closed-loop model selection's) stays the perfect measurements'
    np.testing.assert_array_equal(
        target_bank(cfg, arm, 2, 1.0, seed=4, noise=0.0).goals,
        target_bank(with_overrides(cfg, {"vision.training": "off"}), arm, 2, 1.0, seed=4, noise=0.0).goals,
    )


def test_vision_noise_scale_is_auto_by_task_space_unless_given():
    """0 (the default): 0.1 for Cartesian tasks, 1 for joint tasks; a value given is used."""
    cart, joint = (load_config(CONFIGS / f"{t}.toml") for t in ("icub_track", "icub_joint"))
    assert (vision_noise_scale(cart), vision_noise_scale(joint)) == (0.1, 1.0)
    assert vision_noise_scale(with_overrides(joint, {"vision.process_noise_scale": 0.3})) == 0.3
