r"""The balance constraints (12) as quadratic forms, and their convex restriction (15).

For a facet ``(a, b)`` of the cone of the contact points (see :mod:`cone_facets`) and the
CoM position ``p`` and acceleration ``a`` of one time step, ``w_a x w_b`` is affine in
``p``: ``(c_a - p) x (c_b - p) = c_a x c_b + d x p`` with ``d = c_b - c_a``. The triple
product (12) is therefore a bilinear, indefinite quadratic in ``u = (p, a)`` (R^6):

.. math::

    \tau(u) = (w_a \times w_b) \cdot (g - a)
             = (c_a \times c_b) \cdot g + (g \times d) \cdot p
               - (c_a \times c_b) \cdot a - a^T [d]_\times p \ge 0 .

Written in the form (14), ``u^T A u + q^T u <= b`` with

.. math::

    A = \tfrac12 \begin{bmatrix} 0 & [d]_\times^T \\ [d]_\times & 0 \end{bmatrix}, \quad
    q = \begin{bmatrix} d \times g \\ c_a \times c_b \end{bmatrix}, \quad
    b = (c_a \times c_b) \cdot g .

``A`` has eigenvalues ``+-|d|/2`` (each twice) and 0: ``A = A+ + A-`` with ``A+ = L L^T``
of rank 2. The restriction (15) around ``z`` keeps the convex part and linearizes the
concave one (a concave function lies below its tangent, so the restricted set is inside
the true one):

.. math::

    u^T A^+ u + (2 A^- z + q)^T u \le b + z^T A^- z + s, \quad s \ge 0 .

Each constraint is divided by ``c = |w_a(z) x w_b(z)|`` (in [m^2]) so that ``tau / c`` and
the slack ``s`` are the signed distance of ``g - a`` to the facet plane, in [m/s^2].
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from mcwalk.controller.cone_facets import (
    GeneratorChoice,
    balance_generators,
    cross3,
    facet_pairs_batch,
)
from mcwalk.controller.contact_plan import FloatArray
from mcwalk.controller.horizon import Horizon
from mcwalk.errors import InputError


@dataclass(frozen=True)
class QuadraticForms:
    """Constraints (12) in the form (14), ``u^T A u + q^T u <= b``, one per facet.

    Attributes:
        quad: ``A``, shape (F, 6, 6), on ``u = (p, a)`` (position [m], acceleration
            [m/s^2]).
        lin: ``q``, shape (F, 6).
        rhs: ``b``, shape (F,).
    """

    quad: FloatArray
    lin: FloatArray
    rhs: FloatArray


@dataclass(frozen=True)
class Restriction:
    """The convex restriction (15) of each constraint, normalized by ``c``.

    ``|factor^T u|^2 <= offset - slope^T u + s`` (a rotated second-order cone).

    Attributes:
        factor: ``L / sqrt(c)`` with ``A+ = L L^T``, shape (F, 6, 2).
        slope: ``(2 A- z + q) / c``, shape (F, 6).
        offset: ``(b + z^T A- z) / c``, shape (F,), in [m/s^2].
        scale: ``c = |w_a(z) x w_b(z)|``, shape (F,), in [m^2].
    """

    factor: FloatArray
    slope: FloatArray
    offset: FloatArray
    scale: FloatArray


def skew(v: FloatArray) -> FloatArray:
    """``[v]_x`` such that ``[v]_x y = v x y``, for v of shape (..., 3)."""
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1], out[..., 0, 2] = -v[..., 2], v[..., 1]
    out[..., 1, 0], out[..., 1, 2] = v[..., 2], -v[..., 0]
    out[..., 2, 0], out[..., 2, 1] = -v[..., 1], v[..., 0]
    return out


def triple_products(point_a: FloatArray, point_b: FloatArray, position: FloatArray,
                    acceleration: FloatArray, gravity: FloatArray,
                    bound_point: FloatArray | None = None,
                    bound_gain: FloatArray | None = None) -> FloatArray:
    """The triple products (12), ``(w_a x w_b) . (g - a)``, in [m^3/s^2].

    Args:
        point_a: ``c_a``, in [m], shape (F, 3).
        point_b: ``c_b``, in [m], shape (F, 3).
        position: CoM position ``p`` of each facet's step, in [m], shape (F, 3).
        acceleration: CoM acceleration of each facet's step, in [m/s^2], shape (F, 3).
        gravity: ``g``, in [m/s^2], shape (3,).
        bound_point: ``c_h`` of a force-bounded facet (see :func:`quadratic_forms`), (F, 3).
        bound_gain: Its ``k``, in [1/s^2], shape (F,) (0: a plain facet).
    """
    normal = cross3(point_a - position, point_b - position)
    push = np.asarray(gravity) - acceleration
    if bound_point is not None and bound_gain is not None:
        push = push - np.asarray(bound_gain)[:, None] * (bound_point - position)
    return np.sum(normal * push, axis=-1)


def quadratic_forms(point_a: FloatArray, point_b: FloatArray, gravity: FloatArray,
                    bound_point: FloatArray | None = None,
                    bound_gain: FloatArray | None = None) -> QuadraticForms:
    """``A, q, b`` of (14) such that ``-tau(u) = u^T A u + q^T u - b`` (see the module).

    With ``bound_point`` ``c_h`` and ``bound_gain`` ``k`` (a limb's force bound, see
    :func:`bounded_generators`) the constraint is ``(w_a x w_b) . (g - a - k (c_h - p)) >= 0``.
    Its extra term ``k (w_a x w_b) . (c_h - p) = k det[c_a - p, c_b - p, c_h - p]`` is
    affine in ``p`` (every product of two ``p`` cancels in the determinant):
    ``k ((c_a x c_b) . c_h + (c_h x d - c_a x c_b) . p)``, so ``A`` is unchanged.
    """
    g = np.asarray(gravity, dtype=float)
    d = point_b - point_a
    ab = cross3(point_a, point_b)
    num = d.shape[0]
    quad = np.zeros((num, 6, 6))
    dx = skew(d)
    quad[:, 3:, :3] = 0.5 * dx
    quad[:, :3, 3:] = 0.5 * dx.transpose(0, 2, 1)
    lin = np.concatenate([cross3(d, np.broadcast_to(g, d.shape)), ab], axis=1)
    rhs = ab @ g
    if bound_point is not None and bound_gain is not None:
        k = np.asarray(bound_gain, dtype=float)
        lin[:, :3] += k[:, None] * (cross3(bound_point, d) - ab)
        rhs = rhs - k * np.sum(ab * bound_point, axis=1)
    return QuadraticForms(quad=quad, lin=lin, rhs=rhs)


def split_psd(quad: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Split ``A = A+ + A-`` by eigen-decomposition.

    Args:
        quad: Symmetric matrices, shape (F, 6, 6), each of rank <= 4 with two positive
            and two negative eigenvalues (as in (12)).

    Returns:
        ``L`` with ``A+ = L L^T`` (shape (F, 6, 2), the two largest eigenvalues), and
        ``A-`` (shape (F, 6, 6), from the two smallest). The factor keeps a fixed shape
        so that the solver's sparsity pattern does not depend on the data.

    ``A`` depends on the facet's edge ``c_b - c_a`` only, and the feet stay where they are
    over many steps and ticks: the few distinct matrices (bit for bit) are decomposed once
    and kept (:data:`_SPLITS`), which gives the same result as decomposing every copy.
    """
    num = quad.shape[0]
    rows = np.ascontiguousarray(quad).reshape(num, -1)
    keys = [row.tobytes() for row in rows]
    new = [i for i, key in enumerate(keys) if key not in _SPLITS]
    if new:
        if len(_SPLITS) + len(new) > _SPLIT_CACHE_SIZE:
            _SPLITS.clear()
        values, vectors = np.linalg.eigh(quad[new])
        factors = vectors[:, :, -2:] * np.sqrt(np.maximum(values[:, None, -2:], 0.0))
        neg = np.minimum(values[:, :2], 0.0)
        minus = np.einsum("fik,fk,fjk->fij", vectors[:, :, :2], neg, vectors[:, :, :2])
        for j, i in enumerate(new):
            _SPLITS[keys[i]] = (factors[j], minus[j])
    pairs = [_SPLITS[key] for key in keys]
    return (np.array([p[0] for p in pairs]).reshape(num, 6, 2),
            np.array([p[1] for p in pairs]).reshape(num, 6, 6))


