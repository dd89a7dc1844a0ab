"""Matching two shape collections (METHOD.md steps 1-6).

match_collections(A, B) embeds each collection's shape differences (w.r.t. a base shape
per collection) by classical MDS, aligns the two embeddings (core.alignment: Procrustes
matching, core.procrustes, or for collections of different sizes core.partial_matching),
re-selects the base pair as the matched pair closest after alignment, and repeats while
that gives a new pair. When re-selection stalls (the base pair re-selects itself, or the
chain returns to a pair already tried), the next-closest matched pair not tried yet is
probed (at most MAX_PROBES times): if its score is lower the search goes on from there,
otherwise it stops. Why: a true base pair can re-select itself with a poor alignment (on
the ICT faces, base pair jawOpen/jawOpen stalls at e = 0.10 with two expressions swapped,
whether the search starts there or arrives there; the probe walks on to e = 0.04 and
20/20). The kept round is, among those whose base pair is matched to itself by its own
alignment (self-consistent), the one with the lowest score (any round if none is). At most
MAX_BASE_ITERATIONS + MAX_PROBES rounds.

inner_product "extrinsic" (core.extrinsic_difference): where the shape's parts are, in the
base shape's basis, compared by the Bures-Wasserstein distance; for bodies made of rigid
pieces (Mixamo robots), whose intrinsic differences barely change with the pose.

inner_product "auto" (core.selection, core.alignment.combine_alignments): the conformal,
area and extrinsic embeddings are all aligned, each scored by score = e / null (its
normalized alignment error e = ||R P - Q X||_F / (||P||_F + ||Q X||_F) over the error the
same search reaches against unrelated clouds of the same sizes, dimension and spread: e
alone falls with the dimension and does not compare across operators), and one assignment
is then searched for all of them at once, each weighted by how far below chance it aligns
(core.selection.snr_weight; an operator at chance gets no say, nor one whose error is not
below core.selection.MARGINAL_GATE x the error reached against its Q with each axis
shuffled: a fit its coordinate distributions alone give). The result names the
operator with the largest weight (inner_product), records every operator's own error
(alignment_errors), its score (selection_scores) and weight (inner_product_weights); the
round's score is the weighted RMS of the operators' calibrated errors under the shared
assignment. Requested operators ("conformal", "area", "extrinsic") align alone.

Undetermined inputs: with 2 shapes in the smaller collection, every assignment aligns
exactly (two centred points in 1-D fit either way by a reflection), so the answer is a
coin toss: the result says determined = False and reports no alignment error. A
collection whose shapes are all identical is refused (CollectionError).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .alignment import MAX_DIMENSION, Alignment, align_embeddings, combine_alignments, result_for  # noqa: F401
from .collection import Collection
from .deferred_certificate import DeferredCertificate
from .errors import CollectionError
from .extrinsic_difference import extrinsic_differences
from .joint_procrustes import joint_match
from .laplacian import SpectralCache, mesh_key
from .procrustes import normalized_error
from .progress import report
from .round_memo import memo_of
from .selection import NullCache, SelectionScore, gated
from .settings import MethodSettings
from .shape_difference import ShapeDifferences, shape_differences
from .solver_import import prefetch as prefetch_solver
from .threads import side_by_side
from .warm_workers import certificate, certificate_job, idle_count

MAX_BASE_ITERATIONS = 6
MAX_PROBES = 2  # when re-selection stalls, probes of the next-closest matched pair
INNER_PRODUCTS = ("conformal", "area", "extrinsic", "auto")
AUTO_KINDS = ("conformal", "area", "extrinsic")
MIN_DETERMINED = 3  # shapes the smaller collection needs for the matching to be determined


@dataclass
class MatchResult:
    """Result of match_collections. matches are (index in A, index in B), one per shape of
    the smaller collection; pair_distances ||R p - q|| per match (smaller: more confident).
    timings_s (seconds): shape_differences (every operator the matching computes, their
    Laplacians and eigenbases included), alignment (all base-pair rounds), certificate
    (PM-SDP), total (their sum); and laplacians, eigenbases: the parts of shape_differences
    spent building Laplace operators / eigenbases (not added to total)."""

    matches: list[tuple[int, int]]
    base_pair: tuple[int, int]
    alignment_error: float
    dimension: int
    inner_product: str
    inner_product_reason: str
    relaxation_lower_bound: float
    optimality_gap: float
    pair_distances: list[float]
    timings_s: dict[str, float]
    differences_a: ShapeDifferences
    differences_b: ShapeDifferences
    base_history: list[tuple[int, int]]
    alignment_errors: dict[str, float] = field(default_factory=dict)
    settings: dict = field(default_factory=dict)
    selection_scores: dict[str, SelectionScore] = field(default_factory=dict)
    inner_product_weights: dict[str, float] = field(default_factory=dict)
    determined: bool = True
    notes: list[str] = field(default_factory=list)  # one line each (e.g. why determined is False)
    # match_collections(defer_certificate=True): the certificate still to come (its result() is the
    # certified MatchResult); None once certified or when there is none to wait for. Not in to_json.
    deferred: "DeferredCertificate | None" = field(default=None, repr=False, compare=False)

    def to_json(self) -> dict:
        """The result.json payload (JSON-serializable)."""
        def f(x):
            x = float(x)
            return x if np.isfinite(x) else None

        return {
            "matches": [[int(a), int(b)] for a, b in self.matches],
            "base_pair": [int(self.base_pair[0]), int(self.base_pair[1])],
            "determined": bool(self.determined),
            "alignment_error": f(self.alignment_error) if self.determined else None,
            "dimension": int(self.dimension),
            "inner_product": self.inner_product,
            "inner_product_reason": self.inner_product_reason,
            "alignment_errors": {k: f(v) for k, v in self.alignment_errors.items()},
            "selection_scores": {k: dict(v.to_json(), weight=round(float(self.inner_product_weights.get(k, 0.0)), 6))
                                 if self.inner_product_weights else v.to_json()
                                 for k, v in self.selection_scores.items()},
            "relaxation_lower_bound": f(self.relaxation_lower_bound),
            "optimality_gap": f(self.optimality_gap),
            "pair_distances": [f(x) for x in self.pair_distances],
            "base_history": [[int(a), int(b)] for a, b in self.base_history],
            "timings_s": {k: round(float(v), 4) for k, v in self.timings_s.items()},
            "settings": self.settings,
            "notes": list(self.notes),
        }


def collection_key(col: Collection) -> str:
    """Content hash of a collection's meshes and intra-maps (cache key)."""
    import hashlib

    h = hashlib.blake2b(digest_size=16)
    for s, m in zip(col.shapes, col.intra_maps):
        h.update(mesh_key(s).encode())
        h.update(b"-" if m is None else np.ascontiguousarray(m).tobytes())
    return h.hexdigest()


