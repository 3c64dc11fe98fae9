"""Options added for the stairs ramp at 10 cm: all off by default, each doing one thing."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
import pytest

from mcwalk.controller.horizon import sub_horizon
from mcwalk.controller.limb_motion import (
    LimbMotion,
    LimbMotionOptions,
    smoothstep,
    toe_off_phases,
)
from mcwalk.controller.mpc import toe_off_horizon
from mcwalk.controller.scenario import load_run_scenario
from mcwalk.errors import InputError
from mcwalk.sim.loop_options import LoopOptions, loop_options_for


def _pitch(motion: LimbMotion, contact: Any, t: float) -> float:
    r = motion.target(contact, t).rotation
    return float(np.arctan2(-r[2, 0], r[0, 0]))


def test_toe_off_time_by_contact_sets_one_foots_toe_off_interval() -> None:
    scenario = load_run_scenario("stairs-hand")
    left, right = scenario.contact_plan.contacts[:2]  # toe-offs end at 3.2 s and 1.9 s
    motion = LimbMotion(scenario.contact_plan, LimbMotionOptions(
        toe_off_time=0.4, toe_off_pitch=0.8, toe_off_time_by_contact={"left_foot": 0.2}))
    # The right foot (not listed): 0.4 s, halfway at 1.7 s.
    assert _pitch(motion, right, 1.5 - 1e-6) == pytest.approx(0.0, abs=1e-9)
    assert _pitch(motion, right, 1.7) == pytest.approx(0.4, abs=1e-9)
    # The left foot: 0.2 s, flat until 3.0 s, halfway at 3.1 s, full at lift-off.
    assert _pitch(motion, left, 3.0 - 1e-6) == pytest.approx(0.0, abs=1e-9)
    assert _pitch(motion, left, 3.1) == pytest.approx(0.4, abs=1e-9)
    assert _pitch(motion, left, 3.2 - 1e-6) == pytest.approx(0.8, abs=1e-5)
    held, swing = motion.target(left, 3.2 - 1e-6), motion.target(left, 3.2 + 1e-6)
    np.testing.assert_allclose(held.position, swing.position, atol=1e-5)
    # 0: no toe-off for that foot.
    none = LimbMotion(scenario.contact_plan, LimbMotionOptions(
        toe_off_time=0.4, toe_off_pitch=0.8, toe_off_time_by_contact={"left_foot": 0.0}))
    assert _pitch(none, left, 3.2 - 1e-6) == pytest.approx(0.0, abs=1e-12)
    assert _pitch(none, right, 1.9 - 1e-6) == pytest.approx(0.8, abs=1e-5)
    with pytest.raises(InputError, match="toe_off_time_by_contact: no contact 'left_hand'"):
        LimbMotion(scenario.contact_plan, LimbMotionOptions(
            toe_off_time=0.4, toe_off_time_by_contact={"left_hand": 0.2}))
    with pytest.raises(InputError):
        LimbMotionOptions(toe_off_time=0.4, toe_off_time_by_contact={"left_foot": -0.1})


def test_toe_off_horizon_takes_the_per_foot_toe_off_time() -> None:
    scenario = load_run_scenario("stairs-hand")
    plan = scenario.contact_plan
    h = sub_horizon(scenario, 2.5, 8, np.array([0.30, 0.0, 0.85]), np.zeros(3),
                    np.array([0.48, 0.0, 0.965]), mass=40.0)  # t = 2.5 .. 3.3
    phases = toe_off_phases(plan, 0.1)
    left = np.flatnonzero(h.contacts.contact_of_point == plan.names.index("left_foot"))
    full = toe_off_horizon(h, plan, 0.6, phases, 0.1415, (0.06, 0.03), 0.08)
    short = toe_off_horizon(h, plan, 0.6, phases, 0.1415, (0.06, 0.03), 0.08,
                            {"left_foot": 0.25})
    toe = 0.24 + 0.1415  # the left foot on step 1 at x = 0.24 m
    x_full, x_short = full.contacts.points[:, left, 0], short.contacts.points[:, left, 0]
    in_full = (h.times > 2.6 + 1e-9) & (h.times < 3.2 - 1e-9)
    in_short = (h.times > 2.95 + 1e-9) & (h.times < 3.2 - 1e-9)  # 3.0, 3.1
    assert in_short.sum() == 2
    np.testing.assert_allclose(x_full[in_full].max(axis=1), toe, atol=1e-12)
    np.testing.assert_allclose(x_short[in_short].max(axis=1), toe, atol=1e-12)
    np.testing.assert_allclose(short.contacts.points[~in_short], h.contacts.points[~in_short])
    rise = [0.08 * smoothstep((s - 2.95) / 0.25) for s in h.times[in_short]]
    np.testing.assert_allclose(short.reach_offsets[in_short][:, left[0]], rise, atol=1e-12)
    # 0: no toe-off for the left foot; None: the common time.
    off = toe_off_horizon(h, plan, 0.6, phases, 0.1415, (0.06, 0.03), 0.08, {"left_foot": 0.0})
    np.testing.assert_allclose(off.contacts.points, h.contacts.points)
    same = toe_off_horizon(h, plan, 0.6, phases, 0.1415, (0.06, 0.03), 0.08, None)
    np.testing.assert_allclose(same.contacts.points, full.contacts.points)


def test_the_loop_gives_the_per_foot_toe_off_time_to_the_planner() -> None:
    from mcwalk.sim.loop import ClosedLoop

    scenario = load_run_scenario("stairs-hand")
    base = loop_options_for(scenario, "aqp")
    assert base.limbs.toe_off_time_by_contact is None  # off by default
    loop = ClosedLoop(scenario, "aqp", base)
    assert loop.mpc.options.toe_off_time_by_contact is None
    from dataclasses import replace
    options = replace(base, limbs=replace(base.limbs, toe_off_time_by_contact={"left_foot": 0.2}))
    loop = ClosedLoop(scenario, "aqp", options)
    assert loop.mpc.options.toe_off_time_by_contact == {"left_foot": 0.2}


def test_toe_off_com_margin_by_contact_sets_one_foots_gate() -> None:
    from dataclasses import replace

    from mcwalk.sim.loop import ClosedLoop
    assert LoopOptions().toe_off_com_margin_by_contact is None  # off by default
    scenario = load_run_scenario("stairs-hand")  # its AQP loop sets one (session 11): reset
    base = replace(loop_options_for(scenario, "aqp"), toe_off_com_margin_by_contact=None,
                   toe_off_gate_rate=None)
    margin = base.toe_off_com_margin
    assert margin is not None
    loop = ClosedLoop(scenario, "aqp", replace(base, toe_off_com_margin_by_contact={
        "left_foot": 0.0}))
    left, right = scenario.contact_plan.contacts[:2]
    gate = loop.limb_targets.toe_off_gate
    right_toe = 0.1415  # the right foot on the floor at x = 0 until 1.9 s
    assert gate(right, 1.85, np.array([right_toe - 0.5 * margin, 0.0, 0.7])) == \
        pytest.approx(0.5)  # not listed: the common margin
    left_toe = left.phases[1].position[0] + 0.1415
    assert gate(left, 3.1, np.array([left_toe - 1e-3, 0.0, 0.8])) == 0.0  # a step at 0
    assert gate(left, 3.1, np.array([left_toe + 1e-3, 0.0, 0.8])) == 1.0
    loop = ClosedLoop(scenario, "aqp", replace(base, toe_off_com_margin_by_contact={
        "left_foot": 0.1}))
    assert loop.limb_targets.toe_off_gate(left, 3.1, np.array([left_toe - 0.05, 0.0, 0.8])) \
        == pytest.approx(0.5)


def test_toe_off_gate_rate_limits_how_fast_the_heel_lift_is_let_in() -> None:
    from dataclasses import replace

    from mcwalk.sim.loop import ClosedLoop
    assert LoopOptions().toe_off_gate_rate is None  # off by default
    scenario = load_run_scenario("stairs-hand")  # its AQP loop sets one (session 11): reset
    base = replace(loop_options_for(scenario, "aqp"), toe_off_gate_rate=None,
                   toe_off_com_margin_by_contact=None)
    left = scenario.contact_plan.contacts[0]
    ahead = np.array([left.phases[1].position[0] + 0.1415 + 0.01, 0.0, 0.8])  # past the toe
    behind = np.array([0.0, 0.0, 0.8])
    loop = ClosedLoop(scenario, "aqp", base)
    gate = loop.limb_targets.toe_off_gate
    assert gate(left, 3.0, behind) == 0.0
    assert gate(left, 3.004, ahead) == 1.0  # without a limit: at once
    loop = ClosedLoop(scenario, "aqp", replace(base, toe_off_gate_rate=10.0))
    gate = loop.limb_targets.toe_off_gate
    assert gate(left, 3.0, behind) == 0.0
    assert gate(left, 3.004, ahead) == pytest.approx(0.04)
    assert gate(left, 3.054, ahead) == pytest.approx(0.54)
    assert gate(left, 3.15, ahead) == 1.0
    assert gate(left, 3.1, behind) == 0.0  # it falls at once


def test_torso_yaw_feedback_turns_the_torso_target_by_the_ik_base_yaw_lag() -> None:
    from dataclasses import replace

    from mcwalk.sim.loop import ClosedLoop

    scenario = load_run_scenario("walk-hand")
    base = loop_options_for(scenario, "aqp")
    assert base.torso_yaw_feedback == 0.0  # off by default

    def yawed(loop: ClosedLoop, angle: float) -> None:  # the real base turned by `angle`
        c, s = np.cos(angle / 2), np.sin(angle / 2)
        w, x, y, z = loop.data.qpos[3:7]
        loop.data.qpos[3:7] = [c * w - s * z, c * x - s * y, c * y + s * x, c * z + s * w]
        mujoco.mj_forward(loop.model, loop.data)

    loop = ClosedLoop(scenario, "aqp", base)
    loop.measure()
    loop.mpc_tick()
    yawed(loop, 0.2)
    assert loop.ik_targets(0.0).torso_yaw == 0.0
    loop = ClosedLoop(scenario, "aqp", replace(base, torso_yaw_feedback=0.5))
    loop.measure()
    loop.mpc_tick()
    assert loop.ik_targets(0.0).torso_yaw == pytest.approx(0.0, abs=1e-9)
    yawed(loop, 0.2)
    assert loop.ik_targets(0.0).torso_yaw == pytest.approx(-0.1, abs=1e-6)


@pytest.mark.parametrize("retreat", [None, 0.0, 0.2])
def test_retreat_time_sets_the_hands_back_off_after_its_phase(retreat: float | None) -> None:
    scenario = load_run_scenario("walk-hand")
    hand = next(c for c in scenario.contact_plan.contacts if c.kind == "point")
    phase = hand.phases[0]
    options = LimbMotionOptions(approach_time=0.4, standoff=0.05, retreat_time=retreat)
    motion = LimbMotion(scenario.contact_plan, options)
    before = motion.target(hand, phase.start - 0.2)  # the approach: always approach_time
    assert before is not None and not before.in_contact
    back = 0.4 if retreat is None else retreat
    for dt in (0.1, 0.3):
        target = motion.target(hand, phase.end + dt)
        if dt < back:
            assert target is not None and not target.in_contact
            off = (target.position - phase.position) @ phase.unit_normal
            s = smoothstep(dt / back)
            assert off == pytest.approx(options.hand_radius + options.standoff * s)
        else:
            assert target is None
    assert motion.target(hand, phase.end - 1e-3).in_contact


def test_the_ramp_options_refuse_bad_values_and_unknown_contacts() -> None:
    from dataclasses import replace

    from mcwalk.sim.loop import ClosedLoop

    with pytest.raises(InputError, match="toe_off_gate_rate"):
        LoopOptions(toe_off_gate_rate=0.0)
    with pytest.raises(InputError, match="torso_yaw_feedback"):
        LoopOptions(torso_yaw_feedback=float("nan"))
    with pytest.raises(InputError, match="toe_off_com_margin_by_contact"):
        LoopOptions(toe_off_com_margin_by_contact={"left_foot": -0.01})
    with pytest.raises(InputError, match="retreat_time"):
        LimbMotionOptions(retreat_time=-0.1)
    scenario = load_run_scenario("stairs-hand")
    base = loop_options_for(scenario, "aqp")
    with pytest.raises(InputError, match="no contact 'left_toe'.*left_foot"):
        ClosedLoop(scenario, "aqp", replace(base, toe_off_com_margin_by_contact={
            "left_toe": 0.0}))
