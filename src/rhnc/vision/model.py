"""A camera without images: the stereo rig's rate, latency and first-order detection noise, as a model.

:class:`ModelCamera` is a :class:`~rhnc.vision.frames.FrameSource` whose frames are not rendered: each
frame's detection is the true tracked point at its capture time plus Gaussian noise of the rig's
first-order triangulation covariance (:meth:`~rhnc.vision.camera.StereoRig.covariance` at the ball's
centre, ``pixel_std`` pixels of centroid noise per image; ``noise = False``: none), reported with that
covariance, late by ``latency``. Nothing hides the ball but a configured occlusion. It serves two ends:

- splitting the closed loop's vision error into the part that comes from the camera's rate and latency
  (and the filter's smoothing: a noise-free model camera) and the part that comes from the detection's
  noise (the rendered camera against the noise-free model);
- delay-aware training (:func:`vision_target_bank`): the training's target motions seen as the loop
  sees them with a camera, through the camera's rate, latency and noise and the estimator with latency
  compensation.
"""

from __future__ import annotations

import numpy as np

from rhnc.online.estimate import fold_detections, make_estimator, vision_noise_scale
from rhnc.vision.camera import PIXEL_STD
from rhnc.vision.frames import Arrival, FrameSource, rig_for, source_settings

__all__ = ["ModelCamera", "model_camera", "vision_target_bank", "vision_estimates"]


class ModelCamera(FrameSource):
    """A stereo rig's detections without rendering (see the module docstring).

    Parameters
    ----------
    rig, nc, camera_rate, latency, offset, occlusion
        As for :class:`~rhnc.vision.frames.FrameSource`.
    pixel_std
        The centroid noise [px] of the covariance and of the noise drawn.
    noise
        Draw the noise (``False``: every detection is the true point, with the covariance still reported).
    seed
        Seed of the noise.
    """

    def __init__(
        self,
        rig,
        nc: int,
        *,
        camera_rate: float = 30.0,
        latency: float = 0.05,
        offset=None,
        pixel_std: float = 0.25,
        noise: bool = True,
        seed: int = 0,
        occlusion: tuple[float, float] | None = None,
    ):
        super().__init__(rig, nc, camera_rate=camera_rate, latency=latency, offset=offset, occlusion=occlusion)
        self.pixel_std, self.noise = float(pixel_std), noise
        self.rng = np.random.default_rng(seed)

    def _frame(self, t_capture: float, q: np.ndarray, target: np.ndarray) -> None:
        """Queue the detection of the frame of ``t_capture`` (the tracked point ``target``; ``q`` unused)."""
        self.frames += 1
        if not self.shown(t_capture):
            return
        ball = np.zeros(3)
        ball[: self.nc] = target
        cov = self.rig.covariance(ball + self.offset, self.pixel_std)[: self.nc, : self.nc]
        p = np.asarray(target, float) + (self.rng.multivariate_normal(np.zeros(self.nc), cov) if self.noise else 0.0)
        self.seen += 1
        std = float(np.sqrt(np.linalg.eigvalsh(cov)[-1]))
        self.queue.append(Arrival(p, std, t_capture, t_capture + self.latency, cov))


def model_camera(cfg, arm, *, noise: bool = True, pixel_std: float | None = None, seed: int = 0) -> ModelCamera:
    """The :class:`ModelCamera` of a task's ``[vision]`` section (its rig, rate, latency, ball offset and
    occlusion as :func:`~rhnc.vision.source.camera_source` sets them up); ``pixel_std`` defaults to the
    detector's (:data:`rhnc.vision.camera.PIXEL_STD`)."""
    rig = rig_for(arm, cfg.vision.rig)
    std = PIXEL_STD if pixel_std is None else pixel_std
    return ModelCamera(rig, arm.nc, pixel_std=std, noise=noise, seed=seed, **source_settings(cfg.vision, arm, rig))


def vision_estimates(cfg, camera, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The estimator's ``(position, velocity, acceleration)`` ``(K, nc)`` at the control instants ``k dt``
    of a target trajectory ``target`` ``(K, nc)`` seen by ``camera`` (its detections folded in as
    :class:`rhnc.online.loop.Loop` folds them: :func:`~rhnc.online.estimate.fold_detections`); before the
    first detection the first position, at rest; zero acceleration for a filter without one."""
    dt, v = cfg.dynamics.dt, cfg.vision
    est = make_estimator(cfg.estimator, dt, vision_noise_scale(cfg))
    est.hold_after = v.hold_after
    nc = target.shape[1]
    out = np.zeros((3, len(target), nc))
    out[0] = target[0]
    for k, tk in enumerate(target):
        arrivals = camera.observe(k * dt, None, tk)
        p, w = fold_detections(
            est, arrivals, k * dt, compensate=v.compensation == "predict", full=v.covariance == "full"
        )
        if p is not None:
            acc = getattr(est, "acceleration", None)
            out[:, k] = p, w, np.zeros(nc) if acc is None else acc
        elif k:
            out[0, k] = out[0, k - 1]
    return out[0], out[1], out[2]


def vision_target_bank(cfg, arm, trajectories, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Goals and target velocities ``(count, K, nc)`` of the target motions ``trajectories``
    ``(count, K, nc)`` as the loop with the ``[vision]`` section's camera (modelled: :class:`ModelCamera`)
    gives them: the goals the reachable points nearest the estimates; the velocities zero under the
    ``hold`` predictor."""
    goals, vels = [], []
    for i, p in enumerate(trajectories):
        camera = model_camera(cfg, arm, seed=seed + i)
        pe, ve, _ = vision_estimates(cfg, camera, np.asarray(p, float))
        goals.append(np.stack([arm.project_reachable(x) for x in pe]))
        vels.append(ve if cfg.dynamics.predictor != "hold" else 0.0 * ve)
    return np.stack(goals), np.stack(vels)
