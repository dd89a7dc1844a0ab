"""Driving one rig with another's poses by bone name (main thread only).

Drive rig B with per-bone world rotations relative to rest: for every pair of corresponding
bones (core.bone_map, or equal names), B's bone gets the rotation that A's bone has relative to
A's rest pose, in world space, on top of B's own rest (the matrices are core.retarget's). This
carries a clip between rigs whose bones' local axes differ (raw local channels would twist the
limbs), and it is how generated poses are put on a static rigged character (rig_poses.py).

retarget_action(context, source_arm, target_arm, frames, pairs=None, name=None) -> Action
    a new action with one slot for target_arm, keying every bone of target_arm at `frames`
    with the pose A has at those frames (read by setting the scene's frame; the frame is
    restored). Nothing is assigned: the caller assigns it (`temporary_action`) or keeps it.
basis_from_rotations(target_arm, world_rot, root_offset=None) -> {bone: 4x4 basis}
    the pose-bone basis matrices for given per-bone world rotations relative to rest (a
    pose generator's entry point: rotations in, basis out, nothing written).
temporary_action(target_arm, action, remove=True)
    context manager: assigns the action (its first slot) to target_arm with the NLA muted,
    yields, then puts back the previous action, slot, NLA mute flags and the pose channels,
    and removes the action (remove=True), so the user's file is as it was.
"""
from __future__ import annotations

from contextlib import contextmanager

import numpy as np

import bpy
from mathutils import Euler, Matrix

from .core import retarget
from .core.bone_map import map_bones, side_of
from .core.errors import ShapeCollError


def armature_rest(arm) -> tuple[list, np.ndarray, np.ndarray]:
    """(bone names, rest matrices (m, 4, 4) in armature space, parent indices (m,), -1 for roots)."""
    bones = list(arm.data.bones)
    names = [b.name for b in bones]
    index = {n: i for i, n in enumerate(names)}
    rest = np.array([np.array(b.matrix_local) for b in bones], float).reshape(-1, 4, 4)
    parents = np.array([index[b.parent.name] if b.parent is not None else -1 for b in bones], np.int64)
    return names, rest, parents


def pose_matrices(arm, names) -> np.ndarray:
    """(m, 4, 4) current pose matrices (armature space) of the bones `names`."""
    return np.array([np.array(arm.pose.bones[n].matrix) for n in names], float).reshape(-1, 4, 4)


def bone_pairs(source_arm, target_arm) -> list[tuple[str, str]]:
    """(bone of source, bone of target) pairs: core.bone_map on all bones of the two armatures."""
    return list(map_bones([b.name for b in source_arm.data.bones], [b.name for b in target_arm.data.bones]).pairs)


def basis_from_rotations(target_arm, world_rot: dict, root_offset=None) -> dict:
    """{bone name: (4, 4) basis} for every bone of target_arm, giving bone n the world rotation
    relative to rest world_rot[n] (3, 3) (identity when absent) and moving root bones by
    root_offset (3,) in world space (None: not at all)."""
    names, rest, parents = armature_rest(target_arm)
    Q = np.stack([np.asarray(world_rot.get(n, np.eye(3)), float) for n in names]) if names else np.zeros((0, 3, 3))
    basis = retarget.retarget_basis(np.array(target_arm.matrix_world), rest, parents, Q, root_offset)
    return dict(zip(names, basis))


def _turn(source_arm, target_arm, rest_a, rest_b, idx_a, idx_b, sides) -> np.ndarray:
    """World rotation from the source's rest facing to the target's (identity when the pairs
    have no left and right bones to tell)."""
    heads = []
    for arm, rest, idx in ((source_arm, rest_a, idx_a), (target_arm, rest_b, idx_b)):
        W = np.array(arm.matrix_world)
        heads.append(rest[idx, :3, 3] @ W[:3, :3].T + W[:3, 3])
    try:
        return retarget.turn_between(retarget.character_frame(heads[0], sides),
                                     retarget.character_frame(heads[1], sides))
    except ShapeCollError:
        return np.eye(3)


def _source_state(source_arm, names_a, rest_a, roots_a, W_a):
    """Per-bone world rotations relative to rest of the source at the current frame, and its
    root's world displacement from rest."""
    pose = pose_matrices(source_arm, names_a)
    Q = retarget.world_rotations_relative_to_rest(W_a, rest_a, pose)
    r = roots_a[0]
    disp = (W_a @ np.append(pose[r][:3, 3], 1.0))[:3] - (W_a @ np.append(rest_a[r][:3, 3], 1.0))[:3]
    return Q, disp


def _channels(pb):
    mode = pb.rotation_mode
    if mode == "QUATERNION":
        return "rotation_quaternion", 4
    if mode == "AXIS_ANGLE":
        return "rotation_axis_angle", 4
    return "rotation_euler", 3


def _rotation_values(pb, R: Matrix, prev):
    mode = pb.rotation_mode
    if mode == "QUATERNION":
        q = R.to_quaternion()
        if prev is not None and np.dot(prev, q[:]) < 0:
            q.negate()
        return list(q)
    if mode == "AXIS_ANGLE":
        axis, angle = R.to_quaternion().to_axis_angle()
        return [angle, *axis]
    e = R.to_euler(mode) if prev is None else R.to_euler(mode, Euler(prev, mode))
    return list(e)


