"""core.dense_base: the dense map chooses its own base pair by the pose-fit residual.

The synthetic tests always run; lion -> cat (issue 12's "no regression on clean meshes":
score_p2p <= 0.0213) needs ../shared/data and skips with a message when it is absent; the
ICT faces (<= 0.0095; tests/test_pose_displacement.py asserts it without the matching) run
with SHAPECOLL_SLOW_TESTS=1 (their matching alone takes minutes).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from conftest import require_data  # noqa: E402
from core import dense_base  # noqa: E402
from core.collection import read_collection  # noqa: E402
from core.correspondence import correspond  # noqa: E402
from core.laplacian import SpectralCache  # noqa: E402
from core.pointmap import vertices_as_points  # noqa: E402
from core.proxy import match_with_proxies  # noqa: E402
from core.settings import MethodSettings  # noqa: E402
from test_correspondence import isometric_pair  # noqa: E402

SLOW = pytest.mark.skipif(os.environ.get("SHAPECOLL_SLOW_TESTS") != "1",
                          reason="slow (the ICT matching takes minutes): set SHAPECOLL_SLOW_TESTS=1")


def test_candidates_start_with_the_matching_base_pair_then_by_pair_distance():
    m = SimpleNamespace(matches=[(0, 1), (1, 0), (2, 2), (3, 3)], base_pair=(2, 2),
                        pair_distances=[0.3, 0.1, 0.2, 0.05])
    assert dense_base.candidate_pairs(m, 10) == [(2, 2), (3, 3), (1, 0), (0, 1)]
    assert dense_base.candidate_pairs(m, 2) == [(2, 2), (3, 3)]
    m.base_pair = (0, 0)  # not a matched pair: the closest matched pair first
    assert dense_base.candidate_pairs(m, 10) == [(3, 3), (1, 0), (2, 2), (0, 1)]



def test_candidates_read_the_match_fields_directly():
    """A match without pair_distances (a MatchResult always has them) is an error, not
    silently the match order."""
    m = SimpleNamespace(matches=[(0, 1), (1, 0)], base_pair=(0, 1))
    with pytest.raises(AttributeError, match="pair_distances"):
        dense_base.candidate_pairs(m)

def test_pose_fit_residual_is_zero_for_the_true_map_and_large_for_a_wrong_one():
    A, B, perm = isometric_pair(n_shapes=4, level=3, seed=0)
    pairs = [(i, i) for i in range(4)]
    tri, bc = vertices_as_points(perm, A.shapes[0].faces, A.shapes[0].n_vertices)
    right = dense_base.pose_fit_residual(A, B, (0, 0), tri, bc, pairs)
    assert right < 1e-6, right
    wrong = np.random.default_rng(0).permutation(perm)
    tri, bc = vertices_as_points(wrong, A.shapes[0].faces, A.shapes[0].n_vertices)
    assert dense_base.pose_fit_residual(A, B, (0, 0), tri, bc, pairs) > 0.1
    # swapped poses fit worse than the true pairs through the true map
    tri, bc = vertices_as_points(perm, A.shapes[0].faces, A.shapes[0].n_vertices)
    assert dense_base.pose_fit_residual(A, B, (0, 0), tri, bc, [(0, 1), (1, 0), (2, 3), (3, 2)]) > 100 * right + 1e-4


def _scored(A, res, gt_file: Path) -> float:
    """score_p2p.py's mean on the OBJ file of A's base shape (Mesh.name: the file read)."""
    from evaluation.p2p import run_score_p2p

    out = run_score_p2p(str(A.shapes[res.base_pair[0]].name), res.base_map, str(gt_file))
    if out is None:
        pytest.skip("../shared/tools/score_p2p.py not found")
    return out[0]


def test_a_single_base_pair_is_told_before_its_map_is_built(monkeypatch):
    """own_base(on_base_pair=): with one candidate (here one matched pair) the caller hears the
    pair before the map is built (what core.uv_prepare's warm-up starts from), once."""
    calls = []
    monkeypatch.setattr(dense_base, "pose_fit_residual", lambda *a, **k: 0.25)
    match = SimpleNamespace(matches=[(2, 3)], pair_distances=[0.0], base_pair=(2, 3))

    def build(m):
        calls.append(("build", tuple(m.base_pair)))
        return SimpleNamespace(base_map=SimpleNamespace(triangles=None, barycentric=None), base_pair=(2, 3),
                               timings_s={})

    res = dense_base.own_base(None, None, match, MethodSettings(), SimpleNamespace(stats={}), build,
                              on_base_pair=lambda p: calls.append(("told", p)))
    assert calls == [("told", (2, 3)), ("build", (2, 3))]
    assert res.dense_base_pair == (2, 3) and not res.dense_base_searched


def test_lion_to_cat_on_its_own_base_pair_meets_the_clean_mesh_goal():
    """The matching ends on (4, 4) (score_p2p 0.0222 there); the dense map tries the
    matching's pair and the next MAX_CANDIDATES - 1 by pair distance, keeps the map whose
    poses fit best and meets issue 12's limit (measured 0.0202 on (5, 5))."""
    d = require_data("sumner_cat_lion")
    A, B = read_collection(d / "cat-poses"), read_collection(d / "lion-poses")
    settings, cache = MethodSettings(), SpectralCache()
    match = match_with_proxies(A, B, settings, cache=cache)
    seen = []
    res = correspond(A, B, match, settings, cache=cache, base="auto", on_base_pair=seen.append)
    scores = res.dense_base_scores
    assert seen == [tuple(res.base_pair)]  # searched: told once, the pair kept
    assert res.dense_base_searched and list(scores)[0] == tuple(match.base_pair)
    assert len(scores) == min(dense_base.MAX_CANDIDATES, len(match.matches))
    assert tuple(res.base_pair) == tuple(res.dense_base_pair) == min(scores, key=scores.get)
    j = res.to_json()
    assert j["dense_base_pair"] == list(res.base_pair) and len(j["dense_base_scores"]) == len(scores)
    assert Path(A.shapes[res.base_pair[0]].name).is_file()
    e = _scored(A, res, d / "lion2cat_pyfm.txt")
    print(f"lion -> cat: dense base {res.dense_base_pair}, scores {scores}, score_p2p {e:.4f}")
    assert e <= 0.0213, (e, scores)


@SLOW
def test_ict_faces_on_their_own_base_pair_meet_the_clean_mesh_goal():
    """The pipeline's dense map on the ICT faces (the matching, then MAX_CANDIDATES maps,
    the matched poses' displacements joining the deblurring, core.pose_displacement):
    measured 0.0057 on (19, 19) (0.0096 there before the displacements; pyFM 0.0056)."""
    import ict
    from core.metrics import euclidean_error

    require_data("ict_facekit")
    A, B, perm = ict.ict_face_collections(n_expressions=20, seed=0)
    settings, cache = MethodSettings(), SpectralCache()
    match = match_with_proxies(A, B, settings, cache=cache)
    res = correspond(A, B, match, settings, cache=cache, base="auto")
    assert res.dense_base_searched and len(res.dense_base_scores) == min(dense_base.MAX_CANDIDATES, len(match.matches))
    pm = res.base_map
    e = float(euclidean_error(A.shapes[res.base_pair[0]], pm.triangles, pm.barycentric, perm).mean())
    print(f"ICT: dense base {res.dense_base_pair}, scores {res.dense_base_scores}, score_p2p (Euclidean) {e:.4f}")
    assert e <= 0.0065, (e, res.dense_base_scores)
