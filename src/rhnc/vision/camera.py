"""Pinhole cameras and stereo pairs in the arm's base frame, and the camera rigs of the shipped arms.

Conventions (OpenCV's): a camera's frame has x to the right of the image, y down and z forward along the
optical axis; its ``pose`` is the 4x4 transform from the camera frame to the arm's base frame (columns of
the rotation: the camera's axes in the base frame; translation: the optical centre). Pixel coordinates
``(u, v)`` run along the image's columns (right) and rows (down), whole numbers at pixel centres: ``(0, 0)``
is the centre of the top-left pixel and an image ``width`` wide spans ``u`` in ``[-0.5, width - 0.5]``, so a
centred camera has ``cx = (width - 1) / 2``. No lens distortion is modelled.

The iCub's rig is its two eyes, 0.068 m apart: iKin's ``iCubEye`` kinematics (version 1, robotology
``icub-main``, ``src/libraries/iKin/src/iKinFwd.cpp``: the eyes' last-but-one links have ``d = +-0.034 m``),
whose eye frame is already OpenCV's; the intrinsics are an ideal 320 x 240 camera with ``f = 220 px``, close
to the iCub's calibrated eyes (``fx`` 215-226 px in icub-main's calibration examples). Other arms get a
fixed stereo pair beside and in front of the robot, looking at its workspace (an assumed placement, not
a robot's camera: :func:`fixed_stereo`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rhnc.arms.dh import DHChain
from rhnc.arms.icub import H0

__all__ = [
    "Camera",
    "StereoRig",
    "look_at",
    "icub_eyes",
    "fixed_stereo",
    "camera_rig",
    "ICUB_EYE_BASELINE",
    "PIXEL_STD",
]

ICUB_EYE_BASELINE = 0.068  # [m], iKin iCubEye v1: d = +-0.034 m
PIXEL_STD = 0.25  # [px]: the centroid noise a detection's covariance assumes (the detector's default)
# iKin's iCubEye (v1) DH table, torso and head: a, d [m]; alpha, offset [rad]. The eye's sign of d goes last.
_EYE_A = np.array([0.032, 0.0, 0.00231, 0.033, 0.0, -0.054, 0.0, 0.0])
_EYE_D = np.array([0.0, -0.0055, -0.1933, 0.0, 0.001, 0.0825, 0.0, 0.0])
_EYE_ALPHA = np.pi / 2 * np.array([1.0, 1.0, -1.0, 1.0, -1.0, -1.0, -1.0, 1.0])
_EYE_OFFSET = np.pi / 2 * np.array([0.0, -1.0, -1.0, 1.0, -1.0, 1.0, 0.0, -1.0])
_NECK_PITCH, _NECK_YAW = np.radians((-40.0, 30.0)), np.radians((-55.0, 55.0))  # iKin's limits (links 3 and 5)


@dataclass(frozen=True, eq=False)
class Camera:
    """An ideal pinhole camera (see the module docstring for the conventions).

    Attributes
    ----------
    fx, fy, cx, cy
        Focal lengths and principal point [px].
    width, height
        Image size [px].
    pose
        ``(4, 4)`` camera-to-base transform.
    name
        The camera's name in a rendered scene.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int
    pose: np.ndarray
    name: str = "camera"

    @property
    def K(self) -> np.ndarray:
        """The ``(3, 3)`` intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def center(self) -> np.ndarray:
        """The optical centre ``(3,)`` in the base frame."""
        return self.pose[:3, 3]

    def projection_matrix(self) -> np.ndarray:
        """``P = K [R^T | -R^T c]`` ``(3, 4)``: homogeneous base-frame points to homogeneous pixels."""
        R = self.pose[:3, :3]
        return self.K @ np.hstack([R.T, -(R.T @ self.center)[:, None]])

    def to_camera(self, p) -> np.ndarray:
        """Base-frame points ``(..., 3)`` in the camera's frame."""
        return (np.asarray(p, float) - self.center) @ self.pose[:3, :3]

    def project(self, p) -> np.ndarray:
        """Pixels ``(..., 2)`` of base-frame points ``(..., 3)``; NaN for a point not in front of the camera."""
        x = self.to_camera(p)
        z = np.where(x[..., 2] > 0.0, x[..., 2], np.nan)
        return np.stack([self.fx * x[..., 0] / z + self.cx, self.fy * x[..., 1] / z + self.cy], -1)

    def jacobian(self, p) -> np.ndarray:
        """``d project / d p`` ``(2, 3)`` at one base-frame point in front of the camera."""
        x, y, z = self.to_camera(p)
        J = np.array([[self.fx / z, 0.0, -self.fx * x / z**2], [0.0, self.fy / z, -self.fy * y / z**2]])
        return J @ self.pose[:3, :3].T

    def in_image(self, uv, margin: float = 0.0) -> bool:
        """Whether pixel ``uv`` lies at least ``margin`` px inside the image."""
        u, v = uv
        return bool(margin - 0.5 <= u <= self.width - 0.5 - margin and margin - 0.5 <= v <= self.height - 0.5 - margin)

    def sphere_image(self, p, radius: float) -> tuple[np.ndarray, float]:
        """``(centre, area)``: the centre [px] and area [px^2] of the ellipse a ball of ``radius`` at ``p`` images to.

        The ball's rim is a cone of half-angle ``asin(radius / distance)`` around the ray to its centre, at
        an angle ``theta`` to the optical axis; the ellipse's major axis runs from ``tan(theta - alpha)`` to
        ``tan(theta + alpha)`` (normalised image units), so its centre lies a little farther from the
        principal point than the projection of the ball's centre (a second-order effect, below 0.3 px in
        the shipped rigs). Its minor semi-axis is ``tan(alpha) / cos(theta)``.
        """
        x = self.to_camera(p)
        dist = float(np.linalg.norm(x))
        alpha, theta = np.arcsin(min(radius / dist, 1.0)), np.arccos(x[2] / dist)
        r = np.hypot(x[0], x[1])
        e = x[:2] / r if r > 1e-12 else np.zeros(2)
        centre_n = 0.5 * (np.tan(theta + alpha) + np.tan(theta - alpha))
        semi_major, semi_minor = 0.5 * (np.tan(theta + alpha) - np.tan(theta - alpha)), np.tan(alpha) / np.cos(theta)
        centre = np.array([self.fx * centre_n * e[0] + self.cx, self.fy * centre_n * e[1] + self.cy])
        return centre, float(np.pi * semi_major * semi_minor * self.fx * self.fy)


