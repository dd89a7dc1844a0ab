"""What a Blender user does today (issue #7): Blender's Data Transfer modifier, alone and
followed by ZoomOut, against our pipeline, with the target as it is and turned.

    .venv/bin/python -m evaluation blender_baseline [--quick] [--skip-ict] [--angles 0 30 90]

Data Transfer through the bpy module (data_transfer_map): in an empty scene, the source A
and the target B are built with bpy.data, both centred (area centroid at the origin) and
scaled to unit area (baked into the mesh data; both objects keep identity transforms).
A carries its own rest coordinates as a FLOAT_COLOR point attribute ("shapecoll_src_co";
float colors are not clamped); a Data Transfer modifier on B copies it with vertex mapping
'POLYINTERP_NEAREST' ("Nearest Face Interpolated"), so every vertex of the evaluated B
holds the 3-D point of A's surface Blender chose for it, interpolated on A's nearest
triangle. A closest-point query on A (core.pointmap.precise_map in 3-D) turns that point
back into a triangle + barycentric coordinates: exact, because the point lies on A.
DT + ZoomOut (evaluation.spatial_baseline.zoomout_from_map): the functional map the
Data Transfer map induces at 20 functions, upsampled by ZoomOut to 50 in steps of 5 on
core.laplacian's bases with core.intermap.zoomout (which reads the map as ZoomOut's
reference code and pyFM do: nearest row of Phi_A C^T to each row of Phi_B; the other
reading, nearest row of Phi_A to each row of Phi_B C, reached only 0.044 on cat/lion
against the issue's measured 0.023).

Turning: B (and for ours every shape of B's collection) is rotated by 0 / 30 / 90 degrees
about the vertical axis (+Y, both data sets are Y-up) through its area centroid.
Ours: core.pipeline.run_pipeline on collection A and the turned collection B (matching +
deblurred map), the map carried to the scored pair by the intra-maps. Scored pairs and
truth as in evaluation.p2p (cat-reference / lion-reference; ICT expression 0).
--quick: cat/lion, angles 0 and 90, geodesic error on 1000 seeded vertices.
"""
from __future__ import annotations

import os
import sys
import tempfile
import time

import numpy as np

from . import datasets  # noqa: F401  (puts the checkout on sys.path for `core`)
from .p2p import (QUICK_GEODESIC_SAMPLES, Case, MapScorer, cat_lion_case, ict_case, load_note,  # noqa: F401
                  score_cells)
from .spatial_baseline import area_centroid, points_to_pointmap, turned, unit_area_centred, zoomout_from_map
from core.collection import Collection  # noqa: E402
from core.mesh import Mesh  # noqa: E402
from core.pointmap import PointMap  # noqa: E402

DESCRIPTION = ("Blender's Data Transfer modifier (nearest face interpolated) and DT + ZoomOut vs ours, "
               "target as it is and turned 30 / 90 degrees")

ATTRIBUTE = "shapecoll_src_co"
DEFAULT_ANGLES = (0.0, 30.0, 90.0)


class BlenderMissing(ImportError):
    """The bpy module cannot be imported."""


def import_bpy():
    """bpy, imported with BLENDER_USER_RESOURCES pointing at a fresh temporary folder (so no
    user configuration of this machine leaks in) unless bpy is already loaded."""
    if "bpy" not in sys.modules and not os.environ.get("BLENDER_USER_RESOURCES"):
        os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="shapecoll_bur_")
    try:
        import bpy
    except ImportError as exc:
        raise BlenderMissing(f"the Blender baseline needs the bpy module (pip install bpy): {exc}") from None
    return bpy