#: :func:`split_psd`'s decompositions, by the matrix's bytes.
_SPLITS: dict[bytes, tuple[FloatArray, FloatArray]] = {}
_SPLIT_CACHE_SIZE = 4096


def restrict(forms: QuadraticForms, around: FloatArray, scale: FloatArray) -> Restriction:
    """The restriction (15) of each constraint around ``z``, divided by ``c``.

    Args:
        forms: The constraints (14).
        around: The linearization point ``z = (p, a)`` of each facet, shape (F, 6).
        scale: The normalization ``c`` of each facet, in [m^2], shape (F,).
    """
    factor, minus = split_psd(forms.quad)
    mz = np.einsum("fij,fj->fi", minus, around)
    slope = (2.0 * mz + forms.lin) / scale[:, None]
    offset = (forms.rhs + np.sum(around * mz, axis=1)) / scale
    return Restriction(factor=factor / np.sqrt(scale)[:, None, None], slope=slope,
                       offset=offset, scale=scale)


def restriction_value(restriction: Restriction, u: FloatArray) -> FloatArray:
    """``|factor^T u|^2 + slope^T u - offset``: <= 0 where the restriction holds, (F,)."""
    y = np.einsum("fik,fi->fk", restriction.factor, u)
    return np.sum(y * y, axis=1) + np.sum(restriction.slope * u, axis=1) - restriction.offset


