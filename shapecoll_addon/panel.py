"""The "ShapeColl" tab of the 3D View sidebar (N-panel) and the jump-to-pose operator."""
from __future__ import annotations

import bpy

from . import store
from .core.settings import MethodSettings


class SHAPECOLL_OT_jump(bpy.types.Operator):
    """Show this frame or shape key (of the source or the target character)"""

    bl_idname = "shapecoll.jump"
    bl_label = "Jump to Pose"
    bl_options = {"REGISTER"}

    side: bpy.props.EnumProperty(items=[("source", "Source", ""), ("target", "Target", "")])
    label: bpy.props.StringProperty()

    def execute(self, context):
        props = context.scene.shapecoll
        mode = props.source_mode if self.side == "source" else props.target_mode
        obj = getattr(props, self.side).object
        if mode == "SHAPE_KEYS":
            if obj is None or obj.type != "MESH" or obj.data.shape_keys is None:
                self.report({"ERROR"}, f"the {self.side} character has no shape keys")
                return {"CANCELLED"}
            i = obj.data.shape_keys.key_blocks.find(self.label)
            if i < 0:
                self.report({"ERROR"}, f"{obj.name}: no shape key named {self.label!r}")
                return {"CANCELLED"}
            obj.active_shape_key_index = i
            obj.show_only_shape_key = True
        else:
            try:
                context.scene.frame_set(int(self.label))
            except ValueError:
                self.report({"ERROR"}, f"{self.label!r} is not a frame number")
                return {"CANCELLED"}
        return {"FINISHED"}


class SHAPECOLL_UL_pairs(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row(align=True)
        op = row.operator("shapecoll.jump", text=item.source_label, icon="ARMATURE_DATA" if
                          data.source_mode != "SHAPE_KEYS" else "SHAPEKEY_DATA")
        op.side, op.label = "source", item.source_label
        row.label(text="->")
        op = row.operator("shapecoll.jump", text=item.target_label)
        op.side, op.label = "target", item.target_label
        if item.labels:
            row.label(text=item.labels, icon="MARKER")
        if item.distance >= 0:
            row.label(text=f"{item.distance:.3f}")


def _draw_side(layout, side, title):
    box = layout.box()
    box.label(text=title)
    box.prop(side, "object", text="")
    box.prop(side, "mode", text="")
    if side.mode == "FRAMES":
        row = box.row(align=True)
        row.prop(side, "frame_start")
        row.prop(side, "frame_end")
        row.prop(side, "frame_step")
    elif side.mode == "SHAPE_KEYS":
        box.prop(side, "keys")


def agreement_line(props) -> str:
    """The panel's line on bone agreement of the last run (what an artist reads as "can I
    trust this map?": the share of target vertices that land on the same bone)."""
    if props.bone_agreement < 0:
        return "Bone agreement: n/a (no corresponding rigs)"
    text = f"Bone agreement {props.bone_agreement:.3f}"
    if props.bone_agreement_baseline >= 0:
        text += f" (rest-pose nearest {props.bone_agreement_baseline:.3f})"
    return text


class _SidebarPanel:
    """Where the ShapeColl panels sit: the "ShapeColl" tab of the 3D View sidebar."""

    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "ShapeColl"


class SHAPECOLL_PT_main(_SidebarPanel, bpy.types.Panel):
    bl_label = "ShapeColl"
    bl_idname = "SHAPECOLL_PT_main"

    def draw(self, context):
        layout = self.layout
        props = context.scene.shapecoll
        _draw_side(layout, props.source, "Source")
        _draw_side(layout, props.target, "Target")
        row = layout.row()
        row.prop(props, "static")
        row.prop(props, "use_rig")
        if props.static:
            row = layout.row(align=True)
            row.prop(props, "static_method", text="")
            if props.static_method != "MODAL":
                row.prop(props, "rig_poses")
        layout.prop(props, "uv_name")

        col = layout.column(align=True)
        col.operator("shapecoll.sample", text="Sample Source").side = "source"
        col.operator("shapecoll.sample", text="Sample Target").side = "target"
        col.operator("shapecoll.run", text="Match & Map").step = "MATCH"
        col.operator("shapecoll.write_labels", text="Write Labels")
        col.operator("shapecoll.transfer_uvs")
        layout.operator("shapecoll.run", text="Run All", icon="PLAY").step = "ALL"

        for side in ("source", "target"):
            meta = store.sample_summary(context.scene, side)
            if meta is not None:
                layout.label(text=f"{side}: {meta['character']}, {len(meta['labels'])} shapes ({meta['mode'].lower()})")
        if props.status:
            layout.label(text=props.status)
        if props.mode_used == "two_shape":
            layout.label(text="Two-shape map: no pose labels")
        if len(props.pairs):
            layout.label(text=f"Matched pairs (alignment error {props.alignment_error:.3f})")
        if props.mode_used:
            layout.label(text=agreement_line(props), icon="BONE_DATA")
        if len(props.pairs):
            layout.template_list("SHAPECOLL_UL_pairs", "", props, "pairs", props, "pairs_index", rows=6)


class SHAPECOLL_PT_settings(_SidebarPanel, bpy.types.Panel):
    bl_label = "Method Settings"
    bl_idname = "SHAPECOLL_PT_settings"
    bl_parent_id = "SHAPECOLL_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        s = context.scene.shapecoll.settings
        layout = self.layout
        for name in MethodSettings.field_names():
            layout.prop(s, name)


classes = (SHAPECOLL_OT_jump, SHAPECOLL_UL_pairs, SHAPECOLL_PT_main, SHAPECOLL_PT_settings)
