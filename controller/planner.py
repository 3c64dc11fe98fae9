"""The planner interface and the registry of planners by name."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

from mcwalk.controller.horizon import Horizon
from mcwalk.controller.plan import Plan, WarmStart
from mcwalk.errors import UnknownNameError

#: Planner names accepted on the command line.
PLANNER_NAMES: tuple[str, ...] = ("aqp", "fpp-sca")


class Planner(Protocol):
    """A CoM planner: a function of (horizon, warm start) that returns a plan.

    Implementations may keep a solver workspace between calls (sparsity set up once, values
    updated and warm-started), but the plan they return depends only on the arguments.
    """

    name: str

    @property
    def solver_time_s(self) -> float:
        """Wall time spent so far inside the third-party solver (OSQP, Clarabel), in [s]."""
        ...

    def solve(self, horizon: Horizon, warm_start: WarmStart | None = None) -> Plan:
        """Plan the CoM over ``horizon``.

        Raises:
            SolverError: A convex subproblem failed (the status is attached).
            InfeasibleError: No balanced plan was found.
        """
        ...


def make_planner(name: str, options: Mapping[str, Any] | None = None) -> Planner:
    """Create the planner called ``name`` (``aqp`` or ``fpp-sca``) with option overrides.

    Raises:
        UnknownNameError: ``name`` is not a planner.
    """
    opts = dict(options or {})
    if name == "aqp":
        from mcwalk.controller.aqp import AqpOptions, AqpPlanner

        return AqpPlanner(AqpOptions.from_mapping(opts))
    if name == "fpp-sca":
        from mcwalk.controller.fpp_sca import FppScaOptions, FppScaPlanner

        return FppScaPlanner(FppScaOptions.from_mapping(opts))
    raise UnknownNameError("planner", name, PLANNER_NAMES)
