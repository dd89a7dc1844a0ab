"""How much each shape-difference operator is trusted: a score that compares like with like.

The normalized alignment error e = ||R P - Q X|| / (||P|| + ||Q X||) of two embeddings does
not compare across operators as it is: it falls as the embedding dimension d grows (more
rotations to fit with) and depends on how the embedding's variance is spread over its axes.
The conformal embedding of independently remeshed shapes sits at d = 3 where even unrelated
point clouds align with e ~ 0.25, while the area and extrinsic ones sit at d = 6-9 where
unrelated clouds give e ~ 0.35-0.40 (`python -m evaluation auto_rule` prints both).

So each candidate's error is calibrated against chance: the error the same Procrustes
matching reaches between the same P and clouds that have nothing to do with it,

    null = mean over NULL_DRAWS seeded draws of e(P, G),   G = Gaussian points with Q's
           number of points and Q's spread along each of its d axes (unit RMS, as Q),
    score = e / null                                         (lower is better; ~1 = chance)

and each operator gets the weight snr_weight(score) in the combined alignment
(core.alignment.combine_alignments): 0 at or above chance, large far below it. The null is
computed with the multi-start rounding of core.procrustes (the method's own search,
without the certificate), once per (operator, d, sizes) within a matching run (the
embeddings of one collection under another base shape have nearly the same spread;
recomputing it per round would double the alignment time for a change in the third digit).

The marginal gate (MARGINAL_GATE). The Gaussian cloud has Q's RMS per axis but none of its
outliers. Where an embedding's variance sits in one or two outlying shapes, a WRONG matching
that only pairs the outliers aligns far below that chance level: the conformal differences
of the point-cloud Laplacians of multi-piece characters (Soldier -> Michelle, 12 frames:
Michelle's frame 6 at Frobenius distance 600-900 from the others, 95-99.9 % of the MDS energy
on one axis) align at score 0.37-0.6 with 0-3 of 12 right, while under the true matching
they sit at 1.25-1.76 times the chance level; conformal then outweighed the extrinsic
operator (10/12 right) and auto gave 6/12. So an operator with a positive weight is also
compared with the error the multi-start rounding (SHUFFLED_RANDOM_STARTS random rotations)
reaches against Q with each axis's coordinates shuffled among its points (shuffled_null_error: every coordinate distribution kept,
outliers included; only which point is which is lost). An operator whose error is not below
MARGINAL_GATE x that level gets no say: its fit is what the marginals alone give. Measured
e / shuffled null, at each of 18 base pairs: Soldier -> Michelle conformal 0.88-1.00, area
0.78-0.94, extrinsic 0.58-0.60; a 10-expression ICT draw as given (evaluation.sbc14 n = 10,
draw 1, jawOpen holding 94-98 % of every operator's energy; conformal is the operator that
matches it 10/10) conformal 0.70-0.75 at 12 of 13 base pairs, extrinsic 0.41-0.47. 0.85 lies
between; it is about two draw-to-draw standard deviations of that null below it (the draws
spread by 3-8 % on cat/lion). The shuffled null is computed per alignment (never shared
between base pairs: under another base the same collection can lose its outlier) and only
for operators that have a positive weight.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .procrustes import multistart_procrustes, normalized_error, procrustes_match

NULL_DRAWS = 4


@dataclass
class SelectionScore:
    """One candidate's numbers: its alignment error, the chance error at its dimension and
    sizes (null_error) and score = alignment_error / null_error."""

    alignment_error: float
    null_error: float
    dimension: int
    shuffled_null_error: float = float("nan")  # the marginal gate's chance level (NaN: not computed)

    @property
    def score(self) -> float:
        return float(self.alignment_error / self.null_error) if self.null_error > 0 else float("inf")

    def to_json(self) -> dict:
        def f(x):
            x = float(x)
            return round(x, 6) if np.isfinite(x) else None

        return {"alignment_error": f(self.alignment_error), "null_error": f(self.null_error),
                "score": f(self.score), "dimension": int(self.dimension),
                "shuffled_null_error": f(self.shuffled_null_error), "gated": bool(self.gated)}

    @property
    def gated(self) -> bool:
        """True when the marginal gate takes this operator's say away (module docstring)."""
        return bool(gated(self.alignment_error, self.shuffled_null_error))


def null_error(P: np.ndarray, Q: np.ndarray, draws: int = NULL_DRAWS, seed: int = 0) -> float:
    """Mean normalized error of matching P (d, n1) to `draws` seeded Gaussian clouds of Q's
    size (d, n2) with Q's RMS along each axis, rescaled to Q's overall RMS (the chance level
    of the alignment at this d and these sizes)."""
    rng = np.random.default_rng(seed)
    spread = np.sqrt((Q ** 2).mean(axis=1, keepdims=True))
    target_rms = np.sqrt((Q ** 2).sum() / Q.shape[1])
    out = []
    for _ in range(int(draws)):
        G = rng.normal(size=Q.shape) * spread
        G -= G.mean(axis=1, keepdims=True)
        rms = np.sqrt((G ** 2).sum() / G.shape[1])
        G *= target_rms / rms if rms > 0 else 1.0
        r = procrustes_match(P, G, certify=False)
        out.append(normalized_error(P, G, r))
    return float(np.mean(out))


