"""Figures of a sweep: survival rate against push impulse, fall thresholds vs the bound.

Headless (matplotlib's Agg backend); each function writes one PNG and returns its path.
"""

from __future__ import annotations

import textwrap
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mcwalk.sim.sweep import CAPTURE_BOUND_NS, TARGET_NS, push_axis


@dataclass(frozen=True)
class Threshold:
    """The measured fall threshold of one cell.

    Attributes:
        scenario: Scenario name.
        planner: Planner name.
        direction: Push direction name.
        moment: Push moment label (``ss2@50%``).
        phase_kind: ``ds``, ``ss`` or ``braced`` (single support, a hand in contact).
        push_time_s: Start of the push, in [s].
        survived_ns: Largest impulse survived, in [N s].
        fell_ns: Smallest impulse that made it fall, in [N s] (``None``: none did).
        threshold_ns: The estimate, in [N s] (midpoint of the bracket).
        bound_ns: The capture-point bound, in [N s].
        target_ns: The issue's target, in [N s].
        probes: Number of runs of the bisection.
    """

    scenario: str
    planner: str
    direction: str
    moment: str
    phase_kind: str
    push_time_s: float
    survived_ns: float
    fell_ns: float | None
    threshold_ns: float
    bound_ns: float
    target_ns: float
    probes: int

    @property
    def fraction_of_bound(self) -> float:
        """``threshold_ns / bound_ns``."""
        return self.threshold_ns / self.bound_ns

    @property
    def meets_target(self) -> bool:
        """Whether the target impulse was survived."""
        return self.survived_ns >= self.target_ns

    def as_row(self) -> dict[str, Any]:
        """A table row (SI units)."""
        return {"scenario": self.scenario, "planner": self.planner,
                "direction": self.direction, "moment": self.moment,
                "phase_kind": self.phase_kind, "push_time_s": self.push_time_s,
                "survived_ns": self.survived_ns,
                "fell_ns": "" if self.fell_ns is None else self.fell_ns,
                "threshold_ns": self.threshold_ns, "bound_ns": self.bound_ns,
                "fraction_of_bound": round(self.fraction_of_bound, 3),
                "target_ns": self.target_ns, "meets_target": self.meets_target,
                "probes": self.probes}


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _directions(names: Sequence[str]) -> list[str]:
    order = ["lateral", "-lateral", "forward", "backward"]
    return sorted(set(names), key=lambda d: order.index(d) if d in order else len(order))


def plot_survival_from_rows(rows: Sequence[dict[str, Any]], path: Path, title: str) -> Path:
    """Survival rate against impulse, measured: the share of runs at each impulse that stood.

    One panel per direction, one line per (planner, phase kind); the capture-point bound
    and the target are drawn as vertical lines.
    """
    plt = _pyplot()
    groups: dict[tuple[str, str, str], dict[float, list[bool]]] = defaultdict(
        lambda: defaultdict(list))
    for row in rows:
        if not row.get("direction") or row.get("error"):
            continue
        key = (str(row["direction"]), str(row["planner"]), str(row["phase"])[:2])
        groups[key][float(row["impulse_ns"])].append(str(row["fell"]) not in ("True", "1"))
    directions = _directions([k[0] for k in groups])
    fig, axes = _panels(plt, len(directions))
    for ax, direction in zip(axes.flat, directions, strict=False):
        for (d, planner, kind), by_impulse in sorted(groups.items()):
            if d != direction:
                continue
            xs = sorted(by_impulse)
            ys = [np.mean(by_impulse[x]) for x in xs]
            ax.plot(xs, ys, "o-", label=f"{planner} {kind}")
        _survival_axes(ax, direction)
    return _save_survival(plt, fig, axes, title, path)


def _survival_axes(ax: Any, direction: str) -> None:
    """Bounds, title, labels and legend of one direction's survival panel."""
    _bounds(ax, direction)
    ax.set_title(direction)
    ax.set_xlabel("impulse [N s]")
    ax.set_ylim(-0.05, 1.05)
    ax.legend(fontsize=7)


