"""``ffmg.compute_intensity``: the light's diffraction intensity on the ray density's grid, and the
wave focal body beside the ray focal body.

The active object is a mirror (or a focal body cast from one). It is traced as Cast Rays traces
it, the rays counted on the same grid, and the intensity computed at every cell centre by the
core (``ffmg_addon.optics.wave_grid``). What it leaves, all computed before anything is written:

* the wave focal body, active: a vertices-only mesh of the cells at or above the intensity floor,
  with FLOAT ``intensity`` and INT ``density`` point attributes (the foil wraps it as it wraps the
  ray focal body);
* two float images packed into the .blend, the intensity on the planes through the mirror's axis
  (its local XZ and YZ), rows along the axis: something to look at, or to map onto a plane;
* with ``scene.ffmg.wave_volume``, an OpenVDB file of the intensity grid beside the .blend and a
  Volume object reading it, when this Blender has OpenVDB's Python module.
"""

from __future__ import annotations

import os

import bpy
import numpy as np

from ..blender_io import link_new_object, make_active, point_cloud_mesh
from ..ffmg_addon.mirrors import MirrorError
from ..ffmg_addon.optics.errors import OpticsError
from ..ffmg_addon.optics.traversal import check_memory
from ..ffmg_addon.optics.wave_grid import axis_slices, wave_cast
from ..settings import extra_sources, ray_params, wave_params
from . import compat
from .rays import FOCAL_BODY_KEY, mirror_of, store_stats

WAVE_BODY_KEY = "ffmg_wave_body_of"
WAVE_STAT_KEYS = (
    "wavelength",
    "wavelength_nm",
    "intensity_floor",
    "peak_intensity",
    "wave_cells",
    "wave_seconds",
    "noise_floor",
    "phase_step",
    "rays_summed",
)


def mirror_for(obj):
    """The mirror object to light: the active object, or the mirror a focal body was cast from."""
    if obj is None:
        raise OpticsError("No active object: select the mirror (or its focal body)")
    for key in (FOCAL_BODY_KEY, WAVE_BODY_KEY):
        name = obj.get(key)
        if isinstance(name, str):
            mirror = bpy.data.objects.get(name)
            if mirror is None:
                raise OpticsError(f"The mirror '{name}' that '{obj.name}' was cast from no longer exists")
            return mirror
    return obj


def openvdb_module():
    """OpenVDB's Python module as this Blender names it (``openvdb`` from 4.4, ``pyopenvdb`` before;
    the bpy module shows it only after ``expose_bundled_modules``), or None."""
    expose = getattr(bpy.utils, "expose_bundled_modules", None)
    if expose is not None:
        try:
            expose()
        except Exception:  # noqa: BLE001 — a Blender without bundled modules to expose
            pass
    for name in ("openvdb", "pyopenvdb"):
        try:
            return __import__(name)
        except ImportError:
            continue
    return None


def _slice_image(name, sl, peak):
    """A packed float image of one axis slice: grey = intensity ÷ the grid's peak, row 0 the
    mirror's side (Blender stores pixels bottom row first)."""
    pixels = np.asarray(sl["pixels"], dtype=np.float32)
    height, width = pixels.shape
    rgba = np.empty((height, width, 4), dtype=np.float32)
    rgba[..., :3] = (pixels / np.float32(peak))[..., None]
    rgba[..., 3] = 1.0
    image = bpy.data.images.new(name, width, height, alpha=False, float_buffer=True)
    try:
        image.pixels.foreach_set(rgba.ravel())
        image.pack()
    except (RuntimeError, ValueError, TypeError) as err:
        bpy.data.images.remove(image)
        raise OpticsError(f"Could not keep the intensity slice as an image: {err}") from err
    image["ffmg_plane"] = sl["plane"]
    image["ffmg_slice_lo"] = list(sl["lo"])
    image["ffmg_pixel_size"] = sl["pixel"]
    image["ffmg_peak_intensity"] = float(peak)
    return image


def _volume_path(name: str) -> str:
    """Where the .vdb goes: beside the saved .blend, else Blender's temporary folder."""
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in name)
    folder = os.path.dirname(bpy.data.filepath) if bpy.data.filepath else bpy.app.tempdir
    return os.path.join(folder, f"{safe}.vdb")


def _write_volume(vdb, path, values):
    """The grid in index space (a voxel of one unit): OpenVDB refuses the transform of voxels as
    small as a focus's cells ("nearly singular matrix" below about 1e-5 units), so the Volume
    object carries the cell size and place instead (``_volume_object``)."""
    g = vdb.FloatGrid()
    g.copyFromArray(np.ascontiguousarray(values, dtype=np.float32))
    g.name = "intensity"
    try:
        vdb.write(path, grids=[g])
    except Exception as err:  # noqa: BLE001 — OpenVDB raises its own exception types
        raise OpticsError(f"Could not write the volume {path}: {err}") from err


