"""evaluation.scaling: the re-meshing helpers, the growth-rate fit and one configuration
run in a fresh subprocess (issue #7, time per stage and peak memory)."""
import numpy as np
import pytest

from conftest import require_data
from evaluation import scaling
from synthetic_shapes import icosphere


def edge_face_counts(faces):
    e, fe = scaling.edges_of(faces)
    return np.bincount(fe.ravel(), minlength=len(e))


def check_remeshed(rs, vertices, faces, n_target, area_tol):
    new_v = rs.apply(vertices)
    assert rs.n_vertices == n_target
    assert len(np.unique(rs.faces)) == n_target  # every vertex used
    assert scaling.euler_characteristic(rs.faces) == scaling.euler_characteristic(faces)
    cnt_old, cnt_new = edge_face_counts(faces), edge_face_counts(rs.faces)
    assert cnt_new.max() <= 2  # no non-manifold edge
    assert (cnt_new == 1).any() == (cnt_old == 1).any()
    a0, a1 = scaling.surface_area(vertices, faces), scaling.surface_area(new_v, rs.faces)
    assert abs(a1 / a0 - 1) < area_tol
    assert scaling._quality(new_v, rs.faces).min() > 0.02  # no sliver / folded-flat triangle
    # consistent orientation kept: every interior edge is used once in each direction
    he = np.stack([rs.faces, np.roll(rs.faces, -1, axis=1)], 2).reshape(-1, 2)
    assert len(np.unique(he, axis=0)) == len(he)
    return new_v


def test_refined_sphere_keeps_the_surface():
    m = icosphere(3)  # 642 vertices, closed
    rs = scaling.refined(m.vertices, m.faces, 1500)
    check_remeshed(rs, m.vertices, m.faces, 1500, 1e-12)
    assert np.allclose(rs.operator.sum(axis=1), 1.0)


def test_decimated_sphere_is_a_closed_manifold_of_the_requested_size():
    m = icosphere(4)  # 2562 vertices
    rs = scaling.decimated(m.vertices, m.faces, 700)
    v = check_remeshed(rs, m.vertices, m.faces, 700, 0.01)
    assert (edge_face_counts(rs.faces) == 2).all()
    assert np.allclose(np.linalg.norm(v, axis=1), 1.0)  # kept vertices are original ones


def test_resampled_ict_face_sizes():
    require_data("ict_facekit")
    from evaluation import datasets

    v, f = datasets.face_vertices({0: 2.5}, "jawOpen"), datasets.face_faces()
    for n in (2000, 12000):
        check_remeshed(scaling.resampled(v, f, n), v, f, n, 0.01)


def test_growth_exponent_recovers_a_known_exponent():
    rng = np.random.default_rng(0)
    sizes = np.array([2e3, 5e3, 1e4, 2e4, 5e4])
    times = 3e-6 * sizes ** 2.1 * np.exp(0.03 * rng.normal(size=sizes.size))
    slope, n = scaling.growth_exponent(sizes, times)
    assert n == 5 and abs(slope - 2.1) < 0.05
    # times below the noise floor are left out of the fit
    slope, n = scaling.growth_exponent([5, 10, 20, 40], [0.001, 0.4, 0.8, 1.6])
    assert n == 3 and abs(slope - 1.0) < 1e-9
    assert np.isnan(scaling.growth_exponent([5, 10], [0.001, 1.0])[0])


def test_expression_specs_extend_the_standard_list():
    from evaluation import datasets

    specs = scaling.expression_specs(80)
    names = [scaling.spec_name(s) for s in specs]
    assert len(set(names)) == 80
    assert names[: len(datasets.EXPRESSIONS)] == list(datasets.EXPRESSIONS)
    assert all(len(s) == 2 for s in specs[len(datasets.EXPRESSIONS):])


def test_one_configuration_in_a_subprocess(tmp_path):
    require_data("ict_facekit")
    from evaluation import datasets

    specs = scaling.expression_specs(3)
    full = scaling.face_arrays(specs)
    colA, _, _ = datasets.ict_face_collections(expressions=[s[0][0] for s in specs])
    assert np.allclose(full["va"][1], colA.shapes[1].vertices, atol=1e-9)  # the faces of the other experiments
    arrays = scaling.face_arrays(specs, target_vertices=1000)
    r = scaling.run_configuration(arrays, tmp_path, rhm=False)
    assert r["n_vertices"] == 1000 and r["n_shapes"] == 3
    assert r["peak_mib"] > r["rss_imports_mib"] > 0
    assert r["above_baseline_mib"] > 0
    for _, key in scaling.STAGES:
        if key != "rhm":
            assert r["stages"][key] >= -0.05, key  # "rest" columns are differences of timers
    assert r["stages"]["laplacians"] > 0 and r["stages"]["eigenbases"] > 0 and r["stages"]["pointmap"] > 0
    assert r["stages"]["wall"] >= r["stages"]["pointmap"] + r["stages"]["alignment"]
    assert r["accuracy"] == 1.0
    assert r["p2p_error"] < 0.1
    assert len(r["load_avg"]) == 3
