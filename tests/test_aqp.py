"""AQP (Section 3) on the paper's scenarios: the must-show properties of issue 2."""

from __future__ import annotations

import numpy as np
import pytest

from mcwalk.controller.aqp import AqpOptions, AqpPlanner, accelerations, objective_j1
from mcwalk.controller.aqp_xstep import acceleration_operator
from mcwalk.controller.balance import check_balance, point_in_polygon, projected_zmp
from mcwalk.controller.horizon import Horizon
from mcwalk.controller.plan import Plan


def _solve(h: Horizon, **opts: object) -> Plan:
    return AqpPlanner(AqpOptions(**opts)).solve(h)  # type: ignore[arg-type]


def _oracle(plan: Plan, h: Horizon):  # type: ignore[no-untyped-def]
    k = h.num_steps
    c = h.contacts
    return check_balance(plan.com[:k], plan.com_acc[:k], c.points[:k], c.active[:k],
                         h.mass, h.gravity)


def test_acceleration_operator_matches_finite_differences() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(size=(11, 3))
    v0 = rng.normal(size=3)
    dt = 0.1
    acc = accelerations(x, v0, dt)
    d = acceleration_operator(10, dt)
    expected = d @ x
    expected[0] -= v0 / dt
    np.testing.assert_allclose(acc, expected, atol=1e-9)
    # (6)-(7) by hand at i = 0 and i = 3.
    np.testing.assert_allclose(acc[0], ((x[1] - x[0]) / dt - v0) / dt)
    np.testing.assert_allclose(acc[3], (x[4] - 2 * x[3] + x[2]) / dt**2)


def test_walk_j1_decreases_and_drops_1000_fold(horizons: dict[str, Horizon]) -> None:
    plan = _solve(horizons["walk"], num_qps=6)
    hist = np.array(plan.stats.objective_history)
    # Monotone to solver tolerance (OSQP eps = 1e-7 on an objective of order 1e4 N^2).
    assert np.all(np.diff(hist) <= 1e-6 * hist[0])
    assert hist[0] / hist[3] > 1000.0  # Section 3.3: "more than 1000 times smaller"


def test_walk_is_balanced_and_constraints_hold(horizons: dict[str, Horizon]) -> None:
    h = horizons["walk"]
    plan = _solve(h)
    oracle = _oracle(plan, h)
    assert oracle.relative().max() < 0.01
    assert plan.stats.feasible
    np.testing.assert_allclose(plan.com[0], h.com_position, atol=1e-6)
    np.testing.assert_allclose(plan.com[-1], h.com_final, atol=1e-6)
    np.testing.assert_allclose(plan.com_vel[0], h.com_velocity)
    k = h.num_steps
    assert np.abs(plan.com_acc[:k]).max() <= h.a_max + 1e-5
    # The recomputed J1 agrees with the planner's last history entry.
    assert objective_j1(h, plan.com, plan.alpha) <= plan.stats.objective_history[-1] + 1e-6


def test_walk_projected_zmp_inside_stance_foot(horizons: dict[str, Horizon]) -> None:
    h = horizons["walk"]
    plan = _solve(h)
    zmp = projected_zmp(plan.com, plan.com_acc, h.gravity, 0.0)
    c = h.contacts
    single = 0
    for k in range(h.num_steps):
        contacts_on = {int(c.contact_of_point[j]) for j in np.flatnonzero(c.active[k])}
        if len(contacts_on) != 1:
            continue
        single += 1
        cols = np.flatnonzero(c.contact_of_point == next(iter(contacts_on)))
        assert point_in_polygon(zmp[k, :2], c.points[k, cols, :2], margin=1e-4), k
    assert single >= 15  # three single-support phases of 7 instants


def test_walk_hand_uses_the_hand_and_sways_less(horizons: dict[str, Horizon]) -> None:
    h_walk, h_hand = horizons["walk"], horizons["walk-hand"]
    p_walk, p_hand = _solve(h_walk), _solve(h_hand)
    c = h_hand.contacts
    hand = int(np.flatnonzero(np.array(c.kinds) == "point")[0])
    hand_col = int(np.flatnonzero(c.contact_of_point == hand)[0])
    step2 = (h_hand.times >= 1.9 - 1e-9) & (h_hand.times <= 2.5 + 1e-9)
    assert (p_hand.alpha[step2, hand_col] > 0).all()
    sway_walk = np.abs(p_walk.com[step2, 1]).max()
    sway_hand = np.abs(p_hand.com[step2, 1]).max()
    assert sway_hand < 0.5 * sway_walk
    assert _oracle(p_hand, h_hand).relative().max() < 0.01


def test_jump_flight_is_ballistic_and_within_reach(horizons: dict[str, Horizon],
                                                   scenarios) -> None:  # type: ignore[no-untyped-def]
    h = horizons["jump"]
    plan = AqpPlanner(AqpOptions.from_mapping(scenarios["jump"].planner_options["aqp"])).solve(h)
    c = h.contacts
    flight = ~c.active.any(axis=1)
    assert flight.sum() == 5  # 2.0 <= t <= 2.4 s
    assert np.abs(plan.com_acc[flight] - h.gravity).max() < 1e-2
    assert (plan.alpha[flight] == 0).all()
    top = h.support_top()
    stance = ~flight
    assert (plan.com[stance, 2] - top[stance] <= 0.75 + 1e-5).all()
    assert _oracle(plan, h).relative().max() < 0.01


