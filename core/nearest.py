"""Exact nearest-row and within-radius search among the rows of a matrix in any dimension.

The spectral embeddings of core.intermap and core.pointmap put a mesh's vertices at the rows
of an (n, k) matrix with k up to 50, where k-d trees prune badly (every axis carries about the
same spread). The rows lie on an embedded surface, though, so a one-level ball tree prunes
well: `CellIndex` picks about 2 sqrt(n) rows as cell centres (seeded), gives every row to
its nearest centre and keeps each cell's radius r_c (largest centre-to-member distance). A
row x in cell c is at least |y - c| - r_c from a query y (triangle inequality), so a cell
whose bound exceeds the query's radius is skipped whole. Queries are grouped by their
nearest centre and each group is compared with the union of its candidate cells in one
matrix product (BLAS), so the work grows like n^1.5 instead of n^2 and the answers are exact
(float64 distances), unlike the float32 brute force this replaces.

Ties: identical rows (the welded copies of a seam vertex) are indexed once, as their lowest
index, so the nearest of several identical rows is the one with the lowest index (as a
brute-force argmin would pick); `blocks` returns every copy.

`nearest` searches its groups of queries side by side (core.threads; a group's answers do not
depend on the others), reads each group's distances to the centres once for both of its
passes, and can start from a hint (a previous answer) instead of the first pass.
"""
from __future__ import annotations

import numpy as np

from .threads import each

GROUP_MAX = 256  # queries compared with their candidate cells in one product
_SLACK = 1e-9  # relative slack of the pruning tests
KEEP_BOUNDS = 1 << 23  # query-to-centre bounds CellIndex.nearest keeps for all queries at once (64 MB;
# X Bot -> Y Bot's largest guided search: 27850 x 179 = 5.0M)
ROUNDING = 1e-11  # squared distances from dot products are trusted to ROUNDING * (|y|^2 + |x|^2)


def rounding_margin(yy: np.ndarray, xx_max: float) -> np.ndarray:
    """(m,) how much a squared distance computed as |y|^2 - 2 y.x + |x|^2 may be off, for
    queries with squared norms yy and rows of squared norm at most xx_max (the float64
    error is about k * 1e-16 times that; the margin keeps three orders of magnitude)."""
    return ROUNDING * (yy + xx_max)


def row_norms2(X: np.ndarray) -> np.ndarray:
    """(n,) squared Euclidean norms of the rows of X (n, k)."""
    return np.einsum("ij,ij->i", X, X)


def squared_distances(Y: np.ndarray, yy: np.ndarray, X: np.ndarray, xx: np.ndarray) -> np.ndarray:
    """(m, n) squared distances between the rows of Y (m, k) and X (n, k) with their squared
    norms yy (m,), xx (n,), from one matrix product, clipped at 0."""
    D = Y @ X.T
    D *= -2.0
    D += xx[None, :]
    D += yy[:, None]
    return np.maximum(D, 0.0, out=D)


def _grouped(home: np.ndarray) -> list[np.ndarray]:
    """Query indices (ascending within a group) sharing a nearest centre (home (m,): each
    query's), at most GROUP_MAX per group, the groups by centre."""
    order = np.argsort(home, kind="stable")
    bounds = np.flatnonzero(np.diff(home[order])) + 1
    return [g[a:a + GROUP_MAX] for g in np.split(order, bounds) for a in range(0, len(g), GROUP_MAX)]


