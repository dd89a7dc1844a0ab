"""Matching a smaller collection into a larger one (n1 < n2 shapes): which n1 shapes of the
larger collection have partners, and which.

Aligning the two MDS embeddings as in the equal-size case fails here for two reasons:
the larger collection's embedding is centred on all its shapes and its axes are spent on
the shapes without partners too, so the partners' configuration is neither centred nor
spanned by the first d axes; and a wrong subset can align nearly as well as the right one.
What is compared instead is the partners' own configuration: for a candidate assignment
a (n1,) (the shape of the larger collection matched to each shape of the smaller one),

    err(a) = normalized Procrustes error between P (the smaller collection's MDS, d axes,
             unit RMS) and Y(a) = the d-axis MDS of the larger collection's distances
             restricted to the shapes a (in that order), unit RMS,

which does not depend on the shapes left out, on their centring or on their axes; d is
taken from the smaller collection alone (its energy rule; every one of its shapes has a
partner). err is minimised by local search over assignments (replace one matched shape by
an unmatched one, or swap two partners; best move first, batched) from several starts:

- the base-anchored alignment: both embeddings translated so that the base shapes (a true
  pair once the base re-selection has settled) sit at the origin, the larger one with a
  few more axes than d (a Stiefel d_large x d map, written as P padded with zeros), then
  core.procrustes' multi-start rounding;
- the re-centred alignment: the equal-size alignment, then the larger embedding re-centred
  and re-scaled on the shapes matched so far, a few rounds;
- landmark re-embedding: the larger collection embedded by landmark MDS on the matched
  shapes (de Silva & Tenenbaum 2004), re-matched, until the subset repeats.

Measured on cat (10 poses) against lion with 3 poses dropped, for 40 of the 120 drop sets
and 2 true base pairs each (session-3 scratch runs, extrinsic differences;
the 120-set sweep is `benchmarks/bench_matching_goals.py --goals partial`):
the re-centred alignment alone 0.82 mean accuracy, the base-anchored start + local search
0.96; on ICT 20 expressions into 40 (evaluation extra_shapes), 0.26 -> 0.81.

Several embeddings of the same collections (conformal, area, extrinsic) are searched
jointly by a weighted sum of their squared errors (core.joint_procrustes has the
equal-size counterpart).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .embedding import MIN_DIMENSION, energy_dimension
from .procrustes import orthogonal_procrustes, procrustes_match

ANCHOR_EXTRA_AXES = (0, 3)  # extra axes of the larger embedding in the base-anchored starts
RECENTERING_ROUNDS = 5
LANDMARK_ROUNDS = 8
MAX_SWEEPS = 200


@dataclass
class PartialTerm:
    """One embedding's part of the objective: P (d, n1) smaller collection's MDS (unit
    RMS), D2 (n2, n2) squared distances of the larger collection, weight >= 0."""

    P: np.ndarray
    D2: np.ndarray
    weight: float = 1.0

    @property
    def dimension(self) -> int:
        return int(self.P.shape[0])


def unit_rms(X: np.ndarray) -> np.ndarray:
    """(d, n) points scaled to unit RMS norm."""
    rms = np.sqrt((X ** 2).sum() / X.shape[1])
    return X / rms if rms > 0 else X


def smaller_dimension(eigenvalues: np.ndarray, beta: float, max_dim: int) -> int:
    """The smaller collection's energy-rule dimension, at least MIN_DIMENSION, at most n1 - 1
    and max_dim."""
    d = max(MIN_DIMENSION, energy_dimension(eigenvalues, beta))
    return int(max(1, min(d, len(eigenvalues) - 1, max_dim)))


def subset_errors(P: np.ndarray, D2: np.ndarray, idxs: np.ndarray) -> np.ndarray:
    """(M,) err of each candidate assignment idxs (M, n1) (see the module docstring)."""
    d, n1 = P.shape
    S = D2[idxs[:, :, None], idxs[:, None, :]]  # (M, n1, n1)
    S = S - S.mean(axis=1, keepdims=True)
    S = S - S.mean(axis=2, keepdims=True)
    lam, vec = np.linalg.eigh(-0.5 * S)  # ascending
    lam = np.maximum(lam[:, ::-1][:, :d], 0.0)
    Y = vec[:, :, ::-1][:, :, :d] * np.sqrt(lam)[:, None, :]  # (M, n1, d)
    scale = np.sqrt(n1 / np.maximum(lam.sum(axis=1), 1e-300))  # unit RMS
    nuc = np.linalg.svd(np.einsum("dn,mnk->mdk", P, Y), compute_uv=False).sum(axis=1) * scale
    pn = float((P ** 2).sum())
    return np.sqrt(np.maximum(pn + n1 - 2.0 * nuc, 0.0)) / (np.sqrt(pn) + np.sqrt(n1))


def joint_errors(terms: list[PartialTerm], idxs: np.ndarray) -> np.ndarray:
    """(M,) sqrt of the weighted mean of the terms' squared errors."""
    wsum = sum(t.weight for t in terms)
    tot = 0.0
    for t in terms:
        if t.weight > 0:
            tot = tot + t.weight * subset_errors(t.P, t.D2, idxs) ** 2
    return np.sqrt(tot / wsum)


