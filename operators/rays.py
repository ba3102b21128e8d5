"""``ffmg.cast_rays``: trace the active mirror, record every ray, and leave the focal body active.

Mirrors made by ``ffmg.add_mirror`` (exact surface stored on the object, no modifiers,
a similarity transform) are traced on their exact surface. Any other mesh is traced on
its evaluated world-space triangles, with normals interpolated from its corner normals,
by Blender's BVHTree or by the core's numpy tracer (``scene.ffmg.mesh_tracer``).
Everything is computed before anything is written, so a refusal leaves no trace.
"""

from __future__ import annotations

import itertools
import json
import os

import bpy
import numpy as np
from bpy.props import EnumProperty, StringProperty

from ..blender_io import (
    JoinedGeometry,
    MirrorGeometry,
    frame_selected,
    link_new_object,
    make_active,
    mesh_from_arrays,
    point_cloud_mesh,
    vertices_of,
)
from ..ffmg_addon.mirrors import MirrorError
from ..ffmg_addon.optics.analytic import validation_summary
from ..ffmg_addon.optics.cast import MeshMirror, cast, trace_mirror
from ..ffmg_addon.optics.errors import OpticsError
from ..ffmg_addon.optics.mesh_trace import interpolated_normals
from ..ffmg_addon.optics.records import save_csv, save_npz
from ..ffmg_addon.optics.trace import similarity_scale, transform_points
from ..settings import extra_sources, ray_params
from .grid_image import GRID_OUTPUTS, density_atlas, new_grid_image
from .mirror import MIRROR_KEY, mirror_surface_of

FOCAL_BODY_KEY = "ffmg_focal_body_of"
SEGMENT_KEY = "ffmg_segment_of"  # on a segment: the name of the mirror it belongs to (its parent)
RAYS_KEY = "ffmg_rays_of"


# -- reading the mirror ---------------------------------------------------------------


class BVHIntersector:
    """trace.trace() intersector on Blender's BVHTree; hits refined in double on the hit triangle."""

    name = "mesh (BVHTree)"

    def __init__(self, geometry: MirrorGeometry):
        from mathutils.bvhtree import BVHTree

        g = geometry
        self.g = g
        self.bvh = BVHTree.FromPolygons(g.vertices.tolist(), g.faces.tolist(), all_triangles=True)
        ext = np.ptp(g.vertices, axis=0) if len(g.vertices) else np.zeros(3)
        self.eps = 1e-6 * float(np.linalg.norm(ext))
        v = g.vertices
        self.v0 = v[g.faces[:, 0]]
        n = np.cross(v[g.faces[:, 1]] - self.v0, v[g.faces[:, 2]] - self.v0)
        self.plane_n = n

    def __call__(self, o, d, on_surface, last):
        start = o + (self.eps * on_surface)[:, None] * d
        cast = self.bvh.ray_cast
        # A collimated beam shares one direction: skip converting it ray by ray.
        same = len(d) > 0 and bool(np.all(d == d[0]))
        dirs = itertools.repeat(tuple(d[0].tolist())) if same else d.tolist()
        found = [cast(a, b)[2] for a, b in zip(start.tolist(), dirs)]
        face = np.array([-1 if f is None else f for f in found], dtype=np.int64)
        got = face >= 0
        t = np.full(len(o), np.inf)
        fg = face[got]
        nrm = self.plane_n[fg]
        with np.errstate(divide="ignore", invalid="ignore"):
            t[got] = np.einsum("ij,ij->i", self.v0[fg] - o[got], nrm) / np.einsum("ij,ij->i", d[got], nrm)
        hit = o + np.where(got, t, 0.0)[:, None] * d
        n = np.full((len(o), 3), np.nan)
        seg = np.full(len(o), -1, dtype=np.int64)
        if got.any():
            n[got] = interpolated_normals(self.g.vertices, self.g.normals, self.g.faces, fg, hit[got])
            seg[got] = self.g.segment[fg]
        return t, hit, n, seg, face