# random rotations of the shuffled null's multi-start (every sign flip and the signature start
# as well): 16 instead of the method's 64 gave the same null within 0.7 % (never lower) on 15
# Soldier / Michelle embeddings, in 58 % of the time
SHUFFLED_RANDOM_STARTS = 16
MARGINAL_GATE = 0.85  # an operator needs error < MARGINAL_GATE x shuffled_null_error for a say (module docstring)


def shuffled_null_error(P: np.ndarray, Q: np.ndarray, draws: int = NULL_DRAWS, seed: int = 0) -> float:
    """Mean normalized error of matching P (d, n1) to `draws` seeded copies of Q (d, n2)
    whose every axis (row) has its coordinates shuffled among the points on its own: the
    chance level of an alignment for clouds with exactly Q's coordinate distributions
    (outliers included; module docstring)."""
    rng = np.random.default_rng(seed)
    Q = np.asarray(Q, float)
    out = []
    for _ in range(int(draws)):
        G = np.stack([row[rng.permutation(Q.shape[1])] for row in Q])
        obj, _, a = multistart_procrustes(P, G, n_random=SHUFFLED_RANDOM_STARTS)
        out.append(float(np.sqrt(max(obj, 0.0)) / (np.linalg.norm(P) + np.linalg.norm(G[:, a]))))
    return float(np.mean(out))


class NullCache:
    """null_error per (operator, d, n1, n2), computed the first time it is asked for (seeded
    with `seed` and the key, so a run is reproducible). shared: a dict kept across runs
    (core.round_memo) where each computed null is also kept by the content of its (P, Q)
    and its seed; a run still takes its null from the first (P, Q) it asks with."""

    def __init__(self, seed: int = 0, shared: dict | None = None):
        self.seed = int(seed)
        self._values: dict = {}
        self._shared = {} if shared is None else shared

    def _pure(self, fn, P: np.ndarray, Q: np.ndarray, seed: int) -> float:
        """fn(P, Q, seed=seed), from `shared` when computed before on the same content."""
        key = (fn.__name__, P.shape, Q.shape, np.ascontiguousarray(P, float).tobytes(),
               np.ascontiguousarray(Q, float).tobytes(), int(seed))
        if key not in self._shared:
            self._shared[key] = fn(P, Q, seed=seed)
        return self._shared[key]

    def get(self, kind: str, P: np.ndarray, Q: np.ndarray) -> float:
        d, n1 = P.shape
        n2 = Q.shape[1]
        key = (kind, d, n1, n2)
        if key not in self._values:
            self._values[key] = self._pure(null_error, P, Q, int(np.random.SeedSequence([self.seed, d, n1, n2])
                                                                 .generate_state(1)[0]))
        return self._values[key]

    def shuffled(self, kind: str, P: np.ndarray, Q: np.ndarray) -> float:
        """shuffled_null_error of this very (P, Q) (cached by content; seeded as `get`)."""
        d, n1 = P.shape
        n2 = Q.shape[1]
        key = ("shuffled", kind, np.ascontiguousarray(P, float).tobytes(), np.ascontiguousarray(Q, float).tobytes())
        if key not in self._values:
            self._values[key] = self._pure(shuffled_null_error, P, Q,
                                           int(np.random.SeedSequence([self.seed, d, n1, n2, 1]).generate_state(1)[0]))
        return self._values[key]


def gated(error: float, shuffled_null: float) -> bool:
    """error not below MARGINAL_GATE x the shuffled null (False when that null is not computed,
    or 0: 2 shapes align exactly whatever the cloud, an undetermined matching)."""
    return bool(np.isfinite(shuffled_null) and shuffled_null > 0 and error >= MARGINAL_GATE * shuffled_null)


SNR_POWER = 2  # exponent of snr_weight (see snr_weight for what larger ones did)


def snr_weight(score: float) -> float:
    """The say an operator gets in the combined alignment: ((1 - s) / s)^SNR_POWER for
    score s = error / null below 1 (how far below chance it aligns, over how far it misses),
    0 at or above chance. s = 0.16 -> 27.6, 0.3 -> 5.4, 0.7 -> 0.18, 0.9 -> 0.012.

    Measured against larger exponents (issue 13, session 2): on the independently remeshed
    ICT faces with 20 expressions the area operator (score ~0.27) prefers a wrong swap of two
    nearly still expressions (mouthRollUpper / mouthFrown_R) by 10 % of its error while the
    extrinsic one (~0.16) prefers the truth by 2 %: a 30-pair sample of initial base pairs
    came out all right for 2/30 with exponent 2, 1/30 with 4, 28/30 with 5, 30/30 with 6
    and 8. But with 4 and above a 10-expression ICT draw as given (evaluation.sbc14 n = 10,
    draw 1; tests/test_matching.py) drops from 10/10 to 7/10: there the extrinsic operator
    aligns a wrong matching at score 0.066 and only conformal's say (score 0.29) walks the
    base re-selection away from it. Capping area's weight at conformal's (area is trusted no
    more than the other intrinsic operator) fails the same draw. No exponent of this score
    alone satisfies both, so 2 stays. The swap was the k2 -> inf limit's: on shapes meshed
    unlike their base it measured the remeshing (core.shape_difference.finite_k2 now gives
    them a finite functional map, and the remeshed 20-expression set is matched right)."""
    s = float(score)
    if not np.isfinite(s) or s >= 1.0:
        return 0.0
    return float(((1.0 - s) / max(s, 1e-9)) ** SNR_POWER)
