"""The extension as Blender sees it: registration, settings, the sidebar, presets."""

import importlib
import os

import bpy
import pytest

# The paper's Results section ("Simulation Setup"), written out here on purpose: these are
# the values the paper states, checked against what Blender exposes.
PAPER = {
    "subdivision_level": 3,
    "pr_in": 0.5,
    "pr_out": 1.0,
    "pressure_scaling_factor": 10.0,
    "pressure_mode": "GLOBAL_COM",
    "pressure_increment": 0.03,
    "snapping_tolerance": 0.02,
    "max_nn_snapping_iterations": 5,
    "deformation_tolerance": 1e-5,
    "m_tol": 0.016,
    "deformation_max_iterations": 200,
    "dt": 0.03,
    "smoothing_iterations": 1,
    "smoothing_tol": 0.02,
    "damping_factor": 1.0,
    "apply_snapping": True,
    "stiffness": 0.01,
    "strain_factor": 10.0,
    "max_strain": 0.7,
    "distance_factor_strength": 1.0,
}


def test_operators_are_registered():
    assert hasattr(bpy.ops.ffmg, "add_mirror")
    assert bpy.ops.ffmg.add_mirror.poll()


def test_scene_settings_have_the_papers_defaults():
    settings = bpy.context.scene.ffmg
    for name, value in PAPER.items():
        actual = getattr(settings, name)
        if isinstance(value, float):
            assert actual == pytest.approx(value, rel=1e-6), name
        else:
            assert actual == value, name
    assert settings.min_density == pytest.approx(0.01)
    assert settings.ray_count > 0
    assert settings.grid_resolution > 1


def test_every_setting_explains_itself():
    props = bpy.types.Scene.bl_rna.properties["ffmg"].fixed_type.bl_rna.properties
    for prop in props:
        if prop.identifier in ("rna_type", "name"):
            continue
        assert len(prop.description) > 20, prop.identifier
        if prop.type in ("INT", "FLOAT"):
            assert prop.hard_min <= prop.soft_min <= prop.default <= prop.soft_max <= prop.hard_max, prop.identifier


def test_hard_limits_clamp_absurd_values():
    settings = bpy.context.scene.ffmg
    settings.snapping_tolerance = -5.0
    assert settings.snapping_tolerance > 0
    settings.deformation_max_iterations = -3
    assert settings.deformation_max_iterations >= 1


def test_sidebar_has_the_ffmg_tab_in_the_order_of_the_work():
    # Only the classes Blender has registered (stale copies from earlier registrations are not).
    panels = [
        cls
        for cls in bpy.types.Panel.__subclasses__()
        if getattr(cls, "bl_category", "") == "FFMG" and getattr(bpy.types, cls.__name__, None) is cls
    ]
    top = sorted((p for p in panels if not getattr(p, "bl_parent_id", "")), key=lambda p: p.bl_order)
    assert [p.bl_label for p in top] == ["Mirror", "Rays and Focal Body", "Foil", "Render"]
    assert all(p.bl_space_type == "VIEW_3D" and p.bl_region_type == "UI" for p in panels)
    children = {p.bl_label for p in panels if getattr(p, "bl_parent_id", "") == "FFMG_PT_foil"}
    assert {"Pressure", "Snapping", "Convergence", "Elasticity"} <= children
    for p in top:
        assert hasattr(bpy.types, p.bl_idname)


def test_disable_and_reenable_in_one_session(extension):
    extension.disable()
    assert not hasattr(bpy.types.Scene, "ffmg")
    assert not hasattr(bpy.types, "FFMG_OT_add_mirror")
    assert not hasattr(bpy.types, "FFMG_PT_mirror")
    extension.enable()
    assert hasattr(bpy.types.Scene, "ffmg")
    assert bpy.ops.ffmg.add_mirror() == {"FINISHED"}
    extension.disable()
    extension.enable()
    assert bpy.context.scene.ffmg.stiffness == pytest.approx(0.01)


def _preset_menu():
    return bpy.types.FFMG_MT_foil_presets


def test_paper_preset_is_shipped_and_restores_the_papers_values(extension):
    presets = extension.module_name + ".panels.presets"
    import importlib

    mod = importlib.import_module(presets)
    path = os.path.join(mod.BUNDLED_DIR, mod.PAPER_PRESET + ".py")
    assert os.path.isfile(path)
    settings = bpy.context.scene.ffmg
    settings.stiffness = 0.2
    settings.pressure_mode = "NORM"
    settings.subdivision_level = 1
    assert bpy.ops.script.execute_preset(filepath=path, menu_idname="FFMG_MT_foil_presets") == {"FINISHED"}
    for name, value in PAPER.items():
        actual = getattr(settings, name)
        assert actual == (pytest.approx(value) if isinstance(value, float) else value), name


