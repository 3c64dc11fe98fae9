"""A typed reading of the URDF and SRDF: links, joints, inertias, meshes, named states.

Only what the generator needs is read. Fixed joints to massless links (sole, gripper,
sensor frames) are kept as joints of type ``fixed`` so that the generator can turn the
contact frames into sites.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from mcwalk.errors import ModelError

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Pose:
    """A URDF ``origin``: translation [m] and fixed-axis roll-pitch-yaw [rad]."""

    xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)
    rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def rotation(self) -> FloatArray:
        """``rotation_child_to_parent`` = Rz(yaw) Ry(pitch) Rx(roll), shape (3, 3)."""
        r, p, y = self.rpy
        cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
        return np.array([
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ])

    def quaternion(self) -> FloatArray:
        """The rotation as a unit quaternion ``(w, x, y, z)`` with ``w >= 0``."""
        r, p, y = (0.5 * a for a in self.rpy)
        cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
        quat = np.array([
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ])
        return quat if quat[0] >= 0.0 else -quat

    def is_identity(self) -> bool:
        """True for a zero translation and rotation."""
        return not any(self.xyz) and not any(self.rpy)


@dataclass(frozen=True)
class Inertial:
    """Mass [kg], CoM pose in the link frame, inertia about the CoM [kg m^2]."""

    mass: float
    origin: Pose
    ixx: float
    iyy: float
    izz: float
    ixy: float
    ixz: float
    iyz: float


@dataclass(frozen=True)
class Link:
    """A URDF link: its inertial (``None`` if massless) and mesh URIs."""

    name: str
    inertial: Inertial | None
    visual_mesh: str | None
    collision_mesh: str | None


@dataclass(frozen=True)
class Joint:
    """A URDF joint. Limits are ``None`` for fixed joints.

    Attributes:
        lower, upper: Position limits, in [rad].
        effort: Effort limit, in [N m].
        velocity: Velocity limit, in [rad/s].
    """

    name: str
    type: str
    parent: str
    child: str
    origin: Pose
    axis: tuple[float, float, float]
    lower: float | None
    upper: float | None
    effort: float | None
    velocity: float | None


@dataclass(frozen=True)
class Urdf:
    """A parsed URDF: links by name, joints in file order, the root link."""

    name: str
    links: dict[str, Link]
    joints: tuple[Joint, ...]
    root: str

    def children(self, link: str) -> list[Joint]:
        """Joints whose parent is ``link``, in file order."""
        return [j for j in self.joints if j.parent == link]

    def total_mass(self) -> float:
        """Sum of the links' masses, in [kg]."""
        return sum(link.inertial.mass for link in self.links.values() if link.inertial)


def _floats(text: str | None, count: int, default: float = 0.0) -> tuple[float, ...]:
    if text is None:
        return (default,) * count
    values = tuple(float(v) for v in text.split())
    if len(values) != count:
        raise ModelError(f"expected {count} numbers, got '{text}'")
    return values


def _pose(element: ET.Element | None) -> Pose:
    if element is None:
        return Pose()
    xyz = _floats(element.get("xyz"), 3)
    rpy = _floats(element.get("rpy"), 3)
    return Pose(xyz=(xyz[0], xyz[1], xyz[2]), rpy=(rpy[0], rpy[1], rpy[2]))


def _mesh(link: ET.Element, tag: str) -> str | None:
    meshes = [m.get("filename", "") for m in link.findall(f"{tag}/geometry/mesh")]
    if len(meshes) > 1:
        raise ModelError(f"link '{link.get('name')}' has several {tag} meshes")
    return meshes[0] if meshes else None


def _link(element: ET.Element) -> Link:
    name = element.get("name", "")
    inertial_el = element.find("inertial")
    inertial = None
    if inertial_el is not None:
        mass_el, inertia_el = inertial_el.find("mass"), inertial_el.find("inertia")
        if mass_el is None or inertia_el is None:
            raise ModelError(f"link '{name}': inertial without mass or inertia")
        i = {k: float(inertia_el.get(k, "0")) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")}
        inertial = Inertial(mass=float(mass_el.get("value", "0")),
                            origin=_pose(inertial_el.find("origin")), **i)
        if inertial.mass <= 0.0:
            inertial = None
    return Link(name=name, inertial=inertial, visual_mesh=_mesh(element, "visual"),
                collision_mesh=_mesh(element, "collision"))


def _joint(element: ET.Element) -> Joint:
    name = element.get("name", "")
    parent, child = element.find("parent"), element.find("child")
    if parent is None or child is None:
        raise ModelError(f"joint '{name}' lacks a parent or a child")
    axis_el = element.find("axis")
    axis = _floats(axis_el.get("xyz") if axis_el is not None else None, 3, 0.0)
    limit = element.find("limit")
    def lim(key: str) -> float | None:
        return float(limit.get(key, "nan")) if limit is not None else None
    return Joint(name=name, type=element.get("type", ""), parent=parent.get("link", ""),
                 child=child.get("link", ""), origin=_pose(element.find("origin")),
                 axis=(axis[0], axis[1], axis[2]), lower=lim("lower"), upper=lim("upper"),
                 effort=lim("effort"), velocity=lim("velocity"))


def read_urdf(path: Path) -> Urdf:
    """Parse a URDF file.

    Raises:
        ModelError: The file is not a URDF with a single root link.
    """
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ModelError(f"cannot read URDF '{path}': {exc}") from None
    links = {link.name: link for link in map(_link, root.findall("link"))}
    joints = tuple(_joint(j) for j in root.findall("joint"))
    roots = sorted(set(links) - {j.child for j in joints})
    if len(roots) != 1:
        raise ModelError(f"URDF '{path}' must have one root link, found {roots}")
    return Urdf(name=root.get("name", ""), links=links, joints=joints, root=roots[0])


def read_group_state(path: Path, state: str) -> dict[str, float]:
    """The joint values of an SRDF ``group_state``, in [rad].

    Raises:
        ModelError: The file cannot be read or has no such state.
    """
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise ModelError(f"cannot read SRDF '{path}': {exc}") from None
    for element in root.findall("group_state"):
        if element.get("name") == state:
            return {j.get("name", ""): float(j.get("value", "0")) for j in element.findall("joint")}
    raise ModelError(f"SRDF '{path}' has no group_state '{state}'")
