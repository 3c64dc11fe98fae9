"""The closed loop: MPC -> whole-body IK -> position servos -> MuJoCo -> measured state.

Rates: physics at the model's time step (2 ms), the IK every ``ik_period`` (4 ms by
default, 250 Hz), the MPC every planner ``dt`` (100 ms, 10 Hz). Between MPC ticks the CoM
target given to the IK is the plan's reference at that instant plus a capture-point (DCM)
correction: with ``omega = sqrt(g / z)`` and ``xi = x + xd / omega``,
``x_cmd = x_ref - k_dcm (xi - xi_ref)`` horizontally, so that a robot ahead of its plan is
held back (and one behind it pushed on) at the IK's rate rather than only at the next
MPC tick. The MPC stays the source of the plan; the correction only acts on its tracking.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any, Protocol

import mujoco
import numpy as np

from mcwalk.controller.balance import needed_contact_force
from mcwalk.controller.limb_motion import LimbMotion, smoothstep
from mcwalk.controller.mpc import MpcOptions, MpcUpdate, RecedingHorizonMpc
from mcwalk.controller.plan import Plan
from mcwalk.controller.planner import make_planner
from mcwalk.controller.scenario import Scenario
from mcwalk.controller.trajectory import ComSample, sample_plan
from mcwalk.controller.wbik import IkTargets, WholeBodyIk
from mcwalk.errors import InputError, SolverError
from mcwalk.sim.contact_forces import ContactForces
from mcwalk.sim.fall import FallDetector
from mcwalk.sim.flight import ballistic_reference, flight_intervals
from mcwalk.sim.flight_phases import FlightPhases
from mcwalk.sim.limb_targets import LimbTargets
from mcwalk.sim.loop_options import LoopOptions, loop_options_for
from mcwalk.sim.run_metrics import RunMetrics, hand_force_summary, percentiles


class Disturbance(Protocol):
    """What a robustness campaign may do to a run (see :mod:`mcwalk.sim.disturbances`)."""

    def configure(self, loop: ClosedLoop) -> None:
        """Change the simulation (friction) or the controller's model (mass), once.

        Called after the model and the twin are loaded, before the controller is built.
        """

    def before_step(self, loop: ClosedLoop) -> None:
        """Before every physics step: apply external forces (``data.xfrc_applied``)."""

    def corrupt(self, loop: ClosedLoop, com: np.ndarray,
                com_vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The CoM position and velocity the controller measures (noise, offset, delay)."""


class LoopObserver(Protocol):
    """What a recorder gets from the loop (every method optional in spirit)."""

    def on_physics(self, loop: ClosedLoop) -> None:
        """After an IK tick (the loop's sampling instant)."""

    def on_mpc(self, loop: ClosedLoop, update: MpcUpdate) -> None:
        """After an MPC tick."""


