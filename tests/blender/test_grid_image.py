"""ffmg.cast_rays(grid_output='IMAGE'): the whole density grid kept as a packed float image.

The atlas layout is restated here independently of the operator: cell (i, j, k) of an
nx × ny × nz grid is pixel (x, y) = (c·nx + i, (rows − 1 − r)·ny + j) of the image, with
tile k in column c = k % columns and row r = k // columns from the top; Blender stores
pixels bottom row first. The pixel's R, G and B are counts[i, j, k] ÷ the grid's highest
count, alpha is 1; pixels of no cell are 0.
"""

import importlib

import bpy
import numpy as np
import pytest
from layout import draw, labels

R, D = 2.0, 1.0


def _settings(scene, rays=4000, resolution=16):
    scene.ffmg.ray_count = rays
    scene.ffmg.grid_resolution = resolution
    scene.ffmg.draw_ray_count = 0


def _mirror():
    assert bpy.ops.ffmg.add_mirror(radius_of_curvature=R, aperture=D, resolution=32) == {"FINISHED"}
    return bpy.context.active_object


def _activate(obj):
    bpy.context.view_layer.objects.active = obj  # cast_rays traces the active object


def _counts(extension, scene, mirror, box=None):
    """The core's density grid for the same mirror, settings and box (the rays are seeded)."""
    cast = extension.core("optics.cast")
    settings = importlib.import_module(f"{extension.module_name}.settings")
    surface = importlib.import_module(f"{extension.module_name}.operators.mirror").mirror_surface_of(mirror)
    result = cast.cast_surface(surface, np.array(mirror.matrix_world), settings.ray_params(scene), box=box)
    return result.density


def _pixels(image):
    w, h = image.size
    out = np.empty(w * h * 4, dtype=np.float32)
    image.pixels.foreach_get(out)
    return out.reshape(h, w, 4)


def _grid_from_pixels(px, shape, columns, rows):
    nx, ny, nz = shape
    grid = np.empty(shape, dtype=np.float64)
    covered = np.zeros(px.shape[:2], dtype=bool)
    for k in range(nz):
        c, r = k % columns, k // columns
        x0, y0 = c * nx, (rows - 1 - r) * ny
        tile = px[y0 : y0 + ny, x0 : x0 + nx, 0]  # rows are y, columns x
        grid[:, :, k] = tile.T
        covered[y0 : y0 + ny, x0 : x0 + nx] = True
    return grid, covered


def _census():
    return len(bpy.data.objects), len(bpy.data.meshes), len(bpy.data.images)


@pytest.mark.parametrize("box_size", [None, (0.2, 0.3, 0.5)])
def test_grid_image_holds_the_cores_counts(extension, clean_scene, box_size):
    _settings(clean_scene, 4000, 10 if box_size else 16)
    mirror = _mirror()
    box = None
    kwargs = {}
    if box_size:  # a box of unequal sides: nx, ny and nz all differ
        bpy.ops.mesh.primitive_cube_add(size=1.0, location=(0.0, 0.0, 0.95), scale=box_size)
        cube = bpy.context.active_object
        # The world box exactly as the operator reads it (float64 from the object's bound box).
        trace = extension.core("optics.trace")
        corners = trace.transform_points(np.array(cube.matrix_world), np.array([tuple(c) for c in cube.bound_box]))
        box = (corners.min(axis=0), corners.max(axis=0))
        kwargs["box_object"] = cube.name
        _activate(mirror)
    assert bpy.ops.ffmg.cast_rays(grid_output="IMAGE", **kwargs) == {"FINISHED"}
    cloud = bpy.context.active_object
    image = cloud["ffmg_grid_image"]
    assert image.name == f"{cloud.name} Density" and image["ffmg_focal_body"] == cloud.name
    assert image.is_float and image.packed_file is not None and image.users >= 1

    core = _counts(extension, clean_scene, mirror, box)
    counts = core.counts
    shape = tuple(image["ffmg_grid_shape"])
    assert shape == counts.shape == tuple(cloud["ffmg_grid_shape"])
    if box_size:
        assert len(set(shape)) == 3
    np.testing.assert_allclose(image["ffmg_grid_lo"], core.grid.lo, atol=1e-9)
    assert image["ffmg_cell_size"] == pytest.approx(core.grid.cell)
    peak = image["ffmg_max_density"]
    assert peak == counts.max() == cloud["ffmg_max_density"]

    columns, rows = image["ffmg_atlas_columns"], image["ffmg_atlas_rows"]
    assert columns * rows >= shape[2] > (rows - 1) * columns
    px = _pixels(image)
    assert px.shape == (rows * shape[1], columns * shape[0], 4)
    grid, covered = _grid_from_pixels(px, shape, columns, rows)
    np.testing.assert_array_equal(np.rint(grid * peak).astype(np.int64), counts)
    assert np.all(px[..., 0] == px[..., 1]) and np.all(px[..., 0] == px[..., 2]) and np.all(px[..., 3] == 1.0)
    assert np.all(px[~covered, :3] == 0.0)
    # The focal body's cells are the image's brightest: every one at or above the floor.
    floor = cloud["ffmg_density_floor"]
    assert int((np.rint(grid * peak) >= floor).sum()) == len(cloud.data.vertices)


