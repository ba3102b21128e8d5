"""Sidebar: the Mirror sub-panel (first step of the work)."""

from __future__ import annotations

import bpy

from .common import FFMGPanel, draw_operator, draw_pairs


def mirror_rows(surface) -> list[tuple[str, str]]:
    """(name, value) rows describing a stored mirror surface (``obj["ffmg_mirror"]``)."""
    R = float(surface.get("radius_of_curvature", 0.0))
    rows = [
        ("Radius R", f"{R:.4g}"),
        ("Aperture D", f"{float(surface.get('aperture', 0.0)):.4g}"),
        ("Paraxial focus", f"{R / 2:.4g}"),
    ]
    if surface.get("shape") == "CONIC":
        rows.append(("Conic constant", f"{float(surface.get('conic_constant', 0.0)):.4g}"))
    return rows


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
            draw_operator(col, "ffmg.add_mirror", text=f"Add {label} Mirror", icon="MESH_UVSPHERE").shape = shape
        obj = context.active_object
        surface = obj.get("ffmg_mirror") if obj is not None else None
        if surface is not None:
            box = layout.box()
            box.label(text=f"{obj.name}: {str(surface.get('shape', '?')).title()}", icon="MOD_MIRROR")
            draw_pairs(box, mirror_rows(surface))


_classes = (FFMG_PT_mirror,)
register, unregister = bpy.utils.register_classes_factory(_classes)
