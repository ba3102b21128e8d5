"""ffmg.compute_intensity in Blender: the wave focal body, its images and volume, its refusals.

Exact optics used here: an f/5 paraboloid (R = 2, D = 0.2) lit on axis focuses a perfect
spherical wave at (0, 0, R/2), so its normalised intensity there is 1 and it falls to its first
zero 1.22 λN away across the axis (the Airy pattern; tests/core/test_optics_wave.py checks the core
against it in detail).
"""

import os

import bpy
import numpy as np
import pytest
from layout import draw, labels

LAM = 550e-9


def _paraboloid(scene, resolution=33, rays=4000):
    scene.ffmg.ray_count = rays
    scene.ffmg.grid_resolution = resolution
    scene.ffmg.draw_ray_count = 0
    assert bpy.ops.ffmg.add_mirror(shape="PARABOLIC", radius_of_curvature=2.0, aperture=0.2) == {"FINISHED"}
    return bpy.context.active_object


def _attr(mesh, name, dtype):
    attr = mesh.attributes[name]
    out = np.empty(len(attr.data), dtype=dtype)
    attr.data.foreach_get("value", out)
    return attr, out


def _positions(mesh):
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    return co.reshape(-1, 3).astype(float)


def test_wave_focal_body_of_a_paraboloid_peaks_at_its_focus(clean_scene):
    mirror = _paraboloid(clean_scene)
    assert clean_scene.ffmg.wavelength_nm == pytest.approx(550.0)
    assert clean_scene.ffmg.wave_grid == "FOCUS"
    assert bpy.ops.ffmg.compute_intensity() == {"FINISHED"}
    body = bpy.context.active_object
    assert body is not mirror and body["ffmg_wave_body_of"] == mirror.name
    mesh = body.data
    assert len(mesh.vertices) > 5 and len(mesh.edges) == 0 and len(mesh.polygons) == 0
    iattr, inten = _attr(mesh, "intensity", np.float32)
    dattr, density = _attr(mesh, "density", np.int32)
    assert iattr.data_type == "FLOAT" and iattr.domain == "POINT" and dattr.data_type == "INT"
    # The focus box puts a cell centre on the focus: the perfect mirror's peak, 1.
    peak = body["ffmg_peak_intensity"]
    assert peak == pytest.approx(1.0, abs=0.01)
    assert inten.max() == pytest.approx(peak, rel=1e-5)
    assert inten.min() >= clean_scene.ffmg.intensity_floor * peak * (1 - 1e-6)
    p = _positions(mesh)
    top = p[np.argmax(inten)]
    assert np.hypot(top[0], top[1]) < 1e-9 and top[2] == pytest.approx(1.0, abs=1e-6)
    # Every cell of the body lies within a few Airy radii of the axis; rays pass its brightest cell.
    assert np.hypot(p[:, 0], p[:, 1]).max() < 6 * 1.22 * LAM * 5
    assert density[np.argmax(inten)] > 0
    assert body["ffmg_wave_method"].startswith("surface")
    # The slices through the axis: the brightest pixel is the focus, at 1 after ÷ peak.
    for plane in ("xz", "yz"):
        image = body[f"ffmg_intensity_{plane}"]
        w, h = image.size
        px = np.empty(w * h * 4, dtype=np.float32)
        image.pixels.foreach_get(px)
        grey = px.reshape(h, w, 4)[..., 0]
        assert grey.max() == pytest.approx(1.0, abs=0.02)
        assert image.packed_file is not None


def test_the_panel_shows_the_wave_results_and_the_foil_wraps_the_wave_body(clean_scene):
    _paraboloid(clean_scene, resolution=65)  # cells of an Airy radius: the rings are in the body
    assert "Compute Intensity" not in labels(draw(bpy.types.FFMG_PT_rays_wave))  # a button, not a label
    assert bpy.ops.ffmg.compute_intensity() == {"FINISHED"}
    body = bpy.context.active_object
    text = labels(draw(bpy.types.FFMG_PT_rays_wave))
    assert "Peak (Strehl)" in text and "Wave focal body" in text
    clean_scene.ffmg.subdivision_level = 1
    clean_scene.ffmg.deformation_max_iterations = 2
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    foil = bpy.context.active_object
    assert foil is not body and foil.get("ffmg_cloud") == body


def test_a_mesh_mirror_is_summed_over_its_rays(clean_scene):
    mirror = _paraboloid(clean_scene, resolution=12, rays=3000)
    mirror.modifiers.new("Triangulate", "TRIANGULATE")  # no longer its exact surface: a mesh
    assert bpy.ops.ffmg.compute_intensity() == {"FINISHED"}
    body = bpy.context.active_object
    assert body["ffmg_wave_method"].startswith("rays")
    assert 0 < body["ffmg_peak_intensity"] <= 1.05
    assert body["ffmg_noise_floor"] == pytest.approx(1 / 3000, rel=0.01)


