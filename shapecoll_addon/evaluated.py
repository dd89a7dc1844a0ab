"""The evaluated (joined) mesh of a character at the current depsgraph state, as arrays
(main thread). Triangulation is the core's fan convention [p0, pj, pj+1] per polygon; every
triangle keeps its polygon and its three loops (indices into the joined evaluated mesh).
"""
from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from .sample_data import Part
from .skin import SkinWeights


# ----------------------------------------------------------------------------- evaluation

def _topology(me) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(faces (m,3), tri_polygon (m,), tri_loops (m,3), loop_vertex (L,)) of a Blender mesh, fan-triangulated."""
    P, L = len(me.polygons), len(me.loops)
    loop_start = np.empty(P, np.int64)
    loop_total = np.empty(P, np.int64)
    loop_vert = np.empty(L, np.int64)
    if P:
        me.polygons.foreach_get("loop_start", loop_start)
        me.polygons.foreach_get("loop_total", loop_total)
    if L:
        me.loops.foreach_get("vertex_index", loop_vert)
    ntri = np.maximum(loop_total - 2, 0)
    tri_polygon = np.repeat(np.arange(P, dtype=np.int64), ntri)
    first = np.cumsum(ntri) - ntri
    j = np.arange(int(ntri.sum()), dtype=np.int64) - np.repeat(first, ntri)
    l0 = loop_start[tri_polygon]
    tri_loops = np.stack([l0, l0 + j + 1, l0 + j + 2], axis=1)
    return loop_vert[tri_loops], tri_polygon, tri_loops, loop_vert


def _positions_world(ob_eval, me) -> np.ndarray:
    n = len(me.vertices)
    co = np.empty(n * 3, np.float32)
    me.vertices.foreach_get("co", co)
    co = co.reshape(n, 3).astype(np.float64)
    M = np.array(ob_eval.matrix_world, dtype=np.float64)
    return (co @ M[:3, :3].T + M[:3, 3]).astype(np.float32)


def _uvs(me, tri_loops, uv_name: str):
    if not uv_name:
        layer = me.uv_layers.active
    else:
        layer = me.uv_layers.get(uv_name)
    if layer is None:
        return None
    uv = np.empty(len(me.loops) * 2, np.float32)
    layer.data.foreach_get("uv", uv)
    return uv.reshape(-1, 2)[tri_loops]


@dataclass
class _Evaluated:
    positions: np.ndarray
    faces: np.ndarray
    tri_polygon: np.ndarray
    tri_loops: np.ndarray
    parts: list
    uvs: np.ndarray | None
    bone_weights: np.ndarray | None = None
    bone_names: list | None = None


def evaluate_character(context, meshes, uv_name: str = "", with_topology: bool = True,
                       depsgraph=None) -> _Evaluated:
    """The joined evaluated mesh of `meshes` at the current depsgraph state (world space);
    `depsgraph`: another one than the context's (rig_poses.py evaluates copies in a scene of its own)."""
    depsgraph = depsgraph or context.evaluated_depsgraph_get()
    pos, faces, tpoly, tloops, uvs, parts = [], [], [], [], [], []
    skin = SkinWeights()
    v0 = t0 = l0 = p0 = 0
    for ob in meshes:
        ob_eval = ob.evaluated_get(depsgraph)
        me = ob_eval.to_mesh()
        try:
            p = _positions_world(ob_eval, me)
            if with_topology:
                f, tp, tl, _ = _topology(me)
                uv = _uvs(me, tl, uv_name) if uvs is not None else None
                if uv is None:
                    uvs = None
                else:
                    uvs.append(uv)
                same = (len(me.vertices) == len(ob.data.vertices) and len(me.polygons) == len(ob.data.polygons)
                        and len(me.loops) == len(ob.data.loops))
                parts.append(Part(ob.name, v0, len(p), t0, len(f), l0, len(me.loops), p0, len(me.polygons), same))
                skin.add_part(ob, me)
                faces.append(f + v0)
                tpoly.append(tp + p0)
                tloops.append(tl + l0)
                t0 += len(f)
                l0 += len(me.loops)
                p0 += len(me.polygons)
            pos.append(p)
            v0 += len(p)
        finally:
            ob_eval.to_mesh_clear()
    if not with_topology:
        return _Evaluated(np.concatenate(pos), None, None, None, [], None)
    return _Evaluated(np.concatenate(pos), np.concatenate(faces), np.concatenate(tpoly),
                      np.concatenate(tloops), parts, np.concatenate(uvs) if uvs else None, *skin.result())


def shape_hash(positions: np.ndarray) -> str:
    return hashlib.blake2b(np.ascontiguousarray(positions, np.float32).tobytes(), digest_size=12).hexdigest()
