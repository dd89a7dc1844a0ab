"""Matching large collections on decimated proxies (issue 16: speed at game-character scale).

The matching (core.matching) needs a Laplace operator of every shape of both collections and
an eigenbasis per base pair it tries; at 30K vertices (Mixamo robots, point-cloud operators)
that is most of the run (X Bot -> Y Bot, 12 frames: 24 operators of ~1.1 s and 7 eigenbases of
~1.6 s of CPU, against ~0.2 s and ~0.3 s at 6K; proxies have 4K). Which pose matches which is a question about
the low frequencies, and a proxy of 4K vertices has the same ones. So, when a collection's
first shape has more than PROXY_ABOVE welded vertices, `match_with_proxies`

1. decimates that shape's welded mesh to PROXY_VERTICES vertices (core.resampling.decimated:
   the kept vertices are a subset of the original ones) and gives every shape of the
   collection the same proxy (the shapes share shape 0's faces, identity intra-maps);
2. matches the proxies (core.matching.match_collections, same settings and cache);
3. lifts the shape differences w.r.t. the final base pair to the full meshes: the full base
   shape's eigenbasis Phi (k1 functions) and, with G = Psi^T S_p Phi[proxy vertices] the
   (k1, k1) map from full-basis to proxy-basis coefficients, area V = G^T V_p G, extrinsic
   E = G^T E_p G, conformal R = D^+ G^T D_p R_p G (the base shape's own differences exact).
   The dense map (core.correspondence) then runs on the full meshes from these bases.

Once the base pair is final (match_collections' on_base), B's full base eigenbasis is built in
a worker process (core.operator_pool.BasisPrefetch) and, when a warm worker will certify
(core.warm_workers), A's on a thread here meanwhile (operator_pool.BasisThread). With
defer_certificate (match_collections' kwarg) the result is the matching before its certificate
with `deferred`, whose result() is this function's certified result (the same lifted
differences, timings and notes), started in its worker here as soon as one of the two full
eigenbases is in (the certificate then takes the core it leaves, not one of theirs).

When both collections are matched on proxies, the proxies' operators couple their pieces by
a k-nearest-neighbour graph (core.laplacian kind "auto_knn", PROXY_KINDS) instead of the
point-cloud Laplacian: X Bot / Y Bot's 24 proxies, 0.170 -> 0.038 s of CPU each; the same matches,
base pair and dense map (the full meshes keep the cache's kind). Their operators and
eigenbases live in the cache's sibling of that kind (SpectralCache.sibling).

Collections whose shapes do not share the first shape's faces, or that are small, are
matched as they are. MatchResult.timings_s: shape_differences includes the decimation and
the lift (with their Laplacians / eigenbases in laplacians / eigenbases; "proxy": the
decimation's seconds, a part of shape_differences, not in total); notes say the proxies' sizes.
"""
from __future__ import annotations

import copy
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .collection import Collection
from .functional_maps import welded_vertex_map
from .laplacian import SpectralCache, mesh_key, weld_mesh
from .mesh import Mesh
from . import proxy_prefetch
from .operator_pool import BasisPrefetch, BasisThread
from .resampling import decimated
from .settings import MethodSettings
from .shape_difference import ShapeDifferences, inverse_eigenvalues
from .warm_workers import idle_count

PROXY_VERTICES = 4000  # welded vertices of a matching proxy (6000 before: X Bot -> Y Bot's base map, with and
# without the rig, bit-identical at 4000, 12/12, the same base pair; 3000 moved the base pair)
PROXY_ABOVE = 20000  # proxies for collections whose first shape has more welded vertices (Michelle, 16K:
# proxies lost 0.06 bone agreement on Soldier -> Michelle, 6/12 matched either way; X / Y Bot: 25K / 28K)
PROXY_KINDS = {"auto": "auto_knn", "pieces": "pieces_knn"}  # the proxies' laplacian kind for the cache's


@dataclass
class CollectionProxy:
    """collection: the proxy shapes (one per shape of the original, same order, shared
    faces); vertices (n_proxy,): the original vertex of every proxy vertex (the same index
    on every shape of the original collection)."""

    collection: Collection
    vertices: np.ndarray


