"""The numpy mesh tracer against brute force and against the exact sphere.

A tessellated sphere's vertices lie on the sphere, but its flat faces tilt by up to about
half the angle an edge subtends at the centre, so flat-shaded reflections err by up to
twice that. Interpolated vertex normals are exact at the vertices and off only by the
curvature within a triangle, so their reflections are much closer to exact.
"""

import numpy as np
import pytest

from ffmg_addon.mirrors import MirrorSurface, mirror_mesh
from ffmg_addon.optics.mesh_trace import MeshTracer, face_normals, interpolated_normals, trace_mesh
from ffmg_addon.optics.sources import Source, aperture_for_surface, make_rays
from ffmg_addon.optics.trace import trace_surface


def brute_force(v, f, o, d):
    """Nearest hit over every triangle, ray by ray (Möller–Trumbore written out again)."""
    best = np.full(len(o), np.inf)
    face = np.full(len(o), -1)
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    e1, e2 = b - a, c - a
    for i in range(len(o)):
        p = np.cross(d[i], e2)
        det = (e1 * p).sum(1)
        tv = o[i] - a
        u = (tv * p).sum(1) / det
        q = np.cross(tv, e1)
        w = (q @ d[i]) / det
        t = (e2 * q).sum(1) / det
        ok = (u >= 0) & (w >= 0) & (u + w <= 1) & (t > 0)
        if ok.any():
            j = np.flatnonzero(ok)[np.argmin(t[ok])]
            best[i], face[i] = t[j], j
    return best, face