class CellIndex:
    """Exact search among the rows of X (n, k) (module docstring).

    n_cells: number of cells (default about 2 sqrt(n)); seed: which rows are centres (the
    answers do not depend on it, only the speed)."""

    def __init__(self, X: np.ndarray, n_cells: int | None = None, seed: int = 0):
        X = np.ascontiguousarray(X, float)
        if X.ndim != 2 or len(X) == 0:
            raise ValueError(f"CellIndex needs a non-empty (n, k) matrix, got shape {X.shape}")
        self.n_rows = len(X)
        # identical rows (welded seam vertices) are searched once, as their lowest index
        _, first, inverse = np.unique(X.view(np.dtype((np.void, X.dtype.itemsize * X.shape[1]))).ravel(),
                                      return_index=True, return_inverse=True)
        self.first = first  # row index of each distinct row
        self.copies = np.argsort(inverse, kind="stable")  # rows grouped by distinct row, index order
        self.copies_start = np.searchsorted(inverse[self.copies], np.arange(len(first) + 1))
        X = X[first]
        n = len(X)
        s = int(min(n, n_cells or max(1, round(2 * np.sqrt(n)))))
        centres = np.sort(np.random.default_rng(seed).choice(n, s, replace=False))
        xx = row_norms2(X)
        self.centres = X[centres]
        self.cc = xx[centres]
        label = np.empty(n, np.int64)

        def nearest_centre(a):  # one block of rows (the blocks side by side: core.threads)
            G = self.centres @ X[a:a + 2048].T  # (s, b)
            G *= -2.0
            G += self.cc[:, None]
            label[a:a + 2048] = np.argmin(G, axis=0)

        each(nearest_centre, range(0, n, 2048))
        dist = np.sqrt(row_norms2(X - self.centres[label]))
        self.order = np.argsort(label, kind="stable")  # distinct rows by cell
        self.X = X[self.order]
        self.xx = xx[self.order]
        self.start = np.searchsorted(label[self.order], np.arange(s + 1))
        self.label = label[self.order]
        self.dist = dist[self.order]  # distance of each (cell-sorted) row to its centre
        self.n, self.n_cells = n, s
        self.radius = self.cell_reach()

    def cell_reach(self, slack: np.ndarray | None = None) -> np.ndarray:
        """(n_cells,) max over a cell's rows of (distance to the centre + slack of the row);
        slack (n,) in cell-sorted order. A query y is then at least |y - c| - reach_c from
        every row's slack ball (|y - x_v| - slack_v >= |y - c| - |x_v - c| - slack_v)."""
        r = np.zeros(self.n_cells)
        np.maximum.at(r, self.label, self.dist if slack is None else self.dist + slack)
        return r

    def _centre_distances(self, Y: np.ndarray, yy: np.ndarray) -> np.ndarray:
        """(m, n_cells) lower bounds of the distances from the queries to the centres."""
        D = squared_distances(Y, yy, self.centres, self.cc)
        D -= rounding_margin(yy, float(self.cc.max()))[:, None]
        return np.sqrt(np.maximum(D, 0.0, out=D), out=D)

    def _group_queries(self, Y: np.ndarray, yy: np.ndarray) -> list[np.ndarray]:
        """Query indices sharing a nearest centre, at most GROUP_MAX per group."""
        home = np.empty(len(Y), np.int64)
        for a in range(0, len(Y), 2048):
            home[a:a + 2048] = np.argmin(squared_distances(Y[a:a + 2048], yy[a:a + 2048], self.centres, self.cc),
                                         axis=1)
        return _grouped(home)

    def _home_cells(self, Y: np.ndarray, yy: np.ndarray):
        """(groups, home (m,), Dc (m, n_cells) or None): _group_queries' groups, each query's
        nearest centre and the lower bounds of _centre_distances, all from one pass over the
        centres; Dc None (each group reads its own, _centre_distances) when it would hold more
        than KEEP_BOUNDS numbers (memory: a 50K-vertex query set against 447 cells is 22M)."""
        m = len(Y)
        home = np.empty(m, np.int64)
        keep = m * self.n_cells <= KEEP_BOUNDS
        Dc = np.empty((m, self.n_cells)) if keep else None
        cmax = float(self.cc.max())

        def block(a):  # one block of queries (the blocks side by side: core.threads)
            D = squared_distances(Y[a:a + 2048], yy[a:a + 2048], self.centres, self.cc)
            home[a:a + 2048] = np.argmin(D, axis=1)
            if keep:
                D -= rounding_margin(yy[a:a + 2048], cmax)[:, None]
                np.sqrt(np.maximum(D, 0.0, out=D), out=Dc[a:a + 2048])

        each(block, range(0, m, 2048))
        return _grouped(home), home, Dc

    def _groups(self, Y: np.ndarray, yy: np.ndarray):
        """Yield (q, Dc): the groups of _group_queries and their queries' distances to every
        centre (len(q), n_cells)."""
        for q in self._group_queries(Y, yy):
            yield q, self._centre_distances(Y[q], yy[q])

    def _members(self, cells: np.ndarray) -> np.ndarray:
        """Positions (in the cell-sorted order) of the members of `cells`, ascending."""
        lo, hi = self.start[cells], self.start[cells + 1]
        cnt = hi - lo
        return np.repeat(lo - np.cumsum(cnt) + cnt, cnt) + np.arange(cnt.sum())

    def _candidate_positions(self, Y: np.ndarray, yy: np.ndarray, radius: np.ndarray, slack):
        """Yield (q, pos): groups of queries and the ascending cell-sorted positions of the
        members of every cell that can hold a row within radius_q + slack_v of a query q."""
        radius = np.asarray(radius, float)
        reach = self.radius if slack is None else self.cell_reach(np.asarray(slack, float)[self.order])
        for q, Dc in self._groups(Y, yy):
            r = radius[q, None] * (1 + _SLACK)
            yield q, self._members(np.flatnonzero(((Dc - reach[None, :]) <= r).any(axis=0)))

    def blocks(self, Y: np.ndarray, radius: np.ndarray, slack: np.ndarray | None = None):
        """Yield (q, cols) over groups of queries: q indices of rows of Y (m, k), cols
        ascending row indices of X holding every row x_v with |y_q - x_v| <= radius_q +
        slack_v for some q of the group (slack (n,) per row of X, default 0)."""
        Y = np.ascontiguousarray(Y, float)
        if slack is not None:  # per distinct row: the largest slack of its copies
            per_row = np.asarray(slack, float)[self.copies]
            slack = np.maximum.reduceat(per_row, self.copies_start[:-1])
        for q, pos in self._candidate_positions(Y, row_norms2(Y), radius, slack):
            d = self.order[pos]  # distinct rows
            lo, hi = self.copies_start[d], self.copies_start[d + 1]
            cnt = hi - lo
            rows = self.copies[np.repeat(lo - np.cumsum(cnt) + cnt, cnt) + np.arange(cnt.sum())]
            yield q, np.sort(rows)

    def nearest(self, Y: np.ndarray, hint: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """For every row of Y (m, k): (index of the nearest row of X (m,), squared distance (m,)).
        hint (m,): a row of X per query (a guess, e.g. the answer of a previous, similar
        search) whose distance bounds the search instead of a first pass over each query's
        home cell (the answers are the same; ZoomOut's queries, which move little between
        two sizes, scan fewer cells)."""
        Y = np.ascontiguousarray(Y, float)
        if Y.shape[1:] != self.X.shape[1:]:
            raise ValueError(f"queries have {Y.shape[1:]} columns, the index {self.X.shape[1]}")
        m = len(Y)
        yy = row_norms2(Y)
        best = np.full(m, np.inf)
        arg = np.zeros(m, np.int64)
        if hint is not None:
            pos = self.position_of_row(np.asarray(hint, np.int64))
            best = np.maximum(yy - 2.0 * np.einsum("ij,ij->i", Y, self.X[pos]) + self.xx[pos], 0.0)
            arg = pos

        groups, home, Dc = self._home_cells(Y, yy)

        def search(q):  # one group of queries (they touch only their own best / arg)
            Dq = self._centre_distances(Y[q], yy[q]) if Dc is None else Dc[q]
            if hint is None:  # the home cell (nearest centre) gives an upper bound per query
                self._scan(Y, yy, q, self._members(home[q[:1]]), best, arg)
            r = np.sqrt(best[q])[:, None] * (1 + _SLACK)
            self._scan(Y, yy, q, self._members(np.flatnonzero(((Dq - self.radius[None, :]) <= r).any(axis=0))),
                       best, arg)

        each(search, groups)  # the groups side by side (core.threads)
        return self.first[self.order[arg]], best

    def position_of_row(self, rows: np.ndarray) -> np.ndarray:
        """Cell-sorted positions of rows of X (their distinct row's)."""
        if not hasattr(self, "_position"):
            distinct = np.empty(self.n_rows, np.int64)
            distinct[self.copies] = np.repeat(np.arange(len(self.first)), np.diff(self.copies_start))
            where = np.empty(self.n, np.int64)
            where[self.order] = np.arange(self.n)
            self._position = where[distinct]
        return self._position[rows]

    def _scan(self, Y, yy, q, pos, best, arg) -> None:
        """Update best/arg of queries q with the rows at cell-sorted positions pos (ascending)."""
        if len(pos) == 0:
            return
        D = Y[q] @ self.X[pos].T  # squared distances less |y|^2, which does not change the argmin
        D *= -2.0
        D += self.xx[None, pos]
        j = np.argmin(D, axis=1)
        d = np.maximum(D[np.arange(len(q)), j] + yy[q], 0.0)
        better = (d < best[q]) | ((d == best[q]) & (pos[j] < arg[q]))
        best[q[better]] = d[better]
        arg[q[better]] = pos[j[better]]
