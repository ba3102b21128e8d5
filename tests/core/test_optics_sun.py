"""World-fixed Sun-lamp sources: the beam stays put in the world while the mirror moves.

Truths used: the law of reflection r = d − 2 (d·n) n with the normal of the surface worked out
here (a paraboloid z = r²/(2R) has the normal (−x/R, −y/R, 1)/|…|); a reflection preserves
angles, so a plane mirror turns the reflected beam by exactly the angle the lamp turns; and a
paraboloid images the direction at angle θ from its axis at the height f·tan θ in its focal
plane (its vertex ray), so a sun of angular radius β makes a disc of radius f·tan β, its
RMS radius f·tan β/√2 (a uniform disc), blurred only by coma, 3θ/(16 N²) of it (0.2% at f/10).
"""

import numpy as np
import pytest

from ffmg_addon.mirrors import MirrorSurface
from ffmg_addon.optics.cast import MeshMirror, trace_mirror
from ffmg_addon.optics.errors import OpticsError
from ffmg_addon.optics.params import RayParams
from ffmg_addon.optics.sources import Source, disc_directions, local_sources

# The mirror's pose: turned 30° about X and 20° about Z, moved away from the origin.
c, s = np.cos(np.radians(30)), np.sin(np.radians(30))
RX = np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
c, s = np.cos(np.radians(20)), np.sin(np.radians(20))
RZ = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
POSE = np.eye(4)
POSE[:3, :3] = RZ @ RX
POSE[:3, 3] = [1.0, -2.0, 0.5]
AXIS = POSE[:3, 2]  # the mirror's optical axis in the world


def sun(direction, rays=4000, angle=0.0):
    d = np.asarray(direction, float)
    return Source(rays, angular_diameter=angle, world_direction=tuple(d / np.linalg.norm(d)), replaces_axis=True)


def reflect(d, n):
    return d - 2 * np.einsum("ij,ij->i", d, n)[:, None] * n


def rotation(axis, deg):
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    a = np.radians(deg)
    return np.eye(3) + np.sin(a) * K + (1 - np.cos(a)) * K @ K


def plate(half=0.5):
    """A square plane mirror at local z = 0, facing +Z, placed by POSE (world triangles)."""
    local = np.array([[-half, -half, 0], [half, -half, 0], [half, half, 0], [-half, half, 0]], float)
    world = local @ POSE[:3, :3].T + POSE[:3, 3]
    normals = np.tile(AXIS, (4, 1))
    return MeshMirror(world, np.array([[0, 1, 2], [0, 2, 3]]), normals, local_vertices=local, matrix=POSE)


def incoming(rec):
    d = rec.hit - rec.origin
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def test_the_lamp_fixes_the_beam_in_the_world_and_the_reflection_law_holds():
    surface = MirrorSurface("PARABOLIC", 4.0, 1.0)
    d = -AXIS + [0.05, -0.03, 0.02]  # the lamp shines roughly down the mirror's axis, a few degrees off
    d = d / np.linalg.norm(d)
    rec, path = trace_mirror(surface, RayParams(ray_count=3000), [sun(d)], matrix=POSE)
    assert path == "analytic" and rec.valid.all()
    np.testing.assert_allclose(incoming(rec), np.tile(d, (len(rec), 1)), atol=1e-12)
    # The normal at each hit, from the paraboloid's equation in the mirror's frame.
    local = (rec.hit - POSE[:3, 3]) @ POSE[:3, :3]
    R = surface.radius_of_curvature
    assert np.abs(local[:, 2] - (local[:, 0] ** 2 + local[:, 1] ** 2) / (2 * R)).max() < 1e-12
    n = np.stack([-local[:, 0] / R, -local[:, 1] / R, np.ones(len(local))], axis=1)
    n = (n / np.linalg.norm(n, axis=1, keepdims=True)) @ POSE[:3, :3].T
    np.testing.assert_allclose(rec.direction, reflect(np.tile(d, (len(rec), 1)), n), atol=1e-12)
    # The beam fills the aperture: every ray hits, spread to the rim.
    assert np.hypot(local[:, 0], local[:, 1]).max() > 0.49


def test_moving_the_mirror_leaves_the_light_where_it_was():
    d = np.array([0.1, 0.2, -1.0])
    d /= np.linalg.norm(d)
    surface = MirrorSurface("SPHERICAL", 4.0, 1.0)
    moved = POSE.copy()
    moved[:3, :3] = rotation([1, 1, 0], 5.0) @ POSE[:3, :3]
    for pose in (POSE, moved):
        rec, _ = trace_mirror(surface, RayParams(ray_count=500), [sun(d)], matrix=pose)
        np.testing.assert_allclose(incoming(rec), np.tile(d, (len(rec), 1)), atol=1e-12)


