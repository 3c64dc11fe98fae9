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
    """The plan's CoM at time ``t`` (held at its last state past its end).

    The arithmetic runs on Python floats, component by component, in the order of the
    vector statement it replaces (the same IEEE operations, hence the same digits): at the
    IK's rate, NumPy's per-call overhead on 3-vectors was most of its cost.
    """
    times = plan.times
    dt = float(times[1] - times[0])
    if t >= times[-1]:
        return ComSample(plan.com[-1].copy(), np.zeros(3) if plan.jerk is None
                         else plan.com_vel[-1].copy(), np.zeros(3))
    tau_all = max(t - float(times[0]), 0.0)
    i = min(int(tau_all // dt), plan.num_steps - 1)
    tau = tau_all - i * dt
    if plan.jerk is not None:
        x, v, a, j = (plan.com[i].tolist(), plan.com_vel[i].tolist(),
                      plan.com_acc[i].tolist(), plan.jerk[i].tolist())
        t2, t3 = tau**2, tau**3
        return ComSample(
            np.array([x[c] + v[c] * tau + a[c] * t2 / 2 + j[c] * t3 / 6 for c in range(3)]),
            np.array([v[c] + a[c] * tau + j[c] * t2 / 2 for c in range(3)]),
            np.array([a[c] + j[c] * tau for c in range(3)]))
    x0, x1 = plan.com[i].tolist(), plan.com[i + 1].tolist()
    m0 = _node_velocity(plan, i, dt).tolist()
    m1 = _node_velocity(plan, i + 1, dt).tolist()
    s = tau / dt
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, \
        s**3 - s**2
    d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
    e00, e10, e01, e11 = 12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2
    # As ``h10 * dt * m0`` with ``m0`` a vector: (h10 * dt) * m0[c].
    h10d, h11d, d10d, d11d, e10d, e11d = h10 * dt, h11 * dt, d10 * dt, d11 * dt, e10 * dt, \
        e11 * dt
    dt2 = dt**2
    pos = [h00 * x0[c] + h10d * m0[c] + h01 * x1[c] + h11d * m1[c] for c in range(3)]
    vel = [(d00 * x0[c] + d10d * m0[c] + d01 * x1[c] + d11d * m1[c]) / dt for c in range(3)]
    acc = [(e00 * x0[c] + e10d * m0[c] + e01 * x1[c] + e11d * m1[c]) / dt2 for c in range(3)]
    return ComSample(np.array(pos), np.array(vel), np.array(acc))


def _node_velocity(plan: Plan, i: int, dt: float) -> FloatArray:
    if i == 0:
        return plan.com_vel[0]
    if i >= plan.num_steps:
        return (plan.com[-1] - plan.com[-2]) / dt
    return (plan.com[i + 1] - plan.com[i - 1]) / (2.0 * dt)
