"""Exact analytic tracing against geometric optics derived here.

Sphere of radius R, centre C = (0, 0, R), light along −Z at height h, sin θ = h/R.
The hit is P = C + R (sin θ, 0, −cos θ) (in the ray's meridional plane), the normal
towards C is n = (−sin θ, 0, cos θ), and the law of reflection d' = d − 2(d·n)n gives
d' = (−sin 2θ, 0, cos 2θ). The reflected ray reaches the axis after t = h / sin 2θ
= R / (2 cos θ), at z = R − R cos θ + R cos 2θ / (2 cos θ) = R − R / (2 cos θ).

Paraboloid z = r²/(2R): focus at (0, 0, R/2) (z = r²/(4f), f = R/2), every ray passes it.

Meridional caustic: the rays P(θ) + s u(θ) envelope where ∂/∂θ(P + s u) ∥ u. With
P′ = R (cos θ, sin θ), u′ = −2 (cos 2θ, sin 2θ) ⟂ u: 2s = P′·(cos 2θ, sin 2θ) = R cos θ,
so s = R cos θ / 2 and the caustic point is (R sin³θ, R − R cos θ + (R cos θ / 2) cos 2θ).

Re-bounces in a deep sphere: the chord from P along d' has length −2 (P − C)·d' = 2R cos θ
and ends at C + R (−sin 3θ, 0, cos 3θ), the point at polar angle 3θ − π from −Z; there
the incidence angle is again θ and d'' = (sin 4θ, 0, −cos 4θ). In general the k-th hit is
at polar angle φ_k = (2k − 1) θ − (k − 1) π (point C + R (sin φ_k, 0, −cos φ_k)), and it
is on the mirror while |φ_k| ≤ θ_max, with sin θ_max = D / (2R).
"""

import dataclasses

import numpy as np
import pytest

from ffmg_addon.mirrors import MirrorSurface
from ffmg_addon.optics.errors import OpticsError
from ffmg_addon.optics.sources import Source, aperture_for_surface, make_rays
from ffmg_addon.optics.trace import (
    TraceResult,
    intersect_surface,
    result_to_world,
    similarity_scale,
    trace_surface,
)

R = 2.0


def implicit(surface, p):
    x, y, z = p[:, 0], p[:, 1], p[:, 2]
    Rc, k = surface.radius_of_curvature, surface.k
    if surface.shape == "CYLINDRICAL":
        return x**2 + (z - Rc) ** 2 - Rc**2
    return x**2 + y**2 - 2 * Rc * z + (1 + k) * z**2


def beam(surface, n=20000, sampling="RANDOM", sources=None):
    rays = make_rays(aperture_for_surface(surface), sources or [Source(n)], sampling, seed=1)
    return rays, trace_surface(surface, rays.origins, rays.directions)


@pytest.mark.parametrize(
    "surface",
    [
        MirrorSurface("SPHERICAL", R, 1.5),
        MirrorSurface("PARABOLIC", R, 1.5),
        MirrorSurface("CONIC", R, 1.5, -2.5),
        MirrorSurface("CONIC", R, 1.5, 0.7),
        MirrorSurface("CYLINDRICAL", R, 1.5),
    ],
)
def test_hits_on_surface_and_law_of_reflection(surface):
    rays, r = beam(surface)
    assert r.valid.all()
    p = r.hit
    # On the surface to 1e-9 R (the implicit equation has units of length²).
    assert np.abs(implicit(surface, p)).max() < 1e-9 * R**2
    assert surface.inside_aperture(p[:, 0], p[:, 1]).all()
    n = surface.normal(p[:, 0], p[:, 1] if surface.shape != "CYLINDRICAL" else 0 * p[:, 1])
    d, dr = rays.directions, r.direction
    # Angle of incidence = angle of reflection, and d, n, d' coplanar.
    np.testing.assert_allclose(np.einsum("ij,ij->i", dr, n), -np.einsum("ij,ij->i", d, n), atol=1e-12)
    assert np.abs(np.einsum("ij,ij->i", np.cross(d, n), dr)).max() < 1e-12
    np.testing.assert_allclose(np.linalg.norm(dr, axis=1), 1.0, atol=1e-14)


def test_sphere_axial_crossing_every_ray():
    s = MirrorSurface("SPHERICAL", R, 1.6)
    rays, r = beam(s, 50000)
    h = np.hypot(r.hit[:, 0], r.hit[:, 1])
    cos_t = np.sqrt(1 - (h / R) ** 2)
    d = r.direction
    t = -(r.hit[:, 0] * d[:, 0] + r.hit[:, 1] * d[:, 1]) / (d[:, 0] ** 2 + d[:, 1] ** 2)
    cross = r.hit + t[:, None] * d
    # The reflected ray really meets the axis (meridional) ...
    assert np.abs(cross[:, :2]).max() < 1e-12
    # ... at z = R − R/(2 cos θ), a distance R/(2 cos θ) from the hit point and from C.
    np.testing.assert_allclose(cross[:, 2], R - R / (2 * cos_t), atol=1e-12)
    np.testing.assert_allclose(t, R / (2 * cos_t), atol=1e-12)
    # The hit itself: P = C + R (sin θ ·, −cos θ).
    np.testing.assert_allclose(r.hit[:, 2], R - R * cos_t, atol=1e-12)


