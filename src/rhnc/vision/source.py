"""A simulated camera as the closed loop's target measurement source: rendered frames at the camera's rate,
detections delivered late through a queue.

:class:`CameraSource` is a :class:`~rhnc.vision.frames.FrameSource` (the frames' timing and the queue) that
renders each frame (the arm and the ball, interpolated between control instants) and detects the ball
(:func:`rhnc.vision.detect.detect`); a frame in which the ball is not seen delivers nothing.

Occlusion: a ball on the hand is hidden by the hand whenever tracking is good (the hand covers it in the
eyes' view), so the ball is drawn ``ball_offset`` metres from the tracked point, towards the cameras (one
fixed direction, from the workspace centre to the midpoint of the cameras' optical centres), and each
detection has that offset taken off: the hand follows a point just behind the ball. With
``ball_offset = 0`` the hand tracks the ball itself and loses sight of it when it catches up.
"""

from __future__ import annotations

import time

import numpy as np

from rhnc.vision.camera import StereoRig
from rhnc.vision.detect import BallDetector, Detection, detect
from rhnc.vision.frames import Arrival, FrameSource, rig_for, source_settings
from rhnc.vision.render import Scene

__all__ = ["BALL_COLORS", "Arrival", "CameraSource", "camera_source", "rig_for", "source_settings"]

# name: (RGBA of the rendered ball, OpenCV HSV range of the detector: hue 0-179, saturation, value 0-255)
BALL_COLORS = {
    "orange": ((0.9, 0.2, 0.05, 1.0), (0, 120, 80), (10, 255, 255)),  # hue 11 deg, clear of red's wrap at 0
    "green": ((0.1, 0.8, 0.15, 1.0), (50, 120, 80), (75, 255, 255)),  # hue 124 deg
    "blue": ((0.1, 0.3, 0.9, 1.0), (100, 120, 80), (125, 255, 255)),  # hue 225 deg
}


class CameraSource(FrameSource):
    """A stereo rig watching a ball that moves with the target, as a measurement source of the loop.

    Parameters
    ----------
    scene
        The rendered scene (:class:`~rhnc.vision.render.Scene`, the rig's cameras in it).
    rig
        The stereo rig (the scene's cameras).
    nc
        Task-space dimension (2: the planar arm, whose targets lie in its ``z = 0`` plane).
    camera_rate, latency
        Frames per second [Hz] and capture-to-arrival latency [s].
    offset
        The ball's centre less the tracked point ``(3,)`` [m], base frame.
    detector
        The detector's settings.
    keep_images
        Keep the left image of the latest frame (:attr:`image`), for an animation.
    occlusion
        ``(start, end)`` [s]: frames captured in this interval do not show the ball (something passes in front
        of the cameras).
    truth
        Also record each frame's ground truth of visibility (:attr:`visible`: the smaller of the two
        cameras' visible fractions of the ball, :meth:`~rhnc.vision.render.Scene.visible_fraction`; two more
        renders per camera) and whether it was detected (:attr:`detected`).
    """

    def __init__(
        self,
        scene: Scene,
        rig: StereoRig,
        nc: int,
        *,
        camera_rate: float = 30.0,
        latency: float = 0.05,
        offset=None,
        detector: BallDetector | None = None,
        keep_images: bool = False,
        occlusion: tuple[float, float] | None = None,
        truth: bool = False,
    ):
        super().__init__(rig, nc, camera_rate=camera_rate, latency=latency, offset=offset, occlusion=occlusion)
        self.scene = scene
        self.detector = detector or BallDetector()
        self.keep_images, self.truth = keep_images, truth
        self.visible: list[float] = []  # per frame (truth): the ball's visible fraction, the smaller camera's
        self.detected: list[bool] = []  # per frame (truth): whether it was detected
        self.image: np.ndarray | None = None  # the left camera's latest frame (keep_images)
        self.last_detection: Detection | None = None  # of the latest frame (None: not seen)

    def _frame(self, t_capture: float, q: np.ndarray, target: np.ndarray) -> None:
        """Render and detect the frame of ``t_capture`` (arm at ``q``, tracked point at ``target``), queue it."""
        ball = np.zeros(3)
        ball[: self.nc] = target
        tic = time.perf_counter()
        self.scene.set_state(q, ball + self.offset)
        shown = self.shown(t_capture)
        images = [self.scene.render(c, ball=shown) for c in self.rig.cameras]
        toc = time.perf_counter()
        d = detect(self.rig, images, t_capture, self.scene.ball_radius, self.detector)
        self.render_s.append(toc - tic)
        self.detect_s.append(time.perf_counter() - toc)
        self.frames += 1
        self.last_detection = d
        if self.keep_images:
            self.image = images[0]
        if self.truth:
            self.visible.append(min(self.scene.visible_fraction(c) for c in self.rig.cameras) if shown else 0.0)
            self.detected.append(d is not None)
        if d is not None:
            self.seen += 1
            cov = d.covariance[: self.nc, : self.nc]
            std = float(np.sqrt(np.linalg.eigvalsh(cov)[-1]))
            p = (d.position - self.offset)[: self.nc]
            self.queue.append(Arrival(p, std, t_capture, t_capture + self.latency, cov))

    def close(self) -> None:
        """Free the renderer."""
        self.scene.close()


def camera_source(cfg, arm, *, keep_images: bool = False, truth: bool = False) -> CameraSource:
    """The :class:`CameraSource` of a task's ``[vision]`` section (its rig, rate, latency, ball, occlusion);
    ``keep_images`` and ``truth`` as for :class:`CameraSource`."""
    v = cfg.vision
    rig = rig_for(arm, v.rig)
    rgba, low, high = BALL_COLORS[v.ball_color]
    scene = Scene(arm, rig, ball_radius=v.ball_radius, ball_rgba=rgba)
    return CameraSource(
        scene,
        rig,
        arm.nc,
        detector=BallDetector(hsv_low=low, hsv_high=high),
        keep_images=keep_images,
        truth=truth,
        **source_settings(v, arm, rig),
    )
