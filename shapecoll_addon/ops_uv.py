"""Operator: transfer the source's UV map onto the target through the last run's dense map.

SHAPECOLL_OT_transfer_uvs ("shapecoll.transfer_uvs"): reads the characters from
scene.shapecoll (source/target), the UV map name from scene.shapecoll.uv_name (or the
operator's uv_name; empty: the source's active render map), the dense map and the samples
stored by the last run (store.py), and calls uv.transfer_uvs. Synchronous (it is fast), so
it works the same headless; undoable (REGISTER, UNDO); errors are reported naming the
object and the problem, with the scene unchanged.
"""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, IntProperty, StringProperty

from . import store
from .core.errors import ShapeCollError


def _default_uv_name(props, source_obj) -> str:
    if props.uv_name:
        return props.uv_name
    from .sampling import character_meshes

    for ob in character_meshes(source_obj):
        for u in ob.data.uv_layers:
            if u.active_render:
                return u.name
    return ""


class SHAPECOLL_OT_transfer_uvs(bpy.types.Operator):
    """Carry the source's UV map (and optionally its material or baked texture) onto the target through the dense map"""

    bl_idname = "shapecoll.transfer_uvs"
    bl_label = "Transfer UVs"
    bl_options = {"REGISTER", "UNDO"}

    uv_name: StringProperty(name="Source UV Map", default="",
                            description="UV map of the source to carry over (empty: the panel's UV Map, "
                                        "else the source's active render map)")
    new_name: StringProperty(name="New UV Map", default="",
                             description="Name of the UV map written on the target (empty: the source map's name). "
                                         "An existing map of that name is never overwritten")
    assign_material: BoolProperty(name="Assign Material", default=False,
                                  description="Give the target the source's material(s), reading the new UV map")
    bake: BoolProperty(name="Bake Texture", default=False,
                       description="Bake the source's texture into an image on the target's own UV map (Cycles)")
    bake_size: IntProperty(name="Bake Size", default=1024, min=64, max=8192)
    smooth_map: BoolProperty(name="Smooth Map", default=True,
                             description="Carry the UVs through the dense map smoothed and kept to each piece's own "
                                         "source pieces (fewer collapsed and flipped faces); off: the dense map as it is")

    @classmethod
    def poll(cls, context):
        props = getattr(context.scene, "shapecoll", None)
        return props is not None and props.source.object is not None and props.target.object is not None

    def execute(self, context):
        from .uv import transfer_uvs

        props = context.scene.shapecoll
        src, tgt = props.source.object, props.target.object
        try:
            uv_name = self.uv_name or _default_uv_name(props, src)
            if not uv_name:
                raise ShapeCollError(f"source {src.name}: no UV map given and it has none to render with")
            stored = store.load_result(context.scene)
            if stored is None or stored[1] is None:
                raise ShapeCollError("no dense map yet: run Match & Map first")
            _, pointmap = stored
            sa = store.load_sample(context.scene, "source")
            sb = store.load_sample(context.scene, "target")
            if sa is not None and sa.character != src.name:
                sa = None  # the stored sample is of another character: sample afresh
            if sb is not None and sb.character != tgt.name:
                sb = None
            out = transfer_uvs(context, src, tgt, uv_name, pointmap, new_name=self.new_name or None,
                               assign_material=self.assign_material, bake=self.bake,
                               source_sample=sa, target_sample=sb, bake_size=self.bake_size,
                               smooth_map=self.smooth_map)
        except ShapeCollError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        msg = (f"UV map {out['uv_map']!r} written on {', '.join(out['objects'])} "
               f"({100 * out['straddling_before']:.1f}% of faces straddled a source seam; "
               f"after resolution {100 * out['straddling_after']:.1f}%)")
        q = out.get("quality")
        if q:
            msg += (f"; texture: {100 * q['collapsed']:.1f}% of faces collapsed, {100 * q['flipped']:.1f}% flipped, "
                    f"stretch {q['island_stretch_median']:.2f} (source {q['source_island_stretch_median']:.2f})")
        if out["materials"]:
            msg += f"; material {', '.join(out['materials'])}"
        if out["image"]:
            msg += f"; baked image {out['image']}"
        props.status = msg
        self.report({"INFO"}, msg)
        return {"FINISHED"}


classes = (SHAPECOLL_OT_transfer_uvs,)