@pytest.mark.parametrize("axis", [[1.0, 0.0, 0.0], [0.3, -0.7, 0.2]])
def test_tilting_the_lamp_by_a_degree_turns_the_reflected_beam_by_a_degree(axis):
    d0 = -AXIS @ rotation([0, 1, 0], 10.0).T  # 10° off the plate's normal
    d1 = rotation(np.cross(d0, axis), 1.0) @ d0  # a tilt: about an axis across the beam
    assert np.degrees(np.arccos(d0 @ d1)) == pytest.approx(1.0, abs=1e-9)
    r0, _ = trace_mirror(plate(), RayParams(ray_count=2000, mesh_tracer="NUMPY"), [sun(d0)])
    r1, _ = trace_mirror(plate(), RayParams(ray_count=2000, mesh_tracer="NUMPY"), [sun(d1)])
    assert r0.valid.all() and r1.valid.all()
    a0, a1 = r0.direction[0], r1.direction[0]
    assert np.ptp(r0.direction, axis=0).max() < 1e-12  # a plane keeps the beam collimated
    turn = np.degrees(np.arccos(np.clip(a0 @ a1, -1, 1)))
    assert turn == pytest.approx(1.0, abs=1e-7)
    np.testing.assert_allclose(a0, reflect(d0[None], AXIS[None])[0], atol=1e-12)


def test_the_suns_angular_size_makes_a_spot_of_radius_f_tan_a_quarter_degree():
    R, D = 20.0, 1.0  # f = 10, f/10
    f = R / 2
    the_sun = sun([0, 0, -1], 200_000, 0.53)
    rec, _ = trace_mirror(MirrorSurface("PARABOLIC", R, D), RayParams(ray_count=200_000), [the_sun])
    assert rec.valid.all()
    # The incoming directions fill the sun's disc: 0.265° at most, a quarter within half that.
    off = np.degrees(np.arccos(np.clip(-incoming(rec)[:, 2], -1, 1)))
    assert 0.99 * 0.265 < off.max() <= 0.265 * (1 + 1e-9)
    assert (off < 0.265 / 2).mean() == pytest.approx(0.25, abs=0.01)
    t = (f - rec.hit[:, 2]) / rec.direction[:, 2]
    xy = rec.hit[:, :2] + t[:, None] * rec.direction[:, :2]
    r = np.hypot(xy[:, 0], xy[:, 1])
    rho = f * np.tan(np.radians(0.265))
    assert r.max() == pytest.approx(rho, rel=0.01)
    assert np.sqrt(np.mean(r**2)) == pytest.approx(rho / np.sqrt(2), rel=0.01)


def test_disc_directions_are_uniform_over_the_disc():
    d = np.array([0.0, 0.6, -0.8])
    v = disc_directions(d, 100_000, 2.0, seed=3)
    np.testing.assert_allclose(np.linalg.norm(v, axis=1), 1.0, atol=1e-12)
    ang = np.degrees(np.arccos(np.clip(v @ d, -1, 1)))
    assert ang.max() <= 1.0 + 1e-9 and (ang < 0.5).mean() == pytest.approx(0.25, abs=0.01)
    assert np.linalg.norm(v.mean(axis=0) / np.linalg.norm(v.mean(axis=0)) - d) < 1e-3


def test_local_sources_turn_a_world_beam_into_the_mirrors_field_angle():
    (s,) = local_sources([sun(-AXIS @ rotation([1, 0, 0], 0).T)], POSE)
    assert s.field_angle == pytest.approx(0.0, abs=1e-6)
    tilted = rotation(POSE[:3, 0], 7.0) @ -AXIS
    (s,) = local_sources([sun(tilted)], POSE)
    assert s.field_angle == pytest.approx(7.0, abs=1e-9)
    np.testing.assert_allclose(POSE[:3, :3] @ s.direction, tilted, atol=1e-12)


def test_a_lamp_behind_the_mirror_or_an_absurd_sun_is_refused():
    surface = MirrorSurface("SPHERICAL", 4.0, 1.0)
    with pytest.raises(OpticsError, match="90°"):
        trace_mirror(surface, RayParams(ray_count=100), [sun(AXIS)], matrix=POSE)
    with pytest.raises(OpticsError, match="angular diameter"):
        trace_mirror(surface, RayParams(ray_count=100), [sun(-AXIS, angle=float("nan"))], matrix=POSE)


def test_the_validation_summary_leaves_off_axis_rays_valid():
    # It compares only the on-axis rays with the closed forms; the records must keep the rest.
    from ffmg_addon.optics.analytic import validation_summary

    surface = MirrorSurface("SPHERICAL", 4.0, 1.0)
    rec, _ = trace_mirror(surface, RayParams(ray_count=500), [Source(300, 3.0, 0.0)])
    assert rec.valid.all()
    summary = validation_summary(rec, surface)
    assert summary["rays_compared"] == 500 and rec.valid.all()
