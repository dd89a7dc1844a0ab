"""Procrustes matching of two point clouds (METHOD.md step 5).

Given P (d, n1) and Q (d, n2), n1 <= n2, find R in O(d) (reflections allowed) and a
partial permutation X (n2, n1) (every column one 1, every row at most one 1) minimising
||R P - Q X||_F^2.

Solved by the convex SDP relaxation PM-SDP of Maron, Dym, Kezurer, Kovalsky & Lipman 2016
(lifting r = vec(R) to B ~ r r^T and each column x_i of X to Y_i ~ x_i r^T), solved with
cvxpy + SCS, then rounded by alternating orthogonal Procrustes (for R) and linear
assignment (for X) from several starts (the SDP's X and R, the rank-1 factors of the
stacked Y, and every sign flip of the axes); the best objective is kept.

Speed: implausible pairs are pruned before the SDP by a rotation-invariant signature
(each point's norm and sorted distances to the other points of its cloud): point i of P
keeps its `candidates` nearest points of Q in signature space, and the pairs of the best
rounded start are always kept. The relaxation then has one PSD block of size
1 + m_i + d^2 per point instead of 1 + n2 + d^2, so 40 x 40 in 8-D solves in seconds.
The SDP optimum is a lower bound of the objective over the pruned support (every X
whose entries lie on candidate pairs); `gap = objective - lower_bound` (>= 0 up to the
solver tolerance) certifies how far from optimal the rounded answer can be there.
Rows are ordered as R acting on column vectors: vec is row-major (r[a*d + b] = R[a, b]).
"""
from __future__ import annotations

import functools
import itertools
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from .batch_refine import refine_starts


@dataclass
class ProcrustesResult:
    """assignment (n1,): the point of Q matched to each point of P; X (n2, n1) 0/1;
    R (d, d) orthogonal; objective ||R P - Q X||_F^2; lower_bound: SDP optimum (NaN when
    not solved); gap = objective - lower_bound; pair_distances (n1,) ||R p_i - q_X(i)||."""

    assignment: np.ndarray
    X: np.ndarray
    R: np.ndarray
    objective: float
    lower_bound: float
    gap: float
    pair_distances: np.ndarray
    timings_s: dict = field(default_factory=dict)
    candidates: int = 0  # number of (i, j) pairs kept in the relaxation
    solver: str = ""
    sdp_status: str = ""  # how the certificate's SDP ended: its form, SCS iterations and status ("" not run)

    @property
    def relative_gap(self) -> float:
        return float(self.gap / max(abs(self.objective), 1e-12))


CERTIFICATE_TIME_LIMIT_S = 120.0  # default budget of procrustes_match's SDP solves
# The one-block form (up to 12 points) converges in ~175 SCS iterations where it converges
# (cat/lion, X Bot -> Y Bot); on Soldier -> Michelle (12 points in 3-D) it had not in 20000.
# It gets ONE_BLOCK_MAX_ITERS, then the per-column form is solved at FALLBACK_EPS: there 600
# iterations (0.4 s of CPU), bound 1.58355, against 9975 iterations (5.8 s) and 1.58337 at
# 1e-5 (Clarabel: 1.58306, "inaccurate"); the two tries had taken 4000 + 8000 iterations
# (~17 s idle) for no bound.
ONE_BLOCK_MAX_ITERS = 1000
FALLBACK_EPS = 3e-5


def orthogonal_procrustes(P: np.ndarray, Qm: np.ndarray) -> np.ndarray:
    """(d, d) orthogonal R minimising ||R P - Qm|| (O(d): no determinant fix)."""
    U, _, Vt = np.linalg.svd(Qm @ P.T)
    return U @ Vt


def assignment_for(R: np.ndarray, P: np.ndarray, Q: np.ndarray, allowed: np.ndarray | None = None) -> np.ndarray:
    """(n1,) linear assignment of each column of R P to a distinct column of Q."""
    RP = R @ P
    cost = ((RP[:, :, None] - Q[:, None, :]) ** 2).sum(0)  # (n1, n2)
    if allowed is not None:
        cost = np.where(allowed, cost, cost.max() * 10 + 1e6)
    rows, cols = linear_sum_assignment(cost)
    a = np.empty(P.shape[1], np.int64)
    a[rows] = cols
    return a


