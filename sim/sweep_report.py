"""Markdown tables of a sweep's CSV files (for the README), and its plots redrawn.

``python -m mcwalk.sim.sweep_report DIR`` prints the tables of ``DIR/thresholds.csv``
(a ``--bisect`` sweep) or ``DIR/runs.csv`` (any other; for an ``--impulses`` grid also the
survivals per phase and impulse), and redraws the plots.
"""

from __future__ import annotations

import sys
from collections import defaultdict
from pathlib import Path

from mcwalk.sim.sweep import read_table
from mcwalk.sim.sweep_plots import (
    Threshold,
    plot_survival_from_thresholds,
    plot_thresholds,
    thresholds_from_csv,
)


def threshold_table(thresholds: list[Threshold]) -> str:
    """One row per (direction, moment), one column per planner.

    A cell is ``threshold N s (fraction of the bound) ok|MISSED``; ``>=`` when the robot
    survived the largest impulse tried.
    """
    planners = sorted({t.planner for t in thresholds})
    cells: dict[tuple[str, str], dict[str, Threshold]] = defaultdict(dict)
    for t in thresholds:
        cells[(t.direction, t.moment)][t.planner] = t
    head = "| direction | moment | bound / target [N s] | " + " | ".join(planners) + " |"
    lines = [head, "|" + "---|" * (3 + len(planners))]
    for (direction, moment), by_planner in cells.items():
        any_t = next(iter(by_planner.values()))
        row = [direction, moment, f"{any_t.bound_ns:g} / {any_t.target_ns:g}"]
        for planner in planners:
            found = by_planner.get(planner)
            if found is None:
                row.append("-")
                continue
            t = found
            ge = ">=" if t.fell_ns is None else ""
            short = t.target_ns - t.threshold_ns
            verdict = "ok" if t.meets_target else f"**missed by {short:.1f}**"
            row.append(f"{ge}{t.threshold_ns:.1f} ({t.fraction_of_bound:.2f}) {verdict}")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines)


def condition_table(rows: list[dict[str, str]]) -> str:
    """Falls per (condition, planner), with distinct seeds and the worst final errors.

    A run that did not start (its first MPC update failed: the ``error`` column) is
    counted apart from the falls; the final errors are over the runs that ran.
    """
    groups: dict[tuple[str, str], list[dict[str, str]]] = defaultdict(list)
    for r in rows:
        groups[(r["condition"], r["planner"])].append(r)
    lines = ["| condition | planner | falls / runs | did not start | seeds | worst final CoM "
             "error [cm] | worst final foot error [cm] | first fall |",
             "|---|---|---|---|---|---|---|---|"]
    for (condition, planner), group in groups.items():
        falls = [r for r in group if r["fell"] == "True"]
        ran = [r for r in group if not r["error"]]
        com = max((float(r["final_com_error_m"]) for r in ran), default=float("nan")) * 100
        foot = max((float(r["final_foot_error_m"]) for r in ran), default=float("nan")) * 100
        first = (f"{falls[0]['fall_reason']} at {float(falls[0]['sim_time_s']):.2f} s"
                 if falls else "-")
        lines.append(f"| {condition} | {planner} | {len(falls)} / {len(group)} | "
                     f"{len(group) - len(ran)} | {len({r['seed'] for r in group})} | "
                     f"{com:.1f} | {foot:.1f} | {first} |")
    return "\n".join(lines)


def grid_table(rows: list[dict[str, str]]) -> str:
    """Survived / runs per (planner, direction, phase), one column per impulse.

    The rows of an ``--impulses`` sweep: each cell counts the push moments of that phase.
    """
    impulses = sorted({float(r["impulse_ns"]) for r in rows})
    cells: dict[tuple[str, str, str], dict[float, list[bool]]] = defaultdict(
        lambda: defaultdict(list))
    for r in rows:
        key = (r["planner"], r["direction"], r["phase"])
        cells[key][float(r["impulse_ns"])].append(r["fell"] != "True" and not r["error"])
    head = "| planner | direction | phase | " + " | ".join(f"{j:g} N s" for j in impulses) + " |"
    lines = [head, "|" + "---|" * (3 + len(impulses))]
    for (planner, direction, phase), by_impulse in cells.items():
        counts = [f"{sum(by_impulse[j])}/{len(by_impulse[j])}" for j in impulses]
        lines.append(f"| {planner} | {direction} | {phase} | " + " | ".join(counts) + " |")
    return "\n".join(lines)


def main(directory: str) -> int:
    """Print the tables of a sweep directory and redraw its threshold plots."""
    out = Path(directory)
    if (out / "thresholds.csv").exists():
        records = thresholds_from_csv(out / "thresholds.csv")
        print(threshold_table(records))
        title = f"fall thresholds ({out.name})"
        plot_survival_from_thresholds(records, out / "survival.png", title)
        plot_thresholds(records, out / "thresholds.png", title)
    else:
        rows = read_table(out / "runs.csv")
        print(condition_table(rows))
        if any(r.get("impulse_ns") for r in rows):
            print()
            print(grid_table([r for r in rows if r.get("impulse_ns")]))
    return 0


if __name__ == "__main__":
    if len(sys.argv) != 2 or sys.argv[1].startswith("-"):
        print("usage: python -m mcwalk.sim.sweep_report DIR  (a `mcwalk sweep --out` folder)",
              file=sys.stderr)
        sys.exit(2)
    sys.exit(main(sys.argv[1]))
