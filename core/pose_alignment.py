"""The two characters' matched poses side by side, and B's poses moved onto A's (no bpy).

A's "stacked" space puts A's matched poses side by side (each centred, divided by sqrt of the
base shape's area): parts that touch in one pose are apart in another. Through a map from B
to A, each of B's matched poses can be moved by the proper similarity (rotation, uniform
scale, translation) that best carries it onto its images in A's pose (Umeyama's weighted
Procrustes, det R = +1): B's vertices then have positions in A's stacked space too, which
say on which side of a nearly symmetric piece a point belongs. Since the similarities come
from the map, a target turned or placed anywhere gives the same result.

Mirrored pieces: a connected piece of B whose points land on A in mirror image (the best
orthogonal fit of the piece onto its images is a reflection) carries its texture mirrored;
the robots' nearly symmetric heads and segments did (X Bot -> Y Bot: 19 of 95 pieces, 13 %
of Y Bot's vertices). `fix_mirrored_pieces` maps such a piece again by position in the
stacked space, among the A vertices near where it landed.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph

from .collection import Collection
from .laplacian import weld_mesh
from .mesh import Mesh
from .motion import ring_matrix
from .pointmap import precise_map
from .threads import each

MIN_PIECE = 10  # vertices: smaller pieces are left as they are
MIN_FLATNESS = 0.15  # smallest / largest spread of a piece for its handedness to be defined
FLAT_IMAGES = 1e-9  # is_mirrored: a cross-covariance's smallest / largest singular value below this: flat images


def stacked_positions(col: Collection, shapes, base: int, area: float | None = None) -> np.ndarray:
    """(n_base, 3 len(shapes)): the positions of `shapes` of col read at the vertices of
    col.shapes[base] (through the intra-maps), each centred and divided by sqrt(area) of
    the base shape (area: its total_area() when the caller has it), side by side."""
    s = np.sqrt(max(col.shapes[base].total_area() if area is None else area, 1e-300))
    cols = []
    for i in shapes:
        x = col.shapes[int(i)].vertices[col.map_between(base, int(i))]
        cols.append((x - x.mean(0)) / s)
    return np.concatenate(cols, axis=1)


def proper_similarity(X: np.ndarray, Y: np.ndarray, w: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(s, R, t) minimising sum_i w_i |s R X_i + t - Y_i|^2 with R a rotation (det +1)."""
    w = w / w.sum()
    mx, my = w @ X, w @ Y
    P, Q = X - mx, Y - my
    U, S, Vt = np.linalg.svd((P * w[:, None]).T @ Q)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
    R = (U @ D @ Vt).T
    s = float(np.trace(np.diag(S) @ D) / max(np.sum(w * np.sum(P * P, axis=1)), 1e-300))
    return s, R, my - s * mx @ R.T


def aligned_stack(A: Collection, B: Collection, pairs, base_pair, rows_B: np.ndarray, images: np.ndarray,
                  weights: np.ndarray, area_A: float | None = None) -> np.ndarray:
    """(n_B, 3 len(pairs)): B's base vertices in A's stacked space (stacked_positions of A's
    shapes [a for a, _ in pairs]): for each pair (a, b), B's shape b moved by the proper
    similarity that carries its vertices rows_B (m,) onto their images on A's shape a,
    given as barycentric combinations `images` = (triangles (m,), barycentric (m, 3)) of
    A's base faces, weighted by `weights` (m,); area_A: A's base shape's total_area() when
    the caller has it (the guided map asks five times)."""
    ia, ib = (int(x) for x in base_pair)
    tri, bary = images
    faces = A.shapes[ia].faces[tri]
    s0 = np.sqrt(max(A.shapes[ia].total_area() if area_A is None else area_A, 1e-300))

    def moved(pair):  # one pair's columns (the pairs side by side: core.threads)
        a, b = (int(x) for x in pair)
        XA = A.shapes[a].vertices[A.map_between(ia, a)]  # A's pose a at the base's vertices
        XB = B.shapes[b].vertices[B.map_between(ib, b)]
        Y = np.einsum("nk,nkd->nd", bary, XA[faces])
        s, R, t = proper_similarity(XB[rows_B], Y, weights)
        return (s * XB @ R.T + t - XA.mean(0)) / s0

    return np.concatenate(each(moved, pairs), axis=1)


