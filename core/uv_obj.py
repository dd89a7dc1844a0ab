"""OBJ meshes with `vt` UVs, read into a core Mesh with corner UVs (no bpy).

    read_obj_uv_mesh(path) -> Mesh with uvs (OBJ vt, fan-triangulated like core.mesh)
"""
from __future__ import annotations

import os

import numpy as np

from .errors import MeshError
from .mesh import Mesh


def read_obj_uv_mesh(path: str | os.PathLike, max_vertex: int | None = None) -> Mesh:
    """Read an OBJ with `vt` UVs into a Mesh with uvs (m, 3, 2) per corner.

    Polygons are fan-triangulated like core.mesh.read_mesh. `max_vertex`: keep only the
    polygons whose vertices are all < max_vertex (and only those vertices), e.g. a region
    stored first in the file. Faces without UV indices get UV (0, 0).
    """
    path = os.fspath(path)
    verts, uvs, faces, fuv = [], [], [], []
    with open(path, "r", errors="replace") as fh:
        for lineno, line in enumerate(fh, 1):
            if line.startswith("v "):
                verts.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("vt "):
                uvs.append([float(x) for x in line.split()[1:3]])
            elif line.startswith("f "):
                toks = [t.split("/") for t in line.split()[1:]]
                try:
                    vi = [int(t[0]) for t in toks]
                    ti = [int(t[1]) if len(t) > 1 and t[1] else 0 for t in toks]
                except ValueError:
                    raise MeshError(f"{path}:{lineno}: unreadable face line {line.strip()!r}") from None
                vi = [i - 1 if i > 0 else len(verts) + i for i in vi]
                ti = [i - 1 if i > 0 else (len(uvs) + i if i < 0 else -1) for i in ti]
                if max_vertex is not None and max(vi) >= max_vertex:
                    continue
                for j in range(1, len(vi) - 1):
                    faces.append([vi[0], vi[j], vi[j + 1]])
                    fuv.append([ti[0], ti[j], ti[j + 1]])
    v = np.asarray(verts, float).reshape(-1, 3)
    if max_vertex is not None:
        v = v[:max_vertex]
    uv_table = np.vstack([np.asarray(uvs, float).reshape(-1, 2), np.zeros((1, 2))])  # -1 -> (0, 0)
    corner = uv_table[np.asarray(fuv, np.int64).reshape(-1, 3)]
    return Mesh(v, np.asarray(faces, np.int64).reshape(-1, 3), name=path, uvs=corner)
