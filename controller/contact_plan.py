"""Contacts, their placements over time, and the sampled contact points a planner sees.

A contact (a foot, a hand) has a shape (a rectangle with 4 vertices, or a point), a
friction coefficient, and a list of phases. Each phase is one placement of the contact
in the world (the position of its centre and the surface normal) together with the time
interval when it is active.

Activity follows the paper's inequalities (Section 3.3): a contact is active on the
*open* interval ``(start, end)`` of a phase, and a phase that starts at the beginning of
the scenario (``start <= 0``) or ends at its end (``end >= duration``) also holds at that
boundary. "Step 1 moving the left foot, 0.6 <= t <= 1.2 s" is thus written as a phase
ending at 0.6 followed by one starting at 1.2.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property
from typing import Literal

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

ContactKind = Literal["rectangle", "point"]
CONTACT_KINDS: tuple[str, ...] = ("rectangle", "point")

#: Tolerance on times, in [s], so that ``0.1 * 6`` counts as ``0.6``.
TIME_EPS = 1e-9


def rotation_from_normal(normal: FloatArray, yaw: float = 0.0) -> FloatArray:
    """Rotation whose z axis is ``normal`` and whose x axis is the world x axis turned by yaw.

    Args:
        normal: Unit surface normal in the world frame, shape (3,).
        yaw: Rotation about the normal, in [rad].

    Returns:
        ``rotation_contact_to_world``, shape (3, 3).
    """
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    x_axis = heading - heading.dot(n) * n
    if np.linalg.norm(x_axis) < 1e-6:  # normal along the heading: pick world z as "up"
        up = np.array([0.0, 0.0, 1.0])
        x_axis = up - up.dot(n) * n
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.array([n[1] * x_axis[2] - n[2] * x_axis[1],  # n x x_axis, without np.cross's
                       n[2] * x_axis[0] - n[0] * x_axis[2],  # overhead (this is on the IK's
                       n[0] * x_axis[1] - n[1] * x_axis[0]])  # 250 Hz path)
    return np.column_stack([x_axis, y_axis, n])


@dataclass(frozen=True)
class Phase:
    """One placement of a contact and the interval during which it is active.

    Attributes:
        start: Start of the active interval, in [s].
        end: End of the active interval, in [s].
        position: Centre of the contact in the world frame, in [m], shape (3,).
        normal: Unit surface normal in the world frame (pointing out of the surface).
        yaw: Rotation of the contact about its normal, in [rad].
    """

    start: float
    end: float
    position: FloatArray
    normal: FloatArray
    yaw: float = 0.0

    @cached_property
    def rotation(self) -> FloatArray:
        """``rotation_contact_to_world``, shape (3, 3) (computed once)."""
        return rotation_from_normal(self.normal, self.yaw)

    @cached_property
    def unit_normal(self) -> FloatArray:
        """:attr:`normal` normalized (computed once: a hand-built phase may not be)."""
        return self.normal / np.linalg.norm(self.normal)


@dataclass(frozen=True)
class Contact:
    """A contact of the robot with the environment.

    Attributes:
        name: Name, e.g. ``left_foot``, ``right_hand``.
        kind: ``rectangle`` (4 vertices) or ``point``.
        size: ``(length, width)`` of a rectangle along its local x and y, in [m].
        mu: Coulomb friction coefficient, > 0.
        phases: Placements in time order, non-overlapping.
        max_force: Largest force the limb can push with, in [N] (``None``: no bound).
    """

    name: str
    kind: ContactKind
    size: tuple[float, float]
    mu: float
    phases: tuple[Phase, ...]
    max_force: float | None = None

    @property
    def vertices_in_contact(self) -> FloatArray:
        """Contact points in the contact frame, counter-clockwise seen from the normal.

        Returns:
            Shape (4, 3) for a rectangle, (1, 3) for a point, in [m].
        """
        if self.kind == "point":
            return np.zeros((1, 3))
        half_l, half_w = self.size[0] / 2.0, self.size[1] / 2.0
        return np.array(
            [[half_l, half_w, 0.0], [-half_l, half_w, 0.0],
             [-half_l, -half_w, 0.0], [half_l, -half_w, 0.0]]
        )

    @property
    def num_points(self) -> int:
        """Number of contact points (4 or 1)."""
        return 4 if self.kind == "rectangle" else 1

    @cached_property
    def phase_vertices(self) -> tuple[FloatArray, ...]:
        """:meth:`vertices_in_world` of every phase, in phase order (computed once)."""
        return tuple(self.vertices_in_world(p) for p in self.phases)

    def vertices_in_world(self, phase: Phase) -> FloatArray:
        """The contact points of ``phase`` in the world frame, shape (num_points, 3), in [m]."""
        return phase.position + self.vertices_in_contact @ phase.rotation.T

    def active_phase(self, t: float, duration: float) -> Phase | None:
        """The phase active at time ``t`` (see the module docstring), or ``None``."""
        for phase in self.phases:
            after_start = t > phase.start + TIME_EPS or (
                phase.start <= TIME_EPS and t >= phase.start - TIME_EPS
            )
            before_end = t < phase.end - TIME_EPS or (
                phase.end >= duration - TIME_EPS and t <= phase.end + TIME_EPS
            )
            if after_start and before_end:
                return phase
        return None

    def nearest_phase(self, t: float, duration: float) -> Phase:
        """The active phase, else the last one that ended before ``t``, else the first."""
        active = self.active_phase(t, duration)
        if active is not None:
            return active
        previous = [p for p in self.phases if p.end <= t + TIME_EPS]
        return previous[-1] if previous else self.phases[0]

    def next_phase(self, t: float) -> Phase | None:
        """The first phase that starts after ``t``, or ``None``."""
        for phase in self.phases:
            if phase.start > t + TIME_EPS:
                return phase
        return None


@dataclass(frozen=True)
class ContactSamples:
    """The contact points at a sequence of instants, flattened over contacts.

    Attributes:
        times: Instants, in [s], shape (T,).
        points: Contact point positions in the world, in [m], shape (T, N, 3). An
            inactive point keeps the position of its last (or first) placement.
        normals: Surface normals, shape (T, N, 3).
        active: Whether each point is in contact, shape (T, N).
        mu: Friction coefficient of each point, shape (N,).
        contact_of_point: Index into ``names`` of the contact each point belongs to, (N,).
        names: Contact names.
        kinds: Contact kinds.
        max_force: Per point, the force bound of its contact in [N] (inf: none), (N,).
        support_height: Height of the support surface, in [m], shape (T,): the mean
            height of the active rectangle contacts' centres (feet), interpolated over
            instants when none is active.
    """

    times: FloatArray
    points: FloatArray
    normals: FloatArray
    active: BoolArray
    mu: FloatArray
    contact_of_point: NDArray[np.int64]
    names: tuple[str, ...]
    kinds: tuple[str, ...]
    max_force: FloatArray
    support_height: FloatArray = field(repr=False)

    @property
    def num_points(self) -> int:
        """Number of contact points N."""
        return int(self.points.shape[1])


@dataclass(frozen=True)
class ContactPlan:
    """The contacts of a scenario over its duration.

    Attributes:
        contacts: The contacts.
        duration: Duration of the scenario, in [s].
    """

    contacts: tuple[Contact, ...]
    duration: float

    @property
    def names(self) -> tuple[str, ...]:
        """Contact names, in order."""
        return tuple(c.name for c in self.contacts)

    def contact(self, name: str) -> Contact:
        """The contact called ``name``."""
        for c in self.contacts:
            if c.name == name:
                return c
        from mcwalk.errors import UnknownNameError

        raise UnknownNameError("contact", name, self.names)

    def sample(self, times: FloatArray) -> ContactSamples:
        """Sample every contact point at ``times``.

        Args:
            times: Instants, in [s], shape (T,). Times past the duration use the final
                placements.

        Returns:
            The flattened contact points (see :class:`ContactSamples`).
        """
        times = np.asarray(times, dtype=float)
        num_t = times.shape[0]
        per_contact = [c.num_points for c in self.contacts]
        n = int(sum(per_contact))
        points = np.zeros((num_t, n, 3))
        normals = np.zeros((num_t, n, 3))
        active = np.zeros((num_t, n), dtype=bool)
        mu = np.repeat([c.mu for c in self.contacts], per_contact).astype(float)
        owner = np.repeat(np.arange(len(self.contacts)), per_contact).astype(np.int64)
        max_force = np.repeat(
            [np.inf if c.max_force is None else c.max_force for c in self.contacts],
            per_contact,
        ).astype(float)
        heights = np.full(num_t, np.nan)
        foot_z_sum = np.zeros(num_t)
        foot_count = np.zeros(num_t)
        clamped = np.minimum(times, self.duration)
        offset = 0
        for contact, count in zip(self.contacts, per_contact, strict=True):
            cols = slice(offset, offset + count)
            vertices = contact.phase_vertices  # computed once per contact
            index = {id(p): i for i, p in enumerate(contact.phases)}
            for k, t in enumerate(clamped):
                phase = contact.active_phase(float(t), self.duration)
                is_active = phase is not None
                if phase is None:
                    phase = contact.nearest_phase(float(t), self.duration)
                points[k, cols] = vertices[index[id(phase)]]
                normals[k, cols] = phase.unit_normal
                active[k, cols] = is_active
                if is_active and contact.kind == "rectangle":
                    foot_z_sum[k] += phase.position[2]
                    foot_count[k] += 1
            offset += count
        with_feet = foot_count > 0
        heights[with_feet] = foot_z_sum[with_feet] / foot_count[with_feet]
        known = ~np.isnan(heights)
        if not known.any():
            heights[:] = 0.0
        elif not known.all():
            heights = np.interp(times, times[known], heights[known])
        return ContactSamples(
            times=times, points=points, normals=normals, active=active, mu=mu,
            contact_of_point=owner, names=self.names,
            kinds=tuple(c.kind for c in self.contacts), max_force=max_force,
            support_height=heights,
        )
