"""Plots of a plan in the style of the paper's Figs. 2-4 and 6-8."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mcwalk.controller.plan_summary import PlanReport


def plot_plan(report: PlanReport, out_dir: Path, name: str) -> list[Path]:
    """Write ``<name>_xy.png`` (top view) and ``<name>_z.png`` (heights) into ``out_dir``.

    The top view shows the horizontal CoM trajectory (blue), the projected ZMP (10) (red),
    the foot rectangles of every placement and the hand contact points; the height plot
    shows the CoM height, its reference and the support surface.

    Returns:
        The paths written.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    p, hz = report.plan, report.horizon
    c = hz.contacts
    title = f"{name} — {p.stats.planner}"
    paths = []

    fig, ax = plt.subplots(figsize=(8, 4.5))
    drawn: set[tuple[int, tuple[float, ...]]] = set()
    for k in range(c.points.shape[0]):
        for contact in range(len(c.names)):
            cols = np.flatnonzero(c.contact_of_point == contact)
            if not c.active[k, cols].any():
                continue
            key = (contact, tuple(np.round(c.points[k, cols].ravel(), 4)))
            if key in drawn:
                continue
            drawn.add(key)
            pts = c.points[k, cols]
            if c.kinds[contact] == "rectangle":
                poly = np.vstack([pts[:, :2], pts[:1, :2]])
                ax.plot(poly[:, 0], poly[:, 1], color="0.4", lw=1)
            else:
                ax.plot(pts[:, 0], pts[:, 1], "s", color="purple", ms=7)
                ax.annotate(c.names[contact], pts[0, :2], textcoords="offset points",
                            xytext=(4, 4), fontsize=8, color="purple")
    ax.plot(p.com[:, 0], p.com[:, 1], "o-", color="tab:blue", ms=3, label="CoM")
    zmp = report.zmp[p.acc_defined]
    ax.plot(zmp[:, 0], zmp[:, 1], "x-", color="tab:red", ms=4, lw=0.8,
            label="projected ZMP (10)")
    ax.set_aspect("equal", adjustable="datalim")
    paths.append(_finish(plt, fig, ax, ("x [m]", "y [m]"), title,
                         out_dir / f"{name}_{p.stats.planner}_xy.png"))

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(p.times, p.com[:, 2], "o-", color="k", ms=3, label="CoM height")
    ax.plot(p.times, hz.com_reference[:, 2], "--", color="tab:red", label="reference")
    ax.plot(p.times, c.support_height, "-", color="tab:blue", lw=1, label="support surface")
    flight = ~c.active.any(axis=1)
    if flight.any():
        ax.fill_between(p.times, 0, 1, where=flight, transform=ax.get_xaxis_transform(),
                        color="orange", alpha=0.2, label="no contact")
    paths.append(_finish(plt, fig, ax, ("t [s]", "z [m]"), title,
                         out_dir / f"{name}_{p.stats.planner}_z.png"))
    return paths


def _finish(plt: Any, fig: Any, ax: Any, labels: tuple[str, str], title: str,
            path: Path) -> Path:
    """Labels, grid, legend and title of one plot; write it to ``path`` and close it."""
    ax.set_xlabel(labels[0])
    ax.set_ylabel(labels[1])
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
