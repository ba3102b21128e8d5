"""Undo after a run, in background mode.

Undo does work without a user at the keyboard: the bpy module (and ``blender -b``) has a
window manager with one window and an undo stack. ``bpy.ops.ed.undo`` only polls true
with that window in the context, and an operator called from Python pushes its undo step
only when asked (``bpy.ops.ffmg.x('EXEC_DEFAULT', True)``), as a button press does. Undo
restores the file from memory, so objects are looked up again by name afterwards.
"""

import bpy
import numpy as np
import pytest


@pytest.fixture(autouse=True)
def paper_membrane(clean_scene):
    """These are tests of the paper's foil (edge springs, one mesh keyed as shape keys), whichever
    membrane is the default; the tension foil's are in test_tension_foil.py."""
    clean_scene.ffmg.membrane = "EDGE_SPRINGS"


def _window_context():
    wm = bpy.context.window_manager
    if not wm.windows:
        pytest.skip("no window: Blender's undo needs one")
    window = wm.windows[0]
    return bpy.context.temp_override(window=window, screen=window.screen)


def _undo(steps=1):
    with _window_context():
        for _ in range(steps):
            assert bpy.ops.ed.undo.poll()
            assert bpy.ops.ed.undo() == {"FINISHED"}


def _redo():
    with _window_context():
        assert bpy.ops.ed.redo() == {"FINISHED"}


def _push(message):
    with _window_context():
        assert bpy.ops.ed.undo_push(message=message) == {"FINISHED"}


def _user_scene(scene):
    """A user's own object, moved and edited, recorded as an undo step like any user action."""
    mesh = bpy.data.meshes.new("User Mesh")
    mesh.vertices.add(4)
    mesh.vertices.foreach_set("co", np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], np.float32).ravel())
    obj = bpy.data.objects.new("User Object", mesh)
    scene.collection.objects.link(obj)
    obj.location = (3.0, -2.0, 0.5)
    obj["note"] = "mine"
    _push("User's scene")


def _user_intact():
    obj = bpy.data.objects.get("User Object")
    assert obj is not None and obj.type == "MESH"
    assert tuple(obj.location) == pytest.approx((3.0, -2.0, 0.5)) and obj["note"] == "mine"
    co = np.empty(12, dtype=np.float32)
    obj.data.vertices.foreach_get("co", co)
    np.testing.assert_array_equal(co.reshape(-1, 3)[3], [0, 0, 1])
    assert "User Object" in bpy.context.scene.objects


def _names():
    return set(bpy.data.objects.keys())


def _run(op, **kwargs):
    """Call an operator as a button press does: with its undo step."""
    assert op("EXEC_DEFAULT", True, **kwargs) == {"FINISHED"}
    return bpy.context.active_object.name


def test_undo_removes_each_run_and_keeps_the_users_objects(clean_scene):
    scene = clean_scene
    scene.ffmg.ray_count, scene.ffmg.grid_resolution, scene.ffmg.draw_ray_count = 3000, 12, 20
    scene.ffmg.subdivision_level, scene.ffmg.deformation_max_iterations = 1, 8
    _user_scene(scene)
    start = _names()

    mirror = _run(bpy.ops.ffmg.add_mirror)
    after_mirror = _names()
    cloud = _run(bpy.ops.ffmg.cast_rays, grid_output="IMAGE")
    after_cast = _names()
    assert {f"{mirror} Focal Body", f"{mirror} Rays"} <= after_cast - after_mirror
    image = bpy.data.objects[cloud]["ffmg_grid_image"].name
    foil = _run(bpy.ops.ffmg.run_foil)
    iterations = bpy.data.objects[foil]["ffmg_iterations"]
    assert _run(bpy.ops.ffmg.step_foil, iterations=2) == foil
    assert bpy.data.objects[foil]["ffmg_iterations"] == iterations + 2

    _undo()  # the step: the foil is back where run_foil left it
    assert bpy.data.objects[foil]["ffmg_iterations"] == iterations
    _undo()  # the foil
    assert _names() == after_cast and bpy.data.objects[cloud].get("ffmg_grid_image") is not None
    _undo()  # the cast: focal body, rays and the grid image
    assert _names() == after_mirror and image not in bpy.data.images
    assert "ffmg_rays" not in bpy.data.objects[mirror]
    _undo()  # the mirror
    assert _names() == start
    _user_intact()

    _redo()  # and redo brings the mirror back on its exact surface
    assert mirror in _names() and "ffmg_mirror" in bpy.data.objects[mirror]
    _user_intact()


def test_a_refused_run_pushes_no_undo_step(clean_scene):
    _user_scene(clean_scene)
    start = _names()
    mirror = _run(bpy.ops.ffmg.add_mirror)
    bpy.context.view_layer.objects.active = bpy.data.objects["User Object"]  # no faces: not a mirror
    with pytest.raises(RuntimeError, match="no faces"):
        bpy.ops.ffmg.cast_rays("EXEC_DEFAULT", True)
    assert _names() == start | {mirror}
    _undo()  # one undo takes back the mirror: the refusal left no step of its own
    assert _names() == start
    _user_intact()
