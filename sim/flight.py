"""Planned flights (no foot active in the contact plan) and the references around them.

Pure functions of the contact plan and of an MPC plan, used by
:class:`mcwalk.sim.loop.ClosedLoop` for the jump: where the flights are, the CoM
reference taken from the plan's ballistic arc (``LoopOptions.ballistic_reference``) and
the landing's height profile after a measured touchdown
(``LoopOptions.landing_deceleration``).
"""

from __future__ import annotations

import math

import numpy as np

from mcwalk.controller.contact_plan import ContactPlan, FloatArray
from mcwalk.controller.plan import Plan
from mcwalk.controller.trajectory import ComSample


def plan_in_flight(contact_plan: ContactPlan, duration: float, t: float) -> bool:
    """Whether the contact plan has no foot (rectangle contact) active at ``t``."""
    feet = [c for c in contact_plan.contacts if c.kind == "rectangle"]
    return bool(feet) and all(c.active_phase(min(t, duration), duration) is None
                              for c in feet)


def flight_intervals(contact_plan: ContactPlan, duration: float,
                     step: float) -> list[tuple[float, float]]:
    """The planned flights ``[start, end)``, in [s], sampled every ``step`` [s].

    ``end`` is the first sample with a foot active again (``inf`` for a plan that ends in
    the air: past its end a plan keeps its last state).
    """
    intervals: list[tuple[float, float]] = []
    start: float | None = None
    for k in range(int(round(duration / step)) + 1):
        free = plan_in_flight(contact_plan, duration, k * step)
        if free and start is None:
            start = k * step
        elif not free and start is not None:
            intervals.append((start, k * step))
            start = None
    if start is not None:
        intervals.append((start, math.inf))
    return intervals


def ballistic_reference(plan: Plan, t: float, intervals: list[tuple[float, float]],
                        gravity: FloatArray) -> ComSample | None:
    """The CoM reference at ``t`` from the plan's ballistic arc around a flight.

    The arc is the parabola with the acceleration ``g`` through the plan's contact-free
    instants, from the last stance instant to the end of the flight; before it, from the
    stance instant before, a cubic (Hermite) segment reaches the arc's take-off state.
    ``None`` away from every flight (the plan's own reference applies).
    """
    if plan.num_steps < 2:
        return None
    times = plan.times
    dt = float(times[1] - times[0])
    g = np.asarray(gravity, dtype=float)
    for start, end in intervals:
        if not start - 2.0 * dt - 1e-9 <= t <= end + 1e-9:
            continue
        nodes = [i for i, ti in enumerate(times) if start - 1e-9 <= ti < end]
        if len(nodes) < 2:
            return None
        i0 = nodes[0]
        v0 = (plan.com[i0 + 1] - plan.com[i0]) / dt - g * dt / 2.0

        def arc(tt: float, i0: int = i0, v0: np.ndarray = v0) -> tuple[np.ndarray,
                                                                         np.ndarray]:
            tau = tt - float(times[i0])
            return plan.com[i0] + v0 * tau + g * tau * tau / 2.0, v0 + g * tau

        t_off, t_on = float(times[i0]) - dt, float(times[nodes[-1]]) + dt
        if t_off - 1e-9 <= t <= t_on + 1e-9:
            p, v = arc(t)
            return ComSample(p, v, g.copy())
        if t < t_off and i0 >= 2:  # the push: from the instant before to the arc
            j = i0 - 2
            p0 = plan.com[j]
            m0 = plan.com_vel[0] if j == 0 else (plan.com[j + 1] - plan.com[j - 1]) / (
                2.0 * dt)
            p1, m1 = arc(t_off)
            s = float(np.clip((t - float(times[j])) / dt, 0.0, 1.0))
            h = (2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2,
                 s**3 - s**2)
            d = (6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s,
                 3 * s**2 - 2 * s)
            e = (12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2)
            pos = h[0] * p0 + h[1] * dt * m0 + h[2] * p1 + h[3] * dt * m1
            vel = (d[0] * p0 + d[1] * dt * m0 + d[2] * p1 + d[3] * dt * m1) / dt
            acc = (e[0] * p0 + e[1] * dt * m0 + e[2] * p1 + e[3] * dt * m1) / dt**2
            return ComSample(pos, vel, acc)
        return None
    return None


def landing_height(touchdown: tuple[float, float, float], deceleration: float,
                   t: float) -> tuple[float, float]:
    """The landing's CoM height target and vertical velocity at ``t``.

    Args:
        touchdown: Time [s], CoM height [m] and vertical velocity [m/s] at touchdown.
        deceleration: Constant deceleration to rest, in [m/s^2] (> 0).
        t: Time, in [s].
    """
    t0, z0, v0 = touchdown
    if v0 >= 0.0:
        return z0, 0.0
    tau = min(t - t0, -v0 / deceleration)
    return z0 + v0 * tau + deceleration * tau * tau / 2.0, v0 + deceleration * tau
