"""The map a texture is carried through: the dense map made smooth, and coherent per piece (no bpy).

    texture_map(source_vertices, source_faces, target_vertices, target_faces, triangles,
                barycentric) -> TextureMap

The dense map (for every TARGET vertex a point on the SOURCE: triangles (n_B,), barycentric
(n_B, 3)) is judged by bone agreement, a per-vertex score; a texture also needs neighbours
to stay neighbours. On game characters the dense map clusters (many target vertices on a
few source points: the texture collapses), folds (flips) and tears, and pieces of the
target land on the neighbouring piece of the source (a bot's waist on the joint sphere).
What the texture is carried through instead, on the welded target:

1. a large region whose image is mirrored (flipped triangles, connected, >= MIRRORED of the
   area: Soldier -> Michelle's right shin, 10 % of her surface, 70 % flipped) gets the best
   proper similarity of its vertices onto their images instead, when after steps 3-5 that
   folds (collapses or flips) less of its area than the smoothed images do;
2. each target piece may land only on the source pieces it owns: the one most of its
   vertices map to, plus every source piece for which it is the largest contributor (at
   least OWN_SHARE of its vertices): a piece's stray vertices do not go to a neighbour's
   piece, while a one-piece body still spreads over a many-piece source;
3. the best similarity (scale, rotation, translation; area-weighted Umeyama, strays left
   out) from the target to its mapped points;
4. the residual displacement (mapped point - similarity image) smoothed by a screened
   Poisson filter, (W + t L) r' = W r with the intrinsic-Delaunay Laplacian L of the target
   (robust-laplacian), W its lumped mass but 0 at stray vertices (mapped onto a piece not
   owned: their residual is filled in from their neighbours), t = (SMOOTHING x bounding-box
   diagonal)^2; pieces do not exchange information (L is block-diagonal over the pieces);
5. the smoothed points projected onto the owned pieces (core.surface_points.project_facing_groups:
   the nearest triangle facing the same way as the target's normal there), a point on an
   edge or vertex named by core.triangle_naming's rule (not by the search's rounding).

With the source's UVs given, source triangles that carry no texture are left out: a UV island
whose texel density (UV area / surface area) is below HIDDEN of its source piece's (a cap
closing a piece where it meets another, drawn by the artist as a speck of the atlas:
Soldier's head piece is closed at the neck by a cap of 13 % of its area on 0.3 % of its UV
area, density 1/50 of the rest, and the dense map lays 77 % of Michelle's head vertices
there). Target vertices whose dense image lies on such a triangle are strays (their residual
is filled in from their neighbours) and no point is projected onto one. The test below does
not count them (an exact map lands on the specks it should: a cap reads the cap).

The result is used only when its image has fewer folded (collapsed or flipped) target
triangles than the dense map's (core.metrics.fold_shares' test); an exact map keeps itself, and
so does a map that puts every target vertex at its own place (a character onto itself).
The dense map itself (p2p npz, bone agreement) is not changed.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse import csgraph
from scipy.sparse.linalg import splu

from .content_memo import Memo, digest
from .errors import MeshError
from .metrics import COLLAPSE_RATIO
from .surface_points import project_facing_groups
from .threads import ahead
from .triangle_naming import canonical_triangles, neighbour_means

SMOOTHING = 0.01  # smoothing length of the residual, times the target's bounding-box diagonal
OWN_SHARE = 0.02  # a source piece a target piece contributes most to, with this share of its vertices
MIRRORED = 0.03  # a vertex-connected region of flipped images holding this share of the area is a mirror
HIDDEN = 0.05  # a UV island below this share of its source piece's texel density carries no texture
MIRROR_RINGS = 3  # rings of right vertices around a mirrored region that its proper fit also reads


@dataclass
class TextureMap:
    """triangles (n_B,), barycentric (n_B, 3): the map to carry the texture through;
    smoothed: whether it is the smoothed map (else the dense map as given);
    folded_before / folded_after: share of target triangles whose image is collapsed or
    flipped under the dense map / under the smoothed one."""

    triangles: np.ndarray
    barycentric: np.ndarray
    smoothed: bool
    folded_before: float
    folded_after: float


def _weld(vertices):
    from .uv_islands import _position_labels

    return _position_labels(vertices)


def _pieces(n: int, faces: np.ndarray) -> np.ndarray:
    e = np.vstack([faces[:, [0, 1]], faces[:, [1, 2]]])
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    return csgraph.connected_components(g, directed=False)[1]


_SURFACES = Memo(6)  # the answers below that need no dense map, by content (core.uv_prepare asks ahead)


def _welded_pieces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(n,) connected piece of every vertex after welding vertices at one position
    (_weld: a seam split by the UV import does not cut a piece). Kept by content (a copy is
    returned)."""
    v, f = np.asarray(vertices, float), np.asarray(faces, np.int64)

    def pieces():
        lab = _weld(v)
        return _pieces(int(lab.max()) + 1, lab[f])[lab]

    return _SURFACES.get(digest("pieces", v, f), pieces).copy()


