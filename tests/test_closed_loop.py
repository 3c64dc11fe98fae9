"""Closed-loop runs: the must-show targets of issue 5, asserted for each run.

A run passes when the robot does not fall, its torso yaw stays within 10 degrees, the
final CoM is within 5 cm of the scenario's final CoM and every foot within 2 cm of its
final placement. Runs that do not meet them yet are marked ``xfail(strict=True)`` with the
measured reason: they fail loudly the day they pass, so the mark cannot outlive the bug.
"""

from __future__ import annotations

from functools import cache
from typing import Any

import numpy as np
import pytest

from mcwalk.controller.scenario import closed_loop_scenarios, load_run_scenario
from mcwalk.sim.loop import ClosedLoop
from mcwalk.sim.loop_options import loop_options_for


@cache
def _run(name: str, planner: str, failures: frozenset[int] = frozenset()) -> dict[str, Any]:
    scenario = load_run_scenario(name)
    loop = ClosedLoop(scenario, planner,
                      loop_options_for(scenario, planner,
                                       forced_mpc_failures=failures))
    return loop.run()


def _check(summary: dict[str, Any]) -> None:
    assert not summary["fell"], summary["fall_reason"]
    assert summary["max_torso_yaw_deg"] <= 10.0
    assert summary["final_com_error_m"] <= 0.05
    assert summary["final_foot_error_m"] <= 0.02


NOT_YET = {
    ("stairs-hand", "fpp-sca"): "the CoM stalls at x = 0.10 m in the first double support "
                                "and the robot tips back as the right foot leaves: torso "
                                "tilt at 2.72 s; with the left foot 3 cm further forward "
                                "on step 1 it stands but misses on the yaw and the hand "
                                "(see closed_loop/stairs-hand.toml)",
}

RUNS = [("walk", "aqp"), ("walk", "fpp-sca"), ("walk-hand", "aqp"), ("walk-hand", "fpp-sca"),
        ("stairs-hand", "aqp"), ("stairs-hand", "fpp-sca"), ("jump", "aqp")]


@pytest.mark.parametrize("name,planner", [
    pytest.param(n, p, marks=pytest.mark.xfail(reason=NOT_YET[(n, p)], strict=True))
    if (n, p) in NOT_YET else (n, p) for n, p in RUNS])
def test_run_meets_the_targets(name: str, planner: str) -> None:
    if name not in closed_loop_scenarios():
        pytest.fail(f"'{name}' has no closed-loop variant")
    _check(_run(name, planner))


def test_walk_aqp_does_not_fall_and_ends_in_place() -> None:
    # The part of the targets that the closed-loop walk meets today.
    s = _run("walk", "aqp")
    assert not s["fell"], s["fall_reason"]
    assert s["final_com_error_m"] <= 0.05
    assert s["final_foot_error_m"] <= 0.02
    assert s["mpc_updates"] == 55  # 10 Hz over the 4.5 s and the 1 s settle time
    assert 0.0 < s["com_tracking_rmse_m"] < 0.05
    for key in ("peak_torque_ratio", "peak_velocity_ratio", "max_angular_momentum_rate"):
        assert np.isfinite(s[key]) and s[key] > 0.0
    assert s["longest_flight_s"] == 0.0  # a walk always has a sole on the ground


def test_jump_aqp_flies() -> None:
    # Issue 5: both feet without contact (MuJoCo contacts) for at least 0.3 s, the jump
    # variant of the legs. Measured: 0.324 s, from 1.94 s to 2.264 s.
    s = _run("jump", "aqp")
    assert s["robot_variant"] == "jump"
    assert s["longest_flight_s"] >= 0.3
    start, end = max(s["flights_s"], key=lambda f: f[1] - f[0])
    assert 1.8 < start < 2.1 and end - start == s["longest_flight_s"]


def test_walk_fpp_sca_does_not_fall() -> None:
    s = _run("walk", "fpp-sca")
    assert not s["fell"], s["fall_reason"]
    assert s["mpc_updates"] == 55


