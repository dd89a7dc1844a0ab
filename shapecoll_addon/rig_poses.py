"""Generated poses for two static rigged characters (issue 14; main thread only), put on
the rigs through rig_retarget.py (driving one rig with another's poses by bone name:
retarget_action, basis_from_rotations, temporary_action...; importable from here too).

sample_rig_poses(context, source_obj, target_obj, n_poses=12, seed=0, uv_name="") -> RigPoseSamples
    both characters in their rest pose and n generated poses (core.rig_pose_generator decides
    the rotations, in each character's own left/back/up frame, so characters standing turned
    differently get the same poses; each bone's rotation is applied relative to its rest
    orientation, through basis_from_rotations). Samples of mode "RIG_POSES": shape 0 is the
    armatures' rest pose, shape i the i-th pose on both. The user's scene is not touched:
    each character's armature (with a copy of its armature data, its animation dropped,
    Pose Position on) and meshes are copied into a temporary scene, posed and evaluated
    there, and everything temporary is removed (a .blend saved before and after is
    byte-identical: tests/test_rig_pose_sampling.py).
rig_pose_support(source_obj, target_obj, scene) -> (BoneMap or None, why not)
    whether two characters can be put in rig poses (each driven by one armature, bones that
    correspond by core.bone_map).
"""
from __future__ import annotations

import dataclasses

import numpy as np

import bpy
from mathutils import Matrix

from .core import retarget
from .core.bone_map import BoneMap, map_bones, side_of  # noqa: F401  (rig_poses.side_of: tests)
from .core.errors import ShapeCollError
from .core.rig_pose_generator import (DEFAULT_POSES, DEFAULT_RADIUS, PoseSet, Skeleton, generate_poses,
                                      posable_parts, segment_distances, world_rotations)
from .rig_retarget import (armature_rest, basis_from_rotations, bone_pairs, pose_matrices,  # noqa: F401
                           retarget_action, temporary_action)


def driving_armature(obj, scene=None):
    """The armature driving character `obj`: obj itself when it is one, else the one armature
    deforming every mesh of it; None otherwise (no armature, or several)."""
    from .sampling import character_meshes
    from .skin import deforming_armatures

    if obj is None:
        return None
    if obj.type == "ARMATURE":
        return obj
    rigs = set()
    for ob in character_meshes(obj, scene):
        found = deforming_armatures(ob)
        if not found:
            return None
        rigs.update(found)
    return next(iter(rigs)) if len(rigs) == 1 else None


def rig_pose_support(source_obj, target_obj, scene=None) -> tuple[BoneMap | None, str]:
    """(bone map, "") when the two characters can be put in the same rig poses, else
    (bone map or None, one line saying why not)."""
    rigs = [driving_armature(o, scene) for o in (source_obj, target_obj)]
    for o, r in zip((source_obj, target_obj), rigs):
        if r is None:
            return None, f"{o.name} is not driven by one armature"
    bm = map_bones([b.name for b in rigs[0].data.bones], [b.name for b in rigs[1].data.bones])
    if not bm.corresponds:
        return bm, f"the bones of {rigs[0].name} and {rigs[1].name} do not correspond ({bm.reason})"
    if not (any(s > 0 for s in bm.sides) and any(s < 0 for s in bm.sides)):
        return bm, f"the corresponding bones of {rigs[0].name} and {rigs[1].name} name no left and right sides"
    parts = posable_parts([a for a, _ in bm.pairs], bm.sides)
    if len(parts) < 2:
        return bm, (f"the corresponding bones of {rigs[0].name} and {rigs[1].name} name {len(parts)} body part(s) "
                    "the poses can move (spine, head, arms, legs: names such as Spine, LeftArm, thigh.L)")
    return bm, ""


@dataclasses.dataclass
class RigPoseSamples:
    """sample_a, sample_b: sampling.Sample of mode "RIG_POSES" (labels "rest", "pose 1"...;
    shape i is the same pose on both sides); bone_map: core BoneMap of the two armatures;
    poses: core PoseSet; info: the report's numbers {n_generated_poses, bone_map_size,
    posed_bones, pose_candidates, pose_rejected, pose_spread, seed}."""

    sample_a: object
    sample_b: object
    bone_map: BoneMap
    poses: PoseSet
    info: dict = dataclasses.field(default_factory=dict)


