"""The loop observer that records a closed-loop run through a :class:`Recorder`.

What is logged, and when (the loop calls :meth:`RunRecorder.on_physics` after every IK tick,
250 Hz by default, and :meth:`RunRecorder.on_mpc` after every MPC tick, 10 Hz). A topic
family at ``hz`` is logged every ``floor(ik_rate / hz)`` IK ticks, so at least at ``hz``:

- every MPC tick: ``/com/plan`` (and its line on ``/scene``), ``/mpc``, ``/contacts`` and
  ``/balance``; then the file is flushed (once per MPC update: crash safety);
- ``tf_hz`` (125 Hz): ``/tf``, world -> ``base`` (the pelvis) and world -> every other
  body (a flat tree: MuJoCo has the world poses at hand; parent-relative transforms would
  cost a quaternion product per body and tick);
- ``state_hz`` (50 Hz): ``/com/measured``; ``/com/reference`` (the CoM target given to
  the IK, i.e. the plan plus the capture-point correction, with the plan's velocity);
  ``/zmp``, the projected ZMP (10) of the measured CoM pushed along ``g - xdd_ref``
  (the plan's acceleration) onto the support height of the plan's nearest instant;
- ``qpos_hz`` (31.25 Hz): ``/qpos`` and ``/joint_states`` (the video replays ``/qpos`` at
  30 fps);
- ``contacts_hz`` (50 Hz): ``/contacts`` (per contact: planned and measured force,
  measured point; for a hand also the least force the planned CoM needs), ``/balance``;
- ``scene_hz`` (25 Hz): ``/scene`` (support polygons, contact points, force arrows,
  CoM, ZMP);
- with ``/tf``: ``/ik`` (the solve time of that IK tick).

Planned force of contact ``c`` at time ``t``: ``sum_{j in c} alpha_j (x - c_j)`` over the
contact's points, from the current plan at its instant nearest to ``t`` (``x`` the planned
CoM there). The oracle residual on ``/balance`` is :func:`check_balance`'s on the same
plan instant. At the end, :meth:`RunRecorder.finish` logs ``/status`` and ``/summary`` and
closes the file.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from mcwalk.controller.balance import check_balance, projected_zmp
from mcwalk.controller.horizon import Horizon
from mcwalk.controller.mpc import MpcUpdate
from mcwalk.controller.plan import Plan
from mcwalk.controller.scenario import Scenario
from mcwalk.sim import log_topics as topics
from mcwalk.sim.loop import ClosedLoop
from mcwalk.sim.recorder import Recorder
from mcwalk.sim.tf_encoding import FrameTransformsEncoder

WORLD_FRAME = "world"
BASE_FRAME = "base"
"""Frame name of the root body (the pelvis) on ``/tf`` (the Foxglove layout follows it)."""


@dataclass(frozen=True)
class RecordingRates:
    """Minimum rate of each topic family, in [Hz] (see the module docstring)."""

    tf_hz: float = 125.0
    state_hz: float = 50.0
    qpos_hz: float = 31.25
    contacts_hz: float = 50.0
    scene_hz: float = 25.0

    def every(self, ik_rate_hz: float) -> dict[str, int]:
        """IK ticks between two messages of each family, at an IK rate in [Hz]."""
        return {name.removesuffix("_hz"): max(1, int(ik_rate_hz / hz + 1e-9))
                for name, hz in asdict(self).items()}


@dataclass(frozen=True)
class _PlanView:
    """What the taps need of one plan, computed once per accepted plan."""

    plan: Plan
    t0: float
    dt: float
    forces: np.ndarray  # (K+1, C, 3) planned force per contact [N]
    active: np.ndarray  # (K+1, C) whether each contact is active
    points: np.ndarray  # (K+1, N, 3) contact points [m]
    owner: np.ndarray  # (N,) index of the contact of each point
    active_points: np.ndarray  # (K+1, N) whether each point is active
    mass: float  # [kg]
    gravity: np.ndarray  # (3,) [m/s^2]
    support_height: np.ndarray  # (K+1,) [m]
    residuals: dict[int, float] = field(default_factory=dict)

    def residual(self, i: int) -> float:
        """The balance oracle's residual at plan instant ``i``, in [N] (NaN: no acceleration).

        Computed on demand and kept: an NNLS costs ~30 us, and the taps between two MPC
        ticks only visit an instant or two of the plan.
        """
        if i not in self.residuals:
            plan = self.plan
            self.residuals[i] = (float(check_balance(
                plan.com[i:i + 1], plan.com_acc[i:i + 1], self.points[i:i + 1],
                self.active_points[i:i + 1], self.mass, self.gravity).residual[0])
                if plan.acc_defined[i] else float("nan"))
        return self.residuals[i]

    def index(self, t: float) -> int:
        """The plan instant nearest to ``t`` [s]."""
        # Plain Python: np.clip on a scalar costs 15 us, this tap runs at 60 Hz and more.
        return min(max(int(round((t - self.t0) / self.dt)), 0), self.plan.num_steps)

    def polygons(self, i: int) -> list[np.ndarray]:
        """Each contact's points at plan instant ``i``, in world [m], (P_c, 3) each."""
        return [self.points[i, self.owner == c] for c in range(self.active.shape[1])]


