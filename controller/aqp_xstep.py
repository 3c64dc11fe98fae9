"""AQP's x-step: with the multipliers fixed, problem (8) is a QP in the CoM positions.

With ``alpha`` fixed, each residual of (9) is affine in ``x`` and separates by coordinate
``d``:

.. math::

    \\varepsilon_i^d = -M \\ddot x_i^d + s_i x_i^d + (M g^d - \\sum_j \\alpha_{ij} c_{ij}^d),
    \\qquad s_i = \\sum_j \\alpha_{ij},

so with ``R = -M D + diag(s) E`` (``D`` the finite-difference acceleration operator
(6)-(7), ``E`` the selection of ``x_0..x_{K-1}``) the objective is
``J_1 = sum_d ||R x^d + r^d||^2``, i.e. ``P = I_3 (x) 2 R^T R`` (Kronecker product) and
``q^d = 2 R^T r^d`` in OSQP's ``1/2 u^T P u + q^T u``. ``R`` is banded, so ``R^T R`` has
bandwidth 2; the pattern is the full band, zeros included (in flight ``s_i = 0``), so that
OSQP's workspace is set up once and only values are updated, across alternations and MPC
ticks with the same ``K``. The objective is scaled by ``1 / M^2`` (accelerations instead of
forces), which leaves the minimizer unchanged.

Constraint rows, all linear in ``u = (x^x, x^y, x^z)``: ``x_0 = x(t_0)`` (3), ``x_K = x_f``
(3), ``x_K - x_{K-1} = 0`` (3, free when not requested), ``|xdd_i^d| <= a_max`` (3K), and
the reach bound on ``z_i`` (K+1, free where no contact is active).
"""

from __future__ import annotations

import time
from typing import TYPE_CHECKING, Any

import numpy as np
import osqp  # type: ignore[import-untyped]
import scipy.sparse as sp

from mcwalk.controller.contact_plan import FloatArray
from mcwalk.controller.horizon import Horizon
from mcwalk.errors import SolverError

if TYPE_CHECKING:
    from mcwalk.controller.aqp import AqpOptions

_ACCEPTED = {osqp.SolverStatus.OSQP_SOLVED.value}
_INF = np.inf


def acceleration_operator(num_steps: int, dt: float) -> FloatArray:
    """``D`` of shape (K, K+1): ``xdd_i = (D x)_i`` up to the ``xd_0`` term of row 0."""
    k = num_steps
    d = np.zeros((k, k + 1))
    d[0, 0], d[0, 1] = -1.0, 1.0  # xdd_0 = ((x_1 - x_0)/dt - xd_0)/dt
    for i in range(1, k):
        d[i, i - 1], d[i, i], d[i, i + 1] = 1.0, -2.0, 1.0
    return d / dt**2


