"""The core pieces behind Render Video, the foil's history across runs, the detector's focus and
the cast through an intersector (issue 16: core maths out of the operators)."""

from __future__ import annotations

import numpy as np
import pytest

from ffmg_addon.history import stitch_history, stitch_tests
from ffmg_addon.mirrors import MirrorSurface, mirror_mesh
from ffmg_addon.optics.cast import MeshMirror, cast, cast_surface, trace_mirror
from ffmg_addon.optics.detector import paraxial_focus
from ffmg_addon.optics.errors import OpticsError
from ffmg_addon.optics.mesh_trace import MeshTracer
from ffmg_addon.optics.params import RayParams
from ffmg_addon.video import frame_plan, point_radius, view_frame


def test_frame_plan_spends_the_frames_where_the_volume_changes():
    # All the change in iterations 0..10 of 100 (geometric decay), nothing after.
    v = np.concatenate([100.0 * 0.5 ** np.arange(11), np.zeros(90)])
    plan = frame_plan(v, frames=100, hold=20, lead=5)
    assert len(plan) == 5 + 100 + 20
    assert plan[0] == 0 and plan[-1] == 100 and (np.diff(plan) >= 0).all()
    body = plan[5:105]
    assert body.max() <= 10  # the contraction part ends where 99.5% of the change is done
    # iteration 1 halves the volume: it gets about half of the contraction's frames
    assert 40 <= np.count_nonzero(body <= 1) <= 60
    # the run-out reaches the last iteration through the still ones
    assert set(plan[105:]) >= {100}


def test_frame_plan_of_a_still_foil_and_of_one_iteration():
    assert list(frame_plan(np.ones(5), frames=5)) == [0, 1, 2, 3, 4]
    assert list(frame_plan([3.0], frames=3)) == [0, 0, 0]


def test_view_frame_fills_the_picture_and_lays_the_long_axis_across():
    rng = np.random.default_rng(1)
    pts = rng.normal(size=(500, 3)) * [0.05, 0.05, 0.4] + [1.0, -2.0, 3.0]  # long along z
    for aspect in (4 / 3, 0.75):
        view = view_frame(pts, aspect=aspect, margin=1.1, top=0.1)
        m = view.matrix
        x, y, back = m[:3, 0], m[:3, 1], m[:3, 2]
        np.testing.assert_allclose(m[:3, :3].T @ m[:3, :3], np.eye(3), atol=1e-12)
        assert abs(x[2]) > 0.9  # the long axis runs across the picture
        rel = pts - m[:3, 3]
        assert (rel @ back < 0).all()  # everything in front of the camera
        px, py = rel @ x, rel @ y
        half_w = view.ortho_scale / 2 if aspect >= 1 else view.ortho_scale * aspect / 2
        half_h = half_w / aspect
        assert np.abs(px).max() <= half_w and py.min() >= -half_h and py.max() <= half_h * (1 - 0.1) + 1e-9
        # filled: the subject spans at least 1/1.1 of the width or of the free height
        assert max(np.ptp(px) / (2 * half_w), np.ptp(py) / (2 * half_h * 0.9)) >= 1 / 1.1 - 1e-9
    long_axis = np.linalg.svd(pts - pts.mean(axis=0), full_matrices=False)[2][0]
    assert view.width == pytest.approx(np.ptp(pts @ long_axis), rel=1e-9)


def test_point_radius_is_a_third_of_the_spacing():
    g = np.stack(np.meshgrid(*[np.arange(4) * 0.3] * 3, indexing="ij"), axis=-1).reshape(-1, 3)
    assert point_radius(g) == pytest.approx(0.1)
    assert point_radius(g[:1]) == 0.01


def test_history_is_stitched_after_the_stored_run():
    old = {"volume": np.array([3.0, 2.0, 1.5])}
    new = stitch_history([{"volume": 1.2, "area": 5.0}, {"volume": 1.1}], ("volume", "area"), old, first=2)
    np.testing.assert_array_equal(new["volume"], [3.0, 2.0, 1.5, 1.2, 1.1])
    np.testing.assert_array_equal(np.isnan(new["area"]), [True, True, True, False, True])
    empty = {"iteration": np.zeros(0), "vertex": np.zeros(0), "total": np.zeros((0, 3))}
    rows = [(4, np.array([7, 9]), {"test_total": np.ones((2, 3))})]
    t = stitch_tests(rows, ("total",), empty)
    assert list(t["iteration"]) == [4, 4] and list(t["vertex"]) == [7, 9] and t["total"].shape == (2, 3)


def _sphere_mesh(R=2.0, D=1.2):
    s = MirrorSurface("SPHERICAL", R, D)
    v, f, n = mirror_mesh(s, 40)
    return s, np.asarray(v, float), np.asarray(f), np.asarray(n, float)


def test_the_paraxial_focus_of_a_mesh_is_the_surfaces():
    s, v, f, n = _sphere_mesh()
    m = np.eye(4)
    m[:3, 3] = (0.5, -1.0, 0.2)
    exact, axis, half = paraxial_focus(s, m)
    np.testing.assert_allclose(exact, [0.5, -1.0, 0.2 + s.paraxial_focus])
    np.testing.assert_allclose(axis, [0, 0, 1])
    mesh = MeshMirror(v + m[:3, 3], f, n, None, v, m, "the sphere")
    focus, axis2, _ = paraxial_focus(mesh)
    np.testing.assert_allclose(axis2, axis)
    assert abs(focus[2] - exact[2]) < 2e-3 and np.hypot(*(focus[:2] - exact[:2])) < 1e-9
    with pytest.raises(OpticsError, match="has no faces"):
        paraxial_focus(MeshMirror(v, np.zeros((0, 3), dtype=int), None, None, v, np.eye(4), "the empty"))


def test_cast_takes_an_intersector_and_checks_once():
    """cast() with an intersector traces through it (here the core's own numpy tracer wrapped,
    counting calls); without one it uses the numpy tracer; both give the exact surface's focal
    body closely; bad settings are refused before anything is traced."""
    s, v, f, n = _sphere_mesh()
    p = RayParams(ray_count=4000, grid_resolution=24)
    calls = []
    inner = MeshTracer(v, f, n).intersector()

    def counting(*args):
        calls.append(len(args[0]))
        return inner(*args)

    counting.name = "mesh (counting)"
    mesh = MeshMirror(v, f, n, None, v, np.eye(4), "the sphere")
    a = cast(mesh, p, intersector=counting)
    b = cast(mesh, p)
    exact = cast_surface(s, None, p)
    assert a.path == "mesh (counting)" and b.path == "mesh (numpy)" and exact.path == "analytic"
    assert calls and sum(calls) >= 4000
    np.testing.assert_array_equal(a.records.valid, b.records.valid)
    np.testing.assert_allclose(a.records.hit[a.records.valid], b.records.hit[b.records.valid], atol=1e-9)
    assert abs(len(a.body.density) - len(exact.body.density)) <= 0.2 * len(exact.body.density)
    records, path = trace_mirror(s, p)
    assert path == "analytic" and records.valid.all()
    with pytest.raises(OpticsError, match="ray_count"):
        cast(mesh, RayParams(ray_count=0), intersector=counting)
    assert sum(calls) == len(a.records)  # the refusal traced nothing
