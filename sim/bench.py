"""``mcwalk bench``: speed measured in one process, reported as medians and ratios.

Speed targets are met here, never in timed unit tests: the machines are shared and noisy,
so what counts is the ratio of two measurements taken in the same run.
"""

from __future__ import annotations

import platform
import time
from pathlib import Path
from typing import Any

import numpy as np

from mcwalk.controller.aqp import AqpOptions, AqpPlanner
from mcwalk.controller.horizon import full_horizon, sub_horizon
from mcwalk.controller.plan import Plan
from mcwalk.controller.receding import shift_warm_start
from mcwalk.controller.scenario import load_scenario

RECEDING_K = 16


def _percentiles(values_ms: list[float]) -> dict[str, float]:
    v = np.asarray(values_ms)
    return {"p50": float(np.percentile(v, 50)), "p99": float(np.percentile(v, 99)),
            "max": float(v.max()), "n": int(v.size)}


def _progress(enabled: bool, text: str) -> None:
    if enabled:
        import sys

        print(f"[bench] {text}", file=sys.stderr, flush=True)


def receding_updates(scenario_name: str, full: Plan, planner: Any, k: int = RECEDING_K,
                     rounds: int = 5) -> list[float]:
    """Time K-step updates along a full-horizon plan, warm-started by shifting.

    Each update starts from the full plan's state at ``t_i`` and aims at its position at
    ``t_{i+K}``, as an MPC would that tracks it; the warm start is the previous update's
    plan shifted by one step. Returns the solve times in [ms].
    """
    scenario = load_scenario(scenario_name)
    times: list[float] = []
    last = full.num_steps - k
    for _ in range(rounds):
        previous: Plan | None = None
        for i in range(last + 1):
            h = sub_horizon(scenario, float(full.times[i]), k, full.com[i], full.com_vel[i],
                            full.com[i + k], com_acceleration=full.com_acc[i])
            warm = None if previous is None else shift_warm_start(previous, h.times)
            start = time.perf_counter()
            previous = planner.solve(h, warm)
            times.append((time.perf_counter() - start) * 1e3)
    return times


