"""The batched 3-row NNLS against scipy's, on random and cone-shaped problems."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import nnls

from mcwalk.controller.nnls import nnls3


@pytest.mark.parametrize("cone_like", [False, True])
def test_matches_scipy_nnls(cone_like: bool) -> None:
    rng = np.random.default_rng(1)
    t, n = 40, 9
    for _ in range(50):
        w = rng.normal(size=(t, 3, n))
        b = 3.0 * rng.normal(size=(t, 3))
        if cone_like:  # columns pointing down, the target too, as c_j - x and M (g - xdd)
            w[:, 2] = -np.abs(w[:, 2])
            b[:, 2] = -np.abs(b[:, 2])
        mask = rng.random((t, n)) < 0.7
        sol = nnls3(w, b, mask)
        assert (sol.x >= 0).all()
        assert (sol.x[~mask] == 0).all()
        for k in range(t):
            cols = np.flatnonzero(mask[k])
            ref = nnls(w[k][:, cols], b[k])[1] if cols.size else np.linalg.norm(b[k])
            assert sol.residual[k] == pytest.approx(ref, abs=1e-9)


def test_exact_fit_inside_the_cone() -> None:
    w = np.array([[[1.0, 0.0, 0.0, 1.0], [0.0, 1.0, 0.0, 1.0], [0.0, 0.0, 1.0, 1.0]]])
    sol = nnls3(w, np.array([[1.0, 2.0, 3.0]]), np.ones((1, 4), bool))
    assert sol.residual[0] < 1e-12
    assert sol.support_size[0] <= 3


def test_rejects_wrong_shape() -> None:
    with pytest.raises(ValueError, match="3, N"):
        nnls3(np.ones((2, 2, 3)), np.ones((2, 2)), np.ones((2, 3), bool))


def test_upper_bounds_match_scipy_bvls() -> None:
    from scipy.optimize import lsq_linear

    rng = np.random.default_rng(3)
    t, n = 30, 9
    for _ in range(40):
        w = rng.normal(size=(t, 3, n))
        b = 3.0 * rng.normal(size=(t, 3))
        w[:, 2] = -np.abs(w[:, 2])
        b[:, 2] = -np.abs(b[:, 2])
        mask = rng.random((t, n)) < 0.8
        upper = np.full((t, n), np.inf)
        upper[:, 8] = 0.5 * rng.random(t)
        upper[:, 3] = 2.0 * rng.random(t)
        sol = nnls3(w, b, mask, upper)
        assert (sol.x <= upper + 1e-9).all() and (sol.x >= 0).all()
        for k in range(t):
            cols = np.flatnonzero(mask[k])
            if not cols.size:
                continue
            ref = lsq_linear(w[k][:, cols], b[k], bounds=(np.zeros(cols.size), upper[k, cols]),
                             method="bvls", tol=1e-12)
            assert sol.residual[k] == pytest.approx(
                np.linalg.norm(w[k][:, cols] @ ref.x - b[k]), abs=1e-9)
