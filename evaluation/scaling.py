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
"""
from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

DESCRIPTION = "time per stage and peak memory vs collection size (5-80 shapes) and mesh size (2K-50K vertices)"

COLLECTION_SIZES = (5, 10, 20, 40, 80)
COLLECTION_SIZES_QUICK = (5, 10)
MESH_SIZES = (2000, 5000, 10000, 20000, 50000)
MESH_SIZES_QUICK = (2000, 5000)
MESH_AXIS_SHAPES = 10  # shapes per side on the mesh-size axis
QUICK_MESH_SHAPES = 5
QUICK_COLLECTION_VERTICES = 2000  # --quick: axis (a) on faces decimated to this size
BLEND_WEIGHT = 0.7  # expression weight of the two-expression blends (collection sizes > 28)
MIN_FIT_SECONDS = 0.02
WORKER_TIMEOUT_S = 900
CERTIFY_MAX_SHAPES = 20  # the PM-SDP certificate is run up to this collection size (axis a)
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

# stage columns: (column title, key in the worker's "stages")
STAGES = (
    ("Laplacians", "laplacians"),
    ("eigenbases", "eigenbases"),
    ("shape diff. rest", "shape_differences_rest"),
    ("alignment", "alignment"),
    ("certificate", "certificate"),
    ("inter-map", "intermap"),
    ("point-to-point", "pointmap"),
    ("RHM", "rhm"),
    ("corr. other", "correspond_other"),
    ("wall", "wall"),
)


# mesh resampling: core.resampling (shared with core.proxy's matching proxies)
from core.resampling import (DEVIATION_WEIGHT, Resampling, _quality, decimated, edges_of,  # noqa: E402,F401
                             euler_characteristic, refined, resampled, surface_area)


# ---------------------------------------------------------------------------------------
# growth rate


def growth_exponent(sizes, times, min_time: float = MIN_FIT_SECONDS) -> tuple[float, int]:
    """(slope, points): least-squares slope of log(time) vs log(size) over the points with
    time >= min_time (NaN when fewer than 2 such points)."""
    s = np.asarray(sizes, float)
    t = np.asarray(times, float)
    keep = np.isfinite(t) & (t >= min_time) & (s > 0)
    if keep.sum() < 2:
        return float("nan"), int(keep.sum())
    slope = np.polyfit(np.log(s[keep]), np.log(t[keep]), 1)[0]
    return float(slope), int(keep.sum())


# ---------------------------------------------------------------------------------------
# inputs


def expression_specs(n: int, seed: int = 0) -> list[list[tuple[str, float]]]:
    """n shapes as [(expression, weight), ...]: datasets.EXPRESSIONS at weight 1 first, then
    seeded distinct pairs of them at BLEND_WEIGHT each (see the module docstring)."""
    from . import datasets

    ex = datasets.EXPRESSIONS
    specs = [[(e, 1.0)] for e in ex[:n]]
    if n > len(ex):
        pairs = [(i, j) for i in range(len(ex)) for j in range(i + 1, len(ex))]
        if n - len(ex) > len(pairs):
            raise ValueError(f"at most {len(ex) + len(pairs)} shapes, asked for {n}")
        order = np.random.default_rng(seed).permutation(len(pairs))[: n - len(ex)]
        specs += [[(ex[pairs[k][0]], BLEND_WEIGHT), (ex[pairs[k][1]], BLEND_WEIGHT)] for k in order]
    return specs


def spec_name(spec: list[tuple[str, float]]) -> str:
    return "+".join(e if w == 1.0 else f"{w:g}*{e}" for e, w in spec)


def face_arrays(specs, target_vertices: int | None = None, seed: int = 0) -> dict:
    """The two ICT collections as arrays: {va (n, nv, 3), fa (m, 3), vb, fb, perm (nv,),
    names}. A / B are the identities of datasets.ict_face_collections (A: +2.5 id0, B: -2.5 id0
    + 2 id1) in the expressions `specs`; target_vertices resamples the face (resampled()
    computed on A's first shape, applied to all); B's vertex order is shuffled with `seed`,
    perm[j] = vertex of A for vertex j of B."""
    from . import datasets

    base = datasets.face_vertices({})
    faces = datasets.face_faces()
    deltas = {e: datasets.face_vertices({}, e) - base for spec in specs for e, _ in spec}
    ida, idb = datasets.face_vertices({0: 2.5}), datasets.face_vertices({0: -2.5, 1: 2.0})
    va = [ida + sum(w * deltas[e] for e, w in spec) for spec in specs]
    vb = [idb + sum(w * deltas[e] for e, w in spec) for spec in specs]
    if target_vertices is not None:
        rs = resampled(va[0], faces, int(target_vertices))
        va, vb, faces = [rs.apply(v) for v in va], [rs.apply(v) for v in vb], rs.faces
    vb, fb, perm = datasets.shuffled(vb, faces, seed)
    return {"va": np.stack(va), "fa": faces, "vb": np.stack(vb), "fb": fb, "perm": perm,
            "names": np.array([spec_name(s) for s in specs])}


# ---------------------------------------------------------------------------------------
# one configuration in a fresh subprocess


def _maxrss_mib() -> float:
    """Peak resident set size of this process so far, MiB.

    Linux: VmHWM of /proc/self/status, the high-water mark of this program's own address
    space (ru_maxrss is not used there: Linux carries the parent's RSS at fork over into the
    child's ru_maxrss across exec, so a child would report at least its parent's size).
    Elsewhere: ru_maxrss (KiB on Linux/BSD, bytes on macOS)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / (1024.0 * 1024.0) if sys.platform == "darwin" else r / 1024.0


def worker(config: dict) -> dict:
    """Run the pipeline on config["inputs"] (a face_arrays .npz) in this process and return
    the stage seconds, peak memory (MiB) and sanity numbers (see the module docstring).
    config: {inputs, correspond (bool), rhm (bool), certify (bool)}."""
    t_start = time.perf_counter()
    import cvxpy  # noqa: F401  (the certificate's solver: part of the baseline, not of the method)
    import robust_laplacian  # noqa: F401
    import scipy.sparse.linalg  # noqa: F401

    repo = str(Path(__file__).resolve().parents[1])
    if repo not in sys.path:
        sys.path.insert(0, repo)
    from core.collection import Collection
    from core.correspondence import correspond, refine_with_rhm
    from core.laplacian import SpectralCache
    from core.matching import match_collections
    from core.mesh import Mesh
    from core.settings import MethodSettings

    rss_imports = _maxrss_mib()
    with np.load(config["inputs"]) as z:
        va, fa, vb, fb, perm = z["va"], z["fa"], z["vb"], z["fb"], z["perm"]
    A = Collection([Mesh(v, fa, name=f"A{i}") for i, v in enumerate(va)], name="ictA")
    B = Collection([Mesh(v, fb, name=f"B{i}") for i, v in enumerate(vb)], name="ictB")
    del va, vb
    rss_inputs = _maxrss_mib()
    t_setup = time.perf_counter() - t_start

    settings = MethodSettings()
    cache = SpectralCache(settings.laplacian)
    t0 = time.perf_counter()
    match = match_collections(A, B, settings, cache=cache, certify=bool(config.get("certify", True)))
    t_match = time.perf_counter() - t0
    st = dict(cache.stats)
    tm = match.timings_s  # shape_differences includes its laplacians and eigenbases
    stages = {
        "laplacians": tm["laplacians"], "eigenbases": tm["eigenbases"],
        "shape_differences_rest": tm["shape_differences"] - tm["laplacians"] - tm["eigenbases"],
        "alignment": tm["alignment"], "certificate": tm.get("certificate", float("nan")),
        "match_wall": t_match,
    }
    res = {"n_shapes": len(A), "n_vertices": int(A.shapes[0].n_vertices), "n_faces": int(len(fa)),
           "accuracy": float(np.mean([a == b for a, b in match.matches])),
           "base_pair": [int(x) for x in match.base_pair], "dimension": int(match.dimension),
           "inner_product": match.inner_product, "base_rounds": len(match.base_history),
           "match_timings_s": dict(tm), "cache_stats_match": st}
    rss_match = _maxrss_mib()
    wall = t_match
    if config.get("correspond", True):
        t0 = time.perf_counter()
        corr = correspond(A, B, match, settings, cache=cache)
        t_corr = time.perf_counter() - t0
        tc = corr.timings_s
        stages["intermap"] = tc["intermap_solve"] + tc["icp"] + tc["zoomout"]
        stages["pointmap"] = tc["pointmap"]
        stages["correspond_other"] = t_corr - stages["intermap"] - stages["pointmap"]
        stages["correspond_wall"] = t_corr
        wall += t_corr
        res["correspond_timings_s"] = dict(tc)
        ia, ib = corr.base_pair
        pm = corr.base_map
        res["p2p_error"] = _p2p_error(A.shapes[ia], pm, perm) if ia == ib else float("nan")
        rss_corr = _maxrss_mib()
        if config.get("rhm", False):
            t0 = time.perf_counter()
            pm2 = refine_with_rhm(A.shapes[ia], B.shapes[ib], pm, cache, settings, None, ia, ib)
            stages["rhm"] = time.perf_counter() - t0
            res["p2p_error_rhm"] = _p2p_error(A.shapes[ia], pm2, perm) if ia == ib else float("nan")
            res["peak_with_rhm_mib"] = _maxrss_mib()
    else:
        rss_corr = rss_match
    stages["wall"] = wall
    res.update(stages=stages, setup_s=t_setup, rss_imports_mib=rss_imports, rss_inputs_mib=rss_inputs,
               peak_match_mib=rss_match, peak_mib=rss_corr, above_baseline_mib=rss_corr - rss_inputs,
               rhm_above_baseline_mib=res.get("peak_with_rhm_mib", float("nan")) - rss_inputs)
    return res


def _p2p_error(mesh_A, pm, perm: np.ndarray) -> float:
    """Mean Euclidean distance / sqrt(area of A) between where each B vertex is mapped on A
    and its true vertex perm[j] (a cheap sanity number; not the geodesic error)."""
    p = np.einsum("nk,nkd->nd", pm.barycentric, mesh_A.vertices[mesh_A.faces[pm.triangles]])
    return float(np.linalg.norm(p - mesh_A.vertices[perm], axis=1).mean() / np.sqrt(mesh_A.total_area()))


def thread_env() -> dict:
    """os.environ with one BLAS/OpenMP thread (OMP, OpenBLAS, MKL)."""
    env = dict(os.environ)
    env.update({k: "1" for k in THREAD_VARS})
    return env


def run_configuration(arrays: dict, directory: str | os.PathLike, *, correspond: bool = True,
                      rhm: bool = False, certify: bool = True, timeout: float = WORKER_TIMEOUT_S) -> dict:
    """Write `arrays` (face_arrays) to directory, run worker() on them in a fresh
    `python -m evaluation.scaling --worker` subprocess with thread_env(), and return its
    result plus load_avg (os.getloadavg() before) and process_s (the subprocess's wall)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    inputs = d / "inputs.npz"
    np.savez(inputs, **{k: v for k, v in arrays.items() if k != "names"})
    cfg = d / "config.json"
    cfg.write_text(json.dumps({"inputs": str(inputs), "correspond": correspond, "rhm": rhm, "certify": certify}))
    load = os.getloadavg()
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "evaluation.scaling", "--worker", str(cfg)],
                          cwd=str(Path(__file__).resolve().parents[1]), env=thread_env(),
                          capture_output=True, text=True, timeout=timeout)
    elapsed = time.perf_counter() - t0
    if proc.returncode != 0:
        raise RuntimeError(f"scaling worker failed on {inputs} (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        raise RuntimeError(f"scaling worker printed no result on {inputs}:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    res = json.loads(lines[-1])
    res.update(load_avg=list(load), process_s=elapsed)
    inputs.unlink()
    return res


def _worker_main(argv: list[str]) -> int:
    if len(argv) != 2 or argv[0] != "--worker":
        print("usage: python -m evaluation.scaling --worker CONFIG.json", file=sys.stderr)
        return 2
    res = worker(json.loads(Path(argv[1]).read_text()))
    print(json.dumps(res, default=float), flush=True)
    return 0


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


def _fmt_load(load) -> str:
    return "/".join(f"{x:.1f}" for x in load)


def _stage_rows(results: list[dict], size_key: str) -> list[list]:
    rows = []
    for r in results:
        st = r["stages"]
        row = [r[size_key] if size_key != "n_shapes" else r["n_shapes"],
               r["n_vertices"] if size_key == "n_shapes" else r["n_shapes"]]
        row += [st.get(key, float("nan")) for _, key in STAGES]
        rows.append(row)
    return rows


def _memory_rows(results: list[dict], size_key: str) -> list[list]:
    rows = []
    for r in results:
        rows.append([r[size_key], r["rss_imports_mib"], r["rss_inputs_mib"], r["peak_match_mib"], r["peak_mib"],
                     r["above_baseline_mib"], r.get("peak_with_rhm_mib", float("nan")),
                     r["rhm_above_baseline_mib"], r["accuracy"], r["dimension"], r["base_rounds"],
                     r["cache_stats_match"]["eigenbasis_n"], r.get("p2p_error", float("nan")),
                     r.get("p2p_error_rhm", float("nan")), r["process_s"], _fmt_load(r["load_avg"])])
    return rows


def _growth(results: list[dict], size_key: str) -> dict:
    sizes = [r[size_key] for r in results]
    out = {}
    for title, key in STAGES:
        times = [r["stages"].get(key, float("nan")) for r in results]
        out[key] = growth_exponent(sizes, times)
    out["memory"] = growth_exponent(sizes, [r["above_baseline_mib"] for r in results], min_time=1.0)
    return out


def _label_axes(ax, xlabel: str, ylabel: str, legend_size: int) -> None:
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=legend_size)


def _saved(plt, fig, out, name: str, title: str) -> Path:
    """Title, save as out.figure_path(name) and close the figure; returns the path."""
    fig.suptitle(title)
    fig.tight_layout()
    p = out.figure_path(name)
    fig.savefig(p, dpi=110)
    plt.close(fig)
    return p


def _plot(out, axes: list[tuple[str, str, list[dict]]]) -> list[Path]:
    from .report import pyplot

    plt = pyplot()
    paths = []
    fig, axs = plt.subplots(1, len(axes), figsize=(6.5 * len(axes), 5), squeeze=False)
    for ax, (label, size_key, results) in zip(axs[0], axes):
        sizes = np.array([r[size_key] for r in results], float)
        colors = plt.get_cmap("tab20").colors
        for i, (title, key) in enumerate(STAGES):
            t = np.array([r["stages"].get(key, np.nan) for r in results], float)
            ok = np.isfinite(t) & (t > 0)
            if ok.sum() == 0:
                continue
            slope, _ = growth_exponent(sizes, t)
            lbl = f"{title} (~{label[0]}^{slope:.2f})" if np.isfinite(slope) else title
            if key == "wall":
                ax.loglog(sizes[ok], t[ok], "k-s", label=lbl, lw=2.5)
            else:
                ax.loglog(sizes[ok], t[ok], "o-", color=colors[2 * i], label=lbl, lw=1.2)
        _label_axes(ax, label, "seconds (upper bounds: shared machine)", 7)
    paths.append(_saved(plt, fig, out, "scaling_time", "shapecoll: time per stage (1 BLAS thread)"))
    fig, axs = plt.subplots(1, len(axes), figsize=(6.5 * len(axes), 5), squeeze=False)
    for ax, (label, size_key, results) in zip(axs[0], axes):
        sizes = np.array([r[size_key] for r in results], float)
        for key, lbl in (("peak_mib", "peak total"), ("above_baseline_mib", "peak above baseline"),
                         ("peak_with_rhm_mib", "peak total with RHM"),
                         ("rhm_above_baseline_mib", "above baseline with RHM"), ("rss_inputs_mib", "baseline")):
            m = np.array([r.get(key, np.nan) for r in results], float)
            ok = np.isfinite(m)
            if ok.any():
                ax.loglog(sizes[ok], m[ok], "o-", label=lbl)
        _label_axes(ax, label, "MiB (peak RSS of a fresh subprocess)", 8)
    paths.append(_saved(plt, fig, out, "scaling_memory", "shapecoll: peak memory"))
    return paths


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
