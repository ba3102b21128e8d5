"""ffmg.add_mirror in Blender: geometry on the exact surface, stored definition, refusals."""

import bpy
import numpy as np
import pytest


def _verts(obj):
    co = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
    obj.data.vertices.foreach_get("co", co)
    return co.reshape(-1, 3).astype(float)


def _world(obj):
    m = np.array(obj.matrix_world)
    return _verts(obj) @ m[:3, :3].T + m[:3, 3]


@pytest.mark.parametrize("R, D", [(2.0, 1.5), (1.0, 1.9), (40.0, 5.0)])
def test_spherical_mirror_on_its_sphere(R, D):
    assert bpy.ops.ffmg.add_mirror(shape="SPHERICAL", radius_of_curvature=R, aperture=D, resolution=24) == {"FINISHED"}
    obj = bpy.context.active_object
    assert obj.type == "MESH"
    v = _verts(obj)
    # |v − (0, 0, R)| = R to float32 precision of the stored coordinates.
    dist = np.linalg.norm(v - [0, 0, R], axis=1)
    assert np.max(np.abs(dist - R)) < max(1e-6 * R, 4 * np.finfo(np.float32).eps * R * 2)
    r = np.linalg.norm(v[:, :2], axis=1)
    assert r.max() == pytest.approx(D / 2, rel=1e-6)
    assert np.min(np.linalg.norm(v, axis=1)) < 1e-7  # the vertex at the origin


def test_parabolic_conic_and_cylindrical_shapes():
    R, D = 2.0, 1.2
    bpy.ops.ffmg.add_mirror(shape="PARABOLIC", radius_of_curvature=R, aperture=D)
    v = _verts(bpy.context.active_object)
    assert np.max(np.abs(v[:, 2] - (v[:, 0] ** 2 + v[:, 1] ** 2) / (2 * R))) < 1e-6 * R
    k = -2.0
    bpy.ops.ffmg.add_mirror(shape="CONIC", radius_of_curvature=R, aperture=D, conic_constant=k)
    v = _verts(bpy.context.active_object)
    r2 = v[:, 0] ** 2 + v[:, 1] ** 2
    assert np.max(np.abs(r2 - 2 * R * v[:, 2] + (1 + k) * v[:, 2] ** 2)) < 1e-6 * R
    bpy.ops.ffmg.add_mirror(shape="CYLINDRICAL", radius_of_curvature=R, aperture=D, length=3.0)
    v = _verts(bpy.context.active_object)
    assert np.max(np.abs(v[:, 0] ** 2 + (v[:, 2] - R) ** 2 - R**2)) < 1e-6 * R
    assert np.abs(v[:, 1]).max() == pytest.approx(1.5)


def test_mirror_remembers_its_exact_surface():
    bpy.ops.ffmg.add_mirror(shape="CONIC", radius_of_curvature=3.0, aperture=1.0, conic_constant=-0.4)
    data = bpy.context.active_object["ffmg_mirror"].to_dict()
    assert data["shape"] == "CONIC"
    assert data["radius_of_curvature"] == pytest.approx(3.0)
    assert data["aperture"] == pytest.approx(1.0)
    assert data["conic_constant"] == pytest.approx(-0.4)


def test_mirror_is_smooth_with_normals_toward_the_concave_side():
    R = 2.0
    bpy.ops.ffmg.add_mirror(shape="SPHERICAL", radius_of_curvature=R, aperture=1.6, resolution=16)
    mesh = bpy.context.active_object.data
    smooth = np.empty(len(mesh.polygons), dtype=bool)
    mesh.polygons.foreach_get("use_smooth", smooth)
    assert smooth.all()
    # Corner normals are the exact sphere normals, pointing at the centre of curvature.
    loop_vert = np.empty(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", loop_vert)
    normals = np.empty(len(mesh.loops) * 3, dtype=np.float32)
    mesh.corner_normals.foreach_get("vector", normals)
    normals = normals.reshape(-1, 3)
    v = _verts(bpy.context.active_object)[loop_vert]
    expected = ([0, 0, R] - v) / R
    # Blender stores custom normals compressed (about 1e-3 rad); exact tracing uses the analytic normal.
    assert np.max(np.linalg.norm(normals - expected, axis=1)) < 2e-3
    poly_n = np.empty(len(mesh.polygons) * 3, dtype=np.float32)
    mesh.polygons.foreach_get("normal", poly_n)
    assert np.all(poly_n.reshape(-1, 3)[:, 2] > 0)


def test_mirror_is_placed_at_the_cursor_with_its_axis_along_local_z():
    bpy.context.scene.cursor.location = (1.0, -2.0, 0.5)
    bpy.ops.ffmg.add_mirror(radius_of_curvature=2.0, aperture=1.0, rotation=(np.pi / 2, 0.0, 0.0))
    obj = bpy.context.active_object
    assert np.allclose(obj.location, (1.0, -2.0, 0.5))
    axis = np.array(obj.matrix_world)[:3, 2]
    assert np.allclose(axis, [0, -1, 0], atol=1e-6)
    # The centre of curvature in world space is R along the world axis from the vertex.
    w = _world(obj)
    assert np.allclose(np.linalg.norm(w - (np.array([1.0, -2.0, 0.5]) + 2.0 * axis), axis=1), 2.0, atol=1e-5)


def test_thick_mirror_is_closed():
    bpy.ops.ffmg.add_mirror(shape="SPHERICAL", radius_of_curvature=2.0, aperture=1.0, thickness=0.05)
    mesh = bpy.context.active_object.data
    import bmesh

    bm = bmesh.new()
    bm.from_mesh(mesh)
    try:
        assert all(e.is_manifold for e in bm.edges)
        assert all(e.is_contiguous for e in bm.edges)
        assert bm.calc_volume(signed=True) > 0
    finally:
        bm.free()


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(shape="SPHERICAL", radius_of_curvature=1.0, aperture=2.5), "wider"),
        (dict(shape="CYLINDRICAL", radius_of_curvature=0.5, aperture=1.0), "wider"),
        (dict(shape="CONIC", radius_of_curvature=1.0, aperture=1.9, conic_constant=0.5), "closes"),
    ],
)
def test_impossible_mirrors_are_refused_and_nothing_is_left(kwargs, message):
    before = set(bpy.data.objects.keys()), len(bpy.data.meshes)
    with pytest.raises(RuntimeError, match=message):
        bpy.ops.ffmg.add_mirror(**kwargs)
    assert (set(bpy.data.objects.keys()), len(bpy.data.meshes)) == before


def test_radius_hard_limit_refuses_non_positive_values():
    # R ≤ 0 cannot even be entered: the property's hard minimum clamps it, and the core
    # refuses it for callers that bypass the property (tests/core/test_mirrors.py).
    prop = bpy.ops.ffmg.add_mirror.get_rna_type().properties["radius_of_curvature"]
    assert prop.hard_min > 0


def test_redo_with_other_settings_rebuilds_the_mirror():
    bpy.ops.ffmg.add_mirror(shape="SPHERICAL", radius_of_curvature=2.0, aperture=1.0, resolution=4)
    n_small = len(bpy.context.active_object.data.vertices)
    bpy.ops.ffmg.add_mirror(shape="SPHERICAL", radius_of_curvature=2.0, aperture=1.0, resolution=8)
    assert len(bpy.context.active_object.data.vertices) > n_small
    assert bpy.ops.ffmg.add_mirror.get_rna_type().bl_rna.identifier
    assert "UNDO" in bpy.types.FFMG_OT_add_mirror.bl_options and "REGISTER" in bpy.types.FFMG_OT_add_mirror.bl_options
