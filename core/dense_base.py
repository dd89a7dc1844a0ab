"""The dense map's own base pair: built on several matched pairs, kept by a pose-fit residual (no bpy).

The dense map (core.correspondence) is built between two base shapes, one matched pair; the
matching's base pair is whichever its search ended on, and the map's quality varies with it
(lion -> cat score_p2p 0.019-0.025 over the ten true pairs, 0.0222 on the matching's (4, 4)).
Here the map is built on several matched pairs and the one kept is the map under which all
matched poses fit best, with no ground truth:

    residual(map) = mean over the matched pairs (a, b) of the RMS distance, in sqrt of A_a's
                    area, between B's shape b moved by the best proper similarity onto its
                    images on A's shape a through the map, and those images

(core.pose_alignment.proper_similarity; the map carried to every pair by the intra-maps).
A map that puts a point of B's leg on A's arm makes B's poses fit A's worse in every pair;
the build difference of the two characters is the same for every candidate map. Measured on
lion -> cat (the ten maps): the residual picks (5, 5), 0.0202 (the best is 0.0189, the worst 0.0254).

Cost: one dense map per candidate. Candidates are the matching's base pair first, then the
other matched pairs by increasing pair distance (the matching's confidence), at most
MAX_CANDIDATES; only when both base shapes have at most MAX_VERTICES vertices (the large game
characters, whose dense maps take seconds each, keep the matching's base pair and its map,
and only get its residual) and their low spectra agree (core.guides.SPECTRA_AGREE: cat/lion
0.071, the bodies 0.27-0.35, whose map the guides carry: on the embedded pair the search
kept the matching's pair, (4, 1), rig on and off, for three dense maps' time).
"""
from __future__ import annotations

import numpy as np

from .collection import Collection
from .pose_alignment import proper_similarity
from .threads import each

MAX_CANDIDATES = 3  # base pairs whose maps are built and compared (the matching's first)
MAX_VERTICES = 12000  # above this on either base shape only the matching's base pair is mapped
SAMPLES = 4000  # B vertices the residual is measured on (seeded)


def candidate_pairs(match, n_max: int | None = None) -> list[tuple[int, int]]:
    """The matching's base pair first (when it is a matched pair), then the other matched
    pairs by increasing pair distance (match order when the distances are missing), at most
    n_max (None: MAX_CANDIDATES) in all."""
    n_max = MAX_CANDIDATES if n_max is None else n_max
    pairs = [tuple(int(x) for x in p) for p in match.matches]
    dist = list(match.pair_distances)
    order = np.argsort(dist, kind="stable") if len(dist) == len(pairs) else np.arange(len(pairs))
    base = tuple(int(x) for x in match.base_pair)
    out = [base] if base in pairs else []
    out += [pairs[i] for i in order if pairs[i] != base]
    return out[:max(int(n_max), 1)]


def pose_fit_residual(A: Collection, B: Collection, base_pair, triangles: np.ndarray, barycentric: np.ndarray,
                      pairs, seed: int = 0, n_samples: int = SAMPLES) -> float:
    """Mean over `pairs` [(a, b)] of the RMS residual (in sqrt of A_a's area) of B's shape b
    moved by the best proper similarity onto the images of its vertices on A's shape a, for
    the map (triangles (n_B,) into A's base faces, barycentric (n_B, 3)) of B's base shape
    base_pair[1] to A's base shape base_pair[0]; measured on a seeded subset of n_samples
    B vertices. Lower: the map makes the matched poses agree better."""
    ia, ib = (int(x) for x in base_pair)
    n = B.shapes[ib].n_vertices
    rows = np.arange(n) if n <= n_samples else np.sort(
        np.random.default_rng(seed).choice(n, n_samples, replace=False))
    faces = A.shapes[ia].faces[np.asarray(triangles)[rows]]
    bary = np.asarray(barycentric)[rows]
    w = np.ones(len(rows))

    def residual(pair):  # one pair's (the pairs side by side: core.threads)
        a, b = (int(x) for x in pair)
        XA = A.shapes[a].vertices[A.map_between(ia, a)]
        XB = B.shapes[b].vertices[B.map_between(ib, b)][rows]
        Y = np.einsum("nk,nkd->nd", bary, XA[faces])
        s, R, t = proper_similarity(XB, Y, w)
        r = np.sqrt(np.mean(np.sum((s * XB @ R.T + t - Y) ** 2, axis=1)))
        return r / np.sqrt(max(A.shapes[a].total_area(), 1e-300))

    return float(np.mean(each(residual, pairs)))


def searches_base(A: Collection, B: Collection, match, max_vertices: int = MAX_VERTICES) -> bool:
    """Whether the dense map tries other base pairs: more than one matched pair, both base
    shapes at most max_vertices vertices, and their low spectra agree
    (core.guides.spectral_mismatch < SPECTRA_AGREE: the spectral embedding carries the map,
    so the base shapes matter)."""
    from .guides import SPECTRA_AGREE, spectral_mismatch

    ia, ib = (int(x) for x in match.base_pair)
    if len(match.matches) < 2 or max(A.shapes[ia].n_vertices, B.shapes[ib].n_vertices) > max_vertices:
        return False
    da, db = match.differences_a, match.differences_b
    if da is None or db is None:  # a match with no shape differences (core.two_shape.pair_match)
        return True
    return spectral_mismatch(da.basis.eigenvalues, db.basis.eigenvalues) < SPECTRA_AGREE


