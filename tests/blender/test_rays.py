"""ffmg.cast_rays, add_detector, analyze_spot and optimize_focus in Blender.

Exact optics used here (derived in tests/core/test_optics_trace.py): a sphere of radius R
sends the ray of height h (sin θ = h/R) across its axis at z = R − R/(2 cos θ) from the
vertex; the paraxial focus is at R/2. For a paraboloid every ray passes (0, 0, R/2).
"""

import math

import bpy
import numpy as np
import pytest
from layout import draw, labels
from mathutils import Matrix

R, D = 2.0, 1.0


def _settings(scene, rays=20000, resolution=32):
    scene.ffmg.ray_count = rays
    scene.ffmg.grid_resolution = resolution
    scene.ffmg.draw_ray_count = 50


def _add_mirror(shape="SPHERICAL", **kw):
    assert bpy.ops.ffmg.add_mirror(shape=shape, radius_of_curvature=R, aperture=D, resolution=48, **kw) == {"FINISHED"}
    return bpy.context.active_object


def _activate(obj):
    for o in bpy.context.selected_objects:
        o.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj


def _point_attr(mesh, name):
    attr = mesh.attributes[name]
    out = np.empty(len(attr.data), dtype=np.int32)
    attr.data.foreach_get("value", out)
    return attr, out


def test_cast_rays_leaves_the_focal_body_active_and_exports(clean_scene, tmp_path):
    _settings(clean_scene)
    mirror = _add_mirror()
    path = tmp_path / "rays.npz"
    assert bpy.ops.ffmg.cast_rays(export_path=str(path)) == {"FINISHED"}
    cloud = bpy.context.active_object
    assert cloud is not mirror and cloud.type == "MESH"
    assert len(cloud.data.vertices) > 10 and len(cloud.data.edges) == 0 and len(cloud.data.polygons) == 0
    attr, density = _point_attr(cloud.data, "density")
    assert attr.data_type == "INT" and attr.domain == "POINT"
    floor = math.ceil(clean_scene.ffmg.min_density * 20000)
    assert density.min() >= floor and cloud["ffmg_density_floor"] == floor
    lattr, layer = _point_attr(cloud.data, "layer")
    assert lattr.data_type == "INT" and layer.min() == 0
    assert cloud["ffmg_rays"] == 20000 and cloud["ffmg_hit_fraction"] == pytest.approx(1.0)
    with np.load(path) as z:
        assert sorted(z.files) == sorted(["origin", "hit", "direction", "valid", "source", "segment"])
        hit, d, valid = z["hit"], z["direction"], z["valid"]
    assert valid.all() and len(valid) == 20000
    # Every traced ray crosses the axis where exact optics says.
    h = np.hypot(hit[:, 0], hit[:, 1])
    t = -(hit[:, 0] * d[:, 0] + hit[:, 1] * d[:, 1]) / (d[:, 0] ** 2 + d[:, 1] ** 2)
    z_cross = hit[:, 2] + t * d[:, 2]
    np.testing.assert_allclose(z_cross, R - R / (2 * np.sqrt(1 - (h / R) ** 2)), atol=1e-9 * R)
    # The densest cell lies on the axis, between the marginal crossing and the paraxial focus.
    co = np.empty(len(cloud.data.vertices) * 3, dtype=np.float32)
    cloud.data.vertices.foreach_get("co", co)
    top = co.reshape(-1, 3)[np.argmax(density)]
    cell = cloud["ffmg_cell_size"]
    assert np.hypot(top[0], top[1]) < 2 * cell
    assert R - R / (2 * math.sqrt(1 - (D / 2 / R) ** 2)) - cell < top[2] < R / 2 + cell
    # The validation summary is stored and tight.
    import json

    summary = json.loads(cloud["ffmg_validation"])
    assert summary["max_axial_crossing_error"] < 1e-9 * R
    # A sample of rays is drawn as edges.
    rays = [o for o in bpy.data.objects if o.get("ffmg_rays_of") == mirror.name]
    assert len(rays) == 1 and len(rays[0].data.edges) == 2 * 50


