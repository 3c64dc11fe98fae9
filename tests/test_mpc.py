"""The receding-horizon MPC and the continuous-time reference between its ticks."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from mcwalk.controller.aqp import AqpOptions, AqpPlanner, accelerations
from mcwalk.controller.balance import check_balance
from mcwalk.controller.horizon import full_horizon
from mcwalk.controller.mpc import MpcOptions, RecedingHorizonMpc
from mcwalk.controller.planner import make_planner
from mcwalk.controller.scenario import load_scenario
from mcwalk.controller.trajectory import sample_plan


def test_k_covering_the_scenario_reproduces_the_full_horizon_plan() -> None:
    sc = load_scenario("walk")
    full = AqpPlanner().solve(full_horizon(sc))
    mpc = RecedingHorizonMpc(sc, AqpPlanner(), sc.mass or 0.0,
                             MpcOptions(horizon_steps=sc.num_steps))
    first = mpc.update(0.0, sc.com_initial_position, sc.com_initial_velocity)
    assert first.ok
    np.testing.assert_allclose(first.plan.com, full.com, atol=1e-6)


def test_open_loop_mpc_follows_the_full_horizon_plan() -> None:
    # Fed back its own plan's state (AQP's velocity is the backward difference (6)), the
    # K = 16 MPC executes a balanced trajectory to x_f close to the full-horizon plan (not
    # equal: J1 vanishes on a continuum of balanced trajectories, see PAPER-NOTES).
    sc = load_scenario("walk")
    planner = AqpPlanner(AqpOptions(num_qps=10))
    full = planner.solve(full_horizon(sc))
    mpc = RecedingHorizonMpc(sc, AqpPlanner(AqpOptions(num_qps=10)), sc.mass or 0.0)
    x, v = sc.com_initial_position, sc.com_initial_velocity
    executed = [x]
    for i in range(sc.num_steps):
        update = mpc.update(i * sc.dt, x, v)
        x, v = update.plan.com[1], update.plan.com_vel[1]
        executed.append(x)
    ex = np.array(executed)
    assert np.linalg.norm(ex - full.com, axis=1).max() < 0.05
    np.testing.assert_allclose(ex[-1], sc.com_final_position, atol=1e-4)
    assert mpc.failures == 0
    h = full_horizon(sc)
    acc = accelerations(ex, sc.com_initial_velocity, sc.dt)
    k = sc.num_steps
    oracle = check_balance(ex[:k], acc, h.contacts.points[:k], h.contacts.active[:k],
                           h.mass, h.gravity)
    assert oracle.relative().max() < 0.01


def test_a_failed_update_keeps_the_previous_plan() -> None:
    sc = load_scenario("walk")
    mpc = RecedingHorizonMpc(sc, AqpPlanner(), sc.mass or 0.0,
                             MpcOptions(forced_failures=frozenset({1})))
    first = mpc.update(0.0, sc.com_initial_position, sc.com_initial_velocity)
    second = mpc.update(0.1, first.plan.com[1], first.plan.com_vel[1])
    assert not second.ok and "forced" in (second.reason or "")
    assert second.plan is first.plan and mpc.failures == 1
    third = mpc.update(0.2, first.plan.com[2], first.plan.com_vel[2])
    assert third.ok and third.plan is not first.plan


@pytest.mark.parametrize("cold_retry", [False, True])
def test_a_failed_warm_solve_is_retried_cold_only_when_asked(cold_retry: bool) -> None:
    from mcwalk.errors import InfeasibleError

    calls: list[bool] = []

    class FailsWarm(AqpPlanner):
        def solve(self, horizon, warm_start=None):  # type: ignore[no-untyped-def]
            calls.append(warm_start is not None)
            if warm_start is not None:
                raise InfeasibleError("warm start refused (test)", [1], [1.0])
            return super().solve(horizon, None)

    sc = load_scenario("walk")
    mpc = RecedingHorizonMpc(sc, FailsWarm(), sc.mass or 0.0,
                             MpcOptions(cold_retry=cold_retry))
    first = mpc.update(0.0, sc.com_initial_position, sc.com_initial_velocity)
    assert first.ok and not any(calls)  # the guide and the first tick: no warm start
    before = len(calls)
    second = mpc.update(0.1, first.plan.com[1], first.plan.com_vel[1])
    assert calls[before:] == ([True, False] if cold_retry else [True])
    assert second.ok == cold_retry and mpc.failures == (0 if cold_retry else 1)
    if not cold_retry:
        assert "warm start refused" in (second.reason or "") and second.plan is first.plan


def test_non_finite_measurement_is_refused() -> None:
    from mcwalk.errors import InputError

    sc = load_scenario("walk")
    mpc = RecedingHorizonMpc(sc, AqpPlanner(), sc.mass or 0.0)
    with pytest.raises(InputError, match="non-finite"):
        mpc.update(0.0, np.array([np.nan, 0.0, 0.6]), np.zeros(3))


@pytest.mark.parametrize("planner", ["aqp", "fpp-sca"])
def test_reference_between_ticks_is_consistent(planner: str) -> None:
    sc = load_scenario("walk")
    plan = make_planner(planner).solve(full_horizon(sc))
    for i in (0, 7, 20, 44):
        s = sample_plan(plan, float(plan.times[i]))
        np.testing.assert_allclose(s.position, plan.com[i], atol=1e-9)
    # The sampled velocity is the derivative of the sampled position.
    h = 1e-5
    for t in (0.33, 1.07, 2.51, 3.98):
        a, b = sample_plan(plan, t - h), sample_plan(plan, t + h)
        fd = (b.position - a.position) / (2 * h)
        np.testing.assert_allclose(sample_plan(plan, t).velocity, fd, atol=1e-5)
        fd_acc = (b.velocity - a.velocity) / (2 * h)
        np.testing.assert_allclose(sample_plan(plan, t).acceleration, fd_acc, atol=1e-4)


def test_terminal_target_comes_from_the_guide() -> None:
    sc = replace(load_scenario("walk"))
    mpc = RecedingHorizonMpc(sc, AqpPlanner(), sc.mass or 0.0)
    mpc.update(0.0, sc.com_initial_position, sc.com_initial_velocity)
    assert mpc.guide is not None
    np.testing.assert_allclose(mpc.terminal_target(1.6), sample_plan(mpc.guide, 1.6).position)
    np.testing.assert_allclose(mpc.terminal_target(4.5), sc.com_final_position)


def test_first_update_failing_without_guide_holds_the_com() -> None:
    from mcwalk.controller.plan import Plan, WarmStart
    from mcwalk.errors import InfeasibleError

    class Failing:
        name = "failing"
        solver_time_s = 0.0

        def solve(self, horizon, warm_start: WarmStart | None = None) -> Plan:  # type: ignore[no-untyped-def]
            raise InfeasibleError("no", [1], [1.0])

    sc = load_scenario("walk")
    mpc = RecedingHorizonMpc(sc, Failing(), sc.mass or 0.0)
    update = mpc.update(0.0, sc.com_initial_position, sc.com_initial_velocity)
    assert not update.ok and mpc.failures == 1 and mpc.guide is None
    np.testing.assert_allclose(update.plan.com, np.repeat(sc.com_initial_position[None], 17, 0))
    np.testing.assert_allclose(mpc.reference(0.35).velocity, 0.0)


def test_near_steps_widen_the_feet_of_the_first_steps_only() -> None:
    sc = load_scenario("walk")
    plain = RecedingHorizonMpc(sc, AqpPlanner(), sc.mass or 0.0)
    near = RecedingHorizonMpc(sc, AqpPlanner(), sc.mass or 0.0,
                              MpcOptions(near_steps=2, near_sole_size=(0.22, 0.08)))
    x, v = sc.com_initial_position, sc.com_initial_velocity
    a, b = plain.horizon_at(0.5, x, v, None), near.horizon_at(0.5, x, v, None)
    left = np.flatnonzero(np.array(a.contacts.contact_of_point) == 0)
    for i in range(a.num_steps + 1):
        pa, pb = a.contacts.points[i, left], b.contacts.points[i, left]
        np.testing.assert_allclose(pa.mean(axis=0), pb.mean(axis=0), atol=1e-12)
        extent = np.ptp(pb[:, :2], axis=0)
        if i <= 2:
            np.testing.assert_allclose(extent, [0.22, 0.08], atol=1e-12)
        else:
            np.testing.assert_array_equal(pa, pb)
            np.testing.assert_allclose(extent, sc.contact_plan.contacts[0].size, atol=1e-12)


@pytest.mark.parametrize("kwargs", [{"near_steps": -1}, {"near_steps": 2},
                                    {"near_steps": 2, "near_sole_size": (0.2, 0.0)}])
def test_near_steps_settings_are_checked(kwargs: dict) -> None:
    from mcwalk.errors import InputError
    with pytest.raises(InputError, match="near_"):
        MpcOptions(**kwargs)


class _Recording(AqpPlanner):
    """AQP that appends ``(label, the horizon's first time)`` to ``calls`` at each solve."""

    def __init__(self, label: str, calls: list[tuple[str, float]]) -> None:
        super().__init__()
        self.label, self.calls = label, calls

    def solve(self, horizon, warm_start=None):  # type: ignore[no-untyped-def]
        self.calls.append((self.label, float(horizon.times[0])))
        return super().solve(horizon, warm_start)


def test_the_hold_planner_solves_the_holding_horizons_only() -> None:
    # hold_planner: the holding horizons (from the tick whose horizon would have less than
    # 2 steps before the end) have a planner of their own; the guide and the other ticks
    # use the scenario's.
    calls: list[tuple[str, float]] = []
    sc = load_scenario("walk")
    mpc = RecedingHorizonMpc(sc, _Recording("walk", calls), sc.mass or 0.0,
                             MpcOptions(horizon_steps=8),
                             hold_planner=_Recording("hold", calls))
    state = (sc.com_initial_position, np.zeros(3))
    for tick in range(47):  # 0 .. 4.6 s, each tick fed the previous plan's state
        mpc.update(tick * sc.dt, *state)  # (AQP with its defaults: some not balanced)
        sample = mpc.reference((tick + 1) * sc.dt)
        state = (sample.position, sample.velocity)
    labels = [label for label, _ in calls]
    assert labels == ["walk"] * 45 + ["hold"] * 3  # the guide, ticks 0 .. 4.3 s; 4.4 .. 4.6 s
    assert [round(t, 1) for label, t in calls if label == "hold"] == [4.4, 4.5, 4.6]


def test_hold_sole_size_resizes_the_feet_of_the_holding_horizons_only() -> None:
    from mcwalk.errors import InputError

    sc = load_scenario("walk")
    mpc = RecedingHorizonMpc(sc, AqpPlanner(), sc.mass or 0.0,
                             MpcOptions(hold_sole_size=(0.4, 0.2)))
    x, v = sc.com_final_position, np.zeros(3)
    left = np.flatnonzero(np.array(mpc.horizon_at(0.0, x, v, None).contacts.contact_of_point)
                          == 0)
    for t, holding in ((4.3, False), (4.4, True), (4.8, True)):
        assert mpc.holding(t) == holding
        points = mpc.horizon_at(t, x, v, None).contacts.points[:, left]
        extent = np.ptp(points[-1, :, :2], axis=0)
        size = (0.4, 0.2) if holding else sc.contact_plan.contacts[0].size
        np.testing.assert_allclose(extent, size, atol=1e-12)
        np.testing.assert_allclose(points[-1].mean(axis=0)[:2], [0.85, 0.1], atol=1e-12)
    with pytest.raises(InputError, match="hold_sole_size"):
        MpcOptions(hold_sole_size=(0.2, 0.0))


@pytest.mark.parametrize("with_jerk", [False, True])
def test_sample_plan_equals_its_vector_statement_to_the_last_bit(with_jerk: bool) -> None:
    # sample_plan runs on Python floats for speed; the same IEEE operations in the same
    # order as this NumPy statement of it, hence the same digits.
    from mcwalk.controller.plan import Plan, SolveStats
    from mcwalk.controller.trajectory import _node_velocity

    rng = np.random.default_rng(3)
    k, dt = 16, 0.1
    plan = Plan(times=1.3 + dt * np.arange(k + 1), com=rng.normal(size=(k + 1, 3)),
                com_vel=rng.normal(size=(k + 1, 3)), com_acc=rng.normal(size=(k + 1, 3)),
                alpha=None, jerk=rng.normal(size=(k, 3)) if with_jerk else None,
                stats=SolveStats(planner="test", status="test", feasible=True, qp_solves=0,
                                 iterations=0, solve_ms=0.0, objective_history=()),
                acc_defined=np.ones(k + 1, dtype=bool))
    for t in rng.uniform(1.25, 2.85, size=200):
        dt_ = float(plan.times[1] - plan.times[0])
        tau_all = max(float(t) - float(plan.times[0]), 0.0)
        i = min(int(tau_all // dt_), k - 1)
        tau = tau_all - i * dt_
        if plan.jerk is not None:
            x, v, a, j = plan.com[i], plan.com_vel[i], plan.com_acc[i], plan.jerk[i]
            want = (x + v * tau + a * tau**2 / 2 + j * tau**3 / 6,
                    v + a * tau + j * tau**2 / 2, a + j * tau)
        else:
            x0, x1 = plan.com[i], plan.com[i + 1]
            m0, m1 = _node_velocity(plan, i, dt_), _node_velocity(plan, i + 1, dt_)
            s = tau / dt_
            h = (2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2,
                 s**3 - s**2)
            d = (6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s)
            e = (12 * s - 6, 6 * s - 4, -12 * s + 6, 6 * s - 2)
            want = (h[0] * x0 + h[1] * dt_ * m0 + h[2] * x1 + h[3] * dt_ * m1,
                    (d[0] * x0 + d[1] * dt_ * m0 + d[2] * x1 + d[3] * dt_ * m1) / dt_,
                    (e[0] * x0 + e[1] * dt_ * m0 + e[2] * x1 + e[3] * dt_ * m1) / dt_**2)
        got = sample_plan(plan, float(t))
        for value, expected in zip((got.position, got.velocity, got.acceleration), want,
                                   strict=True):
            np.testing.assert_array_equal(value, expected)


@pytest.mark.parametrize("name", ["aqp", "fpp-sca"])
def test_the_solver_time_grows_with_each_solve_and_the_mpc_sums_its_planners(
        name: str) -> None:
    sc = load_scenario("walk")
    planner, hold = make_planner(name), make_planner(name)
    assert planner.solver_time_s == 0.0
    horizon = full_horizon(sc)
    planner.solve(horizon)
    first = planner.solver_time_s
    assert first > 0.0
    planner.solve(horizon)
    assert planner.solver_time_s > first
    hold.solve(horizon)
    mpc = RecedingHorizonMpc(sc, planner, sc.mass or 0.0, hold_planner=hold)
    assert mpc.solver_time_s == pytest.approx(planner.solver_time_s + hold.solver_time_s)
    # One planner for both roles is counted once.
    assert RecedingHorizonMpc(sc, planner, sc.mass or 0.0, hold_planner=planner
                              ).solver_time_s == planner.solver_time_s


def test_hold_lead_starts_the_holding_horizons_earlier() -> None:
    # hold_lead: the holding horizons (K steps, the final position, zero terminal
    # velocity, hold_sole_size, hold_planner) start that long before the end; 0 (the
    # default) keeps them after the last tick with 2 steps left.
    from mcwalk.errors import InputError

    sc = load_scenario("walk")  # 4.5 s; the last landing at 3.8 s
    x, v = sc.com_final_position, np.zeros(3)
    default = RecedingHorizonMpc(sc, AqpPlanner(), sc.mass or 0.0,
                                 MpcOptions(hold_sole_size=(0.4, 0.2)))
    early = RecedingHorizonMpc(sc, AqpPlanner(), sc.mass or 0.0,
                               MpcOptions(hold_lead=0.7, hold_sole_size=(0.4, 0.2)))
    left = np.flatnonzero(np.array(early.horizon_at(0.0, x, v, None).contacts.contact_of_point)
                          == 0)
    for t, holding in ((3.6, False), (3.7, False), (3.8, True), (4.0, True), (4.4, True)):
        assert early.holding(t) == holding
        assert default.holding(t) == (t >= 4.4)
        horizon = early.horizon_at(t, x, v, None)
        assert horizon.num_steps == (16 if holding else round((sc.duration - t) / sc.dt))
        assert horizon.terminal_velocity_zero or not holding
        np.testing.assert_allclose(horizon.com_final, sc.com_final_position)
        size = (0.4, 0.2) if holding else sc.contact_plan.contacts[0].size
        np.testing.assert_allclose(np.ptp(horizon.contacts.points[0, left, :2], axis=0),
                                   size, atol=1e-12)
    with pytest.raises(InputError, match="hold_lead"):
        MpcOptions(hold_lead=-0.1)


def test_hold_lead_hands_the_early_holding_ticks_to_the_hold_planner() -> None:
    calls: list[tuple[str, float]] = []
    sc = load_scenario("walk")
    mpc = RecedingHorizonMpc(sc, _Recording("walk", calls), sc.mass or 0.0,
                             MpcOptions(horizon_steps=8, hold_lead=0.7),
                             hold_planner=_Recording("hold", calls))
    for t in (3.6, 3.7, 3.8, 3.9):
        mpc.update(t, sc.com_final_position, np.zeros(3))
    assert [label for label, t in calls if round(t, 1) >= 3.6] == ["walk", "walk", "hold",
                                                                   "hold"]