@dataclass(frozen=True)
class WeldedTarget:
    """What texture_map reads of the target surface alone (read-only arrays; kept by content):
    lab (n_B,) welded vertex of every vertex, first (n_w,) the first vertex of each welded one,
    X (n_w, 3) their positions, F (m_w, 3) the welded non-degenerate triangles, L (n_w, n_w)
    their robust Laplacian, m (n_w,) lumped masses (the mean where 0), pieces (n_w,) connected
    piece of each, fn (m_w, 3) area-weighted normals of F, normal (n_w, 3) their sum per vertex."""

    lab: np.ndarray
    first: np.ndarray
    X: np.ndarray
    F: np.ndarray
    L: sp.spmatrix
    m: np.ndarray
    pieces: np.ndarray
    fn: np.ndarray
    normal: np.ndarray


def welded_target(target_vertices, target_faces) -> WeldedTarget:
    """The WeldedTarget of a target (n_B, 3) / (m_B, 3): vertices split at seams welded, the
    robust Laplacian (robust_laplacian.mesh_laplacian) of the welded mesh. Kept by content."""
    tv, tf = np.asarray(target_vertices, float), np.asarray(target_faces, np.int64)
    return _SURFACES.get(digest("target", tv, tf), lambda: _welded_target(tv, tf))


def _welded_target(tv, tf) -> WeldedTarget:
    import robust_laplacian

    lab = _weld(tv)
    n_w = int(lab.max()) + 1
    first = np.full(n_w, -1)
    first[lab[::-1]] = np.arange(len(lab))[::-1]
    X = tv[first]
    F = lab[tf]
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])]
    L, M = robust_laplacian.mesh_laplacian(X, F)
    m = np.asarray(M.diagonal()).ravel()
    m = np.where(m > 0, m, max(float(m.mean()), 1e-300))  # vertices of no triangle keep their point
    fn = np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]])
    normal = np.zeros_like(X)
    for k in range(3):
        np.add.at(normal, F[:, k], fn)
    out = WeldedTarget(lab, first, X, F, L, m, _pieces(n_w, F), fn, normal)
    for a in (lab, first, X, F, m, out.pieces, fn, normal):
        a.setflags(write=False)
    return out


def source_surface(source_vertices, source_faces) -> tuple[np.ndarray, tuple]:
    """((n_A,) welded piece of every source vertex (_welded_pieces), _source_normals(...)):
    what texture_map reads of the source surface alone. Kept by content (read-only)."""
    sv, sf = np.asarray(source_vertices, float), np.asarray(source_faces, np.int64)

    def parts():
        piece = _welded_pieces(sv, sf)
        an, area = _source_normals(sv, sf)
        piece.setflags(write=False)
        an.setflags(write=False)
        return piece, (an, area)

    return _SURFACES.get(digest("source", sv, sf), parts)


def _similarity(X: np.ndarray, Y: np.ndarray, w: np.ndarray):
    """(s, R, t) minimizing sum w |s R x + t - y|^2 (Umeyama; R proper)."""
    w = w / max(w.sum(), 1e-300)
    mx, my = w @ X, w @ Y
    Xc, Yc = X - mx, Y - my
    U, S, Vt = np.linalg.svd((Yc * w[:, None]).T @ Xc)
    D = np.eye(3)
    D[2, 2] = np.sign(np.linalg.det(U @ Vt)) or 1.0
    R = U @ D @ Vt
    s = float(np.trace(np.diag(S) @ D) / max(w @ (Xc ** 2).sum(axis=1), 1e-300))
    return s, R, my - s * R @ mx


