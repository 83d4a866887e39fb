"""The MuJoCo model of a URDF arm, from the robot's own URDF (its inertias kept, its meshes dropped).

MuJoCo reads URDF itself. Before it does, the file is rewritten so that only
the arm's chain moves: visual and collision elements are removed (the plant
has no contacts, and mesh files need not exist), every moving joint off the
chain becomes fixed at 0 and every locked joint fixed at its value (folded
into the joint's origin), and a link without an inertial gets a negligible
one. Static links are kept as bodies (no fusing), so the end-effector site
sits on the body of the last moving joint's child link at the chain's tool
transform. An inertia tensor that is not positive definite is raised to
one that is. Joint limits, damping, friction and the motors' torque limits (``effort``) come from the URDF; the chain's
joints get the motor armature and a velocity actuator each, as the DH plant's.
"""

from __future__ import annotations

from xml.etree import ElementTree

import numpy as np

from rhnc.arms.chain import SerialChain

__all__ = ["urdf_model", "urdf_spec", "rpy"]

_TINY = {"mass": "1e-6", "inertia": "1e-9"}  # [kg], [kg m^2]: a massless link's stand-in


def rpy(R: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw ``(3,)`` of a rotation matrix, ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    pitch = np.arctan2(-R[2, 0], np.hypot(R[2, 1], R[2, 2]))
    if np.hypot(R[2, 1], R[2, 2]) < 1e-12:  # pitch +-pi/2: only yaw - roll (or yaw + roll) is defined
        return np.array([0.0, pitch, np.arctan2(-R[0, 1], R[1, 1])])
    return np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])])


def _repair_inertia(el) -> None:
    """An inertia tensor that is not positive definite (some URDFs have them) made so: its eigenvalues raised
    to at least ``1e-9 kg m^2``, its axes kept (MuJoCo refuses the model otherwise)."""
    if el is None:
        return
    names = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    v = dict(zip(names, (float(el.get(k, 0.0)) for k in names)))
    inertia = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]], [v["ixz"], v["iyz"], v["izz"]]])
    w, V = np.linalg.eigh(inertia)
    if w.min() > 1e-9:
        return
    fixed = (V * np.maximum(w, float(_TINY["inertia"]))) @ V.T
    for k, (i, j) in zip(names, ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))):
        el.set(k, f"{fixed[i, j]:.17g}")


def _origin(joint) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    el, T = joint.find("origin"), np.eye(4)
    if el is not None:
        T[:3, :3] = Rotation.from_euler("xyz", [float(v) for v in el.get("rpy", "0 0 0").split()]).as_matrix()
        T[:3, 3] = [float(v) for v in el.get("xyz", "0 0 0").split()]
    return T


def _fix(joint, value: float, kind: str) -> None:
    """Make ``joint`` fixed, its motion by ``value`` folded into its origin."""
    if value:
        axis_el = joint.find("axis")
        axis = np.array([float(v) for v in (axis_el.get("xyz") if axis_el is not None else "1 0 0").split()])
        one = SerialChain(origins=_origin(joint)[None], kinds=(kind,), axes=(axis / np.linalg.norm(axis))[None])
        T = one.fkine(np.array([value]))
        el = joint.find("origin")
        if el is None:
            el = ElementTree.SubElement(joint, "origin")
        el.set("xyz", " ".join(f"{v:.17g}" for v in T[:3, 3]))
        el.set("rpy", " ".join(f"{v:.17g}" for v in rpy(T[:3, :3])))
    for tag in ("axis", "limit", "dynamics", "mimic", "calibration", "safety_controller"):
        for el in joint.findall(tag):
            joint.remove(el)
    joint.set("type", "fixed")


def _rewrite(arm) -> tuple[str, str | None]:
    """The URDF text MuJoCo reads (see the module docstring) and the link the end-effector site goes on."""
    root = ElementTree.parse(arm.source).getroot()
    for tag in ("transmission", "gazebo"):
        for el in root.findall(tag):
            root.remove(el)
    for link in root.findall("link"):
        for tag in ("visual", "collision"):
            for el in link.findall(tag):
                link.remove(el)
        if link.find("inertial") is None:
            inertial = ElementTree.SubElement(link, "inertial")
            ElementTree.SubElement(inertial, "mass", value=_TINY["mass"])
            ElementTree.SubElement(
                inertial,
                "inertia",
                ixx=_TINY["inertia"],
                iyy=_TINY["inertia"],
                izz=_TINY["inertia"],
                ixy="0",
                ixz="0",
                iyz="0",
            )
        _repair_inertia(link.find("inertial/inertia"))
    tip_body = None
    for joint in root.findall("joint"):
        name, kind = joint.get("name"), joint.get("type")
        if kind == "fixed" or name in arm.joint_names:
            child = joint.find("child")
            if name == arm.joint_names[-1] and child is not None:
                tip_body = child.get("link")
            continue
        _fix(joint, arm.locked.get(name, 0.0), "prismatic" if kind == "prismatic" else "revolute")
    mj = ElementTree.SubElement(root, "mujoco")
    ElementTree.SubElement(mj, "compiler", discardvisual="true", fusestatic="false", balanceinertia="true")
    return ElementTree.tostring(root, encoding="unicode"), tip_body


def urdf_model(arm, *, timestep: float = 0.001, armature: float = 0.01, gravity_compensation: bool = False):
    """``(model, base_body)``: the compiled MuJoCo model of a URDF arm and the id of its base link's body.

    ``qpos`` is the arm's ``q`` (the chain's joints are the only moving ones, in chain order); the
    site ``ee`` is the end effector; gravity ``(0, 0, -9.81)`` acts along the URDF root frame's z,
    cancelled at the joints with ``gravity_compensation``.
    """
    import mujoco

    model = urdf_spec(arm, timestep=timestep, armature=armature, gravity_compensation=gravity_compensation).compile()
    return model, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, arm.base_link)


def urdf_spec(arm, *, timestep: float = 0.001, armature: float = 0.01, gravity_compensation: bool = False):
    """The ``mujoco.MjSpec`` :func:`urdf_model` compiles (for adding to the scene, e.g. cameras)."""
    import mujoco

    text, tip_body = _rewrite(arm)
    spec = mujoco.MjSpec.from_string(text)
    spec.modelname = arm.name
    spec.option.timestep = timestep
    spec.option.gravity = [0.0, 0.0, -9.81]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    names = [j.name for j in spec.joints]
    if names != list(arm.joint_names):
        raise RuntimeError(f"MuJoCo's joints {names} are not the chain's {list(arm.joint_names)}")
    for j in spec.joints:
        j.armature = armature
    for b in spec.bodies:
        b.gravcomp = float(gravity_compensation)
    tool, quat = arm.chain.tool, np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(tool[:3, :3]).ravel())
    site = spec.body(tip_body).add_site()
    site.name, site.pos, site.quat, site.size = "ee", tool[:3, 3], quat, [0.008, 0.008, 0.008]
    for i, name in enumerate(arm.joint_names):
        act = spec.add_actuator()
        act.name, act.target, act.trntype = f"vel{i}", name, mujoco.mjtTrn.mjTRN_JOINT
        act.set_to_velocity(kv=1.0)
    return spec
