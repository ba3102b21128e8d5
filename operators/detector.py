"""The detector plane (the paper's "planar surface analogous to a CCD"): add, analyse, focus.

``ffmg.add_detector`` puts a plane across the active mirror's axis at its paraxial focus,
linked to that mirror; ``ffmg.analyze_spot`` traces the mirror and measures the spot on
the active detector; ``ffmg.optimize_focus`` moves the detector along its normal to the
exact RMS minimum. Both store ``ffmg_rms_radius`` and ``ffmg_spot_centroid`` on it.
"""

from __future__ import annotations

import os

import bpy
import numpy as np
from bpy.props import FloatProperty, IntProperty, StringProperty
from mathutils import Matrix, Vector

from ..blender_io import link_new_object, make_active, mesh_from_arrays, point_cloud_mesh
from ..ffmg_addon.optics.align import spot_stats
from ..ffmg_addon.optics.detector import (
    optimize_focus,
    paraxial_focus,
    save_through_focus_csv,
    spot,
    through_focus,
)
from ..ffmg_addon.optics.errors import OpticsError
from ..ffmg_addon.optics.spot_image import airy_radius, spot_diagram, through_focus_row, write_png
from ..ffmg_addon.optics.trace import transform_directions
from ..settings import extra_sources, ray_params
from . import props
from .props import ObjectModeOperator
from .rays import mirror_of, trace_object

DETECTOR_KEY = "ffmg_detector_of"
SPOT_KEY = "ffmg_spot_of"


def _axis_frame(obj):
    """The mirror's world matrix without scale (its local axes, unit length) as numpy."""
    m = np.array(obj.matrix_world, dtype=float)
    r = m[:3, :3] / np.linalg.norm(m[:3, :3], axis=0)
    out = np.eye(4)
    out[:3, :3] = r
    out[:3, 3] = m[:3, 3]
    return out


def _mirror_of(detector):
    if detector is None:
        raise OpticsError("No active object: select a detector made by Add Detector")
    name = detector.get(DETECTOR_KEY)
    if name is None:
        raise OpticsError(f"'{detector.name}' is not a detector: add one with Add Detector, with a mirror active")
    mirror = bpy.data.objects.get(name)
    if mirror is None:
        raise OpticsError(f"The mirror '{name}' of detector '{detector.name}' no longer exists")
    return mirror


def _source_mask(records, source):
    if source < 0:
        return None
    mask = records.source == source
    if not mask.any():
        raise OpticsError(f"There is no source {source}: 0 is the on-axis beam, 1… the off-axis sources")
    return mask


def _plane(detector):
    m = np.array(detector.matrix_world, dtype=float)
    point = m[:3, 3].copy()
    normal = transform_directions(np.linalg.inv(m).T, np.array([[0.0, 0.0, 1.0]]))[0]
    return point, normal


def _store_spot(context, detector, sp):
    detector["ffmg_rms_radius"] = float(sp.rms_radius)
    detector["ffmg_spot_centroid"] = [float(x) for x in sp.centroid]
    detector["ffmg_max_radius"] = float(sp.max_radius)
    detector["ffmg_spot_rays"] = int(sp.count)
    # The spot diagram: the hits on the plane as a point mesh, replacing the previous one.
    name = f"{detector.name} Spot"
    old = [o for o in bpy.data.objects if o.get(SPOT_KEY) == detector.name]
    mesh = point_cloud_mesh(name, sp.points)
    spot_obj = link_new_object(context, name, mesh)
    spot_obj[SPOT_KEY] = detector.name
    for o in old:
        data = o.data
        bpy.data.objects.remove(o)
        if data is not None and data.users == 0:
            bpy.data.meshes.remove(data)
    spot_obj.name = name
    return spot_obj


def keep_image(name: str, rgba) -> bpy.types.Image:
    """A packed Blender image of an RGBA uint8 picture (rows top to bottom, as PNG has them)."""
    h, w = rgba.shape[:2]
    image = bpy.data.images.new(name, w, h, alpha=True)
    try:
        # Blender's rows run bottom to top.
        image.pixels.foreach_set((rgba[::-1].astype(np.float32) / 255.0).ravel())
        image.pack()
    except (RuntimeError, ValueError, TypeError) as err:
        bpy.data.images.remove(image)
        raise OpticsError(f"Could not keep the spot diagram as an image: {err}") from err
    image.preview_ensure()  # the sidebar shows its preview
    return image


