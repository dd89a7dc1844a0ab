"""How each vertex of an animated character moves: a pointwise motion descriptor (no bpy).

In matched frames two characters strike the same poses, so corresponding points move alike.
What moves alike, whatever the two bodies' proportions and wherever each stands or faces, is
the *rotation* of a small patch of surface between two frames: a point on the left forearm
turns with the left forearm. For every vertex and every pair of sampled frames (i, j) this
module measures the angle of the rotation that best carries the vertex's ring neighbourhood
(`rings` rings of the welded mesh) from frame i to frame j (Kabsch fit; rotations between
two frames, so the same in every world frame: a target turned by 90 degrees gives the same
angles). The vector of these angles is the vertex's descriptor:

- it is the same for every point of a rigid piece (the Mixamo robots) and varies smoothly
  across a skinned joint, so it tells which bone (or blend of bones) a point follows;
- it breaks the left/right symmetry wherever the motion is not symmetric (a dance);
- it needs no rig and no landmarks, only the frames the matching paired.

Measured with a plain nearest neighbour in this descriptor alone (bone agreement,
a session-4 scratch probe, not kept): SlimBody -> HeavyBody 0.83 (rest-pose nearest vertex 0.66),
X Bot -> Y Bot 0.89 (0.645), Soldier -> Michelle 0.87 (0.235).
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .collection import Collection
from .errors import ShapeCollError
from .kabsch import best_quaternions
from .laplacian import weld_mesh

RINGS = 2  # ring neighbourhood of the Kabsch fit
MAX_FRAMES = 16  # frames used at most (16 frames: 120 angles per vertex)


def ring_matrix(faces: np.ndarray, n: int, rings: int = RINGS) -> sp.csr_matrix:
    """(n, n) 0/1 matrix: vertex j within `rings` edges of vertex i (itself included)."""
    i = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2], np.arange(n)])
    j = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0], np.arange(n)])
    A = sp.csr_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    A = ((A + A.T) > 0).astype(np.float64).tocsr()
    N = A
    for _ in range(rings - 1):
        N = ((N @ A) > 0).astype(np.float64).tocsr()
    return N


def local_quaternions(X0: np.ndarray, frames: np.ndarray, N: sp.csr_matrix) -> np.ndarray:
    """(s, n, 4): per frame and vertex, the unit quaternion (core.kabsch) of the rotation R
    best carrying the neighbourhood (rows of N) of the vertex in X0 (n, 3) onto the same
    vertices in frames[f] (s, n, 3), in the least-squares sense after removing both
    centroids (Kabsch, det R = +1; core.kabsch.best_quaternions by Horn's quaternion, not
    numpy's batched SVD: X Bot's 12 frames 2.1 -> 0.3 s of CPU). The correlation matrices
    of all frames come from one sparse product."""
    n, s = len(X0), len(frames)
    deg = np.asarray(N.sum(axis=1)).ravel()
    c0 = (N @ X0) / deg[:, None]
    F = np.ascontiguousarray(np.asarray(frames, float).transpose(1, 0, 2))  # (n, s, 3)
    c1 = (N @ F.reshape(n, 3 * s)).reshape(n, s, 3) / deg[:, None, None]
    S = (N @ (X0[:, None, :, None] * F[:, :, None, :]).reshape(n, 9 * s)).reshape(n, s, 3, 3)
    S -= np.einsum("na,nsb->nsab", deg[:, None] * c0, c1)
    H = np.ascontiguousarray(S.reshape(n, s, 9).transpose(1, 2, 0))  # (s, 9, n): each frame's fits entrywise
    return np.stack([best_quaternions(h) for h in H])


def rotation_angles(R: np.ndarray) -> np.ndarray:
    """Angle in radians of each rotation matrix in R (..., 3, 3)."""
    tr = np.einsum("...ii->...", R)
    return np.arccos(np.clip((tr - 1.0) / 2.0, -1.0, 1.0))


def frames_used(n: int, max_frames: int = MAX_FRAMES) -> np.ndarray:
    """Indices (into a list of n matched pairs) of the frames the descriptor uses: all of
    them up to max_frames, else max_frames evenly spread (deterministic)."""
    if n <= max_frames:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, max_frames)).astype(np.int64))


def motion_descriptor(col: Collection, shapes, base: int, rings: int = RINGS, welded=None) -> np.ndarray:
    """(n_base, P) descriptor of every vertex of col.shapes[base]: for each pair i < j of
    `shapes` (indices into col, in the order of the matched pairs), the angle of the patch
    rotation from shape i to shape j (module docstring); P = len(shapes) (len(shapes) - 1) / 2.
    Positions of the other shapes are read at the base's vertices through the intra-maps.
    welded: core.laplacian.weld_mesh(col.shapes[base]) when the caller has it (the base
    shape's LaplaceOperator.welded)."""
    shapes = [int(s) for s in shapes]
    if len(shapes) < 2:
        raise ShapeCollError(f"{col.name}: a motion descriptor needs at least 2 shapes, got {len(shapes)}")
    mesh = col.shapes[base]
    w = weld_mesh(mesh) if welded is None else welded
    n = len(w.vertices)
    rep = np.full(n, -1, np.int64)
    rep[w.weld[::-1]] = np.arange(len(w.weld))[::-1]  # one original vertex per welded vertex
    pos = np.stack([col.shapes[s].vertices[col.map_between(base, s)][rep] for s in shapes])
    N = ring_matrix(w.faces, n, rings)
    # from the first listed shape to each (to itself: the identity)
    Q = np.concatenate([np.broadcast_to([1.0, 0.0, 0.0, 0.0], (1, n, 4)), local_quaternions(pos[0], pos[1:], N)])
    # the angle of R_j R_i^T: 2 arccos |q_i . q_j|, for every pair at once
    i, j = np.triu_indices(len(shapes), 1)
    c = np.abs(np.einsum("inx,jnx->nij", Q, Q)[:, i, j])
    return 2.0 * np.arccos(np.minimum(c, 1.0))[w.weld]
