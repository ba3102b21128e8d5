r"""Closed forms for collimated on-axis light on the exact mirrors, and numerical-vs-analytical checks.

Derivations (local frame: vertex at the origin, axis +Z, light along −Z, ray height h)
--------------------------------------------------------------------------------------
Surfaces of revolution z = sag(h), with κ = 1 + k and w = √(R² − κ h²), have slope
m = dz/dh = h / w. The normal makes the angle α = atan m with the axis; the incoming
ray (0, −1) reflects to u = (−sin 2α, cos 2α) in the meridional (ρ, z) half-plane.

Axial crossing. ρ = h − t sin 2α = 0 at t = h / sin 2α, where
    z_axis(h) = sag(h) + h / tan 2α = sag(h) + (w² − h²) / (2w)
(tan 2α = 2m / (1 − m²) = 2hw / (w² − h²)).
  * Sphere (κ = 1, sin θ = h/R, w = R cos θ): z_axis = R − R cos θ + R cos 2θ / (2 cos θ)
    = R − R / (2 cos θ). The crossing lies R / (2 cos θ) from the centre of curvature,
    and equally far from the hit point: the triangle centre–hit–crossing is isosceles.
  * Paraboloid (κ = 0, w = R): z_axis = h²/(2R) + (R² − h²)/(2R) = R/2 for every h —
    a perfect focus at (0, 0, R/2), the focal length f = R/2.

Longitudinal aberration LA(h) = R/2 − z_axis(h). Sphere: LA = (R/2)(1/cos θ − 1)
= h²/(4R) + 3h⁴/(16R³) + O(h⁶/R⁵), i.e. z_axis ≈ f − h²/(8f) − 3h⁴/(128 f³) with f = R/2.
(The paper's y²/(2R) is twice the leading term, and its z ≈ f − y⁴/(16f³) drops it.)

Meridional caustic. For the family P(h) + s u(h), the envelope is where ∂/∂h of the
point is parallel to u: s = (P′ · u⊥) / (u′ · u⊥) with u⊥ ⟂ u. For parallel incident
light this is the classical s = ρ_m cos i / 2, ρ_m the meridional radius of curvature and
i = α the angle of incidence. Here ρ_m = (w² + h²)^{3/2} / R² and cos α = w / √(w² + h²),
so s = w (w² + h²) / (2R²).
  * Sphere: s = R cos θ / 2. The caustic point is (ρ, z) = (R sin³θ,
    R − (R/2) cos θ (1 + 2 sin²θ)) = (R/4 (3 sin θ − sin 3θ), R − R/4 (3 cos θ − cos 3θ)):
    a nephroid of parameter R/4 about the centre of curvature, with its cusp at the
    paraxial focus z = R/2. The sagittal caustic is the axis segment of the crossings,
    from z_axis(h_max) up to R/2.
  * Paraboloid: s = (R² + h²)/(2R), the distance from the hit to the focus: the caustic
    collapses onto the focus.

Best focus (uniform disc pupil of radius a). At the plane z, the ray of height h is at
signed radius ρ(h, z) = h − (z − sag(h)) tan 2α. The spot is round, its centroid on the
axis, so RMS²(z) = E[ρ²] = E[A²] − 2z E[AB] + z² E[B²] with A = h + sag(h) tan 2α,
B = tan 2α and E the pupil average (weight 2h/a² dh on [0, a]); the minimum is
z* = E[AB] / E[B²] (Gauss–Legendre quadrature; valid while 2α < 90°).

The trough (cylindrical) is the same in its XZ section, h = |x|, with z_axis and the
caustic of the sphere.
"""

from __future__ import annotations

import numpy as np

from .detector import optimize_focus, rms_quadratic
from .trace import exact_similarity, transform_directions, transform_points


def _kappa(surface):
    return 1.0 if surface.shape == "CYLINDRICAL" else 1.0 + surface.k


def _w(surface, h):
    R = surface.radius_of_curvature
    return np.sqrt(R**2 - _kappa(surface) * np.asarray(h, dtype=float) ** 2)


def sag_h(surface, h):
    h = np.asarray(h, dtype=float)
    return surface.sag(h, 0.0 * h)


def sphere_axial_crossing(h, R):
    """z = R − R / (2 cos θ), sin θ = h / R: where a sphere's ray of height h crosses the axis."""
    cos_t = np.sqrt(1.0 - (np.asarray(h, dtype=float) / R) ** 2)
    return R - R / (2.0 * cos_t)


