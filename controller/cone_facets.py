r"""The facets of the cone spanned by the vectors ``c_j - x``, for any set of contacts.

The balance criterion (11) asks that ``M (g - xdd)`` lie in the cone
``C(x) = {sum_j alpha_j (c_j - x), alpha_j >= 0}``. When ``C`` is a pointed 3-D polyhedral
cone it is the intersection of the half-spaces of its facets, and a facet is spanned by two
extreme generators ``w_a = c_a - x`` and ``w_b = c_b - x``; with the pair oriented so that
the other generators lie on the positive side, membership is the triple products of (12):

.. math::  (w_a \times w_b) \cdot (g - \ddot x) \ge 0 \quad \text{for every facet } (a, b).

The paper writes these for one foot (its 4 vertices, consecutive pairs) and for two feet
(the top and bottom point of each, 4 generators). Here the facets are enumerated for any
generators: a pair ``(a, b)`` is a facet when every generator is on the non-negative side
of ``w_a x w_b`` and the generators in that plane lie between ``w_a`` and ``w_b``. With
``n <= ~12`` generators this explicit ``O(n^3)`` test is cheaper than a convex hull call
and needs no special case for coplanar generators (two side-by-side feet put four
vertices in one facet plane, which a triangulating hull would split).

Orientation: with ``g = (0, 0, -9.81)`` and the CoM above the contacts, the oriented pairs
go clockwise seen from above (see PAPER-NOTES); the enumeration finds the orientation
itself, so callers never order vertices by hand.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numba import njit  # type: ignore[import-untyped]
from numpy.typing import NDArray

from mcwalk.controller.contact_plan import BoolArray, ContactSamples, FloatArray

#: Angular tolerance, in [rad] (as a sine), for "in the facet plane" and "between".
ANGLE_TOL = 1e-9

#: Which contact points generate the cone: the paper's choice (``paper``: 4 vertices in
#: single support, the top and bottom points of each foot in double support, all points
#: otherwise) or every active point (``all``).
GeneratorChoice = Literal["paper", "all"]
GENERATOR_CHOICES: tuple[str, ...] = ("paper", "all")


@dataclass(frozen=True)
class ConeFacets:
    """The facets of one cone.

    Attributes:
        pairs: Oriented generator index pairs ``(a, b)``, shape (F, 2): the cone is
            ``{v : (w_a x w_b) . v >= 0 for every pair}``.
        rank: Dimension of the span of the generators (3 for a solid cone).
        whole_space: The generators positively span R^3 (no facet, every ``v`` inside).
    """

    pairs: NDArray[np.int64]
    rank: int
    whole_space: bool


def cross3(a: FloatArray, b: FloatArray) -> FloatArray:
    """``a x b`` over the last axis (np.cross costs ~30 us a call on small arrays)."""
    return np.stack(
        [a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
         a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
         a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def enumerate_facets(generators: FloatArray) -> ConeFacets:
    """Enumerate the facets of ``cone{w_1..w_n}``.

    Args:
        generators: The vectors ``w_j = c_j - x``, in [m], shape (n, 3). Repeated or
            zero vectors are allowed (they are ignored as facet ends).

    Returns:
        The oriented facet pairs. A cone of rank < 3 (all generators in a plane through
        ``x``) has no facet description: ``pairs`` is empty and ``rank`` says why.
    """
    return enumerate_facets_batch(np.asarray(generators, dtype=float)[None])[0]


def enumerate_facets_batch(generators: FloatArray) -> list[ConeFacets]:
    """:func:`enumerate_facets` for S cones of n generators each (compiled).

    See :func:`facet_pairs_batch`.

    Args:
        generators: The vectors ``w_j``, in [m], shape (S, n, 3).

    Returns:
        One :class:`ConeFacets` per cone.
    """
    count, a, b, rank, whole = facet_pairs_batch(generators)
    out = []
    for s in range(count.size):
        pairs = np.column_stack([a[s, :count[s]], b[s, :count[s]]]).astype(np.int64)
        out.append(ConeFacets(pairs=pairs.reshape(-1, 2), rank=int(rank[s]),
                              whole_space=bool(whole[s])))
    return out


def facet_pairs_batch(generators: FloatArray) -> tuple[NDArray[np.int64], NDArray[np.int64],
                                                        NDArray[np.int64], NDArray[np.int64],
                                                        NDArray[np.bool_]]:
    """The facets of S cones as arrays, compiled with Numba.

    The algorithm of :func:`facet_pairs_reference`, about 30 x faster on the planner's 4-
    and 8-generator cones; the same pairs in the same order (tested).

    Args:
        generators: The vectors ``w_j``, in [m], shape (S, n, 3).

    Returns:
        ``count`` (S,), the oriented pairs ``a``, ``b`` (S, n (n-1) / 2; the first
        ``count[s]`` of row ``s`` are its facets, in the reference's order), ``rank`` (S,)
        and ``whole_space`` (S,).
    """
    w = np.ascontiguousarray(generators, dtype=np.float64)
    if w.ndim != 3 or w.shape[2] != 3:
        raise ValueError(f"generators must have shape (S, n, 3), got {w.shape}")
    return _facets_kernel(w, ANGLE_TOL)  # type: ignore[no-any-return]


@njit(cache=True)  # type: ignore[untyped-decorator]
def _same_plane(nrm, p, q):  # type: ignore[no-untyped-def]  # pragma: no cover (compiled)
    """Whether the unit normals ``nrm[p]`` and ``nrm[q]`` are the same plane's."""
    return (nrm[p, 0] * nrm[q, 0] + nrm[p, 1] * nrm[q, 1] + nrm[p, 2] * nrm[q, 2]
            > 1.0 - 1e-9)


@njit(cache=True)  # type: ignore[untyped-decorator]
def _facets_kernel(w, tol):  # type: ignore[no-untyped-def]  # pragma: no cover (compiled)
    num_s, n = w.shape[0], w.shape[1]
    num_p = n * (n - 1) // 2
    count = np.zeros(num_s, dtype=np.int64)
    out_a = np.zeros((num_s, max(num_p, 1)), dtype=np.int64)
    out_b = np.zeros((num_s, max(num_p, 1)), dtype=np.int64)
    ranks = np.zeros(num_s, dtype=np.int64)
    whole = np.zeros(num_s, dtype=np.bool_)
    if n < 3:
        for s in range(num_s):
            ranks[s] = min(n, 2)
        return count, out_a, out_b, ranks, whole
    ia = np.empty(num_p, dtype=np.int64)
    ib = np.empty(num_p, dtype=np.int64)
    p = 0
    for i in range(n):
        for j in range(i + 1, n):
            ia[p] = i
            ib[p] = j
            p += 1
    u = np.empty((n, 3))
    end_ok = np.empty(n, dtype=np.bool_)
    nrm = np.empty((num_p, 3))
    pa = np.empty(num_p, dtype=np.int64)
    pb = np.empty(num_p, dtype=np.int64)
    support = np.empty(num_p, dtype=np.bool_)
    extreme = np.empty(num_p, dtype=np.bool_)
    lone = np.empty(num_p, dtype=np.bool_)
    for s in range(num_s):
        for j in range(n):
            norm = np.sqrt(w[s, j, 0] ** 2 + w[s, j, 1] ** 2 + w[s, j, 2] ** 2)
            d = max(norm, 1e-300)
            for c in range(3):
                u[j, c] = w[s, j, c] / d
            repeated = False
            for k in range(j):
                dist = np.sqrt((u[j, 0] - u[k, 0]) ** 2 + (u[j, 1] - u[k, 1]) ** 2
                               + (u[j, 2] - u[k, 2]) ** 2)
                if dist <= 1e-9:
                    repeated = True
            end_ok[j] = norm > 1e-12 and not repeated
        sv = np.linalg.svd(u, full_matrices=False)[1]
        rank = 0
        for v in sv:
            if v > 1e-9:
                rank += 1
        ranks[s] = rank
        any_support = False
        for p in range(num_p):
            a, b = ia[p], ib[p]
            n0 = u[a, 1] * u[b, 2] - u[a, 2] * u[b, 1]
            n1 = u[a, 2] * u[b, 0] - u[a, 0] * u[b, 2]
            n2 = u[a, 0] * u[b, 1] - u[a, 1] * u[b, 0]
            length = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
            ok = length > tol and end_ok[a] and end_ok[b]
            d = max(length, 1e-300)
            n0, n1, n2 = n0 / d, n1 / d, n2 / d
            positive = True
            negative = True
            for j in range(n):
                side = n0 * u[j, 0] + n1 * u[j, 1] + n2 * u[j, 2]
                if side < -tol:
                    positive = False
                if side > tol:
                    negative = False
            negative = negative and not positive
            support[p] = ok and (positive or negative) and rank >= 3
            any_support = any_support or support[p]
            if positive:
                pa[p], pb[p] = a, b
                nrm[p, 0], nrm[p, 1], nrm[p, 2] = n0, n1, n2
            else:
                pa[p], pb[p] = b, a
                nrm[p, 0], nrm[p, 1], nrm[p, 2] = -n0, -n1, -n2
        for p in range(num_p):
            ext = support[p]
            if ext:
                a, b = pa[p], pb[p]
                m0, m1, m2 = nrm[p, 0], nrm[p, 1], nrm[p, 2]
                # cross(nrm, u_a) and cross(u_b, nrm)
                c0 = m1 * u[a, 2] - m2 * u[a, 1]
                c1 = m2 * u[a, 0] - m0 * u[a, 2]
                c2 = m0 * u[a, 1] - m1 * u[a, 0]
                e0 = u[b, 1] * m2 - u[b, 2] * m1
                e1 = u[b, 2] * m0 - u[b, 0] * m2
                e2 = u[b, 0] * m1 - u[b, 1] * m0
                for j in range(n):
                    in_plane = abs(m0 * u[j, 0] + m1 * u[j, 1] + m2 * u[j, 2]) <= tol
                    if not in_plane:
                        continue
                    after_a = c0 * u[j, 0] + c1 * u[j, 1] + c2 * u[j, 2] >= -tol
                    before_b = e0 * u[j, 0] + e1 * u[j, 1] + e2 * u[j, 2] >= -tol
                    same_way = ((u[a, 0] + u[b, 0]) * u[j, 0] + (u[a, 1] + u[b, 1]) * u[j, 1]
                                + (u[a, 2] + u[b, 2]) * u[j, 2]) >= 0.0
                    if not (after_a and before_b and same_way):
                        ext = False
                        break
            extreme[p] = ext
        for p in range(num_p):
            has_extreme = False
            for q in range(num_p):
                if extreme[q] and _same_plane(nrm, p, q):
                    has_extreme = True
                    break
            lone[p] = support[p] and not extreme[p] and not has_extreme
        c = 0
        for p in range(num_p):
            chosen = extreme[p]
            if not chosen and lone[p]:
                earlier = False
                for q in range(p):
                    if lone[q] and _same_plane(nrm, p, q):
                        earlier = True
                        break
                chosen = not earlier
            if chosen:
                out_a[s, c] = pa[p]
                out_b[s, c] = pb[p]
                c += 1
        count[s] = c
        whole[s] = rank >= 3 and not any_support
    return count, out_a, out_b, ranks, whole


def facet_pairs_reference(generators: FloatArray) -> list[ConeFacets]:
    """:func:`enumerate_facets` for S cones, vectorized over S with NumPy.

    The readable statement of the algorithm, kept to test the compiled one against.

    Args:
        generators: The vectors ``w_j``, in [m], shape (S, n, 3).

    Returns:
        One :class:`ConeFacets` per cone.
    """
    w = np.asarray(generators, dtype=float)
    num_s, n = w.shape[0], w.shape[1]
    empty = np.zeros((0, 2), dtype=np.int64)
    if n < 3:
        return [ConeFacets(pairs=empty, rank=min(n, 2), whole_space=False)] * num_s
    norms = np.linalg.norm(w, axis=2)
    u = w / np.maximum(norms, 1e-300)[:, :, None]
    # A generator may end a facet unless it is zero or repeats an earlier direction.
    dist = np.linalg.norm(u[:, :, None, :] - u[:, None, :, :], axis=3)
    repeated = np.any(np.tril(dist <= 1e-9, k=-1), axis=2)
    end_ok = (norms > 1e-12) & ~repeated
    rank = np.sum(np.linalg.svd(u, compute_uv=False) > 1e-9, axis=1)
    ut = u.transpose(0, 2, 1)
    ia, ib = np.triu_indices(n, k=1)
    normal = cross3(u[:, ia], u[:, ib])  # (S, P, 3)
    length = np.linalg.norm(normal, axis=2)
    ok = (length > ANGLE_TOL) & end_ok[:, ia] & end_ok[:, ib]
    normal = normal / np.maximum(length, 1e-300)[:, :, None]
    side = normal @ ut
    positive = np.all(side >= -ANGLE_TOL, axis=2)
    negative = np.all(side <= ANGLE_TOL, axis=2) & ~positive
    support = ok & (positive | negative) & (rank >= 3)[:, None]
    # Orient every supporting plane so that the cone is on its positive side.
    a = np.where(positive, ia[None, :], ib[None, :])
    b = np.where(positive, ib[None, :], ia[None, :])
    nrm = np.where(positive[:, :, None], normal, -normal)
    rows = np.arange(num_s)[:, None]
    ua, ub = u[rows, a], u[rows, b]
    in_plane = np.abs(nrm @ ut) <= ANGLE_TOL
    # A generator c of the facet plane lies between w_a and w_b when
    # (w_a x w_c) . n >= 0 and (w_c x w_b) . n >= 0 (and it is not opposite to both).
    after_a = cross3(nrm, ua) @ ut >= -ANGLE_TOL
    before_b = cross3(ub, nrm) @ ut >= -ANGLE_TOL
    same_way = (ua + ub) @ ut >= 0.0
    extreme = support & np.all(~in_plane | (after_a & before_b & same_way), axis=2)
    # A plane whose generators span a half-plane (a non-pointed cone) has no extreme
    # pair: keep one pair per such plane, whose triple product is then that half-space.
    same_plane = nrm @ nrm.transpose(0, 2, 1) > 1.0 - 1e-9
    has_extreme = np.any(same_plane & extreme[:, None, :], axis=2)
    lone = support & ~extreme & ~has_extreme
    earlier_lone = np.any(np.tril(same_plane, k=-1) & lone[:, None, :], axis=2)
    chosen = extreme | (lone & ~earlier_lone)
    out = []
    for s in range(num_s):
        keep = np.flatnonzero(chosen[s])
        pairs = np.column_stack([a[s, keep], b[s, keep]]).astype(np.int64)
        out.append(ConeFacets(pairs=pairs.reshape(-1, 2), rank=int(rank[s]),
                              whole_space=bool(rank[s] >= 3 and not support[s].any())))
    return out


def in_cone(generators: FloatArray, vector: FloatArray, facets: ConeFacets,
            tol: float = 1e-9) -> bool:
    """Whether ``vector`` satisfies every triple product (12) of ``facets``.

    Args:
        generators: The vectors ``w_j``, shape (n, 3).
        vector: The vector to test (e.g. ``g - xdd``), shape (3,).
        facets: The facets of ``cone(generators)``.
        tol: Tolerance on the normalized triple products (a sine times ``|vector|``).
    """
    if facets.rank < 3:
        return False
    w = np.asarray(generators, dtype=float)
    a, b = w[facets.pairs[:, 0]], w[facets.pairs[:, 1]]
    normal = np.cross(a, b)
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return bool(np.all(normal @ np.asarray(vector) >= -tol))


def balance_generators(contacts: ContactSamples, step: int,
                       choice: GeneratorChoice = "paper",
                       exclude: int | None = None) -> FloatArray:
    """The contact points that generate the balance cone at instant ``step``.

    ``paper``: one foot alone gives its 4 vertices; two feet alone give, for each, the
    midpoints of its front ("top") and back ("bottom") edges (Fig. 5(b)), a subset of the
    feet's cone whatever their placement; any other set of active contacts gives all its
    points. ``all``: every active point.

    Args:
        contacts: The sampled contacts.
        step: Index into ``contacts.times``.
        choice: ``paper`` or ``all``.
        exclude: A contact (index into ``contacts.names``) left out, as if inactive.

    Returns:
        The points ``c_j``, in [m], shape (n, 3) (n = 0 in flight).
    """
    active: BoolArray = contacts.active[step]
    if exclude is not None:
        active = active & (contacts.contact_of_point != exclude)
    points = contacts.points[step]
    if choice == "all":
        return points[active]
    owners = np.unique(contacts.contact_of_point[active])
    kinds = [contacts.kinds[o] for o in owners]
    if len(owners) == 2 and all(k == "rectangle" for k in kinds):
        out = []
        for o in owners:
            v = points[contacts.contact_of_point == o]  # CCW: front-left, back-left, ...
            out.append(0.5 * (v[0] + v[3]))  # top: front edge midpoint
            out.append(0.5 * (v[1] + v[2]))  # bottom: back edge midpoint
        return np.array(out)
    return points[active]
