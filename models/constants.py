"""Names, joint groups and limits of the Romeo model, in one place.

Every other module (generator, scene builder, twin, controllers, simulation) takes names
from here. The limits are copied from example-robot-data's ``romeo_small.urdf``;
``tests/test_model.py`` checks them against the URDF so that they cannot drift.

The MJCF joint order (MuJoCo's ``qpos[7:]`` and Pinocchio's ``q[7:]``) is
:data:`JOINT_NAMES`: left leg, right leg, trunk, head, left arm, right arm.
"""

from __future__ import annotations

from types import MappingProxyType
from typing import Final

#: Name of the robot in the generated MJCF.
MODEL_NAME: Final = "romeo_small"

#: The free-floating root body: Romeo's pelvis (the URDF link ``body``; the massless URDF
#: root ``base_link`` coincides with it and is dropped). Body 1 of every generated model.
ROOT_BODY: Final = "body"
PELVIS_BODY: Final = ROOT_BODY
#: The free joint of the root body.
ROOT_JOINT: Final = "root"
#: The torso (chest) body, above ``TrunkYaw``; the fall detector's tilt is measured on it.
TORSO_BODY: Final = "torso"
HEAD_BODY: Final = "HeadRollLink"
LEFT_FOOT_BODY: Final = "l_ankle"
RIGHT_FOOT_BODY: Final = "r_ankle"
LEFT_HAND_BODY: Final = "l_wrist"
RIGHT_HAND_BODY: Final = "r_wrist"

#: Contact frames. A sole site is the centre of the foot's contact rectangle, on the
#: bottom face of the foot box (z along the sole normal, x forward). A hand site is the
#: centre of the hand's collision sphere (see :data:`HAND_SPHERE_RADIUS`).
LEFT_SOLE_SITE: Final = "left_sole"
RIGHT_SOLE_SITE: Final = "right_sole"
LEFT_HAND_SITE: Final = "left_hand"
RIGHT_HAND_SITE: Final = "right_hand"
SOLE_SITES: Final = (LEFT_SOLE_SITE, RIGHT_SOLE_SITE)
HAND_SITES: Final = (LEFT_HAND_SITE, RIGHT_HAND_SITE)
CONTACT_SITES: Final = SOLE_SITES + HAND_SITES
#: Contact names of the scenarios mapped to the site that realises them.
CONTACT_SITE_OF: Final = MappingProxyType({
    "left_foot": LEFT_SOLE_SITE, "right_foot": RIGHT_SOLE_SITE,
    "left_hand": LEFT_HAND_SITE, "right_hand": RIGHT_HAND_SITE,
})

#: Foot collision box: length (x) and width (y) of the paper's foot, thickness, in [m].
FOOT_LENGTH: Final = 0.283
FOOT_WIDTH: Final = 0.1045
FOOT_THICKNESS: Final = 0.02
#: Centre of the sole rectangle in the URDF's ``l_sole`` frame, in [m] (the URDF sole frame
#: sits under the ankle; the foot mesh extends forward of it). Mirrored in y for the right.
SOLE_CENTER_IN_URDF_SOLE: Final = (0.0595, 0.0073, 0.0)
#: Hand collision sphere: centre in the wrist body (``l_wrist``/``r_wrist``), radius, [m].
HAND_SPHERE_CENTER_IN_WRIST: Final = (0.065, 0.0, 0.0)
HAND_SPHERE_RADIUS: Final = 0.04
#: A scenario's compliant hand pad (``[robot] hand_pad``, its thickness ``h``) is the hand
#: geom's contact ``margin`` ``h`` with ``solimp = (d0, dwidth, h, midpoint, power)``: the
#: world pushes on the hand from ``h`` off the rigid sphere on, with an impedance rising
#: from ``d0`` at the pad's surface to ``dwidth`` (MuJoCo's default, the rigid contact's)
#: once the pad is fully compressed (beyond, the rigid contact). The pad is not drawn.
HAND_PAD_IMPEDANCE: Final = (0.0, 0.95)
#: ``solimp``'s midpoint and power for the pad (MuJoCo's defaults).
HAND_PAD_SOLIMP_SHAPE: Final = (0.5, 2.0)

#: Geom groups (MuJoCo viewer toggles): visual meshes and collision geometry.
VISUAL_GROUP: Final = 2
COLLISION_GROUP: Final = 3
#: Collision bit masks: robot geoms collide with the world, not with each other.
ROBOT_CONTYPE: Final = 2
ROBOT_CONAFFINITY: Final = 1
WORLD_CONTYPE: Final = 1
WORLD_CONAFFINITY: Final = 2

LEFT_LEG: Final = ("LHipYaw", "LHipRoll", "LHipPitch", "LKneePitch", "LAnklePitch",
                   "LAnkleRoll")
RIGHT_LEG: Final = ("RHipYaw", "RHipRoll", "RHipPitch", "RKneePitch", "RAnklePitch",
                    "RAnkleRoll")
TRUNK: Final = ("TrunkYaw",)
HEAD: Final = ("NeckYaw", "NeckPitch", "HeadPitch", "HeadRoll")
LEFT_ARM: Final = ("LShoulderPitch", "LShoulderYaw", "LElbowRoll", "LElbowYaw",
                   "LWristRoll", "LWristYaw", "LWristPitch")
