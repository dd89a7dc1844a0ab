"""Two-shape mode: a dense map between single shapes (core.two_shape; default strategy
"search" of core.map_search, and the earlier "modal" strategy)."""
import os

import numpy as np
import pytest

from conftest import require_data
from core import metrics
from core.mesh import Mesh, read_mesh
from synthetic_shapes import blob, rigid_shuffled_copy

SLOW = pytest.mark.skipif(not os.environ.get("SHAPECOLL_SLOW_TESTS"),
                          reason="minutes on 2 cores: set SHAPECOLL_SLOW_TESTS=1 (numbers: benchmarks/bench_two_shape.py)")


def _turned(mesh: Mesh, axis: int = 1) -> Mesh:
    """mesh turned 90 degrees about a coordinate axis (default the vertical y of the OBJ data)."""
    c, s = 0.0, 1.0
    R = {1: np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]), 2: np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]
    return Mesh(mesh.vertices @ R.T, mesh.faces, name=f"turned {mesh.name}")


def _euclidean(mesh_A, pm, truth) -> float:
    """score_p2p.py's number: mean Euclidean error / sqrt(area of A)."""
    return float(np.mean(metrics.euclidean_error(mesh_A, pm.triangles, pm.barycentric, truth)))


@pytest.fixture(scope="module")
def blob_pair():
    from core.two_shape import run_two_shapes

    m = blob(3)
    copy, perm = rigid_shuffled_copy(m, seed=3)
    return m, copy, perm, run_two_shapes(m, copy)



def test_rest_based_reads_the_match_fields_directly():
    """A match without pair_distances (a MatchResult always has them) is an error, not a
    re-based match whose distances were silently dropped."""
    from types import SimpleNamespace

    from core.two_shape import rest_based

    m = SimpleNamespace(matches=[(1, 1), (0, 2)], base_pair=(1, 1))
    with pytest.raises(AttributeError, match="pair_distances"):
        rest_based(m, None, None, None, None)

def test_isometric_copy_comes_back_nearly_exact(blob_pair):
    m, copy, perm, res = blob_pair
    pm = res.base_map
    assert pm.triangles.shape == (copy.n_vertices,)
    s = metrics.summary(metrics.geodesic_error(m, pm.triangles, pm.barycentric, perm))
    print("two-shape blob vs rotated+scaled+shuffled copy:", s, res.timings_s)
    assert s["mean"] < 0.02 and s["share_below_0_05"] > 0.95
    assert res.strategy == "search" and tuple(res.correspondence.base_pair) == (0, 0)
    js = res.to_json()
    assert js["mode"] == "two_shapes" and js["search"]["best"]["name"] == res.search.best.name
    assert len(js["search"]["candidates"]) == len(res.search.candidates) >= 16


def test_rotating_the_target_gives_the_same_map(blob_pair):
    from core.two_shape import run_two_shapes

    m, copy, perm, res = blob_pair
    res2 = run_two_shapes(m, _turned(copy))
    d = np.linalg.norm(res.base_map.points(m) - res2.base_map.points(m), axis=1) / np.sqrt(m.total_area())
    assert np.median(d) < 1e-3 and np.mean(d) < 0.01


def test_modal_strategy_still_maps_an_isometric_copy(blob_pair):
    from core.two_shape import run_two_shapes

    m, copy, perm, _ = blob_pair
    res = run_two_shapes(m, copy, strategy="modal", n_modes=4, certify=False)
    s = metrics.summary(metrics.geodesic_error(m, res.base_map.triangles, res.base_map.barycentric, perm))
    assert s["mean"] < 0.02
    assert len(res.collections[0]) == len(res.collections[1]) == 9
    with pytest.raises(ValueError):
        run_two_shapes(m, copy, strategy="landmarks")


def _cat_lion(pose: str):
    d = require_data("sumner_cat_lion")
    cat = read_mesh(d / "cat-poses" / f"cat-{pose}.obj")
    lion = read_mesh(d / "lion-poses" / f"lion-{pose}.obj")
    return cat, lion, np.loadtxt(d / "lion2cat_pyfm.txt", dtype=int)


@pytest.fixture(scope="module")
def lion_to_cat():
    from core.two_shape import run_two_shapes

    cat, lion, gt = _cat_lion("01")
    return cat, lion, gt, run_two_shapes(cat, lion)


def test_lion_to_cat_pose_01(lion_to_cat):
    """The issue's goal: <= 0.06 by score_p2p (pyFM's automatic pipeline: 0.076; the modal
    strategy: 0.160). Measured 0.0238 (benchmarks/bench_two_shape.py)."""
    cat, lion, gt, res = lion_to_cat
    e = _euclidean(cat, res.base_map, gt)
    print(f"two-shape lion-01 -> cat-01: score_p2p {e:.4f}, {res.search.best.name}, {res.timings_s}")
    assert res.base_map.triangles.shape == (lion.n_vertices,)
    assert e < 0.03
    assert any("modes" in c.name for c in res.search.candidates)


@SLOW
def test_lion_to_cat_posed_differently():
    """cat-reference <- lion-05 (standing vs stretched up): the modal candidates, kept by the
    residual read on every vertex of B (the sampled residual alone kept a 0.116 map; the
    intrinsic candidates alone: 0.16). Measured 0.0539."""
    from core.two_shape import run_two_shapes

    cat, _, gt = _cat_lion("reference")
    _, lion, _ = _cat_lion("05")
    res = run_two_shapes(cat, lion)
    e = _euclidean(cat, res.base_map, gt)
    print(f"two-shape lion-05 -> cat-reference: score_p2p {e:.4f}, {res.search.best.name}")
    assert e < 0.065
    assert res.search.best.full_residual is not None


@SLOW
def test_lion_to_cat_with_the_lion_turned(lion_to_cat):
    from core.two_shape import run_two_shapes

    cat, lion, gt, res = lion_to_cat
    res2 = run_two_shapes(cat, _turned(lion))
    d = np.linalg.norm(res.base_map.points(cat) - res2.base_map.points(cat), axis=1) / np.sqrt(cat.total_area())
    print(f"turned lion: median shift {np.median(d):.2e}, mean {d.mean():.2e}")
    assert np.median(d) < 1e-3 and np.mean(d) < 0.01


@SLOW
def test_ict_neutral_faces_of_two_identities():
    """The issue's goal: <= 0.05 (the modal strategy: 0.21). Measured 0.0105."""
    from ict import _shuffled, face_faces, face_vertices
    from core.two_shape import run_two_shapes

    d = require_data("ict_facekit")
    faces = face_faces(d)
    va = face_vertices({0: 2.5}, None, directory=d)
    vb = face_vertices({0: -2.5, 1: 2.0}, None, directory=d)
    (vb,), fb, perm = _shuffled([vb], faces, 0)
    A, B = Mesh(va, faces, name="ictA"), Mesh(vb, fb, name="ictB")
    res = run_two_shapes(A, B)
    e = _euclidean(A, res.base_map, perm)
    print(f"two-shape ICT identities: score_p2p {e:.4f}, {res.search.best.name}, {res.timings_s}")
    assert e < 0.015
