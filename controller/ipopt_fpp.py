r"""Problem (13) solved head-on with IPOPT (through CasADi): the baseline of FPP-SCA.

Same variables, dynamics, bounds, terminal conditions and objective as the sparse form of
:mod:`fpp_sca_problem` (states and jerks, exact constant-jerk discretization, J2 plus the
soft terminal cost), but the balance constraints (12) are kept as they are, non-convex,

.. math::  (w_a \times w_b) \cdot (g - \ddot x_i) / c \ge 0 ,

with the facets and their scales ``c`` taken at the initial guess (the zero-jerk rollout,
as FPP-SCA's first succession) and no slack. IPOPT is an interior-point method for
nonlinear programs; it receives exact Hessians from CasADi's automatic differentiation.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from mcwalk.controller.balance import check_balance
from mcwalk.controller.contact_plan import FloatArray
from mcwalk.controller.fpp_sca import linearization, objective_j2
from mcwalk.controller.fpp_sca_balance import HorizonFacets, horizon_facets, triple_products
from mcwalk.controller.fpp_sca_options import FppScaOptions
from mcwalk.controller.fpp_sca_problem import (
    ProblemWeights,
    build_static_rows,
    rollout,
)
from mcwalk.controller.horizon import Horizon
from mcwalk.errors import SolverError


@dataclass(frozen=True)
class IpoptFppProblem:
    """The NLP, built once: CasADi solver, bounds and initial guess.

    Attributes:
        solver: CasADi ``nlpsol`` function.
        x0: Initial guess (the zero-jerk rollout's states, zero jerks).
        lbg, ubg: Bounds of the constraint functions.
        facets: The balance constraints' facets (fixed at the initial guess).
        scale: Their normalizations ``c``, in [m^2].
        build_ms: Wall time of the construction, in [ms].
    """

    solver: Any
    x0: FloatArray
    lbg: FloatArray
    ubg: FloatArray
    facets: HorizonFacets
    scale: FloatArray
    build_ms: float


@dataclass(frozen=True)
class IpoptFppResult:
    """IPOPT's answer to (13).

    Attributes:
        states: ``X_0..X_K`` as rows ``(p, v, a)``, shape (K+1, 9).
        jerk: Jerks, in [m/s^3], shape (K, 3).
        j2: The objective J2 of (13).
        status: IPOPT's return status.
        success: Whether IPOPT reports success.
        iterations: IPOPT iterations.
        solve_ms: Wall time of the solver call, in [ms].
        max_violation: Largest violation of the normalized triple products, [m/s^2].
        balance_residual_max: Largest oracle residual over steps ``i >= 1``, in [N].
    """

    states: FloatArray
    jerk: FloatArray
    j2: float
    status: str
    success: bool
    iterations: int
    solve_ms: float
    max_violation: float
    balance_residual_max: float


def _casadi_matrix(rows: NDArray[Any], cols: NDArray[Any], vals: NDArray[Any],
                   shape: tuple[int, int]) -> Any:
    """A CasADi sparse matrix from COO triplets (via CSC, CasADi's own storage order)."""
    csc = sp.coo_matrix((vals, (rows, cols)), shape=shape).tocsc()
    csc.sort_indices()
    sparsity = ca.Sparsity(shape[0], shape[1], csc.indptr.tolist(), csc.indices.tolist())
    return ca.DM(sparsity, csc.data.tolist())


def build_ipopt_problem(horizon: Horizon, options: FppScaOptions | None = None,
                        ipopt_options: dict[str, Any] | None = None) -> IpoptFppProblem:
    """Build the NLP (13) for ``horizon`` (weights and additions from ``options``)."""
    start = time.perf_counter()
    o = options or FppScaOptions()
    k_steps = horizon.num_steps
    weights = ProblemWeights(q_tracking=o.q_tracking, q_jerk=o.q_jerk,
                             slack_weight=o.slack_weight, squared_slack=False,
                             terminal_weight=o.terminal_weight,
                             terminal_hard=o.terminal == "hard")
    static = build_static_rows(horizon, weights, o.min_clearance)
    n_var = 12 * k_steps
    x = ca.SX.sym("x", n_var)
    # The linear rows (dynamics, flight, terminal, bounds) as sparse matrices.
    a_eq = _casadi_matrix(static.eq_rows, static.eq_cols, static.eq_vals,
                          (int(static.eq_rhs.size), n_var))
    a_in = _casadi_matrix(static.ineq_rows, static.ineq_cols, static.ineq_vals,
                          (int(static.ineq_rhs.size), n_var))
    x0_state = np.concatenate([horizon.com_position, horizon.com_velocity,
                               horizon.com_acceleration])
    guess = rollout(x0_state, np.zeros((k_steps, 3)), horizon.dt)
    # The baseline states (12) only: a contact's force bound (an addition) is left out.
    facets = horizon_facets(horizon, guess[:, :3],
                            "paper" if o.generators == "paper" else "all",
                            force_bounds=False)
    _, scale = linearization(facets, guess)
    states = ca.reshape(x[: 9 * k_steps], 9, k_steps).T  # row i-1 is X_i
    rows = (facets.step - 1).tolist()
    p = states[rows, 0:3]
    acc = states[rows, 6:9]
    ca_a, ca_b = ca.DM(facets.point_a), ca.DM(facets.point_b)
    wa, wb = ca_a - p, ca_b - p
    normal = ca.horzcat(wa[:, 1] * wb[:, 2] - wa[:, 2] * wb[:, 1],
                        wa[:, 2] * wb[:, 0] - wa[:, 0] * wb[:, 2],
                        wa[:, 0] * wb[:, 1] - wa[:, 1] * wb[:, 0])
    push = ca.repmat(ca.DM(np.asarray(horizon.gravity, dtype=float)).T, len(rows), 1) - acc
    tau = ca.sum2(normal * push) / ca.DM(scale)
    objective = 0.5 * ca.dot(x, ca.DM(static.p_diag) * x) + ca.dot(ca.DM(static.q_lin), x)
    g = ca.vertcat(a_eq @ x, a_in @ x, tau)
    n_in = int(static.ineq_rhs.size)
    lbg = np.concatenate([static.eq_rhs, np.full(n_in, -np.inf), np.zeros(facets.count)])
    ubg = np.concatenate([static.eq_rhs, static.ineq_rhs, np.full(facets.count, np.inf)])
    opts: dict[str, Any] = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes"}
    opts.update({f"ipopt.{k}": v for k, v in (ipopt_options or {}).items()})
    solver = ca.nlpsol("fpp_ipopt", "ipopt", {"x": x, "f": objective, "g": g}, opts)
    x_init = np.concatenate([guess[1:].ravel(), np.zeros(3 * k_steps)])
    return IpoptFppProblem(solver=solver, x0=x_init, lbg=lbg, ubg=ubg, facets=facets,
                           scale=scale, build_ms=1e3 * (time.perf_counter() - start))


def solve_ipopt(horizon: Horizon, problem: IpoptFppProblem,
                options: FppScaOptions | None = None) -> IpoptFppResult:
    """Solve the NLP built by :func:`build_ipopt_problem` from its initial guess.

    Raises:
        SolverError: IPOPT returned a non-finite point.
    """
    o = options or FppScaOptions()
    k_steps = horizon.num_steps
    start = time.perf_counter()
    out = problem.solver(x0=problem.x0, lbg=problem.lbg, ubg=problem.ubg)
    solve_ms = 1e3 * (time.perf_counter() - start)
    stats = problem.solver.stats()
    status = str(stats.get("return_status", "unknown"))
    x = np.asarray(out["x"], dtype=float).ravel()
    if not np.isfinite(x).all():
        raise SolverError("ipopt", status, "non-finite solution", result=stats)
    x0_state = np.concatenate([horizon.com_position, horizon.com_velocity,
                               horizon.com_acceleration])
    states = np.vstack([x0_state, x[: 9 * k_steps].reshape(k_steps, 9)])
    jerk = x[9 * k_steps:].reshape(k_steps, 3)
    f = problem.facets
    tau = triple_products(f.point_a, f.point_b, states[f.step, 0:3], states[f.step, 6:9],
                          horizon.gravity) / problem.scale
    check = check_balance(states[:, :3], states[:, 6:9], horizon.contacts.points,
                          horizon.contacts.active, horizon.mass, horizon.gravity)
    return IpoptFppResult(
        states=states, jerk=jerk, j2=objective_j2(horizon, states, jerk, o), status=status,
        success=bool(stats.get("success", False)), iterations=int(stats.get("iter_count", 0)),
        solve_ms=solve_ms, max_violation=float(np.maximum(-tau, 0.0).max(initial=0.0)),
        balance_residual_max=float(check.residual[1:].max(initial=0.0)))
