"""Visual feedback (issue 22): cameras, off-screen rendering of the arm's scene, ball detection, and the
simulated camera the closed loop reads its target from.

:mod:`rhnc.vision.camera` is NumPy only (pinhole cameras, stereo triangulation and its covariance, the
camera rigs of the iCub's eyes and of a fixed stereo pair for the URDF arms); :mod:`rhnc.vision.render`
needs MuJoCo (extra ``physics``) and :mod:`rhnc.vision.detect` OpenCV (extra ``vision``);
:mod:`rhnc.vision.source` puts them together as a measurement source of :class:`rhnc.online.loop.Loop`
(``camera=``): frames rendered at the camera's rate with the plant's joint angles, detections queued to
arrive ``latency`` after their capture (:mod:`rhnc.vision.frames`, NumPy only), folded into the estimator at
their capture times with their covariances (``update_at``) and predicted to each control instant.
:mod:`rhnc.vision.model` (NumPy only) is the same camera without images, its detections drawn from the
rig's first-order noise: the noise-free reference of the benchmark and the delay-aware training's camera.

A ball centred on the end effector (perfect tracking) is mostly hidden by the hand (iCub: median 22 %
visible, Panda's capsule hand: hidden), so the hand tracks a point ``vision.ball_offset`` behind the ball
as the cameras see it (:mod:`rhnc.vision.source`).
"""