def test_cast_rays_in_world_space_of_a_moved_mirror(clean_scene, tmp_path):
    _settings(clean_scene, 5000, 16)
    mirror = _add_mirror("PARABOLIC")
    mirror.matrix_world = Matrix.Translation((1.0, -2.0, 0.5)) @ Matrix.Rotation(0.7, 4, "X")
    bpy.context.view_layer.update()
    path = tmp_path / "p.npz"
    assert bpy.ops.ffmg.cast_rays(export_path=str(path)) == {"FINISHED"}
    M = np.array(mirror.matrix_world)
    focus = M[:3, :3] @ [0, 0, R / 2] + M[:3, 3]
    with np.load(path) as z:
        hit, d = z["hit"], z["direction"]
    rel = focus - hit
    dist = np.linalg.norm(rel - np.einsum("ij,ij->i", rel, d)[:, None] * d, axis=1)
    # Every ray through the world-space focus (to the float32 precision of Blender's matrix).
    assert dist.max() < 1e-6 * R
    cloud = bpy.context.active_object
    assert cloud["ffmg_trace_path"] == "analytic"
    # The traced-vs-analytical summary works in the mirror's own frame, whatever its placement.
    import json

    summary = json.loads(cloud["ffmg_validation"])
    assert summary["rays_compared"] == 5000
    assert summary["max_distance_from_focus"] < 1e-9 * R


def test_plain_mesh_is_traced_with_interpolated_normals(clean_scene, extension, tmp_path):
    _settings(clean_scene, 5000, 16)
    path = tmp_path / "mesh.npz"
    mirror = _add_mirror()
    surface = extension.core("mirrors").MirrorSurface("SPHERICAL", R, D)
    trace_surface = extension.core("optics.trace").trace_surface
    del mirror["ffmg_mirror"]  # now it is just a mesh
    for tracer in ("BVH", "NUMPY"):
        clean_scene.ffmg.mesh_tracer = tracer
        _activate(mirror)
        assert bpy.ops.ffmg.cast_rays(export_path=str(path)) == {"FINISHED"}
        assert "mesh" in bpy.context.active_object["ffmg_trace_path"]
        with np.load(path) as z:
            o, hit, d, valid = z["origin"], z["hit"], z["direction"], z["valid"]
        # The same rays on the exact sphere (the mirror sits at the origin, unrotated).
        exact = trace_surface(surface, o, np.tile([0.0, 0.0, -1.0], (len(o), 1)))
        ok = valid & exact.valid
        assert ok.mean() > 0.99  # only rays past the polygonal rim miss
        # Vertices are float32 and faces are chords of the sphere: hits within a face's sagitta.
        assert np.abs(hit[ok] - exact.hit[ok]).max() < 1e-4
        cos = np.einsum("ij,ij->i", d[ok], exact.direction[ok])
        assert np.degrees(np.arccos(np.clip(cos, -1, 1))).max() < 0.05


def test_segment_attribute_reaches_the_records(clean_scene, tmp_path):
    _settings(clean_scene, 4000, 16)
    mirror = _add_mirror()
    del mirror["ffmg_mirror"]
    mesh = mirror.data
    centres = np.empty(len(mesh.polygons) * 3, dtype=np.float32)
    mesh.polygons.foreach_get("center", centres)
    r = np.hypot(*centres.reshape(-1, 3)[:, :2].T)
    seg = (r > 0.25).astype(np.int32)
    attr = mesh.attributes.new("segment", "INT", "FACE")
    attr.data.foreach_set("value", seg)
    path = tmp_path / "s.npz"
    assert bpy.ops.ffmg.cast_rays(export_path=str(path)) == {"FINISHED"}
    with np.load(path) as z:
        rh = np.hypot(z["hit"][:, 0], z["hit"][:, 1])
        s = z["segment"]
    clear = np.abs(rh - 0.25) > 0.02
    np.testing.assert_array_equal(s[clear], (rh[clear] > 0.25).astype(int))


