"""Mesh and collection reading and validation (synthetic files; always run)."""
import numpy as np
import pytest

from core.collection import Collection, read_collection
from core.errors import CollectionError, MeshError
from core.mesh import Mesh, read_mesh

QUAD_OBJ = """# a unit square as one quad and a triangle fan pentagon
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 2 0.5 0
vt 0 0
vt 1 0
vn 0 0 1
o square
usemtl mat
f 1/1/1 2/2/1 3//1 4
f 2 5 3
"""


def test_obj_quads_fan_triangulated_1_based(tmp_path):
    p = tmp_path / "sq.obj"
    p.write_text(QUAD_OBJ)
    m = read_mesh(p)
    assert m.vertices.shape == (5, 3)
    assert m.faces.tolist() == [[0, 1, 2], [0, 2, 3], [1, 4, 2]]
    assert m.total_area() == pytest.approx(1.5)


def test_obj_negative_indices(tmp_path):
    p = tmp_path / "neg.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n")
    assert read_mesh(p).faces.tolist() == [[0, 1, 2]]


def test_off_and_ply_pentagon(tmp_path):
    verts = np.array([[0, 0, 0], [1, 0, 0], [1.3, 0.9, 0], [0.5, 1.5, 0], [-0.3, 0.9, 0]], float)
    off = tmp_path / "p.off"
    off.write_text("OFF\n5 1 0\n" + "\n".join(" ".join(map(str, v)) for v in verts) + "\n5 0 1 2 3 4\n")
    m = read_mesh(off)
    assert m.faces.tolist() == [[0, 1, 2], [0, 2, 3], [0, 3, 4]]
    plyfile = pytest.importorskip("plyfile")
    vx = np.array([tuple(v) for v in verts], dtype=[("x", "f4"), ("y", "f4"), ("z", "f4")])
    fc = np.array([([0, 1, 2, 3, 4],)], dtype=[("vertex_indices", "i4", (5,))])
    ply = tmp_path / "p.ply"
    plyfile.PlyData([plyfile.PlyElement.describe(vx, "vertex"), plyfile.PlyElement.describe(fc, "face")]).write(str(ply))
    mp = read_mesh(ply)
    assert np.allclose(mp.vertices, verts, atol=1e-6)
    assert mp.faces.tolist() == m.faces.tolist()


def test_bad_meshes_have_clear_errors(tmp_path):
    with pytest.raises(MeshError, match="NaN"):
        Mesh(np.array([[0, 0, 0], [1, 0, np.nan], [0, 1, 0]]), np.array([[0, 1, 2]]), name="nanmesh")
    with pytest.raises(MeshError, match="no triangles"):
        Mesh(np.zeros((3, 3)), np.zeros((0, 3), int), name="empty")
    with pytest.raises(MeshError, match="out of range"):
        Mesh(np.eye(3), np.array([[0, 1, 3]]), name="badidx")
    p = tmp_path / "lines.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nf 1 2\n")
    with pytest.raises(MeshError, match="lines.obj"):
        read_mesh(p)
    with pytest.raises(MeshError, match="no such file"):
        read_mesh(tmp_path / "missing.obj")


def _tri(shift=0.0, n=4):
    g = np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1).reshape(-1, 2).astype(float)
    v = np.concatenate([g, np.zeros((len(g), 1)) + shift], 1)
    f = []
    for i in range(n - 1):
        for j in range(n - 1):
            a = i * n + j
            f += [[a, a + n, a + 1], [a + 1, a + n, a + n + 1]]
    return v, np.array(f)


def test_collection_errors(tmp_path):
    v, f = _tri()
    m = Mesh(v, f, name="m0")
    with pytest.raises(CollectionError, match="at least 2"):
        Collection([m], name="tiny")
    v2, f2 = _tri(n=5)
    with pytest.raises(CollectionError, match="give a vertex map"):
        Collection([m, Mesh(v2, f2, name="m5")], name="mixed")
    with pytest.raises(CollectionError, match="out of range"):
        Collection([m, Mesh(v2, f2, name="m5")], [None, np.full(25, 99)], name="badmap")
    col = Collection([m, Mesh(v2, f2, name="m5")], [None, np.arange(25) % 16], name="ok")
    assert col.map_to_first(1).max() == 15
    # directories
    d = tmp_path / "col"
    d.mkdir()
    (d / "a.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n")
    with pytest.raises(CollectionError, match="at least 2 mesh files"):
        read_collection(d)
    (d / "b.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 1 1 0\nf 1 2 3\nf 2 4 3\n")
    with pytest.raises(CollectionError, match="vertex map"):
        read_collection(d)
    maps = tmp_path / "maps"
    maps.mkdir()
    (maps / "b.txt").write_text("0\n1\n2\n7\n")
    with pytest.raises(CollectionError, match="out of range"):
        read_collection(d, maps)
    (maps / "b.txt").write_text("0\n1\n2\n1\n")
    col = read_collection(d, maps)
    assert [s.name.endswith(x) for s, x in zip(col.shapes, ("a.obj", "b.obj"))] == [True, True]
    assert col.intra_maps[1].tolist() == [0, 1, 2, 1]


def test_obj_bulk_read_same_as_line_by_line(tmp_path):
    """The bulk path (triangles, "v x y z" lines) gives the line-by-line reader's arrays bit
    for bit; files it does not cover (polygons, relative indices, errors) fall back."""
    from conftest import DATA
    from core.mesh import _obj_bulk, _obj_lines, _read_obj

    p = tmp_path / "tri.obj"
    p.write_text("# c\nv 0.1 0 -0.3\nvn 0 0 1\nv 1e-3 2 0\nv 0 1 0.5\nv 3 3 3\nf 1//1 2//1 3//1\nf 2/1 4/1 3/1\nf 1 2 4\n")
    text = p.read_text()
    assert _obj_bulk(text) is not None
    v, f = _read_obj(str(p))
    v2, f2 = _obj_lines(str(p), text.split("\n"))
    assert v.tobytes() == v2.tobytes() and np.array_equal(f, f2) and f.dtype == f2.dtype
    assert f.tolist() == [[0, 1, 2], [1, 3, 2], [0, 1, 3]]
    for other in (QUAD_OBJ, "v 0 0 0\nv 1 0 0\nv 0 1 0\nf -3 -2 -1\n", "v 0 0 0 1\nv 1 0 0\nv 0 1 0\nf 1 2 3\n"):
        assert _obj_bulk(other) is None
    cat = DATA / "sumner_cat_lion" / "cat-poses" / "cat-01.obj"
    if cat.is_file():  # a real file: the bulk path reads it, identically
        text = cat.read_text(errors="replace")
        assert _obj_bulk(text) is not None
        v, f = _read_obj(str(cat))
        v2, f2 = _obj_lines(str(cat), text.split("\n"))
        assert v.shape == (7207, 3) and v.tobytes() == v2.tobytes() and np.array_equal(f, f2)


def test_mesh_key_follows_replaced_arrays():
    from core.laplacian import mesh_key

    m = Mesh(np.eye(3), np.array([[0, 1, 2]]))
    k = mesh_key(m)
    assert mesh_key(m) == k == mesh_key(Mesh(np.eye(3), np.array([[0, 1, 2]])))
    m.vertices = 2 * np.eye(3)
    assert mesh_key(m) != k
    assert mesh_key(m) == mesh_key(Mesh(2 * np.eye(3), np.array([[0, 1, 2]])))
