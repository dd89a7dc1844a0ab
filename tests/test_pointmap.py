"""Vertex-to-point maps (core.pointmap): synthetic, fast, always run."""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from core import pointmap  # noqa: E402
from core.errors import ShapeCollError  # noqa: E402
from core.intermap import pointwise_map  # noqa: E402
from core.mesh import Mesh  # noqa: E402


def grid_mesh(n=12, seed=0):
    """A wavy n x n grid (2 n^2 triangles) with a little seeded noise."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    z = 0.2 * np.sin(3 * x) * np.cos(2 * y) + 0.01 * rng.standard_normal(x.shape)
    v = np.stack([x.ravel(), y.ravel(), z.ravel()], 1)
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    f = np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])
    return Mesh(v, f, name="grid")


def brute_projection(V0, V1, V2, p, n=200):
    """Squared distance from p to a triangle by dense sampling of barycentric coordinates."""
    s, t = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    keep = s + t <= 1
    s, t = s[keep], t[keep]
    pts = V0 + s[:, None] * (V1 - V0) + t[:, None] * (V2 - V0)
    return float(np.min(np.sum((pts - p) ** 2, 1)))


def test_projection_on_triangles_in_many_dimensions():
    rng = np.random.default_rng(0)
    m, p = 60, 7
    V0, V1, V2, P = (rng.standard_normal((m, p)) for _ in range(4))
    P[:20] = (0.2 * V0 + 0.3 * V1 + 0.5 * V2)[:20] + 0.01 * rng.standard_normal((20, p))  # near the inside
    d2, bc = pointmap.project_on_triangles(V0, V1, V2, P)
    np.testing.assert_allclose(bc.sum(1), 1.0)
    assert (bc >= 0).all()
    q = bc[:, :1] * V0 + bc[:, 1:2] * V1 + bc[:, 2:] * V2
    np.testing.assert_allclose(d2, np.sum((q - P) ** 2, 1), atol=1e-10)
    for i in range(m):
        assert d2[i] <= brute_projection(V0[i], V1[i], V2[i], P[i]) + 1e-12
        assert d2[i] >= brute_projection(V0[i], V1[i], V2[i], P[i], n=300) - 1e-3
    # a degenerate triangle (all corners on a line) falls back to its edges
    d2, bc = pointmap.project_on_triangles(np.zeros((1, 3)), np.ones((1, 3)), 2 * np.ones((1, 3)),
                                           np.array([[1.0, 1.0, 2.0]]))
    assert np.isfinite(d2).all() and np.isfinite(bc).all()


def test_precise_map_equals_exhaustive_search():
    """The pruned projection returns the same nearest triangle as trying every triangle."""
    rng = np.random.default_rng(1)
    mesh = grid_mesh(10)
    emb = np.concatenate([mesh.vertices, 0.3 * rng.standard_normal((mesh.n_vertices, 5))], 1)  # 8-D
    queries = emb[rng.integers(0, mesh.n_vertices, 80)] + 0.1 * rng.standard_normal((80, 8))
    tri, bc = pointmap.precise_map(mesh, emb, queries, chunk=17)
    F = mesh.faces
    m = len(F)
    for i, y in enumerate(queries):
        d2, _ = pointmap.project_on_triangles(emb[F[:, 0]], emb[F[:, 1]], emb[F[:, 2]], np.repeat(y[None], m, 0))
        got = np.sum((np.einsum("k,kd->d", bc[i], emb[F[tri[i]]]) - y) ** 2)
        assert got <= d2.min() + 1e-10


def test_nearest_map_and_points_on_an_identical_shuffled_mesh(tmp_path):
    mesh = grid_mesh(12)
    rng = np.random.default_rng(2)
    perm = rng.permutation(mesh.n_vertices)
    phi_A = np.concatenate([np.ones((mesh.n_vertices, 1)), mesh.vertices], 1)
    phi_B = phi_A[perm]
    v = pointwise_map(np.eye(4), phi_A, phi_B)
    assert np.array_equal(v, perm)
    pm = pointmap.nearest_pointmap(mesh, phi_A, phi_B, np.eye(4), 3, 5)
    np.testing.assert_allclose(pm.points(mesh), mesh.vertices[perm])
    assert (pm.source_index, pm.target_index) == (3, 5) and np.array_equal(pm.vertex, perm)
    pd = pointmap.deblurred_pointmap(mesh, phi_A, phi_B, np.eye(4))
    np.testing.assert_allclose(pd.points(mesh), mesh.vertices[perm], atol=1e-9)
    # npz round trip with exactly the keys the reference scorer reads
    f = tmp_path / "m.npz"
    pm.save_npz(f)
    d = np.load(f)
    assert set(d.files) == {"triangles", "barycentric", "vertex"}
    back = pointmap.PointMap.load_npz(f)
    np.testing.assert_array_equal(back.triangles, pm.triangles)
    # a map onto a mesh with fewer triangles is refused
    with pytest.raises(ShapeCollError):
        pm.points(Mesh(mesh.vertices, mesh.faces[:3], name="small"))


def test_deblurring_recovers_points_inside_triangles():
    """Targets placed at random points of A's triangles come back at those points."""
    mesh = grid_mesh(9)
    rng = np.random.default_rng(3)
    t = rng.integers(0, len(mesh.faces), 50)
    w = rng.dirichlet(np.ones(3), 50)
    emb = np.concatenate([np.ones((mesh.n_vertices, 1)), mesh.vertices], 1)
    queries = np.einsum("nk,nkd->nd", w, emb[mesh.faces[t]])
    tri, bc = pointmap.precise_map(mesh, emb, queries)
    got = np.einsum("nk,nkd->nd", bc, mesh.vertices[mesh.faces[tri]])
    want = np.einsum("nk,nkd->nd", w, mesh.vertices[mesh.faces[t]])
    np.testing.assert_allclose(got, want, atol=1e-9)


def test_lowpass_and_induced_map():
    F = np.ones((3, 3))
    out = pointmap.laplacian_lowpass(F, np.array([0.0, 1, 2]), np.array([0.0, 1, 2]), mu=1.0)
    np.testing.assert_allclose(np.diag(out), 1.0)
    assert out[0, 2] == pytest.approx(1 / 5)
    mesh = grid_mesh(6)
    n = mesh.n_vertices
    phi = np.linalg.qr(np.random.default_rng(4).standard_normal((n, 5)))[0] * np.sqrt(n)
    tri, bc = pointmap.vertices_as_points(np.arange(n), mesh.faces, n)
    pm = pointmap.PointMap(tri, bc, np.arange(n))
    F = pointmap.induced_functional_map(pm, mesh.faces, phi, phi, np.full(n, 1.0 / n))
    np.testing.assert_allclose(F, np.eye(5), atol=1e-10)
    P = pointmap.pointmap_matrix(pm, mesh.faces, n)
    np.testing.assert_allclose(P.toarray(), np.eye(n))
