"""The run operators: shapecoll.run (one step or all: sample, match & map, write labels;
modal with progress in the status bar and Esc to cancel in the UI, synchronous headless)
and shapecoll.write_labels (re-write the labels of the stored result).

What a run does lives beside this module: run_mode.py (collection, two-shape, static
method), run_compute.py (the core call, the worker thread), run_report.py (the report),
run_steps.py (sampling and the write-back on the main thread). Their public names are
importable from here too (batch, tests, benchmarks and scripts use `ops_run.<name>`).
"""
from __future__ import annotations

import bpy

from . import labels, store
from .core.errors import Cancelled, ShapeCollError
from .props import method_labels
from .run_compute import PipelineJob, compute, forget_spectral_caches, spectral_cache  # noqa: F401
from .run_mode import STATIC_METHODS, static_method_of, two_shape_reason  # noqa: F401
from .run_report import agreement_text, pointmap_of, report_of, summary  # noqa: F401
from .run_steps import run_sync, sample_pair, sample_rig_pair, write_result  # noqa: F401
from .transaction import SceneTransaction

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
        settings = props.settings.to_settings().validate(method_labels(props.settings))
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
