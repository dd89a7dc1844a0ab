"""Closest points on triangle meshes (no bpy): used to read a map's points on a surface.

    closest_points_on_triangles(p, a, b, c) -> (points (k, 3), barycentric (k, 3))
    project_to_surface(vertices, faces, points, face_subset=None) -> (triangles, barycentric, distances)
"""
from __future__ import annotations

import itertools
import threading

import numpy as np
from scipy.spatial import cKDTree

from . import threads
from .content_memo import Memo, digest
from .errors import ShapeCollError


class SurfaceProjectionError(ShapeCollError):
    """Nothing to project on."""

def closest_points_on_triangles(p: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray):
    """Closest point of triangle (a, b, c) to p, row by row (all (k, 3)).

    Returns (points (k, 3), barycentric (k, 3)) with points = bary @ [a, b, c]. Degenerate
    triangles fall back to their best edge/vertex through the same region tests.
    """
    p, a, b, c = (np.asarray(x, float) for x in (p, a, b, c))
    ab, ac, ap = b - a, c - a, p - a
    d1 = np.einsum("ij,ij->i", ab, ap)
    d2 = np.einsum("ij,ij->i", ac, ap)
    bp = p - b
    d3 = np.einsum("ij,ij->i", ab, bp)
    d4 = np.einsum("ij,ij->i", ac, bp)
    cp = p - c
    d5 = np.einsum("ij,ij->i", ab, cp)
    d6 = np.einsum("ij,ij->i", ac, cp)
    k = len(p)
    # the Voronoi region of the closest point, the first of these tests that holds: vertex a,
    # b, c, edge ab, ac, bc, the face (6); each row's coordinates are computed in its region only
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4
    region = np.full(k, 6, np.int8)
    region[(va <= 0) & ((d4 - d3) >= 0) & ((d5 - d6) >= 0)] = 5
    region[(vb <= 0) & (d2 >= 0) & (d6 <= 0)] = 4
    region[(vc <= 0) & (d1 >= 0) & (d3 <= 0)] = 3
    region[(d6 >= 0) & (d5 <= d6)] = 2
    region[(d3 >= 0) & (d4 <= d3)] = 1
    region[(d1 <= 0) & (d2 <= 0)] = 0
    bary = np.zeros((k, 3))
    with np.errstate(divide="ignore", invalid="ignore"):
        for r in range(3):
            bary[region == r, r] = 1.0
        i = np.flatnonzero(region == 3)
        v = d1[i] / (d1[i] - d3[i])
        bary[i, 0], bary[i, 1] = 1 - v, v
        i = np.flatnonzero(region == 4)
        w = d2[i] / (d2[i] - d6[i])
        bary[i, 0], bary[i, 2] = 1 - w, w
        i = np.flatnonzero(region == 5)
        w2 = (d4[i] - d3[i]) / ((d4[i] - d3[i]) + (d5[i] - d6[i]))
        bary[i, 1], bary[i, 2] = 1 - w2, w2
        i = np.flatnonzero(region == 6)
        denom = va[i] + vb[i] + vc[i]
        vv = vb[i] / denom
        ww = vc[i] / denom
        bary[i, 0], bary[i, 1], bary[i, 2] = 1 - vv - ww, vv, ww
    bad = ~np.isfinite(bary).all(axis=1)
    bary[bad] = np.array([1.0, 0, 0])  # fully degenerate (zero-length) triangle: its vertex
    pts = bary[:, :1] * a + bary[:, 1:2] * b + bary[:, 2:] * c
    return pts, bary


def _corners(tv: np.ndarray, ti: np.ndarray):
    """(a, b, c), each (k, 3): the corners of triangles tv[ti] (tv (m, 3, 3)); one gather
    (np.take is several times faster than tv[ti, 0], tv[ti, 1], tv[ti, 2] here)."""
    g = np.take(tv, ti, axis=0)
    return g[:, 0], g[:, 1], g[:, 2]


