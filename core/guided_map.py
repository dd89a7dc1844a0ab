"""The dense map guided by corresponding functions (core.guides), for real characters (no bpy).

The shape-analogy inter-map (core.intermap) needs the two base shapes' spectra to agree; on
game characters (dozens of interpenetrating pieces, clothing, resolutions 3x apart, bodies
whose low eigenvalues differ 2x) they do not, and the map lost to a spatial nearest
neighbour. Here the guides (the motion descriptor, and the skin weights when the rig is
used) carry the semantics, the spectral bases the smoothness:

1. `guided_functional_map`: C (k0 x k0) = argmin ||C G_A - G_B||^2 + mu ||C L_A - L_B C||^2
   with G_X = Phi_X^T S_X guides_X the guides' coefficients (closed form, row by row);
2. `guided_zoomout`: ZoomOut from k0 to k1, each pointwise map read in the joint space
   [Phi_A C^T, w guides_A] vs [Phi_B, w guides_B] (so the guides keep steering the map while
   the basis grows); its last map moves B's matched poses onto A's (core.pose_alignment),
   which adds the two characters' positions in A's stacked poses to the joint space when a
   side is in several pieces or the rig is used (`uses_positions`, weight POSITION_WEIGHT:
   X Bot -> Y Bot rig off 0.895 -> 0.922 bone agreement, collapsed triangles 31 % -> 16 %,
   conformal median 3.2 -> 0.5; bodies rig on: flipped 19 % -> 7 %; but lion -> cat 0.0202
   -> 0.0222 score_p2p: on one-piece meshes of different builds the spectral embedding
   holds the map together and the positions only pull it towards the other's proportions);
3. `guided_pointmap`: every vertex of B to a point of A's surface: nearest vertex in the
   joint space (a coarse subset of A, then a walk on A's mesh), projection on the triangles
   around that vertex, then one implicit smoothing step of the mapped points over B's surface in A's
   "stacked" space (A's matched poses side by side, where parts touching in one pose are
   apart in another) and a projection back onto A there: the texture-facing clean-up that
   removes collapsed triangles (body pair 15 % -> 2 %).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .intermap import nearest_index
from .laplacian import connected_pieces, weld_mesh
from .mesh import Mesh
from .motion import ring_matrix
from .pointmap import closest_in_triangle
from .threads import each, spans

POSITION_WEIGHT = 3.0  # weight of the stacked positions in the joint space (as the guides')
K_INIT = 20  # basis size of the guided solve (ZoomOut then grows it to k1)
MU = 1e-3  # Laplacian commutativity weight (relative to the guides' energy)
ZOOM_STEP = 5
COARSE = 8000  # A vertices searched before the walk on A's mesh
# rig-on bone agreement without the guard / with slack 0.05, 0.1, 0.2: bodies 0.918 / 0.943,
# 0.935, 0.930 (conformal median 1.25 / 1.54, 1.36, 1.27); Soldier -> Michelle's body piece
# 0.876 / 0.922, 0.908, 0.888
GUARD_SLACK = 0.1
SMOOTH_RINGS = 1.0  # length of the smoothing step in B's mean edge lengths


def guided_functional_map(phi_A: np.ndarray, phi_B: np.ndarray, mass_A: np.ndarray, mass_B: np.ndarray,
                          evals_A: np.ndarray, evals_B: np.ndarray, guides_A: np.ndarray, guides_B: np.ndarray,
                          k: int = K_INIT, mu: float | None = None) -> np.ndarray:
    """(k, k) C (functions on A -> functions on B) minimising ||C G_A - G_B||^2 + mu'
    ||C L_A - L_B C||^2, G_X (k, p) the guides' coefficients in the first k functions,
    L_X the eigenvalue diagonals scaled by the k-th eigenvalue, mu' = mu tr(G_A G_A^T)
    (mu None: MU).
    phi_X (n_X, >= k) at the vertices, mass_X (n_X,) vertex areas, guides_X (n_X, p)."""
    GA = phi_A[:, :k].T @ (mass_A[:, None] * guides_A)
    GB = phi_B[:, :k].T @ (mass_B[:, None] * guides_B)
    lA, lB = np.asarray(evals_A, float)[:k], np.asarray(evals_B, float)[:k]
    scale = max(float(lA[-1]), float(lB[-1]), 1e-12)
    G = GA @ GA.T
    m = (MU if mu is None else mu) * np.trace(G)
    C = np.empty((k, k))
    for i in range(k):
        C[i] = np.linalg.solve(G + m * np.diag(((lB[i] - lA) / scale) ** 2), GA @ GB[i])
    return C


def uses_positions(welded_A, welded_B, rig: bool) -> bool:
    """Whether the stacked positions join the joint space (module docstring): the rig is
    used, or a side's welded base mesh (core.laplacian.WeldedMesh) is in several pieces."""
    return rig or any(connected_pieces(w.faces, len(w.vertices)) > 1 for w in (welded_A, welded_B))


