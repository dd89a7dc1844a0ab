"""The SBC14 baseline (evaluation/sbc14_baseline.py) and the sbc14 / wrong_matches experiments."""
import json

import numpy as np
from scipy.spatial.distance import cdist

from conftest import require_data
from evaluation.sbc14_baseline import (affine_cpd, assignment_from_probabilities, diffusion_map,
                                       sbc14_match_distances)
from evaluation.wrong_matches import corrupted_matching, corruption_order


def test_affine_cpd_recovers_affine_transform_and_permutation():
    rng = np.random.default_rng(3)
    D, M = 3, 40
    Y = rng.normal(size=(M, D))
    B_true = np.eye(D) + 0.3 * rng.normal(size=(D, D))
    t_true = rng.normal(size=D)
    perm = rng.permutation(M)  # x_n = T(y_perm[n]) + noise
    X = (Y @ B_true.T + t_true)[perm] + 0.01 * rng.normal(size=(M, D))
    X = np.vstack([X, t_true + rng.uniform(-3, 3, size=(3, D))])  # 3 outliers
    res = affine_cpd(X, Y, w=0.1)
    np.testing.assert_allclose(res.B, B_true, atol=0.02)
    np.testing.assert_allclose(res.t, t_true, atol=0.02)
    np.testing.assert_allclose(res.transform(Y[perm]), X[:M], atol=0.05)
    assign = assignment_from_probabilities(res.P)  # data point matched to each y_m
    np.testing.assert_array_equal(assign, np.argsort(perm))


def test_diffusion_map_coordinates_are_deterministic_and_ordered():
    rng = np.random.default_rng(0)
    Z = rng.normal(size=(15, 3))
    dm = diffusion_map(cdist(Z, Z))
    assert dm.coords.shape == (15, 14)
    assert np.all(np.diff(dm.eigenvalues) <= 1e-12) and dm.eigenvalues[0] < 1.0
    np.testing.assert_allclose(diffusion_map(cdist(Z, Z)).coords, dm.coords)
    # a permutation of the points permutes the coordinates (signs fixed by the largest entry)
    p = rng.permutation(15)
    np.testing.assert_allclose(diffusion_map(cdist(Z[p], Z[p])).coords, dm.coords[p], atol=1e-8)


def test_sbc14_matches_two_synthetic_shape_spaces():
    rng = np.random.default_rng(1)
    n = 20
    Z = rng.normal(size=(n, 4))
    p = rng.permutation(n)  # B's shape j is A's shape p[j]
    Zb = 1.3 * Z[p] + 0.01 * rng.normal(size=(n, 4))
    res = sbc14_match_distances(cdist(Z, Z), cdist(Zb, Zb))
    assert len(res.matches) == n and res.probabilities.shape == (n, n)
    assert all(p[b] == a for a, b in res.matches)


def test_corrupted_matching_has_exactly_the_requested_wrong_pairs():
    for n, k in [(10, 0), (10, 1), (10, 2), (10, 6), (20, 12)]:
        base, order = corruption_order(n, draw=1)
        assert base not in order and sorted(order + [base]) == list(range(n))
        m = corrupted_matching(n, order, k, seed=k)
        assert [a for a, _ in m] == list(range(n))
        assert sum(a != b for a, b in m) == k
        assert dict(m)[base] == base
        if k >= 2:
            assert sorted(b for _, b in m) == list(range(n))  # injective


def test_sbc14_quick_run_on_ict_faces(tmp_path):
    require_data("ict_facekit")
    from evaluation.__main__ import main

    assert main(["sbc14", "--quick", "--sizes", "5", "--out", str(tmp_path)]) == 0
    d = tmp_path / "sbc14"
    tables = (d / "tables.md").read_text()
    assert "| 5 | 1 | 100.0 |" in tables  # ours matches all five faces
    res = json.loads((d / "results.json").read_text())
    (draw,) = res["draws"]
    assert draw["ours"]["accuracy"] == 1.0
    for label in ("SBC14", "SBC14, true base pair"):
        assert 0.0 <= draw[label]["accuracy"] <= 1.0 and len(draw[label]["matches"]) == 5
    assert (d / "accuracy_vs_n.png").stat().st_size > 1000
