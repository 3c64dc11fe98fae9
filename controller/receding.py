"""Short horizons inside a scenario, for the receding-horizon MPC and its benchmarks."""

from __future__ import annotations

import numpy as np

from mcwalk.controller.contact_plan import FloatArray
from mcwalk.controller.horizon import Horizon
from mcwalk.controller.plan import Plan, WarmStart
from mcwalk.controller.scenario import Scenario


def sub_horizon(
    scenario: Scenario,
    t0: float,
    num_steps: int,
    com_position: FloatArray,
    com_velocity: FloatArray,
    com_final: FloatArray,
    com_acceleration: FloatArray | None = None,
    mass: float | None = None,
    terminal_velocity_zero: bool | None = None,
) -> Horizon:
    """The horizon ``t0 .. t0 + K dt`` of ``scenario`` from a given CoM state.

    Instants past the scenario's end keep its final contacts and reference.

    Args:
        scenario: The scenario (contacts, bounds, reference).
        t0: Start of the horizon, in [s].
        num_steps: ``K``.
        com_position: Initial CoM position, in [m].
        com_velocity: Initial CoM velocity, in [m/s].
        com_final: Terminal CoM target at ``t0 + K dt``, in [m].
        com_acceleration: Initial CoM acceleration, in [m/s^2] (FPP-SCA), default 0.
        mass: Robot mass, in [kg] (default: the scenario's).
        terminal_velocity_zero: Override of the scenario's terminal velocity condition.
    """
    times = t0 + np.arange(num_steps + 1, dtype=np.float64) * scenario.dt
    m = scenario.mass if mass is None else mass
    if m is None:
        from mcwalk.errors import InputError

        raise InputError(f"scenario '{scenario.name}' takes its mass from the model: pass mass=")
    return Horizon(
        times=times,
        dt=scenario.dt,
        mass=float(m),
        gravity=scenario.gravity,
        com_position=np.asarray(com_position, dtype=float),
        com_velocity=np.asarray(com_velocity, dtype=float),
        com_acceleration=(np.zeros(3) if com_acceleration is None
                          else np.asarray(com_acceleration, dtype=float)),
        com_final=np.asarray(com_final, dtype=float),
        terminal_velocity_zero=(scenario.terminal_velocity_zero
                                if terminal_velocity_zero is None else terminal_velocity_zero),
        a_max=scenario.a_max,
        contacts=scenario.contact_plan.sample(times),
        com_reference=scenario.com_reference(times),
        max_height_above_support=scenario.max_height_above_support,
        min_height_above_support=scenario.min_height_above_support,
    )


def shift_warm_start(previous: Plan, times: FloatArray) -> WarmStart:
    """The previous plan resampled at new instants: the MPC's warm start.

    CoM positions and multipliers are interpolated linearly in time and held constant past
    the previous plan's end; jerks (piecewise constant) are taken at the interval starts.

    Args:
        previous: The plan of the previous tick.
        times: The new horizon's instants, in [s], shape (K+1,).
    """
    t_prev = previous.times
    com = np.column_stack([np.interp(times, t_prev, previous.com[:, d]) for d in range(3)])
    alpha = None
    if previous.alpha is not None:
        alpha = np.column_stack([np.interp(times, t_prev, previous.alpha[:, j])
                                 for j in range(previous.alpha.shape[1])])
    jerk = None
    if previous.jerk is not None:
        idx = np.searchsorted(t_prev[:-1], times[:-1] + 1e-9, side="right") - 1
        idx = np.clip(idx, 0, previous.jerk.shape[0] - 1)
        jerk = previous.jerk[idx].copy()
        jerk[times[:-1] >= t_prev[-1] - 1e-9] = 0.0
    return WarmStart(com=com, alpha=alpha, jerk=jerk)
