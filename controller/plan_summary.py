"""What ``mcwalk plan`` reports about a plan: the JSON summary and the saved arrays.

Every plan is judged by the independent oracle of :mod:`mcwalk.controller.balance`, not by
the planner's own account.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mcwalk.controller.balance import (
    BalanceCheck,
    check_balance,
    friction_cone_margin,
    needed_contact_force,
    projected_zmp,
)
from mcwalk.controller.contact_plan import FloatArray
from mcwalk.controller.horizon import Horizon
from mcwalk.controller.plan import Plan


@dataclass(frozen=True)
class PlanReport:
    """A plan with the oracle's verdict.

    Attributes:
        plan: The plan.
        horizon: The problem it solves.
        oracle: Balance check at the instants where the plan defines an acceleration.
        zmp: Projected ZMP (10) on the support surface, in [m], shape (K+1, 3).
        cone_margin_min: Smallest friction-cone margin over active contacts (>= 0: the
            assumption behind (4) holds).
        feasible: The oracle residual is below ``tolerance`` times ``M |g|`` everywhere.
    """

    plan: Plan
    horizon: Horizon
    oracle: BalanceCheck
    zmp: FloatArray
    cone_margin_min: float
    feasible: bool


def checked_steps(plan: Plan) -> NDArray[np.bool_]:
    """The instants the oracle judges: a defined acceleration, and not FPP-SCA's ``x_0``."""
    sel = np.asarray(plan.acc_defined, dtype=bool).copy()
    sel[0] = sel[0] and plan.stats.planner == "aqp"  # FPP-SCA's x_0 state is given
    return sel


def evaluate(plan: Plan, horizon: Horizon, tolerance: float = 0.01) -> PlanReport:
    """Judge ``plan`` with the oracle (at the instants with a defined acceleration)."""
    sel = checked_steps(plan)
    c = horizon.contacts
    oracle = check_balance(plan.com[sel], plan.com_acc[sel], c.points[sel], c.active[sel],
                           horizon.mass, horizon.gravity, max_force=c.max_force)
    zmp = projected_zmp(plan.com, plan.com_acc, horizon.gravity, c.support_height)
    margin = friction_cone_margin(plan.com, c.points, c.normals, c.mu)
    cone_min = float(margin[c.active].min()) if c.active.any() else 0.0
    return PlanReport(plan=plan, horizon=horizon, oracle=oracle, zmp=zmp,
                      cone_margin_min=cone_min, feasible=oracle.balanced(tolerance))


def summary(report: PlanReport, scenario: str) -> dict[str, Any]:
    """The ``plan --json`` object of the contract (SI units)."""
    s = report.plan.stats
    return {
        "scenario": scenario,
        "planner": s.planner,
        "K": report.plan.num_steps,
        "dt": report.horizon.dt,
        "qp_solves": s.qp_solves,
        "iterations": s.iterations,
        "solve_ms": s.solve_ms,
        "objective_history": list(s.objective_history),
        "slack_history": list(s.slack_history),
        "balance_residual_max": float(report.oracle.residual.max()),
        "balance_residual_max_relative": float(report.oracle.relative().max()),
        "friction_cone_margin_min": report.cone_margin_min,
        "max_slack": s.max_slack,
        "feasible": report.feasible,
        "status": s.status,
        "hand_force": hand_forces(report),
    }


def hand_forces(report: PlanReport) -> dict[str, dict[str, float]]:
    """Each point contact's (hand's) normal force over its active instants, in [N].

    ``planned``: from the plan's multipliers (AQP's alpha-step, else the oracle's NNLS);
    ``needed``: the least force with which the planned instant is balanced
    (:func:`~mcwalk.controller.balance.needed_contact_force`). With 5 or more active
    points the multipliers are not unique, so the two differ. ``max_force_n`` is the
    contact's bound (inf, ``null`` in JSON, when it has none).
    """
    p, c = report.plan, report.horizon.contacts
    alpha = p.alpha if p.alpha is not None else report_alpha(report)
    sel = checked_steps(p)
    out: dict[str, dict[str, float]] = {}
    for index, (name, kind) in enumerate(zip(c.names, c.kinds, strict=True)):
        cols = np.flatnonzero(c.contact_of_point == index)
        if kind != "point" or cols.size != 1:
            continue
        col = int(cols[0])
        steps = np.flatnonzero(c.active[:, col] & sel)
        if steps.size == 0:
            continue
        planned, needed = [], []
        for k in steps:
            planned.append(float(alpha[k, col] * (p.com[k] - c.points[k, col])
                                 @ c.normals[k, col]))
            force = needed_contact_force(p.com[k], p.com_acc[k], c.points[k], c.active[k],
                                         np.arange(c.num_points) == col, report.horizon.mass,
                                         report.horizon.gravity)
            needed.append(float(force @ c.normals[k, col]))
        finite = [v for v in needed if np.isfinite(v)]
        out[name] = {"planned_mean_n": float(np.mean(planned)),
                     "planned_max_n": float(np.max(planned)),
                     "needed_mean_n": float(np.mean(finite)) if finite else float("nan"),
                     "needed_max_n": float(np.max(finite)) if finite else float("nan"),
                     "max_force_n": float(c.max_force[col])}
    return out


def save_npz(report: PlanReport, path: Path) -> None:
    """Write the arrays of ``plan --save`` (see the contract)."""
    p, c = report.plan, report.horizon.contacts
    alpha = p.alpha if p.alpha is not None else report_alpha(report)
    arrays: dict[str, Any] = {
        "t": p.times, "com": p.com, "com_vel": p.com_vel, "com_acc": p.com_acc,
        "contact_points": c.points, "contact_active": c.active,
        "alpha": np.where(c.active, alpha, 0.0),
        "mass": np.array(report.horizon.mass), "gravity": report.horizon.gravity,
        "zmp": report.zmp, "com_reference": report.horizon.com_reference,
        "acc_defined": p.acc_defined, "contact_names": np.array(c.names),
        "contact_of_point": c.contact_of_point,
    }
    if p.jerk is not None:
        arrays["jerk"] = p.jerk
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **arrays)


def report_alpha(report: PlanReport) -> FloatArray:
    """The oracle's multipliers spread back over all instants, shape (K+1, N)."""
    p = report.plan
    alpha = np.zeros((p.num_steps + 1, report.horizon.contacts.num_points))
    alpha[checked_steps(p)] = report.oracle.alpha
    return alpha