def auto_kinds(A: Collection, B: Collection, cache: SpectralCache | None = None) -> list[str]:
    """The inner products the "auto" rule combines: all of AUTO_KINDS, whatever the shapes
    (extrinsic used to be a candidate for shapes of several pieces only; README Method)."""
    return list(AUTO_KINDS)


def check_shapes_vary(col: Collection) -> None:
    """Raise CollectionError when every shape of `col` is the same mesh (nothing varies, so
    the shape differences are all zero and nothing can be matched)."""
    s0 = col.shapes[0]
    scale = max(float(np.ptp(s0.vertices, axis=0).max()), 1e-300)
    for s, m in zip(col.shapes[1:], col.intra_maps[1:]):
        if m is not None or not s.same_topology(s0):
            return
        if np.abs(s.vertices - s0.vertices).max() > 1e-9 * scale:
            return
    raise CollectionError(f"{col.name}: all {len(col)} shapes are identical (nothing varies between them, "
                          "so there is nothing to match on)")


def initial_base_pair(settings: MethodSettings, n_a: int, n_b: int) -> tuple[int, int]:
    """The first base pair match_collections takes when given none: seeded with settings.seed."""
    rng = np.random.default_rng(settings.seed)
    return int(rng.integers(n_a)), int(rng.integers(n_b))