class _Stage:
    """A temporary scene holding a copy of each character (armature object and data, meshes),
    posed freely; close() removes everything it made."""

    def __init__(self, context, rigs_meshes):
        self.context = context
        user = context.scene
        self.objects, self.armatures, self.sides = [], [], []
        self.scene = bpy.data.scenes.new("shapecoll_rig_poses")
        self.scene.frame_current, self.scene.frame_subframe = user.frame_current, user.frame_subframe
        try:
            for rig, meshes in rigs_meshes:
                rc = rig.copy()
                self.objects.append(rc)
                rc.data = rig.data.copy()
                self.armatures.append(rc.data)
                rc.animation_data_clear()
                rc.parent = None
                rc.matrix_world = rig.matrix_world.copy()
                rc.data.pose_position = "POSE"
                self.scene.collection.objects.link(rc)
                copies = []
                for ob in meshes:
                    mc = ob.copy()
                    self.objects.append(mc)
                    for mod in mc.modifiers:
                        if mod.type == "ARMATURE" and mod.object == rig:
                            mod.object = rc
                    if ob.parent == rig:
                        mc.parent = rc
                    else:
                        mc.parent = None
                        mc.matrix_world = ob.matrix_world.copy()
                    self.scene.collection.objects.link(mc)
                    copies.append(mc)
                self.sides.append((rc, copies))
            with context.temp_override(scene=self.scene, view_layer=self.scene.view_layers[0]):
                self.depsgraph = context.evaluated_depsgraph_get()
        except BaseException:
            self.close()
            raise

    def pose(self, side: int, world_rot: dict) -> None:
        """Pose side `side`'s armature copy: bone n turned by world_rot[n] relative to rest."""
        rc = self.sides[side][0]
        for name, M in basis_from_rotations(rc, world_rot).items():
            rc.pose.bones[name].matrix_basis = Matrix(M.tolist())

    def positions(self, side: int) -> np.ndarray:
        """(n, 3) float32 world positions of side `side`'s meshes as posed, joined in order."""
        from .sampling import evaluate_character

        self.depsgraph.update()
        return evaluate_character(self.context, self.sides[side][1], with_topology=False,
                                  depsgraph=self.depsgraph).positions

    def close(self) -> None:
        for ob in self.objects:
            bpy.data.objects.remove(ob)
        for arm in self.armatures:
            bpy.data.armatures.remove(arm)
        self.objects, self.armatures = [], []
        if self.scene is not None:
            bpy.data.scenes.remove(self.scene)
            self.scene = None


def _bone_ends(rig, rest: np.ndarray, parents: np.ndarray) -> np.ndarray:
    """(m, 3) armature-space end of each bone: the mean head of its children, else its tail
    (or, when the tail is far off as glTF imports leave it, a quarter of the parent bone on)."""
    heads = rest[:, :3, 3]
    tails = np.array([b.tail_local[:] for b in rig.data.bones], float).reshape(-1, 3)
    size = float(np.ptp(heads, axis=0).max()) if len(heads) else 0.0
    ends = tails.copy()
    for i in range(len(heads)):
        kids = np.flatnonzero(parents == i)
        if len(kids):
            ends[i] = heads[kids].mean(0)
        elif np.linalg.norm(tails[i] - heads[i]) > 0.5 * size and parents[i] >= 0:
            ends[i] = heads[i] + 0.25 * (heads[i] - heads[parents[i]])
    return ends