def objective_of(R: np.ndarray, P: np.ndarray, Q: np.ndarray, assignment: np.ndarray) -> float:
    return float(((R @ P - Q[:, assignment]) ** 2).sum())


def refine(P, Q, R=None, assignment=None, max_iter: int = 100, allowed=None):
    """Alternate orthogonal Procrustes and linear assignment from R or assignment."""
    if assignment is None:
        assignment = assignment_for(R, P, Q, allowed)
    best = None
    for _ in range(max_iter):
        R = orthogonal_procrustes(P, Q[:, assignment])
        new = assignment_for(R, P, Q, allowed)
        obj = objective_of(R, P, Q, new)
        if best is not None and obj >= best[0] - 1e-12:
            break
        best = (obj, R, new)
        if np.array_equal(new, assignment):
            break
        assignment = new
    return best


def sign_flip_starts(d: int, limit: int = 256, axes: np.ndarray | None = None) -> list[np.ndarray]:
    """Diagonal +-1 rotations (MDS axes have arbitrary signs), at most `limit` of them;
    axes (bool (d,)): flip only these (the others stay +1)."""
    axes = np.ones(d, bool) if axes is None else np.asarray(axes, bool)
    out = []
    for bits in itertools.product((1.0, -1.0), repeat=int(axes.sum())):
        diag = np.ones(d)
        diag[axes] = bits
        out.append(np.diag(diag))
        if len(out) >= limit:
            break
    return out


def signature_assignment(P: np.ndarray, Q: np.ndarray) -> np.ndarray:
    """(n1,) linear assignment on rotation-invariant signature distances."""
    ns = min(P.shape[1], Q.shape[1]) - 1
    sp_, sq = signature(P, ns), signature(Q, ns)
    C = np.linalg.norm(sp_[:, None, :] - sq[None, :, :], axis=2)
    rr, cc = linear_sum_assignment(C)
    a = np.empty(P.shape[1], np.int64)
    a[rr] = cc
    return a


@functools.lru_cache(maxsize=64)
def _random_rotations(d: int, count: int, seed: int) -> tuple:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        q, r = np.linalg.qr(rng.normal(size=(d, d)))
        out.append(q * np.sign(np.diag(r)))
    return tuple(out)


def random_rotations(d: int, count: int, seed: int = 0) -> list[np.ndarray]:
    """`count` seeded random orthogonal (d, d) matrices (Haar, via QR)."""
    return list(_random_rotations(int(d), int(count), int(seed)))


def multistart_procrustes(P: np.ndarray, Q: np.ndarray, extra_starts=(), allowed=None,
                          n_random: int = 64, seed: int = 0):
    """Best (objective, R, assignment) of `refine` over the starts: every sign flip of the
    axes (of those where P is not all zero), the signature assignment, `n_random` seeded random rotations and `extra_starts`
    (each an R (d, d) or an assignment (n1,))."""
    d = P.shape[0]
    best = None
    # flipping an axis on which P is all zero (a padded, Stiefel-like P) changes nothing
    flips = sign_flip_starts(d, axes=np.abs(P).max(axis=1) > 0)
    starts = list(flips) + [signature_assignment(P, Q)] + random_rotations(d, n_random, seed)
    # every start refined at once (core.batch_refine: refine's results, bit for bit)
    for res in refine_starts(P, Q, starts + [np.asarray(s) for s in extra_starts], allowed=allowed):
        if res is not None and (best is None or res[0] < best[0] - 1e-12):
            best = res
    return best


def signature(P: np.ndarray, n_sig: int) -> np.ndarray:
    """(n, 1 + n_sig) rotation-invariant signature: norm and sorted distances to the others."""
    D = np.linalg.norm(P[:, :, None] - P[:, None, :], axis=0)
    s = np.sort(D, axis=1)[:, 1:1 + n_sig]
    return np.concatenate([np.linalg.norm(P, axis=0)[:, None], s], axis=1)


def candidate_pairs(P: np.ndarray, Q: np.ndarray, m: int, keep: np.ndarray | None = None) -> np.ndarray:
    """(n1, n2) bool mask of plausible pairs: each P point's m nearest Q points in signature
    space, each Q point's m nearest P points, plus the pairs in `keep` (n1,)."""
    n1, n2 = P.shape[1], Q.shape[1]
    ns = min(n1, n2) - 1
    sp_, sq = signature(P, ns), signature(Q, ns)
    C = np.linalg.norm(sp_[:, None, :] - sq[None, :, :], axis=2)
    mask = np.zeros((n1, n2), bool)
    m1 = min(m, n2)
    idx = np.argsort(C, axis=1)[:, :m1]
    mask[np.arange(n1)[:, None], idx] = True
    idx = np.argsort(C, axis=0)[: min(m, n1), :]
    mask[idx, np.arange(n2)[None, :]] = True
    if keep is not None:
        mask[np.arange(n1), keep] = True
    return mask


