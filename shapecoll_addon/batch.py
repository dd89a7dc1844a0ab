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
core.pipeline.STAGES, compute, sample, uv_transfer, total); on a failure it is written too,
with "error" (the message) and "stage" (where it failed).

A run is four steps, each a function (other options plug into them):
1. validate(args, mods, context) -> Plan: every option and output path checked, nothing
   computed or written yet;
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

import argparse
import importlib
import importlib.util
import os
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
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


BLEND = "blend"
SETTINGS = ("inner_product", "beta", "k1", "k2", "alpha", "refine", "seed", "laplacian")


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, status 2 (argparse's default prints the usage too)
        self.exit(2, f"shapecoll: error: {message} (batch.py --help lists the options)\n")


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="batch.py", description="Headless ShapeColl run (see module docstring)")
    p.add_argument("--source", required=True, help="source character object (mesh or armature)")
    p.add_argument("--target", required=True, help="target character object (mesh or armature)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--frames", help="frames to sample, e.g. 1-40:2 or 1,5,9 (both sides unless --target-frames)")
    g.add_argument("--markers", action="store_true", help="sample the frames carrying timeline markers")
    g.add_argument("--pose-markers", action="store_true", help="sample the frames of each side's pose markers")
    g.add_argument("--shape-keys", action="store_true", help="sample every shape key (but the basis) on both sides")
    p.add_argument("--target-frames", help="frames of the target when they differ from --frames")
    p.add_argument("--static", action="store_true", help="two-shape mode: one shape per side, no pose labels")
    p.add_argument("--static-method", metavar="auto|rig|modal",
                   help="with --static: rig (both characters put in the same generated poses through their "
                        "armatures), modal (modal analysis of the meshes) or auto (rig when the bones correspond; "
                        "the default)")
    p.add_argument("--rig-poses", metavar="N", type=int,
                   help="with --static and rig poses: how many poses to generate (default 12)")
    p.add_argument("--uv", metavar="UVMAP", help="transfer the source UV map of this name onto the target")
    p.add_argument("--uv-new", metavar="NAME", help="name of the UV map written on the target (default: the "
                   "--uv name, or NAME_shapecoll made unique when the target already has a map of that name)")
    p.add_argument("--uv-dense-map", action="store_true",
                   help="carry the UVs through the dense map as it is (default: through core.texture_map's smoothed map)")
    p.add_argument("--no-rig", action="store_true",
                   help="do not give the characters' skin weights and bone names to the dense map (geometry only; "
                        "the bone agreement is still reported)")
    p.add_argument("--save", metavar="OUT.blend", help="save the file here afterwards")
    p.add_argument("--report", metavar="OUT.json", help="write the run's report as JSON here (also on failure)")
    for name, typ in (("inner-product", str), ("beta", float), ("k1", int), ("k2", int), ("alpha", float),
                      ("refine", str), ("seed", int), ("laplacian", str)):
        p.add_argument(f"--{name}", type=typ, help="method setting (default: the method's)")
    return p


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
                           transaction=mod("transaction"), errors=mod("core.errors"),
                           outputs=mod("core.outputs"), settings=mod("core.settings"),
                           rig_pose_generator=mod("core.rig_pose_generator"))


@dataclass
class Plan:
    """A validated run: what to sample, the settings, where to write (absolute paths)."""

    source: object
    target: object
    source_req: dict
    target_req: dict
    settings: object  # core.settings.MethodSettings, validated
    static: bool = False
    static_method: str | None = None  # with --static: "rig" or "modal" (resolved from --static-method)
    rig_poses: int = 12         # generated poses with static_method "rig"
    use_rig: bool = True        # give rig information to the core (--no-rig: False)
    uv: str | None = None       # the source's UV map to carry over
    uv_new: str | None = None   # the name of the UV map written on the target (resolved)
    uv_smooth: bool = True      # carry the UVs through core.texture_map (--uv-dense-map: False)
    save: str | None = None
    report: str | None = None
    notes: list = field(default_factory=list)


@dataclass
class Computed:
    """What compute() returns: the report (JSON-able), the dense map, both samples."""

    report: dict
    pointmap: dict
    sample_a: object
    sample_b: object


def _settings(mods, args):
    s = mods.settings.MethodSettings()
    for name in SETTINGS:
        v = getattr(args, name)
        if v is None:
            continue
        if name == "refine" and v.lower() == "none":
            v = None
        elif name == "k2" and v == 0:
            v = None
        setattr(s, name, v)
    return s.validate()


