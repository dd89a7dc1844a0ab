"""One configuration of the scaling sweeps in a fresh subprocess (`python -m
evaluation.scaling --worker CONFIG.json`): worker() runs the pipeline and measures the
stage seconds and the peak RSS; run_configuration() starts it with one BLAS/OpenMP thread.
"""
from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np


WORKER_TIMEOUT_S = 900
THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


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
