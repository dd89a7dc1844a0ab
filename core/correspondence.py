"""Dense correspondence after matching (METHOD.md steps 7-8) and maps between any shapes.

correspond(A, B, match) turns a MatchResult into
1. the functional inter-map C between the base shapes (core.intermap): the normalized
   shape-analogy system with the Laplacian regularizer over every matched pair, solved at
   the largest leading basis size whose minimiser still maps constants to constants
   (see intermap.multisize_functional_map), refined by spectral ICP at that size until the
   largest change of C is below 1e-10 (capped), then upsampled by ZoomOut to k1;
2. the vertex-to-point map from B's base shape to A's base shape (core.pointmap):
   "nearest" (spectral nearest neighbours of Phi_B among the rows of Phi_A C^T,
   core.intermap.pointwise_map) or "deblurred" (Ezuz & Ben-Chen 2017 deblurring, after
   DENOISE_ROUNDS denoising rounds of core.pointmap, default none),
   optionally refined by Reversible Harmonic Maps (settings.refine == "rhm", core.rhm); with
   guides="auto" but no guide (small motion: faces), the deblurring reads the matched poses'
   displacements beside the spectral embedding (core.pose_displacement);
3. maps between any shape j of B and any shape i of A by composition with the
   intra-maps (map_between).
When guides are available (core.guides: the motion descriptor over the matched pairs, and
the skin weights of corresponding bones when `rig` is given), steps 1-2 are the guided map
of core.guided_map (run by core.guided_base) instead: C from the guides' coefficients with
the Laplacian term, ZoomOut read in the joint space of the spectral embedding and the
guides, B's matched poses moved onto A's through ZoomOut's map (core.pose_alignment) so that
both characters' stacked poses join that space, the pointwise map read there, one smoothing
step over B in A's stacked poses, with the rig each bone's region carried by an affine map
(core.bone_warp), and pieces of B mapped in mirror image mapped again; matched pairs the map
does not confirm stop guiding it and it is built again (CHECK_ROUNDS; guides="off" keeps the
analogy map).
With base="auto" (the pipeline's) the map is built on several matched pairs and the one
under which the matched poses fit best is kept (core.dense_base).
Convention: C maps functions on A's base to functions on B's base; maps go from B's
vertices to points on A (triangle of A's original faces + barycentric coordinates).
"""
from __future__ import annotations

import time

import numpy as np

from . import intermap
from .collection import Collection
from .correspondence_result import CorrespondenceResult
from .errors import ShapeCollError
from .laplacian import SpectralCache
from .mesh import Mesh
from .pointmap import (PointMap, denoised_map, nearest_corner, nearest_pointmap,
                       precise_map, used_vertices, vertex_mass)
from .progress import INTERMAP, POINTMAP, report
from .settings import MethodSettings

ICP_TOL = 1e-10
ICP_MAX_ITER = 50
ZOOMOUT_STEP = 5
DENOISE_ROUNDS = 0  # with core.intermap.pointwise_map's query the denoising rounds hurt (cat/lion 0.0229 with 0,
# 0.0250 with 10; ICT 0.0096 / 0.0107): the default map deblurs ZoomOut's C directly (core.pointmap.denoised_map)
SAMPLES = 6000  # target vertices used by ICP and the denoising rounds (3000 lost 0.006 on the ICT faces)
# After the guided map, the matched pairs it does not confirm stop guiding it and it is built
# again (core.pose_alignment.consistent_pairs), at most once per entry; True: also pair up the
# shapes left unpaired by their mutual best fit. Soldier -> Michelle rig off: 0.707 (no check),
# 0.790 (one round, dropping only), 0.826 (these two rounds).
CHECK_ROUNDS = (False, True)
ZOOMOUT_SAMPLES = 10000  # target vertices ZoomOut fits C on (ICT, 9409: all; 6000 of them lost 0.0001-0.0013)