@dataclass(frozen=True)
class HorizonFacets:
    """The balance constraints (12) of a horizon, kept fixed for one succession.

    Attributes:
        step: The step ``i`` (1..K) of each facet, shape (F,).
        point_a: ``c_a`` of each facet, in [m], shape (F, 3).
        point_b: ``c_b`` of each facet, in [m], shape (F, 3).
        bound_point: For a force-bounded facet (see :func:`bounded_generators`), the bounded
            contact's point ``c_h``, in [m], shape (F, 3) (0 for a plain facet).
        bound_accel: Its force bound over the mass, ``F_h / M``, in [m/s^2], shape (F,)
            (0: a plain facet of (12)).
    """

    step: NDArray[np.int64]
    point_a: FloatArray
    point_b: FloatArray
    bound_point: FloatArray | None = None
    bound_accel: FloatArray | None = None

    @property
    def count(self) -> int:
        """Number of facets F."""
        return int(self.step.size)

    def bound_gain(self, positions: FloatArray) -> FloatArray | None:
        """``k`` of each facet at the CoM positions ``positions`` (F, 3), in [1/s^2].

        ``k = (F_h / M) / |c_h - p|`` where the bounded contact lies outside the facet's
        half-space at ``p`` (there it can help up to its bound), 0 elsewhere and for plain
        facets. ``None`` when no facet is bounded.
        """
        if self.bound_point is None or self.bound_accel is None:
            return None
        to_bound = self.bound_point - positions
        normal = cross3(self.point_a - positions, self.point_b - positions)
        outside = np.sum(normal * to_bound, axis=1) < 0.0
        dist = np.maximum(np.linalg.norm(to_bound, axis=1), 1e-9)
        return np.where(outside & (self.bound_accel > 0.0), self.bound_accel / dist, 0.0)


#: One bounded contact at one step: (step, the other contacts' generators (n, 3), the
#: bounded contact's point (3,), its force bound over the mass [m/s^2]).
BoundedGenerators = list[tuple[int, FloatArray, FloatArray, float]]


def horizon_generators(horizon: Horizon, choice: GeneratorChoice = "paper"
                       ) -> dict[int, list[tuple[int, FloatArray]]]:
    """The cone generators' contact points of every step ``1..K``, grouped by their count.

    They depend on the contacts only, so a planner computes them once per horizon.

    Returns:
        ``{n: [(step, points (n, 3)), ...]}`` over the steps with ``n > 0`` points.
    """
    groups: dict[int, list[tuple[int, FloatArray]]] = {}
    for i in range(1, horizon.num_steps + 1):
        points = balance_generators(horizon.contacts, i, choice)
        if points.shape[0] > 0:
            groups.setdefault(points.shape[0], []).append((i, points))
    return groups


def bounded_generators(horizon: Horizon, choice: GeneratorChoice = "paper"
                       ) -> BoundedGenerators:
    """Each step's force-bounded contacts (finite ``max_force``) and the cone of the others.

    A contact ``h`` whose force is at most ``F_h`` adds to the cone ``C`` of the other
    contacts only the segment ``{beta u_h, 0 <= beta <= F_h}`` (``u_h`` the unit vector
    from the CoM to ``c_h``). ``M (g - a)`` must then lie in ``C + segment``, whose facets
    are those of the cone of all the contacts through ``c_h`` (already in (12)) and those
    of ``C``, each moved out by the segment: ``n . (M (g - a) - F_h u_h) >= 0`` where
    ``n . u_h < 0``, ``n . M (g - a) >= 0`` elsewhere (implied by (12) there). This is an
    addition to (12), as AQP's bound is to (8); a contact with several points is bounded
    at its centroid. With two bounded contacts at a step each is bounded against the cone
    of all the others (a necessary condition).
    """
    contacts = horizon.contacts
    bounded = np.isfinite(contacts.max_force)
    out: BoundedGenerators = []
    if not bounded.any():
        return out
    for i in range(1, horizon.num_steps + 1):
        owners = np.unique(contacts.contact_of_point[contacts.active[i] & bounded])
        for o in owners:
            rest = balance_generators(contacts, i, choice, exclude=int(o))
            if rest.shape[0] < 3:
                continue  # the others alone span no 3-D cone: the bound is not imposed
            own = contacts.contact_of_point == o
            point = contacts.points[i, own & contacts.active[i]].mean(axis=0)
            force = float(contacts.max_force[own][0])
            out.append((i, rest, point, force / horizon.mass))
    return out


