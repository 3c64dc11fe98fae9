"""The FPP-SCA planner of Section 4: problem (13) solved as a succession of (15).

Each succession enumerates the facets of every step's contact cone at the previous
solution (see :mod:`cone_facets`), writes the triple products (12) as quadratic forms,
restricts them to convex second-order-cone constraints around the previous solution
(:mod:`fpp_sca_balance`), assembles the sparse conic problem (:mod:`fpp_sca_problem`) and
solves it with Clarabel (:mod:`fpp_sca_solver`). The first succession starts from the
zero jerk vector as in the paper (from ``warm_start.jerk`` in MPC). The result is judged
by the independent balance oracle (:func:`~mcwalk.controller.balance.check_balance`).

A contact with a force bound (``max_force``, a hand) gets the facets of
:func:`~mcwalk.controller.fpp_sca_balance.bounded_generators` too: the other contacts'
cone, moved out by at most the bound along the direction of that contact. They are
restricted in the same way (their extra term is affine in the CoM position), and the
oracle's multipliers respect the bound. It is an addition to (12), as AQP's is to (8).
"""

from __future__ import annotations

import time

import numpy as np
from numpy.typing import NDArray

from mcwalk.controller.balance import check_balance
from mcwalk.controller.cone_facets import GeneratorChoice, cross3, facet_pairs_batch
from mcwalk.controller.contact_plan import FloatArray
from mcwalk.controller.fpp_sca_balance import (
    HorizonFacets,
    bounded_generators,
    horizon_facets,
    horizon_generators,
    quadratic_forms,
    restrict,
)
from mcwalk.controller.fpp_sca_options import FppScaOptions
from mcwalk.controller.fpp_sca_problem import (
    ProblemWeights,
    build_static_rows,
    build_succession,
    rollout,
)
from mcwalk.controller.fpp_sca_solver import ClarabelWorkspace
from mcwalk.controller.horizon import Horizon
from mcwalk.controller.plan import Plan, SolveStats, WarmStart
from mcwalk.errors import InfeasibleError, InputError

__all__ = ["FppScaOptions", "FppScaPlanner", "objective_j2"]


def objective_j2(horizon: Horizon, states: FloatArray, jerk: FloatArray,
                 options: FppScaOptions) -> float:
    """J2 of (13): ``sum_{i=1..K} Q1 |x_i - x_r,i|^2 + Q2 |jerk_{i-1}|^2``."""
    err = states[1:, :3] - horizon.com_reference[1:]
    return float(options.q_tracking * np.sum(err * err) + options.q_jerk * np.sum(jerk * jerk))


