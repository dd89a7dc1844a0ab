"""Functional inter-map between the two base shapes (METHOD.md step 7).

Convention: C (k, k) maps functions on A's base shape to functions on B's base shape in
their reduced bases: a function f = Phi_A a on A becomes Phi_B (C a) on B. A pointwise map
T from B's vertices to A's surface, as a row-stochastic matrix P (n_B, n_A), pulls f back as
P Phi_A a, so C ~ Phi_B^T S_B P Phi_A. A pointwise map is read from C by
`pointwise_map`: A's vertices embedded at the rows of Phi_A C^T (row a: the B-coefficients
C sends a's delta function to), B's at the rows of Phi_B, each B vertex to the nearest A
vertex (ZoomOut's reference code; pyFM's FM_to_p2p default). The other ("adjoint") reading,
rows of Phi_B C against rows of Phi_A, is the same for an orthogonal C but worse for the
non-orthogonal C of ZoomOut and of the denoising rounds (measured on cat/lion and the ICT
faces, see `pointwise_map`).

Shape analogies: for matched pairs (M_i, N_i) with shape-difference operators V_i^A, R_i^A
on A's base and V_i^B, R_i^B on B's base, a good C commutes with them:
    E(C) = w_V sum_i ||C V_i^A - V_i^B C||^2 + w_R sum_i ||C R_i^A - R_i^B C||^2
           + alpha w_D ||C Delta^A - Delta^B C||^2
Each group (area analogies, conformal analogies, Laplacian regularizer) is scaled by w so
that its stacked linear operator C -> (C X - Y C) has unit Frobenius norm (computed in
closed form), then the regularizer gets weight alpha. E is a homogeneous quadratic; its
minimiser on ||C||_F = 1 is the eigenvector of the smallest eigenvalue of the normal operator
H = sum K_t^T K_t, found matrix-free with Lanczos (scipy eigsh), then rescaled so C sends
the constant function of A to the constant function of B (fixing scale and sign).
Refinement: spectral ICP [Ovsjanikov et al. 2012], alternating a nearest-neighbour
pointwise map and the orthogonal C closest to it.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse.linalg as spla

from .errors import ShapeCollError


def _commutator_norm2(X: np.ndarray, Y: np.ndarray) -> float:
    """||K||_F^2 of the linear operator K: C -> C X - Y C (all k x k), in closed form:
    k ||X||^2 + k ||Y||^2 - 2 tr(X) tr(Y)."""
    k = X.shape[0]
    return float(k * np.sum(X * X) + k * np.sum(Y * Y) - 2.0 * np.trace(X) * np.trace(Y))


def analogy_terms(area_A, area_B, conf_A, conf_B, evals_A, evals_B, alpha: float = 0.1,
                  regularizer: bool = True, use_area: bool = True, use_conformal: bool = True):
    """The weighted terms [(weight, X, Y)] of E(C) = sum weight ||C X - Y C||^2.

    area_A/area_B, conf_A/conf_B: lists (one entry per matched pair, same order) of
    (k, k) operators on A's base / B's base; evals_A, evals_B (k,) base eigenvalues.
    Each group is normalized to unit operator Frobenius norm; the regularizer has weight
    alpha (dropped when regularizer=False: the SBC14 energy).
    """
    terms = []
    groups = []
    if use_area:
        groups.append([(np.asarray(x, float), np.asarray(y, float)) for x, y in zip(area_A, area_B)])
    if use_conformal:
        groups.append([(np.asarray(x, float), np.asarray(y, float)) for x, y in zip(conf_A, conf_B)])
    for g in groups:
        norm2 = sum(_commutator_norm2(x, y) for x, y in g)
        if norm2 <= 1e-300:
            continue  # no variation at all in this group
        terms.extend((1.0 / norm2, x, y) for x, y in g)
    if regularizer and alpha > 0:
        DA, DB = np.diag(np.asarray(evals_A, float)), np.diag(np.asarray(evals_B, float))
        norm2 = _commutator_norm2(DA, DB)
        if norm2 > 0:
            terms.append((alpha / norm2, DA, DB))
    if not terms:
        raise ShapeCollError("the inter-map system is empty: the collections show no variation "
                             "and the regularizer is off")
    return terms


def _normal_operator(terms, k: int) -> spla.LinearOperator:
    """H vec(C) = sum_t w_t K_t^T K_t vec(C) with K_t C = C X_t - Y_t C (row-major vec)."""
    Xs = np.stack([t[1] for t in terms])  # (T, k, k)
    Ys = np.stack([t[2] for t in terms])
    w = np.array([t[0] for t in terms])[:, None, None]
    XsT = np.transpose(Xs, (0, 2, 1))
    YsT = np.transpose(Ys, (0, 2, 1))

    def matvec(v):
        C = np.asarray(v, float).reshape(k, k)
        G = w * (C @ Xs - Ys @ C)  # (T, k, k)
        return (G @ XsT - YsT @ G).sum(0).ravel()

    return spla.LinearOperator((k * k, k * k), matvec=matvec, dtype=float)


def energy(C: np.ndarray, terms) -> float:
    """E(C) = sum_t w_t ||C X_t - Y_t C||_F^2."""
    return float(sum(w * np.sum((C @ X - Y @ C) ** 2) for w, X, Y in terms))


def constant_coefficients(basis_on_welded: np.ndarray, mass: np.ndarray) -> np.ndarray:
    """(k,) coefficients of the constant function 1 in an S-orthonormal basis: Phi^T S 1."""
    return basis_on_welded.T @ mass


def fix_scale_sign(C: np.ndarray, const_A: np.ndarray, const_B: np.ndarray) -> np.ndarray:
    """Scale C (any sign) so that C const_A is the best multiple match of const_B:
    s = <C a, b> / ||C a||^2, C <- s C. Raises when C kills the constant function."""
    ca = C @ const_A
    den = float(ca @ ca)
    if den < 1e-24 * max(float(np.sum(C * C)), 1e-300):
        raise ShapeCollError("the inter-map sends the constant function to zero: "
                             "the analogy system is degenerate")
    s = float(ca @ const_B) / den
    if s == 0:
        raise ShapeCollError("the inter-map sends the constant function to a function orthogonal to the constant")
    return s * C


def functional_map(area_A, area_B, conf_A, conf_B, evals_A, evals_B, const_A, const_B,
                   alpha: float = 0.1, regularizer: bool = True, use_area: bool = True,
                   use_conformal: bool = True, seed: int = 0) -> tuple[np.ndarray, float]:
    """(C, energy): minimiser of the normalized analogy energy (module docstring) with
    ||C||_F = 1, then rescaled to map const_A (k,) to const_B (k,)."""
    k = len(evals_A)
    if len(evals_B) != k:
        raise ShapeCollError(f"base bases differ in size: {k} on A, {len(evals_B)} on B")
    terms = analogy_terms(area_A, area_B, conf_A, conf_B, evals_A, evals_B, alpha,
                          regularizer, use_area, use_conformal)
    H = _normal_operator(terms, k)
    if k * k <= 144:  # tiny systems: dense eigendecomposition (ARPACK needs n > ncv)
        Hd = np.stack([H.matvec(col) for col in np.eye(k * k)], axis=1)
        vals, vecs = np.linalg.eigh(0.5 * (Hd + Hd.T))
        C = vecs[:, 0].reshape(k, k)
        return fix_scale_sign(C, const_A, const_B), float(energy(C, terms) / np.sum(C * C))
    rng = np.random.default_rng(seed)
    v0 = rng.standard_normal(k * k)
    try:
        vals, vecs = spla.eigsh(H, k=1, which="SA", v0=v0, tol=1e-10, maxiter=20000,
                                ncv=min(k * k, 64))
    except spla.ArpackNoConvergence as exc:  # pragma: no cover - fall back to the best Ritz vector
        if exc.eigenvectors.shape[1] == 0:
            raise ShapeCollError("the inter-map eigen-solver did not converge") from None
        vals, vecs = exc.eigenvalues, exc.eigenvectors
    C = vecs[:, int(np.argmin(vals))].reshape(k, k)
    e = energy(C, terms) / float(np.sum(C * C))
    return fix_scale_sign(C, const_A, const_B), e


def nearest_rows(X: np.ndarray, Y: np.ndarray, chunk: int = 512) -> tuple[np.ndarray, np.ndarray]:
    """For every row of Y (m, k): index of the nearest row of X (n, k) (nearest_index) and the
    squared distance. chunk: unused (kept for callers)."""
    X = np.asarray(X, float)
    Y = np.asarray(Y, float)
    if X.shape[1] <= 16:
        from scipy.spatial import cKDTree

        d, idx = cKDTree(X).query(Y, k=1)
        return np.asarray(idx, np.int64), np.asarray(d, float) ** 2
    idx = nearest_index(X, Y)
    return idx, np.sum((X[idx] - Y) ** 2, axis=1)


def nearest_index(X: np.ndarray, Y: np.ndarray) -> np.ndarray:
    """(m,) index of the nearest row of X (n, k) for every row of Y (m, k), exact in float64:
    a k-d tree up to 16 dimensions (its build is cheap, and ICP queries few rows),
    core.nearest.CellIndex above (a one-level ball tree; of identical rows the lowest
    index). The cells replaced a chunked float32 brute force that, on the X Bot -> Y Bot
    embeddings (28K x 35K rows, k = 19 / 34 / 50), picked a farther row for 7.5 % / 1.9 % /
    0.45 % of the queries and took 2.5-3.5 s of CPU where the cells take 0.5-1.1 s."""
    X = np.asarray(X, float)
    Y = np.asarray(Y, float)
    if X.shape[1] <= 16:
        from scipy.spatial import cKDTree

        return np.asarray(cKDTree(X).query(Y, k=1)[1], np.int64)
    from .nearest import CellIndex

    return CellIndex(X).nearest(Y)[0]


def spectral_embeddings(C: np.ndarray, phi_A: np.ndarray, phi_B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(emb_A (n_A, k_B), emb_B (n_B, k_B)) = (phi_A[:, :k_A] C^T, phi_B[:, :k_B]) for C
    (k_B, k_A) mapping A's coefficients to B's: the common space in which a B vertex and
    its image on A are close (row a of emb_A is what C makes of the delta function at a,
    row b of emb_B is the delta function at b). Used by `pointwise_map` and by the
    deblurring of core.pointmap (emb_A at A's vertices spans its embedded surface)."""
    C = np.asarray(C, float)
    kB, kA = C.shape
    phi_A = np.asarray(phi_A, float)
    phi_B = np.asarray(phi_B, float)
    if phi_A.shape[1] < kA or phi_B.shape[1] < kB:
        raise ShapeCollError(f"the map is {kB} x {kA} but the bases have {phi_B.shape[1]} (B) and "
                             f"{phi_A.shape[1]} (A) functions")
    return phi_A[:, :kA] @ C.T, phi_B[:, :kB]


