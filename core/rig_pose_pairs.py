"""The collection path on rig poses generated identically on two characters (issue 14), no bpy.

A (source) and B (target) are collections whose shape i is the same generated pose of each
character's rig (shape 0: the rest pose; core.rig_pose_generator decides the poses, the
add-on's rig_poses module samples them). The pairing is known: shape i of A is shape i of B.
`run_rig_pose_pairs`:

1. matches the two collections in one round from the rest pair (the rest poses correspond:
   no base re-selection, no PM-SDP certificate; the pairing is known, the matching is the
   check that the two shape spaces agree: `matches_identity`). Each extra base pair costs
   an eigenbasis per side, the certificate 15-120 s at 11-13 shapes whatever the mesh size;
2. aligns the two shape spaces on the known pairing (orthogonal Procrustes of the matching's
   embeddings, identity assignment): `identity_alignment_error`, compared with the
   matching's own (lower or equal: the matching's search missed the known pairing; higher:
   the shape spaces disagree);
3. builds the dense map on the known pairing (core.given_matching) with the rest poses as
   base pair, guided by the generated poses' motion and, when given, the rig's skin weights
   (core.correspondence's guided map). With those guides the base pair hardly matters
   (embedded bodies, rig-guided: bone agreement 0.907-0.914 from the rest pose and four
   generated ones); without them (core.correspondence guides="off") the analogy map does
   depend on it (0.23 from the T-pose rest, 0.70-0.72 from most generated poses).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .collection import Collection
from .correspondence import correspond
from .embedding import distance_matrix
from .errors import ShapeCollError
from .given_matching import given_match, is_identity
from .laplacian import SpectralCache
from .procrustes import orthogonal_procrustes
from .settings import MethodSettings


@dataclass
class RigPosePairsResult:
    """match: the automatic MatchResult; used_match: the one the dense map was built on (the
    known pairing, base pair `base_pair`); correspondence: CorrespondenceResult (base_map:
    B -> A); matches_identity: whether the matching paired every pose with itself; pairing:
    "matching" (it did) or "given" (it did not: the known pairing was used regardless);
    identity_alignment_error: the normalized alignment error of the two shape spaces on the
    known pairing; spread: how far apart the poses are in A's shape space {"inner_product",
    "dimension", "min_over_median_distance"}; timings_s."""

    match: object
    used_match: object
    correspondence: object
    matches_identity: bool
    pairing: str
    spread: dict = field(default_factory=dict)
    timings_s: dict = field(default_factory=dict)
    identity_alignment_error: float = float("nan")
    base_pair: tuple = (0, 0)

    @property
    def base_map(self):
        return self.correspondence.base_map


def shape_space_spread(diffs, inner_product: str) -> dict:
    """{"inner_product", "min_over_median_distance"}: the smallest distance between two
    shapes of a collection over the median one, in the shape space of `inner_product`
    ("area"/"conformal"; "extrinsic" when its differences were computed): near 0 means two
    poses the matching can hardly tell apart."""
    kind = inner_product if inner_product in ("area", "conformal", "extrinsic") else "conformal"
    if kind == "extrinsic":
        from .extrinsic_difference import extrinsic_distance_matrix

        if diffs.extrinsic is None:
            kind = "conformal"
        else:
            D = extrinsic_distance_matrix(diffs.extrinsic)
    if kind != "extrinsic":
        D = distance_matrix(diffs.conformal if kind == "conformal" else diffs.area, kind)
    off = D[np.triu_indices(len(D), 1)]
    med = float(np.median(off))
    return {"inner_product": kind, "min_over_median_distance": float(off.min() / med) if med > 0 else 0.0}


def identity_alignment(match, beta: float) -> tuple[float, np.ndarray]:
    """(normalized alignment error, (n,) per-pair distances) of the two shape spaces of
    `match` (its inner product, its embeddings w.r.t. its base pair) aligned on the identity
    pairing (equal collection sizes)."""
    from .matching import align_embeddings

    kind = match.inner_product if match.inner_product in ("area", "conformal", "extrinsic") else "conformal"
    al = align_embeddings(match.differences_a, match.differences_b, kind, beta, certify=False)
    R = orthogonal_procrustes(al.P, al.Q)
    res = R @ al.P - al.Q
    err = float(np.linalg.norm(res) / (np.linalg.norm(al.P) + np.linalg.norm(al.Q)))
    return err, np.linalg.norm(res, axis=0)


def run_rig_pose_pairs(A: Collection, B: Collection, settings: MethodSettings | None = None, *,
                       cache: SpectralCache | None = None, progress=None, rig=None,
                       method: str = "deblurred") -> RigPosePairsResult:
    """Check the pairing with the matching, build the dense map on the known pairing (module
    docstring). rig: core.rig.RigFunctions (skin weights of corresponding bones) for the
    guided map, or None. Raises ShapeCollError when the sizes differ or there are fewer than
    2 generated poses."""
    from .proxy import match_with_proxies

    if len(A) != len(B):
        raise ShapeCollError(f"{A.name} / {B.name}: rig poses must come in the same number on both sides "
                             f"({len(A)} and {len(B)})")
    if len(A) < 3:
        raise ShapeCollError(f"{A.name} / {B.name}: rig poses need the rest pose and at least 2 generated poses")
    settings = settings or MethodSettings()
    cache = cache or SpectralCache(settings.laplacian)
    t = {}
    t0 = time.perf_counter()
    match = match_with_proxies(A, B, settings, cache=cache, progress=progress, initial_base=(0, 0), certify=False,
                              reselect=False)
    match.timings_s.setdefault("certificate", 0.0)  # not solved (module docstring)
    identity = is_identity(match.matches)
    err, dist = identity_alignment(match, settings.beta)
    used = given_match(A, B, [(i, i) for i in range(len(A))], (0, 0), settings, cache=cache, progress=progress,
                       template=match)
    used.pair_distances = [float(x) for x in dist]
    used.alignment_error = err
    t["matching"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    corr = correspond(A, B, used, settings, cache=cache, progress=progress, method=method, rig=rig)
    t["correspondence"] = time.perf_counter() - t0
    spread = {"dimension": int(match.dimension), **shape_space_spread(match.differences_a, match.inner_product)}
    t["total"] = sum(t.values())
    return RigPosePairsResult(match, used, corr, identity, "matching" if identity else "given", spread, t, err, (0, 0))
