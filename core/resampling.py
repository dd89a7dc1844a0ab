"""Re-meshings every shape of the same topology can follow (pure numpy / scipy).

A Resampling is a sparse operator from old to new vertices plus the new faces, so one
decimation of a collection's first shape applies to all its shapes (core.proxy's matching
proxies; evaluation.scaling's mesh-size axis):
- decimated: shortest-edge half-edge collapses down to n vertices (a subset of the old ones);
- refined: longest-edge bisection up to n vertices (the surface unchanged);
- resampled: whichever of the two reaches n.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

@dataclass
class Resampling:
    """A re-meshing of a triangle mesh that every shape of the same topology can follow.

    operator: (n_new, n_old) sparse; new vertices = operator @ old vertices (rows are
    either a selected old vertex or the mean of two); faces: (m_new, 3) into the new vertices.
    """

    operator: sp.csr_matrix
    faces: np.ndarray

    @property
    def n_vertices(self) -> int:
        return int(self.operator.shape[0])

    def apply(self, vertices: np.ndarray) -> np.ndarray:
        """(n_new, 3) vertices of the re-meshed shape from its (n_old, 3) vertices."""
        return np.asarray(self.operator @ vertices)


def edges_of(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(edges (E, 2) with edges[:, 0] < edges[:, 1], face_edges (m, 3)): face_edges[f, k] is
    the edge between corners k and k+1 of face f."""
    he = np.sort(np.stack([faces, np.roll(faces, -1, axis=1)], axis=2).reshape(-1, 2), axis=1).astype(np.int64)
    n = int(he.max()) + 1 if len(he) else 1
    # one int64 key per edge: the same order as np.unique(axis=0), ~4x faster (row sorts are slow)
    key, inv = np.unique(he[:, 0] * n + he[:, 1], return_inverse=True)
    return np.stack([key // n, key % n], axis=1), inv.reshape(-1, 3)


def euler_characteristic(faces: np.ndarray) -> int:
    """V - E + F over the vertices the faces use."""
    e, _ = edges_of(faces)
    return int(len(np.unique(faces)) - len(e) + len(faces))


def surface_area(vertices: np.ndarray, faces: np.ndarray) -> float:
    v = vertices[faces]
    return float(0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1).sum())


def refined(vertices: np.ndarray, faces: np.ndarray, n_target: int) -> Resampling:
    """Longest-edge bisection up to exactly n_target vertices (n_target >= n).

    Each round splits, at its midpoint, every edge that is the longest edge of all its
    faces (ties broken by edge index), at most the n_target - n longest of them; each face
    has at most one such edge and becomes two. The surface (hence its area), the
    connectivity class and the Euler characteristic are unchanged."""
    n0 = len(vertices)
    if n_target < n0:
        raise ValueError(f"refined: target {n_target} is below the mesh's {n0} vertices")
    op = sp.identity(n0, format="csr")
    pos = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    while len(pos) < n_target:
        e, fe = edges_of(f)
        length = np.linalg.norm(pos[e[:, 0]] - pos[e[:, 1]], axis=1)
        rank = np.empty(len(e), np.int64)
        rank[np.lexsort((np.arange(len(e)), length))] = np.arange(len(e))
        longest = fe[np.arange(len(f)), np.argmax(rank[fe], axis=1)]  # (m,) longest edge of each face
        n_faces = np.bincount(fe.ravel(), minlength=len(e))
        n_longest = np.bincount(longest, minlength=len(e))
        chosen = np.flatnonzero((n_longest == n_faces) & (n_faces > 0))
        need = n_target - len(pos)
        if len(chosen) > need:
            chosen = chosen[np.argsort(-rank[chosen])[:need]]
        if len(chosen) == 0:
            raise RuntimeError("refined: no edge can be split (degenerate mesh)")
        mid = -np.ones(len(e), np.int64)
        mid[chosen] = len(pos) + np.arange(len(chosen))
        a, b = e[chosen, 0], e[chosen, 1]
        pos = np.vstack([pos, 0.5 * (pos[a] + pos[b])])
        half = sp.csr_matrix((np.full(2 * len(chosen), 0.5), (np.repeat(np.arange(len(chosen)), 2),
                                                               np.stack([a, b], 1).ravel())),
                             shape=(len(chosen), len(pos) - len(chosen)))
        op = sp.vstack([op, half @ op], format="csr")
        # faces: rotate so the split edge is corners (0, 1) = (p, q), opposite r; (p,m,r), (m,q,r)
        k = np.argmax(mid[fe] >= 0, axis=1)
        split = (mid[fe] >= 0).any(axis=1)
        fs, ks = f[split], k[split]
        idx = np.arange(len(fs))
        p, q, r = fs[idx, ks], fs[idx, (ks + 1) % 3], fs[idx, (ks + 2) % 3]
        m = mid[fe[split][idx, ks]]
        f = np.vstack([f[~split], np.stack([p, m, r], 1), np.stack([m, q, r], 1)])
    return Resampling(op.tocsr(), f)


def _triangle_normals(pos: np.ndarray, f: np.ndarray) -> np.ndarray:
    v = pos[f]
    return np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])


