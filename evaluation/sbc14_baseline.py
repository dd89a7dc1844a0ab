"""SBC14 baseline: Shapira & Ben-Chen 2014, "Cross-collection map inference by intrinsic
alignment of shape spaces" (CGF 33), re-implemented from the paper's description.

Pipeline (per collection, then across):
1. shape differences of every shape w.r.t. a base shape of its collection, the same operators
   as ours (core.shape_difference, MethodSettings' k1/k2); the base pair is given by the caller
   (the evaluation passes the same seeded random initial base pair it gives our method; SBC14
   has no base re-selection);
2. the distance matrix between the operators (core.embedding.distance_matrix): "conformal"
   (Frobenius distance between conformal differences, the default, as the thesis matches with
   conformal differences) or "area" (SPD Riemannian distance);
3. a diffusion map of each distance matrix [Coifman & Lafon 2006]: Gaussian kernel
   K_ij = exp(-D_ij^2 / sigma^2) with sigma = the median off-diagonal distance of that
   collection (so the kernel adapts to each collection's scale), Markov matrix P = Deg^-1 K,
   right eigenvectors psi_j normalised so that sum_i pi_i psi_j(i)^2 = 1 (pi the stationary
   distribution Deg / sum Deg), coordinates lambda_j^t psi_j(i) for j = 1..d (the trivial
   constant psi_0 dropped), diffusion time t = 1;
   dimension d: the smallest d keeping DIFFUSION_BETA = 0.95 of the diffusion energy
   sum_j lambda_j^(2t) for BOTH collections (the rule our MDS uses, applied to the diffusion
   spectrum), capped at MAX_DIMENSION = 8 and at n_small - 2 (an affine map of d dimensions
   has d^2 + d parameters; with n <= d + 1 points it fits any assignment exactly);
4. affine Coherent Point Drift [Myronenko & Song 2010, PAMI, sec. 5 / Fig. 3]: the smaller
   collection's embedding Y (M, d) is the moving GMM centroid set, the larger one's X (N, d) the
   data; both are first centred and scaled to unit RMS norm (as the CPD paper does); the EM
   updates are the closed-form ones of the paper (E-step posteriors with the uniform outlier
   term w, M-step B = (X^T P^T Y)(Y^T d(P1) Y)^-1, t, sigma^2); w = CPD_W = 0.1 (a small
   outlier weight, robust to a few unmatched/odd shapes); initialisation B = I, t = 0 and
   sigma^2 = sum ||x_n - y_m||^2 / (d M N) (the paper's); stop when the relative change of the
   negative log-likelihood is below 1e-9 or after 500 iterations;
   starts="identity" (the published method, one CPD run) or starts="signs": one run from every
   axis sign flip B0 = diag(+-1) (eigenvector signs are arbitrary, so the identity start is a
   coin toss per axis), keeping the run with the lowest final negative log-likelihood (an
   unsupervised choice; our addition, a stronger baseline);
5. the matching: linear assignment (scipy.optimize.linear_sum_assignment) maximising the sum of
   the final correspondence probabilities P (M, N), injective from the smaller collection into
   the larger.
Everything is deterministic (no random choice inside; eigenvector signs are fixed so that each
coordinate's largest-magnitude entry is positive).
"""
from __future__ import annotations

import itertools
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment
from scipy.special import logsumexp

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from core.collection import Collection  # noqa: E402
from core.embedding import distance_matrix  # noqa: E402
from core.laplacian import SpectralCache  # noqa: E402
from core.matching import collection_key  # noqa: E402
from core.settings import MethodSettings  # noqa: E402
from core.shape_difference import ShapeDifferences, shape_differences  # noqa: E402

DIFFUSION_TIME = 1
DIFFUSION_BETA = 0.95
MAX_DIMENSION = 8
CPD_W = 0.1
CPD_MAX_ITER = 500
CPD_TOL = 1e-9


# ----------------------------------------------------------------------------- diffusion map
@dataclass
class DiffusionMap:
    """coords (n, n-1): diffusion coordinates lambda_j^t psi_j, columns by decreasing
    eigenvalue (the trivial one dropped); eigenvalues (n-1,) lambda_j; sigma: kernel width."""

    coords: np.ndarray
    eigenvalues: np.ndarray
    sigma: float
    time: int

    def energy(self) -> np.ndarray:
        """(n-1,) lambda_j^(2t): the share of the diffusion distance each coordinate carries."""
        return np.abs(self.eigenvalues) ** (2 * self.time)


