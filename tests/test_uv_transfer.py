"""core.uv_transfer: islands, seam-aware corner UV transfer (synthetic seams + ICT FaceKit head)."""
import numpy as np
import pytest

from conftest import require_data
from core.uv_transfer import (UVTransferError, closest_points_on_triangles, corner_uv_errors,
                              project_to_surface, read_obj_uv_mesh, stretched_faces,
                              transfer_corner_uvs, triangle_texel_scales, uv_islands)


# ----------------------------------------------------------------------------- synthetic meshes

def cylinder(n_around: int, n_up: int, height: float = 2.0, phase: float = 0.0, quads: bool = False):
    """Open cylinder of radius 1 unwrapped with one seam at angle `phase`.

    Returns (vertices, faces or (loop_vertices, loop_starts), corner_uvs per loop). The seam
    column is duplicated in UV only (u=0 and u=1 on the same vertices): one island that is
    cut open along a line."""
    ang = phase + 2 * np.pi * np.arange(n_around) / n_around
    z = np.linspace(0, height, n_up + 1)
    verts = np.array([[np.cos(a), np.sin(a), zz] for zz in z for a in ang])
    loops, uvs = [], []
    for j in range(n_up):
        for i in range(n_around):
            i2 = (i + 1) % n_around
            quad = [j * n_around + i, j * n_around + i2, (j + 1) * n_around + i2, (j + 1) * n_around + i]
            u0, u1 = i / n_around, (i + 1) / n_around
            v0, v1 = j / n_up, (j + 1) / n_up
            quv = [(u0, v0), (u1, v0), (u1, v1), (u0, v1)]
            if quads:
                loops.append(quad)
                uvs.append(quv)
            else:
                loops += [[quad[0], quad[1], quad[2]], [quad[0], quad[2], quad[3]]]
                uvs += [[quv[0], quv[1], quv[2]], [quv[0], quv[2], quv[3]]]
    loops = np.array(loops)
    uvs = np.array(uvs, float)
    if quads:
        starts = np.arange(0, loops.size, 4)
        return verts, (loops.ravel(), starts), uvs.reshape(-1, 2)
    return verts, loops, uvs


def analytic_uv(points, phase=0.0, height=2.0):
    ang = np.mod(np.arctan2(points[:, 1], points[:, 0]) - phase, 2 * np.pi)
    return np.column_stack([ang / (2 * np.pi), points[:, 2] / height])


def circular_u_error(uv, ref):
    du = np.abs(uv[:, 0] - ref[:, 0]) % 1.0
    du = np.minimum(du, 1 - du)
    return np.hypot(du, uv[:, 1] - ref[:, 1])


# ----------------------------------------------------------------------------- islands

def test_islands_two_charts_and_cut_cylinder():
    v, f, uv = cylinder(12, 3)
    assert uv_islands(f, uv).max() == 0  # cut open along a line, but still one connected chart
    uv2 = uv.copy()
    top = (f >= 2 * 12).all(axis=1)  # the top row of faces gets its own chart
    uv2[top] += np.array([2.0, 0.0])
    isl = uv_islands(f, uv2)
    assert isl.max() == 1 and (isl[top] == isl[top][0]).all() and (isl[~top] != isl[top][0]).all()


def test_islands_weld_split_vertices():
    """A mesh split at every vertex (glTF-like) is still one island once positions are welded."""
    v, f, uv = cylinder(8, 2)
    vs = v[f.ravel()]
    fs = np.arange(len(vs)).reshape(-1, 3)
    assert uv_islands(fs, uv).max() == len(fs) - 1
    assert uv_islands(fs, uv, vertices=vs).max() == 0


def test_closest_points_on_triangles_matches_brute_force():
    rng = np.random.default_rng(3)
    a, b, c = rng.normal(size=(3, 200, 3))
    p = rng.normal(size=(200, 3)) * 2
    q, w = closest_points_on_triangles(p, a, b, c)
    assert np.allclose(w.sum(1), 1) and (w > -1e-12).all()
    s = rng.random((4000, 2))
    s = np.where(s.sum(1, keepdims=True) > 1, 1 - s, s)
    for i in range(0, 200, 17):
        grid = a[i] + s[:, :1] * (b[i] - a[i]) + s[:, 1:] * (c[i] - a[i])
        assert np.linalg.norm(q[i] - p[i]) <= np.linalg.norm(grid - p[i], axis=1).min() + 1e-9


