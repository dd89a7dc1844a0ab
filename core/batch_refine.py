"""core.procrustes.refine run from many starts at once (what multistart_procrustes needs).

refine alternates orthogonal Procrustes (R minimising ||R P - Q_a||) and linear assignment
(a minimising ||R P - Q_a||) from one start until the objective stops falling. The matching
runs it from ~80 starts per alignment (sign flips, the signature assignment, 64 random
rotations) and the chance levels of core.selection run it thousands of times more: on
cat/lion's `python -m core match` ~8000 refines of 2-3 steps on 10 x 10 points, where the
numpy call overhead of d x d SVDs and n x n costs was ~1 s of CPU. refine_starts advances
every start that has not stopped by one step with stacked arrays (one SVD call, one cost
array for all of them; the assignments one call each). Every step computes for each start
exactly what refine computes (the same LAPACK and BLAS calls on the same contiguous slices,
the cost summed over the d axes in the same order, the objective as the same contiguous
sum), so the results are refine's bit for bit (tests/test_procrustes.py compares them).
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment


def _costs(RP: np.ndarray, Q: np.ndarray, allowed: np.ndarray | None) -> np.ndarray:
    """(S, n1, n2) squared distances of the columns of RP (S, d, n1) to those of Q (d, n2),
    summed over the d axes in order (as core.procrustes.assignment_for's sum over axis 0)."""
    cost = ((RP[:, :, :, None] - Q[None, :, None, :]) ** 2).sum(1)
    if allowed is not None:
        big = cost.max(axis=(1, 2)) * 10 + 1e6
        cost = np.where(allowed[None], cost, big[:, None, None])
    return cost


def _assignments(cost: np.ndarray, n1: int) -> np.ndarray:
    """(S, n1) linear assignment of every slice of cost (S, n1, n2)."""
    out = np.empty((cost.shape[0], n1), np.int64)
    for s in range(cost.shape[0]):
        rows, cols = linear_sum_assignment(cost[s])
        out[s, rows] = cols
    return out


def _gather(Q: np.ndarray, a: np.ndarray) -> np.ndarray:
    """(S, d, n1) C-contiguous Q[:, a[s]] for every row of a (S, n1)."""
    return np.ascontiguousarray(Q[:, a].transpose(1, 0, 2))


def refine_starts(P: np.ndarray, Q: np.ndarray, starts: list[np.ndarray], max_iter: int = 100,
                  allowed: np.ndarray | None = None) -> list[tuple[float, np.ndarray, np.ndarray] | None]:
    """[refine(P, Q, R=s) if s is (d, d) else refine(P, Q, assignment=s) for s in starts]:
    (objective, R (d, d), assignment (n1,)) per start, from P (d, n1), Q (d, n2)."""
    P = np.asarray(P, float)
    Q = np.asarray(Q, float)
    d, n1 = P.shape
    S = len(starts)
    if S == 0:
        return []
    assign = np.empty((S, n1), np.int64)
    by_R = [i for i, s in enumerate(starts) if np.ndim(s) == 2]
    by_a = [i for i, s in enumerate(starts) if np.ndim(s) != 2]
    if by_R:
        R0 = np.stack([np.asarray(starts[i], float) for i in by_R])
        assign[by_R] = _assignments(_costs(R0 @ P, Q, allowed), n1)
    for i in by_a:
        assign[i] = starts[i]
    best_obj = np.full(S, np.inf)
    best_R = np.zeros((S, d, d))
    best_a = np.zeros((S, n1), np.int64)
    has_best = np.zeros(S, bool)
    live = np.arange(S)
    PT = P.T
    for _ in range(int(max_iter)):
        if not len(live):
            break
        M = _gather(Q, assign[live]) @ PT
        U, _, Vt = np.linalg.svd(M)
        R = U @ Vt
        RP = R @ P
        new = _assignments(_costs(RP, Q, allowed), n1)
        obj = ((RP - _gather(Q, new)) ** 2).reshape(len(live), -1).sum(axis=1)
        worse = has_best[live] & (obj >= best_obj[live] - 1e-12)
        keep = live[~worse]
        upd = ~worse
        best_obj[keep], best_R[keep], best_a[keep] = obj[upd], R[upd], new[upd]
        has_best[keep] = True
        same = (new[upd] == assign[keep]).all(axis=1)
        assign[keep] = new[upd]
        live = keep[~same]
    return [(float(best_obj[i]), best_R[i], best_a[i]) if has_best[i] else None for i in range(S)]
