"""The tension foil in Blender: one foil object whose Geometry Nodes modifier shows iteration k
at frame frame_start + k, a remeshed mesh per iteration.

Every check is against something computed here: the core's own on_iteration output for the same
cloud and settings, edge counts and a brute-force winding number of the evaluated mesh (through
the depsgraph, as the viewport and the renderer see it), and rendered pixels.
"""

from __future__ import annotations

import dataclasses
import importlib

import bpy
import numpy as np
import pytest
from layout import draw
from objects import cloud as _cloud

ITERATIONS = 6


def _ops(extension, name):
    return importlib.import_module(f"{extension.module_name}.operators.{name}")


def _settings(scene, iterations=ITERATIONS):
    s = scene.ffmg
    s.membrane = "TENSION"
    s.edge_length = 1 / 20  # a coarse film: a few hundred vertices, fast iterations
    s.deformation_max_iterations = iterations


def _blob(n=160, seed=1):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3)) * [1.0, 1.6, 0.6]
    p[: n // 4, 2] -= 1.2 * np.abs(p[: n // 4, 0])  # a dent
    return p


def _world(obj):
    co = np.empty(len(obj.data.vertices) * 3, dtype=np.float32)
    obj.data.vertices.foreach_get("co", co)
    m = np.array(obj.matrix_world)
    return co.reshape(-1, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3]


def _core_run(extension, scene, points, iterations=ITERATIONS):
    """The core's (vertices, faces, stats) per iteration, from foil.wrap's own callback."""
    foil = extension.core("foil")
    params = dataclasses.replace(_ops(extension, "foil_run").foil_params(scene), deformation_max_iterations=iterations)
    assert params.membrane == "TENSION"
    captured = {}

    def cb(k, x, stats):
        captured[k] = (np.array(x), np.array(stats["faces"]), dict(stats))

    foil.wrap(points, params, on_iteration=cb)
    return captured


def _evaluated(obj):
    """(world vertices, triangles) of the object as the depsgraph evaluates it at this frame."""
    dg = bpy.context.evaluated_depsgraph_get()
    ev = obj.evaluated_get(dg)
    mesh = ev.to_mesh()
    try:
        co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
        mesh.vertices.foreach_get("co", co)
        mesh.calc_loop_triangles()
        tris = np.empty(len(mesh.loop_triangles) * 3, dtype=np.int32)
        mesh.loop_triangles.foreach_get("vertices", tris)
    finally:
        ev.to_mesh_clear()
    m = np.array(obj.matrix_world)
    return co.reshape(-1, 3).astype(np.float64) @ m[:3, :3].T + m[:3, 3], tris.reshape(-1, 3).astype(np.int64)


def _winding(vertices, faces, points):
    """Generalized winding number, brute force (Van Oosterom–Strackee solid angles)."""
    a, b, c = (vertices[faces[:, i]][None] - points[:, None] for i in range(3))
    la, lb, lc = (np.linalg.norm(v, axis=2) for v in (a, b, c))
    det = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
    den = la * lb * lc + np.einsum("pfi,pfi->pf", a, b) * lc + np.einsum("pfi,pfi->pf", b, c) * la
    den += np.einsum("pfi,pfi->pf", c, a) * lb
    return (2.0 * np.arctan2(det, den)).sum(axis=1) / (4.0 * np.pi)


def _closed_oriented(faces):
    """Every edge in exactly two faces, once in each direction."""
    half = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    n = faces.max() + 1
    directed = half[:, 0] * n + half[:, 1]
    undirected = np.sort(half, axis=1)
    _, counts = np.unique(undirected[:, 0] * n + undirected[:, 1], return_counts=True)
    return len(np.unique(directed)) == len(directed) and (counts == 2).all()


def _check_frames(scene, foil, captured, frame_start, points, ks=None):
    for k in sorted(captured) if ks is None else ks:
        x, f, _ = captured[k]
        scene.frame_set(frame_start + k)
        got, tris = _evaluated(foil)
        assert len(got) == len(x) and len(tris) == len(f), f"iteration {k}"
        np.testing.assert_allclose(got, x, atol=2e-6 * (1 + np.abs(x).max()), err_msg=f"iteration {k}")
        np.testing.assert_array_equal(tris, f, err_msg=f"iteration {k}")
        assert _closed_oriented(tris), f"iteration {k} is not a closed oriented manifold"
        assert (_winding(got, tris, points) > 0.5).all(), f"iteration {k} leaves points outside"


@pytest.fixture
def run(extension, clean_scene):
    scene = clean_scene
    _settings(scene)
    scene.frame_start = 5
    cloud = _cloud(scene, _blob() + [2.0, -1.0, 0.5])
    cloud.location = (0.5, 0.0, -0.25)  # the cloud is taken in world space
    bpy.context.view_layer.update()
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    return scene, cloud, bpy.context.active_object, _world(cloud)


def test_each_frame_shows_its_iteration_on_one_foil_object(extension, run):
    scene, cloud, foil, points = run
    captured = _core_run(extension, scene, points)
    assert foil["ffmg_iterations"] == ITERATIONS and sorted(captured) == list(range(ITERATIONS + 1))
    assert len({len(f) for _, f, _ in captured.values()}) > 1  # remeshed: the topology changes
    _check_frames(scene, foil, captured, 5, points)
    # before the first frame iteration 0, after the last the result
    for frame, k in ((1, 0), (5 + ITERATIONS + 10, ITERATIONS)):
        scene.frame_set(frame)
        got, _ = _evaluated(foil)
        np.testing.assert_allclose(got, captured[k][0], atol=1e-5)
    # the foil's own mesh is the last iteration (Edit Mode and Step Foil read it)
    np.testing.assert_allclose(_world(foil), captured[ITERATIONS][0], atol=1e-5)
    # one foil in the scene: the iteration meshes are not drawn or rendered by themselves
    visible = [o for o in scene.objects if o.visible_get() and o.type == "MESH"]
    assert set(visible) == {cloud, foil}
    assert foil["ffmg_enclosed_fraction"] == 1.0 and foil["ffmg_self_intersections"] == 0
    assert scene.frame_end == 5 + ITERATIONS


def test_history_is_keyed_per_iteration(extension, run):
    scene, _, foil, points = run
    captured = _core_run(extension, scene, points)
    for k in (0, 3, ITERATIONS):
        scene.frame_set(5 + k)
        stats = captured[k][2]
        for name, prop in (
            ("area", "ffmg_area"),
            ("volume", "ffmg_volume"),
            ("min_angle", "ffmg_min_angle"),
            ("max_point_distance", "ffmg_max_point_distance"),
            ("mean_nn_distance", "ffmg_mean_nn_distance"),
            ("max_displacement", "ffmg_max_displacement"),
        ):
            assert foil[prop] == pytest.approx(stats[name], rel=1e-5, abs=1e-9), (prop, k)
    # and the area is the evaluated mesh's own
    scene.frame_set(5 + 3)
    v, f = _evaluated(foil)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum()
    assert foil["ffmg_area"] == pytest.approx(area, rel=1e-4)


def test_save_reload_keeps_playback_and_step_goes_on(extension, run, tmp_path):
    scene, _, foil, points = run
    captured = _core_run(extension, scene, points)
    path = str(tmp_path / "tension.blend")
    name = foil.name
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    scene = bpy.context.scene
    foil = bpy.data.objects[name]
    _check_frames(scene, foil, captured, 5, points, ks=(0, 2, ITERATIONS))
    bpy.context.view_layer.objects.active = foil
    assert bpy.ops.ffmg.step_foil(iterations=2) == {"FINISHED"}
    assert foil["ffmg_iterations"] == ITERATIONS + 2 and scene.frame_end == 5 + ITERATIONS + 2
    # the continued run is the core's, going on from the stored last iteration at iteration K
    tension = extension.core("foil.tension")
    params = extension.core("foil").tension_params(
        dataclasses.replace(_ops(extension, "foil_run").foil_params(scene), deformation_max_iterations=ITERATIONS + 2)
    )
    more = {}
    last = captured[ITERATIONS]

    def keep(k, x, f, stats):
        more[k] = (np.array(x), np.array(f), stats)

    tension.wrap(points, params, keep, initial=(last[0], last[1]), iteration=ITERATIONS)
    assert sorted(more) == [ITERATIONS, ITERATIONS + 1, ITERATIONS + 2]
    _check_frames(scene, foil, {**captured, **more}, 5, points, ks=(0, ITERATIONS, ITERATIONS + 1, ITERATIONS + 2))
    assert foil["ffmg_area"] == pytest.approx(more[ITERATIONS + 2][2]["area"], rel=1e-5)


def test_escape_keeps_the_iterations_done(extension, clean_scene):
    """The modal path without a window: timer events tick the run, Esc ends it; the foil keeps
    exactly the iterations done, and a stopped foil steps on like any other."""
    scene = clean_scene
    _settings(scene, iterations=200)
    cloud = _cloud(scene, _blob(seed=4))
    points = _world(cloud)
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

    class Modal(foil_run._FoilModal):
        def report(self, level, message):
            calls.append(("report", next(iter(level)), message))

    op = Modal()
    op._run = _ops(extension, "tension_run").TensionRun.begin(scene, cloud)
    op._timer = "timer"
    timer = type("Event", (), {"type": "TIMER"})()
    assert op.modal(Context, timer) == {"RUNNING_MODAL"}
    assert op.modal(Context, timer) == {"RUNNING_MODAL"}
    k = op._run.iteration
    assert 2 <= k < 200
    preview = bpy.data.objects["FFMG Foil (running)"]  # the running film, remeshed: its own triangles
    np.testing.assert_allclose(_world(preview), op._run.state.to_cloud(), atol=1e-5)
    assert len(preview.data.polygons) == len(op._run.state.faces)
    assert op.modal(Context, type("Event", (), {"type": "ESC"})()) == {"FINISHED"}
    assert "FFMG Foil (running)" not in bpy.data.objects and ("timer removed", "timer") in calls
    level, message = [c[1:] for c in calls if c[0] == "report"][-1]
    assert level == "WARNING" and "stopped" in message
    foil = bpy.context.active_object
    iterations = _ops(extension, "iterations")
    assert foil["ffmg_iterations"] == k and iterations.count(foil) == k + 1
    captured = _core_run(extension, scene, points, iterations=k)
    _check_frames(scene, foil, captured, scene.frame_start, points, ks=(0, k))
    assert bpy.ops.ffmg.step_foil(iterations=1) == {"FINISHED"}
    assert foil["ffmg_iterations"] == k + 1 and iterations.count(foil) == k + 2


def test_step_goes_on_from_the_users_edit_and_refuses_a_bad_one(extension, run):
    scene, cloud, foil, points = run
    iterations = _ops(extension, "iterations")
    co = np.empty(len(foil.data.vertices) * 3, dtype=np.float32)
    foil.data.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3)
    centre = points.mean(axis=0)
    # too small: leaves points outside; refused, nothing changed, the points outside selected
    foil.data.vertices.foreach_set("co", (centre + 0.3 * (co - centre)).astype(np.float32).ravel())
    foil.data.update()
    n_objects = len(bpy.data.objects)
    with pytest.raises(RuntimeError, match="outside the edited foil"):
        bpy.ops.ffmg.step_foil(iterations=1)
    assert foil["ffmg_iterations"] == ITERATIONS and len(bpy.data.objects) == n_objects
    selected = np.zeros(len(cloud.data.vertices), dtype=bool)
    cloud.data.vertices.foreach_get("select", selected)
    outside = _winding(centre + 0.3 * (co - centre), _tris(foil), points) < 0.5
    np.testing.assert_array_equal(selected, outside)
    # a little larger (each vertex out along its normal): kept; iteration K's frame becomes the
    # edit, and the run goes on from it
    foil.data.vertices.foreach_set("co", co.ravel())
    foil.data.update()
    normals = np.empty(co.size, dtype=np.float32)
    foil.data.vertices.foreach_get("normal", normals)
    grown = co + 0.01 * np.ptp(points, axis=0).max() * normals.reshape(-1, 3)
    foil.data.vertices.foreach_set("co", grown.astype(np.float32).ravel())
    foil.data.update()
    assert bpy.ops.ffmg.step_foil(iterations=1) == {"FINISHED"}
    assert foil["ffmg_iterations"] == ITERATIONS + 1 and iterations.count(foil) == ITERATIONS + 2
    scene.frame_set(5 + ITERATIONS)
    got, _ = _evaluated(foil)
    np.testing.assert_allclose(got, grown, atol=1e-5)
    scene.frame_set(5 + ITERATIONS + 1)
    got, tris = _evaluated(foil)
    assert _closed_oriented(tris) and (_winding(got, tris, points) > 0.5).all()


