"""Bone agreement on rigged character pairs (issue 12), with and without rig information, and
checker-texture pictures of the carried UVs, front and back.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_characters.py \\
        [--pairs embedded,xbot_ybot,soldier_michelle] [--out out] [--no-render] [--samples 8] [--json FILE]
        [--uv-dense-map]

Pairs (tests/character_scenes.py): the embedded SlimBody -> HeavyBody (frames 1-10); Mixamo
X Bot -> Y Bot, 12 frames of dance1 (10-285:25); three.js Soldier -> Michelle, Soldier driven
by Michelle's dance-01 retargeted by bone name (shapecoll_addon.rig_poses), 12 frames
(10-208:18). The Mixamo pairs need ../shared/data (skipped with a message when absent).

Each pair runs through the headless entry point (shapecoll_addon/batch.py, default settings)
twice: with rig information (the default) and with --no-rig. Printed per run: bone agreement
(the report's bone_agreement: share of target vertices whose dominant bone is the partner of
the dominant bone of the source point they map to), the rest-pose nearest-vertex baseline
(bone_agreement_baseline), how many poses are matched right (the embedded pair's ground
truth; the Mixamo pairs play one clip, so a frame must match itself), the wall time, and
what a texture suffers: each batch run carries the source's render UV map (--uv), and the
report's uv quality (core.texture_quality.texture_quality) gives the shares of the
target's triangles collapsed and flipped, reading a textureless speck of the atlas (hidden:
core.texture_map.hidden_triangles), the UV stretch median and L2 relative to the
texel density of the source island read (the source's own beside it: "src"), and whether
the smoothed texture map (core.texture_map) was used; --uv-dense-map carries the UVs
through the dense map as it is instead (the "before"). Per pair also the baseline once both
rest poses face the same way (`aligned_baseline`: Soldier's rest stands turned from Michelle's). With pictures, the source gets a checker material on its UV
map, its UVs are carried onto the target (shapecoll.transfer_uvs, the source's material
assigned) and OUT/characters_<pair>.png shows source and target at the first sampled frame
(the embedded target: its matching frame), front (top row) and back (bottom row). Times are under whatever load the machine has.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="shapecoll_bench_"))
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

import bpy  # noqa: E402

import character_scenes as scenes  # noqa: E402
import shapecoll_addon as addon  # noqa: E402
from shapecoll_addon import batch, ops_run, rig, store  # noqa: E402

BUILDERS = {"embedded": scenes.embedded_pair, "xbot_ybot": scenes.xbot_ybot, "soldier_michelle": scenes.soldier_michelle}
CHECKER_UV = "checker_uv"


def _fresh():
    bpy.ops.wm.read_homefile(use_empty=True)
    if not hasattr(bpy.types.Scene, "shapecoll"):
        addon.register()


def _meshes(obj) -> list:
    from shapecoll_addon.sampling import character_meshes

    return character_meshes(obj, bpy.context.scene)


def _uv_name(obj) -> str:
    """The source's render UV map (glTF imports name the first one UVMap)."""
    for ob in _meshes(obj):
        for u in ob.data.uv_layers:
            if u.active_render:
                return u.name
    raise SystemExit(f"{obj.name}: no UV map to carry")


def checker_material(uv_name: str) -> bpy.types.Material:
    """A checker whose squares are tinted by their UV position (u red, v green), read through
    the UV map `uv_name`: a swap of left/right or front/back shows as a change of tint."""
    mat = bpy.data.materials.new("shapecoll_checker")
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True
    nt = mat.node_tree
    bsdf = next(n for n in nt.nodes if n.type == "BSDF_PRINCIPLED")
    uv = nt.nodes.new("ShaderNodeUVMap")
    uv.uv_map = uv_name
    checker = nt.nodes.new("ShaderNodeTexChecker")
    checker.inputs["Scale"].default_value = 24.0
    checker.inputs["Color1"].default_value = (1.0, 1.0, 1.0, 1.0)
    checker.inputs["Color2"].default_value = (0.15, 0.15, 0.15, 1.0)
    mix = nt.nodes.new("ShaderNodeMix")
    mix.data_type = "RGBA"
    mix.blend_type = "MULTIPLY"
    mix.inputs["Factor"].default_value = 1.0
    nt.links.new(uv.outputs["UV"], checker.inputs["Vector"])
    nt.links.new(uv.outputs["UV"], mix.inputs["A"])
    nt.links.new(checker.outputs["Color"], mix.inputs["B"])
    nt.links.new(mix.outputs["Result"], bsdf.inputs["Base Color"])
    return mat


def _dress(obj, mat) -> None:
    for ob in _meshes(obj):
        ob.data.materials.clear()
        ob.data.materials.append(mat)