def sdp_relaxation(P: np.ndarray, Q: np.ndarray, allowed: np.ndarray, solver: str = "SCS",
                   eps: float = 1e-5, max_iters: int = 20000, group_size: int = 8, cross: str = "marginals",
                   time_limit_s: float | None = None,
                   verbose: bool = False, stats: dict | None = None):
    """Solve PM-SDP restricted to `allowed` (n1, n2) pairs.

    The authors' relaxation has one PSD block [[1, x_i^T, r^T], [x_i, diag x_i, Y_i],
    [r, Y_i^T, B]] per column i. Here `group_size` columns share one block
    [[1, x_G^T, r^T], [x_G, M_G, Y_G], [r, Y_G^T, B]] whose off-diagonal parts M_il lift
    x_i x_l^T (>= 0, zero where i and l would take the same point of Q, row/column sums
    x_i / x_l): every block of the authors' relaxation is a principal submatrix, so this is
    at least as tight, and the SCS cone projections (one eigendecomposition per block,
    dominated by the d^2 x d^2 part B) are several times fewer. group_size=1 is the
    authors' form.

    Returns (lower_bound, Xrel (n2, n1), r (d^2,), Y list of (m_i, d^2), rows list);
    stats (a dict), when given, gets the solver's "status" and "iterations"."""
    from .solver_import import cvxpy

    cp = cvxpy()
    d, n1 = P.shape
    n2 = Q.shape[1]
    d2 = d * d
    r = cp.Variable(d2)
    Bv = cp.Variable((d2, d2), symmetric=True)
    rows = [np.flatnonzero(allowed[i]) for i in range(n1)]
    xs = [cp.Variable(len(rw), nonneg=True) for rw in rows]
    Ys = [cp.Variable((len(rw), d2)) for rw in rows]
    cons = []
    # lifted R R^T = I and R^T R = I
    I = np.eye(d)
    idx = np.arange(d2).reshape(d, d)  # idx[a, b] = position of R[a, b] in r
    for a in range(d):
        for c in range(a, d):
            cons.append(sum(Bv[idx[a, b], idx[c, b]] for b in range(d)) == I[a, c])
            cons.append(sum(Bv[idx[b, a], idx[b, c]] for b in range(d)) == I[a, c])
    qn = (Q ** 2).sum(0)
    obj = float((P ** 2).sum())
    col_load = {}
    for i in range(n1):
        rw, x, Y = rows[i], xs[i], Ys[i]
        m = len(rw)
        cons.append(cp.sum(x) == 1)
        cons.append(cp.sum(Y, axis=0) == r)
        # W_i rows: vec(q_j p_i^T) (row-major), so <W_i[j], r> = q_j^T R p_i
        Wi = np.einsum("aj,b->jab", Q[:, rw], P[:, i]).reshape(m, d2)
        obj = obj + qn[rw] @ x - 2 * cp.sum(cp.multiply(Wi, Y))
        for t, j in enumerate(rw):
            col_load.setdefault(j, []).append(x[t])
    for j, terms in col_load.items():
        if len(terms) > 1:
            cons.append(cp.sum(cp.hstack(terms)) <= 1)
    g = max(1, int(group_size))
    for start in range(0, n1, g):
        G = list(range(start, min(n1, start + g)))
        mid = []
        for a_, i in enumerate(G):
            row_blocks = []
            for b_, l in enumerate(G):
                if i == l:
                    row_blocks.append(cp.diag(xs[i]))
                elif b_ > a_:
                    M = cp.Variable((len(rows[i]), len(rows[l])), nonneg=cross != "free")
                    if cross == "marginals":
                        same = rows[i][:, None] == rows[l][None, :]
                        if same.any():
                            cons.append(cp.multiply(same.astype(float), M) == 0)
                        cons.append(cp.sum(M, axis=1) == xs[i])
                        cons.append(cp.sum(M, axis=0) == xs[l])
                    row_blocks.append(M)
                else:
                    row_blocks.append(None)
            mid.append(row_blocks)
        for a_ in range(len(G)):
            for b_ in range(a_):
                mid[a_][b_] = mid[b_][a_].T
        xg = cp.hstack([xs[i] for i in G])
        mg = sum(len(rows[i]) for i in G)
        Yg = cp.vstack([Ys[i] for i in G])
        block = cp.bmat(
            [[np.ones((1, 1)), cp.reshape(xg, (1, mg), order="C"), cp.reshape(r, (1, d2), order="C")]]
            + [[cp.reshape(xs[i], (len(rows[i]), 1), order="C")] + mid[a_] + [Ys[i]] for a_, i in enumerate(G)]
            + [[cp.reshape(r, (d2, 1), order="C"), Yg.T, Bv]])
        cons.append(block >> 0)
    prob = cp.Problem(cp.Minimize(obj), cons)
    kw = {"verbose": verbose}
    if solver == "SCS":
        kw.update(eps_abs=eps, eps_rel=eps, max_iters=max_iters)
        if time_limit_s is not None:
            kw["time_limit_secs"] = max(float(time_limit_s), 1.0)
    prob.solve(solver=solver, **kw)
    if stats is not None:
        stats.update(status=str(prob.status), iterations=int(getattr(prob.solver_stats, "num_iters", 0) or 0))
    if prob.status not in ("optimal", "optimal_inaccurate") or r.value is None:
        raise RuntimeError(f"PM-SDP relaxation failed: {prob.status}")
    Xrel = np.zeros((n2, n1))
    for i in range(n1):
        Xrel[rows[i], i] = xs[i].value
    value = float(prob.value) if prob.status == "optimal" else float("nan")
    return value, Xrel, np.asarray(r.value), [Y.value for Y in Ys], rows


