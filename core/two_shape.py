"""Two-shape mode (METHOD.md step 9): a dense map between two single shapes, no collection.

Default strategy "search" (core.map_search): functional maps fitted from WKS and HKS
descriptors with Laplacian, descriptor-commutativity and orientation-preserving terms
(core.descriptor_map), at several basis sizes, each refined by ZoomOut; the best few also
re-aligned in 3-D by a proper similarity fitted to their own correspondences, and refitted
with the displacement magnitudes of N_MODES localized ARAP vibration modes of each shape
(core.modal), paired through their maps, as extra descriptors; the candidate whose
pulled-back eigenfunctions B's basis represents best (map_search.spectral_residual, no
ground truth; the best six by the sampled residual judged again on every vertex of B) is
kept, read at full resolution and deblurred (core.pointmap), optionally refined by RHM.
Measured (benchmarks/bench_two_shape.py --poses all --cross, score_p2p's Euclidean error):
lion -> cat 0.0224 on pose 01 (was 0.160 with the strategy below; pyFM's automatic 0.042),
0.020-0.027 on all ten poses; posed differently (cat-reference/lion-05, cat-03/lion-07,
cat-06/lion-09) 0.054, 0.050, 0.038, but cat-01/lion-04 fails (0.23); ICT neutral faces of
two identities 0.0104 (was 0.21).

Strategy "modal" (the earlier mode, kept for comparison): each shape becomes a collection by
modal analysis (core.modal.modal_collection: the rest shape plus +/- a few low ARAP
vibration modes), and the collection pipeline runs on the two synthesized collections with
the rest shapes as base pair:

1. matching (core.matching.match_collections, initial base pair (0, 0)). The modes of two
   different shapes come in no common order (eigenvalue order changes between shapes and
   near-equal eigenvalues mix), and each mode's sign is arbitrary: the collections hold
   both rest + a u_k and rest - a u_k, so a sign flip is just a swap inside a +/- pair, and
   the matching stage finds which synthesized shape of B corresponds to which of A, the
   same way it matches two animations.
2. the base pair is then forced to the rest shapes (0, 0): the user's input says the two
   rest shapes correspond (a two-point matching cannot be inferred, METHOD.md). When the
   matching paired a rest shape with a mode shape, those pairs are dropped and (0, 0)
   added; shape differences are recomputed with respect to the rest shapes when needed.
3. the correspondence stage (core.correspondence.correspond) on the base pair gives the
   vertex-to-point map from B's rest shape to A's rest shape.
It is exact for an isometric copy but weak between different characters (lion -> cat 0.160
on pose 01): the modes do correspond (per-vertex displacement magnitudes of matched modes
correlate at 0.94-0.99 through the ground truth), but the low, nearly isometric modes
constrain the functional map too little.
"""
from __future__ import annotations

import copy
import time
from dataclasses import dataclass, field

from .collection import Collection
from .errors import ShapeCollError
from .laplacian import SpectralCache
from .mesh import Mesh
from .modal import DEFAULT_AMPLITUDE, modal_collection, mode_magnitudes, vibration_modes
from .progress import POINTMAP, report
from .settings import MethodSettings

DEFAULT_MODES = 6
N_MODES = 12  # localized vibration modes per shape whose magnitudes the search matches (strategy "search")
MODE_BASIS = 40  # Laplacian functions whose blended rigid motions span the modes (core.modal.vibration_modes)


STRATEGIES = ("search", "modal")
K_FINAL_ITERATIONS = 2  # full-resolution ZoomOut iterations of the kept map (core.map_search's rescoring)


@dataclass
class TwoShapeResult:
    """correspondence: core.correspondence.CorrespondenceResult, whose base_map is the map from
    B's shape to A's shape; strategy: "search" or "modal"; search: the
    core.map_search.SearchResult ("search"); match: core.matching.MatchResult on the
    synthesized collections ("modal"), or the pairing of the two shapes (`pair_match`); collections (A, B) synthesized
    ("modal"); forced_base: True when the matching's own base pair or matches had to be
    changed to put the rest shapes together; rest_matched: whether the matching itself
    paired the two rest shapes; timings_s."""

    match: object
    correspondence: object
    collections: tuple = ()
    forced_base: bool = False
    rest_matched: bool = True
    timings_s: dict = field(default_factory=dict)
    strategy: str = "modal"
    search: object = None

    @property
    def base_map(self):
        return self.correspondence.base_map

    def to_json(self) -> dict:
        out = {"mode": "two_shapes", "strategy": self.strategy,
               "match": self.match.to_json(),
               "correspondence": self.correspondence.to_json(),
               "synthesized_shapes": [len(c) for c in self.collections] if self.collections else [1, 1],
               "forced_base": bool(self.forced_base), "rest_matched": bool(self.rest_matched),
               "timings_s": {k: float(v) for k, v in self.timings_s.items()}}
        if self.search is not None:
            out["search"] = self.search.to_json()
        return out