def _planar_barycentric(p, a, b, c):
    """Unclamped barycentric coordinates of p projected into the plane of (a, b, c), (k, 3)."""
    e0, e1, ep = b - a, c - a, p - a
    d00 = np.einsum("ij,ij->i", e0, e0)
    d01 = np.einsum("ij,ij->i", e0, e1)
    d11 = np.einsum("ij,ij->i", e1, e1)
    d20 = np.einsum("ij,ij->i", ep, e0)
    d21 = np.einsum("ij,ij->i", ep, e1)
    den = d00 * d11 - d01 * d01
    with np.errstate(divide="ignore", invalid="ignore"):
        v = (d11 * d20 - d01 * d21) / den
        w = (d00 * d21 - d01 * d20) / den
    out = np.column_stack([1 - v - w, v, w])
    out[~np.isfinite(out).all(axis=1)] = np.nan
    return out


def _query_arrays(vertices, faces, points, face_subset, who: str):
    """(vertices (n, 3) float, faces (m, 3) int64, points (k, 3) float, face ids searched) of a
    projection's inputs; raises SurfaceProjectionError naming `who` when no face is searched."""
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    pts = np.asarray(points, float).reshape(-1, 3)
    ids = np.arange(len(f)) if face_subset is None else np.asarray(face_subset, np.int64)
    if len(ids) == 0:
        raise SurfaceProjectionError(f"{who}: no triangles to project on")
    return v, f, pts, ids


def _first_minimum(q: np.ndarray, d: np.ndarray) -> np.ndarray:
    """Index (into q/d) of the lowest d of each run of equal q (q sorted ascending; of equal
    values the first, NaN as +inf): what a stable lexsort by (q, d) picks, by one segmented
    minimum instead of a sort."""
    cost = np.where(np.isnan(d), np.inf, d)
    starts = np.flatnonzero(np.r_[True, q[1:] != q[:-1]])
    hit = np.flatnonzero(cost <= np.repeat(np.minimum.reduceat(cost, starts), np.diff(np.r_[starts, len(q)])))
    first = np.ones(len(hit), bool)
    first[1:] = q[hit[1:]] != q[hit[:-1]]
    return hit[first]


CHUNK = 4096  # fewest query points in a piece of work handed to a thread (core.threads.spans)


class _TriangleIndex:
    """What project_to_surface searches, built once for any number of queries: the faces'
    corners, centroids, radii and bounding boxes, a KD-tree of the centroids and, per size
    class (radii a factor 2 apart), a KD-tree of that class's centroids (made on first use;
    safe to share between threads)."""

    def __init__(self, v: np.ndarray, f: np.ndarray, ids: np.ndarray):
        self.ids = ids
        self.tv = v[f[ids]]
        self.cen = self.tv.mean(axis=1)
        self.rad = np.linalg.norm(self.tv - self.cen[:, None], axis=2).max(axis=1)
        self.lo, self.hi = self.tv.min(axis=1), self.tv.max(axis=1)
        self.tree = cKDTree(self.cen)
        rad = self.rad
        r_min = max(float(rad[rad > 0].min()) if (rad > 0).any() else 1.0, 1e-300)
        cls = np.floor(np.log2(np.maximum(rad, r_min) / r_min)).astype(np.int64)
        self.classes = [(c, np.flatnonzero(cls == c)) for c in np.unique(cls)]
        self.r_class = {c: float(rad[members].max()) for c, members in self.classes}
        self._trees: dict = {}
        self._lock = threading.Lock()

    def build_trees(self) -> "_TriangleIndex":
        """Every size class's KD-tree made now (a warm-up: queries then find them)."""
        for c, members in self.classes:
            self.class_tree(c, members)
        return self

    def class_tree(self, c, members):
        """The KD-tree of size class c's centroids (the whole tree when the class is every face)."""
        if len(members) == len(self.ids):
            return self.tree
        with self._lock:
            if c not in self._trees:
                self._trees[c] = cKDTree(self.cen[members])
            return self._trees[c]


_INDEXES = Memo(2)  # the last triangle indexes, by content (core.uv_prepare builds one ahead)


def triangle_index(vertices: np.ndarray, faces: np.ndarray, face_subset: np.ndarray | None = None) -> _TriangleIndex:
    """What project_to_surface(vertices, faces, ..., face_subset) searches, kept by content
    (pass it as its index=): a projection onto the same triangles, later or elsewhere, reuses it."""
    v, f, _, ids = _query_arrays(vertices, faces, np.zeros((0, 3)), face_subset, "triangle_index")
    return _INDEXES.get(digest("index", v, f, ids), lambda: _TriangleIndex(v, f, ids))


