"""Running the core pipeline on the two stored samples.

The one seam between the add-on and the core is core.pipeline: `run_pipeline` (collection
mode) and `run_two_shape` (two-shape mode) return a core.pipeline.PipelineResult, whose
fields (MatchResult, CorrespondenceResult) this module reads. The panel's operator, the
batch script and the demo all go through `compute`.

two_shape_reason(sample_a, sample_b, static) -> str | None
    why a run is in two-shape mode (issue 8: `static`, or a side with a single shape), or None.
static_method_of(context, source_obj, target_obj, asked="auto", use_rig=True) -> (method, why)
    how a static run maps the two characters (issue 14): "rig" (both put in the same
    generated rig poses, rig_poses.py, then the collection path) when their armatures'
    bones correspond, "modal" (modal-analysis two-shape mode) otherwise or when asked.
sample_rig_pair(context, source_obj, target_obj, n_poses, seed, uv_name) -> (sample_a, sample_b, seconds, info)
    both sides in the rest pose and n generated poses (samples of mode "RIG_POSES"); info:
    how the poses were generated (rig_poses.RigPoseSamples.info).
compute(sample_a, sample_b, settings, static=False, progress=None, cache=None, use_rig=True) -> (report, pointmap)
    pure numpy/core (no bpy: safe in a worker thread). `report` is JSON-able (report_of,
    plus the rig keys of rig.rig_report: bone_agreement, bone_agreement_baseline, used_rig,
    bone_map_size, bone_map; use_rig=False switches the rig information off),
    `pointmap` the dense map of the target's vertices onto the source surface
    {"triangles", "barycentric", "source_shape", "target_shape"} (indices into the samples).
sample_pair(context, source_obj, target_obj, source_req, target_req, uv_name) -> (sample_a, sample_b, seconds)
    both sides sampled (main thread; nothing stored).
write_result(context, source_obj, target_obj, sample_a, sample_b, report, pointmap, save_samples=True)
    the write-back as one transaction (transaction.SceneTransaction): samples, result, labels;
    on a failure midway everything written is rolled back.
run_sync(context, source_obj, target_obj, ...) -> (report, pointmap, sample_a, sample_b)
    the whole thing on the main thread: sample, compute, write.
PipelineJob
    a worker thread around compute() with a cancel flag (progress callbacks raise
    core.errors.Cancelled once cancelled) — what the modal operator polls from a timer.
Operators: shapecoll.run (one step or all: sample, match & map, write labels; modal with
progress in the status bar and Esc to cancel in the UI, synchronous headless) and
shapecoll.write_labels (re-write the labels of the stored result).
"""
from __future__ import annotations

import math
import threading
import time

import bpy

from . import labels, rig, rig_poses, store
from .core import pipeline
from .core.errors import Cancelled, ShapeCollError
from .core.laplacian import SpectralCache
from .core.pointmap import PointMap
from .core.settings import MethodSettings
from .transaction import SceneTransaction

_CACHES: dict = {}
PANEL_NAMES = {"inner_product": "Inner Product", "beta": "Beta", "k1": "k1", "k2": "k2", "alpha": "Alpha",
               "refine": "Refine", "seed": "Seed", "laplacian": "Laplacian"}  # settings as the panel labels them


def spectral_cache(scene_key: str, kind: str) -> SpectralCache:
    """One in-memory SpectralCache per scene and Laplacian kind: re-running after changing a
    few frames recomputes only the eigenbases of the changed shapes."""
    key = (scene_key, kind)
    if key not in _CACHES:
        if len(_CACHES) > 4:
            _CACHES.clear()
        _CACHES[key] = SpectralCache(kind)
    return _CACHES[key]


def forget_spectral_caches() -> None:
    """Drop every in-memory eigenbasis (the next run computes them again: benchmarks time cold runs)."""
    _CACHES.clear()


