"""Extrinsic shape differences (core.extrinsic_difference): synthetic shapes only (always run)."""
import numpy as np
import pytest

import synthetic_shapes
from core.collection import Collection
from core.embedding import classical_mds, common_dimension, frobenius_distance_matrix, spd_distance_matrix
from core.extrinsic_difference import extrinsic_differences, extrinsic_distance_matrix, extrinsic_factors
from core.laplacian import SpectralCache
from core.mesh import Mesh
from core.procrustes import procrustes_match
from core.settings import MethodSettings
from core.shape_difference import shape_differences

K1 = 20


def _rotation(seed, reflect=False):
    Q = np.linalg.qr(np.random.default_rng(seed).normal(size=(3, 3)))[0]
    if (np.linalg.det(Q) < 0) != reflect:
        Q[:, 0] *= -1
    return Q


def _bent(v):
    """A smooth non-rigid deformation of the blob (bends it about the z axis)."""
    a = 0.35 * v[:, 0]
    x, y = v[:, 0], v[:, 1]
    return np.stack([x * np.cos(a) - y * np.sin(a), x * np.sin(a) + y * np.cos(a), v[:, 2]], 1)


def test_invariant_to_a_rigid_motion_scale_and_reflection_of_a_whole_shape():
    blob = synthetic_shapes.blob(2)
    bent = _bent(blob.vertices)
    settings = MethodSettings(k1=K1)
    ref = extrinsic_differences(Collection([blob, Mesh(bent, blob.faces)]), 0, settings, SpectralCache())
    assert ref[1].shape == (K1, K1) and np.allclose(ref[1], ref[1].T)
    assert np.linalg.eigvalsh(ref[1]).min() > -1e-12
    assert np.linalg.matrix_rank(ref[1], tol=1e-9 * np.abs(ref[1]).max()) == 3
    for seed, reflect in ((0, False), (1, True)):
        moved = 3.7 * bent @ _rotation(seed, reflect).T + np.array([5.0, -2.0, 1.0])
        E = extrinsic_differences(Collection([blob, Mesh(moved, blob.faces)]), 0, settings, SpectralCache())
        assert np.allclose(E[1], ref[1], atol=1e-9 * np.abs(ref[1]).max())
    # a non-rigid change is seen
    assert np.linalg.norm(ref[1] - ref[0]) > 0.05 * np.linalg.norm(ref[0])


def _ellipsoid(axes, centre, level=2):
    s = synthetic_shapes.icosphere(level)
    return s.vertices * np.asarray(axes) + np.asarray(centre), s.faces


def _chain(lengths, angles, level=2):
    """Pieces (thin ellipsoids) laid end to end along x with gaps, piece i turned by the sum
    of angles[:i] about the z axis at its joint (the rigid pieces of an articulated body).
    Returns vertices (n, 3), faces (m, 3) of the pieces joined in one mesh."""
    verts, faces, off = [], [], 0
    joint, heading = np.zeros(3), 0.0
    gap = 0.6
    for i, ln in enumerate(lengths):
        heading += angles[i - 1] if i > 0 else 0.0
        d = np.array([np.cos(heading), np.sin(heading), 0.0])
        c = np.cos(heading), np.sin(heading)
        R = np.array([[c[0], -c[1], 0], [c[1], c[0], 0], [0, 0, 1]])
        v, f = _ellipsoid((ln / 2, 0.25 + 0.05 * i, 0.3), (0, 0, 0), level)
        verts.append(v @ R.T + joint + d * (gap / 2 + ln / 2))
        faces.append(f + off)
        off += len(v)
        joint = joint + d * (gap + ln)
    return np.concatenate(verts), np.concatenate(faces)


def _articulated_pair():
    """Two three-piece chains (different piece lengths and vertex counts) in the same six
    poses; B's shape j is pose order[j]. Returns (A, B, order)."""
    poses = [(0.0, 0.0), (0.8, 0.0), (0.0, 0.9), (0.7, -0.8), (-0.6, 0.5), (1.2, 1.0)]
    order = np.array([3, 0, 5, 1, 4, 2])
    A = Collection([Mesh(*_chain((2.0, 1.5, 1.0), p, level=2), name=f"A{i}") for i, p in enumerate(poses)], name="A")
    B = Collection([Mesh(*_chain((2.4, 1.3, 1.2), poses[k], level=1), name=f"B{j}") for j, k in enumerate(order)],
                   name="B")
    return A, B, order


