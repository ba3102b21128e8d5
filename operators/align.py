"""``ffmg.optimize_mirror``: pose the mirror, or each of its segments, to put its light on the detector.

With a mirror or its detector active, the mirror's pose (or each segment's) is optimised by
the core (``ffmg_addon.optics.align``) under the scene's light: the Sun lamp
``scene.ffmg.source_object`` when set, else the beam along the mirror's local −Z as it stands
now. Segments are child objects of the mirror (``ffmg_segment_of``), each posed by its own
transform; a segmented mirror (a mesh with several ids in its FACE attribute ``segment``) is
split into such children first, its own mesh left empty. Every step of the optimiser is keyed
on the transforms, so the alignment plays back from ``scene.frame_start``. Everything is computed
before anything is written: a refusal leaves the scene as it was.
"""

from __future__ import annotations

import json

import bpy
import numpy as np
from bpy.props import BoolProperty, EnumProperty, FloatProperty, IntProperty
from mathutils import Matrix

from ..blender_io import MirrorGeometry, make_active, mesh_from_arrays, set_smooth
from ..ffmg_addon.optics.align import (
    DEFAULT_DOFS,
    DOFS,
    OBJECTIVES,
    MirrorPart,
    align,
    segmentation_losses,
    world_beam,
)
from ..ffmg_addon.optics.errors import OpticsError
from ..ffmg_addon.optics.trace import similarity_scale, transform_points
from ..settings import extra_sources
from . import compat
from .detector import DETECTOR_KEY, _mirror_of, _plane
from .mirror import mirror_surface_of
from .props import ObjectModeOperator
from .rays import SEGMENT_KEY, is_exact_mirror, segment_children

ALIGN_KEY = "ffmg_alignment"
POSE_PATHS = ("location", "rotation_euler", "rotation_quaternion", "rotation_axis_angle", "scale")


def detector_and_mirror(obj):
    """(detector, mirror) for the active object, a mirror or its detector."""
    if obj is None:
        raise OpticsError("No active object: select a mirror (or its detector) to align")
    if obj.get(DETECTOR_KEY) is not None:
        return obj, _mirror_of(obj)
    if obj.get(SEGMENT_KEY) is not None and obj.parent is not None:
        obj = obj.parent  # a segment: align its mirror
    if obj.type != "MESH":
        raise OpticsError(f"'{obj.name}' is a {obj.type.lower()}, not a mirror or a detector")
    dets = [o for o in bpy.data.objects if o.get(DETECTOR_KEY) == obj.name]
    if not dets:
        raise OpticsError(f"'{obj.name}' has no detector to aim at: add one with Add Detector")
    return dets[0], obj


def _part(obj, depsgraph) -> MirrorPart:
    """The core's view of one rigid mirror object: its exact surface or its evaluated triangles,
    in its own frame, and its pose."""
    m = np.array(obj.matrix_world, dtype=float)
    if not np.all(np.isfinite(m)) or abs(np.linalg.det(m[:3, :3])) < 1e-300:
        raise OpticsError(f"'{obj.name}' has a singular or non-finite transform: fix its scale first")
    if is_exact_mirror(obj):
        return MirrorPart(m, surface=mirror_surface_of(obj), name=f"'{obj.name}'")
    if similarity_scale(m) is None:
        raise OpticsError(f"'{obj.name}' scales unevenly or shears: apply its scale first")
    geo = MirrorGeometry(obj, depsgraph)
    if len(geo.faces) == 0:
        raise OpticsError(f"'{obj.name}' has no faces: there is nothing for the light to hit")
    local = transform_points(np.linalg.inv(m), geo.vertices)
    n = geo.normals @ m[:3, :3]  # normals map by the inverse transpose: back by the transpose
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    return MirrorPart(m, vertices=local, faces=geo.faces, normals=n, name=f"'{obj.name}'")


def split_plan(mirror, depsgraph):
    """Per segment: (id, centre in the mirror's frame, vertices about the centre, triangles, corner
    normals) of a mirror whose FACE attribute ``segment`` holds several ids; None otherwise."""
    geo = MirrorGeometry(mirror, depsgraph)
    if len(geo.faces) == 0 or len(np.unique(geo.segment)) < 2:
        return None
    m = np.array(mirror.matrix_world, dtype=float)
    local = transform_points(np.linalg.inv(m), geo.vertices)  # 3 unwelded corners per triangle
    normals = geo.normals @ m[:3, :3]
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    plan = []
    for s in np.unique(geo.segment):
        tri = np.flatnonzero(geo.segment == s)
        corners = geo.faces[tri].ravel()
        verts, inv = np.unique(local[corners], axis=0, return_inverse=True)  # weld the corners again
        centre = verts.mean(axis=0)
        plan.append((int(s), centre, verts - centre, inv.reshape(-1, 3), normals[corners]))
    return plan