def linearization(facets: HorizonFacets, states: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The point ``z = (p_i, a_i)`` of each facet and its scale ``|w_a(z) x w_b(z)|``, [m^2]."""
    p, a = states[facets.step, 0:3], states[facets.step, 6:9]
    scale = np.linalg.norm(cross3(facets.point_a - p, facets.point_b - p), axis=1)
    return np.hstack([p, a]), np.maximum(scale, 1e-9)


class FppScaPlanner:
    """FPP-SCA CoM planner (Section 4.2), generalised to any set of active contacts.

    Args:
        options: The options (defaults: the paper's weights, l1 slack, 5 successions).
    """

    name = "fpp-sca"

    def __init__(self, options: FppScaOptions | None = None) -> None:
        self.options = options or FppScaOptions()
        self._workspace = ClarabelWorkspace(dict(self.options.clarabel_settings or {}))
        # Load the compiled facet enumeration now (about 0.3 s once per process, from
        # Numba's cache) rather than inside the first timed solve.
        facet_pairs_batch(np.array([[[1.0, 0.0, -1.0], [0.0, 1.0, -1.0], [-1.0, 0.0, -1.0]]]))

    @property
    def solver_time_s(self) -> float:
        """Wall time spent so far in Clarabel (set-ups, data updates, solves), in [s]."""
        return self._workspace.time_s

    def _weights(self) -> ProblemWeights:
        o = self.options
        return ProblemWeights(q_tracking=o.q_tracking, q_jerk=o.q_jerk,
                              slack_weight=o.slack_weight,
                              squared_slack=o.slack_penalty == "squared",
                              terminal_weight=o.terminal_weight,
                              terminal_hard=o.terminal == "hard")

    def solve(self, horizon: Horizon, warm_start: WarmStart | None = None) -> Plan:
        """Plan the CoM over ``horizon`` (see the module docstring).

        Raises:
            InputError: ``warm_start.jerk`` has the wrong shape, or a step's contacts span
                a cone of dimension < 3.
            SolverError: Clarabel failed on a succession (its status is attached).
            InfeasibleError: After the last succession some steps stay unbalanced (oracle
                residual above ``balance_tolerance M |g|``) or keep a slack above the
                tolerance; the error lists them.
        """
        start = time.perf_counter()
        o, k_steps = self.options, horizon.num_steps
        g = np.asarray(horizon.gravity, dtype=float)
        flight: NDArray[np.bool_] = np.asarray(~horizon.contacts.active.any(axis=1), dtype=bool)
        flight_steps = [int(i) for i in np.flatnonzero(flight[1:]) + 1]
        if flight_steps and horizon.a_max < np.max(np.abs(g)):
            raise InfeasibleError(
                f"fpp-sca: steps {flight_steps} are in flight (xdd = g) but a_max = "
                f"{horizon.a_max} m/s^2 < |g|_inf = {np.max(np.abs(g))} m/s^2",
                flight_steps, [float(np.max(np.abs(g)) - horizon.a_max)] * len(flight_steps))
        jerk = np.zeros((k_steps, 3))
        if warm_start is not None and warm_start.jerk is not None:
            jerk = np.asarray(warm_start.jerk, dtype=float)
            if jerk.shape != (k_steps, 3) or not np.isfinite(jerk).all():
                raise InputError(f"fpp-sca: warm_start.jerk must be finite, shape "
                                 f"({k_steps}, 3), got {jerk.shape}")
        x0 = np.concatenate([horizon.com_position, horizon.com_velocity,
                             horizon.com_acceleration])
        states = rollout(x0, jerk, horizon.dt)
        weights = self._weights()
        static = build_static_rows(horizon, weights, o.min_clearance)
        choice: GeneratorChoice = "paper" if o.generators == "paper" else "all"
        j2_hist: list[float] = []
        slack_hist: list[float] = []
        ms_hist: list[float] = []
        iterations, rebuilds, slack = 0, 0, np.zeros(0)
        stalled = False
        generators = horizon_generators(horizon, choice)
        bounded = bounded_generators(horizon, choice)
        facets = HorizonFacets(step=np.zeros(0, dtype=np.int64), point_a=np.zeros((0, 3)),
                               point_b=np.zeros((0, 3)))
        for _ in range(o.max_successions):
            tick = time.perf_counter()
            facets = horizon_facets(horizon, states[:, :3], choice, generators, bounded)
            around, scale = linearization(facets, states)
            forms = quadratic_forms(facets.point_a, facets.point_b, g, facets.bound_point,
                                    facets.bound_gain(around[:, :3]))
            problem = build_succession(static, weights, facets.step,
                                       restrict(forms, around, scale))
            solution = self._workspace.solve(problem)
            iterations += solution.iterations
            rebuilds += int(solution.rebuilt)
            x = solution.x
            states = np.vstack([x0, x[: 9 * k_steps].reshape(k_steps, 9)])
            jerk = x[9 * k_steps: 12 * k_steps].reshape(k_steps, 3)
            slack = np.maximum(x[12 * k_steps:], 0.0)
            j2_hist.append(objective_j2(horizon, states, jerk, o))
            slack_hist.append(float(slack.max(initial=0.0)))
            ms_hist.append(1e3 * (time.perf_counter() - tick))
            limit = o.slack_limit(float(np.linalg.norm(g)))
            if len(j2_hist) >= 2 and slack_hist[-1] <= limit \
                    and abs(j2_hist[-1] - j2_hist[-2]) <= o.relative_tolerance * abs(j2_hist[-1]):
                break
            if o.stall_decrease > 0.0 and len(slack_hist) >= 3 \
                    and slack_hist[-1] > o.stall_factor * limit \
                    and slack_hist[-1] >= (1.0 - o.stall_decrease) * slack_hist[-2]:
                stalled = True
                break
        return self._finish(horizon, states, jerk, facets, slack, j2_hist, slack_hist, ms_hist,
                            iterations, rebuilds, start, stalled)

    def _finish(self, horizon: Horizon, states: FloatArray, jerk: FloatArray,
                facets: HorizonFacets, slack: FloatArray, j2_hist: list[float],
                slack_hist: list[float], ms_hist: list[float], iterations: int,
                rebuilds: int, start: float, stalled: bool = False) -> Plan:
        """Judge the last succession with the oracle; build the plan or raise."""
        o = self.options
        g = np.asarray(horizon.gravity, dtype=float)
        check = check_balance(states[:, :3], states[:, 6:9], horizon.contacts.points,
                              horizon.contacts.active, horizon.mass, g,
                              max_force=horizon.contacts.max_force)
        residual = check.residual.copy()
        residual[0] = 0.0  # the measured initial state is not the planner's to balance
        bad_oracle = residual > o.balance_tolerance * check.weight
        step_slack = np.zeros(horizon.num_steps + 1)
        np.maximum.at(step_slack, facets.step, slack)
        bad_slack = step_slack > o.slack_limit(float(np.linalg.norm(g)))
        bad = np.flatnonzero(bad_oracle | bad_slack)
        max_slack = float(slack.max(initial=0.0))
        message = ""
        if bad.size:
            worst = int(bad[np.argmax(residual[bad])])
            message = (
                f"fpp-sca: no balanced plan after {len(j2_hist)} successions: steps "
                f"{bad.tolist()} stay infeasible (oracle residual up to "
                f"{residual[worst]:.3g} N = {100 * residual[worst] / check.weight:.2g}% of "
                f"M|g| at step {worst}, t = {horizon.times[worst]:.2f} s; slack up to "
                f"{step_slack[bad].max():.3g} m/s^2"
                f"{'; stopped: the slack stalled' if stalled else ''})")
            if o.on_infeasible == "raise":
                raise InfeasibleError(message, bad.tolist(), [float(residual[i]) for i in bad])
        stats = SolveStats(
            planner=self.name, status="infeasible" if bad.size else "solved",
            feasible=not bad.size, qp_solves=len(j2_hist),
            iterations=iterations, solve_ms=1e3 * (time.perf_counter() - start),
            objective_history=tuple(j2_hist), slack_history=tuple(slack_hist),
            max_slack=max_slack,
            extra={"succession_ms": ms_hist, "facets": facets.count,
                   "solver_rebuilds": rebuilds, "slack_penalty": o.slack_penalty,
                   "stalled": stalled,
                   "generators": o.generators, "infeasible_steps": bad.tolist(),
                   "message": message,
                   "balance_residual_max": float(residual[1:].max(initial=0.0)),
                   "balance_residual_max_rel": float(residual[1:].max(initial=0.0)
                                                     / check.weight)})
        alpha = check.alpha.copy()
        return Plan(times=horizon.times.copy(), com=states[:, 0:3].copy(),
                    com_vel=states[:, 3:6].copy(), com_acc=states[:, 6:9].copy(),
                    alpha=alpha, jerk=jerk.copy(), stats=stats,
                    acc_defined=np.ones(horizon.num_steps + 1, dtype=bool))
