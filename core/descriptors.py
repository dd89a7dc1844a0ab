"""Point descriptors and the operators a descriptor-based functional map needs.

Everything lives on the WELDED vertices of a core.laplacian.SpectralBasis (unit-area mesh),
like the bases themselves; `SpectralBasis.operator.weld` takes a result back to the
original vertices.

- `wave_kernel_signature` (Aubry, Schlickewei & Cremers 2011) and `heat_kernel_signature`
  (Sun, Ovsjanikov & Guibas 2009): per-vertex functions of the Laplace-Beltrami
  eigenpairs, invariant to isometries (and, on unit-area meshes, to scale);
- `multiplication_operators`: (p, k, k) Phi^T S diag(f) Phi, the reduced operator of
  multiplying by descriptor f (descriptor commutativity, Nogneng & Ovsjanikov 2017);
- `orientation_operators`: (p, k, k) O_f[i, j] = int phi_i <n x grad f, grad phi_j> dA, the
  reduced operator of the derivative along the rotated gradient of f (Ren, Poulenard, Wonka
  & Ovsjanikov 2018). A map that keeps the orientation of the surfaces commutes with it
  (C O_f^A = O_f^B C); a mirror map anti-commutes. This is what tells a left paw from a
  right paw, which no intrinsic scalar descriptor can.
- `outward_faces`: faces turned so that the signed volume about the centroid is positive
  (closed surfaces: outward normals), so that two meshes exported with opposite windings
  still agree on what "orientation-preserving" means.
"""
from __future__ import annotations

import numpy as np

from .laplacian import SpectralBasis

N_DESCRIPTORS = 100   # energies / times sampled
DESCRIPTOR_EIGENPAIRS = 100  # eigenpairs the signatures are built from


def _nonzero_pairs(basis: SpectralBasis, k: int | None) -> tuple[np.ndarray, np.ndarray]:
    lam = np.asarray(basis.eigenvalues, float)
    phi = basis.eigenvectors
    if k is not None:
        lam, phi = lam[:k], phi[:, :k]
    keep = lam > 1e-8 * max(float(lam.max()), 1e-300)
    return lam[keep], phi[:, keep]


def wave_kernel_signature(basis: SpectralBasis, n_energies: int = N_DESCRIPTORS, k: int | None = DESCRIPTOR_EIGENPAIRS,
                          sigma_factor: float = 7.0) -> np.ndarray:
    """(nw, n_energies) WKS at log-energies e evenly spaced in [log l_1 + 2 s, log l_k - 2 s]
    (s = sigma_factor * (log l_k - log l_1) / n_energies, the paper's choice), each column
    sum_j exp(-(e - log l_j)^2 / 2 s^2) phi_j^2, divided by sum_j exp(...)."""
    lam, phi = _nonzero_pairs(basis, k)
    ll = np.log(lam)
    s = sigma_factor * (ll[-1] - ll[0]) / n_energies
    lo, hi = ll[0] + 2 * s, ll[-1] - 2 * s
    if hi <= lo:
        lo, hi = ll[0], ll[-1]
    e = np.linspace(lo, hi, n_energies)
    g = np.exp(-(e[:, None] - ll[None, :]) ** 2 / (2 * s * s))  # (n_energies, k)
    return (phi ** 2 @ g.T) / g.sum(1)[None, :]


def heat_kernel_signature(basis: SpectralBasis, n_times: int = N_DESCRIPTORS, k: int | None = DESCRIPTOR_EIGENPAIRS) -> np.ndarray:
    """(nw, n_times) HKS at times geometrically spaced in [4 ln 10 / l_k, 4 ln 10 / l_1],
    each column sum_j exp(-l_j t) phi_j^2 / sum_j exp(-l_j t)."""
    lam, phi = _nonzero_pairs(basis, k)
    t = np.geomspace(4 * np.log(10) / lam[-1], 4 * np.log(10) / lam[0], n_times)
    h = np.exp(-np.outer(lam, t))  # (k, n_times)
    return (phi ** 2 @ h) / h.sum(0)[None, :]