def procrustes_match(P: np.ndarray, Q: np.ndarray, *, candidates: int = 4, certify: bool = True,
                     solver: str = "SCS", eps: float = 1e-5, group_size: int | None = None,
                     max_iters: int = 4000, time_limit_s: float | None = CERTIFICATE_TIME_LIMIT_S) -> ProcrustesResult:
    """Match the columns of P (d, n1) into those of Q (d, n2), n1 <= n2 (see module docstring).

    candidates: signature neighbours kept per point in the relaxation (pruning);
    group_size: columns per PSD block of the relaxation (see sdp_relaxation). None picks
    by size, from measurements: up to 12 points one block for all columns (the tightest
    form: on a cat/lion embedding where the authors' form left a 13% gap, it closed the gap
    to 1e-5); 13-24 points the authors' form (1; a 20-point ICT embedding converges there
    in ~10 s but not in 6000 SCS iterations grouped); above, blocks of 8 (40x40 in 8-D in
    ~300 iterations, ~4x faster than the authors' form). If SCS stops short of its
    tolerance, the authors' form (or, from it, blocks of 8) is tried once; the one-block form
    gets ONE_BLOCK_MAX_ITERS iterations and its per-column fallback the tolerance FALLBACK_EPS.
    sdp_status of the result says which forms ran and how each ended.
    certify: solve the SDP (lower bound, and its solution as rounding starts); when False
    only the multi-start rounding runs (lower_bound = NaN). When the solver stops before
    reaching its tolerance the bound is not trusted: lower_bound = NaN, the SDP's solution
    still seeds the rounding.
    time_limit_s: wall-clock budget of the SDP solves (SCS's time limit; None: none). A
    real 40-shape ICT embedding in 9-D took 812 s to certify; past the budget the bound is
    reported as NaN and the answer is the rounding's (an add-on user should not wait 13 min
    for a certificate).
    """
    P = np.asarray(P, float)
    Q = np.asarray(Q, float)
    if P.ndim != 2 or Q.ndim != 2 or P.shape[0] != Q.shape[0]:
        raise ValueError(f"P and Q must be (d, n1) and (d, n2), got {P.shape} and {Q.shape}")
    d, n1 = P.shape
    n2 = Q.shape[1]
    if n1 > n2:
        raise ValueError(f"P has more points ({n1}) than Q ({n2}); swap them")
    timings = {}
    t0 = time.perf_counter()
    best = multistart_procrustes(P, Q)
    timings["multistart"] = time.perf_counter() - t0
    lower = float("nan")
    n_cand = 0
    if certify:
        t0 = time.perf_counter()
        allowed = candidate_pairs(P, Q, candidates, keep=best[2])
        n_cand = int(allowed.sum())
        g = group_size if group_size is not None else (n1 if n1 <= 12 else 1 if n1 <= 24 else 8)
        one_block = group_size is None and 1 < g == n1  # the one-block form, with the per-column fallback
        st: dict = {}
        lower, Xrel, r, Ys, rows = sdp_relaxation(
            P, Q, allowed, solver=solver, eps=eps, group_size=g, time_limit_s=time_limit_s, stats=st,
            max_iters=min(max_iters, ONE_BLOCK_MAX_ITERS) if one_block else max_iters)
        tries = [f"{g} column(s) per block: {st.get('status')} after {st.get('iterations')} iterations"]
        left = None if time_limit_s is None else time_limit_s - (time.perf_counter() - t0)
        if not np.isfinite(lower) and group_size is None and (left is None or left > 0.25 * time_limit_s):
            g = 8 if g == 1 else 1
            e2 = max(eps, FALLBACK_EPS) if one_block else eps
            lower, Xrel, r, Ys, rows = sdp_relaxation(P, Q, allowed, solver=solver, eps=e2, stats=st,
                                                      group_size=g, max_iters=2 * max_iters, time_limit_s=left)
            tries.append(f"then {g} per block at tolerance {e2:g}: {st.get('status')} after "
                         f"{st.get('iterations')} iterations")
        sdp_status = "; ".join(tries) + ("" if np.isfinite(lower) else " (no bound)")
        timings["sdp"] = time.perf_counter() - t0
        t0 = time.perf_counter()
        starts = []
        Rrel = r.reshape(d, d)
        starts.append(Rrel)
        # assignment from the relaxed X
        rr, cc = linear_sum_assignment(-Xrel.T)
        a = np.empty(n1, np.int64)
        a[rr] = cc
        starts.append(a)
        # rank-1 factor of the stacked Y (sum_i Y_i ~ r^T per column; the top singular vector)
        Ystack = np.concatenate(Ys, axis=0)
        _, _, vt = np.linalg.svd(Ystack, full_matrices=False)
        for s in (1.0, -1.0):
            starts.append(s * vt[0].reshape(d, d) * np.sqrt(d))
        for s in starts:
            if s.ndim == 2:
                U, _, Vt = np.linalg.svd(s)
                s = U @ Vt
                res = refine(P, Q, R=s)
            else:
                res = refine(P, Q, assignment=s)
            if res is not None and res[0] < best[0] - 1e-12:
                best = res
        timings["rounding"] = time.perf_counter() - t0
    obj, R, a = best
    X = np.zeros((n2, n1))
    X[a, np.arange(n1)] = 1.0
    dist = np.linalg.norm(R @ P - Q[:, a], axis=0)
    gap = obj - lower if certify else float("nan")
    return ProcrustesResult(a, X, R, float(obj), lower, float(gap), dist, timings, n_cand, solver if certify else "",
                            sdp_status if certify else "")


