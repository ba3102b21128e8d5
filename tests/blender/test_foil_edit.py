"""Step Foil on the foil as it stands, and Run Foil from a mesh of the user's (issue 18).

The edits are a user's, made with bmesh in Edit Mode: vertices moved outward, faces subdivided,
a patch dissolved and refilled, a dent pushed in past the points. The foil is then checked against
truths computed here: a brute-force generalized winding number (van Oosterom–Strackee solid
angles), edge counts for closure and orientation, and mathutils' BVH overlap for self-intersection.
"""

from __future__ import annotations

import importlib

import bmesh  # conftest imported bpy first
import bpy
import numpy as np
import pytest
from layout import draw
from mathutils import Vector
from mathutils.bvhtree import BVHTree
from objects import cloud as _cloud

ITERATIONS = 15  # the steps below end before iteration 20, where contact refinement adds vertices
FRAME_START = 3
# Blender's float32 coordinates: a snapped point is its vertex within a few ulps
ON_VERTEX = 1e-6


@pytest.fixture(autouse=True)
def paper_membrane(clean_scene):
    """These are tests of the paper's foil (edge springs, one mesh keyed as shape keys), whichever
    membrane is the default; the tension foil's are in test_tension_foil.py."""
    clean_scene.ffmg.membrane = "EDGE_SPRINGS"


