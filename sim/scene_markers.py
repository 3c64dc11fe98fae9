"""Foxglove ``SceneUpdate`` markers: support polygons, contacts, force arrows, CoM, ZMP, plan.

Each kind of marker is its own scene entity (a fixed ``id``), so that an update replaces that
kind only: the CoM plan, logged at the MPC rate, and the contact markers, logged at the loop
rate, do not erase each other in Foxglove's 3D panel.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from foxglove.messages import (
    ArrowPrimitive,
    Color,
    LinePrimitive,
    LinePrimitiveLineType,
    Point3,
    Pose,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)

WORLD_FRAME = "world"

PLANNED_COLOR = Color(r=0.15, g=0.4, b=1.0, a=0.9)
MEASURED_COLOR = Color(r=1.0, g=0.55, b=0.0, a=0.9)
SUPPORT_COLOR = Color(r=0.1, g=0.8, b=0.2, a=1.0)
CONTACT_COLOR = Color(r=0.1, g=0.1, b=0.1, a=1.0)
COM_COLOR = Color(r=0.9, g=0.1, b=0.1, a=1.0)
ZMP_COLOR = Color(r=1.0, g=0.9, b=0.0, a=1.0)
PLAN_COLOR = Color(r=0.6, g=0.2, b=0.9, a=1.0)

_IDENTITY = Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)


def quaternion_x_to(direction: Sequence[float] | np.ndarray) -> Quaternion:
    """The rotation (xyzw) taking the +x axis onto ``direction`` (any non-zero length)."""
    # Plain floats: NumPy's per-call overhead dominates on 3-vectors (8 arrows a tick).
    ux, uy, uz = (float(c) for c in direction)
    norm = math.sqrt(ux * ux + uy * uy + uz * uz)
    w = 1.0 + ux / norm
    if w < 1e-9:  # u = -x: any half turn about an axis orthogonal to x
        return Quaternion(x=0.0, y=0.0, z=1.0, w=0.0)
    # q = (x cross u, 1 + x . u) with u = direction / norm, normalized.
    qy, qz = -uz / norm, uy / norm
    scale = 1.0 / math.sqrt(qy * qy + qz * qz + w * w)
    return Quaternion(x=0.0, y=qy * scale, z=qz * scale, w=w * scale)


def _stamp(t: float) -> Timestamp:
    ns = int(round(t * 1e9))
    return Timestamp(sec=ns // 10**9, nsec=ns % 10**9)


def _point(p: Sequence[float]) -> Point3:
    return Point3(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _pose(p: Sequence[float] | np.ndarray, q: Quaternion = _IDENTITY) -> Pose:
    return Pose(position=Vector3(x=float(p[0]), y=float(p[1]), z=float(p[2])), orientation=q)


class SceneMarkers:
    """Builds the ``/scene`` updates.

    Args:
        force_scale: Arrow length per newton, in [m/N].
        sphere_diameter: Diameter of the CoM and ZMP spheres, in [m].
    """

    def __init__(self, force_scale: float = 1e-3, sphere_diameter: float = 0.05) -> None:
        if not force_scale > 0.0:
            raise ValueError(f"force_scale must be > 0 [m/N], got {force_scale}")
        self.force_scale = force_scale
        self.sphere_diameter = sphere_diameter

    def _entity(self, t: float, entity_id: str, **primitives: object) -> SceneEntity:
        return SceneEntity(timestamp=_stamp(t), frame_id=WORLD_FRAME, id=entity_id,
                           **primitives)  # type: ignore[arg-type]

    def arrows(self, points: np.ndarray, forces: np.ndarray, color: Color) -> list[ArrowPrimitive]:
        """Force arrows with tails at ``points`` (N, 3) [m], length ``force_scale * |f|``."""
        arrows = []
        for p, f in zip(points.tolist(), forces.tolist(), strict=True):
            length = math.sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]) * self.force_scale
            if length < 1e-4:
                continue
            head = min(0.04, 0.3 * length)
            arrows.append(ArrowPrimitive(
                pose=_pose(p, quaternion_x_to(f)), shaft_length=length - head,
                shaft_diameter=0.01, head_length=head, head_diameter=0.03, color=color))
        return arrows

    def sphere(self, p: np.ndarray, color: Color) -> SpherePrimitive:
        """A sphere of :attr:`sphere_diameter` centred at ``p`` [m]."""
        d = self.sphere_diameter
        return SpherePrimitive(pose=_pose(p), size=Vector3(x=d, y=d, z=d), color=color)

    def scene(self, t: float, support_polygons: Sequence[Sequence[float] | np.ndarray],
              contact_points: Sequence[float] | np.ndarray,
              planned_forces: Sequence[float] | np.ndarray,
              measured_forces: Sequence[float] | np.ndarray,
              com: Sequence[float] | np.ndarray,
              zmp: Sequence[float] | np.ndarray | None = None) -> SceneUpdate:
        """The contact, force, CoM and ZMP entities at time ``t`` [s] (all in world)."""
        points = np.asarray(contact_points, dtype=float).reshape(-1, 3)
        planned = np.asarray(planned_forces, dtype=float).reshape(-1, 3)
        measured = np.asarray(measured_forces, dtype=float).reshape(-1, 3)
        if not points.shape == planned.shape == measured.shape:
            raise ValueError(f"scene: contact_points {points.shape}, planned_forces "
                             f"{planned.shape}, measured_forces {measured.shape} differ")
        loops = [LinePrimitive(type=LinePrimitiveLineType.LineLoop, thickness=0.01,
                               points=[_point(v) for v in np.asarray(poly, dtype=float).tolist()],
                               color=SUPPORT_COLOR)
                 for poly in support_polygons]
        entities = [
            self._entity(t, "support_polygons", lines=loops),
            self._entity(t, "contact_points", spheres=[
                SpherePrimitive(pose=_pose(p), size=Vector3(x=0.02, y=0.02, z=0.02),
                                color=CONTACT_COLOR) for p in points.tolist()]),
            self._entity(t, "forces_planned", arrows=self.arrows(points, planned,
                                                                 PLANNED_COLOR)),
            self._entity(t, "forces_measured", arrows=self.arrows(points, measured,
                                                                  MEASURED_COLOR)),
            self._entity(t, "com", spheres=[self.sphere(np.asarray(com, dtype=float),
                                                        COM_COLOR)]),
        ]
        if zmp is not None:
            entities.append(self._entity(t, "zmp", spheres=[
                self.sphere(np.asarray(zmp, dtype=float), ZMP_COLOR)]))
        return SceneUpdate(entities=entities)

    def com_plan(self, t: float, positions: np.ndarray) -> SceneUpdate:
        """The MPC's CoM plan (K+1, 3) [m] as a line strip, entity ``com_plan``."""
        line = LinePrimitive(type=LinePrimitiveLineType.LineStrip, thickness=0.008,
                             points=[_point(p) for p in positions.tolist()], color=PLAN_COLOR)
        return SceneUpdate(entities=[self._entity(t, "com_plan", lines=[line])])