def _frames(mods, option: str, text: str) -> list:
    try:
        return mods.sampling.parse_frames(text)
    except mods.sampling.SamplingError as exc:
        raise mods.errors.ShapeCollError(f"{option} {text!r}: {exc}") from None


def _requests(mods, args, scene, errors):
    """(source request, target request) for ops_run.sample_pair."""
    other = [f"--{n.replace('_', '-')}" for n in ("shape_keys", "markers", "pose_markers") if getattr(args, n)]
    if args.target_frames is not None and other:
        raise errors.ShapeCollError(f"--target-frames {args.target_frames!r}: only with frame sampling, "
                                    f"not with {other[0]}")
    if args.shape_keys:
        return {"mode": "SHAPE_KEYS"}, {"mode": "SHAPE_KEYS"}
    if args.markers:
        return {"mode": "MARKERS"}, {"mode": "MARKERS"}
    if args.pose_markers:
        return {"mode": "POSE_MARKERS"}, {"mode": "POSE_MARKERS"}
    if args.frames is None and args.target_frames is None and args.static:
        return {"mode": "STATIC"}, {"mode": "STATIC"}
    if args.frames is not None:
        fa = _frames(mods, "--frames", args.frames)
    else:
        fa = list(range(scene.frame_start, scene.frame_end + 1))
    fb = _frames(mods, "--target-frames", args.target_frames) if args.target_frames is not None else fa
    if args.static:
        fa, fb = fa[:1], fb[:1]
    return {"mode": "FRAMES", "frames": fa}, {"mode": "FRAMES", "frames": fb}


def _uv_names(mods, args, src, tgt, scene, errors) -> tuple:
    """(source UV map, name of the new map on the target) or (None, None)."""
    if not args.uv:
        if args.uv_new:
            raise errors.ShapeCollError(f"--uv-new {args.uv_new}: needs --uv (the source's UV map to carry over)")
        if args.uv_dense_map:
            raise errors.ShapeCollError("--uv-dense-map: needs --uv (the source's UV map to carry over)")
        return None, None
    for o in mods.sampling.character_meshes(src, scene):
        if o.data.uv_layers.get(args.uv) is None:
            have = ", ".join(repr(u.name) for u in o.data.uv_layers) or "none"
            raise errors.ShapeCollError(f"--uv {args.uv}: source mesh {o.name} has no UV map of that name "
                                        f"(it has: {have})")
    taken = {u.name for o in mods.sampling.character_meshes(tgt, scene) for u in o.data.uv_layers}
    if args.uv_new:
        if args.uv_new in taken:
            raise errors.ShapeCollError(f"--uv-new {args.uv_new}: the target {tgt.name} already has a UV map of "
                                        "that name (it is never overwritten): choose another name")
        return args.uv, args.uv_new
    if args.uv not in taken:
        return args.uv, args.uv
    return args.uv, unique_name(f"{args.uv}_shapecoll", taken)


def unique_name(base: str, taken) -> str:
    """base, or base.001, base.002... (Blender's naming) whichever is not in `taken`."""
    if base not in taken:
        return base
    n = 1
    while f"{base}.{n:03d}" in taken:
        n += 1
    return f"{base}.{n:03d}"


def validate(args, mods, context) -> Plan:
    """Every option and output path checked before any work (one ShapeCollError naming the
    option, object or file otherwise); returns the plan. Nothing is computed or written."""
    import bpy

    errors, outputs = mods.errors, mods.outputs
    report = outputs.check_output_file(args.report, "--report") if args.report is not None else None
    save = None
    if args.save is not None:
        save = outputs.check_output_file(args.save, "--save")
        if not save.lower().endswith(f".{BLEND}"):
            raise errors.ShapeCollError(f"--save {args.save}: the file name must end with .{BLEND}")
    settings = _settings(mods, args)
    objs = []
    for role, name in (("source", args.source), ("target", args.target)):
        ob = bpy.data.objects.get(name)
        if ob is None:
            raise errors.ShapeCollError(f"--{role} {name}: no object of that name in {bpy.data.filepath or 'the file'}")
        objs.append(ob)
    src, tgt = objs
    mods.ops_sample.check_sides(src, tgt, context.scene)
    req_a, req_b = _requests(mods, args, context.scene, errors)
    uv, uv_new = _uv_names(mods, args, src, tgt, context.scene, errors)
    method, n_poses, notes = _static_method(mods, args, src, tgt, context, errors)
    return Plan(src, tgt, req_a, req_b, settings, static=args.static, static_method=method, rig_poses=n_poses,
                use_rig=not args.no_rig, uv=uv, uv_new=uv_new, uv_smooth=not args.uv_dense_map, save=save,
                report=report, notes=notes)