def test_jump_without_reach_bound_climbs(horizons: dict[str, Horizon], scenarios) -> None:  # type: ignore[no-untyped-def]
    # PAPER-NOTES: nothing in (8) holds the height; the bound is what keeps it in reach.
    from dataclasses import replace

    h = replace(horizons["jump"], max_height_above_support=None)
    plan = _solve(h, num_qps=4)
    stance = h.contacts.active.any(axis=1)
    assert (plan.com[stance, 2] - h.support_top()[stance]).max() > 0.75


def test_terminal_velocity_zero(horizons: dict[str, Horizon]) -> None:
    from dataclasses import replace

    h = horizons["walk"]
    free = _solve(h)
    assert np.linalg.norm(free.com_vel[-1]) > 0.05  # the CoM arrives still moving
    stopped = _solve(replace(h, terminal_velocity_zero=True))
    np.testing.assert_allclose(stopped.com_vel[-1], 0.0, atol=1e-6)


def test_warm_start_from_the_solution_converges_at_once(horizons: dict[str, Horizon]) -> None:
    from mcwalk.controller.plan import WarmStart

    h = horizons["walk"]
    planner = AqpPlanner()
    first = planner.solve(h)
    again = planner.solve(h, WarmStart(com=first.com, alpha=first.alpha))
    assert again.stats.objective_history[0] <= first.stats.objective_history[-1] * 1.01 + 1e-6
    np.testing.assert_allclose(again.com, first.com, atol=1e-4)


def test_stop_tolerance_ends_the_alternation_early(horizons: dict[str, Horizon]) -> None:
    # Once an alternation lowers J1 by less than the tolerance the planner stops; the plan
    # is then the one 40 QPs give, to the precision of the stop.
    h = horizons["walk"]
    full = _solve(h, num_qps=40)
    early = _solve(h, num_qps=40, stop_tolerance=1e-3)
    assert early.stats.qp_solves < 40 and early.stats.qp_solves % 2 == 0
    assert len(early.stats.objective_history) == early.stats.qp_solves
    np.testing.assert_allclose(early.com, full.com, atol=1e-4)
    assert early.stats.feasible
    xsteps = early.stats.objective_history[1::2]
    assert xsteps[-2] - xsteps[-1] <= 1e-3 * xsteps[-1]  # it stopped for the stated reason
    assert all(a - b > 1e-3 * b for a, b in zip(xsteps[:-2], xsteps[1:-1], strict=True))
    # The multipliers returned go with the returned trajectory, as without early stop.
    assert early.alpha is not None and (early.alpha >= 0).all()


def test_osqp_fast_path_equals_the_wrapper(horizons: dict[str, Horizon]) -> None:
    # The x-step calls OSQP's compiled solver directly (skipping osqp.OSQP's per-call
    # bookkeeping); its public wrapper is the fallback. Both give the same plan, bit for bit.
    h = horizons["walk-hand"]
    fast, slow = AqpPlanner(AqpOptions(num_qps=6)), AqpPlanner(AqpOptions(num_qps=6))
    fast.solve(h)
    slow.solve(h)
    assert all(x._ext is not None for x in fast._xsteps.values())
    for xstep in slow._xsteps.values():
        xstep._ext = None  # as if osqp.OSQP had no compiled solver attribute
    a, b = fast.solve(h), slow.solve(h)
    np.testing.assert_array_equal(a.com, b.com)
    assert a.stats.objective_history == b.stats.objective_history


def test_stop_tolerance_must_be_positive() -> None:
    from mcwalk.errors import InputError

    with pytest.raises(InputError, match="stop_tolerance"):
        AqpOptions(stop_tolerance=0.0)


def test_options_reject_unknown_keys() -> None:
    from mcwalk.errors import InputError

    with pytest.raises(InputError, match="num_qps"):
        AqpOptions.from_mapping({"num_qp": 3})


def test_hand_force_bound_is_respected(horizons: dict[str, Horizon]) -> None:
    from dataclasses import replace

    h = horizons["walk-hand"]
    c = h.contacts
    hand = int(np.flatnonzero(np.array(c.kinds) == "point")[0])
    col = int(np.flatnonzero(c.contact_of_point == hand)[0])
    free = _solve(h)
    force_free = free.alpha[:, col] * np.linalg.norm(c.points[:, col] - free.com, axis=1)
    bound = 0.5 * float(force_free.max())
    max_force = c.max_force.copy()
    max_force[col] = bound
    bounded = _solve(replace(h, contacts=replace(c, max_force=max_force)))
    k = h.num_steps
    force = bounded.alpha[:k, col] * np.linalg.norm(c.points[:k, col] - bounded.com[:k], axis=1)
    assert force.max() <= bound * 1.01
    assert force.max() >= 0.5 * bound  # the hand still helps