def test_grid_image_survives_save_and_reload(clean_scene, tmp_path):
    _settings(clean_scene)
    _mirror()
    assert bpy.ops.ffmg.cast_rays(grid_output="IMAGE") == {"FINISHED"}
    cloud_name = bpy.context.active_object.name
    before = _pixels(bpy.context.active_object["ffmg_grid_image"])
    path = str(tmp_path / "grid.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    image = bpy.data.objects[cloud_name]["ffmg_grid_image"]
    assert image is not None and image.packed_file is not None
    np.testing.assert_array_equal(_pixels(image), before)


def test_no_image_unless_asked_and_the_choice_is_not_remembered(clean_scene):
    _settings(clean_scene)
    mirror = _mirror()
    images = len(bpy.data.images)
    assert bpy.ops.ffmg.cast_rays() == {"FINISHED"}
    assert len(bpy.data.images) == images and "ffmg_grid_image" not in bpy.context.active_object
    _activate(mirror)
    assert bpy.ops.ffmg.cast_rays(grid_output="IMAGE") == {"FINISHED"}
    assert len(bpy.data.images) == images + 1
    _activate(mirror)
    assert bpy.ops.ffmg.cast_rays() == {"FINISHED"}  # SKIP_SAVE: the scene's setting decides again
    assert clean_scene.ffmg.grid_output == "NONE"
    assert len(bpy.data.images) == images + 1


def test_scene_setting_decides_when_the_operator_is_not_told(clean_scene):
    _settings(clean_scene)
    _mirror()
    clean_scene.ffmg.grid_output = "IMAGE"
    assert bpy.ops.ffmg.cast_rays() == {"FINISHED"}
    assert bpy.context.active_object.get("ffmg_grid_image") is not None


def test_too_large_an_image_is_refused_before_anything_is_built(extension, clean_scene, monkeypatch):
    grid_image = importlib.import_module(f"{extension.module_name}.operators.grid_image")
    with pytest.raises(extension.core("optics.errors").OpticsError, match="MiB"):
        grid_image.density_atlas(np.zeros((64, 64, 64), dtype=np.int32), max_memory_mb=1.0)
    with pytest.raises(extension.core("optics.errors").OpticsError, match="wider than"):
        grid_image.check_atlas((2048, 2048, 2048), max_memory_mb=1e9)
    _settings(clean_scene)
    _mirror()
    monkeypatch.setattr(grid_image, "MAX_IMAGE_SIDE", 8)
    before = _census()
    with pytest.raises(RuntimeError, match="lower the grid resolution"):
        bpy.ops.ffmg.cast_rays(grid_output="IMAGE")
    assert _census() == before


class _FailingImages:
    """bpy.data.images whose images cannot be packed (as when Blender runs out of memory)."""

    def __init__(self):
        self.made = []

    def new(self, *args, **kwargs):
        image = bpy.data.images.new(*args, **kwargs)
        self.made.append(image.name)
        return _Unpackable(image)

    def remove(self, image):
        bpy.data.images.remove(image.real)


class _Unpackable:
    def __init__(self, image):
        object.__setattr__(self, "real", image)

    def __getattr__(self, name):
        if name == "pack":

            def fail():
                raise RuntimeError("out of memory")

            return fail
        return getattr(self.real, name)


def test_a_failing_image_leaves_nothing_half_built(extension, clean_scene, monkeypatch):
    grid_image = importlib.import_module(f"{extension.module_name}.operators.grid_image")
    images = _FailingImages()
    fake_bpy = type("bpy", (), {"data": type("data", (), {"images": images})()})()
    monkeypatch.setattr(grid_image, "bpy", fake_bpy)
    _settings(clean_scene)
    _mirror()
    before = _census()
    with pytest.raises(RuntimeError, match="Could not keep the grid as an image"):
        bpy.ops.ffmg.cast_rays(grid_output="IMAGE")
    assert images.made and _census() == before
    assert not any(name in bpy.data.images for name in images.made)


def _draw(panel_cls):
    return draw(panel_cls, bpy.context)


def test_rays_panel_offers_the_grid_image_and_shows_it(clean_scene):
    _settings(clean_scene)
    log = _draw(bpy.types.FFMG_PT_rays_settings)
    assert ("prop", "grid_output") in log  # drawn with the other grid settings
    _mirror()
    assert bpy.ops.ffmg.cast_rays(grid_output="IMAGE") == {"FINISHED"}
    image = bpy.context.active_object["ffmg_grid_image"]
    assert f"Image: {image.size[0]}×{image.size[1]}" in labels(_draw(bpy.types.FFMG_PT_rays_results))
