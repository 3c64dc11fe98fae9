"""The mathematics of FPP-SCA's balance constraints: facets (12), linearization, (15)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import nnls

from mcwalk.controller import fpp_sca_balance
from mcwalk.controller.cone_facets import (
    balance_generators,
    enumerate_facets,
    enumerate_facets_batch,
    facet_pairs_reference,
    in_cone,
)
from mcwalk.controller.fpp_sca_balance import (
    horizon_facets,
    quadratic_forms,
    restrict,
    restriction_value,
    split_psd,
    triple_products,
)
from mcwalk.controller.horizon import full_horizon
from mcwalk.controller.scenario import load_scenario

G = np.array([0.0, 0.0, -9.81])
HALF_L, HALF_W = 0.283 / 2, 0.1045 / 2


def foot(center: list[float], yaw: float = 0.0) -> np.ndarray:
    """The 4 vertices of a flat foot, counter-clockwise seen from above (as ContactSamples)."""
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.array([[HALF_L, HALF_W], [-HALF_L, HALF_W], [-HALF_L, -HALF_W],
                      [HALF_L, -HALF_W]])
    xy = local @ np.array([[c, s], [-s, c]])
    return np.column_stack([xy, np.zeros(4)]) + np.asarray(center)


# ------------------------------------------------------------------ signs and facets


def test_static_pose_every_triple_product_is_positive() -> None:
    com = np.array([0.0, 0.0, 0.6])
    points = np.vstack([foot([0.0, 0.1, 0.0]), foot([0.0, -0.1, 0.0])])
    facets = enumerate_facets(points - com)
    assert facets.pairs.shape[0] == 4  # the two feet side by side: a 4-facet cone
    tau = triple_products(points[facets.pairs[:, 0]], points[facets.pairs[:, 1]],
                          np.tile(com, (4, 1)), np.zeros((4, 3)), G)
    assert np.all(tau > 0.0)


def test_counter_clockwise_vertex_order_has_the_wrong_sign() -> None:
    """PAPER-NOTES trap: with g = (0, 0, -9.81) consecutive CCW vertices give tau < 0."""
    com = np.array([0.0, 0.0, 0.6])
    v = foot([0.0, 0.0, 0.0])
    ccw = triple_products(v, np.roll(v, -1, axis=0), np.tile(com, (4, 1)),
                          np.zeros((4, 3)), G)
    assert np.all(ccw < 0.0)
    facets = enumerate_facets(v - com)
    found = {tuple(p) for p in facets.pairs.tolist()}
    assert found == {(1, 0), (2, 1), (3, 2), (0, 3)}  # clockwise seen from above


def test_paper_double_support_facets() -> None:
    """Top and bottom points of each foot (Fig. 5(b)): the paper's 4 facets."""
    scenario = load_scenario("walk")
    horizon = full_horizon(scenario)
    step = 2  # double support at t = 0.2 s
    gens = balance_generators(horizon.contacts, step, "paper")
    assert gens.shape == (4, 3)  # left top, left bottom, right top, right bottom
    facets = enumerate_facets(gens - horizon.com_reference[step])
    assert facets.pairs.shape[0] == 4
    # Each generator ends exactly two facets: a closed cycle.
    assert sorted(np.bincount(facets.pairs.ravel(), minlength=4).tolist()) == [2, 2, 2, 2]


def random_contact_set(rng: np.random.Generator) -> np.ndarray:
    """One to three feet (random yaw, height, place) and zero to two point hands."""
    parts = []
    for _ in range(int(rng.integers(1, 4))):
        parts.append(foot([rng.uniform(-0.3, 0.3), rng.uniform(-0.3, 0.3),
                           rng.uniform(-0.2, 0.2)], yaw=rng.uniform(-np.pi, np.pi)))
    for _ in range(int(rng.integers(0, 3))):
        parts.append(rng.uniform([-0.6, -0.6, 0.0], [0.6, 0.6, 0.9])[None])
    return np.vstack(parts)


