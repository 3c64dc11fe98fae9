"""The balance oracle (Section 2) on hand-built cases with known answers."""

from __future__ import annotations

import numpy as np

from mcwalk.controller.balance import (
    check_balance,
    friction_cone_margin,
    point_in_polygon,
    projected_zmp,
)

G = np.array([0.0, 0.0, -9.81])
M = 36.66


def _feet() -> np.ndarray:
    pts = []
    for y in (0.1, -0.1):
        for dx, dy in ((0.14, 0.05), (-0.14, 0.05), (-0.14, -0.05), (0.14, -0.05)):
            pts.append([dx, y + dy, 0.0])
    return np.array(pts)


def test_static_com_above_feet_is_balanced_with_zero_residual() -> None:
    pts = _feet()[None]
    check = check_balance(np.array([[0.0, 0.0, 0.6]]), np.zeros((1, 3)), pts,
                          np.ones((1, 8), bool), M, G)
    assert check.residual[0] < 1e-9
    # The multipliers reproduce the weight: sum_j alpha_j (c_j - x) = M g.
    force = (check.alpha[0][:, None] * (pts[0] - [0.0, 0.0, 0.6])).sum(axis=0)
    np.testing.assert_allclose(force, M * G, atol=1e-6)
    assert (check.alpha >= 0).all()


def test_com_outside_support_is_not_balanced() -> None:
    # CoM 0.5 m beside the feet at rest: gravity's line misses the support polygon.
    check = check_balance(np.array([[0.0, 0.6, 0.6]]), np.zeros((1, 3)), _feet()[None],
                          np.ones((1, 8), bool), M, G)
    assert check.residual[0] > 0.1 * M * 9.81
    assert not check.balanced()


def test_acceleration_no_contact_force_can_produce_fails() -> None:
    # Pulling the CoM down faster than gravity would need the feet to pull (alpha < 0).
    check = check_balance(np.array([[0.0, 0.0, 0.6]]), np.array([[0.0, 0.0, -15.0]]),
                          _feet()[None], np.ones((1, 8), bool), M, G)
    assert check.residual[0] > 100.0
    # A sideways acceleration of 5 m/s^2 above feet 0.1 m apart is also impossible.
    check = check_balance(np.array([[0.0, 0.0, 0.6]]), np.array([[5.0, 0.0, 0.0]]),
                          _feet()[None], np.ones((1, 8), bool), M, G)
    assert check.residual[0] > 10.0


def test_flight_is_balanced_only_ballistically() -> None:
    none = np.zeros((2, 8), bool)
    check = check_balance(np.zeros((2, 3)), np.array([G, [0.0, 0.0, 0.0]]),
                          np.repeat(_feet()[None], 2, axis=0), none, M, G)
    assert check.residual[0] < 1e-12
    np.testing.assert_allclose(check.residual[1], M * 9.81)


def test_hand_on_a_wall_balances_a_sideways_acceleration() -> None:
    # A lateral acceleration towards +y that the feet alone cannot provide.
    pts = np.vstack([_feet(), [[0.0, -0.45, 0.6]]])[None]
    acc = np.array([[0.0, 4.0, 0.0]])  # feet alone: at most 9.81 * 0.15 / 0.6 = 2.5 m/s^2
    feet_only = np.ones((1, 9), bool)
    feet_only[0, 8] = False
    without = check_balance(np.array([[0.0, 0.0, 0.6]]), acc, pts, feet_only, M, G)
    with_hand = check_balance(np.array([[0.0, 0.0, 0.6]]), acc, pts, np.ones((1, 9), bool),
                              M, G)
    assert without.residual[0] > 1.0
    assert with_hand.residual[0] < 1e-6
    assert with_hand.alpha[0, 8] > 0


def test_friction_cone_margin_sign() -> None:
    pts = np.array([[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]])
    normals = np.array([[[0.0, 0.0, 1.0], [0.0, 0.0, 1.0]]])
    # Straight above: inside; far to the side at low height: outside for mu = 0.5.
    inside = friction_cone_margin(np.array([[0.0, 0.0, 0.6]]), pts, normals, np.array([0.5, 0.5]))
    outside = friction_cone_margin(np.array([[2.0, 0.0, 0.6]]), pts, normals,
                                   np.array([0.5, 0.5]))
    assert (inside > 0).all()
    assert (outside < 0).all()


def test_projected_zmp_on_flat_ground() -> None:
    # x + s (g - xdd), s = z / (9.81 + zdd): a forward acceleration puts the ZMP behind.
    zmp = projected_zmp(np.array([[0.0, 0.0, 0.6]]), np.array([[1.0, 0.0, 0.0]]), G, 0.0)
    np.testing.assert_allclose(zmp[0], [-0.6 / 9.81, 0.0, 0.0], atol=1e-12)
    flight = projected_zmp(np.array([[0.0, 0.0, 0.6]]), G[None], G, 0.0)
    assert np.isnan(flight).all()


def test_point_in_polygon() -> None:
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert point_in_polygon(np.array([0.5, 0.5]), square)
    assert point_in_polygon(np.array([0.5, 0.5]), square[::-1])
    assert not point_in_polygon(np.array([1.5, 0.5]), square)
    assert point_in_polygon(np.array([1.0005, 0.5]), square, margin=1e-3)
