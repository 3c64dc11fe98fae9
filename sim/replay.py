"""Replay of a run log: the ``run --json`` summary recomputed from the log alone.

What the raw topics determine is recomputed (fell and its reason from ``/status``, MPC and
IK solve-time percentiles from ``/mpc`` and ``/ik``, CoM tracking from ``/com/measured``
against ``/com/plan``, the angular-momentum-rate peak from ``/balance``, the simulated
time); what needs knowledge the log does not carry (wall time, targets, joint limits) is
taken from the ``/summary`` record the loop writes last, and is ``None`` if the run never
got there (a truncated log). The plots and the video are in :mod:`mcwalk.sim.replay_plots`
and :mod:`mcwalk.sim.replay_video`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mcwalk.sim import log_topics as topics
from mcwalk.sim.log_reader import LogData, TopicData

SUMMARY_ONLY_FIELDS = ("wall_time_s", "final_com_error_m", "final_foot_error_m",
                       "peak_torque_ratio", "peak_velocity_ratio")
"""``run --json`` fields that the raw topics cannot give; read from ``/summary``."""


def percentiles_ms(samples: np.ndarray) -> dict[str, float] | None:
    """``{p50, p99, max}`` of solve times in [ms], ignoring NaN; ``None`` if there are none."""
    finite = samples[np.isfinite(samples)]
    if finite.size == 0:
        return None
    p50, p99 = np.percentile(finite, [50.0, 99.0])
    return {"p50": float(p50), "p99": float(p99), "max": float(finite.max())}


def com_tracking_errors(measured: TopicData, plans: TopicData) -> np.ndarray:
    """Distance from each measured CoM to the current plan's CoM at that instant, in [m].

    The current plan at time ``t`` is the last ``/com/plan`` logged at or before ``t``,
    linearly interpolated at ``t``; samples before the first plan or past the end of their
    plan's horizon are left out.

    Args:
        measured: ``/com/measured`` messages.
        plans: ``/com/plan`` messages.

    Returns:
        The errors, shape (m,) with m <= the number of measured samples.
    """
    if not len(measured) or not len(plans):
        return np.zeros(0)
    t_measured = measured.times
    com = measured.vectors("position")
    which = np.searchsorted(plans.times, t_measured, side="right") - 1
    errors = []
    for j in np.unique(which[which >= 0]):
        plan = plans.messages[j]
        times = np.asarray(plan["times"], dtype=float)
        positions = np.asarray(plan["positions"], dtype=float)
        mask = (which == j) & (t_measured >= times[0]) & (t_measured <= times[-1])
        if not mask.any():
            continue
        reference = np.column_stack(
            [np.interp(t_measured[mask], times, positions[:, i]) for i in range(3)])
        errors.append(np.linalg.norm(com[mask] - reference, axis=1))
    return np.concatenate(errors) if errors else np.zeros(0)


def _seed(value: Any) -> Any:
    if isinstance(value, str) and value.lstrip("-").isdigit():
        return int(value)
    return value


def summarize(log: LogData) -> dict[str, Any]:
    """The ``run --json`` fields of the contract, recomputed from a log.

    Args:
        log: A log read by :func:`mcwalk.sim.log_reader.read_log`.

    Returns:
        The contract's fields (``None`` where the log cannot tell), plus ``truncated``,
        ``recovered_messages``, ``bytes_read``, ``file_size`` and ``from_summary`` (the
        fields that came from the ``/summary`` record rather than from raw topics).
    """
    final = log.topic(topics.SUMMARY)
    recorded: dict[str, Any] = dict(final.messages[-1]) if len(final) else {}
    from_summary: list[str] = []

    def take(key: str, fallback: Any = None) -> Any:
        if key in recorded:
            from_summary.append(key)
            return recorded[key]
        return fallback

    status = log.topic(topics.STATUS)
    if len(status):
        fell, fall_reason = bool(status.messages[-1]["fell"]), status.messages[-1]["reason"]
    else:
        fell, fall_reason = take("fell"), take("fall_reason")
    qpos = log.topic(topics.QPOS)
    sim_time_s = float(qpos.times[-1]) if len(qpos) else log.end_time_s
    wall_time_s = take("wall_time_s")
    mpc = log.topic(topics.MPC)
    statuses = [m.get("status") for m in mpc.messages]
    tracking = com_tracking_errors(log.topic(topics.COM_MEASURED), log.topic(topics.COM_PLAN))
    momentum_rate = log.topic(topics.BALANCE).values("angular_momentum_rate_norm")
    finite_rate = momentum_rate[np.isfinite(momentum_rate)]
    summary: dict[str, Any] = {
        "scenario": log.run.get("scenario", recorded.get("scenario")),
        "planner": log.run.get("planner", recorded.get("planner")),
        "seed": _seed(log.run.get("seed", recorded.get("seed"))),
        "fell": fell,
        "fall_reason": fall_reason,
        "sim_time_s": sim_time_s,
        "wall_time_s": wall_time_s,
        "realtime_factor": (sim_time_s / wall_time_s if isinstance(wall_time_s, int | float)
                            and wall_time_s > 0 else None),
        "mpc_updates": len(mpc),
        "mpc_failures": sum(1 for s in statuses if s != "solved"),
        "mpc_solve_ms": percentiles_ms(mpc.values("solve_ms")),
        "ik_solve_ms": percentiles_ms(log.topic(topics.IK).values("solve_ms")),
        "com_tracking_rmse_m": (float(np.sqrt(np.mean(tracking**2))) if tracking.size
                                else take("com_tracking_rmse_m")),
        "final_com_error_m": take("final_com_error_m"),
        "final_foot_error_m": take("final_foot_error_m"),
        "max_angular_momentum_rate": (float(finite_rate.max()) if finite_rate.size
                                      else take("max_angular_momentum_rate")),
        "peak_torque_ratio": take("peak_torque_ratio"),
        "peak_velocity_ratio": take("peak_velocity_ratio"),
        "log": str(log.path),
        "truncated": log.truncated,
        "recovered_messages": log.recovered_messages,
        "bytes_read": log.bytes_read,
        "file_size": log.file_size,
    }
    summary["from_summary"] = sorted(set(from_summary))
    return summary