def _static_method(mods, args, src, tgt, context, errors) -> tuple:
    """(static method "rig"/"modal" or None, number of rig poses, notes) from --static,
    --static-method, --rig-poses (checked here, before any work)."""
    gen = mods.rig_pose_generator
    default_n, lo, hi = gen.DEFAULT_POSES, gen.MIN_POSES, gen.MAX_POSES
    asked = args.static_method
    if asked is not None and asked not in mods.ops_run.STATIC_METHODS:
        raise errors.ShapeCollError(f"--static-method {asked}: use one of {', '.join(mods.ops_run.STATIC_METHODS)}")
    if not args.static:
        for flag, v in (("--static-method", asked), ("--rig-poses", args.rig_poses)):
            if v is not None:
                raise errors.ShapeCollError(f"{flag} {v}: only with --static (it says how one shape per side is mapped)")
        return None, default_n, []
    if args.rig_poses is not None:
        if asked == "modal":
            raise errors.ShapeCollError(f"--rig-poses {args.rig_poses}: only with rig poses, not --static-method modal")
        if not lo <= args.rig_poses <= hi:
            raise errors.ShapeCollError(f"--rig-poses {args.rig_poses}: use {lo} to {hi} poses (default {default_n})")
    try:
        method, why = mods.ops_run.static_method_of(context, src, tgt, asked or "auto", use_rig=not args.no_rig)
    except errors.ShapeCollError as exc:
        raise errors.ShapeCollError(f"--static-method rig: {exc}") from None
    if method == "modal" and args.rig_poses is not None:
        raise errors.ShapeCollError(f"--rig-poses {args.rig_poses}: "
                                    f"{why.replace('static method: modal analysis', 'no rig poses, modal analysis')}")
    return method, args.rig_poses or default_n, [why]


def compute(plan: Plan, mods, context) -> Computed:
    """Sample both sides (the frames and keys are checked there, in a second or so), check the
    UV write-back against the samples, say on stderr when the run falls into two-shape mode,
    then run the core (the long part)."""
    ops_run = mods.ops_run
    generation = None
    if plan.static_method == "rig":
        sa, sb, t_sample, generation = ops_run.sample_rig_pair(context, plan.source, plan.target, plan.rig_poses,
                                                               plan.settings.seed, plan.uv or "")
    else:
        sa, sb, t_sample = ops_run.sample_pair(context, plan.source, plan.target, plan.source_req, plan.target_req,
                                               plan.uv or "")
    if plan.uv:  # every refusal of the UV write-back that does not need the map, before the work
        mods.uv.check_transfer(context, plan.source, plan.target, plan.uv, plan.uv_new, source_sample=sa,
                               target_sample=sb)
    why = ops_run.two_shape_reason(sa, sb, plan.static)
    if why is not None and not plan.static:
        print(f"shapecoll: note: {why}", file=sys.stderr, flush=True)
        plan.notes.append(why)
    cache = ops_run.spectral_cache(context.scene.name_full, plan.settings.laplacian)
    report, pointmap = ops_run.compute(sa, sb, plan.settings, static=plan.static, cache=cache, use_rig=plan.use_rig)
    report["notes"] = plan.notes + [n for n in report["notes"] if n not in plan.notes]
    report["time_s"]["sample"] = round(t_sample, 3)
    if generation is not None:
        report["rig_pose_generation"] = generation
    return Computed(report, pointmap, sa, sb)


def write_into_scene(plan: Plan, c: Computed, mods, context) -> None:
    """Everything the run writes into the scene, as one transaction; one undo step on success."""
    import bpy

    ops_run, report = mods.ops_run, c.report
    with mods.transaction.SceneTransaction(context, (plan.source, plan.target)):
        ops_run.write_result(context, plan.source, plan.target, c.sample_a, c.sample_b, report, c.pointmap)
        if plan.uv:
            t0 = time.perf_counter()
            report["uv"] = _jsonable(mods.uv.transfer_uvs(context, plan.source, plan.target, plan.uv, c.pointmap,
                                                          new_name=plan.uv_new, source_sample=c.sample_a,
                                                          target_sample=c.sample_b, smooth_map=plan.uv_smooth))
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
        mods.outputs.write_json(plan.report, _jsonable(report))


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


def _jsonable(x):
    import numpy as np

    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist() if x.size <= 64 else f"array{x.shape}"
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not np.isfinite(x):
        return None  # strict JSON has no NaN
    if isinstance(x, (str, int, float, bool)) or x is None:
        return x
    return str(x)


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
        _modules(_package()).outputs.write_json(path, _jsonable(doc))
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
