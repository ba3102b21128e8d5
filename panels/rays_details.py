"""Sidebar: the Rays and Focal Body panel's sub-sections — sampling and grid settings, off-axis
sources, and the numbers of the last run (rays, hits, cells, RMS, traced against analytical)."""

from __future__ import annotations

import json

import bpy

from .common import RaysSubPanel, draw_operator, draw_pairs, draw_props, split_layout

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
        layout.label(text="Field angle °, azimuth °, rays")
        layout.label(text="(besides the on-axis beam)")
        row = layout.row()
        row.template_list("FFMG_UL_sources", "", scene, "ffmg_sources", scene, "ffmg_source_index", rows=3)
        col = row.column(align=True)
        draw_operator(col, "ffmg.add_source", icon="ADD", text="")
        draw_operator(col, "ffmg.remove_source", icon="REMOVE", text="")
        i = scene.ffmg_source_index
        if 0 <= i < len(scene.ffmg_sources):  # the selected beam may follow a Sun lamp instead
            layout.prop(scene.ffmg_sources[i], "lamp")


def _fmt(v, digits=6):
    return f"{v:.{digits}g}" if isinstance(v, float) else str(v)


VALIDATION_ROWS = (  # (name in the panel, key of the validation summary)
    ("Axial error, max", "max_axial_crossing_error"),
    ("Marginal, traced", "marginal_axial_crossing_traced"),
    ("Marginal, exact", "marginal_axial_crossing_analytic"),
    ("Long. aberration", "marginal_longitudinal_aberration_analytic"),
    ("Caustic error", "caustic_median_error"),
    ("Best focus, traced", "best_focus_traced"),
    ("Best focus, exact", "best_focus_analytic"),
    ("Best RMS, traced", "best_focus_rms_traced"),
    ("Best RMS, exact", "best_focus_rms_analytic"),
)


def results_object(obj):
    """The object whose ray results to show for the active one: itself when it has them, else the
    cloud a foil wraps, else the focal body cast from it (a mirror's newest), else None."""
    if obj is None:
        return None
    if "ffmg_rays" in obj or "ffmg_rms_radius" in obj or "ffmg_validation" in obj or "ffmg_alignment" in obj:
        return obj
    cloud = obj.get("ffmg_cloud")
    if isinstance(cloud, bpy.types.Object) and "ffmg_rays" in cloud:
        return cloud
    return None


def ray_rows(obj) -> list[tuple[str, str]]:
    shape = "×".join(str(int(x)) for x in obj.get("ffmg_grid_shape", ()))
    return [
        ("Rays", f"{obj['ffmg_rays']:,}"),
        ("Traced", str(obj.get("ffmg_trace_path", ""))),
        ("Hit", f"{100 * obj['ffmg_hit_fraction']:.2f}%"),
        ("Grid", shape),
        ("Cell", _fmt(float(obj.get("ffmg_cell_size", 0.0)), 4)),
        ("Focal body", f"{int(obj.get('ffmg_cells_in_body', 0)):,} cells"),
        ("Floor", f"{int(obj.get('ffmg_density_floor', 0)):,} rays"),
        ("Densest cell", f"{int(obj.get('ffmg_max_density', 0)):,} rays"),
        ("Trace, grid", f"{obj.get('ffmg_trace_seconds', 0):.2f} s, {obj.get('ffmg_grid_seconds', 0):.2f} s"),
    ]


def spot_rows(obj) -> list[tuple[str, str]]:
    rows = [("RMS radius", _fmt(obj["ffmg_rms_radius"], 5))]
    if "ffmg_max_radius" in obj:
        rows.append(("Geometric radius", _fmt(obj["ffmg_max_radius"], 5)))
    for name, key in (
        ("RMS about target", "ffmg_rms_target"),
        ("Encircled 50%", "ffmg_ee50"),
        ("Encircled 80%", "ffmg_ee80"),
    ):
        if key in obj:
            rows.append((name, _fmt(float(obj[key]), 5)))
    c = obj.get("ffmg_spot_centroid")
    if c is not None:
        rows += [(f"Centroid {axis}", _fmt(float(x), 5)) for axis, x in zip("xyz", c)]
    return rows


def alignment_rows(text) -> list[tuple[str, str]]:
    """The last Optimize Mirror: the spot before and after, the segments' losses, the steps keyed."""
    a = json.loads(text)
    rows = [
        ("RMS before", _fmt(a["before"]["rms_target"], 4)),
        ("RMS after", _fmt(a["after"]["rms_target"], 4)),
        ("Free axes", str(len(a["dofs"]))),  # the names are in the redo panel (too wide here)
        ("Mirrors", str(len(a["parts"]))),
        ("Steps keyed", str(a["steps"])),
    ]
    if "fill_factor" in a:
        rows += [("Fill factor", f"{100 * a['fill_factor']:.1f}%"), ("Lost in gaps", f"{100 * a['gap_loss']:.1f}%")]
    return rows


class FFMG_PT_rays_results(RaysSubPanel, bpy.types.Panel):
    bl_label = "Last Run"
    bl_idname = "FFMG_PT_rays_results"

    def draw(self, context):
        layout = self.layout
        obj = results_object(context.active_object)
        if obj is None:
            layout.label(text="No results yet:")
            layout.label(text="Cast Rays with a mirror active")
            return
        if obj is not context.active_object:
            layout.label(text=obj.name, icon="POINTCLOUD_DATA")  # the focal body the foil wraps
        if "ffmg_rays" in obj:
            draw_pairs(layout, ray_rows(obj))
        image = obj.get("ffmg_grid_image")
        if image is not None:
            layout.label(text=f"Image: {image.size[0]}×{image.size[1]}", icon="IMAGE_DATA")
        if "ffmg_validation" in obj:
            v = json.loads(obj["ffmg_validation"])
            box = layout.box()
            box.label(text="Traced vs exact", icon="CHECKMARK")
            draw_pairs(box, [(name, _fmt(v[key], 5)) for name, key in VALIDATION_ROWS if v.get(key) is not None])
        if "ffmg_rms_radius" in obj:
            box = layout.box()
            box.label(text="Spot", icon="DOT")
            draw_pairs(box, spot_rows(obj))
        for key, title in (("ffmg_spot_diagram", "Spot diagram"), ("ffmg_through_focus", "Through focus")):
            image = obj.get(key)
            if isinstance(image, bpy.types.Image):
                box = layout.box()
                box.label(text=title, icon="IMAGE_DATA")
                if image.preview is not None and image.preview.icon_id:  # none without a window
                    box.template_icon(icon_value=image.preview.icon_id, scale=8.0)
                box.label(text=f"{image.size[0]}×{image.size[1]}, in the Image Editor")
        if "ffmg_alignment" in obj:
            box = layout.box()
            box.label(text="Alignment", icon="ORIENTATION_GIMBAL")
            draw_pairs(box, alignment_rows(obj["ffmg_alignment"]))


_classes = (FFMG_UL_sources, FFMG_PT_rays_settings, FFMG_PT_rays_sources, FFMG_PT_rays_results)
register, unregister = bpy.utils.register_classes_factory(_classes)