def joint_embeddings(C: np.ndarray, phi_A: np.ndarray, phi_B: np.ndarray, guides_A: np.ndarray,
                     guides_B: np.ndarray, weight: float, extra=None) -> tuple[np.ndarray, np.ndarray]:
    """([phi_A C^T, s guides_A], [phi_B, s guides_B]) with s = weight sqrt(K_INIT): the guides
    weigh `weight` times the RMS row norm of a K_INIT-function spectral embedding. extra:
    (X_A (n_A, q), X_B (n_B, q), w) appended as w X_A, w X_B (the same numbers as
    concatenating afterwards, in one allocation)."""
    eA = phi_A[:, :C.shape[1]] @ C.T
    eB = phi_B[:, :C.shape[0]]
    if weight <= 0 and extra is None:
        return eA, eB
    s = weight * np.sqrt(K_INIT)
    more_A = ([(s, guides_A)] if weight > 0 else []) + ([(extra[2], extra[0])] if extra is not None else [])
    more_B = ([(s, guides_B)] if weight > 0 else []) + ([(extra[2], extra[1])] if extra is not None else [])
    return _scaled_columns(eA, more_A), _scaled_columns(eB, more_B)


def _scaled_columns(first: np.ndarray, scaled, rows: int = 4096) -> np.ndarray:
    """[first, s_1 X_1, s_2 X_2, ...] for scaled [(s_i, X_i)], written into one array, spans
    of `rows` rows side by side (core.threads: X Bot -> Y Bot's 35K x 219 is 61 MB written)."""
    out = np.empty((len(first), first.shape[1] + sum(X.shape[1] for _, X in scaled)))

    def part(ab):
        a, b = ab
        out[a:b, :first.shape[1]] = first[a:b]
        c = first.shape[1]
        for w, X in scaled:
            np.multiply(X[a:b], w, out=out[a:b, c:c + X.shape[1]])
            c += X.shape[1]

    each(part, spans(len(first), rows))
    return out


def guided_zoomout(C: np.ndarray, phi_A: np.ndarray, phi_B: np.ndarray, mass_B: np.ndarray, guides_A: np.ndarray,
                   guides_B: np.ndarray, weight: float, k_end: int, candidates_A: np.ndarray,
                   samples_B: np.ndarray, step: int = ZOOM_STEP) -> tuple[np.ndarray, np.ndarray]:
    """(C, T): ZoomOut of C (k, k) to (k_end, k_end) with every pointwise map read in the
    joint space (joint_embeddings), for the B vertices `samples_B` against A's
    `candidates_A`; T (len(samples_B),) the A vertex of each sample read from the final C."""
    from .nearest import CellIndex

    k = C.shape[0]
    pB, gB = phi_B[samples_B], guides_B[samples_B]
    mB = mass_B[samples_B] / mass_B[samples_B].sum()
    gA = guides_A[candidates_A]
    near = None
    while True:
        eA, eB = joint_embeddings(C, phi_A[candidates_A], pB, gA, gB, weight)
        if eA.shape[1] <= 16:
            near = nearest_index(eA, eB)
        else:  # the previous size's map bounds the search (the same answers, fewer cells scanned)
            near = CellIndex(eA).nearest(eB, hint=near)[0]
        T = candidates_A[near]
        if k >= k_end:
            return C, T
        k = min(k + step, k_end)
        C = pB[:, :k].T @ (mB[:, None] * phi_A[T, :k])


