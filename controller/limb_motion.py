"""Foot and hand trajectories from a contact plan: placements, swings, approaches.

A foot is at its placement while its phase is active and swings between two placements:
it rises to ``lift_height`` above the higher of the two (which clears a step's nose),
moves horizontally, then descends. A hand has a target only around its phases: it
approaches a point ``standoff`` off the surface, is commanded ``press_depth`` *into* the
surface during the phase (so that a position-controlled arm really bears load), then backs
off; otherwise the IK's posture task holds the arm.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from mcwalk.controller.contact_plan import (
    TIME_EPS,
    Contact,
    ContactPlan,
    FloatArray,
    Phase,
    rotation_from_normal,
)
from mcwalk.errors import InputError


def smoothstep(s: float) -> float:
    """Minimum-jerk profile from 0 to 1 on ``s`` in [0, 1] (clamped outside)."""
    s = min(max(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


def per_contact(table: Mapping[str, float] | None, name: str, default: float) -> float:
    """A per-contact setting: ``table[name]`` if ``table`` lists ``name``, else ``default``."""
    return default if table is None else float(table.get(name, default))


def refuse_negative(key: str, table: Mapping[str, float] | None) -> None:
    """Refuse a per-contact table with a negative (or NaN) value.

    Raises:
        InputError: Naming ``key`` and the bad entries.
    """
    bad = {k: v for k, v in (table or {}).items() if not v >= 0.0}
    if bad:
        raise InputError(f"{key} must be >= 0, got {bad}")


def refuse_unknown_contacts(key: str, table: Mapping[str, float] | None,
                            names: Sequence[str]) -> None:
    """Refuse a per-contact table with an entry that names none of the contacts ``names``.

    Raises:
        InputError: Naming ``key``, the first unknown entry and the available contacts.
    """
    unknown = sorted(set(table or {}) - set(names))
    if unknown:
        raise InputError(f"{key}: no contact '{unknown[0]}'. "
                         f"Available contacts: {', '.join(names)}")


def hand_rotation(normal: FloatArray) -> FloatArray:
    """Hand frame whose x axis (along the forearm) points into the surface, z up.

    Reaching a wall with the forearm across it, rather than along it, keeps the elbow off
    the wall (a body other than a hand touching the world is a fall).
    """
    x = -np.asarray(normal, dtype=float)
    up = np.array([0.0, 0.0, 1.0])
    z = up - up.dot(x) * x
    if np.linalg.norm(z) < 1e-6:  # a horizontal surface: forearm vertical, z forward
        z = np.array([1.0, 0.0, 0.0]) - x[0] * x
    z /= np.linalg.norm(z)
    return np.column_stack([x, np.cross(z, x), z])


def _pitch(angle: float) -> FloatArray:
    """Rotation by ``angle`` about the local y axis (positive: the x axis, toe, down)."""
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def toe_off_pose(position: FloatArray, rotation: FloatArray, pitch: float,
                 pivot: float) -> tuple[FloatArray, FloatArray]:
    """The sole's pose with its heel lifted by ``pitch`` about its toe edge.

    Args:
        position: The flat sole's site (the centre of the sole), in [m].
        rotation: The flat sole's ``rotation_site_to_world``.
        pitch: Heel-up (toe-down) rotation about the sole's y axis, in [rad].
        pivot: Distance from the site to the toe edge along the sole's x axis, in [m].

    Returns:
        The site's position and rotation; the toe edge ``position + pivot x`` stays put.
    """
    toe = np.asarray(position, dtype=float) + pivot * rotation[:, 0]
    pitched = rotation @ _pitch(pitch)
    return toe - pivot * pitched[:, 0], pitched


def toe_off_phases(plan: ContactPlan, min_lead: float) -> frozenset[tuple[str, int]]:
    """The foot phases that end with a toe-off: ``(contact name, phase index)``.

    A phase of a rectangle contact qualifies when it is followed by another placement of
    the same contact and, at its end, another rectangle contact is active with its
    placement at least ``min_lead`` ahead along this foot's x axis (the rear foot of a
    double support, which must let the CoM move over the front one before it leaves).
    """
    out: set[tuple[str, int]] = set()
    for i, contact in enumerate(plan.contacts):
        if contact.kind != "rectangle":
            continue
        for j, phase in enumerate(contact.phases[:-1]):
            t = phase.end - 10.0 * TIME_EPS
            for k, other in enumerate(plan.contacts):
                if k == i or other.kind != "rectangle":
                    continue
                front = other.active_phase(t, plan.duration)
                if front is not None and (
                        (front.position - phase.position) @ phase.rotation[:, 0] >= min_lead):
                    out.add((contact.name, j))
    return frozenset(out)


@dataclass(frozen=True)
class LimbTarget:
    """Where a limb's contact frame should be.

    Attributes:
        position: Target position of the contact site in the world, in [m].
        rotation: ``rotation_site_to_world`` target, shape (3, 3).
        in_contact: Whether the plan has this contact active now.
        swing_phase: For a swinging foot, progress in [0, 1]; ``None`` otherwise.
    """

    position: FloatArray
    rotation: FloatArray
    in_contact: bool
    swing_phase: float | None = None


@dataclass(frozen=True)
class LimbMotionOptions:
    """Settings of the limb trajectories.

    Attributes:
        lift_height: Foot clearance above the higher placement during a swing, in [m].
        hand_radius: Distance from the hand site to the contact surface, in [m].
        press_depth: How far into the surface the hand is commanded, in [m].
        standoff: Distance off the surface of the hand's approach point, in [m].
        approach_time: Time to approach before a hand phase and to back off after, [s].
        retreat_time: If set, the time to back off after a hand phase, in [s], in place
            of ``approach_time`` (0: no back-off, the hand has no target once its phase
            ends and the posture task brings the arm back). The back-off point stays
            where the hand touched while the body walks on: on the stairs ramp the IK
            turned the trunk by up to 15 deg to keep the hand behind it.
        rise_end: Fraction of a swing at which the foot reaches its peak height.
        xy_start: Fraction of a swing at which the horizontal motion starts.
        xy_end: Fraction of a swing at which the horizontal motion ends.
        descent_start: Fraction of a swing at which the foot starts descending.
        swing_pitch: Toe-down pitch of a swinging foot, in [rad] (0: the sole stays parallel
            to its placements). Reached at ``rise_end``, then back to flat when the foot is
            halfway across (the middle of ``xy_start .. xy_end``). With a flat sole the
            ankle's dorsiflexion limit (0.52 rad) lets a foot rise only about 5 cm under
            the hip (pelvis at ``half_sitting``); heel up by 0.3 rad, 14 cm; further
            forward the flat foot reaches higher again (10 cm ahead: 14 cm up).
        toe_off_time: If > 0, a foot that is the rear foot of a double support (see
            :func:`toe_off_phases`) lifts its heel about its toe edge during the last
            ``toe_off_time`` of its phase, in [s], while still in contact: the pitch goes
            from 0 to ``toe_off_pitch`` (minimum jerk), and the swing that follows starts
            from that pose, the pitch and the offset of the site blended out over its rise
            (``rise_end``). 0 (default): no toe-off.
        toe_off_pitch: The heel lift reached at the end of the toe-off, in [rad].
        toe_off_pivot: Distance from the sole site to the toe edge, in [m] (the real sole:
            half of its 0.283 m length).
        toe_off_pitch_by_contact: If set, ``toe_off_pitch`` per foot (contact name), in
            [rad]; a foot not listed uses ``toe_off_pitch`` (default: none).
        toe_off_time_by_contact: If set, ``toe_off_time`` per foot (contact name), in [s]
            (0: no toe-off for that foot); a foot not listed uses ``toe_off_time``
            (default: none). The loop gives the same times to the planner's toe-off
            (``toe_off_support``, ``toe_off_reach``). Only used when ``toe_off_time`` > 0.
        toe_off_min_lead: How far ahead the other foot's placement must be for a toe-off,
            in [m].
        approach_press: If true, a hand's approach ends at the phase's pressing depth
            (``press_depth`` into the surface) instead of at the surface, so that its target
            is continuous at the phase start and the hand touches before it (off by default).
    """

    lift_height: float = 0.05
    hand_radius: float = 0.04
    press_depth: float = 0.02
    standoff: float = 0.05
    approach_time: float = 0.4
    retreat_time: float | None = None
    rise_end: float = 0.3
    xy_start: float = 0.1
    xy_end: float = 0.7
    descent_start: float = 0.7
    swing_pitch: float = 0.0
    toe_off_time: float = 0.0
    toe_off_pitch: float = 0.0
    toe_off_pivot: float = 0.1415
    toe_off_min_lead: float = 0.1
    toe_off_pitch_by_contact: Mapping[str, float] | None = None
    toe_off_time_by_contact: Mapping[str, float] | None = None
    approach_press: bool = False

    def __post_init__(self) -> None:
        if not (0.0 < self.rise_end <= self.descent_start < 1.0
                and 0.0 <= self.xy_start < self.xy_end <= 1.0):
            raise InputError(
                "limb motion: need 0 < rise_end <= descent_start < 1 and "
                f"0 <= xy_start < xy_end <= 1, got rise_end={self.rise_end}, "
                f"descent_start={self.descent_start}, xy_start={self.xy_start}, "
                f"xy_end={self.xy_end}")
        if self.toe_off_time < 0.0:
            raise InputError(f"limb motion: toe_off_time must be >= 0, got {self.toe_off_time}")
        if self.retreat_time is not None and not self.retreat_time >= 0.0:
            raise InputError(f"limb motion: retreat_time must be >= 0, got {self.retreat_time}")
        refuse_negative("limb motion: toe_off_time_by_contact", self.toe_off_time_by_contact)


class LimbMotion:
    """Targets of every contact's frame over time.

    Args:
        plan: The contact plan.
        options: Trajectory settings.
    """

    def __init__(self, plan: ContactPlan, options: LimbMotionOptions | None = None) -> None:
        self.plan = plan
        self.options = o = options or LimbMotionOptions()
        names = [c.name for c in plan.contacts]
        for key in ("toe_off_pitch_by_contact", "toe_off_time_by_contact"):
            refuse_unknown_contacts(key, getattr(o, key), names)
        self._toe_off: frozenset[tuple[str, int]] = (
            toe_off_phases(plan, o.toe_off_min_lead) if o.toe_off_time > 0.0 else frozenset())
        # Each hand phase's hand frame, built once (at the IK's rate it cost a fifth of
        # the targets' time).
        self._hand_frames: dict[int, FloatArray] = {}

    def target(self, contact: Contact, t: float,
               toe_off_scale: float = 1.0) -> LimbTarget | None:
        """The target of ``contact`` at time ``t`` (``None``: no task, e.g. a free hand).

        ``toe_off_scale`` scales the heel lift of a foot in its toe-off (in [0, 1]), and
        the lift the swing that follows starts from (the loop passes its value at lift-off).
        """
        if contact.kind == "rectangle":
            return self._foot(contact, t, toe_off_scale)
        return self._hand(contact, t)

    def toe_off_pitch(self, contact: Contact, phase: Phase, t: float) -> float:
        """The heel lift of ``contact`` in ``phase`` at ``t``, in [rad] (0: none)."""
        o = self.options
        if not self._toe_off:
            return 0.0
        index = next(i for i, p in enumerate(contact.phases) if p is phase)
        if (contact.name, index) not in self._toe_off:
            return 0.0
        pitch = per_contact(o.toe_off_pitch_by_contact, contact.name, o.toe_off_pitch)
        duration = per_contact(o.toe_off_time_by_contact, contact.name, o.toe_off_time)
        if duration <= 0.0:
            return 0.0
        return pitch * smoothstep((t - phase.end + duration) / duration)

    def _foot(self, contact: Contact, t: float, toe_off_scale: float = 1.0) -> LimbTarget:
        duration = self.plan.duration
        active = contact.active_phase(min(t, duration), duration)
        if active is not None:
            pitch = self.toe_off_pitch(contact, active, t) * toe_off_scale
            if pitch == 0.0:
                return LimbTarget(active.position.copy(), active.rotation, True)
            position, rotation = toe_off_pose(active.position, active.rotation, pitch,
                                              self.options.toe_off_pivot)
            return LimbTarget(position, rotation, True)
        before = [p for p in contact.phases if p.end <= t + TIME_EPS]
        after = [p for p in contact.phases if p.start >= t - TIME_EPS]
        if not before or not after:
            phase = (before or after)[-1 if before else 0]
            return LimbTarget(phase.position.copy(), phase.rotation, False)
        a, b = before[-1], after[0]
        s = (t - a.end) / max(b.start - a.end, 1e-9)
        rotation = self._swing_rotation(a, b, s)
        position = self._swing_position(a, b, s)
        pitch = self.options.swing_pitch * self._pitch_weight(s)
        toe = self.toe_off_pitch(contact, a, a.end) * toe_off_scale
        if toe != 0.0:  # start from the toe-off's pose, blended out over the rise
            fade = 1.0 - smoothstep(s / self.options.rise_end)
            lifted, _ = toe_off_pose(a.position, a.rotation, toe, self.options.toe_off_pivot)
            position = position + fade * (lifted - a.position)
            pitch += fade * toe
        if pitch != 0.0:
            rotation = rotation @ _pitch(pitch)
        return LimbTarget(position, rotation, False, swing_phase=float(np.clip(s, 0.0, 1.0)))

    def _pitch_weight(self, s: float) -> float:
        """0 -> 1 over the rise, back to 0 from ``rise_end`` to halfway across."""
        o = self.options
        flat = max(0.5 * (o.xy_start + o.xy_end), o.rise_end + 1e-6)
        up = smoothstep(s / o.rise_end)
        down = smoothstep((s - o.rise_end) / (flat - o.rise_end))
        return up * (1.0 - down)

    def _swing_position(self, a: Phase, b: Phase, s: float) -> FloatArray:
        """Up until ``rise_end``, across from ``xy_start`` to ``xy_end``, then down.

        The descent starts at ``descent_start``; by default the foot rises in the first
        30 % of the swing, moves across from 10 % to 70 %, descends in the last 30 %.
        The horizontal motion ends before the descent, so that a foot that meets the
        ground early is already above its placement.
        """
        o = self.options
        peak = max(a.position[2], b.position[2]) + o.lift_height
        if s < o.rise_end:
            z = a.position[2] + (peak - a.position[2]) * smoothstep(s / o.rise_end)
        elif s > o.descent_start:
            z = peak + (b.position[2] - peak) * smoothstep(
                (s - o.descent_start) / (1.0 - o.descent_start))
        else:
            z = peak
        xy = a.position[:2] + (b.position[:2] - a.position[:2]) * smoothstep(
            (s - o.xy_start) / (o.xy_end - o.xy_start))
        return np.array([xy[0], xy[1], z])

    @staticmethod
    def _swing_rotation(a: Phase, b: Phase, s: float) -> FloatArray:
        w = smoothstep(s)
        normal = (1.0 - w) * a.normal + w * b.normal
        return rotation_from_normal(normal, (1.0 - w) * a.yaw + w * b.yaw)

    def hand_frame(self, phase: Phase) -> FloatArray:
        """A hand phase's hand frame (:func:`hand_rotation` of its normal), built once."""
        frame = self._hand_frames.get(id(phase))
        if frame is None:
            frame = self._hand_frames[id(phase)] = hand_rotation(phase.unit_normal)
        return frame

    def _hand(self, contact: Contact, t: float) -> LimbTarget | None:
        o = self.options
        retreat = o.approach_time if o.retreat_time is None else o.retreat_time
        for phase in contact.phases:
            if phase.start - o.approach_time <= t <= phase.end + retreat:
                n, rotation = phase.unit_normal, self.hand_frame(phase)
                if phase.start < t < phase.end or (phase.start <= TIME_EPS and t <= phase.end):
                    depth = o.hand_radius - o.press_depth
                    return LimbTarget(phase.position + depth * n, rotation, True)
                if t <= phase.start:  # approaching: from standoff to touching
                    s = smoothstep((t - phase.start + o.approach_time) / o.approach_time)
                    off = o.hand_radius + o.standoff * (1.0 - s)
                    if o.approach_press:
                        off -= o.press_depth * s
                elif retreat <= 0.0:
                    # No back-off (only t == phase.end gets here): no target, the
                    # posture task takes the arm back.
                    continue
                else:  # backing off
                    s = smoothstep((t - phase.end) / retreat)
                    off = o.hand_radius + o.standoff * s
                return LimbTarget(phase.position + off * n, rotation, False)
        return None
