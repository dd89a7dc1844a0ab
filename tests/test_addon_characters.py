"""End to end through the bpy module on the repo's embedded pairs (demo/characters.py):
two bodies on one 10-pose animation (target plays the poses in another order), and two ICT
faces with 10 same-name shape keys (target vertex order shuffled). Each pair is run once
(module fixture: the operator, undo pushed as in the UI), then checked."""
import json
import sys
import time

import numpy as np
import pytest

from blender_env import REPO, bone_agreement, bpy, fresh_scene, scene_state

sys.path.insert(0, str(REPO))
characters = pytest.importorskip("demo.characters")

from shapecoll_addon import labels, store  # noqa: E402


def _run_operator(tmp_path_factory, name):
    """Run shapecoll.run (all steps) on the configured scene, undo, redo, save; returns the
    scene states before / after / undone, the timing and the saved path."""
    bpy.ops.ed.undo_push(message="built")
    before = scene_state()
    t0 = time.perf_counter()
    assert bpy.ops.shapecoll.run("EXEC_DEFAULT", True, step="ALL") == {"FINISHED"}
    dt = time.perf_counter() - t0
    print(f"\n{name}: sample + match + map + write through shapecoll.run: {dt:.1f} s")
    after = scene_state()
    bpy.ops.ed.undo()
    undone = scene_state()
    bpy.ops.ed.redo()
    path = str(tmp_path_factory.mktemp(name) / f"{name}.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    return {"before": before, "after": after, "undone": undone, "path": path, "time": dt}


@pytest.fixture(scope="module")
def bodies(tmp_path_factory):
    fresh_scene()
    pair = characters.build_body_pair(texture_size=256)
    p = bpy.context.scene.shapecoll
    p.source.object, p.target.object = pair["source"], pair["target"]
    for side in (p.source, p.target):
        side.mode, side.frame_start, side.frame_end, side.frame_step = "FRAMES", 1, 10, 1
    p.uv_name = "UVMap"
    out = _run_operator(tmp_path_factory, "bodies")
    out["pair"] = {k: pair[k] for k in ("matches", "markers", "frames")}
    return out


def test_bodies_every_pose_matched(bodies):
    bpy.ops.wm.open_mainfile(filepath=bodies["path"])  # labels readable after save and reload
    doc = labels.read_matches(bpy.data.objects["HeavyBody"])
    got = sorted([p["source"], p["target"]] for p in doc["pairs"])
    assert got == sorted(bodies["pair"]["matches"])
    print(f"bodies: alignment error {doc['alignment_error']:.3f}")


def test_bodies_markers_carried_over(bodies):
    bpy.ops.wm.open_mainfile(filepath=bodies["path"])
    sc = bpy.context.scene
    truth = {a: b for a, b in bodies["pair"]["matches"]}
    want = sorted((name, truth[f]) for name, f in bodies["pair"]["markers"].items())
    assert sorted(map(tuple, json.loads(bpy.data.objects["HeavyBody"]["shapecoll_markers"]))) == \
        sorted(w for w in want if w[1] != bodies["pair"]["markers"][w[0]])
    markers = {(m.name, m.frame) for m in sc.timeline_markers}
    assert set(want) <= markers  # every source label is on its matched target frame
    assert {(n, f) for n, f in bodies["pair"]["markers"].items()} <= markers  # the user's are intact
    assert len(sc.shapecoll.pairs) == 10


def test_bodies_undo_restores(bodies):
    assert bodies["after"] != bodies["before"]
    assert bodies["undone"] == bodies["before"]


def test_bodies_result_stored(bodies):
    bpy.ops.wm.open_mainfile(filepath=bodies["path"])
    rep, pm = store.load_result(bpy.context.scene)
    assert rep["mode"] == "collection" and rep["n_source_shapes"] == rep["n_target_shapes"] == 10
    if pm is not None:
        n_b = len(bpy.data.objects["HeavyBody"].data.vertices)
        assert pm["triangles"].shape == (n_b,) and np.allclose(pm["barycentric"].sum(1), 1, atol=1e-5)


def test_bodies_dense_map_is_semantically_right(bodies):
    """Most target vertices land on the source's same dominant bone (same bone names on both
    rigs): 0.944 measured 2026-12-16 with the rig (core.bone_warp; 0.925 without it, 0.810
    --no-rig), 0.772 earlier with the motion-guided map (core.guided_map; 0.695 with
    the analogy map, 0.405 before ZoomOut read the map the standard way; an extrinsic
    nearest neighbour of the two rest poses gets 0.66)."""
    bpy.ops.wm.open_mainfile(filepath=bodies["path"])
    sc = bpy.context.scene
    _, pm = store.load_result(sc)
    assert pm is not None, "this core has no correspondence stage"
    agree = bone_agreement(store.load_sample(sc, "source"), store.load_sample(sc, "target"), pm)
    print(f"bodies (collection path): dominant-bone agreement {agree:.3f}")
    assert agree > 0.90


def test_bodies_texture_survives_the_map(bodies):
    """The source's UVs carried onto HeavyBody through the stored map (rig used), as the
    add-on writes them (uv.transfer_uvs: through core.texture_map's smoothed map), stay a
    texture: few target triangles collapse or flip, low stretch (core.texture_quality).
    Measured 2026-12-18: collapsed 0.36 %, flipped 1.44 %, stretch median 1.167, L2 2.99
    relative to the source islands' texel density (the source's own: 1.010 / 1.04); through
    the dense map as it is (smooth_map=False): 0.50 %, 2.07 %, 1.213, 4.55."""
    from shapecoll_addon.uv import transfer_uvs

    bpy.ops.wm.open_mainfile(filepath=bodies["path"])
    sc = bpy.context.scene
    report, pm = store.load_result(sc)
    sa, sb = store.load_sample(sc, "source"), store.load_sample(sc, "target")
    assert report["used_rig"] and sa.uvs is not None
    src, tgt = bpy.data.objects["SlimBody"], bpy.data.objects["HeavyBody"]
    out = {}
    for smooth in (False, True):
        out[smooth] = transfer_uvs(bpy.context, src, tgt, "UVMap", pm, new_name=f"carried_{smooth}",
                                   source_sample=sa, target_sample=sb, smooth_map=smooth)
        q = out[smooth]["quality"]
        print(f"bodies texture ({'smoothed' if smooth else 'dense'} map): collapsed {q['collapsed']:.4f} "
              f"flipped {q['flipped']:.4f} stretch median {q['island_stretch_median']:.3f} L2 "
              f"{q['island_stretch_l2']:.2f} (source {q['source_island_stretch_median']:.3f} / "
              f"{q['source_island_stretch_l2']:.2f}; one atlas scale: {q['stretch_median']:.3f} / {q['stretch_l2']:.2f})")
    q, q0 = out[True]["quality"], out[False]["quality"]
    assert out[True]["texture_map"]["smoothed"]
    assert q["collapsed"] < 0.006 and q["flipped"] < 0.02
    assert q["island_stretch_median"] < 1.2 and q["island_stretch_l2"] < 3.5
    assert q["flipped"] < q0["flipped"] and q["island_stretch_l2"] < q0["island_stretch_l2"]


@pytest.fixture(scope="module")
def faces(tmp_path_factory):
    fresh_scene()
    # 10 of the builder's 20 keys: 20 x 20 shapes take the core's PM-SDP certificate many minutes
    pair = characters.build_face_pair(n_expressions=10)
    p = bpy.context.scene.shapecoll
    p.source.object, p.target.object = pair["source"], pair["target"]
    p.source.mode = p.target.mode = "SHAPE_KEYS"
    out = _run_operator(tmp_path_factory, "faces")
    out["keys"] = list(pair["keys"])
    out["truth"] = np.asarray(pair["target_to_source_vertex"])
    return out


def test_faces_every_key_matched_and_recorded(faces):
    bpy.ops.wm.open_mainfile(filepath=faces["path"])
    tgt = bpy.data.objects["TargetFace"]
    doc = labels.read_matches(tgt)
    assert sorted((p["source"], p["target"]) for p in doc["pairs"]) == sorted((k, k) for k in faces["keys"])
    key = tgt.data.shape_keys
    assert dict(key["shapecoll_matched"]) == {k: k for k in faces["keys"]}
    assert faces["undone"] == faces["before"]
    print(f"faces: alignment error {doc['alignment_error']:.3f}")


def test_faces_dense_map_against_truth(faces):
    bpy.ops.wm.open_mainfile(filepath=faces["path"])
    rep, pm = store.load_result(bpy.context.scene)
    if pm is None:
        pytest.skip("this core has no correspondence stage yet")
    sa = store.load_sample(bpy.context.scene, "source")
    pos = sa.positions[pm["source_shape"]].astype(float)
    mapped = np.einsum("nk,nkd->nd", pm["barycentric"], pos[sa.faces[pm["triangles"]]])
    err = np.linalg.norm(mapped - pos[faces["truth"]], axis=1)
    diag = np.linalg.norm(pos.max(0) - pos.min(0))
    print(f"faces: dense map mean error {err.mean() / diag:.4f} of the bbox diagonal")
    assert np.median(err) / diag < 0.05