def _count_objects():
    return len(bpy.data.objects), len(bpy.data.meshes)


def test_bad_input_is_refused_and_builds_nothing(clean_scene):
    _settings(clean_scene, 2000, 16)
    bpy.ops.object.empty_add()
    before = _count_objects()
    with pytest.raises(RuntimeError, match="not a mesh"):
        bpy.ops.ffmg.cast_rays()
    assert _count_objects() == before
    # A mesh with no faces.
    me = bpy.data.meshes.new("pts")
    me.vertices.add(3)
    me.vertices.foreach_set("co", [0, 0, 0, 1, 0, 0, 0, 1, 0])
    obj = bpy.data.objects.new("pts", me)
    clean_scene.collection.objects.link(obj)
    _activate(obj)
    before = _count_objects()
    with pytest.raises(RuntimeError, match="no faces"):
        bpy.ops.ffmg.cast_rays()
    assert _count_objects() == before
    # A grid too fine for memory, and a ray count beyond it: refused before allocating.
    _add_mirror()
    before = _count_objects()
    clean_scene.ffmg.grid_resolution = 2048
    clean_scene.ffmg.max_memory_mb = 512
    with pytest.raises(RuntimeError, match="MiB"):
        bpy.ops.ffmg.cast_rays()
    clean_scene.ffmg.grid_resolution = 16
    clean_scene.ffmg.ray_count = 50_000_000
    with pytest.raises(RuntimeError, match="MiB"):
        bpy.ops.ffmg.cast_rays()
    assert _count_objects() == before
    # A mirror the light cannot reach: a plain mesh turned edge-on to its own −Z has no footprint.
    clean_scene.ffmg.ray_count = 1000
    bpy.ops.mesh.primitive_plane_add()
    plane = bpy.context.active_object
    me = plane.data
    co = np.empty(len(me.vertices) * 3, dtype=np.float32)
    me.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    co[:, 2], co[:, 1] = co[:, 1], 0.0  # the XZ plane: no extent across local X–Y
    me.vertices.foreach_set("co", co.ravel())
    me.update()
    before = _count_objects()
    with pytest.raises(RuntimeError):
        bpy.ops.ffmg.cast_rays()
    assert _count_objects() == before


def test_detector_spot_and_focus(clean_scene, extension, tmp_path):
    _settings(clean_scene, 20000, 16)
    clean_scene.ffmg.sampling = "HEXAPOLAR"
    mirror = _add_mirror()
    assert bpy.ops.ffmg.add_detector() == {"FINISHED"}
    det = bpy.context.active_object
    assert det["ffmg_detector_of"] == mirror.name
    np.testing.assert_allclose(np.array(det.matrix_world)[:3, 3], [0, 0, R / 2], atol=1e-6)
    table = tmp_path / "tf.csv"
    assert bpy.ops.ffmg.analyze_spot(table_path=str(table)) == {"FINISHED"}
    assert bpy.context.active_object == det
    rms0 = det["ffmg_rms_radius"]
    # RMS at z = R/2 recomputed independently from the exported records.
    _activate(mirror)
    path = tmp_path / "r.npz"
    bpy.ops.ffmg.cast_rays(export_path=str(path))
    with np.load(path) as z:
        hit, d = z["hit"], z["direction"]
    t = (R / 2 - hit[:, 2]) / d[:, 2]
    x = hit[:, :2] + t[:, None] * d[:, :2]
    rms = np.sqrt(((x - x.mean(0)) ** 2).sum(1).mean())
    assert rms0 == pytest.approx(rms, rel=1e-6)
    assert len(det["ffmg_spot_centroid"]) == 3
    assert table.read_text().splitlines()[0].startswith("offset,rms_radius")
    # Best focus: between the marginal crossing and R/2, with a smaller RMS.
    _activate(det)
    assert bpy.ops.ffmg.optimize_focus() == {"FINISHED"}
    z_best = np.array(det.matrix_world)[2, 3]
    z_marg = R - R / (2 * math.sqrt(1 - (D / 2 / R) ** 2))
    assert z_marg < z_best < R / 2
    assert det["ffmg_rms_radius"] < 0.5 * rms0
    # ... and at the closed-form best focus of a uniformly filled aperture.
    analytic = extension.core("optics.analytic")
    surface = extension.core("mirrors").MirrorSurface("SPHERICAL", R, D)
    z_star, rms_star = analytic.analytic_best_focus(surface)
    assert z_best == pytest.approx(z_star, abs=2e-4 * R)
    assert det["ffmg_rms_radius"] == pytest.approx(rms_star, rel=0.03)


