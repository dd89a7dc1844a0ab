"""Seam-aware transfer of per-corner UVs from a source surface A to a target mesh B.

Inputs follow the project's map convention: for every TARGET vertex, a point on the
SOURCE surface given as a triangle index of A's (fan-triangulated) faces and barycentric
coordinates (n_B, 3). Each target face corner gets the UV of its vertex's mapped point:
the barycentric interpolation of that source triangle's corner UVs (a triangle lies in
one UV island, so this is always well defined).

Seams. A target face whose corners land in different source UV charts would be stretched
across the texture atlas (a streak). Resolution, per target face (triangle or polygon):

1. the face's reference triangle is the source triangle nearest (in 3D) to the face's
   *mapped centroid* (mean of its corners' mapped points on A); its island is the face's;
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
    closest_points_on_triangles, project_to_surface: re-exported from core.surface_points
    chart_adjacency(faces, corner_uvs, vertices=None) -> (m, m) UV-continuous neighbours
    transfer_corner_uvs(...) -> TransferResult
    corner_uv_errors: a measurement (triangle_texel_scales, stretched_faces: re-exported from
        core.texture_quality, which also judges a carried map: texture_quality)
    read_obj_uv_mesh(path) -> Mesh with uvs (OBJ vt, fan-triangulated like core.mesh)
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from .errors import MeshError, ShapeCollError
from .mesh import Mesh
from .surface_points import _planar_barycentric, closest_points_on_triangles, project_to_surface  # noqa: F401 (re-exported)
from .texture_quality import stretched_faces, triangle_texel_scales  # noqa: F401 (re-exported)

UV_TOLERANCE = 1e-6  # UVs closer than this (in UV units) are "equal" at a shared corner
WELD_TOLERANCE = 1e-7  # positions closer than this * bbox diagonal are one vertex (glTF seam splits)


class UVTransferError(ShapeCollError):
    """UV transfer inputs are inconsistent (shapes, indices, missing UVs)."""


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


# --------------------------------------------------------------------------- islands

def _position_labels(vertices: np.ndarray, tolerance: float = WELD_TOLERANCE) -> np.ndarray:
    """(n,) label per vertex; vertices at the same position (within tolerance * diag) share one."""
    v = np.asarray(vertices, float)
    diag = float(np.linalg.norm(v.max(0) - v.min(0))) or 1.0
    pairs = cKDTree(v).query_pairs(tolerance * diag, output_type="ndarray")
    n = len(v)
    if not len(pairs):
        return np.arange(n)
    g = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return csgraph.connected_components(g, directed=False)[1]


def uv_islands(faces: np.ndarray, corner_uvs: np.ndarray, vertices: np.ndarray | None = None,
               tolerance: float = UV_TOLERANCE) -> np.ndarray:
    """(m,) UV island id per face, ids 0..n_islands-1 in order of first face.

    Two faces are in one island when they share a vertex and have equal UVs (within
    `tolerance`) at that shared corner; islands are the connected components. With
    `vertices` (n, 3), vertices at the same position count as shared (meshes split at seams
    or hard edges on import).
    """
    faces = np.asarray(faces, np.int64)
    uv = np.asarray(corner_uvs, float)
    m = len(faces)
    if uv.shape != (m, 3, 2):
        raise UVTransferError(f"uv_islands: corner_uvs must be ({m}, 3, 2) for {m} faces, got {uv.shape}")
    vid = faces.ravel()
    if vertices is not None:
        vid = _position_labels(vertices)[vid]
    q = np.floor(uv.reshape(-1, 2) / tolerance + 0.5).astype(np.int64)
    keys = np.column_stack([vid, q])
    _, corner_node = np.unique(keys, axis=0, return_inverse=True)
    corner_node = corner_node.ravel()
    n_nodes = int(corner_node.max()) + 1
    face_of_corner = np.repeat(np.arange(m), 3)
    # bipartite graph faces <-> (vertex, uv) nodes; components = islands
    g = sp.coo_matrix((np.ones(3 * m), (face_of_corner, m + corner_node)), shape=(m + n_nodes, m + n_nodes))
    _, label = csgraph.connected_components(g, directed=False)
    _, ids = np.unique(label[:m], return_inverse=True)
    # renumber by first occurrence for stable ids
    first = np.full(ids.max() + 1, m, np.int64)
    np.minimum.at(first, ids, np.arange(m))
    order = np.argsort(first, kind="stable")
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    return rank[ids.ravel()]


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


def chart_adjacency(source_faces: np.ndarray, source_corner_uvs: np.ndarray,
                    source_vertices: np.ndarray | None = None, tolerance: float = UV_TOLERANCE) -> sp.csr_matrix:
    """(mA, mA) sparse 0/1 matrix: triangles sharing an edge with equal UVs at both ends
    (UV-continuous neighbours; the diagonal is set). With source_vertices, coincident
    positions count as one vertex."""
    f = np.asarray(source_faces, np.int64)
    uv = np.asarray(source_corner_uvs, float)
    vid = f if source_vertices is None else _position_labels(source_vertices)[f]
    q = np.floor(uv / tolerance + 0.5).astype(np.int64)  # (m, 3, 2)
    rows = []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        a, b = vid[:, i], vid[:, j]
        qa, qb = q[:, i], q[:, j]
        swap = a > b
        lo = np.where(swap, b, a)
        hi = np.where(swap, a, b)
        qlo = np.where(swap[:, None], qb, qa)
        qhi = np.where(swap[:, None], qa, qb)
        rows.append(np.column_stack([lo, hi, qlo, qhi]))
    keys = np.vstack(rows)  # (3m, 6), edge e of triangle t at row e*m + t
    _, key_id = np.unique(keys, axis=0, return_inverse=True)
    key_id = key_id.ravel()
    m = len(f)
    tri_of_row = np.tile(np.arange(m), 3)
    inc = sp.csr_matrix((np.ones(3 * m), (tri_of_row, key_id)), shape=(m, int(key_id.max()) + 1))
    adj = (inc @ inc.T).tocsr()
    adj.data[:] = 1.0
    return adj


def _local_patches(face_ref_tri, centroid, radius, tri_centroid, tri_radius, adjacency, needed, max_rings=64):
    """Sparse (n_faces, mA) 0/1 patch per target face: source triangles reachable from the
    face's reference triangle through UV-continuous edges, staying within `radius` of the
    face's mapped centroid. A face's patch grows ring by ring until it holds all the face's
    `needed` triangles (face index, triangle index arrays) or stops growing."""
    n = len(face_ref_tri)
    m = adjacency.shape[0]
    nf, nt = (np.asarray(x, np.int64) for x in needed)
    need_key = nf * m + nt
    done_rows, done_cols = [], []
    active = np.arange(n)
    cur = sp.csr_matrix((np.ones(n), (np.arange(n), face_ref_tri)), shape=(n, m))
    for ring in range(max_rings + 1):
        coo = cur.tocoo()
        g_row = active[coo.row]
        keys = g_row * m + coo.col
        sel = np.isin(nf, active)
        missing = sel & ~np.isin(need_key, keys)
        incomplete = np.zeros(n, bool)
        incomplete[nf[missing]] = True
        if ring == max_rings:
            incomplete[:] = False
        fin = ~incomplete[g_row]
        done_rows.append(g_row[fin])
        done_cols.append(coo.col[fin])
        keep_local = np.flatnonzero(incomplete[active])
        if not len(keep_local):
            break
        sub = cur[keep_local]
        active = active[keep_local]
        grown = (sub @ adjacency).tocoo()
        d = np.linalg.norm(tri_centroid[grown.col] - centroid[active[grown.row]], axis=1) - tri_radius[grown.col]
        ok = d <= radius[active[grown.row]]
        new = sp.csr_matrix((np.ones(int(ok.sum())), (grown.row[ok], grown.col[ok])), shape=(len(active), m))
        stalled = np.diff(new.indptr) == np.diff(sub.indptr)
        if stalled.any():  # these patches cannot grow: final as they are
            sc = sub[np.flatnonzero(stalled)].tocoo()
            done_rows.append(active[np.flatnonzero(stalled)][sc.row])
            done_cols.append(sc.col)
            go = np.flatnonzero(~stalled)
            new, active = new[go], active[go]
        if not len(active):
            break
        cur = new
    r = np.concatenate(done_rows)
    c = np.concatenate(done_cols)
    return sp.csr_matrix((np.ones(len(r)), (r, c)), shape=(n, m))


def _in_patch(patch: sp.csr_matrix, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(k,) bool: patch[rows[i], cols[i]] != 0, without sparse fancy indexing."""
    coo = patch.tocoo()
    m = patch.shape[1]
    return np.isin(np.asarray(rows, np.int64) * m + cols, coo.row.astype(np.int64) * m + coo.col)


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
    ref_tri, _, _ = project_to_surface(sv, sf, centroid, face_subset=shown)
    face_isl = islands[ref_tri]
    reach = np.zeros(n_faces)
    np.maximum.at(reach, face_of_loop, np.linalg.norm(loop_p - centroid[face_of_loop], axis=1))
    tv = sv[sf]
    tri_cen = tv.mean(axis=1)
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
        sub = patch[face_of_loop[idx]]  # (k, mA) candidate triangles per corner
        sub = sub.tocoo()
        cand_corner, cand_tri = sub.row, sub.col
        p = loop_p[idx][cand_corner]
        # only the triangles that can be the nearest: |p - centre| - radius bounds a triangle's
        # distance from below, |p - centre| + radius from above (same answer, ~4x fewer tests)
        dc = np.linalg.norm(tri_cen[cand_tri] - p, axis=1)
        upper = np.full(len(idx), np.inf)
        np.minimum.at(upper, cand_corner, dc + tri_rad[cand_tri])
        near = dc - tri_rad[cand_tri] <= upper[cand_corner] * (1 + 1e-9) + 1e-12
        cand_corner, cand_tri, p = cand_corner[near], cand_tri[near], p[near]
        q, cb = closest_points_on_triangles(p, tv[cand_tri, 0], tv[cand_tri, 1], tv[cand_tri, 2])
        d = np.linalg.norm(q - p, axis=1)
        order = np.lexsort((d, cand_corner))
        first = order[np.r_[True, cand_corner[order][1:] != cand_corner[order][:-1]]]
        t = cand_tri[first]
        pts = loop_p[idx]
        ub = _planar_barycentric(pts, tv[t, 0], tv[t, 1], tv[t, 2])
        far = ~np.isfinite(ub).all(axis=1) | (ub.min(axis=1) < -1.0)
        ub[far] = cb[first][far]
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


