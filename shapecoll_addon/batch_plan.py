"""The options of the headless run (batch.py) and their checks: build_parser, and
validate(args, mods, context) -> Plan, every option and output path checked before any work
(`mods`: the add-on's modules, batch._modules).
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field

BLEND = "blend"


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

def _settings(mods, args):
    s = mods.settings.MethodSettings()
    for name in s.field_names():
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