def check_match(A: Collection, B: Collection, match) -> None:
    """Raise ShapeCollError when `match` cannot seed a correspondence for A and B."""
    if match is None:
        raise ShapeCollError(f"{A.name} / {B.name}: no matching result (the matching failed)")
    matches = list(getattr(match, "matches", None) or [])
    if not matches:
        raise ShapeCollError(f"{A.name} / {B.name}: the matching produced no matched pairs")
    ia, ib = (int(x) for x in match.base_pair)
    if not (0 <= ia < len(A) and 0 <= ib < len(B)):
        raise ShapeCollError(f"{A.name} / {B.name}: base pair {(ia, ib)} is out of range "
                             f"for {len(A)} x {len(B)} shapes (was the matching run on these collections?)")
    for a, b in matches:
        if not (0 <= a < len(A) and 0 <= b < len(B)):
            raise ShapeCollError(f"{A.name} / {B.name}: matched pair {(a, b)} is out of range")
    for side, col, d, base in (("A", A, match.differences_a, ia), ("B", B, match.differences_b, ib)):
        if d is None:
            raise ShapeCollError(f"{col.name}: the matching result has no shape differences for collection {side}")
        if d.base != base:
            raise ShapeCollError(f"{col.name}: shape differences are w.r.t. shape {d.base}, the base pair says {base}")
        if len(d.area) != len(col) or len(d.conformal) != len(col):
            raise ShapeCollError(f"{col.name}: {len(d.area)} shape differences for {len(col)} shapes")
        if d.basis.eigenvectors.shape[0] != d.basis.operator.n_welded or \
                d.basis.operator.weld.shape[0] != col.shapes[base].n_vertices:
            raise ShapeCollError(f"{col.name}: the base basis does not belong to shape {base}")
        for a, b in matches:
            i = a if side == "A" else b
            if not (np.isfinite(d.area[i]).all() and np.isfinite(d.conformal[i]).all()):
                raise ShapeCollError(f"{col.name}: shape {col.shapes[i].name} has non-finite shape differences "
                                     "(the matching failed)")


def matched_base(A: Collection, B: Collection, match, settings: MethodSettings, cache: SpectralCache,
                 progress=None):
    """`match` itself when its base pair is one of its matched pairs; otherwise a shallow copy
    re-based on the matched pair with the smallest distance after alignment (METHOD.md step
    6), with shape differences recomputed w.r.t. it (the inter-map relates two shapes
    that correspond, so its base pair must be a matched pair)."""
    pairs = [tuple(int(x) for x in p) for p in match.matches]
    if tuple(int(x) for x in match.base_pair) in pairs:
        return match
    from .dense_base import rebased

    dist = list(getattr(match, "pair_distances", []) or [])
    best = pairs[int(np.argmin(dist))] if len(dist) == len(pairs) else pairs[0]
    return rebased(A, B, match, best, settings, cache, progress)


def sample_rows(n: int, seed: int = 0, n_samples: int = SAMPLES) -> np.ndarray:
    """Sorted seeded random subset of min(n, n_samples) of range(n): the target vertices the
    iterative refinements (ICP, ZoomOut, denoising rounds) fit C on; every vertex gets mapped
    at the end."""
    if n <= n_samples:
        return np.arange(n)
    return np.sort(np.random.default_rng(seed).choice(n, n_samples, replace=False))


def base_intermap(match, settings: MethodSettings, mesh_A: Mesh, regularizer: bool = True, progress=None):
    """(C, info) with C (k1, k1) after the multi-size solve, spectral ICP and ZoomOut, and
    info {solve_size, constant_fidelity, icp_iterations, icp_change, energy, timings_s, phiA,
    phiB, massB}. mesh_A: A's base mesh (its triangle-used vertices are the allowed images)."""
    da, db = match.differences_a, match.differences_b
    k1 = int(min(settings.k1, da.basis.k, db.basis.k))
    pairs = list(match.matches)
    area_A = [da.area[a] for a, _ in pairs]
    area_B = [db.area[b] for _, b in pairs]
    conf_A = [da.conformal[a] for a, _ in pairs]
    conf_B = [db.conformal[b] for _, b in pairs]
    lamA, lamB = da.basis.eigenvalues[:k1], db.basis.eigenvalues[:k1]
    cA = intermap.constant_coefficients(da.basis.eigenvectors[:, :k1], da.basis.operator.mass)
    cB = intermap.constant_coefficients(db.basis.eigenvectors[:, :k1], db.basis.operator.mass)
    t = {}
    t0 = time.perf_counter()
    report(progress, INTERMAP, 0.0)
    C, ks, e, fid = intermap.multisize_functional_map(
        [x[:k1, :k1] for x in area_A], [x[:k1, :k1] for x in area_B],
        [x[:k1, :k1] for x in conf_A], [x[:k1, :k1] for x in conf_B], lamA, lamB, cA, cB,
        alpha=settings.alpha, regularizer=regularizer, k_max=k1, seed=settings.seed)
    t["intermap_solve"] = time.perf_counter() - t0
    report(progress, INTERMAP, 0.3)
    phiA = da.basis.on_vertices()[:, :k1]
    phiB = db.basis.on_vertices()[:, :k1]
    massB = vertex_mass(db.basis)
    t0 = time.perf_counter()
    cand = used_vertices(mesh_A)
    sub = sample_rows(len(phiB), settings.seed)
    C, _, it, change = intermap.spectral_icp(C, phiA[:, :ks], phiB[sub, :ks], massB[sub] / massB[sub].sum(),
                                             tol=ICP_TOL, max_iter=ICP_MAX_ITER, candidates_A=cand)
    t["icp"] = time.perf_counter() - t0
    report(progress, INTERMAP, 0.6)
    t0 = time.perf_counter()
    sub = sample_rows(len(phiB), settings.seed, ZOOMOUT_SAMPLES)
    C, _ = intermap.zoomout(C, phiA, phiB[sub], massB[sub] / massB[sub].sum(), k1, ZOOMOUT_STEP, candidates_A=cand)
    t["zoomout"] = time.perf_counter() - t0
    report(progress, INTERMAP, 1.0)
    return C, {"solve_size": ks, "constant_fidelity": fid, "icp_iterations": it, "icp_change": change,
               "energy": e, "timings_s": t, "phiA": phiA, "phiB": phiB, "massB": massB}


