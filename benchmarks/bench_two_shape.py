"""Benchmark: the two-shape mode (core.two_shape.run_two_shapes) on real pairs.

- Sumner cat vs lion, one pose per side (lion -> cat, scored against lion2cat_pyfm.txt):
  pose 01 (the issue's number) and the reference pose by default, `--poses all` for all ten,
  `--cross` for pairs posed differently (cat-reference/lion-05, cat-01/lion-04, ...);
- ICT FaceKit neutral faces of two identities (B shuffled; exact ground truth);
- the embedded body pair's rest poses (`--bodies`, needs bpy: demo/characters.py), scored by
  dominant-bone agreement (core.rig.bone_agreement) beside the rest-pose nearest vertex;
- `--strategy modal` runs the earlier modal-analysis strategy instead;
- `--collection`: the collection path on cat/lion (10 poses each) for comparison;
- `--pyfm`: pyFM's automatic pipeline (evaluation.pyfm_baseline, its README quick start) on
  the same pairs, printed beside each (needs `pyfmaps`).
Prints score_p2p's number (mean Euclidean error / sqrt(area), ../shared/tools/score_p2p.py),
the mean geodesic error, the shares under 0.05 / 0.1, the kept candidate and the time split.

usage: OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python benchmarks/bench_two_shape.py
       [--pairs cat_lion,ict] [--poses 01,reference|all] [--cross] [--bodies]
       [--strategy search|modal] [--collection] [--pyfm]
"""
import argparse
import os
import sys
import time

import numpy as np

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "tests"))

from core import metrics  # noqa: E402
from core.collection import read_collection  # noqa: E402
from core.laplacian import SpectralCache  # noqa: E402
from core.mesh import Mesh, read_mesh  # noqa: E402
from core.two_shape import run_two_shapes  # noqa: E402

DATA = os.environ.get("SHAPECOLL_DATA", os.path.join(ROOT, "..", "shared", "data"))
POSES = ["reference"] + [f"{i:02d}" for i in range(1, 10)]
CROSS = [("reference", "05"), ("01", "04"), ("03", "07"), ("06", "09")]


def show(name, mesh_A, pm, truth, seconds, extra=""):
    eu = float(np.mean(metrics.euclidean_error(mesh_A, pm.triangles, pm.barycentric, truth)))
    s = metrics.summary(metrics.geodesic_error(mesh_A, pm.triangles, pm.barycentric, truth))
    print(f"{name:44s} score_p2p {eu:.4f}  geodesic {s['mean']:.4f}  <0.05 {s['share_below_0_05']:.3f}  "
          f"<0.1 {s['share_below_0_1']:.3f}  ({seconds:.1f} s) {extra}", flush=True)
    return eu


def describe(r) -> str:
    times = "{" + ", ".join(f"{k}: {v:.1f}" for k, v in r.timings_s.items()) + "}"
    if r.strategy == "search":
        return f"kept {r.search.best.name} (residual {r.search.best.residual:.4f}), times {times}"
    return f"rest matched {r.rest_matched}, forced base {r.forced_base}, matches {r.match.matches}, times {times}"


def two(name, A, B, truth, args):
    t0 = time.perf_counter()
    r = run_two_shapes(A, B, strategy=args.strategy, certify=False)
    e = show(name, A, r.base_map, truth, time.perf_counter() - t0, describe(r))
    if args.pyfm:
        from evaluation.pyfm_baseline import pyfm_map

        t0 = time.perf_counter()
        show("  pyFM automatic, same pair", A, pyfm_map(A, B).pointmap, truth, time.perf_counter() - t0)
    return e