def shares_first_faces(col: Collection) -> bool:
    """True when every shape of `col` has shape 0's vertex count and faces (identity intra-maps)."""
    s0 = col.shapes[0]
    for s, m in zip(col.shapes, col.intra_maps):
        if m is not None and not np.array_equal(m, np.arange(len(m))):
            return False
        if s.n_vertices != s0.n_vertices or not np.array_equal(s.faces, s0.faces):
            return False
    return True


def collection_proxy(col: Collection, n_vertices: int = PROXY_VERTICES,
                     above: int = PROXY_ABOVE) -> CollectionProxy | None:
    """The decimated proxy of `col` (module docstring), or None when its first shape has at most
    `above` welded vertices or its shapes do not share the first one's faces."""
    if not shares_first_faces(col):
        return None
    started = proxy_prefetch.claim(col.shapes[0], n_vertices)  # in a warm worker (core.proxy_prefetch)
    w = weld_mesh(col.shapes[0])
    if len(w.vertices) <= max(above, n_vertices):
        if started is not None:
            started.result()  # (its worker back among the idle ones)
        return None
    n = len(w.weld)
    rep = np.full(len(w.vertices), -1, np.int64)
    rep[w.weld[::-1]] = np.arange(n)[::-1]  # first original vertex of every welded vertex
    rs = None if started is None else started.result()
    if rs is None:  # none started, or its worker failed
        rs = decimated(w.vertices, w.faces, n_vertices)
    op = rs.operator.tocsr()
    kept = rep[op.indices[op.indptr[:-1]]]  # decimation keeps a subset: one old vertex per row
    shapes = [Mesh(s.vertices[kept], rs.faces, name=f"{s.name} (proxy)") for s in col.shapes]
    return CollectionProxy(Collection(shapes, [], name=col.name), kept)


def start_proxy(first: Mesh) -> bool:
    """Start the decimation collection_proxy needs for a collection whose first shape is
    `first` in an idle warm worker (core.proxy_prefetch), nothing when `first` has at most
    PROXY_ABOVE vertices; True when started (or running already)."""
    if first.n_vertices <= PROXY_ABOVE:
        return False
    return proxy_prefetch.start(first, PROXY_VERTICES)


def lifted_differences(col: Collection, proxy: CollectionProxy, d: ShapeDifferences, cache: SpectralCache,
                       ) -> ShapeDifferences:
    """The proxy's shape differences `d` w.r.t. its base shape, in the eigenbasis of the full
    base shape of `col` (module docstring, step 3)."""
    k = d.basis.k
    basis = cache.basis(col.shapes[d.base], k)
    op_p = d.basis.operator
    sel = welded_vertex_map(op_p, basis.operator, proxy.vertices)  # full welded vertex per proxy welded vertex
    G = d.basis.eigenvectors.T @ (op_p.mass[:, None] * basis.eigenvectors[sel])  # full -> proxy coefficients
    dinv = inverse_eigenvalues(basis)
    lam_p = np.asarray(d.basis.eigenvalues, float)
    area, conformal = [], []
    for i in range(len(col)):
        if i == d.base:
            area.append(np.eye(k))
            conformal.append(np.diag((dinv > 0).astype(float)))
            continue
        V = G.T @ d.area[i] @ G
        area.append(0.5 * (V + V.T))
        conformal.append(dinv[:, None] * (G.T @ (lam_p[:, None] * d.conformal[i]) @ G))
    extrinsic = None
    if d.extrinsic is not None:
        extrinsic = [G.T @ E @ G for E in d.extrinsic]
    return ShapeDifferences(d.base, basis, area, conformal, extrinsic)


