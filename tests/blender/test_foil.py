"""The foil in Blender: run_foil, step_foil, frames, history curves, diagnostics, validate_foil, render_video.

Every check compares against something computed independently in the test: the core's own
on_iteration positions, bmesh volumes, a winding number and BVH overlaps written here, the MP4's
sample table.
"""

from __future__ import annotations

import csv
import dataclasses
import importlib
import os
import struct

import bmesh  # conftest imported bpy first
import bpy
import numpy as np
import pytest
from layout import draw, labels
from mathutils.bvhtree import BVHTree
from objects import cloud as _cloud

ITERATIONS = 15


@pytest.fixture(autouse=True)
def paper_membrane(clean_scene):
    """These are tests of the paper's foil (edge springs, one mesh keyed as shape keys), whichever
    membrane is the default; the tension foil's are in test_tension_foil.py."""
    clean_scene.ffmg.membrane = "EDGE_SPRINGS"


def _ops(extension, name):
    return importlib.import_module(f"{extension.module_name}.operators.{name}")


def _settings(scene, iterations=ITERATIONS):
    s = scene.ffmg
    s.subdivision_level = 1
    s.deformation_max_iterations = iterations


def _world(obj):
    """The cloud object's vertices in world space, as Blender stores them (float32 local coordinates)."""
    co = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
    obj.data.vertices.foreach_get("co", co)
    m = np.array(obj.matrix_world)
    return co.reshape(-1, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3]


