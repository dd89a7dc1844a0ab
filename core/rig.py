"""What two rigged characters carry beyond their geometry, as arrays (no bpy).

When the bones of two armatures correspond (core.bone_map finds the pairs), the skin weight
of a bone on one character and the weight of its partner on the other are corresponding
functions on the two surfaces: a soft segmentation of both into the same parts. This module
holds them (`RigFunctions`) and the measures built on them:

- `dominant_labels`: per vertex, the bone of largest weight (what artists call the bone a
  vertex "belongs to");
- `bone_agreement`: the share of target vertices whose dominant bone is the partner of the
  dominant bone of the source point they map to. It needs no ground truth and reads as a
  confidence of a dense map between two rigged characters (the definition of
  ../shared/tools/bone_agreement.py: the source point's bone is that of the corner with the
  largest barycentric weight);
- `rest_pose_nearest`: the spatial baseline of that measure (nearest source vertex, both
  characters centred and scaled to unit height).

Vertex order: a side's arrays follow the vertices of its collection's shapes (all shapes of
an add-on sample share vertices; for a collection with intra-maps, the first shape's).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .content_memo import Memo, digest
from .errors import ShapeCollError

_NEAREST = Memo(2)  # rest_pose_nearest answers, by content


@dataclass
class RigFunctions:
    """Skin weights of corresponding bones on the two characters.

    weights_a (n_A, m), weights_b (n_B, m): float, >= 0; column j of both is the weight of
    the j-th bone pair `bones[j] = (bone of A, bone of B)`; sides (m,) int8: +1 for a bone
    on the character's left, -1 on its right, 0 for the centre line or unknown (from the
    names: core.bone_map). A is the source, B the target, as everywhere in the core.
    """

    weights_a: np.ndarray
    weights_b: np.ndarray
    bones: list = field(default_factory=list)
    sides: np.ndarray | None = None

    def __post_init__(self):
        self.weights_a = np.asarray(self.weights_a, np.float64)
        self.weights_b = np.asarray(self.weights_b, np.float64)
        m = len(self.bones)
        for name, w in (("weights_a", self.weights_a), ("weights_b", self.weights_b)):
            if w.ndim != 2 or w.shape[1] != m:
                raise ShapeCollError(f"rig functions: {name} has shape {w.shape}, expected (n, {m}) for {m} bone pairs")
            if not np.isfinite(w).all() or (w < 0).any():
                raise ShapeCollError(f"rig functions: {name} has negative or non-finite skin weights")
        self.bones = [(str(a), str(b)) for a, b in self.bones]
        self.sides = (np.zeros(m, np.int8) if self.sides is None else np.asarray(self.sides, np.int8))
        if self.sides.shape != (m,):
            raise ShapeCollError(f"rig functions: sides has shape {self.sides.shape}, expected ({m},)")

    @property
    def m(self) -> int:
        """Number of bone pairs."""
        return len(self.bones)

    def dominant(self, side: str) -> np.ndarray:
        """(n,) int64: index of the bone pair of largest weight at each vertex of side "a" or
        "b", -1 where the vertex has no weight on any paired bone."""
        w = {"a": self.weights_a, "b": self.weights_b}[side]
        return dominant_index(w)


def dominant_index(weights: np.ndarray) -> np.ndarray:
    """(n,) int64 column of the largest entry per row of weights (n, m); -1 for all-zero rows."""
    w = np.asarray(weights)
    if w.shape[1] == 0:
        return -np.ones(len(w), np.int64)
    idx = np.argmax(w, axis=1).astype(np.int64)
    idx[w.max(axis=1) <= 0] = -1
    return idx


def dominant_labels(weights: np.ndarray, names) -> np.ndarray:
    """(n,) str: the name of the column of largest weight per row, "" for all-zero rows."""
    names = np.asarray(list(names) + [""], dtype=object)
    return names[dominant_index(weights)]


def bone_agreement(triangles: np.ndarray, barycentric: np.ndarray, faces_A: np.ndarray,
                   labels_A, labels_B) -> float:
    """Share of B's vertices whose label equals that of the A vertex carrying the largest
    barycentric weight of the point the vertex maps to.

    triangles (n_B,) into faces_A (m_A, 3), barycentric (n_B, 3): the map from B's vertices to
    A's surface; labels_A (n_A,), labels_B (n_B,): any comparable labels (bone names, or
    bone-pair indices with -1 for "none"; two "none" labels count as agreeing, as in the
    reference tool)."""
    tri = np.asarray(triangles, np.int64)
    bc = np.asarray(barycentric, float)
    la, lb = np.asarray(labels_A), np.asarray(labels_B)
    if bc.shape != (len(tri), 3) or len(lb) != len(tri):
        raise ShapeCollError(f"bone agreement: a map of {len(tri)} rows with barycentric {bc.shape} "
                             f"for {len(lb)} target labels")
    if len(tri) == 0:
        raise ShapeCollError("bone agreement: the map is empty")
    corner = np.asarray(faces_A, np.int64)[tri, np.argmax(bc, axis=1)]
    if corner.max() >= len(la):
        raise ShapeCollError(f"bone agreement: the map reaches source vertex {corner.max()}, "
                             f"but there are {len(la)} source labels")
    return float(np.mean(la[corner] == lb))


def read_labels(path, n: int, what: str) -> np.ndarray:
    """(n,) str labels from a text file, one per line (trailing blank lines ignored); raises
    ShapeCollError naming the file when it is unreadable or has another number of lines."""
    try:
        with open(path, encoding="utf-8") as fh:
            lines = fh.read().splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ShapeCollError(f"{path}: unreadable label file ({exc})") from None
    while lines and not lines[-1].strip():
        lines.pop()
    if len(lines) != n:
        raise ShapeCollError(f"{path}: {len(lines)} labels, expected one per vertex of {what}: {n}")
    return np.array([s.strip() for s in lines], dtype=object)


def rest_pose_nearest(rest_A: np.ndarray, rest_B: np.ndarray) -> np.ndarray:
    """(n_B,) int64: for each vertex of B its nearest vertex of A, both rest poses (n, 3)
    centred at their mean and scaled to unit height (largest bounding-box extent): the
    spatial baseline of bone agreement (what tools that need overlapping meshes get at best).
    Kept by content (a copy is returned; core.uv_prepare asks ahead)."""
    from scipy.spatial import cKDTree

    def normalized(x):
        x = x - x.mean(0)
        return x / max(float((x.max(0) - x.min(0)).max()), 1e-300)

    a, b = np.asarray(rest_A), np.asarray(rest_B)

    def nearest():
        return np.asarray(cKDTree(normalized(np.asarray(a, float))).query(normalized(np.asarray(b, float)))[1], np.int64)

    return _NEAREST.get(digest("rest", a, b), nearest).copy()


def agreement_report(bone_map, weights_a, names_a, weights_b, names_b, faces_A, triangles, barycentric,
                     rest_A=None, rest_B=None) -> dict:
    """Bone agreement of a dense map between two rigged characters, and its rest-pose baseline.

    bone_map: core.bone_map.BoneMap of A's bones `names_a` and B's `names_b`; weights_a (n_A, g_A)
    and weights_b (n_B, g_B): all skin weights of each side (a vertex's bone is the one of
    largest weight among all its bones, as ../shared/tools/bone_agreement.py reads it; two
    bones agree when they are a pair of the map); triangles (n_B,) into faces_A and
    barycentric (n_B, 3): the map from B's vertices to A's surface; rest_A (n_A, 3), rest_B
    (n_B, 3): rest poses (None: no baseline). Returns {"bone_agreement", "bone_agreement_baseline"}:
    floats, or None when the bones do not correspond (bone_map.corresponds false).
    """
    out = {"bone_agreement": None, "bone_agreement_baseline": None}
    if bone_map is None or not bone_map.corresponds:
        return out
    la = bone_map.dominant_pairs(weights_a, names_a, "a")
    lb = bone_map.dominant_pairs(weights_b, names_b, "b")
    out["bone_agreement"] = bone_agreement(triangles, barycentric, faces_A, la, lb)
    if rest_A is not None and rest_B is not None:
        if len(rest_A) != len(la) or len(rest_B) != len(lb):
            raise ShapeCollError(f"bone agreement: rest poses of {len(rest_A)} / {len(rest_B)} vertices for "
                                 f"{len(la)} / {len(lb)} weighted vertices")
        out["bone_agreement_baseline"] = float(np.mean(la[rest_pose_nearest(rest_A, rest_B)] == lb))
    return out
