"""A shape collection synthesized from one shape by modal analysis (METHOD.md step 9;
Huang, Wicke, Adams & Guibas 2009, "Shape decomposition using modal analysis", sec. 4).

Deformation energy: linearized as-rigid-as-possible [Sorkine & Alexa 2007]. For a
displacement u (n, 3) of the rest vertices p, with a per-vertex infinitesimal rotation
omega_i,
    E(u) = min_omega sum_i sum_{j ~ i} w_ij |(u_i - u_j) - omega_i x (p_i - p_j)|^2,
a quadratic form u^T H u with H = A - B C^-1 B^T (A = 2 L (x) I_3 the weighted graph
Laplacian, C block-diagonal 3 x 3 per vertex, B the coupling; the Schur complement of a
PSD form, so H is PSD). Its kernel holds the 6 rigid motions of every connected piece. The
weights w_ij >= 0 are the off-diagonal entries of the robust (intrinsic Delaunay) Laplacian
of core.laplacian on the welded, unit-area mesh (its point-cloud Laplacian when the mesh has
several pieces, whose k-nearest-neighbour edges tie the pieces together). The modes are the
eigenvectors of H x = lambda S x (S the lumped areas, per coordinate) with the smallest
non-zero eigenvalues (the 6 x pieces zero modes skipped), computed exactly by shift-invert
Lanczos or, by default and much faster, by Rayleigh-Ritz in a subspace of smoothly blended
rigid motions (`vibration_modes`).

Collection: the rest shape, then for each mode k the two shapes rest +/- a u_k, with u_k
S-normalized (area-weighted RMS displacement 1 on the unit-area mesh) and
a = amplitude * sqrt(total area): the +/- pair makes the set independent of the modes'
arbitrary signs. All shapes share the rest mesh's faces: identity intra-maps.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.csgraph as csgraph
import scipy.sparse.linalg as spla

from .collection import Collection
from .errors import MeshError
from .laplacian import LaplaceOperator, laplace_operator
from .mesh import Mesh
from .progress import report

DEFAULT_AMPLITUDE = 0.1


def _cross_blocks(e: np.ndarray) -> np.ndarray:
    """(k, 3, 3) matrices [e]x with [e]x v = e x v."""
    z = np.zeros(len(e))
    return np.stack([np.stack([z, -e[:, 2], e[:, 1]], 1),
                     np.stack([e[:, 2], z, -e[:, 0]], 1),
                     np.stack([-e[:, 1], e[:, 0], z], 1)], 1)


def arap_hessian(vertices: np.ndarray, weights: sp.spmatrix) -> sp.csr_matrix:
    """(3n, 3n) H of the linearized ARAP energy at rest (module docstring), coordinates
    interleaved (x0, y0, z0, x1, ...). weights: (n, n) symmetric, w_ij >= 0 off the diagonal."""
    n = len(vertices)
    Wc = sp.coo_matrix(weights)
    keep = (Wc.row != Wc.col) & (Wc.data > 0)
    i, j, w = Wc.row[keep], Wc.col[keep], Wc.data[keep]  # ordered pairs, both directions
    L = sp.coo_matrix((w, (i, j)), shape=(n, n)).tocsr()
    L = sp.diags(np.asarray(L.sum(axis=1)).ravel()) - L
    A = 2.0 * sp.kron(L, sp.eye(3), format="csr")
    e = vertices[i] - vertices[j]                           # (k, 3)
    X = w[:, None, None] * _cross_blocks(e)                 # w_ij [e_ij]x
    # C_i = sum_j w_ij [e]x^T [e]x = sum_j w_ij (|e|^2 I - e e^T)
    ee = np.einsum("ka,kb->kab", e, e)
    Ck = w[:, None, None] * (np.einsum("ka,ka->k", e, e)[:, None, None] * np.eye(3) - ee)
    C = np.zeros((n, 3, 3))
    np.add.at(C, i, Ck)
    tr = np.trace(C, axis1=1, axis2=2)
    C += (1e-9 * np.maximum(tr, 1e-300))[:, None, None] * np.eye(3)
    Cinv = np.linalg.inv(C)
    # B: rows u (3n), cols omega (3n); cross term 2 sum (u_i - u_j)^T w [e]x omega_i
    a, b = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
    rows_i = (3 * i[:, None, None] + a[None]).ravel()
    rows_j = (3 * j[:, None, None] + a[None]).ravel()
    cols = (3 * i[:, None, None] + b[None]).ravel()
    data = X.ravel()
    B = sp.coo_matrix((np.concatenate([data, -data]), (np.concatenate([rows_i, rows_j]), np.concatenate([cols, cols]))),
                      shape=(3 * n, 3 * n)).tocsr()
    rr = (3 * np.arange(n)[:, None, None] + a[None]).ravel()
    cc = (3 * np.arange(n)[:, None, None] + b[None]).ravel()
    Ci = sp.csr_matrix((Cinv.ravel(), (rr, cc)), shape=(3 * n, 3 * n))
    # E = u^T A u + 2 u^T B omega + omega^T C omega  ->  min over omega: u^T (A - B C^-1 B^T) u
    H = A - B @ Ci @ B.T
    H = 0.5 * (H + H.T)
    return H.tocsr()


@dataclass
class Modes:
    """eigenvalues (k,) ascending (non-zero ones only), displacements (k, n, 3) on the ORIGINAL
    vertices, in the mesh's own units per unit amplitude (area-weighted RMS sqrt(total area))."""

    eigenvalues: np.ndarray
    displacements: np.ndarray
    n_zero: int


