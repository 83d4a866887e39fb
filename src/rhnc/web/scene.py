"""What the page draws for each served controller: the scene description, and a URDF robot's files.

A URDF arm is drawn from its own model: the server sends the URDF with its ``<visual>`` meshes renamed to
served paths (``meshes/<controller>/<k>.<ext>``) and its collision geometry dropped, and serves exactly
those mesh files (STL and COLLADA, the formats the page's loader reads); the page poses it by joint name.
A ``package://PKG/...`` mesh is looked for in the installed ``example-robot-data`` share directory and in
the URDF's ancestors named ``PKG``. The DH arms (planar, iCub) have no meshes: the page draws clean link
geometry through the joint positions the server sends with each state (``links``).
"""

from __future__ import annotations

from pathlib import Path
from xml.etree import ElementTree

import numpy as np

from rhnc.arms.urdf_source import _robots_dir
from rhnc.errors import InputError

__all__ = ["MESH_TYPES", "UrdfFiles", "scene_description", "urdf_files"]

MESH_TYPES = {".stl": "model/stl", ".dae": "model/vnd.collada+xml"}  # what urdf-loader reads by default


def _finite_or_none(a) -> list:
    """A list for JSON, infinite values as ``null``."""
    return [float(v) if np.isfinite(v) else None for v in np.asarray(a, float).ravel()]


def scene_description(served) -> dict:
    """The page's description of a served controller: task, arm, limits, the drawing (``urdf`` or ``links``)."""
    cfg, arm, ctrl = served.cfg, served.arm, served.controller
    urdf = getattr(arm, "kind", "") == "urdf"
    out = {
        "name": served.name,
        "task": cfg.task.name,
        "arm": cfg.task.arm,
        "space": cfg.task.space,
        "nc": int(arm.nc),
        "dt": float(cfg.dynamics.dt),
        "horizon": int(ctrl.stages),
        "depth": int(ctrl.depth),
        "plant": cfg.plant.model,
        "n_joints": int(arm.n_joints),
        "q_min": _finite_or_none(arm.q_min),
        "q_max": _finite_or_none(arm.q_max),
        "q_home": _finite_or_none(arm.q_home),
        "qd_max": _finite_or_none(arm.qd_max),
        "joint_speed_max": float(cfg.plant.joint_speed_max),
        "workspace_center": _finite_or_none(arm.workspace_center),
        "workspace_radius": float(arm.workspace_radius),
        "draw": "urdf" if urdf else "links",
    }
    if urdf:
        out |= {
            "urdf": f"robots/{served.name}.urdf",
            "joint_names": list(arm.joint_names),
            "locked": {k: float(v) for k, v in arm.locked.items()},
            "base_link": arm.base_link,
            "tip_link": arm.tip_link,
        }
    return out


class UrdfFiles:
    """A URDF arm's served files: ``urdf`` (the rewritten model, bytes) and ``meshes`` (``{name: path}``)."""

    def __init__(self, urdf: bytes, meshes: dict[str, Path]):
        self.urdf, self.meshes = urdf, meshes


def _resolve_mesh(filename: str, urdf_path: Path) -> Path | None:
    """The file a URDF mesh ``filename`` names, or ``None`` when it is not found."""
    if filename.startswith("package://"):
        pkg, _, rest = filename[len("package://") :].partition("/")
        places = []
        try:
            places.append(_robots_dir().parents[1] / pkg / rest)  # .../share/<pkg>/...
        except InputError:
            pass  # example-robot-data is not installed: only the URDF's own tree
        places += [parent / rest for parent in urdf_path.parents if parent.name == pkg]
        return next((p for p in places if p.is_file()), None)
    path = Path(filename[len("file://") :] if filename.startswith("file://") else filename)
    path = path if path.is_absolute() else urdf_path.parent / path
    return path if path.is_file() else None


def urdf_files(name: str, source: Path) -> UrdfFiles:
    """The files the page loads to draw the URDF arm of controller ``name`` from its model file ``source``
    (the arm's ``source``): the model with the visual meshes renamed, and the meshes."""
    path = Path(source)
    root = ElementTree.parse(path).getroot()
    meshes: dict[str, Path] = {}
    for link in root.iter("link"):
        for el in link.findall("collision"):
            link.remove(el)
        for visual in link.findall("visual"):
            mesh = visual.find("geometry/mesh")
            if mesh is None:
                continue  # a box, cylinder or sphere: drawn as it is
            found = _resolve_mesh(mesh.get("filename", ""), path)
            if found is None or found.suffix.lower() not in MESH_TYPES:
                link.remove(visual)  # missing or of a format the page cannot read: the link is drawn without it
                continue
            served = f"{len(meshes)}{found.suffix.lower()}"
            meshes[served] = found
            mesh.set("filename", f"meshes/{name}/{served}")  # relative to the page
    for tag in ("gazebo", "transmission"):
        for el in root.findall(tag):
            root.remove(el)
    return UrdfFiles(ElementTree.tostring(root, encoding="utf-8", xml_declaration=True), meshes)
