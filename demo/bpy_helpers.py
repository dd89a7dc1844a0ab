"""Small bpy helpers the scene builders share: the scene to build in, the active object, node
materials (a plain one of one colour)."""
from __future__ import annotations

import bpy


def _use_scene(scene):
    if scene is None:
        return bpy.context.scene
    if bpy.context.window is not None and bpy.context.window.scene != scene:
        bpy.context.window.scene = scene
    return scene


def _make_active(obj) -> None:
    bpy.context.view_layer.update()
    for o in bpy.context.view_layer.objects:
        if o is not None:
            o.select_set(False)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)



def _use_nodes(mat) -> None:
    """Node-based material (always so from Blender 5.0, where use_nodes is deprecated)."""
    if bpy.app.version < (5, 0, 0):
        mat.use_nodes = True


def _plain_material(obj, name: str, rgb) -> bpy.types.Material:
    mat = bpy.data.materials.new(name)
    _use_nodes(mat)
    bsdf = next(n for n in mat.node_tree.nodes if n.type == "BSDF_PRINCIPLED")
    bsdf.inputs["Base Color"].default_value = (*rgb, 1.0)
    mat.diffuse_color = (*rgb, 1.0)
    obj.data.materials.append(mat)
    return mat
