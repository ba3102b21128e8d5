"""Small drawing helpers shared by the sidebar panels.

They fail loudly: a button for an operator that is not registered, or a field for a property
that does not exist, raises (Blender prints the traceback and the panel stops drawing there),
so a rename shows up at once instead of a control silently vanishing.
"""

from __future__ import annotations

import bpy

CATEGORY = "FFMG"
# Of the sidebar's default width, a two-column row gives the name this share.
PAIR_FACTOR = 0.58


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
    """Draw an operator button; returns its properties. Raises LookupError for an unknown operator."""
    if not operator_available(idname):
        raise LookupError(f"The panel draws the operator {idname!r}, which is not registered")
    return layout.operator(idname, **kwargs)


def draw_props(layout, data, names):
    """A column of ``data``'s properties ``names``. Raises AttributeError for a missing one."""
    col = layout.column(align=True)
    for name in names:
        if not hasattr(data, name):
            raise AttributeError(f"The panel draws {type(data).__name__}.{name}, which does not exist")
        col.prop(data, name)
    return col


def draw_pairs(layout, rows, factor: float = PAIR_FACTOR):
    """Rows of (name, value) as two aligned columns of labels (a grid that reads row by row)."""
    col = layout.column(align=True)
    for name, value in rows:
        split = col.split(factor=factor, align=True)
        split.label(text=name)
        split.label(text=value)
    return col
