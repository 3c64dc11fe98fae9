"""What the closed loop accumulates over a run for its summary."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class RunMetrics:
    """What the loop accumulates for the summary (all SI units)."""

    com_errors: list[float] = field(default_factory=list)
    mpc_ms: list[float] = field(default_factory=list)
    ik_ms: list[float] = field(default_factory=list)
    physics_s: float = 0.0
    ik_s: float = 0.0
    mpc_s: float = 0.0
    #: The part of ``mpc_s`` spent inside the planners' solvers (OSQP, Clarabel).
    mpc_solver_s: float = 0.0
    max_dldt: float = 0.0
    peak_torque_ratio: float = 0.0
    peak_velocity_ratio: float = 0.0
    max_torso_yaw_deg: float = 0.0
    flight_start: float | None = None
    #: The last sample without contact, in [s].
    last_free: float = 0.0
    flights: list[tuple[float, float]] = field(default_factory=list)
    hand_force: dict[str, list[tuple[float, float, float, float]]] = field(
        default_factory=dict)

    def track_flight(self, t: float, touching: bool) -> None:
        """Intervals with no sole or hand in contact, from a sample at ``t`` [s].

        An interval runs from the first contact-free sample to the last one (a lower bound
        of the true flight, to within one sampling period); it is closed by the next
        sample in contact, or by :meth:`close_flight` at the end of the run.
        """
        if touching:
            self.close_flight()
            return
        if self.flight_start is None:
            self.flight_start = t
        self.last_free = t

    def close_flight(self) -> None:
        """Close the flight under way, if any (at a contact, or at the end of the run)."""
        if self.flight_start is not None:
            self.flights.append((self.flight_start, self.last_free))
            self.flight_start = None


def percentiles(values: list[float]) -> dict[str, float]:
    """``p50``, ``p99`` and ``max`` of ``values`` (all 0 when there are none)."""
    if not values:
        return {"p50": 0.0, "p99": 0.0, "max": 0.0}
    v = np.asarray(values)
    return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)),
            "max": float(v.max())}


def hand_force_summary(rows: list[tuple[float, float, float, float]]) -> dict[str, float]:
    """A hand's ``hand_force`` summary from its ``(t, planned, measured, needed)`` samples.

    ``planned`` is the plan's multiplier's normal force (AQP's alpha-step, FPP-SCA's oracle
    NNLS), ``needed`` the least normal force with which the plan's instant is balanced
    (:func:`~mcwalk.controller.balance.least_contact_force`; NaN where none is), in [N].
    """
    planned = float(np.mean([r[1] for r in rows]))
    measured = [r[2] for r in rows]
    needed_samples = [r[3] for r in rows if np.isfinite(r[3])]
    needed = float(np.mean(needed_samples)) if needed_samples else float("nan")
    mean = float(np.mean(measured))
    return {"planned_mean_n": planned, "measured_mean_n": mean,
            "measured_over_planned": mean / max(planned, 1e-9),
            "needed_mean_n": needed,
            "measured_over_needed": mean / max(needed, 1e-9) if needed_samples
            else float("nan"),
            "measured_min_n": float(min(measured)),
            "fraction_in_contact": float(np.mean([f > 0.0 for f in measured]))}
