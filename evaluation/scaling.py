"""Time per stage and peak memory against collection size and mesh size (issue #7).

    OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 .venv/bin/python -m evaluation scaling [--quick]

Two sweeps, every configuration in a fresh subprocess (so that caches, allocator pools and
peak memory do not leak from one run into the next) with OMP_NUM_THREADS=1,
OPENBLAS_NUM_THREADS=1 and MKL_NUM_THREADS=1 set in that subprocess's environment:

(a) collection size: 5, 10, 20, 40, 80 ICT faces per side at the data's resolution (9409
    vertices). Side A / B are the two identities of datasets.ict_face_collections; shape
    i < 28 is expression datasets.EXPRESSIONS[i] at weight 1 (exactly the shapes of
    ict_face_collections), shape i >= 28 a blend 0.7 * e_j + 0.7 * e_k of two distinct
    expressions of that list (a seeded draw of distinct pairs), so no collection ever holds
    both sides of an _L/_R pair (which a near-symmetric face makes ambiguous).
(b) mesh size: 10 ICT expressions per side, the face resampled to about 2K, 5K, 10K, 20K
    and 50K vertices: shortest-edge half-edge collapses below the data's 9409 vertices
    (vertices stay a subset of the original ones), longest-edge bisection above (new
    vertices at edge midpoints, so the surface is unchanged). The resampling is computed
    once on shape A0 and applied to every shape of both sides (a sparse linear map of the
    original vertices), then B's vertex order is shuffled as in datasets.shuffled.

Stages are the ones the core records: the SpectralCache's Laplacian and eigenbasis time,
the rest of match_collections' "shape_differences", its "alignment" (all base-pair rounds,
both inner products) and "certificate" (PM-SDP), then correspond's inter-map (solve + ICP +
ZoomOut), point-to-point map ("pointmap"), RHM when included, and the wall time of the
whole pipeline in the subprocess. Peak memory is the subprocess's peak RSS (VmHWM on Linux,
see _maxrss_mib; ru_maxrss elsewhere); the table gives
the total and the part above its baseline (the interpreter with numpy/scipy/cvxpy/core
imported and the input vertex arrays loaded, measured before the method runs).

Growth rate: least-squares slope of log(time) against log(size) per stage, over the sizes
where the stage took at least MIN_FIT_SECONDS (shorter times are timer noise).
Run as `python -m evaluation.scaling --worker CONFIG.json` it is the subprocess.
The parts: scaling_inputs.py (the collections), scaling_worker.py (one configuration in its
subprocess), scaling_report.py (tables, growth rates, figures); their names are importable
from here too.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from .scaling_inputs import BLEND_WEIGHT, expression_specs, face_arrays, spec_name  # noqa: F401
from .scaling_report import (MIN_FIT_SECONDS, STAGES, _fmt_load, _growth, _memory_rows, _plot,  # noqa: F401
                             _stage_rows, growth_exponent)
from .scaling_worker import (THREAD_VARS, WORKER_TIMEOUT_S, _maxrss_mib, _p2p_error,  # noqa: F401
                             _worker_main, run_configuration, thread_env, worker)

DESCRIPTION = "time per stage and peak memory vs collection size (5-80 shapes) and mesh size (2K-50K vertices)"

COLLECTION_SIZES = (5, 10, 20, 40, 80)
COLLECTION_SIZES_QUICK = (5, 10)
MESH_SIZES = (2000, 5000, 10000, 20000, 50000)
MESH_SIZES_QUICK = (2000, 5000)
MESH_AXIS_SHAPES = 10  # shapes per side on the mesh-size axis
QUICK_MESH_SHAPES = 5
QUICK_COLLECTION_VERTICES = 2000  # --quick: axis (a) on faces decimated to this size
CERTIFY_MAX_SHAPES = 20  # the PM-SDP certificate is run up to this collection size (axis a)


# mesh resampling: core.resampling (shared with core.proxy's matching proxies)
from core.resampling import (DEVIATION_WEIGHT, Resampling, _quality, decimated, edges_of,  # noqa: E402,F401
                             euler_characteristic, refined, resampled, surface_area)


# ---------------------------------------------------------------------------------------
# the experiment


def add_arguments(parser) -> None:
    parser.add_argument("--collection-sizes", type=int, nargs="+", default=None,
                        help=f"shapes per side on axis (a) (default {COLLECTION_SIZES}; --quick {COLLECTION_SIZES_QUICK})")
    parser.add_argument("--mesh-sizes", type=int, nargs="+", default=None,
                        help=f"target vertices on axis (b) (default {MESH_SIZES}; --quick {MESH_SIZES_QUICK})")
    parser.add_argument("--mesh-shapes", type=int, default=None,
                        help=f"shapes per side on axis (b) (default {MESH_AXIS_SHAPES}; --quick {QUICK_MESH_SHAPES})")
    parser.add_argument("--collection-vertices", type=int, default=None,
                        help=f"resample the faces of axis (a) to this many vertices (default: the data's 9409; "
                             f"--quick {QUICK_COLLECTION_VERTICES})")
    parser.add_argument("--rhm-max-vertices", type=int, default=10000,
                        help="RHM only up to this many vertices on axis (b) (default 10000; --quick 2000)")
    parser.add_argument("--correspond-max-vertices", type=int, default=50000,
                        help="the correspondence stage only up to this many vertices on axis (b)")
    parser.add_argument("--certify-max-shapes", type=int, default=CERTIFY_MAX_SHAPES,
                        help=f"the PM-SDP certificate only up to this many shapes per side (default "
                             f"{CERTIFY_MAX_SHAPES}; above it, multi-start rounding only)")
    parser.add_argument("--timeout", type=float, default=WORKER_TIMEOUT_S,
                        help=f"seconds per configuration before it is recorded as timed out (default {WORKER_TIMEOUT_S})")
    parser.add_argument("--reuse", action="store_true",
                        help="reuse the per-configuration results already in <out>/scaling/runs/ (same options)")


def run(args, out) -> int:
    from . import datasets

    datasets.data_dir("ict_facekit")
    quick = bool(getattr(args, "quick", False))
    csizes = args.collection_sizes or (COLLECTION_SIZES_QUICK if quick else COLLECTION_SIZES)
    msizes = args.mesh_sizes or (MESH_SIZES_QUICK if quick else MESH_SIZES)
    rhm_max = args.rhm_max_vertices if not quick or args.rhm_max_vertices != 10000 else 2000
    corr_max = args.correspond_max_vertices
    n_mesh = int(args.mesh_shapes or (QUICK_MESH_SHAPES if quick else MESH_AXIS_SHAPES))
    col_vertices = args.collection_vertices or (QUICK_COLLECTION_VERTICES if quick else None)
    cmd = " ".join(["OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1", os.path.basename(sys.executable), "-m", "evaluation"]
                   + sys.argv[1:])
    print(f"command: {cmd}")
    print(f"every configuration in a fresh subprocess with {', '.join(k + '=1' for k in THREAD_VARS)}; "
          f"load average at start {_fmt_load(os.getloadavg())} on {os.cpu_count()} cores "
          f"(the machine is shared: times are upper bounds)", flush=True)
    t_all = time.perf_counter()
    col_res, mesh_res = [], []
    runs = out.dir / "runs"
    runs.mkdir(exist_ok=True)
    failed: list[str] = []

    def one(label, build, **kw):
        path = runs / f"{label}.json"
        if args.reuse and path.is_file():
            r = json.loads(path.read_text())
            if r.get("config") == kw:
                print(f"  {label}: reused {path}", file=sys.stderr, flush=True)
                return r
        t0 = time.perf_counter()
        arrays = build()
        t_inputs = time.perf_counter() - t0
        try:
            r = run_configuration(arrays, Path(tmp) / label, timeout=args.timeout, **kw)
        except (RuntimeError, subprocess.TimeoutExpired) as exc:
            failed.append(f"{label}: {str(exc).splitlines()[0][:200]}")
            print(f"  {label}: FAILED {failed[-1]}", file=sys.stderr, flush=True)
            return None
        r.update(config=kw, inputs_s=t_inputs)
        path.write_text(json.dumps(r, default=float))
        print(f"  {label}: {r['n_shapes']} shapes x {r['n_vertices']} v: wall {r['stages']['wall']:.1f} s"
              + (f" + RHM {r['stages']['rhm']:.1f} s" if "rhm" in r["stages"] else "")
              + f", peak {r['peak_mib']:.0f} MiB, accuracy {r['accuracy']:.3f}, load {_fmt_load(r['load_avg'])}",
              file=sys.stderr, flush=True)
        return r

    with tempfile.TemporaryDirectory(prefix="shapecoll_scaling_") as tmp:
        for n in csizes:
            r = one(f"a_n{n}", lambda: face_arrays(expression_specs(n), target_vertices=col_vertices),
                    correspond=True, rhm=False, certify=n <= args.certify_max_shapes)
            if r is not None:
                col_res.append(r)
        specs = expression_specs(n_mesh)
        for nv in msizes:
            r = one(f"b_v{nv}", lambda: face_arrays(specs, target_vertices=nv),
                    correspond=nv <= corr_max, rhm=nv <= rhm_max, certify=True)
            if r is not None:
                r["target_vertices"] = nv
                mesh_res.append(r)
    total = time.perf_counter() - t_all
    if not col_res or not mesh_res:
        print("scaling: no configuration of an axis finished: " + "; ".join(failed), file=sys.stderr)
        return 1
    heads = ["n shapes/side", "vertices"] + [t for t, _ in STAGES]
    stage_note = ("Seconds per stage, each configuration in a fresh subprocess with one BLAS/OpenMP thread; the "
                  "machine is shared with other jobs (load average per row below), so times are upper bounds. "
                  "Laplacians / eigenbases: SpectralCache build time during the match (a base shape's Laplacian "
                  "counted once, under Laplacians); shape diff. rest: match_collections' shape_differences time "
                  "less the builds inside it; alignment: "
                  "all base-pair rounds, both inner products (multi-start Procrustes); certificate: the PM-SDP "
                  "on the final round; inter-map: solve + ICP + ZoomOut; point-to-point: the deblurred map; "
                  "corr. other: the rest of correspond (re-basing, distortion summary); wall: match + correspond, "
                  "without RHM.")
    res_note = " (decimated as on axis (b))" if col_vertices else ""
    out.table(f"(a) time per stage vs collection size (ICT faces, {col_res[0]['n_vertices']} vertices{res_note})", heads,
              _stage_rows(col_res, "n_shapes"),
              stage_note + f" Shapes: datasets.EXPRESSIONS at weight 1 for the first {len(datasets.EXPRESSIONS)}, "
              f"then seeded pairs of them blended at {BLEND_WEIGHT} each. RHM is not run on this axis "
              "(it refines the base pair only; its cost does not depend on the collection size). "
              f"Certificate (PM-SDP) run up to {args.certify_max_shapes} shapes per side; above, match_collections("
              "certify=False): multi-start rounding only (nan)."
              + (" Failed or timed out: " + "; ".join(failed) + "." if failed else ""))
    mem_heads = ["size", "imports MiB", "baseline MiB", "peak match MiB", "peak MiB", "above baseline MiB",
                 "peak w/ RHM MiB", "w/ RHM above baseline", "match acc.", "d", "base rounds", "eigenbases",
                 "p2p err", "p2p err RHM", "process s", "load 1/5/15 min"]
    mem_note = ("Peak = peak RSS (VmHWM) of the subprocess: after the match, and after the correspondence (w/o RHM), "
                "then with RHM where run. Baseline = the interpreter with numpy/scipy/cvxpy/robust_laplacian/core "
                "imported and the input vertex arrays loaded (imports MiB: before the inputs; both are high-water marks, so "
                "inputs smaller than the import-time peak do not show). match acc.: share of "
                "correct matches; p2p err: mean Euclidean distance / sqrt(area) between each B vertex's image and its "
                "true vertex (sanity only; NaN when the base pair is not a true pair); d: embedding dimension; "
                "base rounds: base-pair rounds of the matching; eigenbases: eigenbases the matching computed "
                "(one per base shape tried). process s: the whole subprocess, imports included.")
    out.table("(a) peak memory vs collection size", ["n shapes/side"] + mem_heads[1:],
              _memory_rows(col_res, "n_shapes"), mem_note)
    capped = [r["n_vertices"] for r in mesh_res if "intermap" not in r["stages"]]
    no_rhm = [r["n_vertices"] for r in mesh_res if "rhm" not in r["stages"]]
    out.table(f"(b) time per stage vs mesh size ({n_mesh} ICT faces per side)",
              ["vertices", "n shapes/side"] + [t for t, _ in STAGES], _stage_rows(mesh_res, "n_vertices"),
              stage_note + " Meshes: the ICT face (9409 vertices) decimated by shortest-edge half-edge collapses "
              "below 9409, refined by longest-edge bisection above; computed on shape A0, applied to all shapes. "
              f"RHM run up to {rhm_max} vertices" + (f" (not at {no_rhm})" if no_rhm else "")
              + (f"; correspondence not run at {capped}" if capped else "") + ".")
    out.table("(b) peak memory vs mesh size", ["vertices"] + mem_heads[1:], _memory_rows(mesh_res, "n_vertices"),
              mem_note)
    ga, gb = _growth(col_res, "n_shapes"), _growth(mesh_res, "n_vertices")
    rows = []
    for title, key in list(STAGES) + [("peak memory above baseline", "memory")]:
        sa, na = ga[key]
        sb, nb = gb[key]
        rows.append([title, f"n^{sa:.2f} ({na} pts)" if np.isfinite(sa) else f"- ({na} pts)",
                     f"V^{sb:.2f} ({nb} pts)" if np.isfinite(sb) else f"- ({nb} pts)"])
    out.table("growth rate (least-squares slope of log time vs log size)",
              ["stage", "vs collection size n", "vs vertices V"], rows,
              f"Fitted over the sizes where the stage took >= {MIN_FIT_SECONDS} s (memory: >= 1 MiB above baseline). "
              f"Collection sizes {list(csizes)}; mesh sizes {[r['n_vertices'] for r in mesh_res]}. "
              f"Whole sweep {total:.0f} s; load average at the end {_fmt_load(os.getloadavg())}.")
    paths = _plot(out, [("n shapes per side", "n_shapes", col_res), ("V vertices", "n_vertices", mesh_res)])
    out.record("collection_size", col_res)
    out.record("mesh_size", mesh_res)
    out.record("growth", {"collection_size": ga, "mesh_size": gb})
    out.record("settings", {"thread_env": {k: "1" for k in THREAD_VARS}, "rhm_max_vertices": rhm_max,
                            "correspond_max_vertices": corr_max, "mesh_shapes": n_mesh, "blend_weight": BLEND_WEIGHT,
                            "certify_max_shapes": args.certify_max_shapes, "sweep_s": total, "failed": failed})
    print("figures: " + ", ".join(str(p) for p in paths))
    return 0


if __name__ == "__main__":
    sys.exit(_worker_main(sys.argv[1:]))