def rest_based(match, A: Collection, B: Collection, settings: MethodSettings, cache: SpectralCache,
               progress=None):
    """(match with base pair (0, 0) and (0, 0) among its matches, changed?)."""
    pairs = [tuple(int(x) for x in p) for p in match.matches]
    base = tuple(int(x) for x in match.base_pair)
    if base == (0, 0) and (0, 0) in pairs:
        return match, False
    from .shape_difference import shape_differences

    m = copy.copy(match)
    keep = [p for p in pairs if p[0] != 0 and p[1] != 0]
    dist = list(match.pair_distances)
    if len(dist) == len(pairs):
        m.pair_distances = [0.0] + [d for p, d in zip(pairs, dist) if p[0] != 0 and p[1] != 0]
    m.matches = [(0, 0)] + keep
    m.base_pair = (0, 0)
    if base[0] != 0:
        m.differences_a = shape_differences(A, 0, settings, cache, progress)
    if base[1] != 0:
        m.differences_b = shape_differences(B, 0, settings, cache, progress)
    return m, True


def run_two_shapes(mesh_A: Mesh, mesh_B: Mesh, settings: MethodSettings | None = None, *,
                   cache: SpectralCache | None = None, progress=None, strategy: str = "search",
                   method: str = "deblurred", n_modes: int = DEFAULT_MODES, amplitude: float = DEFAULT_AMPLITUDE,
                   modal_method: str = "subspace", certify: bool = True, localize: bool = False) -> TwoShapeResult:
    """Map mesh_B's vertices to points of mesh_A (module docstring). strategy: "search" (the
    default) or "modal"; method: "deblurred" or "nearest" (the final point map);
    settings.refine = "rhm" adds Reversible Harmonic Maps; settings.k1: size of the final
    functional map; settings.seed: the vertex samples of the search.
    Only for strategy "modal": n_modes vibration modes per shape (2 n_modes + 1 synthesized
    shapes); amplitude: mode scale relative to sqrt(area) (core.modal); modal_method;
    localize: localized modes (core.modal.localize_modes); certify: solve the matching's
    PM-SDP certificate (slow past ~10 shapes; the rounding alone usually finds the same
    matching). Returns a TwoShapeResult (base_map: the PointMap B -> A)."""
    if strategy not in STRATEGIES:
        raise ValueError(f"strategy must be one of {', '.join(STRATEGIES)}, not {strategy!r}")
    if method not in ("deblurred", "nearest"):
        raise ValueError(f"method must be 'deblurred' or 'nearest', not {method!r}")
    settings = settings or MethodSettings()
    cache = cache or SpectralCache(settings.laplacian)
    if strategy == "modal":
        return run_modal(mesh_A, mesh_B, settings, cache=cache, progress=progress, n_modes=n_modes,
                         amplitude=amplitude, modal_method=modal_method, method=method, certify=certify,
                         localize=localize)
    return run_search(mesh_A, mesh_B, settings, cache=cache, progress=progress, method=method)


