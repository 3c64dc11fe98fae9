"""The settings added for the closed-loop stairs: all off by default, each doing one thing."""

from __future__ import annotations

import tomllib
from dataclasses import replace
from typing import Any

import numpy as np
import pytest

from mcwalk.controller.horizon import sub_horizon
from mcwalk.controller.limb_motion import LimbMotion, LimbMotionOptions
from mcwalk.controller.mpc import MpcOptions, RecedingHorizonMpc
from mcwalk.controller.planner import make_planner
from mcwalk.controller.scenario import closed_loop_scenarios, load_run_scenario, parse_scenario
from mcwalk.errors import InputError, ScenarioError
from mcwalk.sim.loop_options import LoopOptions, loop_options_for


def _stairs_data() -> dict[str, Any]:
    return tomllib.loads(closed_loop_scenarios()["stairs-hand"].read_text())


def _left_foot_swing(options: LimbMotionOptions) -> tuple[LimbMotion, Any]:
    scenario = load_run_scenario("stairs-hand")
    contact = scenario.contact_plan.contacts[0]  # left foot: floor -> step 1 over 0.6..1.2 s
    return LimbMotion(scenario.contact_plan, options), contact


def test_default_swing_profile_is_the_previous_one() -> None:
    # Up in the first 30 %, across from 10 % to 70 %, down in the last 30 %.
    motion, foot = _left_foot_swing(LimbMotionOptions())
    a, b = foot.phases[0].position, foot.phases[1].position
    peak = max(a[2], b[2]) + 0.05
    at = {s: motion.target(foot, 0.6 + 0.6 * s) for s in (0.1, 0.3, 0.5, 0.7)}
    np.testing.assert_allclose(at[0.1].position[:2], a[:2], atol=1e-12)
    assert at[0.3].position[2] == pytest.approx(peak)
    assert at[0.7].position[2] == pytest.approx(peak)
    np.testing.assert_allclose(at[0.7].position[:2], b[:2], atol=1e-12)
    for target in at.values():  # no pitch by default
        np.testing.assert_allclose(target.rotation, np.eye(3), atol=1e-12)


def test_swing_pitch_lifts_the_heel_and_lands_flat() -> None:
    options = LimbMotionOptions(swing_pitch=0.4, rise_end=0.35, xy_start=0.2, xy_end=0.8,
                                descent_start=0.8)
    motion, foot = _left_foot_swing(options)

    def pitch(s: float) -> float:
        r = motion.target(foot, 0.6 + 0.6 * s).rotation
        return float(np.arctan2(-r[2, 0], r[0, 0]))  # positive: the toe (x axis) down

    assert pitch(0.0) == pytest.approx(0.0, abs=1e-12)
    assert pitch(0.35) == pytest.approx(0.4)
    assert pitch(0.5) == pytest.approx(0.0, abs=1e-12)  # flat halfway across
    assert pitch(0.9) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("bad", [{"rise_end": 0.0}, {"rise_end": 0.8, "descent_start": 0.7},
                                 {"xy_start": 0.7, "xy_end": 0.7}, {"descent_start": 1.0}])
def test_swing_fractions_are_checked(bad: dict[str, float]) -> None:
    with pytest.raises(InputError):
        LimbMotionOptions(**bad)


def test_reach_bound_above_the_lowest_foot_applies_across_a_step() -> None:
    scenario = load_run_scenario("stairs-hand")
    h = sub_horizon(scenario, 1.2, 8, np.array([0.1, 0.0, 0.68]), np.zeros(3),
                    np.array([0.2, 0.0, 0.7]), mass=40.0)
    lo, hi = h.height_bounds()
    # t_0 (the measured state) is never bounded.
    assert (lo[0], hi[0]) == (-np.inf, np.inf)
    # Double support, left foot on step 1 (0.15 m), right on the floor: at most 0.70 above
    # the floor foot, at least 0.50 above the step foot.
    ds = (h.times > 1.2 + 1e-9) & (h.times < 1.9 - 1e-9)
    np.testing.assert_allclose(hi[ds], 0.70)
    np.testing.assert_allclose(lo[ds], 0.65)
    # Without the new bound the upper bound is 0.67 above the highest foot.
    lo2, hi2 = replace(h, max_height_above_lowest_support=None).height_bounds()
    np.testing.assert_allclose(hi2[ds], 0.82)
    np.testing.assert_allclose(lo2, lo)