def _project_chunk(index: _TriangleIndex, pts: np.ndarray, slack: float, n_candidates: int):
    """project_to_surface's search for the points pts (k, 3) on `index` (each point's answer
    is its own: chunks of the queries give the same answers as all at once).
    Returns (positions into index.ids (k,), barycentric (k, 3), distances (k,))."""
    tv, cen, rad, lo, hi, tree = index.tv, index.cen, index.rad, index.lo, index.hi, index.tree
    n_ids = len(index.ids)

    def near(qi, ti):
        p = pts[qi]
        return np.linalg.norm(p - np.clip(p, lo[ti], hi[ti]), axis=1) <= best_d[qi] * (1 + 1e-9) + slack

    kc = min(n_candidates, n_ids)
    dk, cand = tree.query(pts, k=kc)
    cand = np.asarray(cand).reshape(len(pts), kc)
    # every triangle not among a query's kc candidates has its centroid at least the kc-th
    # distance away (all tested when kc covers every triangle)
    d_kth = np.asarray(dk, float).reshape(len(pts), kc)[:, -1] if kc < n_ids else np.full(len(pts), np.inf)
    best_d = np.full(len(pts), np.inf)
    best_t = np.zeros(len(pts), np.int64)
    best_b = np.zeros((len(pts), 3))

    def test(qi, ti):
        q, bb = closest_points_on_triangles(pts[qi], *_corners(tv, ti))
        d = np.linalg.norm(q - pts[qi], axis=1)
        first = _first_minimum(qi, d)  # per query, the best of this batch
        qf, df = qi[first], d[first]
        better = df < best_d[qf]
        best_d[qf[better]] = df[better]
        best_t[qf[better]] = ti[first][better]
        best_b[qf[better]] = bb[first][better]

    # the nearest-centroid candidate first, then the others that can beat it (kept in their
    # order: of equal distances the nearer centroid's triangle is kept, as when all are tested)
    test(np.arange(len(pts)), cand[:, 0])
    if kc > 1:
        qi = np.repeat(np.arange(len(pts)), kc - 1)
        ti = cand[:, 1:].ravel()
        keep = near(qi, ti)
        test(qi[keep], ti[keep])
    # exact pass: triangles that could still be closer than the bound. Triangles are grouped
    # by size (radius classes a factor 2 apart), each class with its own KD-tree, so a ball
    # query of radius d0 + (largest radius in the class) stays small.
    open_q = np.flatnonzero(best_d > 0)
    if len(open_q):
        for c, members in index.classes:
            r_c = index.r_class[c]
            # a triangle of this class outside the candidates is at least d_kth - r_c away:
            # only the queries whose bound is above that can find a closer one here
            q_c = open_q[best_d[open_q] >= (d_kth[open_q] - r_c) * (1 - 1e-9)]
            if not len(q_c):
                continue
            sub_tree = index.class_tree(c, members)
            # queries with no centroid of the class in their ball are left out (one cheap
            # nearest-neighbour query with an upper bound)
            reach = (best_d[q_c] + r_c) * (1 + 1e-9) + slack
            dn, _ = sub_tree.query(pts[q_c], k=1, distance_upper_bound=float(reach.max()))
            q_c = q_c[dn <= reach]
            if not len(q_c):
                continue
            lists = sub_tree.query_ball_point(pts[q_c], best_d[q_c] + r_c, return_sorted=False)
            lens = np.fromiter((len(x) for x in lists), np.int64, len(lists))
            if not lens.sum():
                continue
            qi = np.repeat(q_c, lens)
            ti = members[np.fromiter(itertools.chain.from_iterable(lists), np.int64, int(lens.sum()))]
            keep = np.linalg.norm(cen[ti] - pts[qi], axis=1) - rad[ti] <= best_d[qi]
            keep[keep] = near(qi[keep], ti[keep])
            if keep.any():
                test(qi[keep], ti[keep])
    return best_t, best_b, best_d


