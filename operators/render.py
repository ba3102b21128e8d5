"""``ffmg.render_video``: the foil's keyed iterations as an H.264 MP4.

The scene gets what a watchable video needs, each made only if missing: a camera framing the
cloud and the foil (the refined hull, frame 0, is the largest foil), a sun light, a world. The
cloud is shown as small spheres (a geometry-nodes "instance on points" modifier on the cloud
object, radius from its point spacing), the foil semi-transparent with its wireframe (a linked
duplicate of the foil mesh with a Wireframe modifier, so it follows the shape keys). Workbench
by default; Cycles on the CPU with few samples as an option, and as the fallback when a
Workbench render fails. Works from ``blender -b`` and in the bpy module.
"""

from __future__ import annotations

import math
import os
import time

import bpy
import numpy as np
from bpy.props import EnumProperty, FloatProperty, IntProperty, StringProperty
from bpy_extras.io_utils import ExportHelper
from mathutils import Vector
from scipy.spatial import cKDTree

from . import compat, frames
from .foil_run import foil_material
from .mesh_io import world_vertices
from .store import CLOUD_KEY, FoilRecord, is_foil

POINTS_MODIFIER = "FFMG Points"
WIRE_KEY = "ffmg_wire"
CLOUD_COLOR = (0.95, 0.45, 0.1, 1.0)
WIRE_COLOR = (0.05, 0.1, 0.25, 1.0)


def _material(name, color):
    mat = bpy.data.materials.get(name)
    if mat is None:
        mat = bpy.data.materials.new(name)
        mat.diffuse_color = color
        compat.use_nodes(mat)
        bsdf = mat.node_tree.nodes.get("Principled BSDF")
        if bsdf is not None:
            bsdf.inputs["Base Color"].default_value = color
    return mat


def point_radius(points: np.ndarray) -> float:
    """A sphere radius for showing the cloud: a third of the median nearest-neighbour spacing."""
    if len(points) < 2:
        return 0.01
    d, _ = cKDTree(points).query(points, k=2)
    spacing = float(np.median(d[:, 1]))
    if spacing <= 0:
        spacing = 0.01 * float(np.linalg.norm(points.max(0) - points.min(0)))
    return max(spacing / 3.0, 1e-6)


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
    mat.inputs["Material"].default_value = _material("FFMG Cloud", CLOUD_COLOR)
    links.new(gin.outputs[0], inst.inputs["Points"])
    links.new(ico.outputs["Mesh"], mat.inputs["Geometry"])
    links.new(mat.outputs["Geometry"], inst.inputs["Instance"])
    links.new(inst.outputs["Instances"], gout.inputs[0])
    return group


def show_cloud_as_spheres(cloud, radius: float) -> None:
    mod = cloud.modifiers.get(POINTS_MODIFIER)
    if mod is None:
        mod = cloud.modifiers.new(POINTS_MODIFIER, "NODES")
        mod.node_group = _points_node_group(radius)
    cloud.hide_render = False


def wire_object(context, foil, thickness: float):
    wire = foil.get(WIRE_KEY)
    # a wire made for another mesh belongs to another foil (this one was duplicated): make a new one
    if not isinstance(wire, bpy.types.Object) or wire.name not in context.scene.objects or wire.data != foil.data:
        wire = bpy.data.objects.new(f"{foil.name} Wire", foil.data)
        for collection in foil.users_collection:
            collection.objects.link(wire)
        wire.matrix_world = foil.matrix_world
        mod = wire.modifiers.new("Wireframe", "WIREFRAME")
        mod.use_even_offset = False
        foil[WIRE_KEY] = wire
    mod = wire.modifiers.get("Wireframe")
    if mod is not None:
        mod.thickness = thickness
    if wire.material_slots:
        wire.material_slots[0].link = "OBJECT"
        wire.material_slots[0].material = _material("FFMG Foil Wire", WIRE_COLOR)
    wire.hide_select = True
    return wire


def ensure_camera(context, centre: Vector, radius: float):
    scene = context.scene
    if scene.camera is not None:
        return scene.camera, False
    data = bpy.data.cameras.new("FFMG Camera")
    cam = bpy.data.objects.new("FFMG Camera", data)
    scene.collection.objects.link(cam)
    direction = Vector((1.0, -1.2, 0.8)).normalized()
    half_fov = 0.5 * min(data.angle_x, data.angle_y) if hasattr(data, "angle_x") else 0.5 * data.angle
    distance = 1.15 * radius / math.sin(half_fov)
    cam.location = centre + direction * distance
    cam.rotation_euler = (-direction).to_track_quat("-Z", "Y").to_euler()
    data.clip_start = max(distance - 2 * radius, 1e-3) * 0.1
    data.clip_end = distance + 4 * radius
    scene.camera = cam
    return cam, True


