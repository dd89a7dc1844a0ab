"""Shape-difference operators of a collection w.r.t. a base shape (METHOD.md steps 2-3).

For base shape M (basis Psi_M, eigenvalues D_M, k1 functions) and shape N of the same
collection with the intra-map T: N -> M (selection matrix Pi, n_N x n_M):
- area:      V = F^T F              with F = Psi_N^T S_N Pi Psi_M (k2 x k1)
- conformal: R = D_M^+ F^T D_N F
and in the k2 -> infinity limit (settings.k2 is None, the default), which needs no
eigenbasis of N at all:
- area:      V = (Pi Psi_M)^T S_N (Pi Psi_M)
- conformal: R = D_M^+ (Pi Psi_M)^T W_N (Pi Psi_M)
Everything lives on welded vertices (core.laplacian); shapes are unit-area normalized.

Shapes meshed unlike their base: the limit is exact only when Pi is a bijection of welded
vertices (a shared or re-ordered triangulation). Where it is not (each shape remeshed on
its own, the intra-map a nearest-vertex map), Pi Psi_M is piecewise constant on N and
W_N / S_N measure its jumps, i.e. the remeshing, not the pose: on the remeshed ICT faces
with 20 expressions the conformal embedding aligned at chance (score 0.8-0.95) and the
area one preferred a wrong swap of two nearly still expressions. For such a shape the
functional map onto N's first k1 eigenfunctions is used whatever settings.k2 is None
(finite_k2: F smooths the selection; there conformal aligns at score ~0.42 and the
20-expression set is matched all right). Shared triangulations are computed as before.

Zero eigenvalues: a mesh has one (numerically ~1e-14, clipped to 0) per connected piece.
D_M^+ is the pseudo-inverse: 1/lambda for the non-zero eigenvalues, 0 for the zero ones
(the first `basis.n_zero` eigenpairs and any eigenvalue below 1e-9 * lambda_max). So the
rows of R for the piecewise-constant eigenfunctions are zero; their columns are zero too
(W kills constants), R is (k1, k1) with a zero leading block, and R_{M,M} = diag(0.., 1..).
The area operator keeps every eigenpair (V_{M,M} = I).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .collection import Collection
from .functional_maps import functional_map, welded_selection
from .laplacian import SpectralBasis, SpectralCache
from .progress import report
from .settings import MethodSettings


@dataclass
class ShapeDifferences:
    """Shape differences of every shape of a collection w.r.t. shape `base`.

    basis: first k1 eigenpairs of the base shape (the basis C lives in);
    area[i], conformal[i]: (k1, k1) V_{base,i}, R_{base,i} (identity-like for i == base);
    extrinsic[i]: (k1, k1) E_{base,i} (core.extrinsic_difference), filled by core.matching
    when the extrinsic inner product is used (None until then).
    """

    base: int
    basis: SpectralBasis
    area: list[np.ndarray]
    conformal: list[np.ndarray]
    extrinsic: list[np.ndarray] | None = None


def inverse_eigenvalues(basis: SpectralBasis) -> np.ndarray:
    """(k,) 1/lambda for non-zero eigenvalues, 0 for the zero ones (see module docstring)."""
    lam = np.asarray(basis.eigenvalues, float)
    zero = lam <= 1e-9 * max(float(lam.max()), 1e-300)
    zero[: basis.n_zero] = True
    inv = np.zeros_like(lam)
    inv[~zero] = 1.0 / lam[~zero]
    return inv


def finite_k2(selection: np.ndarray, n_base: int, settings: MethodSettings) -> int | None:
    """The basis size on a non-base shape: settings.k2; when that is None (the k2 -> inf
    limit), None where the welded selection (nw_i,) is a bijection onto the base's n_base
    welded vertices, else settings.k1 (module docstring: shapes meshed unlike their base)."""
    if settings.k2 is not None:
        return int(settings.k2)
    sel = np.asarray(selection)
    if len(sel) == n_base and np.bincount(sel, minlength=n_base).max(initial=0) == 1:
        return None
    return int(settings.k1)


def shape_differences(col: Collection, base: int, settings: MethodSettings, cache: SpectralCache,
                      progress=None) -> ShapeDifferences:
    """Area and conformal shape differences of every shape of `col` w.r.t. shape `base`.

    settings.k1 functions on the base, settings.k2 on the others (None: k2 -> inf limit, or
    k1 on a shape meshed unlike the base: finite_k2).
    progress(stage, fraction) is called per shape and may raise Cancelled.
    """
    stage = f"shape differences ({col.name})"
    report(progress, stage, 0.0)
    k1 = int(settings.k1)
    basis = cache.basis(col.shapes[base], k1)
    psi = basis.eigenvectors
    dinv = inverse_eigenvalues(basis)
    area: list[np.ndarray] = []
    conformal: list[np.ndarray] = []
    n = len(col)
    for i in range(n):
        if i == base:
            area.append(np.eye(k1))
            conformal.append(np.diag((dinv > 0).astype(float)))
        else:
            sel = welded_selection(col, i, base, cache)
            pm = psi[sel]  # Pi Psi_M, (nw_i, k1)
            k2 = finite_k2(sel, psi.shape[0], settings)
            if k2 is None:
                op = cache.operator(col.shapes[i])
                V = pm.T @ (op.mass[:, None] * pm)
                R = dinv[:, None] * (pm.T @ (op.stiffness @ pm))
            else:
                bn = cache.basis(col.shapes[i], k2)
                F = functional_map(basis, bn, sel)  # (k2, k1)
                V = F.T @ F
                R = dinv[:, None] * (F.T @ (bn.eigenvalues[:, None] * F))
            area.append(0.5 * (V + V.T))
            conformal.append(R)
        report(progress, stage, (i + 1) / n)
    return ShapeDifferences(base, basis, area, conformal)