def test_paraboloid_perfect_focus():
    s = MirrorSurface("PARABOLIC", R, 3.0)  # a fast f/0.33 dish: still a perfect focus
    rays, r = beam(s, 20000, "HEXAPOLAR")
    f = np.array([0, 0, R / 2])
    rel = f - r.hit
    dist = np.linalg.norm(rel - np.einsum("ij,ij->i", rel, r.direction)[:, None] * r.direction, axis=1)
    assert dist.max() < 1e-9 * R
    # And it goes through the focus forwards, at distance z + f from the hit (focus–directrix).
    along = np.einsum("ij,ij->i", rel, r.direction)
    np.testing.assert_allclose(along, r.hit[:, 2] + R / 2, atol=1e-12)


def test_sphere_caustic_from_neighbouring_rays():
    s = MirrorSurface("SPHERICAL", R, 1.8)
    theta = np.linspace(0.05, np.arcsin(0.9 / R) - 1e-3, 200)
    dth = 1e-6
    h = R * np.sin(np.concatenate([theta, theta + dth]))
    o = np.stack([h, 0 * h, np.full_like(h, 1.0)], axis=1)
    d = np.tile([0.0, 0.0, -1.0], (len(h), 1))
    r = trace_surface(s, o, d)
    n = len(theta)
    p1, u1, p2, u2 = r.hit[:n], r.direction[:n], r.hit[n:], r.direction[n:]
    # Intersect each pair of neighbouring rays (in the XZ plane).
    A = np.stack([u1[:, [0, 2]], -u2[:, [0, 2]]], axis=2)
    # Batched solve of 2×2 systems; the explicit trailing axis keeps numpy 1 and 2 in agreement.
    st = np.linalg.solve(A, (p2 - p1)[:, [0, 2], None])[..., 0]
    q = p1[:, [0, 2]] + st[:, :1] * u1[:, [0, 2]]
    expect_x = R * np.sin(theta) ** 3
    expect_z = R - R * np.cos(theta) + 0.5 * R * np.cos(theta) * np.cos(2 * theta)
    np.testing.assert_allclose(q[:, 0], expect_x, atol=1e-5 * R)
    np.testing.assert_allclose(q[:, 1], expect_z, atol=1e-5 * R)
    np.testing.assert_allclose(st[:, 0], R * np.cos(theta) / 2, atol=1e-5 * R)


def test_off_axis_beam_on_sphere_focuses_about_the_tilted_axis():
    s = MirrorSurface("SPHERICAL", R, 1.2)
    src = Source(20000, field_angle=6.0, azimuth=30.0)
    rays, r = beam(s, sources=[src])
    a, p = np.radians(6.0), np.radians(30.0)
    d = -np.array([np.sin(a) * np.cos(p), np.sin(a) * np.sin(p), np.cos(a)])
    np.testing.assert_allclose(rays.directions, np.broadcast_to(d, rays.directions.shape), atol=1e-15)
    assert r.valid.all()  # the tilted beam still fills the aperture and hits it all
    # A sphere has no preferred axis: about the line through C along d, every ray behaves
    # like an on-axis one. Its height is h = |(P − C) × d|, and its reflected ray meets that
    # line at distance R/(2 cos θ) from C, towards the mirror (along d), as on the axis.
    C = np.array([0, 0, R])
    h = np.linalg.norm(np.cross(r.hit - C, d), axis=1)
    cos_t = np.sqrt(1 - (h / R) ** 2)
    # Closest points of the reflected lines to the tilted axis line C − s d.
    w0 = r.hit - C
    b = np.einsum("ij,j->i", r.direction, d)
    dd = np.einsum("ij,ij->i", w0, r.direction)
    e = w0 @ d
    denom = 1 - b**2
    s_axis = (e - b * dd) / denom
    t_ray = (b * e - dd) / denom
    gap = np.linalg.norm(w0 + t_ray[:, None] * r.direction - s_axis[:, None] * d, axis=1)
    assert gap.max() < 1e-10
    np.testing.assert_allclose(s_axis, R / (2 * cos_t), atol=1e-10)