def two_shape_reason(sample_a, sample_b, static: bool) -> str | None:
    """Why this run is in two-shape mode (one line), or None for collection mode."""
    if static:
        return "two-shape mode (--static / Two-Shape Mode)"
    single = [f"{s.character} ({s.label_text(0)})" for s in (sample_a, sample_b) if s.n_shapes == 1]
    if single:
        return (f"two-shape mode: only one shape was sampled on {' and '.join(single)}; "
                "sample at least 2 frames or shape keys on each side for pose matching")
    return None


STATIC_METHODS = ("auto", "rig", "modal")


def static_method_of(context, source_obj, target_obj, asked: str = "auto", use_rig: bool = True) -> tuple:
    """("rig" or "modal", one line saying why) for a static run. asked "rig" raises
    ShapeCollError (the reason alone, e.g. "X is not driven by one armature") when the
    characters cannot be put in rig poses; "auto" picks
    rig poses when they can and the rig may be used (use_rig), modal analysis otherwise."""
    if asked not in STATIC_METHODS:
        raise ShapeCollError(f"static method {asked!r}: use one of {', '.join(STATIC_METHODS)}")
    if asked == "modal":
        return "modal", "static method: modal analysis (asked)"
    bm, why = rig_poses.rig_pose_support(source_obj, target_obj, context.scene)
    if asked == "rig":
        if why:
            raise ShapeCollError(why)
        return "rig", f"static method: rig poses (asked; bones correspond: {bm.reason})"
    if not use_rig:
        return "modal", "static method: modal analysis (rig information switched off)"
    if why:
        return "modal", f"static method: modal analysis ({why})"
    return "rig", f"static method: rig poses (bones correspond: {bm.reason})"


def sample_rig_pair(context, source_obj, target_obj, n_poses: int, seed: int, uv_name: str = ""):
    """(sample_a, sample_b, seconds, info): both characters in their rest pose and `n_poses`
    generated poses (rig_poses.sample_rig_poses; main thread, the scene is left as it was)."""
    from .ops_sample import check_sides

    t0 = time.perf_counter()
    check_sides(source_obj, target_obj, context.scene)
    rs = rig_poses.sample_rig_poses(context, source_obj, target_obj, n_poses, seed, uv_name)
    return rs.sample_a, rs.sample_b, time.perf_counter() - t0, rs.info


def pointmap_of(pm: PointMap) -> dict:
    """The stored form of a core PointMap (store.save_result, uv.transfer_uvs)."""
    return {"triangles": pm.triangles, "barycentric": pm.barycentric,
            "source_shape": int(pm.source_index), "target_shape": int(pm.target_index)}


def report_of(res: pipeline.PipelineResult, sample_a, sample_b, settings: MethodSettings, notes: list) -> dict:
    """The JSON-able report of a run (read from the PipelineResult's fields):

    {"mode": "collection"|"two_shape", "source", "target", "source_mode", "target_mode",
    "matches": [[source label, target label]], "match_indices": [[i, j]], "pair_distances",
    "alignment_error", "base_pair": [source label, target label] (the dense map's, = "dense_base_pair"),
    "dense_base_searched", "dense_base_scores": [[source label, target label, pose-fit residual]]
    (core.dense_base: the candidate base pairs compared), "labels_written": bool
    (whether pose labels apply), "core": {inner_product, inner_product_reason, dimension,
    optimality_gap, match_notes, distortion}, "settings", "notes": [...], "warnings": [...],
    "time_s": {stage: seconds} (core.pipeline.STAGES + "compute")}. In two-shape mode the
    matches are the two sampled shapes used (indices 0, 0) and the alignment error is the one
    of the synthesized collections."""
    m, corr = res.match, res.correspondence
    if res.mode == "two_shape":
        idx, dists = [[0, 0]], None
        base = (0, 0)
    else:
        idx = [[int(a), int(b)] for a, b in m.matches]
        dists = [float(d) for d in m.pair_distances]
        base = tuple(int(x) for x in corr.base_pair)
    return {"mode": res.mode,
            "matches": [[sample_a.labels[a], sample_b.labels[b]] for a, b in idx],
            "match_indices": idx, "pair_distances": dists,
            "alignment_error": float(m.alignment_error),
            "base_pair": [sample_a.labels[base[0]], sample_b.labels[base[1]]],
            "dense_base_pair": [sample_a.labels[base[0]], sample_b.labels[base[1]]],
            "dense_base_searched": bool(getattr(corr, "dense_base_searched", False)),
            "dense_base_scores": [[sample_a.labels[a], sample_b.labels[b], float(v)]
                                  for (a, b), v in getattr(corr, "dense_base_scores", {}).items()],
            "labels_written": res.mode == "collection",
            "core": {"inner_product": m.inner_product, "inner_product_reason": m.inner_product_reason,
                     "dimension": int(m.dimension), "optimality_gap": _finite(m.optimality_gap),
                     "match_notes": list(m.notes),
                     "distortion": _jsonish(corr.distortion)},
            "source": sample_a.character, "target": sample_b.character,
            "source_mode": sample_a.mode, "target_mode": sample_b.mode,
            "n_source_shapes": sample_a.n_shapes, "n_target_shapes": sample_b.n_shapes,
            "n_source_vertices": sample_a.n_vertices, "n_target_vertices": sample_b.n_vertices,
            "settings": settings.to_dict(), "notes": list(notes), "warnings": list(res.warnings),
            "time_s": {k: round(float(v), 3) for k, v in res.timings_s.items() if k != "total"}}


