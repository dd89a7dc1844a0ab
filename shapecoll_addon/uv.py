"""UV write-back: the source's UV map pulled through the dense map onto the target.

    transfer_uvs(context, source_obj, target_obj, uv_name, pointmap, *, new_name=None,
                 assign_material=False, bake=False, source_sample=None, target_sample=None,
                 bake_size=1024) -> dict

source_obj / target_obj are the characters (a mesh object, or an armature whose deformed
meshes are joined; see sampling.py). `pointmap` maps every TARGET vertex of the target
sample (joined, evaluated vertex order) to a point on the SOURCE sample's fan triangles:
{"triangles" (n_B,), "barycentric" (n_B, 3), optional "source_shape"} (ops_run.pointmap_of,
store.load_result). Without samples, both sides are sampled once,
statically, at the current frame (the same triangulation the pipeline uses).

What it writes (and nothing else):
- on every target mesh, a new UV map `new_name` (default: `uv_name`) holding per-loop UVs
  from the seam-aware core transfer (core.uv_transfer.transfer_corner_uvs) through the
  texture map (core.texture_map: the dense map smoothed, each target piece kept on the
  source pieces it owns; the dense map itself when that folds fewer triangles). An existing
  map of that name is never overwritten: the call is refused (pass another new_name).
- assign_material=True: the source materials used under each target polygon are appended
  to the target mesh's materials (existing ones stay in their slots) and the polygons'
  material indices point at them; the new UV map becomes the active render map so image
  textures without an explicit UV Map node look it up. A material whose nodes name the
  source map explicitly while the target's new map has another name is assigned as a copy
  "<material>.<new_name>" reading the new map (the source's material is not changed).
- bake=True: the source's texture is baked (Cycles, DIFFUSE colour) into a new image laid
  out on the target's OWN active UV map (which must exist and stay as it is); the image is
  named "<target>_<uv>_baked" and packed in the .blend. The target's materials are left as
  they were (a temporary material is used for the bake and removed).

Every check runs before anything is written: on bad input (source mesh without the named
map, a target that already has the new map, no source material when one is asked, a map
that does not fit the samples) a UVWriteError names the object and the problem, and the
scene is unchanged. Called from an operator with the UNDO flag (ops_uv), it is undoable.
"""
from __future__ import annotations

import numpy as np

import bpy

from .core.errors import ShapeCollError
from .core.texture_map import texture_map
from .core.texture_quality import texture_quality
from .core.uv_transfer import transfer_corner_uvs, uv_islands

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


