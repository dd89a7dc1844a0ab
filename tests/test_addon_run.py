"""Add-on through the bpy module: run the pipeline, write labels, undo, save/reload, batch (synthetic)."""
import json
import runpy
import sys
import time

import pytest

from blender_env import REPO, bending_tube, bpy, fresh_scene, scene_state, shape_key_blob, tube_poses

from shapecoll_addon import batch, labels, ops_run, ops_sample, store  # noqa: E402
from shapecoll_addon.core.errors import Cancelled  # noqa: E402
from shapecoll_addon.core.pipeline import STAGES  # noqa: E402

ORDER = [2, 0, 5, 1, 4, 3]  # target frame 11 + j shows source pose ORDER[j]
TRUTH = {1 + ORDER[j]: 11 + j for j in range(6)}  # source frame -> target frame


def build_tubes():
    sc = fresh_scene()
    poses = tube_poses(6)
    rig_a, _ = bending_tube("TubeA", poses=poses)
    rig_b, _ = bending_tube("TubeB", radius=0.4, rings=30, segments=12, offset=(2, 0, 0), start=11,
                            poses=[poses[i] for i in ORDER])
    sc.timeline_markers.new("jump", frame=3)      # source frame 3 -> target TRUTH[3]
    sc.timeline_markers.new("user", frame=12)     # someone else's marker: must survive
    p = sc.shapecoll
    p.source.object, p.target.object = rig_a, rig_b
    p.source.frame_start, p.source.frame_end = 1, 6
    p.target.frame_start, p.target.frame_end = 11, 16
    return rig_a, rig_b