def _tris(obj):
    obj.data.calc_loop_triangles()
    t = np.empty(len(obj.data.loop_triangles) * 3, dtype=np.int32)
    obj.data.loop_triangles.foreach_get("vertices", t)
    return t.reshape(-1, 3).astype(np.int64)


def test_render_video_shows_the_iterations(extension, run, tmp_path):
    """Rendered frames of two iterations differ (the film contracted), and the scene's objects
    are as they were."""
    scene, _, foil, _ = run
    keep = tmp_path / "frames"
    names = set(bpy.data.objects.keys())
    kw = {"resolution_x": 96, "resolution_y": 72, "timing": "ITERATION", "frames_dir": str(keep)}
    assert bpy.ops.ffmg.render_video(filepath=str(tmp_path / "t.mp4"), **kw) == {"FINISHED"}
    assert set(bpy.data.objects.keys()) == names
    pixels = []
    for k in (0, ITERATIONS):
        image = bpy.data.images.load(str(keep / f"{k:05d}.png"))
        px = np.empty(image.size[0] * image.size[1] * 4, dtype=np.float32)
        image.pixels.foreach_get(px)
        rgb = px.reshape(-1, 4)[:, :3]
        pixels.append((rgb[:, 2] > rgb[:, 0] + 0.08) & (rgb[:, 2] > rgb[:, 1]))  # the foil's blue
    assert pixels[0].any() and pixels[1].any()
    assert pixels[1].sum() < pixels[0].sum()  # the contracted film covers less of the picture
    assert (pixels[0] != pixels[1]).mean() > 0.01


