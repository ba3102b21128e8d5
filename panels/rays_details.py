"""Sidebar: the Rays and Focal Body panel's sub-sections — sampling and grid settings, off-axis
sources, and the numbers of the last run (rays, hits, cells, RMS, traced against analytical)."""

from __future__ import annotations

import json

import bpy

from .common import RaysSubPanel, draw_operator, draw_props, split_layout

RAY_SETTINGS = ("sampling", "seed", "max_bounces", "mesh_tracer", "draw_ray_count")
GRID_SETTINGS = (
    "layer_count",
    "layer_spacing",
    "grid_padding",
    "count_incoming",
    "keep_grid",
    "grid_output",
    "max_memory_mb",
)


class FFMG_UL_sources(bpy.types.UIList):
    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index):
        row = layout.row(align=True)
        row.label(text=f"{index + 1}", icon="LIGHT_SUN")
        row.prop(item, "field_angle", text="")
        row.prop(item, "azimuth", text="")
        row.prop(item, "ray_count", text="")


class FFMG_PT_rays_settings(RaysSubPanel, bpy.types.Panel):
    bl_label = "Sampling and Grid"
    bl_idname = "FFMG_PT_rays_settings"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = split_layout(self.layout)
        settings = context.scene.ffmg
        draw_props(layout, settings, RAY_SETTINGS)
        draw_props(layout, settings, GRID_SETTINGS)
        col = layout.column(align=True)
        draw_operator(col, "ffmg.add_segmented_mirror", icon="MESH_ICOSPHERE")


class FFMG_PT_rays_sources(RaysSubPanel, bpy.types.Panel):
    bl_label = "Off-Axis Sources"
    bl_idname = "FFMG_PT_rays_sources"
    bl_options = {"DEFAULT_CLOSED"}

    @classmethod
    def poll(cls, context):
        return hasattr(context.scene, "ffmg_sources")

    def draw(self, context):
        scene = context.scene
        layout = self.layout
        layout.label(text="Field angle °, azimuth °, rays (plus the on-axis beam)")
        row = layout.row()
        row.template_list("FFMG_UL_sources", "", scene, "ffmg_sources", scene, "ffmg_source_index", rows=3)
        col = row.column(align=True)
        draw_operator(col, "ffmg.add_source", icon="ADD", text="")
        draw_operator(col, "ffmg.remove_source", icon="REMOVE", text="")


def _fmt(v, digits=6):
    return f"{v:.{digits}g}" if isinstance(v, float) else str(v)


class FFMG_PT_rays_results(RaysSubPanel, bpy.types.Panel):
    bl_label = "Last Run"
    bl_idname = "FFMG_PT_rays_results"

    def draw(self, context):
        layout = self.layout
        obj = context.active_object
        if obj is None:
            layout.label(text="Select a mirror, its focal body or a detector")
            return
        col = layout.column(align=True)
        shown = False
        if "ffmg_rays" in obj:
            shown = True
            col.label(text=f"Rays traced: {obj['ffmg_rays']:,} ({obj.get('ffmg_trace_path', '')})")
            col.label(text=f"Hit fraction: {100 * obj['ffmg_hit_fraction']:.2f}%")
            shape = "×".join(str(int(x)) for x in obj.get("ffmg_grid_shape", ()))
            col.label(text=f"Grid: {shape}, cell {_fmt(obj.get('ffmg_cell_size', 0.0), 4)}")
            col.label(
                text=f"Focal body: {obj.get('ffmg_cells_in_body', 0):,} cells ≥ {obj.get('ffmg_density_floor')}"
                f" rays (max {obj.get('ffmg_max_density')})"
            )
            col.label(
                text=f"Time: trace {obj.get('ffmg_trace_seconds', 0):.2f} s, "
                f"grid {obj.get('ffmg_grid_seconds', 0):.2f} s"
            )
        image = obj.get("ffmg_grid_image")
        if image is not None:
            shown = True
            col.label(text=f"Grid image: {image.name} ({image.size[0]}×{image.size[1]})", icon="IMAGE_DATA")
        if "ffmg_validation" in obj:
            shown = True
            v = json.loads(obj["ffmg_validation"])
            box = layout.box()
            box.label(text="Traced vs analytical", icon="CHECKMARK")
            rows = (
                ("Axial crossing, max error", v.get("max_axial_crossing_error")),
                ("Marginal crossing, traced", v.get("marginal_axial_crossing_traced")),
                ("Marginal crossing, exact", v.get("marginal_axial_crossing_analytic")),
                ("Longitudinal aberration", v.get("marginal_longitudinal_aberration_analytic")),
                ("Caustic, median error", v.get("caustic_median_error")),
                ("Best focus, traced", v.get("best_focus_traced")),
                ("Best focus, analytical", v.get("best_focus_analytic")),
                ("Best RMS, traced", v.get("best_focus_rms_traced")),
                ("Best RMS, analytical", v.get("best_focus_rms_analytic")),
            )
            for label, value in rows:
                if value is not None:
                    box.label(text=f"{label}: {_fmt(value)}")
        if "ffmg_rms_radius" in obj:
            shown = True
            box = layout.box()
            box.label(text="Spot", icon="DOT")
            box.label(text=f"RMS radius: {_fmt(obj['ffmg_rms_radius'])}")
            if "ffmg_max_radius" in obj:
                box.label(text=f"Geometric radius: {_fmt(obj['ffmg_max_radius'])}")
            c = obj.get("ffmg_spot_centroid")
            if c is not None:
                box.label(text="Centroid: (" + ", ".join(_fmt(float(x), 5) for x in c) + ")")
        if not shown:
            layout.label(text="No results yet: Cast Rays, or Analyze Spot on a detector")


_classes = (FFMG_UL_sources, FFMG_PT_rays_settings, FFMG_PT_rays_sources, FFMG_PT_rays_results)
register, unregister = bpy.utils.register_classes_factory(_classes)
