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
from mcwalk.sim.loop import ClosedLoop, loop_options_for


@cache
def _run(name: str, planner: str, failures: frozenset[int] = frozenset()) -> dict[str, Any]:
    scenario = load_run_scenario(name)
    loop = ClosedLoop(scenario, planner,
                      loop_options_for(scenario, forced_mpc_failures=failures))
    return loop.run()


def _check(summary: dict[str, Any]) -> None:
    assert not summary["fell"], summary["fall_reason"]
    assert summary["max_torso_yaw_deg"] <= 10.0
    assert summary["final_com_error_m"] <= 0.05
    assert summary["final_foot_error_m"] <= 0.02


NOT_YET = {
    ("walk", "fpp-sca"): "fragile: over 6 settings of the DCM gain and velocity filter 2 "
                         "runs fell and the best ended 5.5 cm from the final CoM; at the "
                         "defaults the CoM ends 10 cm off with 31 deg of torso yaw",
    ("walk-hand", "aqp"): "stands, the hand bears 20-40 N on the wall, but the CoM and a "
                          "foot end 10 cm off their targets, torso yaw 13 deg",
    ("walk-hand", "fpp-sca"): "stands, but a foot ends 20 cm off and the torso yaws 21 deg",
    ("stairs-hand", "aqp"): "climbs step 1 (left foot within 2 cm), then tips backwards "
                            "once the rear foot leaves: torso tilt 45.5 deg at 2.44 s, "
                            "hand 0.5 N (the CoM stops 7-10 cm behind the raised foot "
                            "in the double support; see closed_loop/stairs-hand.toml)",
    ("stairs-hand", "fpp-sca"): "as with aqp: the head touches the ground at 2.64 s, the "
                                "hand bears 6.7 N over 8 % of its interval",
    ("jump", "aqp"): "no closed-loop jump variant yet",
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


def test_walk_fpp_sca_does_not_fall() -> None:
    s = _run("walk", "fpp-sca")
    assert not s["fell"], s["fall_reason"]
    assert s["mpc_updates"] == 55


def test_three_consecutive_failed_updates_do_not_make_walk_fall() -> None:
    s = _run("walk", "aqp", frozenset({12, 13, 14}))
    assert s["mpc_failures"] >= 3
    assert not s["fell"], s["fall_reason"]


def test_walk_hand_hand_bears_load() -> None:
    s = _run("walk-hand", "aqp")
    assert not s["fell"], s["fall_reason"]
    hand = s["hand_force"]["right_hand"]
    # Measured: in contact 94 % of the planned interval, 34 N on average (planned: 105 N).
    assert hand["fraction_in_contact"] >= 0.9
    assert hand["measured_mean_n"] > 10.0
    assert 0.0 < hand["measured_over_planned"] < 1.0
