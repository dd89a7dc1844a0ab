"""Matching on independently remeshed collections and on partial collections (issue 13), on
the real data of ../shared/data (skipped when absent).

Each shape is remeshed on its own by ../shared/tools/remesh_collection.py (bpy; made once
per test session in a temporary folder), so the intra-maps are nearest-vertex maps and no
two shapes share a triangulation. The default suite runs a few representative initial base
pairs; SHAPECOLL_SLOW_TESTS=1 runs every one of them, and every drop set of the partial
test (`python -m evaluation remeshed` / `drop_sets` print the same numbers)."""
import itertools
import os

import numpy as np
import pytest

from conftest import require_data
from core.collection import Collection, read_collection
from core.laplacian import SpectralCache
from core.matching import match_collections

SLOW = os.environ.get("SHAPECOLL_SLOW_TESTS") == "1"


@pytest.fixture(scope="session")
def remeshed(tmp_path_factory):
    """name -> (A, B) of evaluation.datasets.remeshed_pair, made on first use."""
    require_data("sumner_cat_lion")
    require_data("ict_facekit")
    from evaluation import datasets

    try:
        datasets.remesh_tool()
    except datasets.MissingData as exc:
        pytest.skip(str(exc))
    work = tmp_path_factory.mktemp("remeshed")
    made = {}

    def get(name):
        if name not in made:
            made[name] = datasets.remeshed_pair(name, work)
        return made[name]

    return get


def _pairs(n, representative):
    return [(a, b) for a in range(n) for b in range(n)] if SLOW else representative


@pytest.mark.parametrize("name, pairs", [
    ("cat_lion", [(3, 8)]),
    ("ict12", [(0, 7)]),
] + ([(name, None) for name in ("cat_lion_turned", "ict12_turned", "ict20", "ict20_turned")] if SLOW else []))
def test_remeshed_collections_from_initial_base_pairs(remeshed, name, pairs):
    """Every pose/expression matched to its own from the given initial base pairs (all of
    them with SHAPECOLL_SLOW_TESTS=1). Conformal aligns well below chance: shapes meshed
    unlike their base get the finite functional map (core.shape_difference.finite_k2; in
    the k2 -> inf limit conformal saw the remeshing, score 0.8-0.95, and the 20-expression
    faces had two expressions swapped)."""
    A, B = remeshed(name)
    cache = SpectralCache()
    failures = []
    for base in _pairs(len(A), pairs):
        r = match_collections(A, B, cache=cache, initial_base=base, certify=False)
        if not all(a == b for a, b in r.matches):
            failures.append((base, r.matches))
        assert r.determined
    assert not failures, failures
    assert r.selection_scores["conformal"].score < 0.6, r.inner_product_reason
    assert set(r.selection_scores) == {"conformal", "area", "extrinsic"}


def test_turning_every_b_shape_changes_nothing(remeshed):
    """The turned set is the same remeshing turned 90 degrees (--turn-deg 90): the same
    answer, the same error (every operator is blind to a rigid motion of a whole shape)."""
    A, B = remeshed("cat_lion")
    _, Bt = remeshed("cat_lion_turned")
    r = match_collections(A, B, initial_base=(2, 7), certify=False)
    rt = match_collections(A, Bt, initial_base=(2, 7), certify=False)
    assert r.matches == rt.matches and r.base_pair == rt.base_pair
    assert abs(r.alignment_error - rt.alignment_error) < 1e-6


@pytest.fixture(scope="module")
def cat_lion():
    d = require_data("sumner_cat_lion")
    return read_collection(d / "cat-poses"), read_collection(d / "lion-poses"), SpectralCache()


# drop sets that gave 4/7 ({1, 2, 3}) and 5/7 ({3, 6, 9}) before the partial matching of issue 13
DROPS = [(1, 2, 3), (3, 6, 9), (0, 3, 6)]


def test_cat_ten_against_lion_seven(cat_lion):
    """Cat 10 vs lion with 3 poses dropped: the 7 matched to their own poses (every one of the
    120 drop sets with SHAPECOLL_SLOW_TESTS=1: mean accuracy >= 0.95, measured 1.0)."""
    A, B, cache = cat_lion
    drops = list(itertools.combinations(range(10), 3)) if SLOW else DROPS
    accs = []
    for drop in drops:
        keep = [i for i in range(10) if i not in drop]
        Bk = Collection([B.shapes[i] for i in keep], name="lion7")
        rng = np.random.default_rng(list(drop))
        base = (int(rng.integers(10)), int(rng.integers(7)))
        r = match_collections(A, Bk, cache=cache, initial_base=base, certify=False)
        assert len(r.matches) == 7 and len({a for a, _ in r.matches}) == 7
        accs.append(np.mean([a == keep[b] for a, b in r.matches]))
    if SLOW:
        assert np.mean(accs) >= 0.95, np.mean(accs)
    else:
        assert min(accs) == 1.0, dict(zip(drops, accs))


@pytest.mark.skipif(not SLOW, reason="slow (4 matchings of 20 into 40 shapes): set SHAPECOLL_SLOW_TESTS=1")
def test_extra_shapes_twenty_at_double_size():
    """`python -m evaluation extra_shapes`' 4 draws at n = 20 with 20 extra expressions in B
    (2n): mean accuracy >= 0.80 (issue 13; the thesis reports 65-85 %)."""
    require_data("ict_facekit")
    from evaluation.extra_shapes import DEFAULT_DRAWS, draw_run, expression_pool

    pool, cache, accs = expression_pool(), SpectralCache(), []
    for draw in range(DEFAULT_DRAWS[20]):
        A, B, partner, base = draw_run(20, draw, 20, pool)
        r = match_collections(A, B, cache=cache, initial_base=base, certify=False)
        accs.append(np.mean([partner[a] == b for a, b in r.matches]))
    assert np.mean(accs) >= 0.80, accs