def _quality(pos: np.ndarray, f: np.ndarray) -> np.ndarray:
    """4 sqrt(3) area / sum of squared edge lengths: 1 for equilateral, 0 for degenerate."""
    v = pos[f]
    area = 0.5 * np.linalg.norm(np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]), axis=1)
    l2 = ((v[:, 1] - v[:, 0]) ** 2 + (v[:, 2] - v[:, 1]) ** 2 + (v[:, 0] - v[:, 2]) ** 2).sum(1)
    return 4 * np.sqrt(3) * area / np.maximum(l2, 1e-300)


DEVIATION_WEIGHT = 0.1  # collapse order: edge length x (this + deviation of the removed vertex)


def _adjacency(edges: np.ndarray, n: int) -> sp.csr_matrix:
    """(n, n) vertex adjacency of `edges` (E, 2): ones at (a, b) and (b, a)."""
    return sp.csr_matrix((np.ones(2 * len(edges)), (np.concatenate([edges[:, 0], edges[:, 1]]),
                                                     np.concatenate([edges[:, 1], edges[:, 0]]))), shape=(n, n))


def _deviation(pos: np.ndarray, e: np.ndarray, boundary_edge: np.ndarray, bnd_v: np.ndarray,
               adj_e: sp.csr_matrix | None = None) -> np.ndarray:
    """(n,) how far each vertex is from the mean of its neighbours (boundary vertices: of its
    boundary neighbours), over the mean distance to them: 0 where removing it changes nothing.
    adj_e: _adjacency(e, n) when the caller has it."""
    n = len(pos)

    def mean_dev(edges, adj=None):
        adj = _adjacency(edges, n) if adj is None else adj
        deg = np.maximum(np.asarray(adj.sum(axis=1)).ravel(), 1)
        mean = (adj @ pos) / deg[:, None]
        el = np.linalg.norm(pos[edges[:, 0]] - pos[edges[:, 1]], axis=1)
        dist = (np.bincount(edges[:, 0], el, n) + np.bincount(edges[:, 1], el, n)) / deg
        return np.linalg.norm(pos - mean, axis=1) / np.maximum(dist, 1e-300)

    dev = mean_dev(e, adj_e)
    if boundary_edge.any():
        dev[bnd_v] = mean_dev(e[boundary_edge])[bnd_v]
    return dev