def test_facets_agree_with_nnls_membership_on_random_contact_sets() -> None:
    rng = np.random.default_rng(7)
    com = np.array([0.0, 0.0, 0.6])
    checked = inside = 0
    for _ in range(300):
        points = random_contact_set(rng)
        w = points - com
        facets = enumerate_facets(w)
        assert facets.rank == 3
        for _ in range(10):
            v = np.array([rng.normal(0, 4), rng.normal(0, 4), rng.uniform(-15, 5)])
            _, residual = nnls(w.T, v)
            if facets.pairs.shape[0]:
                n = np.cross(w[facets.pairs[:, 0]], w[facets.pairs[:, 1]])
                margin = np.min(n @ v / np.linalg.norm(n, axis=1))
            else:
                margin = np.inf
            if abs(margin) < 1e-6:
                continue  # on the boundary: either answer is right
            checked += 1
            inside += margin > 0
            assert (margin > 0) == (residual < 1e-9), (points, v, margin, residual)
            assert in_cone(w, v, facets) == (margin > 0)
    assert checked > 2500 and 300 < inside < checked - 300  # both answers well sampled


def test_compiled_facets_equal_the_numpy_statement() -> None:
    # The same pairs in the same order, rank and whole-space flag, on random cones and on
    # the degenerate ones the planner meets: coplanar feet (4 vertices in a facet plane),
    # repeated directions, generators that positively span R^3, fewer than 3 generators.
    rng = np.random.default_rng(3)
    cases = []
    for trial in range(1500):
        n = int(rng.integers(1, 10))
        w = rng.normal(size=(int(rng.integers(1, 5)), n, 3))
        if trial % 3 == 0:
            w[:, :, 2] = -0.6
            w[:, :, :2] = np.round(w[:, :, :2] * 4) / 20
        if trial % 7 == 0 and n >= 2:
            w[:, 1] = 2.0 * w[:, 0]
        cases.append(w)
    kinds = {"whole": 0, "facets": 0, "rank<3": 0}
    for w in cases:
        for ref, fast in zip(facet_pairs_reference(w), enumerate_facets_batch(w), strict=True):
            np.testing.assert_array_equal(fast.pairs, ref.pairs)
            assert (fast.rank, fast.whole_space) == (ref.rank, ref.whole_space)
            kinds["whole" if ref.whole_space else "rank<3" if ref.rank < 3 else "facets"] += 1
    assert min(kinds.values()) > 50, kinds  # every kind well sampled


def test_point_contacts_alone_are_rejected() -> None:
    facets = enumerate_facets(np.array([[0.1, 0.0, -0.6], [-0.1, 0.0, -0.6]]))
    assert facets.rank == 2 and facets.pairs.shape[0] == 0


# --------------------------------------------------- linearization and restriction (15)

#: (scenario, step, what the contact set is): every constraint kind of the built-ins.
KINDS = [
    ("walk", 3, "double support (paper's top/bottom points)"),
    ("walk", 9, "single support (4 vertices)"),
    ("walk-hand", 20, "single foot and hand"),
    ("walk-hand", 18, "two feet and hand"),
    ("stairs-hand", 14, "double support on two levels"),
    ("stairs-hand", 22, "foot on a step and hand on the rail"),
]