def _blob(n=160, seed=1):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3)) * [1.0, 1.6, 0.6]
    p[: n // 4, 2] -= 1.2 * np.abs(p[: n // 4, 0])  # a dent, so the foil has something to follow
    return p


def _core_run(extension, scene, points, iterations=ITERATIONS):
    """The core's positions per iteration (world = cloud coordinates), captured by its own callback."""
    foil = extension.core("foil")
    params = _ops(extension, "foil_run").foil_params(scene)
    params = dataclasses.replace(params, deformation_max_iterations=iterations)
    captured = {}

    def cb(k, x, stats):
        captured[k] = (np.array(x), stats["volume"])

    result = foil.wrap(points, params, on_iteration=cb)
    return captured, result


def _evaluated(obj):
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    mesh = ev.to_mesh()
    try:
        co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
        bm = bmesh.new()
        bm.from_mesh(mesh)
        vol = bm.calc_volume(signed=True)
        bm.free()
    finally:
        ev.to_mesh_clear()
    m = np.array(obj.matrix_world)
    return co.reshape(-1, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3], vol


def _check_frames(scene, foil, captured, frame_start, upto=None):
    for k, (x, _) in sorted(captured.items()):
        if upto is not None and k > upto:
            break
        scene.frame_set(frame_start + k)
        got, _ = _evaluated(foil)
        assert len(got) >= len(x)
        np.testing.assert_allclose(got[: len(x)], x, atol=2e-5 * (1 + np.abs(x).max()), err_msg=f"iteration {k}")


@pytest.fixture
def run(extension, clean_scene):
    scene = clean_scene
    _settings(scene)
    scene.frame_start = 5
    points = _blob() + [2.0, -1.0, 0.5]
    cloud = _cloud(scene, points)
    cloud.location = (0.5, 0.0, -0.25)  # the cloud is taken in world space
    bpy.context.view_layer.update()
    world = _world(cloud)
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    foil = bpy.context.active_object
    return scene, cloud, foil, world


def test_run_foil_keys_every_iteration(extension, run):
    scene, cloud, foil, world = run
    assert foil is not cloud and foil.type == "MESH"
    assert np.allclose(np.array(foil.matrix_world), np.eye(4))
    assert foil.data.materials[0].diffuse_color[3] < 1.0
    captured, result = _core_run(extension, scene, world)
    k_last = result.iterations
    assert foil["ffmg_iterations"] == k_last
    assert scene.frame_end == 5 + k_last
    assert len(foil.data.shape_keys.key_blocks) == k_last + 1
    assert foil["ffmg_enclosed_fraction"] == 1.0 and foil["ffmg_self_intersections"] == 0
    assert foil["ffmg_cloud"] == cloud
    assert len(foil.data.vertices) == len(result.vertices)
    _check_frames(scene, foil, captured, 5)
    scene.frame_set(scene.frame_end + 10)  # after the range: the result holds
    got, _ = _evaluated(foil)
    np.testing.assert_allclose(got, result.vertices, atol=1e-4)


def test_time_stepping_setting_reaches_the_core(extension, clean_scene):
    """The sidebar's time_stepping choice is the one the core runs: with the paper's explicit
    Euler the keyed frames are the core's explicit run, and they differ from the implicit one."""
    scene = clean_scene
    _settings(scene)
    points = _blob()
    cloud = _cloud(scene, points)
    world = _world(cloud)
    volumes = {}
    for scheme in ("EXPLICIT", "IMPLICIT"):
        scene.ffmg.time_stepping = scheme
        bpy.context.view_layer.objects.active = cloud
        assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
        foil = bpy.context.active_object
        captured, result = _core_run(extension, scene, world)
        _check_frames(scene, foil, captured, scene.frame_start)
        assert foil["ffmg_enclosed_fraction"] == 1.0 and foil["ffmg_self_intersections"] == 0
        volumes[scheme] = captured[max(captured)][1]
    assert volumes["IMPLICIT"] != pytest.approx(volumes["EXPLICIT"], rel=1e-3)


def test_history_curves_agree_with_mesh_volume(extension, run):
    scene, _, foil, world = run
    compat = _ops(extension, "compat")
    k_last = foil["ffmg_iterations"]
    for prop in (
        "ffmg_volume",
        "ffmg_area",
        "ffmg_min_angle",
        "ffmg_max_point_distance",
        "ffmg_mean_nn_distance",
        "ffmg_max_displacement",
        "ffmg_fixed_vertices",
    ):
        curve = compat.find_fcurve(foil, f'["{prop}"]')
        assert curve is not None, prop
        keys = compat.keys_of(curve)
        assert len(keys) == k_last + 1, prop
        np.testing.assert_array_equal(keys[:, 0], 5 + np.arange(k_last + 1))
    if bpy.app.version >= (4, 4):  # slotted actions: the curves live in the slot's channel bag (5.0's only way)
        assert compat._channelbag(foil.animation_data) is not None
        assert compat._channelbag(foil.data.shape_keys.animation_data) is not None
    keys = compat.keys_of(compat.find_fcurve(foil, '["ffmg_volume"]'))
    for frame, value in keys:
        scene.frame_set(int(frame))
        _, vol = _evaluated(foil)
        assert vol == pytest.approx(value, rel=1e-4), frame
        assert foil["ffmg_volume"] == pytest.approx(value, rel=1e-6)  # the curve drives the property
    assert keys[-1, 1] < keys[0, 1]  # the foil contracted
    # the smallest corner angle and the farthest vertex from the cloud, from the mesh itself
    scene.frame_set(int(keys[-1, 0]))
    verts, _ = _evaluated(foil)
    faces = _faces(foil.data)
    a, b, c = (verts[faces[:, i]].astype(np.float64) for i in range(3))
    angles = [
        np.degrees(np.arctan2(np.linalg.norm(np.cross(q - p, r - p), axis=1), np.einsum("ij,ij->i", q - p, r - p)))
        for p, q, r in ((a, b, c), (b, c, a), (c, a, b))
    ]
    assert foil["ffmg_min_angle"] == pytest.approx(float(np.min(angles)), abs=0.05)
    far = np.sqrt(((verts[:, None, :] - world[None, :, :]) ** 2).sum(axis=2).min(axis=1)).max()
    assert foil["ffmg_max_point_distance"] == pytest.approx(float(far), rel=1e-3, abs=1e-6)


def test_save_reload_and_step(extension, run, tmp_path):
    scene, cloud, foil, world = run
    name = foil.name
    captured, result = _core_run(extension, scene, world)
    path = str(tmp_path / "foil.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    scene = bpy.context.scene
    foil = bpy.data.objects[name]
    _check_frames(scene, foil, captured, 5)
    # step after reload: continues from the stored state with the current settings
    core = extension.core("foil")
    state = core.FoilState.from_dict(result.state.to_dict())
    scene.ffmg.pressure_scaling_factor = 14.0  # pressure may change between steps
    params = dataclasses.replace(
        _ops(extension, "foil_run").foil_params(scene), deformation_max_iterations=ITERATIONS + 4
    )
    more = {}
    core.step(state, world, params, n=4, on_iteration=lambda k, x, s: more.__setitem__(k, (np.array(x), s["volume"])))
    bpy.context.view_layer.objects.active = foil
    assert bpy.ops.ffmg.step_foil(iterations=4) == {"FINISHED"}
    foil = bpy.context.active_object
    assert foil.name == name
    k_last = result.iterations + 4
    assert foil["ffmg_iterations"] == k_last and scene.frame_end == 5 + k_last
    assert len(foil.data.shape_keys.key_blocks) == k_last + 1
    _check_frames(scene, foil, {**captured, **more}, 5)
    compat = _ops(extension, "compat")
    assert len(compat.keys_of(compat.find_fcurve(foil, '["ffmg_volume"]'))) == k_last + 1
    # and once more in the same session (iteration 20 refines: the foil is re-meshed and the old
    # frames re-keyed on the new topology), then save/reload again
    nv = len(foil.data.vertices)
    assert bpy.ops.ffmg.step_foil(iterations=2) == {"FINISHED"}
    assert foil["ffmg_iterations"] == k_last + 2
    print("vertices before/after the second step:", nv, len(foil.data.vertices))
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    foil = bpy.data.objects[name]
    _check_frames(bpy.context.scene, foil, {**captured, **more}, 5)
    assert len(foil.data.shape_keys.key_blocks) == k_last + 3
    for prop in ("ffmg_volume", "ffmg_fixed_vertices"):
        assert len(compat.keys_of(compat.find_fcurve(foil, f'["{prop}"]'))) == k_last + 3


def test_stepping_on_keys_the_uninterrupted_run(extension, run, tmp_path):
    """Run, save, reload, then Step Foil twice: every keyed frame is the core's uninterrupted run
    of all the iterations (the foil's motion is stored with its state)."""
    scene, cloud, foil, world = run
    name = foil.name
    path = str(tmp_path / "foil.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    scene = bpy.context.scene
    bpy.context.view_layer.objects.active = foil = bpy.data.objects[name]
    assert bpy.ops.ffmg.step_foil(iterations=3) == {"FINISHED"}
    assert bpy.ops.ffmg.step_foil(iterations=3) == {"FINISHED"}
    foil = bpy.data.objects[name]
    assert foil["ffmg_iterations"] == ITERATIONS + 6
    captured, result = _core_run(extension, scene, world, iterations=ITERATIONS + 6)
    assert len(foil.data.vertices) == len(result.vertices)
    _check_frames(scene, foil, captured, 5)


def test_cancelled_modal_run_leaves_a_valid_foil(extension, clean_scene):
    scene = clean_scene
    _settings(scene, iterations=40)
    cloud = _cloud(scene, _blob(seed=3))
    points = _world(cloud)
    foil_run = _ops(extension, "foil_run")
    run = foil_run.FoilRun.begin(scene, cloud)
    assert not run.tick(2)  # two timer ticks of the modal operator...
    assert not run.tick(1)
    foil = run.finish(bpy.context)  # ...then Esc
    assert run.iteration == 3 and foil["ffmg_iterations"] == 3
    assert bpy.context.active_object == foil and scene.frame_end == scene.frame_start + 3
    captured, _ = _core_run(extension, scene, points, iterations=3)
    _check_frames(scene, foil, captured, scene.frame_start)
    assert foil["ffmg_enclosed_fraction"] == 1.0 and foil["ffmg_self_intersections"] == 0
    # a stopped foil continues like any other
    assert bpy.ops.ffmg.step_foil(iterations=2) == {"FINISHED"}
    assert foil["ffmg_iterations"] == 5
    captured, _ = _core_run(extension, scene, points, iterations=5)  # as if never stopped
    _check_frames(scene, foil, captured, scene.frame_start)


def _winding(vertices, faces, points):
    """Generalized winding number, brute force (Van Oosterom–Strackee solid angles)."""
    a, b, c = (vertices[faces[:, i]][None] - points[:, None] for i in range(3))
    la, lb, lc = (np.linalg.norm(v, axis=2) for v in (a, b, c))
    det = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
    den = la * lb * lc + np.einsum("pfi,pfi->pf", a, b) * lc + np.einsum("pfi,pfi->pf", b, c) * la
    den += np.einsum("pfi,pfi->pf", c, a) * lb
    return (2.0 * np.arctan2(det, den)).sum(axis=1) / (4.0 * np.pi)


def _faces(mesh):
    mesh.calc_loop_triangles()
    t = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
    mesh.loop_triangles.foreach_get("vertices", t)
    return t.reshape(-1, 3)


def test_validate_foil_agrees_with_independent_checks(extension, run):
    scene, cloud, foil, world = run
    faces = _faces(foil.data)
    # on the final frame
    assert bpy.ops.ffmg.validate_foil() == {"FINISHED"}
    assert foil["ffmg_enclosed_fraction"] == 1.0 and foil["ffmg_self_intersections"] == 0
    attr = foil.data.color_attributes["ffmg_curvature"]
    assert attr.domain == "POINT" and len(attr.data) == len(foil.data.vertices)
    # red where concave: compare with the umbrella operator's sign along the vertex normal
    rgba = np.empty(len(attr.data) * 4, dtype=np.float32)
    attr.data.foreach_get("color", rgba)
    rgba = rgba.reshape(-1, 4)
    verts, _ = _evaluated(foil)
    a, b, c = (verts[faces[:, i]] for i in range(3))
    normals = np.zeros_like(verts)
    for i in range(3):
        np.add.at(normals, faces[:, i], np.cross(b - a, c - a))
    edges = np.unique(np.sort(np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]), axis=1), axis=0)
    nb_sum, deg = np.zeros_like(verts), np.zeros(len(verts))
    for u, v in ((0, 1), (1, 0)):
        np.add.at(nb_sum, edges[:, u], verts[edges[:, v]])
        np.add.at(deg, edges[:, u], 1)
    umbrella = np.einsum("ij,ij->i", nb_sum / deg[:, None] - verts, normals)  # > 0: concave
    shade = rgba[:, 0] - rgba[:, 2]  # > 0: drawn red (concave)
    clear = (np.abs(shade) > 0.5) & (np.abs(umbrella) > np.percentile(np.abs(umbrella), 50))
    assert clear.sum() > 10 and (shade[clear] > 0).any() and (shade[clear] < 0).any()
    assert np.mean(np.sign(shade[clear]) == np.sign(umbrella[clear])) > 0.9
    # move the cloud so part of it pokes out; the foil must see it (its cloud object, now)
    cloud.location.x += 1.5
    bpy.context.view_layer.update()
    scene.frame_set(scene.frame_start + 6)
    verts, _ = _evaluated(foil)
    pts = _world(cloud)
    w = _winding(verts, faces, pts)
    on_vertex = np.min(np.linalg.norm(pts[:, None] - verts[None], axis=2), axis=1) < 1e-5
    expected = float(((w > 0.5) | on_vertex).mean())
    assert 0.2 < expected < 0.95
    assert bpy.ops.ffmg.validate_foil() == {"FINISHED"}
    assert foil["ffmg_enclosed_fraction"] == pytest.approx(expected, abs=1.5 / len(pts))
    # a fold: push a vertex through the foil; compare with BVH overlaps sharing no vertex
    keys = foil.data.shape_keys.key_blocks
    last = keys[len(keys) - 1]
    co = np.empty(len(last.data) * 3, dtype=np.float32)
    last.data.foreach_get("co", co)
    co = co.reshape(-1, 3)
    centre = co.mean(axis=0)
    v = int(np.argmax(np.linalg.norm(co - centre, axis=1)))
    co[v] = centre - 1.5 * (co[v] - centre)
    last.data.foreach_set("co", co.ravel())
    foil.data.update()
    scene.frame_set(scene.frame_end)
    verts, _ = _evaluated(foil)
    tree = BVHTree.FromPolygons(verts.tolist(), faces.tolist(), all_triangles=True, epsilon=0.0)
    pairs = [(i, j) for i, j in tree.overlap(tree) if i < j and not set(faces[i]) & set(faces[j])]
    assert len(pairs) > 0
    # faces sharing a vertex or an edge count when they cross beyond it (the exact fold test)
    folds = len(extension.core("geometry").adjacent_intersections(verts, faces))
    assert bpy.ops.ffmg.validate_foil() == {"FINISHED"}
    assert foil["ffmg_self_intersections"] == len(pairs) + folds


def test_export_diagnostics(extension, run, tmp_path):
    scene, _, foil, _ = run
    k_last = foil["ffmg_iterations"]
    path = str(tmp_path / "diag.csv")
    assert bpy.ops.ffmg.export_diagnostics(filepath=path) == {"FINISHED"}
    rows = list(csv.DictReader(open(path)))
    assert len(rows) == k_last + 1
    compat = _ops(extension, "compat")
    vol = compat.keys_of(compat.find_fcurve(foil, '["ffmg_volume"]'))[:, 1]
    np.testing.assert_allclose([float(r["volume"]) for r in rows], vol, rtol=1e-6)
    assert [int(r["frame"]) for r in rows] == list(range(5, 5 + k_last + 1))
    assert float(rows[-1]["n_vertices"]) == len(foil.data.vertices)
    forces = list(csv.DictReader(open(str(tmp_path / "diag_forces.csv"))))
    n_test = scene.ffmg.test_vertex_count
    assert len(forces) == (k_last + 1) * n_test
    for r in forces[n_test:]:  # total = pressure + elastic, per component
        for axis in "xyz":
            total = float(r[f"pressure_{axis}"]) + float(r[f"elastic_{axis}"])
            assert float(r[f"total_{axis}"]) == pytest.approx(total, abs=1e-9 + 1e-9 * abs(total))
    assert any(float(r["pressure_x"]) != 0 for r in forces)
    # test vertices picked by selection, then stepped
    sel = np.zeros(len(foil.data.vertices), dtype=bool)
    sel[[2, 7]] = True
    foil.data.vertices.foreach_set("select", sel)
    assert bpy.ops.ffmg.step_foil(iterations=2) == {"FINISHED"}
    assert bpy.ops.ffmg.export_diagnostics(filepath=path) == {"FINISHED"}
    forces = list(csv.DictReader(open(str(tmp_path / "diag_forces.csv"))))
    late = [r for r in forces if int(r["iteration"]) > k_last]
    assert sorted({int(r["vertex"]) for r in late}) == [2, 7] and len(late) == 4


def _mp4_frames(path):
    """Video samples in an MP4: the sum of the 'stts' sample counts."""
    data = open(path, "rb").read()
    i = data.find(b"stts")
    assert i > 0, "no stts box"
    (entries,) = struct.unpack(">I", data[i + 8 : i + 12])
    return sum(struct.unpack(">I", data[i + 12 + 8 * e : i + 16 + 8 * e])[0] for e in range(entries))


def _mp4_size(path):
    """(width, height) from the MP4's video track header (tkhd: 16.16 fixed point at its end)."""
    with open(path, "rb") as fh:
        data = fh.read()
    i = data.index(b"tkhd") - 4
    (size,) = struct.unpack(">I", data[i : i + 4])
    w, h = struct.unpack(">II", data[i + size - 8 : i + size])
    return w >> 16, h >> 16


def _scene_state(scene):
    r = scene.render
    return {
        "engine": r.engine,
        "camera": scene.camera,
        "size": (r.resolution_x, r.resolution_y, r.resolution_percentage),
        "fps": r.fps,
        "frames": (scene.frame_start, scene.frame_end, scene.frame_current),
        "filepath": r.filepath,
        "format": r.image_settings.file_format,
        "stamp": r.use_stamp,
        "view": scene.view_settings.view_transform,
        "world": scene.world,
        "aa": scene.display.render_aa,
        "objects": sorted(o.name for o in bpy.data.objects),
        "meshes": len(bpy.data.meshes),
        "materials": sorted(m.name for m in bpy.data.materials),
        "cameras": len(bpy.data.cameras),
        "lights": len(bpy.data.lights),
        "collections": len(bpy.data.collections),
        "node_groups": len(bpy.data.node_groups),
        "worlds": len(bpy.data.worlds),
        "scenes": len(bpy.data.scenes),
        "hide_render": {o.name: o.hide_render for o in bpy.data.objects},
        "modifiers": {o.name: len(o.modifiers) for o in bpy.data.objects},
    }


def test_render_video_one_frame_per_iteration_and_the_scene_is_left_as_it_was(extension, clean_scene, tmp_path):
    """Timing 'ITERATION': one frame per keyed iteration, at the asked size (made even for H.264);
    every setting the render touched is back and its helpers (camera, spheres, world) are gone."""
    scene = clean_scene
    _settings(scene, iterations=6)
    _cloud(scene, _blob(80, seed=5))
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    foil = bpy.context.active_object
    scene.frame_set(3)
    before = _scene_state(scene)
    path = str(tmp_path / "foil.mp4")
    result = bpy.ops.ffmg.render_video(filepath=path, resolution_x=32, resolution_y=23, fps=12, timing="ITERATION")
    assert result == {"FINISHED"}
    assert _mp4_frames(path) == foil["ffmg_iterations"] + 1
    assert _mp4_size(path) == (32, 24)
    assert _scene_state(scene) == before


def test_render_video_spends_its_time_where_the_foil_moves(extension, clean_scene, tmp_path):
    """Timing 'MOTION' (the default): a lead on iteration 0, the seconds asked spread over the volume
    change, a one-second run-out to the last iteration; the frames kept show the iterations planned."""
    scene = clean_scene
    _settings(scene, iterations=12)
    _cloud(scene, _blob(120, seed=7))
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    path = str(tmp_path / "motion.mp4")
    keep = tmp_path / "frames"
    kw = {"resolution_x": 64, "resolution_y": 48, "fps": 10, "seconds": 2.0}
    assert bpy.ops.ffmg.render_video(filepath=path, frames_dir=str(keep), **kw) == {"FINISHED"}
    assert _mp4_frames(path) == 5 + 20 + 10  # lead (half the hold) + 2 s + 1 s at 10 fps
    assert len(os.listdir(keep)) == 35


def test_render_video_frames_fill_the_picture_with_the_foil(extension, clean_scene, tmp_path):
    """In the kept frames the foil's blue spans most of the width or the height (its own camera
    frames the hull), and the background shows around it."""
    scene = clean_scene
    _settings(scene, iterations=3)
    _cloud(scene, _blob(120, seed=8) * [3.0, 1.0, 1.0])
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    keep = tmp_path / "frames"
    kw = {"resolution_x": 160, "resolution_y": 120, "timing": "ITERATION", "frames_dir": str(keep)}
    assert bpy.ops.ffmg.render_video(filepath=str(tmp_path / "f.mp4"), **kw) == {"FINISHED"}
    image = bpy.data.images.load(str(keep / "00000.png"))
    w, h = image.size
    px = np.empty(w * h * 4, dtype=np.float32)
    image.pixels.foreach_get(px)
    rgb = px.reshape(h, w, 4)[:, :, :3]
    blue = (rgb[:, :, 2] > rgb[:, :, 0] + 0.08) & (rgb[:, :, 2] > rgb[:, :, 1])
    cols, rows = np.flatnonzero(blue.any(axis=0)), np.flatnonzero(blue.any(axis=1))
    assert len(cols) and len(rows)
    assert max((cols[-1] - cols[0]) / w, (rows[-1] - rows[0]) / h) > 0.8
    assert blue.mean() < 0.8


def _bad_cloud(kind, scene):
    if kind == "none":
        bpy.context.view_layer.objects.active = None
    elif kind == "not a mesh":
        obj = bpy.data.objects.new("Empty", None)
        scene.collection.objects.link(obj)
        bpy.context.view_layer.objects.active = obj
    elif kind == "empty":
        _cloud(scene, np.zeros((0, 3)))
    elif kind == "3 points":
        _cloud(scene, np.eye(3))
    elif kind == "all equal":
        _cloud(scene, np.ones((20, 3)))
    elif kind == "nan":
        p = _blob(40)
        p[3] = np.nan
        _cloud(scene, p)


@pytest.mark.parametrize("kind", ["none", "not a mesh", "empty", "3 points", "all equal", "nan"])
def test_bad_input_cancels_and_leaves_nothing(extension, clean_scene, kind):
    scene = clean_scene
    _settings(scene)
    _bad_cloud(kind, scene)
    counts = (len(bpy.data.objects), len(bpy.data.meshes), len(bpy.data.materials), len(bpy.data.actions))
    with pytest.raises(RuntimeError) as err:
        bpy.ops.ffmg.run_foil()
    assert len(str(err.value)) > 20
    assert (len(bpy.data.objects), len(bpy.data.meshes), len(bpy.data.materials), len(bpy.data.actions)) == counts


def test_bad_params_and_non_foils(extension, clean_scene):
    scene = clean_scene
    _settings(scene)
    cloud = _cloud(scene, _blob(40))
    foil_run = _ops(extension, "foil_run")
    params = dataclasses.replace(foil_run.foil_params(scene), m_tol=-1.0)
    with pytest.raises(extension.core("foil").FoilError, match="m_tol"):
        foil_run.FoilRun.begin(scene, cloud, params)
    for op in (bpy.ops.ffmg.step_foil, bpy.ops.ffmg.export_diagnostics, bpy.ops.ffmg.render_video):
        with pytest.raises(RuntimeError, match="foil"):
            op()
    with pytest.raises(RuntimeError, match="[Tt]est vertex"):
        bpy.ops.ffmg.run_foil(test_vertices="1, 99999")
    assert len(bpy.data.objects) == 1


def test_panels_draw_foil_and_render_content(extension, run):
    panels = importlib.import_module(f"{extension.module_name}.panels")
    scene, _, foil, _ = run
    assert bpy.ops.ffmg.validate_foil() == {"FINISHED"}
    context = type("Ctx", (), {"active_object": foil, "scene": scene})()
    foil_ops = {f"ffmg.{n}" for n in ("run_foil", "step_foil", "validate_foil", "export_diagnostics")}
    for cls, expect in (
        (panels.foil.FFMG_PT_foil, foil_ops),
        (panels.render.FFMG_PT_render, {"ffmg.render_video"}),
    ):
        log = draw(cls, context)
        assert expect <= {entry[1] for entry in log if entry[0] == "operator"}
    drawn = labels(draw(panels.foil.FFMG_PT_foil, context))
    assert "Enclosed: 100.00%" in drawn and "Self-intersections: 0" in drawn and "Cloud" in drawn


def test_modal_operator_ticks_then_escape_keeps_the_foil(extension, clean_scene):
    """The modal path without a window: drive the operator's own modal() with timer events, then Esc."""
    scene = clean_scene
    _settings(scene, iterations=200)
    cloud = _cloud(scene, _blob(seed=4))
    foil_run = _ops(extension, "foil_run")
    calls = []

    class WindowManager:
        def progress_update(self, value):
            calls.append(("progress", value))

        def progress_end(self):
            calls.append(("end",))

        def event_timer_remove(self, timer):
            calls.append(("timer removed", timer))

    class Context:
        window_manager = WindowManager()
        scene = bpy.context.scene
        view_layer = bpy.context.view_layer
        collection = bpy.context.collection
        workspace = None

    class Modal(foil_run._FoilModal):  # the operator's logic, outside an operator instance
        def report(self, level, message):
            calls.append(("report", next(iter(level)), message))

    op = Modal()
    op._run = foil_run.FoilRun.begin(scene, cloud)
    op._timer = "timer"
    event = type("Event", (), {"type": "TIMER"})()
    assert op.modal(Context, event) == {"RUNNING_MODAL"}
    assert 0 < op._run.iteration < 200
    preview = bpy.data.objects["FFMG Foil (running)"]  # the running foil is shown
    np.testing.assert_allclose(_world(preview), op._run.state.to_cloud(), atol=1e-5)
    assert op.modal(Context, type("Event", (), {"type": "MOUSEMOVE"})()) == {"PASS_THROUGH"}
    assert op.modal(Context, type("Event", (), {"type": "ESC"})()) == {"FINISHED"}
    assert ("timer removed", "timer") in calls and ("end",) in calls
    assert "FFMG Foil (running)" not in bpy.data.objects and "FFMG Foil (running)" not in bpy.data.meshes
    level, message = [c[1:] for c in calls if c[0] == "report"][-1]
    assert level == "WARNING" and "stopped" in message and "plays back" in message
    foil = bpy.context.active_object
    k = op._run.iteration
    assert foil["ffmg_iterations"] == k and len(foil.data.shape_keys.key_blocks) == k + 1
    assert foil["ffmg_enclosed_fraction"] == 1.0 and scene.frame_end == scene.frame_start + k
    # an error inside a tick: nothing is written, the preview goes away
    n_objects, n_meshes = len(bpy.data.objects), len(bpy.data.meshes)
    op = Modal()
    op._run = foil_run.FoilRun.begin(scene, cloud)
    op._timer = "timer"
    assert op.modal(Context, event) == {"RUNNING_MODAL"}

    def broken(*args, **kwargs):
        raise FloatingPointError("boom")

    op._run.tick = broken
    assert op.modal(Context, event) == {"CANCELLED"}
    assert "boom" in calls[-1][2] and calls[-1][1] == "ERROR"
    assert (len(bpy.data.objects), len(bpy.data.meshes)) == (n_objects, n_meshes)


def test_render_video_cycles_and_a_remeshed_foil(extension, clean_scene, tmp_path):
    scene = clean_scene
    _settings(scene, iterations=4)
    _cloud(scene, _blob(60, seed=6))
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    engine = scene.render.engine
    path = str(tmp_path / "cycles.mp4")
    kw = {"resolution_x": 16, "resolution_y": 11, "engine": "CYCLES", "samples": 1, "timing": "ITERATION"}
    assert bpy.ops.ffmg.render_video(filepath=path, **kw) == {"FINISHED"}
    assert _mp4_frames(path) == 5 and _mp4_size(path) == (16, 16)  # movies: 16×16 at least
    assert scene.render.engine == engine
    n = len(bpy.data.objects)
    assert bpy.ops.ffmg.step_foil(iterations=2) == {"FINISHED"}  # iteration 5 refines: a new mesh
    assert len(bpy.context.active_object.data.shape_keys.key_blocks) == 7
    assert bpy.ops.ffmg.render_video(filepath=path, **kw) == {"FINISHED"}
    assert len(bpy.data.objects) == n and _mp4_frames(path) == 7


def test_the_header_names_the_iteration_on_screen(extension, clean_scene):
    """The viewport header shows the active shape key: it follows the frame (issue 16: it read
    "Foil : Iteration 0" on every frame), and the shape shown is still the frame's iteration."""
    scene = clean_scene
    _settings(scene, iterations=5)
    _cloud(scene, _blob(60, seed=9))
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    foil = bpy.context.active_object
    for k in (0, 3, 5, 9):
        scene.frame_set(scene.frame_start + k)
        shown = min(k, 5)
        assert foil.active_shape_key.name == f"Iteration {shown}"
        keyed = _ops(extension, "frames").iteration_positions(foil, shown)
        np.testing.assert_allclose(_evaluated(foil)[0], keyed, atol=1e-6)


def test_the_modal_pacer_keeps_blenders_redraws_to_a_third_of_the_wall_time(extension):
    """TickPacer on a made-up clock: ticks compute 0.3 s; a tick after a refresh of the preview
    costs Blender a redraw of 1.5 s, any other 0.05 s. The first tick refreshes; afterwards the
    refreshes wait so that Blender's share of the wall time stays at most a third (the window's
    measured case was 1.2 s of redraw against 0.34 s of compute, every tick, before)."""
    foil_run = _ops(extension, "foil_run")
    now = [0.0]
    pacer = foil_run.TickPacer(clock=lambda: now[0])
    refreshed = []
    for _ in range(200):
        pacer.start()
        now[0] += 0.3  # compute
        refreshed.append(pacer.refresh())
        now[0] += 1.5 if refreshed[-1] else 0.05  # Blender's redraw before the next tick
    assert refreshed[0] and 10 < sum(refreshed) < 60
    # each complete cycle (a refresh tick's end to the next refresh tick's end): Blender ≤ 1/3
    ends = [i for i, r in enumerate(refreshed) if r]
    for a, b in zip(ends, ends[1:]):
        wall = pacer.log[b][1] - pacer.log[a][1]
        blender = sum(pacer.log[i][2] for i in range(a + 1, b + 1))
        assert blender <= wall / 3 + 1e-9
    assert pacer.redraw_share() < 0.34  # the last cycle is cut short
    # every tick refreshing (as before the pacer) would have given Blender 1.5 / 1.8 of the time
    always = foil_run.TickPacer(share=1.0, clock=lambda: now[0])
    for _ in range(20):
        always.start()
        now[0] += 0.3
        assert always.refresh()
        now[0] += 1.5
    assert always.redraw_share() > 0.8
