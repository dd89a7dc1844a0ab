"""Local chart patches of the seam-aware UV transfer (core.uv_transfer, no bpy).

    _local_patches(...) -> (n_faces, m_A) sparse patch per target face
    _in_patch(patch, rows, cols) -> (k,) bool membership
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from . import threads


CHUNK = 4096  # fewest target faces in a piece of work handed to a thread (core.threads.spans)


def _local_patches(face_ref_tri, centroid, radius, tri_centroid, tri_radius, adjacency, needed, max_rings=64):
    """Sparse (n_faces, mA) 0/1 patch per target face: source triangles reachable from the
    face's reference triangle through UV-continuous edges, staying within `radius` of the
    face's mapped centroid. A face's patch grows ring by ring until it holds all the face's
    `needed` triangles (face index, triangle index arrays) or stops growing.

    Ring k + 1 is the ring-k patch plus the neighbours (within the ball) of the triangles
    that joined at ring k (the neighbours of older ones are already in or outside the ball);
    ring 1 is the reference triangle's neighbours within the ball (it may not hold the
    reference triangle itself). The result is canonical (sorted indices).

    A face's patch is its own: the faces are handled in one chunk per thread of core.threads
    (at least CHUNK faces each; sparse products and array loops release the GIL), the rows stacked."""
    n = len(face_ref_tri)
    nf, nt = (np.asarray(x, np.int64) for x in needed)
    cuts = threads.spans(n, CHUNK)
    if len(cuts) == 1:
        return _patch_rows(face_ref_tri, centroid, radius, tri_centroid, tri_radius, adjacency, (nf, nt), max_rings)
    order = np.argsort(nf, kind="stable")
    nf, nt = nf[order], nt[order]

    def rows(ab):
        a, b = ab
        sel = slice(*np.searchsorted(nf, [a, b]))
        return _patch_rows(face_ref_tri[a:b], centroid[a:b], radius[a:b], tri_centroid, tri_radius, adjacency,
                           (nf[sel] - a, nt[sel]), max_rings)

    out = sp.vstack(threads.each(rows, cuts), format="csr")
    out.sort_indices()
    return out


def _patch_rows(face_ref_tri, centroid, radius, tri_centroid, tri_radius, adjacency, needed, max_rings):
    """_local_patches of the faces given (all of them in one piece of work)."""
    n = len(face_ref_tri)
    m = adjacency.shape[0]
    nf, nt = (np.asarray(x, np.int64) for x in needed)
    done_rows, done_cols = [], []
    active = np.arange(n)  # faces whose patch may still grow; row i of cur / front is face active[i]
    local = np.full(n, -1, np.int64)
    cur = sp.csr_matrix((np.ones(n), (np.arange(n), face_ref_tri)), shape=(n, m))
    front = cur  # the triangles that joined each patch at the last ring
    miss_f, miss_t = nf, nt  # needed pairs not (yet) in their face's patch
    for ring in range(max_rings + 1):
        local[active] = np.arange(len(active))
        on = local[miss_f] >= 0
        miss_f, miss_t = miss_f[on], miss_t[on]
        # ring 0 and ring 1 test every needed pair (ring 1 may have dropped the reference
        # triangle); later rings only add triangles, so only the new ones are tested
        probe = cur if ring <= 1 else front
        if ring == 1:
            sel = local[nf] >= 0
            miss_f, miss_t = nf[sel], nt[sel]
        pc = probe.tocoo()
        found = np.isin(local[miss_f] * m + miss_t, pc.row.astype(np.int64) * m + pc.col)
        miss_f, miss_t = miss_f[~found], miss_t[~found]
        incomplete = np.zeros(n, bool)
        if ring < max_rings:
            incomplete[miss_f] = True
        coo = cur.tocoo()
        g_row = active[coo.row]
        fin = ~incomplete[g_row]
        done_rows.append(g_row[fin])
        done_cols.append(coo.col[fin])
        keep_local = np.flatnonzero(incomplete[active])
        local[active] = -1
        if not len(keep_local):
            break
        sub = cur[keep_local]
        grow_from = sub if ring == 0 else front[keep_local]
        active = active[keep_local]
        grown = (grow_from @ adjacency).tocsr()
        if ring == 0:
            cand = grown.tocoo()
        else:  # only the neighbours not in the patch yet are tested against the ball
            grown.data[:] = 1.0
            both = (2.0 * sub + grown).tocoo()  # 1: a neighbour outside the patch, 2 or 3: in it
            out = both.data == 1.0
            cand = sp.coo_matrix((both.data[out], (both.row[out], both.col[out])), shape=both.shape)
        d = np.linalg.norm(tri_centroid[cand.col] - centroid[active[cand.row]], axis=1) - tri_radius[cand.col]
        ok = d <= radius[active[cand.row]]
        new = sp.csr_matrix((np.ones(int(ok.sum())), (cand.row[ok], cand.col[ok])), shape=(len(active), m))
        if ring == 0:
            front = new
            stalled = np.diff(new.indptr) == np.diff(sub.indptr)
        else:
            front = new
            new = (sub + front).tocsr()  # disjoint: the patch and the triangles that join it
            new.data[:] = 1.0
            stalled = np.diff(front.indptr) == 0
        if stalled.any():  # these patches cannot grow: final as they are
            sc = sub[np.flatnonzero(stalled)].tocoo()
            done_rows.append(active[np.flatnonzero(stalled)][sc.row])
            done_cols.append(sc.col)
            go = np.flatnonzero(~stalled)
            new, front, active = new[go], front[go], active[go]
        if not len(active):
            break
        cur = new
    r = np.concatenate(done_rows)
    c = np.concatenate(done_cols)
    return sp.csr_matrix((np.ones(len(r)), (r, c)), shape=(n, m))


def _in_patch(patch: sp.csr_matrix, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """(k,) bool: patch[rows[i], cols[i]] is stored, without sparse fancy indexing: in a
    canonical CSR matrix, row * n_cols + column of its entries is sorted, so one binary
    search per query answers."""
    if not patch.has_canonical_format:
        patch = patch.copy()
        patch.sum_duplicates()
    m = patch.shape[1]
    keys = np.repeat(np.arange(patch.shape[0], dtype=np.int64), np.diff(patch.indptr)) * m + patch.indices
    q = np.asarray(rows, np.int64) * m + np.asarray(cols, np.int64)
    at = np.minimum(np.searchsorted(keys, q), max(len(keys) - 1, 0))
    return (keys[at] == q) if len(keys) else np.zeros(len(q), bool)
