"""Corresponding functions on the two base shapes that guide the dense map (no bpy).

Two sources, each a block of columns (function j on A corresponds to function j on B):

- "motion": core.motion.motion_descriptor over the matched pairs (rotation angles of each
  vertex's patch between matched frames; needs no rig), when both sides move as articulated
  bodies do (median angle >= MIN_MOTION_ANGLE; facial expressions barely turn a patch);
- "rig": the skin weights of corresponding bones (core.rig.RigFunctions), when the caller
  passes them (the add-on does when the two armatures' bones correspond).

Each block is scaled to unit RMS (row norm, area-weighted over A), the same factor on both
sides, then multiplied by its weight in BLOCK_WEIGHTS: in units of the RMS row norm of a
core.guided_map.K_INIT-function spectral embedding (core.guided_map.joint_embeddings).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .collection import Collection
from .errors import ShapeCollError
from .motion import frames_used, motion_descriptor

MIN_MOTION_PAIRS = 3  # fewer matched pairs carry too little motion to guide the map
# Articulated motion turns surface patches: median patch rotation (over vertices and pairs of
# matched frames) measured 0.49-1.31 rad on the bodies, robots, Soldier/Michelle and cat/lion,
# 0.014-0.017 rad on the ICT face expressions (where the motion guide cost 0.0095 -> 0.0099 of
# mean geodesic error). Below this angle on either side the motion block is left out.
MIN_MOTION_ANGLE = 0.1
# Weights measured on the character pairs (session-4 scratch harness over core.pipeline). Motion 3 -> 8 took
# rig-off bone agreement 0.773 -> 0.801 (bodies), 0.786 -> 0.818 (bodies + accessories),
# 0.852 -> 0.872 (Soldier -> Michelle) at a conformal median 0.33 -> 0.45 on the bodies, but
# cost lion -> cat 0.0202 -> 0.0227 (score_p2p; the analogy map 0.0213) and changed nothing on
# X Bot -> Y Bot (0.895 / 0.892). What tells them apart is whether the two base shapes' low
# spectra agree (SPECTRA_AGREE: median |log(lambda_B / lambda_A)| over the first 19 non-zero
# eigenvalues; cat/lion 0.071, X/Y Bot 0.051, bodies 0.27-0.35, Soldier/Michelle 0.46-0.66):
# where they do not, the spectral embedding of one shape does not carry over to the other and
# the motion must weigh more (MOTION_WEIGHTS[agree?]; with core.guided_map's stacked
# positions in the joint space, motion 8 / 10 / 12 gave the bodies 0.794 / 0.802 / 0.811 rig
# off, 0.933 / 0.931 / 0.929 rig on, flipped triangles 2.7-2.9 %). With motion at 8 (before
# the stacked positions), the rig at 3 / 5 / 8 gave 0.900 / 0.918 / 0.931 rig-on on the
# bodies (0.902 / 0.922 / 0.934 with the accessories) at a conformal median 1.09 / 1.25 / 1.42.
BLOCK_WEIGHTS = {"motion": 8.0, "rig": 5.0}
MOTION_WEIGHTS = {True: 3.0, False: 12.0}
SPECTRA_AGREE = 0.15


def spectral_mismatch(evals_A: np.ndarray, evals_B: np.ndarray, n: int = 19) -> float:
    """Median |log(lambda_B / lambda_A)| over the first n non-zero eigenvalues of two base
    shapes (unit area; 0 for equal spectra)."""
    a = np.asarray(evals_A, float)
    b = np.asarray(evals_B, float)
    a, b = a[a > 1e-9 * a.max()][:n], b[b > 1e-9 * b.max()][:n]
    m = min(len(a), len(b))
    return float(np.median(np.abs(np.log(b[:m] / a[:m])))) if m else 0.0


def block_weights(evals_A: np.ndarray, evals_B: np.ndarray) -> dict:
    """BLOCK_WEIGHTS with the motion weight chosen by spectral_mismatch (see above)."""
    return {**BLOCK_WEIGHTS, "motion": MOTION_WEIGHTS[spectral_mismatch(evals_A, evals_B) < SPECTRA_AGREE]}


@dataclass
class Guides:
    """a (n_A, p), b (n_B, p): the guide functions at the vertices of A's and B's base
    shapes, column j of a corresponding to column j of b, scaled and weighted (module
    docstring); blocks: [(name, first column, end column)]; rms: {name: the scale each
    block was divided by}; weights: {name: the weight it was multiplied by}."""

    a: np.ndarray
    b: np.ndarray
    blocks: list = field(default_factory=list)
    rms: dict = field(default_factory=dict)
    weights: dict = field(default_factory=dict)

    @property
    def names(self) -> list[str]:
        return [name for name, _, _ in self.blocks]


def rig_at_base(rig, A: Collection, B: Collection, ia: int, ib: int) -> tuple[np.ndarray, np.ndarray]:
    """(weights on A's base shape's vertices, weights on B's), from RigFunctions given in
    the vertex order of each collection's first shape (core.rig); raises ShapeCollError
    when the counts do not fit."""
    for side, col, w in (("A", A, rig.weights_a), ("B", B, rig.weights_b)):
        if len(w) != col.shapes[0].n_vertices:
            raise ShapeCollError(f"{col.name}: the rig functions of side {side} have {len(w)} rows, "
                                 f"the collection's first shape has {col.shapes[0].n_vertices} vertices")
    return rig.weights_a[A.map_between(ia, 0)], rig.weights_b[B.map_between(ib, 0)]


def _rms(x: np.ndarray, mass: np.ndarray) -> float:
    return float(np.sqrt(np.sum(mass * np.sum(x * x, axis=1)) / max(float(mass.sum()), 1e-300)))


def _same_vertices(col: Collection, b0: int, b1: int) -> bool:
    """Whether shapes b0 and b1 of col have the same faces, the identity intra-map and the
    same welding (core.laplacian.weld_mesh): a motion descriptor at one is the one at the other."""
    from .laplacian import weld_mesh

    m0, m1 = col.shapes[b0], col.shapes[b1]
    if not (m0.same_topology(m1) and np.array_equal(col.map_between(b0, b1), np.arange(m0.n_vertices))):
        return False
    w0, w1 = weld_mesh(m0), weld_mesh(m1)
    return np.array_equal(w0.weld, w1.weld) and np.array_equal(w0.faces, w1.faces)


def cached_motion(col: Collection, shapes, base: int, cache: dict | None, welded=None) -> np.ndarray:
    """core.motion.motion_descriptor(col, shapes, base), reused from `cache` ({}: filled
    here; None: no reuse) when it holds the descriptor of the same shapes at a base with the
    same vertices (_same_vertices): the same numbers bit for bit, computed once for the
    dense map's candidate base pairs (core.dense_base). welded: weld_mesh of the base shape
    when the caller has it (motion_descriptor's)."""
    if cache is None:
        return motion_descriptor(col, shapes, base, welded=welded)
    key = (id(col), tuple(int(s) for s in shapes))
    for b0, d in cache.get(key, []):
        if b0 == base or _same_vertices(col, b0, base):
            return d
    d = motion_descriptor(col, shapes, base, welded=welded)
    cache.setdefault(key, []).append((base, d))
    return d


def _both_motions(A: Collection, B: Collection, use, base_pair, cache: dict | None, welded=(None, None)) -> tuple:
    """((cached_motion, its median) of A, of B) for the pairs `use`: B's in a second thread
    while this one does A's (the quaternion fits' array operations and scipy's sparse products
    release the GIL, so on two free cores the two take about the time of one; the same
    numbers either way). The medians (a partition of 2M angles each) go with them."""
    from .threads import side_by_side

    ia, ib = base_pair

    def one(col, shapes, base, w):
        d = cached_motion(col, shapes, base, cache, w)
        return d, float(np.median(d))

    return side_by_side(lambda: one(A, [a for a, _ in use], ia, welded[0]),
                        lambda: one(B, [b for _, b in use], ib, welded[1]))


def correspondence_guides(A: Collection, B: Collection, pairs, base_pair, mass_A: np.ndarray,
                          rig=None, motion: bool = True, weights: dict | None = None,
                          motion_cache: dict | None = None, welded=(None, None)) -> Guides | None:
    """The guides of the dense map for the matched `pairs` [(a, b)] with base pair
    (ia, ib): the motion block when motion is on, there are at least MIN_MOTION_PAIRS pairs
    and both sides' median patch rotation reaches MIN_MOTION_ANGLE, the rig block when `rig`
    (core.rig.RigFunctions) is given. mass_A (n_A,): area per vertex of A's base shape
    (for the scaling); weights: per block (default BLOCK_WEIGHTS); motion_cache: a dict the
    motion descriptors are reused from (cached_motion; None: computed); welded: (weld_mesh of
    A's base shape, of B's) when the caller has them (the bases' operators'). None when there
    is no block."""
    ia, ib = (int(x) for x in base_pair)
    pairs = [(int(a), int(b)) for a, b in pairs]
    blocks_a, blocks_b, names = [], [], []
    if motion and len(pairs) >= MIN_MOTION_PAIRS:
        use = [pairs[i] for i in frames_used(len(pairs))]
        (ma, med_a), (mb, med_b) = _both_motions(A, B, use, (ia, ib), motion_cache, welded)
        if min(med_a, med_b) >= MIN_MOTION_ANGLE:
            blocks_a.append(ma)
            blocks_b.append(mb)
            names.append("motion")
    if rig is not None and rig.m > 0:
        wa, wb = rig_at_base(rig, A, B, ia, ib)
        blocks_a.append(wa)
        blocks_b.append(wb)
        names.append("rig")
    if not names:
        return None
    weights = dict(BLOCK_WEIGHTS if weights is None else weights)
    out_a, out_b, blocks, rms, used = [], [], [], {}, {}
    start = 0
    for name, xa, xb in zip(names, blocks_a, blocks_b):
        s = _rms(xa, mass_A)
        if not s > 0:
            continue  # a block that is zero on A carries nothing (no motion at all)
        out_a.append(xa * (weights[name] / s))
        out_b.append(xb * (weights[name] / s))
        blocks.append((name, start, start + xa.shape[1]))
        rms[name], used[name] = s, float(weights[name])
        start += xa.shape[1]
    if not blocks:
        return None
    return Guides(np.concatenate(out_a, axis=1), np.concatenate(out_b, axis=1), blocks, rms, used)