def _source_normals(sv, sf):
    """((m_A, 3) unit normals, total area) of the source triangles (_fold_flags reads them)."""
    an = np.cross(sv[sf[:, 1]] - sv[sf[:, 0]], sv[sf[:, 2]] - sv[sf[:, 0]])
    src_area = 0.5 * np.linalg.norm(an, axis=1).sum()
    an /= np.maximum(np.linalg.norm(an, axis=1, keepdims=True), 1e-300)
    return an, src_area


def _folded(points, faces, sv, sf, tri_of_vertex, target_area, source_normals=None) -> np.ndarray:
    """(m,) bool: target triangles whose image (points (n, 3) on the source) is collapsed or
    flipped (core.metrics.fold_shares' test)."""
    collapsed, flipped = _fold_flags(points, faces, sv, sf, tri_of_vertex, target_area, source_normals)
    return collapsed | flipped


def _fold_flags(points, faces, sv, sf, tri_of_vertex, target_area, source_normals=None):
    """((m,) collapsed, (m,) flipped) of the target triangles' images (_folded);
    source_normals: _source_normals(sv, sf) (computed when None)."""
    q = points[faces]
    n_img = np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0])
    an, src_area = _source_normals(sv, sf) if source_normals is None else source_normals
    ref = an[tri_of_vertex[faces]].sum(axis=1)
    img = 0.5 * np.linalg.norm(n_img, axis=1) / max(src_area, 1e-300)
    orig = target_area / max(target_area.sum(), 1e-300)
    valid = orig > 0
    collapsed = valid & (img < COLLAPSE_RATIO * orig)
    return collapsed, valid & ~collapsed & (np.einsum("ij,ij->i", n_img, ref) < 0)


def _unmirror(X, Pw, F, flipped, area, min_share):
    """Pw with each large mirrored region (a vertex-connected set of flipped image triangles
    holding at least `min_share` of the area; folds are small, a mirrored limb is not)
    replaced by the best proper similarity onto their images of its vertices and of
    MIRROR_RINGS rings of vertices around it (weighted as much as the region): a map that
    mirrors a limb is smooth, so smoothing keeps it; a rotation cannot mirror, and the ring
    picks the turn about a round limb's axis that joins the limb to its surroundings. Returns
    (new Pw, [indices of each region's vertices and rings])."""
    n = len(X)
    out = Pw.copy()
    regions = []
    ff = np.flatnonzero(flipped)
    if not len(ff):
        return out, regions
    g = sp.coo_matrix((np.ones(3 * len(ff)), (np.repeat(np.arange(len(ff)), 3), F[ff].ravel())),
                      shape=(len(ff), n)).tocsr()
    _, comp = csgraph.connected_components(g @ g.T, directed=False)
    tot = max(float(area.sum()), 1e-300)
    vf = sp.coo_matrix((np.ones(3 * len(F)), (F.ravel(), np.repeat(np.arange(len(F)), 3))), shape=(n, len(F))).tocsr()
    for c in np.flatnonzero(np.bincount(comp, area[ff]) >= min_share * tot):
        vs = np.unique(F[ff[comp == c]])
        # the fit also reads MIRROR_RINGS rings of right vertices around the region: they
        # choose among the rotations a round limb allows the one that joins its surroundings
        near = np.zeros(n, bool)
        near[vs] = True
        for _ in range(MIRROR_RINGS):
            near[np.unique(F[np.flatnonzero(vf[near].sum(axis=0).A1 > 0)])] = True
        ring = near.copy()
        ring[vs] = False
        fit = np.flatnonzero(near)
        wt = np.where(ring[fit], max(len(vs) / max(int(ring.sum()), 1), 1.0), 1.0)
        sc, R, t = _similarity(X[fit], Pw[fit], wt)
        out[vs] = sc * X[vs] @ R.T + t
        regions.append(fit)
    return out, regions


def hidden_triangles(source_vertices, source_faces, source_uvs, source_islands=None, pieces=None,
                     share: float = HIDDEN) -> np.ndarray:
    """(m_A,) bool: source triangles of a UV island whose texel density (UV area / surface
    area) is below `share` of its piece's (pieces (m_A,) per triangle, default the welded
    connected components); source_uvs (m_A, 3, 2) corner UVs; source_islands (m_A,) their
    islands (core.uv_transfer.uv_islands when None). A piece keeps at least one island.
    Kept by content (a copy is returned)."""
    from .uv_islands import uv_islands

    sv = np.asarray(source_vertices, float)
    sf = np.asarray(source_faces, np.int64)
    uv = np.asarray(source_uvs, float)
    isl = np.asarray(uv_islands(sf, uv, sv) if source_islands is None else source_islands).ravel()
    if pieces is None:
        pieces = source_surface(sv, sf)[0][sf[:, 0]]
    pieces = np.asarray(pieces)
    key = digest("hidden", sv, sf, uv, isl, pieces, float(share))
    return _SURFACES.get(key, lambda: _hidden(sv, sf, uv, isl, pieces, share)).copy()


