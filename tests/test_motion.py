"""The pointwise motion descriptor (core.motion) and the guided dense map (core.guides,
core.guided_map) on small synthetic articulated characters: a tube bent at a joint, the
bend carried by a blend of two "bones"."""
from __future__ import annotations

import numpy as np
import pytest

from core.collection import Collection
from core.correspondence import correspond
from core.laplacian import SpectralCache
from core.mesh import Mesh
from core.motion import motion_descriptor
from core.rig import RigFunctions, bone_agreement
from core.settings import MethodSettings

BENDS = [0.0, 0.5, 1.0, 0.2, 0.8, 1.3]  # radians, one per frame
TWISTS = [0.0, 0.3, -0.2, 0.6, 0.1, -0.5]


def tube(radius=0.3, length=3.0, rings=40, segments=16, pieces=1):
    """(vertices, faces, t) of a closed tube along z; t in [0, 1] the height of each vertex;
    pieces=2: cut in two separate open tubes at mid-height (robot segments)."""
    if pieces == 2:
        v1, f1, t1 = tube(radius, length / 2, rings // 2, segments)
        v2, f2, _ = tube(radius, length / 2, rings // 2, segments)
        v2 = v2 + [0, 0, length / 2]
        v = np.vstack([v1, v2])
        return v, np.vstack([f1, f2 + len(v1)]), v[:, 2] / length
    z = np.linspace(0, length, rings + 1)
    a = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    v = np.array([(radius * np.cos(q), radius * np.sin(q), zz) for zz in z for q in a])
    f = []
    for r in range(rings):
        for s in range(segments):
            p, q = r * segments + s, r * segments + (s + 1) % segments
            f += [(p, q, q + segments), (p, q + segments, p + segments)]
    bot, top = len(v), len(v) + 1
    v = np.vstack([v, [0, 0, 0], [0, 0, length]])
    for s in range(segments):
        f.append((bot, (s + 1) % segments, s))
        f.append((top, rings * segments + s, rings * segments + (s + 1) % segments))
    return v, np.array(f), v[:, 2] / length


def bent(v, t, bend, twist, length):
    """The tube with its upper half bent by `bend` about the x axis at mid-height and
    twisted by `twist` about its own axis, blended over t in [0.4, 0.6] (skinning weights)."""
    w = np.clip((t - 0.4) / 0.2, 0, 1)
    out = v.copy()
    for i in range(len(v)):
        b, tw = w[i] * bend, w[i] * twist
        ct, st = np.cos(tw), np.sin(tw)
        x, y, z = v[i]
        x, y = ct * x - st * y, st * x + ct * y  # twist about z
        z0 = z - length / 2
        cb, sb = np.cos(b), np.sin(b)
        out[i] = (x, cb * y - sb * z0, sb * y + cb * z0 + length / 2)
    return out, w


def character(radius, length, rings, turn=0.0, shuffle_seed=None, name="tube", pieces=1):
    """(Collection of the 6 frames, weights (n, 2) of the lower and upper bone)."""
    v, f, t = tube(radius, length, rings, pieces=pieces)
    frames = [bent(v, t, b, tw, length)[0] for b, tw in zip(BENDS, TWISTS)]
    w = bent(v, t, 0, 0, length)[1]
    W = np.column_stack([1 - w, w])
    c, s = np.cos(turn), np.sin(turn)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    frames = [x @ R.T for x in frames]
    if shuffle_seed is not None:
        perm = np.random.default_rng(shuffle_seed).permutation(len(v))
        inv = np.empty_like(perm)
        inv[perm] = np.arange(len(perm))
        frames, f, W = [x[perm] for x in frames], inv[f], W[perm]
    return Collection([Mesh(x, f, name=f"{name}{i}") for i, x in enumerate(frames)], name=name), W


def test_motion_descriptor_is_blind_to_a_turn_and_a_vertex_shuffle():
    A, _ = character(0.3, 3.0, 40)
    B, _ = character(0.3, 3.0, 40, turn=1.2, shuffle_seed=3)
    perm = np.random.default_rng(3).permutation(A.shapes[0].n_vertices)
    da = motion_descriptor(A, range(6), 0)
    db = motion_descriptor(B, range(6), 0)
    assert da.shape == (A.shapes[0].n_vertices, 15)
    np.testing.assert_allclose(db, da[perm], atol=1e-6)


def test_motion_descriptor_is_the_bone_rotation_away_from_the_joint():
    A, W = character(0.3, 3.0, 40)
    d = motion_descriptor(A, range(6), 0)
    t = A.shapes[0].vertices[:, 2] / 3.0  # frame 0 is the rest pose
    still = t < 0.34  # the lower bone, two rings (of the Kabsch patch) away from the blend: never rotates
    assert np.abs(d[still]).max() < 1e-6
    upper = t > 0.66
    # angle between frames 0 and 1 (bend 0.5, twist 0.3 composed): the same on every vertex
    # of the upper bone, and far from the lower bone's zero
    assert np.ptp(d[upper, 0]) < 1e-6 and d[upper, 0].min() > 0.5


@pytest.fixture(scope="module")
def tubes():
    """A slim one-piece source tube and a target twice as thick, 1.3x as long, finer, turned,
    in two separate pieces (cut at the joint, like a robot's segments)."""
    A, WA = character(0.25, 3.0, 40, name="slim")
    B, WB = character(0.5, 3.9, 56, turn=0.7, shuffle_seed=5, name="thick", pieces=2)
    settings = MethodSettings(k1=30)
    from core.matching import match_collections

    cache = SpectralCache()
    match = match_collections(A, B, settings, cache=cache)
    return A, B, WA, WB, settings, cache, match


def _agreement(A, WA, WB, pm):
    return bone_agreement(pm.triangles, pm.barycentric, A.shapes[pm.source_index].faces,
                          np.argmax(WA, 1), np.argmax(WB, 1))


def test_guided_map_follows_the_moving_half_without_the_rig(tubes):
    """Rig off, the motion guide maps the bending half onto the bending half (one piece onto
    two, different proportions, the target turned)."""
    A, B, WA, WB, settings, cache, match = tubes
    assert sorted(match.matches) == [(i, i) for i in range(6)]
    res = correspond(A, B, match, settings, cache=cache)
    assert res.guides == ["motion"] and not res.used_rig
    assert _agreement(A, WA, WB, res.base_map) > 0.95
    assert res.to_json()["guides"] == ["motion"]


def test_guided_map_with_the_rig_records_it(tubes):
    A, B, WA, WB, settings, cache, match = tubes
    rig = RigFunctions(WA, WB, [("lower", "lower"), ("upper", "upper")])
    res = correspond(A, B, match, settings, cache=cache, rig=rig)
    assert res.guides == ["motion", "rig"] and res.used_rig and res.to_json()["used_rig"] is True
    assert _agreement(A, WA, WB, res.base_map) > 0.95


def test_a_target_turned_90_degrees_gets_the_same_map(tubes):
    """The whole run (matching, guides, map) again on the target turned by 90 degrees about
    the vertical gives the same map. Not to round-off here: the tube's cross-section is
    round, so its eigenvalues come in pairs and the solver returns another basis of each
    pair for the turned copy; 0.3 % of the target's vertices then land on a neighbouring
    triangle, at most 0.4 % of the tube's length away, the median 1e-5 of it (on the
    bodies, with the same bases, the maps agree to 2e-7)."""
    from core.matching import match_collections

    A, B, WA, WB, settings, cache, match = tubes
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    B90 = Collection([Mesh(s.vertices @ R.T, s.faces, name=s.name + "_90") for s in B.shapes], name="thick90")
    match90 = match_collections(A, B90, settings, cache=cache)
    pm = correspond(A, B, match, settings, cache=cache).base_map
    pm90 = correspond(A, B90, match90, settings, cache=cache).base_map
    assert match90.matches == match.matches and match90.base_pair == match.base_pair
    assert np.mean(pm90.triangles == pm.triangles) > 0.99
    moved = np.linalg.norm(pm90.points(A.shapes[0]) - pm.points(A.shapes[0]), axis=1)
    assert moved.max() < 0.01 * 3.0 and np.median(moved) < 1e-4 * 3.0


def test_wrongly_matched_pairs_do_not_guide_the_map(tubes):
    """Two of the six matched pairs swapped (the matching's mistake): the map built from all
    of them fits those poses worse than their right partners (core.pose_alignment.
    consistent_pairs), so they guide the final map no more, and it stays right."""
    import copy

    A, B, WA, WB, settings, cache, match = tubes
    base = tuple(int(x) for x in match.base_pair)
    i, j = [k for k in range(6) if k != base[0]][1:3]
    bad = copy.copy(match)
    bad.matches = [(k, {i: j, j: i}.get(k, k)) for k in range(6)]
    res = correspond(A, B, bad, settings, cache=cache)
    assert (i, j) not in res.guide_pairs and (j, i) not in res.guide_pairs
    assert res.to_json()["guide_pairs"] == [list(p) for p in res.guide_pairs]
    assert _agreement(A, WA, WB, res.base_map) > 0.95


def test_surface_walk_finds_what_a_search_of_every_vertex_finds():
    """guided_map's segmented best-per-query and its walk (which stops moving the queries that
    stayed put) against plain references: the lowest cost per query, first of ties, as a
    lexsort picks it; on a tube, a walk in 3-D from anywhere ends at a vertex no neighbour of
    which is closer, mostly the nearest of all."""
    from core import guided_map as gm

    rng = np.random.default_rng(3)
    q = np.concatenate([np.arange(300), rng.integers(0, 300, 4000)])
    q.sort()
    cost = rng.integers(0, 5, len(q)).astype(float)  # many ties
    order = np.lexsort((cost, q))
    first = np.ones(len(order), bool)
    first[1:] = q[order][1:] != q[order][:-1]
    assert np.array_equal(gm._best_per_query(q, cost, 300), order[first])
    v, f, _ = tube(radius=1.0, length=1.0, rings=6, segments=24)
    g = gm.SurfaceGraph(Mesh(v, f))
    P = v[g.rep]
    X = rng.normal(size=(500, 3)) * [3.0, 3.0, 0.3] + [0, 0, 0.5]
    got = gm.walk_to_nearest(g, P, X, rng.integers(0, g.n, len(X)), max_steps=200, chunk=128)
    d_got = np.sum((P[got] - X) ** 2, axis=1)
    ring = g.ring1.tocsr()
    for i in range(len(X)):
        nb = ring.indices[ring.indptr[got[i]]:ring.indptr[got[i] + 1]]
        assert d_got[i] <= np.sum((P[nb] - X[i]) ** 2, axis=1).min() * (1 + 1e-5) + 1e-6
    d_best = np.min(np.sum((P[None, :, :] - X[:, None, :]) ** 2, axis=2), axis=1)
    assert np.mean(np.isclose(d_got, d_best, rtol=1e-5, atol=1e-6)) > 0.9


def test_per_welded_searches_each_seam_vertex_once():
    from core import guided_map as gm

    weld = np.array([0, 1, 2, 1, 3, 0])  # vertices 3 and 5 copy 1 and 0
    X = np.array([[0.0], [1.0], [2.0], [1.0], [3.0], [0.0]])
    seen = []

    def fn(x):
        seen.append(len(x))
        return x[:, 0] * 10
    assert np.array_equal(gm.per_welded(weld, fn, X), X[:, 0] * 10)
    X[5] = 7.0  # a copy that differs: every row is searched
    assert np.array_equal(gm.per_welded(weld, fn, X), X[:, 0] * 10)
    assert seen == [4, 6]


def test_batched_kabsch_is_the_svd_fit_and_never_reflects():
    """core.kabsch.best_rotations against the SVD fit on patches that are turned, reflected,
    flat (rank 2), noisy and degenerate (collinear, empty)."""
    from core.kabsch import best_quaternions, best_rotations, quaternion_rotations, svd_rotations

    rng = np.random.default_rng(5)
    P = rng.normal(size=(400, 8, 3))
    P[:100, :, 2] = 0.0  # flat patches
    q, _ = np.linalg.qr(rng.normal(size=(400, 3, 3)))
    q[200:260, :, 0] *= -1  # reflections: the best rotation is not q
    Q = np.einsum("nij,nkj->nki", q, P) + 0.05 * rng.normal(size=P.shape)
    H = np.einsum("nka,nkb->nab", P, Q)
    H[-3] = 0.0  # an empty patch
    H[-2] = np.outer([1.0, 2.0, 3.0], [0.5, -1.0, 2.0])  # rank 1: a collinear patch
    R, R0 = best_rotations(H), svd_rotations(H)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("nij,nkj->nik", R, R), np.broadcast_to(np.eye(3), R.shape), atol=1e-12)
    fit = np.ones(len(H), bool)
    fit[[-3, -2]] = False
    np.testing.assert_allclose(R[fit], R0[fit], atol=1e-9)
    assert np.array_equal(R[~fit], R0[~fit])  # the undetermined fits take the SVD path
    # the fit is the best: tr(R H) is the sum of singular values (the last one negated for a reflection)
    S = np.linalg.svd(H[fit], compute_uv=False)
    sign = np.sign(np.linalg.det(H[fit]))
    np.testing.assert_allclose(np.einsum("nij,nji->n", R[fit], H[fit]), S[:, 0] + S[:, 1] + sign * S[:, 2],
                               rtol=1e-10, atol=1e-12)
    # the quaternions are the same fits (the undetermined ones: the SVD's rotation's quaternion), also given entrywise
    q = best_quaternions(H)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(quaternion_rotations(q), R, atol=1e-12)
    assert np.array_equal(best_quaternions(np.ascontiguousarray(H.reshape(-1, 9).T)), q)
    # the angle between two fits from their quaternions
    ang = np.arccos(np.clip((np.einsum("nij,nij->n", R[1:], R[:-1]) - 1) / 2, -1, 1))
    np.testing.assert_allclose(2 * np.arccos(np.minimum(np.abs(np.einsum("ni,ni->n", q[1:], q[:-1])), 1)), ang, atol=1e-7)