def test_second_and_further_bounces_in_a_deep_sphere():
    th_max = np.radians(80.0)
    s = MirrorSurface("SPHERICAL", 1.0, 2 * np.sin(th_max))
    C = np.array([0.0, 0.0, 1.0])
    theta = np.radians([20.0, 40.0, 50.0, 60.0, 70.0])
    h = np.sin(theta)
    o = np.stack([h, 0 * h, np.full_like(h, 2.0)], axis=1)
    d = np.tile([0.0, 0.0, -1.0], (len(h), 1))
    r = trace_surface(s, o, d, max_bounces=6)

    def expected_hits(t):
        out = []
        for k in range(1, 10):
            phi = (2 * k - 1) * t - (k - 1) * np.pi
            if abs(phi) > th_max:
                break
            out.append(C + np.array([np.sin(phi), 0, -np.cos(phi)]))
        return np.array(out)

    for i, t in enumerate(theta):
        e = expected_hits(t)
        assert r.bounces[i] == len(e), np.degrees(t)
        np.testing.assert_allclose(r.path[i, : len(e)], e, atol=1e-12)
        assert np.isnan(r.path[i, len(e) :]).all()
    # Two bounces (40°, 50°): the final direction is (sin 4θ, 0, −cos 4θ).
    for i in (1, 2):
        np.testing.assert_allclose(r.direction[i], [np.sin(4 * theta[i]), 0, -np.cos(4 * theta[i])], atol=1e-12)
    assert list(r.bounces) == [1, 2, 2, 3, 4]
    # With a limit of 2 reflections the 60° and 70° rays are cut short and flagged.
    r2 = trace_surface(s, o, d, max_bounces=2)
    assert list(r2.bounces) == [1, 2, 2, 2, 2]
    assert list(r2.truncated) == [False, False, False, True, True]


def test_quadratic_roots_are_stable_and_choose_the_patch():
    s = MirrorSurface("SPHERICAL", R, 1.0)
    # A ray straight down the axis from far away: C = F(o) is huge, naive roots cancel.
    o = np.array([[1e-7, 0.0, 1e6]])
    d = np.array([[0.0, 0.0, -1.0]])
    t, hit, n = intersect_surface(s, o, d)
    assert t[0] == pytest.approx(1e6 - s.sag(1e-7, 0.0), rel=1e-15)
    assert abs(hit[0, 2] - s.sag(1e-7, 0.0)) < 1e-9 * R
    # A ray from below the mirror's far sheet (the upper hemisphere, not part of the mirror),
    # and a ray outside the aperture, both miss or hit only the patch.
    o2 = np.array([[0.1, 0.0, 3.5], [0.9, 0.0, 3.0]])
    t2, hit2, _ = intersect_surface(s, o2, np.tile([0.0, 0.0, -1.0], (2, 1)))
    assert np.isfinite(t2[0]) and hit2[0, 2] < 0.1 and np.isinf(t2[1])
    # A paraboloid ray along its axis has A = 0: a single root.
    p = MirrorSurface("PARABOLIC", R, 1.0)
    t3, hit3, _ = intersect_surface(p, np.array([[0.3, 0.2, 5.0]]), d)
    np.testing.assert_allclose(hit3[0, 2], (0.3**2 + 0.2**2) / (2 * R), atol=1e-15)


def test_world_transform_of_a_similarity():
    s = MirrorSurface("SPHERICAL", R, 1.0)
    rays, r = beam(s, 2000)
    c, sn = np.cos(0.4), np.sin(0.4)
    M = np.eye(4)
    M[:3, :3] = 1.5 * np.array([[c, 0, sn], [0, 1, 0], [-sn, 0, c]])
    M[:3, 3] = [1, 2, 3]
    assert similarity_scale(M) == pytest.approx(1.5)
    w = result_to_world(r, M)
    C = M[:3, :3] @ [0, 0, R] + M[:3, 3]
    np.testing.assert_allclose(np.linalg.norm(w.hit - C, axis=1), 1.5 * R, atol=1e-12)
    bad = np.diag([1.0, 2.0, 1.0, 1.0])
    assert similarity_scale(bad) is None
    with pytest.raises(OpticsError):
        result_to_world(r, bad)


