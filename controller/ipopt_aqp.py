"""Problem (8) solved head-on by IPOPT (through CasADi): the paper's solver, as a baseline.

The same objective J1 (9), the same constraints and additions as the AQP planner, over
the CoM positions and the multipliers of the active contacts at once: a non-convex NLP
with a bilinear objective. Only used by ``mcwalk bench planner`` (CasADi is an optional
dependency, ``mcwalk[bench]``).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from mcwalk.controller.aqp import straight_line
from mcwalk.controller.contact_plan import FloatArray
from mcwalk.controller.horizon import Horizon
from mcwalk.errors import InputError


@dataclass(frozen=True)
class IpoptResult:
    """Outcome of one IPOPT run.

    Attributes:
        com: CoM positions, in [m], shape (K+1, 3).
        objective: Final J1, in [N^2].
        objective_history: J1 at each IPOPT iteration (iteration 0 is the initial guess).
        iterations: IPOPT iterations.
        solve_ms: Wall time of the solver call, in [ms].
        status: IPOPT's return status.
        constraint_violation: Largest violation of the linear constraints, at the solution.
    """

    com: FloatArray
    objective: float
    objective_history: tuple[float, ...]
    iterations: int
    solve_ms: float
    status: str
    constraint_violation: float


class IpoptAqpBaseline:
    """Builds the NLP of (8) once for a horizon; :meth:`solve` runs IPOPT on it.

    Args:
        horizon: The problem (as given to the AQP planner).
    """

    def __init__(self, horizon: Horizon) -> None:
        try:
            import casadi as ca
        except ImportError as exc:  # pragma: no cover - depends on the install
            raise InputError("the IPOPT baseline needs casadi: pip install 'mcwalk[bench]'"
                             ) from exc
        self.horizon = horizon
        h = horizon
        k, dt, m = h.num_steps, h.dt, h.mass
        act = h.contacts.active[:k]
        self._pairs = np.argwhere(act)  # (n_alpha, 2): (i, j)
        x = ca.SX.sym("x", k + 1, 3)
        alpha = ca.SX.sym("alpha", len(self._pairs))
        g = ca.DM(h.gravity.reshape(1, 3))
        vel0 = ca.DM(h.com_velocity.reshape(1, 3))
        vel = ca.vertcat(vel0, (x[1:, :] - x[:-1, :]) / dt)
        acc = (vel[1:, :] - vel[:-1, :]) / dt  # (K, 3): xdd_0..xdd_{K-1}
        force: list[Any] = [ca.SX.zeros(1, 3) for _ in range(k)]
        for a_idx, (i, j) in enumerate(self._pairs):
            c = ca.DM(h.contacts.points[i, j].reshape(1, 3))
            force[i] = force[i] + alpha[a_idx] * (c - x[i, :])
        eps = [m * (g - acc[i, :]) - force[i] for i in range(k)]
        j1 = sum(ca.sumsqr(e) for e in eps)
        cons = [ca.reshape(x[0, :], 3, 1), ca.reshape(x[k, :], 3, 1), ca.reshape(acc, -1, 1)]
        lbg = [h.com_position, h.com_final, np.full(3 * k, -h.a_max)]
        ubg = [h.com_position, h.com_final, np.full(3 * k, h.a_max)]
        if h.terminal_velocity_zero:
            cons.append(ca.reshape(x[k, :] - x[k - 1, :], 3, 1))
            lbg.append(np.zeros(3))
            ubg.append(np.zeros(3))
        z_lo, z_hi = h.height_bounds()
        has = np.flatnonzero(np.isfinite(z_lo) | np.isfinite(z_hi))
        if has.size:
            cons.append(ca.vertcat(*[x[int(i), 2] for i in has]))
            lbg.append(z_lo[has])
            ubg.append(z_hi[has])
        # CasADi reshapes column-major: x and acc are stacked coordinate by coordinate.
        self._lbg = np.concatenate([np.asarray(b, dtype=float) for b in lbg])
        self._ubg = np.concatenate([np.asarray(b, dtype=float) for b in ubg])
        self._x_sym = ca.vertcat(ca.reshape(x, -1, 1), alpha)
        self._g = ca.vertcat(*cons)
        self._num_x = 3 * (k + 1)
        self._lbx = np.concatenate([np.full(self._num_x, -np.inf), np.zeros(len(self._pairs))])
        self._ubx = np.full(self._num_x + len(self._pairs), np.inf)
        self._nlp = {"x": self._x_sym, "f": j1, "g": self._g}
        self._ca = ca
        self._solvers: dict[int, Any] = {}

    def _solver(self, max_iter: int) -> Any:
        if max_iter not in self._solvers:
            opts: dict[str, Any] = {"print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                    "ipopt.max_iter": max_iter, "ipopt.tol": 1e-12,
                    "ipopt.acceptable_iter": 0, "record_time": True}
            self._solvers[max_iter] = self._ca.nlpsol("aqp_ipopt", "ipopt", self._nlp, opts)
        return self._solvers[max_iter]

    def initial_guess(self) -> FloatArray:
        """The AQP planner's initial guess: the straight line, with ``alpha = 0``."""
        x0 = straight_line(self.horizon)
        return np.concatenate([x0.ravel(order="F"), np.zeros(len(self._pairs))])

    def solve(self, max_iter: int = 500) -> IpoptResult:
        """Run IPOPT from the straight-line guess for at most ``max_iter`` iterations."""
        solver = self._solver(max_iter)
        guess = self.initial_guess()
        start = time.perf_counter()
        sol = solver(x0=guess, lbx=self._lbx, ubx=self._ubx, lbg=self._lbg, ubg=self._ubg)
        elapsed = (time.perf_counter() - start) * 1e3
        stats = solver.stats()
        u = np.asarray(sol["x"]).ravel()
        com = u[: self._num_x].reshape(3, -1).T
        g = np.asarray(sol["g"]).ravel()
        viol = float(np.max(np.maximum(self._lbg - g, 0.0) + np.maximum(g - self._ubg, 0.0)))
        history = tuple(float(v) for v in stats.get("iterations", {}).get("obj", []))
        return IpoptResult(com=com, objective=float(sol["f"]), objective_history=history,
                           iterations=int(stats.get("iter_count", len(history))),
                           solve_ms=elapsed, status=str(stats.get("return_status")),
                           constraint_violation=viol)

    def time_to_reach(self, target: float, repeats: int = 3) -> tuple[float, int, bool]:
        """Median wall time for IPOPT to bring J1 down to ``target``.

        IPOPT is deterministic: the first iteration ``n`` whose J1 is at most ``target`` is
        found from a full run's history, then IPOPT is timed with ``max_iter = n``.

        Returns:
            ``(time_ms, iterations, reached)``; if it never reaches ``target``, the time to
            converge and ``reached = False``.
        """
        full = self.solve()
        hist = np.array(full.objective_history)
        hit = np.flatnonzero(hist <= target)
        reached = bool(hit.size)
        n = int(hit[0]) if reached else full.iterations
        times = [self.solve(max_iter=max(n, 1)).solve_ms for _ in range(repeats)]
        return float(np.median(times)), n, reached
