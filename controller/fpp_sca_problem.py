r"""One succession of FPP-SCA: problem (13) restricted as in (15), in Clarabel's conic form.

Sparse form (chosen over the condensed jerk-only form; PAPER-NOTES measured it about 8x
faster per succession, with fewer successions): the variables are the states
``X_i = (p_i, v_i, a_i)``, ``i = 1..K`` (position [m], velocity [m/s], acceleration
[m/s^2]; ``X_0`` is the measured state), the jerks ``j_i``, ``i = 0..K-1`` [m/s^3], held
constant over ``[t_i, t_{i+1}]``, and one slack per facet constraint. The dynamics are the
exact discretization of the triple integrator,

.. math::

    X_{i+1} = A_d X_i + B_d j_i, \quad
    A_d = \begin{bmatrix} 1 & \delta t & \delta t^2/2 \\ 0 & 1 & \delta t \\
          0 & 0 & 1 \end{bmatrix} \otimes I_3, \quad
    B_d = \begin{bmatrix} \delta t^3/6 \\ \delta t^2/2 \\ \delta t \end{bmatrix}
          \otimes I_3,

as equality constraints, so each balance constraint involves only the 6 coordinates
``(p_i, a_i)`` of its own step and every row stays short. The objective is J2 of (13),

.. math::  J_2 = \sum_{i=1}^{K} Q_1 \|p_i - x_r(t_i)\|^2 + Q_2 \|j_{i-1}\|^2,

plus a soft terminal cost ``Q_f ||p_K - x_f||^2`` and the slack penalty of (15),
``lambda sum s^2`` (the paper) or ``lambda sum s`` (exact l1, FPP-SCA's reference [13]).

Clarabel solves ``min 1/2 u^T P u + q^T u  s.t.  A u + s = b, s in K`` with the cones in
the order: zero (dynamics, flight ``a_i = g``, hard terminal conditions), non-negative
(``|a_i|_inf <= a_max``, the reach bounds, ``s >= 0``), then one 4-D second-order cone per
facet holding ``|L^T u|^2 <= t`` as ``((t+1)/2, (t-1)/2, L^T u)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import clarabel
import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from mcwalk.controller.contact_plan import FloatArray
from mcwalk.controller.fpp_sca_balance import Restriction
from mcwalk.controller.horizon import Horizon


@dataclass(frozen=True)
class ProblemWeights:
    """Weights of (13) and (15).

    Attributes:
        q_tracking: ``Q1``, in [1/m^2].
        q_jerk: ``Q2``, in [s^6/m^2].
        slack_weight: ``lambda`` (per [m/s^2] of slack, or its square).
        squared_slack: ``lambda sum s^2`` (paper) instead of ``lambda sum s`` (l1).
        terminal_weight: ``Q_f`` of the soft terminal cost, in [1/m^2] (ignored if hard).
        terminal_hard: Impose ``p_K = x_f`` instead of the soft cost.
    """

    q_tracking: float
    q_jerk: float
    slack_weight: float
    squared_slack: bool
    terminal_weight: float
    terminal_hard: bool


@dataclass(frozen=True)
class StaticRows:
    """The rows of the conic problem that do not depend on the succession.

    Attributes:
        eq_rows, eq_cols, eq_vals, eq_rhs: The zero-cone rows (COO) and right side.
        ineq_rows, ineq_cols, ineq_vals, ineq_rhs: The non-negative rows and right side.
        p_diag: Diagonal of ``P`` over states and jerks, shape (12K,).
        q_lin: ``q`` over states and jerks, shape (12K,).
        constant: Constant term of the objective (without slack).
        flight: Which steps ``0..K`` have no active contact, shape (K+1,).
    """

    eq_rows: NDArray[np.int64]
    eq_cols: NDArray[np.int64]
    eq_vals: FloatArray
    eq_rhs: FloatArray
    ineq_rows: NDArray[np.int64]
    ineq_cols: NDArray[np.int64]
    ineq_vals: FloatArray
    ineq_rhs: FloatArray
    p_diag: FloatArray
    q_lin: FloatArray
    constant: float
    flight: NDArray[np.bool_]


@dataclass(frozen=True)
class SuccessionProblem:
    """The convex problem (15) of one succession, ready for Clarabel.

    Attributes:
        P: Upper triangle of the objective Hessian (CSC).
        q: Linear objective.
        A: Constraint matrix (CSC).
        b: Constraint right side.
        cones: Clarabel cones, in row order.
        num_steps: ``K``.
        num_facets: ``F``, the number of balance constraints (and slacks).
        constant: Constant term of the objective.
        key: What must match for Clarabel to update values instead of rebuilding: the
            constraint matrix's COO indices (see :class:`CscPattern`), the objective's
            diagonal pattern and the cone counts, from :func:`build_succession`.
    """

    P: sp.csc_matrix
    q: FloatArray
    A: sp.csc_matrix
    b: FloatArray
    cones: list[Any]
    num_steps: int
    num_facets: int
    constant: float
    key: tuple[Any, ...]


class CscPattern:
    """A sparse matrix's CSC pattern built once from COO indices, then filled from values.

    ``scipy.sparse.coo_matrix(...).tocsc()`` sorts the entries on every call; the
    successions of one horizon (and the ticks with the same contact layout) repeat the same
    indices, so the sort is done once and each COO entry's place in the CSC data is kept.
    Duplicate entries are summed and explicit zeros are kept, as ``tocsc`` does.

    Args:
        rows, cols: The COO indices, shape (nnz_coo,).
        shape: ``(rows, columns)``.
    """

    def __init__(self, rows: NDArray[np.int64], cols: NDArray[np.int64],
                 shape: tuple[int, int]) -> None:
        self.shape = shape
        key = cols.astype(np.int64) * shape[0] + rows.astype(np.int64)
        unique, self.position = np.unique(key, return_inverse=True)
        self.indices = (unique % shape[0]).astype(np.int32)
        self.indptr = np.searchsorted(unique // shape[0], np.arange(shape[1] + 1)).astype(
            np.int32)
        self.has_duplicates = unique.size != key.size

    def matrix(self, vals: FloatArray) -> sp.csc_matrix:
        """The CSC matrix with the COO values ``vals`` (in the order of the indices)."""
        data = np.empty(self.indices.size)
        if self.has_duplicates:
            data[:] = np.bincount(self.position, weights=vals, minlength=self.indices.size)
        else:
            data[self.position] = vals
        return sp.csc_matrix((data, self.indices, self.indptr), shape=self.shape)


#: The CSC patterns of the recent successions, keyed by their COO indices.
_PATTERNS: dict[tuple[Any, ...], CscPattern] = {}
_PATTERN_CACHE_SIZE = 16


def csc_pattern(rows: NDArray[np.int64], cols: NDArray[np.int64],
                shape: tuple[int, int]) -> tuple[CscPattern, tuple[Any, ...]]:
    """The :class:`CscPattern` of these COO indices (cached) and its key."""
    key = (shape, rows.tobytes(), cols.tobytes())
    pattern = _PATTERNS.get(key)
    if pattern is None:
        if len(_PATTERNS) >= _PATTERN_CACHE_SIZE:
            _PATTERNS.pop(next(iter(_PATTERNS)))
        pattern = _PATTERNS[key] = CscPattern(rows, cols, shape)
    return pattern, key


def transition(dt: float) -> tuple[FloatArray, FloatArray]:
    """``A_d`` (9x9) and ``B_d`` (9x3) of the exact constant-jerk discretization."""
    a1 = np.array([[1.0, dt, dt * dt / 2.0], [0.0, 1.0, dt], [0.0, 0.0, 1.0]])
    b1 = np.array([[dt**3 / 6.0], [dt * dt / 2.0], [dt]])
    return np.kron(a1, np.eye(3)), np.kron(b1, np.eye(3))


def rollout(initial_state: FloatArray, jerk: FloatArray, dt: float) -> FloatArray:
    """States ``X_0..X_K`` (rows ``(p, v, a)``, shape (K+1, 9)) from ``X_0`` and jerks (K, 3)."""
    ad, bd = transition(dt)
    states = np.zeros((jerk.shape[0] + 1, 9))
    states[0] = initial_state
    for i in range(jerk.shape[0]):
        states[i + 1] = ad @ states[i] + bd @ jerk[i]
    return states


def state_column(step: int, k: int) -> int:
    """Column of coordinate ``k`` (0..8: p, v, a) of ``X_step``, ``step >= 1``."""
    return 9 * (step - 1) + k


def build_static_rows(horizon: Horizon, weights: ProblemWeights,
                      clearance: float | None = 0.0) -> StaticRows:
    """Dynamics, bounds, terminal conditions and the objective's states/jerks part.

    Args:
        horizon: The horizon.
        weights: The weights of (13) and (15).
        clearance: Addition to (13), in [m]: the CoM stays at least this far on the
            outer side of every active contact's surface, ``n_j . (p_i - c_j) >=
            clearance``. This is the half-space part of the assumption behind (4),
            ``x - c_j`` in the friction cone ``F_j``; without it a succession can carry
            the CoM through the support, where the cone and its facets flip. ``None``
            leaves it out.
    """
    k_steps = horizon.num_steps
    ad, bd = transition(horizon.dt)
    n_state = 9 * k_steps
    x0 = np.concatenate([horizon.com_position, horizon.com_velocity,
                         horizon.com_acceleration])
    ri, ci = np.nonzero(ad)
    rb, cb = np.nonzero(bd)
    # X_{i+1} - A_d X_i - B_d j_i = 0 (A_d X_0 on the right when i = 0): the identity of
    # every step, -A_d of steps 1..K-1, -B_d of every step (the COO order does not matter:
    # build_succession converts to canonical CSC).
    steps = np.arange(k_steps)[:, None]
    rows: list[NDArray[Any]] = [(9 * steps + np.arange(9)).ravel(),
                                (9 * steps[1:] + ri).ravel(), (9 * steps + rb).ravel()]
    cols: list[NDArray[Any]] = [(9 * steps + np.arange(9)).ravel(),
                                (9 * (steps[1:] - 1) + ci).ravel(),
                                (n_state + 3 * steps + cb).ravel()]
    vals: list[NDArray[Any]] = [np.ones(9 * k_steps), np.tile(-ad[ri, ci], k_steps - 1),
                                np.tile(-bd[rb, cb], k_steps)]
    rhs: list[NDArray[Any]] = [ad @ x0, np.zeros(9 * (k_steps - 1))]
    row = n_state
    flight: NDArray[np.bool_] = np.asarray(~horizon.contacts.active.any(axis=1), dtype=bool)
    g = np.asarray(horizon.gravity, dtype=float)
    three = np.arange(3)
    for step in np.flatnonzero(flight[1:]) + 1:  # in flight (no contact): a_i = g
        rows.append(row + three)
        cols.append(state_column(int(step), 6) + three)
        vals.append(np.ones(3))
        rhs.append(g.copy())
        row += 3
    if weights.terminal_hard:
        rows.append(row + three)
        cols.append(state_column(k_steps, 0) + three)
        vals.append(np.ones(3))
        rhs.append(np.asarray(horizon.com_final, dtype=float))
        row += 3
    if horizon.terminal_velocity_zero:
        rows.append(row + three)
        cols.append(state_column(k_steps, 3) + three)
        vals.append(np.ones(3))
        rhs.append(np.zeros(3))
        row += 3
    eq = (np.concatenate(rows).astype(np.int64), np.concatenate(cols).astype(np.int64),
          np.concatenate(vals).astype(float), np.concatenate(rhs))

    # a <= a_max, then -a <= a_max, over the accelerations of steps 1..K.
    acc_cols = (9 * steps + 6 + three).ravel()
    n_acc = acc_cols.size
    rows = [np.arange(2 * n_acc)]
    cols = [np.concatenate([acc_cols, acc_cols])]
    vals = [np.concatenate([np.ones(n_acc), -np.ones(n_acc)])]
    rhs = [np.full(2 * n_acc, horizon.a_max)]
    row = 2 * n_acc
    # Per step 1..K: z_i <= z_hi (if bounded), then z_lo - z_i <= 0 (if bounded).
    z_lo, z_hi = horizon.height_bounds()
    bounded = np.column_stack([np.isfinite(z_hi[1:]), np.isfinite(z_lo[1:])]).ravel()
    z_cols = np.repeat(9 * np.arange(k_steps) + 2, 2)[bounded]
    rows.append(row + np.arange(z_cols.size))
    cols.append(z_cols)
    vals.append(np.tile([1.0, -1.0], k_steps)[bounded])
    rhs.append(np.column_stack([z_hi[1:], -z_lo[1:]]).ravel()[bounded])
    row += z_cols.size

    if clearance is not None:
        # n_j . p_i >= max_c n_j . c + clearance, per step 1..K and active contact j (in
        # the order of their indices), n_j the normal of j's first active point.
        contacts = horizon.contacts
        owner_of = contacts.contact_of_point
        owners = np.unique(owner_of)
        member = owner_of[None, :] == owners[:, None]  # (C, N)
        act = contacts.active[1:, None, :] & member[None, :, :]  # (K, C, N)
        on = act.any(axis=2)  # (K, C)
        first_point = np.argmax(act, axis=2)  # (K, C)
        normal = np.take_along_axis(contacts.normals[1:], first_point[:, :, None],
                                    axis=1)  # (K, C, 3)
        pts = contacts.points[1:]  # (K, N, 3)
        dots = np.matmul(pts[:, None, :, :], normal[:, :, :, None])[..., 0]  # (K, C, N)
        height = np.where(act, dots, -np.inf).max(axis=2)  # (K, C)
        k_idx, c_idx = np.nonzero(on)
        count = k_idx.size
        rows.append(np.repeat(row + np.arange(count), 3))
        cols.append((9 * k_idx[:, None] + three).ravel())
        vals.append(-normal[k_idx, c_idx].ravel())
        rhs.append(-(height[k_idx, c_idx] + clearance))
        row += count

    ref = np.asarray(horizon.com_reference, dtype=float)
    p_diag = np.zeros(12 * k_steps)
    q_lin = np.zeros(12 * k_steps)
    pc = (9 * steps + three).ravel()
    p_diag[pc] = 2.0 * weights.q_tracking
    q_lin[pc] = (-2.0 * weights.q_tracking * ref[1:]).ravel()
    p_diag[n_state:] = 2.0 * weights.q_jerk
    constant = weights.q_tracking * float(np.sum(ref[1:] ** 2))
    if not weights.terminal_hard and weights.terminal_weight > 0.0:
        pc = state_column(k_steps, 0) + three
        xf = np.asarray(horizon.com_final, dtype=float)
        p_diag[pc] += 2.0 * weights.terminal_weight
        q_lin[pc] += -2.0 * weights.terminal_weight * xf
        constant += weights.terminal_weight * float(xf @ xf)
    return StaticRows(*eq,  # type: ignore[arg-type]  # eq's index arrays are int64
                      np.concatenate(rows).astype(np.int64),
                      np.concatenate(cols).astype(np.int64),
                      np.concatenate(vals).astype(float), np.concatenate(rhs), p_diag, q_lin,
                      constant, flight)


@dataclass(frozen=True)
class _Layout:
    """What :func:`build_succession` derives from the static rows and the facets' steps only."""

    pattern: CscPattern
    p_mat: sp.csc_matrix
    q_vec: FloatArray
    cones: list[Any]
    key: tuple[Any, ...]


