"""Wave optics against exact answers: the Airy pattern, the axial sinc² law, the Strehl ratio of
primary spherical aberration, energy through planes, and the geometric limit as λ → 0.

Every truth here is derived independently of ffmg_addon.optics.wave: closed forms (Airy,
sinc², the paraxial focal intensity πa²/(λf)) and one-dimensional pupil integrals taken with
scipy's adaptive quadrature. Grids and point counts are kept small (the machine is shared).
"""

import numpy as np
import pytest
from scipy import integrate, optimize
from scipy.special import j1

from ffmg_addon.mirrors import MirrorSurface, mirror_mesh
from ffmg_addon.optics.cast import cast_mesh, cast_surface, trace_surface_world
from ffmg_addon.optics.errors import OpticsError
from ffmg_addon.optics.params import RayParams
from ffmg_addon.optics.sources import Source
from ffmg_addon.optics.wave import diffraction_box, intensity, radial_error, ray_intensity, ray_phase_step

LAM = 550e-9
F5 = MirrorSurface("PARABOLIC", 2.0, 0.2)  # f = 1, D = 0.2: f/5


def airy(x, a, f, lam):
    """[2 J₁(v)/v]², v = k a x / √(f² + a²) (the sine of the marginal ray's angle: exact for a
    spherical wave converging from a disc, paraxially k a x / f)."""
    v = 2 * np.pi / lam * a * np.asarray(x) / np.hypot(f, a)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(v > 1e-12, (2 * j1(v) / v) ** 2, 1.0)


def first_minimum(x, y):
    """x of the first local minimum of a sampled curve, refined by a parabola through three samples."""
    i = int(np.flatnonzero((y[1:-1] < y[:-2]) & (y[1:-1] <= y[2:]))[0]) + 1
    y0, y1, y2 = y[i - 1], y[i], y[i + 1]
    return x[i] + 0.5 * (x[1] - x[0]) * (y0 - y2) / (y0 - 2 * y1 + y2)


@pytest.mark.parametrize("method", ["RADIAL", "PUPIL"])
def test_f5_paraboloid_focal_plane_is_the_airy_pattern(method):
    lam_n = LAM * 5.0
    x = np.linspace(0.0, 2.0 * 1.22 * lam_n, 81)
    focal = np.stack([x, 0 * x, np.full_like(x, 1.0)], axis=1)
    I = intensity(F5, LAM, focal, method=method)
    # First zero at 1.22 λN to 1%.
    assert first_minimum(x, I) == pytest.approx(1.22 * lam_n, rel=0.01)
    # The whole profile is the Airy pattern (to 0.005 of the peak).
    np.testing.assert_allclose(I, airy(x, 0.1, 1.0, LAM), atol=0.005)
    # The peak is 1 to 1%: the brightest of points across and along the axis around the focus.
    g = np.linspace(-0.5, 0.5, 5) * lam_n
    X, Z = np.meshgrid(g, 1.0 + 8 * g, indexing="ij")
    around = np.stack([X.ravel(), 0.3 * X.ravel(), Z.ravel()], axis=1)
    assert intensity(F5, LAM, around, method=method).max() == pytest.approx(1.0, abs=0.01)


def test_rays_summed_with_their_path_lengths_give_the_airy_pattern():
    """The ray-based sum (any mirror, any source): a hexapolar beam resolves the phase near the
    focus; a random one adds noise of about 1/N of the peak."""
    x = np.linspace(0.0, 2.0 * 1.22 * LAM * 5, 41)
    focal = np.stack([x, 0 * x, np.full_like(x, 1.0)], axis=1)
    for sampling, tol in (("HEXAPOLAR", 0.005), ("RANDOM", 0.01)):
        records = trace_surface_world(F5, None, RayParams(ray_count=8000, sampling=sampling))
        I = ray_intensity(records, LAM, focal, focal_length=1.0)
        np.testing.assert_allclose(I, airy(x, 0.1, 1.0, LAM), atol=tol)
    assert ray_phase_step(records, LAM, focal) < np.pi / 2


