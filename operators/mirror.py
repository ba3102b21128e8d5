"""``ffmg.add_mirror``: a mirror mesh on its exact surface, remembering that surface."""

from __future__ import annotations

import bpy
import numpy as np
from bpy_extras.object_utils import AddObjectHelper, object_data_add

from ..blender_io import mesh_from_arrays, set_smooth
from ..ffmg_addon.mirrors import SHAPES, MirrorError, MirrorSurface, mirror_mesh
from . import props
from .props import SurfaceMixin

MIRROR_KEY = "ffmg_mirror"


def mirror_surface_of(obj) -> MirrorSurface | None:
    """The exact surface stored on an object made by add_mirror, or None."""
    data = obj.get(MIRROR_KEY) if obj is not None else None
    if data is None:
        return None
    return MirrorSurface.from_dict(data.to_dict() if hasattr(data, "to_dict") else dict(data))


def _loop_normals(verts, faces, vertex_normals, n_front):
    """Per-corner normals: the exact surface normal on front and back, flat on the rim wall."""
    normals = vertex_normals[faces]  # F×3×3
    wall = (faces >= n_front).any(1) & (faces < n_front).any(1)
    if wall.any():
        a, b, c = (verts[faces[wall, i]] for i in range(3))
        n = np.cross(b - a, c - a)
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        normals[wall] = n[:, None, :]
    return normals.reshape(-1, 3)


class FFMG_OT_add_mirror(SurfaceMixin, AddObjectHelper, bpy.types.Operator):
    """Add a mirror whose vertices lie on its exact surface (vertex at the origin, optical axis +Z, concave side +Z)"""

    bl_idname = "ffmg.add_mirror"
    bl_label = "Add Mirror"
    bl_options = {"REGISTER", "UNDO"}

    shape: props.shape(SHAPES, "Surface of the mirror")
    radius_of_curvature: props.radius_of_curvature(
        "Vertex radius of curvature R; the paraxial focus is at R/2 from the vertex", soft_min=0.01
    )
    aperture: props.aperture(
        "Diameter D of the mirror's rim (the trough's width); must be below 2R for a sphere", soft_min=0.01
    )
    conic_constant: props.conic_constant(
        "Conic constant k: 0 sphere, −1 paraboloid, below −1 hyperboloid, between −1 and 0 prolate ellipsoid, "
        "above 0 oblate ellipsoid"
    )
    length: props.distance(
        "Length", "Length of the cylindrical trough along Y; 0 makes it as long as it is wide", soft_max=100.0
    )
    resolution: props.resolution(
        "Rings of vertices from the centre to the rim (the trough: cells across half its width)",
        min=1,
        max=1000,
        soft_max=256,
    )
    thickness: props.distance(
        "Thickness",
        "Thickness of the mirror's substrate: 0 makes a single reflective sheet, more closes it with a back face "
        "and a rim",
        soft_max=1.0,
    )

    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.prop(self, "shape")
        layout.prop(self, "radius_of_curvature")
        layout.prop(self, "aperture")
        if self.shape == "CONIC":
            layout.prop(self, "conic_constant")
        if self.shape == "CYLINDRICAL":
            layout.prop(self, "length")
        layout.prop(self, "resolution")
        layout.prop(self, "thickness")
        layout.separator()
        layout.prop(self, "align")
        layout.prop(self, "location")
        layout.prop(self, "rotation")

    def execute(self, context):
        surface = self.surface()
        try:
            verts, faces, normals = mirror_mesh(surface, self.resolution, self.thickness)
        except MirrorError as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        name = f"{self.shape.title()} Mirror"
        mesh = mesh_from_arrays(name, verts, faces)
        set_smooth(mesh, True)
        n_front = len(verts) // 2 if self.thickness > 0 else len(verts)
        mesh.normals_split_custom_set(_loop_normals(verts, faces, normals, n_front))
        obj = object_data_add(context, mesh, operator=self)
        obj[MIRROR_KEY] = surface.to_dict()
        obj[MIRROR_KEY]["thickness"] = float(self.thickness)
        obj[MIRROR_KEY]["resolution"] = int(self.resolution)
        return {"FINISHED"}


_classes = (FFMG_OT_add_mirror,)
register, unregister = bpy.utils.register_classes_factory(_classes)