def compute(sample_a, sample_b, settings: MethodSettings, static: bool = False, progress=None,
            cache: SpectralCache | None = None, use_rig: bool = True):
    """Run the core on two samples (A = source, B = target). Returns (report, pointmap); see
    report_of and pointmap_of. Two-shape mode uses the first sampled shape of each side.

    When both characters are rigged and their bones correspond (rig.bone_map_of), the report
    gets the map's bone agreement and its rest-pose baseline, and the dense map gets their
    skin weights (rig.rig_functions, core.pipeline's rig=); use_rig=False keeps the rig
    information out of the core. used_rig is the core's word on whether the weights guided
    the map (CorrespondenceResult.used_rig; the modal two-shape mode takes no rig).

    Samples of mode "RIG_POSES" (sample_rig_pair) run the rig-poses mode: the report is a
    static one ("mode": "two_shape", no pose labels) with "static_method": "rig",
    "n_generated_poses", "rig_pose_matches_identity" (the matching paired every generated pose
    with itself), "rig_pose_pairing" ("matching", or "given": the known pairing, used when the
    matching found another), "rig_pose_matches" (the matching's pairs, by pose label) and
    "pose_spread"; other static runs say "static_method": "modal" (0 generated poses), runs
    of the collection path null."""
    t0 = time.perf_counter()
    settings.validate()
    notes = []
    bone_map = rig.bone_map_of(sample_a, sample_b)
    rig_fns = rig.rig_functions(sample_a, sample_b, bone_map) if use_rig else None
    why = two_shape_reason(sample_a, sample_b, static)
    posed = sample_a.mode == "RIG_POSES" or sample_b.mode == "RIG_POSES"
    if posed:
        if sample_a.mode != sample_b.mode or sample_a.labels != sample_b.labels:
            raise ShapeCollError(f"{sample_a.character} / {sample_b.character}: rig poses must be sampled on both "
                                 "sides together (sample again)")
        res = pipeline.run_rig_poses(sample_a.collection(), sample_b.collection(), settings, cache=cache,
                                     progress=progress, rig=rig_fns)
        notes.append(f"rig poses: {sample_a.n_shapes - 1} generated poses and the rest pose on both rigs")
        rp = res.rig_poses
        if rp.matches_identity:
            notes.append("rig poses: the matching paired every generated pose with itself")
        else:
            wrong = sum(a != b for a, b in rp.match.matches)
            e, ei = float(rp.match.alignment_error), float(rp.identity_alignment_error)
            why_not = ("the matching's search missed it" if ei <= e else "the two shape spaces disagree with it")
            notes.append(f"rig poses: the matching paired {wrong} of {len(rp.match.matches)} poses with another pose "
                         f"(alignment error {e:.3f}; the known pairing's {ei:.3f}: {why_not}); the dense map is built "
                         "on the known pairing")
        notes.append("pose labels not written: the poses are generated, not in the timeline")
    elif why is not None:
        notes.append(why)
        for s in (sample_a, sample_b):
            if s.n_shapes > 1:
                notes.append(f"{s.character}: used its first sampled shape ({s.label_text(0)}) of {s.n_shapes}")
        notes.append("pose labels not written: there is nothing to label with one shape per side")
        res = pipeline.run_two_shape(sample_a.mesh(0), sample_b.mesh(0), settings, cache=cache, progress=progress)
        if res.two_shape.forced_base:
            notes.append("two-shape mode: the rest shapes were paired by construction (the modal matching "
                         "had paired them differently)")
    else:
        res = pipeline.run_pipeline(sample_a.collection(), sample_b.collection(), settings, cache=cache,
                                    progress=progress, rig=rig_fns)
    report = report_of(res, sample_a, sample_b, settings, notes)
    report.update(static_method=None, n_generated_poses=0)
    if posed:
        rp = res.rig_poses
        report.update(mode="two_shape", labels_written=False, static_method="rig",
                      n_generated_poses=sample_a.n_shapes - 1, rig_pose_matches_identity=bool(rp.matches_identity),
                      rig_pose_pairing=rp.pairing,
                      rig_pose_matching_alignment_error=float(rp.match.alignment_error),
                      rig_pose_matches=[[sample_a.labels[a], sample_b.labels[b]] for a, b in rp.match.matches],
                      pose_spread=_jsonish(rp.spread))
    elif why is not None:
        report["static_method"] = "modal"
    pointmap = pointmap_of(res.base_map)
    used_rig = bool(res.correspondence.used_rig)
    report.update(rig.rig_report(sample_a, sample_b, pointmap, bone_map, used_rig))
    report["notes"].append(report.pop("rig_note"))
    if bone_map is not None and bone_map.corresponds and not used_rig:
        if not use_rig:
            report["notes"].append("rig information switched off (--no-rig / Use Rig): the map is from the "
                                   "geometry and the motion only; bone agreement is measured all the same")
        elif why is not None and not posed:
            report["notes"].append("the modal two-shape mode takes no rig information: bone agreement is "
                                   "measured only")
        else:
            report["notes"].append("the rigs' skin weights were given but the dense map did not use them")
    report["time_s"]["compute"] = round(time.perf_counter() - t0, 3)
    return report, pointmap


