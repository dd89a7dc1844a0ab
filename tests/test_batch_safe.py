"""Issue 15, add-on batch script (through the bpy module): every refusal that can be decided
up front comes before any work, with one line naming the option and status 2; the scene is
unchanged after any failure (a failure midway is rolled back); --report gets the error; a
successful run is one undo step; repeated --uv runs get unique map names; frames within one
frame of an action's range are accepted; a single shape per side is said before the work."""
import json
import time

import pytest

from blender_env import bpy, scene_state

from shapecoll_addon import batch, store  # noqa: E402

SRC, TGT = "TubeA_rig", "TubeB_rig"
RUN = ["--source", SRC, "--target", TGT, "--frames", "1-6", "--target-frames", "11-16"]


def build_tubes(shift: float = 0.0):
    """Two tubes with 6 poses each (source frames 1-6, target 11-16, another order); shift
    moves every key of both actions by `shift` frames (a glTF import puts the first at 0.8)."""
    from test_addon_run import build_tubes as build

    rig_a, rig_b = build()  # a fresh scene with the add-on registered
    if shift:
        from bpy_extras.anim_utils import action_get_channelbag_for_slot

        for rig in (rig_a, rig_b):
            ad = rig.animation_data  # Blender 5 actions are slotted
            for fc in action_get_channelbag_for_slot(ad.action, ad.action_slot).fcurves:
                for kp in fc.keyframe_points:
                    kp.co.x += shift
                    kp.handle_left.x += shift
                    kp.handle_right.x += shift
    return bpy.context.scene


def full_state() -> dict:
    """scene_state() plus what a run writes that it does not cover: the values of our custom
    properties, the panel's result fields, materials, images, UV map flags."""
    st = scene_state()
    sc = bpy.context.scene
    p = sc.shapecoll
    st["values"] = {k: str(sc[k].to_dict()) for k in sc.keys() if k.startswith("shapecoll_")}
    for o in bpy.data.objects:
        st["values"].update({f"{o.name}.{k}": str(o[k]) for k in o.keys() if k.startswith("shapecoll")})
    st["panel"] = ([(i.source_label, i.target_label) for i in p.pairs], round(p.alignment_error, 6), p.mode_used,
                   round(p.bone_agreement, 6))
    st["materials"] = sorted(bpy.data.materials.keys())
    st["images"] = sorted(bpy.data.images.keys())
    st["uv_flags"] = {m.name: (m.uv_layers.active_index, [u.active_render for u in m.uv_layers],
                               [s.name if s else None for s in m.materials]) for m in bpy.data.meshes}
    return st


def refused(argv, expect, capsys, report=None):
    """batch.main(argv): status 2, one stderr line containing `expect`, the scene unchanged,
    no computation (well under the seconds a run takes). Returns the --report document."""
    before = full_state()
    t0 = time.perf_counter()
    code = batch.main(argv + (["--report", str(report)] if report else []))
    dt = time.perf_counter() - t0
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 2, (argv, err)
    assert len(err) == 1 and err[0].startswith("shapecoll: error: ") and expect in err[0], (expect, err)
    assert full_state() == before, argv
    assert dt < 1.5, f"{argv}: refused after {dt:.1f} s (should be before any work)"
    if report:
        doc = json.loads(report.read_text())
        assert doc["error"] == err[0][len("shapecoll: error: "):] and doc["status"] == 2
        return doc
    return None