def test_user_can_save_a_foil_preset():
    settings = bpy.context.scene.ffmg
    settings.stiffness = 0.123
    assert bpy.ops.ffmg.add_foil_preset(name="Stiff test foil") == {"FINISHED"}
    found = []
    for base in bpy.utils.preset_paths("ffmg/foil"):
        found += [f for f in os.listdir(base) if f.lower().startswith("stiff")]
    assert found
    try:
        settings.stiffness = 0.01
        path = os.path.join(bpy.utils.preset_paths("ffmg/foil")[0], found[0])
        bpy.ops.script.execute_preset(filepath=path, menu_idname="FFMG_MT_foil_presets")
        assert settings.stiffness == pytest.approx(0.123)
    finally:
        for base in bpy.utils.preset_paths("ffmg/foil"):
            for f in os.listdir(base):
                if f.lower().startswith("stiff"):
                    os.remove(os.path.join(base, f))


def _all_panels():
    return sorted(
        (cls for cls in bpy.types.Panel.__subclasses__() if getattr(cls, "bl_category", "") == "FFMG"),
        key=lambda cls: cls.__name__,
    )


def test_every_panel_draws_and_its_labels_fit_the_default_sidebar(clean_scene):
    """Every FFMG panel, with nothing, a mirror, its focal body, a foil and a detector active:
    each operator it draws is registered, each property exists, and each label fits the default
    sidebar width in Blender's UI font (issue 16: "Focal body: 433 cells ≥ 1000 rays (max 9…")."""
    from layout import TooWide, draw, text_width

    panels = _all_panels()
    assert len(panels) >= 12
    clean_scene.ffmg.ray_count, clean_scene.ffmg.grid_resolution = 3000, 16
    clean_scene.ffmg.subdivision_level, clean_scene.ffmg.deformation_max_iterations = 1, 2
    states = {"nothing": None}
    assert bpy.ops.ffmg.add_mirror(shape="CONIC", conic_constant=-0.5) == {"FINISHED"}
    mirror = bpy.context.active_object
    states["mirror"] = mirror
    assert bpy.ops.ffmg.cast_rays() == {"FINISHED"}
    states["focal body"] = bpy.context.active_object
    clean_scene.ffmg.wavelength_nm = 20_000  # long waves on this fast mirror: a quick integral
    assert bpy.ops.ffmg.compute_intensity() == {"FINISHED"}
    states["wave focal body"] = bpy.context.active_object
    bpy.context.view_layer.objects.active = states["focal body"]
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    assert bpy.ops.ffmg.validate_foil() == {"FINISHED"}
    states["foil"] = bpy.context.active_object
    bpy.context.view_layer.objects.active = mirror
    assert bpy.ops.ffmg.add_detector() == {"FINISHED"} and bpy.ops.ffmg.analyze_spot() == {"FINISHED"}
    states["detector"] = bpy.context.active_object
    drawn = 0
    for obj in states.values():
        bpy.context.view_layer.objects.active = obj
        shown = set()
        for membrane in ("TENSION", "EDGE_SPRINGS"):  # the foil's sub-panels show one membrane's settings
            clean_scene.ffmg.membrane = membrane
            shown |= {cls for cls in panels if draw(cls) is not None}
        drawn += len(shown)
    assert drawn >= len(states) * (len(panels) - 1)
    with pytest.raises(TooWide):  # the check can fail: the label the issue found cut off
        draw(
            type(
                "P",
                (),
                {"draw": lambda self, c: self.layout.label(text="Focal body: 433 cells ≥ 1000 rays (max 98,765)")},
            )
        )
    assert text_width("Radius R") < text_width("Radius of curvature")


def test_panels_fail_loudly_on_a_missing_operator_or_property(extension):
    """panels/common.py draws nothing quietly: an unknown operator or property raises."""
    common = importlib.import_module(f"{extension.module_name}.panels.common")
    from layout import Layout

    with pytest.raises(LookupError, match="ffmg.no_such_operator"):
        common.draw_operator(Layout([]), "ffmg.no_such_operator")
    with pytest.raises(AttributeError, match="no_such_setting"):
        common.draw_props(Layout([]), bpy.context.scene.ffmg, ("ray_count", "no_such_setting"))


def test_the_mirror_box_reads_row_by_row(clean_scene):
    """Each name is followed by its own value (issue 16: a grid filled column by column read
    "Radius of curvature | 1.5", "2 | Paraxial focus")."""
    from layout import draw, labels

    assert bpy.ops.ffmg.add_mirror(shape="SPHERICAL", radius_of_curvature=2.0, aperture=1.5) == {"FINISHED"}
    drawn = labels(draw(bpy.types.FFMG_PT_mirror))
    start = drawn.index("Radius R")
    assert drawn[start : start + 6] == ["Radius R", "2", "Aperture D", "1.5", "Paraxial focus", "1"]