def test_volume_beside_the_saved_blend(clean_scene, extension, tmp_path):
    wave = extension.module.operators.wave
    if wave.openvdb_module() is None:
        pytest.skip(f"Blender {bpy.app.version_string} has no OpenVDB Python module")
    _paraboloid(clean_scene, resolution=17)
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    bpy.context.scene.ffmg.wave_volume = True
    assert bpy.ops.ffmg.compute_intensity() == {"FINISHED"}
    body = bpy.context.active_object
    path = body["ffmg_volume_path"]
    assert os.path.dirname(path) == str(tmp_path) and os.path.getsize(path) > 0
    vol = next(o for o in bpy.data.objects if o.type == "VOLUME")
    vol.data.grids.load()
    assert "intensity" in [g.name for g in vol.data.grids]
    # Voxel (0, 0, 0) sits on the centre of the grid's first cell, voxels are cells.
    bpy.context.view_layer.update()
    m = np.array(vol.matrix_world)
    lo = np.array(body["ffmg_grid_lo"])
    cell = body["ffmg_cell_size"]
    np.testing.assert_allclose(m[:3, 3], lo + 0.5 * cell, rtol=1e-6)
    np.testing.assert_allclose(np.diag(m)[:3], cell, rtol=1e-6)
    shader = next(n for n in vol.data.materials[0].node_tree.nodes if n.type == "PRINCIPLED_VOLUME")
    assert shader.inputs["Density Attribute"].default_value == "intensity"
    # Density × the grid's longest side at the peak: an optical depth of 5.
    depth = shader.inputs["Density"].default_value * max(body["ffmg_grid_shape"]) * cell * body["ffmg_peak_intensity"]
    assert depth == pytest.approx(5.0, rel=1e-4)


def test_bad_input_is_refused_and_builds_nothing(clean_scene):
    before = set(bpy.data.objects)
    with pytest.raises(RuntimeError, match="No active object"):
        bpy.ops.ffmg.compute_intensity()
    bpy.ops.object.camera_add()
    with pytest.raises(RuntimeError, match="not a mesh"):
        bpy.ops.ffmg.compute_intensity()
    bpy.data.objects.remove(bpy.context.active_object)
    # A wavelength as long as the mirror is wide: scalar diffraction from it is meaningless.
    _paraboloid(clean_scene, resolution=9)
    clean_scene.ffmg.wavelength_nm = 1e8  # 0.1 m
    with pytest.raises(RuntimeError, match="wavelengths across"):
        bpy.ops.ffmg.compute_intensity()
    # A deep, fast sphere on the whole ray grid: far too much work, refused before it starts.
    clean_scene.ffmg.wavelength_nm = 550.0
    clean_scene.ffmg.wave_grid = "RAYS"
    clean_scene.ffmg.grid_resolution = 48
    assert bpy.ops.ffmg.add_mirror(shape="SPHERICAL", radius_of_curvature=2.0, aperture=1.0) == {"FINISHED"}
    n = len(bpy.data.objects)
    with pytest.raises(RuntimeError, match="evaluations"):
        bpy.ops.ffmg.compute_intensity()
    assert len(bpy.data.objects) == n
    assert not [o for o in bpy.data.objects if o not in before and "Wave" in o.name]
    assert not [i for i in bpy.data.images if "Intensity" in i.name]


def test_the_wavelength_follows_the_scenes_unit_scale(clean_scene):
    """Millimetre units (Unit Scale 0.001): a 2000 × 200 unit paraboloid is the f/5 paraboloid of
    2 m and 0.2 m, so at 550 nm its focus is the same Airy pattern, 1.22 λN = 3.355 µm = 0.003355
    units to the first zero: the focus box is sized by it and the peak is 1."""
    clean_scene.unit_settings.scale_length = 0.001
    clean_scene.ffmg.ray_count, clean_scene.ffmg.grid_resolution, clean_scene.ffmg.draw_ray_count = 4000, 33, 0
    assert bpy.ops.ffmg.add_mirror(shape="PARABOLIC", radius_of_curvature=2000.0, aperture=200.0) == {"FINISHED"}
    assert bpy.ops.ffmg.compute_intensity() == {"FINISHED"}
    body = bpy.context.active_object
    assert body["ffmg_wavelength"] == pytest.approx(550e-6, rel=1e-6)  # in units (mm; Unit Scale is a float32)
    assert body["ffmg_peak_intensity"] == pytest.approx(1.0, abs=0.01)
    p = _positions(body.data)
    # The box is 12 Airy radii across: every cell of the body lies within 6 of the axis.
    assert np.hypot(p[:, 0], p[:, 1]).max() < 6 * 1.22 * 550e-6 * 5
