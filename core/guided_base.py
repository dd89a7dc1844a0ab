"""The guided dense map between a match's base shapes (core.guided_map's steps in order; no bpy).

Called by core.correspondence when there are guides (core.guides): C from the guides'
coefficients, guided ZoomOut, B's matched poses moved onto A's, the point map in the joint
space, the bone warp with the rig, mirrored pieces mapped again.
"""
from __future__ import annotations

import time

import numpy as np

from .collection import Collection
from .correspondence import sample_rows
from .pointmap import PointMap, nearest_corner, used_vertices, vertex_mass, vertices_as_points
from .progress import INTERMAP, POINTMAP, report
from .settings import MethodSettings
from .triangle_naming import canonical_triangles, neighbour_means


def guided_base_map(A: Collection, B: Collection, match, settings: MethodSettings, guides, method: str,
                    progress=None, pairs=None) -> tuple[np.ndarray, PointMap, dict]:
    """(C (k1, k1), base PointMap, timings) of the guided map (core.guided_map) between the
    base shapes of `match` with `guides` (core.guides.Guides, weighted), B's poses of the
    matched `pairs` (None: all of match.matches) aligned to A's through ZoomOut's last map
    (core.pose_alignment), the map made smooth inside each bone's region when the rig guides
    it (core.bone_warp), mirrored pieces re-mapped, points on an edge or vertex of A named
    canonically (core.triangle_naming)."""
    from . import bone_warp
    from . import guided_map as gm
    from . import pose_alignment as pa
    from .motion import frames_used

    da, db = match.differences_a, match.differences_b
    ia, ib = (int(x) for x in match.base_pair)
    mA, mB = A.shapes[ia], B.shapes[ib]
    k1 = int(min(settings.k1, da.basis.k, db.basis.k))
    k0 = min(gm.K_INIT, k1)
    phiA, phiB = da.basis.on_vertices()[:, :k1], db.basis.on_vertices()[:, :k1]
    massA, massB = vertex_mass(da.basis), vertex_mass(db.basis)
    t = {"icp": 0.0}
    t0 = time.perf_counter()
    report(progress, INTERMAP, 0.0)
    # the point map's smoothing operator needs no map: built beside the searches (core.threads.ahead)
    smoothing = None if method == "nearest" else gm.smoothing_ahead(mB, db.basis.operator.welded)
    C = gm.guided_functional_map(phiA, phiB, massA, massB, da.basis.eigenvalues, db.basis.eigenvalues,
                                 guides.a, guides.b, k0)
    t["intermap_solve"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    cand = used_vertices(mA)
    if len(cand) > gm.COARSE:
        cand = np.sort(np.random.default_rng(settings.seed).choice(cand, gm.COARSE, replace=False))
    sub = sample_rows(len(phiB), settings.seed)
    C, T = gm.guided_zoomout(C, phiA, phiB, massB, guides.a, guides.b, 1.0, k1, cand, sub)
    t["zoomout"] = time.perf_counter() - t0
    report(progress, INTERMAP, 1.0)
    t0 = time.perf_counter()
    report(progress, POINTMAP, 0.0)
    pairs = list(match.matches) if pairs is None else list(pairs)
    use = [pairs[i] for i in frames_used(len(pairs))]
    area_A = mA.total_area()  # the stacked space's scale, asked for five times below
    stack_A = pa.stacked_positions(A, [a for a, _ in use], ia, area_A)
    stack_B = pa.aligned_stack(A, B, use, (ia, ib), sub, vertices_as_points(T, mA.faces, mA.n_vertices),
                               massB[sub], area_A)
    extra = None
    if gm.uses_positions(da.basis.operator.welded, db.basis.operator.welded, "rig" in guides.names):
        extra = (stack_A, stack_B, gm.POSITION_WEIGHT * np.sqrt(gm.K_INIT))
    eA, eB = gm.joint_embeddings(C, phiA, phiB, guides.a, guides.b, 1.0, extra)
    if method == "nearest":
        g = gm.SurfaceGraph(mA)
        v = g.rep[gm.nearest_start(g, eA[g.rep], eB, settings.seed)]
        tri, bc = vertices_as_points(v, mA.faces, mA.n_vertices)
    else:
        rig = dict((name, (lo, hi)) for name, lo, hi in guides.blocks).get("rig")
        first = phiA.shape[1]  # the guides' first column
        guard = None if rig is None else slice(first + rig[0], first + rig[1])
        # the welded base meshes of the bases' operators: the graph of A both searches walk on, B's seam copies
        g, wB = gm.SurfaceGraph(mA, da.basis.operator.welded), db.basis.operator.welded
        tri, bc = gm.guided_pointmap(mA, mB, eA, eB, stack_A, seed=settings.seed, guard=guard, graph=g, welded_B=wB,
                                     smoothing=smoothing)
        if guard is not None and bone_warp.WARP_ROUNDS > 0:
            tri, bc = bone_warp.bone_warped_map(A, B, use, (ia, ib), tri, bc, stack_A, massB, eA[:, guard],
                                                eB[:, guard], graph=g, welded_B=wB, area_A=area_A)
        stack_B = pa.aligned_stack(A, B, use, (ia, ib), np.arange(mB.n_vertices), (tri, bc), massB, area_A)
        tri, bc, _ = pa.fix_mirrored_pieces(mA, mB, tri, bc, stack_A, stack_B, welded_A=da.basis.operator.welded,
                                            welded_B=wB)
        # a point on an edge or vertex of A named by a rule rounding does not move (core.triangle_naming)
        P = np.einsum("nk,nkd->nd", bc, mA.vertices[mA.faces[tri]])
        tri, bc = canonical_triangles(mA.vertices, mA.faces, da.basis.operator.welded.weld, tri, bc,
                                      toward=neighbour_means(P, mB.faces, wB.weld))
    t["pointmap"] = time.perf_counter() - t0
    report(progress, POINTMAP, 1.0)
    return C, PointMap(tri, bc, nearest_corner(mA, tri, bc), ia, ib), t
