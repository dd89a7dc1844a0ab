"""Laplace-Beltrami operators and eigenbases of (messy) triangle meshes (METHOD.md step 1).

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
Everything is computed on welded vertices; `weld` maps every original vertex to its
welded vertex, so results come back per original vertex by fancy indexing.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla
from scipy.spatial import cKDTree

from .errors import MeshError
from .mesh import Mesh

WELD_TOLERANCE = 1e-6  # relative to the bounding-box diagonal
EIGSH_EXTRA_VECTORS = 20  # Lanczos vectors beyond k (spectral_basis)
EIGSH_TOL = 0.0  # machine precision: at 1e-10 a 7-fold sphere eigenvalue lost a copy
KINDS = ("auto", "mesh", "pieces", "point_cloud")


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
    welded mesh's pieces for "mesh"), kind: "mesh", "pieces" or "point_cloud", scale:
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


def pieces_laplacian(verts: np.ndarray, faces: np.ndarray, n_neighbors: int = 30) -> tuple[sp.csr_matrix, np.ndarray]:
    """(stiffness (n, n), mass (n,)) of a mesh in several pieces: the intrinsic-Delaunay
    mesh Laplacian of every piece, plus the positive couplings of the point-cloud Laplacian
    (n_neighbors) between vertices of different pieces, added as a graph Laplacian (so the
    sum stays symmetric PSD with the constants as kernel). mass: the mesh's lumped areas.
    A coupling between two vertices of one piece is dropped: that piece's triangles say how
    they are connected, and a point-cloud patch across a self-contact would short-cut it."""
    import robust_laplacian

    n = len(verts)
    Lm, Mm = robust_laplacian.mesh_laplacian(verts, faces)
    Lp, _ = robust_laplacian.point_cloud_laplacian(verts, n_neighbors=n_neighbors)
    _, piece = piece_labels(faces, n)
    P = sp.triu(Lp, 1).tocoo()
    bridge = (piece[P.row] != piece[P.col]) & (P.data < 0)
    B = sp.coo_matrix((-P.data[bridge], (P.row[bridge], P.col[bridge])), shape=(n, n)).tocsr()
    B = B + B.T
    L = sp.csr_matrix(Lm) + sp.diags(np.asarray(B.sum(axis=1)).ravel()) - B
    return sp.csr_matrix(L), np.asarray(Mm.diagonal(), float)


def laplace_operator(mesh: Mesh, kind: str = "auto", n_neighbors: int = 30) -> LaplaceOperator:
    """Robust Laplacian of `mesh` (see module docstring). kind: "auto" (mesh for one piece,
    pieces for several), "mesh", "pieces" or "point_cloud"."""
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
    chosen = ("pieces" if n_comp > 1 else "mesh") if kind == "auto" else kind
    if chosen == "mesh":
        L, M = robust_laplacian.mesh_laplacian(verts, w.faces)
        mass = np.asarray(M.diagonal(), float)
        n_zero = n_comp
    else:
        if chosen == "point_cloud":
            L, M = robust_laplacian.point_cloud_laplacian(verts, n_neighbors=n_neighbors)
            mass = np.asarray(M.diagonal(), float)
        else:
            L, mass = pieces_laplacian(verts, w.faces, n_neighbors)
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


@dataclass
class SpectralBasis:
    """First k eigenpairs of W phi = lambda S phi, S-orthonormal.

    eigenvalues (k,) ascending, eigenvectors (nw, k) on welded vertices, operator the
    LaplaceOperator they came from. The first `operator.n_components` eigenvalues are
    (numerically) zero: piecewise-constant functions.
    """

    eigenvalues: np.ndarray
    eigenvectors: np.ndarray
    operator: LaplaceOperator

    @property
    def k(self) -> int:
        return int(self.eigenvalues.shape[0])

    @property
    def n_zero(self) -> int:
        return min(self.operator.n_components, self.k)

    def on_vertices(self) -> np.ndarray:
        """(n, k) eigenvectors evaluated at every original vertex."""
        return self.eigenvectors[self.operator.weld]


def spectral_basis(op: LaplaceOperator, k: int) -> SpectralBasis:
    """Smallest k generalized eigenpairs by shift-invert Lanczos (scipy eigsh)."""
    n = op.n_welded
    if k >= n - 1:
        raise MeshError(f"asked for {k} eigenfunctions of a mesh with only {n} usable vertices")
    S = sp.diags(op.mass)
    # shift slightly below zero: W - sigma S is then positive definite even with several
    # zero eigenvalues (several pieces), so the LU factorization is never singular
    sigma = -1e-3
    v0 = np.ones(n) / np.sqrt(n)  # deterministic start vector
    # eigsh's own shift-invert factorization orders columns for a general matrix (COLAMD);
    # the matrix is symmetric, and a minimum-degree ordering of A + A^T with symmetric
    # pivoting halves the fill and the solve time (X Bot, 24.7K welded vertices: 3.4 ms
    # against 7.2 ms per solve, same eigenvalues to 2e-12). A Lanczos basis of k + 20
    # vectors instead of 2k + 1: Y Bot (27.9K, k = 50) 2.04 -> 1.65 s of CPU per eigsh, the
    # same eigenpairs to 2e-12 (the sphere's multiplicities 1, 3, ..., 13 all kept)
    lu = spla.splu((op.stiffness - sigma * S).tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0,
                   options={"SymmetricMode": True})
    OPinv = spla.LinearOperator((n, n), matvec=lu.solve, dtype=float)
    vals, vecs = spla.eigsh(op.stiffness.tocsc(), k=k, M=S.tocsc(), sigma=sigma, which="LM", v0=v0, OPinv=OPinv,
                            ncv=min(n, max(2 * k + 1, 20), k + EIGSH_EXTRA_VECTORS), tol=EIGSH_TOL)
    order = np.argsort(vals)
    vals, vecs = vals[order], vecs[:, order]
    vals = np.maximum(vals, 0.0)
    # S-orthonormalize (eigsh returns S-orthonormal vectors up to round-off) and fix signs
    norms = np.sqrt(np.einsum("ik,i,ik->k", vecs, op.mass, vecs))
    vecs = vecs / norms
    signs = np.sign(vecs[np.argmax(np.abs(vecs), axis=0), np.arange(k)])
    vecs = vecs * np.where(signs == 0, 1, signs)
    return SpectralBasis(vals, vecs, op)


def mesh_key(mesh: Mesh) -> str:
    """A content hash of a mesh's vertices and faces (cache key; names are ignored).

    Kept on the mesh with the two arrays it hashed and reused while the mesh still holds
    those same array objects (a match asks for it hundreds of times; hashing 0.5 MB each
    time was ~0.3 s of cat/lion's match). Assigning new arrays re-hashes; the arrays are
    never edited in place (nothing in core or the add-on does)."""
    memo = mesh.__dict__.get("_mesh_key")
    if memo is not None and memo[0] is mesh.vertices and memo[1] is mesh.faces:
        return memo[2]
    import hashlib

    h = hashlib.blake2b(digest_size=16)
    h.update(np.ascontiguousarray(mesh.vertices).tobytes())
    h.update(np.ascontiguousarray(mesh.faces).tobytes())
    key = h.hexdigest()
    mesh.__dict__["_mesh_key"] = (mesh.vertices, mesh.faces, key)
    return key


class SpectralCache:
    """Caches Laplace operators and eigenbases by mesh content, so re-running the
    pipeline with another base shape (or re-sampling one Blender frame) recomputes
    only what changed. Not thread-safe; one cache per pipeline run or per add-on scene."""

    def __init__(self, laplacian_kind: str = "auto", directory: str | None = None):
        """directory: optional folder where eigenbases are also stored (`<key>_<kind>.npz`),
        so a new process (a re-run of a benchmark or CLI) reuses them."""
        self.kind = laplacian_kind
        self.directory = directory
        self._ops: dict[str, LaplaceOperator] = {}
        self._bases: dict[str, SpectralBasis] = {}
        # seconds spent and calls made building operators / eigenbases (benchmarks and the
        # results' timings_s read these; an eigenbasis's seconds exclude its operator's)
        self.stats = {"laplacian_s": 0.0, "laplacian_n": 0, "eigenbasis_s": 0.0, "eigenbasis_n": 0,
                      "eigenbasis_disk_hits": 0}
        # shape differences by (collection key, base, k1, k2), filled by core.matching
        self.differences: dict = {}

    def operator(self, mesh: Mesh) -> LaplaceOperator:
        import time

        key = mesh_key(mesh)
        if key not in self._ops:
            t0 = time.perf_counter()
            self._ops[key] = laplace_operator(mesh, kind=self.kind)
            self.stats["laplacian_s"] += time.perf_counter() - t0
            self.stats["laplacian_n"] += 1
        return self._ops[key]

    def operators(self, meshes, progress=None) -> list[LaplaceOperator]:
        """operator(m) for every mesh; the missing ones built together, shared with worker
        processes when there are many (core.operator_pool; the same operators either way)."""
        import time

        from .operator_pool import build_operators

        keys = [mesh_key(m) for m in meshes]
        missing = {}
        for key, m in zip(keys, meshes):
            if key not in self._ops and key not in missing:
                missing[key] = m
        if missing:
            t0 = time.perf_counter()
            for key, op in zip(missing, build_operators(list(missing.values()), self.kind, progress=progress)):
                self._ops[key] = op
            self.stats["laplacian_s"] += time.perf_counter() - t0
            self.stats["laplacian_n"] += len(missing)
        return [self._ops[key] for key in keys]

    def has_basis(self, mesh: Mesh, k: int) -> bool:
        """Whether basis(mesh, k) is in memory or on disk already (nothing to compute)."""
        import os

        key = mesh_key(mesh)
        b = self._bases.get(key)
        if b is not None and b.k >= k:
            return True
        return bool(self.directory) and os.path.isfile(os.path.join(self.directory, f"{key}_{self.kind}.npz"))

    def store(self, mesh: Mesh, op: LaplaceOperator, basis: SpectralBasis | None = None) -> None:
        """Keep an operator (and eigenbasis) of `mesh` built elsewhere (core.operator_pool's
        workers: the same code on the same arrays); what is cached already is kept."""
        key = mesh_key(mesh)
        self._ops.setdefault(key, op)
        if basis is not None and (key not in self._bases or self._bases[key].k < basis.k):
            self._bases[key] = SpectralBasis(basis.eigenvalues, basis.eigenvectors, self._ops[key])

    def _keep(self, key: str, b: SpectralBasis) -> None:
        """Cache a freshly computed basis (and write it to the directory, if any)."""
        import os

        self._bases[key] = b
        if self.directory:
            os.makedirs(self.directory, exist_ok=True)
            np.savez(os.path.join(self.directory, f"{key}_{self.kind}.npz"),
                     eigenvalues=b.eigenvalues, eigenvectors=b.eigenvectors)

    def bases(self, meshes, k: int) -> None:
        """Build the missing eigenbases (k functions) of `meshes` side by side, one thread
        each (scipy's ARPACK and SuperLU release the GIL: two proxies of 6000 vertices 1.8
        -> 1.4 s of wall at load 10), so that basis(m, k) then finds them; the same arrays as
        built one by one. The wall time counts in stats["eigenbasis_s"]."""
        import time
        from concurrent.futures import ThreadPoolExecutor

        todo = {}
        for m in meshes:
            key = mesh_key(m)
            if key not in todo and not self.has_basis(m, k):
                todo[key] = m
        if len(todo) < 2:
            return
        ops = [self.operator(m) for m in todo.values()]  # timed as Laplacians, here
        t0 = time.perf_counter()
        with ThreadPoolExecutor(max_workers=len(ops)) as pool:
            built = list(pool.map(lambda op: spectral_basis(op, k), ops))
        self.stats["eigenbasis_s"] += time.perf_counter() - t0
        self.stats["eigenbasis_n"] += len(built)
        for key, b in zip(todo, built):
            self._keep(key, b)

    def basis(self, mesh: Mesh, k: int) -> SpectralBasis:
        """Eigenbasis with at least k functions; a larger cached one is sliced."""
        import os
        import time

        key = mesh_key(mesh)
        b = self._bases.get(key)
        if (b is None or b.k < k) and self.directory:
            path = os.path.join(self.directory, f"{key}_{self.kind}.npz")
            if os.path.isfile(path):
                with np.load(path) as z:
                    if z["eigenvalues"].shape[0] >= k:
                        b = SpectralBasis(z["eigenvalues"], z["eigenvectors"], self.operator(mesh))
                        self._bases[key] = b
                        self.stats["eigenbasis_disk_hits"] += 1
        if b is None or b.k < k:
            op = self.operator(mesh)  # timed as a Laplacian, not inside the eigenbasis
            t0 = time.perf_counter()
            b = spectral_basis(op, k)
            self.stats["eigenbasis_s"] += time.perf_counter() - t0
            self.stats["eigenbasis_n"] += 1
            self._keep(key, b)
        if b.k == k:
            return b
        return SpectralBasis(b.eigenvalues[:k], b.eigenvectors[:, :k], b.operator)
