"""Triangle meshes: the `Mesh` container, file readers (.obj, .off, .ply) and validation.

A mesh is vertices (n, 3) float64 and faces (m, 3) int64 (0-based). Polygons are
triangulated as fans [p0, pj, pj+1], the same convention as ../shared/tools/score_p2p.py,
so triangle indices written by the core refer to the same triangles a scorer reads.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from .errors import MeshError


@dataclass
class Mesh:
    """A triangle mesh. `vertices` (n, 3) float64, `faces` (m, 3) int64, `name` for messages."""

    vertices: np.ndarray
    faces: np.ndarray
    name: str = "mesh"
    uvs: np.ndarray | None = field(default=None, repr=False)  # (m, 3, 2) per face corner, optional

    def __post_init__(self):
        self.vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        self.faces = np.ascontiguousarray(self.faces, dtype=np.int64)
        validate_mesh(self)

    @property
    def n_vertices(self) -> int:
        return int(self.vertices.shape[0])

    def face_areas(self) -> np.ndarray:
        """(m,) triangle areas."""
        v = self.vertices
        f = self.faces
        return 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)

    def total_area(self) -> float:
        return float(self.face_areas().sum())

    def same_topology(self, other: "Mesh") -> bool:
        """True when both meshes have the same vertex count and identical faces."""
        return self.n_vertices == other.n_vertices and np.array_equal(self.faces, other.faces)


def validate_mesh(mesh: Mesh) -> None:
    """Raise MeshError naming the mesh when it cannot be used at all."""
    v, f = mesh.vertices, mesh.faces
    if v.ndim != 2 or v.shape[1] != 3:
        raise MeshError(f"{mesh.name}: vertices must be an (n, 3) array, got shape {v.shape}")
    if v.shape[0] == 0:
        raise MeshError(f"{mesh.name}: the mesh has no vertices")
    if f.ndim != 2 or f.shape[1] != 3:
        raise MeshError(f"{mesh.name}: faces must be an (m, 3) array of triangles, got shape {f.shape}")
    if f.shape[0] == 0:
        raise MeshError(f"{mesh.name}: the mesh has no triangles (empty or not triangulable)")
    bad = ~np.isfinite(v).all(axis=1)
    if bad.any():
        raise MeshError(
            f"{mesh.name}: {int(bad.sum())} vertices have NaN or infinite coordinates "
            f"(first: vertex {int(np.flatnonzero(bad)[0])})")
    if f.min() < 0 or f.max() >= v.shape[0]:
        raise MeshError(
            f"{mesh.name}: face indices out of range [0, {v.shape[0] - 1}] "
            f"(min {int(f.min())}, max {int(f.max())})")
    if mesh.uvs is not None and mesh.uvs.shape != (f.shape[0], 3, 2):
        raise MeshError(f"{mesh.name}: uvs must be (m, 3, 2), got {mesh.uvs.shape}")


def _fan(poly: list[int]) -> list[list[int]]:
    return [[poly[0], poly[j], poly[j + 1]] for j in range(1, len(poly) - 1)]


def _read_obj(path: str) -> tuple[np.ndarray, np.ndarray]:
    """Vertices and fan-triangulated faces of an OBJ: the common case (every vertex line
    "v x y z", every face a triangle of positive indices) is read in bulk (_obj_bulk, the
    same float()/int() conversions), anything else line by line (_obj_lines, which also
    names the line of an error)."""
    with open(path, "r", errors="replace") as fh:
        text = fh.read()
    bulk = _obj_bulk(text)
    if bulk is not None:
        v, f = bulk
        if not len(f) or (f.min() >= 0 and f.max() < len(v)):
            return v, f
    return _obj_lines(path, text.split("\n"))


def _obj_bulk(text: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(vertices, faces) when every "v" line has 3 coordinates and every "f" line is a
    triangle of positive 1-based indices; None otherwise (or on anything unreadable)."""
    if "v\t" in text or "f\t" in text:
        return None
    lines = text.split("\n")
    try:
        vt = " ".join([ln for ln in lines if ln.startswith("v ")]).split()
        ft = " ".join([ln for ln in lines if ln.startswith("f ")]).split()
        if len(vt) % 4 or len(ft) % 4 or vt[::4].count("v") != len(vt) // 4 or ft[::4].count("f") != len(ft) // 4:
            return None  # a vertex line without exactly 3 coordinates, or a polygon
        del vt[::4], ft[::4]
        v = np.array(list(map(float, vt)), float).reshape(-1, 3)
        if "/" in text:
            ft = [t.split("/", 1)[0] for t in ft]
        f = np.array(list(map(int, ft)), np.int64).reshape(-1, 3)
    except ValueError:
        return None
    if len(f) and f.min() <= 0:
        return None  # index 0 (an error) or negative (relative) indices
    return v, f - 1