# ----------------------------------------------------------------------------- transfer

def _map_by_projection(sv, sf, target_points):
    t, b, _ = project_to_surface(sv, sf, target_points)
    return t, b


def test_cylinder_seam_resolved_triangles():
    """Target: a rotated, coarser cylinder; naive transfer streaks across the seam, resolved does not."""
    sv, sf, suv = cylinder(48, 10)
    tv, tf, _ = cylinder(17, 5, phase=0.37)
    tri, bary = _map_by_projection(sv, sf, tv)
    scale = triangle_texel_scales(sv, sf, suv)
    naive = transfer_corner_uvs(sf, suv, tri, bary, tf, source_vertices=sv, resolve_seams=False)
    res = transfer_corner_uvs(sf, suv, tri, bary, tf, source_vertices=sv)
    pts = tv[tf.ravel()]
    n_str = stretched_faces(naive.loop_uvs, naive.loop_starts, pts, scale[naive.loop_triangles])
    r_str = stretched_faces(res.loop_uvs, res.loop_starts, pts, scale[res.loop_triangles])
    assert n_str.sum() >= 5  # the column of target faces across the seam (u jumps 0 <-> 1)
    assert r_str.sum() == 0
    assert res.resolved_faces > 0 and res.straddling_after == 0
    # every corner still carries the right texture point (u modulo the seam)
    err = circular_u_error(res.loop_uvs, analytic_uv(pts))
    assert np.percentile(err, 95) < 1e-3 and err.max() < 0.01
    # and each face is expressed in ONE chart: its u values span less than one target face
    span = np.ptp(res.corner_uvs[:, :, 0], axis=1)
    assert span.max() < 2.0 / 17


def test_cylinder_seam_resolved_quads():
    """Polygons (Blender loops): per-loop UVs for quads, same guarantees."""
    sv, sf, suv = cylinder(40, 8)
    tv, (loops, starts), _ = cylinder(13, 4, phase=1.1, quads=True)
    tri, bary = _map_by_projection(sv, sf, tv)
    res = transfer_corner_uvs(sf, suv, tri, bary, target_loop_vertices=loops,
                              target_loop_starts=starts, source_vertices=sv)
    assert res.loop_uvs.shape == (len(loops), 2) and len(res.face_island) == len(starts)
    assert res.resolved_faces > 0 and res.straddling_after == 0
    span = np.ptp(res.loop_uvs[:, 0].reshape(-1, 4), axis=1)
    assert span.max() < 2.0 / 13
    err = circular_u_error(res.loop_uvs, analytic_uv(tv[loops], phase=0.0))
    assert err.max() < 0.01
    with pytest.raises(UVTransferError):
        res.corner_uvs  # quads have no (m, 3, 2) view


def test_transfer_bad_input():
    sv, sf, suv = cylinder(8, 2)
    tri = np.zeros(len(sv), np.int64)
    bary = np.tile([1.0, 0, 0], (len(sv), 1))
    with pytest.raises(UVTransferError, match="barycentric"):
        transfer_corner_uvs(sf, suv, tri, bary[:-1], sf)
    with pytest.raises(UVTransferError, match="source's"):
        transfer_corner_uvs(sf, suv, tri + len(sf), bary, sf)
    with pytest.raises(UVTransferError, match="corner UVs"):
        transfer_corner_uvs(sf, suv[:, :2], tri, bary, sf)
    with pytest.raises(UVTransferError, match="target vertices"):
        transfer_corner_uvs(sf, suv, tri[:3], bary[:3], sf)
    with pytest.raises(UVTransferError, match="loop"):
        transfer_corner_uvs(sf, suv, tri, bary, target_loop_vertices=[0, 1], target_loop_starts=[0])


# ----------------------------------------------------------------------------- ICT FaceKit (real)

HEAD_VERTICES = 11248  # face + head and neck: two UV islands meeting along a seam, plus cuts


