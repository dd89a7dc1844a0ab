"""Generated poses for two rigs whose bones correspond (issue 14): which rotations (no bpy).

Two rigged characters in their rest poses give the collection path nothing to match; their
armatures can put both in the *same* poses. This module decides those poses and does the
rotation bookkeeping, on arrays:

- `Skeleton`: one rig's bones (those of the bone pairs, in pair order) in its character
  frame (core.retarget.character_frame: X = the character's left, Y = its back, Z = up;
  origin at the root, unit = the rest skeleton's height), so that two rigs facing different
  ways (or whose armature spaces differ, as glTF imports do) get the same poses;
- `generate_poses(skel_a, skel_b, n, seed)`: n poses, each one rotation per bone pair relative
  to rest in the character frame (absolute: the bone's rest orientation turned by it gives
  its posed orientation), applied identically to both rigs. Candidates: natural ranges per
  role (RANGES: limbs more than the spine; spine and neck bends shared by their bones),
  several body parts active per pose, rejected when bones come closer than in the rest pose
  (capsules of `Skeleton.radii`). About n/3 key poses are chosen among 8n candidates by
  farthest-point sampling of the posed joints (a pose close to another one's mirror image
  counts as close: it would let a left/right swap fit), and the n poses walk a path rest ->
  key 1 -> key 2 ... (each bone's rotation interpolated), like an animation. Why a path:
  the matching recovers the order of poses whose distances differ (neighbours close, far
  ones far); 12 farthest-point poses, nearly equidistant in shape space, were matched
  10.2 / 13 on average over 5 seeds on the embedded bodies, the path 13 / 13 every time;
- `world_rotations(poses, frame)`: one rig's per-bone world rotations relative to rest, what
  core.retarget.retarget_basis (shapecoll_addon.rig_poses.basis_from_rotations) turns into
  pose-bone bases.

Skeleton, bone_role and segment_distances live in rig_skeleton.py, the path and
world_rotations in rig_pose_path.py; all are importable from here.

Roles and sides come from the bone names as core.bone_map reads them (Mixamo, Rigify,
Unreal, DAZ... conventions). A rotation W "relative to rest" of bone b maps its rest
orientation to its posed one in one space: posed_b = W_b rest_b. Angles are degrees.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import ShapeCollError
from .retarget import hierarchy_order
from .rig_pose_path import _path, key_count, segment_lengths, world_rotations  # noqa: F401
from .rig_skeleton import DEFAULT_RADIUS, POSED_ROLES, Skeleton, bone_role, segment_distances  # noqa: F401

DEFAULT_POSES = 12
MIN_POSES, MAX_POSES = 2, 40
POOL_FACTOR = 8  # candidates per wanted pose
CLEARANCE = 0.9  # posed bone-bone distance >= CLEARANCE * min(rest distance, r_i + r_j)
GROUPS = ("spine", "head", "arm.L", "arm.R", "leg.L", "leg.R")
QUIET = 0.2  # amplitude of the body parts a pose leaves (nearly) alone
# ranges in degrees per role and motion (relative to the parent, in the rest pose's axes; the
# upper arm's "elevation"/"forward" are absolute targets, see _local_rotation). Kept below the
# joints' extremes: linear-blend skinning folds the surface into itself at a strongly bent
# hip, knee, elbow or armpit (measured with mathutils' BVH overlap on the embedded bodies)
RANGES = {
    "spine": {"twist": (-35, 35), "flex": (-15, 35), "side": (-25, 25)},
    "head": {"twist": (-50, 50), "flex": (-25, 35), "side": (-20, 20)},
    "clavicle": {"forward": (-10, 15), "up": (-5, 20)},
    "upper_arm": {"elevation": (-50, 75), "forward": (-25, 85), "twist": (-50, 50)},
    "forearm": {"flex": (0, 100), "twist": (-40, 40)},
    "hand": {"forward": (-20, 20), "up": (-35, 35)},
    "thigh": {"out": (-10, 35), "forward": (-20, 75), "twist": (-30, 30)},
    "shin": {"flex": (0, 95)},
    "foot": {"up": (-30, 30)},
}


# ----------------------------------------------------------------------------- rotations

def axis_angle(axis: np.ndarray, degrees: float) -> np.ndarray:
    """(3, 3) rotation by `degrees` about `axis` (right hand; any length but zero)."""
    a = np.asarray(axis, float)
    a = a / np.linalg.norm(a)
    t = np.radians(degrees)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * (K @ K)


def swing(d: np.ndarray, toward: np.ndarray, degrees: float) -> np.ndarray:
    """Rotation turning direction d toward direction `toward` by `degrees` (away if negative),
    about their common normal."""
    ax = np.cross(d, toward)
    if np.linalg.norm(ax) < 1e-9:
        ax = np.cross(d, [1.0, 0, 0]) if abs(d[0]) < 0.9 else np.cross(d, [0, 1.0, 0])
    return axis_angle(ax, degrees)


# ----------------------------------------------------------------------------- poses

@dataclass
class PoseSet:
    """rotations (n, m, 3, 3): per pose and bone pair, the rotation relative to rest in the
    character frame; names: the bone pairs [(bone of A, bone of B)]; posed (m,) bool: bones
    the poses turn; spread: {"min_distance", "median_distance", "keys"} of the poses and the
    rest pose (posed-joint distances, unit height, mirror images counted as close; keys: the
    key poses of the path);
    candidates, rejected: pool size and poses refused for bringing bones too close."""

    rotations: np.ndarray
    names: list
    posed: np.ndarray
    spread: dict = field(default_factory=dict)
    candidates: int = 0
    rejected: int = 0
    seed: int = 0

    @property
    def n(self) -> int:
        return int(len(self.rotations))


class _Clearance:
    """The self-intersection proxy of one skeleton: posed bone capsules must stay at least
    CLEARANCE * min(rest distance, r_i + r_j) apart (pairs close in the rest pose may stay so)."""

    def __init__(self, skel: Skeleton, bones: np.ndarray):
        self.skel = skel
        i, j = np.triu_indices(len(bones), 1)
        self.i, self.j = bones[i], bones[j]
        rest = segment_distances(skel.heads[self.i], skel.ends[self.i], skel.heads[self.j], skel.ends[self.j])
        self.need = CLEARANCE * np.minimum(rest, skel.radii[self.i] + skel.radii[self.j])

    def ok(self, W: np.ndarray) -> bool:
        P, E = self.skel.posed_joints(W)
        d = segment_distances(P[self.i], E[self.i], P[self.j], E[self.j])
        return bool((d >= self.need - 1e-9).all())


def posable_parts(names, sides) -> set:
    """The body parts (GROUPS) that bones `names` with `sides` (+1/-1/0) let the poses move;
    generate_poses needs at least two."""
    return {g for g in (_group(bone_role(n), int(s)) for n, s in zip(names, sides)) if g is not None}


def _group(role: str, side: int) -> str | None:
    if role == "spine":
        return "spine"
    if role in ("neck", "head"):
        return "head"
    s = "L" if side > 0 else "R" if side < 0 else None
    if s is None:
        return None
    if role in ("clavicle", "upper_arm", "forearm", "hand"):
        return f"arm.{s}"
    if role in ("thigh", "shin", "foot"):
        return f"leg.{s}"
    return None


def _uniform(rng, lo, hi, scale):
    return float(rng.uniform(lo, hi)) * scale


def _local_rotation(role, side, d, amp, rng, n_chain) -> np.ndarray:
    """One bone's rotation relative to its parent (world axes of the rest pose), by role
    (RANGES). d: its rest direction (unit, character frame); amp: 1 (active part) or QUIET;
    n_chain: bones sharing this role's bend (spine, neck+head)."""
    X, Z = np.array([1.0, 0, 0]), np.array([0, 0, 1.0])
    F, B = np.array([0, -1.0, 0]), np.array([0, 1.0, 0])
    out_ = side * X if side else X
    r = RANGES.get("head" if role in ("neck", "head") else role, {})

    def u(motion):
        return _uniform(rng, *r[motion], amp)

    if role in ("spine", "neck", "head"):  # twist about up, bend forward, bend to the left
        return axis_angle(Z, u("twist") / n_chain) @ axis_angle(X, u("flex") / n_chain) @ axis_angle(B, u("side") / n_chain)
    if role == "clavicle":
        return swing(d, F, u("forward")) @ swing(d, Z, u("up"))
    if role == "upper_arm":
        # absolute targets: elevation above the horizontal and swing forward from the side,
        # so A-pose and T-pose rests get the same kind of arm positions
        e0 = np.degrees(np.arcsin(np.clip(d @ Z, -1, 1)))
        h0 = np.degrees(np.arctan2(d @ F, d @ out_))
        e = e0 + amp * (float(rng.uniform(*r["elevation"])) - e0)
        h = h0 + amp * (float(rng.uniform(*r["forward"])) - h0)
        R = swing(d, Z, e - e0)
        R = axis_angle(-side * Z if side else -Z, h - h0) @ R
        return axis_angle(R @ d, u("twist")) @ R
    if role == "forearm":
        return swing(d, F, u("flex")) @ axis_angle(d, u("twist"))
    if role == "hand":
        return swing(d, F, u("forward")) @ swing(d, Z, u("up"))
    if role == "thigh":
        return swing(d, out_, u("out")) @ swing(d, F, u("forward")) @ axis_angle(d, u("twist"))
    if role == "shin":
        return swing(d, B, u("flex"))
    if role == "foot":
        return swing(d, Z, u("up"))
    return np.eye(3)


