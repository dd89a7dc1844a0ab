"""Property groups: what the panel edits (scene.shapecoll).

scene.shapecoll.source / .target  (ShapeCollSide): the character and what to sample on it
scene.shapecoll.settings          (ShapeCollMethod): core.settings.MethodSettings, same defaults
scene.shapecoll.pairs             (ShapeCollPair list): the matched pairs of the last write-back
"""
from __future__ import annotations

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty,
                       PointerProperty, StringProperty)

from .core.settings import MethodSettings

_D = MethodSettings()

SAMPLE_MODES = [
    ("FRAMES", "Frame Range", "The evaluated mesh at every step-th frame of a range"),
    ("MARKERS", "Timeline Markers", "The evaluated mesh at the frames that carry timeline markers"),
    ("POSE_MARKERS", "Pose Markers", "The evaluated mesh at the frames of the pose markers of the character's actions"),
    ("SHAPE_KEYS", "Shape Keys", "Each shape key alone at value 1 on the basis"),
    ("STATIC", "Rest (single shape)", "Only the current frame: two-shape mode"),
]


def _poll_character(self, obj):
    return obj.type in {"MESH", "ARMATURE"}


class ShapeCollSide(bpy.types.PropertyGroup):
    object: PointerProperty(name="Character", type=bpy.types.Object, poll=_poll_character,
                            description="A mesh, or an armature (all the meshes it deforms, joined)")
    mode: EnumProperty(name="Sample", items=SAMPLE_MODES, default="FRAMES")
    frame_start: IntProperty(name="Start", default=1)
    frame_end: IntProperty(name="End", default=10)
    frame_step: IntProperty(name="Step", default=1, min=1)
    keys: StringProperty(name="Keys", default="",
                         description="Comma-separated shape key names (empty: every key but the basis)")


class ShapeCollMethod(bpy.types.PropertyGroup):
    # one property per field of MethodSettings, of the same name (the panel draws
    # MethodSettings.field_names() in that order; method_labels gives their labels)
    inner_product: EnumProperty(
        name="Inner Product", default=_D.inner_product.upper(),
        items=[("AUTO", "Auto", "Choose per collection pair"), ("CONFORMAL", "Conformal", "Angle changes (poses)"),
               ("AREA", "Area", "Area changes (body shapes)"),
               ("EXTRINSIC", "Extrinsic", "Where the parts are (bodies made of rigid pieces)")])
    beta: FloatProperty(name="Beta", default=_D.beta, min=0.5, max=1.0,
                        description="Share of MDS energy kept when choosing the embedding dimension")
    k1: IntProperty(name="k1", default=_D.k1, min=5, max=300, description="Basis size on the base shapes")
    k2: IntProperty(name="k2", default=_D.k2 or 0, min=0, max=900,
                    description="Basis size on the other shapes (0: the k2 -> infinity limit)")
    alpha: FloatProperty(name="Alpha", default=_D.alpha, min=0.0, max=10.0,
                         description="Weight of the Laplacian-commutativity regularizer")
    refine: EnumProperty(name="Refine", default=(_D.refine or "none").upper(),
                         items=[("NONE", "None", "Deblurred map only"),
                                ("RHM", "RHM", "Reversible Harmonic Maps refinement (slower)")])
    seed: IntProperty(name="Seed", default=_D.seed, min=0)
    laplacian: EnumProperty(name="Laplacian", default=_D.laplacian.upper(),
                            items=[("AUTO", "Auto", "Mesh Laplacian; Pieces when the mesh is in pieces"),
                                   ("MESH", "Mesh", "Intrinsic-Delaunay mesh Laplacian"),
                                   ("PIECES", "Pieces", "Mesh Laplacian of every piece, "
                                    "joined by point-cloud couplings between pieces"),
                                   ("POINT_CLOUD", "Point Cloud", "k-nearest-neighbour Laplacian")])

    def to_settings(self) -> MethodSettings:
        # float properties are float32: round back to the decimal value the user sees
        return MethodSettings(inner_product=self.inner_product.lower(), beta=round(self.beta, 6), k1=self.k1,
                              k2=self.k2 or None, alpha=round(self.alpha, 6),
                              refine=None if self.refine == "NONE" else self.refine.lower(),
                              seed=self.seed, laplacian=self.laplacian.lower())


class ShapeCollPair(bpy.types.PropertyGroup):
    source_label: StringProperty(name="Source")   # "12" (frame) or key name
    target_label: StringProperty(name="Target")
    labels: StringProperty(name="Labels")          # marker names carried over, comma-separated
    distance: FloatProperty(name="Distance")       # the pair's distance in the aligned shape space


class ShapeCollScene(bpy.types.PropertyGroup):
    source: PointerProperty(type=ShapeCollSide)
    target: PointerProperty(type=ShapeCollSide)
    settings: PointerProperty(type=ShapeCollMethod)
    uv_name: StringProperty(name="UV Map", default="",
                            description="UV map of the source to carry over (empty: the active one)")
    static: BoolProperty(name="Two-Shape Mode", default=False,
                         description="Map one shape per side (the current frame): through generated rig poses "
                                     "or modal analysis (Static Method)")
    static_method: EnumProperty(
        name="Static Method", default="AUTO",
        items=[("AUTO", "Auto", "Rig poses when both characters are driven by armatures whose bones correspond, "
                                "modal analysis otherwise"),
               ("RIG", "Rig Poses", "Put both characters in the same generated poses through their armatures "
                                    "(bones must correspond) and match those; the scene is not changed"),
               ("MODAL", "Modal", "Synthesize poses by modal analysis of each mesh (no rig needed)")])
    rig_poses: IntProperty(name="Rig Poses", default=12, min=2, max=40,
                           description="How many poses to generate on both rigs (Static Method: rig poses)")
    use_rig: BoolProperty(name="Use Rig", default=True,
                          description="When both characters are rigged with corresponding bones, give their skin "
                                      "weights and left/right bone names to the dense map (off: geometry only)")
    pairs: CollectionProperty(type=ShapeCollPair)
    pairs_index: IntProperty(default=0)
    mode_used: StringProperty(default="")          # "collection" or "two_shape" of the last run
    source_mode: StringProperty(default="")        # sampling modes of the last write-back
    target_mode: StringProperty(default="")
    alignment_error: FloatProperty(name="Alignment Error", default=-1.0)
    bone_agreement: FloatProperty(name="Bone Agreement", default=-1.0)  # -1: bones do not correspond
    bone_agreement_baseline: FloatProperty(name="Rest-Pose Baseline", default=-1.0)
    status: StringProperty(default="")


classes = (ShapeCollSide, ShapeCollMethod, ShapeCollPair, ShapeCollScene)


def register_extra():
    bpy.types.Scene.shapecoll = PointerProperty(type=ShapeCollScene)


def unregister_extra():
    if hasattr(bpy.types.Scene, "shapecoll"):
        del bpy.types.Scene.shapecoll


def method_labels(method: ShapeCollMethod) -> dict:
    """{setting: its label in the panel} (how a SettingsError names a setting set in the panel)."""
    return {name: method.bl_rna.properties[name].name for name in MethodSettings.field_names()}


def side_request(side) -> dict:
    """A ShapeCollSide as keyword arguments of ops_sample.sample_side (frames resolved later)."""
    return {"obj": side.object, "mode": side.mode,
            "frames": list(range(side.frame_start, side.frame_end + 1, max(side.frame_step, 1))),
            "keys": [k.strip() for k in side.keys.split(",") if k.strip()] or None}