def facets_of(name: str, step: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    horizon = full_horizon(load_scenario(name))
    assert horizon.contacts.active[step].any()
    facets = horizon_facets(horizon, horizon.com_reference)
    rows = facets.step == step
    assert rows.sum() >= 3
    return facets.point_a[rows], facets.point_b[rows], horizon.com_reference[step]


@pytest.mark.parametrize(("name", "step", "kind"), KINDS)
def test_quadratic_form_and_linearization_match_finite_differences(
        name: str, step: int, kind: str) -> None:
    a_pts, b_pts, com = facets_of(name, step)
    num = a_pts.shape[0]
    rng = np.random.default_rng(step)
    z = np.hstack([com + rng.normal(0, 0.02, 3), rng.normal(0, 1.0, 3)])
    z = np.tile(z, (num, 1))
    forms = quadratic_forms(a_pts, b_pts, G)

    def tau(u: np.ndarray) -> np.ndarray:
        return triple_products(a_pts, b_pts, u[:, :3], u[:, 3:], G)

    # (14) reproduces (12) exactly: -tau = u^T A u + q^T u - b.
    quad = np.einsum("fi,fij,fj->f", z, forms.quad, z) + np.sum(forms.lin * z, 1) - forms.rhs
    np.testing.assert_allclose(quad, -tau(z), atol=1e-12)
    scale = np.linalg.norm(np.cross(a_pts - z[:, :3], b_pts - z[:, :3]), axis=1)
    restriction = restrict(forms, z, scale)
    # The restriction (15) touches the true constraint at z, with the same gradient.
    np.testing.assert_allclose(restriction_value(restriction, z), -tau(z) / scale, atol=1e-12)
    h = 1e-6
    for k in range(6):
        e = np.zeros((num, 6))
        e[:, k] = h
        fd_true = -(tau(z + e) - tau(z - e)) / (2 * h) / scale
        fd_restr = (restriction_value(restriction, z + e)
                    - restriction_value(restriction, z - e)) / (2 * h)
        analytic = (np.einsum("fij,fj->fi", 2 * forms.quad, z) + forms.lin)[:, k] / scale
        np.testing.assert_allclose(fd_true, analytic, rtol=1e-6, atol=1e-8, err_msg=kind)
        np.testing.assert_allclose(fd_restr, analytic, rtol=1e-6, atol=1e-8, err_msg=kind)


@pytest.mark.parametrize(("name", "step", "kind"), KINDS)
def test_restricted_set_lies_inside_the_true_constraint(name: str, step: int,
                                                        kind: str) -> None:
    a_pts, b_pts, com = facets_of(name, step)
    num = a_pts.shape[0]
    rng = np.random.default_rng(100 + step)
    z = np.tile(np.hstack([com, np.zeros(3)]), (num, 1))
    forms = quadratic_forms(a_pts, b_pts, G)
    scale = np.linalg.norm(np.cross(a_pts - com, b_pts - com), axis=1)
    restriction = restrict(forms, z, scale)
    inside_restricted = true_only = 0
    for _ in range(2000):
        u = np.hstack([com + rng.normal(0, 0.1, 3), rng.normal(0, 2.0, 3)])
        uu = np.tile(u, (num, 1))
        restricted = restriction_value(restriction, uu) <= 0.0
        true = triple_products(a_pts, b_pts, uu[:, :3], uu[:, 3:], G) >= 0.0
        assert np.all(true[restricted]), kind  # restricted => true, facet by facet
        inside_restricted += int(restricted.sum())
        true_only += int((true & ~restricted).sum())
    # Both the restricted set and the part of the true set it leaves out were sampled.
    assert inside_restricted > 1000 and true_only > 10


def test_split_psd_gives_each_matrix_its_own_decomposition_bit_for_bit(
        monkeypatch: pytest.MonkeyPatch) -> None:
    # The decompositions are kept by the matrix's bytes: repeated edges, a cache hit, a
    # cache cleared when full, all give what decomposing every matrix alone gives.
    def alone(quad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        values, vectors = np.linalg.eigh(quad)
        factor = vectors[:, :, -2:] * np.sqrt(np.maximum(values[:, None, -2:], 0.0))
        minus = np.einsum("fik,fk,fjk->fij", vectors[:, :, :2],
                          np.minimum(values[:, :2], 0.0), vectors[:, :, :2])
        return factor, minus

    rng = np.random.default_rng(3)
    points = rng.normal(size=(5, 3))
    first = rng.integers(0, 5, 40)
    second = (first + 1 + rng.integers(0, 4, 40)) % 5
    quad = quadratic_forms(points[first], points[second], np.array([0.0, 0.0, -9.81])).quad
    factor, minus = alone(quad)
    monkeypatch.setattr(fpp_sca_balance, "_SPLITS", {})
    for _ in range(2):  # decomposed, then from the cache
        got_factor, got_minus = split_psd(quad)
        assert np.array_equal(got_factor, factor) and np.array_equal(got_minus, minus)
    distinct = len(fpp_sca_balance._SPLITS)
    assert distinct < quad.shape[0]  # the repeated edges were decomposed once
    monkeypatch.setattr(fpp_sca_balance, "_SPLIT_CACHE_SIZE", distinct + 1)
    other = quad[::-1] * 2.0
    got_factor, got_minus = split_psd(other)  # new matrices: the cache is cleared first
    assert len(fpp_sca_balance._SPLITS) == distinct
    other_factor, other_minus = alone(other)
    assert np.array_equal(got_factor, other_factor) and np.array_equal(got_minus, other_minus)
    # A+ + A- is the matrix itself.
    assert np.allclose(factor @ factor.transpose(0, 2, 1) + minus, quad, atol=1e-12)