def pointwise_map(C: np.ndarray, phi_A: np.ndarray, phi_B: np.ndarray,
                  candidates_A: np.ndarray | None = None) -> np.ndarray:
    """(n_B,) int64: for every vertex of B the vertex of A it maps to, read from C (k_B, k_A)
    (functions on A -> functions on B): the nearest row of phi_A[cand, :k_A] C^T to each row
    of phi_B[:, :k_B] (spectral_embeddings). phi_A (n_A, >= k_A), phi_B (n_B, >= k_B): bases
    at the vertices; candidates_A: indices of A's vertices allowed as images (default all).

    Why this direction: it equals the nearest row of phi_A to each row of phi_B C (the
    "adjoint" query this module used before) only when C is orthogonal. For the projected,
    non-orthogonal C of ZoomOut and of the denoising rounds it is much better. Full pipeline,
    base pair chosen by the matching, mean Euclidean error / sqrt(area) (score_p2p.py),
    adjoint -> this query: cat/lion (base pair 7) nearest neighbours 0.050 -> 0.023, default
    deblurred map 0.034 -> 0.023 (0.025 with the 10 denoising rounds, which no longer help);
    ICT faces (base pair 15) 0.0156 -> 0.0094 and 0.0143 -> 0.0096. Over the ten cat/lion base
    pairs (with the polar start of spectral_icp) the nearest-neighbour error averages 0.025
    instead of 0.049; one pair (6) gets worse (0.038 -> 0.051). On a synthetic pair with a
    local bulge (area grown in one region) the adjoint query cleans a noisy map better (0.003
    vs 0.014 from 0.069), on a stretched pair worse (0.029 vs 0.017): the transposed rows
    carry the local area ratio, the adjoint ones need the pulled-back basis to stay in B's
    span."""
    emb_A, emb_B = spectral_embeddings(C, phi_A, phi_B)
    if candidates_A is None:
        return nearest_index(emb_A, emb_B)
    cand = np.asarray(candidates_A, np.int64)
    return cand[nearest_index(emb_A[cand], emb_B)]


