"""Point-to-point quality (issue #7): cumulative geodesic-error and distortion curves.

    .venv/bin/python -m evaluation p2p [--quick] [--skip-ict] [--skip-rhm] [--skip-pyfm]

Data: cat/lion (A = cat, B = lion; truth datasets.cat_lion()'s lion2cat) and two ICT faces
(datasets.ict_face_collections(20); truth perm). Every map is scored on one shape pair per
data set: cat-reference / lion-reference (pyFM's cat-00 / lion-00) and the ICT pair of
expression 0 (jawOpen, shape 0 on both sides).

Methods (all maps from B's vertices to points on A):
- ours, from the two collections (core.matching + core.correspondence): spectral nearest
  neighbours of the inter-map, the deblurred map (the default), and that map
  refined by Reversible Harmonic Maps (core.rhm). Our map comes out on the base pair the
  matching chose; it is carried to the scored pair by the intra-maps
  (core.correspondence.map_between; the collections share faces, so the triangles and
  barycentric coordinates carry over unchanged).
- pyFM (evaluation.pyfm_baseline): WKS, fitted functional map, ZoomOut, vertex-to-vertex
  map, on the scored pair only (no collection).
- the ground-truth map itself, for the distortion columns only (a scale: the truth of
  cat/lion is approximate and vertex-to-vertex, so it has distortion too).

Measures: geodesic error / sqrt(area of A) (core.metrics.geodesic_error, heat method),
the shares under 0.05 / 0.1, ../shared/tools/score_p2p.py's Euclidean numbers beside them,
and per triangle of B the conformal (MIPS) and area (|log ratio|) distortion of the map
(core.metrics). PNG per data set: curves_<data>.png (three panels).
--quick: cat/lion only, no RHM, geodesic error on 1000 seeded vertices of B.
"""
from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass

import numpy as np

from . import datasets
from core import metrics  # noqa: E402
from core.collection import Collection  # noqa: E402
from core.mesh import Mesh, write_obj  # noqa: E402
from core.pointmap import PointMap, vertices_as_points  # noqa: E402

DESCRIPTION = ("point-to-point quality: geodesic-error and distortion curves of spectral nearest "
               "neighbours, the deblurred map, RHM and pyFM on cat/lion and ICT faces")

SCORER = datasets.REPO.parent / "shared" / "tools" / "score_p2p.py"
QUICK_GEODESIC_SAMPLES = 1000


def add_arguments(p) -> None:
    p.add_argument("--skip-ict", action="store_true", help="cat/lion only")
    p.add_argument("--skip-rhm", action="store_true", help="no Reversible Harmonic Maps row")
    p.add_argument("--skip-pyfm", action="store_true", help="no pyFM row")
    p.add_argument("--ict-expressions", type=int, default=20, help="expressions per ICT collection (default 20)")
    p.add_argument("--geodesic-samples", type=int, default=None,
                   help="score the geodesic error on this many seeded vertices of B (default: all; "
                        f"--quick: {QUICK_GEODESIC_SAMPLES})")


# ---------------------------------------------------------------------------- data sets


@dataclass
class Case:
    """One data set: collections A (source) and B (target), the pair every method is scored
    on, pair = (index in A, index in B), and truth (n_B,): the vertex of A's scored shape
    for every vertex of B's scored shape (valid for every pair: shared faces per side).
    a_mesh_file / gt_file: files for score_p2p.py (None: written on demand)."""

    key: str
    title: str
    A: Collection
    B: Collection
    pair: tuple[int, int]
    truth: np.ndarray
    a_mesh_file: str | None = None
    gt_file: str | None = None

    @property
    def mesh_A(self) -> Mesh:
        return self.A.shapes[self.pair[0]]

    @property
    def mesh_B(self) -> Mesh:
        return self.B.shapes[self.pair[1]]

    @property
    def true_matches(self) -> set:
        return {(i, i) for i in range(min(len(self.A), len(self.B)))}


def reference_index(col: Collection, word: str = "reference") -> int:
    """Index of the shape whose name contains `word` (cat-reference.obj = pyFM's cat-00)."""
    hits = [i for i, s in enumerate(col.shapes) if word in os.path.basename(s.name)]
    if len(hits) != 1:
        raise datasets.MissingData(f"{col.name}: expected one shape named *{word}*, found {len(hits)}")
    return hits[0]


