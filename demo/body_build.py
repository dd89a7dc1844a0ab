"""The bpy steps of one embedded body: its armature, its metaball mesh (one closed piece), the
skin weights (skin_weights: (n, n_bones) in BONE_NAMES order) and the keyed poses."""
from __future__ import annotations

import math

import bpy
import numpy as np
from mathutils import Matrix

from .body_poses import FRAMES, POSES
from .body_specs import _PARENT, BONE_NAMES, BodySpec
from .bpy_helpers import _make_active

# surface radius of a lone metaball element relative to its radius (stiffness 2, threshold 0.6)
_META_SHRINK = math.sqrt(1.0 - (0.6 / 2.0) ** (1.0 / 3.0))


def _build_armature(spec: BodySpec, scene, location) -> bpy.types.Object:
    arm_data = bpy.data.armatures.new(f"{spec.name}_rig")
    arm = bpy.data.objects.new(f"{spec.name}_rig", arm_data)
    scene.collection.objects.link(arm)
    arm.location = location
    _make_active(arm)
    bpy.ops.object.mode_set(mode="EDIT")
    P = spec.joints
    for name in BONE_NAMES:
        h, t, _ = spec.bones[name]
        eb = arm_data.edit_bones.new(name)
        eb.head, eb.tail = P[h], P[t]
        eb.roll = 0.0
    for name, parent in _PARENT.items():
        arm_data.edit_bones[name].parent = arm_data.edit_bones[parent]
    bpy.ops.object.mode_set(mode="OBJECT")
    for pb in arm.pose.bones:
        pb.rotation_mode = "QUATERNION"
    return arm


def _metaball_mesh(spec: BodySpec, scene) -> bpy.types.Mesh:
    """One closed connected mesh from the spec's capsules (metaballs, converted)."""
    mb = bpy.data.metaballs.new(f"{spec.name}_meta")
    mb.resolution = mb.render_resolution = spec.resolution
    mb.threshold = 0.6
    for a, b, radius in spec.blobs:
        a, b = np.asarray(a, float), np.asarray(b, float)
        length = float(np.linalg.norm(b - a))
        e = mb.elements.new(type="CAPSULE" if length > 1e-6 else "BALL")
        e.co = (a + b) / 2
        e.radius = radius / _META_SHRINK
        e.stiffness = 2.0
        if length > 1e-6:
            e.size_x = length / 2
            d = (b - a) / length
            from mathutils import Vector
            e.rotation = Vector((1, 0, 0)).rotation_difference(Vector(d))
    ob = bpy.data.objects.new(f"{spec.name}_meta", mb)
    scene.collection.objects.link(ob)
    dg = bpy.context.evaluated_depsgraph_get()
    me = bpy.data.meshes.new_from_object(ob.evaluated_get(dg))
    me.name = spec.name
    bpy.data.objects.remove(ob)
    bpy.data.metaballs.remove(mb)
    _keep_largest_piece(me)
    return me


def _keep_largest_piece(me: bpy.types.Mesh) -> None:
    """Remove every connected piece but the largest (metaballs can leave specks)."""
    import bmesh
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    n = len(me.vertices)
    e = np.empty(len(me.edges) * 2, np.int64)
    me.edges.foreach_get("vertices", e)
    e = e.reshape(-1, 2)
    g = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(n, n))
    ncomp, label = connected_components(g, directed=False)
    if ncomp == 1:
        return
    keep = np.argmax(np.bincount(label))
    bm = bmesh.new()
    bm.from_mesh(me)
    bm.verts.ensure_lookup_table()
    bmesh.ops.delete(bm, geom=[bm.verts[i] for i in np.flatnonzero(label != keep)], context="VERTS")
    bm.to_mesh(me)
    bm.free()


def _segment_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(ab @ ab, 1e-12), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def skin_weights(spec: BodySpec, vertices: np.ndarray, power: float = 8.0, top: int = 3) -> np.ndarray:
    """(n, n_bones) weights in BONE_NAMES order: inverse power of the distance to each bone
    segment relative to that bone's radius, the `top` largest kept, rows summing to 1."""
    P = {k: np.array(v, float) for k, v in spec.joints.items()}
    d = np.stack([_segment_distance(vertices, P[spec.bones[b][0]], P[spec.bones[b][1]]) / spec.bones[b][2]
                  for b in BONE_NAMES], axis=1)
    w = np.maximum(d, 1e-3) ** -power
    if top < w.shape[1]:
        cut = np.sort(w, axis=1)[:, -top][:, None]
        w = np.where(w >= cut, w, 0.0)
    w /= w.sum(1, keepdims=True)
    w[w < 0.01] = 0.0
    return w / w.sum(1, keepdims=True)


def _skin(obj, arm, spec: BodySpec) -> None:
    me = obj.data
    v = np.empty(len(me.vertices) * 3)
    me.vertices.foreach_get("co", v)
    w = skin_weights(spec, v.reshape(-1, 3))
    for bi, name in enumerate(BONE_NAMES):
        vg = obj.vertex_groups.new(name=name)
        for i in np.flatnonzero(w[:, bi] > 0):
            vg.add([int(i)], float(w[i, bi]), "REPLACE")
    mod = obj.modifiers.new("Armature", "ARMATURE")
    mod.object = arm
    obj.parent = arm


def _animate(arm, spec: BodySpec, order: list[int]) -> bpy.types.Action:
    """Key pose order[f-1] of POSES on frame f (every bone keyed on every frame)."""
    names = list(POSES)
    for frame, pose_index in zip(FRAMES, order):
        pose = POSES[names[pose_index]]
        for pb in arm.pose.bones:
            rb = np.array(pb.bone.matrix_local.to_3x3())
            w = pose.get(pb.name, np.eye(3))
            pb.rotation_quaternion = Matrix((rb.T @ w @ rb).tolist()).to_quaternion()
            pb.keyframe_insert("rotation_quaternion", frame=frame)
            if pb.name == "hips":
                t = np.asarray(pose.get("loc", (0, 0, 0)), float) * spec.height
                pb.location = rb.T @ t
                pb.keyframe_insert("location", frame=frame)
    action = arm.animation_data.action
    action.name = f"{spec.name}_poses"
    return action

