"""The few Blender API differences between 4.2 LTS and 5.0 that the foil operators meet.

* Actions: 4.4 introduced slotted actions (layers → strips → channel bags) and 5.0 removed the
  legacy ``Action.fcurves``; ``ensure_fcurve`` and ``find_fcurve`` work on both.
* Video Sequencer: 4.4 renamed ``sequences`` to ``strips``; 5.0 removed the old name.
* Video output: 5.0 wants ``image_settings.media_type = 'VIDEO'`` before ``file_format = 'FFMPEG'``.
* Materials: 4.2 renamed ``blend_method`` (EEVEE Legacy) to ``surface_render_method``.
* Materials: 5.0 always uses nodes and deprecates ``Material.use_nodes``.
* Shape keys: ``ShapeKey.points`` (4.1+) is the fast path; ``ShapeKey.data`` the fallback.
"""

from __future__ import annotations

import bpy
import numpy as np

# Enum values of FCurve keyframe interpolation, as foreach_set wants them.
INTERPOLATION = {"CONSTANT": 0, "LINEAR": 1, "BEZIER": 2}


def _channelbag(anim):
    """The channel bag of an animation data's action slot (4.4+), or None (legacy action)."""
    action = anim.action if anim is not None else None
    slot = getattr(anim, "action_slot", None)
    if action is None or slot is None or not hasattr(action, "layers"):
        return None
    for layer in action.layers:
        for strip in layer.strips:
            bag = strip.channelbag(slot)
            if bag is not None:
                return bag
    return None


def fcurves_of(id_data):
    """The F-curves animating ``id_data`` (a collection supporting ``find``), or None."""
    anim = getattr(id_data, "animation_data", None)
    if anim is None or anim.action is None:
        return None
    bag = _channelbag(anim)
    if bag is not None:
        return bag.fcurves
    if hasattr(anim.action, "fcurves"):  # legacy actions (before 5.0)
        return anim.action.fcurves
    return None


def find_fcurve(id_data, data_path: str, index: int = 0):
    curves = fcurves_of(id_data)
    return curves.find(data_path, index=index) if curves is not None else None


def ensure_fcurve(id_data, data_path: str, index: int = 0, action_name: str | None = None):
    """The F-curve for ``data_path`` on ``id_data``, created (with its action and slot) if missing."""
    found = find_fcurve(id_data, data_path, index)
    if found is not None:
        return found
    anim = id_data.animation_data or id_data.animation_data_create()
    if anim.action is None:
        anim.action = bpy.data.actions.new(action_name or f"{id_data.name}Action")
    action = anim.action
    if hasattr(action, "fcurve_ensure_for_datablock"):  # 4.4+: creates layer, strip and slot as needed
        return action.fcurve_ensure_for_datablock(id_data, data_path, index=index)
    return action.fcurves.new(data_path, index=index)


def set_keys(fcurve, frames, values, interpolation: str = "LINEAR") -> None:
    """Replace the keys of ``fcurve`` by (frames, values) in one foreach_set."""
    frames = np.asarray(frames, dtype=np.float32)
    values = np.asarray(values, dtype=np.float32)
    points = fcurve.keyframe_points
    n = len(frames)
    if len(points) > n:
        points.clear()
    if len(points) < n:
        points.add(n - len(points))
    co = np.column_stack([frames, values]).ravel()
    points.foreach_set("co", co)
    points.foreach_set("handle_left", co)
    points.foreach_set("handle_right", co)
    points.foreach_set("interpolation", np.full(n, INTERPOLATION[interpolation], dtype=np.int32))
    fcurve.update()


def keys_of(fcurve) -> np.ndarray:
    """(K, 2) array of (frame, value) of an F-curve's keys."""
    co = np.empty(len(fcurve.keyframe_points) * 2, dtype=np.float32)
    fcurve.keyframe_points.foreach_get("co", co)
    return co.reshape(-1, 2)


def set_shape_key_positions(key_block, positions) -> None:
    data = np.ascontiguousarray(positions, dtype=np.float32).ravel()
    target = getattr(key_block, "points", None)
    (target if target is not None else key_block.data).foreach_set("co", data)


def shape_key_positions(key_block) -> np.ndarray:
    target = getattr(key_block, "points", None)
    target = target if target is not None else key_block.data
    co = np.empty(len(target) * 3, dtype=np.float32)
    target.foreach_get("co", co)
    return co.reshape(-1, 3)


def use_video_output(render, codec: str = "H264") -> None:
    """Render to an MP4 video with the given codec (4.2 to 5.0)."""
    settings = render.image_settings
    if hasattr(settings, "media_type"):
        settings.media_type = "VIDEO"
    settings.file_format = "FFMPEG"
    render.ffmpeg.format = "MPEG4"
    render.ffmpeg.codec = codec


def use_nodes(material) -> None:
    """Node-based materials (always on from 5.0, where ``use_nodes`` is deprecated)."""
    if bpy.app.version < (5, 0, 0):
        material.use_nodes = True


def make_transparent(material) -> None:
    """Let EEVEE blend the material (Workbench uses the viewport colour's alpha)."""
    if hasattr(material, "surface_render_method"):
        material.surface_render_method = "BLENDED"
    elif hasattr(material, "blend_method"):
        material.blend_method = "BLEND"


def set_status_text(context, text: str | None) -> None:
    workspace = getattr(context, "workspace", None)
    if workspace is not None and hasattr(workspace, "status_text_set"):
        workspace.status_text_set(text)


def new_image_strip(editor, name: str, filepath: str, channel: int = 1, frame_start: int = 1):
    """An image strip in the Video Sequencer (``strips`` from 4.4, ``sequences`` before; 5.0 drops the latter)."""
    strips = getattr(editor, "strips", None)
    if strips is None:
        strips = editor.sequences
    return strips.new_image(name=name, filepath=filepath, channel=channel, frame_start=frame_start)
