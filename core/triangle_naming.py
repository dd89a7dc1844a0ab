"""Which triangle names a mapped point lying on an edge or a vertex of the surface (no bpy).

A vertex-to-point map gives every target vertex a point of the source A as (triangle,
barycentric). A projection clamped to a triangle's border (most of the smoothed map's
points: the stacked space has 3 x poses dimensions) lands exactly on an edge or a vertex,
which is a point of every triangle around it, also of those across a UV seam (the glTF
import splits the vertices there: the triangles share a position, not an index). Which of
them the search names is then decided by rounding and search order, and whatever reads the
triangle rather than the point follows it: the texture map's fold test (the source normal),
its hidden-speck test (the triangle's UV island), the nearest corner's index. A 1e-14 change
of the inputs re-named ~10 % of X Bot -> Y Bot's points and moved the texture numbers as
much as a real change does.

canonical_triangles names such a point by a rule that rounding does not move:
- a barycentric coordinate <= TOL is the point's border: it is set to 0 (the point moves by
  at most TOL of the triangle's size) and the point's support is the edge or vertex of the
  remaining corners, taken on the welded surface (vertices at one position are one);
- the candidates are the triangles holding the whole support (not degenerate after
  welding); with `toward` (a point per query: the mean image of the target vertex's
  neighbours, the side its texture is spread over) the candidate the direction p -> toward
  enters (largest of the smallest planar barycentric coordinate of `toward` at the corners
  off the support), where that direction is defined (|toward - p| > TOL of the triangle's
  size); of candidates within TOL of the best, and without `toward`, the lowest triangle
  index (pick_candidates, the tie-break also of core.uv_transfer's unfolding: of equally
  near patch triangles, the one the point lies most in front of).
The point itself is not changed (beyond the snap of coordinates <= TOL). Applied to the
guided dense map's final points (core.guided_base), the texture map's projected points
(core.texture_map) and the UV transfer's reference triangles (core.uv_transfer).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

TOL = 1e-9  # barycentric coordinates at most this are the border (snapped to 0); also the rule's tie margin


def _planar_barycentric(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """(m, 3) unclamped barycentric coordinates of p's projection into the planes of (a, b, c)."""
    e0, e1, d = b - a, c - a, p - a
    dot = lambda x, y: np.einsum("ij,ij->i", x, y)  # noqa: E731
    A, B, C, D, E = dot(e0, e0), dot(e0, e1), dot(e1, e1), dot(d, e0), dot(d, e1)
    det = A * C - B * B
    det = np.where(det > 0, det, np.inf)
    s, t = (C * D - B * E) / det, (A * E - B * D) / det
    return np.stack([1 - s - t, s, t], axis=1)


def canonical_triangles(vertices: np.ndarray, faces: np.ndarray, weld: np.ndarray | None, triangles: np.ndarray,
                        barycentric: np.ndarray, toward: np.ndarray | None = None,
                        allowed: np.ndarray | None = None, tol: float = TOL) -> tuple[np.ndarray, np.ndarray]:
    """(triangles (n,), barycentric (n, 3)) of the same points with every point on an edge or
    vertex named by the module's rule. vertices (n_A, 3), faces (m_A, 3): the source A (the
    positions the rule reads `toward` against); weld (n_A,): welded vertex of each vertex
    (core.laplacian.weld_mesh's weld or core.uv_islands._position_labels; None: no two
    vertices at one position); triangles (n,), barycentric (n, 3): the map; toward (n, 3)
    or None (module docstring); allowed (m_A,) bool or None: the only faces a point may be
    named by (the texture map's faces that carry texture; a point keeps its triangle when
    none holds its support)."""
    V = np.asarray(vertices, float)
    Fo = np.asarray(faces, np.int64)
    tri = np.asarray(triangles, np.int64).copy()
    bary = np.asarray(barycentric, float).copy()
    lab = np.arange(len(V)) if weld is None else np.asarray(weld, np.int64)
    on = bary > tol
    border = np.flatnonzero(~on.all(axis=1) & on.any(axis=1))
    if len(border) == 0:
        return tri, bary
    F = lab[Fo]
    ok = (F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])
    if allowed is not None:
        ok &= np.asarray(allowed, bool)
    b = np.where(on[border], bary[border], 0.0)
    b /= b.sum(axis=1, keepdims=True)
    sup = F[tri[border]]  # (k, 3) welded corners of the named triangles
    first = sup[np.arange(len(border)), np.argmax(on[border], axis=1)]  # a support vertex of each
    # candidate pairs (query, face): the faces around the first support vertex holding every support vertex
    m = len(F)
    good = np.flatnonzero(ok)
    VF = sp.csr_matrix((np.ones(3 * len(good)), (F[good].ravel(), np.repeat(good, 3))),
                       shape=(int(lab.max()) + 1, m))
    VF.sort_indices()  # each vertex's faces in ascending order: the lowest index comes first
    starts, ends = VF.indptr[first], VF.indptr[first + 1]
    cnt = ends - starts
    q = np.repeat(np.arange(len(border)), cnt)
    cand = VF.indices[np.repeat(starts, cnt) + np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)]
    Fc = F[cand]  # (pairs, 3)
    # new barycentric: each candidate corner takes the weight of the support vertex it is
    nb = np.zeros((len(q), 3))
    held = np.ones(len(q), bool)
    for k in range(3):
        wk, sk = b[q, k], sup[q, k]
        hit = Fc == sk[:, None]  # (pairs, 3)
        held &= ~(wk > 0) | hit.any(axis=1)
        nb += hit * wk[:, None]
    q, cand, nb, Fc = q[held], cand[held], nb[held], Fc[held]
    # the rule: the side `toward` lies on, where defined; else the lowest index (cand ascends per query)
    score = np.zeros(len(q))
    if toward is not None:
        T = np.asarray(toward, float)[border][q]
        C = V[Fo[cand]]  # (pairs, 3, 3)
        pb = _planar_barycentric(T, C[:, 0], C[:, 1], C[:, 2])
        score = np.where(nb > 0, np.inf, pb).min(axis=1)
        p = np.einsum("nk,nkd->nd", nb, C)
        size = np.linalg.norm(C[:, 1] - C[:, 0], axis=1) + np.linalg.norm(C[:, 2] - C[:, 0], axis=1)
        score = np.where(np.isfinite(score) & (np.linalg.norm(T - p, axis=1) > tol * size), score, 0.0)
    pick = pick_candidates(q, len(border), cand, score, tol=tol)
    has = pick >= 0
    sel = pick[has]
    tri[border[has]] = cand[sel]
    bary[border[has]] = nb[sel]
    return tri, bary