def _hidden(sv, sf, uv, isl, pieces, share) -> np.ndarray:
    q = sv[sf]
    a3 = 0.5 * np.linalg.norm(np.cross(q[:, 1] - q[:, 0], q[:, 2] - q[:, 0]), axis=1)
    e, f = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    auv = 0.5 * np.abs(e[:, 0] * f[:, 1] - e[:, 1] * f[:, 0])
    _, key = np.unique(np.stack([pieces, isl], axis=1), axis=0, return_inverse=True)
    key = np.asarray(key).ravel()
    i_uv, i_3 = np.bincount(key, auv), np.bincount(key, a3)
    p_uv, p_3 = np.bincount(pieces, auv), np.bincount(pieces, a3)
    kp = np.zeros(len(i_uv), np.int64)
    kp[key] = pieces
    dens = i_uv / np.maximum(i_3, 1e-300)
    low = (dens < share * (p_uv / np.maximum(p_3, 1e-300))[kp])[key] & (a3 > 0)
    # a piece wholly of low islands (not possible at share < 1: its density is their mean) keeps them
    keep = np.bincount(pieces, ~low) == 0
    return low & ~keep[pieces]


def texture_map(source_vertices, source_faces, target_vertices, target_faces, triangles, barycentric,
                smoothing: float = SMOOTHING, source_uvs=None, source_islands=None, hidden=None) -> TextureMap:
    """The map to carry a texture through (module doc).

    source_vertices (n_A, 3), source_faces (m_A, 3): the source in the map's pose;
    target_vertices (n_B, 3), target_faces (m_B, 3): the target in the map's pose (vertices
    split at seams are welded here); triangles (n_B,), barycentric (n_B, 3): the dense map;
    source_uvs (m_A, 3, 2), source_islands (m_A,): the source's corner UVs and their islands
    (optional: with them, triangles that carry no texture are left out, hidden_triangles);
    hidden (m_A,) bool: hidden_triangles(source_vertices, source_faces, source_uvs,
    source_islands) when the caller has it already (then source_uvs are not read).
    """
    sv = np.asarray(source_vertices, float)
    sf = np.asarray(source_faces, np.int64)
    tv = np.asarray(target_vertices, float)
    tf = np.asarray(target_faces, np.int64)
    tri = np.asarray(triangles, np.int64).ravel()
    bary = np.asarray(barycentric, float)
    if bary.shape != (len(tv), 3) or tri.shape != (len(tv),):
        raise MeshError(f"texture_map: the map must cover the target's {len(tv)} vertices, "
                        f"got {tri.shape} / {bary.shape}")
    P = np.einsum("nc,ncd->nd", bary, sv[sf[tri]])
    q0 = tv[tf]
    t_area = 0.5 * np.linalg.norm(np.cross(q0[:, 1] - q0[:, 0], q0[:, 2] - q0[:, 0]), axis=1)
    # the source's pieces (per vertex, per triangle): hidden_triangles' and the ownership below
    s_piece, s_normals = source_surface(sv, sf)  # s_normals: read by every fold test below
    tri_piece = s_piece[sf[:, 0]]
    if hidden is not None:
        hidden = np.asarray(hidden, bool).ravel()
    elif source_uvs is not None:
        hidden = hidden_triangles(sv, sf, source_uvs, source_islands, pieces=tri_piece)
    else:
        hidden = np.zeros(len(sf), bool)
    folded0 = _folded(P, tf, sv, sf, tri, t_area, s_normals)
    before = float(folded0.sum() / max(int((t_area > 0).sum()), 1))
    on_itself = len(tv) and np.abs(P - tv).max() <= 1e-9 * float(np.linalg.norm(tv.max(0) - tv.min(0)))
    if not folded0.any() or on_itself:  # nothing to smooth; or each target vertex on itself (a self map)
        return TextureMap(tri, bary, False, before, before)

    wt = welded_target(tv, tf)  # the welded target and its Laplacian (computed ahead by core.uv_prepare)
    lab, first, X, F, L, m, t_piece = wt.lab, wt.first, wt.X, wt.F, wt.L, wt.m, wt.pieces
    n_w = len(first)
    Pw = P[first]

    # target pieces and the source pieces they own
    n_sp, n_tp = int(s_piece.max()) + 1, int(t_piece.max()) + 1
    landed = tri_piece[tri[first]]  # (n_w,) source piece each welded target vertex maps to
    W = np.zeros((n_tp, n_sp))
    np.add.at(W, (t_piece, landed), 1.0)
    owner = W.argmax(axis=0)
    size = W.sum(axis=1)
    allowed = np.zeros((n_tp, n_sp), bool)
    for p in range(n_tp):
        allowed[p] = (owner == p) & (W[p] >= OWN_SHARE * size[p]) & (W[p] > 0)
        allowed[p, int(W[p].argmax())] = True
    stray = ~allowed[t_piece, landed]  # mapped onto a piece its own piece does not own
    stray |= hidden[tri[first]]  # mapped onto a triangle that carries no texture

    # similarity and smoothed residual; strays weigh nothing (their residual is filled in)
    w = np.where(stray, 0.0, m)
    s, R, t = _similarity(X, Pw, w if w.sum() > 0 else m)
    base = s * X @ R.T + t
    diag = float(np.linalg.norm(X.max(0) - X.min(0)))
    # the factorisation (SuperLU releases the GIL) beside the mirrored regions' search, which needs no smoothing
    lu = ahead(lambda: splu((sp.diags(w + 1e-9 * m) + (smoothing * diag) ** 2 * L).tocsc()), name="shapecoll-splu")
    fn = wt.fn
    ta = 0.5 * np.linalg.norm(fn, axis=1)
    P_fit, regions = _unmirror(X, Pw, F, _fold_flags(Pw, F, sv, sf, tri[first], ta, s_normals)[1], ta, MIRRORED)
    normal = wt.normal @ R.T
    keys, group = np.unique(allowed, axis=0, return_inverse=True)
    vg = np.asarray(group).ravel()[t_piece]
    lu = lu.result()
    Q = base + lu.solve(w[:, None] * (Pw - base))

    def project(points, which):  # each group of pieces onto the source triangles it owns, all groups in one pass
        groups = [(np.flatnonzero(vg[which] == gi), np.flatnonzero(keys[gi][tri_piece] & ~hidden))
                  for gi in np.unique(vg[which])]
        return project_facing_groups(sv, sf, points[which], normal[which], groups)

    out_t, out_b = project(Q, np.arange(n_w))
    # large mirrored regions turned back (their images become a proper similarity's, _unmirror
    # above), each kept when it folds fewer of its triangles than without
    for fit in regions:
        Q1 = base + lu.solve(w[:, None] * (np.where(np.isin(np.arange(n_w), fit)[:, None], P_fit, Pw) - base))
        t1, b1 = project(Q1, fit)
        faces_c = np.flatnonzero(np.isin(F, fit).all(axis=1))
        folds = []
        for tt, bb in ((out_t[fit], out_b[fit]), (t1, b1)):
            ct, cb = out_t.copy(), out_b.copy()
            ct[fit], cb[fit] = tt, bb
            pts = np.einsum("nc,ncd->nd", cb, sv[sf[ct]])
            col, flp = _fold_flags(pts, F[faces_c], sv, sf, ct, ta[faces_c], s_normals)
            folds.append(float(ta[faces_c][col | flp].sum()))
        if folds[1] < folds[0]:
            out_t[fit], out_b[fit] = t1, b1
    # points on an edge or vertex of the source named by a rule rounding does not move (core.triangle_naming)
    out_t, out_b = canonical_triangles(sv, sf, _weld(sv), out_t, out_b, allowed=~hidden,
                                       toward=neighbour_means(np.einsum("nc,ncd->nd", out_b, sv[sf[out_t]]), F))
    ntri, nbary = out_t[lab], out_b[lab]
    Pn = np.einsum("nc,ncd->nd", nbary, sv[sf[ntri]])
    after = float(_folded(Pn, tf, sv, sf, ntri, t_area, s_normals).sum() / max(int((t_area > 0).sum()), 1))
    if after >= before:
        return TextureMap(tri, bary, False, before, after)
    return TextureMap(ntri, nbary, True, before, after)