@pytest.mark.parametrize("planner", ["aqp", "fpp-sca"])
def test_the_solvers_time_is_a_part_of_the_mpcs(planner: str) -> None:
    # OSQP's or Clarabel's time, counted around their calls only, is inside the MPC's
    # time (measured around whole updates) and is not all of it: the planners' own
    # work (facets, restrictions, the oracle, the alpha-steps) takes the rest.
    s = _run("walk", planner)
    mpc = s["wall_split_s"]["mpc"]
    assert 0.0 < s["mpc_solver_s"] < mpc


def test_settle_offset_follows_the_gap_between_ik_and_measured_com_within_its_bound() -> None:
    from types import SimpleNamespace

    from mcwalk.sim.loop_options import LoopOptions

    subtree = np.zeros((2, 3))  # body 1: the free joint's
    loop = SimpleNamespace(
        options=LoopOptions(ik_period=0.004, settle_com_offset_tau=0.2,
                            settle_com_offset_max=0.05),
        ik=SimpleNamespace(configuration=SimpleNamespace(data=SimpleNamespace(
            subtree_com=subtree))),
        com=np.array([0.30, 0.0, 0.66]), _com_offset=np.zeros(2),
        model=SimpleNamespace(jnt_bodyid=np.array([1])))
    subtree[1] = [0.32, -0.10, 0.66]  # the IK's CoM 2 cm ahead, 10 cm to the right
    w = 0.004 / 0.204
    first = ClosedLoop._settle_offset(loop)  # type: ignore[arg-type]
    np.testing.assert_allclose(first, [0.02 * w, -0.10 * w])
    for _ in range(2000):  # 8 s, 40 time constants
        offset = ClosedLoop._settle_offset(loop)  # type: ignore[arg-type]
    np.testing.assert_allclose(offset, [0.02, -0.05])  # the y gap clipped at its bound


def test_hold_planner_options_must_be_a_table() -> None:
    from mcwalk.errors import InputError
    from mcwalk.sim.loop_options import LoopOptions

    with pytest.raises(InputError, match="hold_planner_options"):
        LoopOptions(hold_planner_options=1000.0)  # type: ignore[arg-type]
    options = loop_options_for(load_run_scenario("walk"), "fpp-sca")
    assert options.hold_planner_options == {"q_tracking": 1000.0}
    assert loop_options_for(load_run_scenario("walk"), "aqp").hold_planner_options is None


def test_three_consecutive_failed_updates_do_not_make_walk_fall() -> None:
    s = _run("walk", "aqp", frozenset({12, 13, 14}))
    assert s["mpc_failures"] >= 3
    assert not s["fell"], s["fall_reason"]


def test_walk_hand_hand_bears_load() -> None:
    s = _run("walk-hand", "aqp")
    assert not s["fell"], s["fall_reason"]
    hand = s["hand_force"]["right_hand"]
    # Measured: 45 N on average (planned: 65 N), in contact throughout its interval.
    assert hand["fraction_in_contact"] >= 0.75
    assert hand["measured_mean_n"] > 10.0
    assert 0.0 < hand["measured_over_planned"] < 1.0
    # The least force the planned CoM needs from the hand (51 N) is at most the plan's
    # multiplier's (65 N), and more than nothing: the hand bears part of the weight.
    assert 10.0 < hand["needed_mean_n"] <= hand["planned_mean_n"] + 1.0


@pytest.mark.parametrize("name,planner", [("walk-hand", "aqp"), ("walk-hand", "fpp-sca"),
                                          ("stairs-hand", "aqp")])
def test_hand_force_positive_throughout(name: str, planner: str) -> None:
    # The hand's target of issue 5: a positive measured normal force at every sample of
    # its planned interval. Measured (the hand's 3 cm pad, its force regulated): at least
    # 6.7 N (walk-hand, aqp), 20.8 N (walk-hand, fpp-sca) and 13.0 N (stairs-hand, aqp).
    s = _run(name, planner)
    assert not s["fell"], s["fall_reason"]
    hand = s["hand_force"]["right_hand"]
    assert hand["fraction_in_contact"] == 1.0
    assert hand["measured_min_n"] > 0.0


