"""Scenario files: the built-ins load, and malformed input names the offending field."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mcwalk.controller.scenario import builtin_scenarios, load_scenario, parse_scenario
from mcwalk.errors import ScenarioError, UnknownNameError


def _walk() -> dict[str, Any]:
    return tomllib.loads(builtin_scenarios()["walk"].read_text())


def test_builtins_exist_and_load() -> None:
    names = set(builtin_scenarios())
    assert {"walk", "walk-hand", "jump", "stairs-hand"} <= names
    for name in names:
        s = load_scenario(name)
        assert s.num_steps * s.dt == pytest.approx(s.duration)


def test_walk_timing_is_the_papers() -> None:
    s = load_scenario("walk")
    smp = s.contact_plan.sample(s.times())
    left = smp.active[:, smp.contact_of_point == 0].all(axis=1)
    right = smp.active[:, smp.contact_of_point == 1].all(axis=1)
    t = s.times()
    off_left = t[~left]
    off_right = t[~right]
    # Step 1: 0.6 <= t <= 1.2, step 3: 3.2 <= t <= 3.8 (left); step 2: 1.9 <= t <= 2.5.
    np.testing.assert_allclose(off_left, np.r_[np.arange(6, 13), np.arange(32, 39)] / 10)
    np.testing.assert_allclose(off_right, np.arange(19, 26) / 10)
    assert s.num_steps == 45
    np.testing.assert_allclose(s.com_initial_position, [0.14, 0, 0.6])
    np.testing.assert_allclose(s.com_final_position, [0.85, 0, 0.6])


def test_walk_hand_hand_active_during_step_two_only() -> None:
    s = load_scenario("walk-hand")
    smp = s.contact_plan.sample(s.times())
    hand = smp.contact_of_point == smp.names.index("right_hand")
    on = s.times()[smp.active[:, hand][:, 0]]
    np.testing.assert_allclose(on, np.arange(19, 26) / 10)


def test_a_copied_file_loads_by_path(tmp_path: Path) -> None:
    path = tmp_path / "mine.toml"
    path.write_text(builtin_scenarios()["walk"].read_text())
    assert load_scenario(str(path)).name == "walk"


def _expect(data: dict[str, Any], field: str) -> None:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, "test")
    assert info.value.field == field, str(info.value)
    assert field in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_field() -> None:
    d = _walk()
    del d["com"]["final_position"]
    _expect(d, "com.final_position")


def test_unknown_contact_kind() -> None:
    d = _walk()
    d["contacts"][0]["kind"] = "triangle"
    _expect(d, "contacts[0].kind")


def test_overlapping_or_unordered_intervals() -> None:
    d = _walk()
    d["contacts"][0]["phases"][1]["start"] = 0.5  # before the first phase ends (0.6)
    _expect(d, "contacts[0].phases[1].start")
    d = _walk()
    d["contacts"][1]["phases"][0]["end"] = 0.0  # end before start
    _expect(d, "contacts[1].phases[0].end")


def test_negative_duration() -> None:
    d = _walk()
    d["timing"]["duration"] = -4.5
    _expect(d, "timing.duration")


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_nan_or_inf(bad: float) -> None:
    d = _walk()
    d["com"]["initial_position"][2] = bad
    _expect(d, "com.initial_position")
    d = _walk()
    d["timing"]["dt"] = bad
    _expect(d, "timing.dt")


@pytest.mark.parametrize("mu", [0.0, -0.3])
def test_mu_must_be_positive(mu: float) -> None:
    d = _walk()
    d["contacts"][1]["mu"] = mu
    _expect(d, "contacts[1].mu")


def test_final_time_not_a_multiple_of_dt() -> None:
    d = _walk()
    d["timing"]["duration"] = 4.55
    _expect(d, "timing.duration")


def test_unknown_scenario_lists_builtins() -> None:
    with pytest.raises(UnknownNameError, match="walk-hand"):
        load_scenario("no-such-scenario")


def test_invalid_toml(tmp_path: Path) -> None:
    path = tmp_path / "bad.toml"
    path.write_text("name = \n")
    with pytest.raises(ScenarioError, match="TOML"):
        load_scenario(str(path))


def test_the_stairs_ramp_diagnostics_keep_stairs_hands_contact_sequence() -> None:
    from mcwalk.controller.scenario import load_run_scenario

    ramp = Path(__file__).resolve().parents[1] / "docs" / "stairs-ramp"
    stairs = load_run_scenario("stairs-hand")
    timing = [(c.name, [(p.start, p.end) for p in c.phases])
              for c in stairs.contact_plan.contacts]
    for name, height in (("aqp_5cm.toml", 0.05), ("aqp_7.5cm.toml", 0.075),
                         ("fpp-sca_2.5cm.toml", 0.025), ("fpp-sca_5cm.toml", 0.05),
                         ("fpp-sca_7.5cm.toml", 0.075), ("aqp_10cm.toml", 0.10),
                         ("fpp-sca_10cm.toml", 0.10), ("aqp_12.5cm_miss-hand.toml", 0.125),
                         ("aqp_12.5cm_miss-foot.toml", 0.125), ("aqp_12.5cm.toml", 0.125),
                         ("fpp-sca_12.5cm.toml", 0.125), ("aqp_15cm.toml", 0.15),
                         ("fpp-sca_15cm_miss-hand.toml", 0.15),
                         ("fpp-sca_15cm_miss-foot.toml", 0.15),
                         ("aqp_15cm_strong_miss-yaw.toml", 0.15),
                         ("fpp-sca_15cm_miss-yaw.toml", 0.15)):
        scenario = load_run_scenario(str(ramp / name))
        assert [(c.name, [(p.start, p.end) for p in c.phases])
                for c in scenario.contact_plan.contacts] == timing
        left = scenario.contact_plan.contacts[0]
        assert [p.position[2] for p in left.phases] == pytest.approx([0.0, height, 2 * height])
