"""The loop's flight logic (:class:`FlightPhases`) and its flight record (:class:`RunMetrics`)."""

from __future__ import annotations

import numpy as np
import pytest

from mcwalk.sim.flight_phases import MIN_FLIGHT_S, FlightPhases
from mcwalk.sim.loop_options import LoopOptions
from mcwalk.sim.run_metrics import RunMetrics

COM, COM_VEL = np.array([0.0, 0.0, 0.7]), np.array([0.0, 0.0, -1.2])


def _modes(flights: FlightPhases, samples: list[tuple[float, bool]]) -> list[str | None]:
    return [flights.mode(t, lambda touching=touching: touching, COM, COM_VEL)
            for t, touching in samples]


def test_without_landing_deceleration_the_mode_is_the_planned_flight() -> None:
    flights = FlightPhases([(2.0, 2.3)], 0.1, LoopOptions(landing_deceleration=0.0))
    assert _modes(flights, [(1.99, False), (2.0, True), (2.29, True), (2.3, False)]) == [
        None, "flight", "flight", None]
    assert flights.touchdown is None


def test_a_landing_starts_at_the_measured_touchdown_and_ends_on_an_mpc_tick() -> None:
    flights = FlightPhases([(2.0, 2.3)], 0.1, LoopOptions(landing_deceleration=15.0))
    samples = [(1.8, True),    # before the take-off's window
               (1.95, False),  # contact lost before the plan's flight: not yet airborne
               (2.0, False),   # the planned flight
               (2.35, False),  # still in the air after its planned end: flight
               (2.36, True),   # touchdown
               (2.39, True),   # landing until the next MPC tick
               (2.4, True)]    # the tick (ceil(23.6) * 0.1 is 2.4000000000000004)
    assert _modes(flights, samples) == [None, None, "flight", "flight", "landing",
                                        "landing", None]
    assert flights.touchdown == (2.36, pytest.approx(0.7), pytest.approx(-1.2))
    z, vz = flights.landing_height(2.36)
    assert (z, vz) == (pytest.approx(0.7), pytest.approx(-1.2))


def test_a_contact_lost_shorter_than_min_flight_is_no_take_off() -> None:
    flights = FlightPhases([(2.0, 2.3)], 0.1, LoopOptions(landing_deceleration=15.0))
    short = 0.5 * MIN_FLIGHT_S
    modes = _modes(flights, [(1.92, False), (1.92 + short, True), (1.95, True)])
    assert modes == [None, None, None] and flights.touchdown is None
    with pytest.raises(RuntimeError, match="no touchdown"):
        flights.landing_height(2.0)


def test_flights_ahead_and_landed() -> None:
    flights = FlightPhases([(2.0, 2.3)], 0.1, LoopOptions())
    assert flights.ahead(1.85, 0.2) and not flights.ahead(1.75, 0.2)
    assert not flights.landed(2.29) and flights.landed(2.3)
    assert not FlightPhases([], 0.1, LoopOptions()).landed(10.0)


def test_the_flight_record_spans_the_contact_free_samples() -> None:
    metrics = RunMetrics()
    for t, touching in [(0.0, True), (0.1, False), (0.2, False), (0.3, True), (0.4, False)]:
        metrics.track_flight(t, touching)
    assert metrics.flights == [(0.1, 0.2)]
    metrics.close_flight()  # in the air at the end of the run
    assert metrics.flights == [(0.1, 0.2), (0.4, 0.4)]
    metrics.close_flight()
    assert len(metrics.flights) == 2