def _directions(a: Skeleton, b: Skeleton | None) -> np.ndarray:
    def unit(s):
        v = s.ends - s.heads
        n = np.linalg.norm(v, axis=1, keepdims=True)
        return np.where(n > 1e-12, v / np.maximum(n, 1e-300), 0.0)

    d = unit(a) + (unit(b) if b is not None else 0.0)
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return np.where(n > 1e-12, d / np.maximum(n, 1e-300), np.array([0, 0, 1.0]))


def _candidate(skel: Skeleton, dirs: np.ndarray, rng) -> np.ndarray:
    """(m, 3, 3) rotations relative to rest of one random pose (character frame)."""
    m = len(skel.names)
    groups = [_group(r, s) if r in POSED_ROLES else None for r, s in zip(skel.roles, skel.sides)]
    present = [g for g in GROUPS if g in groups]
    active = {g: rng.random() < 0.5 for g in present}
    if sum(active.values()) < min(2, len(present)):  # at least two parts move a lot
        for g in rng.permutation(present)[:2]:
            active[str(g)] = True
    amp = {g: 1.0 if active[g] else QUIET for g in present}
    chain = {"spine": sum(g == "spine" for g in groups), "head": sum(g == "head" for g in groups)}
    # one draw per (part, role): the bones of a chain (Spine, Spine1, Spine2) bend together
    seeds = {}
    L = np.tile(np.eye(3), (m, 1, 1))
    for b in range(m):
        g = groups[b]
        if g is None:
            continue
        key = (g, skel.roles[b] if g not in chain else g)
        if key not in seeds:
            seeds[key] = int(rng.integers(2 ** 31))
        L[b] = _local_rotation(skel.roles[b], int(skel.sides[b]), dirs[b], amp[g], np.random.default_rng(seeds[key]),
                               max(chain.get(g, 1), 1))
    W = np.empty_like(L)
    for b in hierarchy_order(skel.parents):
        p = int(skel.parents[b])
        W[b] = L[b] if p < 0 else W[p] @ L[b]
    return W


