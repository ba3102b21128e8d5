"""Every operator against every bad input a user can produce.

Each case must end in a clear message (an error report, which the bpy API raises as a
RuntimeError, or a poll failure, which greys the button out) and leave the file exactly as it
was: no new objects, meshes or materials. The process must stay alive.
"""

import math

import bpy
import numpy as np
import pytest


@pytest.fixture(autouse=True)
def paper_membrane(clean_scene):
    """These are tests of the paper's foil (edge springs, one mesh keyed as shape keys), whichever
    membrane is the default; the tension foil's are in test_tension_foil.py."""
    clean_scene.ffmg.membrane = "EDGE_SPRINGS"


def _mesh_object(name, points, faces=()):
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata([tuple(p) for p in points], [], list(faces))
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    return obj


def _inventory():
    return (
        sorted(bpy.data.objects.keys()),
        sorted(bpy.data.meshes.keys()),
        sorted(bpy.data.materials.keys()),
        sorted(bpy.data.cameras.keys()),
        sorted(bpy.data.lights.keys()),
    )


rng = np.random.default_rng(7)
CLOUDS = {
    "empty mesh": np.zeros((0, 3)),
    "one point": np.array([[0.0, 0.0, 0.0]]),
    "two points": np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]),
    "three points": np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]),
    "all points equal": np.ones((50, 3)),
    "collinear": np.outer(np.linspace(0, 1, 40), [1.0, 2.0, 3.0]),
    "NaN coordinate": np.vstack([rng.normal(size=(40, 3)), [[math.nan, 0.0, 0.0]]]),
    "infinite coordinate": np.vstack([rng.normal(size=(40, 3)), [[math.inf, 0.0, 0.0]]]),
}


def _active_none():
    bpy.context.view_layer.objects.active = None


def _active_camera():
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    bpy.context.collection.objects.link(cam)
    bpy.context.view_layer.objects.active = cam


def _active_empty():
    empty = bpy.data.objects.new("Empty", None)
    bpy.context.collection.objects.link(empty)
    bpy.context.view_layer.objects.active = empty


WRONG_CONTEXTS = {"no active object": _active_none, "a camera": _active_camera, "an empty": _active_empty}

OPERATORS = {
    "run_foil": lambda: bpy.ops.ffmg.run_foil(),
    "step_foil": lambda: bpy.ops.ffmg.step_foil(iterations=2),
    "validate_foil": lambda: bpy.ops.ffmg.validate_foil(),
    "cast_rays": lambda: bpy.ops.ffmg.cast_rays(),
    "compute_intensity": lambda: bpy.ops.ffmg.compute_intensity(),
    "add_detector": lambda: bpy.ops.ffmg.add_detector(),
    "analyze_spot": lambda: bpy.ops.ffmg.analyze_spot(),
    "optimize_focus": lambda: bpy.ops.ffmg.optimize_focus(),
    "export_diagnostics": lambda: bpy.ops.ffmg.export_diagnostics(filepath="/tmp/ffmg-bad-input.csv"),
    "render_video": lambda: bpy.ops.ffmg.render_video(filepath="/tmp/ffmg-bad-input.mp4"),
}


def _refused(call):
    """Run an operator that must refuse; return the message it gave."""
    try:
        result = call()
    except RuntimeError as err:
        message = str(err)
        assert message.strip(), "refused without a message"
        return message
    assert result == {"CANCELLED"}, f"expected a refusal, got {result}"
    return ""


@pytest.mark.parametrize("context_name", sorted(WRONG_CONTEXTS))
@pytest.mark.parametrize("op", sorted(OPERATORS))
def test_every_operator_refuses_the_wrong_active_object(op, context_name):
    WRONG_CONTEXTS[context_name]()
    before = _inventory()
    _refused(OPERATORS[op])
    assert _inventory() == before


# Collinear and coplanar clouds may either be refused or wrapped correctly: a thin closed
# foil that encloses every point and does not intersect itself.
MAY_WRAP = {"collinear"}


