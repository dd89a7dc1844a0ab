"""core.nearest: exact nearest-row and within-radius search by cell pruning."""
import numpy as np
import pytest

from core.intermap import nearest_rows
from core.nearest import CellIndex


def surface_embedding(n_side: int, k: int, seed: int = 0) -> np.ndarray:
    """Rows on a 2-D sheet embedded in k dimensions by smooth oscillating functions (like
    spectral coordinates: every axis has about the same spread)."""
    u, v = np.meshgrid(np.linspace(0, 1, n_side), np.linspace(0, 1, n_side))
    u, v = u.ravel(), v.ravel()
    rng = np.random.default_rng(seed)
    fu, fv, ph = rng.uniform(0.5, 4, k), rng.uniform(0.5, 4, k), rng.uniform(0, 2 * np.pi, k)
    return np.cos(np.pi * (fu * u[:, None] + fv * v[:, None]) + ph)


@pytest.mark.parametrize("k", [4, 20, 50])
def test_nearest_equals_brute_force_with_duplicates(k):
    X = surface_embedding(40, k)
    X[1000:1100] = X[0:100]  # identical rows (welded seam vertices): the lowest index wins
    rng = np.random.default_rng(1)
    Y = X[rng.integers(0, len(X), 700)] + 0.05 * rng.standard_normal((700, k))
    Y[:50] = X[50:100]  # queries exactly on rows that have a duplicate
    idx, d2 = CellIndex(X).nearest(Y)
    D = ((Y[:, None, :] - X[None, :, :]) ** 2).sum(-1)
    assert np.array_equal(idx, np.argmin(D, axis=1))
    np.testing.assert_allclose(d2, D.min(1), atol=1e-10)
    assert np.array_equal(idx[:50], np.arange(50, 100))
    # the public entry point, both branches (k-d tree up to 16 dimensions, cells above)
    i2, e2 = nearest_rows(X, Y)
    np.testing.assert_allclose(e2, D.min(1), atol=1e-10)


def test_blocks_hold_every_row_within_reach():
    X = surface_embedding(30, 12, seed=2)
    rng = np.random.default_rng(3)
    Y = X[rng.integers(0, len(X), 300)] + 0.2 * rng.standard_normal((300, 12))
    radius = rng.uniform(0.1, 1.0, 300)
    slack = rng.uniform(0.0, 0.5, len(X))
    D = np.sqrt(((Y[:, None, :] - X[None, :, :]) ** 2).sum(-1))
    need = D <= radius[:, None] + slack[None, :]
    index = CellIndex(X, n_cells=40)
    seen = np.zeros(len(Y), int)
    total = 0
    for q, cols in index.blocks(Y, radius, slack):
        assert np.all(np.diff(cols) > 0)
        got = np.zeros(len(X), bool)
        got[cols] = True
        assert not (need[q] & ~got[None, :]).any()
        seen[q] += 1
        total += len(q) * len(cols)
    assert (seen == 1).all()  # every query in exactly one group
    assert total < 0.8 * len(Y) * len(X)  # and the pruning does prune


def test_a_hint_bounds_the_search_and_keeps_the_answers():
    X = surface_embedding(40, 30, seed=4)
    X[1000:1100] = X[0:100]
    rng = np.random.default_rng(5)
    Y = X[rng.integers(0, len(X), 600)] + 0.05 * rng.standard_normal((600, 30))
    index = CellIndex(X)
    idx, d2 = index.nearest(Y)
    for hint in (idx, rng.integers(0, len(X), len(Y)), np.full(len(Y), 1050)):  # right, random, a copy
        i2, e2 = index.nearest(Y, hint=hint)
        assert np.array_equal(i2, idx)
        np.testing.assert_allclose(e2, d2, atol=1e-10)


def test_bounds_kept_or_read_per_group_give_the_same_answers(monkeypatch):
    import core.nearest as nearest

    X = surface_embedding(40, 30, seed=6)
    X[1000:1100] = X[0:100]
    rng = np.random.default_rng(7)
    Y = X[rng.integers(0, len(X), 5000)] + 0.05 * rng.standard_normal((5000, 30))
    D = ((Y[:, None, :] - X[None, :, :]) ** 2).sum(-1)
    index = CellIndex(X)
    kept, _ = index.nearest(Y)  # 5000 x 80 bounds kept at once
    monkeypatch.setattr(nearest, "KEEP_BOUNDS", 0)  # each group reads its own
    per_group, _ = index.nearest(Y)
    assert np.array_equal(kept, np.argmin(D, axis=1))
    assert np.array_equal(per_group, kept)