def _obj_lines(path: str, lines) -> tuple[np.ndarray, np.ndarray]:
    verts: list[list[float]] = []
    faces: list[list[int]] = []
    face_lines: list[int] = []  # the file line of every triangle (for messages)
    if True:
        for lineno, line in enumerate(lines, 1):
            if not line.startswith(("v ", "f ", "v\t", "f\t")):
                continue  # vt, vn, o, g, usemtl, comments: ignored
            parts = line.split()
            if parts[0] == "v":
                try:
                    verts.append([float(x) for x in parts[1:4]])
                except ValueError:
                    raise MeshError(f"{path}:{lineno}: unreadable vertex line {line.strip()!r}") from None
                if len(verts[-1]) != 3:
                    raise MeshError(f"{path}:{lineno}: vertex line needs 3 coordinates")
            else:
                try:
                    idx = [int(tok.split("/")[0]) for tok in parts[1:]]
                except ValueError:
                    raise MeshError(f"{path}:{lineno}: unreadable face line {line.strip()!r}") from None
                if 0 in idx:
                    raise MeshError(f"{path}:{lineno}: face index 0: OBJ indices are 1-based (1 is the first "
                                    f"vertex, negative ones count back), in {line.strip()!r}")
                # 1-based; negative indices count back from the vertices read so far
                idx = [i - 1 if i > 0 else len(verts) + i for i in idx]
                if len(idx) >= 3:
                    faces.extend(_fan(idx))
                    face_lines.extend([lineno] * (len(idx) - 2))
    v, f = np.asarray(verts, float).reshape(-1, 3), np.asarray(faces, np.int64).reshape(-1, 3)
    bad = np.flatnonzero(((f < 0) | (f >= len(v))).any(axis=1)) if len(f) else []
    if len(bad):
        tri = f[bad[0]]
        i = int(tri[(tri < 0) | (tri >= len(v))][0])
        what = f"vertex {i + 1}" if i >= 0 else "a vertex before the first one (negative index)"
        raise MeshError(f"{path}:{face_lines[bad[0]]}: face refers to {what} but the file has {len(v)} "
                        f"vertices (OBJ indices are 1-based: 1..{len(v)})")
    return v, f


def _read_off(path: str) -> tuple[np.ndarray, np.ndarray]:
    with open(path, "r", errors="replace") as fh:
        tokens = []
        for line in fh:
            line = line.split("#", 1)[0]
            tokens.extend(line.split())
    if not tokens or not tokens[0].endswith("OFF"):
        raise MeshError(f"{path}: not an OFF file (no OFF header)")
    try:
        nv, nf = int(tokens[1]), int(tokens[2])
        pos = 4
        verts = np.asarray(tokens[pos:pos + 3 * nv], float).reshape(nv, 3)
        pos += 3 * nv
        faces: list[list[int]] = []
        for _ in range(nf):
            k = int(tokens[pos])
            poly = [int(t) for t in tokens[pos + 1:pos + 1 + k]]
            pos += 1 + k
            if len(poly) >= 3:
                faces.extend(_fan(poly))
    except (ValueError, IndexError):
        raise MeshError(f"{path}: truncated or unreadable OFF file") from None
    return verts, np.asarray(faces, np.int64).reshape(-1, 3)


def _read_ply(path: str) -> tuple[np.ndarray, np.ndarray]:
    try:
        from plyfile import PlyData  # small, well-kept PLY reader (ascii and binary)
    except ImportError:  # pragma: no cover
        raise MeshError(f"{path}: reading .ply needs the 'plyfile' package") from None
    try:
        ply = PlyData.read(path)
        vx = ply["vertex"]
        verts = np.stack([vx["x"], vx["y"], vx["z"]], axis=1).astype(float)
        faces: list[list[int]] = []
        if "face" in ply:
            fe = ply["face"]
            key = "vertex_indices" if "vertex_indices" in fe.data.dtype.names else "vertex_index"
            for poly in fe[key]:
                poly = [int(i) for i in poly]
                if len(poly) >= 3:
                    faces.extend(_fan(poly))
    except MeshError:
        raise
    except Exception as exc:
        raise MeshError(f"{path}: unreadable PLY file ({exc})") from None
    return verts, np.asarray(faces, np.int64).reshape(-1, 3)


READERS = {".obj": _read_obj, ".off": _read_off, ".ply": _read_ply}
MESH_EXTENSIONS = tuple(READERS)


def read_mesh(path: str | os.PathLike) -> Mesh:
    """Read an .obj, .off or .ply file into a Mesh named after the file. Raises MeshError."""
    path = os.fspath(path)
    ext = os.path.splitext(path)[1].lower()
    if ext not in READERS:
        raise MeshError(f"{path}: unsupported mesh format {ext!r} (use {', '.join(MESH_EXTENSIONS)})")
    if not os.path.isfile(path):
        raise MeshError(f"{path}: no such file")
    verts, faces = READERS[ext](path)
    return Mesh(verts, faces, name=path)


def write_obj(path: str | os.PathLike, mesh: Mesh) -> None:
    """Write vertices and triangles as a minimal OBJ (1-based)."""
    with open(path, "w") as fh:
        np.savetxt(fh, mesh.vertices, fmt="v %.9g %.9g %.9g")
        np.savetxt(fh, mesh.faces + 1, fmt="f %d %d %d")
