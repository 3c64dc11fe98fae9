"""A persistent Clarabel workspace for the successions of FPP-SCA.

Clarabel is an interior-point method: it does not warm-start from a previous iterate, but it
can keep its setup (allocations, the KKT system's symbolic factorization) and take new
values when the sparsity pattern and the cones are unchanged. Successions with the same
facet layout (and MPC ticks with the same contact layout) therefore only update values;
a new layout rebuilds the solver. Data updates need ``presolve_enable = False`` and
``input_sparse_dropzeros = False``, which are set here.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import clarabel
import numpy as np

from mcwalk.controller.contact_plan import FloatArray
from mcwalk.controller.fpp_sca_problem import SuccessionProblem
from mcwalk.errors import SolverError

#: Clarabel statuses whose primal solution is used. ``AlmostSolved`` met the reduced
#: tolerances (1e-5 on gaps and residuals), ample for a restriction that the next
#: succession and the oracle re-check anyway.
ACCEPTED_STATUSES: tuple[str, ...] = ("Solved", "AlmostSolved")


@dataclass(frozen=True)
class ConicSolution:
    """What one Clarabel solve returned.

    Attributes:
        x: Primal solution.
        status: Clarabel's status string.
        iterations: Interior-point iterations.
        solve_ms: Clarabel's own solve time, in [ms].
        setup_ms: Wall time of the solver setup or data update, in [ms].
        rebuilt: Whether the solver was rebuilt (else its values were updated).
        objective: Clarabel's objective ``1/2 u^T P u + q^T u`` (without constant).
    """

    x: FloatArray
    status: str
    iterations: int
    solve_ms: float
    setup_ms: float
    rebuilt: bool
    objective: float


class ClarabelWorkspace:
    """Holds one Clarabel solver and the pattern it was built for.

    Args:
        settings: Overrides of :class:`clarabel.DefaultSettings` attributes.
    """

    def __init__(self, settings: dict[str, Any] | None = None) -> None:
        self._settings = dict(settings or {})
        self._solver: Any = None
        self._key: tuple[Any, ...] | None = None
        #: Wall time spent in Clarabel (set-up or data update, and solve), in [s].
        self.time_s = 0.0

    def _make_settings(self) -> Any:
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False
        settings.input_sparse_dropzeros = False
        # Iterative refinement of the KKT solves costs a third of each succession here and
        # changes no status on the built-in scenarios; every status is checked anyway.
        settings.iterative_refinement_enable = False
        for name, value in self._settings.items():
            setattr(settings, name, value)
        return settings

    def solve(self, problem: SuccessionProblem) -> ConicSolution:
        """Solve ``problem``, updating the resident solver when the pattern allows.

        Raises:
            SolverError: Clarabel's status is not in :data:`ACCEPTED_STATUSES`, or the
                solution is not finite (the problem and result are attached).
        """
        if not (np.isfinite(problem.q).all() and np.isfinite(problem.b).all()
                and np.isfinite(problem.A.data).all()):
            raise SolverError("clarabel", "invalid input", "non-finite problem data",
                              problem=problem)
        start = time.perf_counter()
        key = problem.key
        rebuilt = True
        if self._solver is not None and key == self._key and \
                self._solver.is_data_update_allowed():
            self._solver.update(P=problem.P.data, q=problem.q, A=problem.A.data, b=problem.b)
            rebuilt = False
        else:
            self._solver = clarabel.DefaultSolver(problem.P, problem.q, problem.A, problem.b,
                                                  problem.cones, self._make_settings())
            self._key = key
        setup_ms = 1e3 * (time.perf_counter() - start)
        result = self._solver.solve()
        self.time_s += time.perf_counter() - start
        status = str(result.status)
        x = np.asarray(result.x, dtype=float)
        if status not in ACCEPTED_STATUSES or not np.isfinite(x).all():
            self._solver, self._key = None, None  # never reuse a failed workspace
            raise SolverError("clarabel", status,
                              f"FPP-SCA succession with {problem.num_facets} balance "
                              f"constraints over K = {problem.num_steps} steps",
                              problem=problem, result=result)
        return ConicSolution(x=x, status=status, iterations=int(result.iterations),
                             solve_ms=1e3 * float(result.solve_time), setup_ms=setup_ms,
                             rebuilt=rebuilt, objective=float(result.obj_val))