def test_planner_sub_table_of_closed_loop_applies_to_its_planner_only() -> None:
    scenario = load_run_scenario("walk")
    assert loop_options_for(scenario, "fpp-sca").near_steps == 2
    assert loop_options_for(scenario, "fpp-sca").near_sole_size == (0.22, 0.08)
    assert loop_options_for(scenario, "aqp").near_steps == 0
    assert loop_options_for(scenario, "fpp-sca", near_steps=0).near_steps == 0


@pytest.mark.parametrize("latch", [50.0, None])
def test_a_landed_foot_keeps_the_yaw_it_landed_with(latch: float | None) -> None:
    import mujoco

    scenario = load_run_scenario("walk")
    loop = ClosedLoop(scenario, "aqp", loop_options_for(scenario, "aqp",
                                                        foot_yaw_latch_force=latch))
    yaw = np.radians(5.0)  # the whole robot turned by 5 deg, standing on both feet
    loop.data.qpos[3:7] = [np.cos(yaw / 2), 0.0, 0.0, np.sin(yaw / 2)]
    for _ in range(50):
        mujoco.mj_step(loop.model, loop.data)
    loop.measure()
    loop.mpc_tick()
    targets = loop.ik_targets(0.1)
    for site in ("left_sole", "right_sole"):
        r = targets.limbs[site].rotation
        got = np.degrees(np.arctan2(r[1, 0], r[0, 0]))
        assert got == pytest.approx(5.0 if latch is not None else 0.0, abs=0.5)
        np.testing.assert_allclose(r[:, 2], [0.0, 0.0, 1.0], atol=1e-9)


def test_a_planner_ik_table_overrides_the_common_one_field_by_field() -> None:
    from dataclasses import replace

    scenario = replace(load_run_scenario("walk"), closed_loop={
        "ik": {"com_cost": 30.0, "foot_position_cost": 300.0},
        "aqp": {"ik": {"com_cost": 5.0}, "limbs": {"lift_height": 0.08}}})
    aqp, fpp = loop_options_for(scenario, "aqp"), loop_options_for(scenario, "fpp-sca")
    assert (aqp.ik.com_cost, aqp.ik.foot_position_cost) == (5.0, 300.0)
    assert (fpp.ik.com_cost, fpp.ik.foot_position_cost) == (30.0, 300.0)
    assert aqp.limbs.lift_height == 0.08 and fpp.limbs.lift_height == 0.05


def test_closed_loop_table_sets_ik_options_and_rejects_unknown_keys() -> None:
    from dataclasses import replace

    from mcwalk.errors import ScenarioError

    scenario = load_run_scenario("jump")
    options = loop_options_for(scenario)
    assert options.ik.velocity_limit_scale == 10.0 and options.ik.com_cost == 10.0
    assert options.landing_deceleration == 15.0
    with pytest.raises(ScenarioError, match="closed_loop.ik.no_such_weight"):
        loop_options_for(replace(scenario, closed_loop={"ik": {"no_such_weight": 1.0}}))
    with pytest.raises(ScenarioError, match="closed_loop.no_such_setting"):
        loop_options_for(replace(scenario, closed_loop={"no_such_setting": 1.0}))


def test_one_geoms_contact_force_is_the_sum_over_all_contacts() -> None:
    import mujoco

    loop = ClosedLoop(load_run_scenario("walk"), "aqp")
    for _ in range(100):  # 0.2 s: the feet settle on the floor
        mujoco.mj_step(loop.model, loop.data)
    every = loop.forces.compute_all()
    for geom in ("left_foot", "right_foot", "right_hand"):
        np.testing.assert_array_equal(loop.forces.on(geom), every[geom])
    assert every["left_foot"][2] > 100.0 and not every["right_hand"].any()


def test_the_loop_hands_hold_lead_to_its_mpc() -> None:
    scenario = load_run_scenario("walk-hand")
    loop = ClosedLoop(scenario, "fpp-sca", loop_options_for(scenario, "fpp-sca"))
    assert loop.mpc.options.hold_lead == 0.7
    assert loop.mpc.options.hold_sole_size == pytest.approx((0.283, 0.1045))