def test_the_new_com_bound_must_be_positive() -> None:
    data = _stairs_data()
    data["com"]["max_height_above_lowest_support"] = -0.1
    with pytest.raises(ScenarioError):
        parse_scenario(data, "test")


def test_closed_loop_sub_tables() -> None:
    scenario = load_run_scenario("stairs-hand")
    o = loop_options_for(scenario)  # the shared tables only
    assert o.limbs.xy_start == pytest.approx(0.25) and o.limbs.approach_press
    assert o.ik.swing_foot_orientation_cost == pytest.approx(0.3)
    assert not o.free_intermediate_end_velocity and o.hand_max_speed == 0.0
    aqp, fpp = (loop_options_for(scenario, p) for p in ("aqp", "fpp-sca"))
    assert aqp.limbs.swing_pitch == pytest.approx(0.35)
    assert aqp.ik.swing_foot_position_cost == pytest.approx(10.0)
    assert fpp.ik.swing_foot_position_cost == pytest.approx(22.0)
    assert fpp.free_intermediate_end_velocity and fpp.hand_max_speed == pytest.approx(0.76)
    assert not aqp.free_intermediate_end_velocity and aqp.hand_max_speed == 0.0
    walk = loop_options_for(load_run_scenario("walk"))  # the walk keeps every default
    defaults = LoopOptions()
    assert (walk.limbs, walk.ik) == (defaults.limbs, defaults.ik)
    assert not walk.free_intermediate_end_velocity and walk.hand_max_speed == 0.0


@pytest.mark.parametrize("table,key", [("limbs", "lift"), ("ik", "com_gains")])
def test_unknown_sub_table_keys_are_refused(table: str, key: str) -> None:
    data = _stairs_data()
    data["closed_loop"][table][key] = 1.0
    with pytest.raises(ScenarioError) as info:
        loop_options_for(parse_scenario(data, "test"))
    assert f"closed_loop.{table}.{key}" in str(info.value)


def test_free_intermediate_end_velocity_only_frees_intermediate_horizons() -> None:
    scenario = load_run_scenario("stairs-hand")
    assert scenario.terminal_velocity_zero

    def mpc(free: bool) -> RecedingHorizonMpc:
        return RecedingHorizonMpc(scenario, make_planner("aqp", {}), 40.0,
                                  MpcOptions(free_intermediate_end_velocity=free))

    x, v = scenario.com_initial_position, np.zeros(3)
    assert mpc(False).horizon_at(0.0, x, v, None).terminal_velocity_zero
    assert not mpc(True).horizon_at(0.0, x, v, None).terminal_velocity_zero
    # The horizon that reaches the scenario's end keeps x(T) at rest.
    assert mpc(True).horizon_at(scenario.duration - 0.5, x, v, None).terminal_velocity_zero


def test_contradicting_height_bounds_are_reported_not_sent_to_the_solver() -> None:
    # min 0.50 m above the highest foot (on step 1, 0.15 m) against at most 0.64 m above the
    # lowest (the floor) leaves no height in the double support across the step.
    from mcwalk.controller.horizon import full_horizon
    from mcwalk.errors import InfeasibleError

    scenario = replace(load_run_scenario("stairs-hand"), max_height_above_lowest_support=0.64)
    with pytest.raises(InfeasibleError, match="height bounds contradict at t = "):
        full_horizon(scenario, mass=40.53).height_bounds()


