"""What makes up a character and what animates it (main thread: reads bpy objects).

A *character* is the object the user picks for one side: a mesh object, or an armature
object whose deformed meshes are joined (sampling.py). character_meshes names the meshes,
animation_sources the actions that move them; marker_frames / labels_at_frame read the
timeline and pose markers; parse_frames reads a frame list ("1-40:2", "1,5,9").
"""
from __future__ import annotations

import re

import bpy

from .sample_data import SamplingError
from .skin import deforming_armatures


FRAME_SLACK = 1.0  # frames accepted beyond an action's range (see _check_frames)


# ----------------------------------------------------------------------------- characters

def character_meshes(obj, scene=None) -> list:
    """The mesh objects that make up the character `obj` (sorted by name). Raises SamplingError."""
    if obj is None:
        raise SamplingError("no object chosen")
    if obj.type == "MESH":
        return [obj]
    if obj.type == "ARMATURE":
        pool = scene.objects if scene is not None else bpy.data.objects
        meshes = [o for o in pool if o.type == "MESH" and obj in deforming_armatures(o)]
        if not meshes:
            raise SamplingError(
                f"{obj.name}: the armature deforms no mesh object (pick the mesh object itself, "
                "or parent the meshes to the armature with an Armature modifier)")
        return sorted(meshes, key=lambda o: o.name)
    raise SamplingError(f"{obj.name}: is a {obj.type.lower()} object, not a mesh or an armature")


def _actions_of(ob) -> list:
    """(action, (start, end)) of every action or NLA strip animating `ob` (or its shape keys)."""
    out = []
    ids = [ob]
    if ob.type == "MESH" and ob.data.shape_keys is not None:
        ids.append(ob.data.shape_keys)
    for idb in ids:
        ad = idb.animation_data
        if ad is None:
            continue
        if ad.action is not None:
            lo, hi = ad.action.frame_range
            out.append((ad.action, (float(lo), float(hi))))
        for track in ad.nla_tracks:
            if track.mute:
                continue
            for strip in track.strips:
                if strip.action is not None and not strip.mute:
                    out.append((strip.action, (float(strip.frame_start), float(strip.frame_end))))
    return out


def animation_sources(obj, meshes) -> list:
    """(object, action, (start, end)) for every animated object that moves the character."""
    seen, out = set(), []
    cands = [obj] + list(meshes)
    for m in meshes:
        cands += deforming_armatures(m)
        p = m.parent
        while p is not None:
            cands.append(p)
            p = p.parent
    for ob in cands:
        if ob.name in seen:
            continue
        seen.add(ob.name)
        for action, rng in _actions_of(ob):
            out.append((ob, action, rng))
    return out


def marker_frames(scene, obj, kind: str = "TIMELINE") -> list[int]:
    """Sorted distinct frames carrying timeline markers ("TIMELINE") or pose markers of the
    character's actions ("POSE")."""
    if kind == "TIMELINE":
        frames = {m.frame for m in scene.timeline_markers}
    else:
        frames = set()
        for _, action, _ in animation_sources(obj, character_meshes(obj, scene)):
            frames |= {m.frame for m in action.pose_markers}
    if not frames:
        what = "timeline markers in the scene" if kind == "TIMELINE" else f"pose markers on the actions of {obj.name}"
        raise SamplingError(f"{obj.name}: there are no {what} to sample at")
    return sorted(frames)


def labels_at_frame(scene, obj, frame: int) -> list[str]:
    """Names of the timeline markers and of the character's pose markers at `frame`."""
    names = [m.name for m in scene.timeline_markers if m.frame == frame]
    try:
        meshes = character_meshes(obj, scene)
    except SamplingError:
        meshes = []
    for _, action, _ in animation_sources(obj, meshes):
        names += [m.name for m in action.pose_markers if m.frame == frame and m.name not in names]
    return names


_RANGE = re.compile(r"^\s*(-?\d+)\s*(?:-\s*(-?\d+)\s*(?::\s*(\d+)\s*)?)?$")


def parse_frames(text: str) -> list[int]:
    """'1-40:2' -> [1, 3, ..., 39]; '1-10' -> 1..10 inclusive; '1,5,9' and mixes of these."""
    frames: list[int] = []
    for chunk in str(text).split(","):
        if not chunk.strip():
            continue
        m = _RANGE.match(chunk)
        if not m:
            raise SamplingError(f"unreadable frame list {text!r} (use e.g. 1-40:2 or 1,5,9)")
        a = int(m.group(1))
        b = int(m.group(2)) if m.group(2) is not None else a
        step = int(m.group(3)) if m.group(3) is not None else 1
        if step < 1 or b < a:
            raise SamplingError(f"unreadable frame range {chunk.strip()!r}: need start <= end and step >= 1")
        frames += list(range(a, b + 1, step))
    if not frames:
        raise SamplingError(f"frame list {text!r} is empty")
    return sorted(set(frames))


def _check_frames(obj, meshes, frames: list[int]) -> None:
    sources = animation_sources(obj, meshes)
    if not sources:
        raise SamplingError(
            f"{obj.name}: has no animation (no action or NLA strip on it, its meshes or their armature): "
            "nothing changes between frames; animate it, sample shape keys, or use the two-shape (static) mode")
    lo = min(r[0] for _, _, r in sources)
    hi = max(r[1] for _, _, r in sources)
    # within one frame of the range is accepted: Blender holds the first/last key there
    # (glTF imports put the first key at a fractional frame such as 0.8)
    outside = [f for f in frames if f < lo - FRAME_SLACK - 1e-6 or f > hi + FRAME_SLACK + 1e-6]
    if outside:
        names = ", ".join(sorted({f'"{a.name}"' for _, a, _ in sources}))
        raise SamplingError(
            f"{obj.name}: frames {outside[0]}..{outside[-1]} ({len(outside)} of {len(frames)}) are outside "
            f"its animation (action {names}, frames {lo:g}-{hi:g}; frames {lo - FRAME_SLACK:g}-{hi + FRAME_SLACK:g} "
            "are accepted)")