@pytest.mark.parametrize("flags, expect", [
    (["--seed", "-3"], "--seed -3: must be an integer >= 0"),
    (["--beta", "2"], "--beta 2: must be in (0, 1]"),
    (["--alpha", "nan"], "--alpha nan: must be a finite number"),
    (["--k1", "0"], "--k1 0: must be an integer >= 3"),
    (["--laplacian", "bogus"], "--laplacian 'bogus': must be one of auto, mesh, pieces, point_cloud"),
    (["--refine", "bogus"], "--refine 'bogus': must be one of none, rhm"),
    (["--inner-product", "bogus"], "--inner-product 'bogus': must be one of conformal, area"),
    (["--uv-new", "Fresh"], "--uv-new Fresh: needs --uv"),
    (["--uv", "UVMap", "--uv-new", "UVMap"], "--uv-new UVMap: the target TubeB_rig already has a UV map of that name"),
    (["--uv", "NoSuch"], "--uv NoSuch: source mesh TubeA has no UV map of that name (it has: 'UVMap')"),
    (["--save", "/proc/x.blend"], "--save /proc/x.blend: cannot create files in /proc"),
    (["--save", "/nonexistent_dir/x.blend"], "--save /nonexistent_dir/x.blend: the directory /nonexistent_dir does not exist"),
    (["--save", "/tmp"], "--save /tmp: is a directory, expected a file name"),
    (["--save", "/tmp/x.txt"], "--save /tmp/x.txt: the file name must end with .blend"),
    (["--report", "/proc/r.json"], "--report /proc/r.json: cannot create files in /proc"),
    (["--report", "/nonexistent_dir/r.json"], "--report /nonexistent_dir/r.json: the directory /nonexistent_dir does not exist"),
])
def test_refused_before_any_work(capsys, flags, expect):
    build_tubes()
    refused(RUN + flags, expect, capsys)


def test_bad_frames_are_refused_with_the_option(capsys, tmp_path):
    build_tubes()
    refused(["--source", SRC, "--target", TGT, "--frames", ""], "--frames '': frame list '' is empty", capsys)
    refused(["--source", SRC, "--target", TGT, "--frames", "1-6", "--target-frames", "x"],
            "--target-frames 'x': unreadable frame list", capsys)
    refused(["--source", SRC, "--target", TGT, "--shape-keys", "--target-frames", "11-16"],
            "--target-frames '11-16': only with frame sampling, not with --shape-keys", capsys)
    doc = refused(["--source", SRC, "--target", TGT, "--frames", "1-9", "--target-frames", "11-16"],
                  'TubeA_rig: frames 8..9 (2 of 9) are outside its animation (action "TubeA_action", frames 1-6; '
                  "frames 0-7 are accepted)", capsys, report=tmp_path / "r.json")
    assert doc["stage"] == "compute"


def test_failed_run_writes_the_report_with_the_error(capsys, tmp_path):
    build_tubes()
    rep = tmp_path / "r.json"
    doc = refused(RUN + ["--k1", "0"], "--k1 0", capsys, report=rep)
    assert doc["stage"] == "validate" and "--k1 0" in doc["error"]


def test_frames_within_one_frame_of_the_range_are_accepted(capsys, tmp_path):
    """Keys at 0.8-5.8 and 10.8-15.8 (as a glTF import makes them): frames 0-6 and 10-16 are
    sampled (frame 0 holds the first key), 7 is refused and the message says the range."""
    build_tubes(shift=-0.2)
    rep = tmp_path / "r.json"
    code = batch.main(["--source", SRC, "--target", TGT, "--frames", "0-5", "--target-frames", "10-15",
                       "--report", str(rep)])
    assert code == 0, capsys.readouterr().err
    r = json.loads(rep.read_text())
    assert r["n_source_shapes"] == 6 and [m[0] for m in sorted(r["matches"])][0] == 0
    refused(["--source", SRC, "--target", TGT, "--frames", "0-7", "--target-frames", "10-15"],
            "frames 7..7 (1 of 8) are outside its animation (action \"TubeA_action\", frames 0.8-5.8; "
            "frames -0.2-6.8 are accepted)", capsys)