def _blob(n=160, seed=1):
    rng = np.random.default_rng(seed)
    p = rng.normal(size=(n, 3)) * [1.0, 1.6, 0.6]
    p[: n // 4, 2] -= 1.2 * np.abs(p[: n // 4, 0])
    return p


def _co(collection) -> np.ndarray:
    co = np.empty(len(collection) * 3, dtype=np.float32)
    collection.foreach_get("co", co)
    return co.reshape(-1, 3).astype(np.float64)


def _key(foil, k) -> np.ndarray:
    return _co(foil.data.shape_keys.key_blocks[k].data)


def _keys(foil) -> list:
    return [_key(foil, k) for k in range(len(foil.data.shape_keys.key_blocks))]


def _triangles(foil) -> np.ndarray:
    mesh = foil.data
    sizes = np.empty(len(mesh.polygons), dtype=np.int32)
    mesh.polygons.foreach_get("loop_total", sizes)
    assert (sizes == 3).all()
    loops = np.empty(len(mesh.loops), dtype=np.int32)
    mesh.loops.foreach_get("vertex_index", loops)
    return loops.reshape(-1, 3)


def _winding(vertices, faces, points):
    a, b, c = (vertices[faces[:, i]][None] - points[:, None] for i in range(3))
    la, lb, lc = (np.linalg.norm(v, axis=2) for v in (a, b, c))
    det = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
    den = la * lb * lc + np.einsum("pfi,pfi->pf", a, b) * lc + np.einsum("pfi,pfi->pf", b, c) * la
    den += np.einsum("pfi,pfi->pf", c, a) * lb
    return (2.0 * np.arctan2(det, den)).sum(axis=1) / (4.0 * np.pi)


def _outside(vertices, faces, points) -> np.ndarray:
    scale = np.abs(np.concatenate([vertices, points])).max()
    near = np.min(np.linalg.norm(points[:, None] - vertices[None], axis=2), axis=1) <= ON_VERTEX * scale
    return np.flatnonzero((_winding(vertices, faces, points) <= 0.5) & ~near)


def _assert_promises(vertices, faces, points, what=""):
    he = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    _, counts = np.unique(np.sort(he, axis=1), axis=0, return_counts=True)
    assert (counts == 2).all() and len(np.unique(he, axis=0)) == len(he), f"not closed and oriented {what}"
    assert len(_outside(vertices, faces, points)) == 0, f"points outside {what}"
    tree = BVHTree.FromPolygons(vertices.tolist(), faces.tolist(), all_triangles=True, epsilon=0.0)
    pairs = [(i, j) for i, j in tree.overlap(tree) if i < j and not set(faces[i]) & set(faces[j])]
    assert not pairs, f"{len(pairs)} intersecting face pairs {what}"


def _step_bound(points, scene):
    """How far one iteration moves a vertex at most (cloud units): a move capped at m_tol and a
    snap within the snapping tolerance, both in the cloud's normalised units (half its box)."""
    half = 0.5 * (points.max(axis=0) - points.min(axis=0)).max()
    return (scene.ffmg.m_tol + scene.ffmg.snapping_tolerance) * half * (1 + 1e-6)


@pytest.fixture
def foil_run(extension, clean_scene):
    scene = clean_scene
    scene.ffmg.subdivision_level = 1
    scene.ffmg.deformation_max_iterations = ITERATIONS
    scene.frame_start = FRAME_START
    points = _blob()
    cloud = _cloud(scene, points)
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    foil = bpy.context.active_object
    assert foil.active_shape_key_index == ITERATIONS  # the frame is at the end: Edit Mode edits the last key
    return scene, cloud, foil, _co(cloud.data.vertices)


def _far_free(foil, points, n):
    """The n foil vertices farthest from every cloud point (free ones: a snapped vertex is on a point)."""
    x = _key(foil, len(foil.data.shape_keys.key_blocks) - 1)
    d = np.min(np.linalg.norm(x[:, None] - points[None], axis=2), axis=1)
    return np.argsort(-d)[:n]


class _Editing:
    """Edit Mode on the foil with its bmesh (``with _Editing(foil) as bm``); stays in Edit Mode."""

    def __init__(self, foil):
        self.foil = foil

    def __enter__(self):
        bpy.context.view_layer.objects.active = self.foil
        bpy.ops.object.mode_set(mode="EDIT")
        self.bm = bmesh.from_edit_mesh(self.foil.data)
        self.bm.verts.ensure_lookup_table()
        return self.bm

    def __exit__(self, *exc):
        bmesh.update_edit_mesh(self.foil.data)


def _stored(extension, foil):
    store = importlib.import_module(f"{extension.module_name}.operators.store")
    return store.FoilRecord.load(foil).state.to_dict()


def test_vertices_moved_outward_in_edit_mode_start_the_next_frames(extension, foil_run):
    scene, _, foil, points = foil_run
    k = ITERATIONS
    before = _key(foil, k)
    moved = _far_free(foil, points, 8)
    c = Vector(points.mean(axis=0))
    with _Editing(foil) as bm:
        for i in moved:
            v = bm.verts[int(i)]
            v.co += (v.co - c).normalized() * 0.6
    edited = before.copy()
    edited[moved] += (
        0.6
        * (before[moved] - points.mean(axis=0))
        / np.linalg.norm(before[moved] - points.mean(axis=0), axis=1, keepdims=True)
    )
    assert bpy.ops.ffmg.step_foil(iterations=4) == {"FINISHED"}  # from Edit Mode
    assert foil.mode == "OBJECT" and foil["ffmg_iterations"] == k + 4
    assert len(foil.data.shape_keys.key_blocks) == k + 5 and scene.frame_end == FRAME_START + k + 4
    np.testing.assert_allclose(_key(foil, k), edited, atol=1e-5)  # the timeline shows the edit ...
    bound = _step_bound(points, scene)
    first = _key(foil, k + 1)  # ... and the first new frame starts from it
    assert np.linalg.norm(first - edited, axis=1).max() <= bound + 1e-5
    assert np.linalg.norm(first[moved] - before[moved], axis=1).min() > 0.6 - bound
    faces = _triangles(foil)
    for j in range(k, k + 5):
        _assert_promises(_key(foil, j), faces, points, f"at iteration {j}")
    for j in range(k):  # the frames before the edit are the run's
        assert len(_outside(_key(foil, j), faces, points)) == 0
    # the history's last stored iteration describes the edited shape
    compat = importlib.import_module(f"{extension.module_name}.operators.compat")
    volumes = compat.keys_of(compat.find_fcurve(foil, '["ffmg_volume"]'))
    assert len(volumes) == k + 5
    x = edited[faces]
    assert volumes[k, 1] == pytest.approx(np.einsum("ij,ij->", x[:, 0], np.cross(x[:, 1], x[:, 2])) / 6, rel=1e-5)


def test_subdivided_faces_are_triangulated_and_the_run_goes_on(extension, foil_run):
    scene, _, foil, points = foil_run
    k = ITERATIONS
    nv = len(foil.data.vertices)
    with _Editing(foil) as bm:
        edges = {e for f in bm.faces if f.index % 4 == 0 for e in f.edges}
        bmesh.ops.subdivide_edges(bm, edges=list(edges), cuts=1, use_grid_fill=True)
        bmesh.ops.reverse_faces(bm, faces=bm.faces[:3])  # and a few faces flipped (Step Foil turns them back)
    bpy.ops.object.mode_set(mode="OBJECT")
    sizes = np.empty(len(foil.data.polygons), dtype=np.int32)
    foil.data.polygons.foreach_get("loop_total", sizes)
    assert sizes.max() == 4  # quads among the triangles: Step Foil must split them
    edited = _key(foil, k)
    assert len(edited) > nv
    assert bpy.ops.ffmg.step_foil(iterations=4) == {"FINISHED"}
    faces = _triangles(foil)
    assert len(foil.data.vertices) == len(edited) and foil["ffmg_iterations"] == k + 4
    np.testing.assert_allclose(_key(foil, k), edited, atol=1e-6)
    assert np.linalg.norm(_key(foil, k + 1) - edited, axis=1).max() <= _step_bound(points, scene) + 1e-5
    for j in range(k, k + 5):
        _assert_promises(_key(foil, j), faces, points, f"at iteration {j}")
    assert foil["ffmg_enclosed_fraction"] == 1.0 and foil["ffmg_self_intersections"] == 0
    # and it goes on like any foil: with nothing edited, the next step takes the stored state as it is
    # (an edit would have replaced iteration k + 4's frame and its history entry)
    last, nv = _key(foil, k + 4), len(foil.data.vertices)
    compat = importlib.import_module(f"{extension.module_name}.operators.compat")
    volume = compat.keys_of(compat.find_fcurve(foil, '["ffmg_volume"]'))[k + 4, 1]
    assert bpy.ops.ffmg.step_foil(iterations=1) == {"FINISHED"}
    assert foil["ffmg_iterations"] == k + 5
    np.testing.assert_array_equal(_key(foil, k + 4)[:nv], last)
    assert compat.keys_of(compat.find_fcurve(foil, '["ffmg_volume"]'))[k + 4, 1] == volume


def test_a_dissolved_and_refilled_patch(extension, foil_run):
    scene, _, foil, points = foil_run
    k = ITERATIONS
    far = int(_far_free(foil, points, 1)[0])
    with _Editing(foil) as bm:
        v = bm.verts[far]
        region = bmesh.ops.dissolve_faces(bm, faces=list(v.link_faces), use_verts=True)["region"]
        assert len(region) == 1 and len(region[0].verts) > 4  # one n-gon, its inner vertex gone
        bmesh.ops.delete(bm, geom=region, context="FACES_ONLY")  # a hole ...
        bmesh.ops.holes_fill(bm, edges=[e for e in bm.edges if e.is_boundary], sides=0)  # ... filled
    bpy.ops.object.mode_set(mode="OBJECT")
    edited = _key(foil, k)
    # on to iteration 20, where contact refinement splits edges: the edit's frames are re-keyed twice
    assert bpy.ops.ffmg.step_foil(iterations=5) == {"FINISHED"}
    faces = _triangles(foil)
    assert len(foil.data.vertices) > len(edited) and foil["ffmg_iterations"] == k + 5
    np.testing.assert_allclose(_key(foil, k)[: len(edited)], edited, atol=1e-6)
    for j in range(k, k + 6):
        _assert_promises(_key(foil, j), faces, points, f"at iteration {j}")


def test_an_inward_push_past_the_points_is_refused_and_changes_nothing(extension, foil_run):
    scene, cloud, foil, points = foil_run
    k = ITERATIONS
    keys = _keys(foil)
    stored = _stored(extension, foil)
    faces = _triangles(foil)
    far = int(_far_free(foil, points, 1)[0])
    c = Vector(points.mean(axis=0))
    with _Editing(foil) as bm:
        v = bm.verts[far]
        ring = [v] + [e.other_vert(v) for e in v.link_edges]
        for u in ring:
            u.co = c + 0.2 * (u.co - c)
        pushed = keys[k].copy()
        idx = [u.index for u in ring]
        pushed[idx] = points.mean(axis=0) + 0.2 * (pushed[idx] - points.mean(axis=0))
    outside = _outside(pushed, faces, points)
    assert len(outside) > 0
    with pytest.raises(RuntimeError, match=rf"{len(outside)} points of the cloud are outside the edited foil"):
        bpy.ops.ffmg.step_foil(iterations=3)
    assert foil.mode == "EDIT"  # the edit is left to mend
    bpy.ops.object.mode_set(mode="OBJECT")
    assert foil["ffmg_iterations"] == k and scene.frame_end == FRAME_START + k
    after = _keys(foil)
    assert len(after) == k + 1
    for j in range(k):
        np.testing.assert_array_equal(after[j], keys[j])
    np.testing.assert_allclose(after[k], pushed, atol=1e-5)  # the user's edit, as they left it
    for name, value in _stored(extension, foil).items():
        np.testing.assert_array_equal(np.asarray(value), np.asarray(stored[name]), err_msg=name)
    selected = np.zeros(len(points), dtype=bool)
    cloud.data.vertices.foreach_get("select", selected)
    assert sorted(np.flatnonzero(selected)) == sorted(outside)  # the points outside, selected


def test_editing_an_earlier_iteration_is_refused(extension, foil_run):
    scene, _, foil, _ = foil_run
    scene.frame_set(FRAME_START + 4)
    assert foil.active_shape_key_index == 4
    bpy.ops.object.mode_set(mode="EDIT")
    with pytest.raises(RuntimeError, match=f"editing iteration 4 .* last iteration, {ITERATIONS}"):
        bpy.ops.ffmg.step_foil(iterations=2)
    assert foil.mode == "EDIT" and foil["ffmg_iterations"] == ITERATIONS


def _uv_sphere(location, radius, rotation=(0.3, -0.2, 0.5)):
    bpy.ops.mesh.primitive_uv_sphere_add(segments=32, ring_count=16, radius=radius, location=location)
    sphere = bpy.context.active_object
    sphere.rotation_euler = rotation
    bpy.context.view_layer.update()
    return sphere


def _world(obj):
    m = np.array(obj.matrix_world)
    return _co(obj.data.vertices) @ m[:3, :3].T + m[:3, 3]


def test_run_foil_starts_from_a_uv_sphere_around_the_cloud(extension, clean_scene):
    scene = clean_scene
    scene.ffmg.subdivision_level = 1
    scene.ffmg.deformation_max_iterations = 12
    points = _blob(seed=4) + [1.0, -2.0, 0.5]
    cloud = _cloud(scene, points)
    c = points.mean(axis=0)
    sphere = _uv_sphere(c, 1.05 * np.linalg.norm(points - c, axis=1).max())
    scene.ffmg.start_object = sphere
    bpy.context.view_layer.objects.active = cloud
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    foil = bpy.context.active_object
    assert foil not in (cloud, sphere) and foil["ffmg_iterations"] == 12
    np.testing.assert_allclose(_key(foil, 0), _world(sphere), atol=1e-5)  # iteration 0 is the sphere
    faces = _triangles(foil)
    assert len(faces) == 2 * 32 * (16 - 1)  # its quads split in two, its pole fans kept
    for j in (0, 6, 12):
        _assert_promises(_key(foil, j), faces, points, f"at iteration {j}")
    assert foil["ffmg_enclosed_fraction"] == 1.0 and foil["ffmg_self_intersections"] == 0
    compat = importlib.import_module(f"{extension.module_name}.operators.compat")
    volumes = compat.keys_of(compat.find_fcurve(foil, '["ffmg_volume"]'))[:, 1]
    assert volumes[-1] < 0.9 * volumes[0]  # it contracted from the sphere


def test_a_start_mesh_that_misses_points_is_refused(extension, clean_scene):
    scene = clean_scene
    scene.ffmg.subdivision_level = 1
    points = _blob(seed=4)
    cloud = _cloud(scene, points)
    c = points.mean(axis=0)
    sphere = _uv_sphere(c, 0.6 * np.linalg.norm(points - c, axis=1).max())
    scene.ffmg.start_object = sphere
    bpy.context.view_layer.objects.active = cloud
    m = np.array(sphere.matrix_world)
    bm = bmesh.new()
    bm.from_mesh(sphere.data)
    bmesh.ops.triangulate(bm, faces=bm.faces[:])
    tris = np.array([[v.index for v in f.verts] for f in bm.faces])
    bm.free()
    outside = _outside(_world(sphere), tris, points)
    assert 0 < len(outside) < len(points)
    objects = set(bpy.data.objects.keys())
    with pytest.raises(RuntimeError, match=rf"{len(outside)} points of the cloud are outside the start mesh"):
        bpy.ops.ffmg.run_foil()
    assert set(bpy.data.objects.keys()) == objects
    selected = np.zeros(len(points), dtype=bool)
    cloud.data.vertices.foreach_get("select", selected)
    assert sorted(np.flatnonzero(selected)) == sorted(outside)
    scene.ffmg.start_object = cloud  # the cloud itself is no start
    with pytest.raises(RuntimeError, match="is the cloud itself"):
        bpy.ops.ffmg.run_foil()
    assert np.allclose(m, np.array(sphere.matrix_world))


def _window():
    wm = bpy.context.window_manager
    if not wm.windows:
        pytest.skip("no window: Blender's undo needs one")
    window = wm.windows[0]
    return bpy.context.temp_override(window=window, screen=window.screen)


def test_undo_after_a_step_from_an_edit_returns_to_the_edit(extension, clean_scene):
    scene = clean_scene
    scene.ffmg.subdivision_level = 1
    scene.ffmg.deformation_max_iterations = 6
    points = _blob()
    _cloud(scene, points)
    assert bpy.ops.ffmg.run_foil("EXEC_DEFAULT", True) == {"FINISHED"}
    name = bpy.context.active_object.name
    foil = bpy.data.objects[name]
    with _Editing(foil) as bm:
        edges = {e for f in bm.faces if f.index % 3 == 0 for e in f.edges}
        bmesh.ops.subdivide_edges(bm, edges=list(edges), cuts=1, use_grid_fill=True)
    bpy.ops.object.mode_set(mode="OBJECT")
    with _window():
        assert bpy.ops.ed.undo_push(message="Subdivide the foil") == {"FINISHED"}
    edited = _key(foil, 6)
    polygons = len(foil.data.polygons)
    assert bpy.ops.ffmg.step_foil("EXEC_DEFAULT", True, iterations=2) == {"FINISHED"}
    assert bpy.data.objects[name]["ffmg_iterations"] == 8
    with _window():
        assert bpy.ops.ed.undo() == {"FINISHED"}
    foil = bpy.data.objects[name]  # undo restores the file: look the foil up again
    assert foil["ffmg_iterations"] == 6 and len(foil.data.polygons) == polygons
    assert len(foil.data.shape_keys.key_blocks) == 7
    np.testing.assert_array_equal(_key(foil, 6), edited)
    assert bpy.ops.ffmg.step_foil(iterations=2) == {"FINISHED"}  # and the edit can be stepped on again
    assert bpy.data.objects[name]["ffmg_iterations"] == 8


def test_the_foil_panel_offers_the_start_mesh(extension, clean_scene):
    panels = importlib.import_module(f"{extension.module_name}.panels")
    context = type("Ctx", (), {"active_object": None, "scene": clean_scene})()
    log = draw(panels.foil.FFMG_PT_foil, context)
    assert ("prop", "start_object") in [entry[:2] for entry in log]


def test_run_foil_starts_from_an_earlier_foil(extension, clean_scene):
    """An earlier foil as the start: its shape on the current frame (shape keys evaluated), its
    snapped vertices put back on their points, every point enclosed."""
    scene = clean_scene
    scene.ffmg.subdivision_level = 1
    scene.ffmg.deformation_max_iterations = 10
    points = _blob(seed=6)
    cloud = _cloud(scene, points)
    cloud.location = (0.3, 0.1, -0.2)  # world coordinates that float32 does not hold exactly
    bpy.context.view_layer.update()
    points = _world(cloud)
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    earlier = bpy.context.active_object
    scene.frame_set(scene.frame_start + 6)
    shown = _key(earlier, 6)
    scene.ffmg.start_object = earlier
    bpy.context.view_layer.objects.active = cloud
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    foil = bpy.context.active_object
    assert foil != earlier and foil["ffmg_cloud"] == cloud
    np.testing.assert_allclose(_key(foil, 0), shown, atol=1e-5)
    faces = _triangles(foil)
    for j in (0, 10):
        _assert_promises(_key(foil, j), faces, points, f"at iteration {j}")
    assert foil["ffmg_enclosed_fraction"] == 1.0 and foil["ffmg_self_intersections"] == 0


def test_bad_start_meshes_and_foils_without_their_frames_are_refused(extension, clean_scene):
    scene = clean_scene
    scene.ffmg.subdivision_level = 1
    scene.ffmg.deformation_max_iterations = 3
    points = _blob(60)
    cloud = _cloud(scene, points)
    scene.ffmg.start_object = _cloud(scene, points * 3, name="Loose Points")  # a mesh without faces
    bpy.context.view_layer.objects.active = cloud
    objects = set(bpy.data.objects.keys())
    with pytest.raises(RuntimeError, match="The start mesh is not a closed surface: it has 0 triangles"):
        bpy.ops.ffmg.run_foil()
    sphere = _uv_sphere(points.mean(axis=0), 10.0)
    with _Editing(sphere) as bm:  # a hole in it
        bmesh.ops.delete(bm, geom=bm.faces[:2], context="FACES_ONLY")
    bpy.ops.object.mode_set(mode="OBJECT")
    scene.ffmg.start_object = sphere
    bpy.context.view_layer.objects.active = cloud
    with pytest.raises(RuntimeError, match="The start mesh is not closed: .* edges border a hole"):
        bpy.ops.ffmg.run_foil()
    assert set(bpy.data.objects.keys()) == objects | {sphere.name}
    scene.ffmg.start_object = None
    assert bpy.ops.ffmg.run_foil() == {"FINISHED"}
    foil = bpy.context.active_object
    foil.shape_key_remove(foil.data.shape_keys.key_blocks[1])
    with pytest.raises(RuntimeError, match="frames were changed: it has 3 shape keys for its 4 iterations"):
        bpy.ops.ffmg.step_foil(iterations=1)