def cat_lion_case() -> Case:
    A, B, lion2cat = datasets.cat_lion()
    pair = (reference_index(A), reference_index(B))
    return Case("cat_lion", "cat (A) / lion (B), scored on cat-reference / lion-reference", A, B, pair,
                lion2cat, A.shapes[pair[0]].name, str(datasets.data_dir("sumner_cat_lion", "lion2cat_pyfm.txt")))


def ict_case(n_expressions: int = 20) -> Case:
    A, B, perm = datasets.ict_face_collections(n_expressions)
    return Case("ict", f"ICT faces, {n_expressions} expressions (B shuffled), scored on expression 0 "
                f"({datasets.EXPRESSIONS[0]})", A, B, (0, 0), perm)


# ---------------------------------------------------------------------------- scoring


def run_score_p2p(a_mesh_file: str, pm: PointMap, gt_file: str) -> tuple[float, float, float] | None:
    """score_p2p.py's (mean Euclidean error / sqrt(area), share < 0.05, share < 0.1), or None
    when the script is not there."""
    if not SCORER.exists():
        return None
    with tempfile.TemporaryDirectory() as d:
        f = os.path.join(d, "p2p.npz")
        pm.save_npz(f)
        r = subprocess.run([sys.executable, str(SCORER), str(a_mesh_file), f, str(gt_file)],
                           capture_output=True, text=True, timeout=600)
    if r.returncode != 0:
        raise RuntimeError(f"{SCORER} failed on {a_mesh_file}: {r.stderr.strip()[-500:]}")
    mean, s05, s10 = (float(x) for x in r.stdout.split()[:3])
    return mean, s05, s10


class MapScorer:
    """Scores maps of one Case (see score). workdir: where score_p2p's input files are
    written when the case has none (ICT: the scored A shape as OBJ, truth as one column)."""

    def __init__(self, case: Case, workdir: str, geodesic_samples: int | None = None, seed: int = 0):
        self.case = case
        nB = case.mesh_B.n_vertices
        if geodesic_samples and geodesic_samples < nB:
            self.rows = np.sort(np.random.default_rng(seed).choice(nB, geodesic_samples, replace=False))
        else:
            self.rows = np.arange(nB)
        self.a_mesh_file = case.a_mesh_file
        self.gt_file = case.gt_file
        if self.a_mesh_file is None:
            self.a_mesh_file = os.path.join(workdir, f"{case.key}_A.obj")
            write_obj(self.a_mesh_file, case.mesh_A)
        if self.gt_file is None:
            self.gt_file = os.path.join(workdir, f"{case.key}_truth.txt")
            np.savetxt(self.gt_file, case.truth, fmt="%d")

    def score(self, pm: PointMap, geodesic: bool = True) -> dict:
        """dict(geodesic: core.metrics.summary, geodesic_errors (len(rows),), score_p2p: (mean,
        <0.05, <0.1) or None, conformal / area: per-triangle distortion of B (m_B,),
        conformal_median, area_median (over the triangles whose image is not collapsed),
        collapsed: share of B's triangles whose image has zero area, seconds)."""
        return self.score_all({"map": pm}, geodesic)["map"]

    def score_all(self, maps: dict, geodesic: bool = True) -> dict:
        """{name: score(pm)} for several maps at once: one core.metrics.geodesic_error call on
        all their points together, so each true vertex's distance field is computed once for
        every map (the costly part of scoring)."""
        c = self.case
        t0 = time.perf_counter()
        out = {name: {} for name in maps}
        if geodesic and maps:
            pms = list(maps.values())
            n = len(self.rows)
            e = metrics.geodesic_error(c.mesh_A, np.concatenate([pm.triangles[self.rows] for pm in pms]),
                                       np.concatenate([pm.barycentric[self.rows] for pm in pms]),
                                       np.tile(c.truth[self.rows], len(pms)))
            for k, name in enumerate(maps):
                out[name]["geodesic_errors"] = e[k * n:(k + 1) * n]
                out[name]["geodesic"] = metrics.summary(out[name]["geodesic_errors"])
        t_geo = time.perf_counter() - t0
        for name, pm in maps.items():
            o = out[name]
            t1 = time.perf_counter()
            if geodesic:
                o["score_p2p"] = run_score_p2p(self.a_mesh_file, pm, self.gt_file)
            pts = pm.points(c.mesh_A)
            conf = metrics.conformal_distortion(c.mesh_B, pts)
            area = metrics.area_distortion(c.mesh_B, pts, c.mesh_A)
            o["conformal"], o["area"] = conf[~np.isnan(conf)], area[~np.isnan(area)]
            # medians over the triangles whose image is a proper triangle; the collapsed ones
            # (+inf: a vertex-to-vertex map onto a finer or coarser mesh collapses many, e.g.
            # half of them for lion -> cat even for the ground truth) are counted apart
            o["conformal_median"] = metrics.summary(o["conformal"])["median"]
            o["area_median"] = metrics.summary(o["area"])["median"]
            o["collapsed"] = float(np.mean(~np.isfinite(o["conformal"])))
            o["seconds"] = time.perf_counter() - t1 + t_geo / max(len(maps), 1)
        return out


