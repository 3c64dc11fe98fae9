"""Scenes: the robot plus a scenario's world (floor, terrain boxes, light, camera).

``scene.xml`` is self-contained (the robot is inlined) and reads its meshes from
``assets/`` beside it (or, in the cache, from the model version's ``assets/``). Its
``half_sitting`` keyframe stands the robot with the centre of its soles on the midpoint of
the scenario's initial foot placements (when both feet are placed at t = 0).
"""

from __future__ import annotations

import hashlib
import shutil
import xml.etree.ElementTree as ET
from pathlib import Path

import mujoco
import numpy as np

from mcwalk.controller.scenario import Scenario, TerrainBox, load_scenario
from mcwalk.errors import ModelError

from . import constants as c
from .cache import ASSETS_DIR, RobotFiles, ensure_robot
from .romeo import num, write_mjcf
from .source import safe_name
from .variants import get_variant

SCENE_FILE = "scene.xml"
_FEET_NAMES = ("left_foot", "right_foot")


def _initial_feet_midpoint(scenario: Scenario | None) -> np.ndarray | None:
    """Midpoint of the initial foot placements in the world, [m], or ``None``."""
    if scenario is None:
        return None
    points = []
    for contact in scenario.contact_plan.contacts:
        if contact.name in _FEET_NAMES and contact.phases[0].start <= 0.0:
            points.append(contact.phases[0].position)
    return np.mean(points, axis=0) if len(points) == 2 else None


def _look_at(eye: np.ndarray, target: np.ndarray) -> str:
    """``xyaxes`` of a camera at ``eye`` looking at ``target`` (world z up)."""
    forward = (target - eye) / np.linalg.norm(target - eye)
    x_axis = np.cross(forward, (0.0, 0.0, 1.0))
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(x_axis, forward)
    return num(np.round(np.concatenate([x_axis, y_axis]), 6))


def _world(root: ET.Element, scenario: Scenario | None) -> None:
    visual = ET.Element("visual")
    ET.SubElement(visual, "headlight", {"diffuse": "0.5 0.5 0.5", "ambient": "0.3 0.3 0.3",
                                        "specular": "0 0 0"})
    ET.SubElement(visual, "global", {"offwidth": "1280", "offheight": "960", "azimuth": "140",
                                     "elevation": "-20"})
    ET.SubElement(visual, "quality", {"shadowsize": "4096"})
    root.insert(list(root).index(root.find("default")), visual)  # type: ignore[arg-type]
    asset = root.find("asset")
    if asset is None:
        raise ModelError("robot MJCF has no <asset>")
    ET.SubElement(asset, "texture", {"name": "skybox", "type": "skybox", "builtin": "gradient",
                                     "rgb1": "0.55 0.7 0.9", "rgb2": "0.1 0.15 0.25",
                                     "width": "512", "height": "512"})
    ET.SubElement(asset, "texture", {"name": "grid", "type": "2d", "builtin": "checker",
                                     "rgb1": "0.32 0.36 0.4", "rgb2": "0.24 0.27 0.3",
                                     "mark": "edge", "markrgb": "0.5 0.55 0.6",
                                     "width": "512", "height": "512"})
    ET.SubElement(asset, "material", {"name": "floor", "texture": "grid", "texrepeat": "8 8",
                                      "texuniform": "true", "reflectance": "0.1"})
    ET.SubElement(asset, "material", {"name": "terrain", "rgba": "0.72 0.6 0.45 1"})
    worldbody = root.find("worldbody")
    if worldbody is None:
        raise ModelError("robot MJCF has no <worldbody>")
    world = [
        ET.Element("light", {"name": "sun", "type": "directional", "pos": "2 -2 4",
                             "dir": "-0.4 0.4 -1", "diffuse": "0.7 0.7 0.7",
                             "castshadow": "true"}),
        ET.Element("geom", {"name": c.FLOOR_GEOM, "type": "plane", "size": "0 0 0.05",
                            "material": "floor", "contype": str(c.WORLD_CONTYPE),
                            "conaffinity": str(c.WORLD_CONAFFINITY)}),
    ]
    robot_geoms = {g.get("name") for g in worldbody.iter("geom")}
    for box in scenario.terrain if scenario is not None else ():
        world.append(_box(box, robot_geoms))
    for k, element in enumerate(world):
        worldbody.insert(k, element)


def _box(box: TerrainBox, taken: set[str | None]) -> ET.Element:
    if box.name in taken or box.name == c.FLOOR_GEOM:
        raise ModelError(f"terrain box name '{box.name}' clashes with a robot or floor geom")
    half = 0.5 * box.yaw
    return ET.Element("geom", {
        "name": box.name, "type": "box", "pos": num(box.center), "size": num(box.size / 2.0),
        "quat": num((np.cos(half), 0.0, 0.0, np.sin(half))), "material": "terrain",
        "contype": str(c.WORLD_CONTYPE), "conaffinity": str(c.WORLD_CONAFFINITY)})