RIGHT_ARM: Final = ("RShoulderPitch", "RShoulderYaw", "RElbowRoll", "RElbowYaw",
                    "RWristRoll", "RWristYaw", "RWristPitch")
LEGS: Final = LEFT_LEG + RIGHT_LEG
ARMS: Final = LEFT_ARM + RIGHT_ARM
#: The 31 actuated joints in MJCF order (= MuJoCo qpos[7:] = Pinocchio q[7:]).
JOINT_NAMES: Final = LEGS + TRUNK + HEAD + ARMS
#: Named joint groups, e.g. for actuator variants and per-group gains.
JOINT_GROUPS: Final = MappingProxyType({
    "left_leg": LEFT_LEG, "right_leg": RIGHT_LEG, "legs": LEGS, "trunk": TRUNK,
    "head": HEAD, "left_arm": LEFT_ARM, "right_arm": RIGHT_ARM, "arms": ARMS,
    "hip_yaw": ("LHipYaw", "RHipYaw"), "hip_roll": ("LHipRoll", "RHipRoll"),
    "hip_pitch": ("LHipPitch", "RHipPitch"), "knees": ("LKneePitch", "RKneePitch"),
    "ankle_pitch": ("LAnklePitch", "RAnklePitch"), "ankle_roll": ("LAnkleRoll", "RAnkleRoll"),
    "wrists": ("LWristRoll", "LWristYaw", "LWristPitch", "RWristRoll", "RWristYaw",
               "RWristPitch"),
})

#: URDF velocity limits, in [rad/s]. MuJoCo does not enforce them; runs report the ratio.
VELOCITY_LIMITS: Final = MappingProxyType({
    "LHipYaw": 0.32, "LHipRoll": 2.09, "LHipPitch": 2.09, "LKneePitch": 6.0,
    "LAnklePitch": 2.1, "LAnkleRoll": 2.1,
    "RHipYaw": 0.32, "RHipRoll": 2.09, "RHipPitch": 2.09, "RKneePitch": 6.0,
    "RAnklePitch": 2.1, "RAnkleRoll": 2.1,
    "TrunkYaw": 1.5,
    "NeckYaw": 4.0, "NeckPitch": 2.2, "HeadPitch": 1.9, "HeadRoll": 1.5,
    "LShoulderPitch": 2.2, "LShoulderYaw": 4.0, "LElbowRoll": 3.7, "LElbowYaw": 4.0,
    "LWristRoll": 1.1, "LWristYaw": 2.26, "LWristPitch": 3.75,
    "RShoulderPitch": 2.2, "RShoulderYaw": 4.0, "RElbowRoll": 3.7, "RElbowYaw": 4.0,
    "RWristRoll": 1.1, "RWristYaw": 2.26, "RWristPitch": 3.75,
})

#: URDF effort limits, in [N m]: the ``default`` variant's actuator force ranges.
EFFORT_LIMITS: Final = MappingProxyType({
    "LHipYaw": 9.2, "LHipRoll": 46.6, "LHipPitch": 46.6, "LKneePitch": 38.17,
    "LAnklePitch": 25.76, "LAnkleRoll": 25.76,
    "RHipYaw": 9.2, "RHipRoll": 46.6, "RHipPitch": 46.6, "RKneePitch": 38.17,
    "RAnklePitch": 25.76, "RAnkleRoll": 25.76,
    "TrunkYaw": 80.902,
    "NeckYaw": 3.662, "NeckPitch": 2.978, "HeadPitch": 2.57, "HeadRoll": 0.9,
    "LShoulderPitch": 19.095, "LShoulderYaw": 9.031, "LElbowRoll": 7.404, "LElbowYaw": 6.02,
    "LWristRoll": 2.177, "LWristYaw": 0.862, "LWristPitch": 0.6,
    "RShoulderPitch": 19.095, "RShoulderYaw": 9.031, "RElbowRoll": 7.404, "RElbowYaw": 6.02,
    "RWristRoll": 2.177, "RWristYaw": 0.862, "RWristPitch": 0.6,
})

#: Name of the standing keyframe (joint values from ``romeo_small.srdf``).
HALF_SITTING: Final = "half_sitting"
#: Name of the tracking camera of the generated model.
TRACKING_CAMERA: Final = "track"

#: Collision geoms allowed to touch the environment (feet boxes, hand spheres); a contact
#: of any other robot geom with the world is a fall.
LEFT_FOOT_GEOM: Final = "left_foot"
RIGHT_FOOT_GEOM: Final = "right_foot"
LEFT_HAND_GEOM: Final = "left_hand"
RIGHT_HAND_GEOM: Final = "right_hand"
FOOT_GEOMS: Final = (LEFT_FOOT_GEOM, RIGHT_FOOT_GEOM)
HAND_GEOMS: Final = (LEFT_HAND_GEOM, RIGHT_HAND_GEOM)
#: Name of the floor geom of every scene.
FLOOR_GEOM: Final = "floor"
