"""URDF files as kinematic trees: where a model is (a path, or a robot of ``example-robot-data``), its parse,
its tree of links, the chains in it.

A model is read with ``yourdfpy`` (an optional extra), without its meshes, and remembered per file and
modification time. :func:`robot_chains` describes the candidate serial chains of a model (``rhnc robots``).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import lru_cache
from importlib.metadata import PackageNotFoundError, distribution
from pathlib import Path
from xml.etree import ElementTree

from rhnc.errors import InputError

__all__ = ["ERD_PREFIX", "MOVING", "RobotChains", "UrdfError", "resolve_source", "robot_chains", "robot_names"]

ERD_PREFIX = "example-robot-data:"
MOVING = {"revolute": "revolute", "continuous": "revolute", "prismatic": "prismatic"}  # URDF type: chain kind


class UrdfError(InputError):
    """A URDF or a chain request is wrong; ``field`` names the argument at fault (``source``, ``base_link``,
    ``tip_link``, ``locked``, ``q_home``, ``q_min``, ``q_max``, ``qd_max``, ``tool_offset``)."""

    def __init__(self, field_name: str, message: str):
        super().__init__(message)
        self.field = field_name


def _robots_dir() -> Path:
    try:
        root = Path(str(distribution("example-robot-data").locate_file("cmeel.prefix/share/example-robot-data/robots")))
    except PackageNotFoundError:
        raise UrdfError("source", "example-robot-data is not installed: pip install 'rhnc[robots]'") from None
    if not root.is_dir():
        raise UrdfError("source", f"example-robot-data is installed but has no robots directory ({root})")
    return root


def robot_names() -> dict[str, Path]:
    """The URDF models of the installed ``example-robot-data``: ``{name: path}``, the name the file's stem
    (``<package>/<stem>`` where two packages share a stem)."""
    files = sorted(_robots_dir().glob("*/*/*.urdf"))
    stems = [f.stem for f in files]
    return {(f.stem if stems.count(f.stem) == 1 else f"{f.parts[-3]}/{f.stem}"): f for f in files}


def resolve_source(source: str | Path) -> Path:
    """The URDF file ``source`` names: a path, or ``"example-robot-data:<robot>"`` (see :func:`robot_names`)."""
    text = str(source)
    if text.startswith(ERD_PREFIX):
        name, names = text[len(ERD_PREFIX) :], robot_names()
        if name not in names:
            raise UrdfError("source", f"no robot {name!r} in example-robot-data; available: {', '.join(names)}")
        return names[name]
    path = Path(text)
    if not path.is_file():
        raise UrdfError("source", f"{path}: no such URDF file" + (" (a directory)" if path.is_dir() else ""))
    return path


def _load(path: Path):
    """The URDF's model (``yourdfpy``), no meshes loaded; any failure to parse is an :class:`UrdfError`."""
    return _parse(str(path.resolve()), path.stat().st_mtime_ns)


@lru_cache(maxsize=32)
def _parse(path: str, _stamp: int):
    """:func:`_load`, remembered per file and modification time (configs are validated often)."""
    try:
        import yourdfpy
    except ImportError:
        raise UrdfError("source", "reading URDF needs yourdfpy: pip install 'rhnc[robots]'") from None
    try:  # strict XML first: yourdfpy would recover a truncated file
        tag = ElementTree.parse(path).getroot().tag
    except (ElementTree.ParseError, OSError) as exc:
        raise UrdfError("source", f"{path}: not a valid URDF (not well-formed XML: {exc})") from None
    if tag != "robot":
        raise UrdfError("source", f"{path}: not a valid URDF (the root element is <{tag}>, not <robot>)")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            robot = yourdfpy.URDF.load(
                path,
                build_scene_graph=False,
                load_meshes=False,
                build_collision_scene_graph=False,
                load_collision_meshes=False,
            ).robot
    except Exception as exc:  # noqa: BLE001 - lxml, KeyError, ValueError...: the file is not a URDF we can read
        raise UrdfError("source", f"{path}: not a valid URDF ({exc.__class__.__name__}: {exc})") from None
    if not robot.links:
        raise UrdfError("source", f"{path}: not a valid URDF (no links)")
    return robot


