"""Many small 3-row non-negative least-squares problems solved at once.

AQP's alpha-step (Section 3.2) separates into one NNLS per time step: with ``x`` fixed,
``min_{alpha_i >= 0} ||b_i - W_i alpha_i||`` where the columns of ``W_i`` (3 x N) are the
vectors ``c_j - x_i``. Called per step from Python (scipy's NNLS) it costs about 15 us a
step, more than the x-step QP; vectorized in NumPy it is no faster, since the arrays are
tiny and each operation costs its call overhead. So the loop is compiled with Numba.

Three rows allow an exact direct method. An optimal ``alpha`` can always be chosen with
linearly independent active columns, hence with at most 3 non-zero entries
(Caratheodory), and on that support it is the unconstrained least-squares solution.
Conversely any support whose least-squares solution is non-negative gives a feasible
point. The optimum is therefore the best, over the supports of size 0 to 3 whose
least-squares solution is non-negative, of that solution; each has a closed form (Cramer's
rule with triple products for 3 columns, the 2x2 normal equations, a projection). A
support of 3 columns fits exactly, so the search stops at the first feasible one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit  # type: ignore[import-untyped]
from numpy.typing import NDArray

from mcwalk.controller.contact_plan import BoolArray, FloatArray

#: Relative threshold below which a support's columns count as linearly dependent.
DEGENERATE = 1e-12


@dataclass(frozen=True)
class BatchedNnlsResult:
    """Solutions of a batch of NNLS problems.

    Attributes:
        x: Solutions, shape (T, N); 0 where the mask is off.
        residual: ``||b - W x||`` per problem, shape (T,).
        support_size: Number of non-zero entries of each solution, shape (T,).
    """

    x: FloatArray
    residual: FloatArray
    support_size: NDArray[np.int64]


@njit(cache=True)  # type: ignore[untyped-decorator]
def _solve_one(v: FloatArray, b: FloatArray, cols: NDArray[np.int64], x: FloatArray) -> int:
    """NNLS for one step: columns ``v[cols]`` (rows of v are the 3-vectors); writes ``x``."""
    m = cols.shape[0]
    # Size 3: exact fit by Cramer's rule, b = a_i v_i + a_j v_j + a_k v_k.
    for p in range(m):
        i = cols[p]
        for q in range(p + 1, m):
            j = cols[q]
            for r in range(q + 1, m):
                k = cols[r]
                cx = v[j, 1] * v[k, 2] - v[j, 2] * v[k, 1]
                cy = v[j, 2] * v[k, 0] - v[j, 0] * v[k, 2]
                cz = v[j, 0] * v[k, 1] - v[j, 1] * v[k, 0]
                det = v[i, 0] * cx + v[i, 1] * cy + v[i, 2] * cz
                ni = v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2
                nj = v[j, 0] ** 2 + v[j, 1] ** 2 + v[j, 2] ** 2
                nk = v[k, 0] ** 2 + v[k, 1] ** 2 + v[k, 2] ** 2
                if abs(det) <= DEGENERATE * np.sqrt(ni * nj * nk):
                    continue
                a_i = (b[0] * cx + b[1] * cy + b[2] * cz) / det
                if a_i < 0.0:
                    continue
                a_j = (b[0] * (v[k, 1] * v[i, 2] - v[k, 2] * v[i, 1])
                       + b[1] * (v[k, 2] * v[i, 0] - v[k, 0] * v[i, 2])
                       + b[2] * (v[k, 0] * v[i, 1] - v[k, 1] * v[i, 0])) / det
                if a_j < 0.0:
                    continue
                a_k = (b[0] * (v[i, 1] * v[j, 2] - v[i, 2] * v[j, 1])
                       + b[1] * (v[i, 2] * v[j, 0] - v[i, 0] * v[j, 2])
                       + b[2] * (v[i, 0] * v[j, 1] - v[i, 1] * v[j, 0])) / det
                if a_k < 0.0:
                    continue
                x[i], x[j], x[k] = a_i, a_j, a_k
                return 3
    # No exact non-negative fit: the best support of size 2, 1 or 0.
    bb = b[0] ** 2 + b[1] ** 2 + b[2] ** 2
    best = bb
    best_size = 0
    bi, bj, ai_best, aj_best = -1, -1, 0.0, 0.0
    for p in range(m):
        i = cols[p]
        gii = v[i, 0] ** 2 + v[i, 1] ** 2 + v[i, 2] ** 2
        wbi = v[i, 0] * b[0] + v[i, 1] * b[1] + v[i, 2] * b[2]
        if gii > 0.0 and wbi > 0.0:
            res = bb - wbi * wbi / gii
            if res < best:
                best, best_size, bi, bj, ai_best = res, 1, i, -1, wbi / gii
        for q in range(p + 1, m):
            j = cols[q]
            gjj = v[j, 0] ** 2 + v[j, 1] ** 2 + v[j, 2] ** 2
            gij = v[i, 0] * v[j, 0] + v[i, 1] * v[j, 1] + v[i, 2] * v[j, 2]
            wbj = v[j, 0] * b[0] + v[j, 1] * b[1] + v[j, 2] * b[2]
            det = gii * gjj - gij * gij
            if det <= DEGENERATE * gii * gjj:
                continue
            a_i = (gjj * wbi - gij * wbj) / det
            a_j = (gii * wbj - gij * wbi) / det
            if a_i < 0.0 or a_j < 0.0:
                continue
            res = bb - a_i * wbi - a_j * wbj
            if res < best:
                best, best_size, bi, bj, ai_best, aj_best = res, 2, i, j, a_i, a_j
    if best_size >= 1:
        x[bi] = ai_best
    if best_size == 2:
        x[bj] = aj_best
    return best_size


@njit(cache=True)  # type: ignore[untyped-decorator]
def _solve_all(w: FloatArray, b: FloatArray, mask: BoolArray, upper: FloatArray,
               x: FloatArray, size: NDArray[np.int64], residual: FloatArray) -> None:
    num_t, _, n = w.shape
    v = np.empty((n, 3))
    cols = np.empty(n, dtype=np.int64)
    bounded = np.empty(n, dtype=np.int64)
    trial = np.empty(n)
    rhs = np.empty(3)
    for t in range(num_t):
        nb = 0
        for c in range(n):
            v[c, 0], v[c, 1], v[c, 2] = w[t, 0, c], w[t, 1, c], w[t, 2, c]
            if mask[t, c] and upper[t, c] < np.inf:
                bounded[nb] = c
                nb += 1
        best = np.inf
        # Every subset of the bounded columns held at their bound; the others solved.
        for combo in range(1 << nb):
            rhs[0], rhs[1], rhs[2] = b[t, 0], b[t, 1], b[t, 2]
            trial[:] = 0.0
            m = 0
            for c in range(n):
                if not mask[t, c]:
                    continue
                held = False
                for k in range(nb):
                    if bounded[k] == c and (combo >> k) & 1:
                        held = True
                if held:
                    trial[c] = upper[t, c]
                    rhs[0] -= upper[t, c] * v[c, 0]
                    rhs[1] -= upper[t, c] * v[c, 1]
                    rhs[2] -= upper[t, c] * v[c, 2]
                else:
                    cols[m] = c
                    m += 1
            count = _solve_one(v, rhs, cols[:m], trial)
            valid = True
            for k in range(nb):
                if trial[bounded[k]] > upper[t, bounded[k]] * (1.0 + 1e-9) + 1e-12:
                    valid = False
            if not valid:
                continue
            r0, r1, r2 = b[t, 0], b[t, 1], b[t, 2]
            for c in range(n):
                r0 -= w[t, 0, c] * trial[c]
                r1 -= w[t, 1, c] * trial[c]
                r2 -= w[t, 2, c] * trial[c]
            res = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            if res < best - 1e-12:
                best = res
                x[t, :] = trial
                size[t] = count
                residual[t] = res
            if best <= 1e-12:
                break


def nnls3(w: FloatArray, b: FloatArray, mask: BoolArray,
          upper: FloatArray | None = None) -> BatchedNnlsResult:
    """Solve ``min_{0 <= x_t <= u_t, x_t[~mask_t] = 0} ||b_t - W_t x_t||`` for every ``t``.

    Upper bounds (a hand's force limit) are handled exactly by enumeration: for every
    subset of the bounded columns held at their bound, the others are solved as an NNLS,
    and the best solution that respects every bound is kept. (If the optimum has a set
    ``U`` of columns at their bound, the subset ``U`` yields it; the set of optima is
    convex, so a bound crossed by one optimum is met exactly by another.) The cost doubles
    per bounded column: meant for a hand or two.

    Args:
        w: Matrices ``W_t`` with 3 rows, shape (T, 3, N).
        b: Right-hand sides, shape (T, 3).
        mask: Which columns exist in each problem, shape (T, N).
        upper: Upper bounds, shape (T, N) (``inf``: none); default: none.

    Returns:
        The solutions and residuals.
    """
    w = np.ascontiguousarray(w, dtype=np.float64)
    b = np.ascontiguousarray(b, dtype=np.float64)
    mask = np.ascontiguousarray(mask, dtype=np.bool_)
    if w.ndim != 3 or w.shape[1] != 3:
        raise ValueError(f"nnls3 needs matrices of shape (T, 3, N), got {w.shape}")
    num_t, _, n = w.shape
    x = np.zeros((num_t, n))
    size = np.zeros(num_t, dtype=np.int64)
    residual = np.zeros(num_t)
    if upper is None:
        ub = np.full((num_t, n), np.inf)
    else:  # validated only when given: this runs three times per AQP solve
        ub = np.ascontiguousarray(np.broadcast_to(upper, (num_t, n)), dtype=np.float64)
        if (ub < 0).any() or np.isnan(ub).any():
            raise ValueError("nnls3: upper bounds must be >= 0")
        if int((mask & np.isfinite(ub)).sum(axis=1).max(initial=0)) > 6:
            raise ValueError("nnls3: at most 6 bounded columns per problem")
    _solve_all(w, b, mask, ub, x, size, residual)
    return BatchedNnlsResult(x=x, residual=residual, support_size=size)


def force_bounds(w: FloatArray, max_force: FloatArray) -> FloatArray | None:
    """The multipliers' upper bounds from the contacts' force bounds, for :func:`nnls3`.

    A limb's bound ``|f_j| = alpha_j |c_j - x| <= F_j`` is ``alpha_j <= F_j / |c_j - x|``.

    Args:
        w: Matrices ``W_t`` (columns ``c_j - x``), shape (T, 3, N).
        max_force: Per column, ``F_j`` in [N] (inf: none), shape (N,).

    Returns:
        The bounds, shape (T, N) (inf where unbounded), or ``None`` when no column is.
    """
    if max_force.min(initial=np.inf) == np.inf:
        return None
    dist = np.linalg.norm(w, axis=1)  # (T, N)
    return np.where(np.isfinite(max_force)[None, :],
                    max_force[None, :] / np.maximum(dist, 1e-9), np.inf)
