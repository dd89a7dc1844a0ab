"""What the UV write-back reads, and every refusal that does not need the dense map
(uv.py writes): UVWriteError, check_transfer, and the readers of the samples' objects, the
source's corner UVs, the target's loops, the source's materials; map_poses (the shapes the
write-back reads) and prepare_in_background (its map-free work, core.uv_prepare, started
while the dense map is built).
"""
from __future__ import annotations

import numpy as np

import bpy

from .core.errors import ShapeCollError


MAX_UV_MAPS = 8  # Blender's limit per mesh


class UVWriteError(ShapeCollError):
    """The UV transfer cannot be done as asked (names the object and the problem)."""


def _sampling():
    from . import sampling

    return sampling


def _pointmap_arrays(pointmap):
    """(triangles, barycentric, source_shape, target_shape) of a stored dense map (ops_run.pointmap_of)."""
    if pointmap is None:
        raise UVWriteError("no dense map to carry the UVs with: run the pipeline (Match & Map) first")
    return (np.asarray(pointmap["triangles"], np.int64).ravel(), np.asarray(pointmap["barycentric"], float),
            int(pointmap.get("source_shape", 0)), int(pointmap.get("target_shape", 0)))


def map_poses(source_sample, target_sample, source_shape: int, target_shape: int):
    """((n_A, 3), (n_B, 3)) float64: the two samples' shapes the dense map is in (indices
    clamped to the samples), as the write-back reads them."""
    def pose(sample, i):
        return np.asarray(sample.positions[min(max(int(i), 0), sample.n_shapes - 1)], float)

    return pose(source_sample, source_shape), pose(target_sample, target_shape)


def prepare_in_background(source_sample, target_sample, uv_name: str, base_pair):
    """core.uv_prepare.warm_up of the write-back of `uv_name` for a dense map between the
    samples' shapes base_pair = (i, j), on a daemon thread (core.threads.in_background; no
    bpy: the callback of the pipeline's thread may call it). Returns the thread (join it
    before transfer_uvs), or None when the source sample holds no UVs of that name."""
    from .core.threads import in_background
    from .core.uv_prepare import warm_up

    if source_sample.uvs is None or source_sample.uv_name != uv_name:
        return None
    pos, t_pos = map_poses(source_sample, target_sample, *base_pair)
    rest = (source_sample.rest_positions, target_sample.rest_positions)
    return in_background(warm_up, pos, source_sample.faces, np.asarray(source_sample.uvs, float), t_pos,
                         target_sample.faces, rest, name="shapecoll-uv-prepare")


def _part_objects(sample, role: str) -> list:
    out = []
    for p in sample.parts:
        ob = bpy.data.objects.get(p.object)
        if ob is None or ob.type != "MESH":
            raise UVWriteError(f"{role} {sample.character}: mesh object {p.object!r} of the sample is gone; sample again")
        out.append(ob)
    return out


def _source_corner_uvs(sample, parts, uv_name: str) -> np.ndarray:
    """(m, 3, 2) UVs of `uv_name` at the source sample's triangle corners."""
    if sample.uvs is not None and sample.uv_name == uv_name:
        return np.asarray(sample.uvs, float)
    loops_uv = []
    for p, ob in zip(sample.parts, parts):
        me = ob.data
        if not p.same_topology_as_original or len(me.loops) != p.loop_count:
            raise UVWriteError(f"source mesh {ob.name}: its modifiers change the topology; "
                               f"sample the source with UV map {uv_name!r} (or apply the modifiers)")
        uv = np.empty(len(me.loops) * 2, np.float32)
        me.uv_layers[uv_name].data.foreach_get("uv", uv)
        loops_uv.append(uv.reshape(-1, 2))
    return np.concatenate(loops_uv).astype(float)[sample.tri_loops]


def _target_loops(sample, parts):
    """(loop_vertices (L,), loop_starts (P,)) of the target's original meshes, joined."""
    lv, ls = [], []
    for p, ob in zip(sample.parts, parts):
        me = ob.data
        if (not p.same_topology_as_original or len(me.vertices) != p.vertex_count
                or len(me.loops) != p.loop_count or len(me.polygons) != p.poly_count):
            raise UVWriteError(f"target mesh {ob.name}: its modifiers change the topology, so UVs cannot be "
                               "written to its own mesh; apply or disable those modifiers and sample again")
        v = np.empty(len(me.loops), np.int32)
        me.loops.foreach_get("vertex_index", v)
        s = np.empty(len(me.polygons), np.int32)
        me.polygons.foreach_get("loop_start", s)
        lv.append(v.astype(np.int64) + p.vertex_start)
        ls.append(s.astype(np.int64) + p.loop_start)
    return np.concatenate(lv), np.concatenate(ls)