def match_with_proxies(A: Collection, B: Collection, settings: MethodSettings | None = None, *,
                       cache: SpectralCache | None = None, progress=None, lift: bool = True, **kwargs):
    """core.matching.match_collections(A, B, ...) on the proxies of the large collections,
    its shape differences lifted to the full meshes (module docstring); the plain matching
    when neither collection needs a proxy. lift=False keeps the proxies' shape differences
    (a run that builds no dense map: no full-mesh eigenbasis). kwargs go to match_collections."""
    from .matching import match_collections

    settings = settings or MethodSettings()
    cache = cache or SpectralCache(settings.laplacian)
    t0 = time.perf_counter()
    # the two decimations side by side: B's in an idle warm worker when A's was not started in one
    # (core.proxy_prefetch: the batch starts A's while it samples B), else on a thread here (numpy and
    # scipy.sparse release the GIL for part of one: X Bot and Y Bot at load ~15, 12.8-15.9 s one after
    # the other against 9.2-11.0 s; the same arrays either way)
    if shares_first_faces(B):
        start_proxy(B.shapes[0])
    with ThreadPoolExecutor(max_workers=2) as pool:
        pa, pb = pool.map(lambda c: collection_proxy(c, PROXY_VERTICES, PROXY_ABOVE), (A, B))
    if pa is None and pb is None:
        return match_collections(A, B, settings, cache=cache, progress=progress, **kwargs)
    t_proxy = time.perf_counter() - t0
    prefetch = []  # B's full base eigenbasis, started in a worker once the base pair is final
    own = []  # A's, on a thread here while a warm worker certifies (core.warm_workers)

    def on_base(pair):
        if lift and pa is not None and pb is not None:
            mb, ma, k = B.shapes[int(pair[1])], A.shapes[int(pair[0])], int(settings.k1)
            if not cache.has_basis(mb, k) and not cache.has_basis(ma, k) and mesh_key(mb) != mesh_key(ma):
                prefetch.append(BasisPrefetch.start(mb, cache.kind, k))
                if kwargs.get("certify", True) and idle_count(solver=True):
                    own.append(BasisThread(ma, cache, k))
        if kwargs.get("on_base") is not None:
            kwargs["on_base"](pair)

    m = None
    # one collection matched as it is keeps the cache's kind for both (its operators are the dense map's)
    pcache = cache.sibling(PROXY_KINDS.get(cache.kind, cache.kind)) if pa is not None and pb is not None else cache
    try:
        m = match_collections(pa.collection if pa else A, pb.collection if pb else B, settings, cache=pcache,
                              progress=progress, **{**kwargs, "on_base": on_base})
        stats0 = dict(cache.stats)
        t0 = time.perf_counter()
        if m.deferred is not None and own and prefetch and prefetch[0] is not None:
            while not (prefetch[0].done() or own[0].done(0.01)):  # a core is free once one of them is in
                pass
            cache.count("eigenbasis_s", time.perf_counter() - t0)  # waited for the full bases
            m.deferred.start()  # the certificate on it (core.pipeline builds the dense map meanwhile)
        for b in own:
            b.into(cache)
        diff_a = lifted_differences(A, pa, m.differences_a, cache) if lift and pa is not None else m.differences_a
    except BaseException:  # a failure or a cancel (progress) stops the workers too
        for p in prefetch:
            if p is not None:
                p.cancel()
        if m is not None and m.deferred is not None:
            m.deferred.cancel()
        raise
    try:
        for p in prefetch:
            if p is not None:
                p.into(cache)
        diff_b = lifted_differences(B, pb, m.differences_b, cache) if lift and pb is not None else m.differences_b
    except BaseException:
        if m.deferred is not None:
            m.deferred.cancel()
        raise
    t_lift = time.perf_counter() - t0
    built = cache.built_since(stats0)
    sizes = ", ".join(f"{col.name} {col.shapes[0].n_vertices} -> {p.collection.shapes[0].n_vertices}"
                      for col, p in ((A, pa), (B, pb)) if p is not None)
    note = (f"matched on decimated proxies ({sizes} vertices, core.proxy); "
            + ("the dense map is built on the full meshes" if lift else "shape differences on the proxies"))

    def on_full(mm):
        """The proxies' MatchResult mm with the lifted differences, the proxy's seconds and note."""
        out = copy.copy(mm)
        out.differences_a, out.differences_b, out.deferred = diff_a, diff_b, None
        t = dict(mm.timings_s)
        t["shape_differences"] += t_proxy + t_lift
        t["total"] += t_proxy + t_lift
        t["laplacians"] = t.get("laplacians", 0.0) + built["laplacians"]
        t["eigenbases"] = t.get("eigenbases", 0.0) + built["eigenbases"]
        t["proxy"] = t_proxy
        out.timings_s = t
        out.notes = list(mm.notes) + [note]
        return out

    out = on_full(m)
    if m.deferred is not None:  # the certificate to come (match_collections' defer_certificate)
        out.deferred = m.deferred.then(on_full)
    return out
