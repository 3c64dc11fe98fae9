"""The whole-body IK: mink tasks for the CoM, the feet, the hands, the torso and a posture.

Each call integrates one differential-IK step of the kinematic configuration the
controller commands. Its floating base is re-anchored to the measured one at every step
(position and orientation), so the joint targets always move the *real* robot's CoM and
limbs towards their targets; the joints themselves are integrated from the previous
command. The task weights are the ratios that matter: feet in contact dominate, then the
CoM, the torso orientation (the paper assumes a negligible angular momentum rate), the
hands, and a light posture task resolves the redundancy.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import daqp
import mink
import mujoco
import numpy as np
import qpsolvers

from mcwalk.controller.contact_plan import FloatArray
from mcwalk.controller.limb_motion import LimbTarget, smoothstep
from mcwalk.errors import InputError, SolverError


@dataclass(frozen=True)
class IkOptions:
    """Weights and settings of the whole-body IK.

    Attributes:
        com_cost: CoM task cost, in [cost]/[m].
        foot_position_cost: Foot task position cost, in [cost]/[m].
        foot_orientation_cost: Foot task orientation cost, in [cost]/[rad].
        swing_foot_position_cost: Position cost of a foot not in contact (swinging), in
            [cost]/[m] (``None``: ``foot_position_cost``). Below ``com_cost`` the IK
            lifts a swing foot with the swing leg only: at the feet's cost, when the swing
            leg's joints reach their velocity limits, it lifts the foot by raising the
            whole body (it extends the stance knee and the CoM leaves its target).
        swing_foot_orientation_cost: Orientation cost of a swinging foot, in [cost]/[rad]
            (``None``: ``foot_orientation_cost``).
        hand_position_cost: Hand task position cost, in [cost]/[m].
        hand_orientation_cost: Cost on the direction of the forearm (rotations about the
            hand's own x axis are free), in [cost]/[rad].
        torso_orientation_cost: Torso orientation cost, in [cost]/[rad].
        posture_cost: Posture task cost of the legs, in [cost]/[rad].
        posture_cost_upper: Posture cost of the trunk, head and arms, in [cost]/[rad]: the
            CoM is moved with the legs, not by swinging the arms.
        joint_posture_cost: Posture cost of individual joints, by joint name, in
            [cost]/[rad], in place of ``posture_cost`` or ``posture_cost_upper`` (``None``:
            none). With the light leg cost, the IK reaches a far hand target partly by
            turning the body on the hip-yaw joints.
        com_gain: Fraction of the CoM error corrected per IK step (mink task gain).
        limb_gain: Same for the feet and hands.
        torso_gain: Same for the torso orientation.
        damping: Levenberg-Marquardt damping of the IK QP.
        solver: QP solver used by mink (``daqp``, ``osqp``, ...).
        velocity_limit_scale: Joint velocity limits as a multiple of the URDF's (None:
            no velocity limit).
        anchor_rate: How fast the IK's floating base is pulled towards the measured one,
            in [1/s]: at every step a fraction ``anchor_rate * dt`` of the gap (position,
            and orientation along the geodesic) is closed. ``inf`` re-anchors fully at
            every step, 0 leaves the IK's base open loop. Full re-anchoring closes a stiff
            loop through the weak hip-yaw servos that chatters; none lets slips and yaw
            drift accumulate; a rate of a few per second removes drift only.
        hand_cost_ramp_time: If > 0, a hand task's position and orientation costs go from 0
            to ``hand_position_cost`` / ``hand_orientation_cost`` (minimum jerk) over this
            long from the step the hand gets a target (its approach's start), in [s];
            0 (default): the full costs at once. At once, the hand's target 0.4-0.5 m from
            the arm and the forearm's direction make the IK move its floating base by
            several centimetres in one step (its CoM 9.5 cm up at the approach's start on
            the stairs ramp at 10 cm), and the servos' jolt lifts the feet off the ground.
    """

    com_cost: float = 10.0
    foot_position_cost: float = 30.0
    foot_orientation_cost: float = 10.0
    swing_foot_position_cost: float | None = None
    swing_foot_orientation_cost: float | None = None
    hand_position_cost: float = 30.0
    hand_orientation_cost: float = 0.0
    torso_orientation_cost: float = 2.0
    posture_cost: float = 0.05
    posture_cost_upper: float = 2.0
    joint_posture_cost: Mapping[str, float] | None = None
    com_gain: float = 0.3
    limb_gain: float = 1.0
    torso_gain: float = 0.3
    damping: float = 1e-3
    solver: str = "daqp"
    velocity_limit_scale: float | None = 3.0
    anchor_rate: float = 2.0
    hand_cost_ramp_time: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.hand_cost_ramp_time) and self.hand_cost_ramp_time >= 0.0):
            raise InputError(f"hand_cost_ramp_time must be >= 0 s, got {self.hand_cost_ramp_time}")


@dataclass
class IkTargets:
    """What the IK tracks at one instant (world frame).

    Attributes:
        com: CoM target, in [m].
        limbs: Target per contact site name (``None``: no task for that limb).
        torso_yaw: Heading of the torso, in [rad].
        track_com: Whether the CoM task is used (not in flight: no joint motion moves
            the CoM of a robot in the air).
        anchor_full: Re-anchor the IK's floating base fully on the measured one at this
            step, and hold it there during the step (a stiff task on the root body): in
            flight the limbs are placed relative to the real body by the joints alone.
        leg_posture_cost: If set, the posture cost of every leg joint at this step, in
            [cost]/[rad], in place of ``posture_cost`` (and of ``joint_posture_cost``'s leg
            entries); ``None``: the options' costs.
    """

    com: FloatArray
    limbs: Mapping[str, LimbTarget | None] = field(default_factory=dict)
    torso_yaw: float = 0.0
    track_com: bool = True
    anchor_full: bool = False
    leg_posture_cost: float | None = None


class _StepBounds:
    """The IK's joint limits as bounds ``lower <= dq <= upper`` on the step.

    mink's ``ConfigurationLimit`` and ``VelocityLimit`` write them as rows ``[P; -P]`` of
    ``G dq <= h``, every row a single +-1 on one DoF; here they are the same limits as
    bounds, with ``h`` computed as mink does: ``gain * (q_max - q)`` and ``gain * (q -
    q_min)`` from ``mj_differentiatePos``, and ``dt * v_max``. DAQP treats bounds apart
    from general constraints: a solve takes about 38 instead of 67 us here, with the same
    solution to 1e-12 (tested), and the 124 rows are not built at each step.

    Args:
        model: The MuJoCo model (hinge and slide joints limited; no ball joint).
        velocity_limits: Joint velocity limits, in [rad/s], by joint name (``None``: none).
    """

    def __init__(self, model: mujoco.MjModel,
                 velocity_limits: Mapping[str, float] | None) -> None:
        if np.any(model.jnt_type == mujoco.mjtJoint.mjJNT_BALL):
            raise InputError("whole-body IK: ball joints are not supported")
        self.model = model
        limit = mink.ConfigurationLimit(model)
        self.indices = np.asarray(limit.indices, dtype=int)
        self.gain = float(limit.gain)
        self.q_lower, self.q_upper = limit.lower, limit.upper
        self.velocity: tuple[np.ndarray, np.ndarray] | None = None
        if velocity_limits:
            velocity = mink.VelocityLimit(model, dict(velocity_limits))
            self.velocity = (np.asarray(velocity.indices, dtype=int),
                             np.asarray(velocity.limit, dtype=float))

    def bounds(self, q: FloatArray, dt: float) -> tuple[FloatArray, FloatArray]:
        """``(lower, upper)`` on the step ``dq`` from the configuration ``q``, shape (nv,)."""
        nv = self.model.nv
        delta_max = np.empty(nv)
        mujoco.mj_differentiatePos(m=self.model, qvel=delta_max, dt=1.0, qpos1=q,
                                   qpos2=self.q_upper)
        delta_min = np.empty(nv)
        mujoco.mj_differentiatePos(m=self.model, qvel=delta_min, dt=1.0,
                                   qpos1=self.q_lower, qpos2=q)
        upper = np.full(nv, np.inf)
        lower = np.full(nv, -np.inf)
        upper[self.indices] = self.gain * delta_max[self.indices]
        lower[self.indices] = -(self.gain * delta_min[self.indices])
        if self.velocity is not None:
            index, v_max = self.velocity
            upper[index] = np.minimum(upper[index], dt * v_max)
            lower[index] = np.maximum(lower[index], -(dt * v_max))
        return lower, upper


#: What DAQP takes for an infinite bound.
_DAQP_INF = 1e30


def _solve_qp(problem: qpsolvers.Problem, solver: str) -> FloatArray | None:
    """The QP's solution (``None`` if none was found).

    DAQP is called directly when the problem has bounds and no other constraint (the IK's
    joint limits, :class:`_StepBounds`): qpsolvers' wrapper costs 17 us of a solve here,
    and gives the same solution to 1e-12 (tested). Other solvers go through qpsolvers.
    """
    if solver == "daqp" and problem.A is None and problem.G is None \
            and problem.lb is not None and problem.ub is not None:
        n = problem.P.shape[0]
        upper = np.minimum(problem.ub, _DAQP_INF)
        lower = np.maximum(problem.lb, -_DAQP_INF)
        x, _, exitflag, _ = daqp.solve(problem.P, problem.q, np.zeros((0, n)), upper, lower,
                                       np.zeros(n, dtype=ctypes.c_int))
        return np.asarray(x) if exitflag > 0 else None
    result = qpsolvers.solve_problem(problem, solver=solver)
    return np.asarray(result.x) if result.found and result.x is not None else None


def _slerp(a: FloatArray, b: FloatArray, w: float, out: FloatArray) -> FloatArray:
    """Quaternion (wxyz) interpolation from ``a`` towards ``b`` by fraction ``w``."""
    if np.dot(a, b) < 0.0:
        b = -b
    if w >= 1.0:
        out[:] = b
        return out
    dq = np.empty(3)
    mujoco.mju_subQuat(dq, b, a)  # b = a * exp(dq)
    mujoco.mju_copy(out, a)
    mujoco.mju_quatIntegrate(out, dq, w)
    return out


class WholeBodyIk:
    """Differential IK on the robot's MuJoCo model with mink.

    Args:
        model: The MuJoCo model (the simulation's scene model is fine).
        posture: The reference joint configuration ``qpos`` (e.g. ``half_sitting``).
        site_names: The contact sites that may get a task.
        torso_body: Name of the body whose orientation is regulated.
        leg_joints: Joints with the light posture cost (the others get the upper one).
        velocity_limits: Joint velocity limits, in [rad/s], by joint name.
        options: Weights and settings.
    """

    def __init__(self, model: mujoco.MjModel, posture: FloatArray, site_names: tuple[str, ...],
                 torso_body: str, leg_joints: tuple[str, ...],
                 velocity_limits: Mapping[str, float] | None = None,
                 options: IkOptions | None = None) -> None:
        self.model = model
        self.options = o = options or IkOptions()
        self.configuration = mink.Configuration(model, np.array(posture, dtype=float))
        self.com_task = mink.ComTask(cost=o.com_cost, gain=o.com_gain)
        self.limb_tasks = {
            name: mink.FrameTask(name, "site", position_cost=o.foot_position_cost,
                                 orientation_cost=o.foot_orientation_cost, gain=o.limb_gain)
            for name in site_names
        }
        self.torso_task = mink.FrameTask(torso_body, "body", position_cost=0.0,
                                         orientation_cost=o.torso_orientation_cost,
                                         gain=o.torso_gain)
        cost = np.full(model.nv, o.posture_cost_upper)
        joint_costs = o.joint_posture_cost or {}
        cost[:6] = 0.0
        leg_dofs: list[int] = []
        for j in range(model.njnt):
            if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_FREE:
                continue
            name = model.joint(j).name
            if name in leg_joints:
                leg_dofs.append(int(model.jnt_dofadr[j]))
                cost[model.jnt_dofadr[j]] = o.posture_cost
            if name in joint_costs:
                cost[model.jnt_dofadr[j]] = joint_costs[name]
        unknown = set(joint_costs) - {model.joint(j).name for j in range(model.njnt)}
        if unknown:
            raise InputError(f"IK joint_posture_cost: no joint named "
                             f"{', '.join(sorted(unknown))} in the model")
        self.posture_task = mink.PostureTask(model, cost=cost)
        self._posture_cost = cost
        self._leg_dofs = np.array(leg_dofs, dtype=int)
        self._leg_posture_cost: float | None = None  # the override in use
        root = model.body(int(model.jnt_bodyid[0])).name
        self.base_task = mink.FrameTask(root, "body", position_cost=1e3, orientation_cost=1e3,
                                        gain=1.0)
        self._limb_kind: dict[str, tuple[bool, float, float, float]] = {}
        self._hand_time: dict[str, float] = {}  # hand site -> time with a target, in [s]
        self._limb_target: dict[str, tuple[bytes, bytes, mink.SO3]] = {}  # by their bytes
        self._torso_yaw: float | None = None  # the yaw of the torso task's current target
        self.posture_task.set_target(np.array(posture, dtype=float))
        scaled = ({k: v * o.velocity_limit_scale for k, v in velocity_limits.items()}
                  if velocity_limits and o.velocity_limit_scale is not None else None)
        self.step_bounds = _StepBounds(model, scaled)

    def _set_limb_target(self, name: str, task: mink.FrameTask, target: LimbTarget) -> None:
        """Set ``task``'s target to ``target``, reusing what is unchanged since the last step.

        A stance foot's target stays the same for many steps, a pressing hand's rotation
        too: the SE3 is not rebuilt for the first, the SO3 not for the second.
        """
        # Compared by their bytes (0.3 us; np.array_equal takes 4 us here): a
        # value written differently (-0.0 for 0.0) only rebuilds the same target.
        position, rotation = target.position.tobytes(), target.rotation.tobytes()
        last = self._limb_target.get(name)
        so3 = None
        if last is not None and last[1] == rotation:
            if last[0] == position:
                return
            so3 = last[2]
        if so3 is None:
            so3 = mink.SO3.from_matrix(target.rotation)
        self._limb_target[name] = (position, rotation, so3)
        task.set_target(mink.SE3.from_rotation_and_translation(so3, target.position))

    def step(self, qpos_measured: FloatArray, targets: IkTargets, dt: float) -> FloatArray:
        """One IK step: re-anchor the base, solve, integrate; returns the commanded ``qpos``.

        Args:
            qpos_measured: The measured configuration (only its free joint is used).
            targets: Task targets.
            dt: Integration step, in [s].

        Raises:
            SolverError: mink found no solution, or the result is not finite.
        """
        rate = np.inf if targets.anchor_full else self.options.anchor_rate
        if rate > 0.0:
            q = self.configuration.q.copy()
            w = min(1.0, rate * dt)
            q[:3] += w * (qpos_measured[:3] - q[:3])
            q[3:7] = _slerp(q[3:7], qpos_measured[3:7], w, np.empty(4))
            self.configuration.update(q)
        self.com_task.set_target(np.asarray(targets.com, dtype=float))
        if targets.leg_posture_cost != self._leg_posture_cost:
            self._leg_posture_cost = targets.leg_posture_cost
            cost = self._posture_cost.copy()
            if targets.leg_posture_cost is not None:
                cost[self._leg_dofs] = targets.leg_posture_cost
            self.posture_task.set_cost(cost)
        tasks: list[mink.Task] = ([self.com_task, self.posture_task] if targets.track_com
                                  else [self.posture_task])
        o = self.options
        for name, task in self.limb_tasks.items():
            target = targets.limbs.get(name)
            is_foot = "sole" in name
            if target is None:
                self._hand_time.pop(name, None)
                continue
            ramp = 1.0
            if not is_foot and o.hand_cost_ramp_time > 0.0:
                elapsed = self._hand_time.get(name, 0.0) + dt
                self._hand_time[name] = elapsed
                ramp = smoothstep(elapsed / o.hand_cost_ramp_time)
            swinging = is_foot and not target.in_contact
            foot_cost = (o.swing_foot_position_cost if swinging
                         and o.swing_foot_position_cost is not None else o.foot_position_cost)
            rot_cost = (o.swing_foot_orientation_cost if swinging
                        and o.swing_foot_orientation_cost is not None
                        else o.foot_orientation_cost)
            kind = (is_foot, foot_cost, rot_cost, ramp)
            if self._limb_kind.get(name) != kind:  # set costs only when they change
                self._limb_kind[name] = kind
                if is_foot:
                    task.set_position_cost(foot_cost)
                    task.set_orientation_cost(rot_cost)
                else:
                    task.set_position_cost(ramp * o.hand_position_cost)
                    task.set_orientation_cost([0.0, ramp * o.hand_orientation_cost,
                                               ramp * o.hand_orientation_cost])
            self._set_limb_target(name, task, target)
            tasks.append(task)
        if targets.anchor_full:
            self.base_task.set_target_from_configuration(self.configuration)
            tasks.append(self.base_task)
        if targets.torso_yaw != self._torso_yaw:  # the same SE3 target as long as the yaw is
            self._torso_yaw = targets.torso_yaw
            c, s = np.cos(targets.torso_yaw), np.sin(targets.torso_yaw)
            torso = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            self.torso_task.set_target(mink.SE3.from_rotation_and_translation(
                mink.SO3.from_matrix(torso), np.zeros(3)))
        tasks.append(self.torso_task)
        # mink.solve_ik without its per-call check of the configuration against the joint
        # limits (a warning only, 4 % of the IK's time): the step's bounds (mink's
        # configuration and velocity limits, as bounds) keep the integrated configuration
        # inside them.
        problem = mink.build_ik(self.configuration, tasks, dt, o.damping, limits=[])
        problem.lb, problem.ub = self.step_bounds.bounds(self.configuration.q, dt)
        x = _solve_qp(problem, o.solver)
        if x is None:
            raise SolverError(o.solver, "no solution", "whole-body IK: no QP solution")
        velocity = x / dt
        if not np.isfinite(velocity).all():
            raise SolverError(o.solver, "non-finite", "whole-body IK velocity")
        self.configuration.integrate_inplace(velocity, dt)
        return self.configuration.q.copy()