def axial_crossing(surface, h):
    """z_axis(h) = sag(h) + (w² − h²)/(2w): where the reflected ray of height h crosses the axis."""
    h = np.asarray(h, dtype=float)
    w = _w(surface, h)
    return sag_h(surface, h) + (w**2 - h**2) / (2 * w)


def longitudinal_aberration(surface, h):
    """LA(h) = R/2 − z_axis(h) (positive: the ray crosses nearer the mirror than the paraxial focus)."""
    return surface.radius_of_curvature / 2 - axial_crossing(surface, h)


def sphere_longitudinal_aberration_series(h, R):
    """The first two terms of the sphere's LA: h²/(4R) + 3h⁴/(16R³)."""
    h = np.asarray(h, dtype=float)
    return h**2 / (4 * R) + 3 * h**4 / (16 * R**3)


def meridional_caustic(surface, h):
    """(ρ, z) of the meridional caustic point of the ray of height h: s = w (w² + h²) / (2R²) along u."""
    h = np.asarray(h, dtype=float)
    R = surface.radius_of_curvature
    w = _w(surface, h)
    s = w * (w**2 + h**2) / (2 * R**2)
    norm = w**2 + h**2
    sin2a, cos2a = 2 * h * w / norm, (w**2 - h**2) / norm
    return h - s * sin2a, sag_h(surface, h) + s * cos2a


def sphere_caustic(theta, R):
    """The nephroid (R sin³θ, R − (R/2) cos θ (1 + 2 sin²θ))."""
    t = np.asarray(theta, dtype=float)
    return R * np.sin(t) ** 3, R - 0.5 * R * np.cos(t) * (1 + 2 * np.sin(t) ** 2)


def analytic_best_focus(surface, h_max=None, order: int = 200):
    """(z*, RMS at z*) for a uniformly filled disc pupil of radius h_max (default the rim)."""
    a = surface.aperture / 2 if h_max is None else float(h_max)
    x, wq = np.polynomial.legendre.leggauss(order)
    h = 0.5 * a * (x + 1)
    weight = wq * 0.5 * a * (2 * h / a**2)
    w = _w(surface, h)
    tan2a = 2 * h * w / (w**2 - h**2)
    A = h + sag_h(surface, h) * tan2a
    B = tan2a
    eaa, eab, ebb = (weight * A * A).sum(), (weight * A * B).sum(), (weight * B * B).sum()
    z = eab / ebb
    return float(z), float(np.sqrt(max(eaa - 2 * z * eab + z * z * ebb, 0.0)))


def _local(records, matrix):
    if matrix is None:
        return records.origin, records.hit, records.direction, getattr(records, "path", None)
    inv = np.linalg.inv(exact_similarity(matrix))
    path = getattr(records, "path", None)
    if path is not None:
        path = transform_points(inv, path.reshape(-1, 3)).reshape(path.shape)
    return (
        transform_points(inv, records.origin),
        transform_points(inv, records.hit),
        transform_directions(inv, records.direction),
        path,
    )