def run_once(pair: dict, out: Path, rig: bool, dense_map: bool = False) -> dict:
    src, tgt = pair["source"], pair["target"]
    tag = f"{pair['name']}_{'rig' if rig else 'norig'}"
    rep = out / f"characters_{tag}.json"
    argv = ["--source", src.name, "--target", tgt.name, "--frames", pair["frames"], "--report", str(rep),
            "--uv", _uv_name(src), "--uv-new", unique_uv_name(tgt, "shapecoll_texture")]
    if not rig:
        argv.append("--no-rig")
    if dense_map:
        argv.append("--uv-dense-map")
    ops_run.forget_spectral_caches()  # both runs start cold: their times compare
    t0 = time.perf_counter()
    code = batch.main(argv)
    dt = time.perf_counter() - t0
    if code != 0:
        return {"run": tag, "failed": f"batch.py exit status {code}", "time_s": round(dt, 1)}
    r = json.loads(rep.read_text())
    truth = {str(a): str(b) for a, b in pair.get("matches", [])}  # default: both play one clip
    same = sum(truth.get(str(a), str(a)) == str(b) for a, b in r["matches"])
    uv = r.get("uv") or {}
    return {"run": tag, "bone_agreement": r["bone_agreement"], "bone_agreement_baseline": r["bone_agreement_baseline"],
            "used_rig": r["used_rig"], "bone_map_size": r["bone_map_size"], "right_matches": same,
            "n_matches": len(r["matches"]), "n_vertices": [r["n_source_vertices"], r["n_target_vertices"]],
            "texture": uv.get("quality"), "texture_map": uv.get("texture_map"),
            "uv_time_s": r["time_s"].get("uv_transfer"), "time_s": round(dt, 1), "report": str(rep)}


def unique_uv_name(obj, base: str) -> str:
    """`base`, or base.001... when a mesh of obj already has a UV map of that name."""
    taken = {u.name for ob in _meshes(obj) for u in ob.data.uv_layers}
    name, k = base, 0
    while name in taken:
        k += 1
        name = f"{base}.{k:03d}"
    return name


def aligned_baseline(pair: dict) -> dict:
    """The rest-pose baseline once the two rest poses face the same way: the source's rest
    turned about the vertical by the angle between the two rigs' left axes (core.retarget.
    character_frame of the paired bones, seen from above; Soldier's rest stands turned from
    Michelle's). The report's baseline reads the rest poses as they are, as
    ../shared/tools/bone_agreement.py does; this one is the fairer competitor."""
    import numpy as np

    from shapecoll_addon.core import retarget
    from shapecoll_addon.core.rig import rest_pose_nearest
    from shapecoll_addon.skin import deforming_armatures

    sc = bpy.context.scene
    sa, sb = store.load_sample(sc, "source"), store.load_sample(sc, "target")
    bm = rig.bone_map_of(sa, sb)
    arms = [o if o.type == "ARMATURE" else next(iter(deforming_armatures(o)), o) for o in (pair["source"], pair["target"])]
    if bm is None or not bm.corresponds or any(a.type != "ARMATURE" for a in arms) or sa.rest_positions is None:
        return {"baseline_aligned": None, "rest_turn_deg": None}
    heads = []
    for arm, names in zip(arms, ([a for a, _ in bm.pairs], [b for _, b in bm.pairs])):
        W = np.array(arm.matrix_world)
        heads.append(np.array([(W @ np.append(arm.data.bones[n].head_local, 1.0))[:3] for n in names]))
    left_a, left_b = (retarget.character_frame(h, bm.sides)[:2, 0] for h in heads)  # left axes, seen from above
    yaw = float(np.arctan2(left_a[0] * left_b[1] - left_a[1] * left_b[0], left_a @ left_b))
    c, s_ = np.cos(yaw), np.sin(yaw)
    C = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])  # the turn about the vertical only
    rest_a = sa.rest_positions.astype(float)
    rest_a = (rest_a - rest_a.mean(0)) @ C.T
    la = bm.dominant_pairs(sa.bone_weights, sa.bone_names, "a")
    lb = bm.dominant_pairs(sb.bone_weights, sb.bone_names, "b")
    nn = rest_pose_nearest(rest_a, sb.rest_positions)
    return {"baseline_aligned": float(np.mean(la[nn] == lb)), "rest_turn_deg": round(float(np.degrees(yaw)), 1)}


