"""A functional map between two shapes from point descriptors alone (no collection, no landmarks).

C (k, k) maps functions on A to functions on B in their reduced bases (the convention of
core.intermap). With descriptors D_A, D_B (corresponding columns: the same signature on both
shapes, each column at unit S-norm) and their coefficients A = Phi_A^T S_A D_A, B likewise,
C minimises the quadratic

    E(C) = w_d ||C A - B||^2 / (k ||A||^2)
         + w_l  ||C L_A - L_B C||^2                 (Laplacian commutativity)
         + w_m  sum_f ||C M_f^A - M_f^B C||^2       (descriptor commutativity)
         + w_o  sum_f ||C O_f^A - O_f^B C||^2       (orientation preservation)

(core.descriptors builds M and O), each commutator group scaled to unit operator norm as in
core.intermap.analogy_terms, so the weights compare groups like with like. E is a positive
definite quadratic in the k^2 entries of C: its minimiser solves one dense (k^2 x k^2)
linear system, built in closed form (`commutator_normal_matrix`); at k = 30 that is 900
unknowns and well under a second. These are the energies of pyFM's automatic pipeline
(Ovsjanikov et al. 2012; Nogneng & Ovsjanikov 2017; Ren et al. 2018) solved exactly
instead of by L-BFGS.
"""
from __future__ import annotations

import numpy as np

from . import descriptors
from .intermap import _commutator_norm2
from .laplacian import SpectralBasis

W_DESCRIPTORS = 1.0
W_LAPLACIAN = 0.1
W_COMMUTATIVITY = 1.0
W_ORIENTATION = 1.0


def commutator_normal_matrix(X: np.ndarray, Y: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(k^2, k^2) H with vec(C)^T H vec(C) = sum_t w_t ||C X_t - Y_t C||_F^2 (row-major vec;
    X, Y (T, k, k), w (T,)). With K_t = I (x) X_t^T - Y_t (x) I:
    K_t^T K_t = I (x) X_t X_t^T + Y_t^T Y_t (x) I - Y_t (x) X_t - Y_t^T (x) X_t^T."""
    T, k, _ = X.shape
    eye = np.eye(k)
    XX = np.einsum("t,tij,tlj->il", w, X, X)
    YY = np.einsum("t,tji,tjl->il", w, Y, Y)
    H = np.kron(eye, XX) + np.kron(YY, eye)
    # sum_t w_t (Y_t (x) X_t)[(i, j), (a, b)] = sum_t w_t Y_t[i, a] X_t[j, b]: one product
    M = ((w[:, None] * Y.reshape(T, k * k)).T @ X.reshape(T, k * k)).reshape(k, k, k, k)
    M = M.transpose(0, 2, 1, 3).reshape(k * k, k * k)
    H -= M + M.T
    return H


def _group(H: np.ndarray, X: np.ndarray, Y: np.ndarray, weight: float) -> None:
    """Add weight * (the commutator group X, Y at unit operator norm) to H in place."""
    if weight <= 0 or len(X) == 0:
        return
    total = sum(_commutator_norm2(x, y) for x, y in zip(X, Y))
    if total > 1e-300:
        H += commutator_normal_matrix(X, Y, np.full(len(X), weight / total))


class DescriptorSystem:
    """The terms of E for one set of corresponding descriptors, built once at size k_max;
    `solve(k)` fits C at any k <= k_max from the leading blocks (the bases are nested, so the
    leading k x k block of an operator at k_max is the operator at k). desc_A (nw_A, p),
    desc_B (nw_B, p): corresponding descriptors on the welded vertices of the two bases
    (rescaled here to unit S-norm per column)."""

    def __init__(self, basis_A: SpectralBasis, basis_B: SpectralBasis, desc_A: np.ndarray, desc_B: np.ndarray,
                 k_max: int, w_descriptors: float = W_DESCRIPTORS, w_laplacian: float = W_LAPLACIAN,
                 w_commutativity: float = W_COMMUTATIVITY, w_orientation: float = W_ORIENTATION):
        if desc_A.shape[1] != desc_B.shape[1]:
            raise ValueError(f"descriptor counts differ: {desc_A.shape[1]} on A, {desc_B.shape[1]} on B")
        self.bases = (basis_A, basis_B)
        self.k_max = k = int(min(k_max, basis_A.k, basis_B.k))
        self.weights = {"descriptors": w_descriptors, "laplacian": w_laplacian,
                        "commutativity": w_commutativity, "orientation": w_orientation}
        DA = descriptors.normalized(np.asarray(desc_A, float), basis_A.operator.mass)
        DB = descriptors.normalized(np.asarray(desc_B, float), basis_B.operator.mass)
        self.coef_A = basis_A.eigenvectors[:, :k].T @ (basis_A.operator.mass[:, None] * DA)  # (k, p)
        self.coef_B = basis_B.eigenvectors[:, :k].T @ (basis_B.operator.mass[:, None] * DB)
        builders = {"commutativity": descriptors.multiplication_operators,
                    "orientation": descriptors.orientation_operators}
        # operator groups per descriptor: {name: (X (p, k, k) on A, Y (p, k, k) on B)}
        self.operators = {name: (build(basis_A, DA, k), build(basis_B, DB, k))
                          for name, build in builders.items() if self.weights[name] > 0}

    def extended(self, desc_A: np.ndarray, desc_B: np.ndarray, k_max: int | None = None) -> "DescriptorSystem":
        """This system with the descriptors desc_A, desc_B (nw, q) added, at size
        min(k_max, this one's). Each descriptor's terms are independent, so only the new
        descriptors' operators are computed."""
        k = self.k_max if k_max is None else int(min(k_max, self.k_max))
        w = self.weights
        new = DescriptorSystem(*self.bases, desc_A, desc_B, k, w["descriptors"], w["laplacian"],
                               w["commutativity"], w["orientation"])
        new.coef_A = np.hstack([new.coef_A, self.coef_A[:k]])
        new.coef_B = np.hstack([new.coef_B, self.coef_B[:k]])
        for name, (X, Y) in self.operators.items():
            Xn, Yn = new.operators[name]
            new.operators[name] = (np.concatenate([Xn, X[:, :k, :k]]), np.concatenate([Yn, Y[:, :k, :k]]))
        return new

    def solve(self, k: int) -> np.ndarray:
        """(k, k) C minimising E on the leading k functions of both bases."""
        k = int(min(k, self.k_max))
        basis_A, basis_B = self.bases
        A, B = self.coef_A[:k], self.coef_B[:k]
        scale = self.weights["descriptors"] / max(k * float(np.sum(A * A)), 1e-300)
        H = scale * np.kron(np.eye(k), A @ A.T)
        rhs = scale * (B @ A.T).ravel()
        _group(H, np.diag(basis_A.eigenvalues[:k])[None], np.diag(basis_B.eigenvalues[:k])[None],
               self.weights["laplacian"])
        for name, (X, Y) in self.operators.items():
            _group(H, X[:, :k, :k], Y[:, :k, :k], self.weights[name])
        H[np.diag_indices_from(H)] += 1e-12 * np.trace(H) / len(H)
        return np.linalg.solve(H, rhs).reshape(k, k)


def descriptor_functional_map(basis_A: SpectralBasis, basis_B: SpectralBasis, desc_A: np.ndarray,
                              desc_B: np.ndarray, k: int, **weights) -> np.ndarray:
    """(k, k) C minimising E (module docstring) at size k (DescriptorSystem(...).solve(k))."""
    return DescriptorSystem(basis_A, basis_B, desc_A, desc_B, k, **weights).solve(k)