def _enumerate(members: list[tuple[int, FloatArray]], positions: FloatArray,
               horizon: Horizon, strict: bool = True
               ) -> tuple[NDArray[np.int64], NDArray[np.int64], FloatArray, FloatArray]:
    """Facets of same-size cones: (member index, step, c_a, c_b) of each, in order.

    A cone of rank < 3 raises (``strict``) or has no facet.
    """
    member_steps = np.array([i for i, _ in members], dtype=np.int64)
    points = np.stack([pts for _, pts in members])  # (S, n, 3)
    count, pair_a, pair_b, rank, _ = facet_pairs_batch(
        points - positions[member_steps][:, None, :])
    flat = np.flatnonzero(rank < 3)
    if flat.size and not strict:
        count = np.where(rank < 3, 0, count)
    elif flat.size:
        i = int(member_steps[flat[0]])
        raise InputError(
            f"fpp-sca: at step {i} (t = {horizon.times[i]:.3f} s) the active "
            f"contacts span a cone of dimension {int(rank[flat[0]])} < 3 seen from the "
            "CoM; the triple products (12) need a 3-D cone (add a contact)")
    # Every cone's facets in order, the cones in their order (row-major nonzero).
    s_idx, p_idx = np.nonzero(np.arange(pair_a.shape[1])[None, :] < count[:, None])
    return (s_idx, member_steps[s_idx], points[s_idx, pair_a[s_idx, p_idx]],
            points[s_idx, pair_b[s_idx, p_idx]])


def horizon_facets(horizon: Horizon, positions: FloatArray,
                   choice: GeneratorChoice = "paper",
                   generators: dict[int, list[tuple[int, FloatArray]]] | None = None,
                   bounded: BoundedGenerators | None = None,
                   force_bounds: bool = True) -> HorizonFacets:
    """Enumerate the facets of every step's cone at the CoM positions ``positions``.

    Steps in flight (no contact) have no facet (the planner imposes ``a = g`` there);
    steps whose generators positively span R^3 have none either (always balanced). A
    contact with a force bound adds the facets of :func:`bounded_generators` (unless
    ``force_bounds`` is False), after the plain ones of its step.

    Args:
        horizon: The horizon (its contacts).
        positions: The linearization point's CoM positions, in [m], shape (K+1, 3).
        choice: Which contact points generate the cone (see :func:`balance_generators`).
        generators: :func:`horizon_generators` of ``horizon`` and ``choice``, if known.
        bounded: :func:`bounded_generators` of ``horizon`` and ``choice``, if known.
        force_bounds: Whether to add the force-bounded facets.

    Raises:
        InputError: The active contacts of a step span a cone of dimension < 3 (e.g. a
            single point contact), which triple products (12) cannot describe.
    """
    groups = horizon_generators(horizon, choice) if generators is None else generators
    steps, first, second, hand, accel = [], [], [], [], []
    for members in groups.values():
        _, step, a, b = _enumerate(members, positions, horizon)
        steps.append(step)
        first.append(a)
        second.append(b)
        hand.append(np.zeros_like(a))
        accel.append(np.zeros(step.size))
    if force_bounds:
        bounded = bounded_generators(horizon, choice) if bounded is None else bounded
        by_size: dict[int, list[int]] = {}
        for m, (_, rest, _, _) in enumerate(bounded):
            by_size.setdefault(rest.shape[0], []).append(m)
        for indices in by_size.values():
            members = [(bounded[m][0], bounded[m][1]) for m in indices]
            # The others' cone may be flat seen from the CoM: the bound is not imposed then.
            which, step, a, b = _enumerate(members, positions, horizon, strict=False)
            steps.append(step)
            first.append(a)
            second.append(b)
            hand.append(np.array([bounded[indices[w]][2] for w in which]).reshape(-1, 3))
            accel.append(np.array([bounded[indices[w]][3] for w in which], dtype=float))
    if not steps:
        return HorizonFacets(step=np.zeros(0, dtype=np.int64), point_a=np.zeros((0, 3)),
                             point_b=np.zeros((0, 3)))
    step = np.concatenate(steps).astype(np.int64)
    order = np.argsort(step, kind="stable")
    bound_accel = np.concatenate(accel)[order]
    has_bound = bool((bound_accel > 0.0).any())
    return HorizonFacets(step=step[order], point_a=np.concatenate(first)[order],
                         point_b=np.concatenate(second)[order],
                         bound_point=np.concatenate(hand)[order] if has_bound else None,
                         bound_accel=bound_accel if has_bound else None)