def _n_pieces(weights: sp.spmatrix) -> int:
    return int(csgraph.connected_components(sp.csr_matrix(weights) != 0, directed=False)[0])


def rigid_field_subspace(vertices: np.ndarray, functions: np.ndarray) -> np.ndarray:
    """(3n, 6K) displacement fields phi_k e_a (translations) and phi_k (e_a x p) (rotations
    about the origin) for the K functions (n, K) and the 3 axes e_a: smoothly blended rigid
    motions, the shape of low vibration modes (a limb turning about a joint). The rigid
    motions of the whole mesh are in the span when a constant function is among them."""
    n, K = functions.shape
    fields = []
    for a in range(3):
        ea = np.zeros(3)
        ea[a] = 1.0
        for base in (np.tile(ea, (n, 1)), np.cross(ea, vertices)):
            fields.append((functions[:, None, :] * base[:, :, None]).reshape(3 * n, K))
    return np.concatenate(fields, axis=1)


def localize_modes(vecs: np.ndarray, mass: np.ndarray, vals: np.ndarray, max_iter: int = 500,
                   tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray]:
    """Rotate S-orthonormal modes (3n, k) within their span to make them local: maximise
    sum_k sum_i m_i |u_k(i)|^4 (a rotation-invariant quartimax of the per-vertex displacement
    magnitudes; mass (n,) the vertex areas) by the polar-decomposition ascent used for
    varimax. The eigenvectors of near-equal eigenvalues mix arbitrarily (a symmetric shape
    has nearly equal left and right modes, whose eigenvectors are their sums and
    differences), so two similar shapes get differently mixed modes; localized ones (left
    ear, right ear, tail, a leg) are the same on both. Returns (vectors (3n, k), their
    energies u^T H u (k,)), sorted by energy."""
    n = len(mass)
    k = vecs.shape[1]
    R = np.eye(k)
    last = -np.inf
    for _ in range(max_iter):
        V = vecs @ R  # (3n, k), coordinates interleaved per vertex
        V3 = V.reshape(n, 3, k)  # a view: scaled in place below
        mag2 = np.einsum("ick,ick->ik", V3, V3)  # (n, k) |u_q(i)|^2
        wm = mass[:, None] * mag2
        obj = float(np.einsum("ik,ik->", wm, mag2))
        V3 *= wm[:, None, :]
        G = vecs.T @ V  # sum_i m_i |u_q(i)|^2 u_p(i).u_q(i)
        Us, _, Vt = np.linalg.svd(G)
        R = Us @ Vt
        if obj - last <= tol * abs(obj):
            break
        last = obj
    energies = np.einsum("pq,p,pq->q", R, vals, R)
    order = np.argsort(energies)
    return vecs @ R[:, order], energies[order]


