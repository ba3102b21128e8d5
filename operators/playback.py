"""While the timeline plays or is scrubbed, each foil's active shape key follows the frame, so
the viewport's header names the iteration on screen ("Foil : Iteration 57") instead of always
the first key. The keys are absolute (``frames``): the active one changes no shape."""

from __future__ import annotations

import bpy
from bpy.app.handlers import persistent

from .store import KEY


def shown_iteration(obj, frame: int) -> int | None:
    """The iteration a foil shows at ``frame`` (clamped to its keyed range), or None if not a foil."""
    record = obj.get(KEY) if obj.type == "MESH" else None
    keys = obj.data.shape_keys if record is not None else None
    if keys is None or not len(keys.key_blocks):
        return None
    return min(max(frame - int(record["frame_start"]), 0), len(keys.key_blocks) - 1)


@persistent
def follow_frame(scene, depsgraph=None):
    for obj in scene.objects:  # objects, not vertices
        k = shown_iteration(obj, scene.frame_current)
        if k is not None and obj.active_shape_key_index != k:
            obj.active_shape_key_index = k


def register():
    if follow_frame not in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.append(follow_frame)


def unregister():
    if follow_frame in bpy.app.handlers.frame_change_post:
        bpy.app.handlers.frame_change_post.remove(follow_frame)