def test_off_axis_source_images_at_f_tan_alpha_and_sources_add_incoherently():
    alpha = np.radians(0.01)  # 36″: the paraboloid's coma is far below the diffraction limit
    params = RayParams(ray_count=6000, sampling="HEXAPOLAR")
    records = trace_surface_world(F5, None, params, [Source(6000, np.degrees(alpha), 0.0)])
    # The image of a star in direction (sin α, 0, cos α) is at x = −f tan α in the focal plane.
    x_img = -np.tan(alpha)
    x = x_img + np.linspace(-1.5, 1.5, 61) * 1.22 * LAM * 5
    line = np.stack([x, 0 * x, np.full_like(x, 1.0)], axis=1)
    both = ray_intensity(records, LAM, line, 1.0)
    one = records.source == 1
    from ffmg_addon.optics.records import RayRecords

    only = RayRecords(
        *(getattr(records, k)[one] for k in ("origin", "hit", "direction", "valid", "source", "segment")),
        bounces=records.bounces[one],
        path=records.path[one],
    )
    tilted = ray_intensity(only, LAM, line, 1.0)
    assert abs(x[np.argmax(tilted)] - x_img) < 0.1 * 1.22 * LAM * 5
    assert tilted.max() == pytest.approx(1.0, abs=0.01)
    # The on-axis beam's focus is 3600 Airy radii away: here the sum is the tilted beam alone.
    np.testing.assert_allclose(both, tilted, atol=1e-3)
    # Where the two spots overlap (a tiny tilt), intensities add, not fields.
    tiny = trace_surface_world(F5, None, params, [Source(6000, np.degrees(0.5 * 1.22 * LAM * 5), 0.0)])
    p = np.array([[-0.25 * 1.22 * LAM * 5, 0.0, 1.0]])
    total = ray_intensity(tiny, LAM, p, 1.0)[0]
    centred = ray_intensity(trace_surface_world(F5, None, params), LAM, p, 1.0)[0]
    assert total == pytest.approx(2 * centred, rel=0.01)  # symmetric about the midpoint of the spots


def test_axial_intensity_follows_the_sinc2_defocus_law():
    """f/10 paraboloid: I(δz) = [sin(u/4)/(u/4)]², u = k (a/f)² δz (small apertures)."""
    surface = MirrorSurface("PARABOLIC", 2.0, 0.1)
    k, a, f = 2 * np.pi / LAM, 0.05, 1.0
    u = np.linspace(-40.0, 40.0, 81)
    axis = np.stack([0 * u, 0 * u, f + u / (k * (a / f) ** 2)], axis=1)
    expected = np.sinc(u / (4 * np.pi)) ** 2  # numpy's sinc(x) = sin(πx)/(πx)
    np.testing.assert_allclose(intensity(surface, LAM, axis), expected, atol=0.005)


def best_strehl(w040, k):
    """max over W020 of |∫₀¹ exp(ik(W040 t² + W020 t)) dt|² (t = ρ² over a uniform disc pupil)."""

    def strehl(w020):
        def part(fn):
            return integrate.quad(lambda t: fn(k * (w040 * t * t + w020 * t)), 0.0, 1.0, limit=200, epsabs=1e-13)[0]

        return part(np.cos) ** 2 + part(np.sin) ** 2

    # In units of W040 (the optimiser's tolerances are absolute).
    res = optimize.minimize_scalar(lambda c: -strehl(c * w040), bounds=(-2.0, 0.0), method="bounded")
    return -res.fun


def test_small_sphere_axial_peak_is_the_strehl_ratio_of_primary_spherical_aberration():
    R, k = 2.0, 2 * np.pi / LAM
    for waves in (0.5, 1.0):
        h = (4 * R**3 * LAM * waves) ** 0.25  # W040 = h⁴/(4R³) = that many waves at the rim
        w040 = h**4 / (4 * R**3)
        surface = MirrorSurface("SPHERICAL", R, 2 * h)
        # The marginal ray crosses the axis R − R/(2 cos θ) from the vertex, sin θ = h/R.
        marginal = R - R / (2 * np.sqrt(1 - (h / R) ** 2))
        la = R / 2 - marginal
        z = np.linspace(marginal - la, R / 2 + la, 241)
        I = intensity(surface, LAM, np.stack([0 * z, 0 * z, z], axis=1))
        peak = int(np.argmax(I))
        assert I[peak] == pytest.approx(best_strehl(w040, k), rel=0.01)
        assert marginal < z[peak] < R / 2


def test_power_through_planes_across_the_focus_is_conserved():
    """f/10 paraboloid: ∫ I 2πρ dρ over planes from −3 to +3 axial zeros; all equal to 1%, and to
    the pupil's power πa² over the focal intensity (πa²/(λf))² (paraxial, good to (a/f)²)."""
    surface = MirrorSurface("PARABOLIC", 2.0, 0.1)
    a, f, lam_n = 0.05, 1.0, LAM * 10
    rho_max = 150 * lam_n
    rho = (np.arange(3000) + 0.5) * rho_max / 3000
    powers = []
    for dz in np.array([-3.0, -1.0, 0.0, 0.5, 3.0]) * 4 * LAM * 100:  # 4λN² = the first axial zero
        I = intensity(surface, LAM, np.stack([rho, 0 * rho, np.full_like(rho, f + dz)], axis=1))
        powers.append(np.sum(I * 2 * np.pi * rho) * rho_max / 3000)
    powers = np.array(powers)
    pupil = np.pi * a**2 / (np.pi * a**2 / (LAM * f)) ** 2
    np.testing.assert_allclose(powers, powers.mean(), rtol=0.01)
    assert powers.mean() == pytest.approx(pupil, rel=0.01)


