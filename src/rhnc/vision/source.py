"""A simulated camera as the closed loop's target measurement source: rendered frames at the camera's rate,
detections delivered late through a queue.

:class:`CameraSource` is what :class:`rhnc.online.loop.Loop` calls once per control instant ``t``
(:meth:`CameraSource.observe`) with the arm's joint angles and the true target position there. It renders
every frame whose capture time ``n / camera_rate`` falls in the control period ending at ``t`` (arm and ball
interpolated linearly between the two control instants: the plant is only sampled there), detects the ball
(:func:`rhnc.vision.detect.detect`) and queues the result to arrive ``latency`` seconds after its capture; it
returns the detections that have arrived by ``t``. A frame in which the ball is not seen delivers nothing.

Occlusion: a ball on the hand is hidden by the hand whenever tracking is good (the hand covers it in the
eyes' view), so the ball is drawn ``ball_offset`` metres from the tracked point, towards the cameras (one
fixed direction, from the workspace centre to the midpoint of the cameras' optical centres), and each
detection has that offset taken off: the hand follows a point just behind the ball. With
``ball_offset = 0`` the hand tracks the ball itself and loses sight of it when it catches up.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from rhnc.errors import InputError
from rhnc.vision.camera import StereoRig, fixed_stereo, icub_eyes
from rhnc.vision.detect import BallDetector, Detection, detect
from rhnc.vision.render import Scene

__all__ = ["BALL_COLORS", "Arrival", "CameraSource", "camera_source", "rig_for"]

# name: (RGBA of the rendered ball, OpenCV HSV range of the detector: hue 0-179, saturation, value 0-255)
BALL_COLORS = {
    "orange": ((0.9, 0.2, 0.05, 1.0), (0, 120, 80), (10, 255, 255)),  # hue 11 deg, clear of red's wrap at 0
    "green": ((0.1, 0.8, 0.15, 1.0), (50, 120, 80), (75, 255, 255)),  # hue 124 deg
    "blue": ((0.1, 0.3, 0.9, 1.0), (100, 120, 80), (125, 255, 255)),  # hue 225 deg
}


@dataclass(frozen=True, eq=False)
class Arrival:
    """A detection as the estimator receives it: the tracked point ``position`` ``(nc,)`` [m] (the ball's
    centre less the offset), a scalar ``std`` [m] (the square root of the largest eigenvalue of the
    detection's covariance: the filters share one covariance over the axes), ``t_capture`` and ``t_arrival`` [s]."""

    position: np.ndarray
    std: float
    t_capture: float
    t_arrival: float


def rig_for(arm, kind: str = "auto") -> StereoRig:
    """The stereo rig ``kind`` (``"auto"``, ``"icub_eyes"``, ``"fixed_stereo"``) of ``arm``."""
    if kind == "auto":
        kind = "icub_eyes" if arm.kind == "icub" else "fixed_stereo"
    if kind == "icub_eyes":
        if arm.kind != "icub":
            raise InputError(f"vision.rig = 'icub_eyes' needs the iCub arm, not {arm.kind!r}")
        return icub_eyes(arm)
    return fixed_stereo(arm)


class CameraSource:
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
        if camera_rate <= 0.0 or latency < 0.0:
            raise InputError(f"camera rate must be > 0 and latency >= 0, got {camera_rate} Hz, {latency} s")
        self.scene, self.rig, self.nc = scene, rig, nc
        self.camera_rate, self.latency = float(camera_rate), float(latency)
        self.offset = np.zeros(3) if offset is None else np.asarray(offset, float)
        self.detector = detector or BallDetector()
        self.keep_images, self.occlusion, self.truth = keep_images, occlusion, truth
        self.visible: list[float] = []  # per frame (truth): the ball's visible fraction, the smaller camera's
        self.detected: list[bool] = []  # per frame (truth): whether it was detected
        self.queue: deque[Arrival] = deque()  # detections in flight, in capture order
        self.frames = 0  # frames rendered
        self.seen = 0  # frames with a detection
        self.render_s: list[float] = []  # per frame: both cameras
        self.detect_s: list[float] = []
        self.image: np.ndarray | None = None  # the left camera's latest frame (keep_images)
        self.last_detection: Detection | None = None  # of the latest frame (None: not seen)
        self._prev: tuple[float, np.ndarray, np.ndarray] | None = None  # the previous call's (t, q, target)
        self._next = 0  # the index of the next frame, captured at _next / camera_rate

    def _frame(self, t_capture: float, q: np.ndarray, target: np.ndarray) -> None:
        """Render and detect the frame of ``t_capture`` (arm at ``q``, tracked point at ``target``), queue it."""
        ball = np.zeros(3)
        ball[: self.nc] = target
        tic = time.perf_counter()
        self.scene.set_state(q, ball + self.offset)
        shown = self.occlusion is None or not self.occlusion[0] <= t_capture < self.occlusion[1]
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
            self.queue.append(Arrival((d.position - self.offset)[: self.nc], std, t_capture, t_capture + self.latency))

    def observe(self, t: float, q, target) -> list[Arrival]:
        """The detections that have arrived by the control instant ``t``, after rendering the frames captured
        since the previous call (at most ``t``; the first call renders the frames at or before ``t``).

        Parameters
        ----------
        t
            The control instant [s] (non-decreasing over calls).
        q
            The arm's joint angles at ``t``.
        target
            The true tracked point at ``t`` ``(nc,)``.
        """
        q, target = np.asarray(q, float), np.asarray(target, float)
        t0, q0, p0 = self._prev if self._prev is not None else (t, q, target)
        while self._next / self.camera_rate <= t + 1e-12:
            tc = self._next / self.camera_rate
            w = 1.0 if t <= t0 else min(max((tc - t0) / (t - t0), 0.0), 1.0)
            self._frame(tc, q0 + w * (q - q0), p0 + w * (target - p0))
            self._next += 1
        self._prev = (t, q, target)
        out = []
        while self.queue and self.queue[0].t_arrival <= t + 1e-12:
            out.append(self.queue.popleft())
        return out

    @property
    def detection_rate(self) -> float:
        """The fraction of rendered frames in which the ball was detected (NaN before the first frame)."""
        return self.seen / self.frames if self.frames else float("nan")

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
    centre = np.zeros(3)
    centre[: len(arm.workspace_center)] = arm.workspace_center
    towards = 0.5 * (rig.left.center + rig.right.center) - centre
    offset = v.ball_offset * towards / np.linalg.norm(towards)
    return CameraSource(
        scene,
        rig,
        arm.nc,
        camera_rate=v.camera_rate,
        latency=v.latency,
        offset=offset,
        detector=BallDetector(hsv_low=low, hsv_high=high),
        keep_images=keep_images,
        occlusion=(v.occlusion[0], v.occlusion[0] + v.occlusion[1]) if v.occlusion else None,
        truth=truth,
    )
