"""Sidebar: the Wave Optics sub-panel of Rays and Focal Body — wavelength, intensity floor, grid,
Compute Intensity, and the numbers of the last wave focal body."""

from __future__ import annotations

import bpy

from .common import RaysSubPanel, draw_operator, draw_pairs, draw_props, split_layout

WAVE_SETTINGS = ("wavelength_nm", "intensity_floor", "wave_grid", "wave_volume")


def wave_rows(obj) -> list[tuple[str, str]]:
    """(name, value) rows of a wave focal body's results."""
    rows = [
        ("Wavelength", f"{obj['ffmg_wavelength_nm']:.4g} nm"),
        ("Peak (Strehl)", f"{obj['ffmg_peak_intensity']:.4g}"),
        ("Cells", f"{int(obj.get('ffmg_wave_cells', 0)):,}"),
        ("Time", f"{obj.get('ffmg_wave_seconds', 0.0):.2f} s"),
    ]
    if "ffmg_noise_floor" in obj:
        rows.append(("Noise floor", f"{obj['ffmg_noise_floor']:.2g}"))
    return rows


class FFMG_PT_rays_wave(RaysSubPanel, bpy.types.Panel):
    bl_label = "Wave Optics"
    bl_idname = "FFMG_PT_rays_wave"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        layout = split_layout(self.layout)
        draw_props(layout, context.scene.ffmg, WAVE_SETTINGS)
        draw_operator(layout.column(align=True), "ffmg.compute_intensity", icon="LIGHT_POINT")
        obj = context.active_object
        if obj is not None and "ffmg_peak_intensity" in obj:
            box = layout.box()
            box.label(text="Wave focal body", icon="POINTCLOUD_DATA")
            draw_pairs(box, wave_rows(obj))
            box.label(text=str(obj.get("ffmg_wave_method", "")))


_classes = (FFMG_PT_rays_wave,)
register, unregister = bpy.utils.register_classes_factory(_classes)
