"""The receding-horizon MPC: a planner re-solved from the measured CoM state at every tick.

At each tick ``t`` (a multiple of the planner's ``dt``) the planner solves the horizon
``t .. t + K dt`` of the scenario's contact plan, from the measured CoM position and
velocity (and, for FPP-SCA, the acceleration of the previous plan at ``t``),
warm-started from the previous plan shifted to the new instants.

The end of a short horizon has no ``x_f`` of its own; it is derived from the contact plan
through a *guide*: at the first tick the same planner solves the whole scenario from the
measured state (the paper's full-horizon problem), and each later tick aims at the guide's
position at ``t + K dt``. The guide is balanced for the whole contact plan, so its states
are reachable ends for a short horizon (aiming instead at, say, the centroid of the feet
active at ``t + K dt`` asks for a CoM already over a foot that has just landed). When the
horizon reaches the scenario's end it shrinks to end there, with the scenario's ``x(T)``,
so that with ``K`` covering the whole scenario the first tick solves exactly the
full-horizon problem. After the end (or from ``hold_lead`` before it), a holding horizon
keeps the final position with zero terminal velocity; it may be solved by a planner of its
own (``hold_planner``: the same method with other weights), because coming to rest at a
point is a regulation problem, not the walk's trade-off between tracking and smoothness.

A planner error with a warm start is retried once from the planner's own initial guess. A
tick that fails (a solver error, an infeasible plan, a non-finite result, an overrun of
its time budget) keeps the previous plan (which is time-indexed, hence already shifted),
and is counted.

Optionally the first steps of each horizon see the feet larger than the rest
(``near_steps``, ``near_sole_size``): a closed-loop scenario gives the planner feet smaller
than the real soles as a margin against tracking errors, but the first steps are fixed by
the *measured* state, and a state just outside the small feet's capture region makes a
hard-constrained planner (FPP-SCA) infeasible at step 1 although the real soles still
balance it. The margin then applies where the plan has time to use it, as constraint
tightening along the horizon does in robust MPC.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from mcwalk.controller.contact_plan import ContactPlan, FloatArray
from mcwalk.controller.horizon import Horizon, sub_horizon
from mcwalk.controller.limb_motion import per_contact, smoothstep, toe_off_phases
from mcwalk.controller.plan import Plan, SolveStats
from mcwalk.controller.planner import Planner
from mcwalk.controller.receding import shift_warm_start
from mcwalk.controller.scenario import Scenario
from mcwalk.controller.trajectory import ComSample, sample_plan
from mcwalk.errors import InfeasibleError, InputError, SolverError


@dataclass(frozen=True)
class MpcOptions:
    """Settings of the receding-horizon MPC.

    Attributes:
        horizon_steps: ``K``, the number of planner steps per horizon.
        budget_ms: Time budget of one update, in [ms]; an overrun counts as a failure and
            keeps the previous plan. In simulation this makes a run depend on the machine's
            load (and breaks determinism), so the loop sets it far above the tick period
            and reports the updates slower than the tick separately (``overruns``).
        tick_ms: The tick period, in [ms]: updates slower than this are counted.
        forced_failures: Test hook: tick indices whose update is declared failed.
        warm_start: Start each tick from the previous plan shifted (else from the
            planner's own initial guess: AQP's straight line, FPP-SCA's zero jerk).
        reject_unbalanced: Count a plan the planner reports unbalanced as a failure and
            keep the previous one (else use it, and count it in ``unbalanced``).
        cold_retry: When the warm-started solve fails, solve again from the planner's own
            initial guess (a poor warm start can mislead a local method) before counting
            a failure.
        near_steps: Steps ``0..near_steps`` of each horizon (the measured state's and the
            next ``near_steps``) use ``near_sole_size`` for the rectangle contacts (0: off).
        near_sole_size: ``(length, width)`` of the feet over those steps, in [m] (at most
            the real soles').
        free_intermediate_end_velocity: Leave the velocity free at the end of a horizon
            that ends before the scenario's end (else such a horizon takes the scenario's
            ``terminal_velocity_zero``). The guide's state there is a point of a moving
            trajectory; a zero velocity also forces ``z_{K-1} = z_K``, which is infeasible
            when the height bounds change at ``t_K`` (a foot leaving a step's tread).
        toe_off_time: The toe-off of the limb motion
            (:class:`~mcwalk.controller.limb_motion.LimbMotionOptions`), in [s]: over the
            last ``toe_off_time`` of a phase that ends with one
            (:func:`~mcwalk.controller.limb_motion.toe_off_phases`, with
            ``toe_off_min_lead``), that foot is seen as ``toe_off_support`` and reaches
            ``toe_off_reach`` higher. 0: off.
        toe_off_time_by_contact: ``toe_off_time`` per foot (contact name), in [s] (0: no
            toe-off for that foot; ``None``: ``toe_off_time`` for every foot).
        toe_off_min_lead: See :func:`~mcwalk.controller.limb_motion.toe_off_phases`, [m].
        toe_off_pivot: Distance from the sole site to its toe edge, in [m].
        toe_off_support: ``(length, width)`` of the foot's rectangle during its toe-off,
            its front edge on the toe edge, in [m] (``None``: the foot unchanged).
        toe_off_reach: How much higher above that foot the CoM may be at the end of the
            toe-off (``max_height_above_lowest_support``), in [m], minimum jerk over it.
        hold_sole_size: ``(length, width)`` of the rectangle contacts in the holding
            horizons after the scenario's end, in [m] (``None``: the scenario's). A
            closed-loop scenario's feet smaller than the soles are a margin for the walk;
            standing at the end, a CoM that ended behind the small feet (a foot landed
            short) is still over the real soles, and only they let a hard-constrained
            planner bring it forward.
        hold_lead: The holding horizons (and ``hold_planner``) start this long before
            the scenario's end, in [s] (0: only once less than 2 steps remain).
        reference_lead: The horizontal part of the reference ``x_r`` (the straight line
            from ``x(0)`` to ``x(T)``) taken this long ahead, ``x_r(t + lead)`` (at most
            ``x(T)``), in the guide and in every horizon, in [s] (0: off; the height part
            is unchanged). The straight line ignores the supports: climbing, the CoM must
            be over the front foot before the rear one leaves, and a planner that tracks
            the line closely (a large ``q_tracking``) lags behind it and makes each
            weight transfer at the last moment, which the robot cannot follow.
    """

    horizon_steps: int = 16
    warm_start: bool = True
    reject_unbalanced: bool = True
    cold_retry: bool = False
    budget_ms: float = 100.0
    tick_ms: float = 100.0
    forced_failures: frozenset[int] = field(default_factory=frozenset)
    near_steps: int = 0
    near_sole_size: tuple[float, float] | None = None
    free_intermediate_end_velocity: bool = False
    toe_off_time: float = 0.0
    toe_off_time_by_contact: Mapping[str, float] | None = None
    toe_off_min_lead: float = 0.1
    toe_off_pivot: float = 0.1415
    toe_off_support: tuple[float, float] | None = None
    toe_off_reach: float = 0.0
    hold_sole_size: tuple[float, float] | None = None
    hold_lead: float = 0.0
    reference_lead: float = 0.0

    def __post_init__(self) -> None:
        if self.horizon_steps < 2:
            raise InputError(f"mpc horizon_steps must be >= 2, got {self.horizon_steps}")
        if self.near_steps < 0:
            raise InputError(f"mpc: near_steps must be >= 0, got {self.near_steps}")
        if self.near_steps > 0 and (self.near_sole_size is None or len(self.near_sole_size)
                                    != 2 or min(self.near_sole_size) <= 0.0):
            raise InputError("mpc: near_steps > 0 needs near_sole_size = [length, width] "
                             f"> 0, got {self.near_sole_size}")
        if not np.isfinite(self.hold_lead) or self.hold_lead < 0.0:
            raise InputError(f"mpc: hold_lead must be >= 0 s, got {self.hold_lead}")
        if not np.isfinite(self.reference_lead) or self.reference_lead < 0.0:
            raise InputError(f"mpc: reference_lead must be >= 0 s, got {self.reference_lead}")
        if self.hold_sole_size is not None and (len(self.hold_sole_size) != 2
                                                or min(self.hold_sole_size) <= 0.0):
            raise InputError("mpc: hold_sole_size must be [length, width] > 0, got "
                             f"{self.hold_sole_size}")


@dataclass(frozen=True)
class MpcUpdate:
    """The outcome of one MPC tick.

    Attributes:
        tick: Tick index.
        t: Tick time, in [s].
        ok: Whether the new plan was accepted.
        reason: Why it was not (``None`` if ok).
        solve_ms: Wall time of the planner call, in [ms].
        plan: The plan in use after this tick.
        horizon: The problem solved at this tick.
    """

    tick: int
    t: float
    ok: bool
    reason: str | None
    solve_ms: float
    plan: Plan
    horizon: Horizon


def toe_off_horizon(horizon: Horizon, plan: ContactPlan, duration: float,
                    phases: frozenset[tuple[str, int]], pivot: float,
                    support: tuple[float, float] | None, reach: float,
                    duration_by_contact: Mapping[str, float] | None = None) -> Horizon:
    """``horizon`` with the feet in their toe-off at its instants (see :class:`MpcOptions`).

    A foot is in its toe-off over the last ``duration`` of one of ``phases`` (those of
    :func:`~mcwalk.controller.limb_motion.toe_off_phases`): its points become the rectangle
    ``support`` (length, width) whose front edge is the sole's toe edge (``pivot`` ahead of
    its site), and its points reach ``reach`` higher (``Horizon.reach_offsets``), weighted
    by the toe-off's minimum-jerk progress. ``duration_by_contact`` overrides ``duration``
    per foot (contact name; 0: no toe-off for that foot).
    """
    c = horizon.contacts
    points = c.points.copy()
    offsets = (np.zeros(points.shape[:2]) if horizon.reach_offsets is None
               else horizon.reach_offsets.copy())
    for name, j in phases:
        span = per_contact(duration_by_contact, name, duration)
        if span <= 0.0:
            continue
        index = plan.names.index(name)
        phase = plan.contacts[index].phases[j]
        cols = np.flatnonzero(c.contact_of_point == index)
        if support is not None:
            length, width = support
            centre = phase.position + (pivot - 0.5 * length) * phase.rotation[:, 0]
            local = np.array([[1, 1, 0], [-1, 1, 0], [-1, -1, 0], [1, -1, 0]]) * (
                0.5 * np.array([length, width, 0.0]))
            toe = centre + local @ phase.rotation.T
        for k, t in enumerate(horizon.times):
            if not (phase.end - span < t < phase.end) or not c.active[k, cols].all():
                continue
            if support is not None and cols.size == 4:
                points[k, cols] = toe
            offsets[k, cols] = reach * smoothstep((t - phase.end + span) / span)
    return replace(horizon, contacts=replace(c, points=points), reach_offsets=offsets)


def _resized(plan: ContactPlan, size: tuple[float, float] | None) -> ContactPlan:
    """``plan`` with every rectangle contact of ``size`` (length, width), same centres."""
    length, width = size or (0.0, 0.0)
    new = (float(length), float(width))
    return replace(plan, contacts=tuple(replace(c, size=new) if c.kind == "rectangle" else c
                                        for c in plan.contacts))


def hold_plan(horizon: Horizon, reason: str | None) -> Plan:
    """A plan that keeps the CoM where it is: the fallback when nothing else exists yet."""
    k = horizon.num_steps
    com = np.repeat(horizon.com_position[None, :], k + 1, axis=0)
    zeros = np.zeros((k + 1, 3))
    stats = SolveStats(planner="hold", status=f"hold: {reason}", feasible=False, qp_solves=0,
                       iterations=0, solve_ms=0.0, objective_history=())
    return Plan(times=horizon.times.copy(), com=com, com_vel=zeros, com_acc=zeros.copy(),
                alpha=None, jerk=np.zeros((k, 3)), stats=stats,
                acc_defined=np.ones(k + 1, dtype=bool))


class RecedingHorizonMpc:
    """Runs a planner in receding horizon over a scenario.

    Args:
        scenario: The scenario (contact plan, bounds, reference).
        planner: The planner (its workspace persists across ticks).
        mass: Robot mass, in [kg].
        options: MPC settings.
        hold_planner: The planner of the holding horizons, from the scenario's end on (or
            ``hold_lead`` before it; ``None``: ``planner``).
    """

    def __init__(self, scenario: Scenario, planner: Planner, mass: float,
                 options: MpcOptions | None = None,
                 hold_planner: Planner | None = None) -> None:
        self.scenario = scenario
        self.planner = planner
        self.hold_planner = hold_planner
        self.mass = float(mass)
        self.options = options or MpcOptions()
        self.plan: Plan | None = None
        self.guide: Plan | None = None
        self.tick = 0
        self.failures = 0
        self.unbalanced = 0
        self.overruns = 0
        self.updates: list[MpcUpdate] = []
        self._near_plan: ContactPlan | None = None
        # The feet phases that end with a toe-off: from the contact plan alone, once.
        self._toe_off_phases = (toe_off_phases(scenario.contact_plan,
                                               self.options.toe_off_min_lead)
                                if self.options.toe_off_time > 0.0 else frozenset())
        if self.options.near_steps > 0:
            self._near_plan = _resized(scenario.contact_plan, self.options.near_sole_size)
        self._hold_plan = (None if self.options.hold_sole_size is None
                           else _resized(scenario.contact_plan, self.options.hold_sole_size))

    @property
    def solver_time_s(self) -> float:
        """Wall time spent so far inside the planners' solvers (OSQP, Clarabel), in [s]."""
        planners = [self.planner] + ([self.hold_planner] if self.hold_planner is not None
                                     and self.hold_planner is not self.planner else [])
        return float(sum(p.solver_time_s for p in planners))

    def terminal_target(self, t_end: float) -> FloatArray:
        """The derived ``x_f`` at ``t_end`` (see the module docstring), in [m]."""
        if t_end >= self.scenario.duration - 1e-9 or self.guide is None:
            return self.scenario.com_final_position.copy()
        return sample_plan(self.guide, t_end).position

    def _solve_guide(self, position: FloatArray, velocity: FloatArray) -> None:
        sc = self.scenario
        horizon = self._lead_reference(sub_horizon(sc, 0.0, sc.num_steps, position, velocity,
                                                   sc.com_final_position, None, self.mass))
        try:
            self.guide = self.planner.solve(horizon)
        except (SolverError, InfeasibleError):
            self.guide = None  # fall back on the scenario's final position

    def _remaining_steps(self, t: float) -> int:
        """Planner steps from ``t`` to the scenario's end."""
        return int(round((self.scenario.duration - t) / self.scenario.dt))

    def holding(self, t: float) -> bool:
        """Whether the tick at ``t`` solves a holding horizon.

        It does when less than 2 steps remain, or within ``hold_lead`` of the end.
        """
        return (self._remaining_steps(t) < 2
                or t >= self.scenario.duration - self.options.hold_lead - 1e-9)

    def horizon_at(self, t: float, position: FloatArray, velocity: FloatArray,
                   acceleration: FloatArray | None) -> Horizon:
        """The problem solved at tick time ``t`` from the given CoM state."""
        sc = self.scenario
        k = self.options.horizon_steps
        remaining = self._remaining_steps(t)
        holding = self.holding(t)  # also whenever fewer than 2 steps remain
        if remaining >= k and not holding:
            free = False if self.options.free_intermediate_end_velocity else None
            horizon = sub_horizon(sc, t, k, position, velocity,
                                  self.terminal_target(t + k * sc.dt), acceleration, self.mass,
                                  terminal_velocity_zero=free)
        elif not holding:
            horizon = sub_horizon(sc, t, remaining, position, velocity, sc.com_final_position,
                                  acceleration, self.mass)
        else:
            horizon = sub_horizon(sc, t, k, position, velocity, sc.com_final_position,
                                  acceleration, self.mass, terminal_velocity_zero=True)
            if self._hold_plan is not None:
                points = self._hold_plan.sample(horizon.times).points
                horizon = self._lead_reference(horizon)
                return replace(horizon, contacts=replace(horizon.contacts, points=points))
        return self._toe_off(self._relax_near_steps(self._lead_reference(horizon)))

    def _lead_reference(self, horizon: Horizon) -> Horizon:
        """``horizon`` with the reference's horizontal part ``reference_lead`` ahead."""
        lead = self.options.reference_lead
        if lead <= 0.0:
            return horizon
        ref = horizon.com_reference.copy()
        ahead = self.scenario.com_reference(horizon.times + lead,
                                            horizon.contacts.support_height)
        ref[:, :2] = ahead[:, :2]
        return replace(horizon, com_reference=ref)

    def _toe_off(self, horizon: Horizon) -> Horizon:
        """The feet in their toe-off as toe rectangles reaching higher (see the options)."""
        o = self.options
        if o.toe_off_time <= 0.0 or (o.toe_off_support is None and o.toe_off_reach == 0.0):
            return horizon
        return toe_off_horizon(horizon, self.scenario.contact_plan, o.toe_off_time,
                               self._toe_off_phases, o.toe_off_pivot, o.toe_off_support,
                               o.toe_off_reach, o.toe_off_time_by_contact)

    def _relax_near_steps(self, horizon: Horizon) -> Horizon:
        """Steps ``0..near_steps`` with the feet of ``near_sole_size`` (see the module)."""
        if self._near_plan is None:
            return horizon
        n = min(self.options.near_steps, horizon.num_steps) + 1
        near = self._near_plan.sample(horizon.times[:n])
        points = horizon.contacts.points.copy()
        points[:n] = near.points
        return replace(horizon, contacts=replace(horizon.contacts, points=points))

    def update(self, t: float, position: FloatArray, velocity: FloatArray) -> MpcUpdate:
        """Solve the tick at time ``t`` from the measured CoM ``position`` and ``velocity``.

        Raises:
            InputError: Non-finite measurements. (A first tick that fails falls back on the
                guide, or without one on a plan that holds the CoM where it is.)
        """
        position = np.asarray(position, dtype=float)
        velocity = np.asarray(velocity, dtype=float)
        if not (np.isfinite(position).all() and np.isfinite(velocity).all()):
            raise InputError(f"mpc: non-finite CoM measurement at t={t:.3f} s")
        if self.plan is None and self.guide is None:
            self._solve_guide(position, velocity)
        accel = None if self.plan is None else sample_plan(self.plan, t).acceleration
        horizon = self.horizon_at(t, position, velocity, accel)
        warm = (None if self.plan is None or not self.options.warm_start
                else shift_warm_start(self.plan, horizon.times))
        if warm is not None and warm.com is not None and warm.com.shape[0] != horizon.times.size:
            warm = None
        reason: str | None = None
        planner = (self.hold_planner if self.hold_planner is not None
                   and self.holding(t) else self.planner)
        start = time.perf_counter()
        plan: Plan | None = None
        try:
            plan = planner.solve(horizon, warm)
        except (SolverError, InfeasibleError) as exc:
            reason = f"{type(exc).__name__}: {exc}"
            if warm is not None and self.options.cold_retry:
                try:
                    plan = planner.solve(horizon, None)
                    reason = None
                except (SolverError, InfeasibleError) as again:
                    reason = f"{type(again).__name__}: {again}"
        solve_ms = (time.perf_counter() - start) * 1e3
        if solve_ms > self.options.tick_ms:
            self.overruns += 1
        if plan is not None:
            if not (np.isfinite(plan.com).all() and np.isfinite(plan.com_vel).all()
                    and np.isfinite(plan.com_acc).all()):
                reason, plan = "non-finite plan", None
            elif solve_ms > self.options.budget_ms:
                reason, plan = f"overrun: {solve_ms:.1f} ms > {self.options.budget_ms} ms", None
            elif not plan.stats.feasible:
                self.unbalanced += 1
                if self.options.reject_unbalanced:
                    reason, plan = "plan not balanced", None
        if self.tick in self.options.forced_failures:
            reason, plan = "forced failure (test hook)", None
        ok = plan is not None
        if plan is not None:
            self.plan = plan
        else:
            self.failures += 1
            if self.plan is None:  # the first tick: fall back on the guide, else hold
                self.plan = self.guide if self.guide is not None else hold_plan(horizon,
                                                                                reason)
        assert self.plan is not None  # for mypy: set above or raised
        result = MpcUpdate(tick=self.tick, t=t, ok=ok, reason=reason, solve_ms=solve_ms,
                           plan=self.plan, horizon=horizon)
        self.updates.append(result)
        self.tick += 1
        return result

    def reference(self, t: float) -> ComSample:
        """The current plan's CoM at time ``t``."""
        if self.plan is None:
            raise InputError("mpc: no plan yet (call update first)")
        return sample_plan(self.plan, t)