def transfer_uvs(context, source_obj, target_obj, uv_name, pointmap, *, new_name=None, assign_material=False,
                 bake=False, source_sample=None, target_sample=None, bake_size: int = 1024,
                 smooth_map: bool = True) -> dict:
    """Write the source's UV map `uv_name` onto the target through `pointmap` (see module doc).

    smooth_map: carry the UVs through core.texture_map.texture_map (the dense map smoothed
    and kept to each piece's own source pieces, used when it folds fewer target triangles)
    rather than through the dense map as it is.

    Returns what was written: {"uv_map", "source_uv_map", "objects", "loops", "faces",
    "straddling_before", "straddling_after", "resolved_corners", "materials",
    "active_render", "image", "texture_map": {"smoothed", "folded_before", "folded_after"},
    "quality": core.texture_quality.texture_quality of the written UVs}. Raises
    UVWriteError (scene unchanged) on bad input.
    """
    new_name = new_name or uv_name
    sa, sb, src_parts, tgt_parts, suv, loops, starts = check_transfer(
        context, source_obj, target_obj, uv_name, new_name, assign_material=assign_material, bake=bake,
        source_sample=source_sample, target_sample=target_sample)
    tri, bary, shape, t_shape = _pointmap_arrays(pointmap)
    if len(tri) != sb.n_vertices:
        raise UVWriteError(f"target {target_obj.name}: the dense map covers {len(tri)} vertices but the target "
                           f"has {sb.n_vertices}; run the pipeline again")
    if len(tri) and (tri.min() < 0 or tri.max() >= len(sa.faces)):
        raise UVWriteError(f"source {source_obj.name}: the dense map points at triangle {int(tri.max())} but the "
                           f"source has {len(sa.faces)}; run the pipeline again")
    pos = np.asarray(sa.positions[min(max(shape, 0), sa.n_shapes - 1)], float)
    t_pos = np.asarray(sb.positions[min(max(t_shape, 0), sb.n_shapes - 1)], float)
    tm = None
    if smooth_map:
        tm = texture_map(pos, sa.faces, t_pos, sb.faces, tri, bary)
        tri, bary = tm.triangles, tm.barycentric
    islands = uv_islands(sa.faces, suv, pos)
    res = transfer_corner_uvs(sa.faces, suv, tri, bary, target_loop_vertices=loops, target_loop_starts=starts,
                              source_vertices=pos, source_islands=islands)
    quality = texture_quality(t_pos, sb.faces, res.loop_uvs[sb.tri_loops], pos, sa.faces, suv,
                              res.face_triangles[sb.tri_polygon], source_islands=islands)
    mats, tri_mat = _source_materials(sa, src_parts) if (assign_material or bake) else ([], None)
    face_mat = None
    if tri_mat is not None:
        face_mat = tri_mat[res.face_triangles]
        if (face_mat < 0).all():
            raise UVWriteError(f"source {source_obj.name}: none of the triangles the target maps to has a material")

    # ---- write (nothing above touched the scene); on a failure below, roll back
    undo = []
    copies = {}
    try:
        uv32 = res.loop_uvs.astype(np.float32)
        written = []
        for p, ob in zip(sb.parts, tgt_parts):
            me = ob.data
            undo.append((me, list(me.materials), _material_indices(me), me.uv_layers.active_index,
                         [u.active_render for u in me.uv_layers]))
            layer = me.uv_layers.new(name=new_name, do_init=False)
            layer.data.foreach_set("uv", uv32[p.loop_start:p.loop_start + p.loop_count].ravel())
            written.append(ob.name)
            me.update()
        used = []
        if assign_material:
            for p, ob in zip(sb.parts, tgt_parts):
                me = ob.data
                fm = face_mat[p.poly_start:p.poly_start + p.poly_count]
                fill = np.bincount(fm[fm >= 0]).argmax() if (fm >= 0).any() else 0
                fm = np.where(fm >= 0, fm, fill)
                slot_of = {}
                for k in np.unique(fm):
                    mat = _material_reading(mats[int(k)], uv_name, new_name, copies)
                    names = [m.name if m else None for m in me.materials]
                    if mat.name in names:
                        slot_of[int(k)] = names.index(mat.name)
                    else:
                        me.materials.append(mat)
                        slot_of[int(k)] = len(me.materials) - 1
                    if mat.name not in used:
                        used.append(mat.name)
                idx = np.array([slot_of[int(k)] for k in fm], np.int32)
                me.polygons.foreach_set("material_index", idx)
                me.uv_layers[new_name].active_render = True
                me.update()
        image = None
        if bake:
            image = _bake_source_texture(context, sb, tgt_parts, new_name, mats, face_mat, bake_size)
    except Exception:
        _roll_back(undo)
        for cp in copies.values():
            bpy.data.materials.remove(cp)
        raise
    return {"uv_map": new_name, "source_uv_map": uv_name, "objects": written, "loops": int(len(loops)),
            "faces": int(len(starts)), "straddling_before": res.straddling_before,
            "straddling_after": res.straddling_after, "resolved_corners": res.n_resolved_corners,
            "resolved_faces": res.resolved_faces,
            "materials": used, "active_render": bool(assign_material), "image": image,
            "texture_map": None if tm is None else {"smoothed": tm.smoothed, "folded_before": tm.folded_before,
                                                    "folded_after": tm.folded_after},
            "quality": quality}


def _uv_nodes(mat, uv_name):
    """Nodes of mat's tree (and nested groups are left alone) that name the UV map uv_name."""
    if mat is None or not mat.use_nodes or mat.node_tree is None:
        return []
    out = []
    for node in mat.node_tree.nodes:
        if node.bl_idname == "ShaderNodeUVMap" and node.uv_map == uv_name:
            out.append(node)
        elif node.bl_idname == "ShaderNodeNormalMap" and node.uv_map == uv_name:
            out.append(node)
    return out


def _material_reading(mat, uv_name: str, new_name: str, copies: dict):
    """mat itself, or (when its nodes name `uv_name` explicitly and the map on the target is
    called `new_name`) a copy "<mat>.<new_name>" whose nodes read `new_name`."""
    if new_name == uv_name or not _uv_nodes(mat, uv_name):
        return mat
    if mat.name not in copies:
        cp = mat.copy()
        cp.name = f"{mat.name}.{new_name}"
        for node in _uv_nodes(cp, uv_name):
            node.uv_map = new_name
        copies[mat.name] = cp
    return copies[mat.name]


