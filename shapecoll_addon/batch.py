"""Headless ShapeColl run.

    blender -b scene.blend --python-exit-code 1 --python shapecoll_addon/batch.py -- \\
        --source OBJ --target OBJ [--frames 1-40:2 | --markers | --pose-markers | --shape-keys]
        [--target-frames 5-44:2] [--static [--static-method auto|rig|modal] [--rig-poses N]]
        [--uv UVMap [--uv-new NAME] [--uv-dense-map]] [--save out.blend] [--report out.json] [--k1 N --alpha A ... method settings]

--frames applies to both sides unless --target-frames is given (each side is its own
object with its own frames); --shape-keys samples every key but the basis on both sides.
With no sampling option the frame range is the scene's (frame_start..frame_end).
--static (or a side with a single sampled shape) runs the two-shape mode (issue 8): one
shape per side (the current frame, or the first of --frames), a dense map, no pose labels;
when a single shape per side puts the run in two-shape mode, one line on stderr and the
report's notes say so before the work starts. How --static maps the two characters
(issue 14), --static-method: "rig" puts both in the same --rig-poses N generated poses
(default 12) through their armatures, whose bones must correspond (rig_poses.py; the
user's scene is not touched), and runs the collection path on them; "modal" synthesizes
the collections by modal analysis (mesh only); "auto" (the default) picks rig poses when
both characters are driven by armatures whose bones correspond (and --no-rig is not
given), modal analysis otherwise; the report says which ("static_method") and why (notes).
--uv NAME carries the source's UV map NAME onto the target through the dense map, as a new
map named --uv-new NAME (refused when the target has it), or NAME when the target has no
map of that name, else NAME_shapecoll made unique as Blender does (NAME_shapecoll.001...).
The UVs go through core.texture_map's smoothed map (the dense map itself with
--uv-dense-map); the report's "uv" holds what was written, "texture_map" (smoothed,
folded_before, folded_after) and "quality" (core.texture_quality: collapsed, flipped,
stretched shares of the target's triangles and the UV stretch, the source's own beside it).
--no-rig keeps the characters' rig information (skin weights of corresponding bones, left/right
bone names) out of the core; the bone agreement is measured either way.
--report writes JSON: matches ([source frame or key, target frame or key]), alignment_error,
mode, notes, what was written where (see labels.py), bone_agreement (share of target vertices
whose dominant bone is the partner of the dominant bone of the source point they map to;
null when the two rigs' bones do not correspond or a side has no rig),
bone_agreement_baseline (the same for the nearest source vertex in rest pose, both centred
and scaled to unit height), used_rig (whether the core got rig information), bone_map_size
and bone_map (the [source bone, target bone] pairs found), static_method ("rig", "modal", or
null outside --static), n_generated_poses (0 unless rig poses), with rig poses also
rig_pose_matches_identity (whether the matching paired every generated pose with itself;
when not, the dense map is built on the known pairing: rig_pose_pairing "given"),
rig_pose_matches, rig_pose_matching_alignment_error (alignment_error is then the one of the
known pairing), pose_spread and rig_pose_generation (candidates, rejected, posed bones), time_s (seconds per stage: the core's
core.pipeline.STAGES, compute, sample, uv_transfer (with uv_prepare_wait: the part of it spent waiting
for the write-back's map-free work started beside the dense map), total); on a failure it is written too,
with "error" (the message) and "stage" (where it failed).

A run is four steps, each a function (other options plug into them):
1. validate(args, mods, context) -> Plan (batch_plan.py, with the options): every option and
   output path checked, nothing computed or written yet;
2. compute(plan, mods, context) -> Computed: sample both sides and run the core;
3. write_into_scene(plan, computed, mods, context): one transaction (transaction.py):
   stored samples and result, labels, UV map, then the .blend (--save; Blender writes it to a
   temporary file and renames it); on a failure midway all of it is rolled back; a success
   pushes one undo step;
4. save_and_report(plan, report, mods): the JSON report (--report, atomic write).
Any failure prints one line "shapecoll: error: ..." to stderr and exits with status 2; the
scene is left as it was.

Works from a checkout (this file is run as a script: the package beside it is imported)
and from the installed extension (the already-loaded bl_ext package is used).
Tests call `main(argv)` through the bpy module.
"""
from __future__ import annotations

import importlib
import importlib.util
import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass
from types import SimpleNamespace


def _package():
    """The add-on package this file belongs to (imported as needed)."""
    if __package__:
        return importlib.import_module(__package__)
    here = os.path.dirname(os.path.abspath(__file__))
    init = os.path.join(here, "__init__.py")
    for name, mod in list(sys.modules.items()):  # installed extension: bl_ext.<repo>.<id>
        f = getattr(mod, "__file__", None)
        if f and os.path.abspath(f) == init:
            return mod
    name = os.path.basename(here)
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, init, submodule_search_locations=[here])
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    spec.loader.exec_module(mod)
    return mod


if __package__:
    from .batch_plan import Plan, build_parser, validate  # noqa: F401  (batch.build_parser, batch.validate)
