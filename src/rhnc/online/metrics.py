"""A closed-loop run's record and its metrics."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RECOVERY_TOLERANCE = 0.005  # [m]: the error an occlusion's recovery is timed to (issue 22's goal)
SETTLE_TIME = 1.5  # [s]: a jump's error is read this long after it (issue 19's goal: within 5 mm)
JUMP_MIN = 0.01  # [m]: a step of the target this large, and ten times its median step, is a jump

__all__ = [
    "RECOVERY_TOLERANCE",
    "ClosedLoop",
    "VisionTrace",
    "VisionRecorder",
    "tracking_metrics",
    "jump_settling",
    "vision_metrics",
]


@dataclass(frozen=True, eq=False)
class VisionTrace:
    """What a run's camera saw (:class:`rhnc.vision.source.CameraSource`), by control instant.

    Attributes
    ----------
    detected
        ``(K+1, nc)``: the newest detection (the tracked point) folded in at each instant, NaN where none
        arrived.
    t_capture
        ``(K+1,)``: its capture time [s] (the run's clock), NaN where none arrived.
    estimate_std
        ``(K+1,)``: the std [m] of the target estimate predicted to the instant (NaN: no covariance yet).
    frames, frames_seen
        Frames rendered, and those in which the ball was detected.
    camera_rate_hz, latency_s
        The camera's rate and latency.
    render_s, detect_s
        Per frame: the time to render both images, and to detect [s].
    occlusion
        ``(start, end)`` [s] (the run's clock) of the interval the ball was hidden from the cameras, or ``None``.
    images
        Row index: ``(image, uv)``, the left camera's latest frame and the pixel of its detection (``None``:
        not seen), at a few rows (for an animation; empty unless asked for).
    """

    detected: np.ndarray
    t_capture: np.ndarray
    estimate_std: np.ndarray
    frames: int
    frames_seen: int
    camera_rate_hz: float
    latency_s: float
    render_s: np.ndarray
    detect_s: np.ndarray
    occlusion: tuple[float, float] | None
    images: dict


class VisionRecorder:
    """Fills a :class:`VisionTrace` row by row from the loop's steps (``t0``: the run's clock at the loop's 0;
    ``image_every``: keep the camera's image every this many rows, when the camera keeps images, at most
    ``max_images`` of them: an animation's worth)."""

    def __init__(self, rows: int, nc: int, t0: float = 0.0, image_every: int = 4, max_images: int = 200):
        self.detected, self.t_capture = np.full((rows, nc), np.nan), np.full(rows, np.nan)
        self.std, self.t0, self.every, self.max_images = np.full(rows, np.nan), t0, image_every, max_images
        self.images: dict = {}

    def record(self, k: int, step, camera) -> None:
        """Row ``k`` from a :class:`rhnc.online.loop.LoopStep` and the camera after it."""
        if step.arrivals:
            self.detected[k], self.t_capture[k] = step.arrivals[-1].position, self.t0 + step.arrivals[-1].t_capture
        self.std[k] = step.estimate_std
        keep = k % self.every == 0 and len(self.images) < self.max_images
        if keep and getattr(camera, "image", None) is not None:
            d = camera.last_detection
            self.images[k] = (camera.image, None if d is None else camera.rig.left.project(d.position))

    def trace(self, camera, vision) -> VisionTrace:
        """The trace, with the camera's counts and timings (``vision``: the ``[vision]`` section)."""
        return VisionTrace(
            detected=self.detected,
            t_capture=self.t_capture,
            estimate_std=self.std,
            frames=int(camera.frames),
            frames_seen=int(camera.seen),
            camera_rate_hz=float(vision.camera_rate),
            latency_s=float(vision.latency),
            render_s=np.asarray(camera.render_s, float),
            detect_s=np.asarray(camera.detect_s, float),
            occlusion=None
            if camera.occlusion is None
            else (self.t0 + camera.occlusion[0], self.t0 + camera.occlusion[1]),
            images=self.images,
        )


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """A closed-loop run: arrays with ``K+1`` rows and its metrics.

    ``u`` holds the controller's commands ``(K+1, m)``: Cartesian accelerations, or joint velocities for a
    joint-space task, which also records ``u_cartesian = J(q) u`` (the end-effector velocity each joint
    command asks for, ``(K+1, nc)``) and how often the joint-limit guard changed a command
    (``guard_activations``). A run with a camera records what it saw (``vision``).
    """

    t: np.ndarray
    target: np.ndarray
    target_measured: np.ndarray
    target_estimate: np.ndarray
    ee: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    u: np.ndarray
    step_time_s: np.ndarray
    joint_limit_violations: int
    dt: float
    guard_activations: int | None = None
    u_cartesian: np.ndarray | None = None
    vision: VisionTrace | None = None

    @property
    def metrics(self) -> dict:
        return tracking_metrics(self)


def tracking_metrics(run: ClosedLoop) -> dict:
    """Tracking error, effort, joint-limit violations and controller time of a run."""
    err = np.linalg.norm(run.target - run.ee, axis=1)
    settled = run.t - run.t[0] >= 1.0
    us = 1e6 * run.step_time_s
    return {
        "rms_error_m": float(np.sqrt(np.mean(err**2))),
        "rms_error_after_1s_m": float(np.sqrt(np.mean(err[settled] ** 2))) if settled.any() else float("nan"),
        "max_error_m": float(err.max()),
        "final_error_m": float(err[-1]),
        "effort": float(run.dt * np.sum(run.u[:-1] ** 2)),
        "joint_limit_violations": int(run.joint_limit_violations),
        **({} if run.guard_activations is None else {"guard_activations": int(run.guard_activations)}),
        "step_time_us_median": float(np.median(us)),
        "step_time_us_p99": float(np.percentile(us, 99)),
        "step_time_us_max": float(us.max()),
        "steps": int(len(run.t) - 1),
        "duration_s": float(run.t[-1] - run.t[0]),
        **jump_settling(run),
        **({} if run.vision is None else vision_metrics(run)),
    }


def jump_settling(run: ClosedLoop, after: float = SETTLE_TIME) -> dict:
    """Of a run whose target jumps: the number of jumps followed by ``after`` seconds of run, and the largest
    error ``after`` seconds after one of them (``{}`` for a target that never jumps).

    A jump is a control period in which the true target moves at least ``JUMP_MIN`` and ten times its median
    move: a step target moves only there, a smooth one of any speed moves about as much in every period.
    """
    step = np.linalg.norm(np.diff(run.target, axis=0), axis=1)
    jumps = np.flatnonzero((step >= JUMP_MIN) & (step > 10.0 * np.median(step))) + 1
    lag = int(round(after / run.dt))
    read = jumps[jumps + lag < len(run.t)] + lag
    if not len(read):
        return {}
    err = np.linalg.norm(run.target[read] - run.ee[read], axis=1)
    return {"jumps": int(len(read)), "jump_settle_error_m": float(err.max())}


def vision_metrics(run: ClosedLoop) -> dict:
    """Of a run with a camera: the detection rate, the latency (configured, and the age of the detections when
    folded in, which adds the wait for the next control instant), the detections' error against the true
    target at their capture times, the longest time without a detection, and the render and detection
    times per frame."""
    v = run.vision
    assert v is not None
    got = np.isfinite(v.t_capture)
    ages = run.t[got] - v.t_capture[got]
    truth = np.column_stack([np.interp(v.t_capture[got], run.t, run.target[:, j]) for j in range(run.target.shape[1])])
    arrivals = np.concatenate([[run.t[0]], run.t[got], [run.t[-1]]])
    return {
        "vision_frames": v.frames,
        "detection_rate": v.frames_seen / v.frames if v.frames else float("nan"),
        "camera_rate_hz": v.camera_rate_hz,
        "vision_latency_s": v.latency_s,
        "vision_age_s_median": float(np.median(ages)) if got.any() else float("nan"),
        "detection_error_rms_m": float(np.sqrt(np.mean(np.sum((v.detected[got] - truth) ** 2, 1))))
        if got.any()
        else float("nan"),
        "longest_unseen_s": float(np.max(np.diff(arrivals))),
        "render_ms_median": float(1e3 * np.median(v.render_s)) if len(v.render_s) else float("nan"),
        "detect_ms_median": float(1e3 * np.median(v.detect_s)) if len(v.detect_s) else float("nan"),
        **({} if v.occlusion is None else _recovery(run, *v.occlusion)),
    }


def _recovery(run: ClosedLoop, start: float, end: float) -> dict:
    """The largest error from the occlusion's start to 1 s after its end, and the time from its end until the
    error stays within :data:`RECOVERY_TOLERANCE` (NaN: not by the run's end)."""
    err = np.linalg.norm(run.target - run.ee, axis=1)
    window = (run.t >= start) & (run.t <= end + 1.0)
    out = np.flatnonzero((run.t >= end) & (err > RECOVERY_TOLERANCE))
    after = run.t >= end
    if not after.any() or (len(out) and out[-1] == len(err) - 1):
        recovery = float("nan")
    else:
        recovery = float(run.t[out[-1] + 1] - end) if len(out) else 0.0
    return {
        "occlusion_s": [start, end],
        "max_error_occluded_m": float(err[window].max()) if window.any() else float("nan"),
        "recovery_to_5mm_s": recovery,
    }