@pytest.mark.parametrize("kind", ["none", "not a mesh", "empty", "3 points", "all equal", "nan"])
def test_bad_input_is_refused_and_leaves_nothing(extension, clean_scene, kind):
    scene = clean_scene
    _settings(scene)
    if kind == "none":
        bpy.context.view_layer.objects.active = None
    elif kind == "not a mesh":
        obj = bpy.data.objects.new("Empty", None)
        scene.collection.objects.link(obj)
        bpy.context.view_layer.objects.active = obj
    else:
        p = {"empty": np.zeros((0, 3)), "3 points": np.eye(3), "all equal": np.ones((20, 3))}.get(kind)
        if p is None:
            p = _blob(40)
            p[3] = np.nan
        _cloud(scene, p)
    before = (len(bpy.data.objects), len(bpy.data.meshes), len(bpy.data.collections), len(bpy.data.node_groups))
    with pytest.raises(RuntimeError):  # the operator reports an error and cancels
        bpy.ops.ffmg.run_foil()
    after = (len(bpy.data.objects), len(bpy.data.meshes), len(bpy.data.collections), len(bpy.data.node_groups))
    assert after == before


def test_the_panel_shows_the_chosen_membranes_settings(extension, clean_scene):
    panels = importlib.import_module(f"{extension.module_name}.panels")
    scene = clean_scene
    context = type("Ctx", (), {"active_object": None, "scene": scene})()
    groups = {cls.bl_label: cls for cls in panels.foil._classes if getattr(cls, "bl_parent_id", "")}
    for membrane, shown, hidden in (
        ("TENSION", {"Tension", "Pressure", "Convergence"}, {"Mesh", "Snapping", "Elasticity", "Guard"}),
        ("EDGE_SPRINGS", {"Mesh", "Pressure", "Snapping", "Elasticity"}, {"Tension"}),
    ):
        scene.ffmg.membrane = membrane
        assert {label for label, cls in groups.items() if cls.poll(context)} >= shown
        assert not {label for label, cls in groups.items() if cls.poll(context)} & hidden
    scene.ffmg.membrane = "TENSION"
    props = {e[1] for e in draw(groups["Tension"], context) if e[0] == "prop"}
    assert props == {"curvature_radius", "edge_length", "relax", "remesh_every"}
    props = {e[1] for e in draw(groups["Pressure"], context) if e[0] == "prop"}
    assert props == {"pressure_increment"}  # the paper's pressures are not the film's
    assert "membrane" in {e[1] for e in draw(panels.foil.FFMG_PT_foil, context) if e[0] == "prop"}
    # tooltips are the core's descriptions
    rna = scene.ffmg.bl_rna.properties
    fields = {f.name: f for f in dataclasses.fields(extension.core("foil").FoilParams)}
    for name in ("membrane", "curvature_radius", "edge_length", "relax", "remesh_every"):
        assert rna[name].description == fields[name].metadata["description"]