def match_collections(A: Collection, B: Collection, settings: MethodSettings | None = None, *,
                      cache: SpectralCache | None = None, progress=None,
                      initial_base: tuple[int, int] | None = None, certify: bool = True,
                      reselect: bool = True, on_base=None, align=None,
                      defer_certificate: bool = False) -> MatchResult:
    """Match the shapes of A (source) and B (target); see the module docstring.

    initial_base (a, b): the first base pair; None picks one at random with settings.seed.
    certify: solve the PM-SDP relaxation on the final round (lower bound + gap, and its
    solution seeds the rounding); the rounds before it use multi-start rounding only.
    align: a stand-in for align_embeddings (same arguments and result; evaluation.matching_eval's
    fixed-embedding pipelines); with it no round is memoized or taken from the memo.
    reselect: False keeps initial_base for the one round (a base pair known to correspond:
    the rest poses of generated rig poses, core.rig_pose_pairs).
    progress(stage, fraction) is called during long steps and may raise Cancelled.
    on_base(final base pair (a, b)): called once the base pair is final, before the
    certificate (core.proxy starts the full base shapes' eigenbasis in a worker there).
    defer_certificate: when the certificate would run in an idle warm worker
    (core.warm_workers), take that worker but do not wait: the result is the final round's
    matching before the certificate, with `deferred` (DeferredCertificate) whose start()
    sends the certificate to the worker and whose result() is the MatchResult this call
    returns without defer_certificate (core.pipeline builds the dense map meanwhile). Without
    an idle warm worker, or with nothing to certify, the certificate (if any) runs here as
    usual and `deferred` is None.
    """
    settings = settings or MethodSettings()
    if settings.inner_product not in INNER_PRODUCTS:
        raise ValueError(f"inner_product must be one of {', '.join(INNER_PRODUCTS)}, not {settings.inner_product!r}")
    cache = cache or SpectralCache(settings.laplacian)
    for col in (A, B):
        if len(col) < 2:
            raise CollectionError(f"{col.name}: a collection needs at least 2 shapes, got {len(col)}")
        check_shapes_vary(col)
    swap = len(A) > len(B)  # the smaller collection provides P
    timings: dict[str, float] = {"shape_differences": 0.0, "alignment": 0.0}
    if initial_base is None:
        base = initial_base_pair(settings, len(A), len(B))
    else:
        base = (int(initial_base[0]), int(initial_base[1]))
        if not (0 <= base[0] < len(A) and 0 <= base[1] < len(B)):
            raise ValueError(f"initial_base {base} out of range for {len(A)} x {len(B)} shapes")
    stats0 = dict(cache.stats)
    t0 = time.perf_counter()
    kinds = auto_kinds(A, B, cache) if settings.inner_product == "auto" else [settings.inner_product]
    cache.operators(A.shapes + B.shapes, progress)  # every shape's Laplacian, built together (in parallel)
    timings["shape_differences"] += time.perf_counter() - t0  # auto_kinds builds shape 0's Laplacians
    diff_cache = cache.differences  # reused across calls with the same cache
    memo = memo_of(cache)  # per-base-pair work kept across calls with the same cache (core.round_memo)
    nulls = NullCache(settings.seed, memo.values)
    col_keys = (collection_key(A), collection_key(B))

    def diff_key(which: int, b: int) -> tuple:
        return (col_keys[which], b, int(settings.k1), settings.k2)

    def diffs(which: int, b: int) -> ShapeDifferences:
        key = diff_key(which, b)
        col = A if which == 0 else B
        if key not in diff_cache:
            diff_cache[key] = shape_differences(col, b, settings, cache, progress)
        d = diff_cache[key]
        if "extrinsic" in kinds and d.extrinsic is None:
            d.extrinsic = extrinsic_differences(col, b, settings, cache, progress)
        return d

    def both_diffs(base: tuple[int, int]) -> tuple[ShapeDifferences, ShapeDifferences]:
        """diffs of A and of B under the base pair, B's on a worker thread (core.threads.side_by_side)."""
        t0 = time.perf_counter()
        if col_keys[0] == col_keys[1] and base[0] == base[1]:  # one and the same computation
            out = diffs(0, base[0]), diffs(1, base[1])
        else:
            out = side_by_side(lambda: diffs(0, base[0]), lambda: diffs(1, base[1]))
        timings["shape_differences"] += time.perf_counter() - t0
        return out

    if certify and not idle_count(solver=True):  # the certificate's cvxpy imported on a thread meanwhile
        prefetch_solver()  # (core.solver_import), unless a warm worker has it (core.warm_workers)
    rounds = []  # (base, chosen Alignment, {kind: Alignment})
    history = []
    probing, probes = False, 0
    for it in range(MAX_BASE_ITERATIONS + MAX_PROBES):
        history.append(base)
        t0 = time.perf_counter()
        cache.bases([A.shapes[base[0]], B.shapes[base[1]]], int(settings.k1))  # both base shapes at once
        timings["shape_differences"] += time.perf_counter() - t0
        da, db = both_diffs(base)
        small, large = (db, da) if swap else (da, db)
        bases = (base[1], base[0]) if swap else base  # (smaller's base, larger's base)
        keys = (diff_key(1, base[1]), diff_key(0, base[0])) if swap else (diff_key(0, base[0]), diff_key(1, base[1]))
        t0 = time.perf_counter()
        als = {}
        for kind in kinds:
            report(progress, "alignment", it / (MAX_BASE_ITERATIONS + MAX_PROBES))
            # align_embeddings(small, large, kind, beta, certify=False, nulls=nulls, bases=bases), memoized
            if align is None:
                als[kind] = memo.align(*keys, small, large, kind, settings.beta, nulls, bases)
            else:
                als[kind] = align(small, large, kind, settings.beta, certify=False, nulls=nulls, bases=bases)
        chosen = combine_alignments(als, nulls) if len(kinds) > 1 else als[kinds[0]]
        timings["alignment"] += time.perf_counter() - t0
        rounds.append((base, chosen, als))
        if not reselect:
            break
        if probing:  # a probe that does not lower the score ends the search
            probing = False
            if chosen.score >= _best_round(rounds[:-1], swap)[1].score:
                break
        proposals = _closest_pairs(chosen, swap)  # matched pairs, closest first
        if proposals[0] not in history:
            base = proposals[0]  # re-selection: the closest matched pair (METHOD.md step 6)
            continue
        # re-selection stalls (the base pair re-selected itself, or the chain cycles): probe
        # the next-closest matched pair not tried yet (at most MAX_PROBES times)
        fresh = [p for p in proposals if p not in history]
        if probes == MAX_PROBES or not fresh:
            break
        probing, probes, base = True, probes + 1, fresh[0]
    report(progress, "alignment", 1.0)
    final_base, chosen, als = _best_round(rounds, swap)
    if on_base is not None:
        on_base(final_base)
    if not (certify and chosen.P.shape[1] == chosen.Q.shape[1]):
        return _result(A, B, settings, kinds, swap, final_base, chosen, als, history, timings,
                       cache.built_since(stats0), diffs)
    job = certificate_job(chosen.P, chosen.Q) if defer_certificate else None
    if job is None:
        t0 = time.perf_counter()
        report(progress, "certificate (PM-SDP)", 0.0)
        _certify(chosen)
        report(progress, "certificate (PM-SDP)", 1.0)
        timings["certificate"] = time.perf_counter() - t0
        return _result(A, B, settings, kinds, swap, final_base, chosen, als, history, timings,
                       cache.built_since(stats0), diffs)
    report(progress, "certificate (PM-SDP)", 0.0)
    built = cache.built_since(stats0)
    early = _result(A, B, settings, kinds, swap, final_base, chosen, als, history, timings, built, diffs)

    def finish() -> MatchResult:
        cert = job.result()
        t0 = time.perf_counter()
        _certify(chosen, cert)
        report(progress, "certificate (PM-SDP)", 1.0)
        t = {**timings, "certificate": job.seconds + time.perf_counter() - t0}
        return _result(A, B, settings, kinds, swap, final_base, chosen, als, history, t, built, diffs)

    early.deferred = DeferredCertificate(job, finish)
    return early


