"""Running the core on two samples (pure numpy/core, no bpy: safe in a worker thread).

The one seam between the add-on and the core is core.pipeline: `run_pipeline` (collection
mode), `run_two_shape` (two-shape mode) and `run_rig_poses` return a
core.pipeline.PipelineResult, whose fields run_report.py reads. The panel's operator, the
batch script and the demo all go through `compute`.

compute(sample_a, sample_b, settings, static=False, progress=None, cache=None, use_rig=True,
        on_base_pair=None) -> (report, pointmap)
    `report` is JSON-able (run_report.report_of, plus the rig keys of rig.rig_report:
    bone_agreement, bone_agreement_baseline, used_rig, bone_map_size, bone_map;
    use_rig=False switches the rig information off), `pointmap` the dense map of the
    target's vertices onto the source surface {"triangles", "barycentric", "source_shape",
    "target_shape"} (indices into the samples).
spectral_cache(scene_key, kind) / forget_spectral_caches()
    the in-memory eigenbases kept between runs.
PipelineJob
    a worker thread around compute() with a cancel flag (progress callbacks raise
    core.errors.Cancelled once cancelled) — what the modal operator polls from a timer.
"""
from __future__ import annotations

import threading
import time

from . import rig
from .core import pipeline
from .core.errors import Cancelled, ShapeCollError
from .core.laplacian import SpectralCache
from .core.settings import MethodSettings
from .run_mode import two_shape_reason
from .run_report import jsonable, pointmap_of, report_of

_CACHES: dict = {}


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

def compute(sample_a, sample_b, settings: MethodSettings, static: bool = False, progress=None,
            cache: SpectralCache | None = None, use_rig: bool = True, on_base_pair=None):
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
    of the collection path null.

    on_base_pair((i, j)): called once the shapes the dense map is built between are known
    (core.pipeline.run_pipeline's, before the map is built for large characters; (0, 0) in
    two-shape mode, before the work; not called in the rig-poses mode), with the indices of
    the samples' shapes: what the batch starts the UV write-back's map-free work with."""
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
        if on_base_pair is not None:
            on_base_pair((0, 0))
        res = pipeline.run_two_shape(sample_a.mesh(0), sample_b.mesh(0), settings, cache=cache, progress=progress)
        if res.two_shape.forced_base:
            notes.append("two-shape mode: the rest shapes were paired by construction (the modal matching "
                         "had paired them differently)")
    else:
        res = pipeline.run_pipeline(sample_a.collection(), sample_b.collection(), settings, cache=cache,
                                    progress=progress, rig=rig_fns, on_base_pair=on_base_pair)
    report = report_of(res, sample_a, sample_b, settings, notes)
    report.update(static_method=None, n_generated_poses=0)
    if posed:
        rp = res.rig_poses
        report.update(mode="two_shape", labels_written=False, static_method="rig",
                      n_generated_poses=sample_a.n_shapes - 1, rig_pose_matches_identity=bool(rp.matches_identity),
                      rig_pose_pairing=rp.pairing,
                      rig_pose_matching_alignment_error=float(rp.match.alignment_error),
                      rig_pose_matches=[[sample_a.labels[a], sample_b.labels[b]] for a, b in rp.match.matches],
                      pose_spread=jsonable(rp.spread, strict=False))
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