def bench_aqp(repeats: int, progress: bool) -> dict[str, Any]:
    """AQP (4 QPs) against IPOPT on (8), full horizon, and K = 16 receding updates."""
    from mcwalk.controller.ipopt_aqp import IpoptAqpBaseline

    out: dict[str, Any] = {}
    for name in ("walk", "walk-hand"):
        _progress(progress, f"aqp full horizon on {name}")
        h = full_horizon(load_scenario(name))
        planner = AqpPlanner(AqpOptions(num_qps=4))
        plan = planner.solve(h)  # sets OSQP up
        aqp_ms = [planner.solve(h).stats.solve_ms for _ in range(repeats)]
        j1 = plan.stats.objective_history[-1]
        _progress(progress, f"ipopt on (8) for {name}")
        baseline = IpoptAqpBaseline(h)
        converged = [baseline.solve() for _ in range(max(1, repeats // 2))]
        reach_ms, reach_iter, reached = baseline.time_to_reach(j1, repeats=repeats)
        aqp_med = float(np.median(aqp_ms))
        out[name] = {
            "aqp_ms_median": aqp_med,
            "aqp_j1_history": list(plan.stats.objective_history),
            "aqp_com_z_min": float(plan.com[:, 2].min()),
            "ipopt_ms_to_reach_aqp_j1": reach_ms,
            "ipopt_iterations_to_reach": reach_iter,
            "ipopt_reached_aqp_j1": reached,
            "ipopt_ms_to_converge_median": float(np.median([r.solve_ms for r in converged])),
            "ipopt_status": converged[0].status,
            "ipopt_iterations": converged[0].iterations,
            "ipopt_j1_final": converged[0].objective,
            "ipopt_com_z_min": float(converged[0].com[:, 2].min()),
            "ratio_ipopt_over_aqp": reach_ms / aqp_med,
        }
        _progress(progress, f"aqp receding K={RECEDING_K} on {name}")
        times = receding_updates(name, plan, AqpPlanner(AqpOptions(num_qps=4)),
                                 rounds=max(1, repeats // 2))
        out[name]["receding_k16_ms"] = _percentiles(times[5:])  # after JIT/setup warm-up
    return out


def bench_planner(repeats: int = 7, progress: bool = True) -> dict[str, Any]:
    """Every planner benchmark; FPP-SCA's when its module is present."""
    result: dict[str, Any] = {
        "machine": {"python": platform.python_version(), "processor": platform.machine()},
        "aqp": bench_aqp(repeats, progress),
    }
    try:
        from mcwalk.sim.bench_fpp import fpp_benchmark
    except ImportError:
        result["fpp_sca"] = None
    else:
        _progress(progress, "fpp-sca")
        result["fpp_sca"] = fpp_benchmark(repeats=max(3, repeats // 2))
    return result


def _timed_run(scenario_name: str, planner: str, record_to: Path | None) -> dict[str, Any]:
    """One closed-loop run (recorded to ``record_to`` if given); wall time of ``loop.run``."""
    from mcwalk.controller.scenario import load_run_scenario
    from mcwalk.sim.loop import ClosedLoop
    from mcwalk.sim.run_session import open_run_recorder, run_loop

    loop = ClosedLoop(load_run_scenario(scenario_name), planner)
    observer = (open_run_recorder(loop, record_to, overwrite=True)
                if record_to is not None else None)
    result = run_loop(loop, observer)
    return {"summary": result.summary, "recording_s": result.recording_s,
            "final_qpos": result.final_qpos,
            "log_bytes": record_to.stat().st_size if record_to is not None else 0}


def bench_loop(repeats: int = 1, progress: bool = True) -> dict[str, Any]:
    """Closed-loop speed and recording overhead, per scenario with a closed-loop variant.

    For each such scenario and each planner: one untimed warm-up run (JIT compilation,
    solver set-up), then ``repeats`` pairs of runs in this process, alternately without and
    with a :class:`~mcwalk.sim.run_recording.RunRecorder` (to a temporary file). Reported:
    the wall time of the loop and its split (physics, IK, MPC, other) and the realtime
    factor (medians of the unrecorded runs); the MPC's time inside its solvers (OSQP,
    Clarabel: ``mpc_solver_s``) and the realtime factor the loop would reach if that were
    all the MPC cost (``realtime_factor_solver_only``: the MPC's Python work removed, the
    rest of the loop as measured), a bound on what tuning our code can give; the
    recording overhead
    ``(wall with recorder - wall without) / wall without`` (medians); and the recorder's own
    time measured inside the recorded runs, as a fraction of their unrecorded wall time
    (the same quantity, less exposed to run-to-run noise). Runs that fall are reported as
    such (``fell``, ``fall_reason``), not skipped.

    Args:
        repeats: Pairs of timed runs per scenario and planner.
        progress: Print progress lines on stderr.
    """
    import tempfile

    from mcwalk.controller.planner import PLANNER_NAMES
    from mcwalk.controller.scenario import closed_loop_scenarios

    if repeats < 1:
        from mcwalk.errors import InputError

        raise InputError(f"--repeats must be >= 1, got {repeats}")
    out: dict[str, Any] = {
        "machine": {"python": platform.python_version(), "processor": platform.machine()},
        "repeats": repeats, "runs": {}}
    with tempfile.TemporaryDirectory(prefix="mcwalk-bench-") as tmp:
        for name in closed_loop_scenarios():
            for planner in PLANNER_NAMES:
                _progress(progress, f"loop {name} / {planner}: warm-up")
                _timed_run(name, planner, None)
                plain, recorded = [], []
                for r in range(repeats):
                    _progress(progress, f"loop {name} / {planner}: pair {r + 1}/{repeats}")
                    plain.append(_timed_run(name, planner, None))
                    recorded.append(_timed_run(name, planner, Path(tmp) / "bench.mcap"))
                wall = float(np.median([p["summary"]["wall_time_s"] for p in plain]))
                wall_rec = float(np.median([p["summary"]["wall_time_s"] for p in recorded]))
                rec_s = float(np.median([p["recording_s"] for p in recorded]))
                first = plain[0]["summary"]
                split = {k: float(np.median([p["summary"]["wall_split_s"][k] for p in plain]))
                         for k in first["wall_split_s"]}
                solver = float(np.median([p["summary"]["mpc_solver_s"] for p in plain]))
                # The wall time without the MPC's own (Python) work: what the loop would
                # take if only the solvers' time remained of the MPC.
                floor = wall - max(split["mpc"] - solver, 0.0)
                out["runs"][f"{name}/{planner}"] = {
                    "scenario": name, "planner": planner,
                    "fell": first["fell"], "fall_reason": first["fall_reason"],
                    "sim_time_s": first["sim_time_s"], "mpc_failures": first["mpc_failures"],
                    "wall_time_s": wall, "wall_split_s": split,
                    "realtime_factor": first["sim_time_s"] / wall if wall > 0 else 0.0,
                    "mpc_solver_s": solver,
                    "realtime_factor_solver_only": (first["sim_time_s"] / floor
                                                    if floor > 0 else 0.0),
                    "wall_time_recorded_s": wall_rec,
                    "recording_overhead": (wall_rec - wall) / wall if wall > 0 else 0.0,
                    "recorder_time_s": rec_s,
                    "recorder_time_fraction": rec_s / wall if wall > 0 else 0.0,
                    "log_bytes": recorded[0]["log_bytes"],
                    "same_trajectory_with_recorder": all(
                        np.array_equal(p["final_qpos"], q["final_qpos"])
                        for p, q in zip(plain, recorded, strict=True)),
                }
    return out


def format_loop_bench(result: dict[str, Any]) -> str:
    """:func:`bench_loop`'s result as a text table (``mcwalk bench loop`` without --json)."""
    header = ("run", "fell", "sim [s]", "wall [s]", "physics/IK/MPC(solver)/other [s]",
              "realtime", "recording", "solver only")
    rows = [header]
    for name, r in result.get("runs", {}).items():
        s = r["wall_split_s"]
        rows.append((
            name, "yes" if r["fell"] else "no", f"{r['sim_time_s']:.2f}",
            f"{r['wall_time_s']:.2f}",
            f"{s['physics']:.2f}/{s['ik']:.2f}/{s['mpc']:.2f}({r['mpc_solver_s']:.2f})/"
            f"{s['other']:.2f}",
            f"{r['realtime_factor']:.2f}x", f"{100.0 * r['recording_overhead']:.0f} %",
            f"{r['realtime_factor_solver_only']:.2f}x"))
    widths = [max(len(row[i]) for row in rows) for i in range(len(header))]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)).rstrip()
             for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    changed = [name for name, r in result.get("runs", {}).items()
               if not r.get("same_trajectory_with_recorder", True)]
    if changed:
        lines.append(f"the recorder changed the trajectory of: {', '.join(changed)}")
    lines.append(f"{result.get('repeats', 1)} timed pair(s) per run; realtime = simulated / "
                 "wall time; solver only = the realtime factor if the MPC cost only its")
    lines.append("solver's time (OSQP, Clarabel); --json for every field")
    return "\n".join(lines)