def decimated(vertices: np.ndarray, faces: np.ndarray, n_target: int, max_rounds: int = 200) -> Resampling:
    """Shortest-edge half-edge collapses down to exactly n_target vertices (n_target <= n).

    Rounds of independent collapses (no two within one 1-ring of each other), shortest
    edges first. A collapse a -> b keeps b's position (the kept vertices are a subset of
    the original ones) and is only done when it keeps the mesh manifold and its Euler
    characteristic: the link condition (2 common neighbours for an interior edge, 1 for a
    boundary edge), no interior edge between two boundary vertices, a boundary vertex is
    only moved along the boundary, and no face turns by more than ~80 degrees or becomes
    much thinner than it was."""
    pos = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64)
    n = len(pos)
    if n_target > len(np.unique(f)):
        raise ValueError(f"decimated: target {n_target} is above the mesh's {len(np.unique(f))} vertices")
    banned: set[int] = set()  # collapses (rem * n + keep) rejected once; not tried again
    used = np.zeros(n, bool)
    for _ in range(max_rounds):
        used[:] = False
        used[f] = True
        n_alive = int(np.count_nonzero(used))  # len(np.unique(f)), without its sort
        need = n_alive - n_target
        if need <= 0:
            break
        e, fe = edges_of(f)
        cnt = np.bincount(fe.ravel(), minlength=len(e))
        bnd_v = np.zeros(n, bool)
        bnd_v[e[cnt == 1].ravel()] = True
        frozen = np.zeros(n, bool)
        frozen[e[cnt > 2].ravel()] = True  # never touch non-manifold edges
        adj = _adjacency(e, n)
        common = np.asarray(adj[e[:, 0]].multiply(adj[e[:, 1]]).sum(axis=1)).ravel()
        ba, bb = bnd_v[e[:, 0]], bnd_v[e[:, 1]]
        ok = ((cnt == 2) & (common == 2) & ~(ba & bb)) | ((cnt == 1) & (common == 1))
        ok &= ~(frozen[e[:, 0]] | frozen[e[:, 1]])
        dev = _deviation(pos, e, cnt == 1, bnd_v, adj)
        # remove the flatter endpoint, unless only one may move (interior edge, other on boundary)
        first = (dev[e[:, 0]] <= dev[e[:, 1]]) & ~(ba & ~bb) | (bb & ~ba)
        rem = np.where(first, e[:, 0], e[:, 1])
        keep = np.where(first, e[:, 1], e[:, 0])
        length = np.linalg.norm(pos[e[:, 0]] - pos[e[:, 1]], axis=1) * (DEVIATION_WEIGHT + dev[rem])
        cand = np.flatnonzero(ok)
        if banned:
            cand = cand[~np.isin(rem[cand] * n + keep[cand], np.fromiter(banned, np.int64))]
        cand = cand[np.argsort(length[cand], kind="stable")]
        # the greedy pass in plain Python objects (numpy scalar indexing cost 3x as much)
        locked = bytearray(n)
        acc_rem, acc_keep = [], []
        indptr, indices = adj.indptr.tolist(), adj.indices.tolist()
        for a, b in zip(rem[cand].tolist(), keep[cand].tolist()):
            if locked[a] or locked[b]:
                continue
            acc_rem.append(a)
            acc_keep.append(b)
            for x in indices[indptr[a]:indptr[a + 1]]:
                locked[x] = 1
            for x in indices[indptr[b]:indptr[b + 1]]:
                locked[x] = 1
            locked[a] = locked[b] = 1
            if len(acc_rem) >= need:
                break
        if not acc_rem:
            raise RuntimeError(f"decimated: stuck at {n_alive} vertices (no valid collapse left)")
        acc_rem, acc_keep = np.array(acc_rem), np.array(acc_keep)
        owner = -np.ones(n, np.int64)
        owner[acc_rem] = np.arange(len(acc_rem))
        target = np.arange(n)
        target[acc_rem] = acc_keep
        touched = (owner[f] >= 0).any(axis=1)
        face_owner = owner[f].max(axis=1)
        nf = target[f]
        degenerate = (nf[:, 0] == nf[:, 1]) | (nf[:, 1] == nf[:, 2]) | (nf[:, 0] == nf[:, 2])
        moved = touched & ~degenerate
        n_old = _triangle_normals(pos, f[moved])
        n_new = _triangle_normals(pos, nf[moved])
        cos = (n_old * n_new).sum(1) / np.maximum(np.linalg.norm(n_old, axis=1) * np.linalg.norm(n_new, axis=1),
                                                   1e-300)
        q_old, q_new = _quality(pos, f[moved]), _quality(pos, nf[moved])
        bad = (cos < 0.2) | ((q_new < 0.2) & (q_new < 0.5 * q_old))
        rejected = np.unique(face_owner[moved][bad])
        banned.update((acc_rem[rejected] * n + acc_keep[rejected]).tolist())
        target[acc_rem[rejected]] = acc_rem[rejected]
        nf = target[f]
        degenerate = (nf[:, 0] == nf[:, 1]) | (nf[:, 1] == nf[:, 2]) | (nf[:, 0] == nf[:, 2])
        f = nf[~degenerate]
    else:
        raise RuntimeError(f"decimated: {max_rounds} rounds did not reach {n_target} vertices")
    alive = np.unique(f)
    new_index = -np.ones(n, np.int64)
    new_index[alive] = np.arange(len(alive))
    op = sp.csr_matrix((np.ones(len(alive)), (np.arange(len(alive)), alive)), shape=(len(alive), n))
    return Resampling(op, new_index[f])


def resampled(vertices: np.ndarray, faces: np.ndarray, n_target: int) -> Resampling:
    """decimated() below the mesh's vertex count, refined() above (identity when equal)."""
    n = len(np.unique(faces))
    if n_target < n:
        return decimated(vertices, faces, n_target)
    return refined(vertices, faces, n_target)