def _save_survival(plt: Any, fig: Any, axes: Any, title: str, path: Path,
                   ylabel: str = "survival rate") -> Path:
    """Label each row's first panel, title the figure and save it to ``path``."""
    for row in axes:
        row[0].set_ylabel(ylabel)
    fig.suptitle(textwrap.fill(title, 130), fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_survival_from_thresholds(thresholds: Sequence[Threshold], path: Path,
                                  title: str) -> Path:
    """Survival rate against impulse, from the bisected thresholds.

    At impulse ``J`` the survival rate of a (planner, phase kind) is the share of its push
    moments whose threshold is above ``J`` (the bisection's monotonicity assumption).
    """
    plt = _pyplot()
    directions = _directions([t.direction for t in thresholds])
    fig, axes = _panels(plt, len(directions))
    for ax, direction in zip(axes.flat, directions, strict=False):
        cells: dict[tuple[str, str], list[float]] = defaultdict(list)
        tried = [0.0]
        for t in thresholds:
            if t.direction == direction:
                # A cell that survived the ceiling survives everything plotted.
                cells[(t.planner, t.phase_kind)].append(
                    np.inf if t.fell_ns is None else t.threshold_ns)
                tried.append(t.survived_ns if t.fell_ns is None else t.fell_ns)
        grid = np.linspace(0.0, max(tried), 200)
        for (planner, kind), values in sorted(cells.items()):
            rate = [(np.asarray(values) > j).mean() for j in grid]
            ax.step(grid, rate, where="post", label=f"{planner} {kind} ({len(values)} moments)")
        _survival_axes(ax, direction)
    return _save_survival(plt, fig, axes, title, path)


def plot_thresholds(thresholds: Sequence[Threshold], path: Path, title: str) -> Path:
    """Each cell's threshold as a fraction of its capture-point bound (1 = the bound).

    One panel per direction; bars per push moment and planner; the target's fraction of
    the bound is drawn per phase kind.
    """
    plt = _pyplot()
    directions = _directions([t.direction for t in thresholds])
    planners = sorted({t.planner for t in thresholds})
    fig, axes = _panels(plt, len(directions))
    width = 0.8 / max(len(planners), 1)
    for ax, direction in zip(axes.flat, directions, strict=False):
        mine = [t for t in thresholds if t.direction == direction]
        moments = list(dict.fromkeys(t.moment for t in mine))
        for i, planner in enumerate(planners):
            by_moment = {t.moment: t for t in mine if t.planner == planner}
            xs = [k + i * width for k, m in enumerate(moments) if m in by_moment]
            ys = [by_moment[m].fraction_of_bound for m in moments if m in by_moment]
            bars = ax.bar(xs, ys, width=width, label=planner)
            for bar, m in zip(bars, [m for m in moments if m in by_moment], strict=True):
                if by_moment[m].fell_ns is None:  # survived the ceiling: a lower bound
                    ax.annotate(">=", (bar.get_x() + bar.get_width() / 2, bar.get_height()),
                                ha="center", va="bottom", fontsize=7)
        kinds = {t.moment: t.phase_kind for t in mine}
        for k, moment in enumerate(moments):
            key = (kinds[moment], push_axis(direction))
            fraction = TARGET_NS[key] / CAPTURE_BOUND_NS[key]
            ax.hlines(fraction, k - 0.5 * width, k + 0.8, colors="k", linestyles="dotted")
        ax.axhline(1.0, color="grey", lw=0.8)
        ax.set_xticks([k + 0.4 - 0.5 * width for k in range(len(moments))], moments,
                      rotation=45, fontsize=7)
        ax.set_title(direction)
        ax.legend(fontsize=7)
    return _save_survival(plt, fig, axes, title, path,
                          ylabel="threshold / capture-point bound\n(dotted: target)")


def _panels(plt: Any, count: int) -> tuple[Any, Any]:
    """A figure with one panel per direction: a row of up to 2, else 2 columns."""
    cols = min(max(count, 1), 2)
    rows = (max(count, 1) + cols - 1) // cols
    return plt.subplots(rows, cols, figsize=(5.5 * cols, 3.6 * rows), squeeze=False,
                        sharey=True)


def _bounds(ax: Any, direction: str) -> None:
    axis = push_axis(direction)
    for kind, style in (("ds", "--"), ("ss", ":")):
        ax.axvline(CAPTURE_BOUND_NS[(kind, axis)], color="grey", ls=style, lw=0.8)
        ax.axvline(TARGET_NS[(kind, axis)], color="red", ls=style, lw=0.8)


def thresholds_from_csv(path: Path) -> list[Threshold]:
    """Read the ``thresholds.csv`` of a bisection sweep back into records."""
    import csv

    with path.open(newline="") as f:
        rows = list(csv.DictReader(f))
    return [Threshold(r["scenario"], r["planner"], r["direction"], r["moment"],
                      r["phase_kind"], float(r["push_time_s"]), float(r["survived_ns"]),
                      float(r["fell_ns"]) if r["fell_ns"] else None, float(r["threshold_ns"]),
                      float(r["bound_ns"]), float(r["target_ns"]), int(r["probes"]))
            for r in rows]