def test_uv_twice_gets_a_unique_name_and_one_undo_step_each(capsys, tmp_path):
    build_tubes()
    bpy.ops.ed.undo_push(message="built")
    before = full_state()
    names = []
    for k in range(2):
        rep = tmp_path / f"r{k}.json"
        assert batch.main(RUN + ["--uv", "UVMap", "--report", str(rep)]) == 0, capsys.readouterr().err
        names.append(json.loads(rep.read_text())["uv"]["uv_map"])
    assert names == ["UVMap_shapecoll", "UVMap_shapecoll.001"]
    assert [u.name for u in bpy.data.objects["TubeB"].data.uv_layers] == ["UVMap", "UVMap_shapecoll",
                                                                          "UVMap_shapecoll.001"]
    bpy.ops.ed.undo()  # the second run
    assert [u.name for u in bpy.data.objects["TubeB"].data.uv_layers] == ["UVMap", "UVMap_shapecoll"]
    bpy.ops.ed.undo()  # the first run: back to the user's last step
    assert full_state() == before


def _planned(argv):
    """validate + compute of a real run (the work done, nothing written yet)."""
    pkg = batch._package()
    mods = batch._modules(pkg)
    args = batch.build_parser().parse_args(argv)
    plan = batch.validate(args, mods, bpy.context)
    return plan, batch.compute(plan, mods, bpy.context), mods


@pytest.mark.parametrize("midway", ["uv_map_taken", "save_fails"])
def test_a_failure_midway_rolls_the_scene_back(midway):
    """Something that fails after the labels, the stored samples and result (and the UV map)
    were written: the transaction puts the scene back as it was."""
    sc = build_tubes()
    # a previous run's result and markers are in the scene: they must come back too
    assert batch.main(RUN) == 0
    before = full_state()
    assert "shapecoll_result" in sc.keys() and before["markers"] != []
    plan, computed, mods = _planned(RUN + ["--uv", "UVMap"])
    if midway == "uv_map_taken":  # decided up front normally; here it happens after the labels
        bpy.data.objects["TubeB"].data.uv_layers.new(name=plan.uv_new)
        before = full_state()
        expect = "already has a UV map named"
    else:
        plan.save = "/proc/shapecoll_x.blend"
        expect = "cannot"
    with pytest.raises(Exception) as exc:
        batch.write_into_scene(plan, computed, mods, bpy.context)
    assert expect in str(exc.value).lower() or expect in str(exc.value), str(exc.value)
    assert full_state() == before
    rep, _ = store.load_result(sc)
    assert rep["time_s"] and "uv" not in rep  # the previous run's stored result, not the failed one


NOTE = ("two-shape mode: only one shape was sampled on TubeA_rig (frame 3) and TubeB_rig (frame 11); "
        "sample at least 2 frames or shape keys on each side for pose matching")


def test_one_shape_per_side_is_said_before_the_work(capsys, tmp_path):
    """The note comes before the core starts: a run whose core refuses at its first check
    (the basis is larger than the tube) has printed it and put it in the report already."""
    build_tubes()
    rep = tmp_path / "r.json"
    code = batch.main(["--source", SRC, "--target", TGT, "--frames", "3", "--target-frames", "11",
                       "--k1", "1000", "--report", str(rep)])
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert code == 2
    assert err[0] == f"shapecoll: note: {NOTE}" and "too few for --k1 1000" in err[1] and len(err) == 2, err
    doc = json.loads(rep.read_text())
    assert doc["notes"] == [NOTE] and doc["stage"] == "compute"


def test_one_shape_per_side_runs_the_two_shape_mode(capsys, tmp_path):
    """The whole two-shape run on the tubes (the map search, no PM-SDP certificate: ~19 s at
    load 7; the modal strategy's certificate ran to its 120 s budget here)."""
    build_tubes()
    rep = tmp_path / "r.json"
    code = batch.main(["--source", SRC, "--target", TGT, "--frames", "3", "--target-frames", "11",
                       "--report", str(rep)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    assert [ln for ln in captured.err.splitlines() if ln.startswith("shapecoll: note: ")] == [f"shapecoll: note: {NOTE}"]
    r = json.loads(rep.read_text())
    assert r["mode"] == "two_shape" and r["notes"][0] == NOTE
    assert {"eigenbases", "modal", "pointmap", "compute", "sample", "total"} <= set(r["time_s"])
