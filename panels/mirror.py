"""Sidebar: the Mirror sub-panel (first step of the work)."""

from __future__ import annotations

import bpy

from .common import FFMGPanel, draw_operator


class FFMG_PT_mirror(FFMGPanel, bpy.types.Panel):
    bl_label = "Mirror"
    bl_idname = "FFMG_PT_mirror"
    bl_order = 0

    def draw(self, context):
        layout = self.layout
        col = layout.column(align=True)
        for shape, label in (
            ("SPHERICAL", "Spherical"),
            ("PARABOLIC", "Parabolic"),
            ("CONIC", "Conic"),
            ("CYLINDRICAL", "Cylindrical"),
        ):
            op = draw_operator(col, "ffmg.add_mirror", text=f"Add {label} Mirror", icon="MESH_UVSPHERE")
            if op is not None:
                op.shape = shape
        obj = context.active_object
        surface = obj.get("ffmg_mirror") if obj is not None else None
        if surface is not None:
            box = layout.box()
            box.label(text=f"{obj.name}: {surface.get('shape', '?').title()}", icon="MOD_MIRROR")
            R = surface.get("radius_of_curvature", 0.0)
            grid = box.grid_flow(columns=2, align=True)
            grid.label(text="Radius of curvature")
            grid.label(text=f"{R:.4g}")
            grid.label(text="Aperture")
            grid.label(text=f"{surface.get('aperture', 0.0):.4g}")
            grid.label(text="Paraxial focus")
            grid.label(text=f"{R / 2:.4g}")
            if surface.get("shape") == "CONIC":
                grid.label(text="Conic constant")
                grid.label(text=f"{surface.get('conic_constant', 0.0):.4g}")


_classes = (FFMG_PT_mirror,)
register, unregister = bpy.utils.register_classes_factory(_classes)