def test_toe_off_pose_pivots_about_the_toe_edge() -> None:
    from mcwalk.controller.limb_motion import toe_off_pose

    yaw = 0.3
    c, s = np.cos(yaw), np.sin(yaw)
    flat = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    site = np.array([0.1, -0.2, 0.15])
    position, rotation = toe_off_pose(site, flat, 0.5, 0.1415)
    toe = site + 0.1415 * flat[:, 0]
    np.testing.assert_allclose(position + 0.1415 * rotation[:, 0], toe, atol=1e-12)
    heel = position - 0.1415 * rotation[:, 0]
    assert heel[2] == pytest.approx(0.15 + 2 * 0.1415 * np.sin(0.5))  # the heel is up
    np.testing.assert_allclose(rotation[:, 1], flat[:, 1], atol=1e-12)  # about the sole's y
    np.testing.assert_allclose(toe_off_pose(site, flat, 0.0, 0.1415)[0], site, atol=1e-12)


def test_toe_off_only_for_the_rear_foot_of_a_double_support() -> None:
    from mcwalk.controller.limb_motion import toe_off_phases

    plan = load_run_scenario("stairs-hand").contact_plan
    # The right foot leaves the floor with the left on step 1 (0.24 m ahead), the left
    # leaves step 1 with the right on step 2 (0.24 m ahead); the first step starts from
    # the feet side by side.
    assert toe_off_phases(plan, 0.1) == {("right_foot", 0), ("left_foot", 1)}
    assert toe_off_phases(plan, 0.25) == frozenset()


def test_toe_off_lifts_the_heel_in_contact_then_the_swing_starts_there() -> None:
    options = LimbMotionOptions(toe_off_time=0.4, toe_off_pitch=0.5, rise_end=0.35,
                                xy_start=0.2, xy_end=0.8, descent_start=0.8)
    scenario = load_run_scenario("stairs-hand")
    motion = LimbMotion(scenario.contact_plan, options)
    right = scenario.contact_plan.contacts[1]  # floor until 1.9 s, step 2 from 2.5 s

    def pitch(t: float) -> float:
        r = motion.target(right, t).rotation
        return float(np.arctan2(-r[2, 0], r[0, 0]))

    assert pitch(1.5) == pytest.approx(0.0, abs=1e-12)  # before the toe-off
    before, after = motion.target(right, 1.9 - 1e-6), motion.target(right, 1.9 + 1e-6)
    assert before.in_contact and not after.in_contact
    assert pitch(1.9 - 1e-6) == pytest.approx(0.5, abs=1e-6)
    np.testing.assert_allclose(before.position, after.position, atol=1e-5)  # continuous
    np.testing.assert_allclose(before.position[0] + 0.1415 * before.rotation[0, 0],
                               right.phases[0].position[0] + 0.1415, atol=1e-9)
    assert motion.target(right, 1.7, toe_off_scale=0.0).rotation == pytest.approx(np.eye(3))
    # A partial lift (the loop's CoM gate) carries on into the swing: the swing starts
    # from the lift commanded at lift-off, not from the full one.
    for scale in (0.0, 0.3):
        held, swing = (motion.target(right, t, toe_off_scale=scale) for t in (1.9 - 1e-6,
                                                                              1.9 + 1e-6))
        np.testing.assert_allclose(held.position, swing.position, atol=1e-5)
        np.testing.assert_allclose(held.rotation, swing.rotation, atol=1e-4)
    # Off by default: the left foot's first swing, and every phase, as before.
    default = LimbMotion(scenario.contact_plan, LimbMotionOptions())
    np.testing.assert_allclose(default.target(right, 1.85).rotation, np.eye(3), atol=1e-12)
    with pytest.raises(InputError):
        LimbMotionOptions(toe_off_time=-0.1)


def test_toe_off_pitch_by_contact_sets_one_foots_heel_lift_and_its_swing_start() -> None:
    scenario = load_run_scenario("stairs-hand")
    left, right = scenario.contact_plan.contacts[:2]  # toe-offs at 3.2 s and at 1.9 s
    motion = LimbMotion(scenario.contact_plan, LimbMotionOptions(
        toe_off_time=0.4, toe_off_pitch=0.8, toe_off_pitch_by_contact={"left_foot": 0.5}))

    def pitch(contact: Any, t: float) -> float:
        r = motion.target(contact, t).rotation
        return float(np.arctan2(-r[2, 0], r[0, 0]))

    assert pitch(right, 1.9 - 1e-6) == pytest.approx(0.8, abs=1e-6)  # not listed
    assert pitch(left, 3.2 - 1e-6) == pytest.approx(0.5, abs=1e-6)
    # The left foot's swing starts from its own lift.
    held, swing = motion.target(left, 3.2 - 1e-6), motion.target(left, 3.2 + 1e-6)
    np.testing.assert_allclose(held.rotation, swing.rotation, atol=1e-4)
    np.testing.assert_allclose(held.position, swing.position, atol=1e-5)
    with pytest.raises(InputError, match="no contact 'left_hand'. Available contacts"):
        LimbMotion(scenario.contact_plan, LimbMotionOptions(
            toe_off_pitch_by_contact={"left_hand": 0.5}))