else:  # run as a script (blender --python batch.py): the same module of the package beside this file
    _plan = importlib.import_module(f"{_package().__name__}.batch_plan")
    Plan, build_parser, validate = _plan.Plan, _plan.build_parser, _plan.validate


def _argv_after_dashes(argv):
    if argv is None:
        argv = sys.argv
        return argv[argv.index("--") + 1:] if "--" in argv else []
    return list(argv)


def _modules(pkg) -> SimpleNamespace:
    """The add-on's modules this script uses (the package name differs between a checkout
    and the installed extension)."""
    def mod(name):
        return importlib.import_module(f"{pkg.__name__}.{name}")

    return SimpleNamespace(ops_run=mod("ops_run"), ops_sample=mod("ops_sample"), sampling=mod("sampling"), uv=mod("uv"),
                           run_report=mod("run_report"), store=mod("store"),
                           transaction=mod("transaction"), errors=mod("core.errors"),
                           outputs=mod("core.outputs"), settings=mod("core.settings"),
                           rig_pose_generator=mod("core.rig_pose_generator"), warm_workers=mod("core.warm_workers"),
                           proxy=mod("core.proxy"), proxy_prefetch=mod("core.proxy_prefetch"),
                           progress=mod("core.progress"))


@dataclass
class Computed:
    """What compute() returns: the report (JSON-able), the dense map, both samples."""

    report: dict
    pointmap: dict
    sample_a: object
    sample_b: object
    uv_prepare: object = None  # the thread of uv.prepare_in_background, or None

def compute(plan: Plan, mods, context) -> Computed:
    """Sample both sides (the frames and keys are checked there, in a second or so), check the
    UV write-back against the samples, say on stderr when the run falls into two-shape mode,
    then run the core (the long part). With --uv, once the core reports the dense map's base
    pair and starts its own search, the write-back's map-free work (core.uv_prepare) starts on
    a thread (Computed.uv_prepare; write_into_scene waits for it). The core's worker processes
    start first and import while the frames are sampled (core.warm_workers); they are closed
    when the core is done."""
    mods.warm_workers.start(solver=not plan.static)  # the certificate's cvxpy in one of them
    try:
        return _compute(plan, mods, context)
    finally:
        mods.proxy_prefetch.forget()  # a decimation started and not used (a failure, no proxies)
        mods.warm_workers.stop(wait=False)  # their exit (~0.5 s on the lead's idle timeline) beside the write-back


def _compute(plan: Plan, mods, context) -> Computed:
    ops_run = mods.ops_run
    generation = None
    if plan.static_method == "rig":
        sa, sb, t_sample, generation = ops_run.sample_rig_pair(context, plan.source, plan.target, plan.rig_poses,
                                                               plan.settings.seed, plan.uv or "")
    else:
        # the source's matching proxy decimated in a warm worker while the target is sampled (core.proxy.start_proxy)
        sa, sb, t_sample = ops_run.sample_pair(context, plan.source, plan.target, plan.source_req, plan.target_req,
                                               plan.uv or "", on_source=lambda s: mods.proxy.start_proxy(s.mesh(0)))
    if plan.uv:  # every refusal of the UV write-back that does not need the map, before the work
        mods.uv.check_transfer(context, plan.source, plan.target, plan.uv, plan.uv_new, source_sample=sa,
                               target_sample=sb)
    why = ops_run.two_shape_reason(sa, sb, plan.static)
    if why is not None and not plan.static:
        print(f"shapecoll: note: {why}", file=sys.stderr, flush=True)
        plan.notes.append(why)
    cache = ops_run.spectral_cache(context.scene.name_full, plan.settings.laplacian)
    base, prepared, packed = [], [], []

    def progress(stage, fraction):
        # the samples' records (stored by write_into_scene) packed beside the dense map's own search
        # too, not right after sampling, where the proxies keep both cores busy (store.save_sample
        # packs what was not packed by then)
        if not packed and stage in mods.progress.MAP_STAGES:
            packed.append(True)
            for sample in (sa, sb):
                mods.store.pack_in_background(sample)
        # the UV write-back's map-free work (core.uv_prepare) beside the dense map's own search,
        # which leaves a core free (the guides before it keep both busy)
        if plan.uv and base and not prepared and stage in mods.progress.MAP_STAGES:
            prepared.append(mods.uv.prepare_in_background(sa, sb, plan.uv, base[0]))

    report, pointmap = ops_run.compute(sa, sb, plan.settings, static=plan.static, cache=cache, use_rig=plan.use_rig,
                                       on_base_pair=base.append, progress=progress)
    report["notes"] = plan.notes + [n for n in report["notes"] if n not in plan.notes]
    report["time_s"]["sample"] = round(t_sample, 3)
    if generation is not None:
        report["rig_pose_generation"] = generation
    return Computed(report, pointmap, sa, sb, prepared[0] if prepared else None)


