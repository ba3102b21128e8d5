"""Sidebar: the Foil sub-panel, its presets and the paper's parameter groups."""

from __future__ import annotations

import bpy

from .common import FFMGPanel, draw_operator, draw_props, split_layout

# The groups follow the paper's Results section ("Simulation Setup"). Each group lists, per
# membrane, the settings that membrane reads; a group with none for the chosen membrane is not
# shown (the tension foil has no subdivision, snapping, smoothing or springs).
SPRINGS, TENSION = "EDGE_SPRINGS", "TENSION"
PARAMETER_GROUPS = (
    ("Tension", "FFMG_PT_foil_tension", {TENSION: ("curvature_radius", "edge_length", "relax", "remesh_every")}),
    (
        "Mesh",
        "FFMG_PT_foil_mesh",
        {
            SPRINGS: (
                "subdivision_level",
                "target_edge_length",
                "refinement_factor",
                "refine_contact",
                "refine_max_factor",
            )
        },
    ),
    ("Guard", "FFMG_PT_foil_guard", {SPRINGS: ("guard", "test_vertex_count")}),
    (
        "Pressure",
        "FFMG_PT_foil_pressure",
        {
            SPRINGS: ("pr_in", "pr_out", "pressure_scaling_factor", "pressure_mode", "pressure_increment"),
            TENSION: ("pressure_increment",),
        },
    ),
    (
        "Snapping",
        "FFMG_PT_foil_snapping",
        {SPRINGS: ("apply_snapping", "snapping_tolerance", "max_nn_snapping_iterations")},
    ),
    (
        "Convergence",
        "FFMG_PT_foil_convergence",
        {
            SPRINGS: (
                "deformation_tolerance",
                "m_tol",
                "deformation_max_iterations",
                "dt",
                "time_stepping",
                "adaptive_time_step",
            ),
            TENSION: ("deformation_tolerance", "m_tol", "deformation_max_iterations"),
        },
    ),
    (
        "Smoothing and Damping",
        "FFMG_PT_foil_smoothing",
        {SPRINGS: ("smoothing_iterations", "smoothing_tol", "damping_factor")},
    ),
    (
        "Elasticity",
        "FFMG_PT_foil_elasticity",
        {SPRINGS: ("stiffness", "strain_factor", "max_strain", "tension_only", "distance_factor_strength")},
    ),
)


def shown_settings(membrane: str, names_by_membrane: dict) -> tuple:
    """The settings of a group that the membrane reads (the paper's springs for any other value)."""
    return names_by_membrane.get(TENSION if membrane == TENSION else SPRINGS, ())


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
        col.prop(context.scene.ffmg, "membrane", text="")
        draw_operator(col, "ffmg.run_foil", icon="MOD_SHRINKWRAP")
        col.prop(context.scene.ffmg, "start_object", icon="MESH_UVSPHERE")  # empty: the convex hull
        obj = context.active_object
        is_foil = obj is not None and "ffmg_iterations" in obj
        row = col.row(align=True)
        row.enabled = is_foil
        for n in (1, 10, 50):  # step_foil: advance the active foil with the current settings
            props = draw_operator(row, "ffmg.step_foil", text=f"Step +{n}", icon="FRAME_NEXT" if n == 1 else "NONE")
            props.iterations = n
        sub = col.column(align=True)
        sub.enabled = is_foil
        draw_operator(sub, "ffmg.validate_foil", icon="CHECKMARK")
        draw_operator(sub, "ffmg.export_diagnostics", icon="EXPORT")
        if is_foil:
            box = layout.box()
            col = box.column(align=True)
            state = "converged" if obj.get("ffmg_converged") else "not converged"
            col.label(text=f"Iterations: {obj['ffmg_iterations']} ({state})")
            # a tension foil's iterations are meshes of their own (operators/iterations.py)
            col.label(text="Tension foil" if "ffmg_iterations_collection" in obj else "Edge-spring foil (paper)")
            cloud = obj.get("ffmg_cloud")
            if cloud is not None:
                col.label(text=cloud.name, icon="POINTCLOUD_DATA")  # the cloud it wraps
            frame = obj.get("ffmg_validated_frame")
            if "ffmg_enclosed_fraction" in obj:
                col.label(text=f"Enclosed: {100 * obj['ffmg_enclosed_fraction']:.2f}%")
            if "ffmg_self_intersections" in obj:
                col.label(text=f"Self-intersections: {obj['ffmg_self_intersections']}")
            if "ffmg_concave_fraction" in obj:
                col.label(text=f"Concave: {100 * obj['ffmg_concave_fraction']:.1f}% (in colour)")
            if frame is not None:
                col.label(text=f"Validated at frame {frame}")


def _group_panel(label, idname, names, order):
    @classmethod
    def poll(cls, context):
        return bool(shown_settings(context.scene.ffmg.membrane, names))

    def draw(self, context):
        draw_props(split_layout(self.layout), context.scene.ffmg, shown_settings(context.scene.ffmg.membrane, names))

    return type(
        idname,
        (FFMGPanel, bpy.types.Panel),
        {
            "bl_label": label,
            "bl_idname": idname,
            "bl_parent_id": "FFMG_PT_foil",
            "bl_order": order,
            "bl_options": {"DEFAULT_CLOSED"},
            "poll": poll,
            "draw": draw,
            "__module__": __name__,
        },
    )


_classes = (FFMG_PT_foil, *(_group_panel(lbl, idn, names, i) for i, (lbl, idn, names) in enumerate(PARAMETER_GROUPS)))
register, unregister = bpy.utils.register_classes_factory(_classes)