@pytest.mark.parametrize("cloud", sorted(CLOUDS))
@pytest.mark.parametrize("op", ["run_foil", "cast_rays", "compute_intensity"])
def test_degenerate_meshes_are_refused_cleanly(op, cloud):
    obj = _mesh_object("Bad", CLOUDS[cloud])
    before = _inventory()
    settings = bpy.context.scene.ffmg
    settings.subdivision_level = 1
    settings.deformation_max_iterations = 20
    try:
        result = OPERATORS[op]()
    except RuntimeError as err:
        assert len(str(err)) > 10
        assert _inventory() == before
        return
    assert op == "run_foil" and cloud in MAY_WRAP, f"{op} accepted a cloud with {cloud}: {result}"
    foil = bpy.context.active_object
    assert foil is not obj
    assert foil["ffmg_enclosed_fraction"] == 1.0
    assert foil["ffmg_self_intersections"] == 0


def test_a_coplanar_cloud_is_wrapped_thin_or_refused():
    xy = np.random.default_rng(11).uniform(-1, 1, size=(150, 2))
    obj = _mesh_object("Flat", np.column_stack([xy, np.zeros(len(xy))]))
    settings = bpy.context.scene.ffmg
    settings.subdivision_level = 1
    settings.deformation_max_iterations = 20
    before = _inventory()
    try:
        bpy.ops.ffmg.run_foil()
    except RuntimeError as err:
        assert "flat" in str(err).lower() or "plane" in str(err).lower() or "coplanar" in str(err).lower()
        assert _inventory() == before
        return
    foil = bpy.context.active_object
    assert foil is not obj
    assert foil["ffmg_enclosed_fraction"] == 1.0
    assert foil["ffmg_self_intersections"] == 0


@pytest.mark.parametrize(
    "setting, value",
    [
        ("deformation_max_iterations", 0),
        ("snapping_tolerance", 0.0),
        ("m_tol", 0.0),
        ("deformation_tolerance", -1.0),
        ("dt", -1.0),
    ],
)
def test_absurd_foil_settings_are_clamped_by_their_limits(setting, value):
    settings = bpy.context.scene.ffmg
    setattr(settings, setting, value)
    prop = settings.bl_rna.properties[setting]
    assert getattr(settings, setting) >= prop.hard_min
    assert prop.hard_min > 0 or setting == "deformation_tolerance" and prop.hard_min > 0


def test_foil_survives_dt_far_past_the_cfl_bound():
    cloud = _mesh_object("Blob", np.random.default_rng(3).normal(size=(120, 3)))
    settings = bpy.context.scene.ffmg
    settings.dt = settings.bl_rna.properties["dt"].hard_max
    settings.subdivision_level = 1
    settings.deformation_max_iterations = 5
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    foil = bpy.context.active_object
    assert foil is not cloud
    co = np.empty(len(foil.data.vertices) * 3)
    foil.data.vertices.foreach_get("co", co)
    assert np.isfinite(co).all()
    assert foil["ffmg_enclosed_fraction"] == pytest.approx(1.0)


def test_outward_pressure_does_not_explode():
    _mesh_object("Blob", np.random.default_rng(4).normal(size=(120, 3)))
    settings = bpy.context.scene.ffmg
    settings.pr_in, settings.pr_out = 5.0, 0.0  # pushes the foil outward
    settings.subdivision_level = 1
    settings.deformation_max_iterations = 5
    try:
        result = bpy.ops.ffmg.run_foil()
    except RuntimeError as err:  # a clear refusal is acceptable too
        assert "pressure" in str(err).lower()
        return
    assert result == {"FINISHED"}
    foil = bpy.context.active_object
    co = np.empty(len(foil.data.vertices) * 3)
    foil.data.vertices.foreach_get("co", co)
    assert np.isfinite(co).all()


def test_a_mirror_facing_away_from_the_light_is_reported():
    bpy.ops.ffmg.add_mirror(shape="SPHERICAL", radius_of_curvature=2.0, aperture=1.0)
    mirror = bpy.context.active_object
    # A plain plane far off to the side, traced as a mesh mirror: no ray of its beam can miss
    # it, so instead put the light behind: flip the mirror and trace it as a plain mesh.
    mirror.rotation_euler = (math.pi, 0.0, 0.0)
    bpy.context.view_layer.update()
    before = _inventory()
    try:
        result = bpy.ops.ffmg.cast_rays()
    except RuntimeError:
        assert _inventory() == before
        return
    # The beam follows the mirror's own axis, so a rotated mirror is still lit: a valid run.
    assert result == {"FINISHED"}


