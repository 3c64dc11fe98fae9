"""Fall detection, exactly as ``shared/CONTRACT.md`` defines a fall.

A run has fallen when any of these holds: the pelvis is lower than 0.6 times its nominal
height above the support surface under it; the torso is tilted more than 45 degrees from
vertical; a body other than a sole or a hand touches the environment.
"""

from __future__ import annotations

from collections.abc import Sequence

import mujoco
import numpy as np

from mcwalk.controller.scenario import TerrainBox

PELVIS_HEIGHT_RATIO = 0.6
MAX_TILT_DEG = 45.0


class FallDetector:
    """Checks the three fall conditions on a MuJoCo state.

    Args:
        model: The scene model.
        pelvis_body: Name of the pelvis body.
        torso_body: Name of the torso body.
        allowed_geoms: Robot geoms allowed to touch the world (soles, hands).
        nominal_pelvis_height: Pelvis height above the support when standing, in [m].
        terrain: Boxes of the world (their tops are support surfaces), besides the floor.
    """

    def __init__(self, model: mujoco.MjModel, pelvis_body: str, torso_body: str,
                 allowed_geoms: Sequence[str], nominal_pelvis_height: float,
                 terrain: Sequence[TerrainBox] = ()) -> None:
        self.model = model
        self.pelvis = model.body(pelvis_body).id
        self.torso = model.body(torso_body).id
        self.nominal = float(nominal_pelvis_height)
        self.terrain = tuple(terrain)
        robot_bodies = {b for b in range(model.nbody) if _root_of(model, b) == self.pelvis}
        self.robot_geom = np.array([model.geom_bodyid[g] in robot_bodies
                                    for g in range(model.ngeom)])
        self.allowed = {model.geom(name).id for name in allowed_geoms}
        self.allowed_mask = np.zeros(model.ngeom, dtype=bool)
        self.allowed_mask[list(self.allowed)] = True

    def support_height(self, xy: np.ndarray) -> float:
        """Height of the support surface under a horizontal point, in [m]."""
        top = 0.0
        for box in self.terrain:
            c, s = np.cos(-box.yaw), np.sin(-box.yaw)
            d = xy - box.center[:2]
            local = np.array([c * d[0] - s * d[1], s * d[0] + c * d[1]])
            if np.all(np.abs(local) <= box.size[:2] / 2.0):
                top = max(top, box.top)
        return top

    def check(self, data: mujoco.MjData) -> str | None:
        """The reason of a fall, or ``None``."""
        pelvis = data.xpos[self.pelvis]
        height = pelvis[2] - self.support_height(pelvis[:2])
        if height < PELVIS_HEIGHT_RATIO * self.nominal:
            return (f"pelvis {height:.3f} m above the support, below "
                    f"{PELVIS_HEIGHT_RATIO} x {self.nominal:.3f} m")
        z_axis = data.xmat[self.torso].reshape(3, 3)[:, 2]
        tilt = float(np.degrees(np.arccos(np.clip(z_axis[2], -1.0, 1.0))))
        if tilt > MAX_TILT_DEG:
            return f"torso tilted {tilt:.1f} deg from vertical (> {MAX_TILT_DEG:.0f})"
        if data.ncon == 0:
            return None
        geoms = data.contact.geom  # (ncon, 2), in contact order
        on_robot = self.robot_geom[geoms]
        robot = np.where(on_robot[:, 0], geoms[:, 0], geoms[:, 1])
        # Robot-environment pairs whose robot geom is not a sole or a hand: the first one.
        bad = np.flatnonzero((on_robot[:, 0] != on_robot[:, 1]) & ~self.allowed_mask[robot])
        if bad.size:
            geom = int(robot[bad[0]])
            name = self.model.geom(geom).name or f"geom {geom}"
            body = self.model.body(self.model.geom_bodyid[geom]).name
            return f"{name} (body {body}) touches the environment"
        return None


def _root_of(model: mujoco.MjModel, body: int) -> int:
    while body != 0 and model.body_parentid[body] != 0:
        body = int(model.body_parentid[body])
    return body