def _descriptor(skels, W, bones) -> np.ndarray:
    """The posed bones' heads and ends on every skeleton, stacked (k, 3)."""
    pts = []
    for s in skels:
        P, E = s.posed_joints(W)
        pts += [P[bones], E[bones]]
    return np.concatenate(pts)


def _chamfer(P: np.ndarray, Q: np.ndarray) -> float:
    d2 = (P * P).sum(1)[:, None] + (Q * Q).sum(1)[None, :] - 2 * P @ Q.T
    d = np.sqrt(np.maximum(d2, 0.0))
    return 0.5 * float(d.min(1).mean() + d.min(0).mean())


def _pose_distance(P: np.ndarray, Q: np.ndarray) -> float:
    """Distance of two posed joint sets, a mirror image (X -> -X) counting as the same pose."""
    return min(_chamfer(P, Q), _chamfer(P, Q * np.array([-1.0, 1, 1])))


def generate_poses(a: Skeleton, b: Skeleton | None = None, n: int = DEFAULT_POSES, seed: int = 0,
                   pool_factor: int = POOL_FACTOR) -> PoseSet:
    """n poses for the bone pairs of `a` (and `b`, the other rig of the pair: same bones in
    the same order), see the module docstring. Deterministic for a seed. Raises
    ShapeCollError when the bones have no posable roles or too few poses pass the checks."""
    if not (MIN_POSES <= int(n) <= MAX_POSES):
        raise ShapeCollError(f"rig poses: asked for {n} poses, use {MIN_POSES}..{MAX_POSES}")
    if b is not None and len(b.names) != len(a.names):
        raise ShapeCollError(f"rig poses: {len(a.names)} bones on one rig, {len(b.names)} on the other")
    skels = [a] if b is None else [a, b]
    posed = np.array([r in POSED_ROLES and _group(r, s) is not None for r, s in zip(a.roles, a.sides)])
    limbs = {_group(r, s) for r, s, p in zip(a.roles, a.sides, posed) if p}
    if len(limbs) < 2:
        raise ShapeCollError(f"rig poses: the corresponding bones name {len(limbs)} body part(s) the poses can "
                             "move (spine, head, arms, legs: by names such as Spine, LeftArm, thigh.L)")
    dirs = _directions(a, b)
    bones = np.flatnonzero(posed)
    checks = [_Clearance(s, bones) for s in skels]
    rng = np.random.default_rng(seed)
    cands, rejected = [], 0
    for _ in range(int(pool_factor) * int(n)):
        W = _candidate(a, dirs, rng)
        if all(c.ok(W) for c in checks):
            cands.append(W)
        else:
            rejected += 1
    if len(cands) < n:
        raise ShapeCollError(f"rig poses: only {len(cands)} of {len(cands) + rejected} candidate poses keep the "
                             f"bones apart, {n} needed")
    rest = np.tile(np.eye(3), (len(a.names), 1, 1))
    desc = [_descriptor(skels, rest, bones)] + [_descriptor(skels, W, bones) for W in cands]
    n_keys = key_count(n)
    chosen = [0]
    dmin = np.array([_pose_distance(desc[0], x) for x in desc])
    while len(chosen) < n_keys + 1:
        dmin[chosen] = -1.0
        k = int(np.argmax(dmin))
        chosen.append(k)
        dmin = np.minimum(dmin, [_pose_distance(desc[k], x) for x in desc])
    keys = [rest] + [cands[k - 1] for k in chosen[1:]]
    rot = np.stack(_path(keys, segment_lengths(n, n_keys), a.parents))
    out = [_descriptor(skels, rest, bones)] + [_descriptor(skels, W, bones) for W in rot]
    D = [_pose_distance(out[i], out[j]) for i in range(len(out)) for j in range(i + 1, len(out))]
    spread = {"min_distance": float(np.min(D)), "median_distance": float(np.median(D)), "keys": n_keys}
    names = list(a.names) if b is None else list(zip(a.names, b.names))
    return PoseSet(rot, names, posed, spread, len(cands) + rejected, rejected, int(seed))