def _finite(x) -> float | None:
    """x as a float, or None when it is NaN/infinite (e.g. no certificate: JSON null)."""
    x = float(x)
    return x if math.isfinite(x) else None


def _jsonish(x):
    """Numbers, strings, and dicts/lists of them as plain JSON values (numpy scalars made floats)."""
    if isinstance(x, dict):
        return {str(k): _jsonish(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonish(v) for v in x]
    if isinstance(x, (str, bool)) or x is None:
        return x
    if isinstance(x, int) or type(x).__name__.startswith(("int", "uint")):
        return int(x)
    return float(x)


def sample_pair(context, source_obj, target_obj, source_req: dict, target_req: dict, uv_name: str = ""):
    """(sample_a, sample_b, seconds): both sides sampled as asked (main thread; nothing is
    stored, the scene is left as it was). source_req/target_req: {"mode", "frames", "keys"}
    as for ops_sample.sample_side. Raises SamplingError naming the object."""
    from .ops_sample import check_sides, sample_side

    t0 = time.perf_counter()
    check_sides(source_obj, target_obj, context.scene)
    sample_a, _ = sample_side(context, "source", source_obj, source_req["mode"], source_req.get("frames"),
                              source_req.get("keys"), uv_name, save=False)
    sample_b, _ = sample_side(context, "target", target_obj, target_req["mode"], target_req.get("frames"),
                              target_req.get("keys"), "", save=False)
    return sample_a, sample_b, time.perf_counter() - t0


def _write(context, source_obj, target_obj, sample_a, sample_b, report, pointmap, save_samples: bool) -> dict:
    scene = context.scene
    if save_samples:
        store.save_sample(scene, "source", sample_a)
        store.save_sample(scene, "target", sample_b)
    if report["mode"] == "collection":
        report["written"] = labels.write_labels(scene, source_obj, target_obj, sample_a, sample_b, report)
    else:
        report["written"] = {}
    store.save_result(scene, report, pointmap)
    props = scene.shapecoll
    props.mode_used = report["mode"]
    for key in ("bone_agreement", "bone_agreement_baseline"):
        setattr(props, key, -1.0 if report.get(key) is None else report[key])
    if report["mode"] != "collection":
        props.pairs.clear()
        props.alignment_error = report["alignment_error"]
    return report


def write_result(context, source_obj, target_obj, sample_a, sample_b, report, pointmap,
                 save_samples: bool = True) -> dict:
    """Main thread: store the samples (save_samples) and the result, write the labels
    (collection mode), all or nothing: on a failure the scene is rolled back and the error
    raised. Returns the report with "written" (what was written where, see labels.py)."""
    with SceneTransaction(context, (source_obj, target_obj)):
        return _write(context, source_obj, target_obj, sample_a, sample_b, report, pointmap, save_samples)


def run_sync(context, source_obj, target_obj, source_req: dict, target_req: dict, settings: MethodSettings,
             static: bool = False, uv_name: str = "", progress=None, write: bool = True,
             use_rig: bool = True) -> tuple:
    """Sample both sides, compute, store and write labels, all on the calling (main) thread.

    Returns (report, pointmap, sample_a, sample_b). Raises ShapeCollError; the scene is
    untouched on error (and with write=False)."""
    settings.validate()
    sample_a, sample_b, t_sample = sample_pair(context, source_obj, target_obj, source_req, target_req, uv_name)
    cache = spectral_cache(context.scene.name_full, settings.laplacian)
    report, pointmap = compute(sample_a, sample_b, settings, static=static, progress=progress, cache=cache,
                               use_rig=use_rig)
    report["time_s"]["sample"] = round(t_sample, 3)
    if write:
        write_result(context, source_obj, target_obj, sample_a, sample_b, report, pointmap)
    return report, pointmap, sample_a, sample_b


class PipelineJob:
    """compute() in a worker thread. The main thread polls `done`, reads `stage`/`fraction`,
    calls `cancel()`; afterwards `report`, `pointmap` or `error` (an exception) are set."""

    def __init__(self, sample_a, sample_b, settings, static=False, cache=None, use_rig=True):
        self.args = (sample_a, sample_b, settings)
        self.static, self.cache, self.use_rig = static, cache, use_rig
        self.stage, self.fraction = "starting", 0.0
        self.report = self.pointmap = self.error = None
        self._cancel = threading.Event()
        self._thread = threading.Thread(target=self._work, name="shapecoll-pipeline", daemon=True)

    def start(self) -> "PipelineJob":
        self._thread.start()
        return self

    def _progress(self, stage: str, fraction: float) -> None:
        if self._cancel.is_set():
            raise Cancelled("cancelled by the user")
        self.stage, self.fraction = stage, float(fraction)

    def _work(self):
        try:
            self.report, self.pointmap = compute(*self.args, static=self.static, progress=self._progress,
                                                 cache=self.cache, use_rig=self.use_rig)
        except BaseException as exc:  # handed to the main thread
            self.error = exc

    def cancel(self) -> None:
        self._cancel.set()

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()

    @property
    def done(self) -> bool:
        return not self._thread.is_alive()

    def join(self, timeout=None):
        self._thread.join(timeout)


_ACTIVE: dict = {"job": None}

STEPS = [("ALL", "All", "Sample both sides, match & map, write labels"),
         ("MATCH", "Match & Map", "Run the core on the stored samples and write labels"),
         ]


class SHAPECOLL_OT_run(bpy.types.Operator):
    """Run the ShapeColl pipeline: match the poses of the two characters and map one onto the other"""

    bl_idname = "shapecoll.run"
    bl_label = "Run ShapeColl"
    bl_options = {"REGISTER", "UNDO"}

    step: bpy.props.EnumProperty(items=STEPS, default="ALL")

    _timer = None
    _job = None

    def _prepare(self, context):
        from .ops_sample import check_sides, sample_from_props

        props = context.scene.shapecoll
        check_sides(props.source.object, props.target.object, context.scene)
        static = props.static or props.source.mode == "STATIC" or props.target.mode == "STATIC"
        settings = props.settings.to_settings().validate(PANEL_NAMES)
        method = None
        if static:
            try:
                method, _ = static_method_of(context, props.source.object, props.target.object,
                                             props.static_method.lower(), props.use_rig)
            except ShapeCollError as exc:
                raise ShapeCollError(f"Static Method Rig Poses: {exc}") from None
        if method == "rig" and self.step == "MATCH":
            got = [store.load_sample(context.scene, s) for s in ("source", "target")]
            objs = (props.source.object, props.target.object)
            if all(x is not None and x.mode == "RIG_POSES" and x.n_shapes == props.rig_poses + 1
                   and x.character == o.name for x, o in zip(got, objs)):
                self._new_samples = None
                return got[0], got[1], settings, static
        if method == "rig":  # both sides together, on the main thread (bpy), then the core in the worker
            sample_a, sample_b, _, _ = sample_rig_pair(context, props.source.object, props.target.object,
                                                       props.rig_poses, settings.seed, props.uv_name)
            self._new_samples = (sample_a, sample_b)
        elif self.step == "ALL":
            sample_a, _ = sample_from_props(context, "source", props.uv_name, save=False)
            sample_b, _ = sample_from_props(context, "target", "", save=False)
            self._new_samples = (sample_a, sample_b)
        else:
            sample_a, sample_b = store.load_sample(context.scene, "source"), store.load_sample(context.scene, "target")
            missing = [s for s, x in (("source", sample_a), ("target", sample_b)) if x is None]
            if missing:
                raise ShapeCollError(f"no stored {missing[0]} sample: press Sample first (or run All)")
            for side, x in (("source", sample_a), ("target", sample_b)):
                obj = getattr(props, side).object
                if x.character != obj.name:
                    raise ShapeCollError(f"the stored {side} sample is of {x.character}, not {obj.name}: sample again")
            self._new_samples = None
            if method == "modal" and "RIG_POSES" in (sample_a.mode, sample_b.mode):
                raise ShapeCollError("the stored samples are rig poses, the Static Method says modal: run All")
        return sample_a, sample_b, settings, static

    def _finish(self, context, report, pointmap, sample_a, sample_b) -> set:
        props = context.scene.shapecoll
        try:
            write_result(context, props.source.object, props.target.object, sample_a, sample_b, report, pointmap,
                         save_samples=self._new_samples is not None)
        except ShapeCollError as exc:
            self.report({"ERROR"}, f"{sample_a.character} -> {sample_b.character}: {exc}")
            return {"CANCELLED"}
        msg = summary(report)
        props.status = msg
        self.report({"INFO"}, msg)
        return {"FINISHED"}

    def execute(self, context):
        if _ACTIVE["job"] is not None and not _ACTIVE["job"].done:
            self.report({"ERROR"}, "ShapeColl is already running (Esc cancels it)")
            return {"CANCELLED"}
        try:
            sample_a, sample_b, settings, static = self._prepare(context)
        except ShapeCollError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        cache = spectral_cache(context.scene.name_full, settings.laplacian)
        if bpy.app.background or context.window is None:
            try:
                report, pointmap = compute(sample_a, sample_b, settings, static=static, cache=cache,
                                           use_rig=context.scene.shapecoll.use_rig)
            except ShapeCollError as exc:
                self.report({"ERROR"}, f"{sample_a.character} -> {sample_b.character}: {exc}")
                return {"CANCELLED"}
            except Exception as exc:  # a core failure: report it, leave the scene as it was
                self.report({"ERROR"}, f"{sample_a.character} -> {sample_b.character}: ShapeColl failed: "
                                       f"{type(exc).__name__}: {exc}")
                return {"CANCELLED"}
            return self._finish(context, report, pointmap, sample_a, sample_b)
        self._samples = (sample_a, sample_b)
        self._job = _ACTIVE["job"] = PipelineJob(sample_a, sample_b, settings, static, cache,
                                                 context.scene.shapecoll.use_rig).start()
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.2, window=context.window)
        wm.modal_handler_add(self)
        wm.progress_begin(0, 100)
        return {"RUNNING_MODAL"}

    def invoke(self, context, event):
        return self.execute(context)

    def _cleanup(self, context):
        wm = context.window_manager
        if self._timer is not None:
            wm.event_timer_remove(self._timer)
            self._timer = None
        wm.progress_end()
        context.workspace.status_text_set(None)

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC":
            job.cancel()
            context.workspace.status_text_set("ShapeColl: cancelling...")
            return {"RUNNING_MODAL"}
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        if not job.done:
            context.workspace.status_text_set(
                f"ShapeColl: {job.stage} {job.fraction * 100:.0f}%  (Esc to cancel)")
            context.window_manager.progress_update(int(job.fraction * 100))
            return {"PASS_THROUGH"}
        self._cleanup(context)
        _ACTIVE["job"] = None
        if job.error is not None:
            if isinstance(job.error, Cancelled):
                self.report({"WARNING"}, "ShapeColl cancelled; the scene is unchanged")
            elif isinstance(job.error, ShapeCollError):
                self.report({"ERROR"}, f"{self._samples[0].character} -> {self._samples[1].character}: {job.error}")
            else:
                self.report({"ERROR"}, f"ShapeColl failed: {type(job.error).__name__}: {job.error}")
            return {"CANCELLED"}
        return self._finish(context, job.report, job.pointmap, *self._samples)

    def cancel(self, context):
        if self._job is not None:
            self._job.cancel()
        self._cleanup(context)


