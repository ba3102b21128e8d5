"""Detector spots and best focus, recomputed independently from the ray records."""

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from ffmg_addon.mirrors import MirrorSurface
from ffmg_addon.optics.analytic import analytic_best_focus
from ffmg_addon.optics.detector import optimize_focus, save_through_focus_csv, spot, through_focus
from ffmg_addon.optics.errors import OpticsError
from ffmg_addon.optics.records import RayRecords
from ffmg_addon.optics.sources import Source, aperture_for_surface, make_rays
from ffmg_addon.optics.trace import trace_surface

R = 2.0


def records(surface, n=20000, sampling="HEXAPOLAR", sources=None):
    rays = make_rays(aperture_for_surface(surface), sources or [Source(n)], sampling, seed=4)
    return RayRecords.from_trace(rays.origins, rays.source, trace_surface(surface, rays.origins, rays.directions))


def rms_by_hand(rec, z0):
    """Spot on the plane z = z0, written out: t = (z0 − h_z)/d_z, RMS about the centroid."""
    h, d = rec.hit[rec.valid], rec.direction[rec.valid]
    t = (z0 - h[:, 2]) / d[:, 2]
    x = h[:, :2] + t[:, None] * d[:, :2]
    c = x.mean(axis=0)
    return np.sqrt(((x - c) ** 2).sum(axis=1).mean()), c, np.linalg.norm(x - c, axis=1).max()


def test_spot_matches_hand_computation_off_axis():
    rec = records(MirrorSurface("SPHERICAL", R, 1.0), sources=[Source(8000, field_angle=2.0, azimuth=20.0)])
    sp = spot(rec, [0.3, -0.2, 0.97], [0, 0, 1])
    rms, c, rmax = rms_by_hand(rec, 0.97)
    assert sp.rms_radius == pytest.approx(rms, rel=1e-12)
    assert sp.max_radius == pytest.approx(rmax, rel=1e-12)
    np.testing.assert_allclose(sp.centroid, [c[0], c[1], 0.97], atol=1e-12)
    assert sp.count == rec.valid.sum()
    assert np.abs(sp.points[:, 2] - 0.97).max() < 1e-12


def test_optimize_focus_exact_against_a_bounded_search():
    s = MirrorSurface("SPHERICAL", R, 1.2)
    rec = records(s)
    fr = optimize_focus(rec, [0, 0, R / 2], [0, 0, 1], (-0.2, 0.1))
    ref = minimize_scalar(
        lambda z: rms_by_hand(rec, z)[0], bounds=(R / 2 - 0.2, R / 2 + 0.1), method="bounded", options={"xatol": 1e-12}
    )
    assert fr.point[2] == pytest.approx(ref.x, abs=1e-7)
    assert fr.rms_radius == pytest.approx(rms_by_hand(rec, fr.point[2])[0], rel=1e-12)
    assert fr.rms_radius <= ref.fun * (1 + 1e-12)
    # Between the marginal crossing and the paraxial focus, near the closed form.
    z_star, rms_star = analytic_best_focus(s)
    assert fr.point[2] == pytest.approx(z_star, abs=2e-4 * R)
    assert fr.rms_radius == pytest.approx(rms_star, rel=0.02)
    # Bounds clamp the answer.
    clamped = optimize_focus(rec, [0, 0, R / 2], [0, 0, 1], (-0.001, 0.1))
    assert clamped.offset == pytest.approx(-0.001)
    with pytest.raises(OpticsError):
        optimize_focus(rec, [0, 0, R / 2], [0, 0, 1], (0.1, -0.1))


def test_paraboloid_best_focus_is_its_focus_and_through_focus_table(tmp_path):
    rec = records(MirrorSurface("PARABOLIC", R, 1.0), 5000)
    fr = optimize_focus(rec, [0, 0, 0.9], [0, 0, 1], (-0.5, 0.5))
    assert fr.point[2] == pytest.approx(R / 2, abs=1e-12)
    assert fr.rms_radius < 1e-12
    offs = np.linspace(-0.05, 0.05, 11)
    table = through_focus(rec, [0, 0, R / 2], [0, 0, 1], offs)
    assert table.shape == (11, 7)
    assert np.argmin(table[:, 1]) == 5
    # Away from focus the cone grows linearly: RMS(s) = |s| · RMS of the ray slopes.
    assert table[0, 1] == pytest.approx(table[-1, 1], rel=1e-9)
    path = tmp_path / "tf.csv"
    save_through_focus_csv(path, table)
    lines = path.read_text().splitlines()
    assert lines[0].startswith("offset,rms_radius") and len(lines) == 12


def test_detector_no_rays():
    rec = records(MirrorSurface("SPHERICAL", R, 1.0), 500)
    with pytest.raises(OpticsError):
        spot(rec, [0, 0, -1.0], [0, 0, 1])  # below the mirror: the reflected light goes up, away