def test_detector_needs_a_mirror(clean_scene):
    bpy.ops.object.empty_add()
    with pytest.raises(RuntimeError, match="not a mesh"):
        bpy.ops.ffmg.add_detector()
    bpy.ops.mesh.primitive_cube_add()
    with pytest.raises(RuntimeError, match="not a detector"):
        bpy.ops.ffmg.analyze_spot()


def test_off_axis_sources_and_per_source_spot(clean_scene, tmp_path):
    _settings(clean_scene, 5000, 16)
    mirror = _add_mirror("PARABOLIC")
    assert bpy.ops.ffmg.add_source() == {"FINISHED"}
    src = clean_scene.ffmg_sources[0]
    src.field_angle, src.azimuth, src.ray_count = 2.0, 90.0, 3000
    path = tmp_path / "s.npz"
    assert bpy.ops.ffmg.cast_rays(export_path=str(path)) == {"FINISHED"}
    with np.load(path) as z:
        source, o, hit = z["source"], z["origin"], z["hit"]
    assert (source == 0).sum() == 5000 and (source == 1).sum() == 3000
    inc = hit[source == 1] - o[source == 1]
    inc /= np.linalg.norm(inc, axis=1, keepdims=True)
    a = math.radians(2.0)
    np.testing.assert_allclose(inc, np.tile([0, -math.sin(a), -math.cos(a)], (3000, 1)), atol=1e-12)
    _activate(mirror)
    bpy.ops.ffmg.add_detector()
    det = bpy.context.active_object
    # The paraboloid's on-axis spot is a point; the tilted beam's is not (coma).
    assert bpy.ops.ffmg.analyze_spot(source=0) == {"FINISHED"}
    assert det["ffmg_rms_radius"] < 1e-6
    assert bpy.ops.ffmg.analyze_spot(source=1) == {"FINISHED"}
    assert det["ffmg_rms_radius"] > 1e-4
    c = det["ffmg_spot_centroid"]
    # The chief ray off the vertex reaches z = f at y = −f tan 2° ≈ −0.035 (coma moves the centroid a little).
    assert -0.045 < c[1] < -0.03 and abs(c[0]) < 1e-4
    with pytest.raises(RuntimeError, match="no source 5"):
        bpy.ops.ffmg.analyze_spot(source=5)
    assert bpy.ops.ffmg.remove_source() == {"FINISHED"}
    assert len(clean_scene.ffmg_sources) == 0


def _draw(panel_cls, context):
    log = draw(panel_cls, context)
    return None if log is None else labels(log)