def ensure_light(context, centre: Vector):
    scene = context.scene
    if any(o.type == "LIGHT" for o in scene.objects):
        return None
    data = bpy.data.lights.new("FFMG Light", "SUN")
    data.energy = 3.0
    light = bpy.data.objects.new("FFMG Light", data)
    scene.collection.objects.link(light)
    light.location = centre + Vector((1.0, -1.0, 3.0))
    light.rotation_euler = (math.radians(40), math.radians(10), math.radians(30))
    if scene.world is None:
        scene.world = bpy.data.worlds.new("FFMG World")
        scene.world.color = (0.8, 0.8, 0.82)
    return light


def _configure(scene, engine: str, samples: int):
    if engine == "CYCLES":
        scene.render.engine = "CYCLES"
        scene.cycles.device = "CPU"
        scene.cycles.samples = samples
        if hasattr(scene.cycles, "use_denoising"):
            scene.cycles.use_denoising = False
        scene.render.film_transparent = False
    else:
        scene.render.engine = "BLENDER_WORKBENCH"
        shading = scene.display.shading
        shading.light = "STUDIO"
        shading.color_type = "MATERIAL"
        shading.show_xray = False
        shading.show_backface_culling = False


def render_animation(scene, filepath: str, engine: str, samples: int, progress=None) -> str:
    """Render scene.frame_start..frame_end to filepath (an MP4). Returns the engine that rendered."""
    compat.use_video_output(scene.render)
    scene.render.ffmpeg.constant_rate_factor = "HIGH"
    scene.render.use_file_extension = False
    scene.render.filepath = filepath
    done = []

    def on_frame(scene_, *_):
        done.append(scene_.frame_current)
        if progress is not None:
            progress(len(done))

    bpy.app.handlers.render_post.append(on_frame)
    try:
        for attempt in (engine, "CYCLES"):
            _configure(scene, attempt, samples)
            done.clear()
            try:
                bpy.ops.render.render(animation=True, scene=scene.name)
                return attempt
            except RuntimeError:
                if attempt == "CYCLES":
                    raise
    finally:
        bpy.app.handlers.render_post.remove(on_frame)
    return engine


class FFMG_OT_render_video(bpy.types.Operator, ExportHelper):
    """Render the active foil's iterations (the keyed frame range) to an H.264 MP4, with the cloud as spheres and
    the foil semi-transparent with its wireframe; adds a camera and a light if the scene has none"""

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
        if not os.path.isdir(os.path.dirname(path) or "."):
            os.makedirs(os.path.dirname(path), exist_ok=True)
        if self.resolution_x:
            scene.render.resolution_x = self.resolution_x
        if self.resolution_y:
            scene.render.resolution_y = self.resolution_y
        if self.fps:
            scene.render.fps = self.fps
            scene.render.fps_base = 1.0
        # Blender renders movies of at least 16×16 pixels, and H.264 in yuv420p needs even sizes
        for axis in ("resolution_x", "resolution_y"):
            size = max(getattr(scene.render, axis), 16)
            setattr(scene.render, axis, size + size % 2)
        scene.render.resolution_percentage = 100
        # framing: the hull (frame 0) contains every later foil; add the cloud
        hull = frames.iteration_positions(foil, 0).astype(np.float64)
        m = np.array(foil.matrix_world)
        pts = [hull @ m[:3, :3].T + m[:3, 3]]
        cloud = foil.get(CLOUD_KEY)
        if isinstance(cloud, bpy.types.Object) and cloud.type == "MESH":
            cpts = world_vertices(cloud)
            if len(cpts):
                pts.append(cpts)
                show_cloud_as_spheres(cloud, self.point_radius or point_radius(cpts))
        allp = np.concatenate(pts)
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        centre = Vector(0.5 * (lo + hi))
        radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-6)
        ensure_camera(context, centre, radius)
        ensure_light(context, centre)
        if not foil.data.materials:
            foil.data.materials.append(foil_material())
        wire_object(context, foil, thickness=0.004 * radius)
        k = frames.frame_count(foil) - 1
        scene.frame_start, scene.frame_end = record.frame_start, record.frame_start + k
        current = scene.frame_current
        wm = context.window_manager
        total = k + 1
        wm.progress_begin(0, total)
        t0 = time.perf_counter()

        def progress(n):
            wm.progress_update(n)
            print(f"FFMG render: frame {n}/{total}", flush=True)

        try:
            used = render_animation(scene, path, self.engine, self.samples, progress)
        except RuntimeError as err:
            self.report({"ERROR"}, f"Rendering failed: {err}")
            return {"CANCELLED"}
        finally:
            wm.progress_end()
            scene.frame_set(current)
        if not os.path.exists(path):
            self.report({"ERROR"}, f"The renderer wrote no video at {path}")
            return {"CANCELLED"}
        engine = "Workbench" if used == "WORKBENCH" else "Cycles (CPU)"
        self.report(
            {"INFO"},
            f"Rendered {total} frames ({engine}, {scene.render.resolution_x}×{scene.render.resolution_y}, "
            f"{scene.render.fps} fps) in {time.perf_counter() - t0:.1f} s to {path}",
        )
        return {"FINISHED"}


_classes = (FFMG_OT_render_video,)
register, unregister = bpy.utils.register_classes_factory(_classes)