@pytest.mark.parametrize("laplacian", ["mesh", "auto"])
def test_pieces_moving_rigidly_are_told_apart_while_intrinsic_differences_barely_change(laplacian):
    """Two separate pieces, the second turned by 0.9 rad about a joint in the gap. With the
    mesh Laplacian each piece is intrinsically unchanged (operators equal to round-off);
    the pieces operator ("auto" for several pieces: its couplings across the gap move) sees a few per cent. The
    extrinsic difference moves by ~20% of its norm."""
    lengths = (2.0, 1.5)
    rest_v, faces = _chain(lengths, (0.0,))
    posed_v, _ = _chain(lengths, (0.9,))
    col = Collection([Mesh(rest_v, faces, name="rest"), Mesh(posed_v, faces, name="posed")])
    settings = MethodSettings(k1=K1, laplacian=laplacian)
    cache = SpectralCache(laplacian)
    assert cache.operator(col.shapes[0]).kind == ("mesh" if laplacian == "mesh" else "pieces")
    intr = shape_differences(col, 0, settings, cache)
    E = extrinsic_differences(col, 0, settings, cache)
    rel_conformal = np.linalg.norm(intr.conformal[1] - intr.conformal[0]) / np.linalg.norm(intr.conformal[0])
    rel_area = np.linalg.norm(intr.area[1] - intr.area[0]) / np.linalg.norm(intr.area[0])
    rel_extrinsic = extrinsic_distance_matrix(E)[0, 1] / np.sqrt(np.trace(E[0]))
    assert rel_extrinsic > 0.15, rel_extrinsic
    assert extrinsic_distance_matrix(E, "frobenius")[0, 1] > 0.1 * np.linalg.norm(E[0])
    if laplacian == "mesh":
        assert rel_conformal < 1e-8 and rel_area < 1e-8, (rel_conformal, rel_area)
    else:
        assert max(rel_conformal, rel_area) < 0.05, (rel_conformal, rel_area)
        assert rel_extrinsic > 5 * max(rel_conformal, rel_area)


def test_bures_distance_is_the_procrustes_distance_of_the_factors():
    blob = synthetic_shapes.blob(2)
    col = Collection([blob, Mesh(_bent(blob.vertices), blob.faces), Mesh(_bent(_bent(blob.vertices)), blob.faces)])
    F = extrinsic_factors(col, 0, MethodSettings(k1=K1), SpectralCache())
    D = extrinsic_distance_matrix([f @ f.T for f in F])
    for i, j in ((0, 1), (0, 2), (1, 2)):
        U, _, Vt = np.linalg.svd(F[j].T @ F[i])
        Q = U @ Vt  # best orthogonal Q for ||F_i - F_j Q||
        assert D[i, j] == pytest.approx(np.linalg.norm(F[i] - F[j] @ Q), rel=1e-6)
    assert np.allclose(np.diag(D), 0) and np.allclose(D, D.T)


def test_two_articulated_characters_are_matched_by_their_extrinsic_differences():
    """Two multi-piece characters (different piece lengths and counts of vertices) in the same
    six poses, B's poses in shuffled order: embedding the extrinsic differences (MDS) and
    aligning (Procrustes matching) pairs every pose with its partner, where the intrinsic
    (conformal, area) differences of rigid pieces carry no pose information."""
    A, B, order = _articulated_pair()  # B's shape j is pose order[j]
    settings = MethodSettings(k1=K1)
    cache = SpectralCache()
    da = extrinsic_distance_matrix(extrinsic_differences(A, 0, settings, cache))
    db = extrinsic_distance_matrix(extrinsic_differences(B, 1, settings, cache))
    ca, ea = classical_mds(da)
    cb, eb = classical_mds(db)
    d = common_dimension(ea, eb, settings.beta, 10)
    res = procrustes_match(ca[:, :d].T, cb[:, :d].T, certify=False)
    # res.assignment[i] = shape of B matched to pose i of A; shape j of B is pose order[j]
    assert order[res.assignment].tolist() == list(range(len(A)))
    # the intrinsic operators barely move next to the extrinsic ones (relative spread)
    intr = shape_differences(A, 0, settings, cache)
    E0 = extrinsic_differences(A, 0, settings, cache)[0]
    spread_e = extrinsic_distance_matrix(extrinsic_differences(A, 0, settings, cache)).max() / np.sqrt(np.trace(E0))
    spread_c = frobenius_distance_matrix(intr.conformal).max() / np.linalg.norm(intr.conformal[0])
    spread_a = spd_distance_matrix(intr.area).max() / np.sqrt(K1)
    print(f"relative spread: extrinsic {spread_e:.3f}, conformal {spread_c:.4f}, area {spread_a:.4f}")
    assert spread_e > 5 * max(spread_c, spread_a), (spread_e, spread_c, spread_a)


@pytest.mark.parametrize("inner_product", ["extrinsic", "auto"])
def test_match_collections_with_the_extrinsic_inner_product(inner_product):
    from core.matching import match_collections

    A, B, order = _articulated_pair()
    res = match_collections(A, B, MethodSettings(k1=K1, inner_product=inner_product), certify=False)
    assert res.inner_product == "extrinsic", res.inner_product_reason
    assert all(order[b] == a for a, b in res.matches), res.matches


def test_auto_considers_extrinsic_for_every_shape():
    """Extrinsic is a candidate of the auto rule for one-piece shapes too (issue 13: it
    was the most robust operator on every remeshed set measured)."""
    from core.matching import auto_kinds

    blob = synthetic_shapes.blob(2)
    one = Collection([blob, Mesh(_bent(blob.vertices), blob.faces)])
    A, B, _ = _articulated_pair()
    cache = SpectralCache()
    assert auto_kinds(one, one, cache) == ["conformal", "area", "extrinsic"]
    assert auto_kinds(A, B, cache) == ["conformal", "area", "extrinsic"]