def _mesh_object(bpy, name: str, mesh: Mesh):
    me = bpy.data.meshes.new(name)
    n, m = mesh.n_vertices, len(mesh.faces)
    me.vertices.add(n)
    me.vertices.foreach_set("co", mesh.vertices.astype(np.float32).ravel())
    me.loops.add(3 * m)
    me.loops.foreach_set("vertex_index", mesh.faces.astype(np.int32).ravel())
    me.polygons.add(m)
    me.polygons.foreach_set("loop_start", np.arange(0, 3 * m, 3, dtype=np.int32))
    me.polygons.foreach_set("loop_total", np.full(m, 3, np.int32))
    me.update(calc_edges=True)
    me.validate(verbose=False)
    if len(me.vertices) != n or len(me.polygons) != m:
        raise RuntimeError(f"{mesh.name}: Blender changed the mesh while building it "
                           f"({n} -> {len(me.vertices)} vertices, {m} -> {len(me.polygons)} faces)")
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def data_transfer_points(mesh_A: Mesh, mesh_B: Mesh, vert_mapping: str = "POLYINTERP_NEAREST",
                         fresh_scene: bool = True) -> np.ndarray:
    """(n_B, 3) float64: for every vertex of B, the point of A's surface (A's coordinates as
    given) that Blender's Data Transfer modifier maps it to, read back through a FLOAT_COLOR
    point attribute holding A's coordinates (module docstring). Both meshes are used as
    given (no centring here). fresh_scene: start from read_homefile(use_empty=True); the
    two objects and meshes are removed afterwards either way."""
    bpy = import_bpy()
    if fresh_scene:
        bpy.ops.wm.read_homefile(use_empty=True)
    ob_A = _mesh_object(bpy, "shapecoll_dt_source", mesh_A)
    ob_B = _mesh_object(bpy, "shapecoll_dt_target", mesh_B)
    try:
        src = ob_A.data.color_attributes.new(ATTRIBUTE, "FLOAT_COLOR", "POINT")
        rgba = np.ones((mesh_A.n_vertices, 4), np.float32)
        rgba[:, :3] = mesh_A.vertices
        src.data.foreach_set("color", rgba.ravel())
        ob_B.data.color_attributes.new(ATTRIBUTE, "FLOAT_COLOR", "POINT")
        mod = ob_B.modifiers.new("DataTransfer", "DATA_TRANSFER")
        mod.object = ob_A
        mod.use_object_transform = True  # identity transforms here: a no-op
        mod.use_vert_data = True
        mod.data_types_verts = {"COLOR_VERTEX"}
        mod.vert_mapping = vert_mapping
        mod.layers_vcol_vert_select_src = "ALL"
        mod.layers_vcol_vert_select_dst = "NAME"
        mod.mix_mode = "REPLACE"
        mod.mix_factor = 1.0
        dg = bpy.context.evaluated_depsgraph_get()
        ev = ob_B.evaluated_get(dg)
        me = ev.to_mesh()
        try:
            if len(me.vertices) != mesh_B.n_vertices or ATTRIBUTE not in me.color_attributes:
                raise RuntimeError(f"Data Transfer on {mesh_B.name}: the evaluated mesh has {len(me.vertices)} "
                                   f"vertices and attributes {[a.name for a in me.color_attributes]}")
            att = me.color_attributes[ATTRIBUTE]
            out = np.empty(4 * len(att.data), np.float32)
            att.data.foreach_get("color", out)
        finally:
            ev.to_mesh_clear()
    finally:
        for ob in (ob_B, ob_A):
            me = ob.data
            bpy.data.objects.remove(ob)
            bpy.data.meshes.remove(me)
    return out.reshape(-1, 4)[:, :3].astype(np.float64)


def data_transfer_map(mesh_A: Mesh, mesh_B: Mesh, *, normalize: bool = True, source_index: int = 0,
                      target_index: int = 0, vert_mapping: str = "POLYINTERP_NEAREST") -> PointMap:
    """The Data Transfer map B -> A as a PointMap on A's faces. normalize: centre both
    meshes and scale both to unit area first (what the user does); B is otherwise used as
    given (e.g. turned)."""
    a = unit_area_centred(mesh_A) if normalize else mesh_A
    b = unit_area_centred(mesh_B) if normalize else mesh_B
    pts = data_transfer_points(a, b, vert_mapping)
    return points_to_pointmap(a, pts, source_index, target_index)


def turned_collection(col: Collection, degrees: float, centre: np.ndarray) -> Collection:
    """Every shape of col rotated by `degrees` about the vertical axis through `centre`
    (one rigid turn of the whole character)."""
    if degrees == 0:
        return col
    return Collection([turned(s, degrees, centre) for s in col.shapes], list(col.intra_maps),
                      name=f"{col.name} turned {degrees:g}")


def ours_map(case: Case, B_turned: Collection, settings=None) -> tuple[PointMap, dict]:
    """Our pipeline on (A, turned B): the deblurred map carried to case.pair, and info."""
    from core.correspondence import map_between
    from core.pipeline import run_pipeline
    from core.settings import MethodSettings

    settings = settings or MethodSettings()
    t0 = time.perf_counter()
    res = run_pipeline(case.A, B_turned, settings)
    secs = time.perf_counter() - t0
    acc = float(np.mean([tuple(p) in case.true_matches for p in res.match.matches]))
    pm = map_between(case.A, B_turned, res.correspondence, *case.pair)
    return pm, {"seconds": secs, "matching_accuracy": acc, "base_pair": list(res.correspondence.base_pair)}


def add_arguments(p) -> None:
    p.add_argument("--skip-ict", action="store_true", help="cat/lion only")
    p.add_argument("--skip-ours", action="store_true", help="only the Blender baselines")
    p.add_argument("--angles", type=float, nargs="+", default=None,
                   help="turns of the target about the vertical axis, degrees (default 0 30 90; --quick: 0 90)")
    p.add_argument("--ict-expressions", type=int, default=20, help="expressions per ICT collection (default 20)")
    p.add_argument("--geodesic-samples", type=int, default=None,
                   help=f"score the geodesic error on this many seeded vertices of B (default all; --quick "
                        f"{QUICK_GEODESIC_SAMPLES})")