def validation_summary(records, surface, matrix=None) -> dict:
    """Traced against closed-form results for the on-axis, single-bounce rays (JSON-ready dict)."""
    R = surface.radius_of_curvature
    origin, hit, direction, path = _local(records, matrix)
    first = path[:, 0] if path is not None else hit
    v = np.array(records.valid, dtype=bool)  # a copy: the records are exported after this
    if getattr(records, "bounces", None) is not None:
        v &= np.asarray(records.bounces) == 1
    inc = first - origin
    with np.errstate(invalid="ignore", divide="ignore"):
        inc /= np.linalg.norm(inc, axis=1, keepdims=True)
    v &= np.abs(inc[:, 2] + 1) < 1e-9  # on-axis light only
    out = {
        "shape": surface.shape,
        "radius_of_curvature": R,
        "aperture": surface.aperture,
        "rays": int(len(records.valid)),
        "rays_compared": int(v.sum()),
        "paraxial_focus": R / 2,
    }
    if not v.any():
        return out
    h3, d = hit[v], direction[v]
    trough = surface.shape == "CYLINDRICAL"
    rad = np.abs(h3[:, 0]) if trough else np.hypot(h3[:, 0], h3[:, 1])
    # Surface residual and reflection law at the hit.
    r2 = h3[:, 0] ** 2 + (0 if trough else h3[:, 1] ** 2)
    z_surf = surface.sag(np.sqrt(r2), 0.0)
    out["max_surface_error"] = float(np.max(np.abs(h3[:, 2] - z_surf)))
    n = surface.normal(h3[:, 0], 0.0 * h3[:, 1] if trough else h3[:, 1])
    din = inc[v]
    out["max_reflection_angle_error"] = float(
        np.max(np.abs(np.einsum("ij,ij->i", din, n) + np.einsum("ij,ij->i", d, n)))
    )
    # Numerical axial crossing: the point of each reflected line nearest the axis.
    lat = d[:, :1] if trough else d[:, :2]
    lat_p = h3[:, :1] if trough else h3[:, :2]
    with np.errstate(invalid="ignore", divide="ignore"):
        t = -np.einsum("ij,ij->i", lat_p, lat) / np.einsum("ij,ij->i", lat, lat)
    z_num = h3[:, 2] + t * d[:, 2]
    z_ana = axial_crossing(surface, rad)
    ok = np.isfinite(z_num) & (rad > 1e-9 * R)
    out["max_axial_crossing_error"] = float(np.max(np.abs(z_num - z_ana)[ok])) if ok.any() else 0.0
    hm = float(rad.max())
    out["marginal_height"] = hm
    out["marginal_axial_crossing_traced"] = float(z_num[ok][np.argmax(rad[ok])]) if ok.any() else None
    out["marginal_axial_crossing_analytic"] = float(axial_crossing(surface, hm))
    out["marginal_longitudinal_aberration_analytic"] = float(longitudinal_aberration(surface, hm))
    if surface.shape in ("SPHERICAL", "CYLINDRICAL"):
        out["marginal_longitudinal_aberration_series"] = float(sphere_longitudinal_aberration_series(hm, R))
        out["marginal_longitudinal_aberration_paper_y2_over_2R"] = hm**2 / (2 * R)
    # Meridional caustic from neighbouring rays (sorted by height) against the closed form.
    order = np.argsort(rad)
    hs, zs = rad[order], h3[order, 2]
    rho_dir = np.einsum("ij,ij->i", lat[order], lat_p[order]) / np.maximum(hs, 1e-300)
    us, uz = rho_dir, d[order, 2]
    good = np.flatnonzero((np.diff(hs) > 1e-6 * R) & (hs[:-1] > 0.05 * hm))
    if len(good) > 10 and surface.shape != "PARABOLIC":
        i, j = good, good + 1
        det = us[i] * (-uz[j]) + uz[i] * us[j]
        bx, bz = hs[j] - hs[i], zs[j] - zs[i]
        s = (bx * (-uz[j]) + bz * us[j]) / det
        rho_n, z_n = hs[i] + s * us[i], zs[i] + s * uz[i]
        rho_a, z_a = meridional_caustic(surface, 0.5 * (hs[i] + hs[j]))
        err = np.hypot(rho_n - rho_a, z_n - z_a)
        out["caustic_pairs"] = int(len(good))
        out["caustic_median_error"] = float(np.median(err))
    if surface.shape == "PARABOLIC":
        f = np.array([0.0, 0.0, R / 2])
        rel = f - h3
        dist = np.linalg.norm(rel - np.einsum("ij,ij->i", rel, d)[:, None] * d, axis=1)
        out["max_distance_from_focus"] = float(dist.max())
    if not trough and hm < surface.aperture / 2 * (1 + 1e-9):
        w = _w(surface, hm)
        if w**2 > hm**2:  # every ray still heads up the axis (2α < 90°)
            z_star, rms_star = analytic_best_focus(surface, hm)
            out["best_focus_analytic"] = z_star
            out["best_focus_rms_analytic"] = rms_star

            class _R:
                pass

            loc = _R()
            loc.valid, loc.hit, loc.direction = v, hit, direction
            try:
                fr = optimize_focus(loc, np.array([0, 0, R / 2]), np.array([0, 0, 1.0]), (-R / 2, R / 2))
                out["best_focus_traced"] = float(fr.point[2])
                out["best_focus_rms_traced"] = fr.rms_radius
                a, b, c = rms_quadratic(loc, np.array([0, 0, R / 2]), np.array([0, 0, 1.0]))
                out["rms_at_paraxial_focus_traced"] = float(np.sqrt(a))
            except ValueError:
                pass
    return out