class ClosedLoop:
    """One closed-loop run of a scenario with a planner.

    Args:
        scenario: The (closed-loop) scenario.
        planner_name: ``aqp`` or ``fpp-sca``.
        options: Loop settings.
        seed: Seed of the run's random generator (noise, when enabled).
    """

    def __init__(self, scenario: Scenario, planner_name: str, options: LoopOptions | None = None,
                 seed: int = 0) -> None:
        from mcwalk.models import constants as names
        from mcwalk.models import load_model, load_twin
        from mcwalk.models.variants import get_variant

        self.scenario = scenario
        self.planner_name = planner_name
        self.options = o = options or loop_options_for(scenario, planner_name)
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.variant = get_variant(scenario.robot_variant)
        self.model = load_model(scenario, variant=scenario.robot_variant)
        self.data = mujoco.MjData(self.model)
        key = self.model.key(names.HALF_SITTING).id
        mujoco.mj_resetDataKeyframe(self.model, self.data, key)
        mujoco.mj_forward(self.model, self.data)
        self.twin = load_twin(scenario.robot_variant)
        self.mass = self.twin.total_mass if scenario.mass is None else float(scenario.mass)
        self.names = names
        self.t = 0.0
        if o.disturbance is not None:
            o.disturbance.configure(self)
        self.n_ik = max(1, int(round(o.ik_period / self.model.opt.timestep)))
        if abs(self.n_ik * self.model.opt.timestep - o.ik_period) > 1e-9:
            # Else the IK would run every n_ik steps while the velocity filter, dL/dt and
            # the hands' rate limit assumed ik_period.
            raise InputError(f"ik_period {o.ik_period} s is not a multiple of the physics "
                             f"time step {self.model.opt.timestep} s")
        self.n_mpc = int(round(scenario.dt / self.model.opt.timestep))
        if abs(self.n_mpc * self.model.opt.timestep - scenario.dt) > 1e-9:
            raise InputError(f"scenario dt {scenario.dt} s is not a multiple of the physics "
                             f"time step {self.model.opt.timestep} s")
        unknown = [c.name for c in scenario.contact_plan.contacts
                   if c.name not in names.CONTACT_SITE_OF]
        if unknown:
            raise InputError(f"scenario '{scenario.name}': contact '{unknown[0]}' has no site "
                             f"on the robot. Available contacts: "
                             f"{', '.join(names.CONTACT_SITE_OF)}")
        self.ik = WholeBodyIk(self.model, self.data.qpos.copy(), names.CONTACT_SITES,
                              names.TORSO_BODY, names.LEGS, names.VELOCITY_LIMITS,
                              o.ik)
        self.limbs = LimbMotion(scenario.contact_plan, o.limbs)
        key_options = scenario.planner_options.get(planner_name.replace("-", "_"), {})
        hold_planner = (None if o.hold_planner_options is None else make_planner(
            planner_name, {**key_options, **o.hold_planner_options}))
        self.mpc = RecedingHorizonMpc(
            scenario, make_planner(planner_name, key_options), self.mass,
            MpcOptions(horizon_steps=o.horizon_steps, budget_ms=o.mpc_budget_ms,
                       tick_ms=scenario.dt * 1e3,
                       forced_failures=o.forced_mpc_failures, warm_start=o.warm_start,
                       reject_unbalanced=o.reject_unbalanced, cold_retry=o.cold_retry,
                       near_steps=o.near_steps,
                       near_sole_size=o.near_sole_size,
                       free_intermediate_end_velocity=o.free_intermediate_end_velocity,
                       toe_off_time=o.limbs.toe_off_time,
                       toe_off_time_by_contact=o.limbs.toe_off_time_by_contact,
                       toe_off_min_lead=o.limbs.toe_off_min_lead,
                       toe_off_pivot=o.limbs.toe_off_pivot,
                       toe_off_support=o.toe_off_support, toe_off_reach=o.toe_off_reach,
                       hold_sole_size=o.hold_sole_size, hold_lead=o.hold_lead,
                       reference_lead=o.reference_lead),
            hold_planner=hold_planner)
        self.fall = FallDetector(self.model, names.PELVIS_BODY, names.TORSO_BODY,
                                 names.FOOT_GEOMS + names.HAND_GEOMS,
                                 float(self.model.key(names.HALF_SITTING).qpos[2]),
                                 scenario.terrain)
        self.qpos_cmd = self.data.qpos.copy()
        self.ctrl_joint = np.array([self.model.actuator_trnid[a, 0]
                                    for a in range(self.model.nu)])
        self.qadr = self.model.jnt_qposadr[self.ctrl_joint]
        self.dofadr = self.model.jnt_dofadr[self.ctrl_joint]
        self.vel_limit = np.array([names.VELOCITY_LIMITS[self.model.joint(j).name]
                                   for j in self.ctrl_joint])
        self.force_limit = np.abs(self.model.actuator_forcerange[:, 1])
        #: kv / kp of each position servo, in [s] (biasprm = [0, -kp, -kv]).
        self.damping_time = -self.model.actuator_biasprm[:, 2] / self.model.actuator_gainprm[:, 0]
        self.qd_cmd = np.zeros(self.model.nu)
        #: The planned flights (intervals where the contact plan has no foot active, [s])
        #: and the measured take-offs and touchdowns.
        self.flights = FlightPhases(flight_intervals(scenario.contact_plan, scenario.duration,
                                                     self.model.opt.timestep),
                                    scenario.dt, o)
        self.metrics = RunMetrics()
        self._needed_plan: Plan | None = None
        self._needed_cache: dict[tuple[int, int], np.ndarray] = {}
        #: The measured forces on the soles and the hands.
        self.forces = ContactForces(self.model, self.data, names.FOOT_GEOMS + names.HAND_GEOMS)
        #: The IK's limb targets: the planned trajectories, corrected on measures.
        self.limb_targets = LimbTargets(scenario, o, self.limbs, self.model, self.data,
                                        self.forces, names.CONTACT_SITE_OF)
        self.fell: str | None = None
        self.com = np.zeros(3)
        self.com_true = np.zeros(3)
        self.com_vel = np.zeros(3)
        self.com_vel_filtered = np.zeros(3)
        self.angular_momentum = np.zeros(3)
        self.dldt = np.zeros(3)
        self.com_target = np.zeros(3)
        self._com_offset = np.zeros(2)  # settle_com_offset_tau's filtered gap
        self.last_update: MpcUpdate | None = None
        self._previous_plan: Plan | None = None
        self._tick_time = 0.0
        self.reference: ComSample | None = None

    # ------------------------------------------------------------------ measurements

    def measure(self) -> None:
        """Update the measured centroidal state from the Pinocchio twin."""
        state = self.twin.from_mujoco_state(self.data.qpos, self.data.qvel)
        self.com_true = state.position_com_in_world
        self.com = state.position_com_in_world
        self.com_vel = state.velocity_com_in_world
        if self.options.disturbance is not None:
            self.com, self.com_vel = self.options.disturbance.corrupt(self, self.com,
                                                                      self.com_vel)
        tau = self.options.velocity_filter_tau
        if tau > 0.0 and self.t > 0.0:
            w = self.options.ik_period / (tau + self.options.ik_period)
            self.com_vel_filtered = (1.0 - w) * self.com_vel_filtered + w * self.com_vel
        else:
            self.com_vel_filtered = self.com_vel.copy()
        previous = self.angular_momentum
        self.angular_momentum = state.angular_momentum_about_com_in_world
        self.dldt = (self.angular_momentum - previous) / self.options.ik_period

    # ------------------------------------------------------------------ control

    def _ballistic_reference(self, t: float) -> ComSample | None:
        """The reference from the plan's ballistic arc around a flight (or ``None``)."""
        plan = self.mpc.plan
        if plan is None or not self.options.ballistic_reference:
            return None
        return ballistic_reference(plan, t, self.flights.intervals,
                                   np.asarray(self.scenario.gravity, dtype=float))

    def com_reference(self, t: float) -> ComSample:
        """The plan's CoM at ``t``, blended from the previous plan after a tick.

        Around a planned flight, the ballistic reference (``ballistic_reference``).
        """
        ballistic = self._ballistic_reference(t)
        if ballistic is not None:
            return ballistic
        ref = self.mpc.reference(t)
        blend = self.options.reference_blend_time
        if blend <= 0.0 or self._previous_plan is None or t - self._tick_time >= blend:
            return ref
        old = sample_plan(self._previous_plan, t)
        w = smoothstep((t - self._tick_time) / blend)
        return ComSample(position=(1.0 - w) * old.position + w * ref.position,
                         velocity=(1.0 - w) * old.velocity + w * ref.velocity,
                         acceleration=(1.0 - w) * old.acceleration + w * ref.acceleration)

    def ik_targets(self, t: float) -> IkTargets:
        """CoM (reference + DCM correction) and limb targets at time ``t``.

        In flight (:meth:`~mcwalk.sim.flight_phases.FlightPhases.mode`, and
        ``landing_deceleration``) there is no CoM task and no DCM correction; the IK's
        base is held on the measured one, and each foot is commanded
        ``flight_com_height`` below the measured CoM (never below its swing trajectory),
        at the horizontal position of its swing trajectory. In a
        landing the CoM height target is the landing's deceleration profile. In flight and
        just after the touchdown the legs may get a posture cost of their own
        (``flight_leg_posture_cost``).
        """
        ref = self.reference = self.com_reference(t)
        mode = self.flights.mode(t, self.forces.touching, self.com, self.com_vel)
        if mode == "landing":
            z, vz = self.flights.landing_height(t)
            ref = replace(ref, position=np.array([ref.position[0], ref.position[1], z]),
                          velocity=np.array([ref.velocity[0], ref.velocity[1], vz]))
            self.reference = ref
        limbs = self.limb_targets.at(t, mode == "flight", self.com)
        leg_posture = self.flights.leg_posture(t, mode)
        if mode == "flight":
            self.com_target = ref.position.copy()
            return IkTargets(com=self.com_target, limbs=limbs, torso_yaw=0.0,
                             track_com=False, anchor_full=True, leg_posture_cost=leg_posture)
        g = abs(self.scenario.gravity[2])
        # The support height of the last MPC tick's horizon (sampling the contact plan at
        # every IK tick would cost more than the IK).
        support = 0.0 if self.last_update is None else float(
            self.last_update.horizon.contacts.support_height[0])
        height = max(ref.position[2] - support, 0.3)
        omega = np.sqrt(g / height)
        xi = self.com + self.com_vel / omega
        xi_ref = ref.position + ref.velocity / omega
        target = ref.position.copy()
        target[:2] -= self.options.k_dcm * (xi - xi_ref)[:2]
        if self.options.settle_com_offset_tau > 0.0 and t >= self.scenario.duration:
            target[:2] += self._settle_offset()
        if self.options.stance_max_height is not None:
            target[2] = min(target[2], support + self.options.stance_max_height)
        self.com_target = target
        return IkTargets(com=target, limbs=limbs, torso_yaw=self._torso_yaw_target(),
                         leg_posture_cost=leg_posture)

    def _torso_yaw_target(self) -> float:
        """The IK's torso yaw target, in [rad] (``torso_yaw_feedback``; 0 when off)."""
        gain = self.options.torso_yaw_feedback
        if gain == 0.0:
            return 0.0
        lag = _base_yaw(self.data.qpos) - _base_yaw(self.ik.configuration.q)
        return -gain * float(np.arctan2(np.sin(lag), np.cos(lag)))

    def _settle_offset(self) -> np.ndarray:
        """The settle time's CoM target offset (see ``settle_com_offset_tau``), in [m]."""
        o = self.options
        root = int(self.model.jnt_bodyid[0])  # the free joint's body: the robot's subtree
        gap = self.ik.configuration.data.subtree_com[root][:2] - self.com[:2]
        w = o.ik_period / (o.settle_com_offset_tau + o.ik_period)
        self._com_offset += w * (gap - self._com_offset)
        return np.clip(self._com_offset, -o.settle_com_offset_max, o.settle_com_offset_max)

    def mpc_tick(self) -> MpcUpdate:
        """Solve the MPC from the measured CoM."""
        start = time.perf_counter()
        self._previous_plan, self._tick_time = self.mpc.plan, self.t
        position, velocity = self.com.copy(), self.com_vel_filtered.copy()
        landed = self.flights.landed(self.t)
        if self.options.height_from_plan and self.mpc.plan is not None and not landed:
            ref = self.mpc.reference(self.t)
            position[2], velocity[2] = ref.position[2], ref.velocity[2]
        solver_before = self.mpc.solver_time_s
        update = self.mpc.update(self.t, position, velocity)
        self.metrics.mpc_s += time.perf_counter() - start
        self.metrics.mpc_solver_s += self.mpc.solver_time_s - solver_before
        self.metrics.mpc_ms.append(update.solve_ms)
        self.last_update = update
        return update

    def ik_tick(self) -> None:
        """One IK step; its joint targets go to the position servos."""
        start = time.perf_counter()
        targets = self.ik_targets(self.t)
        try:
            q = self.ik.step(self.data.qpos, targets, self.options.ik_period)
        except SolverError:
            q = self.qpos_cmd  # keep the previous command
        if np.isfinite(q).all():
            previous = self.qpos_cmd[self.qadr]
            self.qpos_cmd = q
            if self.options.velocity_feedforward > 0.0:
                qd = (q[self.qadr] - previous) / self.options.ik_period
                w = self.options.ik_period / (self.options.velocity_feedforward_tau
                                              + self.options.ik_period)
                self.qd_cmd = (1.0 - w) * self.qd_cmd + w * qd
        self.data.ctrl[:] = self.qpos_cmd[self.qadr]
        window = self.options.feedforward_window
        if self.options.velocity_feedforward > 0.0 and (
                window <= 0.0 or self.flights.ahead(self.t, window)):
            self.data.ctrl[:] += (self.options.velocity_feedforward * self.damping_time
                                  * self.qd_cmd)
        elapsed = time.perf_counter() - start
        self.metrics.ik_s += elapsed
        self.metrics.ik_ms.append(elapsed * 1e3)

    def _hand_forces(self) -> None:
        """During a hand's planned phase, its planned and measured normal forces, in [N]."""
        plan = self.mpc.plan
        if plan is None or plan.alpha is None:
            return
        duration = self.scenario.duration
        for index, contact in enumerate(self.scenario.contact_plan.contacts):
            if contact.kind != "point":
                continue
            phase = contact.active_phase(self.t, duration)
            if phase is None:
                continue
            k = int(np.clip(np.rint((self.t - plan.times[0]) / self.scenario.dt), 0,
                            plan.num_steps))
            owner = self.last_update.horizon.contacts.contact_of_point \
                if self.last_update is not None else None
            if owner is None or owner.shape[0] != plan.alpha.shape[1]:
                continue
            col = int(np.flatnonzero(owner == index)[0])
            normal = phase.unit_normal
            planned = float(plan.alpha[k, col] * (plan.com[k] - phase.position) @ normal)
            # The hand contacts' geoms are named as the contacts (models.constants).
            measured = float(self.forces.on(contact.name) @ normal)
            self.metrics.hand_force.setdefault(contact.name, []).append(
                (self.t, planned, measured,
                 float(self.needed_contact_force(plan, k, index) @ normal)))

    def needed_contact_force(self, plan: Plan, k: int, contact: int) -> np.ndarray:
        """The least force of point contact ``contact`` balancing ``plan``'s instant ``k``.

        :func:`~mcwalk.controller.balance.needed_contact_force`, in world [N], shape (3,).
        Kept for the plan in use; the recorder reads it too.
        """
        if self._needed_plan is not plan:  # a new plan: its instants are other ones
            self._needed_plan, self._needed_cache = plan, {}
        key = (k, contact)
        cache = self._needed_cache
        if key not in cache:
            samples = self.scenario.contact_plan.sample(plan.times[k:k + 1])
            cache[key] = needed_contact_force(
                plan.com[k], plan.com_acc[k], samples.points[0], samples.active[0],
                samples.contact_of_point == contact, self.mass,
                np.asarray(self.scenario.gravity, dtype=float))
        return cache[key]

    def _accumulate(self) -> None:
        m = self.metrics
        self._hand_forces()
        ref = self.reference if self.reference is not None else self.mpc.reference(self.t)
        m.com_errors.append(float(np.linalg.norm(self.com_true - ref.position)))
        if self.t > self.options.ik_period * 2:
            m.max_dldt = max(m.max_dldt, float(np.linalg.norm(self.dldt)))
        torque = np.abs(self.data.actuator_force) / self.force_limit
        m.peak_torque_ratio = max(m.peak_torque_ratio, float(torque.max()))
        speed = np.abs(self.data.qvel[self.dofadr]) / self.vel_limit
        m.peak_velocity_ratio = max(m.peak_velocity_ratio, float(speed.max()))
        torso = self.data.xmat[self.model.body(self.names.TORSO_BODY).id].reshape(3, 3)
        yaw = float(np.degrees(np.arctan2(torso[1, 0], torso[0, 0])))
        m.max_torso_yaw_deg = max(m.max_torso_yaw_deg, abs(yaw))
        m.track_flight(self.t, self.forces.touching())

    # ------------------------------------------------------------------ run

    def run(self, observer: LoopObserver | None = None,
            progress: Callable[[float, float], None] | None = None) -> dict[str, Any]:
        """Simulate the scenario and the settle time; stop at a fall.

        Returns:
            The summary (the ``run --json`` fields, without ``log``).
        """
        total = self.scenario.duration + self.options.settle_time
        steps = int(round(total / self.model.opt.timestep))
        wall_start = time.perf_counter()
        self.measure()
        for step in range(steps):
            self.t = step * self.model.opt.timestep
            if step % self.n_ik == 0:
                self.measure()
                if step % self.n_mpc == 0:  # after the end: holding horizons
                    update = self.mpc_tick()
                    if observer is not None:
                        observer.on_mpc(self, update)
                self.ik_tick()
                self._accumulate()
                if observer is not None:
                    observer.on_physics(self)
                self.fell = self.fall.check(self.data)
                if self.fell is not None:
                    break
                if progress is not None and step % (self.n_mpc * 5) == 0:
                    progress(self.t, total)
            if self.options.disturbance is not None:
                self.options.disturbance.before_step(self)
            start = time.perf_counter()
            mujoco.mj_step(self.model, self.data)
            self.metrics.physics_s += time.perf_counter() - start
        self.measure()
        self.metrics.close_flight()  # still in the air at the end (or a fall)
        wall = time.perf_counter() - wall_start
        return self.summary(wall)

    def summary(self, wall_time_s: float) -> dict[str, Any]:
        """The ``run --json`` fields (SI units)."""
        m = self.metrics
        final_com = self.scenario.com_final_position
        final_feet = []
        for contact in self.scenario.contact_plan.contacts:
            if contact.kind != "rectangle":
                continue
            site = self.model.site(self.names.CONTACT_SITE_OF[contact.name]).id
            final_feet.append(float(np.linalg.norm(self.data.site_xpos[site]
                                                   - contact.phases[-1].position)))

        sim_time = self.t
        accepted = [u.plan.stats.qp_solves for u in self.mpc.updates if u.ok]
        return {
            "scenario": self.scenario.name,
            "planner": self.planner_name,
            "seed": self.seed,
            "fell": self.fell is not None,
            "fall_reason": self.fell,
            "sim_time_s": sim_time,
            "wall_time_s": wall_time_s,
            "realtime_factor": sim_time / wall_time_s if wall_time_s > 0 else 0.0,
            "mpc_updates": len(self.mpc.updates),
            "mpc_failures": self.mpc.failures,
            "mpc_unbalanced": self.mpc.unbalanced,
            "mpc_overruns": self.mpc.overruns,
            "mpc_solve_ms": percentiles(m.mpc_ms),
            # Convex subproblems per accepted tick (AQP's QPs, FPP-SCA's successions), mean.
            "mpc_subproblems_mean": float(np.mean(accepted)) if accepted else 0.0,
            "ik_solve_ms": percentiles(m.ik_ms),
            "com_tracking_rmse_m": float(np.sqrt(np.mean(np.square(m.com_errors))))
            if m.com_errors else 0.0,
            "final_com_error_m": float(np.linalg.norm(self.com_true - final_com)),
            "final_foot_error_m": max(final_feet) if final_feet else 0.0,
            "max_angular_momentum_rate": m.max_dldt,
            "peak_torque_ratio": m.peak_torque_ratio,
            "peak_velocity_ratio": m.peak_velocity_ratio,
            "max_torso_yaw_deg": m.max_torso_yaw_deg,
            "robot_variant": self.variant.name,
            "longest_flight_s": max((b - a for a, b in m.flights), default=0.0),
            "flights_s": [[a, b] for a, b in m.flights if b - a >= 0.02],
            "hand_force": {name: hand_force_summary(rows)
                           for name, rows in m.hand_force.items() if rows},
            "wall_split_s": {"physics": m.physics_s, "ik": m.ik_s, "mpc": m.mpc_s,
                             "other": max(wall_time_s - m.physics_s - m.ik_s - m.mpc_s, 0.0)},
            # The part of wall_split_s["mpc"] spent inside OSQP or Clarabel (their set-ups,
            # data updates and solves); the rest of the MPC's time is ours, in Python.
            "mpc_solver_s": m.mpc_solver_s,
        }


def _base_yaw(qpos: np.ndarray) -> float:
    """The yaw of the free joint's quaternion (MuJoCo's ``w, x, y, z`` at ``qpos[3:7]``), [rad]."""
    w, x, y, z = qpos[3:7]
    return float(np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))
