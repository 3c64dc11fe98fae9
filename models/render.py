"""Headless still renders of a scene (the robot at ``half_sitting`` in a scenario's world).

Run ``MUJOCO_GL=egl python -m mcwalk.models render [SCENARIO ...] --out docs/img`` to
write ``scene_<name>.png`` per scenario.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from mcwalk.controller.scenario import Scenario

from . import constants as c
from .scene import build_scene

WIDTH, HEIGHT = 960, 720


def render_scene(scenario: Scenario | None, path: Path, azimuth: float = 225.0,
                 elevation: float = -18.0) -> Path:
    """Render the scene of ``scenario`` with the robot at ``half_sitting`` into a PNG.

    The free camera looks at the middle of the robot and the terrain, from ``azimuth`` and
    ``elevation`` in [deg].

    Returns:
        ``path``.
    """
    from PIL import Image  # matplotlib depends on Pillow; imported here as only this uses it

    model = mujoco.MjModel.from_xml_path(str(build_scene(scenario)))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(c.HALF_SITTING).id)
    mujoco.mj_forward(model, data)
    points = [data.xpos[1] - (0.0, 0.0, 0.3)]
    for box in scenario.terrain if scenario is not None else ():
        points.append(box.center)
    low, high = np.min(points, axis=0), np.max(points, axis=0)
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = (low + high) / 2.0 + (0.0, 0.0, 0.1)
    camera.distance = 2.4 + 0.8 * float(np.linalg.norm(high[:2] - low[:2]))
    camera.azimuth, camera.elevation = azimuth, elevation
    with mujoco.Renderer(model, height=HEIGHT, width=WIDTH) as renderer:
        renderer.update_scene(data, camera=camera)
        pixels = renderer.render()
    path.parent.mkdir(parents=True, exist_ok=True)
    Image.fromarray(pixels).save(path)
    return path