def test_panels_draw_the_last_run(clean_scene):
    _settings(clean_scene, 3000, 16)
    panels = [getattr(bpy.types, n) for n in ("FFMG_PT_rays", "FFMG_PT_rays_settings", "FFMG_PT_rays_results")]
    for p in panels:
        _draw(p, bpy.context)
    assert _draw(bpy.types.FFMG_PT_rays_results, bpy.context)[0] == "No results yet:"
    mirror = _add_mirror()
    bpy.ops.ffmg.cast_rays()
    cloud = bpy.context.active_object
    log = _draw(bpy.types.FFMG_PT_rays_results, bpy.context)
    assert log[log.index("Rays") + 1] == "3,000"
    assert "Traced vs exact" in log and "Marginal, traced" in log
    # a foil shows the run of the cloud it wraps (issue 16: "No results yet" with the foil active)
    clean_scene.ffmg.subdivision_level = 1
    clean_scene.ffmg.deformation_max_iterations = 2
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    log = _draw(bpy.types.FFMG_PT_rays_results, bpy.context)
    assert log[0] == cloud.name and log[log.index("Rays") + 1] == "3,000"
    _activate(mirror)
    bpy.ops.ffmg.add_detector()
    bpy.ops.ffmg.analyze_spot()
    log = _draw(bpy.types.FFMG_PT_rays_results, bpy.context)
    assert "RMS radius" in log
    _draw(bpy.types.FFMG_PT_rays_sources, bpy.context)


@pytest.mark.parametrize("layout", ["RINGS", "HEX", "ARRAY"])
def test_segmented_mirror_segments_reach_the_records(clean_scene, tmp_path, layout):
    _settings(clean_scene, 4000, 16)
    assert bpy.ops.ffmg.add_segmented_mirror(
        layout=layout, shape="PARABOLIC", radius_of_curvature=R, aperture=D, rings=3, tile=0.3, count_x=2, count_y=2
    ) == {"FINISHED"}
    obj = bpy.context.active_object
    n_seg = obj["ffmg_segments"]
    assert n_seg >= 3
    attr = obj.data.attributes["segment"]
    assert attr.domain == "FACE" and attr.data_type == "INT"
    path = tmp_path / "seg.npz"
    assert bpy.ops.ffmg.cast_rays(export_path=str(path)) == {"FINISHED"}
    with np.load(path) as z:
        seg, valid = z["segment"], z["valid"]
    assert set(np.unique(seg[valid])) == set(range(n_seg))
    assert (seg[~valid] == -1).all()
    if layout == "RINGS":
        with np.load(path) as z:
            r = np.hypot(z["hit"][valid, 0], z["hit"][valid, 1])
        clear = (np.abs(r - D / 6) > 0.01) & (np.abs(r - D / 3) > 0.01)
        np.testing.assert_array_equal(seg[valid][clear], np.minimum((r[clear] / (D / 6)).astype(int), 2))


def test_an_edited_mirror_is_traced_as_the_mesh_it_now_is(clean_scene):
    _settings(clean_scene, 2000, 16)
    mirror = _add_mirror()
    bpy.ops.ffmg.cast_rays()
    assert bpy.context.active_object["ffmg_trace_path"] == "analytic"
    co = np.empty(len(mirror.data.vertices) * 3, dtype=np.float32)
    mirror.data.vertices.foreach_get("co", co)
    co[2::3] *= 1.5  # deepen it: no longer the stored sphere
    mirror.data.vertices.foreach_set("co", co)
    mirror.data.update()
    _activate(mirror)
    bpy.ops.ffmg.cast_rays()
    assert "mesh" in bpy.context.active_object["ffmg_trace_path"]
    # A thick mirror is still exact (its back is the front moved by the thickness).
    bpy.ops.ffmg.add_mirror(shape="SPHERICAL", radius_of_curvature=R, aperture=D, thickness=0.05)
    bpy.ops.ffmg.cast_rays()
    assert bpy.context.active_object["ffmg_trace_path"] == "analytic"


def test_keep_grid_makes_the_whole_grid_a_point_cloud(clean_scene):
    _settings(clean_scene, 3000, 12)
    clean_scene.ffmg.keep_grid = True
    mirror = _add_mirror()
    assert bpy.ops.ffmg.cast_rays() == {"FINISHED"}
    cloud = bpy.context.active_object
    grid = [o for o in bpy.data.objects if o.get("ffmg_density_grid_of") == mirror.name]
    assert len(grid) == 1
    _, dens = _point_attr(grid[0].data, "density")
    _, body = _point_attr(cloud.data, "density")
    assert dens.min() >= 1 and len(dens) > len(body)
    assert sorted(dens[dens >= cloud["ffmg_density_floor"]]) == sorted(body)
    pl = grid[0].data.attributes["path_length"]
    assert pl.data_type == "FLOAT"