PAIR_SLACK = 0.1  # a pair whose pose residual exceeds the best of its row or column by more is dropped


def pose_residuals(A: Collection, B: Collection, base_pair, rows_B: np.ndarray, images: np.ndarray,
                   shapes_A=None, shapes_B=None) -> np.ndarray:
    """(len(shapes_A), len(shapes_B)): RMS residual (in sqrt of A's base area) of each of B's
    shapes moved by the best proper similarity onto each of A's shapes, through a map of B's
    base vertices rows_B (m,) to `images` = (triangles (m,), barycentric (m, 3)) of A's base
    faces (shapes None: all of the collection's)."""
    ia, ib = (int(x) for x in base_pair)
    tri, bary = images
    faces = A.shapes[ia].faces[tri]
    shapes_A = range(len(A.shapes)) if shapes_A is None else shapes_A
    shapes_B = range(len(B.shapes)) if shapes_B is None else shapes_B
    XBs = [B.shapes[int(b)].vertices[B.map_between(ib, int(b))][rows_B] for b in shapes_B]
    w = np.ones(len(rows_B))

    def row(a):  # the residuals of A's shape a (the rows side by side: core.threads)
        XA = A.shapes[int(a)].vertices[A.map_between(ia, int(a))]
        Y = np.einsum("nk,nkd->nd", bary, XA[faces])
        out = np.empty(len(XBs))
        for j, XB in enumerate(XBs):
            s, R, t = proper_similarity(XB, Y, w)
            out[j] = np.sqrt(np.mean(np.sum((s * XB @ R.T + t - Y) ** 2, axis=1)))
        return out

    out = np.array(each(row, shapes_A), float).reshape(len(shapes_A), len(XBs))
    return out / np.sqrt(max(A.shapes[ia].total_area(), 1e-300))


def consistent_pairs(A: Collection, B: Collection, pairs, base_pair, rows_B: np.ndarray, images: np.ndarray,
                     slack: float | None = None, repair: bool = False) -> list:
    """The matched `pairs` [(a, b)] that a map B -> A (rows_B, images as in pose_residuals)
    confirms: B's shape b fits A's shape a (pose_residuals) within 1 + slack (None:
    PAIR_SLACK) of the best fit of a to any of B's shapes and of b to any of A's. The base
    pair is always kept. Through the guided map, Soldier -> Michelle's six wrongly matched
    frames (of 12) fit 1.11-1.54 times worse than the best, five of the right ones within
    1.06 (one wrong pair of two nearly equal frames fits to 1.00); every pair of the bodies
    and of X Bot -> Y Bot fits best."""
    slack = PAIR_SLACK if slack is None else slack
    R = pose_residuals(A, B, base_pair, rows_B, images)
    base = tuple(int(x) for x in base_pair)
    out = []
    for a, b in pairs:
        a, b = int(a), int(b)
        r = R[a, b]
        if (a, b) == base or (r <= (1 + slack) * R[a].min() and r <= (1 + slack) * R[:, b].min()):
            out.append((a, b))
    if repair:
        used_a, used_b = {a for a, _ in out}, {b for _, b in out}
        for a in range(R.shape[0]):
            b = int(np.argmin(R[a]))
            if a not in used_a and b not in used_b and R[a, b] <= (1 + slack) * R[:, b].min():
                out.append((a, b))
                used_a.add(a)
                used_b.add(b)
        out.sort()
    return out


def piece_labels(mesh: Mesh, welded=None) -> np.ndarray:
    """(n,) connected piece of every vertex of `mesh` after welding (welded: weld_mesh(mesh)
    when the caller has it)."""
    w = weld_mesh(mesh) if welded is None else welded
    f = w.faces
    n = len(w.vertices)
    i, j = np.concatenate([f[:, 0], f[:, 1]]), np.concatenate([f[:, 1], f[:, 2]])
    _, lab = csgraph.connected_components(sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)), directed=False)
    return lab[w.weld]


