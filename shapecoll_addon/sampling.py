"""Blender objects -> numpy arrays -> core Collection (the only module that reads geometry).

A *character* is the object the user picks for one side:
- a mesh object: that mesh, evaluated with all its modifiers;
- an armature object: every mesh object it deforms (children of it, or meshes with an
  Armature modifier pointing at it), evaluated and joined into one mesh in world space
  (Mixamo bots: Beta_Surface + Beta_Joints under one armature).
Anything else is refused with a SamplingError naming the object.

A side is sampled in one of three ways (`mode`):
- "FRAMES": the evaluated mesh at the given frame numbers (a range with a step, a list,
  or the frames carrying timeline markers / pose markers: see `marker_frames`);
- "SHAPE_KEYS": each chosen shape key alone at value 1 on the basis (Blender's
  "shape key lock" solo mode; the user's active key and solo flag are restored);
- "STATIC": one shape, the current frame (two-shape mode, issue 8).

Triangulation is the core's fan convention [p0, pj, pj+1] per polygon, so triangle t of
the sample is triangle t of core.mesh for the same polygon list. For every triangle the
sample keeps its polygon (`tri_polygon` (m,)) and its three loops (`tri_loops` (m, 3)),
indices into the evaluated (joined) mesh, so per-corner data (UVs) can be read and written.
Only main-thread code may call the functions here (they touch bpy).

The parts live beside this module, and their public names are importable from here too:
sample_data.py (Sample, Part, SamplingError), character.py (which meshes make up a
character, its animation and markers, frame lists), evaluated.py (the evaluated mesh as
arrays).
"""
from __future__ import annotations

import numpy as np

from .character import (FRAME_SLACK, _check_frames, animation_sources, character_meshes,  # noqa: F401
                        labels_at_frame, marker_frames, parse_frames)
from .evaluated import evaluate_character, shape_hash
from .sample_data import Part, Sample, SamplingError  # noqa: F401  (store.py and tests import them from here)
from .skin import rest_positions

MODES = ("FRAMES", "SHAPE_KEYS", "STATIC")


def sample_character(context, obj, mode: str, frames=None, keys=None, uv_name: str = "") -> Sample:
    """Sample `obj` (mesh or armature) as asked; leaves the scene as it was. Raises SamplingError.

    mode "FRAMES": `frames` list of ints (checked against the animation's frame range);
    "SHAPE_KEYS": `keys` list of key names (None: every key but the reference key);
    "STATIC": the current frame.
    """
    if mode not in MODES:
        raise SamplingError(f"unknown sampling mode {mode!r} (use one of {', '.join(MODES)})")
    scene = context.scene
    meshes = character_meshes(obj, scene)
    if uv_name:
        missing = [o.name for o in meshes if o.data.uv_layers.get(uv_name) is None]
        if missing:
            raise SamplingError(f"{obj.name}: mesh {missing[0]} has no UV map named {uv_name!r}")
    rest = rest_positions(meshes)
    if mode == "FRAMES":
        frames = [int(f) for f in (frames or [])]
        if not frames:
            raise SamplingError(f"{obj.name}: no frames to sample")
        _check_frames(obj, meshes, frames)
        sample = _sample_frames(context, obj, meshes, frames, uv_name)
    elif mode == "STATIC":
        ev = evaluate_character(context, meshes, uv_name)
        sample = _make(obj, "STATIC", [int(scene.frame_current)], [ev.positions], ev, uv_name,
                       {int(scene.frame_current): labels_at_frame(scene, obj, scene.frame_current)})
    else:
        sample = _sample_keys(context, obj, meshes, keys, uv_name)
    if rest is not None and len(rest) == sample.n_vertices and all(p.same_topology_as_original for p in sample.parts):
        sample.rest_positions = rest
    return sample


def _make(obj, mode, labels, positions, ev, uv_name, marker_labels) -> Sample:
    pos = np.stack(positions).astype(np.float32)
    return Sample(obj.name, mode, list(labels), pos, ev.faces.astype(np.int64), ev.tri_polygon.astype(np.int64),
                  ev.tri_loops.astype(np.int64), ev.parts, [shape_hash(p) for p in pos], ev.uvs, uv_name,
                  {k: v for k, v in marker_labels.items() if v}, ev.bone_weights, ev.bone_names)


def _sample_frames(context, obj, meshes, frames, uv_name) -> Sample:
    scene = context.scene
    old_frame, old_sub = scene.frame_current, scene.frame_subframe
    positions, ev0 = [], None
    try:
        for f in frames:
            scene.frame_set(f)
            ev = evaluate_character(context, meshes, uv_name, with_topology=ev0 is None)
            if ev0 is None:
                ev0 = ev
            elif len(ev.positions) != len(ev0.positions):
                raise SamplingError(
                    f"{obj.name}: the evaluated mesh has {len(ev.positions)} vertices at frame {f} and "
                    f"{len(ev0.positions)} at frame {frames[0]}: sampling needs a fixed topology "
                    "(disable modifiers that change the mesh over time)")
            positions.append(ev.positions)
    finally:
        scene.frame_set(old_frame, subframe=old_sub)
    labels = {f: labels_at_frame(scene, obj, f) for f in frames}
    return _make(obj, "FRAMES", frames, positions, ev0, uv_name, labels)


def _sample_keys(context, obj, meshes, keys, uv_name) -> Sample:
    if len(meshes) != 1 or obj.type != "MESH":
        raise SamplingError(f"{obj.name}: shape keys are sampled on one mesh object; pick the mesh itself")
    ob = meshes[0]
    sk = ob.data.shape_keys
    if sk is None or len(sk.key_blocks) < 2:
        raise SamplingError(f"{ob.name}: has no shape keys besides the basis")
    blocks = sk.key_blocks
    ref = sk.reference_key.name
    names = [kb.name for kb in blocks if kb.name != ref] if not keys else list(keys)
    missing = [k for k in names if blocks.get(k) is None]
    if missing:
        raise SamplingError(f"{ob.name}: has no shape key named {missing[0]!r}")
    if not sk.use_relative:
        raise SamplingError(f"{ob.name}: its shape keys are absolute (not relative); only relative keys can be sampled")
    old = (ob.show_only_shape_key, ob.active_shape_key_index)
    positions, ev0 = [], None
    try:
        ob.show_only_shape_key = True
        for name in names:
            ob.active_shape_key_index = blocks.find(name)
            ev = evaluate_character(context, meshes, uv_name, with_topology=ev0 is None)
            ev0 = ev0 or ev
            positions.append(ev.positions)
    finally:
        ob.show_only_shape_key, ob.active_shape_key_index = old
        context.view_layer.update()
    return _make(obj, "SHAPE_KEYS", names, positions, ev0, uv_name, {})


def check_distinct(sample: Sample) -> None:
    """Refuse a sample whose shapes are all identical (nothing varies: nothing to match on)."""
    if sample.n_shapes > 1 and len(set(sample.hashes)) == 1:
        raise SamplingError(
            f"{sample.character}: all {sample.n_shapes} sampled shapes are identical (the animation does "
            "not move the mesh at these frames)")