def score_cells(s: dict) -> list:
    """Table cells: mean, <0.05, <0.1 geodesic; score_p2p mean, <0.05, <0.1."""
    g = s.get("geodesic")
    sp = s.get("score_p2p")
    geo = [g["mean"], g["share_below_0_05"], g["share_below_0_1"]] if g else ["-"] * 3
    return geo + (list(sp) if sp else ["n/a"] * 3)


def load_note() -> str:
    la = os.getloadavg()
    return f"load average {la[0]:.2f} / {la[1]:.2f} / {la[2]:.2f} (1/5/15 min) on {os.cpu_count()} CPUs"


# ---------------------------------------------------------------------------- methods


def ours_maps(case: Case, skip_rhm: bool = False, settings=None) -> tuple[dict, dict]:
    """({name: (PointMap on case.pair, seconds)}, info): our three maps from the collections."""
    from core.correspondence import correspond, map_between, refine_with_rhm
    from core.laplacian import SpectralCache
    from core.matching import match_collections
    from core.settings import MethodSettings

    settings = settings or MethodSettings()
    cache = SpectralCache(settings.laplacian)
    A, B = case.A, case.B
    t0 = time.perf_counter()
    match = match_collections(A, B, settings, cache=cache)
    t_match = time.perf_counter() - t0
    acc = float(np.mean([tuple(p) in case.true_matches for p in match.matches]))
    maps = {}
    t0 = time.perf_counter()
    res_nn = correspond(A, B, match, settings, cache=cache, method="nearest")
    maps["ours: spectral nearest neighbours"] = (map_between(A, B, res_nn, *case.pair), time.perf_counter() - t0)
    t0 = time.perf_counter()
    res = correspond(A, B, match, settings, cache=cache)
    maps["ours: deblurred (default)"] = (map_between(A, B, res, *case.pair), time.perf_counter() - t0)
    if not skip_rhm:
        t0 = time.perf_counter()
        ia, ib = res.base_pair
        pm = refine_with_rhm(A.shapes[ia], B.shapes[ib], res.base_map, cache, settings, None, ia, ib)
        res_rhm = dataclasses.replace(res, maps=[pm])
        maps["ours: deblurred + RHM"] = (map_between(A, B, res_rhm, *case.pair),
                                         maps["ours: deblurred (default)"][1] + time.perf_counter() - t0)
    info = {"matching_s": t_match, "matching_accuracy": acc, "base_pair": [int(x) for x in res.base_pair],
            "match": match.to_json(), "correspondence": res.to_json()}
    return maps, info


# ---------------------------------------------------------------------------- the experiment