#: The last layout built, with the static rows (held, so compared by identity), the
#: weights and the facets' steps it was built for: the successions of one horizon share it.
_LAST_LAYOUT: list[tuple[StaticRows, ProblemWeights, bytes, _Layout]] = []


def _layout(static: StaticRows, weights: ProblemWeights, facet_step: NDArray[np.int64]
            ) -> _Layout:
    """The succession's sparsity, objective and cones (cached for the last horizon)."""
    steps = np.asarray(facet_step, dtype=np.int64)
    steps_key = steps.tobytes()
    if _LAST_LAYOUT:
        last_static, last_weights, last_steps, layout = _LAST_LAYOUT[0]
        if last_static is static and last_weights == weights and last_steps == steps_key:
            return layout
    k_steps = static.p_diag.size // 12
    num_f = int(steps.size)
    n_var = 12 * k_steps + num_f
    slack_col = 12 * k_steps + np.arange(num_f)
    n_eq = int(static.eq_rhs.size)
    n_ineq_static = int(static.ineq_rhs.size)
    # s >= 0, as -s <= 0
    slack_rows = n_eq + n_ineq_static + np.arange(num_f)
    # One 4-row second-order cone per facet, on u = (p_i, a_i) and s_f.
    first = n_eq + n_ineq_static + num_f + 4 * np.arange(num_f)
    u_cols = 9 * (steps[:, None] - 1) + np.array([0, 1, 2, 6, 7, 8])
    soc_rows = np.concatenate([
        np.repeat(first, 6), np.repeat(first, 1), np.repeat(first + 1, 6),
        np.repeat(first + 1, 1), np.repeat(first + 2, 6), np.repeat(first + 3, 6)])
    soc_cols = np.concatenate([u_cols.ravel(), slack_col, u_cols.ravel(), slack_col,
                               u_cols.ravel(), u_cols.ravel()])
    rows = np.concatenate([static.eq_rows, n_eq + static.ineq_rows, slack_rows, soc_rows])
    cols = np.concatenate([static.eq_cols, static.ineq_cols, slack_col, soc_cols])
    n_rows = n_eq + n_ineq_static + 5 * num_f
    pattern, a_key = csc_pattern(rows, cols, (n_rows, n_var))
    p_diag = np.concatenate([static.p_diag, np.full(num_f, 2.0 * weights.slack_weight
                                                    if weights.squared_slack else 0.0)])
    nz = np.flatnonzero(p_diag)
    # A diagonal in CSC directly: column j holds the entry (j, j) when p_diag[j] != 0.
    p_mat = sp.csc_matrix((p_diag[nz], nz.astype(np.int32),
                           np.searchsorted(nz, np.arange(n_var + 1)).astype(np.int32)),
                          shape=(n_var, n_var))
    q_vec = np.concatenate([static.q_lin, np.full(num_f, 0.0 if weights.squared_slack
                                                  else weights.slack_weight)])
    cones: list[Any] = [clarabel.ZeroConeT(n_eq),
                        clarabel.NonnegativeConeT(n_ineq_static + num_f)]
    cones += [clarabel.SecondOrderConeT(4)] * num_f
    key = (a_key, nz.tobytes(), n_eq, n_ineq_static, num_f)
    layout = _Layout(pattern=pattern, p_mat=p_mat, q_vec=q_vec, cones=cones, key=key)
    _LAST_LAYOUT[:] = [(static, weights, steps_key, layout)]
    return layout


