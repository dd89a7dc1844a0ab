"""core.texture_quality and core.texture_map: what a carried texture suffers, and the smoothed
map that carries it (synthetic meshes, no data needed)."""
import numpy as np
import pytest

from core.metrics import vertices_as_points
from core.mesh import Mesh
from core.texture_map import hidden_triangles, texture_map
from core.surface_points import project_to_surface
from core.texture_quality import texture_quality
from synthetic_shapes import icosphere, noisy_vertex_map
from test_uv_transfer import cylinder


def test_identity_transfer_has_no_defect():
    v, f, uv = cylinder(16, 6)
    q = texture_quality(v, f, uv, v, f, uv, np.arange(len(f)))
    assert q["collapsed"] == q["flipped"] == q["stretched"] == 0
    assert q["island_stretch_median"] == pytest.approx(q["source_island_stretch_median"])
    assert 1.0 <= q["island_stretch_median"] < 1.5 and q["n_triangles"] == len(f)  # 2 pi x 2 on a 1 x 1 square


def test_mirrored_and_collapsed_uvs_are_counted():
    v, f, uv = cylinder(16, 6)
    ref = np.arange(len(f))
    mirrored = uv.copy()
    mirrored[..., 0] = 1.0 - mirrored[..., 0]
    assert texture_quality(v, f, mirrored, v, f, uv, ref)["flipped"] == 1.0
    squashed = uv.copy()
    k = len(f) // 4
    squashed[:k] = uv[:k, :1]  # a quarter of the triangles: all three corners on one texel
    q = texture_quality(v, f, squashed, v, f, uv, ref)
    assert q["collapsed"] == pytest.approx(k / len(f)) and q["flipped"] == 0


def test_mirrored_halves_of_one_island_are_not_flips():
    """Game atlases lay the left and right halves over one another, joined at the centre
    line: one island, two orientations. Carried as they are, nothing is flipped."""
    v, f, uv = cylinder(16, 6)
    folded = uv.copy()
    folded[..., 0] = np.abs(folded[..., 0] - 0.5)
    assert (np.sign(np.cross(folded[:, 1] - folded[:, 0], folded[:, 2] - folded[:, 0])) < 0).mean() == 0.5
    q = texture_quality(v, f, folded, v, f, folded, np.arange(len(f)))
    assert q["flipped"] == 0 and q["collapsed"] == 0


def test_exact_map_is_kept():
    m = icosphere(3)
    tri, bary = vertices_as_points(m, np.arange(len(m.vertices)))
    tm = texture_map(m.vertices, m.faces, 1.3 * m.vertices + [0.5, 0, 0], m.faces, tri, bary)
    assert not tm.smoothed and tm.folded_before == 0
    assert np.array_equal(tm.triangles, tri) and np.array_equal(tm.barycentric, bary)


def test_noisy_map_is_unfolded_near_the_truth():
    m = icosphere(4)
    n = len(m.vertices)
    noisy = noisy_vertex_map(m, np.arange(n), share=0.15, rings=2, seed=3)
    tri, bary = vertices_as_points(m, noisy)
    tm = texture_map(m.vertices, m.faces, m.vertices, m.faces, tri, bary)
    assert tm.smoothed and tm.folded_before > 0.1 and tm.folded_after < 0.4 * tm.folded_before
    pts = np.einsum("nc,ncd->nd", tm.barycentric, m.vertices[m.faces[tm.triangles]])
    err_before = np.linalg.norm(m.vertices[noisy] - m.vertices, axis=1)
    err_after = np.linalg.norm(pts - m.vertices, axis=1)
    moved = noisy != np.arange(n)
    edge = np.linalg.norm(m.vertices[m.faces[:, 1]] - m.vertices[m.faces[:, 0]], axis=1).mean()
    assert err_after[moved].mean() < 0.65 * err_before[moved].mean()  # 0.57 measured: the noise is damped
    assert np.median(err_after) < 0.25 * edge  # and the right part of the map barely moved


def test_stray_vertices_stay_on_their_piece():
    """Two separate spheres on each side; 10 % of the first target sphere's vertices map onto
    the second source sphere. The texture map keeps the first sphere on the first."""
    s = icosphere(3)
    n = len(s.vertices)
    two = Mesh(np.vstack([s.vertices, s.vertices + [2.5, 0, 0]]), np.vstack([s.faces, s.faces + n]))
    true = np.arange(2 * n)
    rng = np.random.default_rng(0)
    stray = rng.choice(n, n // 10, replace=False)
    wrong = true.copy()
    wrong[stray] = n + rng.choice(n, len(stray))
    tri, bary = vertices_as_points(two, wrong)
    tm = texture_map(two.vertices, two.faces, two.vertices, two.faces, tri, bary)
    assert tm.smoothed and tm.folded_after < tm.folded_before
    on_first = tm.triangles < len(s.faces)
    assert on_first[:n].all() and not on_first[n:].any()


def test_mirrored_region_is_turned_back():
    """The map mirrors the top cap of a sphere (x -> -x above z = 0.3, a quarter of the
    surface): smooth, so smoothing alone keeps it; the texture map turns it back."""
    m = icosphere(4)
    v = m.vertices
    cap = v[:, 2] > 0.3
    img = v.copy()
    img[cap, 0] *= -1
    tri, bary, _ = project_to_surface(v, m.faces, img)
    tm = texture_map(v, m.faces, v, m.faces, tri, bary)
    assert tm.smoothed and tm.folded_before > 0.2 and tm.folded_after < 0.05


def test_map_leaves_a_textureless_cap():
    """A sphere's bottom cap (z < -0.9) is its own UV island drawn as a speck (1/100 of the
    texel density: a cap closing a piece, Soldier's neck), the dense map lays the band
    above it (-0.9 < z < -0.5) onto the cap and is noisy elsewhere. With the UVs the texture map puts no point on
    the cap and keeps the band near its true place."""
    m = icosphere(4)
    v, f = m.vertices, m.faces
    cap = (v[f][:, :, 2] < -0.9).all(axis=1)
    uv = 0.5 + 0.25 * v[f][:, :, :2]
    uv[cap] = [0.9, 0.05] + 0.0025 * v[f][cap][:, :, :2]
    assert np.array_equal(hidden_triangles(v, f, uv), cap)
    assert texture_quality(v, f, uv, v, f, uv, np.arange(len(f)))["hidden"] == pytest.approx(cap.mean())
    band = (v[:, 2] > -0.9) & (v[:, 2] < -0.5)
    img = v.copy()
    img[band] = v[band] * [0.2, 0.2, 0.0] + [0, 0, -0.99]  # the band pulled down onto the cap
    tri, bary, _ = project_to_surface(v, f, img)
    assert cap[tri[band]].all()
    top = v[:, 2] > -0.5  # and noisy elsewhere, so that smoothing pays
    noisy = noisy_vertex_map(m, np.arange(len(v)), share=0.15, rings=2, seed=3)
    t2, b2 = vertices_as_points(m, noisy)
    tri[top], bary[top] = t2[top], b2[top]
    tm = texture_map(v, f, v, f, tri, bary, source_uvs=uv)
    assert tm.smoothed and not cap[tm.triangles].any()
    pts = np.einsum("nc,ncd->nd", tm.barycentric, v[f[tm.triangles]])
    err = np.linalg.norm(pts - v, axis=1)
    assert np.median(err[band]) < 0.5 * np.median(np.linalg.norm(img - v, axis=1)[band])
    # without the UVs the band stays on the cap
    assert cap[texture_map(v, f, v, f, tri, bary).triangles[band]].mean() > 0.5