def segment_children(mirror) -> list:
    """The mirror's segments: mesh children marked ``ffmg_segment_of`` with its name, in segment order."""
    kids = [c for c in mirror.children if c.type == "MESH" and c.get(SEGMENT_KEY) == mirror.name]
    return sorted(kids, key=lambda c: (int(c.get("ffmg_segment", 0)), c.name))


def is_exact_mirror(obj) -> bool:
    """True when the object can be traced on its stored exact surface.

    That needs the surface stored by add_mirror, no modifiers, a similarity transform and
    a mesh still on that surface (a mirror edited since is traced as the mesh it now is).
    """
    surface = mirror_surface_of(obj)
    if surface is None or len(obj.modifiers) or similarity_scale(np.array(obj.matrix_world)) is None:
        return False
    try:
        surface.validate()
    except MirrorError:
        return False
    v = vertices_of(obj.data)
    if len(v) == 0:
        return False
    thickness = float(obj[MIRROR_KEY].get("thickness", 0.0))
    R = surface.radius_of_curvature
    with np.errstate(invalid="ignore"):
        sag = surface.sag(v[:, 0], v[:, 1])
    tol = 1e-5 * (R + surface.aperture)
    on = (np.abs(v[:, 2] - sag) < tol) | (np.abs(v[:, 2] - (sag - thickness)) < tol)
    return bool(np.all(on & surface.inside_aperture(v[:, 0] * (1 - 1e-6), v[:, 1] * (1 - 1e-6))))


def mirror_of(context, obj, use_bvh: bool = True):
    """(the core's mirror, its matrix, an intersector or None) for the object: its exact surface
    when it can be traced on it, else its evaluated world-space triangles (BVHTree or numpy)."""
    if obj is None:
        raise OpticsError("No active object: select the mirror to trace")
    if obj.type != "MESH":
        raise OpticsError(f"'{obj.name}' is a {obj.type.lower()}, not a mesh: only meshes can be mirrors")
    matrix = np.array(obj.matrix_world)
    kids = segment_children(obj)
    if not kids and is_exact_mirror(obj):
        return mirror_surface_of(obj), matrix, None
    depsgraph = context.evaluated_depsgraph_get()
    geo = MirrorGeometry(obj, depsgraph)
    if kids:  # a mirror split into segments: its own faces (if any) and every segment's, as one mesh
        parts = [geo] + [MirrorGeometry(k, depsgraph) for k in kids]
        geo = JoinedGeometry(parts, [-1] + [int(k.get("ffmg_segment", i)) for i, k in enumerate(kids)], matrix)
    mesh = MeshMirror(
        geo.vertices, geo.faces, geo.normals, geo.segment, geo.local_vertices, geo.matrix, f"'{obj.name}'", geo.faceted
    )
    mesh.check()
    return mesh, matrix, BVHIntersector(geo) if use_bvh else None


def trace_object(context, obj, params, extra_sources=(), box=None, records_only=False):
    """The cast of a mirror object (CastResult), or with ``records_only`` its (RayRecords, path).
    Raises OpticsError with a message for the user."""
    mirror, matrix, intersector = mirror_of(context, obj, params.mesh_tracer != "NUMPY")
    try:
        if records_only:
            return trace_mirror(mirror, params, extra_sources, intersector, matrix)
        return cast(mirror, params, extra_sources, box, intersector, matrix)
    except MirrorError as err:
        raise OpticsError(f"'{obj.name}' stores an impossible mirror: {err}") from err


# -- writing Blender data ---------------------------------------------------------------


def ray_lines(records, count, reach):
    """Polylines origin → hits → beyond the last hit, for an even sample of the rays that hit."""
    valid = np.flatnonzero(records.valid)
    if count <= 0 or len(valid) == 0:
        return None, None
    pick = valid[np.unique(np.linspace(0, len(valid) - 1, min(count, len(valid))).astype(int))]
    verts, edges = [], []
    base = 0
    for b in range(1, records.path.shape[1] + 1):
        sel = pick[records.bounces[pick] == b]
        if len(sel) == 0:
            continue
        pts = [records.origin[sel]] + [records.path[sel, k] for k in range(b)]
        pts.append(records.hit[sel] + reach * records.direction[sel])
        block = np.stack(pts, axis=1)  # n × (b + 2) × 3
        n, m = block.shape[:2]
        idx = base + np.arange(n * m).reshape(n, m)
        edges.append(np.stack([idx[:, :-1].ravel(), idx[:, 1:].ravel()], axis=1))
        verts.append(block.reshape(-1, 3))
        base += n * m
    return np.concatenate(verts), np.concatenate(edges)


