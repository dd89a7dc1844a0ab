"""The embedded default scenes (demo/characters.py), built through the bpy module."""
import os
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="shapecoll_bl_"))
bpy = pytest.importorskip("bpy")

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from demo import characters  # noqa: E402


@pytest.fixture
def empty_scene():
    bpy.ops.wm.read_homefile(use_empty=True)
    yield bpy.context.scene
    bpy.ops.wm.read_homefile(use_empty=True)


def _edges(me) -> np.ndarray:
    e = np.empty(len(me.edges) * 2, np.int64)
    me.edges.foreach_get("vertices", e)
    return e.reshape(-1, 2)


def _n_components(me) -> int:
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    e, n = _edges(me), len(me.vertices)
    return connected_components(sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n)),
                                directed=False)[0]


def _faces_per_edge(me) -> np.ndarray:
    """(n_edges,) number of polygons using each edge."""
    edge_of_loop = np.empty(len(me.loops), np.int64)
    me.loops.foreach_get("edge_index", edge_of_loop)
    return np.bincount(edge_of_loop, minlength=len(me.edges))


def _evaluated(obj, frame) -> np.ndarray:
    bpy.context.scene.frame_set(frame)
    ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
    me = ev.to_mesh()
    co = np.empty(len(me.vertices) * 3)
    me.vertices.foreach_get("co", co)
    ev.to_mesh_clear()
    return co.reshape(-1, 3)


def _pose_rotations(arm) -> dict:
    """bone name -> (3, 3) rotation of the posed bone relative to its rest orientation (armature space)."""
    return {pb.name: np.array(pb.matrix.to_3x3().normalized()) @ np.array(pb.bone.matrix_local.to_3x3()).T
            for pb in arm.pose.bones}


def test_body_pair_is_two_closed_connected_skinned_characters(empty_scene):
    pair = characters.build_body_pair()
    src, tgt = pair["source"], pair["target"]
    assert (src.name, tgt.name) == ("SlimBody", "HeavyBody")
    for obj, arm in ((src, pair["source_armature"]), (tgt, pair["target_armature"])):
        me = obj.data
        assert 2000 <= len(me.vertices) <= 8000, (obj.name, len(me.vertices))
        assert _n_components(me) == 1, obj.name
        fpe = _faces_per_edge(me)
        assert (fpe == 2).all(), f"{obj.name}: not closed, edge-face counts {np.bincount(fpe)}"
        # a sphere-like closed surface: Euler characteristic 2
        assert len(me.vertices) - len(me.edges) + len(me.polygons) == 2, obj.name
        assert arm.type == "ARMATURE" and obj.parent == arm
        assert [m.type for m in obj.modifiers] == ["ARMATURE"] and obj.modifiers[0].object == arm
        assert sorted(vg.name for vg in obj.vertex_groups) == sorted(characters.BONE_NAMES)
        assert arm.animation_data.action is not None
        assert "UVMap" in me.uv_layers
    assert [b.name for b in pair["source_armature"].data.bones] == [b.name for b in pair["target_armature"].data.bones]
    assert pair["frames"] == list(range(1, 11))
    # different proportions: the heavy body is wider and shorter (both in the T-pose)
    s_frame, t_frame = pair["matches"][0]
    vs, vt = _evaluated(src, s_frame), _evaluated(tgt, t_frame)
    assert np.ptp(vt[:, 2]) < np.ptp(vs[:, 2])
    assert np.ptp(vt[:, 1]) > 1.5 * np.ptp(vs[:, 1])