def test_as_the_wavelength_shrinks_the_light_approaches_the_rays():
    """f/5 sphere, plane of least RMS blur: the encircled energy of the diffracted light tends to
    the rays' (the pupil fraction whose rays land within ρ, from the exact reflection law)."""
    R, a = 2.0, 0.1
    surface = MirrorSurface("SPHERICAL", R, 2 * a)
    # Exact geometry: the ray of height h leaves (h, sag) at 2θ to the axis (sin θ = h/R) and is at
    # ρ = h − (z − sag) tan 2θ in the plane z. Least RMS blur: minimise E[ρ²] over z (area-uniform h).
    h = a * np.sqrt((np.arange(100_000) + 0.5) / 100_000)
    sag = R - np.sqrt(R * R - h * h)
    tan2 = np.tan(2 * np.arcsin(h / R))
    z = np.sum((h + sag * tan2) * tan2) / np.sum(tan2 * tan2)
    landing = np.sort(np.abs(h - (z - sag) * tan2))
    rho_max = 1.5 * landing[-1]
    gaps = []
    for lam in (550e-9, 137.5e-9, 34.375e-9):
        n = int(rho_max / (lam * 5 / 4)) + 1  # a quarter of λN apart: every ring resolved
        rho = (np.arange(n) + 0.5) * rho_max / n
        I = intensity(surface, lam, np.stack([rho, 0 * rho, np.full(n, z)], axis=1))
        wave = np.cumsum(I * rho)
        wave /= wave[-1]
        rays = np.searchsorted(landing, rho) / len(landing)
        gaps.append(np.abs(wave - rays).max())
    assert gaps[0] > 1.5 * gaps[1] > 2.25 * gaps[2]
    assert gaps[2] < 0.05


def test_as_the_wavelength_shrinks_the_wave_focal_body_tends_to_the_ray_focal_body():
    """The same f/5 sphere on one grid around its focus: each cell's light (the intensity averaged
    over the cell's cross-section at its middle, in units of the incoming irradiance) against the
    rays' (their summed path length in the cell × the pupil area per ray ÷ the cell's volume: the
    geometric irradiance averaged over the cell). Over the ray focal body the two differ less and
    less as λ shrinks, and the brightest cells are the same."""
    R, a, f = 2.0, 0.1, 1.0
    surface = MirrorSurface("SPHERICAL", R, 2 * a)
    lo, hi = diffraction_box(surface, LAM)
    ray_cast = cast_surface(surface, None, RayParams(ray_count=200_000, grid_resolution=24), box=(lo, hi))
    grid, density = ray_cast.density.grid, ray_cast.density
    rays = density.path_length * (np.pi * a * a / len(ray_cast.records)) / grid.cell**3
    body = density.counts >= ray_cast.body.floor
    nx, ny, nz = grid.shape
    z = grid.lo[2] + (np.arange(nz) + 0.5) * grid.cell
    corner = np.abs(np.stack([grid.lo[:2], grid.hi[:2]])).max(axis=0)
    rho_max = float(np.hypot(*corner))
    theta = (np.arange(720) + 0.5) * 2 * np.pi / 720
    gaps, tops = [], []
    for lam in (550e-9, 275e-9, 137.5e-9):
        n = int(rho_max / (lam * 5 / 4)) + 1  # a quarter of λN apart: every ring resolved
        rho = (np.arange(n) + 0.5) * rho_max / n
        points = np.stack([np.repeat(rho, nz), np.zeros(n * nz), np.tile(z, n)], axis=1)
        # To the incoming irradiance: the perfect focus is (πa²/(λf))² of it (paraxially, to (a/f)²).
        light = intensity(surface, lam, points).reshape(n, nz) * (np.pi * a * a / (lam * f)) ** 2
        # Each plane's light binned into the cells in polar coordinates (rings × 720 azimuths).
        x, y = (rho[:, None] * np.cos(theta)).ravel(), (rho[:, None] * np.sin(theta)).ravel()
        ix = np.floor((x - grid.lo[0]) / grid.cell).astype(int)
        iy = np.floor((y - grid.lo[1]) / grid.cell).astype(int)
        inside = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
        area = np.repeat(rho * (rho_max / n) * (2 * np.pi / 720), len(theta))
        wave = np.empty(grid.shape)
        for k in range(nz):
            power = np.repeat(light[:, k], len(theta)) * area
            cells = np.bincount((ix * ny + iy)[inside], weights=power[inside], minlength=nx * ny)
            wave[:, :, k] = cells.reshape(nx, ny) / grid.cell**2
        gaps.append(np.abs(wave - rays)[body].sum() / rays[body].sum())
        tops.append(set(np.flatnonzero(wave.ravel() >= 0.3 * wave.max())))
    assert gaps[0] > 1.4 * gaps[1] > 1.4**2 * gaps[2]
    assert gaps[2] < 0.015
    assert tops[2] == set(np.flatnonzero(rays.ravel() >= 0.3 * rays.max()))


