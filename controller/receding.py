"""The receding-horizon warm start: a previous plan resampled at a new horizon's instants.

The short horizons themselves are built by :func:`mcwalk.controller.horizon.sub_horizon`.
"""

from __future__ import annotations

import numpy as np

from mcwalk.controller.contact_plan import FloatArray
from mcwalk.controller.plan import Plan, WarmStart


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