def _result(A: Collection, B: Collection, settings: MethodSettings, kinds: list[str], swap: bool,
            final_base: tuple[int, int], chosen: Alignment, als: dict, history: list, timings: dict,
            built: dict, diffs) -> MatchResult:
    """The MatchResult of the kept round (its Alignment `chosen`, certified or not): timings
    (shape_differences, alignment and, when it ran, certificate) with their total, and
    `built` (laplacians, eigenbases) beside them."""
    timings = dict(timings)
    res = chosen.procrustes
    if swap:
        matches = [(int(res.assignment[i]), i) for i in range(len(B))]
    else:
        matches = [(i, int(res.assignment[i])) for i in range(len(A))]
    if settings.inner_product == "auto":
        def gate_note(al):
            if not (np.isfinite(al.shuffled_null) and al.shuffled_null > 0):
                return ""
            return (f"; {'gated: ' if gated(al.error, al.shuffled_null) else ''}"
                    f"{al.error / al.shuffled_null:.2f} of its shuffled null {al.shuffled_null:.4f}")

        errs = ", ".join(f"{k} weight {chosen.weights.get(k, 0.0):.2f} (score {als[k].score:.3f} = "
                         f"{als[k].error:.4f} / {als[k].null_error:.4f} at d = {als[k].dimension}"
                         f"{gate_note(als[k])})" for k in kinds)
        reason = (f"auto: the operators combined by how far below chance each aligns (score = alignment error / "
                  f"chance error at the same d and sizes); {chosen.inner_product} weighs most: {errs}")
    else:
        reason = f"requested: {chosen.inner_product}"
    determined = min(len(A), len(B)) >= MIN_DETERMINED
    notes = []
    if not determined:
        notes.append(f"undetermined: {min(len(A), len(B))} shapes on the smaller side align exactly in any order "
                     f"(at least {MIN_DETERMINED} are needed); the matching is a guess, give the pairs by hand")
    sdp = res.sdp_status
    if "; then" in sdp or "no bound" in sdp:  # the certificate's first form did not converge
        notes.append(f"certificate (PM-SDP): {sdp}")
    da, db = diffs(0, final_base[0]), diffs(1, final_base[1])  # computed in its round already
    timings["total"] = sum(v for k, v in timings.items())
    # the parts of "shape_differences" spent building Laplacians and eigenbases (not in "total")
    timings.update(built)
    return MatchResult(
        matches=matches, base_pair=final_base, alignment_error=chosen.error, dimension=chosen.dimension,
        inner_product=chosen.inner_product, inner_product_reason=reason,
        relaxation_lower_bound=res.lower_bound, optimality_gap=res.gap,
        pair_distances=[float(x) for x in res.pair_distances], timings_s=timings,
        differences_a=da, differences_b=db, base_history=history,
        alignment_errors={k: al.error for k, al in als.items()}, settings=settings.to_dict(),
        selection_scores={k: al.selection_score() for k, al in als.items()}, determined=determined, notes=notes,
        inner_product_weights=dict(chosen.weights),
    )


