"""The closed loop's flight logic: planned flights, the measured take-off and touchdown.

The pure functions of :mod:`mcwalk.sim.flight` say where the planned flights are; this
class keeps what the loop measured around each one (airborne since when, the touchdown)
and decides, at each IK tick, whether the IK runs in flight mode, in a landing or as
usual (``LoopOptions.landing_deceleration``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from mcwalk.sim.flight import landing_height
from mcwalk.sim.loop_options import LoopOptions

#: The shortest loss of all foot contacts taken as a flight by the landing logic, in [s].
MIN_FLIGHT_S = 0.05


class FlightPhases:
    """The planned flights of a run and the measured take-offs and touchdowns.

    Args:
        intervals: The planned flights, ``(start, end)`` in [s]
            (:func:`~mcwalk.sim.flight.flight_intervals`).
        dt: The MPC's period, in [s]: a landing ends on an MPC tick.
        options: Loop settings (``landing_deceleration``, ``flight_leg_posture_cost``,
            ``flight_leg_posture_time``).
    """

    def __init__(self, intervals: list[tuple[float, float]], dt: float,
                 options: LoopOptions) -> None:
        self.intervals = intervals
        self.dt = dt
        self.options = options
        #: The measured touchdown: time [s], CoM height [m], vertical velocity [m/s].
        self.touchdown: tuple[float, float, float] | None = None
        self._state: dict[int, dict[str, Any]] = {}

    def planned(self, t: float) -> bool:
        """Whether the contact plan has no foot active at ``t`` (a jump's flight).

        Sampled on the physics steps where the loop runs.
        """
        return any(start <= t < end for start, end in self.intervals)

    def ahead(self, t: float, window: float) -> bool:
        """Whether a planned flight is under way at ``t`` or starts within ``window``."""
        return any(start - window <= t < end for start, end in self.intervals)

    def landed(self, t: float) -> bool:
        """Whether ``t`` is after the end of the last planned flight (False without one)."""
        return bool(self.intervals) and t >= self.intervals[-1][1]

    def mode(self, t: float, touching: Callable[[], bool], com: np.ndarray,
             com_vel: np.ndarray) -> str | None:
        """``"flight"``, ``"landing"`` or ``None`` (see ``landing_deceleration``).

        Args:
            t: Time, in [s].
            touching: Whether a sole or a hand touches anything now (asked only around a
                planned flight).
            com: The measured CoM, in [m] (its height is kept at the touchdown).
            com_vel: The measured CoM velocity, in [m/s].
        """
        if self.options.landing_deceleration <= 0.0:
            return "flight" if self.planned(t) else None
        dt = self.dt
        for k, (start, end) in enumerate(self.intervals):
            if t < start - dt:
                return None
            state = self._state.setdefault(k, {"airborne": False, "until": -1.0})
            if "touchdown" in state:
                if t < state["until"]:
                    return "landing"
                continue  # landed: this flight is over
            if not touching():
                state.setdefault("left", t)
                # A contact lost for a few ticks during the push-off is not a take-off.
                state["airborne"] = t - state["left"] >= MIN_FLIGHT_S
            elif not state["airborne"]:
                state.pop("left", None)
            else:
                self.touchdown = (t, float(com[2]), float(com_vel[2]))
                state["touchdown"] = True
                # The MPC tick's time as the loop computes it (a multiple of dt, rounded:
                # ceil(23.6) * 0.1 is 2.4000000000000004, past the tick at 2.4 s).
                state["until"] = round(float(np.ceil((max(t, end) - 1e-9) / dt) * dt), 9)
                return "landing"
            if start <= t < end or (t >= end and state["airborne"]):
                return "flight"
            if t < end:
                return None  # before the take-off
        return None

    def landing_height(self, t: float) -> tuple[float, float]:
        """The landing's CoM height target [m] and vertical velocity [m/s] at ``t``.

        Raises:
            RuntimeError: No touchdown was measured yet.
        """
        if self.touchdown is None:
            raise RuntimeError("no touchdown measured: not in a landing")
        return landing_height(self.touchdown, self.options.landing_deceleration, t)

    def leg_posture(self, t: float, mode: str | None) -> float | None:
        """The IK's leg posture cost now (``flight_leg_posture_cost``), or ``None``."""
        o = self.options
        if o.flight_leg_posture_cost is None:
            return None
        if mode == "flight" or (self.touchdown is not None
                                and t - self.touchdown[0] < o.flight_leg_posture_time):
            return o.flight_leg_posture_cost
        return None
