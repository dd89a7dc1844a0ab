"""Materials of the UV write-back (uv.py): a source material reading the target's new map
(a copy when its nodes name the source map), and the bake of the source's texture onto the
target's own UV map (Cycles, DIFFUSE colour; everything temporary is removed).
"""
from __future__ import annotations

import numpy as np

import bpy

from .uv_inputs import UVWriteError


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


def _set_materials(me, mats, indices) -> None:
    """Give mesh `me` exactly the materials `mats` (slot order) and its polygons the material
    indices `indices` (P,) int32."""
    me.materials.clear()
    for m in mats:
        me.materials.append(m)
    me.polygons.foreach_set("material_index", indices)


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
            mi = _material_indices(me)
            own_uv = [u.name for u in me.uv_layers if u.name != uv_name]
            active_uv = me.uv_layers.active.name if me.uv_layers.active else None
            if active_uv == uv_name:
                active_uv = own_uv[0]
            saved.append((ob, list(me.materials), mi, me.uv_layers.active.name))
            fm = face_mat[p.poly_start:p.poly_start + p.poly_count]
            _set_materials(me, temp, np.where(fm >= 0, fm, 0).astype(np.int32))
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
            _set_materials(me, old_mats, mi)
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