def neighbours(idx: np.ndarray, n2: int) -> np.ndarray:
    """(M, n1) every assignment one move away: one matched shape replaced by an unmatched
    one, or two partners swapped."""
    n1 = len(idx)
    used = np.zeros(n2, bool)
    used[idx] = True
    free = np.flatnonzero(~used)
    out = []
    for i in range(n1):
        t = np.repeat(idx[None], len(free), 0)
        t[:, i] = free
        out.append(t)
    ii, kk = np.triu_indices(n1, 1)
    t = np.repeat(idx[None], len(ii), 0)
    rows = np.arange(len(ii))
    t[rows, ii] = idx[kk]
    t[rows, kk] = idx[ii]
    out.append(t)
    return np.concatenate(out)


def local_search(terms: list[PartialTerm], idx: np.ndarray, n2: int) -> tuple[np.ndarray, float]:
    """Best-move local search on joint_errors from assignment idx (n1,); returns (assignment,
    error)."""
    idx = np.asarray(idx, np.int64)
    best = float(joint_errors(terms, idx[None])[0])
    for _ in range(MAX_SWEEPS):
        cand = neighbours(idx, n2)
        e = joint_errors(terms, cand)
        j = int(np.argmin(e))
        if e[j] >= best - 1e-12:
            break
        idx, best = cand[j], float(e[j])
    return idx, best


