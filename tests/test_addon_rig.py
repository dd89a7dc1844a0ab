"""Bone agreement of the product on the embedded body pair (demo/characters.py: SlimBody ->
HeavyBody, 15 bones of the same names): the bone map, the rig functions built from the two
samples, and the agreement + rest-pose baseline batch.py reports (with and without --no-rig),
equal to what ../shared/tools/bone_agreement.py reads from the saved .blend."""
import json
import subprocess
import sys

import numpy as np
import pytest

from blender_env import REPO, bpy, fresh_scene
from conftest import DATA

from shapecoll_addon import batch, rig, store  # noqa: E402

TOOL = DATA.parent / "tools" / "bone_agreement.py"


def _tool(blend) -> dict:
    """{"bone_agreement": float, "rest_pose_nearest_baseline": float} printed by the shared tool."""
    out = subprocess.run([sys.executable, str(TOOL), str(blend)], capture_output=True, text=True, timeout=600, cwd=REPO)
    assert out.returncode == 0, out.stderr[-2000:]
    return {k: float(v) for k, v in (line.split()[:2] for line in out.stdout.splitlines()
                                     if line.startswith(("bone_agreement", "rest_pose_nearest_baseline")))}


@pytest.fixture(scope="module")
def embedded(tmp_path_factory):
    """The embedded pair through batch.py, with rig information (default) and with --no-rig."""
    import character_scenes as cs

    d = tmp_path_factory.mktemp("embedded")
    fresh_scene()
    pair = cs.embedded_pair()
    runs = {}
    for tag, extra in (("rig", []), ("norig", ["--no-rig"])):
        argv = ["--source", pair["source"].name, "--target", pair["target"].name, "--frames", "1-10",
                "--report", str(d / f"{tag}.json"), "--save", str(d / f"{tag}.blend")] + extra
        assert batch.main(argv) == 0
        runs[tag] = {"report": json.loads((d / f"{tag}.json").read_text()), "blend": d / f"{tag}.blend"}
    sc = bpy.context.scene
    _, pm = store.load_result(sc)
    return {"runs": runs, "pointmap": pm, "samples": (store.load_sample(sc, "source"), store.load_sample(sc, "target"))}


def test_bone_map_and_rig_functions(embedded):
    sa, sb = embedded["samples"]
    bm = rig.bone_map_of(sa, sb)
    assert bm.corresponds and bm.size == 15 and all(a == b for a, b in bm.pairs)
    rf = rig.rig_functions(sa, sb, bm)
    assert rf.weights_a.shape == (sa.n_vertices, 15) and rf.weights_b.shape == (sb.n_vertices, 15)
    np.testing.assert_allclose(rf.weights_a.sum(1), 1, atol=1e-5)  # the builder's weights sum to 1
    assert sorted(set(rf.sides.tolist())) == [-1, 0, 1]
    assert dict(zip((a for a, _ in rf.bones), rf.sides))["thigh.L"] == 1


def test_report_keys_and_the_shared_tool(embedded):
    """Default settings, measured 2026-12-16: with the rig 0.916, with --no-rig 0.772 (the
    map before the rig and motion guides: 0.695), rest-pose baseline 0.659."""
    floor = {"rig": 0.89, "norig": 0.75}
    for tag, run in embedded["runs"].items():
        r = run["report"]
        assert r["bone_map_size"] == 15 and sorted(map(tuple, r["bone_map"]))[0] == ("chest", "chest")
        assert r["used_rig"] is (tag == "rig")
        print(f"\nembedded ({tag}): bone agreement {r['bone_agreement']:.3f}, rest-pose baseline "
              f"{r['bone_agreement_baseline']:.3f}, used_rig {r['used_rig']}")
        assert r["bone_agreement"] > floor[tag] and r["bone_agreement_baseline"] > 0.63
        assert any("bones correspond" in n for n in r["notes"])
        assert any("switched off" in n for n in r["notes"]) is (tag == "norig")
        # the bodies' low spectra disagree (core.dense_base): the dense map keeps the matching's pair
        assert r["dense_base_pair"] == r["base_pair"] and r["dense_base_searched"] is False
        assert [s[:2] for s in r["dense_base_scores"]] == [r["base_pair"]] and r["dense_base_scores"][0][2] > 0
        if not TOOL.exists():
            continue
        tool = _tool(run["blend"])  # prints 3 decimals
        assert abs(tool["bone_agreement"] - r["bone_agreement"]) <= 0.0006
        assert abs(tool["rest_pose_nearest_baseline"] - r["bone_agreement_baseline"]) <= 0.0006
    if not TOOL.exists():
        pytest.skip(f"{TOOL} not found: the report was not compared with the shared tool")


def test_no_rig_no_agreement(embedded):
    sa, sb = embedded["samples"]
    bare = store.record_to_sample(store.sample_to_record(sb))
    bare.bone_weights = bare.bone_names = None
    got = rig.rig_report(sa, bare, embedded["pointmap"], rig.bone_map_of(sa, bare), used_rig=False)
    assert got["bone_agreement"] is None and got["bone_map_size"] == 0 and "no armature deforms" in got["rig_note"]
    renamed = store.record_to_sample(store.sample_to_record(sb))
    renamed.bone_names = [f"Bone.{i:03d}" for i in range(len(sb.bone_names))]
    bm = rig.bone_map_of(sa, renamed)
    got = rig.rig_report(sa, renamed, embedded["pointmap"], bm, used_rig=False)
    assert not bm.corresponds and got["bone_agreement"] is None and got["bone_agreement_baseline"] is None
    assert "do not correspond" in got["rig_note"] and rig.rig_functions(sa, renamed, bm) is None


class _Layout:
    """Stands in for a UI layout: records the labels, accepts everything else."""

    def __init__(self, texts):
        self.texts = texts

    def label(self, text="", **kw):
        self.texts.append(text)

    def __getattr__(self, name):
        return lambda *a, **kw: _Layout(self.texts)


def test_panel_shows_the_agreement_and_the_rig_switch(embedded):
    from shapecoll_addon import panel

    props = bpy.context.scene.shapecoll
    r = embedded["runs"]["norig"]["report"]  # the last run written into the scene
    assert props.bone_agreement == pytest.approx(r["bone_agreement"], abs=1e-6)
    assert props.use_rig is True  # the checkbox defaults to on
    texts = []
    panel.SHAPECOLL_PT_main.draw(type("P", (), {"layout": _Layout(texts)})(), bpy.context)
    line = next(t for t in texts if t.startswith("Bone agreement"))
    assert f"{r['bone_agreement']:.3f}" in line and f"{r['bone_agreement_baseline']:.3f}" in line
    props.bone_agreement = -1.0
    assert panel.agreement_line(props) == "Bone agreement: n/a (no corresponding rigs)"