def project_to_surface(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray,
                       face_subset: np.ndarray | None = None, n_candidates: int = 8, index=None):
    """Closest point on a triangle mesh for each query point (exact).

    vertices (n, 3), faces (m, 3), points (k, 3); face_subset: optional face indices to
    search among. A first pass over the `n_candidates` triangles with the nearest centroids
    gives an upper bound d0 of the distance; then every triangle that can be closer (its
    centroid within d0 + its circumradius-like radius, found with a KD-tree ball query, and
    the few oversized triangles always) is tested exactly, unless its bounding box is
    already farther than the bound. Returns (triangles (k,) into
    `faces`, barycentric (k, 3), distances (k,)). The queries are answered in one chunk per
    thread of core.threads (at least CHUNK points each; KD-tree searches and array loops release
    the GIL); every point's answer is its own, the same in any chunking. index: the
    triangle_index of these vertices, faces and face_subset when the caller has it (kept by
    content, e.g. built ahead by core.uv_prepare).
    """
    v, f, pts, ids = _query_arrays(vertices, faces, points, face_subset, "project_to_surface")
    if len(pts) == 0:
        return np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0)
    if index is None:
        index = _TriangleIndex(v, f, ids)
    elif len(index.ids) != len(ids) or not np.array_equal(index.ids, ids):
        raise SurfaceProjectionError("project_to_surface: the index given is of other triangles")
    # a pair whose bounding-box distance exceeds the bound by more than rounding can be
    # (is farther than the best so far) is not tested: it could not change the answer
    slack = 1e-12 * max(float(np.abs(index.tv).max()), float(np.abs(pts).max()), 1e-300)
    parts = threads.each(lambda ab: _project_chunk(index, pts[ab[0]:ab[1]], slack, n_candidates),
                         threads.spans(len(pts), CHUNK))
    best_t, best_b, best_d = (np.concatenate(x) for x in zip(*parts))
    return ids[best_t], best_b, best_d


def project_facing(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, normals: np.ndarray,
                   face_subset: np.ndarray | None = None, n_candidates: int = 32, min_cos: float = 0.0):
    """Closest point on a triangle mesh among the triangles that face the same way.

    For each query point (k, 3) with a direction `normals` (k, 3), the closest point among
    the `n_candidates` triangles (of `face_subset`, or all) with the nearest centroids whose
    unit normal has a cosine > `min_cos` with it: a surface close to the mesh is carried onto
    the layer it lies against, not onto the far side of a thin part. A query with no facing
    candidate gets its exact closest point (project_to_surface). Returns (triangles (k,) into
    `faces`, barycentric (k, 3)).
    """
    v, f, pts, ids = _query_arrays(vertices, faces, points, face_subset, "project_facing")
    return project_facing_groups(v, f, pts, normals, [(np.arange(len(pts)), ids)], n_candidates, min_cos)


_FACING = Memo(2)  # facing_triangles' answers, by content (core.uv_prepare asks ahead)


def facing_triangles(vertices: np.ndarray, faces: np.ndarray):
    """((m, 3, 3) corners, (m, 3) unit normals, (m, 3) centroids, (m,) radii) of every
    triangle: what project_facing_groups reads of the surface (read-only; kept by content)."""
    v, f = np.asarray(vertices, float), np.asarray(faces, np.int64)

    def parts():
        tv = v[f]
        fn = np.cross(tv[:, 1] - tv[:, 0], tv[:, 2] - tv[:, 0])
        fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
        cen = tv.mean(axis=1)
        rad = np.linalg.norm(tv - cen[:, None], axis=2).max(axis=1)
        for a in (tv, fn, cen, rad):
            a.setflags(write=False)
        return tv, fn, cen, rad

    return _FACING.get(digest("facing", v, f), parts)


