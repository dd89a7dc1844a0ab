"""Extrinsic shape differences: how a shape sits in space, seen in the base shape's basis.

The intrinsic shape differences (core.shape_difference) see nothing when a shape is made of
pieces that move rigidly (Mixamo robots: ~50 rigid segments under one armature): each
piece's metric does not change with the pose. What changes is where the pieces are.
For base shape M (basis Psi_M, k1 functions) and shape N of the same collection with the
intra-map selection Pi (n_N x n_M; identity for frames of one mesh):

    B_N = (Pi Psi_M)^T S_N X_N                       (k1, 3)
    E_N = B_N B_N^T                                  (k1, k1), symmetric PSD, rank <= 3

X_N (n_N, 3) are N's vertex coordinates centred (area-weighted: sum S_N X_N = 0) and scaled
to unit total area, S_N its lumped mass (summing to 1). B_N holds the three coordinate
functions of N pulled back to the base shape and written in its reduced basis; E_N is the
reduced-basis form of the kernel K(x, y) = <X(x), X(y)>, i.e. (classical MDS) of the
double-centred matrix of squared Euclidean distances between N's points, -1/2 J D^2 J.
E_N is invariant to a rigid motion (and a reflection) of the whole shape N and to scale,
and changes when parts of N move relative to each other. Like the intrinsic operators it
needs an eigenbasis of the base shape only.

Distance between two extrinsic differences (`extrinsic_distance_matrix`): the
Bures-Wasserstein distance on PSD matrices,
    d^2(E_i, E_j) = tr E_i + tr E_j - 2 tr (E_i^1/2 E_j E_i^1/2)^1/2
                  = min over Q in O(3) of ||B_i - B_j Q||_F^2,
i.e. the distance between the two low-passed coordinate embeddings after the best
rotation/reflection of one onto the other. It is the natural metric of the rank-3 PSD
cone (it depends on E only, not on the arbitrary frame of B) and, unlike
||E_i - E_j||_F, it is of the first order in the coordinates, so its MDS embedding is not
dominated by the largest displacements (squared distances). Both are available
(`metric="bures"` default, `"frobenius"`).
"""
from __future__ import annotations

import numpy as np

from .collection import Collection
from .embedding import frobenius_distance_matrix
from .functional_maps import welded_selection
from .laplacian import LaplaceOperator, SpectralCache, connected_pieces
from .progress import report
from .settings import MethodSettings

EXTRINSIC_RANK = 3  # E = B B^T with B (k1, 3)


def n_pieces(op: LaplaceOperator) -> int:
    """Connected pieces of the welded triangle mesh behind `op` (whatever its kind: a
    point-cloud operator's own connectivity is its kNN graph, not the mesh's)."""
    return connected_pieces(np.asarray(op.welded.faces), len(op.welded.vertices))


def normalized_coordinates(op: LaplaceOperator) -> np.ndarray:
    """(nw, 3) welded vertex coordinates of op's mesh, centred by the lumped mass (sum
    mass * X = 0) and scaled to unit total area (the operator's own scale)."""
    X = np.asarray(op.welded.vertices, float) * op.scale
    return X - op.mass @ X


def extrinsic_factors(col: Collection, base: int, settings: MethodSettings, cache: SpectralCache,
                      progress=None) -> list[np.ndarray]:
    """[B_i (k1, 3) for every shape i of `col`]: (Pi Psi_M)^T S_i X_i w.r.t. shape `base`
    (settings.k1 basis functions of the base); see the module docstring."""
    stage = f"extrinsic differences ({col.name})"
    report(progress, stage, 0.0)
    k1 = int(settings.k1)
    psi = cache.basis(col.shapes[base], k1).eigenvectors
    out = []
    n = len(col)
    for i in range(n):
        op = cache.operator(col.shapes[i])
        pm = psi if i == base else psi[welded_selection(col, i, base, cache)]  # (nw_i, k1)
        out.append(pm.T @ (op.mass[:, None] * normalized_coordinates(op)))
        report(progress, stage, (i + 1) / n)
    return out


def extrinsic_differences(col: Collection, base: int, settings: MethodSettings, cache: SpectralCache,
                          progress=None) -> list[np.ndarray]:
    """[E_i = B_i B_i^T (k1, k1) symmetric PSD for every shape i of `col`] w.r.t. shape `base`."""
    return [B @ B.T for B in extrinsic_factors(col, base, settings, cache, progress)]


def _factor(E: np.ndarray) -> np.ndarray:
    """(k, r) F with F F^T = E (PSD; r = EXTRINSIC_RANK leading eigenpairs, or all when
    E is not of that form)."""
    E = 0.5 * (E + E.T)
    lam, vec = np.linalg.eigh(E)
    lam = np.maximum(lam, 0.0)
    r = EXTRINSIC_RANK if lam[-EXTRINSIC_RANK - 1:-EXTRINSIC_RANK].sum() <= 1e-9 * max(lam[-1], 1e-300) \
        else len(lam)
    lam, vec = lam[-r:], vec[:, -r:]
    return vec * np.sqrt(lam)


def extrinsic_distance_matrix(ops: list[np.ndarray], metric: str = "bures") -> np.ndarray:
    """(n, n) distances between extrinsic differences E_i (k1, k1).

    metric "bures": Bures-Wasserstein, d^2 = tr E_i + tr E_j - 2 ||F_i^T F_j||_* with
    E = F F^T (= min over orthogonal Q of ||F_i - F_j Q||_F^2); "frobenius": ||E_i - E_j||_F.
    """
    if metric == "frobenius":
        return frobenius_distance_matrix(ops)
    if metric != "bures":
        raise ValueError(f"metric must be 'bures' or 'frobenius', not {metric!r}")
    F = [_factor(np.asarray(E, float)) for E in ops]
    n = len(F)
    tr = np.array([float((f ** 2).sum()) for f in F])
    D = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1, n):
            nuc = np.linalg.svd(F[i].T @ F[j], compute_uv=False).sum()
            D[i, j] = D[j, i] = np.sqrt(max(tr[i] + tr[j] - 2.0 * nuc, 0.0))
    return D
