"""Laplace-Beltrami operators of (messy) triangle meshes (METHOD.md step 1; their eigenbases: core.spectral).

Real character meshes have vertices split at UV seams, several pieces and degenerate
triangles. The route taken here:
1. weld coincident vertices (tolerance relative to the bounding-box diagonal), drop
   triangles that become degenerate, and drop vertices no triangle uses;
2. scale the welded mesh to unit total area;
3. build the intrinsic-Delaunay ("tufted") Laplacian of Sharp & Crane 2020 with the
   `robust-laplacian` package, which stays well defined on non-manifold and degenerate
   input where the plain cotan Laplacian gives NaNs and a singular factorization.
   When the welded mesh still has several connected pieces (Mixamo robots: ~50 rigid
   segments), each piece would be intrinsically rigid under the animation and the
   shape differences would see nothing; `kind="auto"` then uses the "pieces" operator:
   the mesh Laplacian of every piece plus, between DIFFERENT pieces only, the couplings
   of the same package's point-cloud Laplacian, whose k-nearest-neighbour patches bridge
   the gaps between neighbouring pieces, so bending a joint changes the operator.
   The plain point-cloud Laplacian (`kind="point_cloud"`) also couples points of ONE
   piece that touch in space but lie far apart on the surface (a hand on a hip, fingers
   pressed together): on Michelle's frame 118 her hands touch (left index finger on
   right thumb), and a few hundred such couplings gave her conformal shape difference
   against frame 10 a norm of 615 (1.8-14 for her other frames; 1.3 with "pieces").
   Couplings inside a piece come from its triangles, so self-contact adds none.
   Contact between two different pieces is still coupled (X Bot's hand pieces on its body
   at frame 260: the robots' conformal differences keep norms of 20-1300 either way).
   "pieces_knn" (and "auto_knn": "mesh" for one piece, "pieces_knn" for several) takes the
   couplings between pieces from a k-nearest-neighbour graph instead (`knn_bridges`): the
   matching proxies' operators (core.proxy), 10x cheaper than the point-cloud Laplacian.
Everything is computed on welded vertices; `weld` maps every original vertex to its
welded vertex, so results come back per original vertex by fancy indexing.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
from scipy.spatial import cKDTree

from .errors import MeshError
from .mesh import Mesh

WELD_TOLERANCE = 1e-6  # relative to the bounding-box diagonal
KINDS = ("auto", "mesh", "pieces", "point_cloud", "auto_knn", "pieces_knn")
# knn_bridges: neighbours per vertex and the weight a * exp(-b * d / h) of a coupling
BRIDGE_NEIGHBORS, BRIDGE_A, BRIDGE_B = 12, 4.2, 2.8


@dataclass
class WeldedMesh:
    """A mesh with coincident vertices merged and unused vertices removed.

    vertices (nw, 3), faces (mw, 3) into them, weld (n,) original vertex -> welded vertex,
    kept_faces (mw,) index of each welded face in the original faces.
    """

    vertices: np.ndarray
    faces: np.ndarray
    weld: np.ndarray
    kept_faces: np.ndarray


def weld_mesh(mesh: Mesh, tolerance: float = WELD_TOLERANCE) -> WeldedMesh:
    """Merge vertices closer than tolerance * bbox diagonal; drop degenerate faces.

    Vertices used by no face are attached to their nearest used vertex, so every
    original vertex has a welded image.
    """
    v = mesh.vertices
    diag = float(np.linalg.norm(v.max(0) - v.min(0))) or 1.0
    tree = cKDTree(v)
    pairs = tree.query_pairs(tolerance * diag, output_type="ndarray")
    n = len(v)
    if len(pairs):
        g = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
        _, label = csgraph.connected_components(g, directed=False)
    else:
        label = np.arange(n)
    f = label[mesh.faces]
    keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
    # zero-area triangles after welding carry no geometry
    a = 0.5 * np.linalg.norm(np.cross(v[mesh.faces[:, 1]] - v[mesh.faces[:, 0]],
                                      v[mesh.faces[:, 2]] - v[mesh.faces[:, 0]]), axis=1)
    keep &= a > 1e-14 * diag * diag
    if not keep.any():
        raise MeshError(f"{mesh.name}: every triangle is degenerate after welding coincident vertices")
    f = f[keep]
    used_labels = np.unique(f)
    new_index = -np.ones(label.max() + 1, np.int64)
    new_index[used_labels] = np.arange(len(used_labels))
    # representative position of each welded vertex: the first original vertex with that label
    first = np.full(label.max() + 1, -1, np.int64)
    first[label[::-1]] = np.arange(n)[::-1]
    wverts = v[first[used_labels]]
    weld = new_index[label]
    orphan = weld < 0
    if orphan.any():
        _, nearest = cKDTree(wverts).query(v[orphan])
        weld[orphan] = nearest
    return WeldedMesh(wverts, new_index[f], weld, np.flatnonzero(keep))


@dataclass
class LaplaceOperator:
    """Discrete Laplacian on the welded vertices of a unit-area-normalized mesh.

    stiffness: (nw, nw) sparse symmetric PSD (the W of METHOD.md), mass: (nw,) lumped
    areas summing to 1 (the diagonal of S), weld: (n,) original -> welded vertex,
    n_components: connected pieces of the operator's graph (its zero eigenvalues: the
    welded mesh's pieces for "mesh"), kind: "mesh", "pieces", "pieces_knn" or "point_cloud", scale:
    factor applied to coordinates.
    """

    stiffness: sp.csr_matrix
    mass: np.ndarray
    weld: np.ndarray
    n_components: int
    kind: str
    scale: float
    welded: WeldedMesh

    @property
    def n_welded(self) -> int:
        return int(self.mass.shape[0])


def piece_labels(faces: np.ndarray, n: int) -> tuple[int, np.ndarray]:
    """(number of connected pieces, (n,) piece of every vertex) of the triangle mesh
    faces (m, 3) over n vertices (a vertex no face uses is a piece of its own)."""
    i = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2]])
    j = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    g = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    count, label = csgraph.connected_components(g, directed=False)
    return int(count), label


def connected_pieces(faces: np.ndarray, n: int) -> int:
    """Number of connected pieces of the triangle mesh (faces (m, 3) over n vertices)."""
    return piece_labels(faces, n)[0]


def knn_bridges(verts: np.ndarray, piece: np.ndarray, k: int = BRIDGE_NEIGHBORS) -> sp.csr_matrix:
    """(n, n) symmetric couplings >= 0 between vertices of different pieces (piece (n,) labels):
    every pair (i, j) of different pieces with j among the k nearest neighbours of i or i
    among j's, weight BRIDGE_A * exp(-BRIDGE_B * d_ij / sqrt(h_i h_j)), h_i the distance from
    i to its 6th nearest neighbour (the local spacing; the weight is scale-free, as cotan
    weights are). Fitted to the cross-piece couplings of robust_laplacian's point-cloud
    Laplacian (n_neighbors 30) on X Bot / Y Bot's 4000-vertex proxies: there 97 % of their
    weight lies within d / h < 1.5 and 96 % between 12-nearest neighbours; the mean weight
    falls from 4.1 at d / h ~ 0.1 to 0.21 at 1.1 and 0.08 at 1.6 (a * exp(-b d / h)), and a
    is set so the total weight matches (the k-NN graph also couples pairs a nearer point
    shadows, which the point cloud's local Delaunay triangles leave out)."""
    n = len(verts)
    k = int(min(k, n - 1))
    kk = int(min(max(k, 6) + 1, n))
    d, j = cKDTree(verts).query(verts, kk)
    h = d[:, min(6, kk - 1)]
    good = h > 0
    h = np.where(good, h, np.median(h[good]) if good.any() else 1.0)
    i = np.repeat(np.arange(n), k)
    jj, dd = j[:, 1:k + 1].ravel(), d[:, 1:k + 1].ravel()
    keep = piece[i] != piece[jj]
    lo, hi, dd = np.minimum(i, jj)[keep], np.maximum(i, jj)[keep], dd[keep]
    first = np.unique(lo * n + hi, return_index=True)[1]  # a pair found from both ends counts once
    lo, hi, dd = lo[first], hi[first], dd[first]
    w = BRIDGE_A * np.exp(-BRIDGE_B * dd / np.sqrt(h[lo] * h[hi]))
    B = sp.coo_matrix((w, (lo, hi)), shape=(n, n)).tocsr()
    return B + B.T


def pieces_laplacian(verts: np.ndarray, faces: np.ndarray, n_neighbors: int = 30,
                     bridges: str = "point_cloud") -> tuple[sp.csr_matrix, np.ndarray]:
    """(stiffness (n, n), mass (n,)) of a mesh in several pieces: the intrinsic-Delaunay
    mesh Laplacian of every piece, plus couplings between vertices of different pieces,
    added as a graph Laplacian (so the sum stays symmetric PSD with the constants as
    kernel). bridges "point_cloud": the positive couplings of the point-cloud Laplacian
    (n_neighbors); "knn": knn_bridges. mass: the mesh's lumped areas.
    A coupling between two vertices of one piece is dropped: that piece's triangles say how
    they are connected, and a point-cloud patch across a self-contact would short-cut it."""
    import robust_laplacian

    n = len(verts)
    Lm, Mm = robust_laplacian.mesh_laplacian(verts, faces)
    _, piece = piece_labels(faces, n)
    if bridges == "knn":
        B = knn_bridges(verts, piece)
    elif bridges == "point_cloud":
        Lp, _ = robust_laplacian.point_cloud_laplacian(verts, n_neighbors=n_neighbors)
        P = sp.triu(Lp, 1).tocoo()
        bridge = (piece[P.row] != piece[P.col]) & (P.data < 0)
        B = sp.coo_matrix((-P.data[bridge], (P.row[bridge], P.col[bridge])), shape=(n, n)).tocsr()
        B = B + B.T
    else:
        raise ValueError(f"bridges must be 'point_cloud' or 'knn', not {bridges!r}")
    L = sp.csr_matrix(Lm) + sp.diags(np.asarray(B.sum(axis=1)).ravel()) - B
    return sp.csr_matrix(L), np.asarray(Mm.diagonal(), float)


def laplace_operator(mesh: Mesh, kind: str = "auto", n_neighbors: int = 30) -> LaplaceOperator:
    """Robust Laplacian of `mesh` (see module docstring). kind: "auto" (mesh for one piece,
    pieces for several), "auto_knn" (mesh for one piece, pieces_knn for several), "mesh",
    "pieces", "pieces_knn" or "point_cloud"."""
    import robust_laplacian

    if kind not in KINDS:
        raise ValueError(f"kind must be one of {', '.join(KINDS)}, not {kind!r}")
    w = weld_mesh(mesh)
    n_comp = connected_pieces(w.faces, len(w.vertices))
    area = 0.5 * np.linalg.norm(np.cross(w.vertices[w.faces[:, 1]] - w.vertices[w.faces[:, 0]],
                                         w.vertices[w.faces[:, 2]] - w.vertices[w.faces[:, 0]]), axis=1).sum()
    if not area > 0:
        raise MeshError(f"{mesh.name}: the mesh has zero total area")
    scale = 1.0 / np.sqrt(area)
    verts = (w.vertices - w.vertices.mean(0)) * scale
    several = {"auto": "pieces", "auto_knn": "pieces_knn"}
    chosen = (several[kind] if n_comp > 1 else "mesh") if kind in several else kind
    if chosen == "mesh":
        L, M = robust_laplacian.mesh_laplacian(verts, w.faces)
        mass = np.asarray(M.diagonal(), float)
        n_zero = n_comp
    else:
        if chosen == "point_cloud":
            L, M = robust_laplacian.point_cloud_laplacian(verts, n_neighbors=n_neighbors)
            mass = np.asarray(M.diagonal(), float)
        else:
            L, mass = pieces_laplacian(verts, w.faces, n_neighbors,
                                       "knn" if chosen == "pieces_knn" else "point_cloud")
        # the connectivity: the kNN graph (point cloud), the pieces joined by couplings (pieces)
        n_zero = int(csgraph.connected_components(L, directed=False)[0])
    if not np.isfinite(mass).all() or (mass <= 0).any():
        # a welded vertex with no area would make S singular: give it a tiny share
        bad = ~np.isfinite(mass) | (mass <= 0)
        mass[bad] = 1e-12
    mass = mass / mass.sum()
    L = sp.csr_matrix(L)
    if not np.isfinite(L.data).all():
        raise MeshError(f"{mesh.name}: the Laplacian has non-finite entries even after welding")
    return LaplaceOperator(L, mass, w.weld, n_zero, chosen, float(scale), w)


# the eigen-solve part lives in core.spectral; these names stay importable from here
_MOVED = ("EIGSH_EXTRA_VECTORS", "EIGSH_TOL", "SpectralBasis", "SpectralCache", "mesh_key", "spectral_basis")


def __getattr__(name):
    if name in _MOVED:
        from . import spectral

        return getattr(spectral, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
