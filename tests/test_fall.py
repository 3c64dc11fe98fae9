"""Fall detection (``sim/fall.py``), on a synthetic robot: each rule of the contract."""

from __future__ import annotations

import mujoco
import numpy as np

from mcwalk.sim.fall import FallDetector

# A "robot" (pelvis, torso) on a floor: a sole (allowed to touch) 1 mm into the floor, and
# a knee sphere that touches the floor or not with its size.
MJCF = """<mujoco>
  <worldbody>
    <geom name="floor" type="plane" size="5 5 0.1"/>
    <body name="pelvis" pos="0 0 1">
      <freejoint/>
      <geom name="sole" type="box" size="0.1 0.05 0.05" pos="0 0 -0.951"/>
      <body name="shin" pos="0.3 0 -0.9">
        <geom name="knee" type="sphere" size="{knee}"/>
      </body>
      <body name="torso" pos="0 0 0.3">
        <geom name="chest" type="box" size="0.1 0.1 0.2"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def _detector(knee: float) -> tuple[FallDetector, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_string(MJCF.format(knee=knee))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return FallDetector(model, "pelvis", "torso", ["sole"], 1.0), data


def test_standing_on_the_sole_is_no_fall() -> None:
    fall, data = _detector(knee=0.05)
    assert data.ncon >= 1  # the sole touches the floor
    assert fall.check(data) is None


def test_another_body_on_the_floor_is_a_fall() -> None:
    fall, data = _detector(knee=0.101)  # the knee 1 mm into the floor
    assert fall.check(data) == "knee (body shin) touches the environment"


def test_a_low_pelvis_and_a_tilted_torso_are_falls() -> None:
    fall, data = _detector(knee=0.05)
    data.qpos[2] = 0.55  # below 0.6 x the nominal 1 m
    mujoco.mj_forward(fall.model, data)
    reason = fall.check(data)
    assert reason is not None and reason.startswith("pelvis 0.550 m above the support")
    data.qpos[2] = 1.2  # in the air, tilted 50 deg about x
    data.qpos[3:7] = [np.cos(np.radians(25)), np.sin(np.radians(25)), 0.0, 0.0]
    mujoco.mj_forward(fall.model, data)
    assert fall.check(data) == "torso tilted 50.0 deg from vertical (> 45)"
