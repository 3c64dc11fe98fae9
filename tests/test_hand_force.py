"""A hand's force: FPP-SCA's bound on it, the least force a plan needs, their reports."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mcwalk.controller.aqp import AqpPlanner
from mcwalk.controller.balance import (
    check_balance,
    least_contact_force,
    needed_contact_force,
)
from mcwalk.controller.fpp_sca import FppScaOptions, FppScaPlanner
from mcwalk.controller.fpp_sca_balance import (
    horizon_facets,
    quadratic_forms,
    restrict,
    restriction_value,
    triple_products,
)
from mcwalk.controller.horizon import Horizon, full_horizon
from mcwalk.controller.plan import Plan
from mcwalk.controller.scenario import load_scenario

G = np.array([0.0, 0.0, -9.81])


def _bounded(horizon: Horizon, force: float) -> tuple[Horizon, int]:
    """``horizon`` with its hand (the point contact) bounded at ``force`` [N]; its column."""
    c = horizon.contacts
    hand = int(np.flatnonzero(np.array(c.kinds) == "point")[0])
    col = int(np.flatnonzero(c.contact_of_point == hand)[0])
    max_force = c.max_force.copy()
    max_force[col] = force
    return replace(horizon, contacts=replace(c, max_force=max_force)), col


def _hand_force(horizon: Horizon, col: int, com: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    return alpha[:, col] * np.linalg.norm(horizon.contacts.points[:, col] - com, axis=1)


@pytest.fixture(scope="module")
def walk_hand() -> Horizon:
    return full_horizon(load_scenario("walk-hand"))


def _hand_steps(horizon: Horizon, col: int) -> np.ndarray:
    return np.flatnonzero(horizon.contacts.active[:, col])


def test_bounded_facets_describe_the_bounded_cone_exactly(walk_hand: Horizon) -> None:
    """At a step with a foot (or two) and the hand, ``M (g - a)`` meets every facet
    (plain and moved out) exactly when the bounded NNLS balances it."""
    horizon, col = _bounded(walk_hand, 30.0)
    c = horizon.contacts
    rng = np.random.default_rng(7)
    checked = {"inside": 0, "outside": 0}
    facets = horizon_facets(horizon, horizon.com_reference, "all")
    assert facets.bound_accel is not None
    for step in _hand_steps(horizon, col)[::2]:
        rows = facets.step == step
        assert (facets.bound_accel[rows] > 0).any()  # the step has moved-out facets
        p = np.tile(horizon.com_reference[step], (int(rows.sum()), 1))
        gain = replace(facets, step=facets.step[rows], point_a=facets.point_a[rows],
                       point_b=facets.point_b[rows], bound_point=facets.bound_point[rows],
                       bound_accel=facets.bound_accel[rows]).bound_gain(p)
        assert gain is not None
        scale = np.linalg.norm(np.cross(facets.point_a[rows] - p, facets.point_b[rows] - p),
                               axis=1)
        for _ in range(300):
            a = rng.normal(0.0, 3.0, 3)
            value = triple_products(facets.point_a[rows], facets.point_b[rows], p,
                                    np.tile(a, (p.shape[0], 1)), G,
                                    facets.bound_point[rows], gain) / scale
            if np.abs(value).min() < 1e-3:
                continue  # on a facet: either answer is right to rounding
            residual = check_balance(horizon.com_reference[step:step + 1], a[None],
                                     c.points[step:step + 1], c.active[step:step + 1],
                                     horizon.mass, G, max_force=c.max_force).residual[0]
            inside = bool(value.min() > 0)
            assert inside == (residual < 1e-6 * horizon.mass), (step, a, value.min(), residual)
            checked["inside" if inside else "outside"] += 1
    # Both answers occur, so the comparison decides something.
    assert checked["inside"] > 50 and checked["outside"] > 50, checked


def test_bounded_form_and_restriction_match_the_bounded_triple_product(
        walk_hand: Horizon) -> None:
    horizon, _ = _bounded(walk_hand, 30.0)
    facets = horizon_facets(horizon, horizon.com_reference, "all")
    assert facets.bound_point is not None and facets.bound_accel is not None
    bounded = facets.bound_accel > 0
    a_pts, b_pts = facets.point_a[bounded], facets.point_b[bounded]
    hand = facets.bound_point[bounded]
    rng = np.random.default_rng(3)
    num = a_pts.shape[0]
    z = np.hstack([horizon.com_reference[facets.step[bounded]] + rng.normal(0, 0.02, (num, 3)),
                   rng.normal(0, 1.0, (num, 3))])
    gain = rng.uniform(0.5, 3.0, num)
    forms = quadratic_forms(a_pts, b_pts, G, hand, gain)
    plain = quadratic_forms(a_pts, b_pts, G)
    np.testing.assert_array_equal(forms.quad, plain.quad)  # the bound's term is affine

    def tau(u: np.ndarray) -> np.ndarray:
        return triple_products(a_pts, b_pts, u[:, :3], u[:, 3:], G, hand, gain)

    value = np.einsum("fi,fij,fj->f", z, forms.quad, z) + np.sum(forms.lin * z, 1) - forms.rhs
    np.testing.assert_allclose(value, -tau(z), atol=1e-11)
    assert np.abs(tau(z) - triple_products(a_pts, b_pts, z[:, :3], z[:, 3:], G)).min() > 1e-6
    scale = np.linalg.norm(np.cross(a_pts - z[:, :3], b_pts - z[:, :3]), axis=1)
    restriction = restrict(forms, z, scale)
    np.testing.assert_allclose(restriction_value(restriction, z), -tau(z) / scale, atol=1e-11)
    for _ in range(200):  # the restriction stays inside the bounded constraint
        u = z + np.hstack([rng.normal(0, 0.1, (num, 3)), rng.normal(0, 2.0, (num, 3))])
        assert np.all(tau(u)[restriction_value(restriction, u) <= 0.0] >= -1e-12)


def test_fpp_sca_plan_keeps_the_hand_within_its_bound(walk_hand: Horizon) -> None:
    options = FppScaOptions(generators="all")
    free = FppScaPlanner(options).solve(walk_hand)
    bound = 10.0  # [N]; the free plan needs about 30 N of the hand at least (below)
    horizon, col = _bounded(walk_hand, bound)
    steps = _hand_steps(walk_hand, col)
    plan = FppScaPlanner(options).solve(horizon)
    assert plan.stats.feasible and plan.stats.max_slack < 1e-6
    force = _hand_force(horizon, col, plan.com, plan.alpha)[steps]
    assert force.max() <= bound * (1 + 1e-6)
    # An independent check: the plan is balanced with the hand bounded.
    check = check_balance(plan.com, plan.com_acc, horizon.contacts.points,
                          horizon.contacts.active, horizon.mass, G,
                          max_force=horizon.contacts.max_force)
    assert check.residual[1:].max() <= 0.01 * check.weight
    # The bound changed the plan: the free plan is not balanced with the hand bounded.
    unbounded = check_balance(free.com, free.com_acc, horizon.contacts.points,
                              horizon.contacts.active, horizon.mass, G,
                              max_force=horizon.contacts.max_force)
    assert unbounded.residual[1:].max() > 0.01 * unbounded.weight


def test_least_contact_force_is_where_the_bounded_oracle_starts_to_balance(
        walk_hand: Horizon) -> None:
    """Below the least force the bounded NNLS leaves a residual, at it none; the plans'
    own multipliers may give the hand more (they are not unique with 5 or more points)."""
    _, col = _bounded(walk_hand, 1.0)
    c = walk_hand.contacts
    more_than_needed = 0
    for planner in (FppScaPlanner(FppScaOptions(generators="all")), AqpPlanner()):
        plan = planner.solve(walk_hand)
        for k in _hand_steps(walk_hand, col):
            if k >= walk_hand.num_steps:
                continue  # AQP's last instant has no acceleration
            others = c.points[k][c.active[k] & (np.arange(c.points.shape[1]) != col)]
            least = least_contact_force(plan.com[k], plan.com_acc[k], others,
                                        c.points[k, col], walk_hand.mass, G)
            assert least > 1.0  # the hand is needed here (the CoM beside the stance foot)

            def residual(bound: float, k: int = k, plan: Plan = plan) -> float:
                max_force = c.max_force.copy()
                max_force[col] = bound
                return float(check_balance(plan.com[k:k + 1], plan.com_acc[k:k + 1],
                                           c.points[k:k + 1], c.active[k:k + 1],
                                           walk_hand.mass, G, max_force=max_force
                                           ).residual[0])

            assert residual(least * (1 + 1e-6)) < 1e-6
            assert residual(least - 0.5) > 0.1
            chosen = _hand_force(walk_hand, col, plan.com, plan.alpha)[k]
            assert chosen >= least * (1 - 1e-6)
            more_than_needed += int(chosen > least + 1.0)
    assert more_than_needed > 0  # the multipliers' pick is not the least force


def test_least_contact_force_is_nan_where_nothing_balances_and_zero_where_unneeded() -> None:
    feet = np.array([[0.1, 0.05, 0.0], [-0.1, 0.05, 0.0], [-0.1, -0.05, 0.0],
                     [0.1, -0.05, 0.0]])
    hand = np.array([0.0, -0.5, 0.9])
    over = least_contact_force(np.array([0.0, 0.0, 0.6]), np.zeros(3), feet, hand, 30.0, G)
    assert over == 0.0  # the CoM over the foot: no hand force needed
    # Far beside the foot on the hand's side, the hand's push (away from it) balances...
    beside = least_contact_force(np.array([0.0, -0.2, 0.6]), np.zeros(3), feet, hand,
                                 30.0, G)
    assert beside > 0.0
    # Its component along the wall's normal (+y): the force on the robot points from the
    # hand to the CoM.
    com = np.array([0.0, -0.2, 0.6])
    points = np.vstack([feet, hand])
    own = np.arange(5) == 4
    along = float(needed_contact_force(com, np.zeros(3), points, np.ones(5, dtype=bool), own,
                                       30.0, G) @ np.array([0.0, 1.0, 0.0]))
    unit = (com - hand) / np.linalg.norm(com - hand)
    assert along == pytest.approx(beside * unit[1]) and along > 0.0
    # ... but not on the other side: pushing away from the hand only makes it worse.
    assert np.isnan(least_contact_force(np.array([0.0, 0.3, 0.6]), np.zeros(3), feet, hand,
                                        30.0, G))


def test_plan_summary_reports_the_hands_planned_and_needed_forces(
        walk_hand: Horizon) -> None:
    from mcwalk.controller.plan_summary import evaluate, hand_forces

    plan = AqpPlanner().solve(walk_hand)
    hands = hand_forces(evaluate(plan, walk_hand))
    assert list(hands) == ["right_hand"]
    hand = hands["right_hand"]
    # Measured: 91 N from AQP's multipliers, 28 N needed by its CoM.
    assert 10.0 < hand["needed_mean_n"] < hand["planned_mean_n"] - 10.0
    assert hand["needed_max_n"] <= hand["planned_max_n"] and hand["max_force_n"] == np.inf
    bounded, _ = _bounded(walk_hand, 40.0)
    capped = hand_forces(evaluate(AqpPlanner().solve(bounded), bounded))["right_hand"]
    assert capped["planned_max_n"] <= 40.0 + 1e-6 and capped["max_force_n"] == 40.0
    assert hand_forces(evaluate(AqpPlanner().solve(full_horizon(load_scenario("walk"))),
                                full_horizon(load_scenario("walk")))) == {}
