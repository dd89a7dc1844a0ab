"""Laplacians and eigenbases: analytic meshes (always run) and the multi-piece Mixamo bodies."""
import numpy as np
import pytest

from conftest import require_data
import synthetic_shapes
from core.laplacian import SpectralCache, laplace_operator, spectral_basis, weld_mesh
from core.mesh import Mesh
from core.shape_difference import inverse_eigenvalues


def icosphere(level: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere (vertices (n, 3), faces (m, 3)), 10 * 4^level + 2 vertices (tests/synthetic_shapes.py)."""
    m = synthetic_shapes.icosphere(level)
    return m.vertices, m.faces


def test_sphere_spectrum_matches_analytic():
    v, f = icosphere(3)
    op = laplace_operator(Mesh(v * 7.0, f, name="sphere"))
    assert op.kind == "mesh" and op.n_components == 1
    assert op.mass.sum() == pytest.approx(1.0)
    b = spectral_basis(op, 16)
    # unit-area sphere: lambda = l (l + 1) / r^2 with 4 pi r^2 = 1 -> 8 pi (x3), 24 pi (x5), 48 pi (x7)
    expect = 4 * np.pi * np.repeat([0, 2, 6, 12], [1, 3, 5, 7])
    assert b.eigenvalues[0] == pytest.approx(0.0, abs=1e-8)
    assert np.allclose(b.eigenvalues[1:], expect[1:], rtol=0.03)
    G = b.eigenvectors.T @ (op.mass[:, None] * b.eigenvectors)
    assert np.allclose(G, np.eye(16), atol=1e-8)


def test_welding_split_seam_gives_the_same_operator():
    v, f = icosphere(2)
    # split every vertex used by faces touching x > 0.5 into a duplicate (a UV seam)
    dup = np.flatnonzero(v[:, 0] > 0.5)
    vs = np.concatenate([v, v[dup]])
    remap = np.arange(len(v))
    remap[dup] = len(v) + np.arange(len(dup))
    fs = f.copy()
    sel = (v[f][:, :, 0] > 0.5).all(1)
    fs[sel] = remap[f[sel]]
    m = Mesh(vs, fs, name="seamed")
    w = weld_mesh(m)
    assert len(w.vertices) == len(v)
    op1 = laplace_operator(Mesh(v, f))
    op2 = laplace_operator(m)
    assert op2.n_components == 1 and op2.kind == "mesh"
    b1, b2 = spectral_basis(op1, 10), spectral_basis(op2, 10)
    assert np.allclose(b1.eigenvalues, b2.eigenvalues, rtol=1e-6, atol=1e-8)
    # every original vertex (also the duplicates) has a value; duplicates equal their twin
    ev = b2.on_vertices()
    assert ev.shape == (len(vs), 10)
    assert np.allclose(ev[dup], ev[remap[dup]])


def test_two_pieces_zero_eigenvalues_and_pseudo_inverse():
    v, f = icosphere(2)
    two = Mesh(np.concatenate([v, v + [5.0, 0, 0]]), np.concatenate([f, f + len(v)]), name="two")
    opm = laplace_operator(two, kind="mesh")
    assert opm.n_components == 2
    b = spectral_basis(opm, 8)
    assert b.n_zero == 2 and np.all(b.eigenvalues[:2] < 1e-8) and b.eigenvalues[2] > 1.0
    inv = inverse_eigenvalues(b)
    assert np.all(inv[:2] == 0) and np.allclose(inv[2:], 1 / b.eigenvalues[2:])
    # auto: several pieces -> the pieces operator (no point-cloud coupling spans 5 radii)
    opa = laplace_operator(two)
    assert opa.kind == "pieces" and opa.n_components == 2
    assert abs(opa.stiffness - opm.stiffness).max() == 0 and np.allclose(opa.mass, opm.mass)
    # the plain point-cloud Laplacian's kNN graph keeps them apart too
    opc = laplace_operator(two, kind="point_cloud")
    assert opc.kind == "point_cloud" and opc.n_components == 2


def test_pieces_operator_couples_touching_pieces_only_across_pieces():
    """Two spheres overlapping by a fifth of a radius: the pieces operator is the mesh
    Laplacian of each plus point-cloud couplings between them (one component, PSD,
    constants in the kernel); the couplings it adds all join the two pieces."""
    v, f = icosphere(3)
    two = Mesh(np.concatenate([v, v + [1.8, 0, 0]]), np.concatenate([f, f + len(v)]), name="touching")
    opm, opp = laplace_operator(two, kind="mesh"), laplace_operator(two, kind="pieces")
    assert opm.n_components == 2 and opp.n_components == 1 and opp.kind == "pieces"
    extra = (opp.stiffness - opm.stiffness).tocoo()
    off = (extra.row != extra.col) & (np.abs(extra.data) > 1e-12)
    assert off.sum() > 0
    assert np.all((extra.row[off] < len(v)) != (extra.col[off] < len(v)))  # across the pieces
    assert np.all(extra.data[off] < 0)  # positive couplings
    assert np.allclose(opp.stiffness @ np.ones(2 * len(v)), 0, atol=1e-9)
    b = spectral_basis(opp, 6)
    assert b.eigenvalues[0] < 1e-8 < b.eigenvalues[1]


def test_knn_bridges_couple_touching_pieces_like_the_point_cloud():
    """kind "pieces_knn" ("auto_knn" for several pieces): the same mesh Laplacian per piece,
    the couplings between the pieces from knn_bridges; on two overlapping spheres they join
    only the two pieces, are positive, keep the constants in the kernel, and carry about the
    point-cloud bridges' total weight. One piece: "auto_knn" is the plain mesh operator."""
    from core.laplacian import knn_bridges

    v, f = icosphere(3)
    two = Mesh(np.concatenate([v, v + [1.8, 0, 0]]), np.concatenate([f, f + len(v)]), name="touching")
    opm, opp = laplace_operator(two, kind="mesh"), laplace_operator(two, kind="pieces")
    opk = laplace_operator(two, kind="auto_knn")
    assert opk.kind == "pieces_knn" and opk.n_components == 1
    assert np.array_equal(opk.mass, opp.mass)
    extra = (opk.stiffness - opm.stiffness).tocoo()
    off = (extra.row != extra.col) & (np.abs(extra.data) > 1e-12)
    assert off.sum() > 0
    assert np.all((extra.row[off] < len(v)) != (extra.col[off] < len(v)))  # across the pieces
    assert np.all(extra.data[off] < 0)
    assert np.allclose(opk.stiffness @ np.ones(2 * len(v)), 0, atol=1e-9)
    w_pc = -(opp.stiffness - opm.stiffness).tocoo().data.clip(max=0).sum()
    w_knn = -extra.data[off].sum()
    assert 0.5 < w_knn / w_pc < 2.0, (w_knn, w_pc)
    piece = np.repeat([0, 1], len(v))
    B = knn_bridges(two.vertices, piece)
    assert abs(B - B.T).max() == 0 and B.diagonal().max() == 0
    one = laplace_operator(Mesh(v, f), kind="auto_knn")
    assert one.kind == "mesh" and abs(one.stiffness - laplace_operator(Mesh(v, f)).stiffness).max() == 0


def test_cache_slices_larger_basis():
    v, f = icosphere(2)
    m = Mesh(v, f, name="s")
    c = SpectralCache()
    b20 = c.basis(m, 20)
    b10 = c.basis(Mesh(v.copy(), f.copy(), name="same content"), 10)
    assert b10.operator is b20.operator
    assert np.allclose(b10.eigenvalues, b20.eigenvalues[:10])


def test_cache_directory_round_trip_leaves_only_whole_files(tmp_path):
    """SpectralCache(directory=): a basis written by one cache is read back by another
    bit for bit (no eigensolve), and only the final .npz is left in the directory (written
    to a temporary file and renamed, so concurrent readers never see a partial file)."""
    v, f = icosphere(2)
    m = Mesh(v * [1.0, 1.2, 0.9], f, name="s")
    first = SpectralCache(directory=str(tmp_path))
    b = first.basis(m, 12)
    files = sorted(p.name for p in tmp_path.iterdir())
    assert len(files) == 1 and files[0].endswith(".npz")
    second = SpectralCache(directory=str(tmp_path))
    r = second.basis(Mesh(v * [1.0, 1.2, 0.9], f, name="same content"), 12)
    assert second.stats["eigenbasis_disk_hits"] == 1 and second.stats["eigenbasis_n"] == 0
    assert np.array_equal(r.eigenvalues, b.eigenvalues) and np.array_equal(r.eigenvectors, b.eigenvectors)


def test_cache_builds_two_bases_side_by_side_as_one_by_one():
    """SpectralCache.bases (threads) stores the very arrays basis() builds one at a time."""
    v, f = icosphere(3)
    meshes = [Mesh(v * [1.0, 1.3, 0.8], f, name="a"), Mesh(v * [0.9, 1.0, 1.4], f, name="b")]
    side = SpectralCache()
    side.bases(meshes + [meshes[0]], 20)
    assert side.stats["eigenbasis_n"] == 2
    one = SpectralCache()
    for m in meshes:
        a, b = side.basis(m, 20), one.basis(m, 20)
        assert np.array_equal(a.eigenvalues, b.eigenvalues) and np.array_equal(a.eigenvectors, b.eigenvectors)
    assert side.stats["eigenbasis_n"] == 2  # nothing built again


def test_mixamo_multi_piece_body_point_cloud_operator():
    path = require_data("mixamo_xbot_ybot", "Xbot.glb")
    from glb import read_glb_mesh

    v, f = read_glb_mesh(path, "Beta_Surface")
    m = Mesh(v, f, name="Xbot Beta_Surface")
    w = weld_mesh(m)
    assert len(v) == 15901 and len(w.vertices) == 14232  # glTF splits at UV seams; welding undoes it
    op_mesh = laplace_operator(m, kind="mesh")
    assert op_mesh.n_components == 48  # 48 rigid pieces: a mesh Laplacian sees 48 constant modes
    op = laplace_operator(m)
    assert op.kind == "pieces"
    b = spectral_basis(op, 36)
    assert np.isfinite(b.eigenvalues).all() and np.isfinite(b.eigenvectors).all()
    n_zero = int((b.eigenvalues < 1e-6).sum())
    assert n_zero == op.n_components <= 2  # the kNN patches bridge (almost) every gap
    G = b.eigenvectors.T @ (op.mass[:, None] * b.eigenvectors)
    assert np.allclose(G, np.eye(36), atol=1e-6)
    # sensible: Weyl's law for a unit-area surface, lambda_k ~ 4 pi k (the cat mesh gives 0.6-0.9)
    k = np.arange(20, 36)
    ratio = b.eigenvalues[k] / (4 * np.pi * k)
    assert np.all((ratio > 0.4) & (ratio < 1.5)), ratio


def test_mixamo_knn_bridges_carry_the_point_cloud_couplings():
    """X Bot's Beta_Surface (48 pieces): the "pieces_knn" operator (the matching proxies',
    core.proxy) joins the pieces as "pieces" does but for one weakly held piece: the total weight between
    the pieces within 20 % and the weight between every two pieces correlated (measured on
    it: ratio 1.02, correlation 0.99)."""
    import scipy.sparse as sp

    from core.laplacian import piece_labels

    path = require_data("mixamo_xbot_ybot", "Xbot.glb")
    from glb import read_glb_mesh

    v, f = read_glb_mesh(path, "Beta_Surface")
    m = Mesh(v, f, name="Xbot Beta_Surface")
    opm, opp, opk = (laplace_operator(m, kind=k) for k in ("mesh", "pieces", "pieces_knn"))
    # a 523-vertex piece (alone without Alpha_Joints) hangs on 16 point-cloud couplings of total
    # weight 1.2 (its own: 2063), reached by 30-NN patches and by no 12-NN pair: one more component
    assert opp.n_components == 2 and opk.n_components == 3
    n = opm.n_welded
    _, piece = piece_labels(opm.welded.faces, n)
    Q = sp.coo_matrix((np.ones(n), (np.arange(n), piece)), shape=(n, piece.max() + 1)).tocsr()
    Cp, Ck = ((Q.T @ (opm.stiffness - op.stiffness) @ Q).toarray() for op in (opp, opk))  # between pieces
    np.fill_diagonal(Cp, 0)
    np.fill_diagonal(Ck, 0)
    assert 0.8 < Ck.sum() / Cp.sum() < 1.2, (Ck.sum(), Cp.sum())
    assert np.corrcoef(Cp.ravel(), Ck.ravel())[0, 1] > 0.95