def test_csv_summary_and_user_box(clean_scene, tmp_path):
    _settings(clean_scene, 3000, 10)
    mirror = _add_mirror()
    bpy.ops.mesh.primitive_cube_add(size=0.2, location=(0.0, 0.0, 0.95))
    box = bpy.context.active_object
    _activate(mirror)
    csv_path, summary_path = tmp_path / "r.csv", tmp_path / "sub" / "v.json"
    assert bpy.ops.ffmg.cast_rays(csv_path=str(csv_path), summary_path=str(summary_path), box_object=box.name) == {
        "FINISHED"
    }
    cloud = bpy.context.active_object
    lines = csv_path.read_text().splitlines()
    assert len(lines) == 3001 and lines[0].startswith("origin_x,origin_y,origin_z,hit_x")
    import json

    summary = json.loads(summary_path.read_text())
    assert summary["shape"] == "SPHERICAL" and summary["rays_compared"] == 3000
    # The grid is the cube: 10 cells along its side of 0.2, centred on it.
    assert list(cloud["ffmg_grid_shape"]) == [10, 10, 10]
    assert cloud["ffmg_cell_size"] == pytest.approx(0.02, rel=1e-6)
    with pytest.raises(RuntimeError, match="no object named"):
        _activate(mirror)
        bpy.ops.ffmg.cast_rays(box_object="nope")


def test_a_flat_shaded_mesh_is_traced_as_facets_and_said_so(clean_scene, capfd):
    _settings(clean_scene, 5000, 16)
    mirror = _add_mirror()
    del mirror["ffmg_mirror"]  # a plain mesh, shaded smooth by Add Mirror
    assert bpy.ops.ffmg.cast_rays() == {"FINISHED"}
    assert mirror["ffmg_faceted_fraction"] == 0.0
    assert "flat facets" not in capfd.readouterr().out
    mirror.data.polygons.foreach_set("use_smooth", [False] * len(mirror.data.polygons))  # Shade Flat
    mirror.data.update()
    _activate(mirror)
    assert bpy.ops.ffmg.cast_rays() == {"FINISHED"}
    assert mirror["ffmg_faceted_fraction"] > 0.9  # (the faces around the pole are nearly coplanar)
    assert "traced as flat facets: Shade Smooth to interpolate normals" in capfd.readouterr().out


def _sun(rotation_deg=(0.0, 0.0, 0.0), angle_deg=0.0):
    data = bpy.data.lights.new("Sun", type="SUN")
    data.angle = math.radians(angle_deg)
    lamp = bpy.data.objects.new("Sun", data)
    bpy.context.scene.collection.objects.link(lamp)
    lamp.rotation_euler = [math.radians(a) for a in rotation_deg]
    bpy.context.view_layer.update()
    return lamp


