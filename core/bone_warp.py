"""The rig-guided map made smooth inside each bone's region (no bpy).

With the rig's skin weights in the joint space (core.guided_map), each target vertex is read
to the source point whose weights are nearest its own. Where a bone's weight is about 1 over a
whole region, the weights say nothing about where in the region a point belongs, and where the
two rigs give a bone regions of different relative size (the embedded bodies: HeavyBody's
"spine" covers 24 % of its surface, SlimBody's a band of 3.4 %), the target's region piles up
at the rim of the source's: the texture collapses into a few big patches (4.3 % of the
triangles collapsed, UV stretch L2 10.7, median 1.47, against 0.8 % / 10.0 / 1.27 rig off).

`bone_warped_map` replaces each mapped point by a bone's affine motion of its vertex (in A's
stacked space, core.pose_alignment: the matched poses side by side, B's poses moved onto A's):
for each pose and each bone j, the affine map T_j that best carries the B vertices whose
dominant bone is j onto their current images (weighted least squares, pulled towards the
pose's global affine fit by WARP_RIDGE), applied to those vertices; then each warped point is
projected onto A's surface in the stacked space extended by the rig's weights (weighing
RIG_PULL times the stacked positions' RMS, so the point stays on its bone's region), and the
whole repeated WARP_ROUNDS times (the fit of the next round sees images spread over the
source's region and squeezes the region into it evenly). Used when the rig guides the map
(core.guided_base.guided_base_map). Measured in session 4 (a scratch harness running core.pipeline on the character pairs; bone
agreement, collapsed / flipped share of B's triangles (core.metrics.fold_shares), UV
stretch L2 / median (core.metrics.uv_stretch; the source's own UVs in brackets)), before ->
after: embedded bodies 0.925, 4.3 % / 7.1 %, 10.7 / 1.47 -> 0.944, 0.3 % / 2.3 %, 4.3 / 1.17
(1.04 / 1.02); X Bot -> Y Bot 0.997, 16.8 % / 15.4 %, 9.0 / 3.22 -> 0.996, 2.4 % / 8.6 %,
10.3 / 4.28 (4.8 / 3.96); Soldier -> Michelle 0.954, 55 % / 18 %, 21.8 / 3.50 -> 0.958,
22 % / 34 %, 15.6 / 2.58 (1.5 / 0.97; Michelle's hair, 56 % of her triangles on the head
bone, has no counterpart on Soldier's helmet: most of what is left is there). On the bodies:
RIG_PULL 0.1 / 0.3 gave 0.865 / 0.964 (collapsed 0.2 % / 1.1 %), WARP_RIDGE 0.01 / 1 gave
0.972 / 0.853 (0.8 % / 2.0 %), 1 / 5 rounds 0.930 / 0.948 (1.3 % / 0.4 %).
"""
from __future__ import annotations

import numpy as np

WARP_ROUNDS = 3
WARP_RIDGE = 0.1  # pull of each bone's affine map towards the pose's global one (relative)
RIG_PULL = 0.2  # weight of the rig's weights in the projection space (relative RMS)


def _affine_fit(X1: np.ndarray, Y: np.ndarray, w: np.ndarray, prior: np.ndarray | None, ridge: float) -> np.ndarray:
    """(..., 4, 3) T minimising sum_i w_i |X1_i T - Y_i|^2 + ridge-weighted |T - prior| (X1
    (..., n, 4) homogeneous points, Y (..., n, 3), w (n,), prior (..., 4, 3)); a small isotropic
    ridge keeps a flat or tiny region well posed. A stack (leading axis) is fitted matrix by
    matrix: numpy's stacked matmul and solve give each the numbers of its own call."""
    Xt = np.swapaxes(X1 * w[:, None], -1, -2)
    M = Xt @ X1
    r = Xt @ Y
    tr = np.maximum(np.trace(M, axis1=-2, axis2=-1), 1e-300)[..., None, None]
    if prior is None:
        return np.linalg.solve(M + 1e-9 * tr * np.eye(4), r)
    reg = ridge * M + 1e-3 * tr / 4 * np.eye(4)
    return np.linalg.solve(M + reg, r + reg @ prior)