def spectral_icp(C: np.ndarray, phi_A: np.ndarray, phi_B: np.ndarray, mass_B: np.ndarray | None = None,
                 tol: float = 1e-10, max_iter: int = 50, candidates_A: np.ndarray | None = None):
    """Spectral ICP [Ovsjanikov et al. 2012] from C (k, k).

    phi_A (n_A, k), phi_B (n_B, k): bases at the vertices; mass_B (n_B,) area weights of B
    (uniform when None); candidates_A: indices of A's vertices allowed as images (default all).
    Starts from the orthogonal matrix nearest C (its polar factor U V^T), then alternates
    T = pointwise_map(C) (B's vertices -> A's) and C = U V^T from the SVD of
    phi_B^T S_B phi_A[T] (the orthogonal C best explaining T), until the largest change of
    an entry of C is below tol or max_iter steps. Returns (C, T, iterations, last change).

    Why the polar start: for an orthogonal C both ways of reading a map from C agree
    (pointwise_map), but the solved C is not orthogonal, and on cat/lion with base pairs
    4 and 5 reading the first map from it by the transposed query led ICP astray (nearest-
    neighbour error after ZoomOut 0.125 and 0.064, against 0.025 and 0.022 from the
    polar start; the other eight base pairs are unchanged).
    """
    U, _, Vt = np.linalg.svd(np.asarray(C, float))
    C = U @ Vt
    w = np.ones(len(phi_B)) / len(phi_B) if mass_B is None else np.asarray(mass_B, float)
    change = np.inf
    it = 0
    T = None
    for it in range(1, max_iter + 1):
        T = pointwise_map(C, phi_A, phi_B, candidates_A)
        M = phi_B.T @ (w[:, None] * phi_A[T])
        U, _, Vt = np.linalg.svd(M)
        C_new = U @ Vt
        change = float(np.max(np.abs(C_new - C)))
        C = C_new
        if change < tol:
            break
    return C, T, it, change


