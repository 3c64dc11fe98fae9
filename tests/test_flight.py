"""The planned-flight helpers of the closed loop (sim/flight.py), without simulation."""

from __future__ import annotations

import numpy as np
import pytest

from mcwalk.controller.horizon import full_horizon
from mcwalk.controller.planner import make_planner
from mcwalk.controller.scenario import load_run_scenario
from mcwalk.sim.flight import ballistic_reference, flight_intervals, landing_height

G = np.array([0.0, 0.0, -9.81])


def test_the_closed_loop_jump_has_one_planned_flight() -> None:
    sc = load_run_scenario("jump")
    (start, end), = flight_intervals(sc.contact_plan, sc.duration, 0.002)
    # Phases are open intervals: the feet are free at 2.0 s and 2.2 s, active again at the
    # first sample after 2.2 s.
    assert start == pytest.approx(2.0, abs=1e-9)
    assert end == pytest.approx(2.202, abs=1e-9)
    walk = load_run_scenario("walk")
    assert flight_intervals(walk.contact_plan, walk.duration, 0.002) == []


def test_ballistic_reference_falls_with_g_over_the_flight() -> None:
    sc = load_run_scenario("jump")
    plan = make_planner("aqp", sc.planner_options["aqp"]).solve(full_horizon(sc, mass=40.53))
    intervals = flight_intervals(sc.contact_plan, sc.duration, 0.002)
    inside = ballistic_reference(plan, 2.1, intervals, G)
    assert inside is not None
    np.testing.assert_allclose(inside.acceleration, G)
    a = ballistic_reference(plan, 2.05, intervals, G)
    b = ballistic_reference(plan, 2.15, intervals, G)
    assert a is not None and b is not None
    np.testing.assert_allclose(b.velocity - a.velocity, G * 0.1, atol=1e-12)
    assert ballistic_reference(plan, 1.0, intervals, G) is None  # away from the flight


def test_landing_decelerates_to_rest_and_stays() -> None:
    touchdown = (2.0, 0.6, -1.5)
    z, v = landing_height(touchdown, 15.0, 2.05)
    assert v == pytest.approx(-1.5 + 15.0 * 0.05) and z < 0.6
    z_stop, v_stop = landing_height(touchdown, 15.0, 2.1)  # at rest after 0.1 s
    assert v_stop == pytest.approx(0.0, abs=1e-12)
    assert landing_height(touchdown, 15.0, 3.0) == pytest.approx((z_stop, 0.0))
    assert landing_height((2.0, 0.6, 0.2), 15.0, 2.5) == (0.6, 0.0)  # not falling: hold


def test_a_plan_that_ends_in_the_air_has_an_open_flight() -> None:
    from dataclasses import replace

    sc = load_run_scenario("jump")
    plan = sc.contact_plan
    cut = replace(plan, contacts=tuple(replace(c, phases=c.phases[:1]) for c in plan.contacts))
    (start, end), = flight_intervals(cut, sc.duration, 0.002)
    assert start == pytest.approx(2.0, abs=1e-9) and end == np.inf
