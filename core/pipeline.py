"""The whole method in one typed call, shared by the command line, the add-on (panel and
batch) and the demo.

    run_pipeline(A, B, settings, ...) -> PipelineResult      collection mode: matching, then
                                                             the dense map (A = source, B = target)
    run_two_shape(mesh_A, mesh_B, settings, ...) -> PipelineResult
                                                             two-shape mode (core.two_shape): one
                                                             shape per side
    run_rig_poses(A, B, settings, ...) -> PipelineResult     the collection path on generated rig
                                                             poses, shape i of A being shape i of B
                                                             (core.rig_pose_pairs, issue 14)

PipelineResult holds the core's own dataclasses (core.matching.MatchResult,
core.correspondence.CorrespondenceResult and, in two-shape mode, core.two_shape.TwoShapeResult);
callers read their fields. `timings_s` has the seconds of every stage of STAGES (the
add-on's report copies them); `warnings` the solver/numerical warnings caught during the run
(e.g. cvxpy's "Solution may be inaccurate"), which are recorded here instead of printed.
"""
from __future__ import annotations

import time
import warnings
from contextlib import contextmanager
from dataclasses import dataclass, field

from .collection import Collection, check_basis_size
from .correspondence import CorrespondenceResult, correspond
from .laplacian import SpectralCache
from .matching import MatchResult
from .mesh import Mesh
from .pointmap import PointMap
from .proxy import match_with_proxies
from .rig_pose_pairs import RigPosePairsResult, run_rig_pose_pairs
from .settings import MethodSettings
from .two_shape import TwoShapeResult, run_two_shapes

MODES = ("collection", "two_shape", "rig_poses")
# the stages every PipelineResult.timings_s has (seconds); "rhm" and "modal" are added when they ran
STAGES = ("eigenbases", "shape_differences", "alignment", "certificate", "intermap", "pointmap")


@dataclass
class PipelineResult:
    """mode: one of MODES; match: MatchResult (in two-shape mode, on the synthesized
    collections; in rig-poses mode the one the dense map was built on: the matching's, or the
    known pairing when the matching found another); correspondence: CorrespondenceResult (its
    base_map goes from B's base shape to A's); timings_s: {stage: seconds} with every key of
    STAGES (+ "rhm", "modal" when they ran, "total"); two_shape: the TwoShapeResult in
    two-shape mode, else None; rig_poses: the RigPosePairsResult in rig-poses mode (its
    matches_identity, pairing, spread), else None; warnings: texts of the warnings raised
    during the run (deduplicated)."""

    mode: str
    match: MatchResult
    correspondence: CorrespondenceResult
    timings_s: dict
    two_shape: TwoShapeResult | None = None
    warnings: list = field(default_factory=list)
    rig_poses: RigPosePairsResult | None = None

    @property
    def base_map(self) -> PointMap:
        return self.correspondence.base_map

    def to_json(self) -> dict:
        out = {"mode": self.mode, "match": self.match.to_json(), "correspondence": self.correspondence.to_json(),
               "timings_s": {k: round(float(v), 4) for k, v in self.timings_s.items()},
               "warnings": list(self.warnings)}
        if self.two_shape is not None:
            out["two_shape"] = {"strategy": self.two_shape.strategy, "forced_base": bool(self.two_shape.forced_base),
                                "rest_matched": bool(self.two_shape.rest_matched),
                                "synthesized_shapes": [len(c) for c in self.two_shape.collections]}
        if self.rig_poses is not None:
            out["rig_poses"] = {"matches_identity": bool(self.rig_poses.matches_identity),
                                "pairing": self.rig_poses.pairing, "spread": self.rig_poses.spread}
        return out


@contextmanager
def captured_warnings():
    """Collect every warning raised inside (numpy, scipy, cvxpy...) into the yielded list of
    one-line texts instead of printing it (the command line's one-line contract)."""
    texts: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        yield texts
    for w in caught:
        line = f"{w.category.__name__}: {' '.join(str(w.message).split())}"
        if line not in texts:
            texts.append(line)


