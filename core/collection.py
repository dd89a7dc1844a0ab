"""Shape collections: an ordered list of meshes plus the intra-maps tying them together.

`intra_maps[i]` is None (shape i shares vertex count and faces with shape 0: identity map)
or an (n_i,) int64 array giving, for every vertex of shape i, the 0-based index of its
corresponding vertex on shape 0 (the collection's first shape).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from .errors import CollectionError, MeshError
from .mesh import MESH_EXTENSIONS, Mesh, read_mesh


@dataclass
class Collection:
    """An ordered list of `shapes` with `intra_maps` (see module docstring) and a `name`."""

    shapes: list[Mesh]
    intra_maps: list[np.ndarray | None] = field(default_factory=list)
    name: str = "collection"

    def __post_init__(self):
        if not self.intra_maps:
            self.intra_maps = [None] * len(self.shapes)
        validate_collection(self)

    def __len__(self) -> int:
        return len(self.shapes)

    def map_to_first(self, i: int) -> np.ndarray:
        """(n_i,) vertex of shape 0 for every vertex of shape i."""
        m = self.intra_maps[i]
        return np.arange(self.shapes[i].n_vertices) if m is None else m

    def map_between(self, i: int, j: int) -> np.ndarray:
        """(n_i,) vertex of shape j for every vertex of shape i, through shape 0.

        Exact for identity maps; otherwise each shape-0 vertex is sent to a vertex of
        shape j that maps onto it (or the nearest such on shape 0).
        """
        if self.intra_maps[i] is None and self.intra_maps[j] is None:
            return np.arange(self.shapes[i].n_vertices)
        to0 = self.map_to_first(i)
        return first_to_shape(self, j)[to0]


def first_to_shape(col: Collection, j: int) -> np.ndarray:
    """(n_0,) a vertex of shape j for every vertex of shape 0 (inverse of the intra-map)."""
    m = col.intra_maps[j]
    n0 = col.shapes[0].n_vertices
    if m is None:
        return np.arange(n0)
    from scipy.spatial import cKDTree

    inv = -np.ones(n0, np.int64)
    inv[m] = np.arange(len(m))
    missing = inv < 0
    if missing.any():
        hit = np.flatnonzero(~missing)
        v0 = col.shapes[0].vertices
        _, nn = cKDTree(v0[hit]).query(v0[missing])
        inv[missing] = inv[hit[nn]]
    return inv


def topology_difference(s: Mesh, s0: Mesh) -> str:
    """How shape s's vertices or faces differ from shape s0's (one phrase)."""
    if s.n_vertices != s0.n_vertices or len(s.faces) != len(s0.faces):
        return (f"shape {s.name} has {s.n_vertices} vertices and {len(s.faces)} faces, "
                f"shape {s0.name} has {s0.n_vertices} and {len(s0.faces)}")
    rows = np.flatnonzero((s.faces != s0.faces).any(axis=1))
    k = int(rows[0])
    return (f"shape {s.name} has the same counts as {s0.name} ({s.n_vertices} vertices, {len(s.faces)} faces) "
            f"but {len(rows)} of its faces differ (first: face {k} is {tuple(int(x) for x in s.faces[k])} "
            f"there and {tuple(int(x) for x in s0.faces[k])} in {s0.name}, 0-based)")


def check_basis_size(shapes, k: int, option: str = "--k1") -> None:
    """Raise MeshError naming the shape and `option` when a shape has too few usable
    (welded) vertices for k eigenfunctions (the eigensolver needs k + 2)."""
    from .laplacian import weld_mesh

    for s in shapes:
        if s.n_vertices >= 8 * (k + 2):  # welding cannot bring it under k + 2 but in a degenerate mesh
            continue
        n = len(weld_mesh(s).vertices)
        if n < k + 2:
            raise MeshError(f"{s.name}: {n} usable vertices, too few for {option} {k} eigenfunctions "
                            f"(needs at least {k + 2}): lower {option} or use a finer mesh")


def read_index_table(path: str, columns: tuple = (1,), what: str = "vertex map") -> np.ndarray:
    """The integers of a text file, one row per non-empty line ('#' starts a comment), with
    one of `columns` values per line: (n,) for one column, (n, c) otherwise. Raises
    CollectionError naming the file and line for an empty file, a non-integer (3.5) or a
    line with another number of values."""
    rows, width = [], None
    try:
        fh = open(path, "r", errors="replace")
    except OSError as exc:
        raise CollectionError(f"{path}: unreadable {what} ({exc.strerror})") from None
    with fh:
        for lineno, line in enumerate(fh, 1):
            toks = line.split("#", 1)[0].split()
            if not toks:
                continue
            try:
                vals = [int(t) for t in toks]
            except ValueError:
                bad = next(t for t in toks if not _is_int(t))
                raise CollectionError(f"{path}:{lineno}: {what} entry {bad!r} is not an integer "
                                      "(0-based vertex indices)") from None
            if len(vals) not in columns or (width is not None and len(vals) != width):
                want = " or ".join(str(c) for c in columns) if width is None else str(width)
                raise CollectionError(f"{path}:{lineno}: {len(vals)} values on the line, the {what} needs {want}")
            width = len(vals)
            rows.append(vals)
    if not rows:
        raise CollectionError(f"{path}: the {what} is empty")
    a = np.asarray(rows, np.int64)
    return a[:, 0] if a.shape[1] == 1 else a


def _is_int(tok: str) -> bool:
    try:
        int(tok)
    except ValueError:
        return False
    return True


def validate_collection(col: Collection) -> None:
    """Raise CollectionError naming the collection/shape when the collection is unusable."""
    if len(col.shapes) < 2:
        raise CollectionError(f"{col.name}: a collection needs at least 2 shapes, got {len(col.shapes)}")
    if len(col.intra_maps) != len(col.shapes):
        raise CollectionError(f"{col.name}: {len(col.shapes)} shapes but {len(col.intra_maps)} intra-maps")
    n0 = col.shapes[0].n_vertices
    for i, (s, m) in enumerate(zip(col.shapes, col.intra_maps)):
        if m is None:
            if i > 0 and not s.same_topology(col.shapes[0]):
                raise CollectionError(f"{col.name}: {topology_difference(s, col.shapes[0])}: "
                                      "give a vertex map for it (--maps-a/--maps-b)")
            continue
        m = np.asarray(m)
        if m.shape != (s.n_vertices,):
            raise CollectionError(
                f"{col.name}: the map of {s.name} has {m.size} entries, the shape has {s.n_vertices} vertices")
        if not np.issubdtype(m.dtype, np.integer):
            raise CollectionError(f"{col.name}: the map of {s.name} must hold integers")
        if m.min() < 0 or m.max() >= n0:
            raise CollectionError(
                f"{col.name}: the map of {s.name} has indices out of range [0, {n0 - 1}] "
                f"(min {int(m.min())}, max {int(m.max())})")
        col.intra_maps[i] = m.astype(np.int64)


def mesh_files(directory: str | os.PathLike) -> list[str]:
    """The paths of `directory`'s mesh files (MESH_EXTENSIONS), sorted by file name: the
    shapes of read_collection, in its order."""
    directory = os.fspath(directory)
    return [os.path.join(directory, f) for f in sorted(f for f in os.listdir(directory)
                                                       if f.lower().endswith(MESH_EXTENSIONS))]


def read_collection(directory: str | os.PathLike, maps_dir: str | os.PathLike | None = None,
                    arrays: list[tuple[np.ndarray, np.ndarray]] | None = None) -> Collection:
    """Read every mesh file of `directory` (sorted by name) and, from `maps_dir`,
    `<file stem>.txt` vertex maps (one 0-based integer per line) where present. arrays:
    (vertices, faces) of those files read already (core.operator_pool.DirectoryPrefetch.meshes),
    used when there is one per file (else the files are read)."""
    directory = os.fspath(directory)
    if not os.path.isdir(directory):
        raise CollectionError(f"{directory}: not a directory")
    files = [os.path.basename(f) for f in mesh_files(directory)]
    if len(files) < 2:
        raise CollectionError(
            f"{directory}: a collection needs at least 2 mesh files ({', '.join(MESH_EXTENSIONS)}), found {len(files)}")
    if arrays is not None and len(arrays) == len(files):
        shapes = [Mesh(v, fc, name=os.path.join(directory, f)) for (v, fc), f in zip(arrays, files)]
    else:
        shapes = [read_mesh(os.path.join(directory, f)) for f in files]
    maps: list[np.ndarray | None] = [None] * len(shapes)
    if maps_dir is not None:
        maps_dir = os.fspath(maps_dir)
        if not os.path.isdir(maps_dir):
            raise CollectionError(f"{maps_dir}: maps directory does not exist")
        for i, f in enumerate(files):
            p = os.path.join(maps_dir, os.path.splitext(f)[0] + ".txt")
            if os.path.isfile(p):
                maps[i] = read_index_table(p)
    return Collection(shapes, maps, name=directory)