def retarget_action(context, source_arm, target_arm, frames, pairs=None, name: str | None = None):
    """A new action keying target_arm at `frames` with source_arm's poses there (module doc).

    pairs: [(source bone, target bone)] (None: `bone_pairs`); bones of the target in no pair
    are keyed at their rest pose relative to their parent. The root bones of the target move
    by the source root's world displacement from rest times the ratio of the two roots' rest
    heights. When the two rigs stand turned differently in rest (C: the turn from A's rest
    frame of paired bones to B's, core.retarget.character_frame), B's bones get Q C^T: B first
    turns to face the way A faced in rest, then takes A's rotations, so an arm raised forward
    on A is raised forward on B and both face the same way. The scene's frame is restored; no
    pose channel of either armature is written."""
    scene = context.scene
    pairs = bone_pairs(source_arm, target_arm) if pairs is None else list(pairs)
    names_a, rest_a, parents_a = armature_rest(source_arm)
    names_b, rest_b, parents_b = armature_rest(target_arm)
    ia, ib = {n: i for i, n in enumerate(names_a)}, {n: i for i, n in enumerate(names_b)}
    pairs = [(a, b) for a, b in pairs if a in ia and b in ib]
    roots_a = [i for i, p in enumerate(parents_a) if p < 0]
    roots_b = [i for i, p in enumerate(parents_b) if p < 0]
    W_b = np.array(target_arm.matrix_world)
    C = _turn(source_arm, target_arm, rest_a, rest_b, [ia[a] for a, _ in pairs], [ib[b] for _, b in pairs],
              [side_of(a) or side_of(b) for a, b in pairs])
    frames = [int(f) for f in frames]
    old = (scene.frame_current, scene.frame_subframe)
    keyed = {n: [] for n in names_b}
    try:
        for f in frames:
            scene.frame_set(f)
            W_a = np.array(source_arm.matrix_world)
            Q_a, disp = _source_state(source_arm, names_a, rest_a, roots_a, W_a)
            ratio = retarget.root_height_ratio(W_a, rest_a[roots_a[0]], W_b, rest_b[roots_b[0]])
            world_rot = {b: Q_a[ia[a]] @ C.T for a, b in pairs}
            basis = basis_from_rotations(target_arm, world_rot, ratio * disp)
            for n in names_b:
                keyed[n].append(basis[n])
    finally:
        scene.frame_set(old[0], subframe=old[1])
    return _write_action(target_arm, frames, keyed, name or f"{target_arm.name}_from_{source_arm.name}")


def _write_action(target_arm, frames, keyed: dict, name: str):
    act = bpy.data.actions.new(name)
    slot = act.slots.new(id_type="OBJECT", name=target_arm.name)
    strip = act.layers.new("Layer").strips.new(type="KEYFRAME")
    bag = strip.channelbag(slot, ensure=True)
    fr = np.asarray(frames, float)
    for n, mats in keyed.items():
        pb = target_arm.pose.bones[n]
        path, k = _channels(pb)
        loc, rot, prev = [], [], None
        for M in mats:
            loc.append(M[:3, 3])
            prev = _rotation_values(pb, Matrix(M[:3, :3].tolist()), prev)
            rot.append(prev)
        for prop, values in ((f'pose.bones["{n}"].location', np.array(loc)),
                             (f'pose.bones["{n}"].{path}', np.array(rot)),
                             (f'pose.bones["{n}"].scale', np.ones((len(fr), 3)))):
            for c in range(values.shape[1]):
                fc = bag.fcurves.new(prop, index=c, group_name=n)
                fc.keyframe_points.add(len(fr))
                fc.keyframe_points.foreach_set("co", np.column_stack([fr, values[:, c]]).ravel())
                fc.update()
    return act


def _pose_channels(arm) -> dict:
    return {pb.name: (tuple(pb.location), tuple(pb.rotation_quaternion), tuple(pb.rotation_euler),
                      tuple(pb.rotation_axis_angle), tuple(pb.scale)) for pb in arm.pose.bones}


def _set_pose_channels(arm, saved: dict) -> None:
    for n, (loc, quat, eul, aa, scale) in saved.items():
        pb = arm.pose.bones[n]
        pb.location, pb.rotation_quaternion, pb.rotation_euler = loc, quat, eul
        pb.rotation_axis_angle, pb.scale = aa, scale


@contextmanager
def temporary_action(target_arm, action, remove: bool = True):
    """Assign `action` to target_arm (NLA muted) for the duration of the block (module doc)."""
    created = target_arm.animation_data is None
    ad = target_arm.animation_data or target_arm.animation_data_create()
    saved = (ad.action, ad.action_slot if ad.action is not None else None, [t.mute for t in ad.nla_tracks],
             _pose_channels(target_arm))
    try:
        for t in ad.nla_tracks:
            t.mute = True
        ad.action = action
        if len(action.slots):
            ad.action_slot = action.slots[0]
        yield action
    finally:
        ad.action = saved[0]
        if saved[0] is not None and saved[1] is not None:
            ad.action_slot = saved[1]
        for t, m in zip(ad.nla_tracks, saved[2]):
            t.mute = m
        _set_pose_channels(target_arm, saved[3])
        if created:
            target_arm.animation_data_clear()
        if remove:
            bpy.data.actions.remove(action)