def _source_materials(sample, parts):
    """(materials list, (m,) index into it or -1 per source triangle)."""
    mats, index = [], {}
    tri_mat = np.full(len(sample.faces), -1, np.int64)
    for p, ob in zip(sample.parts, parts):
        me = ob.data
        n_poly = len(me.polygons)
        mi = np.zeros(n_poly, np.int32)
        if n_poly:
            me.polygons.foreach_get("material_index", mi)
        slots = [s.material for s in ob.material_slots]
        tris = np.arange(p.tri_start, p.tri_start + p.tri_count)
        local_poly = sample.tri_polygon[tris] - p.poly_start
        if p.same_topology_as_original and len(local_poly) and local_poly.max() < n_poly:
            slot = mi[local_poly]
        else:
            slot = np.zeros(len(tris), np.int32)
        for k, mat in enumerate(slots):
            if mat is None:
                continue
            if mat.name not in index:
                index[mat.name] = len(mats)
                mats.append(mat)
            tri_mat[tris[slot == k]] = index[mat.name]
    return mats, tri_mat


def _check(source_obj, target_obj, uv_name, new_name, assign_material, bake, sampling):
    if source_obj is None or target_obj is None:
        raise UVWriteError("UV transfer needs a source and a target character")
    if source_obj == target_obj:
        raise UVWriteError(f"{source_obj.name}: source and target are the same object")
    src_meshes = sampling.character_meshes(source_obj)
    tgt_meshes = sampling.character_meshes(target_obj)
    if not uv_name:
        raise UVWriteError(f"source {source_obj.name}: no UV map name given")
    for ob in src_meshes:
        if ob.data.uv_layers.get(uv_name) is None:
            have = ", ".join(repr(u.name) for u in ob.data.uv_layers) or "none"
            raise UVWriteError(f"source mesh {ob.name} has no UV map named {uv_name!r} (it has: {have})")
    for ob in tgt_meshes:
        if ob.data.uv_layers.get(new_name) is not None:
            raise UVWriteError(f"target mesh {ob.name} already has a UV map named {new_name!r}; it is never "
                               "overwritten: choose a different new name")
        if len(ob.data.uv_layers) >= MAX_UV_MAPS:
            raise UVWriteError(f"target mesh {ob.name} already has {MAX_UV_MAPS} UV maps (Blender's limit)")
        if ob.data.library is not None or ob.data.users > 1 and ob.data in {m.data for m in src_meshes}:
            raise UVWriteError(f"target mesh {ob.name}: its mesh data is linked or shared with the source")
    if assign_material or bake:
        if not any(s.material is not None for ob in src_meshes for s in ob.material_slots):
            raise UVWriteError(f"source {source_obj.name} has no material to "
                               f"{'assign' if assign_material else 'bake'}")
    if bake:
        for ob in tgt_meshes:
            act = ob.data.uv_layers.active
            if act is None:
                raise UVWriteError(f"target mesh {ob.name} has no UV map of its own to bake onto")
    return src_meshes, tgt_meshes


def check_transfer(context, source_obj, target_obj, uv_name, new_name=None, *, assign_material=False,
                   bake=False, source_sample=None, target_sample=None) -> tuple:
    """Every refusal of transfer_uvs that does not need the dense map (the batch script calls
    it before the long computation). Raises UVWriteError; writes nothing. Returns
    (source sample, target sample, source objects, target objects, source corner UVs (m, 3, 2),
    target loop vertices (L,), target loop starts (P,))."""
    sampling = _sampling()
    _check(source_obj, target_obj, uv_name, new_name or uv_name, assign_material, bake, sampling)
    sa = source_sample or sampling.sample_character(context, source_obj, "STATIC", uv_name=uv_name)
    sb = target_sample or sampling.sample_character(context, target_obj, "STATIC")
    src_parts = _part_objects(sa, "source")
    tgt_parts = _part_objects(sb, "target")
    suv = _source_corner_uvs(sa, src_parts, uv_name)
    loops, starts = _target_loops(sb, tgt_parts)
    return sa, sb, src_parts, tgt_parts, suv, loops, starts
