"""``swing_foot_orientation_cost`` (the IK) and ``approach_press`` (a hand's approach)."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest

from mcwalk.controller.limb_motion import LimbMotion, LimbMotionOptions, LimbTarget
from mcwalk.controller.scenario import load_run_scenario
from mcwalk.controller.wbik import IkOptions, IkTargets, WholeBodyIk


def _ik(options: IkOptions) -> tuple[WholeBodyIk, mujoco.MjData]:
    from mcwalk.models import constants as names
    from mcwalk.models import load_model

    scenario = load_run_scenario("walk")
    model = load_model(scenario, variant=scenario.robot_variant)
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key(names.HALF_SITTING).id)
    mujoco.mj_forward(model, data)
    ik = WholeBodyIk(model, data.qpos.copy(), names.CONTACT_SITES, names.TORSO_BODY,
                     names.LEGS, names.VELOCITY_LIMITS, options)
    return ik, data


def _sole(data: mujoco.MjData, ik: WholeBodyIk, site: str, in_contact: bool) -> LimbTarget:
    sid = ik.model.site(site).id
    return LimbTarget(data.site_xpos[sid].copy(), data.site_xmat[sid].reshape(3, 3).copy(),
                      in_contact, None if in_contact else 0.5)


@pytest.mark.parametrize("swing_cost", [None, 0.3])
def test_a_swinging_foot_gets_its_own_orientation_cost(swing_cost: float | None) -> None:
    options = IkOptions(foot_orientation_cost=10.0, swing_foot_orientation_cost=swing_cost)
    ik, data = _ik(options)
    com = ik.configuration.data.subtree_com[1].copy()
    limbs = {"left_sole": _sole(data, ik, "left_sole", in_contact=False),
             "right_sole": _sole(data, ik, "right_sole", in_contact=True)}
    ik.step(data.qpos, IkTargets(com=com, limbs=limbs), 0.004)
    swing = 10.0 if swing_cost is None else swing_cost
    np.testing.assert_allclose(ik.limb_tasks["left_sole"].cost[3:], swing)
    np.testing.assert_allclose(ik.limb_tasks["right_sole"].cost[3:], 10.0)
    np.testing.assert_allclose(ik.limb_tasks["left_sole"].cost[:3],
                               options.foot_position_cost)
    # It lands: the stance cost again.
    limbs["left_sole"] = replace(limbs["left_sole"], in_contact=True, swing_phase=None)
    ik.step(data.qpos, IkTargets(com=com, limbs=limbs), 0.004)
    np.testing.assert_allclose(ik.limb_tasks["left_sole"].cost[3:], 10.0)


@pytest.mark.parametrize("press", [False, True])
def test_approach_press_makes_the_hand_target_continuous_at_the_phase_start(
        press: bool) -> None:
    scenario = load_run_scenario("walk-hand")
    options = replace(LimbMotionOptions(), approach_press=press)
    limbs = LimbMotion(scenario.contact_plan, options)
    hand = next(c for c in scenario.contact_plan.contacts if c.name == "right_hand")
    phase = hand.phases[0]
    n = phase.unit_normal

    def offset(t: float) -> float:
        target = limbs.target(hand, t)
        assert target is not None
        return float((target.position - phase.position) @ n)

    o = options
    start = offset(phase.start - o.approach_time)
    at_start, inside = offset(phase.start), offset(phase.start + 0.01)
    assert start == pytest.approx(o.hand_radius + o.standoff)  # the approach starts off it
    assert inside == pytest.approx(o.hand_radius - o.press_depth)
    # Pressing already as the phase starts, or touching and then a press_depth jump.
    expected = o.hand_radius - o.press_depth if press else o.hand_radius
    assert at_start == pytest.approx(expected)
