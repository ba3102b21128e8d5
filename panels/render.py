"""Sidebar: the Render sub-panel (last step: the iteration video)."""

from __future__ import annotations

import bpy

from .common import FFMGPanel, draw_operator, split_layout


class FFMG_PT_render(FFMGPanel, bpy.types.Panel):
    bl_label = "Render"
    bl_idname = "FFMG_PT_render"
    bl_order = 3

    def draw(self, context):
        layout = split_layout(self.layout)
        scene = context.scene
        col = layout.column(align=True)
        col.prop(scene, "frame_start", text="Frame Start")
        col.prop(scene, "frame_end", text="End")
        col.prop(scene.render, "fps")
        col = layout.column(align=True)
        col.prop(scene.render, "resolution_x", text="Resolution X")
        col.prop(scene.render, "resolution_y", text="Y")
        row = layout.row(align=True)
        draw_operator(row, "ffmg.render_video", text="Render Video", icon="RENDER_ANIMATION").engine = "WORKBENCH"
        draw_operator(row, "ffmg.render_video", text="Cycles").engine = "CYCLES"


_classes = (FFMG_PT_render,)
register, unregister = bpy.utils.register_classes_factory(_classes)