@pytest.fixture(scope="module")
def ict_head():
    d = require_data("ict_facekit")
    mesh = read_obj_uv_mesh(d / "generic_neutral_mesh.obj", max_vertex=HEAD_VERTICES)
    z = np.load(d / "ict_shapes_delta_float32.npz")
    n = HEAD_VERTICES
    va = z["neutral"][:n] + 2.5 * z["identity_deltas"][0, :n]
    vb = z["neutral"][:n] - 2.5 * z["identity_deltas"][0, :n] + 2.0 * z["identity_deltas"][1, :n]
    rng = np.random.default_rng(0)
    perm = rng.permutation(n)  # perm[j] = vertex of A for vertex j of B
    inv = np.empty_like(perm)
    inv[perm] = np.arange(n)
    return dict(va=np.asarray(va, float), faces=mesh.faces, uvs=mesh.uvs,
                vb=np.asarray(vb, float)[perm], fb=inv[mesh.faces], perm=perm, rng=rng)


def _exact_map(h, seed=1):
    """Ground truth: each B vertex -> its A vertex, expressed on a random incident triangle
    (so that seam vertices often point into the neighbouring chart)."""
    f = h["faces"]
    rng = np.random.default_rng(seed)
    face_of = np.repeat(np.arange(len(f)), 3)
    order = rng.permutation(f.size)
    tri_of_vertex = np.zeros(len(h["va"]), np.int64)
    tri_of_vertex[f.ravel()[order]] = face_of[order]
    tri = tri_of_vertex[h["perm"]]
    bary = (f[tri] == h["perm"][:, None]).astype(float)
    return tri, bary


def test_ict_islands(ict_head):
    isl = uv_islands(ict_head["faces"], ict_head["uvs"], ict_head["va"])
    assert isl.max() == 1  # face and head/neck


def test_ict_ground_truth_map_is_exact_after_resolution(ict_head):
    h = ict_head
    tri, bary = _exact_map(h)
    naive = transfer_corner_uvs(h["faces"], h["uvs"], tri, bary, h["fb"], source_vertices=h["va"],
                                resolve_seams=False)
    res = transfer_corner_uvs(h["faces"], h["uvs"], tri, bary, h["fb"], source_vertices=h["va"])
    # target face i is source face i (vertex order shuffled), so the truth is the source's own corner UVs
    e_naive = corner_uv_errors(naive.corner_uvs, h["uvs"])
    e = corner_uv_errors(res.corner_uvs, h["uvs"])
    assert (e_naive > 0.01).mean() > 0.005  # seam corners picked up the other chart's UV
    assert res.straddling_before > 0.01 and res.straddling_after == 0
    assert e.max() < 1e-9


def test_ict_noisy_map_no_stretched_faces(ict_head):
    """A map with noise of half an edge length: the resolved transfer leaves (almost) no face
    stretched across a seam, the naive one leaves every seam face."""
    h = ict_head
    va, f = h["va"], h["faces"]
    edge = np.linalg.norm(va[f[:, 1]] - va[f[:, 0]], axis=1).mean()
    p = va[h["perm"]] + np.random.default_rng(5).normal(scale=0.5 * edge, size=(len(va), 3))
    tri, bary, _ = project_to_surface(va, f, p)
    scale = triangle_texel_scales(va, f, h["uvs"])
    out = {}
    for resolve in (False, True):
        r = transfer_corner_uvs(f, h["uvs"], tri, bary, h["fb"], source_vertices=va, resolve_seams=resolve)
        pts = np.einsum("nc,ncd->nd", bary, va[f[tri]])[h["fb"].ravel()]
        out[resolve] = (stretched_faces(r.loop_uvs, r.loop_starts, pts, scale[r.loop_triangles]).mean(),
                        np.percentile(corner_uv_errors(r.corner_uvs, h["uvs"]), 95))
    assert out[False][0] > 0.02
    assert out[True][0] < out[False][0] / 20
    assert out[True][1] <= out[False][1]


