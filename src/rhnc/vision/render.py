"""Off-screen rendering of the arm's MuJoCo scene with a coloured target ball, seen by a rig's cameras.

The scene is the plant's own model (:func:`rhnc.plants.physics.arm_mjcf` for a DH arm,
:func:`rhnc.plants.mjcf.urdf_spec` for a URDF arm), so a frame shows the arm at the plant's ``q``. A URDF
arm's model has no geometry (its meshes are dropped), so the scene draws it as capsules between successive
joint origins, ``link_radius`` thick: occlusion by the arm is by these capsules, not by the robot's real
shape. The ball is a mocap body (no contacts), flat-shaded (emissive) so that its colour is nearly uniform;
a camera-fixed headlight and a light from above light the arm. Not simulated: lens distortion, motion
blur, exposure, image noise.

Rendering is MuJoCo's ``mujoco.Renderer``, off screen: EGL (``MUJOCO_GL=egl``, set here when unset, before
MuJoCo is first imported), else OSMesa; when neither works :class:`RenderError` says what to install.
"""

from __future__ import annotations

import importlib
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before MuJoCo's first import: it picks its GL backend then

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from rhnc.errors import InputError  # noqa: E402
from rhnc.plants.mjcf import urdf_spec  # noqa: E402
from rhnc.plants.physics import arm_mjcf  # noqa: E402
from rhnc.vision.camera import Camera, StereoRig  # noqa: E402

__all__ = ["RenderError", "Scene", "INSTALL_HINT"]

INSTALL_HINT = "apt-get update && apt-get install -y libegl1 libgl1-mesa-dri  (or libosmesa6 for OSMesa)"
BALL_RGBA = (0.9, 0.2, 0.05, 1.0)  # hue 11 degrees: inside the detector's default range, clear of red's wrap at 0
_BALL_GROUP = 2  # the ball's geom group (the arm's are in group 0), to render it alone


class RenderError(RuntimeError):
    """No off-screen OpenGL context could be made."""


def _use_backend(name: str) -> None:
    """Make ``mujoco.Renderer`` create its GL context with backend ``name`` (``"egl"`` or ``"osmesa"``); the
    renderer reads the context class from its module's ``gl_context`` when it is created."""
    cls = importlib.import_module(f"mujoco.{name}").GLContext
    importlib.import_module(mujoco.Renderer.__module__).gl_context.GLContext = cls


def _renderer(model, height: int, width: int):
    """A ``mujoco.Renderer`` on an off-screen backend: ``MUJOCO_GL``'s if it names one, else EGL, then OSMesa
    (never GLFW, which needs a display: MuJoCo picks it when imported without ``MUJOCO_GL``, e.g. by the
    physics plant before this module); :class:`RenderError` if none works."""
    configured = os.environ.get("MUJOCO_GL", "").lower()
    errors = []
    for backend in dict.fromkeys([b for b in (configured, "egl", "osmesa") if b in ("egl", "osmesa")]):
        try:
            _use_backend(backend)
            return mujoco.Renderer(model, height, width)
        except Exception as err:  # each backend fails in its own way (ImportError, OSError, RuntimeError)
            errors.append(f"{backend}: {err}")
    raise RenderError("no off-screen OpenGL for MuJoCo (" + "; ".join(errors) + f"). Install Mesa: {INSTALL_HINT}")


def _mj_quat(R: np.ndarray) -> np.ndarray:
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, float).ravel())
    return q


def _add_capsules(spec, arm, radius: float) -> None:
    """Capsules from each chain body's origin to the next one's (the last to the ``ee`` site), and from the
    base link's origin to the first joint's, in the bodies' frames (fixed: a body's origin lies on its
    joint's axis). Positions are read from the model compiled at ``q = 0``."""
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    base = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, arm.base_link)
    bodies = [base] + [int(model.jnt_bodyid[j]) for j in range(model.njnt)]
    ee = data.site_xpos[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, "ee")]
    ends = [data.xpos[b] for b in bodies[1:]] + [ee]
    for b, end in zip(bodies, ends):
        tip = data.xmat[b].reshape(3, 3).T @ (end - data.xpos[b])
        geom = spec.body(model.body(b).name).add_geom()
        geom.rgba, geom.contype, geom.conaffinity = [0.7, 0.7, 0.75, 1.0], 0, 0
        if np.linalg.norm(tip) > 1e-6:
            geom.type, geom.size, geom.fromto = mujoco.mjtGeom.mjGEOM_CAPSULE, [radius, 0, 0], [0, 0, 0, *tip]
        else:
            geom.type, geom.size = mujoco.mjtGeom.mjGEOM_SPHERE, [radius, 0, 0]
        geom.mass = 0.0


def _add_camera(body, cam: Camera) -> None:
    """``cam`` on ``body`` (the arm's base frame). MuJoCo's camera looks along its -z with y up: OpenCV's
    axes with y and z flipped. Its vertical field of view gives ``fy``; the principal point is the centre."""
    if (
        abs(cam.fx - cam.fy) > 1e-9 * cam.fy
        or abs(cam.cx - (cam.width - 1) / 2) > 1e-9
        or abs(cam.cy - (cam.height - 1) / 2) > 1e-9
    ):
        raise InputError(f"camera {cam.name!r}: the renderer draws square pixels and a centred principal point only")
    c = body.add_camera()
    c.name, c.pos = cam.name, cam.pose[:3, 3]
    c.quat = _mj_quat(cam.pose[:3, :3] @ np.diag([1.0, -1.0, -1.0]))
    c.fovy = float(np.degrees(2.0 * np.arctan(cam.height / 2 / cam.fy)))