def make_segments(context, mirror, plan) -> list:
    """Child objects of the mirror, one per segment of the plan; the mirror's own mesh emptied."""
    kids = []
    for s, centre, verts, faces, corner_normals in plan:
        name = f"{mirror.name} Segment {s}"
        mesh = mesh_from_arrays(name, verts, faces)
        set_smooth(mesh, True)
        mesh.normals_split_custom_set(corner_normals.tolist())
        child = bpy.data.objects.new(name, mesh)
        for coll in mirror.users_collection:
            coll.objects.link(child)
        child.parent = mirror
        child.matrix_parent_inverse = Matrix.Identity(4)
        child.location = centre.tolist()  # the segment's frame: the mirror's axes, its centre as origin
        child[SEGMENT_KEY] = mirror.name
        child["ffmg_segment"] = s
        kids.append(child)
    old = mirror.data
    mirror.data = bpy.data.meshes.new(old.name)  # the segments carry the surface now
    if old.users == 0:
        bpy.data.meshes.remove(old)
    mirror["ffmg_segments"] = len(kids)
    context.view_layer.update()
    return kids


def _clear_pose_keys(obj) -> None:
    curves = compat.fcurves_of(obj)
    if curves is None:
        return
    for fc in [fc for fc in curves if fc.data_path in POSE_PATHS]:
        curves.remove(fc)


def key_steps(obj, steps, frame_start: int) -> None:
    """Key the object's transform at every step (world matrices), from ``frame_start`` on."""
    _clear_pose_keys(obj)
    rot = "rotation_quaternion" if obj.rotation_mode == "QUATERNION" else "rotation_euler"
    if obj.rotation_mode == "AXIS_ANGLE":
        rot = "rotation_axis_angle"
    prev = None
    for k, m in enumerate(steps):
        obj.matrix_world = Matrix(np.asarray(m).tolist())
        if rot == "rotation_euler" and prev is not None:  # no 360° jumps between keys
            obj.rotation_euler = obj.matrix_basis.to_3x3().normalized().to_euler(obj.rotation_mode, prev)
        prev = obj.rotation_euler.copy()
        obj.keyframe_insert("location", frame=frame_start + k)
        obj.keyframe_insert(rot, frame=frame_start + k)