def agreement_text(report: dict) -> str:
    """", bone agreement 0.695 (rest-pose nearest 0.659)" or "" when the bones do not correspond."""
    a, b = report.get("bone_agreement"), report.get("bone_agreement_baseline")
    if a is None:
        return ""
    return f", bone agreement {a:.3f}" + ("" if b is None else f" (rest-pose nearest {b:.3f})")


def summary(report: dict) -> str:
    e = report.get("alignment_error")
    es = "n/a" if e is None else f"{e:.3f}"
    if report["mode"] == "two_shape":
        return (f"two-shape map {report['source']} -> {report['target']} done (alignment error {es}"
                f"{agreement_text(report)}); no pose labels")
    return (f"{len(report['matches'])} poses matched {report['source']} -> {report['target']}, "
            f"alignment error {es}{agreement_text(report)}")


class SHAPECOLL_OT_write_labels(bpy.types.Operator):
    """Write the matched-pose labels of the stored result onto the target character again"""

    bl_idname = "shapecoll.write_labels"
    bl_label = "Write Labels"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        scene = context.scene
        got = store.load_result(scene)
        if got is None:
            self.report({"ERROR"}, "no stored ShapeColl result: run Match & Map first")
            return {"CANCELLED"}
        report, _ = got
        if report["mode"] != "collection":
            self.report({"WARNING"}, "the stored result is a two-shape map: there are no pose labels to write")
            return {"CANCELLED"}
        sample_a, sample_b = store.load_sample(scene, "source"), store.load_sample(scene, "target")
        src, tgt = bpy.data.objects.get(report["source"]), bpy.data.objects.get(report["target"])
        if src is None or tgt is None or sample_a is None or sample_b is None:
            self.report({"ERROR"}, f"the characters of the stored result ({report['source']}, {report['target']}) "
                                   "or their samples are gone")
            return {"CANCELLED"}
        with SceneTransaction(context, (src, tgt)):
            labels.write_labels(scene, src, tgt, sample_a, sample_b, report)
        self.report({"INFO"}, summary(report))
        return {"FINISHED"}


classes = (SHAPECOLL_OT_run, SHAPECOLL_OT_write_labels)