def test_broad_phase_matches_brute_force_on_a_random_soup():
    rng = np.random.default_rng(3)
    v = rng.random((300, 3))
    f = rng.integers(0, 300, (200, 3))
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    o = rng.random((400, 3)) * 2 - 0.5
    d = rng.normal(size=(400, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    tr = MeshTracer(v, f, cells_per_side=7)
    t, face, hit = tr.intersect(o, d)
    tb, fb = brute_force(v, f, o, d)
    assert np.array_equal(np.isfinite(t), np.isfinite(tb))
    m = np.isfinite(t)
    assert m.sum() > 50
    np.testing.assert_allclose(t[m], tb[m], rtol=1e-12)
    np.testing.assert_array_equal(face[m], fb[m])


def test_interpolated_normals_exact_at_vertices_and_blend_inside():
    v = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    vn = np.array([[0.0, 0, 1], [1, 0, 0], [0, 1, 0]])
    f = np.array([[0, 1, 2]])
    n = interpolated_normals(v, vn, f, np.zeros(4, int), np.vstack([v, v.mean(0)]))
    np.testing.assert_allclose(n[:3], vn, atol=1e-15)
    np.testing.assert_allclose(n[3], np.ones(3) / np.sqrt(3), atol=1e-15)


def test_tessellated_sphere_smooth_normals_close_to_exact_flat_visibly_worse():
    s = MirrorSurface("SPHERICAL", 2.0, 1.2)
    v, f, vn = mirror_mesh(s, 40)
    rays = make_rays(aperture_for_surface(s), [Source(20000)], "RANDOM", seed=2)
    exact = trace_surface(s, rays.origins, rays.directions)
    smooth = trace_mesh(v, f, rays.origins, rays.directions, vn)
    flat = trace_mesh(v, f, rays.origins, rays.directions, vn, smooth=False)
    m = smooth.valid & exact.valid
    assert m.mean() > 0.999  # only rays past the polygonal rim can miss
    # Hit points: within the sagitta of a face: a triangle inscribed in the sphere with
    # circumradius ρ ≤ its longest edge L departs from it by at most R − √(R² − ρ²) ≈ ρ²/(2R).
    L = np.linalg.norm(v[f] - v[f[:, [1, 2, 0]]], axis=2).max()
    assert np.abs(smooth.hit[m] - exact.hit[m]).max() < L**2 / (2 * 2.0)
    err_s = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", smooth.direction[m], exact.direction[m]), -1, 1)))
    err_f = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", flat.direction[m], exact.direction[m]), -1, 1)))
    assert err_s.max() < 0.01  # degrees
    assert err_f.max() > 0.1
    assert err_f.mean() > 20 * err_s.mean()
    # The flat normals are what the faces say.
    fn = face_normals(v, f)
    assert (fn[:, 2] > 0).all()


def test_segment_ids_reach_the_records_and_second_bounces_on_a_mesh():
    s = MirrorSurface("SPHERICAL", 1.0, 2 * np.sin(np.radians(80)))
    v, f, vn = mirror_mesh(s, 60)
    cen = v[f].mean(axis=1)
    segment = (np.hypot(cen[:, 0], cen[:, 1]) > 0.5).astype(int)  # an inner disc and an outer ring
    theta = np.radians([20.0, 45.0])
    o = np.stack([np.sin(theta), 0 * theta, np.full(2, 2.0)], axis=1)
    d = np.tile([0.0, 0, -1], (2, 1))
    r = trace_mesh(v, f, o, d, vn, segment=segment, max_bounces=4)
    assert list(r.segment) == [0, 1]
    assert list(r.bounces) == [1, 2]
    # Second hit of the 45° ray at polar angle 3θ − π (see test_optics_trace).
    phi = 3 * theta[1] - np.pi
    np.testing.assert_allclose(r.path[1, 1], [np.sin(phi), 0, 1 - np.cos(phi)], atol=2e-3)


@pytest.mark.parametrize(
    "surface",
    [
        MirrorSurface("SPHERICAL", 2.0, 1.0),
        MirrorSurface("SPHERICAL", 1.0, 1.9),  # deep: many rays bounce again
        MirrorSurface("PARABOLIC", 0.5, 3.0),
    ],
)
@pytest.mark.parametrize("float32", [False, True])
def test_rebounce_bound_changes_no_trace(surface, float32):
    """Skipping reflected rays that MirrorBound proves cannot return leaves every record as it was."""
    from ffmg_addon.optics.rebounce import MirrorBound
    from ffmg_addon.optics.trace import trace

    v, f, vn = mirror_mesh(surface, 24)
    if float32:  # as Blender stores vertices
        v = v.astype(np.float32).astype(float)
    bound = MirrorBound.build(v, f)
    assert bound is not None  # a bowl lies on its hull, with the rim's plane free
    rays = make_rays(aperture_for_surface(surface), [Source(4000), Source(2000, 10.0, 40.0)], "RANDOM", 2)
    tracer = MeshTracer(v, f, vn)
    a = trace(tracer.intersector(), rays.origins, rays.directions, 4, cannot_return=bound)
    b = trace(tracer.intersector(), rays.origins, rays.directions, 4)
    for field in ("valid", "bounces", "truncated", "segment", "path", "direction"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    if surface.radius_of_curvature == 2.0:
        from ffmg_addon.optics.trace import reflect

        v_ = a.valid & (rays.source == 0)
        out = reflect(rays.directions[v_], a.first_normal[v_])
        assert bound(a.first_hit[v_], out).all()  # a shallow bowl: every on-axis ray is spared


def test_rebounce_bound_refuses_meshes_off_their_hull():
    from ffmg_addon.optics.rebounce import MirrorBound

    s = MirrorSurface("SPHERICAL", 2.0, 1.0)
    v, f, _ = mirror_mesh(s, 12)
    wavy = v.copy()
    wavy[:, 2] += 0.01 * np.sin(20 * wavy[:, 0])
    assert MirrorBound.build(wavy, f) is None
    vt, ft, _ = mirror_mesh(s, 12, thickness=0.05)  # a solid: its concave front is inside its hull
    assert MirrorBound.build(vt, ft) is None
    flat = v.copy()
    flat[:, 2] = 0.0
    assert MirrorBound.build(flat, f) is None
    # A closed convex solid has no free face: nothing can be spared.
    t = np.linspace(0, 2 * np.pi, 9)[:-1]
    ring = np.stack([np.cos(t), np.sin(t), np.zeros_like(t)], axis=1)
    pts = np.concatenate([ring, [[0, 0, 1.0], [0, 0, -1.0]]])
    faces = [[i, (i + 1) % 8, 8] for i in range(8)] + [[(i + 1) % 8, i, 9] for i in range(8)]
    assert MirrorBound.build(pts, np.array(faces)) is None


def _corners(v, f, normals_per_corner):
    return f.ravel(), normals_per_corner.reshape(-1, 3)


def test_faceted_fraction_tells_flat_shading_on_a_curve_from_smooth_and_from_a_plate():
    from ffmg_addon.optics.mesh_trace import faceted_fraction

    v, f, _ = mirror_mesh(MirrorSurface("SPHERICAL", 2.0, 1.0), resolution=12)
    flat = np.repeat(face_normals(v, f), 3, axis=0)  # every corner its face's normal
    centre = np.array([0.0, 0.0, 2.0])
    exact = (centre - v) / np.linalg.norm(centre - v, axis=1, keepdims=True)  # the sphere's own normals
    assert faceted_fraction(*_corners(v, f, flat)) == 1.0
    assert faceted_fraction(*_corners(v, f, exact[f])) == 0.0
    # A flat plate shaded flat: every normal agrees, nothing is faceted.
    plate = v * [1.0, 1.0, 0.0]
    assert faceted_fraction(*_corners(plate, f, np.repeat(face_normals(plate, f), 3, axis=0))) == 0.0
    # Half the faces flat-shaded: those touching a crease count (at least the half made flat).
    half = exact[f].copy()
    half[: len(f) // 2] = np.repeat(face_normals(v, f[: len(f) // 2]), 3, axis=0).reshape(-1, 3, 3)
    assert 0.5 <= faceted_fraction(*_corners(v, f, half)) < 1.0
