"""Off-axis light sources: the operators that add to and remove from ``scene.ffmg_sources``
(the collection itself is a setting, in ``settings``).

The default on-axis beam (``scene.ffmg.ray_count`` rays along the mirror's local −Z) is
always cast; each entry here adds a collimated beam at a field angle and azimuth with
its own ray count.
"""

from __future__ import annotations

import bpy

from ..settings import extra_sources  # noqa: F401  (the operators' way to the sources)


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


_classes = (FFMG_OT_add_source, FFMG_OT_remove_source)
register, unregister = bpy.utils.register_classes_factory(_classes)
