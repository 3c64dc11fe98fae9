"""The result of a planner: a CoM trajectory, contact multipliers and solve statistics."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mcwalk.controller.contact_plan import FloatArray


@dataclass(frozen=True)
class SolveStats:
    """Statistics of one planner call; every field is loggable.

    Attributes:
        planner: ``aqp`` or ``fpp-sca``.
        status: ``solved``, or what went wrong.
        feasible: Whether the plan satisfies the balance criterion (oracle-checked).
        qp_solves: Number of convex subproblems solved (alpha-steps count as one each).
        iterations: Total inner solver iterations.
        solve_ms: Wall time of the whole call, in [ms].
        objective_history: The objective (J1 or J2) after each subproblem.
        slack_history: FPP-SCA: the largest slack after each succession.
        max_slack: FPP-SCA: the largest slack of the final succession (0 for AQP).
        extra: Planner-specific loggable numbers.
    """

    planner: str
    status: str
    feasible: bool
    qp_solves: int
    iterations: int
    solve_ms: float
    objective_history: tuple[float, ...]
    slack_history: tuple[float, ...] = ()
    max_slack: float = 0.0
    extra: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Plan:
    """A CoM plan over a horizon.

    Attributes:
        times: Instants, in [s], shape (K+1,).
        com: CoM positions, in [m], shape (K+1, 3).
        com_vel: CoM velocities, in [m/s], shape (K+1, 3).
        com_acc: CoM accelerations, in [m/s^2], shape (K+1, 3).
        alpha: Contact multipliers of (4), in [N/m], shape (K+1, N); 0 when inactive.
        jerk: FPP-SCA: CoM jerks, in [m/s^3], shape (K, 3) (``None`` for AQP).
        stats: How it was obtained.
        acc_defined: Which rows of ``com_acc`` come from the planner's discretization
            (AQP's finite differences (7) define no acceleration at ``t_K``), (K+1,).
    """

    times: FloatArray
    com: FloatArray
    com_vel: FloatArray
    com_acc: FloatArray
    alpha: FloatArray | None
    jerk: FloatArray | None
    stats: SolveStats
    acc_defined: np.ndarray

    @property
    def num_steps(self) -> int:
        """Number of steps ``K``."""
        return int(self.times.shape[0] - 1)


@dataclass(frozen=True)
class WarmStart:
    """An initial guess aligned with a new horizon's instants (e.g. a shifted plan).

    Attributes:
        com: CoM positions, in [m], shape (K+1, 3) (AQP's x-variables).
        alpha: Contact multipliers, shape (K+1, N) (AQP).
        jerk: CoM jerks, in [m/s^3], shape (K, 3) (FPP-SCA's ``z_0`` of (15)).
    """

    com: FloatArray | None = None
    alpha: FloatArray | None = None
    jerk: FloatArray | None = None