def test_body_pair_poses_are_distinct_and_ground_truth_holds(empty_scene):
    pair = characters.build_body_pair()
    height = 1.9
    for obj in (pair["source"], pair["target"]):
        frames = [_evaluated(obj, f) for f in pair["frames"]]
        rms = np.array([[np.sqrt(((a - b) ** 2).sum(1).mean()) for b in frames] for a in frames])
        off = rms[~np.eye(len(frames), dtype=bool)]
        assert off.min() > 0.03 * height, f"{obj.name}: two frames have nearly the same pose ({off.min():.3f} m)"
    # the target plays the same poses in another order: matched frames have the same bone rotations
    matches = pair["matches"]
    assert sorted(s for s, _ in matches) == pair["frames"] and sorted(t for _, t in matches) == pair["frames"]
    assert any(s != t for s, t in matches), "the target must not play the poses in the source's order"
    scene = bpy.context.scene
    for s, t in matches:
        scene.frame_set(s)
        rs = _pose_rotations(pair["source_armature"])
        scene.frame_set(t)
        rt = _pose_rotations(pair["target_armature"])
        for name in characters.BONE_NAMES:
            np.testing.assert_allclose(rs[name], rt[name], atol=1e-4, err_msg=f"{name} at {s}->{t}")
    # markers on source frames
    markers = {m.name: m.frame for m in scene.timeline_markers}
    assert markers == pair["markers"] and {"jump", "crouch"} <= set(markers)
    assert characters.POSE_NAMES[markers["jump"] - 1] == "jump"


def test_body_pair_materials_and_save_reload(empty_scene, tmp_path):
    pair = characters.build_body_pair(texture_size=256)
    src, tgt = pair["source"], pair["target"]
    mat = src.data.materials[0]
    images = [n.image for n in mat.node_tree.nodes if n.type == "TEX_IMAGE"]
    assert len(images) == 1 and images[0].packed_file is not None and images[0].size[:] == (256, 256)
    px = np.empty(256 * 256 * 4, np.float32)
    images[0].pixels.foreach_get(px)
    rgb = px.reshape(-1, 4)[:, :3]
    assert len(np.unique(np.round(rgb, 2), axis=0)) > 20, "the texture should be colourful"
    assert not any(n.type == "TEX_IMAGE" for n in tgt.data.materials[0].node_tree.nodes)
    # the two UV maps are different layouts (smart project vs cube projection)
    uv_s = np.empty(len(src.data.loops) * 2)
    src.data.uv_layers["UVMap"].data.foreach_get("uv", uv_s)
    assert uv_s.min() >= -1e-6 and uv_s.max() <= 1 + 1e-6
    path = tmp_path / "bodies.blend"
    v_before = _evaluated(tgt, 4)
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    tgt2 = bpy.data.objects["HeavyBody"]
    np.testing.assert_allclose(_evaluated(tgt2, 4), v_before, atol=1e-6)
    assert bpy.data.images["SlimBody_texture"].packed_file is not None


def test_body_pair_is_deterministic(empty_scene):
    a = characters.build_body_pair(texture_size=64)
    va = _evaluated(a["source"], 6), _evaluated(a["target"], 6)
    bpy.ops.wm.read_homefile(use_empty=True)
    b = characters.build_body_pair(texture_size=64)
    vb = _evaluated(b["source"], 6), _evaluated(b["target"], 6)
    for x, y in zip(va, vb):
        assert x.shape == y.shape
        np.testing.assert_array_equal(x, y)


def _key_coords(obj, name) -> np.ndarray:
    kb = obj.data.shape_keys.key_blocks[name]
    co = np.empty(len(kb.data) * 3)
    kb.data.foreach_get("co", co)
    return co.reshape(-1, 3)


def test_face_pair_keys_topology_and_ground_truth(empty_scene):
    pair = characters.build_face_pair(n_expressions=20)
    src, tgt, perm = pair["source"], pair["target"], pair["target_to_source_vertex"]
    assert len(pair["keys"]) == 20 and len(set(pair["keys"])) == 20
    assert "jawOpen" in pair["keys"]
    n = len(src.data.vertices)
    assert n == len(tgt.data.vertices) == 9409
    assert sorted(perm.tolist()) == list(range(n)) and (perm != np.arange(n)).mean() > 0.99
    for obj in (src, tgt):
        names = obj.data.shape_keys.key_blocks.keys()
        assert names == ["Basis"] + pair["keys"], obj.name
        assert _n_components(obj.data) == 1
    # same faces up to the vertex permutation
    def polys(obj, relabel):
        return sorted(tuple(sorted(relabel[list(p.vertices)])) for p in obj.data.polygons)
    assert polys(tgt, perm) == polys(src, np.arange(n))
    # different identities, the same expression displacements (ground truth through perm)
    bs, bt = _key_coords(src, "Basis"), _key_coords(tgt, "Basis")
    assert np.linalg.norm(bs[perm] - bt, axis=1).mean() > 0.003  # metres
    for key in pair["keys"][:5]:
        ds = _key_coords(src, key) - bs
        dt = _key_coords(tgt, key) - bt
        assert np.abs(ds).max() > 1e-3, key
        np.testing.assert_allclose(dt, ds[perm], atol=1e-6, err_msg=key)
    assert "UVMap" in src.data.uv_layers and len(tgt.data.uv_layers) == 0
    uv = np.empty(len(src.data.loops) * 2)
    src.data.uv_layers["UVMap"].data.foreach_get("uv", uv)
    assert 0 <= uv.min() and uv.max() <= 1 and np.ptp(uv) > 0.5
    img = [nd.image for nd in src.data.materials[0].node_tree.nodes if nd.type == "TEX_IMAGE"][0]
    assert img.packed_file is not None


