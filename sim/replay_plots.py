"""Paper-style plots of a run log (PNG), drawn with matplotlib's object API (no pyplot state).

``com_xy.png``: the horizontal CoM path, measured and referenced, with the ZMP and the
contact footprints (the paper's top views); ``com_z.png``: CoM height over time;
``contact_forces.png``: per contact, planned and measured force magnitude (a hand's also
the least force its planned CoM needs);
``mpc_solve_ms.png``: MPC solve time per update, failures marked; ``balance.png``: |dL/dt|
and the balance oracle's residual.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Polygon

from mcwalk.sim import log_topics as topics
from mcwalk.sim.log_reader import LogData, TopicData

DPI = 150


def footprints(contacts: TopicData) -> list[np.ndarray]:
    """The distinct contact polygons of a ``/contacts`` stream, (M, 3) each, in world [m].

    Polygons equal to within a millimetre are one footprint.
    """
    seen: dict[tuple[float, ...], np.ndarray] = {}
    for msg in contacts.messages:
        for contact in msg.get("contacts", []):
            polygon = contact.get("polygon")
            if polygon:
                vertices = np.asarray(polygon, dtype=float).reshape(-1, 3)
                seen.setdefault(tuple(np.round(vertices, 3).ravel()), vertices)
    return list(seen.values())


def _force_series(contacts: TopicData, key: str) -> dict[str, np.ndarray]:
    """Contact name -> |force| [N] over the stream (NaN where the contact is absent)."""
    names: list[str] = []
    for msg in contacts.messages:
        for c in msg.get("contacts", []):
            if c["name"] not in names:
                names.append(c["name"])
    series = {name: np.full(len(contacts), np.nan) for name in names}
    for i, msg in enumerate(contacts.messages):
        for c in msg.get("contacts", []):
            f = c.get(key)  # ``needed_force``: hands only, and not in older logs
            if f is not None:
                series[c["name"]][i] = float(np.linalg.norm([f["x"], f["y"], f["z"]]))
    return series


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    return path


def _no_data(ax: Axes, what: str) -> None:
    ax.text(0.5, 0.5, f"no {what} in this log", ha="center", va="center",
            transform=ax.transAxes)


def plot_com_xy(log: LogData, path: Path) -> Path:
    """Top view: CoM (measured, reference), ZMP and contact footprints, in world [m]."""
    fig = Figure(figsize=(7.0, 4.0))
    ax = fig.add_subplot()
    for vertices in footprints(log.topic(topics.CONTACTS)):
        ax.add_patch(Polygon(vertices[:, :2], closed=True, fill=True, alpha=0.25,
                             facecolor="tab:green", edgecolor="tab:green"))
    for topic, style, label in ((topics.COM_REFERENCE, "--", "CoM reference"),
                                (topics.COM_MEASURED, "-", "CoM measured"),
                                (topics.ZMP, ":", "ZMP")):
        xyz = log.topic(topic).vectors("position")
        if len(xyz):
            ax.plot(xyz[:, 0], xyz[:, 1], style, label=label)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize="small")
    ax.set_title("Horizontal CoM, ZMP and contacts")
    return _save(fig, path)


def plot_com_z(log: LogData, path: Path) -> Path:
    """CoM height over time, in [m]."""
    fig = Figure(figsize=(7.0, 3.0))
    ax = fig.add_subplot()
    for topic, style, label in ((topics.COM_REFERENCE, "--", "reference"),
                                (topics.COM_MEASURED, "-", "measured")):
        data = log.topic(topic)
        if len(data):
            ax.plot(data.times, data.vectors("position")[:, 2], style, label=label)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("CoM z [m]")
    ax.legend(loc="best", fontsize="small")
    return _save(fig, path)


def plot_contact_forces(log: LogData, path: Path) -> Path:
    """Per contact: planned (dashed) and measured (solid) force magnitude, in [N].

    A hand also gets the least force its planned CoM needs (dotted), where the log has it.
    """
    contacts = log.topic(topics.CONTACTS)
    planned = _force_series(contacts, "planned_force")
    measured = _force_series(contacts, "measured_force")
    needed = _force_series(contacts, "needed_force")
    rows = max(1, len(planned))
    fig = Figure(figsize=(7.0, 1.6 * rows + 0.6))
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    if not planned:
        _no_data(axes[0], "/contacts")
    for ax, name in zip(axes, planned, strict=False):
        ax.plot(contacts.times, planned[name], "--", label="planned")
        ax.plot(contacts.times, measured[name], "-", label="measured")
        if np.isfinite(needed.get(name, np.full(1, np.nan))).any():
            ax.plot(contacts.times, needed[name], ":", label="needed by the plan")
            ax.legend(loc="upper right", fontsize="small")
        ax.set_ylabel(f"{name}\n|f| [N]")
    axes[0].legend(loc="upper right", fontsize="small")
    axes[-1].set_xlabel("t [s]")
    return _save(fig, path)


def plot_mpc_solve_ms(log: LogData, path: Path) -> Path:
    """MPC solve time per update, in [ms]; failed updates as red crosses."""
    mpc = log.topic(topics.MPC)
    fig = Figure(figsize=(7.0, 3.0))
    ax = fig.add_subplot()
    if len(mpc):
        solve_ms = mpc.values("solve_ms")
        failed = np.array([m.get("status") != "solved" for m in mpc.messages])
        ax.plot(mpc.times, solve_ms, ".-", markersize=3, label="solve time")
        if failed.any():
            ax.plot(mpc.times[failed], solve_ms[failed], "rx", label="failed")
        ax.legend(loc="best", fontsize="small")
    else:
        _no_data(ax, "/mpc")
    ax.set_xlabel("t [s]")
    ax.set_ylabel("MPC solve [ms]")
    return _save(fig, path)


def plot_balance(log: LogData, path: Path) -> Path:
    """|dL/dt| about the CoM [N m] and the balance oracle residual [N]."""
    balance = log.topic(topics.BALANCE)
    fig = Figure(figsize=(7.0, 3.6))
    top, bottom = fig.subplots(2, 1, sharex=True)
    top.plot(balance.times, balance.values("angular_momentum_rate_norm"))
    top.set_ylabel("|dL/dt| [N m]")
    bottom.plot(balance.times, balance.values("oracle_residual"))
    bottom.set_ylabel("oracle residual [N]")
    bottom.set_xlabel("t [s]")
    return _save(fig, path)


def plot_log(log: LogData, out_dir: str | Path) -> list[Path]:
    """Write every plot of a log into ``out_dir`` (created if needed).

    Args:
        log: A log read by :func:`mcwalk.sim.log_reader.read_log`.
        out_dir: Directory for the PNG files.

    Returns:
        The paths written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [
        plot_com_xy(log, out / "com_xy.png"),
        plot_com_z(log, out / "com_z.png"),
        plot_contact_forces(log, out / "contact_forces.png"),
        plot_mpc_solve_ms(log, out / "mpc_solve_ms.png"),
        plot_balance(log, out / "balance.png"),
    ]
