"""ffmg.optimize_mirror in Blender, against exact optics.

A paraboloid lit along its axis focuses at f = R/2 exactly, so a paraboloid tilted under a fixed
Sun lamp is aligned again when its axis is back along the beam. A plane facet sends the sun's
beam d to the tower T from its centre c when its normal bisects −d and (T − c)/|T − c|.
"""

import json
import math

import bpy
import numpy as np
import pytest
from layout import draw, labels
from mathutils import Matrix, Vector

R, D = 2.0, 0.5


def _activate(obj):
    for o in bpy.context.selected_objects:
        o.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj


def _sun(direction, angle_deg=0.0):
    data = bpy.data.lights.new("Sun", type="SUN")
    data.angle = math.radians(angle_deg)
    lamp = bpy.data.objects.new("Sun", data)
    bpy.context.scene.collection.objects.link(lamp)
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    # The lamp's −Z along d: a rotation taking −Z onto d.
    lamp.rotation_mode = "QUATERNION"
    lamp.rotation_quaternion = Vector((0, 0, -1)).rotation_difference(Vector(d.tolist()))
    bpy.context.view_layer.update()
    bpy.context.scene.ffmg.source_object = lamp
    return lamp


def _axis(obj):
    m = np.array(obj.matrix_world)
    return m[:3, 2] / np.linalg.norm(m[:3, 2])


