"""The planning problem over one horizon, shared by every planner.

A :class:`Horizon` is what a planner sees: the instants ``t_0..t_K``, the measured initial
CoM state, the terminal target, the sampled contact points and the scenario's bounds. It
is built from a scenario for the full-horizon plan (:func:`full_horizon`) and by the
receding-horizon MPC for each tick.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mcwalk.controller.contact_plan import ContactSamples, FloatArray
from mcwalk.controller.scenario import Scenario
from mcwalk.errors import InfeasibleError, InputError


@dataclass(frozen=True)
class Horizon:
    """One planning problem: boundary conditions, contacts and bounds over ``K`` steps.

    Attributes:
        times: ``t_i = t_0 + i dt``, ``i = 0..K``, in [s], shape (K+1,).
        dt: Time step, in [s].
        mass: Robot mass ``M``, in [kg].
        gravity: Gravity ``g``, in [m/s^2], shape (3,).
        com_position: Initial (measured) CoM position ``x_0``, in [m].
        com_velocity: Initial CoM velocity ``xd_0``, in [m/s].
        com_acceleration: Initial CoM acceleration, in [m/s^2] (FPP-SCA's state).
        com_final: Terminal CoM position ``x_f`` at ``t_K``, in [m].
        terminal_velocity_zero: Impose ``xd(t_K) = 0``.
        a_max: Bound on ``||xdd||_inf``, in [m/s^2].
        contacts: Contact points sampled at ``times``.
        com_reference: Reference CoM trajectory ``x_r``, in [m], shape (K+1, 3).
        max_height_above_support: Upper bound on ``z - max(active contact z)``, [m].
        min_height_above_support: Lower bound on the same quantity, in [m].
        max_height_above_lowest_support: Upper bound on ``z - min(active contact z)``, [m].
        reach_offsets: Per instant and contact point, a height added to the point for
            ``max_height_above_lowest_support`` only, in [m], shape (K+1, N) (``None``: 0):
            a foot in its toe-off (heel lifted) reaches higher than a flat one.
    """

    times: FloatArray
    dt: float
    mass: float
    gravity: FloatArray
    com_position: FloatArray
    com_velocity: FloatArray
    com_acceleration: FloatArray
    com_final: FloatArray
    terminal_velocity_zero: bool
    a_max: float
    contacts: ContactSamples
    com_reference: FloatArray
    max_height_above_support: float | None = None
    min_height_above_support: float | None = None
    max_height_above_lowest_support: float | None = None
    reach_offsets: FloatArray | None = None

    def __post_init__(self) -> None:
        for name in ("com_position", "com_velocity", "com_acceleration", "com_final"):
            value = np.asarray(getattr(self, name))
            if value.shape != (3,) or not np.isfinite(value).all():
                raise InputError(f"horizon: {name} must be 3 finite numbers, got {value}")
        if self.num_steps < 2:
            raise InputError(f"horizon: need K >= 2 steps, got {self.num_steps}")
        if not np.isfinite(self.contacts.points).all():
            raise InputError("horizon: contact points must be finite")

    @property
    def num_steps(self) -> int:
        """Number of steps ``K``."""
        return int(self.times.shape[0] - 1)

    def support_top(self) -> FloatArray:
        """Per instant, the height of the highest active sole point, in [m] (nan: none).

        Only rectangle contacts (feet) count: the reach bound is about the legs.
        """
        return self._sole_heights()[0]

    def support_bottom(self) -> FloatArray:
        """Per instant, the height of the lowest active sole point, in [m] (nan: none)."""
        return self._sole_heights()[1]

    def _sole_heights(self, offsets: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
        """:meth:`support_top` and :meth:`support_bottom`, from one mask of the soles.

        ``offsets`` (shape (K+1, N)) is added to the points' heights for the bottom only.
        """
        c = self.contacts
        is_sole = np.array([c.kinds[i] == "rectangle" for i in c.contact_of_point])
        on = c.active & is_sole[None, :]
        z = c.points[:, :, 2]
        top = np.where(on, z, -np.inf).max(axis=1)
        bottom = np.where(on, z if offsets is None else z + offsets, np.inf).min(axis=1)
        return (np.where(np.isfinite(top), top, np.nan),
                np.where(np.isfinite(bottom), bottom, np.nan))

    def height_bounds(self) -> tuple[FloatArray, FloatArray]:
        """Per instant, the bounds on the CoM height from the reach bounds, in [m].

        ``-inf``/``inf`` where no bound applies (no active foot, or no bound set), and at
        ``t_0``: ``x_0`` is the measured state, fixed, and a measurement just outside the
        bounds would make the whole horizon infeasible.

        Raises:
            InfeasibleError: At some instant the lower bound is above the upper one (e.g.
                ``min_height_above_support`` over a step's tread against
                ``max_height_above_lowest_support`` over the floor).
        """
        top, bottom = self._sole_heights(self.reach_offsets)
        has = np.isfinite(top)
        has[0] = False
        lo = np.full(top.shape, -np.inf)
        hi = np.full(top.shape, np.inf)
        if self.min_height_above_support is not None:
            lo[has] = top[has] + self.min_height_above_support
        if self.max_height_above_support is not None:
            hi[has] = top[has] + self.max_height_above_support
        if self.max_height_above_lowest_support is not None:
            hi[has] = np.minimum(hi[has], bottom[has] + self.max_height_above_lowest_support)
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            i = int(bad[0])
            raise InfeasibleError(
                f"the CoM height bounds contradict at t = {self.times[i]:.2f} s: at least "
                f"{lo[i]:.3f} m, at most {hi[i]:.3f} m (the scenario's [com] height bounds "
                "over its supports there)", steps=[int(j) for j in bad],
                violations=[float(lo[j] - hi[j]) for j in bad])
        return lo, hi


def sub_horizon(
    scenario: Scenario,
    t0: float,
    num_steps: int,
    com_position: FloatArray,
    com_velocity: FloatArray,
    com_final: FloatArray,
    com_acceleration: FloatArray | None = None,
    mass: float | None = None,
    terminal_velocity_zero: bool | None = None,
) -> Horizon:
    """The horizon ``t0 .. t0 + K dt`` of ``scenario`` from a given CoM state.

    Instants past the scenario's end keep its final contacts and reference. The contact
    plan is sampled once (the reference's support heights come from the same samples).

    Args:
        scenario: The scenario (contacts, bounds, reference).
        t0: Start of the horizon, in [s].
        num_steps: ``K``.
        com_position: Initial CoM position, in [m].
        com_velocity: Initial CoM velocity, in [m/s].
        com_final: Terminal CoM target at ``t0 + K dt``, in [m].
        com_acceleration: Initial CoM acceleration, in [m/s^2] (FPP-SCA), default 0.
        mass: Robot mass, in [kg] (default: the scenario's).
        terminal_velocity_zero: Override of the scenario's terminal velocity condition.

    Raises:
        InputError: The scenario takes its mass from the model and none is given.
    """
    times = t0 + np.arange(num_steps + 1, dtype=np.float64) * scenario.dt
    m = scenario.mass if mass is None else mass
    if m is None:
        raise InputError(
            f"scenario '{scenario.name}' takes its mass from the robot model: pass mass="
        )
    contacts = scenario.contact_plan.sample(times)
    return Horizon(
        times=times,
        dt=scenario.dt,
        mass=float(m),
        gravity=scenario.gravity,
        com_position=np.asarray(com_position, dtype=float),
        com_velocity=np.asarray(com_velocity, dtype=float),
        com_acceleration=(np.zeros(3) if com_acceleration is None
                          else np.asarray(com_acceleration, dtype=float)),
        com_final=np.asarray(com_final, dtype=float),
        terminal_velocity_zero=(scenario.terminal_velocity_zero
                                if terminal_velocity_zero is None else terminal_velocity_zero),
        a_max=scenario.a_max,
        contacts=contacts,
        com_reference=scenario.com_reference(times, contacts.support_height),
        max_height_above_support=scenario.max_height_above_support,
        min_height_above_support=scenario.min_height_above_support,
        max_height_above_lowest_support=scenario.max_height_above_lowest_support,
    )


def full_horizon(scenario: Scenario, mass: float | None = None) -> Horizon:
    """The whole scenario as one horizon (``K = duration / dt``), from ``x(0)`` to ``x(T)``.

    Args:
        scenario: The scenario.
        mass: Robot mass in [kg]; required when the scenario takes it from the model.
    """
    return sub_horizon(scenario, 0.0, scenario.num_steps, scenario.com_initial_position,
                       scenario.com_initial_velocity, scenario.com_final_position, mass=mass)