def _material_indices(me) -> np.ndarray:
    mi = np.zeros(len(me.polygons), np.int32)
    me.polygons.foreach_get("material_index", mi)
    return mi


def _roll_back(undo) -> None:
    """Remove the UV maps written so far and restore materials (a failed call leaves no trace)."""
    for me, mats, mi, active_index, render in undo:
        n_old = len(render)
        while len(me.uv_layers) > n_old:
            me.uv_layers.remove(me.uv_layers[len(me.uv_layers) - 1])
        me.materials.clear()
        for m in mats:
            me.materials.append(m)
        me.polygons.foreach_set("material_index", mi)
        me.uv_layers.active_index = active_index
        for u, r in zip(me.uv_layers, render):
            u.active_render = r
        me.update()


# ----------------------------------------------------------------------------- bake

def _bake_material(src_mat, uv_name: str, image):
    """A temporary copy of src_mat whose image textures read `uv_name` and which bakes into `image`."""
    mat = src_mat.copy()
    mat.name = f"_shapecoll_bake_{src_mat.name}"
    mat.use_nodes = True
    nt = mat.node_tree
    uvnode = nt.nodes.new("ShaderNodeUVMap")
    uvnode.uv_map = uv_name
    for node in list(nt.nodes):
        if node.bl_idname == "ShaderNodeTexImage" and node.inputs and not node.inputs["Vector"].is_linked:
            nt.links.new(uvnode.outputs["UV"], node.inputs["Vector"])
    target = nt.nodes.new("ShaderNodeTexImage")
    target.image = image
    for node in nt.nodes:
        node.select = False
    target.select = True
    nt.nodes.active = target
    return mat


def _bake_source_texture(context, sample, parts, uv_name, mats, face_mat, size) -> str:
    """Bake the source materials' colour, looked up through `uv_name`, into a new image laid
    out on each target mesh's own active UV map. Returns the image name. Restores the
    target's materials, the render engine, the selection and the active object."""
    scene = context.scene
    image = bpy.data.images.new(f"{sample.character}_{uv_name}_baked", int(size), int(size), alpha=False)
    temp = [_bake_material(m, uv_name, image) for m in mats]
    saved_engine = scene.render.engine
    saved_samples = getattr(scene.cycles, "samples", None) if hasattr(scene, "cycles") else None
    view_layer = context.view_layer
    saved_sel = [o for o in view_layer.objects if o.select_get()]
    saved_active = view_layer.objects.active
    saved = []
    try:
        scene.render.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = 1
        for o in saved_sel:
            o.select_set(False)
        for p, ob in zip(sample.parts, parts):
            me = ob.data
            mi = np.zeros(len(me.polygons), np.int32)
            me.polygons.foreach_get("material_index", mi)
            own_uv = [u.name for u in me.uv_layers if u.name != uv_name]
            active_uv = me.uv_layers.active.name if me.uv_layers.active else None
            if active_uv == uv_name:
                active_uv = own_uv[0]
            saved.append((ob, list(me.materials), mi, me.uv_layers.active.name))
            me.materials.clear()
            for m in temp:
                me.materials.append(m)
            fm = face_mat[p.poly_start:p.poly_start + p.poly_count]
            me.polygons.foreach_set("material_index", np.where(fm >= 0, fm, 0).astype(np.int32))
            me.uv_layers.active = me.uv_layers[active_uv]
            ob.select_set(True)
        view_layer.objects.active = parts[0]
        bpy.ops.object.bake(type="DIFFUSE", pass_filter={"COLOR"}, margin=4, use_clear=True,
                            target="IMAGE_TEXTURES")
        image.pack()
    except RuntimeError as exc:
        bpy.data.images.remove(image)
        raise UVWriteError(f"target {sample.character}: the bake failed ({exc})") from None
    finally:
        for ob, old_mats, mi, active_uv in saved:
            me = ob.data
            me.materials.clear()
            for m in old_mats:
                me.materials.append(m)
            me.polygons.foreach_set("material_index", mi)
            me.uv_layers.active = me.uv_layers[active_uv]
            ob.select_set(False)
        for m in temp:
            bpy.data.materials.remove(m)
        for o in saved_sel:
            o.select_set(True)
        view_layer.objects.active = saved_active
        scene.render.engine = saved_engine
        if saved_samples is not None:
            scene.cycles.samples = saved_samples
    return image.name
