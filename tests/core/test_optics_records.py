"""Ray records (.npz with exactly the contract's names, CSV) and the validation summary."""

import json

import numpy as np
import pytest

from ffmg_addon.mirrors import MirrorSurface
from ffmg_addon.optics.analytic import (
    axial_crossing,
    longitudinal_aberration,
    meridional_caustic,
    sphere_axial_crossing,
    sphere_caustic,
    sphere_longitudinal_aberration_series,
    validation_summary,
)
from ffmg_addon.optics.records import NPZ_FIELDS, RayRecords, load_npz, save_csv, save_npz
from ffmg_addon.optics.sources import Source, aperture_for_surface, make_rays
from ffmg_addon.optics.trace import result_to_world, trace_surface

R = 2.0


def make(surface, n=5000, matrix=None):
    rays = make_rays(aperture_for_surface(surface), [Source(n)], "RANDOM", seed=9)
    res = trace_surface(surface, rays.origins, rays.directions)
    origins = rays.origins
    if matrix is not None:
        res = result_to_world(res, matrix)
        origins = origins @ matrix[:3, :3].T + matrix[:3, 3]
    return RayRecords.from_trace(origins, rays.source, res)


def test_npz_has_exactly_the_contract_names_and_round_trips(tmp_path):
    rec = make(MirrorSurface("SPHERICAL", R, 1.0), 300)
    path = tmp_path / "rays.npz"
    save_npz(path, rec)
    with np.load(path) as z:
        assert sorted(z.files) == sorted(["origin", "hit", "direction", "valid", "source", "segment"])
        assert z["valid"].dtype == bool and z["source"].dtype.kind == "i" and z["segment"].dtype.kind == "i"
        assert z["origin"].shape == (300, 3)
        np.testing.assert_allclose(np.linalg.norm(z["direction"], axis=1), 1.0, atol=1e-14)
    back = load_npz(path)
    for k in NPZ_FIELDS:
        np.testing.assert_array_equal(getattr(back, k), getattr(rec, k))
    csv_path = tmp_path / "rays.csv"
    save_csv(csv_path, rec)
    lines = csv_path.read_text().splitlines()
    assert lines[0].split(",")[:3] == ["origin_x", "origin_y", "origin_z"] and len(lines) == 301
    row = lines[1].split(",")
    assert float(row[3]) == rec.hit[0, 0] and row[9] == "1"


def test_closed_forms_agree_with_each_other():
    s = MirrorSurface("SPHERICAL", R, 1.5)
    h = np.linspace(0, 0.75, 50)
    np.testing.assert_allclose(axial_crossing(s, h), sphere_axial_crossing(h, R), atol=1e-14)
    # LA series h²/(4R) + 3h⁴/(16R³) misses 5h⁶/(32R⁵) + …; the paper's y²/(2R) is twice too big.
    la = longitudinal_aberration(s, h)
    assert np.abs(la - sphere_longitudinal_aberration_series(h, R)).max() < 0.6 * (0.75**6 / R**5)
    assert longitudinal_aberration(s, 0.1) == pytest.approx(0.1**2 / (4 * R), rel=2e-3)
    theta = np.arcsin(h / R)
    np.testing.assert_allclose(np.stack(meridional_caustic(s, h)), np.stack(sphere_caustic(theta, R)), atol=1e-14)
    # Nephroid form about the centre: (R/4 (3 sin θ − sin 3θ), R − R/4 (3 cos θ − cos 3θ)).
    x, z = sphere_caustic(theta, R)
    np.testing.assert_allclose(x, R / 4 * (3 * np.sin(theta) - np.sin(3 * theta)), atol=1e-14)
    np.testing.assert_allclose(z, R - R / 4 * (3 * np.cos(theta) - np.cos(3 * theta)), atol=1e-14)
    p = MirrorSurface("PARABOLIC", R, 1.5)
    np.testing.assert_allclose(axial_crossing(p, h), R / 2, atol=1e-14)


def test_validation_summary_in_world_space_is_json_and_tight():
    c, s_ = np.cos(0.3), np.sin(0.3)
    M = np.eye(4)
    M[:3, :3] = 0.5 * np.array([[1, 0, 0], [0, c, -s_], [0, s_, c]])
    M[:3, 3] = [3, -1, 2]
    s = MirrorSurface("SPHERICAL", R, 1.0)
    out = validation_summary(make(s, 20000, M), s, M)
    json.dumps(out)
    assert out["rays_compared"] == 20000
    assert out["max_axial_crossing_error"] < 1e-9 * R
    assert out["max_surface_error"] < 1e-9 * R
    assert out["caustic_median_error"] < 1e-4 * R
    assert out["best_focus_traced"] == pytest.approx(out["best_focus_analytic"], abs=1e-3 * R)
    p = MirrorSurface("PARABOLIC", R, 1.0)
    outp = validation_summary(make(p, 2000), p)
    assert outp["max_distance_from_focus"] < 1e-9 * R
