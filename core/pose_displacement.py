"""The analogy map read with the matched poses' displacements beside the spectral embedding (no bpy).

Every matched pair (a, b) other than the base pair (ia, ib) says how the two characters move
between corresponding poses: A's shape a, rigidly aligned onto A's base shape (Kabsch, area
weighted, through the intra-map), minus the base shape is a displacement field on A's base
vertices; the same on B. At corresponding points the two fields agree up to the build
difference, so they join the spectral embedding of the deblurred map (core.pointmap,
phi_A C^T against phi_B) as extra coordinates:

    emb_A = [phi_A C^T, w D_A],  emb_B = [phi_B, w D_B R0^T]

with D_A, D_B (n, 3 m) the m pairs' fields side by side, each side divided by its own RMS
(area weighted: characters of different sizes move by amounts proportional to their size),
R0 the rotation of the best proper similarity carrying B's base shape onto its images on A
through the spectral nearest-neighbour map of C, and w = DISPLACEMENT_WEIGHT times the RMS
of phi_B's rows. B's vertices are then projected on A's surface in that space
(core.pointmap.precise_map), as the deblurred map is in the spectral one alone.

Measured (scratch harness on the ICT faces, 20 expressions, in-memory collections, mean
Euclidean error / sqrt(area), as score_p2p.py): base pairs (19, 19) / (13, 13) / (10, 10) /
(6, 6): deblurred 0.0096 / 0.0100 / 0.0091 / 0.0100, with the displacements w = 2: 0.0064 /
0.0070 / 0.0066 / 0.0068, w = 4: 0.0057 / 0.0061 / 0.0058 / 0.0061, w = 8: 0.0056 / 0.0059 /
0.0057 / 0.0059, w = 16: 0.0064 / 0.0066 / 0.0064 / 0.0067. Without the per-side RMS (B's
fields scaled by the similarity's scale) or with B's poses aligned onto A's poses one by
one (core.pose_alignment.aligned_stack) instead of onto B's own base, the map got worse
(0.0105-0.015): the fields must be compared in one frame per side.
Used by core.correspondence when the dense map has no guides although they were asked for
(guides="auto": the motion too small to guide it, as on faces, core.guides.MIN_MOTION_ANGLE);
the guided map of articulated characters has its own stacked positions, and guides="off"
keeps the plain analogy map: on cat/lion with guides off the displacements took 0.0213 to
0.0302 (articulated limbs swing by amounts the two builds do not share).
"""
from __future__ import annotations

import numpy as np

from .collection import Collection
from .intermap import pointwise_map, spectral_embeddings
from .pointmap import PointMap, nearest_corner, precise_map, used_vertices
from .pose_alignment import proper_similarity

DISPLACEMENT_WEIGHT = 4.0  # RMS of the displacement block / RMS of the spectral block (0: off)


def rigid_displacements(col: Collection, shapes, base: int, mass: np.ndarray) -> np.ndarray:
    """(n_base, 3 len(shapes)): for each shape i of col, its positions at the base shape's
    vertices (col.map_between) moved by the rotation + translation that best carries them
    onto the base shape (weights mass (n_base,)), minus the base shape's positions; the
    whole block divided by its RMS (weighted by mass). Zeros when nothing moves (RMS below
    1e-9 of the base shape's size)."""
    X0 = col.shapes[int(base)].vertices
    w = np.asarray(mass, float) / np.sum(mass)
    c0 = w @ X0
    out = []
    for i in shapes:
        X = col.shapes[int(i)].vertices[col.map_between(int(base), int(i))]
        P = X - w @ X
        U, _, Vt = np.linalg.svd((P * w[:, None]).T @ (X0 - c0))
        D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])
        out.append(P @ (U @ D @ Vt) + c0 - X0)
    F = np.concatenate(out, axis=1)
    rms = np.sqrt(np.sum(w[:, None] * F ** 2))
    size = np.sqrt(np.sum(w * np.sum((X0 - c0) ** 2, axis=1)))
    return F / rms if rms > 1e-9 * size * np.sqrt(len(out)) else np.zeros_like(F)


def displaced_map(A: Collection, B: Collection, pairs, base_pair, C: np.ndarray, phi_A: np.ndarray,
                  phi_B: np.ndarray, mass_A: np.ndarray, mass_B: np.ndarray, rows_B: np.ndarray,
                  weight: float | None = None) -> PointMap | None:
    """The map from B's base shape base_pair[1] to A's base shape base_pair[0] read in the
    joint space of the module docstring, for C (k_B, k_A) (A functions -> B functions),
    phi_A (n_A, >= k_A), phi_B (n_B, >= k_B) at the vertices, mass_A, mass_B (per vertex)
    and the matched `pairs` [(a, b)]; rows_B: the B vertices R0 is fitted on. None when
    there is no matched pair besides the base pair, weight (None: DISPLACEMENT_WEIGHT) is 0,
    or nothing moves."""
    weight = DISPLACEMENT_WEIGHT if weight is None else float(weight)
    ia, ib = (int(x) for x in base_pair)
    others = [(int(a), int(b)) for a, b in pairs if (int(a), int(b)) != (ia, ib)]
    if not others or not weight > 0:
        return None
    mA, mB = A.shapes[ia], B.shapes[ib]
    DA = rigid_displacements(A, [a for a, _ in others], ia, mass_A)
    DB = rigid_displacements(B, [b for _, b in others], ib, mass_B)
    if not (np.any(DA) and np.any(DB)):
        return None
    eA, eB = spectral_embeddings(C, phi_A, phi_B)
    v = pointwise_map(C, phi_A, phi_B[rows_B], candidates_A=used_vertices(mA))
    _, R0, _ = proper_similarity(mB.vertices[rows_B], mA.vertices[v], mass_B[rows_B])
    DB = (DB.reshape(len(DB), -1, 3) @ R0.T).reshape(len(DB), -1)
    f = weight * np.sqrt(np.sum(mass_B / mass_B.sum() * np.sum(eB ** 2, axis=1)))
    tri, bc = precise_map(mA, np.concatenate([eA, f * DA], axis=1), np.concatenate([eB, f * DB], axis=1))
    return PointMap(tri, bc, nearest_corner(mA, tri, bc), ia, ib)