def pick_candidates(q: np.ndarray, n_q: int, cand: np.ndarray, score: np.ndarray, dist: np.ndarray | None = None,
                    dist_tol: float | np.ndarray = 0.0, tol: float = TOL) -> np.ndarray:
    """(n_q,) index into the pairs (q (k,) query, cand (k,) triangle) of each query's pick,
    -1 for a query without pairs: of its candidates the nearest (dist (k,), ties within
    dist_tol: scalar or per pair), of those the highest score (k,) (ties within tol), of
    those the lowest triangle index. The one tie-break of module's rule."""
    keep = np.ones(len(q), bool)
    if dist is not None:
        dmin = np.full(n_q, np.inf)
        np.minimum.at(dmin, q, dist)
        keep &= dist <= dmin[q] + dist_tol
    s = np.where(keep, score, -np.inf)
    best = np.full(n_q, -np.inf)
    np.maximum.at(best, q, s)
    keep &= s >= best[q] - tol
    low = np.full(n_q, np.iinfo(np.int64).max)
    np.minimum.at(low, q[keep], cand[keep])
    hit = np.flatnonzero(keep & (cand == low[q]))
    out = np.full(n_q, -1, np.int64)
    out[q[hit[::-1]]] = hit[::-1]  # the first such pair of each query
    return out


def neighbour_means(points: np.ndarray, faces: np.ndarray, weld: np.ndarray | None = None) -> np.ndarray:
    """(n, 3): for every target vertex the mean of its neighbours' points (points (n, 3), one
    per vertex of the target with faces (m, 3)), neighbours taken on the welded target (weld
    (n,) welded vertex of each vertex, None: as given), so seam copies get one answer: the
    `toward` of canonical_triangles. A vertex without neighbours gets its own point."""
    P = np.asarray(points, float)
    lab = np.arange(len(P)) if weld is None else np.asarray(weld, np.int64)
    n_w = int(lab.max()) + 1 if len(lab) else 0
    F = lab[np.asarray(faces, np.int64)]
    i, j = F.ravel(), F[:, [1, 2, 0]].ravel()
    keep = i != j
    i, j = i[keep], j[keep]
    A = sp.csr_matrix((np.ones(2 * len(i)), (np.r_[i, j], np.r_[j, i])), shape=(n_w, n_w))
    A.sum_duplicates()
    A.data[:] = 1.0  # each neighbour once (an edge of two faces is listed twice)
    first = np.full(n_w, -1, np.int64)
    first[lab[::-1]] = np.arange(len(lab))[::-1]
    Pw = P[np.maximum(first, 0)]
    deg = np.asarray(A.sum(axis=1)).ravel()
    M = np.where(deg[:, None] > 0, (A @ Pw) / np.maximum(deg, 1)[:, None], Pw)
    return M[lab]