class FFMG_OT_add_detector(ObjectModeOperator, bpy.types.Operator):
    """Add a detector plane across the active mirror's axis at its paraxial focus, linked to that mirror"""

    bl_idname = "ffmg.add_detector"
    bl_label = "Add Detector"

    size: props.distance("Size", "Side of the square detector; 0 makes it half the mirror's aperture")

    def execute(self, context):
        mirror = context.active_object
        try:
            if mirror is None:
                raise OpticsError("No active object: select the mirror the detector belongs to")
            if mirror.type != "MESH":
                raise OpticsError(f"'{mirror.name}' is not a mesh, so it is not a mirror")
            if mirror.get(DETECTOR_KEY) is not None:
                raise OpticsError(f"'{mirror.name}' is a detector: select its mirror instead")
            surface_or_mesh, matrix, _ = mirror_of(context, mirror, use_bvh=False)
            focus, axis, size = paraxial_focus(surface_or_mesh, matrix)
        except OpticsError as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        side = self.size if self.size > 0 else max(size, 1e-6)
        h = side / 2
        verts = np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])
        mesh = mesh_from_arrays(f"{mirror.name} Detector", verts, faces=np.array([[0, 1, 2], [0, 2, 3]]))
        det = link_new_object(context, f"{mirror.name} Detector", mesh)
        frame = _axis_frame(mirror)
        frame[:3, 3] = focus
        det.matrix_world = Matrix(frame.tolist())
        det[DETECTOR_KEY] = mirror.name
        det["ffmg_paraxial_focus"] = [float(x) for x in focus]
        det["ffmg_axis"] = [float(x) for x in axis]
        det.display_type = "WIRE"
        det.hide_render = True
        make_active(context, det)
        return {"FINISHED"}


class _DetectorOperator(ObjectModeOperator):
    """Mixin: an operator on the active detector that traces the detector's mirror."""

    def trace_detector(self, context):
        """(detector, its mirror, the mirror's world-space ray records, plane point, plane normal)."""
        det = context.active_object
        mirror = _mirror_of(det)
        params = ray_params(context.scene)
        records, _ = trace_object(context, mirror, params, extra_sources(context.scene), records_only=True)
        point, normal = _plane(det)
        return det, mirror, records, point, normal

    def distance_to_mirror(self, mirror, point) -> float:
        return float(np.linalg.norm(point - np.array(mirror.matrix_world)[:3, 3]))

    def store_spot(self, context, det, sp, message):
        _store_spot(context, det, sp)
        make_active(context, det)
        self.report({"INFO"}, message)
        return {"FINISHED"}


