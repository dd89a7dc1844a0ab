"""core.round_memo: the rounds' alignments and chance levels kept across match_collections
calls with one SpectralCache change no result (real cat/lion poses, ../shared/data; skipped
when absent)."""
import numpy as np

from conftest import require_data
from core.collection import Collection
from core.laplacian import SpectralCache
from core.matching import match_collections
from core.round_memo import forget, memo_of


def _outcome(r):
    return (r.matches, r.base_history, r.alignment_error, r.alignment_errors, r.inner_product_weights,
            {k: v.to_json() for k, v in r.selection_scores.items()}, list(r.pair_distances), r.inner_product)


def test_memo_gives_the_same_results_as_fresh_runs():
    """Runs from several initial pairs in sequence (the memo filled by the earlier ones, as in
    a sweep) give bit for bit what each gives with the memo emptied first; equal sizes
    (10 vs 10) and different sizes (cat 10 vs lion 7: core.partial_matching)."""
    from evaluation import datasets

    require_data("sumner_cat_lion")
    A, B, _ = datasets.cat_lion()
    B7 = Collection(B.shapes[:7], name="lion-7")
    cache = SpectralCache()
    runs = [(A, B, (3, 8)), (A, B, (5, 2)), (A, B7, (4, 6)), (A, B7, (1, 1))]
    swept = [match_collections(a, b, cache=cache, initial_base=p, certify=False) for a, b, p in runs]
    hits = memo_of(cache).stats["alignment_hits"]
    assert hits > 0, "the later runs found none of their rounds in the memo"
    for (a, b, p), r in zip(runs, swept):
        forget(cache)
        fresh = match_collections(a, b, cache=cache, initial_base=p, certify=False)
        assert _outcome(fresh) == _outcome(r), f"initial pair {p} ({b.name}): memo changed the result"
        assert memo_of(cache).stats["alignment_hits"] < hits
    assert all(np.mean([a == b for a, b in r.matches]) == 1.0 for r in swept[:2])