def _angle(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return math.degrees(math.atan2(np.linalg.norm(np.cross(a, b)), a @ b))


def test_a_tilted_paraboloid_is_aligned_and_the_steps_play_back(clean_scene):
    scene = clean_scene
    scene.frame_start = 1
    assert bpy.ops.ffmg.add_mirror(shape="PARABOLIC", radius_of_curvature=R, aperture=D) == {"FINISHED"}
    mirror = bpy.context.active_object
    assert bpy.ops.ffmg.add_detector() == {"FINISHED"}  # at the focus (0, 0, R/2)
    det = bpy.context.active_object
    _sun([0, 0, -1])
    mirror.rotation_euler = (math.radians(2.0), math.radians(-1.5), 0.0)
    bpy.context.view_layer.update()
    tilted = _axis(mirror)
    _activate(mirror)
    assert bpy.ops.ffmg.optimize_mirror(rays=1000) == {"FINISHED"}
    assert _angle(_axis(mirror), [0, 0, 1]) < 0.01
    assert np.allclose(np.array(mirror.matrix_world)[:3, 3], 0, atol=1e-6)  # tilted about its vertex
    a = json.loads(det["ffmg_alignment"])
    assert a["after"]["rms_target"] < 1e-3 * a["before"]["rms_target"]
    assert det["ffmg_rms_target"] == pytest.approx(a["after"]["rms_target"])
    # The steps are keyed: the start pose at frame 1, the aligned one at the last frame.
    steps = a["steps"]
    assert steps >= 3 and scene.frame_current == steps
    scene.frame_set(1)
    assert _angle(_axis(mirror), tilted) < 1e-4
    scene.frame_set(steps)
    assert _angle(_axis(mirror), [0, 0, 1]) < 0.01
    # The sidebar shows the result, from the detector or the mirror.
    _activate(det)
    log = labels(draw(bpy.types.FFMG_PT_rays_results, bpy.context))
    assert "Alignment" in log and "RMS after" in log and "Encircled 80%" in log
    # Run again from the aligned pose (the detector active): nothing to gain, the keys replaced.
    assert bpy.ops.ffmg.optimize_mirror(rays=1000) == {"FINISHED"}
    assert _angle(_axis(mirror), [0, 0, 1]) < 0.01


def _facet(name, parent, centre, tilt):
    half = 0.25
    v = [(-half, -half, 0.0), (half, -half, 0.0), (half, half, 0.0), (-half, half, 0.0)]
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(v, [], [(0, 1, 2, 3)])
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    obj.parent = parent
    obj.location = centre
    obj.rotation_euler = [math.radians(t) for t in tilt] + [0.0]
    obj["ffmg_segment_of"] = parent.name
    return obj


def test_a_heliostat_field_sends_the_sun_to_the_tower(clean_scene):
    field = bpy.data.objects.new("Field", bpy.data.meshes.new("Field"))  # the parent: no faces of its own
    bpy.context.scene.collection.objects.link(field)
    rng = np.random.default_rng(2)
    centres = [(x, y, 0.0) for x in (-1.5, 0.0, 1.5) for y in (-1.5, 1.5)]
    facets = [_facet(f"Facet {i}", field, c, rng.uniform(-5, 5, 2)) for i, c in enumerate(centres)]
    tower = np.array([0.0, 12.0, 12.0])
    det = bpy.data.objects.new("Receiver", bpy.data.meshes.new("Receiver"))
    bpy.context.scene.collection.objects.link(det)
    facing = -tower / np.linalg.norm(tower)
    det.matrix_world = (
        Matrix.Translation(tower.tolist())
        @ Vector((0, 0, 1)).rotation_difference(Vector(facing.tolist())).to_matrix().to_4x4()
    )
    det["ffmg_detector_of"] = field.name
    d = np.array([0.1, 0.4, -0.9])
    d /= np.linalg.norm(d)
    _sun(d)
    _activate(field)
    assert bpy.ops.ffmg.optimize_mirror(rays=400, max_tilt=30.0) == {"FINISHED"}
    for c, facet in zip(centres, facets):
        to_tower = (tower - c) / np.linalg.norm(tower - c)
        bisector = (-d + to_tower) / np.linalg.norm(-d + to_tower)
        assert _angle(_axis(facet), bisector) < 0.01
    a = json.loads(field["ffmg_alignment"])
    assert len(a["parts"]) == 6 and 0 < a["fill_factor"] < 1 and a["gap_loss"] > 0


def test_a_segmented_mirror_is_split_into_segments_and_refocused(clean_scene, tmp_path):
    clean_scene.ffmg.ray_count = 20000
    clean_scene.ffmg.grid_resolution = 16
    assert bpy.ops.ffmg.add_segmented_mirror(
        layout="HEX", shape="PARABOLIC", radius_of_curvature=R, aperture=D, tile=0.2, tilt=0.5, seed=4
    ) == {"FINISHED"}
    mirror = bpy.context.active_object
    n_segments = mirror["ffmg_segments"]
    assert bpy.ops.ffmg.add_detector() == {"FINISHED"}
    det = bpy.context.active_object
    det.location = (0.0, 0.0, R / 2)  # the paraboloid's focus
    _activate(mirror)
    assert bpy.ops.ffmg.optimize_mirror(dofs={"PITCH", "AZIMUTH", "ROLL"}, rays=300) == {"FINISHED"}
    kids = [c for c in mirror.children if c.get("ffmg_segment_of") == mirror.name]
    assert len(kids) == n_segments and len(mirror.data.polygons) == 0
    a = json.loads(det["ffmg_alignment"])
    assert a["after"]["rms_target"] < 0.05 * a["before"]["rms_target"]
    # Each segment back on the paraboloid z = r²/(2R) (world = the mirror's frame here).
    for k in kids:
        co = np.empty(3 * len(k.data.vertices))
        k.data.vertices.foreach_get("co", co)
        m = np.array(k.matrix_world)
        w = co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
        assert np.abs(w[:, 2] - (w[:, 0] ** 2 + w[:, 1] ** 2) / (2 * R)).max() < 2e-5
    # The whole mirror (its segments) casts rays and analyses its spot as one.
    path = tmp_path / "seg.npz"
    _activate(mirror)
    assert bpy.ops.ffmg.cast_rays(export_path=str(path)) == {"FINISHED"}
    with np.load(path) as z:
        seg = z["segment"][z["valid"]]
    assert set(np.unique(seg)) == set(range(n_segments))
    _activate(det)
    assert bpy.ops.ffmg.analyze_spot() == {"FINISHED"}
    assert det["ffmg_rms_radius"] < 0.05 * a["before"]["rms_target"]


def test_bad_requests_are_refused_and_change_nothing(clean_scene):
    with pytest.raises(RuntimeError, match="No active object"):
        bpy.ops.ffmg.optimize_mirror()
    assert bpy.ops.ffmg.add_mirror(shape="PARABOLIC", radius_of_curvature=R, aperture=D) == {"FINISHED"}
    mirror = bpy.context.active_object
    with pytest.raises(RuntimeError, match="no detector"):
        bpy.ops.ffmg.optimize_mirror()
    bpy.ops.ffmg.add_detector()
    _activate(mirror)
    with pytest.raises(RuntimeError, match="degree of freedom"):
        bpy.ops.ffmg.optimize_mirror(dofs=set())
    _sun([0, 0, -1])
    _activate(mirror)
    mirror.rotation_euler = (math.radians(100), 0, 0)  # the sun's light falls on its back
    bpy.context.view_layer.update()
    before = np.array(mirror.matrix_world)
    with pytest.raises(RuntimeError, match="90°"):
        bpy.ops.ffmg.optimize_mirror(rays=100)
    assert np.allclose(np.array(mirror.matrix_world), before) and "ffmg_alignment" not in mirror
    assert mirror.animation_data is None