def _tree(robot, where: str) -> tuple[dict, str]:
    """``({child link: joint}, root link)``; a link with two parents or a cycle (a closed chain) is refused."""
    links = {link.name for link in robot.links}
    parent_joint: dict = {}
    for j in robot.joints:
        for end in (j.parent, j.child):
            if end not in links:
                raise UrdfError("source", f"{where}: joint {j.name!r} refers to the unknown link {end!r}")
        if j.child in parent_joint:
            raise UrdfError(
                "source",
                f"{where}: a closed kinematic chain (link {j.child!r} is the child of joints "
                f"{parent_joint[j.child].name!r} and {j.name!r}); only trees are supported",
            )
        parent_joint[j.child] = j
    roots = sorted(links - set(parent_joint))
    if len(roots) != 1:
        raise UrdfError(
            "source",
            f"{where}: a closed kinematic chain (no root link: every link has a parent)"
            if not roots
            else f"{where}: several root links ({', '.join(roots)}); a URDF is one tree",
        )
    return parent_joint, roots[0]


def _path_to(parent_joint: dict, base: str, tip: str) -> list | None:
    """The joints from ``base`` down to ``tip``, or ``None`` when ``tip`` does not descend from ``base``."""
    out, link = [], tip
    while link != base:
        if link not in parent_joint:
            return None
        out.append(parent_joint[link])
        link = parent_joint[link].parent
    return out[::-1]


def _check_link(name: str, value: str, links: list[str]) -> None:
    if value not in links:
        raise UrdfError(name, f"no link {value!r}; links: {', '.join(links)}")


def _default_tip(parent_joint: dict, base: str, links: list[str]) -> str:
    leaves = [
        k
        for k in links
        if k not in {j.parent for j in parent_joint.values()}
        and _path_to(parent_joint, base, k) is not None
        and k != base
    ]
    if len(leaves) != 1:
        raise UrdfError(
            "tip_link",
            f"the chain from {base!r} has {len(leaves)} end links; choose tip_link among: " + ", ".join(leaves)
            if leaves
            else f"link {base!r} has no child link",
        )
    return leaves[0]


@dataclass(frozen=True)
class RobotChains:
    """The candidate serial chains of a URDF model.

    Attributes
    ----------
    name
        The robot's name (:func:`robot_names`' key, or the file's stem).
    path
        Its URDF file.
    base
        The root link, the default ``base_link``.
    tips
        ``{tip link: moving joints from the base}``: candidate ``tip_link`` values (see :func:`robot_chains`).
    error
        Why the file could not be read as a tree (then ``base`` is ``""`` and ``tips`` empty), else ``None``.
    """

    name: str
    path: Path
    base: str = ""
    tips: dict[str, int] = field(default_factory=dict)
    error: str | None = None


def robot_chains(name: str, path: Path, min_joints: int = 2) -> RobotChains:
    """The root link of the URDF at ``path`` and its candidate tips: the end links reached from the root through
    ``min_joints`` or more moving joints (revolute, continuous, prismatic; mimic joints not counted). A file
    that does not parse as one tree gives a :class:`RobotChains` with its ``error``."""
    try:
        robot = _load(path)
        parent_joint, root = _tree(robot, str(path))
    except UrdfError as exc:
        return RobotChains(name, path, error=str(exc))
    parents = {j.parent for j in parent_joint.values()}
    tips = {}
    for link in sorted(link.name for link in robot.links):
        if link == root or link in parents:
            continue
        path_joints = _path_to(parent_joint, root, link) or []
        count = sum(1 for j in path_joints if j.type in MOVING and j.mimic is None)
        if count >= min_joints:
            tips[link] = count
    return RobotChains(name, path, root, tips)