def project_facing_groups(vertices: np.ndarray, faces: np.ndarray, points: np.ndarray, normals: np.ndarray,
                          groups, n_candidates: int = 32, min_cos: float = 0.0):
    """project_facing for several groups of queries at once: groups [(rows, face_subset)],
    rows indices into points (k, 3) / normals (k, 3), face_subset the face ids that group
    searches (every row in at most one group). Each row's answer is project_facing(...,
    points[rows], normals[rows], face_subset)'s, bit for bit (each group's candidates from
    its own KD-tree, all groups' candidates tested in one pass: the texture map's ~40 groups
    of a few hundred points cost 0.55 s one by one). Returns (triangles (k,) into `faces`,
    barycentric (k, 3)); rows of no group get triangle 0, barycentric 0."""
    v, f = np.asarray(vertices, float), np.asarray(faces, np.int64)
    pts = np.asarray(points, float).reshape(-1, 3)
    qn = np.asarray(normals, float).reshape(-1, 3)
    qn = qn / np.maximum(np.linalg.norm(qn, axis=1, keepdims=True), 1e-300)
    tri = np.zeros(len(pts), np.int64)
    bb = np.zeros((len(pts), 3))
    groups = [(np.asarray(r, np.int64), np.asarray(i, np.int64)) for r, i in groups]
    groups = [(r, i) for r, i in groups if len(r)]
    if not groups:
        return tri, bb
    for _, ids in groups:
        if len(ids) == 0:
            raise SurfaceProjectionError("project_facing: no triangles to project on")
    tv, fn, cen, rad = facing_triangles(v, f)

    def candidates(group):  # one group's nearest centroids (the groups side by side: core.threads)
        rows, ids = group
        k = min(n_candidates, len(ids))
        dc, cand = cKDTree(cen[ids]).query(pts[rows], k=k)
        return k, rows, ids[np.asarray(cand).reshape(len(rows), k)], np.asarray(dc, float).reshape(len(rows), k)

    by_k: dict = {}  # candidates per candidate count: (rows, (r, k) face ids, (r, k) centroid distances)
    for k, rows, cand, dc in threads.each(candidates, groups):
        by_k.setdefault(k, []).append((rows, cand, dc))
    none_rows = []
    for k, parts in by_k.items():
        rows = np.concatenate([p[0] for p in parts])
        cand = np.concatenate([p[1] for p in parts])
        dc = np.concatenate([p[2] for p in parts])
        # every row's answer is its own: one span of rows per thread (core.threads)
        for (a, b), (t_k, b_k, none) in zip(*_spread(lambda a, b: _facing_tests(
                tv, fn, rad, pts[rows[a:b]], qn[rows[a:b]], cand[a:b], dc[a:b], min_cos), len(rows))):
            tri[rows[a:b]], bb[rows[a:b]] = t_k, b_k
            none_rows.append(rows[a:b][none])
    none = np.zeros(len(pts), bool)
    none[np.concatenate(none_rows)] = True
    if none.any():  # no facing candidate: the exact closest point among the group's triangles (side by side)
        todo = [(rows[none[rows]], ids) for rows, ids in groups if none[rows].any()]
        for (r, _), (t_r, b_r, _) in zip(todo, threads.each(lambda g: project_to_surface(v, f, pts[g[0]],
                                                                                          face_subset=g[1]), todo)):
            tri[r], bb[r] = t_r, b_r
    return tri, bb


def _spread(fn, n: int, min_size: int = CHUNK // 2):
    """(spans, [fn(a, b) for each span]) over threads.spans(n, min_size), side by side."""
    cuts = threads.spans(n, min_size)
    return cuts, threads.each(lambda ab: fn(*ab), cuts)


def _facing_tests(tv, fn, rad, pts, qn, cand, dc, min_cos):
    """project_facing's tests of the queries pts (r, 3) with unit directions qn (r, 3)
    against their candidate faces cand (r, k) (nearest centroid first, at distances dc
    (r, k)): (triangle (r,), barycentric (r, 3), (r,) bool no facing candidate)."""
    n, k = cand.shape
    ti = cand.ravel()
    facing = np.einsum("ij,ij->i", fn[ti], qn[np.repeat(np.arange(n), k)]) > min_cos
    # the candidates are tested nearest centroid first; one whose centroid is farther than
    # the best facing distance so far plus its radius cannot be closer, and is not tested
    d = np.full(len(ti), np.inf)
    bary = np.zeros((len(ti), 3))
    first = min(k, 8)
    test = facing.reshape(n, k).copy()
    test[:, first:] = False
    for rnd in range(2):
        if rnd == 1:
            bound = d.reshape(n, k)[:, :first].min(axis=1)
            test = facing.reshape(n, k) & (dc - rad[cand] <= bound[:, None] * (1 + 1e-9))
            test[:, :first] = False
        t = np.flatnonzero(test.ravel())
        qi = t // k
        q, bary[t] = closest_points_on_triangles(pts[qi], *_corners(tv, ti[t]))
        d[t] = np.linalg.norm(q - pts[qi], axis=1)
    d = d.reshape(n, k)
    j = d.argmin(axis=1)
    pick = np.arange(n) * k + j
    return ti[pick], bary[pick], ~np.isfinite(d[np.arange(n), j])