def _volume_object(context, name, path, grid, peak):
    vol = bpy.data.volumes.new(name)
    vol.filepath = path
    obj = link_new_object(context, name, vol)
    # Voxel (i, j, k) of the file is the cell whose centre is lo + (i + ½) · cell.
    c = float(grid.cell)
    obj.location = [float(x) for x in np.asarray(grid.lo) + 0.5 * c]
    obj.scale = (c, c, c)
    mat = bpy.data.materials.new(f"{name} Material")
    compat.use_nodes(mat)
    nodes = mat.node_tree.nodes
    principled = next((n for n in nodes if n.type == "PRINCIPLED_VOLUME"), None)
    if principled is None:
        principled = nodes.new("ShaderNodeVolumePrincipled")
        out = next((n for n in nodes if n.type == "OUTPUT_MATERIAL"), None) or nodes.new("ShaderNodeOutputMaterial")
        mat.node_tree.links.new(principled.outputs[0], out.inputs["Volume"])
    socket = principled.inputs.get("Density Attribute")
    if socket is not None:
        socket.default_value = "intensity"
    # Optical depth is density × length in world units, and a focus's cells are tiny: scale the
    # density so light at the peak, seen through the whole grid, is 5 deep (visible, not a block).
    principled.inputs["Density"].default_value = 5.0 / (max(grid.shape) * float(grid.cell) * peak)
    vol.materials.append(mat)
    return obj


class FFMG_OT_compute_intensity(bpy.types.Operator):
    """Light the active mirror with a wave of the scene's wavelength: the diffraction intensity on the ray density's grid, and the wave focal body (the cells above the intensity floor) beside the ray focal body"""  # noqa: E501

    bl_idname = "ffmg.compute_intensity"
    bl_label = "Compute Intensity"
    bl_options = {"REGISTER", "UNDO"}

    @classmethod
    def poll(cls, context):
        return context.mode == "OBJECT"

    def execute(self, context):
        scene = context.scene
        params, wave = ray_params(scene), wave_params(scene)
        images, path, written = [], None, None
        try:
            obj = mirror_for(context.active_object)
            mirror, matrix, intersector = mirror_of(context, obj, params.mesh_tracer != "NUMPY")
            metres = float(scene.unit_settings.scale_length)
            result = wave_cast(mirror, params, wave, extra_sources(scene), intersector, matrix, metres)
            slices = axis_slices(result, matrix)
            vdb = openvdb_module() if wave.wave_volume else None
            if wave.wave_volume and vdb is None:
                raise OpticsError(
                    f"This Blender ({bpy.app.version_string}) has no OpenVDB Python module to write a volume: "
                    "turn Wave Volume off and use the slice images"
                )
            if vdb is not None:
                check_memory(result.intensity.size * 8.0, "The intensity volume", params.max_memory_mb)
                path = _volume_path(f"{obj.name} Intensity")
                _write_volume(vdb, path, result.intensity)
                written = path
            peak = result.stats["peak_intensity"]
            for key, sl in slices.items():
                images.append(_slice_image(f"{obj.name} Intensity {key}", sl, peak))
        except (OpticsError, MirrorError, OSError) as err:
            for image in images:  # nothing half-built is left behind
                bpy.data.images.remove(image)
            if written is not None:
                os.remove(written)
            self.report({"ERROR"}, str(err))
            return {"CANCELLED"}

        name = f"{obj.name} Wave Focal Body"
        mesh = point_cloud_mesh(name, result.centers, {"density": result.body_density})
        attr = mesh.attributes.new("intensity", "FLOAT", "POINT")
        attr.data.foreach_set("value", result.body_intensity.astype(np.float32))
        body = link_new_object(context, name, mesh)
        body[WAVE_BODY_KEY] = obj.name
        store_stats(body, result.cast.stats)
        for key in WAVE_STAT_KEYS:
            if result.stats.get(key) is not None:
                body[f"ffmg_{key}"] = result.stats[key]
        body["ffmg_wave_method"] = result.stats["wave_method"]
        body["ffmg_wave_grid"] = result.stats["wave_grid"]
        body["ffmg_grid_lo"] = [float(x) for x in result.cast.density.grid.lo]
        for image in images:
            image["ffmg_wave_body"] = body.name
            body[f"ffmg_intensity_{image['ffmg_plane'].lower()}"] = image
        if written is not None:
            vol = _volume_object(context, f"{obj.name} Intensity", written, result.cast.density.grid, peak)
            vol[WAVE_BODY_KEY] = obj.name
            body["ffmg_volume_path"] = path
        make_active(context, body)
        s = result.stats
        cell = s.get("cell_over_airy")
        coarse = (
            f"; cells are {cell:.0f} Airy radii across, so the pattern falls between their centres: try the Focus grid"
            if cell is not None and cell > 4
            else ""
        )
        if s.get("lattice_resolved") is False:
            coarse += (
                f"; the {params.sampling.lower()} beam's rays are too far apart for the phase here "
                f"({s['phase_step']:.2g} rad a step): expect ghost images, or sample at random"
            )
        self.report(
            {"WARNING"} if coarse else {"INFO"},
            f"Intensity on {result.intensity.size:,} cells ({s['wave_method']}, {s['wave_seconds']:.1f} s): "
            f"peak {peak:.3g} of a perfect mirror's; {s['wave_cells']:,} cells at ≥ {wave.intensity_floor:g} of it"
            + coarse,
        )
        return {"FINISHED"}


_classes = (FFMG_OT_compute_intensity,)
register, unregister = bpy.utils.register_classes_factory(_classes)