def _plan_view(plan: Plan, horizon: Horizon, scenario: Scenario) -> _PlanView:
    """The per-instant quantities of ``plan``.

    Args:
        plan: The plan in use.
        horizon: The problem of the tick; its contacts are the plan's when its instants are
            (otherwise the plan is older, or the MPC's full-horizon guide, and the contacts
            are sampled from ``scenario``'s contact plan at the plan's instants).
        scenario: The MPC's scenario.
    """
    if np.array_equal(horizon.contacts.times, plan.times):
        samples = horizon.contacts
    else:
        samples = scenario.contact_plan.sample(plan.times)
    num_contacts = len(samples.names)
    alpha = plan.alpha
    if alpha is None:  # a planner without multipliers: the oracle's best ones
        alpha = check_balance(plan.com, plan.com_acc, samples.points, samples.active,
                              horizon.mass, horizon.gravity).alpha
    per_point = alpha[:, :, None] * (plan.com[:, None, :] - samples.points)  # (K+1, N, 3)
    owner = np.eye(num_contacts)[samples.contact_of_point]  # (N, C)
    forces = np.einsum("knd,nc->kcd", per_point, owner)
    active = (samples.active.astype(float) @ owner) > 0
    dt = float(plan.times[1] - plan.times[0])
    return _PlanView(plan=plan, t0=float(plan.times[0]), dt=dt, forces=forces,
                     active=active, points=samples.points, owner=samples.contact_of_point,
                     active_points=samples.active, mass=float(horizon.mass),
                     gravity=np.asarray(horizon.gravity, dtype=float),
                     support_height=np.asarray(samples.support_height, dtype=float))


