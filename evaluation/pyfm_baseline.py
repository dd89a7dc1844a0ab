"""pyFM baseline: the descriptor-based automatic pipeline a Python user has today (issue #7).

pyFM (`pip install pyfmaps==1.3.1`, the 1.3 API: descriptors in `preprocess`, the basis
size and weights in `fit`), as its README's quick start runs it, with no collection and
no landmarks:

    mesh1 = A (source), mesh2 = B (target), both centred and scaled to unit area
    model.preprocess(descr_type="WKS", subsample_step=2)       # 100 WKS, every 2nd kept
    model.fit(K=30, w_descr=1, w_lap=0.1, w_dcomm=1, w_orient=1)
    FM = model.zoomout_refine(nit=16, step=5)                   # 30 -> 110 functions
    p2p_21 = model.get_p2p(FM)                                  # B vertex -> A vertex

The fit minimises descriptor preservation, Laplacian commutativity, descriptor
commutativity and the orientation-preserving term (the README keeps w_orient > 0:
without it WKS cannot tell left from right) with L-BFGS-B. pyFM's own convention
matches ours: FM_12 maps functions on mesh1 = A to functions on mesh2 = B, and the
pointwise map goes from mesh2 = B to mesh1 = A.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from . import datasets  # noqa: F401  (puts the checkout on sys.path for `core`)
from core.mesh import Mesh  # noqa: E402
from core.pointmap import PointMap, vertices_as_points  # noqa: E402

PYFM_PIN = "pyfmaps==1.3.1"

# the README quick start's parameters (pyfmaps 1.3.1)
README_SETTINGS = {
    "descr_type": "WKS", "n_descr": 100, "subsample_step": 2, "k_process": 200,
    "K": 30, "w_descr": 1.0, "w_lap": 0.1, "w_dcomm": 1.0, "w_orient": 1.0,
    "zoomout_nit": 16, "zoomout_step": 5,
}


class PyFMMissing(ImportError):
    """pyFM (`pyfmaps`) is not installed."""


def import_pyfm():
    """(TriMesh, FunctionalMapping) of pyFM, or PyFMMissing naming the pin to install."""
    try:
        from pyFM.functional import FunctionalMapping
        from pyFM.mesh import TriMesh
    except ImportError as exc:
        raise PyFMMissing(f"the pyFM baseline needs `pip install {PYFM_PIN}` ({exc})") from None
    return TriMesh, FunctionalMapping


def pyfm_version() -> str:
    try:
        from importlib.metadata import version

        return version("pyfmaps")
    except Exception:  # pragma: no cover - metadata missing
        return "unknown"


@dataclass
class PyFMResult:
    """vertex (n_B,) int64: the vertex of A for every vertex of B; pointmap: the same as a
    PointMap (each image on a corner of one of A's triangles); C_fit (K, K) the fitted map
    and C (K + nit*step, same) after ZoomOut, both A -> B functions in pyFM's bases;
    timings_s per stage; settings as run."""

    vertex: np.ndarray
    pointmap: PointMap
    C_fit: np.ndarray
    C: np.ndarray
    timings_s: dict
    settings: dict = field(default_factory=dict)


def pyfm_map(mesh_A: Mesh, mesh_B: Mesh, *, source_index: int = 0, target_index: int = 0,
             **overrides) -> PyFMResult:
    """The pyFM README pipeline (module docstring) from B's vertices to A's.

    overrides: any key of README_SETTINGS (e.g. a smaller K, k_process or zoomout_nit for
    small test meshes). Deterministic: pyFM's fit starts from zeros and its eigensolver
    from a fixed vector."""
    TriMesh, FunctionalMapping = import_pyfm()
    unknown = set(overrides) - set(README_SETTINGS)
    if unknown:
        raise ValueError(f"pyfm_map: unknown settings {sorted(unknown)}; known: {sorted(README_SETTINGS)}")
    s = {**README_SETTINGS, **overrides}
    t = {}
    m1 = TriMesh(np.asarray(mesh_A.vertices, float), np.asarray(mesh_A.faces), area_normalize=True, center=True)
    m2 = TriMesh(np.asarray(mesh_B.vertices, float), np.asarray(mesh_B.faces), area_normalize=True, center=True)
    model = FunctionalMapping(m1, m2)
    t0 = time.perf_counter()
    k_proc = max(int(s["k_process"]), int(s["K"]) + int(s["zoomout_nit"]) * int(s["zoomout_step"]))
    model.preprocess(n_descr=s["n_descr"], descr_type=s["descr_type"], subsample_step=s["subsample_step"],
                     k_process=k_proc, k_descr=min(128, k_proc))
    t["spectrum_descriptors"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    model.fit(K=s["K"], w_descr=s["w_descr"], w_lap=s["w_lap"], w_dcomm=s["w_dcomm"], w_orient=s["w_orient"])
    t["fit"] = time.perf_counter() - t0
    C_fit = np.array(model.FM_12)
    t0 = time.perf_counter()
    C = model.zoomout_refine(nit=s["zoomout_nit"], step=s["zoomout_step"])
    t["zoomout"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    v = np.asarray(model.get_p2p(C), np.int64)
    t["p2p"] = time.perf_counter() - t0
    if v.shape != (mesh_B.n_vertices,) or v.min() < 0 or v.max() >= mesh_A.n_vertices:
        raise RuntimeError(f"pyFM returned a map of shape {v.shape} (range {v.min()}..{v.max()}) for "
                           f"{mesh_B.name} ({mesh_B.n_vertices} v) -> {mesh_A.name} ({mesh_A.n_vertices} v)")
    tri, bc = vertices_as_points(v, mesh_A.faces, mesh_A.n_vertices)
    pm = PointMap(tri, bc, v, source_index, target_index)
    return PyFMResult(v, pm, C_fit, np.asarray(C), t, {**s, "k_process": k_proc, "pyfmaps": pyfm_version()})
