"""AQP: the balance criterion as a bilinear objective, solved by alternating QPs (Section 3).

Problem (8): over the CoM positions ``x_0..x_K`` and the multipliers ``alpha``,

.. math::

    \\min J_1 = \\sum_{i=0}^{K-1} \\| M (g - \\ddot x_i) - \\sum_j \\kappa_{ij} \\alpha_{ij}
        (c_{ij} - x_i) \\|^2 \\quad (9)

    \\text{s.t. } \\|\\ddot x_i\\|_\\infty \\le a_{max},\\ x_0 = x(t_0),\\
        \\dot x(t_0) = \\dot x_0,\\ x_K = x_f,

with the finite differences (6)-(7). ``xdd`` at ``i = K`` does not exist, so the sum runs
over ``i = 0..K-1``, and ``xdd_0 = ((x_1 - x_0)/dt - xd_0)/dt`` carries the initial
velocity. Two additions to (8), each switchable in the scenario: the CoM stays within the
legs' reach, ``h_min <= z_i - top_i <= h_max`` where ``top_i`` is the highest active
contact point (J1 vanishes on every balanced trajectory, and on the jump nothing else stops
the CoM from climbing), and optionally ``xd(t_K) = (x_K - x_{K-1})/dt = 0``.

The alternation (Section 3.2): with ``x`` fixed, the alpha-step separates into one 3-row
NNLS per step (:func:`mcwalk.controller.nnls.nnls3`); with ``alpha`` fixed, the x-step is
one QP solved by OSQP (:mod:`mcwalk.controller.aqp_xstep`).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from mcwalk.controller.contact_plan import FloatArray
from mcwalk.controller.horizon import Horizon
from mcwalk.controller.nnls import force_bounds, nnls3
from mcwalk.controller.plan import Plan, SolveStats, WarmStart
from mcwalk.errors import InputError


@dataclass(frozen=True)
class AqpOptions:
    """Settings of the AQP planner.

    Attributes:
        num_qps: Number of convex subproblems (alpha-steps and x-steps alternate, the
            first is an alpha-step); the paper reports 4 (two alternations).
        eps: OSQP's absolute and relative tolerances.
        max_iter: OSQP's iteration cap.
        polish: Let OSQP polish its solution (one extra KKT solve, much more accurate).
        feasibility_tolerance: A plan is feasible when the oracle residual is below this
            fraction of ``M |g|`` at every step.
        stop_tolerance: Stop before ``num_qps`` once an alternation (an alpha-step and an
            x-step) lowers the x-step's objective ``J1`` by less than this fraction of it
            (``None``: always ``num_qps`` subproblems, as the paper). In the MPC the warm
            start is the previous plan shifted, often already near a fixed point.
    """

    num_qps: int = 4
    eps: float = 1e-7
    max_iter: int = 10000
    polish: bool = True
    feasibility_tolerance: float = 0.01
    stop_tolerance: float | None = None

    def __post_init__(self) -> None:
        if self.num_qps < 1:
            raise InputError(f"aqp option num_qps must be >= 1, got {self.num_qps}")
        if self.stop_tolerance is not None and not self.stop_tolerance > 0.0:
            raise InputError(f"aqp option stop_tolerance must be > 0, got {self.stop_tolerance}")
        if not 0.0 < self.eps < 1.0:
            raise InputError(f"aqp option eps must be in (0, 1), got {self.eps}")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> AqpOptions:
        """Options from a mapping (a scenario's ``[planner.aqp]`` table)."""
        known = {f.name for f in fields(cls)}
        for key in values:
            if key not in known:
                raise InputError(
                    f"unknown aqp option '{key}'. Available options: {', '.join(sorted(known))}"
                )
        return cls(**dict(values))


def accelerations(com: FloatArray, com_velocity0: FloatArray, dt: float) -> FloatArray:
    """Finite-difference accelerations (6)-(7) at ``i = 0..K-1``, in [m/s^2], (K, 3)."""
    acc = np.empty((com.shape[0] - 1, 3))
    acc[0] = ((com[1] - com[0]) / dt - com_velocity0) / dt
    acc[1:] = (com[2:] - 2.0 * com[1:-1] + com[:-2]) / dt**2
    return acc


def objective_j1(horizon: Horizon, com: FloatArray, alpha: FloatArray) -> float:
    """``J_1`` of (9), in [N^2] (computed here: OSQP's objective omits the constant term)."""
    return float(np.sum(_step_residuals(horizon, com, alpha) ** 2))


def _step_residuals(horizon: Horizon, com: FloatArray, alpha: FloatArray) -> FloatArray:
    """``||eps_i||`` of (9) at ``i = 0..K-1``, in [N]."""
    k = horizon.num_steps
    acc = accelerations(com, horizon.com_velocity, horizon.dt)
    al = np.where(horizon.contacts.active[:k], alpha[:k], 0.0)
    # sum_j alpha_j (c_j - x) = sum_j alpha_j c_j - (sum_j alpha_j) x
    force = np.einsum("tn,tnk->tk", al, horizon.contacts.points[:k])
    force -= al.sum(axis=1)[:, None] * com[:k]
    eps = horizon.mass * (horizon.gravity - acc) - force
    return np.sqrt(np.einsum("tk,tk->t", eps, eps))


def alpha_step(horizon: Horizon, com: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Optimal multipliers for a fixed CoM trajectory: one NNLS per step, batched.

    A contact with a force bound ``max_force`` (a hand) gets ``alpha_j <= F_j / |c_j - x|``
    (an addition to (8): the limb cannot push harder); the x-step does not re-impose it.

    Returns:
        ``alpha``, shape (K+1, N) (row ``K`` is 0: (7) defines no acceleration there), and
        the per-step residuals ``||eps_i||``, in [N], shape (K,).
    """
    k = horizon.num_steps
    acc = accelerations(com, horizon.com_velocity, horizon.dt)
    w = (horizon.contacts.points[:k] - com[:k, None, :]).transpose(0, 2, 1)  # (K, 3, N)
    b = horizon.mass * (horizon.gravity - acc)
    sol = nnls3(w, b, horizon.contacts.active[:k], force_bounds(w, horizon.contacts.max_force))
    alpha = np.zeros((k + 1, horizon.contacts.num_points))
    alpha[:k] = sol.x
    return alpha, sol.residual


def straight_line(horizon: Horizon) -> FloatArray:
    """The initial guess of Section 3.2: the straight line from ``x_0`` to ``x_f``, (K+1, 3)."""
    s = np.linspace(0.0, 1.0, horizon.num_steps + 1)[:, None]
    return (1.0 - s) * horizon.com_position + s * horizon.com_final


class AqpPlanner:
    """Alternating QPs on problem (8); keeps its OSQP workspace between calls.

    Args:
        options: Planner settings.
    """

    name = "aqp"

    def __init__(self, options: AqpOptions | None = None) -> None:
        from mcwalk.controller.aqp_xstep import XStep

        self.options = options or AqpOptions()
        self._xstep_type = XStep
        self._xsteps: dict[int, XStep] = {}  # one OSQP workspace per horizon length
        # Load the compiled alpha-step now (about 0.5 s once per process, from Numba's
        # cache) rather than inside the first timed solve.
        nnls3(np.ones((1, 3, 1)), np.ones((1, 3)), np.ones((1, 1), dtype=bool))

    @property
    def solver_time_s(self) -> float:
        """Wall time spent so far in OSQP (the x-steps' set-ups, updates and solves), [s]."""
        return float(sum(x.time_s for x in self._xsteps.values()))

    def solve(self, horizon: Horizon, warm_start: WarmStart | None = None) -> Plan:
        """Plan the CoM over ``horizon`` (see the module docstring).

        Args:
            horizon: The problem.
            warm_start: Shifted previous solution; ``com`` replaces the straight line.

        Raises:
            SolverError: OSQP did not solve an x-step (its status is attached).
        """
        start = time.perf_counter()
        k = horizon.num_steps
        if k not in self._xsteps:
            self._xsteps[k] = self._xstep_type(k, self.options)
        xstep = self._xsteps[k]
        if warm_start is not None and warm_start.com is not None:
            com = np.array(warm_start.com, dtype=float)
            if com.shape != (k + 1, 3) or not np.isfinite(com).all():
                raise InputError(f"aqp warm start: com must be finite (K+1, 3), got {com.shape}")
            com[0] = horizon.com_position
        else:
            com = straight_line(horizon)
        xstep.set_horizon(horizon)
        history: list[float] = []
        iterations = 0
        alpha = np.zeros((k + 1, horizon.contacts.num_points))
        tol = self.options.stop_tolerance
        previous_j1 = np.inf
        solves = 0
        for q in range(self.options.num_qps):
            solves += 1
            if q % 2 == 0:
                alpha, residual = alpha_step(horizon, com)
                history.append(float(residual @ residual))
            else:
                com, iters, j1 = xstep.solve(horizon, alpha, com)
                iterations += iters
                history.append(j1)
                if tol is not None and previous_j1 - j1 <= tol * abs(j1):
                    break
                previous_j1 = j1
        acc = np.empty((k + 1, 3))
        acc[:k] = accelerations(com, horizon.com_velocity, horizon.dt)
        acc[k] = acc[k - 1]  # no acceleration at t_K in (7): repeat, flagged in acc_defined
        vel = np.empty((k + 1, 3))
        vel[0] = horizon.com_velocity
        vel[1:] = (com[1:] - com[:-1]) / horizon.dt
        # The multipliers that go with the returned trajectory: one more alpha-step (about
        # 50 us). Its per-step residual is the balance residual of (5) at the solution.
        if solves % 2 == 0:  # the last subproblem was an x-step
            alpha, residual = alpha_step(horizon, com)
        weight = horizon.mass * float(np.linalg.norm(horizon.gravity))
        worst = float(residual.max())
        feasible = worst <= self.options.feasibility_tolerance * weight
        # alpha is already 0 at inactive contacts (the NNLS's mask) and at t_K.
        stats = SolveStats(
            planner=self.name,
            status="solved",
            feasible=feasible,
            qp_solves=solves,
            iterations=iterations,
            solve_ms=(time.perf_counter() - start) * 1e3,
            objective_history=tuple(history),
            extra={"balance_residual_max": worst},
        )
        defined = np.ones(k + 1, dtype=bool)
        defined[k] = False
        return Plan(times=horizon.times, com=com, com_vel=vel, com_acc=acc, alpha=alpha,
                    jerk=None, stats=stats, acc_defined=defined)
