"""Tests of the point-to-point evaluation pieces (issue #7): the Blender Data Transfer
read-back, the pyFM baseline wrapper, ZoomOut from a spatial map, and that turning the
target changes nothing for our pipeline."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "tests"))

import synthetic_shapes  # noqa: E402
from conftest import require_data  # noqa: E402
from core import metrics  # noqa: E402
from core.mesh import Mesh  # noqa: E402
from evaluation import spatial_baseline as sb  # noqa: E402


@pytest.fixture(scope="module")
def blender():
    """The evaluation's Data Transfer module, or a skip when bpy cannot be imported."""
    try:
        import blender_env  # noqa: F401  (sets BLENDER_USER_RESOURCES, imports bpy)
    except Exception as exc:  # ImportError, or bpy failing to start
        pytest.skip(f"bpy is not importable here: {exc}")
    from evaluation import blender_baseline

    return blender_baseline


def rel_error(mesh_A: Mesh, pm, true_vertex) -> np.ndarray:
    return np.linalg.norm(pm.points(mesh_A) - mesh_A.vertices[true_vertex], axis=1) / np.sqrt(mesh_A.total_area())


def test_data_transfer_readback_is_identity_on_the_same_mesh(blender):
    ico = synthetic_shapes.icosphere(3)
    pm = blender.data_transfer_map(ico, ico)
    a = sb.unit_area_centred(ico)
    assert pm.n == ico.n_vertices
    np.testing.assert_allclose(pm.points(a), a.vertices, atol=1e-6)
    assert np.array_equal(pm.vertex, np.arange(ico.n_vertices))
    # every vertex lands on a triangle that uses it, on that corner
    assert np.all(np.any(ico.faces[pm.triangles] == np.arange(ico.n_vertices)[:, None], axis=1))


def test_data_transfer_is_the_closest_point_of_the_source(blender):
    """Blender's nearest-face-interpolated points agree with an exact numpy closest-point
    query (the read-back loses nothing), on two different meshes in one frame."""
    A = sb.unit_area_centred(synthetic_shapes.blob(3))
    B = sb.unit_area_centred(Mesh(synthetic_shapes.icosphere(2).vertices * [0.5, 0.3, 0.25],
                                  synthetic_shapes.icosphere(2).faces))
    pts = blender.data_transfer_points(A, B)
    ref = sb.closest_point_map(A, B).points(A)
    d_bl = np.linalg.norm(pts - B.vertices, axis=1)
    d_np = np.linalg.norm(ref - B.vertices, axis=1)
    # same distance to the surface (ties between equidistant points may pick either)
    np.testing.assert_allclose(d_bl, d_np, atol=1e-5)
    assert np.median(np.linalg.norm(pts - ref, axis=1)) < 1e-6


def test_turned_rotates_about_the_vertical_axis_through_the_centroid():
    m = synthetic_shapes.blob(2)
    t = sb.turned(m, 90)
    c = sb.area_centroid(m)
    np.testing.assert_allclose(sb.area_centroid(t), c, atol=1e-12)
    np.testing.assert_allclose(t.vertices[:, 1], m.vertices[:, 1])  # heights unchanged
    np.testing.assert_allclose((t.vertices - c)[:, [2, 0]] * [-1, 1], (m.vertices - c)[:, [0, 2]], atol=1e-12)
    u = sb.unit_area_centred(t)
    assert abs(u.total_area() - 1) < 1e-12 and np.allclose(sb.area_centroid(u), 0, atol=1e-12)


def test_zoomout_from_a_noisy_spatial_map_recovers_the_copy():
    """A blob and its rescaled copy: a spatial map made noisy (vertices moved 2 rings) is
    cleaned up by ZoomOut."""
    m = synthetic_shapes.blob(3)
    truth = np.arange(m.n_vertices)
    noisy = synthetic_shapes.noisy_vertex_map(m, truth, 0.5, 2, seed=1)
    from core.pointmap import PointMap, vertices_as_points

    tri, bc = vertices_as_points(noisy, m.faces, m.n_vertices)
    pm = PointMap(tri, bc, noisy)
    before = rel_error(m, pm, truth).mean()
    copy = Mesh(2.0 * m.vertices, m.faces)
    zo = sb.zoomout_from_map(m, copy, pm, k_start=10, k_end=30)
    after = rel_error(m, zo.pointmap, truth).mean()
    assert zo.C.shape == (30, 30)
    assert after < 0.5 * before, (before, after)


