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
  source pieces it owns, off the source's textureless UV specks, hidden_triangles, which are
  then never a face's reference either (when the smoothed map is used); the dense map itself when that folds fewer triangles). An existing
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
The checks are uv_inputs.py's (check_transfer), the materials and the bake uv_materials.py's.
"""
from __future__ import annotations

import numpy as np

import bpy

from .core.texture_map import hidden_triangles, texture_map
from .core.texture_quality import texture_quality
from .core.uv_transfer import transfer_corner_uvs, uv_islands
from .uv_inputs import (MAX_UV_MAPS, UVWriteError, _pointmap_arrays, _source_materials,  # noqa: F401
                        check_transfer, map_poses, prepare_in_background)
from .uv_materials import _bake_source_texture, _material_indices, _material_reading, _set_materials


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
    pos, t_pos = map_poses(sa, sb, shape, t_shape)
    tm = hidden = None
    islands = uv_islands(sa.faces, suv, pos)
    textureless = hidden_triangles(pos, sa.faces, suv, islands)  # computed once: texture map, transfer, quality
    if smooth_map:
        tm = texture_map(pos, sa.faces, t_pos, sb.faces, tri, bary, source_uvs=suv, source_islands=islands,
                         hidden=textureless)
        tri, bary = tm.triangles, tm.barycentric
        if tm.smoothed:  # else the dense map as given (an exact map reads the specks it lands on)
            hidden = textureless
    res = transfer_corner_uvs(sa.faces, suv, tri, bary, target_loop_vertices=loops, target_loop_starts=starts,
                              source_vertices=pos, source_islands=islands, hidden=hidden)
    quality = texture_quality(t_pos, sb.faces, res.loop_uvs[sb.tri_loops], pos, sa.faces, suv,
                              res.face_triangles[sb.tri_polygon], source_islands=islands, hidden=textureless)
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


def _roll_back(undo) -> None:
    """Remove the UV maps written so far and restore materials (a failed call leaves no trace)."""
    for me, mats, mi, active_index, render in undo:
        n_old = len(render)
        while len(me.uv_layers) > n_old:
            me.uv_layers.remove(me.uv_layers[len(me.uv_layers) - 1])
        _set_materials(me, mats, mi)
        me.uv_layers.active_index = active_index
        for u, r in zip(me.uv_layers, render):
            u.active_render = r
        me.update()
