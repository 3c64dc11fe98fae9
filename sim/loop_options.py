"""The settings of a closed-loop run, and how a scenario's ``[closed_loop]`` table sets them.

:class:`LoopOptions` holds every setting (each one documented there);
:func:`loop_options_for` reads a scenario's ``[closed_loop]`` table, its planner
sub-tables (``[closed_loop.aqp]``, ``[closed_loop.fpp_sca]``) and its option tables
(``[closed_loop.ik]``, ``[closed_loop.limbs]``); ``mcwalk run --set`` overrides the keys
of :data:`SCENARIO_LOOP_SETTINGS`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING, Any

from mcwalk.controller.limb_motion import LimbMotionOptions, refuse_negative
from mcwalk.controller.scenario import Scenario
from mcwalk.controller.wbik import IkOptions
from mcwalk.errors import InputError

if TYPE_CHECKING:
    from mcwalk.sim.loop import Disturbance


@dataclass(frozen=True)
class LoopOptions:
    """Settings of a closed-loop run.

    Attributes:
        ik_period: IK period, in [s] (a multiple of the physics time step).
        horizon_steps: MPC horizon ``K``.
        settle_time: Time simulated after the scenario's end, in [s].
        settle_com_offset_tau: If > 0, in the settle time the IK's CoM target is moved
            horizontally by the gap between the IK's own CoM and the measured one,
            low-pass filtered with this time constant, in [s] (0: off). The IK integrates
            its own configuration, its floating base only pulled towards the measured one
            (``anchor_rate``) and its stance feet held on their planned placements, not
            where they landed: its CoM then sits 1-2 cm from the robot's, and a target it
            reaches leaves the robot short of it, a steady error each tick's re-plan from
            the measured state keeps. Not in the walk itself: there the same correction
            fed back into the swing and the double supports (FPP-SCA's walk: CoM 14 cm,
            a foot 5.6 cm off).
        settle_com_offset_max: Bound of that offset on each axis, in [m].
        k_dcm: Gain of the capture-point correction (dimensionless).
        ik: IK weights.
        limbs: Limb trajectory settings.
        forced_mpc_failures: Test hook: MPC tick indices declared failed.
        warm_start: Warm-start each MPC tick from the shifted previous plan.
        reject_unbalanced: Keep the previous plan when a new one is not balanced.
        cold_retry: Solve a tick again from the planner's own initial guess when the
            warm-started solve fails (off: over the 7 runs of the issue not one of the
            52 retries succeeded, and they took a third of FPP-SCA's MPC time on
            ``walk-hand``).
        velocity_filter_tau: Time constant of a first-order low-pass filter on the
            measured CoM velocity given to the MPC, in [s] (0: none).
        flight_com_height: In flight (no foot active in the contact plan), the height of
            the measured CoM above the soles that the feet are commanded to (never below
            their swing trajectories), in [m]: the feet follow the body vertically and are
            ready to land with the legs bent by this much.
        height_from_plan: Give the MPC the current plan's CoM height and vertical velocity
            instead of the measured ones (the horizontal state stays measured), until the
            end of the last planned flight. The IK tracks the height; re-planning it from a
            measurement that lags a fast vertical reference (a jump's crouch and push-off)
            restarts the reference below it at every tick, and the target saws. After the
            flight the measured height is used again: the landing is re-planned from the
            state the robot lands in (early or late, its height and velocity differ).
        velocity_feedforward: Fraction of the servos' damping compensated by a velocity
            feed-forward: each servo's target is the IK's position plus ``f kv / kp`` times
            the IK's joint velocity (low-passed with ``velocity_feedforward_tau``), so that
            its force is ``kp (q_ik - q) + kv (f qd_ik - qd)``. 0 (default): the position
            alone, whose damping term ``-kv qd`` brakes fast motions (a take-off).
        velocity_feedforward_tau: Time constant of that low-pass filter, in [s].
        feedforward_window: If > 0, the velocity feed-forward acts only from this long
            before a planned flight (no foot active in the contact plan) to its end, in
            [s]: the take-off; elsewhere it amplifies the IK's step-to-step jitter.
        reference_blend_time: After each MPC tick, the CoM reference goes from the
            previous plan's to the new plan's over this time, in [s] (minimum-jerk
            weights; 0: switch at once). A new plan starts at the measured state, so the
            reference jumps at every tick by the tracking error; near a joint limit (a
            deep crouch with the ankles at their stop) the IK turns such a jump into a
            fast knee flexion that lifts the feet.
        ballistic_reference: Around a planned flight, take the CoM reference from the
            plan's ballistic arc (the parabola with the acceleration ``g`` through its
            contact-free instants) from the last stance instant to the end of the flight,
            and reach the arc's take-off state from the stance instant before with a cubic
            (Hermite) segment. The plan's own interpolation (velocities by central
            differences) smooths a 0.1 s push-off into a take-off velocity well below the
            arc's. No effect in a scenario without a flight.
        stance_max_height: If set, the CoM target given to the IK out of flight is at
            most this high above the support, in [m]: at take-off the ballistic reference
            rises above what straight legs reach, and an unreachable height makes the IK
            trade it against the CoM's horizontal position.
        landing_deceleration: If > 0, a measured touchdown after a planned flight (the
            first IK tick with a sole in contact once the robot has been airborne for at
            least :data:`~mcwalk.sim.flight_phases.MIN_FLIGHT_S`) starts a landing: the
            IK's CoM height target decelerates from the measured height and vertical
            velocity at this rate, in [m/s^2], to rest, until the first MPC tick at or
            after both the touchdown and the planned end of the flight. A robot still in
            the air at the planned end stays in flight mode until it touches down. Without
            it (0) the IK follows the plan from its planned landing instant, whatever the
            real one.
        flight_leg_posture_cost: If set, the IK's posture cost of the leg joints (towards
            ``half_sitting``) in flight (see ``flight_com_height``) and for
            ``flight_leg_posture_time`` after the measured touchdown (which
            ``landing_deceleration`` detects), in [cost]/[rad] (``None``, the default: the
            IK's ``posture_cost`` throughout). In flight the base is held on the measured
            one and each foot gets a full pose target, so the light leg posture leaves the
            leg's shape to the feet alone: the robot, its trunk pitched forward by the
            take-off's angular momentum, came down on nearly straight knees (3-20 deg),
            bounced off the ground and swung its feet forward in the bounce. With a
            heavier posture the legs stay near their crouched shape (knees 30-35 deg at
            touchdown), at the price of the feet landing a few centimetres off their
            targets (the posture pulls against them; ``swing_foot_position_cost`` weighs
            back).
        flight_leg_posture_time: How long after the measured touchdown the
            ``flight_leg_posture_cost`` stays, in [s] (0: in flight only).
        disturbance: Pushes, model mismatch, noise and delay (robustness campaigns).
        mpc_budget_ms: An MPC update slower than this is discarded, in [ms]. Far above the
            100 ms tick by default, so that a run does not depend on the machine's load;
            updates slower than the tick are reported as ``mpc_overruns``.
        near_steps: The MPC's first steps that see the feet as ``near_sole_size``
            (see :mod:`mcwalk.controller.mpc`; 0: off).
        near_sole_size: ``(length, width)`` of the feet over those steps, in [m].
        foot_yaw_latch_force: A foot the plan has in contact, once its measured normal
            force exceeds this [N], is held at the yaw it landed with (``None``, the
            default: always at the planned yaw); see
            :meth:`mcwalk.sim.limb_targets.LimbTargets._latch_foot_yaw`.
            Off by default: at 50 N it made the undisturbed ``walk`` with AQP a little
            better (torso yaw 7.1 -> 6.6 deg, worst foot 1.2 -> 0.8 cm) but 4 pushes of
            the robustness campaign that AQP survives without it made the robot fall.
        toe_off_com_margin: If set, a foot's toe-off (``limbs.toe_off_time``) lifts the
            heel only as the measured CoM comes within this distance of the foot's toe
            edge, in [m]: none while the CoM is this far or further behind it, the full
            planned lift once it is ahead; see
            :meth:`mcwalk.sim.limb_targets.LimbTargets.toe_off_gate`. Only the foot's pose
            is gated: the planner (``toe_off_support``, ``toe_off_reach``) sees the toe-off
            over its whole interval; the swing after it starts from the lift commanded at
            the lift-off (the gate keeps its value through the swing).
        toe_off_com_margin_by_contact: If set, ``toe_off_com_margin`` per foot (contact
            name), in [m]; a foot not listed uses ``toe_off_com_margin`` (default: none).
            Only used when ``toe_off_com_margin`` is set.
        toe_off_gate_rate: If set, that gate rises at most this fast, in [1/s] (it falls at
            once): with a small margin the CoM passing the toe would lift the heel in a
            few IK steps, and the kick lifts the robot off its feet (``None``, the default:
            no limit).
        torso_yaw_feedback: Gain of the torso's yaw target on the IK's base yaw lag
            (dimensionless, 0: off, the default): the IK's torso target yaw is
            ``-torso_yaw_feedback`` times the measured base yaw less the IK's (its base
            follows the measured one at ``anchor_rate`` only). The robot yaws as a whole,
            its feet slipping on line contacts, while the IK's model, lagging, sees no yaw
            to correct; with the feedback the IK turns the torso back on ``TrunkYaw``
            (and the hip yaws) by the lag.
        toe_off_support: See :class:`~mcwalk.controller.mpc.MpcOptions` (the planner's
            foot during a toe-off; ``None``: unchanged).
        toe_off_reach: See :class:`~mcwalk.controller.mpc.MpcOptions`, in [m].
        hold_sole_size: See :class:`~mcwalk.controller.mpc.MpcOptions` (``None``: the
            scenario's feet).
        hold_lead: See :class:`~mcwalk.controller.mpc.MpcOptions`, in [s].
        reference_lead: See :class:`~mcwalk.controller.mpc.MpcOptions`, in [s] (0: off).
        hold_planner_options: Planner options that override the scenario's
            (``[planner.aqp]``, ``[planner.fpp_sca]``) in the holding horizons, from the
            scenario's end (or ``hold_lead`` before it) on (``None``: the same planner
            throughout). After the end the robot only has to come to rest at the final
            CoM: a regulation problem, where the walk's trade-off (FPP-SCA:
            ``q_tracking`` 1 against ``q_jerk`` 1e-4, the paper's) corrects a few
            centimetres of drift too slowly for the measured state to follow (each tick
            re-plans from where the robot drifted to). The holding horizons start with
            the tick whose horizon would have less than 2 steps before the end, or
            ``hold_lead`` before it (:meth:`~mcwalk.controller.mpc.RecedingHorizonMpc.holding`).
        free_intermediate_end_velocity: See
            :class:`~mcwalk.controller.mpc.MpcOptions` (off: the scenario's terminal
            velocity condition ends every horizon).
        hand_max_speed: Speed limit of a hand's target, in [m/s] (0: none). A hand gets a
            target only from ``approach_time`` before its phase, at the standoff point,
            which may be 0.5 m from where the posture task held it: without a limit the
            IK swings the arm there within a few ticks, and the reaction tilts the torso.
            With one the target starts at the hand's measured position and moves towards
            the planned one at most this fast.
        hand_force_target: If > 0, the normal force a hand is regulated to during its
            phase, in [N]: its target is moved along the surface normal by an offset that
            grows into the surface at ``hand_force_gain`` times the force deficit (and
            backs off when the force exceeds it; see
            :func:`mcwalk.sim.limb_targets.hand_press_offset`). 0 (default): the fixed
            ``press_depth`` alone, which the real hand, lagging the IK's floating base
            (re-anchored at ``anchor_rate``) as the body moves, does not keep on the wall.
        hand_force_gain: Rate of that offset per newton of force error, in [m/(N s)].
        hand_force_max_offset: Bound of the offset either way, in [m].
    """

    ik_period: float = 0.004
    horizon_steps: int = 16
    settle_time: float = 1.0
    settle_com_offset_tau: float = 0.0
    settle_com_offset_max: float = 0.05
    k_dcm: float = 1.0
    ik: IkOptions = field(default_factory=IkOptions)
    limbs: LimbMotionOptions = field(default_factory=LimbMotionOptions)
    forced_mpc_failures: frozenset[int] = field(default_factory=frozenset)
    warm_start: bool = True
    reject_unbalanced: bool = True
    cold_retry: bool = False
    velocity_filter_tau: float = 0.05
    mpc_budget_ms: float = 2000.0
    flight_com_height: float = 0.66
    height_from_plan: bool = False
    velocity_feedforward: float = 0.0
    velocity_feedforward_tau: float = 0.01
    feedforward_window: float = 0.0
    reference_blend_time: float = 0.0
    ballistic_reference: bool = True
    stance_max_height: float | None = None
    landing_deceleration: float = 0.0
    free_intermediate_end_velocity: bool = False
    hand_max_speed: float = 0.0
    hand_force_target: float = 0.0
    hand_force_gain: float = 0.01
    hand_force_max_offset: float = 0.05
    flight_leg_posture_cost: float | None = None
    flight_leg_posture_time: float = 0.0
    disturbance: Disturbance | None = None
    near_steps: int = 0
    near_sole_size: tuple[float, float] | None = None
    foot_yaw_latch_force: float | None = None
    toe_off_com_margin: float | None = None
    toe_off_com_margin_by_contact: Mapping[str, float] | None = None
    toe_off_gate_rate: float | None = None
    torso_yaw_feedback: float = 0.0
    toe_off_support: tuple[float, float] | None = None
    toe_off_reach: float = 0.0
    hold_planner_options: Mapping[str, Any] | None = None
    hold_sole_size: tuple[float, float] | None = None
    hold_lead: float = 0.0
    reference_lead: float = 0.0

    def __post_init__(self) -> None:
        if self.hold_planner_options is not None and not isinstance(
                self.hold_planner_options, Mapping):
            raise InputError("hold_planner_options must be a table of planner options, got "
                             f"{self.hold_planner_options!r}")
        if self.toe_off_gate_rate is not None and not self.toe_off_gate_rate > 0.0:
            raise InputError(f"toe_off_gate_rate must be > 0 1/s, got {self.toe_off_gate_rate}")
        if not (math.isfinite(self.torso_yaw_feedback) and self.torso_yaw_feedback >= 0.0):
            raise InputError(f"torso_yaw_feedback must be >= 0, got {self.torso_yaw_feedback}")
        refuse_negative("toe_off_com_margin_by_contact", self.toe_off_com_margin_by_contact)
        for name in ("near_sole_size", "toe_off_support", "hold_sole_size"):  # TOML/JSON list
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, tuple(float(v) for v in value))


#: Sub-tables of ``[closed_loop]`` (and of its planner tables) and the settings class
#: each one fills.
_OPTION_TABLES: dict[str, type] = {"limbs": LimbMotionOptions, "ik": IkOptions}
#: The settings a scenario's ``[closed_loop]`` table (and ``mcwalk run --set``) may give:
#: every field of :class:`LoopOptions` but the sub-tables, the test hook and the campaign's
#: disturbance.
SCENARIO_LOOP_SETTINGS = tuple(
    f.name for f in fields(LoopOptions)
    if f.name not in (*_OPTION_TABLES, "forced_mpc_failures", "disturbance"))
_PLANNER_TABLES = ("aqp", "fpp_sca")


def loop_options_for(scenario: Scenario, planner: str | None = None,
                     **overrides: Any) -> LoopOptions:
    """The loop settings of a scenario and planner.

    In order: the scenario's ``[closed_loop]`` table, the planner's sub-table
    (``[closed_loop.aqp]``, ``[closed_loop.fpp_sca]``), then ``overrides``.

    ``[closed_loop.ik]`` and ``[closed_loop.limbs]`` set :class:`IkOptions` and
    :class:`LimbMotionOptions` fields (the others keep their defaults); the same sub-tables
    of a planner's table (``[closed_loop.aqp.ik]``) override them field by field.

    Raises:
        ScenarioError: A key of ``[closed_loop]`` (or of one of its sub-tables) that is not
            a loop (IK, limb motion) setting.
    """
    from mcwalk.errors import ScenarioError

    def read(table: Any, path: str, values: dict[str, Any],
             sub_tables: dict[str, dict[str, Any]]) -> None:
        for key, value in table.items():
            if key in _OPTION_TABLES:
                sub_tables.setdefault(key, {}).update(read_options(key, value, f"{path}.{key}"))
            elif key not in SCENARIO_LOOP_SETTINGS:
                raise ScenarioError(f"{path}.{key}", "unknown closed-loop setting; expected "
                                    f"one of {', '.join(SCENARIO_LOOP_SETTINGS)}",
                                    scenario.source)
            else:
                values[key] = value

    def read_options(key: str, table: Any, path: str) -> Mapping[str, Any]:
        if not isinstance(table, Mapping):
            raise ScenarioError(path, "expected a table", scenario.source)
        known = {f.name for f in fields(_OPTION_TABLES[key])}
        for name in table:
            if name not in known:
                raise ScenarioError(f"{path}.{name}", f"unknown {key} setting; expected one "
                                    f"of {', '.join(sorted(known))}", scenario.source)
        return table

    values: dict[str, Any] = {}
    sub_tables: dict[str, dict[str, Any]] = {}
    read({k: v for k, v in scenario.closed_loop.items() if k not in _PLANNER_TABLES},
         "closed_loop", values, sub_tables)
    for key in _PLANNER_TABLES:
        table = scenario.closed_loop.get(key)
        if table is not None and not isinstance(table, Mapping):
            raise ScenarioError(f"closed_loop.{key}", "expected a table", scenario.source)
        if table is not None and planner is not None and planner.replace("-", "_") == key:
            read(table, f"closed_loop.{key}", values, sub_tables)
    values.update({key: _OPTION_TABLES[key](**table) for key, table in sub_tables.items()})
    values.update(overrides)
    return LoopOptions(**values)