def test_toe_off_horizon_moves_the_rear_foot_to_its_toe_and_lets_the_com_rise() -> None:
    from mcwalk.controller.limb_motion import smoothstep, toe_off_phases
    from mcwalk.controller.mpc import toe_off_horizon

    scenario = load_run_scenario("stairs-hand")
    plan = scenario.contact_plan
    h = sub_horizon(scenario, 1.3, 8, np.array([0.12, 0.0, 0.69]), np.zeros(3),
                    np.array([0.22, 0.0, 0.75]), mass=40.0)  # t = 1.3 .. 2.1
    t = toe_off_horizon(h, plan, 0.4, toe_off_phases(plan, 0.1), 0.1415, (0.06, 0.03), 0.08)
    right = np.flatnonzero(h.contacts.contact_of_point == plan.names.index("right_foot"))
    left = np.flatnonzero(h.contacts.contact_of_point == plan.names.index("left_foot"))
    during = (h.times > 1.5 + 1e-9) & (h.times < 1.9 - 1e-9)  # 1.6, 1.7, 1.8
    assert during.sum() == 3
    x = t.contacts.points[:, right, 0]
    np.testing.assert_allclose(x[during].max(axis=1), 0.1415, atol=1e-12)  # the toe edge
    np.testing.assert_allclose(x[during].min(axis=1), 0.1415 - 0.06, atol=1e-12)
    np.testing.assert_allclose(t.contacts.points[~during], h.contacts.points[~during])
    np.testing.assert_allclose(t.contacts.points[:, left], h.contacts.points[:, left])
    # The reach bound above the (lowest) floor foot rises with the toe-off's progress.
    lo, hi = h.height_bounds()
    lo2, hi2 = t.height_bounds()
    rise = [0.08 * smoothstep((s - 1.5) / 0.4) for s in h.times[during]]
    np.testing.assert_allclose(hi2[during] - hi[during], rise, atol=1e-12)
    np.testing.assert_allclose(hi2[~during], hi[~during])
    np.testing.assert_allclose(lo2, lo)


def test_toe_off_is_off_in_the_mpc_by_default() -> None:
    scenario = load_run_scenario("stairs-hand")
    mpc = RecedingHorizonMpc(scenario, make_planner("aqp", {}), 40.0, MpcOptions())
    h = mpc.horizon_at(1.3, np.array([0.12, 0.0, 0.69]), np.zeros(3), None)
    assert h.reach_offsets is None
    np.testing.assert_allclose(h.contacts.points,
                               scenario.contact_plan.sample(h.times).points)


def test_the_toe_off_gate_keeps_its_lift_off_value_through_the_swing() -> None:
    from mcwalk.sim.loop import ClosedLoop

    scenario = load_run_scenario("stairs-hand")
    loop = ClosedLoop(scenario, "aqp", loop_options_for(scenario, "aqp"))
    right = scenario.contact_plan.contacts[1]  # toe edge at x = 0.1415 m until 1.9 s
    margin = loop.options.toe_off_com_margin
    assert margin is not None
    gate = loop.limb_targets.toe_off_gate
    halfway = np.array([0.1415 - 0.5 * margin, 0.0, 0.7])  # the CoM halfway into the gate
    assert gate(right, 1.85, halfway) == pytest.approx(0.5)
    behind = np.array([0.0, 0.0, 0.7])  # in the swing the gate no longer looks
    assert gate(right, 2.0, behind) == pytest.approx(0.5)
    assert gate(right, 1.85, behind) == 0.0  # in contact again: the CoM decides