class SurfaceGraph:
    """A mesh welded (core.laplacian.weld_mesh; welded: its result when the caller has it,
    e.g. the base shape's LaplaceOperator.welded) with what the local searches need: rep
    (n_w,) one original vertex per welded vertex, ring1 (n_w, n_w) one-ring incl. self,
    vertex_faces (n_w, m_w) the welded faces around each vertex, faces (m_w, 3) welded,
    original_face (m_w,) their index in the mesh's faces."""

    def __init__(self, mesh: Mesh, welded=None):
        w = weld_mesh(mesh) if welded is None else welded
        n = len(w.vertices)
        self.weld, self.faces, self.original_face = w.weld, w.faces, w.kept_faces
        self.rep = np.full(n, -1, np.int64)
        self.rep[w.weld[::-1]] = np.arange(len(w.weld))[::-1]
        self.ring1 = ring_matrix(w.faces, n, 1)
        m = len(w.faces)
        self.vertex_faces = sp.csr_matrix((np.ones(3 * m), (w.faces.ravel(), np.repeat(np.arange(m), 3))),
                                          shape=(n, m))
        self.n = n


def _row_pairs(M: sp.csr_matrix, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(query index, column) for every nonzero of M's rows `rows` (query q reads row rows[q])."""
    starts, ends = M.indptr[rows], M.indptr[rows + 1]
    cnt = ends - starts
    q = np.repeat(np.arange(len(rows)), cnt)
    off = np.arange(cnt.sum()) - np.repeat(np.cumsum(cnt) - cnt, cnt)
    return q, M.indices[np.repeat(starts, cnt) + off]


def _best_per_query(q: np.ndarray, cost: np.ndarray, n_q: int) -> np.ndarray:
    """Index into q/cost of the lowest cost of each query 0..n_q-1 (q ascending, as _row_pairs
    gives it, every query present; of equal costs the first, NaN as +inf). One segmented
    minimum, no sort (the lexsort it replaces took 1.2 s of the X Bot -> Y Bot point map)."""
    cost = np.where(np.isnan(cost), np.inf, cost)
    starts = np.flatnonzero(np.r_[True, q[1:] != q[:-1]])
    hit = np.flatnonzero(cost <= np.minimum.reduceat(cost, starts)[q])
    first = np.ones(len(hit), bool)
    first[1:] = q[hit[1:]] != q[hit[:-1]]
    return hit[first]


def walk_to_nearest(g: SurfaceGraph, emb_w: np.ndarray, X: np.ndarray, start: np.ndarray,
                    max_steps: int = 32, chunk: int = 1024) -> np.ndarray:
    """(n,) welded vertex nearest each row of X (n, p) found by walking from `start` (n,)
    over g's one-rings in the space emb_w (n_w, p) until no neighbour is closer (distances
    ranked in float32, |v|^2 - 2 v.x). chunk: queries per pass (the answers do not depend on
    it; 1024 keeps the gathered rows in cache: X Bot -> Y Bot 0.21 -> 0.12 s against 4096);
    the chunks run side by side (core.threads)."""
    E = np.ascontiguousarray(emb_w, np.float32)
    ee = np.einsum("ij,ij->i", E, E)
    cur = np.asarray(start, np.int64).copy()

    def walk(s):  # one chunk of queries (the chunks side by side: core.threads)
        x, c = np.ascontiguousarray(X[s:s + chunk], np.float32), cur[s:s + chunk].copy()
        active = np.arange(len(c))  # the queries still walking (one that stayed put stays put)
        for _ in range(max_steps):
            q, v = _row_pairs(g.ring1, c[active])
            d = ee[v] - 2.0 * np.einsum("ij,ij->i", E[v], x[active[q]])
            nxt = v[_best_per_query(q, d, len(active))]
            moved = nxt != c[active]
            if not moved.any():
                break
            active = active[moved]
            c[active] = nxt[moved]
        cur[s:s + chunk] = c

    each(walk, range(0, len(X), chunk))
    return cur


def project_near(g: SurfaceGraph, emb_w: np.ndarray, X: np.ndarray, start: np.ndarray,
                 chunk: int = 1024) -> tuple[np.ndarray, np.ndarray]:
    """(welded face (n,), barycentric (n, 3)): the closest point to each row of X (n, p) on
    the faces around the welded vertex start (n,) (a vertex nearest to it: walk_to_nearest)
    of the surface embedded by emb_w (n_w, p). chunk: queries per pass (the answers do not
    depend on it; X Bot -> Y Bot's 219-column embedding 0.53-0.73 s with 4096, 0.38 s with 1024;
    the chunks run side by side, core.threads)."""
    F = g.faces
    face = np.empty(len(X), np.int64)
    bary = np.empty((len(X), 3))

    def project(s):  # one chunk of queries (the chunks side by side: core.threads)
        x, c = X[s:s + chunk], start[s:s + chunk]
        q, f = _row_pairs(g.vertex_faces, c)
        uf, inv = np.unique(f, return_inverse=True)  # the faces this chunk needs, once each
        E0, E1, E2 = emb_w[F[uf, 0]], emb_w[F[uf, 1]], emb_w[F[uf, 2]]
        e0, e1 = E1 - E0, E2 - E0
        dot = lambda u, v: np.einsum("ij,ij->i", u, v)  # noqa: E731
        fa, fb, fc = dot(e0, e0)[inv], dot(e0, e1)[inv], dot(e1, e1)[inv]
        d0 = E0[inv] - x[q]  # V0 - y for every (query, face) pair
        d2, bc = closest_in_triangle(fa, fb, fc, dot(e0[inv], d0), dot(e1[inv], d0), dot(d0, d0))
        best = _best_per_query(q, d2, len(c))
        face[s:s + chunk] = f[best]
        bary[s:s + chunk] = bc[best]

    each(project, range(0, len(X), chunk))
    return face, bary


def on_faces(faces: np.ndarray, face: np.ndarray, bary: np.ndarray, values: np.ndarray,
             chunk: int = 4096) -> np.ndarray:
    """(n, d): values (n_v, d) at the points (face (n,) into faces (m, 3), barycentric (n, 3)),
    the chunks of points side by side (core.threads; each row the same numbers as one einsum)."""
    out = np.empty((len(face), values.shape[1]))

    def part(s):
        out[s:s + chunk] = np.einsum("nk,nkd->nd", bary[s:s + chunk], values[faces[face[s:s + chunk]]])

    each(part, range(0, len(face), chunk))
    return out


def per_welded(weld: np.ndarray, fn, *rows):
    """fn(*rows) (each array with one row per vertex of a mesh) computed once per welded
    vertex (weld (n,): core.laplacian.weld_mesh's) when every array is the same on all
    copies of each welded vertex (a seam vertex split by the UV import: the same query,
    the same answer), else on all rows; fn's outputs (arrays, one row per query, or a tuple
    of them) come back with one row per vertex. Y Bot: 35434 vertices, 27850 welded."""
    rep = np.full(int(weld.max()) + 1 if len(weld) else 0, -1, np.int64)
    rep[weld[::-1]] = np.arange(len(weld))[::-1]
    same = rep[weld]
    copy = np.flatnonzero(same != np.arange(len(weld)))  # the rows that are not their welded vertex's first
    if len(rep) == len(weld) or not all(np.array_equal(a[same[copy]], a[copy]) for a in rows):
        return fn(*rows)
    out = fn(*[_rows(a, rep) for a in rows])
    return tuple(o[weld] for o in out) if isinstance(out, tuple) else out[weld]


def _rows(a: np.ndarray, index: np.ndarray, chunk: int = 4096) -> np.ndarray:
    """a[index] (rows), gathered in spans of `chunk` rows side by side (core.threads) when a
    is wide (the joint embeddings: 27850 x 219 rows of Y Bot's), else at once."""
    if a.ndim != 2 or a.shape[1] < 16:
        return a[index]
    out = np.empty((len(index), a.shape[1]), a.dtype)
    each(lambda ab: np.take(a, index[ab[0]:ab[1]], axis=0, out=out[ab[0]:ab[1]]), spans(len(index), chunk))
    return out


def nearest_start(g: SurfaceGraph, emb_w: np.ndarray, X: np.ndarray, seed: int = 0) -> np.ndarray:
    """(n,) welded vertex of A nearest each row of X in emb_w: brute force over at most
    COARSE welded vertices (a seeded subset), then walk_to_nearest."""
    if g.n > COARSE:
        sub = np.sort(np.random.default_rng(seed).choice(g.n, COARSE, replace=False))
    else:
        sub = np.arange(g.n)
    start = sub[nearest_index(emb_w[sub], X)]
    return walk_to_nearest(g, emb_w, X, start)


def mean_edge(mesh: Mesh) -> float:
    """Mean edge length of `mesh` scaled to unit total area (its resolution, scale free)."""
    f, v = mesh.faces, mesh.vertices
    e = np.linalg.norm(v[f[:, [1, 2, 0]]] - v[f], axis=2)
    return float(e.mean() / np.sqrt(max(mesh.total_area(), 1e-300)))


def smoothing_operator(mesh_B: Mesh, length: float, welded=None):
    """(weld (n_B,), solve, mass): one implicit heat step (S + t W)^-1 S on B's welded mesh
    (robust Laplacian, unit area), t = length^2 (length in units of sqrt(area)); welded:
    weld_mesh(mesh_B) when the caller has it."""
    import robust_laplacian

    w = weld_mesh(mesh_B) if welded is None else welded
    v = w.vertices
    area = 0.5 * np.linalg.norm(np.cross(v[w.faces[:, 1]] - v[w.faces[:, 0]], v[w.faces[:, 2]] - v[w.faces[:, 0]]),
                                axis=1).sum()
    v = (v - v.mean(0)) / np.sqrt(max(area, 1e-300))
    L, M = robust_laplacian.mesh_laplacian(v, w.faces)
    S = sp.diags(np.asarray(M.diagonal()).ravel())
    solve = spla.factorized(sp.csc_matrix(S + length ** 2 * L))
    return w.weld, solve, S


def smoothing_ahead(mesh_B: Mesh, welded=None, smooth_rings: float | None = None):
    """A Future (core.threads.ahead) of guided_pointmap's smoothing operator for B
    (smoothing_operator(mesh_B, smooth_rings * mean_edge(mesh_B), welded); smooth_rings None:
    SMOOTH_RINGS), which needs no map: started before the searches, its robust Laplacian
    (which holds the GIL) and factorisation run beside them instead of after (the same numbers)."""
    from .threads import ahead

    rings = SMOOTH_RINGS if smooth_rings is None else smooth_rings
    return ahead(lambda: smoothing_operator(mesh_B, rings * mean_edge(mesh_B), welded), name="shapecoll-smoothing")


def smooth_on(mesh_B: Mesh, P: np.ndarray, length: float, welded=None, operator=None) -> np.ndarray:
    """(n_B, p): the points P (n_B, p) (one per vertex of B) after one implicit heat step of
    `length` over B's surface (smoothing_operator; welded: weld_mesh(mesh_B) when the caller
    has it; operator: smoothing_operator(mesh_B, length, welded)'s result when the caller has
    it, or a Future of it); vertices welded together share the result."""
    if operator is None:
        operator = smoothing_operator(mesh_B, length, welded)
    weld, solve, S = operator.result() if hasattr(operator, "result") else operator
    nw = S.shape[0]
    cnt = np.maximum(np.bincount(weld, minlength=nw), 1).astype(float)
    Pw = np.zeros((nw, P.shape[1]))
    np.add.at(Pw, weld, P)
    Pw /= cnt[:, None]
    return solve(S @ Pw)[weld]  # every column in one call (X Bot -> Y Bot's 36: 0.26 -> 0.09 s)


def guided_pointmap(mesh_A: Mesh, mesh_B: Mesh, emb_A: np.ndarray, emb_B: np.ndarray,
                    stack_A: np.ndarray | None, smooth_rings: float | None = None, seed: int = 0,
                    guard: slice | None = None, graph: SurfaceGraph | None = None,
                    welded_B=None, smoothing=None) -> tuple[np.ndarray, np.ndarray]:
    """(triangles (n_B,) into mesh_A.faces, barycentric (n_B, 3)): each row of emb_B (n_B, p)
    to its point on A's surface embedded by emb_A (n_A, p) (nearest_start, then project_near),
    then, with stack_A (n_A, q) and smooth_rings > 0, those points smoothed over B in the
    space stack_A (smooth_on) and projected back onto A there (module docstring; smooth_rings
    None: SMOOTH_RINGS). guard: columns of the embeddings (the rig's skin weights) the
    smoothing must not cross: a vertex keeps its unsmoothed point where the smoothed one
    is farther from it in those columns than 1 + GUARD_SLACK times, plus GUARD_SLACK times
    their RMS row norm on B (smoothing across a bone border would undo the rig's say).
    graph: SurfaceGraph(mesh_A), welded_B: weld_mesh(mesh_B), smoothing:
    smoothing_ahead(mesh_B, welded_B, smooth_rings) (the smoothing step's operator, a Future),
    when the caller has them.
    The searches run once per welded vertex of B where the queries allow (per_welded)."""
    smooth_rings = SMOOTH_RINGS if smooth_rings is None else smooth_rings
    g = SurfaceGraph(mesh_A) if graph is None else graph
    wB = weld_mesh(mesh_B) if welded_B is None else welded_B
    ew = emb_A[g.rep]
    face, bary = per_welded(wB.weld, lambda E: project_near(g, ew, E, nearest_start(g, ew, E, seed)), emb_B)
    if stack_A is None or smooth_rings <= 0:
        return g.original_face[face], bary
    sw = stack_A[g.rep]
    P = per_welded(wB.weld, lambda f_, b_: on_faces(g.faces, f_, b_, sw), face, bary)
    # the step spans `smooth_rings` of B's edges (one of A's, when A is the coarser, smoothed
    # more and collapsed more: Soldier -> Michelle 43 % -> 47 % of B's triangles)
    X = smooth_on(mesh_B, P, None if smoothing is not None else smooth_rings * mean_edge(mesh_B), wB, smoothing)
    corner = g.faces[face, np.argmax(bary, axis=1)]
    face1, bary1 = per_welded(wB.weld, lambda Xq, c: project_near(g, sw, Xq, walk_to_nearest(g, sw, Xq, c)), X, corner)
    if guard is not None:
        gA, gB = ew[:, guard], emb_B[:, guard]

        def off(f_, b_):  # distance in the guarded columns of each point from its vertex of B
            return per_welded(wB.weld, lambda f, b, y: np.linalg.norm(on_faces(g.faces, f, b, gA) - y, axis=1),
                              f_, b_, gB)

        r0, r1 = off(face, bary), off(face1, bary1)
        keep = r1 > r0 * (1 + GUARD_SLACK) + GUARD_SLACK * np.sqrt(np.mean(np.sum(gB * gB, axis=1)))
        face1 = np.where(keep, face, face1)
        bary1 = np.where(keep[:, None], bary, bary1)
    return g.original_face[face1], bary1