class XStep:
    """The x-step QP for a fixed ``K``: OSQP set up once, then updated and warm-started.

    Args:
        num_steps: Horizon length ``K``.
        options: AQP settings (OSQP tolerances).
    """

    def __init__(self, num_steps: int, options: AqpOptions) -> None:
        self.num_steps = num_steps
        self.options = options
        k = num_steps
        n1 = k + 1
        self.n1 = n1
        # Upper-triangular band pattern of R^T R (|a - b| <= 2), in CSC order.
        rows, cols = [], []
        for c in range(n1):
            for r in range(max(0, c - 2), c + 1):
                rows.append(r)
                cols.append(c)
        self._band_rows = np.array(rows)
        self._band_cols = np.array(cols)
        self._solver: osqp.OSQP | None = None
        self._ext: Any = None  # the compiled solver inside self._solver (see solve)
        self._infinity = np.inf
        self._dt: float | None = None
        self._warm: tuple[FloatArray, FloatArray] | None = None
        #: Wall time spent in OSQP (set-up or data update, and solve), in [s].
        self.time_s = 0.0

    def _constraint_matrix(self, dt: float) -> sp.csc_matrix:
        """The rows listed in the module docstring, built as COO triplets (one pass)."""
        k, n1 = self.num_steps, self.n1
        d = acceleration_operator(k, dt)
        d_rows, d_cols = np.nonzero(d)
        d_vals = d[d_rows, d_cols]
        rows, cols, vals = [], [], []
        for c in range(3):
            base = c * n1
            rows += [c, 3 + c, 6 + c, 6 + c]
            cols += [base, base + k, base + k - 1, base + k]
            vals += [1.0, 1.0, -1.0, 1.0]
            rows += list(9 + c * k + d_rows)
            cols += list(base + d_cols)
            vals += list(d_vals)
        z0 = 9 + 3 * k
        rows += list(range(z0, z0 + n1))
        cols += list(range(2 * n1, 3 * n1))
        vals += [1.0] * n1
        return sp.csc_matrix((vals, (rows, cols)), shape=(z0 + n1, 3 * n1))

    def set_horizon(self, horizon: Horizon) -> None:
        """Set the bounds of ``horizon`` (and set OSQP up on first use or a new ``dt``)."""
        k = self.num_steps
        dt = horizon.dt
        x0, v0, xf = horizon.com_position, horizon.com_velocity, horizon.com_final
        # Bounds on D x: xdd = D x - (xd_0 / dt) e_0 must lie in [-a_max, a_max].
        shift = np.zeros((3, k))
        shift[:, 0] = v0 / dt
        a = horizon.a_max
        acc_l = (-a + shift).ravel()
        acc_u = (a + shift).ravel()
        vel = 0.0 if horizon.terminal_velocity_zero else _INF
        z_l, z_u = horizon.height_bounds()  # -inf / inf where no bound applies
        self._l = np.concatenate([x0, xf, np.full(3, -vel), acc_l, z_l])
        self._u = np.concatenate([x0, xf, np.full(3, vel), acc_u, z_u])
        self._bounds_changed = True  # sent to OSQP with the next x-step only
        if self._solver is None or self._dt != dt:
            self._dt = dt
            self._d = acceleration_operator(k, dt)
            self._minus_d = -self._d
            self._diag = np.arange(k)
            self._a_matrix = self._constraint_matrix(dt)
            self._setup_needed = True

    def _objective(self, horizon: Horizon, alpha: FloatArray) -> tuple[FloatArray, FloatArray]:
        k, m = self.num_steps, horizon.mass
        act = horizon.contacts.active[:k]
        al = np.where(act, alpha[:k], 0.0)  # (K, N)
        s = al.sum(axis=1)  # (K,)
        r = self._minus_d.copy()
        r[self._diag, self._diag] += s / m
        # Constant part per coordinate, in [m/s^2] (scaled by 1/M).
        pulled = np.einsum("tn,tnk->tk", al, horizon.contacts.points[:k]) / m  # (K, 3)
        const = horizon.gravity[None, :] - pulled
        const[0] += horizon.com_velocity / horizon.dt  # the xd_0 term of xdd_0
        rtr = 2.0 * r.T @ r
        band = rtr[self._band_rows, self._band_cols]
        p_data = np.concatenate((band, band, band))
        q = 2.0 * (r.T @ const).T.ravel()  # coordinate-major
        self._constant = float(np.sum(const * const))
        return p_data, q

    def solve(self, horizon: Horizon, alpha: FloatArray,
              com_guess: FloatArray) -> tuple[FloatArray, int, float]:
        """Solve the x-step for fixed ``alpha``.

        Returns:
            The CoM positions (K+1, 3), OSQP's iteration count, and ``J_1`` at the solution,
            in [N^2]: ``M^2`` times OSQP's objective plus the constant term it omits
            (``J_1 / M^2 = u^T R^T R u + 2 r^T R u + r^T r``).

        Raises:
            SolverError: OSQP's status is not ``solved``, or its answer is not finite.
        """
        n1 = self.n1
        p_data, q = self._objective(horizon, alpha)
        if not (np.isfinite(p_data).all() and np.isfinite(q).all()):
            raise SolverError("osqp", "non-finite input", "x-step objective is not finite")
        start = time.perf_counter()
        if self._solver is None or self._setup_needed:
            rows = np.concatenate([self._band_rows + c * n1 for c in range(3)])
            cols = np.concatenate([self._band_cols + c * n1 for c in range(3)])
            p_mat = sp.csc_matrix((p_data, (rows, cols)), shape=(3 * n1, 3 * n1))
            p_mat.sort_indices()
            self._solver = osqp.OSQP()
            o = self.options
            self._solver.setup(
                p_mat, q, self._a_matrix, self._l, self._u, verbose=False,
                eps_abs=o.eps, eps_rel=o.eps, max_iter=o.max_iter, polishing=o.polish,
                warm_starting=True, scaling=10,
            )
            self._setup_needed = False
            self._perm = np.lexsort((rows, cols))  # COO -> CSC order of p_mat.data
            # The compiled solver behind osqp.OSQP (osqp 1.x): its update/solve calls
            # skip the Python wrapper's per-call bookkeeping (derivative caches, a results
            # namespace built from every info field), about 10 % of a K = 16 update. The
            # wrapper's own calls are the fallback should the attribute go.
            self._ext = getattr(self._solver, "_solver", None)
            self._infinity = float(self._solver.constant("OSQP_INFTY"))
        else:
            px = p_data[self._perm]
            if self._ext is None:
                if self._bounds_changed:
                    self._solver.update(Px=px, q=q, l=self._l, u=self._u)
                else:  # the alternation's later x-steps share the horizon's bounds
                    self._solver.update(Px=px, q=q)
            else:  # what osqp.OSQP.update does, the bounds clipped to OSQP's infinity
                if self._bounds_changed:
                    self._ext.update_data_vec(q=q, l=np.maximum(self._l, -self._infinity),
                                              u=np.minimum(self._u, self._infinity))
                else:
                    self._ext.update_data_vec(q=q, l=None, u=None)
                self._ext.update_data_mat(P_x=px, P_i=None, A_x=None, A_i=None)
        self._bounds_changed = False
        guess = com_guess.T.ravel()
        if self._ext is None:
            self._solver.warm_start(x=guess)
            res = self._solver.solve(raise_error=False)  # the status is checked below
            info, x_out = res.info, res.x
        else:
            self._ext.warm_start(guess, None)
            self._ext.solve()
            info, x_out = self._ext.info, self._ext.solution.x
        self.time_s += time.perf_counter() - start
        status = int(info.status_val)
        if status not in _ACCEPTED:
            raise SolverError("osqp", str(info.status), "AQP x-step", problem=horizon,
                              result=info)
        x = np.asarray(x_out, dtype=float)
        if not np.isfinite(x).all():
            raise SolverError("osqp", "non-finite solution", "AQP x-step", result=info)
        j1 = horizon.mass**2 * (float(info.obj_val) + self._constant)
        return x.reshape(3, n1).T.copy(), int(info.iter), max(j1, 0.0)
