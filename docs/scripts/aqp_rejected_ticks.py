"""Classify the MPC ticks that AQP's plans leave unbalanced in one closed-loop run.

A diagnostic (README, "What limits the rest"): runs ``mcwalk run SCENARIO --planner aqp``'s
loop, keeps every tick's horizon, warm start and plan, and for each tick whose plan the
balance oracle rejects prints the steps where it is unbalanced (residual above 1 % of
``M g``) and whether it is balanced when re-solved with 40 QPs instead of the scenario's
number, or with the horizon's terminal velocity matched to the guide's (the x-step's
``x_K - x_{K-1}`` row bounded to the guide's difference instead of left free).

Usage: ``python docs/scripts/aqp_rejected_ticks.py [SCENARIO]`` (default ``walk``).
"""

from __future__ import annotations

import sys
import types
from typing import Any

import numpy as np

from mcwalk.controller.aqp import alpha_step
from mcwalk.controller.horizon import Horizon
from mcwalk.controller.plan import Plan, WarmStart
from mcwalk.controller.planner import make_planner
from mcwalk.controller.scenario import load_run_scenario
from mcwalk.controller.trajectory import sample_plan
from mcwalk.sim.loop import ClosedLoop
from mcwalk.sim.loop_options import loop_options_for


def _worst(horizon: Horizon, plan: Plan) -> tuple[float, list[int]]:
    """The largest balance residual, in units of ``M g``, and the steps above 1 %."""
    _, residual = alpha_step(horizon, plan.com)
    r = residual / (horizon.mass * float(np.linalg.norm(horizon.gravity)))
    return float(r.max()), np.flatnonzero(r > 0.01).tolist()


def _guide_velocity(horizon: Horizon, warm: WarmStart | None, guide: Plan,
                    options: dict[str, Any]) -> Plan:
    """The tick re-solved with ``x_K - x_{K-1}`` equal to the guide's."""
    planner: Any = make_planner("aqp", options)
    k = horizon.num_steps
    dx = (sample_plan(guide, horizon.times[-1]).position
          - sample_plan(guide, horizon.times[-2]).position)
    xstep = planner._xstep_type(k, planner.options)
    planner._xsteps[k] = xstep
    set_horizon = xstep.set_horizon

    def with_velocity(self: Any, h: Horizon) -> None:
        set_horizon(h)
        self._l[6:9] = dx  # the rows of x_K - x_{K-1} (see aqp_xstep)
        self._u[6:9] = dx

    xstep.set_horizon = types.MethodType(with_velocity, xstep)
    return planner.solve(horizon, warm)


def main(name: str) -> None:
    """Run the loop, then print one line per rejected tick and the counts."""
    scenario = load_run_scenario(name)
    loop = ClosedLoop(scenario, "aqp", loop_options_for(scenario, "aqp"))
    captured: list[tuple[Horizon, WarmStart | None, Plan]] = []
    solve = loop.mpc.planner.solve

    def capture(horizon: Horizon, warm: WarmStart | None = None) -> Plan:
        plan = solve(horizon, warm)
        captured.append((horizon, warm, plan))
        return plan

    loop.mpc.planner.solve = capture  # type: ignore[method-assign]
    loop.run()
    guide = loop.mpc.guide
    options = dict(scenario.planner_options.get("aqp", {}))
    counts = {"rejected": 0, "from the start": 0, "only near the end": 0,
              "balanced with 40 QPs": 0}
    ticks = captured[1:]  # the first solve is the guide's
    # Each tick ending before the scenario's end, re-solved once with the guide's terminal
    # velocity: whether that plan is balanced.
    matched = {i: _guide_velocity(h, w, guide, options).stats.feasible
               for i, (h, w, _) in enumerate(ticks)
               if guide is not None and h.times[-1] < scenario.duration - 1e-9}
    for i, (horizon, warm, plan) in enumerate(ticks):
        if plan.stats.feasible:
            continue
        counts["rejected"] += 1
        worst, steps = _worst(horizon, plan)
        near_end = min(steps) >= horizon.num_steps // 2
        counts["only near the end" if near_end else "from the start"] += 1
        more = make_planner("aqp", {**options, "num_qps": 40}).solve(horizon, warm)
        counts["balanced with 40 QPs"] += more.stats.feasible
        line = (f"t = {horizon.times[0]:.1f} s, K = {horizon.num_steps}: worst {worst:.4f} "
                f"M g at steps {steps}; 40 QPs: {more.stats.feasible}")
        if i in matched:
            line += f"; terminal velocity of the guide: {matched[i]}"
        print(line)
    if guide is not None:
        before = sum(ticks[i][2].stats.feasible for i in matched)
        print(f"ticks ending before the scenario's end, balanced: {before} as run, "
              f"{sum(matched.values())} with the guide's terminal velocity")
    print(", ".join(f"{key}: {value}" for key, value in counts.items()))


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "walk")