def constant_fidelity(C: np.ndarray, const_A: np.ndarray, const_B: np.ndarray) -> float:
    """cos^2 of the angle between C const_A and const_B (1: C maps constants to constants)."""
    ca = C @ const_A
    den = float(ca @ ca) * float(const_B @ const_B)
    return float((ca @ const_B) ** 2 / den) if den > 0 else 0.0


def constant_share(C: np.ndarray, const_A: np.ndarray, const_B: np.ndarray) -> float:
    """r = ||C const_A||^2 k / (||C||_F^2 ||const_B||^2): the energy C gives the constant
    function relative to its share of C's (1 for the orthogonal C of an area-preserving
    bijection, where ||C||_F^2 = k and ||C const_A|| = ||const_B||). constant_fidelity sees
    only the angle; a homogeneous minimiser that collapsed onto one or two non-constant
    entries (two procedural bodies of different build: C ~ e_2 e_3^T, cos^2 0.95, r 0.004)
    passes the angle test with a near-zero constant column, which fix_scale_sign then
    blows up."""
    ca = C @ const_A
    return float(ca @ ca) * C.shape[1] / (max(float(np.sum(C * C)), 1e-300) * max(float(const_B @ const_B), 1e-300))


def zoomout(C: np.ndarray, phi_A: np.ndarray, phi_B: np.ndarray, mass_B: np.ndarray, k_end: int,
            step: int = 5, candidates_A: np.ndarray | None = None):
    """Spectral upsampling [Melzi et al. 2019, ZoomOut] of C (k, k) to (k_end, k_end).

    phi_A (n_A, >= k_end), phi_B (n_B, >= k_end) bases at the vertices, mass_B (n_B,) B's
    vertex areas (summing to 1). At each size k: T = pointwise_map(C) (n_B,) B -> A, then
    C <- (phi_B^T S_B phi_B)^-1 phi_B^T S_B phi_A[T] on the first k+step functions (the
    functional map T induces, A -> B, as a weighted least-squares fit). With every vertex of
    B the Gram matrix is the identity (phi_B S-orthonormal) and this is phi_B^T S_B phi_A[T];
    on a subset of B's rows (phi_B[sub], mass_B[sub] renormalized: faster on large meshes)
    the fit corrects for the subset's quadrature: ICT faces, 6000 of 9409 rows, mean
    geodesic error 0.0108 with the plain product, 0.0096 with the fit, 0.0095 with all rows.
    Returns (C, T) with T (n_B,) the last pointwise map (read from C at size k_end)."""
    k = C.shape[0]
    while True:
        T = pointwise_map(C, phi_A[:, :k], phi_B[:, :k], candidates_A)
        if k >= k_end:
            return C, T
        k = min(k + step, k_end)
        Pb = phi_B[:, :k]
        G = Pb.T @ (mass_B[:, None] * Pb)
        C = np.linalg.solve(G, Pb.T @ (mass_B[:, None] * phi_A[T, :k]))