@dataclass(frozen=True, eq=False)
class StereoRig:
    """Two cameras seeing the same point; the left one first."""

    left: Camera
    right: Camera

    @property
    def cameras(self) -> tuple[Camera, Camera]:
        return self.left, self.right

    @property
    def baseline(self) -> float:
        """Distance between the optical centres [m]."""
        return float(np.linalg.norm(self.right.center - self.left.center))

    def reprojection_error(self, p, uv_left, uv_right) -> float:
        """The larger of the two distances [px] between the pixels and the projections of ``p``."""
        return float(
            max(
                np.linalg.norm(c.project(p) - np.asarray(uv, float)) for c, uv in zip(self.cameras, (uv_left, uv_right))
            )
        )

    def triangulate(self, uv_left, uv_right, refine: int = 3) -> np.ndarray:
        """The base-frame point ``(3,)`` seen at ``uv_left`` and ``uv_right``.

        Linear triangulation (DLT: the null vector of the four equations ``u P_3 - P_1``, ``v P_3 - P_2``),
        then ``refine`` Gauss-Newton steps on the reprojection error, so that the result is the
        least-squares point whose first-order covariance :meth:`covariance` gives.
        """
        rows = []
        for cam, (u, v) in zip(self.cameras, (uv_left, uv_right)):
            P = cam.projection_matrix()
            rows += [u * P[2] - P[0], v * P[2] - P[1]]
        X = np.linalg.svd(np.asarray(rows))[2][-1]
        p = X[:3] / X[3]
        z = np.concatenate([np.asarray(uv_left, float), np.asarray(uv_right, float)])
        for _ in range(refine):
            J = np.vstack([c.jacobian(p) for c in self.cameras])
            r = z - np.concatenate([c.project(p) for c in self.cameras])
            p = p + np.linalg.lstsq(J, r, rcond=None)[0]
        return p

    def covariance(self, p, pixel_std: float) -> np.ndarray:
        """First-order covariance ``(3, 3)`` of the point triangulated at ``p`` from pixels of independent
        isotropic noise ``pixel_std`` [px]: ``pixel_std^2 (J^T J)^-1``, ``J`` the ``(4, 3)`` stacked Jacobian of
        the two projections."""
        J = np.vstack([c.jacobian(p) for c in self.cameras])
        return pixel_std**2 * np.linalg.inv(J.T @ J)


def look_at(eye, target, down) -> np.ndarray:
    """The camera pose ``(4, 4)`` at ``eye`` looking at ``target`` with the image's y axis as near ``down`` as
    possible (OpenCV axes: ``x = down x z``, ``y = z x x``)."""
    eye = np.asarray(eye, float)
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(np.asarray(down, float), z)
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = np.column_stack([x, np.cross(z, x), z]), eye
    return T


def _eye_chains() -> tuple[DHChain, DHChain]:
    """iKin's iCubEye v1 chains (left, right) from the iCub's root frame, torso and eye joints as links."""

    def chain(sign: float) -> DHChain:
        d = _EYE_D.copy()
        d[6] = sign * ICUB_EYE_BASELINE / 2
        return DHChain(a=_EYE_A, d=d, alpha=_EYE_ALPHA, offset=_EYE_OFFSET, base=H0)

    return chain(-1.0), chain(1.0)


