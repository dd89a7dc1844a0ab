"""UV islands and UV-continuous neighbours of a triangle mesh's corner UVs (no bpy).

    uv_islands(faces, corner_uvs, vertices=None) -> (m,) island id per face
    chart_adjacency(faces, corner_uvs, vertices=None) -> (m, m) UV-continuous neighbours

Vertices at one position (within WELD_TOLERANCE of the bounding-box diagonal) count as one
vertex when `vertices` are given (glTF import splits vertices at UV seams).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph
from scipy.spatial import cKDTree

from .content_memo import Memo, digest
from .errors import ShapeCollError

UV_TOLERANCE = 1e-6  # UVs closer than this (in UV units) are "equal" at a shared corner
WELD_TOLERANCE = 1e-7  # positions closer than this * bbox diagonal are one vertex (glTF seam splits)


class UVTransferError(ShapeCollError):
    """UV transfer inputs are inconsistent (shapes, indices, missing UVs)."""


_LABELS = Memo(4)  # the last few _position_labels answers, by content
_ISLANDS = Memo(4)  # uv_islands and chart_adjacency answers, by content (core.uv_prepare asks ahead)


def _position_labels(vertices: np.ndarray, tolerance: float = WELD_TOLERANCE) -> np.ndarray:
    """(n,) label per vertex; vertices at the same position (within tolerance * diag) share one.

    One UV write-back welds the same source several times (islands, hidden triangles, texture
    map, chart adjacency, quality): the last few answers are kept, keyed by the positions'
    content (core.content_memo), and handed out as copies."""
    v = np.ascontiguousarray(vertices, float)
    return _LABELS.get(digest(v, float(tolerance)), lambda: _weld_labels(v, tolerance)).copy()


def _weld_labels(v: np.ndarray, tolerance: float) -> np.ndarray:
    diag = float(np.linalg.norm(v.max(0) - v.min(0))) or 1.0
    pairs = cKDTree(v).query_pairs(tolerance * diag, output_type="ndarray")
    n = len(v)
    if not len(pairs):
        return np.arange(n)
    g = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return csgraph.connected_components(g, directed=False)[1]


def _row_ids(keys: np.ndarray) -> np.ndarray:
    """(k,) int64 id per row of keys (k, c) int64: equal rows get equal ids, 0..n_distinct-1
    in lexicographic order (np.unique(axis=0)'s partition, by one lexsort)."""
    k = len(keys)
    order = np.lexsort(keys.T[::-1])
    s = keys[order]
    new = np.ones(k, bool)
    if k > 1:
        np.any(s[1:] != s[:-1], axis=1, out=new[1:])
    ids = np.empty(k, np.int64)
    ids[order] = np.cumsum(new) - 1
    return ids


def uv_islands(faces: np.ndarray, corner_uvs: np.ndarray, vertices: np.ndarray | None = None,
               tolerance: float = UV_TOLERANCE) -> np.ndarray:
    """(m,) UV island id per face, ids 0..n_islands-1 in order of first face.

    Two faces are in one island when they share a vertex and have equal UVs (within
    `tolerance`) at that shared corner; islands are the connected components. With
    `vertices` (n, 3), vertices at the same position count as shared (meshes split at seams
    or hard edges on import). Answers are kept by content (a copy is returned).
    """
    faces = np.asarray(faces, np.int64)
    uv = np.asarray(corner_uvs, float)
    m = len(faces)
    if uv.shape != (m, 3, 2):
        raise UVTransferError(f"uv_islands: corner_uvs must be ({m}, 3, 2) for {m} faces, got {uv.shape}")
    v = None if vertices is None else np.asarray(vertices, float)
    key = digest("islands", faces, uv, v, float(tolerance))
    return _ISLANDS.get(key, lambda: _islands(faces, uv, v, tolerance)).copy()


def _islands(faces, uv, vertices, tolerance) -> np.ndarray:
    m = len(faces)
    vid = faces.ravel()
    if vertices is not None:
        vid = _position_labels(vertices)[vid]
    q = np.floor(uv.reshape(-1, 2) / tolerance + 0.5).astype(np.int64)
    keys = np.column_stack([vid, q])
    corner_node = _row_ids(keys)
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


def chart_adjacency(source_faces: np.ndarray, source_corner_uvs: np.ndarray,
                    source_vertices: np.ndarray | None = None, tolerance: float = UV_TOLERANCE) -> sp.csr_matrix:
    """(mA, mA) sparse 0/1 matrix: triangles sharing an edge with equal UVs at both ends
    (UV-continuous neighbours; the diagonal is set). With source_vertices, coincident
    positions count as one vertex. Answers are kept by content (a copy is returned)."""
    f = np.asarray(source_faces, np.int64)
    uv = np.asarray(source_corner_uvs, float)
    v = None if source_vertices is None else np.asarray(source_vertices, float)
    key = digest("adjacency", f, uv, v, float(tolerance))
    return _ISLANDS.get(key, lambda: _adjacency(f, uv, v, tolerance)).copy()


def _adjacency(f, uv, source_vertices, tolerance) -> sp.csr_matrix:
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
    key_id = _row_ids(keys)
    m = len(f)
    tri_of_row = np.tile(np.arange(m), 3)
    inc = sp.csr_matrix((np.ones(3 * m), (tri_of_row, key_id)), shape=(m, int(key_id.max()) + 1))
    adj = (inc @ inc.T).tocsr()
    adj.data[:] = 1.0
    adj.sort_indices()
    return adj