def run_case(case: Case, args, out, workdir: str) -> dict:
    from core.plots import plot_cumulative

    quick = bool(getattr(args, "quick", False))
    samples = args.geodesic_samples if args.geodesic_samples is not None else (
        QUICK_GEODESIC_SAMPLES if quick else None)
    scorer = MapScorer(case, workdir, samples)
    print(f"== {case.title}: A {case.A.name} ({len(case.A)} x {case.mesh_A.n_vertices} v), "
          f"B {case.B.name} ({len(case.B)} x {case.mesh_B.n_vertices} v), pair {case.pair}", file=sys.stderr, flush=True)
    skip_rhm = args.skip_rhm or quick
    maps, info = ours_maps(case, skip_rhm)
    print(f"   ours: matching {info['matching_s']:.1f} s, accuracy {info['matching_accuracy']:.3f}, "
          f"base pair {tuple(info['base_pair'])}", file=sys.stderr, flush=True)
    pyfm_info = None
    if not args.skip_pyfm:
        from .pyfm_baseline import PyFMMissing, pyfm_map

        try:
            t0 = time.perf_counter()
            r = pyfm_map(case.mesh_A, case.mesh_B, source_index=case.pair[0], target_index=case.pair[1])
            maps[f"pyFM {r.settings['pyfmaps']} (WKS, fit, ZoomOut)"] = (r.pointmap, time.perf_counter() - t0)
            pyfm_info = {"settings": r.settings, "timings_s": r.timings_s}
        except PyFMMissing as exc:
            print(f"   pyFM row skipped: {exc}", file=sys.stderr)
    scores = scorer.score_all({name: pm for name, (pm, _) in maps.items()})
    for name, (pm, secs) in maps.items():
        s = scores[name]
        s["method_s"] = secs
        print(f"   {name}: mean geodesic {s['geodesic']['mean']:.4f} ({secs:.1f} s; scoring {s['seconds']:.1f} s)",
              file=sys.stderr, flush=True)
    tri, bc = vertices_as_points(case.truth, case.mesh_A.faces, case.mesh_A.n_vertices)
    truth_pm = PointMap(tri, bc, case.truth, *case.pair)
    truth_s = scorer.score(truth_pm, geodesic=False)
    n_geo = len(scorer.rows)
    rows = []
    for name, s in scores.items():
        rows.append([name] + score_cells(s) + [s["geodesic"]["median"], s["conformal_median"], s["area_median"],
                                               s["collapsed"], round(s["method_s"], 1)])
    rows.append(["ground truth (reference)"] + ["-"] * 7 + [truth_s["conformal_median"], truth_s["area_median"],
                                                            truth_s["collapsed"], "-"])
    note = (f"Geodesic error / sqrt(area of A), heat method, on {n_geo} of {case.mesh_B.n_vertices} vertices of B; "
            f"score_p2p = ../shared/tools/score_p2p.py (Euclidean / sqrt(area), all vertices). Distortion per "
            f"triangle of B: conformal = MIPS s1/s2 + s2/s1 - 2, area = |log(mapped / original area)| (unit areas); medians over the triangles whose image "
            f"is not collapsed; collapsed = share of triangles whose image has zero area (distortion +inf; the "
            f"curves count them as above every value). "
            f"Ours: matching accuracy {info['matching_accuracy']:.3f} in {info['matching_s']:.1f} s, base pair "
            f"{tuple(info['base_pair'])}, maps carried to the scored pair {case.pair} by the intra-maps; seconds = "
            f"the correspondence stage (after matching) or pyFM's whole run. {load_note()}.")
    out.table(f"p2p: {case.title}",
              ["method", "mean geo", "geo < 0.05", "geo < 0.1", "score_p2p mean", "sp < 0.05", "sp < 0.1",
               "median geo", "median conformal", "median area", "collapsed", "seconds"], rows, note)
    curves = {
        "geodesic error": {k: s["geodesic_errors"] for k, s in scores.items()},
        "conformal distortion (per triangle of B)": {**{k: s["conformal"] for k, s in scores.items()},
                                                     "ground truth": truth_s["conformal"]},
        "area distortion (per triangle of B)": {**{k: s["area"] for k, s in scores.items()},
                                                "ground truth": truth_s["area"]},
    }
    png = plot_cumulative(curves, out.figure_path(f"curves_{case.key}"), title=case.title,
                          xlabel=["geodesic error / sqrt(area)", "s1/s2 + s2/s1 - 2", "|log area ratio|"],
                          xmax=[0.25, 5.0, 3.0])
    print(f"   curves: {png}", file=sys.stderr)
    thresholds = metrics.DEFAULT_THRESHOLDS
    return {
        "pair": list(case.pair), "geodesic_vertices": n_geo, "ours": info, "pyfm": pyfm_info, "png": png,
        "methods": {k: {"geodesic": s["geodesic"], "score_p2p": s["score_p2p"], "conformal_median": s["conformal_median"],
                        "area_median": s["area_median"], "collapsed": s["collapsed"], "seconds": s["method_s"],
                        "geodesic_curve": metrics.cumulative_curve(s["geodesic_errors"], thresholds)[1]}
                    for k, s in scores.items()},
        "ground_truth": {"conformal_median": truth_s["conformal_median"], "area_median": truth_s["area_median"],
                         "collapsed": truth_s["collapsed"]},
        "thresholds": thresholds,
    }


def run(args, out) -> int:
    t0 = time.perf_counter()
    out.record("load_start", os.getloadavg())
    cases = [cat_lion_case()]
    if not (args.skip_ict or args.quick):
        cases.append(ict_case(args.ict_expressions))
    with tempfile.TemporaryDirectory(prefix="shapecoll_p2p_") as workdir:
        for case in cases:
            out.record(case.key, run_case(case, args, out, workdir))
    out.record("load_end", os.getloadavg())
    out.record("seconds", time.perf_counter() - t0)
    print(f"p2p: {time.perf_counter() - t0:.1f} s; {load_note()}", flush=True)
    return 0
