"""The IK's limb targets in the closed loop: the planned trajectories, corrected on measures.

:class:`~mcwalk.controller.limb_motion.LimbMotion` gives each contact site's planned
trajectory; the loop corrects it with what it measures: in flight the feet held below the
measured CoM, a landed foot's latched yaw, a toe-off gated by the measured CoM, and the
hands' speed limit and force feedback. Each correction keeps state from one IK tick to
the next (the latched yaws, the gates, the hands' last commands and press offsets), which
lives here.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace

import mujoco
import numpy as np

from mcwalk.controller.contact_plan import Contact, rotation_from_normal
from mcwalk.controller.limb_motion import (
    LimbMotion,
    LimbTarget,
    per_contact,
    refuse_unknown_contacts,
    smoothstep,
)
from mcwalk.controller.scenario import Scenario
from mcwalk.sim.contact_forces import ContactForces
from mcwalk.sim.loop_options import LoopOptions


def hand_press_offset(offset: float, force: float, target: float, gain: float, dt: float,
                      bound: float) -> float:
    """One step of a hand's integral force feedback, in [m] (positive: into the surface).

    Args:
        offset: The current offset, in [m].
        force: The measured normal force, in [N].
        target: The force regulated to, in [N].
        gain: Offset rate per newton of force error, in [m/(N s)].
        dt: Time step, in [s].
        bound: The offset stays within ``[-bound, bound]``, in [m].
    """
    return float(np.clip(offset + gain * (target - force) * dt, -bound, bound))


class LimbTargets:
    """Every contact site's IK target, one call per IK tick.

    Args:
        scenario: The (closed-loop) scenario.
        options: Loop settings.
        limbs: The planned limb trajectories.
        model: The MuJoCo model.
        data: Its data (the sites' measured poses).
        forces: The measured contact forces.
        site_of: Contact name -> the name of its site in the model
            (:data:`mcwalk.models.constants.CONTACT_SITE_OF`).
    """

    def __init__(self, scenario: Scenario, options: LoopOptions, limbs: LimbMotion,
                 model: mujoco.MjModel, data: mujoco.MjData, forces: ContactForces,
                 site_of: Mapping[str, str]) -> None:
        self.scenario, self.options, self.limbs = scenario, options, limbs
        self._model, self._data, self._forces, self._site_of = model, data, forces, site_of
        refuse_unknown_contacts("toe_off_com_margin_by_contact",
                                options.toe_off_com_margin_by_contact,
                                [c.name for c in scenario.contact_plan.contacts])
        self._foot_yaw: dict[str, float] = {}  # contact name -> latched yaw, in [rad]
        self._swing_yaw_offset: dict[str, float] = {}  # at lift-off: latched - planned
        #: Contact name -> (phase start, time, gate) of its last gate in contact.
        self._toe_off_gates: dict[str, tuple[float, float, float]] = {}
        self._hand_cmd: dict[str, np.ndarray] = {}
        #: Contact name -> the hand's force feedback offset, in [m].
        self.press_offset: dict[str, float] = {}

    def at(self, t: float, in_flight: bool, com: np.ndarray) -> dict[str, LimbTarget | None]:
        """Every contact site's target at ``t``, with the measured CoM ``com`` [m].

        The limb trajectories; then in flight the feet held ``flight_com_height`` below the
        measured CoM, else the latched foot yaw (``foot_yaw_latch_force``); and the hands'
        speed limit (``hand_max_speed``) and force feedback (``hand_force_target``).
        """
        o = self.options
        if in_flight:  # airborne: each foot latches its yaw again when it lands
            self._foot_yaw.clear()
            self._swing_yaw_offset.clear()
        limbs: dict[str, LimbTarget | None] = {}
        for contact in self.scenario.contact_plan.contacts:
            site = self._site_of[contact.name]
            limb = self.limbs.target(contact, t, self.toe_off_gate(contact, t, com))
            if limb is not None and contact.kind == "rectangle":
                if in_flight:
                    position = limb.position.copy()
                    position[2] = max(position[2], com[2] - o.flight_com_height)
                    limb = replace(limb, position=position)
                elif o.foot_yaw_latch_force is not None:
                    limb = self._latch_foot_yaw(contact.name, limb)
            if contact.kind == "point" and o.hand_max_speed > 0.0:
                limb = self._rate_limited(site, limb)
            if contact.kind == "point" and o.hand_force_target > 0.0:
                limb = self._force_regulated(contact, limb, t)
            limbs[site] = limb
        return limbs

    def _latch_foot_yaw(self, name: str, limb: LimbTarget) -> LimbTarget:
        """A landed foot's target keeps the yaw it landed with.

        A foot on the ground cannot be turned by its position servos: commanding it back
        to the planned yaw after it landed a few degrees off twists the stance leg against
        the floor's friction, and the hip-yaw servos turn the body instead. So once the
        plan has the foot in contact and its measured normal force exceeds
        ``foot_yaw_latch_force``, its orientation target keeps the planned surface normal
        and the measured yaw; in the next swing the offset to the planned yaw is blended
        out with the swing's minimum-jerk profile.
        """
        planned_yaw = float(np.arctan2(limb.rotation[1, 0], limb.rotation[0, 0]))
        if not limb.in_contact:
            if name in self._foot_yaw:  # lift-off
                offset = self._foot_yaw.pop(name) - planned_yaw
                self._swing_yaw_offset[name] = float(np.arctan2(np.sin(offset), np.cos(offset)))
            offset = self._swing_yaw_offset.get(name, 0.0)
            if offset == 0.0:
                return limb
            w = 1.0 if limb.swing_phase is None else smoothstep(limb.swing_phase)
            if w >= 1.0:
                self._swing_yaw_offset.pop(name, None)
                return limb
            yaw = planned_yaw + (1.0 - w) * offset
            return replace(limb, rotation=rotation_from_normal(limb.rotation[:, 2], yaw))
        if name not in self._foot_yaw:
            self._swing_yaw_offset.pop(name, None)
            force = self._forces.all().get(name)
            threshold = self.options.foot_yaw_latch_force or 0.0
            if force is None or force @ limb.rotation[:, 2] < threshold:
                return limb
            site_id = self._model.site(self._site_of[name]).id
            site = self._data.site_xmat[site_id]
            self._foot_yaw[name] = float(np.arctan2(site[3], site[0]))
        return replace(limb, rotation=rotation_from_normal(limb.rotation[:, 2],
                                                           self._foot_yaw[name]))

    def toe_off_gate(self, contact: Contact, t: float, com: np.ndarray) -> float:
        """The fraction of a foot's planned heel lift allowed now (``toe_off_com_margin``).

        1 once the measured CoM ``com`` is ahead of the foot's toe edge (along the foot's
        x axis), 0 while it is ``toe_off_com_margin`` or more behind it, minimum jerk in
        between: a heel lifted while the CoM is behind the toe leaves the CoM behind the
        support. In the swing that follows, the gate keeps its value at lift-off, so that
        the swing starts from the heel lift commanded last (the planned full lift would be
        a jump of the foot's target in one IK step).
        """
        margin = self.options.toe_off_com_margin
        if margin is None or contact.kind != "rectangle":
            return 1.0
        margin = per_contact(self.options.toe_off_com_margin_by_contact, contact.name, margin)
        phase = contact.active_phase(min(t, self.scenario.duration), self.scenario.duration)
        last = self._toe_off_gates.get(contact.name)
        if phase is None:
            return 1.0 if last is None else last[2]
        axis = phase.rotation[:, 0]
        toe = phase.position + self.limbs.options.toe_off_pivot * axis
        ahead = float((com - toe) @ axis)
        gate = smoothstep(1.0 + ahead / margin) if margin > 0.0 else float(ahead >= 0.0)
        rate = self.options.toe_off_gate_rate
        if rate is not None and last is not None and last[0] == phase.start and t >= last[1]:
            gate = min(gate, last[2] + rate * (t - last[1]))
        self._toe_off_gates[contact.name] = (phase.start, t, gate)
        return gate

    def _rate_limited(self, site: str, limb: LimbTarget | None) -> LimbTarget | None:
        """``limb`` moved from the previous target at most ``hand_max_speed``.

        A new target (after none) starts at the site's measured position.
        """
        if limb is None:
            self._hand_cmd.pop(site, None)
            return None
        previous = self._hand_cmd.get(site)
        if previous is None:
            previous = self._data.site_xpos[self._model.site(site).id].copy()
        step = limb.position - previous
        reach = self.options.hand_max_speed * self.options.ik_period
        norm = float(np.linalg.norm(step))
        position = limb.position.copy() if norm <= reach else previous + step * (reach / norm)
        self._hand_cmd[site] = position
        return replace(limb, position=position)

    def _force_regulated(self, contact: Contact, limb: LimbTarget | None,
                         t: float) -> LimbTarget | None:
        """During ``contact``'s phase, ``limb`` moved along the normal by the force feedback.

        The offset (:func:`hand_press_offset`, from the normal force measured now) starts
        at 0 with each phase and is dropped after it.
        """
        phase = contact.active_phase(t, self.scenario.duration)
        if limb is None or phase is None or not limb.in_contact:
            self.press_offset.pop(contact.name, None)
            return limb
        o = self.options
        normal = phase.unit_normal
        # The hand contacts' geoms are named as the contacts (models.constants).
        force = float(self._forces.on(contact.name) @ normal)
        offset = hand_press_offset(self.press_offset.get(contact.name, 0.0), force,
                                   o.hand_force_target, o.hand_force_gain, o.ik_period,
                                   o.hand_force_max_offset)
        self.press_offset[contact.name] = offset
        return LimbTarget(limb.position - offset * normal, limb.rotation, limb.in_contact,
                          limb.swing_phase)
