"""Sidebar: the Rays and focal body sub-panel."""

from __future__ import annotations

import bpy

from .common import FFMGPanel, draw_operator, draw_props, split_layout


class FFMG_PT_rays(FFMGPanel, bpy.types.Panel):
    bl_label = "Rays and Focal Body"
    bl_idname = "FFMG_PT_rays"
    bl_order = 1

    def draw(self, context):
        layout = split_layout(self.layout)
        draw_props(layout, context.scene.ffmg, ("ray_count", "grid_resolution", "min_density", "source_object"))
        col = layout.column(align=True)
        draw_operator(col, "ffmg.cast_rays", icon="LIGHT_SUN")
        draw_operator(col, "ffmg.add_detector", icon="MESH_PLANE")
        draw_operator(col, "ffmg.analyze_spot", icon="DOT")
        draw_operator(col, "ffmg.optimize_focus", icon="VIEWZOOM")
        draw_operator(col, "ffmg.optimize_mirror", icon="ORIENTATION_GIMBAL")


_classes = (FFMG_PT_rays,)
register, unregister = bpy.utils.register_classes_factory(_classes)