def _eigenbasis_seconds(cache: SpectralCache) -> float:
    return cache.build_seconds()


def stage_times(match: MatchResult, corr: CorrespondenceResult, eigenbases_s: float) -> dict:
    """{stage: seconds} over STAGES from the core's own timers, read by name; the stages are
    disjoint (their sum is the run's time but for small bookkeeping).

    eigenbases: Laplacians + eigendecompositions built during the run (SpectralCache.stats);
    shape_differences: the rest of the shape-difference work (MatchResult.timings_s and, when
    the correspondence re-based the match, CorrespondenceResult.timings_s, each less its
    laplacians and eigenbases); alignment / certificate: MatchResult.timings_s; intermap
    (the guides, the inter-map's solve, spectral ICP, ZoomOut), pointmap (+ rhm):
    CorrespondenceResult.timings_s. A missing timer raises KeyError: the names are a
    contract between the core and the report. When run_pipeline built the dense map beside
    the certificate (its warm worker: _beside_certificate), certificate is the certificate's
    own seconds (from its start in the worker to its answer), which overlap intermap and
    pointmap: then, and only then, the stages are not disjoint.
    """
    m, c = match.timings_s, corr.timings_s
    # laplacians / eigenbases: parts of shape_differences, absent where nothing was built
    sd = m["shape_differences"] - m.get("laplacians", 0.0) - m.get("eigenbases", 0.0)
    if "shape_differences" in c:
        sd += c["shape_differences"] - c.get("laplacians", 0.0) - c.get("eigenbases", 0.0)
    out = {"eigenbases": eigenbases_s, "shape_differences": sd,
           "alignment": m["alignment"], "certificate": m["certificate"],
           "intermap": c.get("guides", 0.0) + c["intermap_solve"] + c["icp"] + c["zoomout"], "pointmap": c["pointmap"]}
    if "rhm" in c:
        out["rhm"] = c["rhm"]
    return {k: float(v) for k, v in out.items()}


def _prepared(settings: MethodSettings | None, cache: SpectralCache | None, shapes) -> tuple:
    """(validated settings, cache): the checks both modes make before any work."""
    settings = (settings or MethodSettings()).validate()
    check_basis_size(shapes, settings.k1)
    return settings, cache or SpectralCache(settings.laplacian)


def run_pipeline(A: Collection, B: Collection, settings: MethodSettings | None = None, *,
                 cache: SpectralCache | None = None, progress=None, pairs: str = "base",
                 method: str = "deblurred", rig=None, on_base_pair=None) -> PipelineResult:
    """Collection mode: match_collections(A, B) (on decimated proxies of collections above
    core.proxy.PROXY_ABOVE vertices: core.proxy.match_with_proxies) then correspond(...) with the same settings
    and cache (settings.refine == "rhm" adds Reversible Harmonic Maps); rig: the
    core.rig.RigFunctions of A and B when their bones correspond (None: geometry and motion
    only), passed to correspond as the dense map's guide. The dense map chooses its own base
    pair among the matched pairs (correspond's base="auto", core.dense_base). settings are
    validated first (MethodSettings.validate), and every shape is checked to be large enough
    for the basis (collection.check_basis_size), before any work. on_base_pair((i, j)) is
    called once the dense map's base pair is known, before its map is built when only the
    matching's pair is tried (what a caller can prepare meanwhile: core.uv_prepare), and again
    with the new pair if the dense map is built again on another (below).

    When the matching's certificate runs in a warm worker (core.warm_workers: the batch's), the
    dense map is built beside it on the matching before the certificate (match_collections'
    defer_certificate), and kept when the certificate leaves everything the map read as it
    was (core.dense_base.map_inputs_equal), else built again on the certified matching (a
    match note says so): the results are those of the map built after the certificate, bit
    for bit; the certificate's worker no longer competes with the full base shapes'
    eigenbases but with the dense map."""
    settings, cache = _prepared(settings, cache, A.shapes + B.shapes)
    t0, e0 = time.perf_counter(), _eigenbasis_seconds(cache)
    with captured_warnings() as caught:
        match = match_with_proxies(A, B, settings, cache=cache, progress=progress, defer_certificate=True)
        kept = []  # the dense map's base pairs given to on_base_pair

        def dense(m):
            def tell(pair):
                if on_base_pair is not None and pair not in kept:
                    on_base_pair(pair)
                kept.append(pair)

            return correspond(A, B, m, settings, cache=cache, progress=progress, pairs=pairs, method=method,
                              rig=rig, base="auto", on_base_pair=tell)

        if match.deferred is None:
            corr = dense(match)
        else:
            match, corr = _beside_certificate(A, B, match, dense)
    t = stage_times(match, corr, _eigenbasis_seconds(cache) - e0)
    t["total"] = time.perf_counter() - t0
    return PipelineResult("collection", match, corr, t, None, caught)