@pytest.mark.parametrize(
    "surface",
    [
        MirrorSurface("SPHERICAL", 2.0, 1.0),
        MirrorSurface("SPHERICAL", 1.0, 1.98),  # nearly a hemisphere: many rays bounce again
        MirrorSurface("PARABOLIC", 0.5, 3.0),
        MirrorSurface("CONIC", 1.0, 1.6, conic_constant=-2.5),
        MirrorSurface("CONIC", 1.0, 1.2, conic_constant=0.4),
        MirrorSurface("CYLINDRICAL", 1.0, 1.9, length=2.0),
    ],
)
def test_skipping_rays_that_cannot_return_changes_nothing(surface):
    """The re-bounce filter (trace.cannot_return) only skips tests whose answer is a miss."""
    from ffmg_addon.optics.trace import cannot_return, trace

    scale = surface.radius_of_curvature + surface.aperture

    def plain(o, d, on_surface, last):
        t, hit, n = intersect_surface(surface, o, d, on_surface, t_min=1e-12 * scale * on_surface)
        z = np.zeros(len(o), dtype=np.int64)
        return t, hit, n, z, z

    sources = [Source(3000), Source(2000, 12.0, 30.0), Source(2000, 35.0, 200.0)]
    rays = make_rays(aperture_for_surface(surface), sources, "RANDOM", 5)
    a = trace_surface(surface, rays.origins, rays.directions, max_bounces=6)
    b = trace(plain, rays.origins, rays.directions, max_bounces=6)
    for field in ("valid", "bounces", "truncated", "segment"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    for field in ("path", "hit", "direction", "first_normal"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    # And it does skip: on a shallow mirror every on-axis reflected ray is proven not to return.
    if surface.radius_of_curvature == 2.0:
        v = a.valid & (rays.source == 0)
        assert cannot_return(surface, a.first_hit[v], a.direction[v]).all()


@pytest.mark.parametrize("shape", ["SPHERICAL", "PARABOLIC", "CYLINDRICAL"])
def test_a_beam_that_all_hits_traces_as_it_does_beside_a_miss(shape):
    """When every ray hits, trace() works on whole arrays (no gathers); the rays must come
    out bit for bit as when one ray of the batch misses (the gathering path), and the
    sphere's reflected directions match the closed form (−sin 2θ, 0, cos 2θ) in each ray's plane."""
    from ffmg_addon.optics.trace import row_norms

    s = MirrorSurface(shape, R, 1.0)
    rays = make_rays(aperture_for_surface(s), [Source(3000)], "RANDOM", 4)
    full = trace_surface(s, rays.origins, rays.directions)
    assert full.valid.all() and (full.bounces == 1).all()
    o = np.vstack([rays.origins, [[5.0, 5.0, 1.0]]])  # far outside the aperture: a miss
    d = np.vstack([rays.directions, [[0.0, 0.0, -1.0]]])
    mixed = trace_surface(s, o, d)
    assert not mixed.valid[-1]
    for field in ("valid", "bounces", "truncated", "segment", "path", "hit", "direction", "first_normal"):
        np.testing.assert_array_equal(getattr(full, field), getattr(mixed, field)[:-1])
    if shape == "SPHERICAL":
        rho = np.hypot(rays.origins[:, 0], rays.origins[:, 1])
        sin_t = rho / R
        cos_t = np.sqrt(1 - sin_t**2)
        radial = -2 * sin_t * cos_t  # along the outward radial unit vector
        want = np.column_stack([radial * rays.origins[:, 0] / rho, radial * rays.origins[:, 1] / rho, 1 - 2 * sin_t**2])
        np.testing.assert_allclose(full.direction, want, atol=1e-12)
    v = np.random.default_rng(0).normal(size=(1000, 3))
    np.testing.assert_array_equal(row_norms(v), np.linalg.norm(v, axis=1))


def test_tracing_in_blocks_changes_nothing():
    """trace_surface traces block by block (JoinedTrace): the same rays in one piece and in small
    blocks, where some blocks have rays that bounce again (wider paths) and some do not, or miss,
    give the same hits, bounces and paths (floats to rounding)."""
    from ffmg_addon.optics.trace import surface_intersector, trace

    s = MirrorSurface("SPHERICAL", 1.0, 1.9)  # deep: rays far off the axis bounce again
    rng = np.random.default_rng(7)
    h = np.r_[rng.uniform(0.0, 0.3, 300), rng.uniform(0.85, 0.94, 100), rng.uniform(1.0, 1.5, 50)]  # last: misses
    a = rng.uniform(0, 2 * np.pi, len(h))
    o = np.stack([h * np.cos(a), h * np.sin(a), np.full(len(h), 2.0)], axis=1)
    d = np.tile([0.0, 0.0, -1.0], (len(h), 1))
    whole = trace(surface_intersector(s), o, d, 4)
    blocks = trace_surface(s, o, d, 4, block=97)
    assert whole.path.shape[1] > 1 and not whole.valid.all()
    for f in dataclasses.fields(TraceResult):
        x, y = getattr(whole, f.name), getattr(blocks, f.name)
        assert x.shape == y.shape, f.name
        if np.issubdtype(x.dtype, np.floating):
            # the same arithmetic per ray, but numpy's SIMD loops may round an element differently
            # in a block than in one piece (with or without AVX-512): equal to 1e-12 of the mirror
            np.testing.assert_allclose(x, y, rtol=0, atol=1e-12 * 1.9, err_msg=f.name)
        else:
            np.testing.assert_array_equal(x, y, err_msg=f.name)
