"""One round of the matching: embed both collections' shape differences and align them
(METHOD.md steps 4-5), per operator and, for the "auto" rule, all operators combined.

align_embeddings: one operator. Distances between the collection's operators, classical
MDS, unit-RMS scaling; equal sizes: Procrustes matching at the common energy-rule
dimension (core.procrustes); different sizes: core.partial_matching (dimension from the
smaller collection, the larger one compared on the matched shapes only). Each alignment
gets its chance level (core.selection.NullCache) and score = error / null.

combine_alignments: the "auto" rule. Every operator gets the weight
core.selection.snr_weight(score) (0 at or above chance; 0 too when the marginal gate,
core.selection.MARGINAL_GATE, finds its fit no better than what its coordinate
distributions alone give) and one assignment is searched
for all of them at once (core.joint_procrustes, or the joint error of
core.partial_matching). The combined alignment is reported under the operator with the
largest weight; its score is the weighted RMS of the operators' calibrated errors under
the shared assignment, so rounds compare like with like.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .embedding import classical_mds, common_dimension, distance_matrix
from .extrinsic_difference import extrinsic_distance_matrix
from .joint_procrustes import joint_match
from .partial_matching import PartialTerm, partial_alignment, smaller_dimension, starts_for, unit_rms
from .procrustes import ProcrustesResult, normalized_error, orthogonal_procrustes, procrustes_match
from .selection import NullCache, SelectionScore, gated, snr_weight
from .shape_difference import ShapeDifferences

MAX_DIMENSION = 10  # PM-SDP grows like d^4; the energy rule gives 3-8 in practice


@dataclass
class Alignment:
    """One embedding + alignment of the two collections (or several, combined).

    P (d, n1) the smaller collection's embedding, Q (d, n2) the larger one's (for different
    sizes: placed on the matched shapes, core.partial_matching.landmark_embedding);
    procrustes.assignment (n1,); error: normalized alignment error (combined: the weighted
    RMS of the operators' errors under the shared assignment); null_error: chance level
    (NaN when not computed or combined); score: what rounds and operators are compared by;
    weights: {operator: weight} of a combined alignment ({} otherwise); parts: the
    per-operator alignments it combines; distances: the larger collection's squared
    distances (different sizes), starts: the assignments the search started from."""

    inner_product: str
    dimension: int
    P: np.ndarray
    Q: np.ndarray
    procrustes: ProcrustesResult
    error: float
    null_error: float = float("nan")
    score: float = float("nan")
    shuffled_null: float = float("nan")  # core.selection.shuffled_null_error (NaN: not computed)
    weights: dict = field(default_factory=dict)
    parts: dict = field(default_factory=dict)
    distances: np.ndarray | None = None
    starts: list = field(default_factory=list)

    def selection_score(self) -> SelectionScore:
        return SelectionScore(self.error, self.null_error, self.dimension, self.shuffled_null)


def embedding(diffs: ShapeDifferences, inner_product: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(distances (n, n), MDS coordinates (n, n), MDS eigenvalues (n,)) of a collection."""
    if inner_product == "extrinsic":
        D = extrinsic_distance_matrix(diffs.extrinsic)
    else:
        D = distance_matrix(diffs.conformal if inner_product == "conformal" else diffs.area, inner_product)
    return (D,) + classical_mds(D)


def result_for(P: np.ndarray, Q: np.ndarray, assignment: np.ndarray, R: np.ndarray | None = None,
               pair_distances: np.ndarray | None = None) -> ProcrustesResult:
    """A ProcrustesResult for a given assignment (R: the best rotation when None; no bound)."""
    a = np.asarray(assignment, np.int64)
    R = orthogonal_procrustes(P, Q[:, a]) if R is None else R
    res = R @ P - Q[:, a]
    X = np.zeros((Q.shape[1], P.shape[1]))
    X[a, np.arange(P.shape[1])] = 1.0
    dist = np.linalg.norm(res, axis=0) if pair_distances is None else np.asarray(pair_distances)
    return ProcrustesResult(a, X, R, float((res ** 2).sum()), float("nan"), float("nan"), dist)


def align_embeddings(diffs_small: ShapeDifferences, diffs_large: ShapeDifferences, inner_product: str,
                     beta: float, certify: bool = True, nulls: NullCache | None = None,
                     bases: tuple[int, int] | None = None, embeddings: tuple | None = None) -> Alignment:
    """Embed both collections with `inner_product` differences and align them (module
    docstring). bases: (base shape of the smaller, of the larger collection) for the
    base-anchored start of different sizes. certify: the SDP certificate (equal sizes).
    embeddings: (smaller's, larger's) embedding(diffs, inner_product) when known already
    (core.round_memo)."""
    (Ds, cs, es), (Dl, cl, el) = embeddings or (embedding(diffs_small, inner_product),
                                                embedding(diffs_large, inner_product))
    n1, n2 = Ds.shape[0], Dl.shape[0]
    if n1 == n2:
        d = common_dimension(es, el, beta, MAX_DIMENSION)
        P, Q = unit_rms(cs[:, :d].T), unit_rms(cl[:, :d].T)
        res = procrustes_match(P, Q, certify=certify)
        al = Alignment(inner_product, d, P, Q, res, normalized_error(P, Q, res), starts=[res.assignment])
    else:
        d = smaller_dimension(es, beta, MAX_DIMENSION)
        P, D2 = unit_rms(cs[:, :d].T), Dl ** 2
        starts = starts_for(cs, cl, D2, d, bases)
        pa = partial_alignment([PartialTerm(P, D2)], starts)
        res = result_for(P, pa.Q, pa.assignment, pa.R)
        al = Alignment(inner_product, d, P, pa.Q, res, pa.error, distances=D2, starts=starts + [pa.assignment])
    if nulls is not None:
        al.null_error = nulls.get(inner_product, al.P, al.Q)
    al.score = al.selection_score().score if np.isfinite(al.null_error) else al.error
    return al


def combine_alignments(als: dict[str, Alignment], nulls: NullCache | None = None) -> Alignment:
    """The "auto" rule's alignment of every operator at once (module docstring). With one
    operator of positive weight (or none) that operator's own alignment is returned (with
    its weights recorded). nulls: where the marginal gate's shuffled nulls are computed
    (for the operators with a positive weight; None: no gate)."""
    weights = {k: snr_weight(al.score) for k, al in als.items()}
    if nulls is not None:
        for k, al in als.items():
            if weights[k] > 0:
                al.shuffled_null = nulls.shuffled(k, al.P, al.Q)
                if gated(al.error, al.shuffled_null):
                    weights[k] = 0.0
    live = [k for k in als if weights[k] > 0]
    if len(live) <= 1:
        # none live: every operator at chance; the one furthest below its chance levels
        best = live[0] if live else min(als, key=lambda k: _chance_ratio(als[k]))
        al = als[best]
        al.weights = {k: float(k == best) for k in als}
        al.parts = dict(als)
        return al
    total = sum(weights[k] for k in live)
    w = {k: weights[k] / total for k in als}
    live.sort(key=lambda k: -w[k])  # the dominant operator first
    dom = als[live[0]]
    starts = [s for k in als for s in als[k].starts]
    n1, n2 = dom.P.shape[1], dom.Q.shape[1]
    if n1 == n2:
        jr = joint_match([als[k].P for k in live], [als[k].Q for k in live], [w[k] for k in live], starts)
        a, pair = jr.assignment, jr.pair_distances
        errors = {k: normalized_error(als[k].P, als[k].Q, result_for(als[k].P, als[k].Q, a)) for k in live}
        Q = dom.Q
    else:
        pa = partial_alignment([PartialTerm(als[k].P, als[k].distances, w[k]) for k in live], starts)
        a, pair, Q = pa.assignment, pa.pair_distances, pa.Q
        errors = dict(zip(live, pa.term_errors))
    res = result_for(dom.P, Q, a, pair_distances=pair)
    error = float(np.sqrt(sum(w[k] * errors[k] ** 2 for k in live)))
    score = float(np.sqrt(sum(w[k] * (errors[k] / als[k].null_error) ** 2 for k in live)))
    return Alignment(dom.inner_product, dom.dimension, dom.P, Q, res, error, score=score, weights=w,
                     parts=dict(als), distances=dom.distances, starts=starts)


def _chance_ratio(al: Alignment) -> float:
    """The larger of score and error / shuffled null (the latter when computed)."""
    r = al.score
    if np.isfinite(al.shuffled_null) and al.shuffled_null > 0:
        r = max(r, al.error / al.shuffled_null)
    return float(r)