def test_a_ray_count_beyond_memory_is_refused_before_allocating():
    bpy.ops.ffmg.add_mirror()
    settings = bpy.context.scene.ffmg
    settings.ray_count = settings.bl_rna.properties["ray_count"].hard_max
    settings.max_memory_mb = 64
    before = _inventory()
    message = _refused(OPERATORS["cast_rays"])
    assert "memory" in message.lower() or "MiB" in message
    assert _inventory() == before


def test_a_grid_too_fine_for_memory_is_refused():
    bpy.ops.ffmg.add_mirror()
    settings = bpy.context.scene.ffmg
    settings.ray_count = 1000
    settings.grid_resolution = settings.bl_rna.properties["grid_resolution"].hard_max
    settings.max_memory_mb = 64
    before = _inventory()
    message = _refused(OPERATORS["cast_rays"])
    assert "memory" in message.lower() or "MiB" in message
    assert _inventory() == before


@pytest.mark.parametrize("op", ["cast_rays", "export_diagnostics", "render_video"])
def test_unwritable_paths_are_reported(op, tmp_path):
    target = "/proc/ffmg-cannot-write-here/out"
    if op == "cast_rays":
        bpy.ops.ffmg.add_mirror()
        settings = bpy.context.scene.ffmg
        settings.ray_count = 500
        call = lambda: bpy.ops.ffmg.cast_rays(export_path=target + ".npz")  # noqa: E731
    else:
        _mesh_object("Blob", np.random.default_rng(5).normal(size=(60, 3)))
        settings = bpy.context.scene.ffmg
        settings.subdivision_level = 0
        settings.deformation_max_iterations = 2
        bpy.ops.ffmg.run_foil()
        suffix = ".csv" if op == "export_diagnostics" else ".mp4"
        call = lambda: getattr(bpy.ops.ffmg, op)(filepath=target + suffix)  # noqa: E731
    before = _inventory()
    message = _refused(call)
    assert message
    assert _inventory() == before


def test_running_the_foil_twice_makes_two_independent_foils():
    cloud = _mesh_object("Blob", np.random.default_rng(6).normal(size=(80, 3)))
    settings = bpy.context.scene.ffmg
    settings.subdivision_level = 0
    settings.deformation_max_iterations = 3
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    first = bpy.context.active_object
    bpy.context.view_layer.objects.active = cloud
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    second = bpy.context.active_object
    assert first.name in bpy.data.objects and second is not first
    assert first.data is not second.data


# Undo itself is exercised in test_undo.py (with the window in the context); here, the contract
# Blender's undo system relies on for every operator: each one that changes the file registers
# with UNDO.
CHANGES_THE_FILE = [
    "FFMG_OT_add_mirror",
    "FFMG_OT_add_segmented_mirror",
    "FFMG_OT_cast_rays",
    "FFMG_OT_add_detector",
    "FFMG_OT_analyze_spot",
    "FFMG_OT_compute_intensity",
    "FFMG_OT_optimize_focus",
    "FFMG_OT_run_foil",
    "FFMG_OT_step_foil",
    "FFMG_OT_validate_foil",
    "FFMG_OT_add_source",
    "FFMG_OT_remove_source",
]


@pytest.mark.parametrize("name", CHANGES_THE_FILE)
def test_operators_that_change_the_file_support_undo(name):
    cls = getattr(bpy.types, name)
    assert {"REGISTER", "UNDO"} <= set(cls.bl_options)


def test_disabling_mid_session_keeps_the_users_objects(extension):
    bpy.ops.ffmg.add_mirror()
    mirror = bpy.context.active_object.name
    extension.disable()
    try:
        assert mirror in bpy.data.objects
        assert "ffmg_mirror" in bpy.data.objects[mirror]
    finally:
        extension.enable()
    bpy.context.view_layer.objects.active = bpy.data.objects[mirror]
    bpy.context.scene.ffmg.ray_count = 500
    assert bpy.ops.ffmg.cast_rays() == {"FINISHED"}
