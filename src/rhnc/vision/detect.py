"""Detection of the target ball in rendered images, and its 3-D position from a stereo pair.

Per image (:func:`find_ball`): an HSV colour threshold, connected components (the largest kept), the
sub-pixel centroid from the mask's moments, and three rejections: a blob too small, one too close to the
image border (it may be cut by it), and one whose shape says it is partly hidden: its centroid off the
centre of its minimum enclosing circle (the visible rim still fixes that circle while the hidden part pulls
the centroid away) or its area well below that circle's. Per pair (:func:`detect`): triangulation, then two
consistency checks: the reprojection error, and each blob's area against the area the ball of known radius
would image to at the triangulated point. Anything doubtful is "not seen" (``None``), never a position.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from rhnc.vision.camera import PIXEL_STD, StereoRig

__all__ = ["Blob", "Detection", "BallDetector", "find_ball", "detect"]


@dataclass(frozen=True)
class Blob:
    """A ball's image: centroid ``uv`` [px], ``area`` [px^2] and minimum enclosing circle (centre, radius) [px]."""

    uv: tuple[float, float]
    area: float
    circle: tuple[float, float, float]


@dataclass(frozen=True, eq=False)
class Detection:
    """A detected target: ``position`` ``(3,)`` in the arm's base frame [m], its ``covariance`` ``(3, 3)``
    [m^2] and the time ``t_capture`` [s] of the images it comes from."""

    position: np.ndarray
    covariance: np.ndarray
    t_capture: float


@dataclass(frozen=True)
class BallDetector:
    """The detector's settings.

    Attributes
    ----------
    hsv_low, hsv_high
        The ball's colour range in OpenCV's HSV (hue 0-179, saturation and value 0-255); the default is
        hues 0-20 degrees, the default ball's orange-red (a pure red, whose hue wraps round 0, would need two ranges: not supported).
    min_area
        Smallest blob [px^2].
    border
        A blob's bounding box must stay this far [px] from the image's edges.
    max_offset
        Largest distance [px] between the centroid and the enclosing circle's centre, as a fraction of
        that circle's radius (at least ``min_offset`` px, the pixel grid's own scatter).
    min_fill
        Smallest ratio of the blob's area to its enclosing circle's.
    max_reprojection
        Largest reprojection error [px] of the triangulated point.
    max_deficit, max_excess
        Largest relative deficit and excess of a blob's area over the ball's expected image area at the
        triangulated point (a partly hidden ball's blob is smaller than expected); the deficit allowed grows
        by ``deficit_px / r`` (``r`` the blob's radius [px]) for the pixel grid's scatter of a small disc's
        area. Measured on the Panda pair's rendered frames (6-8 px discs, 825 fully visible, 168 under 90 %
        visible in an eye): a fully visible ball's blob is 0.986-1.08 of the expected area (median 1.034:
        the mask takes every pixel whose centre the disc covers), a partly hidden one's at most 0.946 of it;
        the default allows 2.8 % below at 6.5 px.
    deficit_px
        See ``max_deficit`` [px].
    pixel_std
        The centroid's noise [px] the covariance assumes.
    """

    hsv_low: tuple[int, int, int] = (0, 120, 80)
    hsv_high: tuple[int, int, int] = (10, 255, 255)
    min_area: float = 20.0
    border: int = 2
    max_offset: float = 0.03
    min_offset: float = 0.6
    min_fill: float = 0.7
    max_reprojection: float = 1.5
    max_deficit: float = 0.01
    deficit_px: float = 0.12
    max_excess: float = 0.15
    pixel_std: float = PIXEL_STD


def find_ball(image: np.ndarray, detector: BallDetector | None = None) -> Blob | None:
    """The ball's :class:`Blob` in an RGB image ``(height, width, 3)`` uint8, or ``None`` if not (fully) seen."""
    detector = detector or BallDetector()
    hsv = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2HSV)
    mask = cv2.inRange(hsv, np.array(detector.hsv_low, np.uint8), np.array(detector.hsv_high, np.uint8))
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if count < 2:
        return None
    k = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    x, y, w, h, area = (int(v) for v in stats[k, :5])
    height, width = mask.shape
    b = detector.border
    if area < detector.min_area or x < b or y < b or x + w > width - b or y + h > height - b:
        return None
    blob = (labels == k).astype(np.uint8)
    m = cv2.moments(blob, binaryImage=True)
    uv = (m["m10"] / m["m00"], m["m01"] / m["m00"])
    contours, _ = cv2.findContours(blob, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    (cu, cv_), r = cv2.minEnclosingCircle(np.vstack(contours))
    r += 0.5  # the contour runs through boundary pixels' centres, the rim half a pixel beyond
    if np.hypot(uv[0] - cu, uv[1] - cv_) > max(detector.max_offset * r, detector.min_offset):
        return None
    if m["m00"] < detector.min_fill * np.pi * r * r:
        return None
    return Blob(uv, float(m["m00"]), (float(cu), float(cv_), float(r)))


def detect(
    rig: StereoRig, images, t_capture: float, ball_radius: float, detector: BallDetector | None = None
) -> Detection | None:
    """The ball's :class:`Detection` from the pair ``images = (left, right)``, or ``None`` if not seen.

    The centroids are corrected for the perspective offset of a sphere's image from its centre's
    projection (:meth:`~rhnc.vision.camera.Camera.sphere_image`, at the first triangulated point) before the
    final triangulation.
    """
    detector = detector or BallDetector()
    found = [find_ball(im, detector) for im in images]
    blobs = [b for b in found if b is not None]
    if len(blobs) != 2:
        return None
    uv = [np.array(b.uv) for b in blobs]
    p = rig.triangulate(uv[0], uv[1])
    if not all(c.to_camera(p)[2] > ball_radius for c in rig.cameras):
        return None
    shift = [c.sphere_image(p, ball_radius)[0] - c.project(p) for c in rig.cameras]
    p = rig.triangulate(uv[0] - shift[0], uv[1] - shift[1])
    if rig.reprojection_error(p, uv[0] - shift[0], uv[1] - shift[1]) > detector.max_reprojection:
        return None
    for cam, blob in zip(rig.cameras, blobs):
        expected = cam.sphere_image(p, ball_radius)[1]
        deficit = detector.max_deficit + detector.deficit_px / blob.circle[2]
        if not (1.0 - deficit) * expected <= blob.area <= (1.0 + detector.max_excess) * expected:
            return None
    return Detection(p, rig.covariance(p, detector.pixel_std), float(t_capture))