def map_inputs_equal(A: Collection, B: Collection, m0, m1) -> bool:
    """Whether the dense map (core.correspondence.correspond, base "auto") reads the same from
    MatchResults m0 and m1: matches (in order), base_pair, the same differences_a / b objects,
    and the order of pair_distances where it reads them (searches_base, or a base pair that is
    not a matched pair: candidate_pairs' stable order, correspondence.matched_base's argmin, its
    first). core.pipeline keeps the map built on the matching before its certificate when this
    holds for the certified one."""
    if [tuple(int(x) for x in p) for p in m0.matches] != [tuple(int(x) for x in p) for p in m1.matches]:
        return False
    if tuple(int(x) for x in m0.base_pair) != tuple(int(x) for x in m1.base_pair):
        return False
    if m0.differences_a is not m1.differences_a or m0.differences_b is not m1.differences_b:
        return False
    pairs = [tuple(int(x) for x in p) for p in m0.matches]
    if tuple(int(x) for x in m0.base_pair) in pairs and not searches_base(A, B, m0):
        return True  # the distances are not read
    d0, d1 = np.asarray(m0.pair_distances, float), np.asarray(m1.pair_distances, float)
    if len(d0) != len(pairs) or len(d1) != len(pairs) or not (np.isfinite(d0).all() and np.isfinite(d1).all()):
        return len(d0) == len(d1) and np.array_equal(d0, d1, equal_nan=True)  # (argmin and argsort part on NaN)
    return np.array_equal(np.argsort(d0, kind="stable"), np.argsort(d1, kind="stable"))


def rebased(A: Collection, B: Collection, match, pair, settings, cache, progress=None):
    """A shallow copy of `match` with base pair `pair` and its shape differences recomputed
    w.r.t. it (core.shape_difference; progress: its progress callback)."""
    import copy

    from .shape_difference import shape_differences

    m = copy.copy(match)
    m.base_pair = tuple(int(x) for x in pair)
    cache.bases([A.shapes[m.base_pair[0]], B.shapes[m.base_pair[1]]], int(settings.k1))  # both at once
    m.differences_a = shape_differences(A, m.base_pair[0], settings, cache, progress)
    m.differences_b = shape_differences(B, m.base_pair[1], settings, cache, progress)
    return m


def own_base(A: Collection, B: Collection, match, settings, cache, build, on_base_pair=None):
    """The CorrespondenceResult of the candidate base pair (candidate_pairs; only the first
    when searches_base says no) whose map has the lowest pose_fit_residual over the matched
    pairs. build(match) -> CorrespondenceResult maps a match on its base pair (a matched
    pair). The result gets dense_base_pair, dense_base_scores {pair: residual} (every
    candidate), dense_base_searched, and timings_s summed over all candidates (the shape
    differences of the re-based ones under shape_differences / laplacians / eigenbases),
    with "dense_base": the seconds spent on the candidates after the first. on_base_pair(pair)
    is called once with the pair kept: before its map is built when only one pair is tried
    (the large characters), after the search otherwise."""
    import time

    search = searches_base(A, B, match)
    candidates = candidate_pairs(match) if search else candidate_pairs(match, 1)
    matched = [tuple(int(x) for x in p) for p in match.matches]
    base = tuple(int(x) for x in match.base_pair)
    best, scores, timings, extra = None, {}, {}, 0.0
    if on_base_pair is not None and len(candidates) == 1:
        on_base_pair(candidates[0])
    for p in candidates:
        t0 = time.perf_counter()
        if p == base:
            m = match
        else:
            stats0 = dict(cache.stats)
            m = rebased(A, B, match, p, settings, cache)
            for k, v in {"shape_differences": time.perf_counter() - t0, **cache.built_since(stats0)}.items():
                timings[k] = timings.get(k, 0.0) + v
        res = build(m)
        pm = res.base_map
        scores[p] = pose_fit_residual(A, B, res.base_pair, pm.triangles, pm.barycentric, matched, seed=settings.seed)
        for k, v in res.timings_s.items():
            if k != "total":
                timings[k] = timings.get(k, 0.0) + v
        if len(scores) > 1:
            extra += time.perf_counter() - t0
        if best is None or scores[p] < scores[best[0]]:
            best = (p, res)
    res = best[1]
    if on_base_pair is not None and len(candidates) > 1:
        on_base_pair(best[0])
    res.timings_s = {**timings, "dense_base": extra}
    res.dense_base_pair = tuple(int(x) for x in res.base_pair)
    res.dense_base_scores = {p: float(v) for p, v in scores.items()}
    res.dense_base_searched = bool(search)
    return res
