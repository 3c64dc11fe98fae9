"""Continuous-time CoM references from a discrete plan, consistent with its discretization.

FPP-SCA's plan is a triple integrator with piecewise-constant jerk, so it is integrated
exactly between instants. AQP's plan is a sequence of positions linked by the finite
differences (6)-(7); it is interpolated by a cubic Hermite spline through the positions
with central-difference velocities (the given initial velocity at ``t_0``), which passes
through every planned position and whose second differences match (7) to second order.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mcwalk.controller.contact_plan import FloatArray
from mcwalk.controller.plan import Plan


@dataclass(frozen=True)
class ComSample:
    """A CoM reference at one instant (world frame).

    Attributes:
        position: In [m].
        velocity: In [m/s].
        acceleration: In [m/s^2].
    """

    position: FloatArray
    velocity: FloatArray
    acceleration: FloatArray


def sample_plan(plan: Plan, t: float) -> ComSample:
    """The plan's CoM at time ``t`` (held at its last state past its end)."""
    times = plan.times
    dt = float(times[1] - times[0])
    if t >= times[-1]:
        return ComSample(plan.com[-1].copy(), np.zeros(3) if plan.jerk is None
                         else plan.com_vel[-1].copy(), np.zeros(3))
    tau_all = max(t - float(times[0]), 0.0)
    i = min(int(tau_all // dt), plan.num_steps - 1)
    tau = tau_all - i * dt
    if plan.jerk is not None:
        x, v, a, j = plan.com[i], plan.com_vel[i], plan.com_acc[i], plan.jerk[i]
        return ComSample(x + v * tau + a * tau**2 / 2 + j * tau**3 / 6,
                         v + a * tau + j * tau**2 / 2, a + j * tau)
    x0, x1 = plan.com[i], plan.com[i + 1]
    m0 = _node_velocity(plan, i, dt)
    m1 = _node_velocity(plan, i + 1, dt)
    s = tau / dt
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, \
        s**3 - s**2
    d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
    e00, e10, e01, e11 = 12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2
    pos = h00 * x0 + h10 * dt * m0 + h01 * x1 + h11 * dt * m1
    vel = (d00 * x0 + d10 * dt * m0 + d01 * x1 + d11 * dt * m1) / dt
    acc = (e00 * x0 + e10 * dt * m0 + e01 * x1 + e11 * dt * m1) / dt**2
    return ComSample(pos, vel, acc)


def _node_velocity(plan: Plan, i: int, dt: float) -> FloatArray:
    if i == 0:
        return plan.com_vel[0]
    if i >= plan.num_steps:
        return (plan.com[-1] - plan.com[-2]) / dt
    return (plan.com[i + 1] - plan.com[i - 1]) / (2.0 * dt)
