"""The demo job: build the embedded characters, match their poses, transfer the texture.

    python demo/run_demo.py [--pair body|face|both] [--out out] [--samples 16] [--no-render]
    (bash scripts/demo.sh runs it inside .venv)

For each pair (default: the body pair of demo/characters.py):
1. build the scene (SlimBody -> HeavyBody: 10 poses, the target playing them in another
   order; or SourceFace -> TargetFace: 20 expression shape keys, target vertices shuffled);
2. sample both characters with the add-on's operator (shapecoll.sample);
3. run the core pipeline through the add-on (shapecoll.run: matching, dense map, labels);
4. carry the source's UV map onto the target (shapecoll.transfer_uvs, with the source's
   material assigned), so the target shows the source's texture;
5. save OUT/demo.blend (face pair: demo_face.blend), render OUT/demo.png (demo_face.png):
   source and matched target poses side by side, and write OUT/demo.json;
6. print the matched poses against the ground truth, and the dense map's bone agreement (the
   share of target vertices that land on the same bone; both characters share bone names).
A step that fails is reported (its operator's message) and the later steps are skipped; the
.blend and picture are still written. Exit status 0 when every stage ran and every matched
pose is right; 1 otherwise.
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
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="shapecoll_demo_bl_"))
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import bpy  # noqa: E402

from demo import characters  # noqa: E402


def log(msg: str) -> None:
    print(f"[demo] {msg}", flush=True)


def load_addon():
    """The add-on package, registered."""
    import shapecoll_addon

    if not hasattr(bpy.types.Scene, "shapecoll"):
        shapecoll_addon.register()
    return shapecoll_addon


def _call(name: str, **kw) -> tuple[bool, str]:
    """Run operator shapecoll.<name>; (finished?, the panel's status line or the error)."""
    try:
        res = getattr(bpy.ops.shapecoll, name)(**kw)
    except RuntimeError as exc:  # an operator's ERROR report raises in background mode
        return False, str(exc).strip()
    return "FINISHED" in res, bpy.context.scene.shapecoll.status


def _configure(props, src, tgt, mode: str, frames=None, uv_name="UVMap") -> None:
    props.source.object, props.target.object = src, tgt
    for side in (props.source, props.target):
        side.mode = mode
        if frames is not None:
            side.frame_start, side.frame_end, side.frame_step = frames[0], frames[-1], 1
    props.uv_name = uv_name


def _matched_pairs(props) -> list[list[str]]:
    return [[p.source_label, p.target_label] for p in props.pairs]


def run_pair(kind: str, out: Path, samples: int, render: bool, use_rig: bool = True) -> dict:
    """Build, sample, match, transfer, save and render one pair; returns the summary.
    use_rig=False is the panel's Use Rig off (batch.py --no-rig); its files end in _norig."""
    t0 = time.perf_counter()
    times = {}
    bpy.ops.wm.read_homefile(use_empty=True)
    stem = ("demo" if kind == "body" else "demo_face") + ("" if use_rig else "_norig")
    summary = {"pair": kind, "stages": [], "notes": []}
    if kind == "body":
        pair = characters.build_body_pair()
        truth = {str(s): str(t) for s, t in pair["matches"]}
        names = {str(f): n for f, n in zip(pair["frames"], pair["pose_names"])}
        log(f"built SlimBody ({len(pair['source'].data.vertices)} vertices) and HeavyBody "
            f"({len(pair['target'].data.vertices)} vertices), 10 poses on frames 1-10, "
            "the target playing them in another order")
    else:
        pair = characters.build_face_pair()
        truth = {k: k for k in pair["keys"]}
        names = {k: k for k in pair["keys"]}
        log(f"built SourceFace and TargetFace ({len(pair['source'].data.vertices)} vertices each, the "
            f"target's order shuffled), {len(pair['keys'])} expression shape keys")
    src, tgt = pair["source"], pair["target"]
    times["build"] = time.perf_counter() - t0
    summary["stages"].append("built")

    load_addon()
    matched = None
    props = bpy.context.scene.shapecoll
    props.use_rig = use_rig
    if kind == "body":
        _configure(props, src, tgt, "FRAMES", pair["frames"])
    else:
        _configure(props, src, tgt, "SHAPE_KEYS")
    t = time.perf_counter()
    ok, msg = _call("sample", side="source")
    if ok:  # the target is sampled without the source's UV map name (it need not have one)
        props.uv_name = ""
        ok, msg2 = _call("sample", side="target")
        props.uv_name = "UVMap"
        msg = f"{msg}; {msg2}"
    times["sample"] = time.perf_counter() - t
    if not ok:
        summary["notes"].append(f"sampling failed: {msg}")
        log(f"sampling failed: {msg}")
    else:
        summary["stages"].append("sampled")
        log(f"sampled: {msg}")
        t = time.perf_counter()
        ok, msg = _call("run", step="MATCH")
        times["match_and_map"] = time.perf_counter() - t
        log(("matched: " if ok else "matching failed: ") + msg)
        if not ok:
            summary["notes"].append(f"matching: {msg}")
        else:
            summary["stages"].append("matched")
            matched = _matched_pairs(props)
            summary["alignment_error"] = props.alignment_error
            summary["use_rig"] = bool(props.use_rig)
            for key in ("bone_agreement", "bone_agreement_baseline"):  # -1: the rigs do not correspond
                summary[key] = getattr(props, key) if getattr(props, key) >= 0 else None
            t = time.perf_counter()
            new_uv = f"UVMap_from_{src.name}"
            ok, msg = _call("transfer_uvs", uv_name="UVMap", new_name=new_uv, assign_material=True)
            times["uv_transfer"] = time.perf_counter() - t
            if ok:
                summary["stages"].append("uv_transferred")
                summary["uv_map"] = new_uv
                log(f"UVs transferred onto {tgt.name} as {new_uv!r}, the source's material assigned")
            else:
                summary["notes"].append(f"UV transfer: {msg}")
                log(f"UV transfer not done: {msg}")

    if matched is not None:
        right = sum(truth.get(a) == b for a, b in matched)
        summary["matches"] = matched
        summary["correct"] = right
        log(f"matched poses (source -> target), {right} of {len(matched)} right:")
        what = "frame" if kind == "body" else "key"
        for a, b in sorted(matched, key=lambda ab: (len(ab[0]), ab[0]) if kind == "body" else 0):
            mark = "ok" if truth.get(a) == b else f"WRONG (truth: {truth.get(a)})"
            pose = f" ({names[a]})" if kind == "body" and a in names else ""
            log(f"  source {what} {a}{pose} -> target {what} {b}   {mark}")
    summary["ground_truth"] = [[a, b] for a, b in truth.items()]

    out.mkdir(parents=True, exist_ok=True)
    blend = out / f"{stem}.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), compress=True)
    summary["blend"] = str(blend)
    if render:
        from demo.render import render_panels

        t = time.perf_counter()
        png = out / f"{stem}.png"
        render_panels(png, _panels(kind, pair), columns=2, samples=samples)
        times["render"] = time.perf_counter() - t
        summary["png"] = str(png)
    summary["time_s"] = {k: round(v, 2) for k, v in times.items()}
    summary["time_s"]["total"] = round(time.perf_counter() - t0, 2)
    with open(out / f"{stem}.json", "w") as fh:
        json.dump(summary, fh, indent=1)
    summary["json"] = str(out / f"{stem}.json")
    return summary


def _panels(kind: str, pair: dict) -> list:
    """(object, frame, setup[, view]) panels: rows of [source pose | its ground-truth target pose];
    the body pair's last row shows the T-pose from the back."""
    src, tgt = pair["source"], pair["target"]
    if kind == "body":
        rows = [pair["matches"][0], pair["matches"][4]]  # the T-pose and the wave
        s0, t0 = rows[0]
        return [p for s, t in rows for p in ((src, s, None), (tgt, t, None))] + \
            [(src, s0, None, "back"), (tgt, t0, None, "back")]

    def keyed(obj, key):
        def setup():
            for kb in obj.data.shape_keys.key_blocks[1:]:
                kb.value = 1.0 if kb.name == key else 0.0
        return setup

    keys = [pair["keys"][0], pair["keys"][6]]  # jawOpen, mouthSmile_L
    return [p for k in keys for p in ((src, 1, keyed(src, k)), (tgt, 1, keyed(tgt, k)))]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--pair", choices=("body", "face", "both"), default="body")
    ap.add_argument("--out", type=Path, default=REPO / "out")
    ap.add_argument("--samples", type=int, default=16, help="Cycles samples per pixel")
    ap.add_argument("--no-render", action="store_true", help="skip the picture")
    ap.add_argument("--no-rig", action="store_true",
                    help="keep the rigs' skin weights out of the dense map (out/demo_norig.*)")
    args = ap.parse_args(argv)
    kinds = ("body", "face") if args.pair == "both" else (args.pair,)
    results = [run_pair(k, args.out.resolve(), args.samples, not args.no_render, not args.no_rig) for k in kinds]
    ok = True
    print()
    for r in results:
        complete = "uv_transferred" in r["stages"]
        right = r.get("correct", 0) == len(r.get("matches", [None]))
        print(f"{r['pair']} pair: stages {', '.join(r['stages'])}"
              + (f"; {r['correct']}/{len(r['matches'])} poses matched right" if "matches" in r else ""))
        if r.get("bone_agreement") is not None:
            base = r.get("bone_agreement_baseline")
            print(f"  bone agreement {r['bone_agreement']:.3f} (share of target vertices on the partner of their "
                  f"source point's bone; rest-pose nearest vertex: {'n/a' if base is None else f'{base:.3f}'})")
        for n in r["notes"]:
            print(f"  note: {n}")
        print(f"  scene:   {r['blend']}")
        if "png" in r:
            print(f"  picture: {r['png']}")
        print(f"  summary: {r['json']}   (times: {r['time_s']})")
        if not complete or not right:
            ok = False  # a stage failed, or a pose matched wrong
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
