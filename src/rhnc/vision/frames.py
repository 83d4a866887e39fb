"""The timing of a camera as a target measurement source: frames at the camera's rate, detections delivered
late through a queue (NumPy only).

:class:`FrameSource` is what :class:`rhnc.online.loop.Loop` calls once per control instant ``t``
(:meth:`FrameSource.observe`) with the arm's joint angles and the true tracked point there. It makes every
frame whose capture time ``n / camera_rate`` falls in the control period ending at ``t`` (arm and target
interpolated linearly between the two control instants: the plant is only sampled there), each frame's
detection (a subclass's :meth:`~FrameSource._frame`) queued to arrive ``latency`` seconds after its capture,
and returns the detections that have arrived by ``t``. :class:`rhnc.vision.source.CameraSource` renders and
detects its frames; :class:`rhnc.vision.model.ModelCamera` draws them from a noise model.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np

from rhnc.errors import InputError
from rhnc.vision.camera import StereoRig, fixed_stereo, icub_eyes

__all__ = ["Arrival", "FrameSource", "rig_for", "source_settings"]


@dataclass(frozen=True, eq=False)
class Arrival:
    """A detection as the estimator receives it: the tracked point ``position`` ``(nc,)`` [m] (the ball's
    centre less the offset), a scalar ``std`` [m] (the square root of the largest eigenvalue of the
    detection's covariance: for a filter whose axes share one covariance), ``t_capture`` and ``t_arrival``
    [s], and the detection's full ``covariance`` ``(nc, nc)`` [m^2] (``vision.covariance = "full"``)."""

    position: np.ndarray
    std: float
    t_capture: float
    t_arrival: float
    covariance: np.ndarray | None = None


def rig_for(arm, kind: str = "auto") -> StereoRig:
    """The stereo rig ``kind`` (``"auto"``, ``"icub_eyes"``, ``"fixed_stereo"``) of ``arm``."""
    if kind == "auto":
        kind = "icub_eyes" if arm.kind == "icub" else "fixed_stereo"
    if kind == "icub_eyes":
        if arm.kind != "icub":
            raise InputError(f"vision.rig = 'icub_eyes' needs the iCub arm, not {arm.kind!r}")
        return icub_eyes(arm)
    return fixed_stereo(arm)


class FrameSource:
    """Frames at a camera's rate and their detections in flight (see the module docstring).

    Parameters
    ----------
    rig
        The stereo rig.
    nc
        Task-space dimension (2: the planar arm, whose targets lie in its ``z = 0`` plane).
    camera_rate, latency
        Frames per second [Hz] and capture-to-arrival latency [s].
    offset
        The ball's centre less the tracked point ``(3,)`` [m], base frame.
    occlusion
        ``(start, end)`` [s]: frames captured in this interval do not show the ball (something passes in front
        of the cameras).
    """

    def __init__(
        self,
        rig: StereoRig,
        nc: int,
        *,
        camera_rate: float = 30.0,
        latency: float = 0.05,
        offset=None,
        occlusion: tuple[float, float] | None = None,
    ):
        if camera_rate <= 0.0 or latency < 0.0:
            raise InputError(f"camera rate must be > 0 and latency >= 0, got {camera_rate} Hz, {latency} s")
        self.rig, self.nc = rig, nc
        self.camera_rate, self.latency = float(camera_rate), float(latency)
        self.offset = np.zeros(3) if offset is None else np.asarray(offset, float)
        self.occlusion = occlusion
        self.queue: deque[Arrival] = deque()  # detections in flight, in capture order
        self.frames = 0  # frames made
        self.seen = 0  # frames with a detection
        self.render_s: list[float] = []  # per frame (a rendering source's): both cameras
        self.detect_s: list[float] = []
        self._prev: tuple[float, np.ndarray, np.ndarray] | None = None  # the previous call's (t, q, target)
        self._next = 0  # the index of the next frame, captured at _next / camera_rate

    def shown(self, t_capture: float) -> bool:
        """Whether the frame of ``t_capture`` shows the ball (outside the occlusion)."""
        return self.occlusion is None or not self.occlusion[0] <= t_capture < self.occlusion[1]

    def _frame(self, t_capture: float, q: np.ndarray, target: np.ndarray) -> None:
        """Make the frame of ``t_capture`` (arm at ``q``, tracked point at ``target``) and queue its detection."""
        raise NotImplementedError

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
        """Free what the source holds (nothing here; a renderer in :class:`~rhnc.vision.source.CameraSource`)."""


def source_settings(vision, arm, rig: StereoRig) -> dict:
    """The ``camera_rate``, ``latency``, ``offset`` and ``occlusion`` arguments of a camera source from a
    ``[vision]`` section (the offset: ``ball_offset`` from the workspace centre towards the cameras)."""
    centre = np.zeros(3)
    centre[: len(arm.workspace_center)] = arm.workspace_center
    towards = 0.5 * (rig.left.center + rig.right.center) - centre
    occ = vision.occlusion
    return {
        "camera_rate": vision.camera_rate,
        "latency": vision.latency,
        "offset": vision.ball_offset * towards / np.linalg.norm(towards),
        "occlusion": (occ[0], occ[0] + occ[1]) if occ else None,
    }