def _certify(chosen: Alignment, cert=None) -> None:
    """Solve the PM-SDP relaxation of the chosen (equal-size) alignment's leading operator
    (cert: its ProcrustesResult when it was solved already, core.warm_workers.CertificateJob):
    its optimum bounds that operator's objective from below (lower_bound, gap = objective at
    the answer - bound) and its solution seeds the rounding. A single-operator answer is
    replaced when the certified rounding is better; a combined answer is re-searched from
    the certified assignment too and the better combined objective is kept."""
    if cert is None:
        cert = certificate(chosen.P, chosen.Q)  # procrustes_match(P, Q, certify=True), in a warm worker if one is idle
    if not chosen.weights or max(chosen.weights.values()) >= 1.0:  # one operator
        if cert.objective <= chosen.procrustes.objective + 1e-12:
            chosen.procrustes = cert
        else:  # keep the better rounding, with the certificate's bound
            chosen.procrustes.lower_bound = cert.lower_bound
            chosen.procrustes.gap = chosen.procrustes.objective - cert.lower_bound
            chosen.procrustes.sdp_status = cert.sdp_status
        chosen.error = normalized_error(chosen.P, chosen.Q, chosen.procrustes)
        return
    live = [k for k, w in chosen.weights.items() if w > 0]
    parts = [chosen.parts[k] for k in live]
    a0 = chosen.procrustes.assignment
    if not np.array_equal(cert.assignment, a0):
        jr = joint_match([p.P for p in parts], [p.Q for p in parts], [chosen.weights[k] for k in live],
                         [a0, cert.assignment])
        if not np.array_equal(jr.assignment, a0):
            errs = {k: normalized_error(p.P, p.Q, result_for(p.P, p.Q, jr.assignment)) for k, p in zip(live, parts)}
            chosen.error = float(np.sqrt(sum(chosen.weights[k] * errs[k] ** 2 for k in live)))
            chosen.procrustes = result_for(chosen.P, chosen.Q, jr.assignment, pair_distances=jr.pair_distances)
    chosen.procrustes.lower_bound = cert.lower_bound
    chosen.procrustes.gap = chosen.procrustes.objective - cert.lower_bound
    chosen.procrustes.sdp_status = cert.sdp_status