def _place_robot(root: ET.Element, scenario: Scenario | None) -> None:
    """Shift the keyframe's base onto the initial feet and add the tracking camera."""
    body = root.find(f"worldbody/body[@name='{c.ROOT_BODY}']")
    key = root.find(f"keyframe/key[@name='{c.HALF_SITTING}']")
    if body is None or key is None:
        raise ModelError("robot MJCF lacks its root body or its half_sitting keyframe")
    qpos = np.array([float(v) for v in key.get("qpos", "").split()])
    target = _initial_feet_midpoint(scenario)
    if target is not None:  # the robot file's keyframe centres the soles on the origin
        qpos[0:3] += target
        key.set("qpos", num(qpos))
    eye = np.array([1.6, -2.4, 0.4])
    camera = ET.Element("camera", {"name": c.TRACKING_CAMERA, "mode": "trackcom",
                                   "pos": num(eye), "xyaxes": _look_at(eye, np.zeros(3)),
                                   "fovy": "50"})
    body.insert(1, camera)


def _hand_pads(root: ET.Element, thickness: float) -> None:
    """Give each hand geom a compliant pad ``thickness`` thick (see ``HAND_PAD_IMPEDANCE``)."""
    solimp = (*c.HAND_PAD_IMPEDANCE, thickness, *c.HAND_PAD_SOLIMP_SHAPE)
    for name in c.HAND_GEOMS:
        geom = root.find(f".//geom[@name='{name}']")
        if geom is None:
            raise ModelError(f"robot MJCF lacks the hand geom '{name}'")
        geom.set("margin", num(thickness))
        geom.set("solimp", num(solimp))


def _scene_tree(files: RobotFiles, scenario: Scenario | None, variant: str,
                meshdir: str) -> ET.Element:
    root = ET.parse(files.mjcf(variant)).getroot()
    compiler = root.find("compiler")
    if compiler is None:
        raise ModelError("robot MJCF has no <compiler>")
    compiler.set("meshdir", meshdir)
    root.set("model", f"{c.MODEL_NAME}_{scenario.name if scenario else 'floor'}")
    _world(root, scenario)
    _place_robot(root, scenario)
    if scenario is not None and scenario.hand_pad > 0.0:
        _hand_pads(root, scenario.hand_pad)
    return root


def build_scene(scenario: Scenario | None = None, out_dir: Path | str | None = None,
                variant: str | None = None) -> Path:
    """Write ``scene.xml``: the robot in a scenario's world (or on a bare floor).

    Args:
        scenario: The scenario whose terrain to build (``None``: floor only).
        out_dir: Directory to write ``scene.xml`` and ``assets/`` into. ``None``: a
            directory in the model cache (nothing is copied).
        variant: Actuator variant; ``None`` takes ``scenario.robot_variant``.

    Returns:
        The path of ``scene.xml``.

    Raises:
        UnknownNameError: Unknown variant.
        ModelError: The model cannot be generated or the terrain clashes with it.
    """
    name = get_variant(variant if variant is not None else
                       (scenario.robot_variant if scenario is not None else None)).name
    files = ensure_robot()
    if out_dir is None:
        tag = hashlib.sha256(ET.tostring(_scene_tree(files, scenario, name, "x"))).hexdigest()
        label = safe_name(scenario.name) if scenario is not None else "floor"
        directory = files.directory / "scenes" / f"{label}-{name}-{tag[:12]}"
        meshdir = f"../../{ASSETS_DIR}"
    else:
        directory = Path(out_dir)
        meshdir = ASSETS_DIR
        shutil.copytree(files.assets_dir, directory / ASSETS_DIR, dirs_exist_ok=True)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / SCENE_FILE
    write_mjcf(_scene_tree(files, scenario, name, meshdir), path)
    return path


def load_model(scenario: Scenario | str | Path | None = None,
               variant: str | None = None) -> mujoco.MjModel:
    """Compile the scene of a scenario (a :class:`Scenario`, a built-in name or a path).

    Raises:
        UnknownNameError: Unknown scenario or variant.
        ScenarioError: A malformed scenario file.
        ModelError: The model cannot be built or compiled.
    """
    if isinstance(scenario, str | Path):
        scenario = load_scenario(scenario)
    path = build_scene(scenario, variant=variant)
    try:
        return mujoco.MjModel.from_xml_path(str(path))
    except ValueError as exc:
        raise ModelError(f"MuJoCo cannot compile '{path}': {exc}") from None


def cli_build(scenario: str | Path | None, out_dir: str | Path | None) -> Path:
    """``mcwalk model build [SCENARIO] [--out DIR]``: write ``DIR/scene.xml``, return it.

    Args:
        scenario: Built-in scenario name or path of a scenario file (``None``: floor only).
        out_dir: Output directory (``None``: the model cache).
    """
    loaded = load_scenario(scenario) if scenario is not None else None
    return build_scene(loaded, out_dir=out_dir)