class Scene:
    """The arm's scene with the target ball and the rig's cameras, rendered off screen.

    Parameters
    ----------
    arm
        A DH arm (iCub, planar) or a URDF arm.
    rig
        The cameras (:class:`~rhnc.vision.camera.StereoRig`, or one :class:`~rhnc.vision.camera.Camera`), in
        the arm's base frame; all of one image size.
    ball_radius
        The target ball's radius [m].
    ball_rgba
        Its colour.
    link_radius
        A URDF arm's capsule radius [m] (a DH arm's links have their own radii).
    """

    def __init__(self, arm, rig, *, ball_radius: float = 0.02, ball_rgba=BALL_RGBA, link_radius: float = 0.045):
        self.arm, self.ball_radius = arm, ball_radius
        self.cameras = rig.cameras if isinstance(rig, StereoRig) else (rig,)
        if arm.kind == "urdf":
            spec = urdf_spec(arm)
            spec.compiler.discardvisual = False  # it would drop the contact-free geoms drawn here
            _add_capsules(spec, arm, link_radius)
            base_body = spec.body(arm.base_link)
        else:
            spec = mujoco.MjSpec.from_string(arm_mjcf(arm))
            base_body = spec.worldbody
        for cam in self.cameras:
            _add_camera(base_body, cam)
        ball = spec.worldbody.add_body()
        ball.name, ball.mocap = "target", True
        geom = ball.add_geom()
        geom.type, geom.size, geom.rgba = mujoco.mjtGeom.mjGEOM_SPHERE, [ball_radius, 0, 0], list(ball_rgba)
        geom.contype, geom.conaffinity, geom.group = 0, 0, _BALL_GROUP
        material = spec.add_material()
        material.name, material.emission, material.specular, material.shininess = "target", 0.8, 0.0, 0.0
        geom.material = "target"
        light = spec.worldbody.add_light()
        light.pos, light.dir, light.diffuse = [0, 0, 3], [0, 0, -1], [0.5, 0.5, 0.5]
        light.type, light.castshadow = mujoco.mjtLightType.mjLIGHT_DIRECTIONAL, False
        width, height = self.cameras[0].width, self.cameras[0].height
        spec.visual.global_.offwidth, spec.visual.global_.offheight = max(width, 640), max(height, 480)
        spec.visual.quality.numslices, spec.visual.quality.numstacks = 64, 32  # a rounder ball (default 28, 16)
        spec.stat.extent = 2.0  # the clip planes scale with it: 0.02 m to 100 m (a URDF model's own is tiny)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, self.data)
        base = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, arm.base_link) if arm.kind == "urdf" else 0
        self._base_R, self._base_p = self.data.xmat[base].reshape(3, 3).copy(), self.data.xpos[base].copy()
        self._renderer = _renderer(self.model, height, width)

    def set_state(self, q, ball) -> None:
        """The arm at joint angles ``q`` and the ball's centre at ``ball`` (base frame; ``(2,)`` for the planar arm)."""
        ball = np.asarray(ball, float)
        if len(ball) == 2:
            ball = np.append(ball, 0.0)
        self.data.qpos[:] = q
        self.data.mocap_pos[0] = self._base_R @ ball + self._base_p
        mujoco.mj_forward(self.model, self.data)

    def render(self, camera: Camera | str, depth: bool = False, ball: bool = True) -> np.ndarray:
        """The image ``(height, width, 3)`` uint8 RGB seen by ``camera`` (or its depth ``(height, width)`` [m]);
        ``ball = False`` leaves the ball out (something hides it from the cameras)."""
        r = self._renderer
        if depth:
            r.enable_depth_rendering()
        option = mujoco.MjvOption()
        option.geomgroup[_BALL_GROUP] = int(ball)
        r.update_scene(self.data, camera=camera if isinstance(camera, str) else camera.name, scene_option=option)
        image = r.render()
        if depth:
            r.disable_depth_rendering()
        return image

    def visible_fraction(self, camera: Camera | str) -> float:
        """The ground truth of occlusion: the fraction of the ball's image pixels not hidden by the arm (from
        segmentation images with and without the arm); 0 when the ball is out of view."""
        r, name = self._renderer, camera if isinstance(camera, str) else camera.name
        ball = self.model.ngeom - 1  # the last geom added
        r.enable_segmentation_rendering()
        try:
            r.update_scene(self.data, camera=name)
            seen = np.count_nonzero(r.render()[..., 0] == ball)
            alone = mujoco.MjvOption()
            alone.geomgroup[:] = 0
            alone.geomgroup[_BALL_GROUP] = 1
            r.update_scene(self.data, camera=name, scene_option=alone)
            whole = np.count_nonzero(r.render()[..., 0] == ball)
        finally:
            r.disable_segmentation_rendering()
        return seen / whole if whole else 0.0

    def close(self) -> None:
        """Free the GL context."""
        self._renderer.close()
