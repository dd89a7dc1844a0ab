"""Deterministic bpy scene builders for the embedded default data (demo and add-on tests).

    pair = build_body_pair()      two procedurally built four-limbed characters, "SlimBody"
                                  and "HeavyBody", each one closed connected surface (metaballs
                                  converted to a mesh), skinned to its own armature (same bone
                                  names), posed through the same 10 poses, one pose per frame
                                  1..10. The source has a UV map "UVMap" and a packed image
                                  texture painted from its own 3D geometry; the target has a
                                  different UV map "UVMap" and a plain material.
    faces = build_face_pair()     two ICT FaceKit faces of different identities with the same
                                  20 ARKit-named expression shape keys (see face_pair.py).

Both work on the current scene (or `scene`, which is made the window's scene) and add to it;
call `bpy.ops.wm.read_homefile(use_empty=True)` first for a clean scene. Nothing random
without a fixed seed: two calls build identical data.

Ground truth of the body pair: source frame f shows pose f-1 of POSE_NAMES; target frame f
shows pose TARGET_ORDER[f-1] (the target plays the same poses in another order, so a method
that just pairs equal frame numbers fails). `pair["matches"]` lists [source frame, target
frame] for all 10 poses.

The pieces: body_specs.py (bones, BodySpec, the two bodies' proportions), body_poses.py (the
10 poses and their frames), body_build.py (armature, metaball mesh, skin weights, keyed
poses), body_texture.py (UV map and generated texture), face_pair.py (the faces),
bpy_helpers.py (scene, active object, materials). This module re-exports their public names.
"""
from __future__ import annotations

import bpy

from .body_build import _animate, _build_armature, _metaball_mesh, _skin, skin_weights  # noqa: F401
from .body_poses import FRAMES, MARKERS, POSE_NAMES, POSES, TARGET_ORDER  # noqa: F401
from .body_specs import BONE_NAMES, BodySpec, heavy_spec, slim_spec  # noqa: F401
from .body_texture import _textured_material, _unwrap, bake_texture, surface_colours  # noqa: F401
from .bpy_helpers import _plain_material, _use_scene
from .face_pair import (DATA_DIR, FACE_IDENTITIES, FACE_SCALE, FACE_SEED, ICT_NPZ,  # noqa: F401
                        build_face_pair, load_ict_subset)


def build_character(spec: BodySpec, scene, location, order: list[int], uv_method: str,
                    textured: bool, texture_size: int = 1024):
    """(mesh object, armature object) of one character, posed on FRAMES in `order`."""
    arm = _build_armature(spec, scene, location)
    me = _metaball_mesh(spec, scene)
    obj = bpy.data.objects.new(spec.name, me)
    scene.collection.objects.link(obj)
    _unwrap(obj, uv_method)
    if textured:
        _textured_material(obj, spec, texture_size)
    else:
        _plain_material(obj, f"{spec.name}_plain", (0.75, 0.72, 0.68))
    _skin(obj, arm, spec)
    _animate(arm, spec, order)
    obj.matrix_parent_inverse.identity()
    return obj, arm


def build_body_pair(scene=None, target_order: list[int] | None = None, texture_size: int = 1024) -> dict:
    """Build "SlimBody" (source, textured) and "HeavyBody" (target) in `scene`.

    Returns {"source", "target", "source_armature", "target_armature": objects,
    "frames": [1..10] (both sides), "pose_names": the source's pose per frame,
    "target_order": pose index on each target frame, "matches": [[source frame, target
    frame], ...] ground truth, "markers": {marker name: source frame}}.
    target_order defaults to TARGET_ORDER; pass list(range(10)) for identical timing.
    """
    scene = _use_scene(scene)
    order_t = list(TARGET_ORDER if target_order is None else target_order)
    if sorted(order_t) != list(range(len(POSES))):
        raise ValueError(f"target_order must be a permutation of 0..{len(POSES) - 1}, got {order_t}")
    src, src_arm = build_character(slim_spec(), scene, (-1.0, 0, 0), list(range(len(POSES))), "smart",
                                   True, texture_size)
    tgt, tgt_arm = build_character(heavy_spec(), scene, (1.0, 0, 0), order_t, "cube", False)
    scene.frame_start, scene.frame_end = FRAMES[0], FRAMES[-1]
    markers = {}
    for name, pose in MARKERS.items():
        f = FRAMES[POSE_NAMES.index(pose)]
        scene.timeline_markers.new(name, frame=f)
        markers[name] = f
    scene.frame_set(FRAMES[0])
    matches = [[FRAMES[p], FRAMES[order_t.index(p)]] for p in range(len(POSES))]
    return {"source": src, "target": tgt, "source_armature": src_arm, "target_armature": tgt_arm,
            "frames": list(FRAMES), "pose_names": list(POSE_NAMES), "target_order": order_t,
            "matches": matches, "markers": markers}
