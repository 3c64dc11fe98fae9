"""The Pinocchio twin: the same MJCF loaded with ``pinocchio.buildModelFromMJCF``.

Conventions mapped by :func:`q_from_mujoco` and :func:`v_from_mujoco`:

- MuJoCo's free joint ``qpos[3:7]`` is a quaternion ``(w, x, y, z)``; Pinocchio's
  ``q[3:7]`` is ``(x, y, z, w)``.
- MuJoCo's free joint ``qvel[0:3]`` is the linear velocity of the root origin in the
  world frame and ``qvel[3:6]`` its angular velocity in the root frame. Pinocchio's
  free-flyer ``v[0:6]`` holds both in the root frame, so
  ``v[0:3] = rotation_root_to_world^T qvel[0:3]`` and ``v[3:6] = qvel[3:6]``.
- The joints after the root are in the same order in both (:data:`JOINT_NAMES`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin

from mcwalk.errors import ModelError, UnknownNameError

from .constants import CONTACT_SITES, JOINT_NAMES, ROOT_JOINT
from .urdf import FloatArray

NQ = 7 + len(JOINT_NAMES)
NV = 6 + len(JOINT_NAMES)


@dataclass(frozen=True)
class CentroidalState:
    """The centroidal state of the robot, all vectors in the world frame.

    Attributes:
        mass: Total mass, in [kg].
        position_com_in_world: CoM position, in [m].
        velocity_com_in_world: CoM velocity, in [m/s].
        linear_momentum_in_world: ``mass * velocity_com``, in [kg m/s].
        angular_momentum_about_com_in_world: Angular momentum about the CoM, [kg m^2/s].
    """

    mass: float
    position_com_in_world: FloatArray
    velocity_com_in_world: FloatArray
    linear_momentum_in_world: FloatArray
    angular_momentum_about_com_in_world: FloatArray


def _check_size(name: str, array: FloatArray, size: int) -> FloatArray:
    out = np.asarray(array, dtype=float)
    if out.shape != (size,):
        raise ModelError(f"{name} must have shape ({size},), got {out.shape}")
    return out


def q_from_mujoco(qpos: FloatArray) -> FloatArray:
    """Pinocchio ``q`` from MuJoCo ``qpos`` (quaternion ``wxyz`` -> ``xyzw``)."""
    qpos = _check_size("qpos", qpos, NQ)
    return np.concatenate([qpos[0:3], qpos[4:7], qpos[3:4], qpos[7:]])


def qpos_from_pinocchio(q: FloatArray) -> FloatArray:
    """MuJoCo ``qpos`` from Pinocchio ``q`` (quaternion ``xyzw`` -> ``wxyz``)."""
    q = _check_size("q", q, NQ)
    return np.concatenate([q[0:3], q[6:7], q[3:6], q[7:]])


def _rotation_root_to_world(qpos: FloatArray) -> FloatArray:
    # On Python floats: the same IEEE operations as np.linalg.norm (sqrt of the dot
    # product) and NumPy's scalar arithmetic, 3x faster here (tested bit for bit).
    quat = qpos[3:7]
    norm = math.sqrt(float(quat.dot(quat)))
    w, x, y, z = (c / norm for c in quat.tolist())
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def v_from_mujoco(qpos: FloatArray, qvel: FloatArray) -> FloatArray:
    """Pinocchio ``v`` from MuJoCo ``qpos``, ``qvel`` (root linear velocity to root frame)."""
    qpos = _check_size("qpos", qpos, NQ)
    qvel = _check_size("qvel", qvel, NV)
    linear_in_root = _rotation_root_to_world(qpos).T @ qvel[0:3]
    return np.concatenate([linear_in_root, qvel[3:]])


def qvel_from_pinocchio(q: FloatArray, v: FloatArray) -> FloatArray:
    """MuJoCo ``qvel`` from Pinocchio ``q``, ``v`` (root linear velocity to world frame)."""
    qpos = qpos_from_pinocchio(q)
    v = _check_size("v", v, NV)
    return np.concatenate([_rotation_root_to_world(qpos) @ v[0:3], v[3:]])


class PinocchioTwin:
    """Pinocchio model and data of a generated MJCF, with centroidal helpers.

    Every method takes Pinocchio ``q`` (and ``v``); use :meth:`from_mujoco_state` or the
    module's converters for MuJoCo's ``qpos``/``qvel``.
    """

    def __init__(self, mjcf_path: Path) -> None:
        """Load ``mjcf_path`` and check the joints are those of :data:`JOINT_NAMES`.

        Raises:
            ModelError: The file cannot be loaded or has other joints.
        """
        try:
            self.model = pin.buildModelFromMJCF(str(mjcf_path))
        except (RuntimeError, ValueError) as exc:
            raise ModelError(f"pinocchio cannot load '{mjcf_path}': {exc}") from None
        names = tuple(self.model.names[1:])
        if names != (ROOT_JOINT, *JOINT_NAMES) or self.model.nq != NQ or self.model.nv != NV:
            raise ModelError(f"'{mjcf_path}': unexpected joints {names} (nq={self.model.nq})")
        if self.model.joints[1].shortname() != "JointModelFreeFlyer":
            raise ModelError(f"'{mjcf_path}': the root joint is not a free flyer")
        self.data = self.model.createData()
        self.mjcf_path = Path(mjcf_path)

    @property
    def total_mass(self) -> float:
        """Total mass, in [kg]."""
        return float(pin.computeTotalMass(self.model))

    def frame_id(self, name: str) -> int:
        """Index of a frame (site, body or joint name).

        Raises:
            UnknownNameError: No such frame.
        """
        if not self.model.existFrame(name):
            raise UnknownNameError("frame", name, [f.name for f in self.model.frames])
        return int(self.model.getFrameId(name))

    def com(self, q: FloatArray) -> FloatArray:
        """``position_com_in_world``, in [m]."""
        return np.array(pin.centerOfMass(self.model, self.data, _check_size("q", q, NQ)))

    def com_velocity(self, q: FloatArray, v: FloatArray) -> FloatArray:
        """``velocity_com_in_world``, in [m/s]."""
        pin.centerOfMass(self.model, self.data, _check_size("q", q, NQ),
                         _check_size("v", v, NV))
        return np.array(self.data.vcom[0])

    def centroidal_state(self, q: FloatArray, v: FloatArray) -> CentroidalState:
        """CoM, its velocity and the centroidal momentum ``h_G`` (about the CoM)."""
        q, v = _check_size("q", q, NQ), _check_size("v", v, NV)
        momentum = pin.computeCentroidalMomentum(self.model, self.data, q, v)
        return CentroidalState(
            mass=self.total_mass,
            position_com_in_world=np.array(self.data.com[0]),
            velocity_com_in_world=np.array(self.data.vcom[0]),
            linear_momentum_in_world=np.array(momentum.linear),
            angular_momentum_about_com_in_world=np.array(momentum.angular),
        )

    def frame_placement(self, q: FloatArray, name: str) -> pin.SE3:
        """``oMf``: placement of frame ``name`` in the world, for configuration ``q``."""
        frame = self.frame_id(name)
        pin.forwardKinematics(self.model, self.data, _check_size("q", q, NQ))
        return pin.updateFramePlacement(self.model, self.data, frame).copy()

    def site_placements(self, q: FloatArray,
                        names: tuple[str, ...] = CONTACT_SITES) -> dict[str, pin.SE3]:
        """``oMf`` of several frames (default: the sole and hand sites)."""
        ids = {name: self.frame_id(name) for name in names}
        pin.framesForwardKinematics(self.model, self.data, _check_size("q", q, NQ))
        return {name: self.data.oMf[i].copy() for name, i in ids.items()}

    def from_mujoco_state(self, qpos: FloatArray, qvel: FloatArray) -> CentroidalState:
        """:meth:`centroidal_state` of a MuJoCo state."""
        return self.centroidal_state(q_from_mujoco(qpos), v_from_mujoco(qpos, qvel))


def load_twin(variant: str | None = None) -> PinocchioTwin:
    """The twin of the generated robot MJCF (built first if needed).

    The variant changes only actuator limits, so every variant has the same twin.
    """
    from .cache import ensure_robot

    return PinocchioTwin(ensure_robot().mjcf(variant))
