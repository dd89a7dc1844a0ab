"""Seam-aware transfer of per-corner UVs from a source surface A to a target mesh B.

Inputs follow the project's map convention: for every TARGET vertex, a point on the
SOURCE surface given as a triangle index of A's (fan-triangulated) faces and barycentric
coordinates (n_B, 3). Each target face corner gets the UV of its vertex's mapped point:
the barycentric interpolation of that source triangle's corner UVs (a triangle lies in
one UV island, so this is always well defined).

Seams. A target face whose corners land in different source UV charts would be stretched
across the texture atlas (a streak). Resolution, per target face (triangle or polygon):

1. the face's reference triangle is the source triangle nearest (in 3D) to the face's
   *mapped centroid* (mean of its corners' mapped points on A; a centroid on an edge or
   vertex: the triangle core.triangle_naming names, towards the corners' triangles); its
   island is the face's;
2. the face's local chart patch: the source triangles reachable from the reference
   triangle through UV-continuous edges (shared edge, equal UVs at both ends) within a
   ball around the mapped centroid. A corner whose mapped triangle is outside the patch is
   across a seam: between two islands, or across a cut inside one island (a chart opened
   along a line, like the back of a head, is one island whose two sides must not mix);
3. such a corner is re-expressed in the face's chart by *unfolding*: take the patch
   triangle nearest to the mapped point, project the point into that triangle's plane and
   use its unclamped barycentric coordinates there (the affine continuation of the chart
   across the seam edge). Extrapolation is bounded: when the point is farther outside the
   triangle than one triangle (some coordinate < -1), the closest point of the triangle is
   used instead (the corner is clamped onto the chart's border).

A corner whose vertex sits exactly on a seam is a point of both charts, so the unfold
gives the chosen chart's own UV there: with an exact map the transfer is exact.

Public API (no bpy):
    uv_islands(faces, corner_uvs, vertices=None) -> (m,) island id per face
    chart_adjacency(faces, corner_uvs, vertices=None) -> (m, m) UV-continuous neighbours
        (both re-exported from core.uv_islands; the local chart patches: core.chart_patches)
    closest_points_on_triangles, project_to_surface: re-exported from core.surface_points
    transfer_corner_uvs(...) -> TransferResult
    corner_uv_errors: a measurement (triangle_texel_scales, stretched_faces: re-exported from
        core.texture_quality, which also judges a carried map: texture_quality)
    read_obj_uv_mesh(path) -> Mesh with uvs (OBJ vt, fan-triangulated like core.mesh;
        re-exported from core.uv_obj)
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import threads
from .chart_patches import _in_patch, _local_patches
from .surface_points import (_corners, _planar_barycentric, closest_points_on_triangles,  # noqa: F401 (re-exported)
                             project_to_surface, triangle_index)
from .texture_quality import stretched_faces, triangle_texel_scales  # noqa: F401 (re-exported)
from .triangle_naming import TOL as TIE, canonical_triangles, pick_candidates
from .uv_islands import (UV_TOLERANCE, WELD_TOLERANCE, UVTransferError, _position_labels,  # noqa: F401 (re-exported)
                         chart_adjacency, uv_islands)
from .uv_obj import read_obj_uv_mesh  # noqa: F401 (re-exported)


UNFOLD_CHUNK = 2048  # fewest straddling corners in a piece of work handed to a thread (core.threads.spans)


@dataclass
class TransferResult:
    """Result of transfer_corner_uvs.

    loop_uvs: (n_loops, 2) UV per target face corner, in the target's loop order
        (for (m, 3) triangle input, loop 3*f + c is corner c of face f; see corner_uvs).
    face_island: (n_faces,) source island chosen for each target face.
    straddling_before: share of target faces whose corners' mapped triangles lie in
        more than one source island (before resolution).
    straddling_after: share of target faces whose corners, after resolution, lie in more
        than one island or outside their face's local chart patch (0 by construction; a check).
    n_resolved_corners: corners re-expressed in their face's chart.
    resolved_faces: share of target faces with at least one re-expressed corner (faces
        across an island seam, across a cut inside an island, or whose corners all sat on
        the far side of a seam from the face's mapped centroid).
    loop_starts: (n_faces,) first loop of each face (for reshaping and checks).
    loop_triangles: (n_loops,) source triangle whose chart gave each corner's UV.
    loop_points: (n_loops, 3) each corner's mapped point on A (None without source_vertices).
    face_triangles: (n_faces,) the source triangle nearest each face's mapped centroid (its
        reference triangle; without seam resolution: the first corner's triangle).
    """

    loop_uvs: np.ndarray
    face_island: np.ndarray
    straddling_before: float
    straddling_after: float
    n_resolved_corners: int
    loop_starts: np.ndarray
    loop_triangles: np.ndarray | None = None
    loop_points: np.ndarray | None = None
    face_triangles: np.ndarray | None = None
    resolved_faces: float = 0.0

    @property
    def corner_uvs(self) -> np.ndarray:
        """(m, 3, 2) view, valid when every target face is a triangle."""
        n_faces = len(self.loop_starts)
        if len(self.loop_uvs) != 3 * n_faces:
            raise UVTransferError("corner_uvs: the target has polygons that are not triangles; use loop_uvs")
        return self.loop_uvs.reshape(n_faces, 3, 2)


# --------------------------------------------------------------------------- transfer

def _target_loops(target_faces, target_loop_vertices, target_loop_starts, n_target_vertices):
    if target_faces is not None:
        tf = np.asarray(target_faces, np.int64)
        if tf.ndim != 2 or tf.shape[1] != 3:
            raise UVTransferError(f"target_faces must be (m, 3) triangles, got {tf.shape}; "
                                  "pass polygons as target_loop_vertices + target_loop_starts")
        loops = tf.ravel()
        starts = np.arange(0, len(loops), 3, dtype=np.int64)
    else:
        if target_loop_vertices is None or target_loop_starts is None:
            raise UVTransferError("transfer_corner_uvs: give target_faces, or target_loop_vertices and target_loop_starts")
        loops = np.asarray(target_loop_vertices, np.int64).ravel()
        starts = np.asarray(target_loop_starts, np.int64).ravel()
        if len(starts) == 0 or starts[0] != 0 or np.any(np.diff(starts) < 3) or len(loops) - starts[-1] < 3:
            raise UVTransferError("target polygons: loop starts must begin at 0 and every polygon needs >= 3 loops")
    if len(loops) and (loops.min() < 0 or loops.max() >= n_target_vertices):
        raise UVTransferError(
            f"target faces use vertex {int(loops.max())} but the map covers {n_target_vertices} target vertices")
    return loops, starts


def transfer_corner_uvs(source_faces: np.ndarray, source_corner_uvs: np.ndarray,
                        triangles: np.ndarray, barycentric: np.ndarray,
                        target_faces: np.ndarray | None = None, *,
                        target_loop_vertices: np.ndarray | None = None,
                        target_loop_starts: np.ndarray | None = None,
                        source_vertices: np.ndarray | None = None,
                        source_islands: np.ndarray | None = None,
                        resolve_seams: bool = True, hidden: np.ndarray | None = None) -> TransferResult:
    """Pull the source's corner UVs through a map B vertex -> point on A, seam-aware.

    source_faces (mA, 3), source_corner_uvs (mA, 3, 2): A's triangles and their corner UVs.
    triangles (nB,), barycentric (nB, 3): for each target vertex, its point on A.
    Target faces: (mB, 3) triangles, or polygons as target_loop_vertices (n_loops,) with
    target_loop_starts (n_polys,) (Blender's loops: polygon p owns loops
    starts[p]:starts[p+1]).
    source_vertices (nA, 3) are required for seam resolution (3D nearest points); without
    them, or with resolve_seams=False, corners are interpolated naively.
    source_islands: (mA,) precomputed uv_islands (computed when None).
    hidden: optional (mA,) bool, source triangles that carry no texture
    (core.texture_map.hidden_triangles): never a face's reference triangle.

    A corner is re-expressed when its mapped triangle is not reachable from its face's
    reference triangle (nearest to the mapped centroid) through UV-continuous edges within
    the face's neighbourhood (a ball of 1.5x the face's mapped reach plus one source edge,
    and a ring budget from the typical face size): this catches seams between islands and
    cuts inside one island (a chart cut open along a line, e.g. the back of a head).
    """
    sf = np.asarray(source_faces, np.int64)
    suv = np.asarray(source_corner_uvs, float)
    tri = np.asarray(triangles, np.int64).ravel()
    bary = np.asarray(barycentric, float)
    if suv.shape != (len(sf), 3, 2):
        raise UVTransferError(f"source corner UVs must be ({len(sf)}, 3, 2), got {suv.shape}")
    if bary.shape != (len(tri), 3):
        raise UVTransferError(f"barycentric must be ({len(tri)}, 3) to match triangles, got {bary.shape}")
    if len(tri) and (tri.min() < 0 or tri.max() >= len(sf)):
        raise UVTransferError(
            f"map triangles must index the source's {len(sf)} triangles, found {int(tri.min())}..{int(tri.max())}")
    loops, starts = _target_loops(target_faces, target_loop_vertices, target_loop_starts, len(tri))
    n_loops, n_faces = len(loops), len(starts)
    face_of_loop = np.repeat(np.arange(n_faces), np.diff(np.append(starts, n_loops)))
    counts = np.bincount(face_of_loop, minlength=n_faces)

    islands = (uv_islands(sf, suv, source_vertices) if source_islands is None
               else np.asarray(source_islands, np.int64))
    # naive per-vertex UV (one per target vertex: the mapped point's UV in its triangle)
    vert_uv = np.einsum("nc,ncu->nu", bary, suv[tri])
    loop_tri = tri[loops]
    loop_uv = vert_uv[loops].copy()
    lo = np.full(n_faces, np.iinfo(np.int64).max)
    hi = np.full(n_faces, np.iinfo(np.int64).min)
    np.minimum.at(lo, face_of_loop, islands[loop_tri])
    np.maximum.at(hi, face_of_loop, islands[loop_tri])
    face_isl = hi.copy()
    if not (resolve_seams and source_vertices is not None and n_faces):
        share = float((lo != hi).mean()) if n_faces else 0.0
        return TransferResult(loop_uv, face_isl, share, share, 0, starts, loop_tri, None, loop_tri[starts])

    sv = np.asarray(source_vertices, float)
    if sv.ndim != 2 or sv.shape[1] != 3 or (len(sf) and sf.max() >= len(sv)):
        raise UVTransferError(f"source_vertices must be (n, 3) covering the source faces, got {sv.shape}")
    vert_p = np.einsum("nc,ncd->nd", bary, sv[sf[tri]])  # mapped 3D points of target vertices on A
    loop_p = vert_p[loops]
    centroid = np.zeros((n_faces, 3))
    np.add.at(centroid, face_of_loop, loop_p)
    centroid /= counts[:, None]
    shown = None if hidden is None or not np.any(hidden) else np.flatnonzero(~np.asarray(hidden, bool))
    ref_tri, ref_bary, _ = project_to_surface(sv, sf, centroid, face_subset=shown, index=triangle_index(sv, sf, shown))
    tv = sv[sf]
    tri_cen = tv.mean(axis=1)
    # a centroid on an edge or vertex of A (a collapsed face's corners on one point) names the
    # triangle on the side of its corners' triangles (core.triangle_naming), not rounding's
    toward = np.zeros((n_faces, 3))
    np.add.at(toward, face_of_loop, tri_cen[loop_tri])
    ref_tri, _ = canonical_triangles(sv, sf, _position_labels(sv), ref_tri, ref_bary, toward=toward / counts[:, None],
                                     allowed=None if shown is None else ~np.asarray(hidden, bool))
    face_isl = islands[ref_tri]
    reach = np.zeros(n_faces)
    np.maximum.at(reach, face_of_loop, np.linalg.norm(loop_p - centroid[face_of_loop], axis=1))
    tri_rad = np.linalg.norm(tv - tri_cen[:, None], axis=2).max(axis=1)
    edge = float(np.median(np.linalg.norm(tv[:, 1] - tv[:, 0], axis=1)))
    radius = 1.5 * reach + edge
    adjacency = chart_adjacency(sf, suv, sv)
    # ring budget from the typical target face size (in source edges): a corner farther than
    # that from its face's reference triangle, through UV-continuous edges, counts as across
    # a seam (outlier faces of a poor map do not make every patch grow)
    rings = int(min(64, np.ceil(4.0 * np.median(reach) / max(edge, 1e-300)) + 8))
    patch = _local_patches(ref_tri, centroid, radius, tri_cen, tri_rad, adjacency, (face_of_loop, loop_tri),
                           max_rings=rings)
    inside = _in_patch(patch, face_of_loop, loop_tri)
    straddle = np.zeros(n_faces, bool)
    np.logical_or.at(straddle, face_of_loop, ~inside)
    resolved_faces = float(straddle.mean())
    before = float((lo != hi).mean())

    # re-express straddling corners in their face's local chart: nearest patch triangle in
    # 3D, then unfold (planar barycentric in that triangle, extrapolating across the seam)
    idx = np.flatnonzero(~inside)
    if len(idx):
        patch = patch.tocsr()
        # every corner's answer is its own: one chunk of corners per thread (core.threads)
        parts = threads.each(lambda ab: _unfold(patch, face_of_loop[idx[ab[0]:ab[1]]], loop_p[idx[ab[0]:ab[1]]],
                                                tri_cen, tri_rad, tv, TIE * edge),
                             threads.spans(len(idx), UNFOLD_CHUNK))
        t, ub = (np.concatenate(x) for x in zip(*parts))
        loop_uv[idx] = np.einsum("nc,ncu->nu", ub, suv[t])
        loop_tri = loop_tri.copy()
        loop_tri[idx] = t
    inside_after = _in_patch(patch, face_of_loop, loop_tri)
    strad_after = np.zeros(n_faces, bool)
    np.logical_or.at(strad_after, face_of_loop, ~inside_after)
    lo[:] = np.iinfo(np.int64).max
    hi[:] = np.iinfo(np.int64).min
    np.minimum.at(lo, face_of_loop, islands[loop_tri])
    np.maximum.at(hi, face_of_loop, islands[loop_tri])
    strad_after |= lo != hi
    return TransferResult(loop_uv, face_isl, before, float(strad_after.mean()), int(len(idx)), starts,
                          loop_tri, loop_p, ref_tri, resolved_faces)


def _unfold(patch, faces, pts, tri_cen, tri_rad, tv, tie):
    """((k,) triangle, (k, 3) coordinates) re-expressing the corners at pts (k, 3) of target
    faces `faces` (k,) in their face's chart: the patch triangle (patch: (n_faces, m_A) CSR)
    nearest in 3D (of those within `tie` of the nearest, the one the point lies most in front
    of, then the lowest index: core.triangle_naming.pick_candidates, not the rounding of the
    distances), then the unclamped planar barycentric coordinates there (the closest point's
    when farther out than one triangle). tri_cen / tri_rad (m_A, 3) / (m_A,): the source
    triangles' centroids and radii, tv (m_A, 3, 3) their corners."""
    sub = patch[faces].tocoo()  # (k, mA) candidate triangles per corner
    cand_corner, cand_tri = sub.row, sub.col
    p = pts[cand_corner]
    # only the triangles that can be the nearest: |p - centre| - radius bounds a triangle's
    # distance from below, |p - centre| + radius from above (same answer, ~4x fewer tests)
    dc = np.linalg.norm(tri_cen[cand_tri] - p, axis=1)
    upper = np.full(len(faces), np.inf)
    np.minimum.at(upper, cand_corner, dc + tri_rad[cand_tri])
    near = dc - tri_rad[cand_tri] <= upper[cand_corner] * (1 + 1e-9) + 1e-12
    cand_corner, cand_tri, p = cand_corner[near], cand_tri[near], p[near]
    q, cb = closest_points_on_triangles(p, *_corners(tv, cand_tri))
    d = np.linalg.norm(q - p, axis=1)
    front = _planar_barycentric(p, *_corners(tv, cand_tri)).min(axis=1)
    first = pick_candidates(cand_corner, len(faces), cand_tri, np.where(np.isfinite(front), front, -np.inf), d,
                            dist_tol=tie)
    t = cand_tri[first]
    ub = _planar_barycentric(pts, *_corners(tv, t))
    far = ~np.isfinite(ub).all(axis=1) | (ub.min(axis=1) < -1.0)
    ub[far] = cb[first][far]
    return t, ub


# --------------------------------------------------------------------------- evaluation / IO

def corner_uv_errors(uvs: np.ndarray, true_uvs: np.ndarray) -> np.ndarray:
    """(n,) Euclidean UV distance per corner between two (..., 2) arrays of the same shape."""
    a = np.asarray(uvs, float).reshape(-1, 2)
    b = np.asarray(true_uvs, float).reshape(-1, 2)
    if a.shape != b.shape:
        raise UVTransferError(f"corner_uv_errors: shapes differ {a.shape} vs {b.shape}")
    return np.linalg.norm(a - b, axis=1)