def diffusion_map(D: np.ndarray, time: int = DIFFUSION_TIME, sigma: float | None = None) -> DiffusionMap:
    """Diffusion map of an (n, n) distance matrix (module docstring, step 3)."""
    D = np.asarray(D, float)
    n = D.shape[0]
    if D.shape != (n, n) or n < 3:
        raise ValueError(f"diffusion_map: need a square distance matrix of at least 3 points, got {D.shape}")
    if sigma is None:
        off = D[~np.eye(n, dtype=bool)]
        sigma = float(np.median(off))
        if not sigma > 0:
            sigma = float(off.max()) if off.max() > 0 else 1.0
    K = np.exp(-(D / sigma) ** 2)
    deg = K.sum(axis=1)
    S = K / np.sqrt(np.outer(deg, deg))  # symmetric conjugate of Deg^-1 K
    lam, v = np.linalg.eigh(0.5 * (S + S.T))
    order = np.argsort(lam)[::-1]
    lam, v = lam[order], v[:, order]
    pi = deg / deg.sum()
    psi = v / np.sqrt(pi)[:, None]  # right eigenvectors of Deg^-1 K, psi^T diag(pi) psi = I
    psi = psi[:, 1:]
    lam = lam[1:]
    # deterministic signs: the largest-magnitude entry of each coordinate positive
    idx = np.argmax(np.abs(psi), axis=0)
    psi = psi * np.sign(psi[idx, np.arange(psi.shape[1])])[None, :]
    return DiffusionMap(psi * (lam[None, :] ** time), lam, float(sigma), int(time))


def diffusion_dimension(maps: list[DiffusionMap], beta: float = DIFFUSION_BETA,
                        max_dimension: int = MAX_DIMENSION) -> int:
    """Smallest d keeping `beta` of the diffusion energy for every map, capped at
    max_dimension and at (smallest n) - 2, at least 1."""
    ds = []
    for m in maps:
        e = m.energy()
        c = np.cumsum(e) / max(e.sum(), 1e-300)
        ds.append(int(np.searchsorted(c, beta - 1e-12) + 1))
    cap = min(min(len(m.coords) for m in maps) - 2, max_dimension)
    return int(max(1, min(max(ds), cap)))


# ----------------------------------------------------------------------------- affine CPD
@dataclass
class CPDResult:
    """Affine CPD of moving points Y (M, D) onto data X (N, D).

    B (D, D), t (D,): T(y) = B y + t in the ORIGINAL coordinates of X and Y; sigma2 (in the
    normalised coordinates); P (M, N): P[m, n] = posterior that x_n was generated by y_m;
    neg_log_likelihood of the final GMM (normalised coordinates); iterations; start: the
    index of the start kept (starts="signs")."""

    B: np.ndarray
    t: np.ndarray
    sigma2: float
    P: np.ndarray
    neg_log_likelihood: float
    iterations: int
    start: int = 0

    def transform(self, Y: np.ndarray) -> np.ndarray:
        """(M, D) T(Y) = Y B^T + t."""
        return np.asarray(Y, float) @ self.B.T + self.t