@pytest.fixture(scope="module")
def ran(tmp_path_factory):
    """Build, push an undo step, run the whole pipeline once through the operator, save."""
    build_tubes()
    bpy.ops.ed.undo_push(message="built")
    before = scene_state()
    t0 = time.perf_counter()
    assert bpy.ops.shapecoll.run("EXEC_DEFAULT", True, step="ALL") == {"FINISHED"}
    print(f"tube pair run: {time.perf_counter() - t0:.1f} s")
    after = scene_state()
    bpy.ops.ed.undo()
    undone = scene_state()
    bpy.ops.ed.redo()
    redone = scene_state()
    path = str(tmp_path_factory.mktemp("run") / "tubes.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return {"before": before, "after": after, "undone": undone, "redone": redone, "path": path}


def test_every_pose_matched_and_labels_written(ran):
    bpy.ops.wm.open_mainfile(filepath=ran["path"])
    sc = bpy.context.scene
    doc = labels.read_matches(bpy.data.objects["TubeB_rig"])
    got = {p["source"]: p["target"] for p in doc["pairs"]}
    assert got == TRUTH
    assert doc["target_mode"] == "FRAMES" and 0 <= doc["alignment_error"] < 0.5
    assert doc["confidence"] == pytest.approx(1 - doc["alignment_error"])
    jump = [p for p in doc["pairs"] if p["source"] == 3][0]
    assert jump["labels"] == ["jump"]
    markers = sorted((m.name, m.frame) for m in sc.timeline_markers)
    assert markers == sorted([("jump", 3), ("user", 12), ("jump", TRUTH[3])])
    assert json.loads(bpy.data.objects["TubeB_rig"]["shapecoll_markers"]) == [["jump", TRUTH[3]]]
    # the panel's list, the stored result
    pairs = {(p.source_label, p.target_label) for p in sc.shapecoll.pairs}
    assert pairs == {(str(a), str(b)) for a, b in TRUTH.items()}
    rep, pm = store.load_result(sc)
    assert rep["mode"] == "collection" and sorted(map(tuple, rep["matches"])) == sorted(TRUTH.items())
    if pm is not None:  # the core's correspondence stage
        assert len(pm["triangles"]) == len(bpy.data.objects["TubeB"].data.vertices)


def test_undo_restores_the_scene(ran):
    assert ran["after"] != ran["before"]
    assert ran["undone"] == ran["before"]  # bpy.ops.ed.undo() after the whole run
    assert ran["redone"] == ran["after"]
    # write-back alone (from the stored result of the module run) is undoable as well
    bpy.ops.wm.open_mainfile(filepath=ran["path"])
    sc = bpy.context.scene
    del bpy.data.objects["TubeB_rig"]["shapecoll_matches"]
    bpy.ops.ed.undo_push(message="cleared")
    before = scene_state()
    assert bpy.ops.shapecoll.write_labels("EXEC_DEFAULT", True) == {"FINISHED"}
    assert "shapecoll_matches" in bpy.data.objects["TubeB_rig"]
    bpy.ops.ed.undo()
    assert scene_state() == before and "shapecoll_matches" not in bpy.data.objects["TubeB_rig"]


def test_rewrite_does_not_duplicate_or_touch_user_markers(ran):
    bpy.ops.wm.open_mainfile(filepath=ran["path"])
    sc = bpy.context.scene
    first = sorted((m.name, m.frame) for m in sc.timeline_markers)
    for _ in range(2):
        assert bpy.ops.shapecoll.write_labels() == {"FINISHED"}
    assert sorted((m.name, m.frame) for m in sc.timeline_markers) == first


def test_jump_operator(ran):
    bpy.ops.wm.open_mainfile(filepath=ran["path"])
    assert bpy.ops.shapecoll.jump(side="target", label=str(TRUTH[5])) == {"FINISHED"}
    assert bpy.context.scene.frame_current == TRUTH[5]


def test_batch_main_report(tmp_path):
    build_tubes()
    path = str(tmp_path / "in.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    out, rep = str(tmp_path / "out.blend"), str(tmp_path / "r.json")
    code = batch.main(["--source", "TubeA_rig", "--target", "TubeB_rig", "--frames", "1-6", "--target-frames",
                       "11-16", "--uv", "UVMap", "--save", out, "--report", rep])
    assert code == 0
    r = json.load(open(rep))
    assert sorted(map(tuple, r["matches"])) == sorted(TRUTH.items())
    assert r["mode"] == "collection" and r["alignment_error"] < 0.5
    # the core's per-stage times, by name, besides the add-on's own
    assert set(STAGES) | {"compute", "sample", "uv_transfer", "total"} <= set(r["time_s"]), r["time_s"]
    assert all(v >= 0 for v in r["time_s"].values())
    assert r["core"]["inner_product"] in ("area", "conformal", "extrinsic") and r["warnings"] == []
    assert r["uv"]["uv_map"] == "UVMap_shapecoll"
    # three bones b0..b2 on each tube: too few to call the rigs corresponding (core.bone_map)
    assert r["bone_map_size"] == 3 and r["bone_agreement"] is None and r["bone_agreement_baseline"] is None
    assert r["used_rig"] is False and any("do not correspond" in n for n in r["notes"])
    assert r["written"]["object_property"] == 'bpy.data.objects["TubeB_rig"]["shapecoll_matches"]'
    assert r["written"]["markers"] == [["jump", TRUTH[3]]] and r["written"]["blend"] == out
    bpy.ops.wm.open_mainfile(filepath=out)
    assert labels.read_matches(bpy.data.objects["TubeB_rig"])["alignment_error"] == pytest.approx(r["alignment_error"])


def test_batch_failures_exit_nonzero_scene_unchanged(tmp_path, capsys):
    build_tubes()
    before = scene_state()
    cases = [
        (["--source", "TubeA_rig", "--target", "Nope"], "--target Nope: no object of that name"),
        (["--source", "TubeA_rig", "--target", "TubeA_rig", "--frames", "1-6"], "same object is both"),
        (["--source", "TubeA_rig", "--target", "TubeB_rig", "--frames", "1-60"], "outside its animation"),
        (["--source", "TubeA_rig", "--target", "TubeB_rig", "--frames", "1-6", "--uv", "NoSuchUV"],
         "no UV map"),
        (["--source", "TubeA_rig", "--target", "TubeB_rig", "--shape-keys"], "pick the mesh itself"),
        (["--source", "TubeA_rig"], ""),  # argparse: --target is required
    ]
    for argv, expect in cases:
        code = batch.main(argv)
        err = capsys.readouterr().err
        assert code != 0, argv
        assert expect in err, (argv, err)
        assert scene_state() == before, argv


def test_batch_as_script_via_runpy(tmp_path, monkeypatch, capsys):
    """As Blender runs it: `--python shapecoll_addon/batch.py -- ...` (sys.argv after `--`)."""
    build_tubes()
    rep = str(tmp_path / "r.json")
    script = str(REPO / "shapecoll_addon" / "batch.py")
    monkeypatch.setattr(sys, "argv", ["blender", "-b", "--python", script, "--", "--source", "TubeA_rig",
                                      "--target", "TubeB_rig", "--frames", "1-6", "--target-frames", "11-16",
                                      "--report", rep])
    runpy.run_path(script, run_name="__main__")  # success: no SystemExit
    assert sorted(map(tuple, json.load(open(rep))["matches"])) == sorted(TRUTH.items())
    monkeypatch.setattr(sys, "argv", ["blender", "--", "--source", "TubeA_rig", "--target", "Missing"])
    with pytest.raises(SystemExit) as exc:
        runpy.run_path(script, run_name="__main__")
    assert exc.value.code != 0 and "Missing" in capsys.readouterr().err


def test_pipeline_job_cancel(tubes_samples=None):
    rig_a, rig_b = build_tubes()
    a, _ = ops_sample.sample_side(bpy.context, "source", rig_a, "FRAMES", [1, 2, 3, 4, 5, 6], save=False)
    b, _ = ops_sample.sample_side(bpy.context, "target", rig_b, "FRAMES", [11, 12, 13, 14, 15, 16], save=False)
    from shapecoll_addon.core.settings import MethodSettings
    job = ops_run.PipelineJob(a, b, MethodSettings())
    job.cancel()
    job.start().join(120)
    assert job.done and isinstance(job.error, Cancelled) and job.report is None
    job = ops_run.PipelineJob(a, b, MethodSettings()).start()
    seen = set()
    while not job.done:  # the main thread polls as the modal timer does
        seen.add(job.stage)
        time.sleep(0.05)
    assert job.error is None, job.error
    assert sorted(map(tuple, job.report["matches"])) == sorted(TRUTH.items())


def test_shape_keys_both_sides_key_labels():
    fresh_scene()
    keys = ["smile", "frown", "puff", "blink", "sneer"]
    src = shape_key_blob("FaceA", keys=keys)
    tgt = shape_key_blob("FaceB", radius=0.35, rings=26, segments=11, keys=keys)
    r, _, _, _ = ops_run.run_sync(bpy.context, src, tgt, {"mode": "SHAPE_KEYS"}, {"mode": "SHAPE_KEYS"},
                                  bpy.context.scene.shapecoll.settings.to_settings())
    assert sorted(map(tuple, r["matches"])) == [(k, k) for k in sorted(keys)]
    key = tgt.data.shape_keys
    assert dict(key["shapecoll_matched"]) == {k: k for k in keys}
    assert dict(key["shapecoll_labels"])["smile"] == "smile"
    assert r["written"]["key_properties"][0] == f'bpy.data.shape_keys["{key.name}"]["shapecoll_matched"]'



def test_report_reads_the_core_result_fields_directly():
    """report_of reads the PipelineResult's fields (no getattr defaults): the dense-base keys
    are the CorrespondenceResult's, and a result missing one fails loudly."""
    import dataclasses
    from types import SimpleNamespace

    from shapecoll_addon.core import pipeline
    from shapecoll_addon.core.settings import MethodSettings

    fresh_scene()
    keys = ["smile", "frown", "puff", "blink", "sneer"]
    src = shape_key_blob("FaceA", keys=keys)
    tgt = shape_key_blob("FaceB", radius=0.35, rings=26, segments=11, keys=keys)
    a, b, _ = ops_run.sample_pair(bpy.context, src, tgt, {"mode": "SHAPE_KEYS"}, {"mode": "SHAPE_KEYS"})
    settings = MethodSettings()
    res = pipeline.run_pipeline(a.collection(), b.collection(), settings)
    rep = ops_run.report_of(res, a, b, settings, [])
    corr = res.correspondence
    assert rep["dense_base_searched"] is bool(corr.dense_base_searched)
    assert [(s, t) for s, t, _ in rep["dense_base_scores"]] == [(a.labels[i], b.labels[j])
                                                               for i, j in corr.dense_base_scores]
    assert len(rep["dense_base_scores"]) >= 1
    stripped = SimpleNamespace(**{k: v for k, v in vars(corr).items() if k != "dense_base_scores"})
    with pytest.raises(AttributeError, match="dense_base_scores"):
        ops_run.report_of(dataclasses.replace(res, correspondence=stripped), a, b, settings, [])

def test_match_step_from_stored_samples_after_reload(ran):
    """Match & Map alone runs on the samples stored in the .blend (no re-sampling)."""
    bpy.ops.wm.open_mainfile(filepath=ran["path"])
    tgt = bpy.data.objects["TubeB_rig"]
    del tgt["shapecoll_matches"]
    assert bpy.ops.shapecoll.run(step="MATCH") == {"FINISHED"}
    got = {p["source"]: p["target"] for p in labels.read_matches(tgt)["pairs"]}
    assert got == TRUTH


def test_key_labels_travel_to_frames_as_markers():
    """Source shape keys -> target frames: each key name becomes a marker on its matched frame
    (write_labels alone, on a hand-made report)."""
    fresh_scene()
    src = shape_key_blob("KeysA", keys=["smile", "frown"])
    rig_b, _ = bending_tube("Anim", n_poses=2)
    sa, _ = ops_sample.sample_side(bpy.context, "source", src, "SHAPE_KEYS", save=False)
    sb, _ = ops_sample.sample_side(bpy.context, "target", rig_b, "FRAMES", [1, 2], save=False)
    bpy.context.scene.timeline_markers.new("smile", frame=1)  # already there: not duplicated
    report = {"match_indices": [[0, 1], [1, 0]], "alignment_error": 0.2, "pair_distances": [0.1, 0.3]}
    written = labels.write_labels(bpy.context.scene, src, rig_b, sa, sb, report)
    assert written["markers"] == [["frown", 1], ["smile", 2]]
    doc = labels.read_matches(rig_b)
    assert [(p["target"], p["source"], p["labels"]) for p in doc["pairs"]] == [(1, "frown", ["frown"]),
                                                                               (2, "smile", ["smile"])]
    assert doc["confidence"] == pytest.approx(0.8)
    assert sorted((m.name, m.frame) for m in bpy.context.scene.timeline_markers) == \
        [("frown", 1), ("smile", 1), ("smile", 2)]