SOLVE_SIZES = tuple(range(4, 21)) + (25, 30, 35, 40, 45, 50)
CONSTANT_FIDELITY_MIN = 0.9
CONSTANT_SHARE_MIN = 0.02  # an order-of-magnitude check (good maps: r >= 0.1; collapsed ones <= 0.004)


def multisize_functional_map(area_A, area_B, conf_A, conf_B, evals_A, evals_B, const_A, const_B, *,
                             alpha: float = 0.1, regularizer: bool = True, k_max: int | None = None,
                             sizes=SOLVE_SIZES, min_fidelity: float = CONSTANT_FIDELITY_MIN, seed: int = 0,
                             patience: int = 5, min_share: float = CONSTANT_SHARE_MIN):
    """Solve the analogy system on the leading k x k blocks for k in `sizes` (<= k_max) and
    keep the largest k whose minimiser still maps the constant function to the constant
    function (constant_fidelity >= min_fidelity).

    Why: the operators' leading blocks are exactly the operators of the smaller basis (the
    base basis is nested), and with many functions the homogeneous minimiser degenerates
    (on cat/lion at k = 50 it correlates 0.18 with the ground-truth map and sends the
    constant function nearly orthogonally to the constant: cos^2 = 0.18, against 0.99 at
    k <= 15). A map that does not preserve constants is not a map between the shapes, so
    this test needs no ground truth. A size also fails when the constant function gets less
    than `min_share` of its share of C's energy (constant_share: the minimiser collapsed
    onto a few non-constant entries, so its constant column is noise). Sizes are tried in increasing order, stopping after
    `patience` failures in a row (larger systems are the costly ones, and once degenerate
    they stay so in practice). Returns (C, k, energy, {k: fidelity}).
    """
    k_all = len(evals_A)
    k_max = k_all if k_max is None else min(k_max, k_all)
    sizes = sorted({min(int(k), k_max) for k in sizes if int(k) >= 2} | {min(sizes[0], k_max)})
    fid = {}
    ok = {}
    sols = {}
    for k in sizes:
        blk = lambda L: [np.asarray(x)[:k, :k] for x in L]  # noqa: E731
        try:
            C, e = functional_map(blk(area_A), blk(area_B), blk(conf_A), blk(conf_B), evals_A[:k], evals_B[:k],
                                  const_A[:k], const_B[:k], alpha=alpha, regularizer=regularizer, seed=seed)
        except ShapeCollError:
            fid[k] = 0.0
            continue
        fid[k] = constant_fidelity(C, const_A[:k], const_B[:k])
        ok[k] = fid[k] >= min_fidelity and constant_share(C, const_A[:k], const_B[:k]) >= min_share
        sols[k] = (C, k, e)
        recent = [ok.get(q, False) for q in sorted(fid)[-patience:]]
        if len(recent) == patience and not any(recent) and any(ok.values()):
            break
    if not sols:
        raise ShapeCollError("the inter-map system could not be solved at any basis size")
    passing = [k for k in sols if ok[k]]
    k = max(passing) if passing else max(sols, key=lambda q: fid[q])
    best = sols[k]
    return best[0], best[1], best[2], fid
