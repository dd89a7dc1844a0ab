"""Local chart patches of the seam-aware UV transfer (core.uv_transfer, no bpy).

    _local_patches(...) -> (n_faces, m_A) sparse patch per target face
    _in_patch(patch, rows, cols) -> (k,) bool membership
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp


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
