"""``ffmg.render_video``: the foil's contraction as an H.264 MP4 a viewer understands.

What the video shows: the cloud as small orange spheres and the foil as translucent blue, seen by
an orthographic camera whose frame the cloud fills (its longest axis across the frame, so a
focal body lies along the picture), with a caption and an iteration counter burnt into every
frame (Blender's render stamp). Time goes where the foil moves (``timing = 'MOTION'``): the
video's frames are spread evenly over the foil's volume change, so the early iterations that
move it most get the most frames, the contraction ends where 99.5% of the volume change is done,
and the final foil is held for a second; ``'ITERATION'`` renders one frame per keyed iteration.

Each frame is a Workbench still (or Cycles on the CPU) shown by setting the frame of its
iteration (iteration k is at ``frame_start + k``, however it is keyed), written as PNG into a
temporary folder and joined into the MP4 by the Video Sequencer of a temporary scene.

The user's scene comes back as it was: every render, display and stamp setting the operator
touches, the active camera, the frame and which objects render are restored, and its helpers
(camera, light, the cloud's spheres) are deleted afterwards. A camera the user names
(``camera``) is used as it is.

Where the render time went (``make demo``'s 201 frames at 640×480, Workbench on Mesa's software
GL in the bpy module, this 2-core machine): 4.2 s a frame before. Workbench's default 8
anti-aliasing samples drew the scene 8 times (about 0.2 s each); the foil's wireframe copy (a
Wireframe modifier on the shape-keyed mesh, 87k faces re-evaluated every frame) added 2 s
with them, 0.8 s with FXAA; FXAA alone costs 0.4 s. Without them a frame takes about 0.2 s,
spheres and transparency included (measured: 0.18 s without the spheres, 0.22 s with them).
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time

import bpy
import numpy as np
from bpy.props import EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper
from mathutils import Matrix

from ..blender_io import foil_material, material, world_vertices
from ..ffmg_addon.video import frame_plan, point_radius, view_frame
from . import compat, frames
from .store import CLOUD_KEY, FoilRecord, is_foil

POINTS_MODIFIER = "FFMG Points"
CLOUD_COLOR = (0.95, 0.45, 0.1, 1.0)
HELPERS = "FFMG Render (temporary)"
# Scripts may follow a render: each listener is called with (frames done, frames in all).
progress_listeners = []
FILM_ALPHA = 0.55


def _points_node_group(radius: float):
    group = bpy.data.node_groups.new(POINTS_MODIFIER, "GeometryNodeTree")
    group.interface.new_socket(name="Geometry", in_out="INPUT", socket_type="NodeSocketGeometry")
    group.interface.new_socket(name="Geometry", in_out="OUTPUT", socket_type="NodeSocketGeometry")
    nodes, links = group.nodes, group.links
    gin, gout = nodes.new("NodeGroupInput"), nodes.new("NodeGroupOutput")
    inst = nodes.new("GeometryNodeInstanceOnPoints")
    ico = nodes.new("GeometryNodeMeshIcoSphere")
    ico.inputs["Radius"].default_value = radius
    ico.inputs["Subdivisions"].default_value = 1
    mat = nodes.new("GeometryNodeSetMaterial")
    mat.inputs["Material"].default_value = material("FFMG Cloud", CLOUD_COLOR)
    links.new(gin.outputs[0], inst.inputs["Points"])
    links.new(ico.outputs["Mesh"], mat.inputs["Geometry"])
    links.new(mat.outputs["Geometry"], inst.inputs["Instance"])
    links.new(inst.outputs["Instances"], gout.inputs[0])
    return group


class SceneState:
    """Attributes of the scene (and its render, display and stamp settings) saved to be put back."""

    RENDER = (
        "engine",
        "resolution_x",
        "resolution_y",
        "resolution_percentage",
        "fps",
        "fps_base",
        "filepath",
        "use_file_extension",
        "film_transparent",
        "use_stamp",
        "use_stamp_note",
        "stamp_note_text",
        "stamp_font_size",
        "stamp_foreground",
        "stamp_background",
        "use_stamp_labels",
        *(
            f"use_stamp_{k}"
            for k in (
                "date",
                "time",
                "render_time",
                "frame",
                "frame_range",
                "memory",
                "hostname",
                "camera",
                "lens",
                "scene",
                "marker",
                "filename",
                "sequencer_strip",
            )
        ),
    )

    def __init__(self, scene):
        self.scene = scene
        self.values = []
        r = scene.render
        self._save(scene, ("camera", "frame_start", "frame_end", "frame_current", "world"))
        self._save(r, self.RENDER)
        self._save(r.image_settings, ("media_type", "file_format", "color_mode", "compression"))
        self._save(r.ffmpeg, ("format", "codec", "constant_rate_factor"))
        self._save(scene.display, ("render_aa",))
        self._save(scene.view_settings, ("view_transform", "look", "exposure", "gamma"))
        self._save(scene.display.shading, ("light", "color_type", "show_xray", "show_backface_culling"))
        if hasattr(scene, "cycles"):
            self._save(scene.cycles, ("device", "samples", "use_denoising"))
        self.hide_render = {o.name: o.hide_render for o in scene.objects}

    def save_color(self, mat):
        self.values.append((mat, "diffuse_color", tuple(mat.diffuse_color)))

    def _save(self, owner, names):
        for name in names:
            if hasattr(owner, name):
                value = getattr(owner, name)
                if hasattr(value, "__len__") and not isinstance(value, str):
                    value = tuple(value)
                self.values.append((owner, name, value))

    def restore(self):
        for owner, name, value in self.values:
            try:
                if getattr(owner, name) != value:
                    setattr(owner, name, value)
            except (AttributeError, TypeError, ValueError, ReferenceError):
                pass
        for obj in self.scene.objects:
            if obj.name in self.hide_render:
                obj.hide_render = self.hide_render[obj.name]
        self.scene.frame_set(self.scene.frame_current)


class Helpers:
    """Objects made for one render, in a collection of their own; ``remove`` deletes them all."""

    def __init__(self, scene):
        self.scene = scene
        self.collection = bpy.data.collections.new(HELPERS)
        scene.collection.children.link(self.collection)
        self.node_groups = []
        self.worlds = []

    def link(self, obj):
        self.collection.objects.link(obj)
        return obj

    def cloud_spheres(self, cloud, radius: float):
        """A copy of the cloud object (sharing its mesh) that renders each point as a small sphere."""
        obj = self.link(bpy.data.objects.new(f"{cloud.name} Spheres", cloud.data))
        obj.matrix_world = cloud.matrix_world
        mod = obj.modifiers.new(POINTS_MODIFIER, "NODES")
        mod.node_group = _points_node_group(radius)
        self.node_groups.append(mod.node_group)
        return obj

    def camera(self, matrix, ortho_scale: float, depth: float):
        data = bpy.data.cameras.new("FFMG Camera")
        data.type = "ORTHO"
        data.ortho_scale = ortho_scale
        data.clip_start = 1e-3 * depth
        data.clip_end = 4.0 * depth
        cam = self.link(bpy.data.objects.new("FFMG Camera", data))
        cam.matrix_world = Matrix(matrix.tolist())
        return cam

    def sun(self, direction):
        data = bpy.data.lights.new("FFMG Light", "SUN")
        data.energy = 3.0
        light = self.link(bpy.data.objects.new("FFMG Light", data))
        z = -np.asarray(direction, dtype=float)
        light.rotation_euler = Matrix(_look_rotation(z, np.array([0.0, 0.0, 1.0])).tolist()).to_euler()
        return light

    def world(self):
        """A light grey background (the foil's blue and the cloud's orange both read on it)."""
        world = bpy.data.worlds.new("FFMG Background")
        world.color = (0.62, 0.64, 0.68)
        compat.use_nodes(world)
        background = world.node_tree.nodes.get("Background") if world.node_tree else None
        if background is not None:
            background.inputs["Color"].default_value = (*world.color, 1.0)
        self.worlds.append(world)
        return world

    def remove(self):
        for world in self.worlds:
            if world.users == 0:
                bpy.data.worlds.remove(world)
        for obj in list(self.collection.objects):
            data = obj.data
            bpy.data.objects.remove(obj)
            if isinstance(data, bpy.types.Camera) and data.users == 0:
                bpy.data.cameras.remove(data)
            elif isinstance(data, bpy.types.Light) and data.users == 0:
                bpy.data.lights.remove(data)
        for group in self.node_groups:
            if group.users == 0:
                bpy.data.node_groups.remove(group)
        bpy.data.collections.remove(self.collection)
        cloud_mat = bpy.data.materials.get("FFMG Cloud")
        if cloud_mat is not None and cloud_mat.users == 0:
            bpy.data.materials.remove(cloud_mat)


def _look_rotation(back, up):
    """3×3 rotation whose local +Z is ``back`` (a camera looks along −Z) and whose +Y is near ``up``."""
    z = back / np.linalg.norm(back)
    x = np.cross(up, z)
    if np.linalg.norm(x) < 1e-9:
        x = np.cross([1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


def _configure(scene, engine: str, samples: int):
    if engine == "CYCLES":
        scene.render.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = samples
        if hasattr(scene.cycles, "use_denoising"):
            scene.cycles.use_denoising = False
    else:
        scene.render.engine = "BLENDER_WORKBENCH"
        scene.display.render_aa = "OFF"  # 8 samples cost 8 draws; FXAA 0.4 s a frame on software GL
        shading = scene.display.shading
        shading.light = "STUDIO"
        shading.color_type = "MATERIAL"
        shading.show_xray = False
        shading.show_backface_culling = False
    scene.render.film_transparent = False
    # The colours as chosen (the default AgX view transform greys them, the caption too).
    scene.view_settings.view_transform = "Standard"
    scene.view_settings.look = "None"
    scene.view_settings.exposure, scene.view_settings.gamma = 0.0, 1.0


def _stamp(render, text: str):
    render.use_stamp = True
    for name in SceneState.RENDER:
        if (
            name.startswith("use_stamp_")
            and name not in ("use_stamp_note", "use_stamp_labels")
            and hasattr(render, name)
        ):
            setattr(render, name, False)
    render.use_stamp_labels = False
    render.use_stamp_note = True
    render.stamp_note_text = text
    render.stamp_font_size = _stamp_size(render.resolution_y)
    render.stamp_foreground = (1.0, 1.0, 1.0, 1.0)
    render.stamp_background = (0.0, 0.0, 0.0, 0.6)


def _stamp_size(height: int) -> int:
    return max(12, round(height / 28))


def encode(pngs, filepath: str, fps: int, size) -> None:
    """Join PNG frames into an H.264 MP4 with the Video Sequencer of a temporary scene."""
    scene = bpy.data.scenes.new("FFMG Encode")
    try:
        scene.render.resolution_x, scene.render.resolution_y = size
        scene.render.resolution_percentage = 100
        scene.render.fps, scene.render.fps_base = fps, 1.0
        scene.view_settings.view_transform = "Standard"  # the frames are final: no second tone map
        editor = scene.sequence_editor_create()
        strip = compat.new_image_strip(editor, os.path.basename(pngs[0]), pngs[0])
        for path in pngs[1:]:
            strip.elements.append(os.path.basename(path))
        scene.frame_start, scene.frame_end = 1, len(pngs)
        compat.use_video_output(scene.render)
        scene.render.ffmpeg.constant_rate_factor = "HIGH"
        scene.render.use_file_extension = False
        scene.render.filepath = filepath
        scene.render.use_sequencer = True
        bpy.ops.render.render(animation=True, scene=scene.name)
    finally:
        bpy.data.scenes.remove(scene)


def render_frames(scene, foil, plan, caption: str, out_dir: str, engine: str, samples: int, progress=None):
    """Render one PNG per entry of ``plan`` (iterations) into ``out_dir``; returns (paths, engine used)."""
    start = scene.frame_start
    last = int(plan.max())
    paths = []
    used = engine
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.color_mode = "RGB"
    scene.render.image_settings.compression = 0  # temporary frames: no time spent compressing
    scene.render.use_file_extension = False
    _configure(scene, used, samples)
    previous = None
    for j, k in enumerate(plan):
        k = int(k)
        path = os.path.join(out_dir, f"{j:05d}.png")
        if k == previous and paths:  # a held frame: the same picture again
            shutil.copyfile(paths[-1], path)
        else:
            scene.frame_set(start + k)
            scene.render.stamp_note_text = f"{caption}  |  iteration {k} / {last}"
            scene.render.filepath = path
            try:
                bpy.ops.render.render(write_still=True, scene=scene.name)
            except RuntimeError:
                if used == "CYCLES":
                    raise
                used = "CYCLES"  # Workbench needs OpenGL/EGL; Cycles on the CPU works everywhere
                _configure(scene, used, samples)
                bpy.ops.render.render(write_still=True, scene=scene.name)
        paths.append(path)
        previous = k
        if progress is not None:
            progress(j + 1)
        for listener in list(progress_listeners):
            listener(j + 1, len(plan))
    return paths, used


class FFMG_OT_render_video(bpy.types.Operator, ExportHelper):
    """Render the active foil's contraction to an H.264 MP4: the cloud as spheres, the foil translucent, framed by
    a camera of its own (or the one named), with a caption and an iteration counter; the scene is left as it was"""

    bl_idname = "ffmg.render_video"
    bl_label = "Render Video"
    bl_options = {"REGISTER"}

    filename_ext = ".mp4"
    filter_glob: StringProperty(default="*.mp4", options={"HIDDEN"})
    engine: EnumProperty(
        name="Engine",
        items=(
            ("WORKBENCH", "Workbench", "Fast, flat shading (needs OpenGL/EGL)"),
            ("CYCLES", "Cycles (CPU)", "Path traced on the CPU; works everywhere, slower"),
        ),
        default="WORKBENCH",
    )
    timing: EnumProperty(
        name="Timing",
        items=(
            ("MOTION", "Where It Moves", "Frames spread over the foil's volume change, ending when it stops moving"),
            ("ITERATION", "Every Iteration", "One frame per keyed iteration"),
        ),
        default="MOTION",
    )
    seconds: FloatProperty(
        name="Seconds", default=6.0, min=0.5, soft_max=60.0, description="Length of the contraction (Where It Moves)"
    )
    camera: StringProperty(
        name="Camera", default="", description="A camera object to film with, as it is; empty: one of its own"
    )
    caption: StringProperty(
        name="Caption", default="", description="Text burnt into every frame; empty: what the video shows"
    )
    frames_dir: StringProperty(
        name="Keep Frames",
        subtype="DIR_PATH",
        default="",
        description="Also keep the video's frames as PNG files in this folder; empty keeps none",
    )
    samples: IntProperty(name="Cycles Samples", default=8, min=1, soft_max=128)
    resolution_x: IntProperty(name="Width", default=0, min=0, soft_max=3840, description="0: the scene's")
    resolution_y: IntProperty(name="Height", default=0, min=0, soft_max=2160, description="0: the scene's")
    fps: IntProperty(name="FPS", default=0, min=0, max=240, description="Frames per second; 0: the scene's")
    point_radius: FloatProperty(
        name="Point Radius", default=0.0, min=0.0, subtype="DISTANCE", description="0: from the cloud's spacing"
    )

    def execute(self, context):
        scene = context.scene
        foil = context.active_object
        record = FoilRecord.load(foil) if is_foil(foil) else None
        if record is None:
            self.report({"ERROR"}, "Select a foil made by FFMG (run the foil first) to render its iterations")
            return {"CANCELLED"}
        path = bpy.path.abspath(self.filepath) if self.filepath else ""
        if not path or path.endswith(os.sep) or os.path.isdir(path):
            self.report({"ERROR"}, "Give a file path for the video (an .mp4)")
            return {"CANCELLED"}
        user_camera = None
        if self.camera:
            user_camera = bpy.data.objects.get(self.camera)
            if user_camera is None or user_camera.type != "CAMERA":
                self.report({"ERROR"}, f"There is no camera object named '{self.camera}'")
                return {"CANCELLED"}
        os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
        t0 = time.perf_counter()
        state = self._state = SceneState(scene)
        helpers = Helpers(scene)
        tmp = tempfile.mkdtemp(prefix="ffmg-video-")
        wm = context.window_manager
        try:
            plan, size, fps, used = self._render(context, scene, foil, record, user_camera, helpers, tmp, path, wm)
        except RuntimeError as err:
            self.report({"ERROR"}, f"Rendering failed: {err}")
            return {"CANCELLED"}
        finally:
            wm.progress_end()
            state.restore()
            helpers.remove()
            shutil.rmtree(tmp, ignore_errors=True)
        if not os.path.exists(path):
            self.report({"ERROR"}, f"The renderer wrote no video at {path}")
            return {"CANCELLED"}
        engine = "Workbench" if used == "WORKBENCH" else "Cycles (CPU)"
        self.report(
            {"INFO"},
            f"Rendered iterations 0–{int(plan.max())} as {len(plan)} frames ({engine}, {size[0]}×{size[1]}, "
            f"{fps} fps) in {time.perf_counter() - t0:.1f} s to {path}; the scene is as it was",
        )
        return {"FINISHED"}

    def _render(self, context, scene, foil, record, user_camera, helpers, tmp, path, wm):
        r = scene.render
        if self.resolution_x:
            r.resolution_x = self.resolution_x
        if self.resolution_y:
            r.resolution_y = self.resolution_y
        if self.fps:
            r.fps, r.fps_base = self.fps, 1.0
        # Blender renders movies of at least 16×16 pixels, and H.264 in yuv420p needs even sizes
        size = tuple(max(getattr(r, a), 16) for a in ("resolution_x", "resolution_y"))
        size = tuple(s + s % 2 for s in size)
        r.resolution_x, r.resolution_y = size
        r.resolution_percentage = 100
        fps = max(1, round(r.fps / r.fps_base))
        # What renders: the foil and the cloud's spheres, nothing else of the user's.
        for obj in scene.objects:
            obj.hide_render = obj is not foil
        hull = frames.iteration_positions(foil, 0).astype(np.float64)
        m = np.array(foil.matrix_world)
        pts = [hull @ m[:3, :3].T + m[:3, 3]]
        cloud = foil.get(CLOUD_KEY)
        cloud_pts = np.zeros((0, 3))
        if isinstance(cloud, bpy.types.Object) and cloud.type == "MESH":
            cloud_pts = world_vertices(cloud)
        if len(cloud_pts) == 0:
            cloud_pts = np.asarray(record.cloud, dtype=float)
        if len(cloud_pts):
            pts.append(cloud_pts)
            if isinstance(cloud, bpy.types.Object) and cloud.type == "MESH":
                helpers.cloud_spheres(cloud, self.point_radius or point_radius(cloud_pts))
        if not foil.data.materials:
            foil.data.materials.append(foil_material())
        for mat in foil.data.materials:  # a little more opaque than in the viewport, so the blue reads
            if mat is not None and mat.diffuse_color[3] < FILM_ALPHA:
                self._state.save_color(mat)
                mat.diffuse_color[3] = FILM_ALPHA
        top = 2.6 * _stamp_size(size[1]) / size[1]  # two lines of caption across the top
        view = view_frame(np.concatenate(pts), cloud_pts if len(cloud_pts) else None, size[0] / size[1], top=top)
        if user_camera is not None:
            scene.camera = user_camera
        else:
            scene.camera = helpers.camera(view.matrix, view.ortho_scale, view.depth)
        if self.engine == "CYCLES":
            helpers.sun(view.matrix[:3, 2])
        scene.world = helpers.world()
        # The frames: iteration k of the foil shows at frame_start + k.
        k_last = frames.frame_count(foil) - 1
        scene.frame_start = record.frame_start
        volume = np.asarray(record.history.get("volume", ()), dtype=float)[: k_last + 1]
        if self.timing == "MOTION" and len(volume) == k_last + 1:
            plan = frame_plan(volume, round(self.seconds * fps), hold=fps)
        else:
            plan = np.arange(k_last + 1)
        caption = self.caption or _caption(view.width, len(cloud_pts))
        _stamp(r, caption)
        wm.progress_begin(0, len(plan))
        pngs, used = render_frames(scene, foil, plan, caption, tmp, self.engine, self.samples, wm.progress_update)
        encode(pngs, path, fps, size)
        if self.frames_dir:
            keep = bpy.path.abspath(self.frames_dir)
            os.makedirs(keep, exist_ok=True)
            for png in pngs:
                shutil.copyfile(png, os.path.join(keep, os.path.basename(png)))
        return plan, size, fps, used


def _caption(width: float, points: int) -> str:
    return f"FFMG: the foil (blue) contracts onto {points:,} points (orange), {width:.2g} units long"


_classes = (FFMG_OT_render_video,)
register, unregister = bpy.utils.register_classes_factory(_classes)