def run_search(mesh_A: Mesh, mesh_B: Mesh, settings: MethodSettings, *, cache: SpectralCache,
               progress=None, method: str = "deblurred") -> TwoShapeResult:
    """Strategy "search" of run_two_shapes (module docstring)."""
    from . import intermap
    from .correspondence import CorrespondenceResult, map_distortion_summary, refine_with_rhm
    from .descriptors import DESCRIPTOR_EIGENPAIRS
    from .map_search import K_SEARCH, search_map
    from .pointmap import deblurred_pointmap, nearest_pointmap, used_vertices, vertex_mass

    t = {}
    t0 = time.perf_counter()
    report(progress, "two shapes: eigenbases", 0.0)
    k1 = int(settings.k1)
    k_basis = max(DESCRIPTOR_EIGENPAIRS, k1, K_SEARCH)
    try:
        small = min(cache.operator(mesh_A).n_welded, cache.operator(mesh_B).n_welded)
        k_basis = min(k_basis, small - 2)  # small meshes: as many functions as they have
        basis_A = cache.basis(mesh_A, k_basis)
        report(progress, "two shapes: eigenbases", 0.5)
        basis_B = cache.basis(mesh_B, k_basis)
    except ShapeCollError as exc:
        raise ShapeCollError(f"two-shape mode {mesh_A.name} / {mesh_B.name}: {exc}") from None
    report(progress, "two shapes: eigenbases", 1.0)
    t["eigenbases"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    report(progress, "two shapes: modal analysis", 0.0)
    modes = []
    for i, mesh in enumerate((mesh_A, mesh_B)):
        try:
            modes.append(mode_magnitudes(vibration_modes(mesh, N_MODES, cache=cache, seed=settings.seed,
                                                         basis_size=MODE_BASIS, localize=True)))
        except ShapeCollError as exc:  # too small for the modes: the search runs without them
            modes = [None, None]
            report(progress, f"two shapes: no vibration modes ({exc})", 1.0)
            break
        report(progress, "two shapes: modal analysis", (i + 1) / 2)
    t["modal"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    found = search_map(mesh_A, mesh_B, basis_A, basis_B, seed=settings.seed, modes_A=modes[0], modes_B=modes[1],
                       progress=progress)
    t["search"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    report(progress, POINTMAP, 0.0)
    k = int(min(k1, found.C_full.shape[0]))
    phi_A, phi_B = basis_A.on_vertices()[:, :k], basis_B.on_vertices()[:, :k]
    C = found.C_full[:k, :k]  # re-read on every vertex of B by the search (two ZoomOut iterations)
    if k < found.C_full.shape[0]:  # a smaller k1: one more iteration at that size
        mass_B = vertex_mass(basis_B)
        T = intermap.pointwise_map(C, phi_A, phi_B, candidates_A=used_vertices(mesh_A))
        C = phi_B.T @ (mass_B[:, None] * phi_A[T])
    t1 = time.perf_counter()
    if method == "nearest":
        pm = nearest_pointmap(mesh_A, phi_A, phi_B, C)
    else:
        pm = deblurred_pointmap(mesh_A, phi_A, phi_B, C)
    t_deblur = time.perf_counter() - t1
    report(progress, POINTMAP, 1.0)
    t["pointmap"] = time.perf_counter() - t0
    if settings.refine == "rhm":
        t0 = time.perf_counter()
        pm = refine_with_rhm(mesh_A, mesh_B, pm, cache, settings, progress, 0, 0)
        t["rhm"] = time.perf_counter() - t0
    t["total"] = sum(t.values())
    st = found.timings_s
    ct = {"intermap_solve": st["descriptor_fits"] + st["alignment"], "icp": 0.0,
          "zoomout": st["zoomout"] + t["pointmap"] - t_deblur, "pointmap": t_deblur}
    if "rhm" in t:
        ct["rhm"] = t["rhm"]
    ct["total"] = t["total"] - t["eigenbases"] - t["modal"]
    corr = CorrespondenceResult(C, [pm], map_distortion_summary(mesh_A, mesh_B, pm), ct, (0, 0), method,
                                found.best.size, {}, K_FINAL_ITERATIONS, 0.0, settings.refine, True)
    return TwoShapeResult(pair_match(settings, found.best), corr, (), False, True, t, "search", found)


def pair_match(settings: MethodSettings, best) -> "MatchResult":
    """The MatchResult of strategy "search": the two given shapes paired by construction,
    alignment_error the kept candidate's spectral residual (core.map_search; the confidence,
    lower is better), no shape differences, every matching stage 0 s."""
    from .matching import MatchResult

    return MatchResult([(0, 0)], (0, 0), float(best.residual), 0, "none",
                       f"two-shape search: the given shapes are paired by construction; alignment_error is "
                       f"the spectral residual of the kept map ({best.name})",
                       float("nan"), float("nan"), [0.0],
                       {"shape_differences": 0.0, "alignment": 0.0, "certificate": 0.0}, None, None, [(0, 0)],
                       settings=settings.to_dict())


def run_modal(mesh_A: Mesh, mesh_B: Mesh, settings: MethodSettings, *, cache: SpectralCache, progress=None,
              n_modes: int = DEFAULT_MODES, amplitude: float = DEFAULT_AMPLITUDE, modal_method: str = "subspace",
              method: str = "deblurred", certify: bool = True, localize: bool = False) -> TwoShapeResult:
    """Strategy "modal" of run_two_shapes (module docstring)."""
    from .correspondence import correspond
    from .matching import match_collections

    t = {}
    t0 = time.perf_counter()
    report(progress, "two shapes: modal analysis", 0.0)
    A = modal_collection(mesh_A, n_modes, amplitude, seed=settings.seed, cache=cache, method=modal_method,
                         localize=localize)
    report(progress, "two shapes: modal analysis", 0.5)
    B = modal_collection(mesh_B, n_modes, amplitude, seed=settings.seed, cache=cache, method=modal_method,
                         localize=localize)
    report(progress, "two shapes: modal analysis", 1.0)
    t["modal"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    match = match_collections(A, B, settings, cache=cache, progress=progress, initial_base=(0, 0),
                              certify=certify)
    t["matching"] = time.perf_counter() - t0
    rest_matched = (0, 0) in [tuple(int(x) for x in p) for p in match.matches]
    t0 = time.perf_counter()
    match, forced = rest_based(match, A, B, settings, cache, progress)
    try:
        corr = correspond(A, B, match, settings, cache=cache, progress=progress, pairs="base", method=method)
    except ShapeCollError as exc:
        raise ShapeCollError(f"two-shape mode {mesh_A.name} / {mesh_B.name}: {exc}") from None
    t["correspondence"] = time.perf_counter() - t0
    t["total"] = sum(t.values())
    return TwoShapeResult(match, corr, (A, B), forced, rest_matched, t, "modal")
