"""Memo of the matching's per-base and per-base-pair work, shared by every match_collections
call given the same SpectralCache (a sweep over initial base pairs; the add-on re-running).

A run from an initial pair visits a few base pairs (a, b); on one pair of collections the
same bases and base pairs recur across the n^2 initial pairs of a sweep (most chains end
at the same few true pairs). What only depends on them is kept here, keyed by content:
- embedding(key, diffs, kind): one collection's distances and classical MDS under one
  base (key: core.matching's shape-difference key (collection key, base, k1, k2));
- align(...): one operator's Procrustes / partial alignment of a base pair before its
  chance level (core.alignment.align_embeddings with nulls=None), keyed by both sides'
  keys, the operator, beta and the base indices; each call gets a copy (the caller's
  round sets null_error, score, weights on it) with the run's own null applied;
- values: the chance levels core.selection.NullCache computes (null_error of one (P, Q),
  shuffled_null_error of one (P, Q)), keyed by the bytes of P and Q and their seed: pure
  functions of those, so a run still takes its null from the first (P, Q) IT sees per
  (operator, d, sizes), as without the memo.
Every value is what the same call computes afresh, so results are the same bit for bit
(tests/test_round_memo.py checks matches, errors and scores with and without).
"""
from __future__ import annotations

import copy

import numpy as np

from .alignment import Alignment, align_embeddings, embedding
from .selection import NullCache
from .shape_difference import ShapeDifferences


class RoundMemo:
    """The memo kept on one SpectralCache (memo_of); see the module docstring."""

    def __init__(self):
        self.embeddings: dict = {}
        self.alignments: dict = {}
        self.values: dict = {}  # NullCache's shared chance levels
        self.stats = {"alignment_hits": 0, "alignment_misses": 0}

    def embedding(self, key, diffs: ShapeDifferences, kind: str):
        k = (key, kind)
        if k not in self.embeddings:
            self.embeddings[k] = embedding(diffs, kind)
        return self.embeddings[k]

    def align(self, key_small, key_large, diffs_small: ShapeDifferences, diffs_large: ShapeDifferences,
              kind: str, beta: float, nulls: NullCache, bases: tuple[int, int]) -> Alignment:
        """align_embeddings(diffs_small, diffs_large, kind, beta, certify=False, nulls=nulls,
        bases=bases), from the memo when this base pair was aligned before."""
        k = (key_small, key_large, kind, float(beta), tuple(int(b) for b in bases))
        raw = self.alignments.get(k)
        if raw is None:
            self.stats["alignment_misses"] += 1
            emb = (self.embedding(key_small, diffs_small, kind), self.embedding(key_large, diffs_large, kind))
            raw = align_embeddings(diffs_small, diffs_large, kind, beta, certify=False, nulls=None, bases=bases,
                                   embeddings=emb)
            self.alignments[k] = raw
        else:
            self.stats["alignment_hits"] += 1
        al = copy.copy(raw)
        al.procrustes = copy.copy(raw.procrustes)
        al.weights, al.parts, al.starts = {}, {}, list(raw.starts)
        al.null_error = nulls.get(kind, al.P, al.Q)
        al.score = al.selection_score().score if np.isfinite(al.null_error) else al.error
        return al


def memo_of(cache) -> RoundMemo:
    """The RoundMemo kept on `cache` (a core.laplacian.SpectralCache), made on first use."""
    memo = cache.__dict__.get("_round_memo")
    if memo is None:
        memo = cache.__dict__["_round_memo"] = RoundMemo()
    return memo


def forget(cache) -> None:
    """Drop the memo of `cache` (its eigenbases and shape differences stay)."""
    cache.__dict__.pop("_round_memo", None)