def _pair_parents(parents: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """Parents within the bone subset `sel`: the nearest selected ancestor, -1 if none."""
    where = {int(b): k for k, b in enumerate(sel)}
    out = np.full(len(sel), -1, np.int64)
    for k, b in enumerate(sel):
        p = int(parents[b])
        while p >= 0 and p not in where:
            p = int(parents[p])
        out[k] = where.get(p, -1)
    return out


def _skeleton(rig, bm: BoneMap, side: str, rest_world: np.ndarray, sample) -> tuple[Skeleton, np.ndarray]:
    """(core Skeleton of the bone pairs on one side ("a" or "b"), its character frame in
    world space); capsule radii from the vertices each pair dominates in the rest pose."""
    names, rest, parents = armature_rest(rig)
    index = {n: i for i, n in enumerate(names)}
    sel = np.array([index[p[0 if side == "a" else 1]] for p in bm.pairs])
    W = np.array(rig.matrix_world, float)
    to_world = lambda X: X @ W[:3, :3].T + W[:3, 3]  # noqa: E731
    heads, ends = to_world(rest[sel, :3, 3]), to_world(_bone_ends(rig, rest, parents)[sel])
    frame = retarget.character_frame(heads, np.asarray(bm.sides))
    radii = np.full(len(sel), np.nan)
    if sample.bone_weights is not None:
        labels = bm.dominant_pairs(sample.bone_weights, sample.bone_names, side)
        for j in range(len(sel)):
            v = np.flatnonzero(labels == j)
            if len(v) >= 8:
                pts = rest_world[v]
                radii[j] = float(np.median(segment_distances(pts, pts, np.repeat(heads[j][None], len(v), 0),
                                                             np.repeat(ends[j][None], len(v), 0))))
    height = float(np.ptp(((heads - heads[0]) @ frame)[:, 2]))
    radii[~np.isfinite(radii)] = DEFAULT_RADIUS * max(height, 1e-12)
    pair_names = [p[0 if side == "a" else 1] for p in bm.pairs]
    return Skeleton.from_world(pair_names, _pair_parents(parents, sel), heads, ends, frame,
                               sides=np.asarray(bm.sides), radii=radii), frame


def sample_rig_poses(context, source_obj, target_obj, n_poses: int = DEFAULT_POSES, seed: int = 0,
                     uv_name: str = "") -> RigPoseSamples:
    """Both characters in their rest pose and `n_poses` generated poses (module docstring).
    Raises ShapeCollError naming the characters when they cannot be put in rig poses."""
    from .sampling import character_meshes, sample_character, shape_hash

    scene = context.scene
    bm, why = rig_pose_support(source_obj, target_obj, scene)
    if why:
        raise ShapeCollError(f"rig poses: {why}")
    rigs = [driving_armature(o, scene) for o in (source_obj, target_obj)]
    statics = [sample_character(context, source_obj, "STATIC", uv_name=uv_name),
               sample_character(context, target_obj, "STATIC")]
    stage = _Stage(context, [(r, character_meshes(o, scene)) for r, o in zip(rigs, (source_obj, target_obj))])
    try:
        positions = []
        for k in range(2):
            stage.pose(k, {})
            positions.append([stage.positions(k)])
            if len(positions[k][0]) != statics[k].n_vertices:
                raise ShapeCollError(f"rig poses: {statics[k].character} has {len(positions[k][0])} vertices in its "
                                     f"rest pose and {statics[k].n_vertices} as it stands (modifiers change the mesh "
                                     "with the pose)")
        (sa, fa), (sb, fb) = (_skeleton(rigs[k], bm, "ab"[k], positions[k][0], statics[k]) for k in range(2))
        sb.roles = list(sa.roles)  # a pair has one role (read from A's names)
        poses = generate_poses(sa, sb, n=n_poses, seed=seed)
        for k, frame in enumerate((fa, fb)):
            names = [p[k] for p in bm.pairs]
            for Q in world_rotations(poses, frame):
                stage.pose(k, dict(zip(names, Q)))
                positions[k].append(stage.positions(k))
    finally:
        stage.close()
    labels = ["rest"] + [f"pose {i + 1}" for i in range(poses.n)]
    out = []
    for static, pos in zip(statics, positions):
        P = np.stack(pos).astype(np.float32)
        out.append(dataclasses.replace(static, mode="RIG_POSES", labels=list(labels), positions=P,
                                       hashes=[shape_hash(x) for x in P], marker_labels={}))
    info = {"n_generated_poses": poses.n, "bone_map_size": bm.size, "posed_bones": int(poses.posed.sum()),
            "pose_candidates": poses.candidates, "pose_rejected": poses.rejected, "pose_spread": poses.spread,
            "seed": int(seed)}
    return RigPoseSamples(out[0], out[1], bm, poses, info)
