"""Issue 14's contract through the batch script (bpy module): --static picks rig poses when the
two characters' armatures have corresponding bones and the modal two-shape mode otherwise;
--static-method rig|modal|auto forces one; --rig-poses N sets the count; the report says
static_method, n_generated_poses, bone_map_size (the runs: tests/test_addon_static.py); wrong
flags are refused up front (one line, status 2, nothing done)."""
import sys

import pytest

from blender_env import REPO, bpy, fresh_scene
from test_batch_safe import refused

sys.path.insert(0, str(REPO))
characters = pytest.importorskip("demo.characters")

from shapecoll_addon import batch  # noqa: E402

TUBES = ["--source", "TubeA_rig", "--target", "TubeB_rig"]
BODIES = ["--source", "SlimBody", "--target", "HeavyBody"]


def _tubes():
    from test_addon_run import build_tubes

    build_tubes()


def _rest_bodies():
    fresh_scene()
    pair = characters.build_body_pair(texture_size=64)
    for rig in (pair["source_armature"], pair["target_armature"]):
        rig.data.pose_position = "REST"
    bpy.context.scene.frame_set(4)
    return pair


@pytest.mark.parametrize("flags, expect", [
    (["--static-method", "rig"], "--static-method rig: only with --static"),
    (["--rig-poses", "8"], "--rig-poses 8: only with --static"),
    (["--static", "--static-method", "rigs"], "--static-method rigs: use one of auto, rig, modal"),
    (["--static", "--static-method", "modal", "--rig-poses", "8"], "--rig-poses 8: only with rig poses"),
    (["--static", "--rig-poses", "1"], "--rig-poses 1: use 2 to 40 poses"),
    (["--static", "--static-method", "rig"], "--static-method rig: the bones of TubeA_rig and TubeB_rig do not "
                                             "correspond (only 3 bone pairs"),
    (["--static", "--rig-poses", "8"], "--rig-poses 8: no rig poses, modal analysis (the bones of TubeA_rig and TubeB_rig"),
])
def test_static_method_flags_are_checked_up_front(flags, expect, capsys, tmp_path):
    _tubes()
    refused(TUBES + flags, expect, capsys, tmp_path / "r.json")


def _plan(argv):
    """batch.validate's plan for argv (nothing computed)."""
    args = batch.build_parser().parse_args(argv)
    return batch.validate(args, batch._modules(batch._package()), bpy.context)


def test_auto_picks_rig_poses_only_when_the_bones_correspond():
    _tubes()  # three bones named b0..b2 on both: too few to correspond
    plan = _plan(TUBES + ["--static"])
    assert plan.static_method == "modal"
    assert plan.notes[0].startswith("static method: modal analysis (the bones of TubeA_rig and TubeB_rig do not "
                                    "correspond"), plan.notes
    assert _plan(TUBES + ["--frames", "1-6"]).static_method is None
    _rest_bodies()
    plan = _plan(BODIES + ["--static", "--rig-poses", "4"])
    assert plan.static_method == "rig" and plan.rig_poses == 4
    assert plan.notes == ["static method: rig poses (bones correspond: 15 bone pairs of 15 / 15 deforming bones)"]
    assert _plan(BODIES + ["--static"]).rig_poses == 12
    assert _plan(BODIES + ["--static", "--no-rig"]).static_method == "modal"
    assert _plan(BODIES + ["--static", "--no-rig", "--static-method", "rig"]).static_method == "rig"
    assert _plan(BODIES + ["--static", "--static-method", "modal"]).static_method == "modal"


def test_the_panel_runs_rig_poses(tmp_path):
    """The N-panel's Two-Shape Mode with Static Method Rig Poses: Run All samples both rigs in
    3 generated poses and maps them; Match & Map re-uses the stored rig-pose samples."""
    from shapecoll_addon import store

    pair = _rest_bodies()
    p = bpy.context.scene.shapecoll
    p.source.object, p.target.object = pair["source_armature"], pair["target_armature"]
    p.static, p.static_method, p.rig_poses = True, "RIG", 3
    assert bpy.ops.shapecoll.run("EXEC_DEFAULT", True, step="ALL") == {"FINISHED"}
    sa = store.load_sample(bpy.context.scene, "source")
    report, _ = store.load_result(bpy.context.scene)
    assert sa.mode == "RIG_POSES" and sa.n_shapes == 4 and p.mode_used == "two_shape"
    assert report["static_method"] == "rig" and report["n_generated_poses"] == 3 and 0 < p.bone_agreement <= 1
    hashes = list(sa.hashes)
    assert bpy.ops.shapecoll.run("EXEC_DEFAULT", True, step="MATCH") == {"FINISHED"}
    assert store.load_sample(bpy.context.scene, "source").hashes == hashes
    # the panel offers the choice under Two-Shape Mode only, the count unless modal
    from shapecoll_addon import panel

    for static, method, shown in ((True, "RIG", {"static_method", "rig_poses"}), (True, "MODAL", {"static_method"}),
                                  (False, "RIG", set())):
        p.static, p.static_method = static, method
        drawn = []
        panel.SHAPECOLL_PT_main.draw(type("P", (), {"layout": _Layout(drawn)})(), bpy.context)
        assert {"static_method", "rig_poses"} & set(drawn) == shown, (static, method, drawn)


class _Layout:
    """Stands in for a UI layout: records the property names drawn, accepts everything else."""

    def __init__(self, drawn):
        self.drawn = drawn

    def prop(self, data, name, **kw):
        self.drawn.append(name)

    def __getattr__(self, name):
        return lambda *a, **kw: _Layout(self.drawn)


def test_the_method_settings_are_one_list():
    """The Method Settings panel draws every field of core.settings.MethodSettings in its order,
    the property group holds exactly those, and a bad value is named by its panel label."""
    from shapecoll_addon import panel, props
    from shapecoll_addon.core.settings import MethodSettings, SettingsError

    fresh_scene()
    s = bpy.context.scene.shapecoll.settings
    drawn = []
    panel.SHAPECOLL_PT_settings.draw(type("P", (), {"layout": _Layout(drawn)})(), bpy.context)
    assert drawn == list(MethodSettings.field_names())
    assert {p.identifier for p in s.bl_rna.properties} - {"rna_type", "name"} == set(drawn)
    labels = props.method_labels(s)
    assert labels == {"inner_product": "Inner Product", "beta": "Beta", "k1": "k1", "k2": "k2", "alpha": "Alpha",
                      "refine": "Refine", "seed": "Seed", "laplacian": "Laplacian"}
    with pytest.raises(SettingsError, match=r"^k1 2: must be an integer >= 3$"):
        MethodSettings(k1=2).validate(labels)
    assert s.to_settings().validate(labels) == MethodSettings()
