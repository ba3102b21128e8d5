"""Small drawing helpers shared by the sidebar panels."""

from __future__ import annotations

import bpy

CATEGORY = "FFMG"


class FFMGPanel:
    """Mixin: a panel in the 3D view's sidebar, FFMG tab."""

    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = CATEGORY


class RaysSubPanel(FFMGPanel):
    """Mixin: a sub-panel of Rays and Focal Body."""

    bl_parent_id = "FFMG_PT_rays"


def split_layout(layout):
    """The panel's layout with labels left of the fields and no animation decorators."""
    layout.use_property_split = True
    layout.use_property_decorate = False
    return layout


def operator_available(idname: str) -> bool:
    """True when an operator such as 'ffmg.cast_rays' is registered."""
    module, name = idname.split(".")
    return hasattr(bpy.types, f"{module.upper()}_OT_{name}")


def draw_operator(layout, idname: str, **kwargs):
    """Draw an operator button if that operator exists; returns its properties or None."""
    if not operator_available(idname):
        return None
    return layout.operator(idname, **kwargs)


def draw_props(layout, data, names):
    """A column of ``data``'s properties ``names``, skipping those ``data`` does not have."""
    col = layout.column(align=True)
    for name in names:
        if hasattr(data, name):
            col.prop(data, name)
    return col