def run_case(case: Case, args, out, workdir: str, angles) -> dict:
    from core.laplacian import SpectralCache

    quick = bool(getattr(args, "quick", False))
    samples = args.geodesic_samples if args.geodesic_samples is not None else (
        QUICK_GEODESIC_SAMPLES if quick else None)
    scorer = MapScorer(case, workdir, samples)
    print(f"== {case.title}: pair {case.pair}, angles {list(angles)}", file=sys.stderr, flush=True)
    a_norm = unit_area_centred(case.mesh_A)
    b_norm = unit_area_centred(case.mesh_B)
    c_B = area_centroid(case.mesh_B)
    cache = SpectralCache()
    rows, raw, all_entries = [], {}, []
    ours_ref = None
    for ang in angles:
        b_turn = turned(b_norm, ang, np.zeros(3))  # b_norm's area centroid is the origin
        entries = []
        t0 = time.perf_counter()
        pm_dt = data_transfer_map(a_norm, b_turn, normalize=False, source_index=case.pair[0],
                                  target_index=case.pair[1])
        entries.append(("Data Transfer (nearest face interpolated)", pm_dt, time.perf_counter() - t0, {}))
        t0 = time.perf_counter()
        zo = zoomout_from_map(a_norm, b_turn, pm_dt, cache=cache, source_index=case.pair[0],
                              target_index=case.pair[1])
        entries.append((f"DT + ZoomOut {zo.k_start}->{zo.k_end}", zo.pointmap, time.perf_counter() - t0, {}))
        if not args.skip_ours:
            pm, info = ours_map(case, turned_collection(case.B, ang, c_B))
            if ours_ref is None:
                ours_ref = pm
            same_tri = float(np.mean(pm.triangles == ours_ref.triangles))
            moved = float(np.max(np.linalg.norm(pm.points(case.mesh_A) - ours_ref.points(case.mesh_A), axis=1))
                          / np.sqrt(case.mesh_A.total_area()))
            info.update(same_triangle_as_first_angle=same_tri, max_move_vs_first_angle=moved)
            entries.append(("ours (matching + deblurred map)", pm, info["seconds"], info))
            print(f"   {ang:g} deg, ours: {info['seconds']:.1f} s, matching accuracy {info['matching_accuracy']:.2f}, "
                  f"same triangle as at {angles[0]:g} deg {same_tri:.3f}", file=sys.stderr, flush=True)
        all_entries += [(name, ang, pm, secs, info) for name, pm, secs, info in entries]
    scores = scorer.score_all({(name, ang): pm for name, ang, pm, _, _ in all_entries})
    order = list(dict.fromkeys(e[0] for e in all_entries))  # rows: method x angle
    for name, ang, pm, secs, info in sorted(all_entries, key=lambda e: (order.index(e[0]), e[1])):
        s = scores[(name, ang)]
        extra = ""
        if "same_triangle_as_first_angle" in info:
            extra = (f"acc {info['matching_accuracy']:.2f}, same triangle {info['same_triangle_as_first_angle']:.3f}, "
                     f"max move {info['max_move_vs_first_angle']:.2g}")
        rows.append([name, f"{ang:g}"] + score_cells(s) + [round(secs, 1), extra])
        raw[f"{name} @ {ang:g}"] = {"geodesic": s["geodesic"], "score_p2p": s["score_p2p"], "seconds": secs, **info}
        print(f"   {ang:g} deg, {name}: mean geodesic {s['geodesic']['mean']:.4f} ({secs:.1f} s)",
              file=sys.stderr, flush=True)
    note = (f"Target B turned about the vertical axis (+Y) through its area centroid; for ours every shape of "
            f"collection B is turned. Geodesic error / sqrt(area of A) on {len(scorer.rows)} of "
            f"{case.mesh_B.n_vertices} vertices of B; score_p2p = ../shared/tools/score_p2p.py (Euclidean, all "
            f"vertices). Seconds: Data Transfer incl. scene building and read-back; ZoomOut incl. eigenbases; ours "
            f"= the whole pipeline (matching + correspondence). 'same triangle' / 'max move': our map at this angle "
            f"against ours at {angles[0]:g} degrees (share of B vertices on the same triangle of A; largest "
            f"distance between the two images / sqrt(area)). {load_note()}.")
    out.table(f"blender_baseline: {case.title}",
              ["method", "turn (deg)", "mean geo", "geo < 0.05", "geo < 0.1", "score_p2p mean", "sp < 0.05",
               "sp < 0.1", "seconds", "ours vs unturned"], rows, note)
    return raw


def run(args, out) -> int:
    t0 = time.perf_counter()
    angles = tuple(args.angles) if args.angles else ((0.0, 90.0) if args.quick else DEFAULT_ANGLES)
    try:
        import_bpy()  # fail early, before any heavy work
    except BlenderMissing as exc:
        print(f"blender_baseline: skipped: {exc}", file=sys.stderr)
        return 3
    out.record("load_start", os.getloadavg())
    cases = [cat_lion_case()]
    if not (args.skip_ict or args.quick):
        cases.append(ict_case(args.ict_expressions))
    with tempfile.TemporaryDirectory(prefix="shapecoll_blender_") as workdir:
        for case in cases:
            out.record(case.key, run_case(case, args, out, workdir, angles))
    out.record("angles", list(angles))
    out.record("load_end", os.getloadavg())
    out.record("seconds", time.perf_counter() - t0)
    print(f"blender_baseline: {time.perf_counter() - t0:.1f} s; {load_note()}", flush=True)
    return 0