def vibration_modes(mesh: Mesh, n_modes: int = 10, op: LaplaceOperator | None = None, seed: int = 0,
                    method: str = "subspace", basis_size: int = 60, cache=None, localize: bool = False) -> Modes:
    """The n_modes lowest non-rigid ARAP vibration modes of `mesh` (module docstring).

    method "full": shift-invert Lanczos on the whole (3n x 3n) Hessian (exact; its sparse LU
    took ~7-20 s at 7K vertices on a loaded 2-core machine). "subspace" (default, ~1-3 s):
    Rayleigh-Ritz in `rigid_field_subspace` of the first `basis_size` Laplacian
    eigenfunctions (6 x basis_size fields); eigenvalues come out ~30 % above the full ones
    at 60 functions on the Sumner cat but every shape is treated the same way. cache: a
    core.laplacian.SpectralCache to reuse the operator and eigenbasis.
    """
    if method not in ("full", "subspace"):
        raise ValueError(f"method must be 'full' or 'subspace', not {method!r}")
    if op is None:
        op = cache.operator(mesh) if cache is not None else laplace_operator(mesh)
    w = op.welded
    nw = op.n_welded
    verts = (w.vertices - w.vertices.mean(0)) * op.scale
    Wm = -sp.csr_matrix(op.stiffness)
    Wm.setdiag(0)
    Wm.eliminate_zeros()
    n_zero = 6 * _n_pieces(Wm)
    k = n_modes + n_zero
    if 3 * nw - 1 <= k:
        raise MeshError(f"{mesh.name}: {nw} vertices are too few for {n_modes} vibration modes")
    H = arap_hessian(verts, Wm)
    m3 = np.repeat(op.mass, 3)
    if method == "full":
        M = sp.diags(m3)
        sigma = -1e-6 * float(H.diagonal().mean() / np.mean(op.mass))
        v0 = np.random.default_rng(seed).standard_normal(3 * nw)
        vals, vecs = spla.eigsh(H, k=k, M=M, sigma=sigma, which="LM", v0=v0)
        order = np.argsort(vals)
        vals, vecs = vals[order][n_zero:], vecs[:, order][:, n_zero:]
    else:
        from .laplacian import spectral_basis

        K = int(min(max(basis_size, n_modes + 2), nw - 2))
        if cache is not None and cache.operator(mesh) is op:
            phi = cache.basis(mesh, K).eigenvectors
        else:
            phi = spectral_basis(op, K).eigenvectors
        # the constant function of every piece keeps all rigid motions in the span
        U = rigid_field_subspace(verts, phi)
        G = U.T @ (m3[:, None] * U)
        G = 0.5 * (G + G.T)
        gv, gq = np.linalg.eigh(G)
        keep = gv > 1e-10 * gv.max()
        T = gq[:, keep] / np.sqrt(gv[keep])  # S-orthonormal coordinates of the span
        Hr = T.T @ (U.T @ (H @ U)) @ T
        vals, y = np.linalg.eigh(0.5 * (Hr + Hr.T))
        if len(vals) < k:
            raise MeshError(f"{mesh.name}: the mode subspace has only {len(vals)} directions for {k} modes")
        vals = vals[n_zero:k]
        vecs = U @ (T @ y[:, n_zero:k])
    if localize:
        vecs, vals = localize_modes(vecs, op.mass, vals)
    # S-normalize (area-weighted RMS displacement 1 on the unit-area mesh) and fix the sign
    # so that the largest displacement component is positive (the +/- pair makes it moot)
    norms = np.sqrt(np.einsum("ik,i,ik->k", vecs, m3, vecs))
    vecs = vecs / norms
    big = np.argmax(np.abs(vecs), axis=0)
    vecs = vecs * np.sign(vecs[big, np.arange(vecs.shape[1])])
    disp = vecs.T.reshape(n_modes, nw, 3)[:, op.weld, :] / op.scale
    return Modes(vals, disp, n_zero)


def mode_magnitudes(modes: Modes) -> np.ndarray:
    """(k, n) per-vertex displacement magnitude |u_k| of each mode (original vertices, in the
    mesh's units per unit amplitude): a scalar function per mode, blind to the shape's
    orientation, that marks the part the mode moves (a leg, the tail, the jaw)."""
    return np.linalg.norm(modes.displacements, axis=2)


def modal_collection(mesh: Mesh, n_modes: int = 10, amplitude: float = DEFAULT_AMPLITUDE, seed: int = 0,
                     progress=None, op: LaplaceOperator | None = None, method: str = "subspace",
                     cache=None, localize: bool = False) -> Collection:
    """Collection [rest, rest + a u_1, rest - a u_1, ..., rest - a u_n] (2 n_modes + 1
    shapes, identity intra-maps; shape 0 is `mesh` itself), a = amplitude * sqrt(area) for
    S-normalized modes u_k (module docstring). seed: the Lanczos start vector. localize:
    rotate the modes within their span to local ones (`localize_modes`), so that two
    similar shapes get the same modes despite near-equal eigenvalues."""
    if n_modes < 1:
        raise MeshError(f"{mesh.name}: n_modes must be at least 1, got {n_modes}")
    report(progress, "modal analysis", 0.0)
    modes = vibration_modes(mesh, n_modes, op, seed, method=method, cache=cache, localize=localize)
    report(progress, "modal analysis", 0.9)
    shapes = [mesh]
    for k in range(n_modes):
        for sgn, tag in ((1.0, "+"), (-1.0, "-")):
            shapes.append(Mesh(mesh.vertices + sgn * amplitude * modes.displacements[k], mesh.faces,
                               name=f"{mesh.name} mode {k + 1}{tag}"))
    report(progress, "modal analysis", 1.0)
    return Collection(shapes, name=f"{mesh.name} (modal)")