def bodies(args):
    """The embedded body pair in its rest pose (bpy), scored by dominant-bone agreement."""
    from blender_env import bpy, dominant_bones, fresh_scene
    from demo import characters
    from shapecoll_addon import sampling
    from core.rig import bone_agreement, rest_pose_nearest
    from core.pointmap import vertices_as_points

    fresh_scene()
    pair = characters.build_body_pair(texture_size=64)
    for rig in (pair["source_armature"], pair["target_armature"]):
        rig.data.pose_position = "REST"
    sa, sb = (sampling.sample_character(bpy.context, bpy.data.objects[n], "STATIC") for n in ("SlimBody", "HeavyBody"))
    la, lb = np.array(dominant_bones(sa), str), np.array(dominant_bones(sb), str)
    A, B = sa.mesh(0), sb.mesh(0)
    t0 = time.perf_counter()
    r = run_two_shapes(A, B, strategy=args.strategy, certify=False)
    dt = time.perf_counter() - t0
    agree = bone_agreement(r.base_map.triangles, r.base_map.barycentric, A.faces, la, lb)
    tri, bc = vertices_as_points(rest_pose_nearest(A.vertices, B.vertices), A.faces, A.n_vertices)
    near = bone_agreement(tri, bc, A.faces, la, lb)
    print(f"{'two-shape body pair, rest poses':44s} bone agreement {agree:.3f} (rest-pose nearest vertex {near:.3f}) "
          f"({dt:.1f} s) {describe(r)}", flush=True)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--pairs", default="cat_lion,ict")
    ap.add_argument("--poses", default="01,reference", help="cat/lion poses (same on both sides), or 'all'")
    ap.add_argument("--cross", action="store_true", help="also cat/lion pairs posed differently")
    ap.add_argument("--bodies", action="store_true", help="the embedded body pair's rest poses (needs bpy)")
    ap.add_argument("--strategy", default="search", choices=("search", "modal"))
    ap.add_argument("--collection", action="store_true")
    ap.add_argument("--pyfm", action="store_true", help="pyFM's automatic pipeline on the same pairs, beside")
    args = ap.parse_args()
    pairs = args.pairs.split(",")
    d = os.path.join(DATA, "sumner_cat_lion")
    gt_cl = np.loadtxt(os.path.join(d, "lion2cat_pyfm.txt"), dtype=int) if "cat_lion" in pairs else None
    if "cat_lion" in pairs:
        poses = POSES if args.poses == "all" else args.poses.split(",")
        todo = [(p, p) for p in poses] + (CROSS if args.cross else [])
        errs = []
        for pa, pb in todo:
            cat = read_mesh(os.path.join(d, "cat-poses", f"cat-{pa}.obj"))
            lion = read_mesh(os.path.join(d, "lion-poses", f"lion-{pb}.obj"))
            errs.append(two(f"two-shape cat-{pa} <- lion-{pb}", cat, lion, gt_cl, args))
        if len(errs) > 1:
            print(f"cat/lion score_p2p over {len(errs)} pairs: mean {np.mean(errs):.4f}, max {np.max(errs):.4f}")
    if args.collection:
        from core.pipeline import run_pipeline

        t0 = time.perf_counter()
        A = read_collection(os.path.join(d, "cat-poses"))
        B = read_collection(os.path.join(d, "lion-poses"))
        r = run_pipeline(A, B, cache=SpectralCache())
        pm = r.correspondence.base_map
        show(f"collection path (base pair {tuple(r.correspondence.base_pair)})", A.shapes[pm.source_index],
             pm, np.loadtxt(os.path.join(d, "lion2cat_pyfm.txt"), dtype=int), time.perf_counter() - t0)
    if "ict" in pairs:
        from ict import _shuffled, face_faces, face_vertices

        idir = os.path.join(DATA, "ict_facekit")
        faces = face_faces(idir)
        va = face_vertices({0: 2.5}, None, directory=idir)
        vb = face_vertices({0: -2.5, 1: 2.0}, None, directory=idir)
        (vb,), fb, perm = _shuffled([vb], faces, 0)
        two("two-shape ICT neutral identity A <- B", Mesh(va, faces, name="ictA"), Mesh(vb, fb, name="ictB"),
            perm, args)
    if args.bodies:
        bodies(args)


if __name__ == "__main__":
    main()