def test_ict_transfer_same_in_chunks_and_threads(ict_head, monkeypatch):
    """The nearest triangles (core.surface_points), the chart patches (core.chart_patches) and
    the unfolded corners (core.uv_transfer) answered in three chunks on three threads give the
    transfer of one piece on one thread, bit for bit."""
    import core.chart_patches as chart_patches
    import core.surface_points as surface_points
    import core.uv_transfer as uv_transfer

    h = ict_head
    va, f = h["va"], h["faces"]
    edge = np.linalg.norm(va[f[:, 1]] - va[f[:, 0]], axis=1).mean()
    p = va[h["perm"]] + np.random.default_rng(5).normal(scale=0.5 * edge, size=(len(va), 3))
    out = []
    for chunk, corners, n in ((10 ** 9, 10 ** 9, "1"), (997, 7, "3")):
        monkeypatch.setattr(surface_points, "CHUNK", chunk)
        monkeypatch.setattr(chart_patches, "CHUNK", chunk)
        monkeypatch.setattr(uv_transfer, "UNFOLD_CHUNK", corners)
        monkeypatch.setenv("SHAPECOLL_THREADS", n)
        tri, bary, d = project_to_surface(va, f, p)
        r = transfer_corner_uvs(f, h["uvs"], tri, bary, h["fb"], source_vertices=va)
        out.append((tri, bary, d, r))
    (t0, b0, d0, r0), (t1, b1, d1, r1) = out
    assert len(p) > 3 * 997 and r0.n_resolved_corners > 3 * 7
    assert np.array_equal(t0, t1) and np.array_equal(b0, b1) and np.array_equal(d0, d1)
    for k in ("loop_uvs", "face_island", "loop_triangles", "loop_points", "face_triangles"):
        assert np.array_equal(getattr(r0, k), getattr(r1, k)), k
    assert (r0.straddling_before, r0.straddling_after, r0.n_resolved_corners, r0.resolved_faces) == \
        (r1.straddling_before, r1.straddling_after, r1.n_resolved_corners, r1.resolved_faces)


def test_ict_warm_up_answers_the_write_back(ict_head, monkeypatch):
    """core.uv_prepare.warm_up (what the batch runs beside the dense map): the texture map, the
    seam-aware transfer and the quality after it are the cold ones bit for bit, and neither the
    target's Laplacian nor the source's chart adjacency is built again."""
    import robust_laplacian

    import core.uv_islands as uv_islands_module
    from core.content_memo import forget_all
    from core.texture_map import hidden_triangles, texture_map
    from core.texture_quality import texture_quality
    from core.uv_prepare import warm_up

    h = ict_head
    va, f, uvs, vb, fb = h["va"], h["faces"], h["uvs"], h["vb"], h["fb"]
    edge = np.linalg.norm(va[f[:, 1]] - va[f[:, 0]], axis=1).mean()
    p = va[h["perm"]] + np.random.default_rng(5).normal(scale=0.5 * edge, size=(len(va), 3))
    tri, bary, _ = project_to_surface(va, f, p)

    def write_back():
        isl = uv_islands(f, uvs, va)
        hid = hidden_triangles(va, f, uvs, isl)
        tm = texture_map(va, f, vb, fb, tri, bary, source_uvs=uvs, source_islands=isl, hidden=hid)
        r = transfer_corner_uvs(f, uvs, tm.triangles, tm.barycentric, fb, source_vertices=va, source_islands=isl,
                                hidden=hid if tm.smoothed else None)
        q = texture_quality(vb, fb, r.corner_uvs, va, f, uvs, r.face_triangles, source_islands=isl, hidden=hid)
        return tm, r, q

    forget_all()
    cold = write_back()
    forget_all()
    warm_up(va, f, uvs, vb, fb)

    def rebuilt(*a, **k):
        raise AssertionError("computed again after the warm-up")

    monkeypatch.setattr(robust_laplacian, "mesh_laplacian", rebuilt)
    monkeypatch.setattr(uv_islands_module, "_adjacency", rebuilt)
    warm = write_back()
    forget_all()
    assert cold[0].folded_before > 0  # the texture map went through the target's Laplacian
    for a, b in ((cold[0].triangles, warm[0].triangles), (cold[0].barycentric, warm[0].barycentric),
                 (cold[1].loop_uvs, warm[1].loop_uvs), (cold[1].face_triangles, warm[1].face_triangles),
                 (cold[1].loop_triangles, warm[1].loop_triangles)):
        assert np.array_equal(a, b)
    assert (cold[0].smoothed, cold[0].folded_after) == (warm[0].smoothed, warm[0].folded_after)
    assert cold[2] == warm[2]