def icub_eyes(arm, fixation=None, *, width: int = 320, height: int = 240, focal: float = 220.0) -> StereoRig:
    """The iCub's eyes fixating ``fixation`` (default: the arm's workspace centre), in its root frame.

    The torso is at zero (as the arm's); the neck's pitch and yaw are chosen on a 1-degree grid over their
    ranges to point the head at the fixation point, and each eye then looks at it (vergence by
    :func:`look_at`, the head's down as the image's down; the eye joints' limits are not checked).
    """
    target = np.asarray(arm.workspace_center if fixation is None else fixation, float)
    left, right = _eye_chains()
    pitch, yaw = np.meshgrid(np.arange(*np.degrees(_NECK_PITCH)), np.arange(*np.degrees(_NECK_YAW)))
    q = np.zeros((pitch.size, 8))
    q[:, 3], q[:, 5] = np.radians(pitch.ravel()), np.radians(yaw.ravel())
    heads = [0.5 * (left.fkine(qi) + right.fkine(qi)) for qi in q]  # the cyclopean eye: mean of the two frames
    miss = [np.linalg.norm(np.cross(h[:3, 2], (target - h[:3, 3]) / np.linalg.norm(target - h[:3, 3]))) for h in heads]
    best = q[int(np.argmin(miss))]
    cams = []
    for name, chain in (("left_eye", left), ("right_eye", right)):
        T = chain.fkine(best)
        cams.append(
            Camera(
                focal,
                focal,
                (width - 1) / 2,
                (height - 1) / 2,
                width,
                height,
                look_at(T[:3, 3], target, T[:3, 1]),
                name,
            )
        )
    return StereoRig(*cams)


def fixed_stereo(
    arm,
    *,
    distance: float | None = None,
    baseline: float = 0.25,
    elevation: float = np.radians(25.0),
    azimuth: float = np.radians(60.0),
    width: int = 320,
    height: int = 240,
    hfov: float = np.radians(60.0),
) -> StereoRig:
    """A fixed stereo pair ``distance`` from the arm's workspace centre, beside and in front of the robot.

    An assumed placement (not a robot's camera), chosen so that the arm does not come between the pair and
    the target's workspace: the cameras look at the workspace centre from ``azimuth`` (about the vertical)
    off the horizontal line from the base through the centre, towards the robot's left (+y when the centre
    lies along +x), raised by ``elevation`` above the horizontal. From straight in front (``azimuth = 0``)
    or above, the Panda's hand and forearm at its home posture hide the workspace centre; from the side the
    arm's links lie behind the ball (which the loop draws offset towards the cameras,
    :mod:`rhnc.vision.source`). The two cameras sit ``baseline`` apart across the line of sight, and both
    look at the centre; z is up in the base frame.

    The default distance puts the workspace ball's diameter across 43 % of the image's width: 2.3 workspace
    radii over ``tan(hfov / 2)`` (0.80 m for the Panda), at least 0.3 m; with the 0.25 m baseline the depth
    error of a 0.25 px centroid noise is about 3 mm (1 standard deviation) at the centre.
    """
    centre = np.asarray(arm.workspace_center, float)
    if len(centre) == 2:  # the planar arm's workspace lies in its z = 0 plane
        centre = np.append(centre, 0.0)
    if distance is None:
        distance = max(2.3 * float(arm.workspace_radius) / np.tan(hfov / 2), 0.3)
    h = np.array([centre[0], centre[1], 0.0])
    h = h / np.linalg.norm(h) if np.linalg.norm(h) > 1e-6 else np.array([1.0, 0.0, 0.0])
    h = np.cos(azimuth) * h + np.sin(azimuth) * np.cross(np.array([0.0, 0.0, 1.0]), h)
    middle = centre + distance * (np.cos(elevation) * h + np.sin(elevation) * np.array([0.0, 0.0, 1.0]))
    across = np.cross(np.array([0.0, 0.0, 1.0]), h)  # the cameras' x axis: the left camera sits at -across
    f = (width / 2) / np.tan(hfov / 2)
    cams = [
        Camera(
            f, f, (width - 1) / 2, (height - 1) / 2, width, height, look_at(middle + s * across, centre, [0, 0, -1]), n
        )
        for n, s in (("left", -baseline / 2), ("right", baseline / 2))
    ]
    return StereoRig(*cams)


def camera_rig(arm, **kwargs) -> StereoRig:
    """The default rig of an arm: the iCub's eyes (:func:`icub_eyes`), else :func:`fixed_stereo`."""
    return icub_eyes(arm, **kwargs) if arm.kind == "icub" else fixed_stereo(arm, **kwargs)
