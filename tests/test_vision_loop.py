"""Visual feedback in the closed loop: a camera rendering the arm's scene at its rate, detections arriving late
through the queue, the estimator folding them in at their capture times; occlusion; the CLI's outputs."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from conftest import require_module
from loop_golden import Riccati
from rhnc.analysis.outputs import write_trajectory
from rhnc.config import load_config, with_overrides
from rhnc.errors import ConfigError
from rhnc.factory import arm_for
from rhnc.online.loop import simulate
from rhnc.online.targets import target_trajectory
from rhnc.problems.factory import problem_for

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
# a slow Lissajous motion: the Riccati law tracks it within a fraction of a millimetre from perfect measurements
SLOW = {"track.duration": 2.5, "track.target_speed": 0.05, "vision.source": "stereo"}


def _camera(cfg, arm, **kwargs):
    """The task's camera, or a failure (never a skip) saying what to install."""
    require_module("mujoco", "physics")
    require_module("cv2", "vision")
    from rhnc.vision.render import RenderError
    from rhnc.vision.source import camera_source

    try:
        return camera_source(cfg, arm, **kwargs)
    except RenderError as err:
        pytest.fail(str(err), pytrace=False)


def _runs(overrides, *, truth=False, plant="kinematic"):
    """``(cfg, perfect-measurement run, vision run, camera)`` of the Riccati law on the iCub Cartesian task."""
    cfg = with_overrides(load_config(CONFIGS / "icub_track.toml"), {**SLOW, "plant.model": plant, **overrides})
    arm = arm_for(cfg)
    ctrl = Riccati(problem_for(cfg, arm))
    target = target_trajectory(cfg, arm)[1]
    camera = _camera(cfg, arm, truth=truth)
    try:
        seen = simulate(ctrl, arm, cfg, target, camera=camera)
    finally:
        camera.close()
    return cfg, simulate(ctrl, arm, cfg, target), seen, camera


@pytest.mark.parametrize("plant", ["kinematic", "mujoco"])
def test_a_closed_loop_with_vision_tracks_a_slow_target_with_honest_latency(plant):
    """At 30 Hz and 50 ms the error after 1 s stays within 1.5 mm of the perfect-measurement run's and under
    3 mm; every detection reaches the estimator no earlier than its latency and at the first control instant
    after (the queue), and is within a millimetre of the true target at its capture time."""
    cfg, perfect, seen, camera = _runs({}, plant=plant)
    m, p = seen.metrics, perfect.metrics
    assert m["rms_error_after_1s_m"] < min(p["rms_error_after_1s_m"] + 1.5e-3, 3e-3), (m, p)
    assert m["detection_rate"] > 0.95 and m["vision_frames"] == int(cfg.track.duration * 30) + 1
    assert m["detection_error_rms_m"] < 1e-3
    v = seen.vision
    got = np.isfinite(v.t_capture)
    ages = seen.t[got] - v.t_capture[got]
    assert np.all(ages >= cfg.vision.latency - 1e-9) and np.all(ages < cfg.vision.latency + cfg.dynamics.dt)
    assert got.sum() >= 0.95 * len(seen.t) * 30 * cfg.dynamics.dt  # about one arrival per frame
    assert m["joint_limit_violations"] == 0


def test_latency_compensation_beats_taking_late_detections_as_current():
    """With 100 ms of latency on a faster target, folding each detection in at its capture time and predicting
    to the control instant tracks better than using it as a measurement of its arrival."""
    faster = {"track.target_speed": 0.15, "vision.latency": 0.1}
    _, _, predicted, _ = _runs(faster)
    _, _, late, _ = _runs({**faster, "vision.compensation": "none"})
    e_pred, e_late = predicted.metrics["rms_error_after_1s_m"], late.metrics["rms_error_after_1s_m"]
    assert e_pred < 0.5 * e_late, (e_pred, e_late)


def test_a_ball_hidden_by_the_hand_is_never_reported_seen():
    """Tracking the ball itself (no offset), the hand hides it in many frames; no frame in which it is hidden
    or mostly hidden in an eye (the truth from segmentation images) is reported seen."""
    _, _, seen, camera = _runs({"vision.ball_offset": 0.0, "track.duration": 2.0}, truth=True)
    visible, detected = np.array(camera.visible), np.array(camera.detected)
    assert (visible < 0.9).sum() >= 10  # the hand does hide the ball
    assert not np.any(detected & (visible < 0.9))
    assert detected[visible == 1.0].mean() > 0.9  # and a fully visible ball is seen