def bone_affine_points(stack_B: np.ndarray, images: np.ndarray, dominant_B: np.ndarray, mass_B: np.ndarray,
                       ridge: float | None = None) -> np.ndarray:
    """(n_B, 3q): every B vertex moved by its dominant bone's affine map, pose by pose.

    stack_B (n_B, 3q): B's vertices in A's stacked space; images (n_B, 3q): their current
    images on A there; dominant_B (n_B,): each vertex's dominant bone (-1: none, the vertex
    keeps its image); mass_B (n_B,): vertex areas (the fit's weights); ridge None: WARP_RIDGE.
    Each bone's rows are gathered once and its poses fitted in one stacked _affine_fit (the
    numbers of a fit pose by pose, bit for bit; X Bot -> Y Bot's 53 bones x 12 poses x 3 rounds
    were 1908 calls)."""
    ridge = WARP_RIDGE if ridge is None else ridge
    n, q3 = stack_B.shape
    q = q3 // 3
    out = np.array(images, float)
    w = np.asarray(mass_B, float)
    ones = np.ones(n)
    G = np.stack([_affine_fit(np.column_stack([stack_B[:, 3 * p:3 * p + 3], ones]), images[:, 3 * p:3 * p + 3], w,
                              None, 0.0) for p in range(q)])  # (q, 4, 3): each pose's global fit, the bones' prior
    for j in np.unique(dominant_B[dominant_B >= 0]):
        v = np.flatnonzero(dominant_B == j)
        X1 = np.empty((q, len(v), 4))  # the bone's homogeneous points, pose by pose (each a C-ordered block)
        X1[:, :, :3] = stack_B[v].reshape(len(v), q, 3).transpose(1, 0, 2)
        X1[:, :, 3] = 1.0
        Y = np.ascontiguousarray(images[v].reshape(len(v), q, 3).transpose(1, 0, 2))
        T = _affine_fit(X1, Y, w[v], G, ridge)
        proper = ~(np.linalg.det(T[:, :3]) <= 0)  # a mirroring fit would flip the bone's texture: its images stay
        for p in np.flatnonzero(proper):
            out[v, 3 * p:3 * p + 3] = X1[p] @ T[p]
    return out


def bone_warped_map(A, B, pairs, base_pair, triangles: np.ndarray, barycentric: np.ndarray, stack_A: np.ndarray,
                    mass_B: np.ndarray, rig_A: np.ndarray, rig_B: np.ndarray, rounds: int | None = None,
                    pull: float | None = None, graph=None, welded_B=None, area_A: float | None = None
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(triangles (n_B,) into A's base faces, barycentric (n_B, 3)): the map B -> A of the
    base pair after `rounds` of bone_affine_points and projection (module docstring).

    A, B: the collections; pairs: the matched pairs [(a, b)] whose poses are stacked (the
    columns of stack_A (n_A, 3 len(pairs)), core.pose_alignment.stacked_positions);
    rig_A (n_A, m), rig_B (n_B, m): the corresponding bones' weights at the base shapes'
    vertices (any common scale); mass_B (n_B,) vertex areas of B's base shape; rounds, pull
    None: WARP_ROUNDS, RIG_PULL; graph: core.guided_map.SurfaceGraph of A's base shape,
    welded_B: core.laplacian.weld_mesh of B's, area_A: A's base shape's total_area(), when
    the caller has them."""
    rounds = WARP_ROUNDS if rounds is None else rounds
    pull = RIG_PULL if pull is None else pull
    from .guided_map import SurfaceGraph, on_faces, per_welded, project_near, walk_to_nearest
    from .laplacian import weld_mesh
    from .pose_alignment import aligned_stack

    ia, ib = (int(x) for x in base_pair)
    mA = A.shapes[ia]
    tri, bary = np.asarray(triangles, np.int64), np.asarray(barycentric, float)
    g = SurfaceGraph(mA) if graph is None else graph
    weld_B = (weld_mesh(B.shapes[ib]) if welded_B is None else welded_B).weld
    sw = stack_A[g.rep]
    has = rig_B.max(axis=1) > 0
    dominant = np.where(has, np.argmax(rig_B, axis=1), -1)
    rms = lambda x: float(np.sqrt(np.mean(np.sum(x * x, axis=1))))  # noqa: E731
    scale = pull * rms(sw) / max(rms(rig_B), 1e-300)
    space_A = np.concatenate([sw, scale * rig_A[g.rep]], axis=1)
    weld_of = g.weld
    for _ in range(rounds):
        stack_B = aligned_stack(A, B, pairs, (ia, ib), np.arange(len(tri)), (tri, bary), mass_B, area_A)
        images = on_faces(mA.faces, tri, bary, stack_A)  # one einsum's numbers, in chunks side by side
        X = np.concatenate([bone_affine_points(stack_B, images, dominant, mass_B), scale * rig_B], axis=1)
        start = weld_of[mA.faces[tri, np.argmax(bary, axis=1)]]
        face, bary = per_welded(weld_B, lambda Xq, s: project_near(g, space_A, Xq, walk_to_nearest(g, space_A, Xq, s)),
                                X, start)
        tri = g.original_face[face]
    return tri, bary