def normalized_error(P: np.ndarray, Q: np.ndarray, res: ProcrustesResult) -> float:
    """||R P - Q X||_F / (||P||_F + ||Q X||_F) of a Procrustes result (P (d, n1), Q (d, n2))."""
    return float(np.sqrt(max(res.objective, 0.0)) / (np.linalg.norm(P) + np.linalg.norm(Q[:, res.assignment])))


def brute_force_procrustes(P: np.ndarray, Q: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Exact minimum over every injective assignment (n2!/(n2-n1)! of them; use n <= 7).

    For a fixed assignment the best R in O(d) gives ||P||^2 + ||Q_a||^2 - 2 ||Q_a P^T||_*.
    Returns (objective, assignment (n1,), R)."""
    d, n1 = P.shape
    n2 = Q.shape[1]
    pn = float((P ** 2).sum())
    best = (np.inf, None)
    for perm in itertools.permutations(range(n2), n1):
        a = np.asarray(perm)
        Qa = Q[:, a]
        val = pn + float((Qa ** 2).sum()) - 2 * np.linalg.svd(Qa @ P.T, compute_uv=False).sum()
        if val < best[0]:
            best = (val, a)
    a = best[1]
    R = orthogonal_procrustes(P, Q[:, a])
    return float(best[0]), a, R