def _mds(D2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(coords (n, n) columns by decreasing eigenvalue, eigenvalues) of squared distances."""
    n = D2.shape[0]
    J = np.eye(n) - 1.0 / n
    lam, vec = np.linalg.eigh(-0.5 * J @ D2 @ J)
    order = np.argsort(lam)[::-1]
    lam = np.maximum(lam[order], 0.0)
    return vec[:, order] * np.sqrt(lam), lam


def landmark_embedding(D2: np.ndarray, subset: np.ndarray, d: int) -> np.ndarray:
    """(d, n2) every shape of the larger collection placed by landmark MDS on `subset`: the
    subset's own d-axis MDS (unit RMS over the subset, centred on it) and the others by
    Gower's formula x = -1/2 L# (delta - mean delta)."""
    S = D2[np.ix_(subset, subset)]
    m = len(subset)
    J = np.eye(m) - 1.0 / m
    lam, vec = np.linalg.eigh(-0.5 * J @ S @ J)
    order = np.argsort(lam)[::-1][:d]
    lam, vec = np.maximum(lam[order], 0.0), vec[:, order]
    k = int((lam > 1e-12 * max(lam[0], 1e-300)).sum())
    L = vec[:, :k] / np.sqrt(lam[:k])
    X = np.zeros((D2.shape[0], d))
    X[:, :k] = -0.5 * (D2[:, subset] - S.mean(axis=0)[None, :]) @ L
    rms = np.sqrt((X[subset] ** 2).sum() / m)
    return (X / rms if rms > 0 else X).T


def anchored_start(cs: np.ndarray, cl: np.ndarray, base_s: int, base_l: int, d: int, d_large: int) -> np.ndarray:
    """(n1,) assignment of the base-anchored alignment (module docstring): cs (n1, n1), cl
    (n2, n2) MDS coordinates, base shapes base_s / base_l moved to the origin."""
    P = unit_rms((cs[:, :d] - cs[base_s, :d]).T)
    Q = unit_rms((cl[:, :d_large] - cl[base_l, :d_large]).T)
    if d_large > d:
        P = np.vstack([P, np.zeros((d_large - d, P.shape[1]))])
    return procrustes_match(P, Q, certify=False).assignment


def recentred_start(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """(n1,) assignment of P (d, n1) into Q (d, n2), Q re-centred and re-scaled on the shapes
    matched so far (RECENTERING_ROUNDS at most)."""
    res = procrustes_match(P, Q, certify=False)
    for _ in range(RECENTERING_ROUNDS):
        sub = Q[:, res.assignment]
        c = sub.mean(axis=1, keepdims=True)
        rms = np.sqrt(((sub - c) ** 2).sum() / sub.shape[1])
        new = procrustes_match(P, (Q - c) / (rms if rms > 0 else 1.0), certify=False)
        if np.array_equal(new.assignment, res.assignment):
            break
        res = new
    return res.assignment


def landmark_start(P: np.ndarray, D2: np.ndarray, assignment: np.ndarray) -> np.ndarray:
    """(n1,) re-match P into the landmark embedding of the matched shapes until the subset
    repeats (LANDMARK_ROUNDS at most)."""
    seen = {tuple(assignment)}
    a = assignment
    for _ in range(LANDMARK_ROUNDS):
        a = procrustes_match(P, landmark_embedding(D2, a, P.shape[0]), certify=False).assignment
        if tuple(a) in seen:
            break
        seen.add(tuple(a))
    return a


@dataclass
class PartialAlignment:
    """The answer for one embedding or several: assignment (n1,), P (d, n1) and Q (d, n2) of
    the first term (Q: the larger collection by landmark MDS on the matched shapes, so that
    Q[:, assignment] is their own configuration), R (d, d), error err(assignment) of the
    terms, per-term errors, pair_distances (n1,) (weighted over the terms)."""

    assignment: np.ndarray
    P: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    error: float
    term_errors: list
    pair_distances: np.ndarray


def starts_for(cs: np.ndarray, cl: np.ndarray, D2: np.ndarray, d: int,
               bases: tuple[int, int] | None) -> list[np.ndarray]:
    """The starting assignments of one embedding (module docstring), duplicates removed."""
    n2 = cl.shape[0]
    P = unit_rms(cs[:, :d].T)
    out = []
    if bases is not None:
        for extra in ANCHOR_EXTRA_AXES:
            out.append(anchored_start(cs, cl, bases[0], bases[1], d, min(n2 - 1, d + extra)))
    rc = recentred_start(P, unit_rms(cl[:, :d].T))
    out += [rc, landmark_start(P, D2, rc)]
    uniq, seen = [], set()
    for a in out:
        if tuple(a) not in seen:
            seen.add(tuple(a))
            uniq.append(np.asarray(a, np.int64))
    return uniq


def partial_alignment(terms: list[PartialTerm], starts: list[np.ndarray]) -> PartialAlignment:
    """Local search from every start on the terms' joint error; the best answer."""
    n2 = terms[0].D2.shape[0]
    best = None
    for s in starts:
        a, e = local_search(terms, s, n2)
        if best is None or e < best[1] - 1e-12:
            best = (a, e)
    a, e = best
    term_errors, d2, wsum = [], 0.0, sum(t.weight for t in terms)
    first = None
    for t in terms:
        Q = landmark_embedding(t.D2, a, t.dimension)
        R = orthogonal_procrustes(t.P, Q[:, a])
        res = R @ t.P - Q[:, a]
        term_errors.append(float(np.sqrt((res ** 2).sum()) / (np.linalg.norm(t.P) + np.linalg.norm(Q[:, a]))))
        d2 = d2 + (t.weight / wsum if wsum > 0 else 1.0) * (res ** 2).sum(0)
        if first is None:
            first = (Q, R)
    return PartialAlignment(a, terms[0].P, first[0], first[1], float(e), term_errors, np.sqrt(d2))
