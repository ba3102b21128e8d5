"""Collimated sources: directions, determinism, and even filling of the aperture."""

import numpy as np
import pytest

from ffmg_addon.mirrors import MirrorSurface
from ffmg_addon.optics.errors import OpticsError
from ffmg_addon.optics.sources import Source, aperture_for_points, aperture_for_surface, make_rays, pupil_points

S = MirrorSurface("SPHERICAL", 2.0, 1.0)


def test_default_beam_along_minus_z_above_the_mirror():
    ap = aperture_for_surface(S)
    rays = make_rays(ap, [Source(5000)])
    assert len(rays) == 5000
    np.testing.assert_array_equal(rays.directions, np.tile([0.0, 0.0, -1.0], (5000, 1)))
    assert (rays.origins[:, 2] > S.sag(0.5, 0.0)).all()  # above the rim
    assert (np.hypot(rays.origins[:, 0], rays.origins[:, 1]) <= 0.5).all()
    assert (rays.source == 0).all()


@pytest.mark.parametrize("sampling", ["RANDOM", "HEXAPOLAR", "SQUARE"])
def test_same_settings_same_rays_and_even_fill(sampling):
    ap = aperture_for_surface(S)
    a = make_rays(ap, [Source(20000), Source(300, 3.0, 45.0)], sampling, seed=7)
    b = make_rays(ap, [Source(20000), Source(300, 3.0, 45.0)], sampling, seed=7)
    np.testing.assert_array_equal(a.origins, b.origins)
    np.testing.assert_array_equal(a.source, b.source)
    n0 = int((a.source == 0).sum())
    assert abs(n0 - 20000) < 0.03 * 20000
    # Even over the disc: a quarter of the rays inside half the radius.
    p = pupil_points(20000, sampling)
    r = np.hypot(p[:, 0], p[:, 1])
    assert r.max() < 1
    assert abs((r < 0.5).mean() - 0.25) < 0.01
    assert abs(p.mean(axis=0)).max() < 0.01


def test_random_seed_changes_rays_and_counts_are_exact():
    assert len(pupil_points(1234, "RANDOM")) == 1234
    assert not np.array_equal(pupil_points(100, "RANDOM", seed=1), pupil_points(100, "RANDOM", seed=2))
    hexa = pupil_points(1000, "HEXAPOLAR")
    m = 18  # 1 + 3·18·19 = 1027 ≥ 1000 > 1 + 3·17·18 = 919
    assert len(hexa) == 1 + 3 * m * (m + 1)


def test_off_axis_direction_and_rectangle_aperture():
    src = Source(10, field_angle=10.0, azimuth=90.0)
    np.testing.assert_allclose(src.direction, [0, -np.sin(np.radians(10)), -np.cos(np.radians(10))], atol=1e-15)
    with pytest.raises(OpticsError):
        make_rays(aperture_for_surface(S), [Source(10, field_angle=90.0)])
    with pytest.raises(OpticsError):
        make_rays(aperture_for_surface(S), [])
    pts = np.array([[-1.0, -0.5, 0.0], [1.0, 0.5, 0.2]])
    ap = aperture_for_points(pts)
    rays = make_rays(ap, [Source(4000)], "SQUARE")
    assert rays.origins[:, 0].min() >= -1 and rays.origins[:, 0].max() <= 1
    assert rays.origins[:, 1].min() >= -0.5 and rays.origins[:, 1].max() <= 0.5
    assert abs(len(rays) - 4000) < 200
    with pytest.raises(OpticsError):
        aperture_for_points(np.zeros((0, 3)))


def test_one_source_gives_the_rays_it_gives_among_others():
    """A single source skips the joining copies; its rays (origins, directions, ids) are those it
    contributes when other sources follow it (each source draws from its own stream)."""
    s = MirrorSurface("SPHERICAL", 2.0, 1.0)
    ap = aperture_for_surface(s)
    for sampling in ("RANDOM", "HEXAPOLAR"):
        alone = make_rays(ap, [Source(500)], sampling, 3)
        both = make_rays(ap, [Source(500), Source(200, 5.0, 10.0)], sampling, 3)
        k = len(alone)
        np.testing.assert_array_equal(alone.origins, both.origins[:k])
        np.testing.assert_array_equal(alone.directions, both.directions[:k])
        np.testing.assert_array_equal(alone.source, both.source[:k])
        assert alone.directions.flags.c_contiguous and alone.directions.flags.writeable


@pytest.mark.parametrize("n", [1, 2, 7, 1000, 1001])
def test_random_disc_points_on_two_threads_are_the_one_piece_points(n, monkeypatch):
    """From THREAD_MIN_POINTS on, the disc's polar map runs in two halves on two threads: the
    same points as in one piece and as r (cos a, sin a) written out, to rounding (numpy's SIMD
    sin and cos may round an element differently in a half than in one piece on some CPUs)."""
    from ffmg_addon.optics import sources

    monkeypatch.setattr(sources, "THREAD_MIN_POINTS", 10**9)
    one = pupil_points(n, "RANDOM", "DISC", 5, 2)
    monkeypatch.setattr(sources, "THREAD_MIN_POINTS", 1)
    two = pupil_points(n, "RANDOM", "DISC", 5, 2)
    np.testing.assert_allclose(one, two, rtol=0, atol=1e-15)
    u = np.random.default_rng([5, 2]).random((n, 2))
    r, a = np.sqrt(u[:, 0]), 2 * np.pi * u[:, 1]
    np.testing.assert_allclose(two, np.stack([r * np.cos(a), r * np.sin(a)], axis=1), rtol=0, atol=1e-15)
    assert (np.hypot(two[:, 0], two[:, 1]) <= 1.0).all()
