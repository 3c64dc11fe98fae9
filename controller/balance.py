"""The balance criterion of Section 2, as an independent oracle.

With ``g = (0, 0, -9.81)`` the criterion (5) reads

.. math::  M (g - \\ddot x) = \\sum_j \\alpha_j (c_j - x), \\quad \\alpha_j \\ge 0,

(the caption of Fig. 1; eq. (4) writes the force on the robot as
``f_j = alpha_j (x - c_j)``, which is the same statement). The oracle finds, per time
step and independently of any planner, the non-negative ``alpha`` that best satisfies it
(a non-negative least squares, :func:`scipy.optimize.nnls`) and reports the residual in
[N]. It also checks the assumption behind (4): ``x - c_j`` lies in the friction cone of
contact ``j``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import nnls

from mcwalk.controller.cone_facets import enumerate_facets
from mcwalk.controller.contact_plan import BoolArray, FloatArray
from mcwalk.controller.nnls import force_bounds, nnls3


@dataclass(frozen=True)
class BalanceCheck:
    """The oracle's verdict over a trajectory.

    Attributes:
        alpha: Best non-negative multipliers, in [N/m], shape (T, N) (0 when inactive).
        residual: ``||M (g - xdd) - sum_j alpha_j (c_j - x)||`` per instant, in [N], (T,).
        weight: ``M |g|``, in [N], the scale against which residuals are judged.
    """

    alpha: FloatArray
    residual: FloatArray
    weight: float

    def relative(self) -> FloatArray:
        """Residuals as a fraction of ``M |g|``."""
        return self.residual / self.weight

    def balanced(self, tolerance: float = 0.01) -> bool:
        """Whether every residual is below ``tolerance`` times ``M |g|``."""
        return bool(np.all(self.residual <= tolerance * self.weight))


def check_balance(
    com: FloatArray,
    com_acc: FloatArray,
    points: FloatArray,
    active: BoolArray,
    mass: float,
    gravity: FloatArray,
    max_force: FloatArray | None = None,
) -> BalanceCheck:
    """Solve, per instant, ``min_{alpha >= 0} ||M (g - xdd) - W alpha||`` (an NNLS).

    Args:
        com: CoM positions ``x``, in [m], shape (T, 3).
        com_acc: CoM accelerations ``xdd``, in [m/s^2], shape (T, 3).
        points: Contact points ``c_j``, in [m], shape (T, N, 3).
        active: Which contacts are active, shape (T, N).
        mass: Robot mass ``M``, in [kg].
        gravity: Gravity ``g``, in [m/s^2], shape (3,).
        max_force: Per point, a force bound ``|alpha_j (c_j - x)| <= F_j`` in [N] (inf:
            none), shape (N,). With a finite one the problems are solved with the bounds
            (:func:`~mcwalk.controller.nnls.nnls3`), so that the residual counts what the
            bound leaves unbalanced.

    Returns:
        The multipliers and residuals (see :class:`BalanceCheck`).
    """
    if max_force is not None and np.isfinite(max_force).any():
        return _check_bounded(np.asarray(com, dtype=float), np.asarray(com_acc, dtype=float),
                              points, active, mass, gravity, np.asarray(max_force, float))
    com = np.asarray(com, dtype=float)
    num_t, num_points = active.shape
    alpha = np.zeros((num_t, num_points))
    residual = np.zeros(num_t)
    target = mass * (np.asarray(gravity) - np.asarray(com_acc))
    for k in range(num_t):
        cols = np.flatnonzero(active[k])
        if cols.size == 0:
            residual[k] = float(np.linalg.norm(target[k]))
            continue
        w = (points[k, cols] - com[k]).T  # (3, n): the vectors c_j - x
        a, res = nnls(w, target[k])
        alpha[k, cols] = a
        residual[k] = res
    return BalanceCheck(alpha=alpha, residual=residual,
                        weight=float(mass * np.linalg.norm(gravity)))


def least_contact_force(com: FloatArray, com_acc: FloatArray, others: FloatArray,
                        point: FloatArray, mass: float, gravity: FloatArray,
                        tolerance: float = 1e-9) -> float:
    """The least force a point contact must give for an instant to be balanced, in [N].

    Where more than 3 contact points are active the multipliers of (5) are not unique, and
    the oracle's NNLS (or AQP's alpha-step) picks one of them: the force it gives a hand is
    not what the trajectory needs from it. This is: the least ``beta >= 0`` such that
    ``M (g - xdd) - beta u`` lies in the cone of the other contacts (``u`` the unit vector
    from the CoM to ``point``). For each facet ``n`` of that cone,
    ``n . (M (g - xdd)) - beta n . u >= 0`` bounds ``beta`` from below where ``n . u < 0``
    and from above where ``n . u > 0``.

    Args:
        com: The CoM ``x``, in [m], shape (3,).
        com_acc: Its acceleration, in [m/s^2], shape (3,).
        others: The other active contact points, in [m], shape (n, 3).
        point: The contact's point ``c_h``, in [m], shape (3,).
        mass: ``M``, in [kg].
        gravity: ``g``, in [m/s^2], shape (3,).
        tolerance: Relative slack of the facet inequalities.

    Returns:
        ``beta``, NaN when no force of that contact balances the instant (or the other
        contacts span no 3-D cone).
    """
    x = np.asarray(com, dtype=float)
    push = mass * (np.asarray(gravity, dtype=float) - np.asarray(com_acc, dtype=float))
    to_point = np.asarray(point, dtype=float) - x
    u = to_point / max(float(np.linalg.norm(to_point)), 1e-12)
    w = np.asarray(others, dtype=float).reshape(-1, 3) - x
    if w.shape[0] == 0:
        return float("nan")
    facets = enumerate_facets(w)
    if facets.whole_space:
        return 0.0
    if facets.rank < 3:
        return float("nan")
    facet = np.cross(w[facets.pairs[:, 0]], w[facets.pairs[:, 1]])
    facet /= np.linalg.norm(facet, axis=1)[:, None]
    ny, nu = facet @ push, facet @ u
    scale = tolerance * float(np.linalg.norm(push))
    low = nu < -1e-12
    high = nu > 1e-12
    if np.any((~low & ~high) & (ny < -scale)):
        return float("nan")
    least = max(0.0, float(np.max(ny[low] / nu[low], initial=0.0)))
    most = float(np.min((ny[high] + scale) / nu[high], initial=np.inf))
    return least if least <= most * (1 + tolerance) + scale else float("nan")


def needed_contact_force(com: FloatArray, com_acc: FloatArray, points: FloatArray,
                         active: BoolArray, own: BoolArray, mass: float,
                         gravity: FloatArray) -> FloatArray:
    """:func:`least_contact_force` of a point contact as the force on the robot, in [N].

    Args:
        com: The CoM ``x``, in [m], shape (3,).
        com_acc: Its acceleration, in [m/s^2], shape (3,).
        points: Every contact point at that instant, in [m], shape (N, 3).
        active: Which points are active, shape (N,).
        own: Which point is the contact's (one), shape (N,).
        mass: ``M``, in [kg].
        gravity: ``g``, in [m/s^2], shape (3,).

    Returns:
        ``beta (x - c) / |x - c|``, shape (3,) (NaN where no force balances the instant).
    """
    point = points[own][0]
    beta = least_contact_force(com, com_acc, points[active & ~own], point, mass, gravity)
    to_com = np.asarray(com, dtype=float) - point
    return np.asarray(beta * to_com / max(float(np.linalg.norm(to_com)), 1e-12))


def _check_bounded(com: FloatArray, com_acc: FloatArray, points: FloatArray,
                   active: BoolArray, mass: float, gravity: FloatArray,
                   max_force: FloatArray) -> BalanceCheck:
    """:func:`check_balance` with force bounds, as one batch of bounded NNLS."""
    w = (points - com[:, None, :]).transpose(0, 2, 1)  # (T, 3, N)
    sol = nnls3(w, mass * (np.asarray(gravity) - com_acc), active, force_bounds(w, max_force))
    return BalanceCheck(alpha=sol.x, residual=sol.residual,
                        weight=float(mass * np.linalg.norm(gravity)))


def friction_cone_margin(
    com: FloatArray, points: FloatArray, normals: FloatArray, mu: FloatArray
) -> FloatArray:
    """How far inside its friction cone the direction ``x - c_j`` of each contact is.

    The cone of contact ``j`` is ``{f : f . n_j >= |f| / sqrt(1 + mu_j^2)}``. The margin is
    ``cos(angle(x - c_j, n_j)) - 1 / sqrt(1 + mu_j^2)``: non-negative inside the cone.

    Args:
        com: CoM positions, in [m], shape (T, 3).
        points: Contact points, in [m], shape (T, N, 3).
        normals: Unit surface normals, shape (T, N, 3).
        mu: Friction coefficients, shape (N,).

    Returns:
        The margins, shape (T, N) (dimensionless).
    """
    d = np.asarray(com)[:, None, :] - points
    cos_angle = np.einsum("tnk,tnk->tn", d, normals) / np.maximum(
        np.linalg.norm(d, axis=2), 1e-12
    )
    return cos_angle - 1.0 / np.sqrt(1.0 + np.asarray(mu) ** 2)


def projected_zmp(
    com: FloatArray, com_acc: FloatArray, gravity: FloatArray, ground_height: FloatArray
) -> FloatArray:
    """The projected ZMP of (10), corrected: ``x`` projected along ``g - xdd`` on the ground.

    It is where the line through ``x`` along ``g - xdd`` meets ``z = ground_height``.

    Eq. (10) as printed is not dimensionally consistent; the projected point is
    ``x + s (g - xdd)`` with ``s = (h - z) / (g_z - zdd)`` (on flat ground
    ``s = z / (9.81 + zdd)`` downwards). With no downward push (``g_z - zdd >= 0``, e.g.
    in flight) the point does not exist and is NaN.

    Args:
        com: CoM positions, in [m], shape (T, 3).
        com_acc: CoM accelerations, in [m/s^2], shape (T, 3).
        gravity: Gravity, in [m/s^2], shape (3,).
        ground_height: Height of the ground plane, in [m], shape (T,) or scalar.

    Returns:
        The projected ZMP, in [m], shape (T, 3).
    """
    push = np.asarray(gravity) - np.asarray(com_acc)  # (T, 3)
    h = np.broadcast_to(np.asarray(ground_height, dtype=float), (push.shape[0],))
    down = push[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(down < -1e-9, (h - com[:, 2]) / down, np.nan)
    return com + s[:, None] * push


def point_in_polygon(point_xy: FloatArray, vertices_xy: FloatArray, margin: float = 0.0) -> bool:
    """Whether a 2D point lies inside a convex polygon (vertices in either order).

    Args:
        point_xy: The point, shape (2,).
        vertices_xy: Polygon vertices in order, shape (V, 2).
        margin: Tolerance, in [m]: the point may be this far outside an edge.
    """
    v = np.asarray(vertices_xy, dtype=float)
    edges = np.roll(v, -1, axis=0) - v
    rel = np.asarray(point_xy) - v
    cross = edges[:, 0] * rel[:, 1] - edges[:, 1] * rel[:, 0]
    lengths = np.linalg.norm(edges, axis=1)
    signed = cross / np.maximum(lengths, 1e-12)
    return bool(np.all(signed >= -margin) or np.all(signed <= margin))