def test_validate_foil_checks_the_frames_iteration(extension, run):
    """Validate Foil reads the mesh the frame shows (not the last iteration's topology), and its
    curvature colours are on that iteration's mesh, so the viewport shows them."""
    scene, _, foil, points = run
    iterations = _ops(extension, "iterations")
    for k in (2, ITERATIONS):
        scene.frame_set(5 + k)
        assert bpy.ops.ffmg.validate_foil() == {"FINISHED"}
        v, f = _evaluated(foil)
        assert foil["ffmg_enclosed_fraction"] == 1.0 and (_winding(v, f, points) > 0.5).all()
        assert foil["ffmg_self_intersections"] == 0 and foil["ffmg_closed_manifold"] and _closed_oriented(f)
        mesh = iterations.objects(foil)[k].data
        colours = mesh.color_attributes.get("ffmg_curvature")
        assert colours is not None and len(colours.data) == len(v)
    assert "ffmg_curvature" in foil.data.color_attributes  # the last iteration is the foil's own mesh


def test_undo_and_redo_a_tension_run(extension, clean_scene):
    """Undo removes the foil with its iterations, collection and node group; redo brings them
    back, playing back."""
    wm = bpy.context.window_manager
    if not wm.windows:
        pytest.skip("no window: Blender's undo needs one")
    window = wm.windows[0]
    scene = clean_scene
    _settings(scene, iterations=3)
    cloud = _cloud(scene, _blob(seed=2))
    points = _world(cloud)
    with bpy.context.temp_override(window=window, screen=window.screen):
        assert bpy.ops.ed.undo_push(message="cloud") == {"FINISHED"}
    before = (set(bpy.data.objects.keys()), len(bpy.data.collections), len(bpy.data.node_groups))
    assert bpy.ops.ffmg.run_foil("EXEC_DEFAULT", True) == {"FINISHED"}
    name = bpy.context.active_object.name
    assert len(bpy.data.objects) == len(before[0]) + 1 + 4  # the foil and its four iterations
    with bpy.context.temp_override(window=window, screen=window.screen):
        assert bpy.ops.ed.undo() == {"FINISHED"}
    assert (set(bpy.data.objects.keys()), len(bpy.data.collections), len(bpy.data.node_groups)) == before
    with bpy.context.temp_override(window=window, screen=window.screen):
        assert bpy.ops.ed.redo() == {"FINISHED"}
    foil = bpy.data.objects[name]
    captured = _core_run(extension, bpy.context.scene, points, iterations=3)
    _check_frames(bpy.context.scene, foil, captured, bpy.context.scene.frame_start, points)


