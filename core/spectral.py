"""Eigenbases of Laplace operators (METHOD.md step 1) and their cache.

spectral_basis(op, k): the first k eigenpairs of W phi = lambda S phi of a
core.laplacian.LaplaceOperator by shift-invert Lanczos; SpectralBasis holds them;
SpectralCache keeps operators and eigenbases by mesh content (mesh_key) across a run.
Moved here from core.laplacian, which still re-exports these names.
"""
from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .errors import MeshError
from .laplacian import LaplaceOperator, laplace_operator
from .mesh import Mesh

EIGSH_EXTRA_VECTORS = 20  # Lanczos vectors beyond k (spectral_basis)
EIGSH_TOL = 0.0  # machine precision: at 1e-10 a 7-fold sphere eigenvalue lost a copy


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
    only what changed. One cache per pipeline run or per add-on scene; two threads may ask
    at once (the matching's side_by_side: a shape built twice is the same; stats go through count)."""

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
        self._stats_lock = threading.Lock()  # the matching builds A's and B's side by side (count)
        # shape differences by (collection key, base, k1, k2), filled by core.matching
        self.differences: dict = {}
        self._siblings: dict[str, SpectralCache] = {}  # caches of other kinds (sibling)

    def sibling(self, kind: str) -> "SpectralCache":
        """The cache of operators of another laplacian `kind` (same directory: its files are
        named by kind), kept on this one and made on first use, so a cache kept across runs
        keeps it too (core.proxy matches the proxies with "auto_knn"); self for its own kind."""
        if kind == self.kind:
            return self
        with self._stats_lock:
            if kind not in self._siblings:
                self._siblings[kind] = SpectralCache(kind, self.directory)
            return self._siblings[kind]

    def build_seconds(self) -> float:
        """Seconds spent building (or waiting for) Laplacians and eigenbases, this cache's and
        its siblings' (the proxies' operators live in a sibling: core.proxy)."""
        with self._stats_lock:
            caches = [self] + list(self._siblings.values())
        return float(sum(c.stats["laplacian_s"] + c.stats["eigenbasis_s"] for c in caches))

    def built_since(self, stats0: dict) -> dict:
        """{"laplacians", "eigenbases"}: this cache's seconds spent building (or waiting for)
        them since stats0 (a copy of `stats` taken before): the timers' parts the stages report
        apart (core.pipeline.stage_times)."""
        with self._stats_lock:
            return {"laplacians": self.stats["laplacian_s"] - stats0["laplacian_s"],
                    "eigenbases": self.stats["eigenbasis_s"] - stats0["eigenbasis_s"]}

    def count(self, name: str, value) -> None:
        """stats[name] += value, safe from several threads (core.threads.side_by_side builds A's
        and B's operators and bases at once; a bare += could lose one of two updates)."""
        with self._stats_lock:
            self.stats[name] += value

    def operator(self, mesh: Mesh) -> LaplaceOperator:
        import time

        key = mesh_key(mesh)
        if key not in self._ops:
            t0 = time.perf_counter()
            self._ops[key] = laplace_operator(mesh, kind=self.kind)
            self.count("laplacian_s", time.perf_counter() - t0)
            self.count("laplacian_n", 1)
        return self._ops[key]

    def cached_operator(self, mesh: Mesh) -> LaplaceOperator | None:
        """The operator of `mesh` if it is cached (nothing is built)."""
        return self._ops.get(mesh_key(mesh))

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
            self.count("laplacian_s", time.perf_counter() - t0)
            self.count("laplacian_n", len(missing))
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
        """Cache a freshly computed basis (and write it to the directory, if any: to a
        temporary file renamed into place, so a process reading the directory meanwhile
        never sees a half-written file)."""
        import os
        import tempfile

        self._bases[key] = b
        if self.directory:
            os.makedirs(self.directory, exist_ok=True)
            fd, tmp = tempfile.mkstemp(suffix=".npz.part", dir=self.directory)
            try:
                with os.fdopen(fd, "wb") as f:
                    np.savez(f, eigenvalues=b.eigenvalues, eigenvectors=b.eigenvectors)
                os.replace(tmp, os.path.join(self.directory, f"{key}_{self.kind}.npz"))
            except BaseException:
                if os.path.exists(tmp):
                    os.remove(tmp)
                raise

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
        self.count("eigenbasis_s", time.perf_counter() - t0)
        self.count("eigenbasis_n", len(built))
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
                        self.count("eigenbasis_disk_hits", 1)
        if b is None or b.k < k:
            op = self.operator(mesh)  # timed as a Laplacian, not inside the eigenbasis
            t0 = time.perf_counter()
            b = spectral_basis(op, k)
            self.count("eigenbasis_s", time.perf_counter() - t0)
            self.count("eigenbasis_n", 1)
            self._keep(key, b)
        if b.k == k:
            return b
        return SpectralBasis(b.eigenvalues[:k], b.eigenvectors[:, :k], b.operator)