def normalized(D: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """D (n, p) with every column scaled to unit S-norm (sum_i m_i d_i^2 = 1)."""
    n2 = np.einsum("ij,i,ij->j", D, mass, D)
    return D / np.sqrt(np.maximum(n2, 1e-300))[None, :]


def outward_faces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """faces, reversed when the signed volume about the centroid is negative."""
    v = vertices - vertices.mean(0)
    vol = np.einsum("ij,ij->i", v[faces[:, 0]], np.cross(v[faces[:, 1]], v[faces[:, 2]])).sum()
    return faces[:, ::-1] if vol < 0 else faces


def welded_geometry(basis: SpectralBasis) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (nw, 3) centred at unit area, faces (mw, 3) outward) of the basis's mesh."""
    op = basis.operator
    v = (op.welded.vertices - op.welded.vertices.mean(0)) * op.scale
    return v, outward_faces(v, op.welded.faces)


def hat_gradients(vertices: np.ndarray, faces: np.ndarray):
    """(g (3, m, 3): gradient of each corner's hat function on each face, unit normals (m, 3),
    face areas (m,)). Degenerate faces get zero gradients. The gradient of a piecewise-linear
    function F (n, ...) on face t is sum_c g[c, t] F[faces[t, c]]."""
    v0, v1, v2 = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    n = np.cross(v1 - v0, v2 - v0)
    a2 = np.linalg.norm(n, axis=1)
    ok = a2 > 1e-300
    nu = np.zeros_like(n)
    nu[ok] = n[ok] / a2[ok, None]
    inv = np.where(ok, 1.0 / np.where(ok, a2, 1.0), 0.0)[:, None]
    g = np.stack([np.cross(nu, opp) * inv for opp in (v2 - v1, v0 - v2, v1 - v0)])
    return g, nu, 0.5 * a2


def multiplication_operators(basis: SpectralBasis, D: np.ndarray, k: int) -> np.ndarray:
    """(p, k, k) Phi^T S diag(d) Phi for each column d of D (nw, p)."""
    phi = basis.eigenvectors[:, :k]
    n, p = D.shape
    wd = (basis.operator.mass[:, None] * D)[:, :, None] * phi[:, None, :]  # (nw, p, k)
    return (phi.T @ wd.reshape(n, p * k)).reshape(k, p, k).transpose(1, 0, 2)


def orientation_operators(basis: SpectralBasis, D: np.ndarray, k: int) -> np.ndarray:
    """(p, k, k) O_d[i, j] = int phi_i <n x grad d, grad phi_j> dA for each column d of D
    (nw, p), integrated per face with phi_i at the face's mean (module docstring). Per face
    the integrand is linear in phi_j's corner values, sum_c a_c phi_j(corner c) with
    a_c = <n x grad d, grad hat_c>, so each O_d is one (k x m) (m x k) product."""
    v, f = welded_geometry(basis)
    phi = basis.eigenvectors[:, :k]
    g, nu, area = hat_gradients(v, f)                                  # (3, m, 3)
    grad_d = sum(g[c][:, :, None] * D[f[:, c]][:, None, :] for c in range(3))  # (m, 3, p)
    rot = np.cross(nu[:, :, None], grad_d, axis=1)                     # (m, 3, p): n x grad d
    a = np.einsum("cmx,mxp->cmp", g, rot)                              # (3, m, p)
    corners = [phi[f[:, c]] for c in range(3)]                         # (m, k) each
    left = phi[f].mean(1) * area[:, None]                              # (m, k)
    ops = np.empty((D.shape[1], k, k))
    for q in range(D.shape[1]):
        ops[q] = left.T @ (a[0, :, q, None] * corners[0] + a[1, :, q, None] * corners[1]
                           + a[2, :, q, None] * corners[2])
    return ops
