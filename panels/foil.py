"""Sidebar: the Foil sub-panel, its presets and the paper's parameter groups."""

from __future__ import annotations

import bpy

from .common import FFMGPanel, draw_operator, draw_props

# The groups follow the paper's Results section ("Simulation Setup").
PARAMETER_GROUPS = (
    ("Mesh", "FFMG_PT_foil_mesh", ("subdivision_level",)),
    (
        "Pressure",
        "FFMG_PT_foil_pressure",
        ("pr_in", "pr_out", "pressure_scaling_factor", "pressure_mode", "pressure_increment"),
    ),
    ("Snapping", "FFMG_PT_foil_snapping", ("apply_snapping", "snapping_tolerance", "max_nn_snapping_iterations")),
    (
        "Convergence",
        "FFMG_PT_foil_convergence",
        ("deformation_tolerance", "m_tol", "deformation_max_iterations", "dt", "adaptive_time_step"),
    ),
    ("Smoothing and Damping", "FFMG_PT_foil_smoothing", ("smoothing_iterations", "smoothing_tol", "damping_factor")),
    ("Elasticity", "FFMG_PT_foil_elasticity", ("stiffness", "strain_factor", "max_strain", "distance_factor_strength")),
)


class FFMG_PT_foil(FFMGPanel, bpy.types.Panel):
    bl_label = "Foil"
    bl_idname = "FFMG_PT_foil"
    bl_order = 2

    def draw_header_preset(self, context):
        row = self.layout.row(align=True)
        row.menu("FFMG_MT_foil_presets", text="", icon="PRESET")
        row.operator("ffmg.add_foil_preset", text="", icon="ADD")
        row.operator("ffmg.add_foil_preset", text="", icon="REMOVE").remove_active = True

    def draw(self, context):
        layout = self.layout
        col = layout.column(align=True)
        draw_operator(col, "ffmg.run_foil", icon="MOD_SHRINKWRAP")
        draw_operator(col, "ffmg.step_foil", icon="FRAME_NEXT")
        draw_operator(col, "ffmg.validate_foil", icon="CHECKMARK")
        draw_operator(col, "ffmg.export_diagnostics", icon="EXPORT")
        obj = context.active_object
        if obj is not None and "ffmg_iterations" in obj:
            box = layout.box()
            box.label(text=f"Iterations: {obj['ffmg_iterations']}")
            if "ffmg_enclosed_fraction" in obj:
                box.label(text=f"Enclosed: {100 * obj['ffmg_enclosed_fraction']:.2f}%")
            if "ffmg_self_intersections" in obj:
                box.label(text=f"Self-intersections: {obj['ffmg_self_intersections']}")


def _group_panel(label, idname, names, order):
    def draw(self, context):
        layout = self.layout
        layout.use_property_split = True
        layout.use_property_decorate = False
        draw_props(layout, context.scene.ffmg, names)

    return type(
        idname,
        (FFMGPanel, bpy.types.Panel),
        {
            "bl_label": label,
            "bl_idname": idname,
            "bl_parent_id": "FFMG_PT_foil",
            "bl_order": order,
            "bl_options": {"DEFAULT_CLOSED"},
            "draw": draw,
            "__module__": __name__,
        },
    )


_classes = (FFMG_PT_foil, *(_group_panel(lbl, idn, names, i) for i, (lbl, idn, names) in enumerate(PARAMETER_GROUPS)))
register, unregister = bpy.utils.register_classes_factory(_classes)
