"""Benchmark of the FPP-SCA planner: full horizon, IPOPT on (13), receding-horizon updates.

``fpp_benchmark`` is what ``mcwalk bench planner`` reports for FPP-SCA; run this module
(``python -m mcwalk.sim.bench_fpp``) to print the same dictionary as JSON.

Timings are wall-clock medians over ``repeats`` calls in this process, one thread. The
IPOPT time is the solver call alone; building its CasADi graph (done once per horizon,
excluded) is reported separately as ``build_ms``.
"""

from __future__ import annotations

import json
import time
from typing import Any

import numpy as np

from mcwalk.controller.fpp_sca import FppScaOptions, FppScaPlanner
from mcwalk.controller.horizon import Horizon, full_horizon, sub_horizon
from mcwalk.controller.ipopt_fpp import build_ipopt_problem, solve_ipopt
from mcwalk.controller.plan import Plan, WarmStart
from mcwalk.controller.scenario import Scenario, load_scenario
from mcwalk.errors import McwalkError

#: Scenarios of the full-horizon comparison (the paper's walks).
BENCH_SCENARIOS: tuple[str, ...] = ("walk", "walk-hand")

#: Length of the receding horizon, in steps.
MPC_STEPS = 16


def receding_horizon(scenario: Scenario, reference: Plan, step: int, mass: float,
                     num_steps: int = MPC_STEPS) -> Horizon:
    """The K-step horizon starting at ``t_step`` from the state of ``reference`` there.

    Args:
        scenario: The scenario (contacts, reference, bounds).
        reference: A full-horizon plan supplying the state at ``t_step`` and the terminal
            target at the horizon's end (its position there, or the last one).
        step: Index of the horizon's first instant in ``reference.times``.
        mass: Robot mass, in [kg].
        num_steps: ``K``.
    """
    end = min(step + num_steps, reference.num_steps)
    return sub_horizon(scenario, float(reference.times[step]), num_steps,
                       reference.com[step], reference.com_vel[step], reference.com[end],
                       reference.com_acc[step], mass, terminal_velocity_zero=False)


def shifted(jerk: np.ndarray) -> np.ndarray:
    """The previous tick's jerks moved one step earlier, the last one repeated."""
    return np.vstack([jerk[1:], jerk[-1:]])


def _mpc(scenario: Scenario, plan: Plan, mass: float, repeats: int) -> dict[str, Any]:
    """Time the K = 16 updates along ``plan``, warm-started from the shifted solution."""
    times, successions, failures = [], [], 0
    for _ in range(repeats):
        planner = FppScaPlanner()
        warm: WarmStart | None = None
        for step in range(plan.num_steps - MPC_STEPS + 1):
            horizon = receding_horizon(scenario, plan, step, mass)
            start = time.perf_counter()
            try:
                tick = planner.solve(horizon, warm)
            except McwalkError:
                failures += 1
                warm = None
                continue
            times.append(1e3 * (time.perf_counter() - start))
            successions.append(tick.stats.qp_solves)
            assert tick.jerk is not None
            warm = WarmStart(jerk=shifted(tick.jerk))
    ms = np.array(times)
    return {"updates": int(ms.size), "failures": failures,
            "p50_ms": float(np.percentile(ms, 50)), "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(ms.max()), "successions_mean": float(np.mean(successions))}


def fpp_benchmark(repeats: int = 5) -> dict[str, Any]:
    """Measure FPP-SCA on ``walk`` and ``walk-hand`` against IPOPT, and K = 16 updates.

    Args:
        repeats: Calls per timing (medians), and passes over the MPC sequence.

    Returns:
        ``{"fpp_sca": {scenario: {...}}, "ipopt": {...}, "ratio": {...},
        "mpc_k16": {...}}`` with times in [ms] and J2 of (13).
    """
    out: dict[str, Any] = {"fpp_sca": {}, "ipopt": {}, "ratio": {}, "mpc_k16": {}}
    options = FppScaOptions()
    for name in BENCH_SCENARIOS:
        scenario = load_scenario(name)
        horizon = full_horizon(scenario)
        planner = FppScaPlanner(options)
        plans, wall = [], []
        for _ in range(repeats):
            start = time.perf_counter()
            plans.append(planner.solve(horizon))
            wall.append(1e3 * (time.perf_counter() - start))
        plan = plans[-1]
        stats = plan.stats
        fpp_ms = float(np.median(wall))
        out["fpp_sca"][name] = {
            "solve_ms": fpp_ms, "successions": stats.qp_solves,
            "ms_per_succession": fpp_ms / stats.qp_solves,
            "clarabel_iterations": stats.iterations, "max_slack": stats.max_slack,
            "j2": stats.objective_history[-1],
            "balance_residual_max_rel": stats.extra["balance_residual_max_rel"],
            "feasible": stats.feasible}
        problem = build_ipopt_problem(horizon, options)
        results = [solve_ipopt(horizon, problem, options) for _ in range(repeats)]
        ipopt_ms = float(np.median([r.solve_ms for r in results]))
        result = results[-1]
        out["ipopt"][name] = {
            "solve_ms": ipopt_ms, "build_ms": problem.build_ms, "status": result.status,
            "iterations": result.iterations, "j2": result.j2,
            "max_violation": result.max_violation,
            "balance_residual_max_rel": result.balance_residual_max
            / (horizon.mass * float(np.linalg.norm(horizon.gravity))),
            "max_com_difference_m": float(np.abs(result.states[:, :3] - plan.com).max())}
        out["ratio"][name] = {"ipopt_over_fpp": ipopt_ms / fpp_ms,
                              "ipopt_with_build_over_fpp": (ipopt_ms + problem.build_ms)
                              / fpp_ms}
        out["mpc_k16"][name] = _mpc(scenario, plan, horizon.mass, repeats)
    return out


if __name__ == "__main__":
    print(json.dumps(fpp_benchmark(), indent=1))