def _normalised(Z: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    mu = Z.mean(axis=0)
    Zc = Z - mu
    s = float(np.sqrt((Zc ** 2).sum() / len(Z)))
    return Zc / (s if s > 0 else 1.0), mu, (s if s > 0 else 1.0)


def _e_step(X, TY, sigma2, w):
    """(P (M, N), negative log-likelihood) of the GMM + uniform outlier mixture."""
    M, D = TY.shape
    N = X.shape[0]
    d2 = ((TY[:, None, :] - X[None, :, :]) ** 2).sum(axis=2)  # (M, N)
    logk = -d2 / (2 * sigma2)
    if w > 0:
        logc = np.log(w / (1 - w)) + np.log(M / N) + 0.5 * D * np.log(2 * np.pi * sigma2)
        logden = np.logaddexp(logsumexp(logk, axis=0), logc)
    else:
        logden = logsumexp(logk, axis=0)
    P = np.exp(logk - logden[None, :])
    nll = -float(np.sum(logden + np.log((1 - w) / M) - 0.5 * D * np.log(2 * np.pi * sigma2)))
    return P, nll


def _affine_cpd_normalised(X, Y, w, B0, t0, max_iter, tol):
    M, D = Y.shape
    N = X.shape[0]
    B = np.array(B0, float)
    t = np.array(t0, float)
    TY = Y @ B.T + t
    sigma2 = float(((TY[:, None, :] - X[None, :, :]) ** 2).sum() / (D * M * N))
    floor = 1e-12
    P, nll = _e_step(X, TY, sigma2, w)
    it = 0
    for it in range(1, max_iter + 1):
        p1 = P.sum(axis=1)  # (M,)
        pt1 = P.sum(axis=0)  # (N,)
        Np = float(p1.sum())
        if Np <= 1e-300:
            break
        mux = X.T @ pt1 / Np
        muy = Y.T @ p1 / Np
        Xh = X - mux
        Yh = Y - muy
        A = Xh.T @ P.T @ Yh  # (D, D)
        G = Yh.T @ (p1[:, None] * Yh)  # (D, D)
        G = G + 1e-12 * max(np.trace(G), 1e-300) * np.eye(D)
        B = np.linalg.solve(G.T, A.T).T  # A G^-1
        t = mux - B @ muy
        sigma2 = float((np.sum(pt1 * (Xh ** 2).sum(axis=1)) - np.trace(A @ B.T)) / (Np * D))
        sigma2 = max(sigma2, floor)
        TY = Y @ B.T + t
        P, new = _e_step(X, TY, sigma2, w)
        done = abs(nll - new) <= tol * max(abs(nll), 1.0) or sigma2 <= floor
        nll = new
        if done:
            break
    return B, t, sigma2, P, nll, it


def affine_cpd(X: np.ndarray, Y: np.ndarray, w: float = 0.0, starts: str | list[np.ndarray] = "identity",
               max_iter: int = CPD_MAX_ITER, tol: float = CPD_TOL) -> CPDResult:
    """Affine Coherent Point Drift of the moving points Y (M, D) onto the data X (N, D).

    w in [0, 1): weight of the uniform outlier component. starts: "identity" (B0 = I),
    "signs" (every B0 = diag(+-1), 2^D runs, the lowest negative log-likelihood kept) or a
    list of (D, D) initial B0 (normalised coordinates). Deterministic.
    """
    X = np.asarray(X, float)
    Y = np.asarray(Y, float)
    if X.ndim != 2 or Y.ndim != 2 or X.shape[1] != Y.shape[1]:
        raise ValueError(f"affine_cpd: X (N, D) and Y (M, D) needed, got {X.shape} and {Y.shape}")
    if not 0 <= w < 1:
        raise ValueError(f"affine_cpd: w must be in [0, 1), got {w}")
    D = X.shape[1]
    Xn, mx, sx = _normalised(X)
    Yn, my, sy = _normalised(Y)
    if isinstance(starts, str):
        if starts == "identity":
            inits = [np.eye(D)]
        elif starts == "signs":
            inits = [np.diag(s) for s in itertools.product((1.0, -1.0), repeat=D)]
        else:
            raise ValueError(f"affine_cpd: starts must be 'identity', 'signs' or a list of matrices, not {starts!r}")
    else:
        inits = [np.asarray(b, float) for b in starts]
    best = None
    for k, B0 in enumerate(inits):
        out = _affine_cpd_normalised(Xn, Yn, w, B0, np.zeros(D), max_iter, tol)
        if best is None or out[4] < best[1][4] - 1e-9 * abs(best[1][4]):
            best = (k, out)
    k, (Bn, tn, sigma2, P, nll, it) = best
    # back to original coordinates: T(y) = mx + sx (Bn (y - my) / sy + tn)
    B = (sx / sy) * Bn
    t = mx + sx * tn - B @ my
    return CPDResult(B, t, sigma2, P, nll, it, k)


def assignment_from_probabilities(P: np.ndarray) -> np.ndarray:
    """(M,) column of P matched to each row by linear assignment maximising sum P (M <= N)."""
    P = np.asarray(P, float)
    if P.shape[0] > P.shape[1]:
        raise ValueError(f"assignment: more rows than columns ({P.shape})")
    rows, cols = linear_sum_assignment(P, maximize=True)
    out = np.empty(P.shape[0], np.int64)
    out[rows] = cols
    return out


# ----------------------------------------------------------------------------- SBC14
@dataclass
class SBC14Result:
    """matches (index in A, index in B), one per shape of the smaller collection;
    probabilities (nA, nB) CPD correspondence probabilities; dimension d; base_pair; the two
    diffusion maps and the CPD run kept."""

    matches: list[tuple[int, int]]
    probabilities: np.ndarray
    dimension: int
    base_pair: tuple[int, int]
    embedding_a: DiffusionMap
    embedding_b: DiffusionMap
    cpd: CPDResult
    settings: dict = field(default_factory=dict)


def sbc14_match_distances(DA: np.ndarray, DB: np.ndarray, *, time: int = DIFFUSION_TIME,
                          beta: float = DIFFUSION_BETA, max_dimension: int = MAX_DIMENSION,
                          w: float = CPD_W, starts: str = "identity", base_pair: tuple[int, int] = (0, 0)) -> SBC14Result:
    """SBC14 steps 3-5 from the two collections' (nA, nA) and (nB, nB) distance matrices."""
    ea, eb = diffusion_map(DA, time), diffusion_map(DB, time)
    d = diffusion_dimension([ea, eb], beta, max_dimension)
    Ya, Yb = ea.coords[:, :d], eb.coords[:, :d]
    swap = len(Ya) > len(Yb)  # the smaller collection moves
    Y, X = (Yb, Ya) if swap else (Ya, Yb)
    cpd = affine_cpd(X, Y, w=w, starts=starts)
    assign = assignment_from_probabilities(cpd.P)
    if swap:
        matches = [(int(assign[j]), j) for j in range(len(Yb))]
        probs = cpd.P.T
    else:
        matches = [(i, int(assign[i])) for i in range(len(Ya))]
        probs = cpd.P
    return SBC14Result(matches, probs, d, tuple(int(x) for x in base_pair), ea, eb, cpd,
                       {"time": time, "beta": beta, "max_dimension": max_dimension, "w": w, "starts": starts})


def collection_differences(col: Collection, base: int, settings: MethodSettings, cache: SpectralCache) -> ShapeDifferences:
    """Shape differences of `col` w.r.t. `base`, through cache.differences with the key
    core.matching uses (so a cache shared with match_collections computes them once)."""
    key = (collection_key(col), int(base), int(settings.k1), settings.k2)
    if key not in cache.differences:
        cache.differences[key] = shape_differences(col, int(base), settings, cache)
    return cache.differences[key]


def sbc14_match(A: Collection, B: Collection, settings: MethodSettings | None = None, *,
                base_pair: tuple[int, int] = (0, 0), cache: SpectralCache | None = None,
                inner_product: str = "conformal", starts: str = "identity", w: float = CPD_W,
                time: int = DIFFUSION_TIME, beta: float = DIFFUSION_BETA) -> SBC14Result:
    """Match the shapes of A (source) and B (target) with SBC14 (module docstring).

    base_pair (a, b): base shape of each collection for the shape differences.
    inner_product: "conformal" (Frobenius) or "area" (SPD) distances between the operators.
    """
    settings = settings or MethodSettings()
    cache = cache or SpectralCache(settings.laplacian)
    if inner_product not in ("conformal", "area"):
        raise ValueError(f"sbc14_match: inner_product must be 'conformal' or 'area', not {inner_product!r}")
    for col in (A, B):
        if len(col) < 3:
            raise ValueError(f"{col.name}: SBC14 needs at least 3 shapes per collection, got {len(col)}")
    da = collection_differences(A, base_pair[0], settings, cache)
    db = collection_differences(B, base_pair[1], settings, cache)
    ops_a = da.conformal if inner_product == "conformal" else da.area
    ops_b = db.conformal if inner_product == "conformal" else db.area
    res = sbc14_match_distances(distance_matrix(ops_a, inner_product), distance_matrix(ops_b, inner_product),
                                time=time, beta=beta, w=w, starts=starts, base_pair=base_pair)
    res.settings["inner_product"] = inner_product
    return res