def test_pyfm_baseline_returns_a_valid_vertex_map():
    pytest.importorskip("pyFM", reason="pyfmaps is not installed (pip install pyfmaps==1.3.1)")
    from evaluation.pyfm_baseline import pyfm_map

    A = synthetic_shapes.blob(3)
    B, perm = synthetic_shapes.rigid_shuffled_copy(A, seed=3)
    r = pyfm_map(A, B, K=20, zoomout_nit=4, zoomout_step=5, k_process=60, source_index=2, target_index=5)
    assert r.vertex.shape == (B.n_vertices,) and r.vertex.dtype == np.int64
    assert r.vertex.min() >= 0 and r.vertex.max() < A.n_vertices
    assert r.C.shape == (40, 40) and r.C_fit.shape == (20, 20)
    assert (r.pointmap.source_index, r.pointmap.target_index) == (2, 5)
    np.testing.assert_allclose(r.pointmap.points(A), A.vertices[r.vertex])
    # an isometric copy of an asymmetric blob: most vertices come back close to the truth
    err = rel_error(A, r.pointmap, perm)
    assert np.median(err) < 0.05, np.median(err)
    with pytest.raises(ValueError, match="unknown settings"):
        pyfm_map(A, B, K_wrong=3)


def test_turning_the_target_changes_nothing_for_ours():
    from core.correspondence import map_between
    from core.pipeline import run_pipeline
    from core.settings import MethodSettings
    from evaluation.blender_baseline import turned_collection
    from test_correspondence import isometric_pair

    A, B, perm = isometric_pair(n_shapes=6, level=3)
    settings = MethodSettings(k1=30)
    maps = []
    for ang in (0.0, 90.0):
        Bt = turned_collection(B, ang, sb.area_centroid(B.shapes[0]))
        res = run_pipeline(A, Bt, settings)
        assert sorted(res.match.matches) == [(i, i) for i in range(6)]
        maps.append(map_between(A, Bt, res.correspondence, 0, 0))
    p0, p1 = (pm.points(A.shapes[0]) for pm in maps)
    assert np.max(np.linalg.norm(p0 - p1, axis=1)) / np.sqrt(A.shapes[0].total_area()) < 1e-6
    assert np.median(rel_error(A.shapes[0], maps[0], perm)) < 0.02


def test_cat_lion_data_transfer_and_zoomout_reach_the_issue_numbers(blender):
    """Issue #7's measured references on cat/lion (Euclidean / sqrt(area), the reference
    pair): Data Transfer about 0.05, DT + ZoomOut about 0.023, 90 degrees about 0.39."""
    require_data("sumner_cat_lion")
    from evaluation.p2p import cat_lion_case

    case = cat_lion_case()
    a, b = sb.unit_area_centred(case.mesh_A), sb.unit_area_centred(case.mesh_B)
    pm = blender.data_transfer_map(a, b, normalize=False)
    e_dt = metrics.euclidean_error(case.mesh_A, pm.triangles, pm.barycentric, case.truth).mean()
    zo = sb.zoomout_from_map(a, b, pm)
    e_zo = metrics.euclidean_error(case.mesh_A, zo.pointmap.triangles, zo.pointmap.barycentric, case.truth).mean()
    pm90 = blender.data_transfer_map(a, sb.turned(b, 90, np.zeros(3)), normalize=False)
    e_90 = metrics.euclidean_error(case.mesh_A, pm90.triangles, pm90.barycentric, case.truth).mean()
    assert 0.04 < e_dt < 0.06, e_dt
    assert e_zo < 0.03, e_zo
    assert e_90 > 0.3, e_90