def test_face_subset_is_small_and_licensed():
    data = Path(characters.__file__).parent / "data"
    assert (data / "ict_faces.npz").stat().st_size < 3 * 1024 * 1024
    assert "MIT License" in (data / "ICT_FaceKit_LICENSE.txt").read_text()


def test_demo_job_runs_end_to_end(tmp_path):
    """scripts/demo.sh's job: builds, samples and, once the pipeline exists, matches every pose
    right and shows the source's texture on the target in the picture."""
    import json
    import subprocess

    repo = Path(__file__).resolve().parents[1]
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "bl"))
    out = subprocess.run([sys.executable, str(repo / "demo" / "run_demo.py"), "--out", str(tmp_path),
                          "--samples", "1"], cwd=repo, env=env, capture_output=True, text=True, timeout=900)
    summary = json.loads((tmp_path / "demo.json").read_text())
    print("\n".join(l for l in out.stdout.splitlines() if l.startswith("[demo]")))
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert {"built", "sampled"} <= set(summary["stages"])
    assert (tmp_path / "demo.blend").stat().st_size > 100_000
    img = bpy.data.images.load(str(tmp_path / "demo.png"))
    w, h = img.size
    px = np.empty(w * h * 4, np.float32)
    img.pixels.foreach_get(px)
    bpy.data.images.remove(img)
    rgb = px.reshape(h, w, 4)[..., :3]
    saturation = rgb.max(-1) - rgb.min(-1)
    source_half, target_half = saturation[:, : w // 2], saturation[:, w // 2:]
    assert (source_half > 0.3).mean() > 0.02, "the textured source is not visible in the picture"
    if "matched" in summary["stages"]:
        assert summary["correct"] == len(summary["matches"]) == 10, summary["matches"]
        assert "uv_transferred" in summary["stages"], summary["notes"]
        assert (target_half > 0.3).mean() > 0.5 * (source_half > 0.3).mean(), \
            "the target does not show the source's texture"
    else:
        assert (target_half > 0.3).mean() < 0.005  # plain material until the pipeline exists


def test_demo_no_rig_writes_its_own_files(tmp_path):
    """`scripts/demo.sh --no-rig`: the panel's Use Rig off; its files are demo_norig.* (the
    rig run's demo.* are not touched), every pose still matched, and geometry alone beats the
    rest-pose nearest vertex clearly (measured 0.810 against 0.659)."""
    import json
    import subprocess

    repo = Path(__file__).resolve().parents[1]
    env = dict(os.environ, BLENDER_USER_RESOURCES=str(tmp_path / "bl"))
    out = subprocess.run([sys.executable, str(repo / "demo" / "run_demo.py"), "--out", str(tmp_path),
                          "--no-rig", "--no-render"], cwd=repo, env=env, capture_output=True, text=True,
                         timeout=900)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert not (tmp_path / "demo.json").exists() and (tmp_path / "demo_norig.blend").is_file()
    summary = json.loads((tmp_path / "demo_norig.json").read_text())
    assert summary["use_rig"] is False
    assert summary["correct"] == len(summary["matches"]) == 10, summary["matches"]
    assert summary["bone_agreement"] > 0.78, summary["bone_agreement"]
    assert summary["bone_agreement"] > summary["bone_agreement_baseline"] + 0.1