def test_step_from_edit_mode_with_quads_goes_on_from_the_triangulated_edit(extension, run):
    """In Edit Mode the foil's own mesh (the last iteration) is edited: subdivided faces (quads)
    are triangulated, the edit becomes iteration K's frame, and the run goes on from it."""
    import bmesh

    scene, _, foil, points = run
    bpy.context.view_layer.objects.active = foil
    bpy.ops.object.mode_set(mode="EDIT")
    bm = bmesh.from_edit_mesh(foil.data)
    edges = {e for f in bm.faces if f.index % 5 == 0 for e in f.edges}
    bmesh.ops.subdivide_edges(bm, edges=list(edges), cuts=1, use_grid_fill=True)
    bmesh.update_edit_mesh(foil.data)
    n_edit = len(bm.verts)
    assert bpy.ops.ffmg.step_foil(iterations=2) == {"FINISHED"}
    assert foil.mode == "OBJECT" and foil["ffmg_iterations"] == ITERATIONS + 2
    scene.frame_set(5 + ITERATIONS)
    v, f = _evaluated(foil)
    assert len(v) == n_edit and _closed_oriented(f)  # the edit, in triangles
    for k in (ITERATIONS, ITERATIONS + 1, ITERATIONS + 2):
        scene.frame_set(5 + k)
        v, f = _evaluated(foil)
        assert _closed_oriented(f) and (_winding(v, f, points) > 0.5).all(), k


def test_run_foil_starts_from_a_start_mesh(extension, clean_scene):
    scene = clean_scene
    _settings(scene, iterations=3)
    points = _blob(seed=4) + [1.0, -2.0, 0.5]
    cloud = _cloud(scene, points)
    c = points.mean(axis=0)
    bpy.ops.mesh.primitive_uv_sphere_add(radius=1.05 * np.linalg.norm(points - c, axis=1).max(), location=c)
    sphere = bpy.context.active_object
    scene.ffmg.start_object = sphere
    bpy.context.view_layer.objects.active = cloud
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    foil = bpy.context.active_object
    scene.frame_set(scene.frame_start)
    v, f = _evaluated(foil)
    np.testing.assert_allclose(v, _world(sphere), atol=1e-5)  # iteration 0 is the sphere
    scene.frame_set(scene.frame_start + 3)
    v, f = _evaluated(foil)
    assert _closed_oriented(f) and (_winding(v, f, points) > 0.5).all()