def _closest_pairs(al: Alignment, swap: bool) -> list[tuple[int, int]]:
    """The alignment's matched pairs as (index in A, index in B), closest first."""
    order = np.argsort(al.procrustes.pair_distances, kind="stable")
    pairs = [(int(al.procrustes.assignment[i]), int(i)) if swap else (int(i), int(al.procrustes.assignment[i]))
             for i in order]
    return pairs


def _best_round(rounds: list, swap: bool) -> tuple:
    """Among rounds (base, Alignment, alignments) those whose base pair is matched to itself
    by its own alignment (self-consistent), the one with the lowest score (any round if
    none is)."""
    consistent = [r for r in rounds if _self_consistent(r[0], r[1], swap)]
    return min(consistent or rounds, key=lambda r: r[1].score)


def _self_consistent(base: tuple[int, int], al: Alignment, swap: bool) -> bool:
    """True when the alignment matches the two base shapes to each other."""
    a, b = base
    if swap:
        return int(al.procrustes.assignment[b]) == a
    return int(al.procrustes.assignment[a]) == b


def collection_from_arrays(vertices: list[np.ndarray], faces: np.ndarray | list[np.ndarray],
                           intra_maps: list[np.ndarray | None] | None = None, name: str = "collection",
                           names: list[str] | None = None) -> Collection:
    """A Collection from numpy arrays (what the Blender side passes): vertices[i] (n_i, 3);
    faces one (m, 3) array shared by every shape or one per shape; intra_maps[i] None
    (identity) or (n_i,) vertex of shape 0 per vertex of shape i."""
    from .mesh import Mesh

    n = len(vertices)
    per_shape = isinstance(faces, (list, tuple))
    shapes = [Mesh(vertices[i], faces[i] if per_shape else faces,
                   name=(names[i] if names else f"{name}[{i}]")) for i in range(n)]
    return Collection(shapes, list(intra_maps) if intra_maps is not None else [], name=name)
