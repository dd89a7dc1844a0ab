"""One rig's bones for the pose generator (core.rig_pose_generator; no bpy): Skeleton (the
bones of the bone pairs, in pair order, in the character frame: X left, Y back, Z up, unit
height), their roles from the bone names (bone_role), and the closest distances between
bone segments (segment_distances, the capsule clearance test's)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .bone_map import parse_bone_name
from .errors import ShapeCollError
from .retarget import hierarchy_order


DEFAULT_RADIUS = 0.04  # capsule radius of a bone (unit height) when no mesh tells it
POSED_ROLES = ("spine", "neck", "head", "clavicle", "upper_arm", "forearm", "hand", "thigh", "shin", "foot")

# core.bone_map's canonical parts -> roles of the poses; other parts (pelvis, fingers, toes,
# eyes, jaw, end/twist/segment bones) are not posed
_ROLES = {"spine": "spine", "neck": "neck", "head": "head", "clavicle": "clavicle", "upperarm": "upper_arm",
          "forearm": "forearm", "hand": "hand", "thigh": "thigh", "shin": "shin", "foot": "foot"}


def bone_role(name: str) -> str | None:
    """One of POSED_ROLES or None, from a bone name (core.bone_map.parse_bone_name: main bones
    of the spine, neck, head and limbs; twist, segment and end bones follow their main bone)."""
    key = parse_bone_name(name)
    if key is None or key.sub:
        return None
    return _ROLES.get(key.part)


# ----------------------------------------------------------------------------- skeletons

@dataclass
class Skeleton:
    """One rig's bones (in bone-pair order) in its character frame (X left, Y back, Z up),
    scaled to unit height with the root head at the origin.

    names (m,); parents (m,) index into these bones or -1; heads, ends (m, 3): where each bone
    starts and ends (ends: the mean head of its children, or its tail); roles (m,) POSED_ROLES
    entry or None (bone_role); sides (m,) +1/-1/0; radii (m,): capsule radius per bone (unit
    height; DEFAULT_RADIUS where unknown)."""

    names: list
    parents: np.ndarray
    heads: np.ndarray
    ends: np.ndarray
    roles: list
    sides: np.ndarray
    radii: np.ndarray = None

    def __post_init__(self):
        m = len(self.names)
        self.parents = np.asarray(self.parents, np.int64)
        self.heads, self.ends = np.asarray(self.heads, float), np.asarray(self.ends, float)
        self.sides = np.asarray(self.sides, np.int8)
        self.radii = (np.full(m, DEFAULT_RADIUS) if self.radii is None else np.asarray(self.radii, float))
        for name, a, shape in (("parents", self.parents, (m,)), ("heads", self.heads, (m, 3)),
                               ("ends", self.ends, (m, 3)), ("sides", self.sides, (m,)), ("radii", self.radii, (m,))):
            if a.shape != shape:
                raise ShapeCollError(f"skeleton: {name} has shape {a.shape}, expected {shape}")
        if len(self.roles) != m:
            raise ShapeCollError(f"skeleton: {len(self.roles)} roles for {m} bones")

    @classmethod
    def from_world(cls, names, parents, heads, ends, frame: np.ndarray, roles=None, sides=None,
                   radii=None) -> "Skeleton":
        """Bones given in world space (heads, ends (m, 3)) moved into the character frame
        (columns of `frame`, core.retarget.character_frame), root (first bone without parent)
        at the origin, unit height; radii (world units) are scaled the same way. roles / sides
        default to what the names say (bone_role, core.bone_map.side_of)."""
        heads, ends = np.asarray(heads, float), np.asarray(ends, float)
        parents = np.asarray(parents, np.int64)
        root = heads[int(np.flatnonzero(parents < 0)[0])]
        h = (heads - root) @ frame
        e = (ends - root) @ frame
        height = float(np.ptp(np.concatenate([h, e])[:, 2]))
        if height <= 0:
            raise ShapeCollError("skeleton: the rest skeleton has no height")
        from .bone_map import side_of

        roles = [bone_role(n) for n in names] if roles is None else list(roles)
        sides = np.array([side_of(n) for n in names]) if sides is None else sides
        return cls(list(names), parents, h / height, e / height, roles, sides,
                   None if radii is None else np.asarray(radii, float) / height)

    def posed_joints(self, W: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(heads, ends) (m, 3) of the skeleton posed by rotations relative to rest W (m, 3, 3),
        the root head fixed."""
        P, E = np.empty_like(self.heads), np.empty_like(self.ends)
        for b in hierarchy_order(self.parents):
            p = int(self.parents[b])
            P[b] = self.heads[b] if p < 0 else P[p] + W[p] @ (self.heads[b] - self.heads[p])
            E[b] = P[b] + W[b] @ (self.ends[b] - self.heads[b])
        return P, E


def segment_distances(P0, P1, Q0, Q1) -> np.ndarray:
    """Closest distances between segments P0P1 and Q0Q1 (arrays (k, 3))."""
    d1, d2, r = P1 - P0, Q1 - Q0, P0 - Q0
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    f = np.einsum("ij,ij->i", d2, r)
    c = np.einsum("ij,ij->i", d1, r)
    b = np.einsum("ij,ij->i", d1, d2)
    denom = a * e - b * b
    with np.errstate(divide="ignore", invalid="ignore"):
        s = np.where(denom > 1e-12, np.clip((b * f - c * e) / denom, 0, 1), 0.0)
        t = np.where(e > 1e-12, (b * s + f) / e, 0.0)
        s = np.where(t < 0, np.where(a > 1e-12, np.clip(-c / a, 0, 1), 0.0), s)
        s = np.where(t > 1, np.where(a > 1e-12, np.clip((b - c) / a, 0, 1), 0.0), s)
    t = np.clip(t, 0, 1)
    return np.linalg.norm(P0 + d1 * s[:, None] - Q0 - d2 * t[:, None], axis=1)
