"""core.triangle_naming: a mapped point on an edge or vertex of the source is named by one
rule, whatever triangle the search named it by (two triangles across a UV seam; ICT head)."""
import numpy as np

from core.texture_map import texture_map
from core.triangle_naming import canonical_triangles, neighbour_means
from test_uv_transfer import _exact_map, ict_head  # noqa: F401 (the fixture)


def test_points_on_a_seam_edge_take_the_side_their_neighbours_are_on():
    # two triangles across the diagonal of the unit square, split at the seam (3, 4 are 1, 2 again)
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [1, 0, 0], [0, 1, 0.]])
    F = np.array([[0, 1, 2], [4, 3, 5]])
    weld = np.array([0, 1, 2, 3, 1, 2])
    on_edge = np.array([[0, 0.5, 0.5], [0.5, 0, 0.5]])  # the same point named by triangle 0, then 1
    for tri, bary in ((np.array([0, 0]), on_edge[[0, 0]]), (np.array([1, 1]), on_edge[[1, 1]])):
        toward = np.array([[0.9, 0.9, 0], [0.1, 0.1, 0]])  # the first's neighbours beyond the edge, the second's before
        t, b = canonical_triangles(V, F, weld, tri, bary, toward=toward)
        assert t.tolist() == [1, 0]
        assert np.allclose(np.einsum("nk,nkd->nd", b, V[F[t]]), [0.5, 0.5, 0])
        # no side to tell (the neighbours' mean on the edge itself): the lowest index
        t, b = canonical_triangles(V, F, weld, tri, bary, toward=np.array([[0.3, 0.7, 0], [0.5, 0.5, 0]]))
        assert t.tolist() == [0, 0] and np.array_equal(b, on_edge[[0, 0]])
    # a coordinate within TOL of 0 is on the edge (snapped), one above it is inside
    t, b = canonical_triangles(V, F, weld, np.array([0, 0]), np.array([[1e-12, 0.5, 0.5 - 1e-12], [1e-6, 0.5, 0.5 - 1e-6]]),
                               toward=np.array([[0.9, 0.9, 0], [0.9, 0.9, 0]]))
    assert t.tolist() == [1, 0] and b[0, 1] == 0 and b[1, 0] == 1e-6


def test_ict_vertex_map_named_by_any_incident_triangle_is_named_once(ict_head):
    """The exact map B -> A expressed on a random incident triangle of each vertex (three
    seeds: seam vertices point into either chart): canonically named, all are the same map,
    and the texture map's fold test (it reads the triangle's normal) reads the same; named as
    given, it does not."""
    h = ict_head
    va, f = h["va"], h["faces"]
    vb = h["vb"] + np.random.default_rng(3).normal(scale=1e-3, size=h["vb"].shape)
    raw, named, folded_raw, folded = [], [], [], []
    for seed in (1, 2, 3):
        tri, bary = _exact_map(h, seed)
        P = np.einsum("nk,nkd->nd", bary, va[f[tri]])
        c, d = canonical_triangles(va, f, None, tri, bary, toward=neighbour_means(P, h["fb"]))
        assert np.abs(np.einsum("nk,nkd->nd", d, va[f[c]]) - P).max() < 1e-12  # the points did not move
        raw.append(tri)
        named.append((c, d))
        folded_raw.append(texture_map(va, f, vb, h["fb"], tri, bary, source_uvs=h["uvs"]).folded_before)
        folded.append(texture_map(va, f, vb, h["fb"], c, d, source_uvs=h["uvs"]).folded_before)
    assert (raw[0] != raw[1]).mean() > 0.5  # the searches' namings differ
    assert all(np.array_equal(c, named[0][0]) and np.array_equal(d, named[0][1]) for c, d in named)
    assert len(set(folded_raw)) > 1 and len(set(folded)) == 1  # measured: 1.8e-4 / 1.8e-4 / 4.5e-5; 1.8e-4
