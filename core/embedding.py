"""Shape-space embedding (METHOD.md step 4): distances between shape-difference operators
and classical multidimensional scaling with the energy rule for the dimension."""
from __future__ import annotations

import numpy as np
import scipy.linalg as sla

SPD_EPS = 1e-4  # (V + eps I) before the SPD distance: V from a non-bijective map can be near-singular


def spd_distance_matrix(ops: list[np.ndarray], eps: float = SPD_EPS) -> np.ndarray:
    """(n, n) Riemannian distances on SPD matrices, d^2(V1, V2) = sum log^2 lambda_i(V1, V2)
    (generalized eigenvalues of the pair) [Bhatia 2009, eq. 6.14], after adding eps*I."""
    n = len(ops)
    k = ops[0].shape[0]
    reg = [0.5 * (V + V.T) + eps * np.eye(k) for V in ops]
    # whiten once per matrix: lambda(V1, V2) = eig(L2^-1 V1 L2^-T) with V2 = L2 L2^T
    D = np.zeros((n, n))
    chol = [np.linalg.cholesky(V) for V in reg]
    for j in range(n):
        Linv = sla.solve_triangular(chol[j], np.eye(k), lower=True)
        for i in range(j + 1, n):
            lam = np.linalg.eigvalsh(Linv @ reg[i] @ Linv.T)
            D[i, j] = D[j, i] = np.sqrt(np.sum(np.log(np.maximum(lam, 1e-300)) ** 2))
    return D


def frobenius_distance_matrix(ops: list[np.ndarray]) -> np.ndarray:
    """(n, n) Euclidean (Frobenius) distances between the matrices."""
    X = np.stack([np.asarray(o, float).ravel() for o in ops])
    g = X @ X.T
    sq = np.diag(g)
    return np.sqrt(np.maximum(sq[:, None] + sq[None, :] - 2 * g, 0.0))


def distance_matrix(ops: list[np.ndarray], inner_product: str) -> np.ndarray:
    """Distances for "area" (SPD Riemannian) or "conformal" (Frobenius) operators."""
    if inner_product == "area":
        return spd_distance_matrix(ops)
    if inner_product == "conformal":
        return frobenius_distance_matrix(ops)
    raise ValueError(f"inner_product must be 'area' or 'conformal', not {inner_product!r}")


def classical_mds(D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Classical MDS of an (n, n) distance matrix.

    Returns (coords (n, n) with columns ordered by decreasing eigenvalue, eigenvalues (n,)
    clipped at 0). coords[:, :d] is the d-dimensional embedding (rows = shapes)."""
    n = D.shape[0]
    J = np.eye(n) - 1.0 / n
    Bm = -0.5 * J @ (D ** 2) @ J
    lam, vec = np.linalg.eigh(0.5 * (Bm + Bm.T))
    order = np.argsort(lam)[::-1]
    lam = np.maximum(lam[order], 0.0)
    vec = vec[:, order]
    return vec * np.sqrt(lam), lam


def energy_dimension(eigenvalues: np.ndarray, beta: float) -> int:
    """Smallest d whose leading eigenvalues keep at least beta of the total (>= 1)."""
    lam = np.maximum(np.asarray(eigenvalues, float), 0.0)
    total = lam.sum()
    if total <= 0:
        return 1
    c = np.cumsum(lam) / total
    return int(np.searchsorted(c, beta - 1e-12) + 1)


MIN_DIMENSION = 3


def common_dimension(eig_a: np.ndarray, eig_b: np.ndarray, beta: float, max_dim: int | None = None) -> int:
    """Smallest d keeping beta of the energy for BOTH collections, at least MIN_DIMENSION
    (capped at max_dim and at n-1).

    The floor is ours: when one shape dominates a collection's variance the energy rule can
    land on d = 1 or 2, where the Procrustes rotation leaves almost nothing to match on (in
    1-D only a sign). Measured on a 10-expression ICT draw (evaluation/sbc14.py, n = 10,
    draw 1): 95 % of the energy on one axis, 5/10 matched at d = 1, 10/10 at d = 3."""
    d = max(energy_dimension(eig_a, beta), energy_dimension(eig_b, beta), MIN_DIMENSION)
    cap = min(len(eig_a), len(eig_b)) - 1
    if max_dim is not None:
        cap = min(cap, max_dim)
    return int(max(1, min(d, cap)))