class RunRecorder:
    """A :class:`~mcwalk.sim.loop.LoopObserver` that writes the run to a :class:`Recorder`.

    Args:
        recorder: The open recorder (its metadata and attachments already written).
        rates: Minimum rate of each topic family.

    Attributes:
        elapsed_s: Wall time spent in the taps so far, in [s] (the recording cost).
    """

    def __init__(self, recorder: Recorder, rates: RecordingRates | None = None) -> None:
        self.recorder = recorder
        self.rates = rates or RecordingRates()
        self.elapsed_s = 0.0
        self._tick = 0
        self._every: dict[str, int] = {}
        self._view: _PlanView | None = None
        self._last_contacts_t = -1.0
        self._setup_done = False
        self._state_cache: tuple[float, tuple[int, np.ndarray, np.ndarray, np.ndarray]] | None \
            = None

    # -- set-up (first tap) -----------------------------------------------------------------

    def _setup(self, loop: ClosedLoop) -> None:
        m = loop.model
        names = loop.names
        self._every = self.rates.every(1.0 / loop.options.ik_period)
        root = m.body(names.ROOT_BODY).id
        self._bodies = np.arange(1, m.nbody)
        self._child_names = [BASE_FRAME if b == root else m.body(int(b)).name
                             for b in self._bodies]
        self._tf_encoder = FrameTransformsEncoder([WORLD_FRAME] * len(self._child_names),
                                                  self._child_names)
        self._joint_names = [m.joint(int(j)).name for j in loop.ctrl_joint]
        contacts = loop.scenario.contact_plan.contacts
        self._contact_names = [c.name for c in contacts]
        self._contact_rect = np.array([c.kind == "rectangle" for c in contacts])
        self._contact_point = np.array([c.kind == "point" for c in contacts], dtype=bool)
        self._sites = [m.site(names.CONTACT_SITE_OF[c.name]).id for c in contacts]
        self._gravity = np.asarray(loop.scenario.gravity, dtype=float)
        self._setup_done = True

    # -- the observer protocol --------------------------------------------------------------

    def on_mpc(self, loop: ClosedLoop, update: MpcUpdate) -> None:
        """After an MPC tick: plan, MPC status, contacts, balance; then flush."""
        start = time.perf_counter()
        if not self._setup_done:
            self._setup(loop)
        if self._view is None or update.plan is not self._view.plan:
            self._view = _plan_view(update.plan, update.horizon, loop.mpc.scenario)
        plan, rec, t = update.plan, self.recorder, loop.t
        stats = plan.stats
        rec.com_plan(t, plan.times, plan.com)
        rec.mpc(t, {
            "status": "solved" if update.ok else (update.reason or "failed"),
            "iterations": stats.iterations if update.ok else 0,
            "solve_ms": update.solve_ms,
            "objective": stats.objective_history[-1] if update.ok and stats.objective_history
            else None,
            "max_slack": stats.max_slack if update.ok else 0.0,
            "failures": loop.mpc.failures,
            "tick": update.tick,
            "ok": update.ok,
            "reason": update.reason,
            "planner_status": stats.status,
            "qp_solves": stats.qp_solves if update.ok else 0,
            "horizon_steps": update.horizon.num_steps,
        })
        self._log_contacts(loop, t, with_polygons=True)
        rec.flush()
        self.elapsed_s += time.perf_counter() - start

    def on_physics(self, loop: ClosedLoop) -> None:
        """After an IK tick: the high-rate topics, each at its own decimation."""
        start = time.perf_counter()
        if not self._setup_done:
            self._setup(loop)
        k, every, t, rec = self._tick, self._every, loop.t, self.recorder
        self._tick += 1
        tf_tick = k % every["tf"] == 0
        if tf_tick:
            self._log_tf(loop, t)
        state, scene = k % every["state"] == 0, k % every["scene"] == 0
        zmp: np.ndarray | None = None
        if state or scene:
            reference = loop.mpc.reference(t)
            zmp = self._zmp(loop, t, reference.acceleration)
            if state:
                rec.com(t, loop.com, loop.com_vel)
                rec.com(t, loop.com_target, reference.velocity, topic=topics.COM_REFERENCE)
                if zmp is not None:
                    rec.zmp(t, zmp)
        if k % every["qpos"] == 0:
            d = loop.data
            rec.qpos(t, d.qpos)
            rec.joint_states(t, self._joint_names, d.qpos[loop.qadr], d.qvel[loop.dofadr],
                             d.actuator_force)
        if k % every["contacts"] == 0 and t != self._last_contacts_t:
            self._log_contacts(loop, t, with_polygons=False)
        if scene:
            self._log_scene(loop, t, zmp)
        if tf_tick and loop.metrics.ik_ms:  # the IK's solve time, at the /tf rate
            rec.ik(t, loop.metrics.ik_ms[-1])
        self.elapsed_s += time.perf_counter() - start

    # -- the taps ---------------------------------------------------------------------------

    def _log_tf(self, loop: ClosedLoop, t: float) -> None:
        d = loop.data
        quat = d.xquat[self._bodies][:, [1, 2, 3, 0]]  # wxyz -> xyzw
        message = self._tf_encoder.encode(int(round(t * 1e9)), d.xpos[self._bodies], quat)
        self.recorder.tf_encoded(t, message)

    def _zmp(self, loop: ClosedLoop, t: float, acceleration: np.ndarray) -> np.ndarray | None:
        """The projected ZMP (10) of the measured CoM and a CoM acceleration [m/s^2]."""
        if self._view is None:
            return None
        height = self._view.support_height[self._view.index(t)]
        return projected_zmp(loop.com[None, :], acceleration[None, :], self._gravity,
                             np.array([height]))[0]

    def _contact_state(self, loop: ClosedLoop, t: float) -> tuple[int, np.ndarray, np.ndarray,
                                                                   np.ndarray]:
        """Plan index, planned forces (C, 3), measured forces (C, 3), contact sites (C, 3)."""
        view = self._view
        if view is None:
            raise ValueError("no plan yet: on_mpc must run before the contact taps")
        if self._state_cache is not None and self._state_cache[0] == t:
            return self._state_cache[1]
        i = view.index(t)
        measured_by_geom = loop.forces.all()
        measured = np.array([measured_by_geom.get(n, np.zeros(3)) for n in self._contact_names])
        sites = loop.data.site_xpos[self._sites]
        state = (i, view.forces[i], measured, sites)
        self._state_cache = (t, state)
        return state

    def _log_contacts(self, loop: ClosedLoop, t: float, with_polygons: bool) -> None:
        view = self._view
        if view is None:
            return
        i, planned, measured, sites = self._contact_state(loop, t)
        polygons = view.polygons(i) if with_polygons else None
        needed = np.full((len(self._contact_names), 3), np.nan)
        for c in np.flatnonzero(self._contact_point & view.active[i]):
            needed[c] = loop.needed_contact_force(view.plan, i, int(c))
        self.recorder.contacts(t, self._contact_names, planned, measured,
                               active=view.active[i].tolist(), positions=sites,
                               polygons=polygons, needed_forces=needed)
        self.recorder.balance(t, loop.dldt, view.residual(i))
        self._last_contacts_t = t

    def _log_scene(self, loop: ClosedLoop, t: float, zmp: np.ndarray | None) -> None:
        view = self._view
        if view is None:
            return
        i, planned, measured, sites = self._contact_state(loop, t)
        polygons = [p for p, rect, on in zip(view.polygons(i), self._contact_rect,
                                             view.active[i], strict=True) if rect and on]
        self.recorder.scene(t, polygons, sites, planned, measured, loop.com, zmp)

    # -- end of the run ---------------------------------------------------------------------

    def finish(self, loop: ClosedLoop, summary: Mapping[str, Any]) -> None:
        """Log ``/status`` and ``/summary`` at the loop's last time, then close the file."""
        start = time.perf_counter()
        self.recorder.status(loop.t, fell=loop.fell is not None, reason=loop.fell)
        self.recorder.summary(loop.t, summary)
        self.recorder.close()
        self.elapsed_s += time.perf_counter() - start
