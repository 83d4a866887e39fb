"""Visual feedback (issue 22, in progress): cameras, off-screen rendering of the arm's scene, ball detection.

:mod:`rhnc.vision.camera` is NumPy only (pinhole cameras, stereo triangulation and its covariance, the
camera rigs of the iCub's eyes and of a fixed stereo pair for the URDF arms); :mod:`rhnc.vision.render`
needs MuJoCo (extra ``physics``) and :mod:`rhnc.vision.detect` OpenCV (extra ``vision``).
"""