def is_mirrored(X: np.ndarray, Y: np.ndarray) -> bool:
    """Whether points X (m, 3) land on Y (m, 3) in mirror image: the best orthogonal map of
    the centred X onto the centred Y is a reflection (False when X is too flat to tell, and
    when the Y are: P^T Q's singular values below FLAT_IMAGES of the largest, a piece mapped
    onto one plane, line or point, where the determinant's sign is rounding's: Y Bot finger
    pieces of 167 vertices mapped to about one point, a Michelle piece of 257 onto one plane,
    flipped with 1e-15 changes of the map. Re-mapping them all instead cost X Bot -> Y Bot
    rig off 0.918 -> 0.912 bone agreement (dense session). Leaving them all, with
    core.triangle_naming, measured on the batch (bench_characters --no-render): X Bot -> Y Bot
    rig off 0.918, collapsed 2.62 -> 2.68 %, stretch L2 3.17 -> 3.13; 0.923 with core.kabsch's
    fits; the 1e-14 control then moves none of the texture numbers)."""
    P, Q = X - X.mean(0), Y - Y.mean(0)
    spread = np.linalg.svd(P, compute_uv=False)
    if spread[0] <= 0 or spread[2] / spread[0] < MIN_FLATNESS:
        return False
    U, S, Vt = np.linalg.svd(P.T @ Q)
    if not S[2] > FLAT_IMAGES * S[0]:
        return False
    return bool(np.linalg.det(U @ Vt) < 0)


def fix_mirrored_pieces(mesh_A: Mesh, mesh_B: Mesh, triangles: np.ndarray, barycentric: np.ndarray,
                        stack_A: np.ndarray, stack_B: np.ndarray, rings: int = 3, welded_A=None,
                        welded_B=None) -> tuple[np.ndarray, np.ndarray, int]:
    """(triangles, barycentric, number of vertices re-mapped): every piece of B (piece_labels,
    >= MIN_PIECE vertices) that lands on A mirrored (is_mirrored, in the base poses) is
    mapped again: each of its vertices to the closest point, in the stacked space (stack_A
    (n_A, q) at A's vertices, stack_B (n_B, q) at B's), of A's triangles near where the
    piece landed (A's pieces that received at least a tenth of its vertices when A has
    several, else the landing vertices grown by `rings` rings). welded_A, welded_B:
    core.laplacian.weld_mesh of the two meshes when the caller has them."""
    tri, bary = np.array(triangles, np.int64), np.array(barycentric, float)
    fA = mesh_A.faces
    images = np.einsum("nk,nkd->nd", bary, mesh_A.vertices[fA[tri]])
    corner = fA[tri, np.argmax(bary, axis=1)]
    lab_B, lab_A = piece_labels(mesh_B, welded_B), piece_labels(mesh_A, welded_A)
    n_pieces_A = int(lab_A.max()) + 1
    ring = None
    moved = 0
    for p in np.unique(lab_B):
        v = np.flatnonzero(lab_B == p)
        if len(v) < MIN_PIECE or not is_mirrored(mesh_B.vertices[v], images[v]):
            continue
        if n_pieces_A > 1:
            hit = np.bincount(lab_A[corner[v]], minlength=n_pieces_A)
            near = np.isin(lab_A, np.flatnonzero(hit >= 0.1 * len(v)))
        else:
            ring = ring_matrix(fA, mesh_A.n_vertices, rings) if ring is None else ring
            near = np.zeros(mesh_A.n_vertices, bool)
            near[ring[np.unique(corner[v])].indices] = True
        keep = near[fA].all(axis=1)
        if not keep.any():
            continue
        t, b = precise_map(Mesh(mesh_A.vertices, fA[keep], name=mesh_A.name), stack_A, stack_B[v])
        tri[v], bary[v] = np.flatnonzero(keep)[t], b
        moved += len(v)
    return tri, bary, moved