def correspond(A: Collection, B: Collection, match, settings: MethodSettings | None = None, *,
               cache: SpectralCache | None = None, progress=None, pairs: str = "base",
               method: str = "deblurred", regularizer: bool = True,
               denoise_rounds: int = DENOISE_ROUNDS, rig=None, guides: str = "auto",
               base: str = "matched", on_base_pair=None) -> CorrespondenceResult:
    """Dense correspondence from a MatchResult (module docstring).

    pairs: "base" (one map, base pair) or "all" (also one map per matched pair, composed
    through the base pair); method: "deblurred" or "nearest"; regularizer=False drops the
    Laplacian term (the SBC14 energy). settings.refine == "rhm" refines the base map with
    Reversible Harmonic Maps (core.rhm). rig: core.rig.RigFunctions of A and B (skin weights
    of corresponding bones, rows in each collection's first shape's vertex order) or None;
    guides: "auto" (the guided map when there are guides: motion over >= 3 matched pairs,
    or the rig) or "off" (the analogy map). base: "matched" (the map on the matching's base
    pair, or the closest matched pair when that is not one) or "auto" (the dense map's own
    base pair, core.dense_base: maps on several matched pairs, the one under which the
    matched poses fit best kept; the result's dense_base_pair and dense_base_scores say
    which and why); on_base_pair(pair) is then called once with that pair, before its map
    is built when no other pair is tried (core.dense_base.own_base). Raises ShapeCollError
    on a failed/foreign match.
    """
    if base not in ("matched", "auto"):
        raise ValueError(f"base must be 'matched' or 'auto', not {base!r}")
    kw = dict(cache=cache, progress=progress, pairs=pairs, method=method, regularizer=regularizer,
              denoise_rounds=denoise_rounds, rig=rig, guides=guides)
    if base == "matched":
        res = _correspond(A, B, match, settings, **kw)
        res.dense_base_pair = res.base_pair
        return res
    from .dense_base import own_base

    check_match(A, B, match)
    settings = settings or MethodSettings()
    t_all = time.perf_counter()
    kw["cache"] = kw["cache"] or SpectralCache(settings.laplacian)
    motion_cache: dict = {}
    res = own_base(A, B, match, settings, kw["cache"],
                   lambda m: _correspond(A, B, m, settings, **{**kw, "pairs": "base"}, motion_cache=motion_cache),
                   on_base_pair=on_base_pair)
    if pairs == "all":
        t0 = time.perf_counter()
        ia, ib = res.base_pair
        res.maps += [map_between(A, B, res, a, b) for a, b in match.matches if (a, b) != (ia, ib)]
        res.timings_s["compose"] = time.perf_counter() - t0
    res.timings_s["total"] = time.perf_counter() - t_all
    return res


