"""``ffmg.add_segmented_mirror``: a mirror of rings or hexagonal tiles, or an array of small mirrors.

The mesh carries a FACE attribute ``segment`` (INT) that ``ffmg.cast_rays`` copies into
each ray's record; it is traced as a mesh, with the exact normals of its parent surface
(rotated with each tilted segment) as custom normals.
"""

from __future__ import annotations

import bpy
import numpy as np
from bpy.props import EnumProperty, FloatProperty, IntProperty
from bpy_extras.object_utils import AddObjectHelper, object_data_add

from ..blender_io import mesh_from_arrays, set_smooth
from ..ffmg_addon.mirrors import SHAPES, MirrorError
from ..ffmg_addon.optics.errors import OpticsError
from ..ffmg_addon.optics.segments import LAYOUTS, mirror_array, segmented_mirror
from . import props
from .props import SurfaceMixin

SEGMENT_LAYOUTS = LAYOUTS + (("ARRAY", "Array", "A grid of small mirrors aimed at a common focus"),)


class FFMG_OT_add_segmented_mirror(SurfaceMixin, AddObjectHelper, bpy.types.Operator):
    """Add a segmented mirror (rings or hexagonal tiles of a parent surface, optionally tilted and displaced) or an array of small mirrors; each face records its segment"""  # noqa: E501

    bl_idname = "ffmg.add_segmented_mirror"
    bl_label = "Add Segmented Mirror"
    bl_options = {"REGISTER", "UNDO"}

    layout: EnumProperty(name="Layout", items=SEGMENT_LAYOUTS, default="RINGS", description="How the mirror is cut")
    shape: props.shape(
        [s for s in SHAPES if s[0] != "CYLINDRICAL"], "Parent surface of the segments (of each array mirror)"
    )
    radius_of_curvature: props.radius_of_curvature("Vertex radius of curvature R of the parent surface")
    aperture: props.aperture("Diameter of the parent mirror (of each array mirror)")
    conic_constant: props.conic_constant("Conic constant k of a CONIC parent")
    rings: IntProperty(name="Rings", default=3, min=1, max=100, description="Concentric rings (Rings layout)")
    tile: props.distance(
        "Tile Size", "Hexagon size across flats; 0 makes it a fifth of the aperture (Hexagonal layout)"
    )
    gap: props.distance("Gap", "Width of the gaps between segments", soft_max=0.1)
    tilt: FloatProperty(
        name="Tilt",
        default=0.0,
        min=0.0,
        max=45.0,
        soft_max=5.0,
        description="RMS tilt of each segment about its centre (degrees, random, seeded)",
    )
    piston: props.distance("Piston", "Largest random displacement of each segment along the axis", soft_max=0.1)
    seed: IntProperty(name="Seed", default=0, min=0, description="Seed of the random tilts and pistons")
    count_x: IntProperty(name="Mirrors X", default=3, min=1, max=50, description="Array mirrors along X")
    count_y: IntProperty(name="Mirrors Y", default=3, min=1, max=50, description="Array mirrors along Y")
    spacing: props.distance(
        "Spacing", "Distance between array mirrors; 0 leaves a tenth of an aperture between", soft_max=100.0
    )
    focus_height: props.distance(
        "Focus Height", "Height of the array's common focus above its centre; 0 uses R/2", soft_max=100.0
    )
    resolution: props.resolution(
        "Rings of vertices from centre to rim of the parent (of each array mirror)", min=2, max=400, soft_max=128
    )

    def execute(self, context):
        surface = self.surface()
        try:
            if self.layout == "ARRAY":
                focus = (0.0, 0.0, self.focus_height or surface.paraxial_focus)
                v, f, n, seg = mirror_array(surface, self.count_x, self.count_y, self.spacing, focus, self.resolution)
            else:
                v, f, n, seg = segmented_mirror(
                    surface,
                    self.layout,
                    self.rings,
                    self.tile,
                    self.gap,
                    self.tilt,
                    self.piston,
                    self.seed,
                    self.resolution,
                )
        except (MirrorError, OpticsError) as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        name = "Mirror Array" if self.layout == "ARRAY" else "Segmented Mirror"
        mesh = mesh_from_arrays(name, v, f)
        attr = mesh.attributes.new("segment", "INT", "FACE")
        attr.data.foreach_set("value", seg.astype(np.int32))
        set_smooth(mesh, True)
        mesh.normals_split_custom_set(n[f].reshape(-1, 3))
        obj = object_data_add(context, mesh, operator=self)
        obj["ffmg_segments"] = int(seg.max()) + 1
        return {"FINISHED"}


_classes = (FFMG_OT_add_segmented_mirror,)
register, unregister = bpy.utils.register_classes_factory(_classes)