def write_into_scene(plan: Plan, c: Computed, mods, context) -> None:
    """Everything the run writes into the scene, as one transaction; one undo step on success."""
    import bpy

    ops_run, report = mods.ops_run, c.report
    with mods.transaction.SceneTransaction(context, (plan.source, plan.target)):
        ops_run.write_result(context, plan.source, plan.target, c.sample_a, c.sample_b, report, c.pointmap)
        if plan.uv:
            t0 = time.perf_counter()
            if c.uv_prepare is not None:
                c.uv_prepare.join()  # its answers are kept by content: transfer_uvs finds them
                report["time_s"]["uv_prepare_wait"] = round(time.perf_counter() - t0, 3)
            uv_report = mods.uv.transfer_uvs(context, plan.source, plan.target, plan.uv, c.pointmap,
                                             new_name=plan.uv_new, source_sample=c.sample_a,
                                             target_sample=c.sample_b, smooth_map=plan.uv_smooth)
            report["uv"] = mods.run_report.jsonable(uv_report)
            report["time_s"]["uv_transfer"] = round(time.perf_counter() - t0, 3)
            report["written"]["uv_map"] = [f'bpy.data.meshes["{o.data.name}"].uv_layers["{plan.uv_new}"]'
                                           for o in mods.sampling.character_meshes(plan.target, context.scene)]
        if plan.save:
            bpy.ops.wm.save_as_mainfile(filepath=plan.save, copy=False)
            report["written"]["blend"] = plan.save
    bpy.ops.ed.undo_push(message="ShapeColl batch run")


def save_and_report(plan: Plan, report: dict, mods) -> None:
    """The JSON report (atomic write)."""
    if plan.report:
        mods.outputs.write_json(plan.report, mods.run_report.jsonable(report))


def run(argv=None, state: dict | None = None) -> dict:
    """Parse argv (the arguments after `--`), run, return the report. Raises on failure.
    state (optional dict) receives "args", "stage" and "report" as the run goes, so that a
    caller can write the report of a failed run."""
    import bpy

    state = {} if state is None else state
    pkg = _package()
    args = build_parser().parse_args(_argv_after_dashes(argv))
    state.update(args=args, stage="validate")
    if not hasattr(bpy.types.Scene, "shapecoll"):
        pkg.register()
    mods = _modules(pkg)
    t0 = time.perf_counter()
    context = bpy.context
    plan = validate(args, mods, context)
    state.update(plan=plan, stage="compute")
    c = compute(plan, mods, context)
    state.update(stage="write", report=c.report)
    write_into_scene(plan, c, mods, context)
    c.report["time_s"]["total"] = round(time.perf_counter() - t0, 3)
    state.update(stage="report")
    save_and_report(plan, c.report, mods)
    return c.report


def error_line(exc: BaseException) -> str:
    """One line for the user: a ShapeColl error's message, or the exception's type and text."""
    from_core = any(c.__name__ == "ShapeCollError" for c in type(exc).__mro__)
    text = " ".join(str(exc).split())
    return text if from_core else f"{type(exc).__name__}: {text}"


def _failure_report(state: dict, line: str) -> None:
    """Write --report with "error" when its path was valid (plan made) or checks out now."""
    plan, args = state.get("plan"), state.get("args")
    path = plan.report if plan is not None else None
    if path is None and args is not None and args.report and state.get("stage") == "validate":
        try:
            path = _modules(_package()).outputs.check_output_file(args.report, "--report")
        except Exception:
            return
    if not path:
        return
    doc = dict(state.get("report") or {})
    if plan is not None and "notes" not in doc:
        doc["notes"] = list(plan.notes)
    doc.update(error=line, stage=state.get("stage"), status=2)
    try:
        mods = _modules(_package())
        mods.outputs.write_json(path, mods.run_report.jsonable(doc))
    except Exception:
        pass


def main(argv=None) -> int:
    """Entry point: 0 on success; on a failure prints one line and returns 2 (the scene is
    left as it was; --report gets the error)."""
    state: dict = {}
    try:
        with _quiet_warnings():
            report = run(argv, state)
    except SystemExit as exc:  # argparse (it printed its one line)
        return int(exc.code or 0)
    except Exception as exc:
        line = error_line(exc)
        print(f"shapecoll: error: {line}", file=sys.stderr)
        _failure_report(state, line)
        return 2
    print("shapecoll: " + _summary(report))
    return 0


@contextmanager
def _quiet_warnings():
    """Python warnings raised outside the core's own capture (sampling, bpy) are not printed:
    stderr carries one line per failure."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def _summary(report):
    e = report.get("alignment_error")
    pairs = ", ".join(f"{a}->{b}" for a, b in report.get("matches", [])[:20])
    a = report.get("bone_agreement")
    return (f"{report['mode']} {report['source']} -> {report['target']}: {pairs}; alignment error "
            f"{'n/a' if e is None else f'{e:.3f}'}; bone agreement {'n/a' if a is None else f'{a:.3f}'}; "
            f"{report['time_s']}")


if __name__ == "__main__":
    code = main()
    if code:
        sys.exit(code)