class FFMG_OT_optimize_mirror(ObjectModeOperator, bpy.types.Operator):
    """Pose the mirror (or each of its segments) to bring its light onto the detector: by default tilt it about its local X and Y through its vertex to minimise the spot's RMS radius about the detector's centre"""  # noqa: E501

    bl_idname = "ffmg.optimize_mirror"
    bl_label = "Optimize Mirror"
    bl_options = {"REGISTER", "UNDO"}

    dofs: EnumProperty(
        name="Move",
        items=[
            ("PITCH", "Pitch", "Tilt about the local X axis through the origin (the vertex)"),
            ("AZIMUTH", "Azimuth", "Tilt about the local Y axis through the origin"),
            ("ROLL", "Roll", "Turn about the local Z axis (the optical axis)"),
            ("X", "X", "Move along the local X axis"),
            ("Y", "Y", "Move along the local Y axis"),
            ("Z", "Z", "Move along the local Z axis (focus)"),
        ],
        options={"ENUM_FLAG"},
        default=set(DEFAULT_DOFS),
        description="The degrees of freedom of the mirror (of each segment)",
    )
    objective: EnumProperty(name="Minimise", items=OBJECTIVES, default="TARGET", description="What makes a good spot")
    rays: IntProperty(
        name="Rays", default=2000, min=16, max=1_000_000, soft_max=20000, description="Rays per mirror or segment"
    )
    max_tilt: FloatProperty(
        name="Largest Tilt", default=15.0, min=0.001, max=90.0, description="Bound on each tilt (degrees)"
    )
    max_shift: FloatProperty(
        name="Largest Shift",
        default=0.0,
        min=0.0,
        subtype="DISTANCE",
        description="Bound on each shift; 0 allows the mirror's (the segment's) own diameter",
    )
    key_steps: BoolProperty(
        name="Key Steps",
        default=True,
        description="Key the transform at every step of the optimiser, from the scene's start frame, so the "
        "alignment plays back",
    )

    def execute(self, context):
        scene = context.scene
        try:
            det, mirror = detector_and_mirror(context.active_object)
            if not self.dofs:
                raise OpticsError("Choose at least one degree of freedom to move")
            dofs = tuple(d for d in DOFS if d in self.dofs)
            depsgraph = context.evaluated_depsgraph_get()
            kids = segment_children(mirror)
            plan = None if kids else split_plan(mirror, depsgraph)
            point, normal = _plane(det)
            lamps = [s for s in extra_sources(scene) if s.world_direction is not None]
            if plan is not None:  # the segments as they will be: in the mirror's frame, about their centres
                m = np.array(mirror.matrix_world, dtype=float)
                parts = []
                for s, centre, verts, faces, corner_normals in plan:
                    pose = m.copy()
                    pose[:3, 3] = transform_points(m, centre[None])[0]
                    normals = _vertex_normals(verts, faces, corner_normals)
                    parts.append(MirrorPart(pose, vertices=verts, faces=faces, normals=normals, name=f"segment {s}"))
            else:
                parts = [_part(o, depsgraph) for o in (kids or [mirror])]
            frame = np.array(mirror.matrix_world, dtype=float)
            sources = lamps or [world_beam(frame, self.rays)]  # no lamp: the light as it falls now
            result = align(
                parts,
                point,
                normal,
                sources,
                dofs,
                self.objective,
                self.rays,
                self.max_tilt,
                self.max_shift or None,
            )
            if not np.isfinite(result.after.rms_target):
                raise OpticsError(
                    "No light reaches the detector even after optimising: aim the mirror roughly at it first, "
                    "or allow larger tilts"
                )
            losses = {}
            if len(parts) > 1:  # the light that falls between the segments, as they now stand
                posed = [
                    MirrorPart(r.matrix, vertices=p.vertices, faces=p.faces, normals=p.normals)
                    for r, p in zip(result.parts, parts)
                    if p.surface is None
                ]
                losses = segmentation_losses(posed, sources, frame=frame)
        except OpticsError as err:
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}

        if plan is not None:
            kids = make_segments(context, mirror, plan)
        targets = kids or [mirror]
        n_steps = max(len(p.steps) for p in result.parts)
        for obj, part in zip(targets, result.parts):
            steps = part.steps + [part.steps[-1]] * (n_steps - len(part.steps))  # all end on one frame
            if self.key_steps:
                key_steps(obj, steps, scene.frame_start)
            obj.matrix_world = Matrix(np.asarray(part.matrix).tolist())
        if self.key_steps:
            scene.frame_set(scene.frame_start + n_steps - 1)  # show the aligned pose
        summary = {
            "dofs": list(dofs),
            "objective": self.objective,
            "before": result.before.as_dict(),
            "after": result.after.as_dict(),
            "parts": [{"name": p.name, "values": p.values, "evaluations": p.evaluations} for p in result.parts],
            "steps": n_steps,
            **losses,
        }
        text = json.dumps(summary)
        mirror[ALIGN_KEY] = text
        det[ALIGN_KEY] = text
        det["ffmg_rms_target"] = float(result.after.rms_target)
        det["ffmg_rms_radius"] = float(result.after.rms_centroid)
        det["ffmg_spot_centroid"] = [float(x) for x in result.after.centroid]
        det["ffmg_max_radius"] = float(result.after.geometric_radius)
        det["ffmg_ee50"] = float(result.after.ee50)
        det["ffmg_ee80"] = float(result.after.ee80)
        make_active(context, context.active_object if context.active_object in (det, mirror) else mirror)
        what = f"{len(targets)} segments of '{mirror.name}'" if len(targets) > 1 else f"'{mirror.name}'"
        msg = (
            f"Aligned {what} ({', '.join(d.lower() for d in dofs)}): RMS about the target "
            f"{result.before.rms_target:.4g} → {result.after.rms_target:.4g}"
        )
        if losses:
            msg += (
                f"; fill factor {100 * losses['fill_factor']:.1f}%, "
                f"{100 * losses['gap_loss']:.1f}% of the light lost in gaps"
            )
        if self.key_steps:
            msg += f"; {n_steps} steps keyed from frame {scene.frame_start}"
        self.report({"INFO"}, msg)
        return {"FINISHED"}


def _vertex_normals(verts, faces, corner_normals):
    """One normal per welded vertex: the mean of its corners' (the segments' normals are smooth)."""
    n = np.zeros((len(verts), 3))
    np.add.at(n, faces.ravel(), corner_normals)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)


_classes = (FFMG_OT_optimize_mirror,)
register, unregister = bpy.utils.register_classes_factory(_classes)