class FFMG_OT_analyze_spot(_DetectorOperator, bpy.types.Operator):
    """Trace the detector's mirror and measure the spot on the active detector: RMS radius about the centroid, geometric radius, centroid; optionally a through-focus table"""  # noqa: E501

    bl_idname = "ffmg.analyze_spot"
    bl_label = "Analyze Spot"

    table_path: StringProperty(
        name="Focus Table CSV",
        subtype="FILE_PATH",
        default="",
        description="Write RMS and geometric radius against plane position along the normal to this CSV",
    )
    table_range: props.distance(
        "Range", "Half-width of the through-focus scan; 0 uses a tenth of the mirror-to-detector distance"
    )
    table_steps: IntProperty(name="Steps", default=41, min=2, max=10000, description="Planes in the scan")
    source: props.source("Measure")
    diagram_path: StringProperty(
        name="Spot Diagram PNG",
        subtype="FILE_PATH",
        default="",
        description="Also write the spot diagram to this PNG, and the through-focus row beside it (…_focus.png); "
        "the diagrams are kept as Blender images either way",
    )
    wavelength: FloatProperty(
        name="Wavelength (nm)",
        default=550.0,
        min=1.0,
        max=100_000.0,
        description="Wavelength of the Airy radius drawn for scale (1.22 λ N), with scene units as set in the "
        "scene's Unit Scale (1 = metres)",
    )

    def execute(self, context):
        try:
            det, mirror, records, point, normal = self.trace_detector(context)
            mask = _source_mask(records, self.source)
            sp = spot(records, point, normal, mask)
            table = None
            if self.table_path:
                r = self.table_range or 0.1 * self.distance_to_mirror(mirror, point)
                table = through_focus(records, point, normal, np.linspace(-r, r, self.table_steps), mask)
                full = bpy.path.abspath(self.table_path)
                os.makedirs(os.path.dirname(full) or ".", exist_ok=True)
                save_through_focus_csv(full, table)
            stats = spot_stats(sp.local, np.ones(len(sp.local), dtype=bool), point, normal)
            diagram, row = self.diagrams(context, mirror, records, point, normal, mask, sp)
            if self.diagram_path:
                full = bpy.path.abspath(self.diagram_path)
                os.makedirs(os.path.dirname(full) or ".", exist_ok=True)
                write_png(full, diagram)
                write_png(os.path.splitext(full)[0] + "_focus.png", row)
        except (OpticsError, OSError) as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        det["ffmg_ee50"] = stats.ee50
        det["ffmg_ee80"] = stats.ee80
        pictures = (("ffmg_spot_diagram", "Spot Diagram", diagram), ("ffmg_through_focus", "Through Focus", row))
        for key, title, pixels in pictures:
            old = det.get(key)
            name = f"{det.name} {title}"
            image = keep_image(name, pixels)
            det[key] = image  # the detector owns its pictures (an ID property is a user)
            if isinstance(old, bpy.types.Image) and old.users == 0:
                bpy.data.images.remove(old)
            image.name = name
        message = f"RMS radius {sp.rms_radius:.6g}, geometric radius {sp.max_radius:.6g} ({sp.count:,} rays)"
        return self.store_spot(context, det, sp, message)

    def diagrams(self, context, mirror, records, point, normal, mask, sp):
        """The spot diagram (one colour per source) and the through-focus row (five planes), as RGBA."""
        n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
        valid = records.valid if mask is None else records.valid & mask
        sources = np.unique(records.source[valid])
        spots = [
            (f"S{s}", spot(records, point, n, (records.source == s) if mask is None else mask).local) for s in sources
        ]
        # The focal ratio N from the lit aperture across the normal, for the Airy radius 1.22 λ N.
        hits = records.hit[valid]
        across = hits - np.outer((hits - hits.mean(axis=0)) @ n, n)
        width = 2 * float(np.max(np.linalg.norm(across - across.mean(axis=0), axis=1)))
        f_ratio = self.distance_to_mirror(mirror, point) / max(width, 1e-300)
        metres = float(context.scene.unit_settings.scale_length or 1.0)
        airy = airy_radius(self.wavelength * 1e-9 / metres, f_ratio)
        diagram = spot_diagram(spots, airy, title=f"SPOT N {f_ratio:.3g}")
        step = 2 * f_ratio * max(sp.max_radius, airy)  # a defocus that blurs by about the spot's size
        offsets = step * np.array([-2.0, -1.0, 0.0, 1.0, 2.0])
        panels = [(dz, spot(records, np.asarray(point) + dz * n, n, mask).local) for dz in offsets]
        return diagram, through_focus_row(panels, airy)


class FFMG_OT_optimize_focus(_DetectorOperator, bpy.types.Operator):
    """Move the active detector along its normal to the position of least RMS spot radius (an exact bounded minimum)"""  # noqa: E501

    bl_idname = "ffmg.optimize_focus"
    bl_label = "Optimize Focus"

    search_range: props.distance(
        "Search Range",
        "How far the detector may move either way along its normal; 0 allows half the mirror-to-detector distance",
    )
    source: props.source("Focus")

    def execute(self, context):
        try:
            det, mirror, records, point, normal = self.trace_detector(context)
            r = self.search_range or 0.5 * self.distance_to_mirror(mirror, point)
            fr = optimize_focus(records, point, normal, (-r, r), _source_mask(records, self.source))
        except OpticsError as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}
        mw = det.matrix_world.copy()
        mw.translation = Vector(fr.point.tolist())
        det.matrix_world = mw
        det["ffmg_focus_offset"] = float(fr.offset)
        return self.store_spot(
            context, det, fr.spot, f"Moved {fr.offset:+.6g} along the normal: RMS radius {fr.rms_radius:.6g}"
        )


_classes = (FFMG_OT_add_detector, FFMG_OT_analyze_spot, FFMG_OT_optimize_focus)
register, unregister = bpy.utils.register_classes_factory(_classes)