def build_succession(static: StaticRows, weights: ProblemWeights, facet_step: NDArray[np.int64],
                     restriction: Restriction) -> SuccessionProblem:
    """Assemble (15) for one succession.

    Args:
        static: The rows built once per horizon by :func:`build_static_rows`.
        weights: The weights.
        facet_step: The step ``i`` (1..K) of each facet constraint, shape (F,).
        restriction: The restricted constraints (15), one per facet.
    """
    layout = _layout(static, weights, facet_step)
    k_steps = static.p_diag.size // 12
    num_f = int(np.asarray(facet_step).size)
    half_slope = 0.5 * restriction.slope
    soc_vals = np.concatenate([
        half_slope.ravel(), np.full(num_f, -0.5), half_slope.ravel(), np.full(num_f, -0.5),
        -restriction.factor[:, :, 0].ravel(), -restriction.factor[:, :, 1].ravel()])
    soc_rhs = np.zeros(4 * num_f)
    soc_rhs[0::4] = 0.5 * (restriction.offset + 1.0)
    soc_rhs[1::4] = 0.5 * (restriction.offset - 1.0)
    vals = np.concatenate([static.eq_vals, static.ineq_vals, -np.ones(num_f), soc_vals])
    a_mat = layout.pattern.matrix(vals)
    b_vec = np.concatenate([static.eq_rhs, static.ineq_rhs, np.zeros(num_f), soc_rhs])
    # The objective's arrays are shared by the successions of a horizon: Clarabel copies
    # them, and nothing here writes to them.
    return SuccessionProblem(P=layout.p_mat, q=layout.q_vec, A=a_mat, b=b_vec,
                             cones=layout.cones, num_steps=k_steps, num_facets=num_f,
                             constant=static.constant, key=layout.key)