STAT_KEYS = (
    "rays",
    "hits",
    "hit_fraction",
    "cells_in_body",
    "density_floor",
    "max_density",
    "cell_size",
    "trace_seconds",
    "grid_seconds",
    "faceted_fraction",
    "grid_clipped",
)


def store_stats(target, stats):
    for key in STAT_KEYS:
        if key in stats:
            target[f"ffmg_{key}"] = stats[key]
    target["ffmg_grid_shape"] = list(stats.get("grid_shape", ()))
    target["ffmg_trace_path"] = stats.get("path", "")


def cast_notes(stats) -> list[str]:
    """What the user should know about a cast that went through: facets, a cut focal body."""
    notes = []
    faceted = stats.get("faceted_fraction", 0.0)
    if faceted > 0.5:
        notes.append("traced as flat facets: Shade Smooth to interpolate normals")
    elif faceted > 0:
        notes.append(f"{100 * faceted:.0f}% of the faces traced as flat facets: Shade Smooth to interpolate normals")
    if stats.get("grid_clipped"):
        notes.append("the grid's boundary still has cells at the floor (the focal body is cut there): raise the floor")
    return notes


class FFMG_OT_cast_rays(bpy.types.Operator):
    """Trace collimated light off the active mirror along its local −Z, count the rays through every cell of a grid around the focus, and make the focal-body point cloud"""  # noqa: E501

    bl_idname = "ffmg.cast_rays"
    bl_label = "Cast Rays"
    bl_options = {"REGISTER", "UNDO"}

    export_path: StringProperty(
        name="Export Rays",
        subtype="FILE_PATH",
        default="",
        description="Write the per-ray records (origin, hit, direction, valid, source, segment; world space) to "
        "this .npz file; empty writes nothing",
    )
    csv_path: StringProperty(
        name="Export CSV",
        subtype="FILE_PATH",
        default="",
        description="Also write the per-ray records as CSV (one row per ray); empty writes nothing",
    )
    summary_path: StringProperty(
        name="Summary JSON",
        subtype="FILE_PATH",
        default="",
        description="For exact mirrors, write the traced-versus-analytical comparison as JSON; empty writes nothing",
    )
    box_object: StringProperty(
        name="Grid Box",
        default="",
        description="Name of an object whose world bounding box is the density grid; empty fits the grid around "
        "where the reflected rays converge",
    )
    grid_output: EnumProperty(
        name="Keep Grid As",
        items=GRID_OUTPUTS,
        default="NONE",
        options={"SKIP_SAVE"},
        description="Also keep the whole density grid to look at: Image packs a float image into the .blend, the "
        "grid's z slices side by side (density ÷ the highest count); left unset, the scene's setting decides",
    )

    @classmethod
    def poll(cls, context):
        return context.mode == "OBJECT"

    def execute(self, context):
        scene = context.scene
        obj = context.active_object
        params = ray_params(scene)
        try:
            result = trace_object(context, obj, params, extra_sources(scene), self._box(context))
            records, path = result.records, result.path
            surface = mirror_surface_of(obj) if path == "analytic" else None
            summary = validation_summary(records, surface, np.array(obj.matrix_world)) if surface else None
            atlas = density_atlas(result.density.counts, params.max_memory_mb) if self._keep_image(scene) else None
            self._export(records, summary)
            image = (
                new_grid_image("Density", atlas, result.density.grid, result.stats["max_density"])
                if atlas is not None
                else None
            )
        except (OpticsError, OSError) as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}

        body = result.body
        name = f"{obj.name} Focal Body"
        mesh = point_cloud_mesh(name, body.centers, {"density": body.density, "layer": body.layer})
        cloud = link_new_object(context, name, mesh)
        cloud[FOCAL_BODY_KEY] = obj.name
        store_stats(cloud, result.stats)
        store_stats(obj, result.stats)
        cloud["ffmg_layer_thresholds"] = [float(x) for x in body.thresholds]
        if image is not None:  # the focal body owns it (an ID property is a user), named after it
            image.name = f"{cloud.name} Density"
            image["ffmg_focal_body"] = cloud.name
            cloud["ffmg_grid_image"] = image
        if summary is not None:
            text = json.dumps(summary)
            cloud["ffmg_validation"] = text
            obj["ffmg_validation"] = text
        grid = result.density.grid
        if params.keep_grid:
            counts = result.density.counts.ravel()
            nz = np.flatnonzero(counts)
            gname = f"{obj.name} Density Grid"
            gmesh = point_cloud_mesh(gname, grid.centers(nz), {"density": counts[nz]})
            attr = gmesh.attributes.new("path_length", "FLOAT", "POINT")
            attr.data.foreach_set("value", result.density.path_length.ravel()[nz].astype(np.float32))
            gobj = link_new_object(context, gname, gmesh)
            gobj["ffmg_density_grid_of"] = obj.name
            gobj["ffmg_grid_shape"] = list(grid.shape)
            gobj["ffmg_cell_size"] = float(grid.cell)
            gobj["ffmg_grid_lo"] = [float(x) for x in grid.lo]
            gobj.hide_set(True)
        # The drawn rays end just past the grid, so they show the light converging without a
        # thicket of lines far beyond the focal body.
        reach = 0.5 * float(np.linalg.norm(grid.hi - grid.lo)) + float(
            np.median(np.linalg.norm(records.hit[records.valid] - (grid.lo + grid.hi) / 2, axis=1))
        )
        verts, edges = ray_lines(records, params.draw_ray_count, reach)
        if verts is not None:
            rays_obj = link_new_object(
                context, f"{obj.name} Rays", mesh_from_arrays(f"{obj.name} Rays", verts, edges=edges)
            )
            rays_obj[RAYS_KEY] = obj.name
            rays_obj.hide_render = True
            rays_obj.hide_select = True  # a click in the viewport picks the focal body, not a ray
        make_active(context, cloud)
        frame_selected(context)  # in a window: the focal body fills the view, not a speck in it
        s = result.stats
        notes = cast_notes(s)
        self.report(
            {"WARNING"} if notes else {"INFO"},
            f"Traced {s['rays']:,} rays ({path}), {100 * s['hit_fraction']:.1f}% hit; "
            f"{s['cells_in_body']:,} cells at ≥ {s['density_floor']} rays" + "".join(f"; {n}" for n in notes),
        )
        return {"FINISHED"}

    def _keep_image(self, scene) -> bool:
        if self.properties.is_property_set("grid_output"):
            return self.grid_output == "IMAGE"
        return getattr(scene.ffmg, "grid_output", "NONE") == "IMAGE"

    def _box(self, context):
        if not self.box_object:
            return None
        box = bpy.data.objects.get(self.box_object)
        if box is None:
            raise OpticsError(f"There is no object named '{self.box_object}' to use as the grid box")
        corners = np.array([tuple(c) for c in box.bound_box], dtype=float)
        world = transform_points(np.array(box.matrix_world), corners)
        lo, hi = world.min(axis=0), world.max(axis=0)
        if np.any(hi - lo <= 0):
            raise OpticsError(f"The grid box '{box.name}' is flat: it needs a size on every axis")
        return lo, hi

    def _export(self, records, summary):
        for path, writer in ((self.export_path, save_npz), (self.csv_path, save_csv)):
            if path:
                full = bpy.path.abspath(path)
                os.makedirs(os.path.dirname(full) or ".", exist_ok=True)
                writer(full, records)
        if self.summary_path and summary is not None:
            full = bpy.path.abspath(self.summary_path)
            os.makedirs(os.path.dirname(full) or ".", exist_ok=True)
            with open(full, "w") as fh:
                json.dump(summary, fh, indent=2)


_classes = (FFMG_OT_cast_rays,)
register, unregister = bpy.utils.register_classes_factory(_classes)