def test_while_the_ball_is_hidden_the_uncertainty_grows_in_the_trajectory_and_the_error_recovers(tmp_path):
    """A 0.5 s occlusion: trajectory.csv shows no detection and a growing estimate std while hidden, the std
    falls back at the first detection after it, and the error is back within 5 mm within 1 s."""
    cfg, _, seen, _ = _runs({"vision.occlusion": [1.0, 0.5], "track.duration": 3.0})
    path = write_trajectory(seen, tmp_path / "trajectory.csv")
    with open(path) as fh:
        rows = list(csv.DictReader(fh))
    t = np.array([float(r["t"]) for r in rows])
    std = np.array([float(r["target_est_std"] or "nan") for r in rows])  # blank before the first detection
    empty = np.array([r["detected_x"] == "" for r in rows])
    lat, dt = cfg.vision.latency, cfg.dynamics.dt
    hidden = (t > 1.0 + lat + dt) & (t < 1.5 + lat - dt)  # rows no detection can reach
    assert empty[hidden].all() and not empty[(t > 1.5 + lat + dt) & (t < 2.0)].all()
    assert np.all(np.diff(std[hidden]) > 0)
    back = np.flatnonzero(~empty & (t > 1.5))[0]
    assert std[back] < 0.5 * std[back - 1]
    m = seen.metrics
    assert m["occlusion_s"] == [1.0, 1.5] and m["recovery_to_5mm_s"] < 1.0, m


def test_vision_settings_are_checked():
    base = load_config(CONFIGS / "icub_track.toml")
    for bad in ({"vision.camera_rate": 0.0}, {"vision.source": "mono"}, {"vision.occlusion": [1.0]}):
        with pytest.raises(ConfigError, match="vision"):
            with_overrides(base, bad)


def test_track_cli_with_vision_writes_detections_and_vision_metrics(small_controller_file, tmp_path):
    """``rhnc track --vision`` on the planar arm: the detections' columns, blank where none arrived, and the
    detection rate and latency in metrics.json."""
    require_module("mujoco", "physics")
    require_module("cv2", "vision")
    from rhnc.cli.main import main

    out = tmp_path / "run"
    argv = ["track", str(small_controller_file), "--vision", "--camera-rate", "20", "--latency", "0.03"]
    assert main([*argv, "--duration", "1", "-o", str(out)]) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["camera_rate_hz"] == 20.0 and m["vision_latency_s"] == 0.03 and m["vision_frames"] == 21
    assert 0.0 <= m["detection_rate"] <= 1.0
    with open(out / "trajectory.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {"detected_x", "detected_y", "t_capture", "target_est_std"} <= set(rows[0])
    assert rows[0]["detected_x"] == ""  # nothing can have arrived at t = 0


def test_a_long_occlusion_holds_the_commanded_target_near_the_last_detection():
    """The ball hidden for 1.5 s on a fast target: the target estimate the controller is given stays within
    the distance the target covers in ``hold_after`` plus the latency of the last detection; without the
    bound (``hold_after`` 60 s) the constant-acceleration filter carries it much farther."""
    hidden = {"vision.occlusion": [1.0, 1.5], "track.duration": 2.6, "track.target_speed": 0.15}
    cfg, _, held, _ = _runs(hidden)
    _, _, free, _ = _runs({**hidden, "vision.hold_after": 60.0})
    v = held.vision
    last = np.flatnonzero(np.isfinite(v.t_capture) & (v.t_capture < 1.0))[-1]  # the last detection before
    t = held.t
    during = (t > t[last]) & (t < 2.5 + cfg.vision.latency)
    speed = np.max(np.linalg.norm(np.diff(held.target, axis=0), axis=1)) / cfg.dynamics.dt
    bound = speed * (cfg.vision.hold_after + cfg.vision.latency + 2 * cfg.dynamics.dt) + 5e-3
    drift = np.linalg.norm(held.target_estimate[during] - v.detected[last], axis=1)
    drift_free = np.linalg.norm(free.target_estimate[during] - v.detected[last], axis=1)
    assert drift.max() < bound, (drift.max(), bound)
    assert drift_free.max() > 2.0 * bound, (drift_free.max(), bound)
    assert held.metrics["joint_limit_violations"] == 0