def render_pair(pair: dict, out: Path, samples: int, dense_map: bool = False) -> str:
    """Checker on the source, carried onto the target through the stored map; front and back."""
    from demo.render import render_panels
    from shapecoll_addon.sampling import parse_frames

    src, tgt = pair["source"], pair["target"]
    uv = _uv_name(src)
    _dress(src, checker_material(uv))
    props = bpy.context.scene.shapecoll  # the operator reads the characters from the panel's fields
    props.source.object, props.target.object = src, tgt
    res = bpy.ops.shapecoll.transfer_uvs(uv_name=uv, new_name=CHECKER_UV, assign_material=True,
                                         smooth_map=not dense_map)
    if res != {"FINISHED"}:
        raise SystemExit(f"{pair['name']}: UV transfer failed")
    a, b = _meshes(src), _meshes(tgt)
    for ob in bpy.data.objects:
        if ob.type == "MESH" and ob not in a + b:
            ob.hide_render = True
    f = parse_frames(pair["frames"])[0]
    g = dict(pair.get("matches", [])).get(f, f)  # the target's pose matching source frame f
    png = out / f"characters_{pair['name']}{'_dense_map' if dense_map else ''}.png"
    render_panels(png, [(a, f, None), (b, g, None), (a, f, None, "back"), (b, g, None, "back")], columns=2,
                  panel_size=(480, 600), samples=samples)
    return str(png)


def bench_pair(name: str, out: Path, render: bool, samples: int, dense_map: bool = False) -> dict:
    _fresh()
    try:
        t0 = time.perf_counter()
        pair = BUILDERS[name]()
        built = time.perf_counter() - t0
    except FileNotFoundError as exc:
        return {"pair": name, "skipped": str(exc)}
    res = {"pair": name, "build_s": round(built, 1), "runs": [run_once(pair, out, rig=False, dense_map=dense_map)]}
    res["runs"].insert(0, run_once(pair, out, rig=True, dense_map=dense_map))  # the stored result is the default run's
    res.update(aligned_baseline(pair))
    if render and "failed" not in res["runs"][0]:
        t0 = time.perf_counter()
        res["png"] = render_pair(pair, out, samples, dense_map)
        res["render_s"] = round(time.perf_counter() - t0, 1)
    return res


def _texture_text(run: dict) -> str:
    q, tm = run.get("texture"), run.get("texture_map")
    if not q:
        return "n/a"
    kind = "dense" if tm is None else ("smoothed" if tm["smoothed"] else "dense (smoothing folded more)")
    return (f"{100 * q['collapsed']:.2f}% {100 * q['flipped']:.2f}% (area {100 * q['flipped_area']:.1f}%) "
            f"hidden {100 * q.get('hidden', 0.0):.2f}% "
            f"{q['island_stretch_median']:.3f} / "
            f"{q['island_stretch_l2']:.2f} ({q['source_island_stretch_median']:.3f} / {q['source_island_stretch_l2']:.2f}) "
            f"[{kind}, {run['uv_time_s']} s]")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pairs", default=",".join(BUILDERS), help="comma-separated: " + ", ".join(BUILDERS))
    ap.add_argument("--out", type=Path, default=REPO / "out")
    ap.add_argument("--no-render", action="store_true")
    ap.add_argument("--samples", type=int, default=8, help="Cycles samples per pixel")
    ap.add_argument("--json", type=Path, help="also write the results here")
    ap.add_argument("--uv-dense-map", action="store_true",
                    help="carry the UVs through the dense map as it is (batch.py --uv-dense-map): the 'before'")
    args = ap.parse_args(argv)
    names = [n.strip() for n in args.pairs.split(",") if n.strip()]
    bad = [n for n in names if n not in BUILDERS]
    if bad:
        ap.error(f"unknown pair {bad[0]!r} (use {', '.join(BUILDERS)})")
    args.out.mkdir(parents=True, exist_ok=True)
    results = []
    print(f"{'pair':<18} {'run':<6} {'agreement':>9} {'baseline':>8} {'matched':>10} {'map':>4} {'time s':>7}  "
          f"texture: collapsed flipped (flipped area) hidden stretch median / L2 (src) [map, uv s]")
    for n in names:
        r = bench_pair(n, args.out.resolve(), not args.no_render, args.samples, args.uv_dense_map)
        results.append(r)
        if "skipped" in r:
            print(f"{n:<18} skipped: {r['skipped']}")
            continue
        for run in r["runs"]:
            kind = run["run"].rsplit("_", 1)[1]
            if "failed" in run:
                print(f"{n:<18} {kind:<6} failed: {run['failed']}")
                continue
            ag, bl = run["bone_agreement"], run["bone_agreement_baseline"]
            print(f"{n:<18} {kind:<6} {'n/a' if ag is None else f'{ag:.3f}':>9} {'n/a' if bl is None else f'{bl:.3f}':>8} "
                  f"{run['right_matches']:>4}/{run['n_matches']:<5} {run['bone_map_size']:>4} {run['time_s']:>7.1f}  "
                  f"{_texture_text(run)}")
        if r.get("baseline_aligned") is not None:
            print(f"{'':<18} rest poses turned {r['rest_turn_deg']} deg about the vertical; baseline with them facing "
                  f"the same way {r['baseline_aligned']:.3f}")
        if "png" in r:
            print(f"{'':<18} picture {r['png']} ({r['render_s']} s)")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