def test_mesh_mirror_rays_approach_the_exact_focus_as_the_mesh_refines():
    """A tessellated paraboloid traced by the numpy tracer (hits on the flat facets): its Strehl
    ratio, summed over its rays, rises to the exact surface's 1 as the facets shrink."""
    surface = MirrorSurface("PARABOLIC", 2.0, 0.02)  # f/50: few waves of facet error to resolve
    focus = np.array([[0.0, 0.0, 1.0]])
    strehl = []
    for rings in (4, 16):
        v, faces, vn = mirror_mesh(surface, rings)
        rec = cast_mesh(v, faces, vn, params=RayParams(ray_count=4000, sampling="HEXAPOLAR", grid_resolution=8))
        strehl.append(ray_intensity(rec.records, LAM, focus, 1.0)[0])
    assert strehl[0] < strehl[1] <= 1.0 + 1e-9
    # A facet of width w sags w²/(8R) below the paraboloid it spans; twice that in path.
    assert strehl[1] > 0.95


def test_error_bound_and_the_box_around_the_focus():
    lo, hi = diffraction_box(F5, LAM)
    # The perfect focus: centred on it, 2 × 4λN² along the axis each side and 6 Airy radii across.
    np.testing.assert_allclose(0.5 * (lo + hi), [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(hi - lo, [12 * 1.22 * LAM * 5, 12 * 1.22 * LAM * 5, 16 * LAM * 25], rtol=1e-9)
    p = np.array([[30 * 1.22 * LAM * 5, 0.0, 1.0]])
    bound = radial_error(F5, p)[0]
    # (2ρa/R₀²)³ with R₀ ≥ f − sag(a) (the rim's height above the vertex).
    r0 = 1.0 - 0.01 / 4
    assert bound == pytest.approx((2 * p[0, 0] * 0.1 / r0**2) ** 3, rel=1e-6)
    assert bound < 1e-8


def test_radial_integral_and_pupil_lattice_agree_off_the_axis():
    """Two ways to the same integral, far into the rings (where the Airy formula, a paraxial
    mapping of the pupil, drifts off): the ring integral by the uniform mapping, the lattice by
    brute force; values a millionth of the peak agree to a few percent, nearer ones far better."""
    surface = MirrorSurface("SPHERICAL", 0.2, 0.04)  # f/2.5, 0.3 waves of W040: rings still clear
    rho = np.array([5e-6, 20e-6, 50e-6, 100e-6])
    for dz in (0.0, -2e-4):
        pts = np.stack([0.6 * rho, 0.8 * rho, np.full(4, 0.1 + dz)], axis=1)
        a = intensity(surface, LAM, pts, method="RADIAL")
        b = intensity(surface, LAM, pts, method="PUPIL")
        np.testing.assert_allclose(a[:3], b[:3], rtol=3e-3)
        np.testing.assert_allclose(a[3], b[3], rtol=0.03)


def test_refusals():
    pts = np.zeros((2, 3))
    for lam in (0.0, -1.0, float("nan")):
        with pytest.raises(OpticsError, match="wavelength"):
            intensity(F5, lam, pts)
    with pytest.raises(OpticsError, match="N×3"):
        intensity(F5, LAM, np.zeros((2, 2)))
    with pytest.raises(OpticsError, match="finite"):
        intensity(F5, LAM, np.full((1, 3), np.nan))
    with pytest.raises(OpticsError, match="method"):
        intensity(F5, LAM, pts, method="FFT")
    with pytest.raises(OpticsError, match="revolution"):
        intensity(MirrorSurface("CYLINDRICAL", 2.0, 0.2), LAM, pts, method="RADIAL")
    assert intensity(F5, LAM, np.zeros((0, 3))).shape == (0,)
    with pytest.raises(OpticsError, match="focal length"):
        ray_intensity(trace_surface_world(F5, None, RayParams(ray_count=100)), LAM, pts, 0.0)