def _correspond(A: Collection, B: Collection, match, settings: MethodSettings | None = None, *,
                cache: SpectralCache | None = None, progress=None, pairs: str = "base",
                method: str = "deblurred", regularizer: bool = True,
                denoise_rounds: int = DENOISE_ROUNDS, rig=None, guides: str = "auto",
                motion_cache: dict | None = None) -> CorrespondenceResult:
    """correspond(..., base="matched"); motion_cache: core.guides.cached_motion's (the
    candidate base pairs of core.dense_base share one)."""
    settings = settings or MethodSettings()
    if pairs not in ("base", "all"):
        raise ValueError(f"pairs must be 'base' or 'all', not {pairs!r}")
    if method not in ("deblurred", "nearest"):
        raise ValueError(f"method must be 'deblurred' or 'nearest', not {method!r}")
    if settings.refine not in (None, "rhm"):
        raise ValueError(f"refine must be None or 'rhm', not {settings.refine!r}")
    if guides not in ("auto", "off"):
        raise ValueError(f"guides must be 'auto' or 'off', not {guides!r}")
    check_match(A, B, match)
    match0 = match
    cache = cache or SpectralCache(settings.laplacian)
    t_all = time.perf_counter()
    stats0 = dict(cache.stats)
    match = matched_base(A, B, match, settings, cache, progress)
    t_rebase = time.perf_counter() - t_all
    ia, ib = (int(x) for x in match.base_pair)
    mA, mB = A.shapes[ia], B.shapes[ib]
    g, t_guides = None, 0.0
    if guides == "auto":
        from .guides import block_weights, correspondence_guides

        t0 = time.perf_counter()
        da, db = match.differences_a, match.differences_b
        weights = block_weights(da.basis.eigenvalues, db.basis.eigenvalues)
        guide_pairs = [tuple(int(x) for x in p) for p in match.matches]
        g = correspondence_guides(A, B, guide_pairs, (ia, ib), vertex_mass(da.basis), rig, weights=weights,
                                  motion_cache=motion_cache, welded=(da.basis.operator.welded, db.basis.operator.welded))
        t_guides = time.perf_counter() - t0
    if g is not None:
        from .guided_base import guided_base_map
        from .pose_alignment import consistent_pairs

        C, pm, timings = guided_base_map(A, B, match, settings, g, method, progress, guide_pairs)
        # the pairs the map confirms guide it (a wrongly matched pair's motion and pose mislead it)
        for repair in CHECK_ROUNDS:
            t0 = time.perf_counter()
            rows = sample_rows(mB.n_vertices, settings.seed)
            kept = consistent_pairs(A, B, guide_pairs, (ia, ib), rows, (pm.triangles[rows], pm.barycentric[rows]),
                                    repair=repair)
            g2 = None
            if kept != guide_pairs:
                g2 = correspondence_guides(A, B, kept, (ia, ib), vertex_mass(match.differences_a.basis), rig,
                                           weights=weights, motion_cache=motion_cache,
                                           welded=(da.basis.operator.welded, db.basis.operator.welded))
            t_guides += time.perf_counter() - t0
            if g2 is None:
                break
            g, guide_pairs = g2, kept
            C, pm, again = guided_base_map(A, B, match, settings, g, method, progress, kept)
            timings = {k: timings.get(k, 0.0) + again.get(k, 0.0) for k in set(timings) | set(again)}
        info = {"solve_size": C.shape[0], "constant_fidelity": {}, "icp_iterations": 0, "icp_change": 0.0}
    else:
        C, info = base_intermap(match, settings, mA, regularizer, progress)
        timings = dict(info["timings_s"])
        phiA, phiB, massB = info["phiA"], info["phiB"], info["massB"]
        t0 = time.perf_counter()
        report(progress, POINTMAP, 0.0)
        pm = None
        if method == "nearest":
            pm = nearest_pointmap(mA, phiA, phiB, C, ia, ib)
        elif denoise_rounds == 0 and guides == "auto":  # no guides (small motion): core.pose_displacement
            from .pose_displacement import displaced_map

            pm = displaced_map(A, B, match.matches, (ia, ib), C, phiA, phiB, vertex_mass(match.differences_a.basis),
                               massB, sample_rows(len(phiB), settings.seed))
        if pm is None:
            da, db = match.differences_a, match.differences_b
            k1 = C.shape[0]
            pm, C = denoised_map(mA, phiA, phiB, massB, C, da.basis.eigenvalues[:k1], db.basis.eigenvalues[:k1],
                                 rounds=denoise_rounds, source_index=ia, target_index=ib,
                                 samples=sample_rows(len(phiB), settings.seed))
        timings["pointmap"] = time.perf_counter() - t0
        report(progress, POINTMAP, 1.0)
    timings["guides"] = t_guides
    timings["intermap"] = t_guides + timings["intermap_solve"] + timings["icp"] + timings["zoomout"]
    if match is not match0:  # re-based on a matched pair: its shape differences were computed here
        timings["shape_differences"] = t_rebase
        timings.update(cache.built_since(stats0))
    if settings.refine == "rhm":
        t0 = time.perf_counter()
        pm = refine_with_rhm(mA, mB, pm, cache, settings, progress, ia, ib)
        timings["rhm"] = time.perf_counter() - t0
    maps = [pm]
    res = CorrespondenceResult(C, maps, {}, timings, (ia, ib), method, info["solve_size"],
                               info["constant_fidelity"], info["icp_iterations"], info["icp_change"],
                               settings.refine, regularizer, used_rig=bool(g is not None and "rig" in g.names),
                               guides=[] if g is None else g.names, guide_weights={} if g is None else g.weights,
                               guide_pairs=[] if g is None else guide_pairs)
    if pairs == "all":
        t0 = time.perf_counter()
        for a, b in match.matches:
            if (a, b) != (ia, ib):
                maps.append(map_between(A, B, res, a, b))
        timings["compose"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    res.distortion = map_distortion_summary(mA, mB, pm)
    timings["distortion"] = time.perf_counter() - t0
    timings["total"] = time.perf_counter() - t_all
    return res


def refine_with_rhm(mA: Mesh, mB: Mesh, pm: PointMap, cache, settings, progress, ia: int, ib: int) -> PointMap:
    """The RHM-refined map (core.rhm.refine_rhm, imported lazily)."""
    try:
        from .rhm import refine_rhm
    except ImportError as exc:
        raise ShapeCollError(f"--refine rhm needs core/rhm.py (Reversible Harmonic Maps), which is not "
                             f"available: {exc}") from None
    out = refine_rhm(mA, mB, pm, cache=cache, seed=settings.seed, progress=progress)
    if hasattr(out, "pointmap"):
        return out.pointmap(mA, ia, ib)
    tri, bc = out
    return PointMap(tri, bc, nearest_corner(mA, tri, bc), ia, ib)


def map_distortion_summary(mA: Mesh, mB: Mesh, pm: PointMap) -> dict:
    """core.metrics.map_distortion of the map, {} (with a note) when metrics are missing."""
    try:
        from .metrics import map_distortion
    except ImportError:
        return {"note": "core.metrics is not available"}
    return map_distortion(mA, mB, pm.triangles, pm.barycentric)


def transfer_points(points_on_from: PointMap, mesh_from: Mesh, mesh_to: Mesh, vertex_map: np.ndarray,
                    same_faces: bool) -> tuple[np.ndarray, np.ndarray]:
    """Move points given on mesh_from (triangles + barycentric) to mesh_to.

    vertex_map (n_from,): vertex of mesh_to for each vertex of mesh_from. same_faces: the
    two meshes share faces and the map is the identity, so the coordinates carry over.
    Otherwise each point becomes the barycentric combination of its corners' images and is
    projected on the closest point of mesh_to's surface (3-D)."""
    if same_faces:
        return points_on_from.triangles.copy(), points_on_from.barycentric.copy()
    corners = vertex_map[mesh_from.faces[points_on_from.triangles]]  # (n, 3) vertices of mesh_to
    p = np.einsum("nk,nkd->nd", points_on_from.barycentric, mesh_to.vertices[corners])
    return precise_map(mesh_to, mesh_to.vertices, p)


def map_between(A: Collection, B: Collection, result: CorrespondenceResult, i: int, j: int) -> PointMap:
    """Vertex-to-point map from B's shape j to A's shape i, by composition:
    B_j --intra-map--> B_base --inter-map--> A_base --intra-map--> A_i."""
    ia, ib = result.base_pair
    if not (0 <= i < len(A) and 0 <= j < len(B)):
        raise ShapeCollError(f"map_between: shape pair ({i}, {j}) is out of range for {len(A)} x {len(B)} shapes")
    base = result.base_map
    to_base_B = B.map_between(j, ib)  # (n_Bj,) vertex of B_base for every vertex of B_j
    sub = PointMap(base.triangles[to_base_B], base.barycentric[to_base_B], base.vertex[to_base_B], ia, j)
    if i == ia:
        return sub
    mA0, mAi = A.shapes[ia], A.shapes[i]
    vmap = A.map_between(ia, i)  # (n_A_base,) vertex of A_i for every vertex of A_base
    same = mA0.same_topology(mAi) and np.array_equal(vmap, np.arange(mA0.n_vertices))
    tri, bc = transfer_points(sub, mA0, mAi, vmap, same)
    return PointMap(tri, bc, nearest_corner(mAi, tri, bc), i, j)
