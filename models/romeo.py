"""The generator: example-robot-data's ``romeo_small.urdf`` -> MJCF (one file per variant).

What it does to the URDF (the README lists the same edits):

- the massless URDF root ``base_link`` is dropped and the pelvis ``body`` gets a free
  joint; it is the first body under the world (mink's ``ComTask`` reads body 1's subtree);
- the 31 revolute joints keep their axes and limits; each gets armature, damping, an
  ``actuatorfrcrange`` and a position servo whose ``forcerange`` is the (variant's) effort;
- links keep their URDF mass, CoM and inertia, except two right-arm links whose ``izz`` is
  a factor 10 too small in the URDF (it breaks the triangle inequality; see
  :data:`INERTIA_FIXES`);
- massless links on fixed joints (soles, grippers, sensors) become sites on their parent,
  plus the contact sites of :mod:`mcwalk.models.constants`;
- visual meshes are converted to STL, collision geometry is a box per foot, a sphere per
  hand and the convex hull of the URDF's collision mesh for the other links;
- a ``half_sitting`` keyframe from the SRDF, the base placed so that the sole centres are
  at z = 0 on either side of the world origin (their midpoint at x = y = 0).
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mcwalk.errors import ModelError

from . import constants as c
from .meshes import MeshPart, convert_collision_hull, convert_visual
from .source import RomeoSource
from .urdf import FloatArray, Inertial, Joint, Urdf, read_group_state
from .variants import ActuatorVariant

#: Simulation time step, in [s].
TIMESTEP = 0.002
#: Servo stiffness: the position error, in [rad], at which a servo reaches the URDF effort.
SATURATION_ERROR = 0.02
#: Servo damping as a fraction of the stiffness, in [s].
DAMPING_TIME = 0.03
#: Reflected rotor inertia per joint group, in [kg m^2] (chosen, the URDF has none).
ARMATURE = {"legs": 0.05, "trunk": 0.05, "arms": 0.02, "head": 0.01, "wrists": 0.01}
#: Viscous joint damping, in [N m s/rad] (chosen, the URDF has none).
JOINT_DAMPING = 0.1
#: Multiplicative corrections of URDF inertia entries: link -> (entry, factor).
INERTIA_FIXES = {"RShoulderYawLink": ("izz", 10.0), "RElbowYawLink": ("izz", 10.0)}
_CONTACT_SITE_LINKS = {"l_sole": c.LEFT_SOLE_SITE, "r_sole": c.RIGHT_SOLE_SITE,
                       "l_wrist": c.LEFT_HAND_SITE, "r_wrist": c.RIGHT_HAND_SITE}
_FOOT_GEOM = {c.LEFT_FOOT_BODY: c.LEFT_FOOT_GEOM, c.RIGHT_FOOT_BODY: c.RIGHT_FOOT_GEOM}
_HAND_GEOM = {c.LEFT_HAND_BODY: c.LEFT_HAND_GEOM, c.RIGHT_HAND_BODY: c.RIGHT_HAND_GEOM}


def num(values: float | FloatArray | tuple[float, ...] | list[float]) -> str:
    """Shortest round-trip text of one or several numbers (``-0`` printed as ``0``)."""
    out = []
    for v in np.atleast_1d(np.asarray(values, dtype=float)):
        text = repr(float(v))
        text = text[:-2] if text.endswith(".0") else text
        out.append("0" if text == "-0" else text)
    return " ".join(out)


@dataclass(frozen=True)
class RobotAssets:
    """The converted meshes: visual parts and collision hull file per link."""

    visual: dict[str, list[MeshPart]]
    hulls: dict[str, str]


def convert_meshes(urdf: Urdf, source: RomeoSource, assets_dir: Path) -> RobotAssets:
    """Convert every visual and collision mesh of the URDF into ``assets_dir``."""
    assets_dir.mkdir(parents=True, exist_ok=True)
    visual, hulls = {}, {}
    for name in sorted(urdf.links):
        link = urdf.links[name]
        if link.visual_mesh:
            path = source.resolve(link.visual_mesh)
            visual[name] = convert_visual(path, assets_dir, path.stem)
        if link.collision_mesh and name not in _FOOT_GEOM and name not in _HAND_GEOM:
            path = source.resolve(link.collision_mesh)
            hulls[name] = convert_collision_hull(path, assets_dir, path.stem)
    return RobotAssets(visual=visual, hulls=hulls)


def _armature(joint: str) -> float:
    for group in ("wrists", "legs", "trunk", "arms", "head"):
        if joint in c.JOINT_GROUPS[group]:
            return ARMATURE[group]
    raise ModelError(f"joint '{joint}' is in no armature group")


def _fixed_inertial(link: str, inertial: Inertial) -> tuple[FloatArray, FloatArray]:
    """CoM position in the link frame [m] and inertia matrix about it [kg m^2]."""
    values = {k: getattr(inertial, k) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz")}
    if link in INERTIA_FIXES:
        entry, factor = INERTIA_FIXES[link]
        values[entry] *= factor
    v = values
    inertia = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]],
                        [v["ixz"], v["iyz"], v["izz"]]])
    rotation = inertial.origin.rotation()
    inertia = rotation @ inertia @ rotation.T
    eig = np.linalg.eigvalsh(inertia)
    if eig[0] <= 0.0 or eig[0] + eig[1] < eig[2]:
        raise ModelError(f"link '{link}': inertia eigenvalues {eig} are not physical")
    return np.array(inertial.origin.xyz), inertia


def _joint_transform(joint: Joint, q: float) -> FloatArray:
    """Homogeneous ``transform_child_to_parent`` of a joint at angle ``q`` [rad]."""
    axis = np.array(joint.axis) / np.linalg.norm(joint.axis) if joint.type != "fixed" else None
    rotation = joint.origin.rotation()
    if axis is not None:
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        rotation = rotation @ (np.eye(3) + np.sin(q) * k + (1 - np.cos(q)) * k @ k)
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = rotation, joint.origin.xyz
    return out


def link_in_root(urdf: Urdf, link: str, q: dict[str, float]) -> FloatArray:
    """Homogeneous placement of ``link`` in the root body, at joint angles ``q`` [rad]."""
    by_child = {j.child: j for j in urdf.joints}
    transform = np.eye(4)
    while link != c.ROOT_BODY:
        joint = by_child[link]
        transform = _joint_transform(joint, q.get(joint.name, 0.0)) @ transform
        link = joint.parent
    return transform


def sole_site_offset(link: str) -> tuple[float, float, float]:
    """Centre of the sole rectangle in the URDF sole frame ``l_sole``/``r_sole``, [m]."""
    x, y, z = c.SOLE_CENTER_IN_URDF_SOLE
    return (x, y if link == "l_sole" else -y, z)


class _TreeWriter:
    """Writes the body tree of one variant."""

    def __init__(self, urdf: Urdf, assets: RobotAssets, variant: ActuatorVariant) -> None:
        self.urdf, self.assets, self.efforts = urdf, assets, variant.effort_limits()
        self.joint_order: list[str] = []

    def body(self, parent: ET.Element, link: str, joint: Joint | None,
             base: FloatArray) -> None:
        attrs = ({"name": link, "pos": num(base)} if joint is None else
                 {"name": link, "pos": num(joint.origin.xyz)})
        if joint is not None and any(joint.origin.rpy):
            attrs["quat"] = num(joint.origin.quaternion())
        body = ET.SubElement(parent, "body", attrs)
        if joint is None:
            ET.SubElement(body, "freejoint", {"name": c.ROOT_JOINT})
        else:
            self._joint(body, joint)
        inertial = self.urdf.links[link].inertial
        if inertial is None:
            raise ModelError(f"moving link '{link}' has no mass")
        com, inertia = _fixed_inertial(link, inertial)
        ET.SubElement(body, "inertial", {"pos": num(com), "mass": num(inertial.mass),
                                         "fullinertia": num(inertia[[0, 1, 2, 0, 0, 1],
                                                                    [0, 1, 2, 1, 2, 2]])})
        for k, part in enumerate(self.assets.visual.get(link, [])):
            ET.SubElement(body, "geom", {"name": f"{link}_visual_{k}", "class": "visual",
                                         "mesh": Path(part.file_name).stem,
                                         "material": _material_name(part.rgba)})
        self._collision(body, link)
        for child in self.urdf.children(link):
            if child.type == "fixed":
                self._site(body, child)
            elif child.type == "revolute":
                self.body(body, child.child, child, base)
            else:
                raise ModelError(f"joint '{child.name}' has unsupported type '{child.type}'")

    def _joint(self, body: ET.Element, joint: Joint) -> None:
        if joint.lower is None or joint.upper is None or joint.name not in self.efforts:
            raise ModelError(f"joint '{joint.name}' lacks limits or is not in JOINT_NAMES")
        effort = self.efforts[joint.name]
        self.joint_order.append(joint.name)
        ET.SubElement(body, "joint", {
            "name": joint.name, "axis": num(joint.axis), "range": num((joint.lower, joint.upper)),
            "armature": num(_armature(joint.name)), "damping": num(JOINT_DAMPING),
            "actuatorfrcrange": num((-effort, effort))})

    def _collision(self, body: ET.Element, link: str) -> None:
        if link in _FOOT_GEOM:
            sole = next(j for j in self.urdf.children(link) if j.child.endswith("_sole"))
            center = (np.array(sole.origin.xyz) + sole_site_offset(sole.child)
                      + (0.0, 0.0, c.FOOT_THICKNESS / 2.0))
            size = (c.FOOT_LENGTH / 2.0, c.FOOT_WIDTH / 2.0, c.FOOT_THICKNESS / 2.0)
            ET.SubElement(body, "geom", {"name": _FOOT_GEOM[link], "class": "collision",
                                         "type": "box", "pos": num(center), "size": num(size)})
        elif link in _HAND_GEOM:
            ET.SubElement(body, "geom", {"name": _HAND_GEOM[link], "class": "collision",
                                         "type": "sphere", "size": num(c.HAND_SPHERE_RADIUS),
                                         "pos": num(c.HAND_SPHERE_CENTER_IN_WRIST)})
            ET.SubElement(body, "site", {"name": _CONTACT_SITE_LINKS[link], "class": "contact",
                                         "pos": num(c.HAND_SPHERE_CENTER_IN_WRIST)})
        elif link in self.assets.hulls:
            ET.SubElement(body, "geom", {"name": f"{link}_collision", "class": "collision",
                                         "type": "mesh",
                                         "mesh": Path(self.assets.hulls[link]).stem})

    def _site(self, body: ET.Element, joint: Joint) -> None:
        link = self.urdf.links[joint.child]
        if link.inertial is not None or self.urdf.children(link.name):
            raise ModelError(f"fixed joint '{joint.name}' leads to a link with mass or children")
        attrs = {"name": link.name, "class": "frame", "pos": num(joint.origin.xyz)}
        if any(joint.origin.rpy):
            attrs["quat"] = num(joint.origin.quaternion())
        ET.SubElement(body, "site", attrs)
        if link.name in ("l_sole", "r_sole"):
            pos = np.array(joint.origin.xyz) + sole_site_offset(link.name)
            ET.SubElement(body, "site", {"name": _CONTACT_SITE_LINKS[link.name],
                                         "class": "contact", "pos": num(pos)})


def _material_name(rgba: tuple[float, ...]) -> str:
    return "romeo_" + "_".join(f"{round(v * 255):03d}" for v in rgba)


def _defaults(root: ET.Element) -> None:
    default = ET.SubElement(ET.SubElement(root, "default"), "default", {"class": "romeo"})
    ET.SubElement(ET.SubElement(default, "default", {"class": "visual"}), "geom", {
        "type": "mesh", "contype": "0", "conaffinity": "0", "group": str(c.VISUAL_GROUP)})
    ET.SubElement(ET.SubElement(default, "default", {"class": "collision"}), "geom", {
        "contype": str(c.ROBOT_CONTYPE), "conaffinity": str(c.ROBOT_CONAFFINITY),
        "group": str(c.COLLISION_GROUP), "rgba": "0.9 0.4 0.2 0.5"})
    ET.SubElement(ET.SubElement(default, "default", {"class": "contact"}), "site", {
        "group": "4", "size": "0.01", "rgba": "0.1 0.8 0.2 1"})
    ET.SubElement(ET.SubElement(default, "default", {"class": "frame"}), "site", {
        "group": "5", "size": "0.005"})


def build_robot_mjcf(urdf: Urdf, srdf: Path, assets: RobotAssets, variant: ActuatorVariant,
                     meshdir: str = "assets") -> ET.Element:
    """The ``<mujoco>`` element of the robot alone (no floor), for one actuator variant.

    Args:
        urdf: The parsed ``romeo_small.urdf``.
        srdf: ``romeo_small.srdf``, which holds the ``half_sitting`` joint values.
        assets: The converted meshes (see :func:`convert_meshes`).
        variant: Effort limits of the actuators.
        meshdir: Directory of the STL files, relative to the MJCF file.

    Raises:
        ModelError: The URDF does not have the expected structure.
    """
    waist = next((j for j in urdf.children(urdf.root) if j.child == c.ROOT_BODY), None)
    if waist is None or waist.type != "fixed" or not waist.origin.is_identity():
        raise ModelError(f"expected '{urdf.root}' fixed at identity to '{c.ROOT_BODY}'")
    posture = read_group_state(srdf, c.HALF_SITTING)
    missing = [j for j in c.JOINT_NAMES if j not in posture]
    if missing:
        raise ModelError(f"SRDF '{c.HALF_SITTING}' lacks joints {missing}")
    soles = np.array([(link_in_root(urdf, s, posture) @ (*sole_site_offset(s), 1.0))[:3]
                      for s in ("l_sole", "r_sole")])
    # Base placement of the keyframe: sole centres straddling the world origin, at z = 0.
    base = -np.array([soles[:, 0].mean(), soles[:, 1].mean(), soles[:, 2].min()])
    root = ET.Element("mujoco", {"model": c.MODEL_NAME})
    ET.SubElement(root, "compiler", {"angle": "radian", "meshdir": meshdir,
                                     "autolimits": "true", "inertiafromgeom": "false"})
    ET.SubElement(root, "option", {"timestep": num(TIMESTEP), "integrator": "implicitfast"})
    _defaults(root)
    asset = ET.SubElement(root, "asset")
    parts = [p for link in sorted(assets.visual) for p in assets.visual[link]]
    for rgba in sorted({p.rgba for p in parts}):
        ET.SubElement(asset, "material", {"name": _material_name(rgba), "rgba": num(rgba),
                                          "specular": "0.3", "shininess": "0.4"})
    files = [p.file_name for p in parts] + [assets.hulls[k] for k in sorted(assets.hulls)]
    for file_name in files:
        ET.SubElement(asset, "mesh", {"name": Path(file_name).stem, "file": file_name})
    worldbody = ET.SubElement(root, "worldbody")
    writer = _TreeWriter(urdf, assets, variant)
    holder = ET.Element("holder")
    writer.body(holder, c.ROOT_BODY, None, base)
    robot = holder[0]
    robot.set("childclass", "romeo")
    worldbody.append(robot)
    if tuple(writer.joint_order) != c.JOINT_NAMES:
        raise ModelError(f"MJCF joint order {writer.joint_order} differs from JOINT_NAMES")
    actuator = ET.SubElement(root, "actuator")
    efforts = variant.effort_limits()
    for name in c.JOINT_NAMES:
        joint = next(j for j in urdf.joints if j.name == name)
        kp = c.EFFORT_LIMITS[name] / SATURATION_ERROR
        ET.SubElement(actuator, "position", {
            "name": name, "joint": name, "kp": num(kp), "kv": num(kp * DAMPING_TIME),
            "ctrlrange": num((joint.lower or 0.0, joint.upper or 0.0)),
            "forcerange": num((-efforts[name], efforts[name]))})
    joints = np.array([posture[j] for j in c.JOINT_NAMES])
    qpos = np.concatenate([base, (1.0, 0.0, 0.0, 0.0), joints])
    ET.SubElement(ET.SubElement(root, "keyframe"), "key", {
        "name": c.HALF_SITTING, "qpos": num(qpos), "ctrl": num(joints)})
    return root


def write_mjcf(root: ET.Element, path: Path) -> None:
    """Write an MJCF element tree, indented, with a fixed header (byte-reproducible)."""
    tree = ET.ElementTree(root)
    ET.indent(tree, space="  ")
    text = ET.tostring(root, encoding="unicode")
    header = ("<!-- Generated by mcwalk.models from example-robot-data's romeo_small.urdf; "
              "do not edit (see models/README.md). -->\n")
    # Write then rename: parallel runs (sweeps) may build the same scene at once, and a
    # reader must never see a half-written file.
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(header + text + "\n", encoding="utf-8")
    os.replace(tmp, path)