def test_a_sun_lamp_fixes_the_beam_in_the_world(clean_scene, tmp_path):
    _settings(clean_scene, 3000, 16)
    mirror = _add_mirror("PARABOLIC")
    lamp = _sun((4.0, -3.0, 0.0))  # a few degrees off the mirror's axis
    clean_scene.ffmg.source_object = lamp
    beam = -np.array(lamp.matrix_world)[:3, 2]
    path = tmp_path / "sun.npz"
    for turn in (0.0, 6.0):  # tilting the mirror leaves the light where it was
        mirror.rotation_euler = (math.radians(turn), 0.0, 0.0)
        bpy.context.view_layer.update()
        _activate(mirror)
        assert bpy.ops.ffmg.cast_rays(export_path=str(path)) == {"FINISHED"}
        with np.load(path) as z:
            o, hit, d, valid = z["origin"], z["hit"], z["direction"], z["valid"]
        assert valid.all() and len(o) == 3000
        inc = (hit - o) / np.linalg.norm(hit - o, axis=1, keepdims=True)
        np.testing.assert_allclose(inc, np.tile(beam, (len(o), 1)), atol=1e-9)
        # The law of reflection with the paraboloid's own normal, in the mirror's frame.
        m = np.array(mirror.matrix_world)
        loc = (hit - m[:3, 3]) @ m[:3, :3]
        n = np.stack([-loc[:, 0] / R, -loc[:, 1] / R, np.ones(len(loc))], axis=1)
        n = (n / np.linalg.norm(n, axis=1, keepdims=True)) @ m[:3, :3].T
        want = inc - 2 * np.einsum("ij,ij->i", inc, n)[:, None] * n
        np.testing.assert_allclose(d, want, atol=1e-6)  # Blender's matrices are float32


def test_the_sun_lamps_angle_spreads_the_rays_and_a_lamp_behind_is_refused(clean_scene, tmp_path):
    _settings(clean_scene, 20000, 16)
    mirror = _add_mirror("PARABOLIC")
    clean_scene.ffmg.source_object = _sun(angle_deg=0.53)
    path = tmp_path / "sun.npz"
    assert bpy.ops.ffmg.cast_rays(export_path=str(path)) == {"FINISHED"}
    with np.load(path) as z:
        inc = z["hit"] - z["origin"]
    off = np.degrees(np.arccos(-inc[:, 2] / np.linalg.norm(inc, axis=1)))
    assert 0.99 * 0.265 < off.max() <= 0.265 + 1e-6
    clean_scene.ffmg.source_object = _sun((180.0, 0.0, 0.0))  # shining up, at the mirror's back
    _activate(mirror)
    n_objects = len(bpy.data.objects)
    with pytest.raises(RuntimeError, match="90°"):
        bpy.ops.ffmg.cast_rays()
    assert len(bpy.data.objects) == n_objects


def test_analyze_spot_draws_the_spot_diagram_and_the_through_focus_row(clean_scene, tmp_path):
    _settings(clean_scene, 20000, 16)
    clean_scene.ffmg.sampling = "HEXAPOLAR"
    _add_mirror("PARABOLIC")
    assert bpy.ops.ffmg.add_detector() == {"FINISHED"}
    det = bpy.context.active_object
    png = tmp_path / "spot.png"
    assert bpy.ops.ffmg.analyze_spot(diagram_path=str(png)) == {"FINISHED"}
    for key, path in (("ffmg_spot_diagram", png), ("ffmg_through_focus", tmp_path / "spot_focus.png")):
        image = det[key]
        assert isinstance(image, bpy.types.Image) and image.packed_file is not None
        # Blender reads the PNG back as the same picture it keeps (its rows bottom to top).
        loaded = bpy.data.images.load(str(path))
        assert tuple(loaded.size) == tuple(image.size)
        a = np.empty(len(image.pixels), dtype=np.float32)
        b = np.empty(len(loaded.pixels), dtype=np.float32)
        image.pixels.foreach_get(a)
        loaded.pixels.foreach_get(b)
        assert np.abs(a - b).max() < 1.5 / 255
        bpy.data.images.remove(loaded)
    # A paraboloid on axis focuses perfectly: the encircled radii are rounding-small, 50% inside 80%.
    assert 0 <= det["ffmg_ee50"] <= det["ffmg_ee80"] < 1e-9
    # Analysing again replaces the pictures rather than piling them up.
    n_images = len(bpy.data.images)
    assert bpy.ops.ffmg.analyze_spot() == {"FINISHED"}
    assert len(bpy.data.images) == n_images and det["ffmg_spot_diagram"].name == f"{det.name} Spot Diagram"
    log = labels(draw(bpy.types.FFMG_PT_rays_results, bpy.context))
    assert "Spot diagram" in log and "Through focus" in log and "Encircled 80%" in log
