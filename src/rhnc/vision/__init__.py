"""Visual feedback (issue 22, in progress): cameras, off-screen rendering of the arm's scene, ball detection.

:mod:`rhnc.vision.camera` is NumPy only (pinhole cameras, stereo triangulation and its covariance, the
camera rigs of the iCub's eyes and of a fixed stereo pair for the URDF arms); :mod:`rhnc.vision.render`
needs MuJoCo (extra ``physics``) and :mod:`rhnc.vision.detect` OpenCV (extra ``vision``).

Not yet in the closed loop. The plan for wiring it (``rhnc.online.loop.Loop.step`` today calls
``self.estimator.update(measurement)`` once per control period):

- a camera object owning a :class:`~rhnc.vision.render.Scene`, the rig, a rate (default 30 Hz) and a latency
  (default 50 ms); at each control instant ``t`` past its next frame time it renders the scene at the
  plant's ``q`` and the target's true position at ``t``, runs :func:`~rhnc.vision.detect.detect` with
  ``t_capture = t`` and queues the result (or ``None``) to arrive at ``t + latency``;
- ``Loop.step`` then folds every arrival with ``estimator.update_at(d.position, d.t_capture, t,
  meas_std=...)`` (a scalar: e.g. the square root of the covariance's largest eigenvalue, the filters
  sharing one covariance per axis) or, when nothing arrives, ``update_at(None, None, t)``; the planar arm
  takes the first two coordinates;
- ``trajectory.csv``: the detection (empty when unseen), its ``t_capture`` and ``estimator.predict(t)``'s
  covariance.

Caveat measured here: a ball centred on the end effector (perfect tracking) is mostly hidden by the hand
(iCub: median 22 % visible, Panda's capsule hand: hidden), so the task must track the ball at an offset
from the hand (or use a ball larger than the hand), else good tracking blinds the camera.
"""
