"""``ffmg.validate_foil``: the paper's Step 5 on the current frame.

Enclosure of the foil's cloud (winding numbers), closure and self-intersections, and the mean
curvature as a colour attribute ``ffmg_curvature`` (red concave, blue convex, white flat) so
the viewport shows where the foil follows the cloud into cavities. The results are stored on
the foil and reported.
"""

from __future__ import annotations

import bpy
import numpy as np

from ..blender_io import frame_selected, triangles_of, world_vertices
from ..ffmg_addon.geometry import mean_gaussian_curvature, validate_surface
from . import iterations
from .store import CLOUD_KEY, FoilRecord

CURVATURE_ATTRIBUTE = "ffmg_curvature"
FLOAT32_TOL = 1e-6  # relative to the largest coordinate: about eight float32 ulps


def cloud_points(foil) -> np.ndarray | None:
    """The foil's cloud in world space: its cloud object's vertices now, else the stored cloud."""
    cloud = foil.get(CLOUD_KEY)
    if isinstance(cloud, bpy.types.Object) and cloud.type == "MESH" and len(cloud.data.vertices):
        return world_vertices(cloud)
    record = FoilRecord.load(foil)
    return record.cloud if record is not None else None


def curvature_colors(h: np.ndarray) -> np.ndarray:
    """RGBA per vertex from mean curvature H: red where concave (H < 0), blue where convex."""
    scale = np.percentile(np.abs(h), 95) if len(h) else 1.0
    t = np.clip(h / scale, -1.0, 1.0) if scale > 0 else np.zeros_like(h)
    rgba = np.ones((len(h), 4), dtype=np.float32)
    concave, convex = np.clip(-t, 0, 1), np.clip(t, 0, 1)
    rgba[:, 0] = 1.0 - convex
    rgba[:, 1] = 1.0 - np.maximum(concave, convex)
    rgba[:, 2] = 1.0 - concave
    return rgba


def write_curvature(mesh, h: np.ndarray) -> None:
    attr = mesh.color_attributes.get(CURVATURE_ATTRIBUTE)
    if attr is not None and (attr.domain != "POINT" or attr.data_type != "FLOAT_COLOR"):
        mesh.color_attributes.remove(attr)
        attr = None
    if attr is None:
        attr = mesh.color_attributes.new(CURVATURE_ATTRIBUTE, "FLOAT_COLOR", "POINT")
    attr.data.foreach_set("color", curvature_colors(h).ravel())
    mesh.color_attributes.active_color = attr
    mesh.update()


def _shown_mesh(context, foil):
    """The mesh the foil shows at the current frame: the shape-keyed foil's own (the frame's
    shape on its one topology), a tension foil's iteration of that frame (``iterations``)."""
    if not iterations.is_remeshed(foil):
        return foil.data
    record = FoilRecord.load(foil)
    n = iterations.count(foil)
    k = min(max(context.scene.frame_current - record.frame_start, 0), n - 1)
    return iterations.objects(foil)[k].data


def validate(context, foil) -> dict:
    depsgraph = context.evaluated_depsgraph_get()
    vertices = world_vertices(foil, depsgraph)
    shown = _shown_mesh(context, foil)
    faces = triangles_of(shown)
    points = cloud_points(foil)
    if points is None or len(points) == 0:
        raise ValueError(f"'{foil.name}' remembers no cloud: set its '{CLOUD_KEY}' property to the cloud object")
    # Blender stores float32 coordinates: points the foil snapped onto are its vertices up to
    # float32 rounding, so "on the surface" means within a few float32 ulps of the coordinates.
    scale = float(np.abs(np.concatenate([vertices, points])).max())
    rep = validate_surface(vertices, faces, points, on_surface_tol=FLOAT32_TOL * max(scale, 1e-30))
    h, _ = mean_gaussian_curvature(vertices, faces)
    # on the frame's mesh: a tension foil's iteration mesh carries it through Realize Instances
    # into what the viewport draws; its last iteration is also the foil's own mesh
    write_curvature(shown, h)
    if shown is not foil.data and len(foil.data.vertices) == len(h) and shown == iterations.objects(foil)[-1].data:
        write_curvature(foil.data, h)
    rep["concave_fraction"] = float((h < 0).mean()) if len(h) else 0.0
    rep["frame"] = context.scene.frame_current
    foil["ffmg_enclosed_fraction"] = rep["enclosed_fraction"]
    foil["ffmg_self_intersections"] = rep["self_intersections"]
    foil["ffmg_closed_manifold"] = rep["closed_manifold"]
    foil["ffmg_concave_fraction"] = rep["concave_fraction"]
    foil["ffmg_validated_frame"] = rep["frame"]
    return rep


class FFMG_OT_validate_foil(bpy.types.Operator):
    """Check the active foil on the current frame: enclosure of its cloud, closure, self-intersections, and
    curvature as a colour attribute (red: concave)"""

    bl_idname = "ffmg.validate_foil"
    bl_label = "Validate Foil"
    bl_options = {"REGISTER", "UNDO"}

    def execute(self, context):
        foil = context.active_object
        if foil is None or foil.type != "MESH" or len(foil.data.polygons) == 0:
            self.report({"ERROR"}, "Select a foil (a mesh with faces) to validate")
            return {"CANCELLED"}
        try:
            rep = validate(context, foil)
        except ValueError as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        space = getattr(context, "space_data", None)
        if space is not None and space.type == "VIEW_3D" and space.shading.type == "SOLID":
            space.shading.color_type = "VERTEX"
        frame_selected(context)  # the colours show only when the foil is more than a speck
        level = {"INFO"} if rep["enclosed_fraction"] == 1.0 and rep["self_intersections"] == 0 else {"WARNING"}
        self.report(
            level,
            f"Frame {rep['frame']}: {100 * rep['enclosed_fraction']:.2f}% of the points enclosed "
            f"({rep['n_outside']} outside), {rep['self_intersections']} self-intersections, "
            f"{'closed' if rep['closed_manifold'] else 'NOT closed'}, {100 * rep['concave_fraction']:.1f}% concave",
        )
        return {"FINISHED"}


_classes = (FFMG_OT_validate_foil,)
register, unregister = bpy.utils.register_classes_factory(_classes)