# --------------------------------------------------------------------------- evaluation / IO

def corner_uv_errors(uvs: np.ndarray, true_uvs: np.ndarray) -> np.ndarray:
    """(n,) Euclidean UV distance per corner between two (..., 2) arrays of the same shape."""
    a = np.asarray(uvs, float).reshape(-1, 2)
    b = np.asarray(true_uvs, float).reshape(-1, 2)
    if a.shape != b.shape:
        raise UVTransferError(f"corner_uv_errors: shapes differ {a.shape} vs {b.shape}")
    return np.linalg.norm(a - b, axis=1)


def read_obj_uv_mesh(path: str | os.PathLike, max_vertex: int | None = None) -> Mesh:
    """Read an OBJ with `vt` UVs into a Mesh with uvs (m, 3, 2) per corner.

    Polygons are fan-triangulated like core.mesh.read_mesh. `max_vertex`: keep only the
    polygons whose vertices are all < max_vertex (and only those vertices), e.g. a region
    stored first in the file. Faces without UV indices get UV (0, 0).
    """
    path = os.fspath(path)
    verts, uvs, faces, fuv = [], [], [], []
    with open(path, "r", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("vt "):
                uvs.append([float(x) for x in line.split()[1:3]])
            elif line.startswith("f "):
                toks = [t.split("/") for t in line.split()[1:]]
                try:
                    vi = [int(t[0]) for t in toks]
                    ti = [int(t[1]) if len(t) > 1 and t[1] else 0 for t in toks]
                except ValueError:
                    raise MeshError(f"{path}:{lineno}: unreadable face line {line.strip()!r}") from None
                vi = [i - 1 if i > 0 else len(verts) + i for i in vi]
                ti = [i - 1 if i > 0 else (len(uvs) + i if i < 0 else -1) for i in ti]
                if max_vertex is not None and max(vi) >= max_vertex:
                    continue
                for j in range(1, len(vi) - 1):
                    faces.append([vi[0], vi[j], vi[j + 1]])
                    fuv.append([ti[0], ti[j], ti[j + 1]])
    v = np.asarray(verts, float).reshape(-1, 3)
    if max_vertex is not None:
        v = v[:max_vertex]
    uv_table = np.vstack([np.asarray(uvs, float).reshape(-1, 2), np.zeros((1, 2))])  # -1 -> (0, 0)
    corner = uv_table[np.asarray(fuv, np.int64).reshape(-1, 3)]
    return Mesh(v, np.asarray(faces, np.int64).reshape(-1, 3), name=path, uvs=corner)
