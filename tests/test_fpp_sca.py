"""The FPP-SCA planner (Section 4) on the built-in scenarios, judged by the oracle."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mcwalk.controller.balance import check_balance, point_in_polygon, projected_zmp
from mcwalk.controller.fpp_sca import FppScaOptions, FppScaPlanner
from mcwalk.controller.horizon import Horizon, full_horizon
from mcwalk.controller.plan import Plan, WarmStart
from mcwalk.controller.planner import make_planner
from mcwalk.controller.scenario import load_scenario
from mcwalk.errors import InfeasibleError, InputError, SolverError

DATA = Path(__file__).parent / "data"
PAPER_SCENARIOS = ("walk", "walk-hand", "stairs-hand")


@pytest.fixture(scope="module")
def plans() -> dict[str, tuple[Horizon, Plan]]:
    out = {}
    for name in (*PAPER_SCENARIOS, str(DATA / "walk-hand-z075.toml")):
        horizon = full_horizon(load_scenario(name))
        out[name] = (horizon, make_planner("fpp-sca").solve(horizon))
    return out


@pytest.mark.parametrize("name", PAPER_SCENARIOS)
def test_balanced_within_five_successions(plans: dict[str, tuple[Horizon, Plan]],
                                          name: str) -> None:
    horizon, plan = plans[name]
    stats = plan.stats
    assert stats.planner == "fpp-sca" and stats.feasible
    assert 1 <= stats.qp_solves <= 5
    assert len(stats.objective_history) == len(stats.slack_history) == stats.qp_solves
    assert stats.iterations > stats.qp_solves
    assert 0.0 <= stats.max_slack < 1e-6  # the l1 penalty drives the slack to zero
    check = check_balance(plan.com, plan.com_acc, horizon.contacts.points,
                          horizon.contacts.active, horizon.mass, horizon.gravity)
    assert np.all(check.residual[1:] < 0.01 * check.weight)
    assert plan.com.shape == plan.com_vel.shape == plan.com_acc.shape == (46, 3)
    assert plan.jerk is not None and plan.jerk.shape == (45, 3)
    np.testing.assert_allclose(plan.com[0], horizon.com_position)
    # The plan's states follow the constant-jerk dynamics (exact discretization).
    dt = horizon.dt
    predicted = (plan.com[:-1] + dt * plan.com_vel[:-1] + dt**2 / 2 * plan.com_acc[:-1]
                 + dt**3 / 6 * plan.jerk)
    np.testing.assert_allclose(plan.com[1:], predicted, atol=1e-7)
    # J2 decreases from succession to succession (up to the solver's tolerance).
    history = np.array(stats.objective_history)
    assert np.all(np.diff(history) <= 1e-6 * history[0])


def test_walk_projected_zmp_in_stance_foot(plans: dict[str, tuple[Horizon, Plan]]) -> None:
    horizon, plan = plans["walk"]
    zmp = projected_zmp(plan.com, plan.com_acc, horizon.gravity, 0.0)
    contacts = horizon.contacts
    single = 0
    for i in range(1, horizon.num_steps + 1):
        feet = np.unique(contacts.contact_of_point[contacts.active[i]])
        if feet.size != 1:
            continue
        single += 1
        vertices = contacts.points[i, contacts.contact_of_point == feet[0]]
        assert point_in_polygon(zmp[i, :2], vertices[:, :2], margin=1e-5), i
    assert single >= 15


def test_height_converges_from_075_to_reference(
        plans: dict[str, tuple[Horizon, Plan]]) -> None:
    """Fig. 7: starting at z0 = 0.75 m, the CoM settles at the 0.6 m reference height."""
    horizon, plan = plans[str(DATA / "walk-hand-z075.toml")]
    z = plan.com[:, 2]
    assert z[0] == pytest.approx(0.75)
    assert plan.stats.feasible and plan.stats.qp_solves <= 5
    assert abs(z[15] - 0.6) < 0.01  # within 1.5 s
    assert np.all(np.abs(z[15:] - 0.6) < 0.01)
    assert np.all(np.diff(z[:8]) < 0)  # it goes down, not around


def test_stairs_track_06_above_the_steps(plans: dict[str, tuple[Horizon, Plan]]) -> None:
    """Fig. 8: the CoM tracks 0.6 m above the step surface while climbing 0.3 m."""
    horizon, plan = plans["stairs-hand"]
    above = plan.com[:, 2] - horizon.contacts.support_height
    assert np.all(np.abs(above - 0.6) < 0.05)
    assert np.sqrt(np.mean((above - 0.6) ** 2)) < 0.025
    assert plan.com[-1, 2] == pytest.approx(0.9, abs=0.01)


def test_squared_slack_leaves_a_residue_l1_does_not() -> None:
    horizon = full_horizon(load_scenario("walk"))
    squared = FppScaPlanner(FppScaOptions(slack_penalty="squared")).solve(horizon)
    exact = FppScaPlanner(FppScaOptions(slack_penalty="l1")).solve(horizon)
    assert exact.stats.max_slack < 1e-9 < squared.stats.max_slack < 1e-4
    assert squared.stats.extra["balance_residual_max_rel"] < 0.01


def test_warm_start_from_own_solution_converges_at_once(
        plans: dict[str, tuple[Horizon, Plan]]) -> None:
    horizon, plan = plans["walk-hand"]
    again = make_planner("fpp-sca").solve(horizon, WarmStart(jerk=plan.jerk))
    assert again.stats.qp_solves == 2
    assert again.stats.objective_history[-1] == pytest.approx(
        plan.stats.objective_history[-1], rel=1e-3)


def test_jump_flight_is_ballistic() -> None:
    horizon = full_horizon(load_scenario("jump"))
    plan = make_planner("fpp-sca").solve(horizon)
    flight = ~horizon.contacts.active.any(axis=1)
    assert flight.sum() >= 4
    np.testing.assert_allclose(plan.com_acc[flight], np.tile(horizon.gravity, (flight.sum(), 1)),
                               atol=1e-6)
    assert plan.stats.feasible


def test_unreachable_acceleration_bound_is_infeasible() -> None:
    """a_max = 0.05 m/s^2: the CoM cannot reach the stance foot before the first step."""
    horizon = replace(full_horizon(load_scenario("walk")), a_max=0.05)
    with pytest.raises(InfeasibleError) as info:
        make_planner("fpp-sca").solve(horizon)
    err = info.value
    assert min(err.steps) == 6  # the first single-support instant, t = 0.6 s
    assert len(err.violations) == len(err.steps) and max(err.violations) > 0.01 * 36.66 * 9.81
    assert "steps" in str(err) and "% of M|g|" in str(err)


def test_contacts_that_cannot_hold_the_robot_are_infeasible() -> None:
    """The stance foot of the first step moved 3 m sideways: no cone can hold the CoM.

    (At 1 m the planner still finds a balanced, if acrobatic, motion with a_max = 5.)
    """
    horizon = full_horizon(load_scenario("walk"))
    points = horizon.contacts.points.copy()
    points[6:12, :, 1] -= 3.0
    contacts = replace(horizon.contacts, points=points)
    with pytest.raises(InfeasibleError) as info:
        make_planner("fpp-sca").solve(replace(horizon, contacts=contacts))
    assert info.value.steps == list(range(6, 12))
    assert min(info.value.violations) > 0.01 * 36.66 * 9.81


def test_unknown_option_is_named() -> None:
    with pytest.raises(InputError, match="'lambda'"):
        FppScaOptions.from_mapping({"lambda": 1e4})
    with pytest.raises(InputError, match="slack_penalty"):
        FppScaOptions.from_mapping({"slack_penalty": "l2"})
    assert FppScaOptions.from_mapping({"max_successions": 3}).max_successions == 3


def test_solver_status_is_checked() -> None:
    horizon = full_horizon(load_scenario("walk"))
    planner = FppScaPlanner(FppScaOptions(clarabel_settings={"max_iter": 2}))
    with pytest.raises(SolverError) as info:
        planner.solve(horizon)
    assert info.value.solver == "clarabel" and info.value.status == "MaxIterations"


def test_receding_horizon_update_from_the_full_plan(
        plans: dict[str, tuple[Horizon, Plan]]) -> None:
    from mcwalk.sim.bench_fpp import receding_horizon, shifted

    full, plan = plans["walk"]
    scenario = load_scenario("walk")
    planner = make_planner("fpp-sca")
    first = planner.solve(receding_horizon(scenario, plan, 10, full.mass))
    assert first.num_steps == 16
    np.testing.assert_allclose(first.com[0], plan.com[10])
    assert first.jerk is not None
    second = planner.solve(receding_horizon(scenario, plan, 11, full.mass),
                           WarmStart(jerk=shifted(first.jerk)))
    assert second.stats.feasible and second.stats.qp_solves <= 3
    # The short horizon retraces the full plan it was cut from.
    assert np.abs(second.com - plan.com[11:28]).max() < 0.02


def test_csc_pattern_matches_scipy_tocsc_with_duplicates_and_zeros() -> None:
    import scipy.sparse as sp

    from mcwalk.controller.fpp_sca_problem import CscPattern

    rng = np.random.default_rng(5)
    seen_duplicates = seen_zeros = False
    for _ in range(100):
        n, m = (int(v) for v in rng.integers(1, 25, 2))
        k = int(rng.integers(0, 80))
        rows, cols = rng.integers(0, n, k), rng.integers(0, m, k)
        vals = rng.normal(size=k)
        vals[rng.random(k) < 0.2] = 0.0  # explicit zeros stay in the pattern (Clarabel)
        pattern = CscPattern(rows, cols, (n, m))
        seen_duplicates |= pattern.has_duplicates
        seen_zeros |= bool((vals == 0.0).any())
        ref = sp.coo_matrix((vals, (rows, cols)), shape=(n, m)).tocsc()
        for _ in range(2):  # the pattern is reused with new values
            got = pattern.matrix(vals)
            np.testing.assert_array_equal(got.indptr, ref.indptr)
            np.testing.assert_array_equal(got.indices, ref.indices)
            np.testing.assert_allclose(got.data, ref.data, rtol=0, atol=1e-12)
            vals = rng.normal(size=k)
            ref = sp.coo_matrix((vals, (rows, cols)), shape=(n, m)).tocsc()
    assert seen_duplicates and seen_zeros


def test_a_succession_built_from_the_cached_layout_equals_one_built_afresh(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # The successions of a horizon share the sparsity, objective and cones
    # (fpp_sca_problem._LAST_LAYOUT); their values are their own.
    from mcwalk.controller import fpp_sca_problem as fp
    from mcwalk.controller.fpp_sca import linearization
    from mcwalk.controller.fpp_sca_balance import horizon_facets, quadratic_forms, restrict

    horizon = full_horizon(load_scenario("walk"))
    planner = FppScaPlanner()
    weights = planner._weights()
    static = fp.build_static_rows(horizon, weights, planner.options.min_clearance)
    x0 = np.concatenate([horizon.com_position, horizon.com_velocity,
                         horizon.com_acceleration])
    first = fp.rollout(x0, np.zeros((horizon.num_steps, 3)), horizon.dt)
    facets = horizon_facets(horizon, first[:, :3], "all")
    forms = quadratic_forms(facets.point_a, facets.point_b, np.asarray(horizon.gravity))
    restrictions = [restrict(forms, *linearization(facets, states)) for states in (
        first, fp.rollout(x0, np.full((horizon.num_steps, 3), 0.5), horizon.dt))]
    monkeypatch.setattr(fp, "_LAST_LAYOUT", [])
    one = fp.build_succession(static, weights, facets.step, restrictions[0])
    layout = fp._LAST_LAYOUT[0][3]
    cached = fp.build_succession(static, weights, facets.step, restrictions[1])
    assert fp._LAST_LAYOUT[0][3] is layout  # the second succession reused the layout
    monkeypatch.setattr(fp, "_LAST_LAYOUT", [])
    fresh = fp.build_succession(static, weights, facets.step, restrictions[1])
    for got, ref in ((cached.A, fresh.A), (cached.P, fresh.P)):
        assert np.array_equal(got.indptr, ref.indptr)
        assert np.array_equal(got.indices, ref.indices)
        assert np.array_equal(got.data, ref.data)
    np.testing.assert_array_equal(cached.b, fresh.b)
    np.testing.assert_array_equal(cached.q, fresh.q)
    assert cached.key == fresh.key and len(cached.cones) == len(fresh.cones)
    assert not np.array_equal(one.A.data, cached.A.data)  # the values are each its own


def test_a_stalled_slack_stops_the_successions_early() -> None:
    from mcwalk.controller.horizon import sub_horizon

    sc = load_scenario("walk")
    # The CoM 12 cm behind the feet at rest: no plan balances its first step.
    h = sub_horizon(sc, 0.0, 16, np.array([-0.12, 0.0, 0.6]), np.zeros(3),
                    sc.com_final_position, None, sc.mass)
    messages: dict[float, str] = {}
    successions: dict[float, int] = {}
    for stall in (0.05, 0.0):
        options = FppScaOptions(stall_decrease=stall, on_infeasible="return")
        plan = FppScaPlanner(options).solve(h)
        assert not plan.stats.feasible
        successions[stall] = plan.stats.qp_solves
        messages[stall] = plan.stats.extra["message"]
        assert plan.stats.extra["stalled"] == (stall > 0.0)
    assert successions[0.05] == 3 < successions[0.0] == FppScaOptions().max_successions
    assert "stalled" in messages[0.05] and "stalled" not in messages[0.0]
    # The same verdict either way: both plans leave step 1 unbalanced.
    with pytest.raises(InfeasibleError, match="steps \\[1"):
        FppScaPlanner().solve(h)
    with pytest.raises(InputError, match="stall_decrease"):
        FppScaOptions(stall_decrease=1.5)
