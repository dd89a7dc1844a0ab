"""Benchmark of the correspondence stage (METHOD.md steps 7-8); prints its numbers.

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/bench_correspondence.py [--quick]
        [--skip-ict] [--skip-rhm] [--out DIR]

1. cat/lion (../shared/data/sumner_cat_lion; lion = B target, cat = A source; ground truth
   lion2cat_pyfm.txt): the matching (core.matching), then the correspondence for the base
   pair: (a) spectral nearest neighbours, (b) deblurred (default: the guided map of
   core.guided_map when the motion guide applies), on the dense map's own base pair
   (core.dense_base; (b') the same on the matching's base pair), (c) (b) + RHM, (d) the analogy map
   (guides off) and (e) (d) without the Laplacian regularizer (the SBC14 energy), all in
   the same run. Mean
   geodesic error / sqrt(area) (heat method, core.metrics) and the shares under 0.05 / 0.1,
   with ../shared/tools/score_p2p.py's Euclidean numbers beside them; per-stage seconds.
   Composition: the map between a non-base pair through the base pair vs. computed directly
   with that pair as base. Function transfer: correlation of a smooth function pulled back
   through the map with its ground-truth transfer.
2. two ICT faces (tests/ict.py, 20 expressions, B's vertices shuffled): the same numbers.
Cumulative curves: OUT_DIR/curves_cat_lion.png, OUT_DIR/curves_ict.png.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

from core import metrics  # noqa: E402
from core.collection import read_collection  # noqa: E402
from core.correspondence import correspond, map_between, refine_with_rhm  # noqa: E402
from core.laplacian import SpectralCache  # noqa: E402
from core.matching import match_collections  # noqa: E402
from core.settings import MethodSettings  # noqa: E402
from core.dense_base import rebased  # noqa: E402
from evaluation.p2p import run_score_p2p  # noqa: E402

DATA = Path(os.environ.get("SHAPECOLL_DATA", REPO.parent / "shared" / "data"))


def row(name, e, extra=""):
    s = metrics.summary(e)
    print(f"  {name:<34} mean {s['mean']:.4f}  <0.05 {s['share_below_0_05']:.3f}  <0.10 {s['share_below_0_1']:.3f}{extra}",
          flush=True)
    return s


def score_p2p(mesh_path, pm, gt_path) -> str:
    """score_p2p.py's numbers as the table's last column ("" when it or the mesh file is absent)."""
    res = run_score_p2p(str(mesh_path), pm, str(gt_path)) if mesh_path is not None else None
    return "" if res is None else "   | score_p2p.py (Euclidean): {:.4f} {:.3f} {:.3f}".format(*res)


def smooth_function(mesh) -> np.ndarray:
    v = (mesh.vertices - mesh.vertices.mean(0)) / np.sqrt(mesh.total_area())
    return np.sin(4 * v[:, 0]) + np.cos(3 * v[:, 1]) + v[:, 2] ** 2


def transfer_correlation(mesh_A, pm, gt_b, gt_a) -> float:
    f = smooth_function(mesh_A)
    return float(np.corrcoef(pm.pull_back(mesh_A, f)[gt_b], f[gt_a])[0, 1])


def run_case(title, A, B, gt_b, gt_a, true_matches, settings, args, mesh_paths=None, gt_path=None, curves_png=None):
    print(f"\n== {title}: A = {A.name} ({len(A)} x {A.shapes[0].n_vertices} v), "
          f"B = {B.name} ({len(B)} x {B.shapes[0].n_vertices} v)", flush=True)
    cache = SpectralCache(settings.laplacian)
    t0 = time.perf_counter()
    match = match_collections(A, B, settings, cache=cache)
    t_match = time.perf_counter() - t0
    acc = np.mean([tuple(p) in true_matches for p in match.matches])
    print(f"  matching: {t_match:.1f} s, accuracy {acc:.3f}, base pair {tuple(match.base_pair)}, "
          f"inner product {match.inner_product}, alignment error {match.alignment_error:.3f}", flush=True)
    results = {}
    curves = {}

    def evaluate(name, res_or_pm, mesh_index=None):
        pm = res_or_pm.base_map if hasattr(res_or_pm, "base_map") else res_or_pm
        i = pm.source_index if mesh_index is None else mesh_index
        mA = A.shapes[i]
        t = time.perf_counter()
        e = metrics.geodesic_error(mA, pm.triangles[gt_b], pm.barycentric[gt_b], gt_a)
        t_geo = time.perf_counter() - t
        extra = score_p2p(mesh_paths[i] if mesh_paths else None, pm, gt_path) if gt_path else ""
        s = row(name, e, extra)
        curves[name] = e
        results[name] = s
        return s, t_geo

    t0 = time.perf_counter()
    res_nn = correspond(A, B, match, settings, cache=cache, method="nearest")
    t_nn = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = correspond(A, B, match, settings, cache=cache, base="auto")
    t_full = time.perf_counter() - t0
    res_matched = correspond(A, B, match, settings, cache=cache)
    t0 = time.perf_counter()
    res_noreg = correspond(A, B, match, settings, cache=cache, regularizer=False, guides="off")
    t_noreg = time.perf_counter() - t0
    res_analogy = correspond(A, B, match, settings, cache=cache, guides="off")
    print(f"  correspondence base pair {res.base_pair}: solve size {res.solve_size} (of k1 = {res.C.shape[0]}), "
          f"ICP {res.icp_iterations} iterations (last change {res.icp_change:.1e}), guides {res.guides or 'none'}")
    print("  dense base pair " + str(res.dense_base_pair) + " (core.dense_base), pose-fit residuals: "
          + ", ".join(f"{p} {v:.5f}" for p, v in res.dense_base_scores.items()) + f"; {res.timings_s['dense_base']:.1f} s "
          "on the candidates after the first")
    evaluate("(a) spectral nearest neighbours", res_nn)
    _, t_geo = evaluate(f"(b) deblurred (default) {tuple(res.dense_base_pair)}", res)
    evaluate(f"(b') (b) on the matching's base {tuple(res_matched.base_pair)}", res_matched)
    if not args.skip_rhm:
        t0 = time.perf_counter()
        pm_rhm = refine_with_rhm(A.shapes[res.base_pair[0]], B.shapes[res.base_pair[1]], res.base_map, cache,
                                 settings, None, *res.base_pair)
        t_rhm = time.perf_counter() - t0
        evaluate("(c) deblurred + RHM", pm_rhm)
    evaluate("(d) analogy map (guides off)", res_analogy)
    evaluate("(e) (d) without regularizer (SBC14)", res_noreg)
    print(f"  seconds: nearest {t_nn:.1f}, deblurred {t_full:.1f} "
          f"({', '.join(f'{k} {v:.1f}' for k, v in res.timings_s.items())}), no-regularizer {t_noreg:.1f}"
          + ("" if args.skip_rhm else f", RHM {t_rhm:.1f}") + f"; geodesic scoring {t_geo:.1f}", flush=True)
    print(f"  distortion of (b): conformal mean {res.distortion['conformal']['mean']:.3f} / median "
          f"{res.distortion['conformal']['median']:.3f}, area mean {res.distortion['area']['mean']:.3f}")
    print(f"  function transfer correlation (b): {transfer_correlation(A.shapes[res.base_pair[0]], res.base_map, gt_b, gt_a):.4f}")
    if not args.quick:
        # composition: a non-base matched pair through the base pair vs. directly with it as base
        others = [tuple(p) for p in match.matches if tuple(p) != tuple(res.base_pair) and tuple(p) in true_matches]
        if others:
            pair = others[len(others) // 2]
            composed = map_between(A, B, res, *pair)
            direct = correspond(A, B, rebased(A, B, match, pair, settings, cache), settings, cache=cache).base_map
            print(f"  composition, pair {pair}:")
            evaluate(f"    through base {tuple(res.base_pair)}", composed)
            evaluate("    direct (pair as base)", direct)
    if curves_png:
        from core.plots import plot_cumulative

        plot_cumulative(curves, curves_png, title=title)
        print(f"  curves: {curves_png}")
    return results


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="skip the composition comparison")
    ap.add_argument("--skip-ict", action="store_true")
    ap.add_argument("--skip-rhm", action="store_true")
    ap.add_argument("--out", default=os.path.join(tempfile.gettempdir(), "shapecoll_bench_correspondence"),
                    help="where the cumulative-curve PNGs go")
    args = ap.parse_args()
    os.makedirs(args.out, exist_ok=True)
    settings = MethodSettings()
    d = DATA / "sumner_cat_lion"
    if d.exists():
        A, B = read_collection(d / "cat-poses"), read_collection(d / "lion-poses")
        gt = np.loadtxt(d / "lion2cat_pyfm.txt", dtype=np.int64)
        run_case("cat (A) / lion (B)", A, B, np.arange(len(gt)), gt, {(i, i) for i in range(len(A))}, settings, args,
                 mesh_paths=[s.name for s in A.shapes], gt_path=d / "lion2cat_pyfm.txt",
                 curves_png=os.path.join(args.out, "curves_cat_lion.png"))
    else:
        print(f"skipped cat/lion: {d} not found")
    if not args.skip_ict and (DATA / "ict_facekit").exists():
        import ict

        A, B, perm = ict.ict_face_collections(n_expressions=20, seed=0)
        run_case("ICT faces, 20 expressions", A, B, np.arange(len(perm)), perm, {(i, i) for i in range(len(A))},
                 settings, args, curves_png=os.path.join(args.out, "curves_ict.png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