def _beside_certificate(A: Collection, B: Collection, early: MatchResult, dense) -> tuple:
    """(certified MatchResult, its dense map): dense(early), the map of the matching before its
    certificate, built while the certificate runs in its warm worker (early.deferred), kept
    when the certificate left everything the map read unchanged (core.dense_base.map_inputs_equal),
    else dense(certified) again. The same results bit for bit as dense(certified) alone; a
    cancel (progress) or a failure stops the certificate's worker; a failing certificate
    raises as it does without the dense map beside it."""
    from .dense_base import map_inputs_equal

    try:
        early.deferred.start()
        corr = dense(early)
        match = early.deferred.result()
    except BaseException:
        early.deferred.cancel()
        raise
    if not map_inputs_equal(A, B, early, match):  # the certificate changed what the map read: build it again
        corr = dense(match)
        match.notes = list(match.notes) + ["certificate (PM-SDP): it changed the matching the dense map was "
                                           "being built on beside it; the map was built again on the certified one"]
    return match, corr


def run_two_shape(mesh_A: Mesh, mesh_B: Mesh, settings: MethodSettings | None = None, *,
                  cache: SpectralCache | None = None, progress=None) -> PipelineResult:
    """Two-shape mode (core.two_shape.run_two_shapes): mesh_B's vertices mapped onto mesh_A
    (by the descriptor search of core.map_search, or through modal-analysis collections with
    strategy "modal"); base_map is that map. Checks as run_pipeline."""
    settings, cache = _prepared(settings, cache, [mesh_A, mesh_B])
    t0, e0 = time.perf_counter(), _eigenbasis_seconds(cache)
    with captured_warnings() as caught:
        res = run_two_shapes(mesh_A, mesh_B, settings, cache=cache, progress=progress)
    t = stage_times(res.match, res.correspondence, _eigenbasis_seconds(cache) - e0)
    if "modal" in res.timings_s:  # the modal strategy's modal analysis (core.two_shape)
        t["modal"] = float(res.timings_s["modal"])
    t["total"] = time.perf_counter() - t0
    return PipelineResult("two_shape", res.match, res.correspondence, t, res, caught)


def run_rig_poses(A: Collection, B: Collection, settings: MethodSettings | None = None, *,
                  cache: SpectralCache | None = None, progress=None, rig=None) -> PipelineResult:
    """Rig-poses mode (core.rig_pose_pairs.run_rig_pose_pairs): A and B hold the same generated
    poses in the same order (shape 0: the rest pose); the matching checks the order, the dense
    map is built on the matching, or on the known pairing when the matching disagrees.
    rig: core.rig.RigFunctions for the dense map when it takes one. Checks as run_pipeline."""
    settings, cache = _prepared(settings, cache, A.shapes + B.shapes)
    t0, e0 = time.perf_counter(), _eigenbasis_seconds(cache)
    with captured_warnings() as caught:
        res = run_rig_pose_pairs(A, B, settings, cache=cache, progress=progress, rig=rig)
    t = stage_times(res.match, res.correspondence, _eigenbasis_seconds(cache) - e0)
    t["total"] = time.perf_counter() - t0
    return PipelineResult("rig_poses", res.used_match, res.correspondence, t, None, caught, res)
