"""Off-axis light sources: ``scene.ffmg_sources`` and the operators that add and remove them.

The default on-axis beam (``scene.ffmg.ray_count`` rays along the mirror's local −Z) is
always cast; each entry here adds a collimated beam at a field angle and azimuth with
its own ray count.
"""

from __future__ import annotations

import bpy
from bpy.props import CollectionProperty, FloatProperty, IntProperty

from ..ffmg_addon.optics.sources import Source


class FFMG_PG_source(bpy.types.PropertyGroup):
    field_angle: FloatProperty(
        name="Field Angle",
        default=1.0,
        min=0.0,
        max=89.0,
        soft_max=30.0,
        description="Angle between the beam and the mirror's axis (degrees)",
    )
    azimuth: FloatProperty(
        name="Azimuth",
        default=0.0,
        min=-360.0,
        max=360.0,
        description="Direction of the tilt around the axis, counter-clockwise from the mirror's local +X (degrees)",
    )
    ray_count: IntProperty(
        name="Rays",
        default=10000,
        min=1,
        max=50_000_000,
        soft_max=1_000_000,
        description="Rays in this beam",
    )


def extra_sources(scene) -> list[Source]:
    """The scene's off-axis sources as core Source objects."""
    coll = getattr(scene, "ffmg_sources", None) or ()
    return [Source(int(s.ray_count), float(s.field_angle), float(s.azimuth)) for s in coll]


class FFMG_OT_add_source(bpy.types.Operator):
    """Add an off-axis collimated source (field angle, azimuth, its own ray count)"""

    bl_idname = "ffmg.add_source"
    bl_label = "Add Source"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        scene = context.scene
        scene.ffmg_sources.add()
        scene.ffmg_source_index = len(scene.ffmg_sources) - 1
        return {"FINISHED"}


class FFMG_OT_remove_source(bpy.types.Operator):
    """Remove the selected off-axis source"""

    bl_idname = "ffmg.remove_source"
    bl_label = "Remove Source"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return len(context.scene.ffmg_sources) > 0

    def execute(self, context):
        scene = context.scene
        i = scene.ffmg_source_index
        if not 0 <= i < len(scene.ffmg_sources):
            self.report({"ERROR"}, "No source is selected")
            return {"CANCELLED"}
        scene.ffmg_sources.remove(i)
        scene.ffmg_source_index = min(i, len(scene.ffmg_sources) - 1)
        return {"FINISHED"}


_classes = (FFMG_PG_source, FFMG_OT_add_source, FFMG_OT_remove_source)


def register():
    for cls in _classes:
        bpy.utils.register_class(cls)
    bpy.types.Scene.ffmg_sources = CollectionProperty(type=FFMG_PG_source, name="Off-Axis Sources")
    bpy.types.Scene.ffmg_source_index = IntProperty(name="Active Source", default=0, min=0)


def unregister():
    del bpy.types.Scene.ffmg_source_index
    del bpy.types.Scene.ffmg_sources
    for cls in reversed(_classes):
        bpy.utils.unregister_class(cls)
