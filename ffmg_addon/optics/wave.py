r"""Wave optics: the intensity of the reflected light, by scalar diffraction.

The model (Kirchhoff's physical optics on the mirror)
------------------------------------------------------
A collimated beam of wavelength λ lights the mirror. On the mirror the reflected field has
unit amplitude per unit area of the beam's cross-section and the phase of the light's optical
path so far. Each element of that cross-section radiates a Huygens wavelet, so at a point P

    U(P) = (1 / iλ) ∫ exp(ik [OPL(S) + |P − S|]) cos χ / |P − S| dA,       k = 2π/λ,

over the beam's cross-section (the pupil), S the point of the mirror it lights, OPL(S) the
optical path from a wavefront of the incoming beam to S, and χ the angle between S → P and the
mirror's axis (the Rayleigh–Sommerfeld inclination factor for a pupil across the axis). Every
path length is exact: no paraxial, Fresnel or Fraunhofer expansion.

The intensity is |U|² divided by the focal intensity of the aberration-free mirror of the same
aperture and focal length f = R/2 (the paraboloid; its path OPL + |F − S| is the same for every
S), so a perfect mirror peaks at 1 and any mirror's peak is its Strehl ratio:

    U_ref(F) = (1 / iλ) ∫ cos χ / |F − S| dA,   on the paraboloid |F − S| = f + r²/(4f),
    cos χ = (f − r²/(4f)) / (f + r²/(4f)).

Three ways to the integral
--------------------------
``intensity(surface, λ, points)``, surfaces of revolution lit on axis (SPHERICAL, PARABOLIC,
CONIC): the field depends on (ρ, z) only. Over each ring of the pupil (radius h, dA = h dh dφ)
the distance |P − S| = √(A − B cos φ) runs from D₊ (φ = 0) to D₋ (φ = π); the exact change of
variable |P − S| = α − β cos ψ (Chester, Friedman & Ursell's uniform mapping) keeps every phase
exact, and the amplitude, interpolated through ψ = 0, π/2 and π, integrates over the ring to
J₀, J₁ and J₂ of kβ (``_azimuthal``). What that drops is of relative size (2ρh/R₀²)³
(``radial_error``: 1e-14 thirty Airy radii off the axis of an f/5 mirror of 1 m focal length at
550 nm, 1e-8 a centimetre off it). The remaining integral over u = h/a is smooth and is taken
by composite Gauss–Legendre quadrature, its panels spread by the phase the integrand turns
through (one 8-node panel per wave, counted for each chunk of points), so its error is far below the model's.

``intensity(..., method="PUPIL")`` (and the trough, CYLINDRICAL, which has no axis of
symmetry): the 2-D integral summed over a square lattice of the aperture, its spacing chosen per
chunk of points so the phase steps at most π/4 from one sample to the next (aliasing then stays
outside the points asked for).

``ray_intensity(records, λ, points, f, …)``, any mirror and off-axis sources: the same sum with
the traced rays as the samples. Each ray stands for an equal piece of its beam's cross-section;
its phase is its optical path (the incoming plane wave's phase at the first hit, d · hit, plus
the path between hits), its secondary wavelet leaves its last hit. Sources are mutually
incoherent (distinct stars): their intensities add, each normalised as above. With random pupil
sampling the sum is a Monte-Carlo estimate: its noise floor is about 1/N of the peak for N rays of
a source, whatever the phase does; a lattice sampling (hexapolar, square) must resolve the phase
instead (``ray_phase_step`` says how well it does), or it shows ghost orders.

What is exact and what is not: scalar theory (no polarisation) with Kirchhoff's boundary values
— the field on the mirror is the incoming one reflected, unshadowed, with a sharp edge at the
rim — which is accurate when the aperture is many wavelengths across and P is many wavelengths
from the mirror. The inclination factor is taken about the axis, which matters only at large
angles from it (it changes nothing at the focus of a perfect mirror). Only the last reflection
radiates (rays that met the mirror again are followed by their path length, not diffracted
twice).

Why quadrature and not FFT propagation plane by plane: the grids here are a few cells across a
focus and long along the axis, and cells may be far larger than the diffraction pattern; an FFT
needs the whole field sampled at the pattern's scale over each plane, the direct integral only the
points asked for, each exact.

Work is bounded: points are taken in chunks whose working arrays hold at most ``max_memory_mb``.
"""

from __future__ import annotations

import numpy as np
from scipy.special import j0, j1

from .errors import OpticsError
from .traversal import check_memory

GL_NODES = 8  # Gauss–Legendre nodes per panel of the radial integral
PANELS_PER_WAVE = 1.0  # panels per 2π of phase: an 8-node rule then errs by ~1e-6 of a panel's sum
# A chunk's point × node working arrays: ~30 float64 temporaries of the ring integral (the measured peak).
BYTES_PER_ELEMENT = 320
REVOLUTION = ("SPHERICAL", "PARABOLIC", "CONIC")
METHODS = ("AUTO", "RADIAL", "PUPIL")
SECONDS_PER_EVALUATION = 1e-6  # of the ring integral, on the 2-core machine of bench/RESULTS.md
MIN_APERTURE_WAVES = 20  # Kirchhoff's boundary values need an aperture many wavelengths across


def _check(wavelength, points, max_memory_mb):
    lam = float(wavelength)
    if not np.isfinite(lam) or lam <= 0:
        raise OpticsError(f"The wavelength must be a positive number, got {wavelength}")
    p = np.asarray(points, dtype=float)
    if p.ndim == 1 and p.size == 3:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] != 3:
        raise OpticsError(f"Points must be an N×3 array, got shape {np.shape(points)}")
    if not np.all(np.isfinite(p)):
        raise OpticsError("Some points are not finite numbers")
    if not np.isfinite(max_memory_mb) or max_memory_mb <= 0:
        raise OpticsError(f"The memory limit must be positive, got {max_memory_mb}")
    return lam, p


def _duration(seconds: float) -> str:
    if seconds < 120:
        return f"{seconds:.0f} s"
    if seconds < 7200:
        return f"{seconds / 60:.0f} minutes"
    return f"{seconds / 3600:.0f} hours"


def _budget(max_memory_mb: float) -> int:
    """Point × sample elements per chunk for the memory limit."""
    return max(4096, int(max_memory_mb * 2**20 / BYTES_PER_ELEMENT))


def reference_amplitude(aperture_radius: float, focal_length: float, wavelength: float) -> float:
    """|U_ref(F)| of the aberration-free mirror (a disc pupil of radius a, focal length f), in closed
    form: (π/λ) ∫₀^{a²} (f − ct)/(f + ct)² dt with c = 1/(4f), = (π/(λc)) [2(1 − f/q) − ln(q/f)],
    q = f + ca². Paraxially (a ≪ f) it is πa²/(λf)."""
    a, f = float(aperture_radius), float(focal_length)
    c = 1.0 / (4.0 * f)
    q = f + c * a * a
    # log1p and the difference formed as a ratio keep it exact for tiny apertures.
    return float(np.pi / (wavelength * c) * (2.0 * (q - f) / q - np.log1p(c * a * a / f)))


def radial_error(surface, points) -> np.ndarray:
    """The relative size of what the radial method drops at each point: (2ρa/R₀²)³, R₀ bounded
    below by the point's distance from the nearest part of the mirror's height range."""
    _, p = _check(1.0, points, 1.0)
    a = surface.aperture / 2
    rho = np.hypot(p[:, 0], p[:, 1])
    s_rim = float(surface.sag(a, 0.0))
    dz = np.minimum(np.abs(p[:, 2]), np.abs(p[:, 2] - s_rim))
    dz = np.where((p[:, 2] > 0) & (p[:, 2] < s_rim), 0.0, dz)
    r02 = np.maximum(rho * rho + dz * dz, 1e-300)
    return np.minimum(2 * rho * a / r02, 1.0) ** 3


# -- the radial integral (surfaces of revolution, on axis) -------------------------------


def _sag_t(surface, t):
    """Sag as a function of t = h² (analytic in t, unlike in h at the vertex)."""
    R, kappa = surface.radius_of_curvature, 1.0 + surface.k
    return t / (R * (1.0 + np.sqrt(1.0 - kappa * t / R**2)))


COARSE_U = np.linspace(0.0, 1.0, 129)  # where the phase rates are sampled (u = h/a)


def _rates(surface, k, rho, z):
    """|dΦ/du| at COARSE_U for each point (rows), u = h/a: the rate of the phase k(|P − S| − sag)
    (from its derivative, taken at the ring's mean distance R₀) plus that of the Bessel functions'
    argument kβ ≈ kρh/R₀, about kρa/R₀ in u (uniform: why the integral runs over u rather than
    h²). Both are smooth in u, so 129 samples see them whole."""
    a = surface.aperture / 2
    R, kappa = surface.radius_of_curvature, 1.0 + surface.k
    u = COARSE_U
    t = (a * u) ** 2
    s = _sag_t(surface, t)
    ds = 1.0 / (2.0 * np.sqrt(R**2 - kappa * t))  # d sag / dt = 1/(2w)
    r, zz = rho[:, None], z[:, None]
    dz = zz - s
    r0 = np.sqrt(t + r * r + dz * dz)
    phase = np.abs(k * ((1.0 - 2.0 * dz * ds) / (2.0 * r0) - ds)) * (2 * a * a * u)
    return phase + k * r * a / r0


def _cycles(rates):
    """Waves of phase turned through over the pupil, per row of rates."""
    return np.sum(0.5 * (rates[:, 1:] + rates[:, :-1]), axis=1) * (COARSE_U[1] - COARSE_U[0]) / (2 * np.pi)


def _panels(rate):
    """Gauss–Legendre nodes and weights in u ∈ [0, 1], PANELS_PER_WAVE panels per wave of the rate
    profile (panel edges spread so each holds an equal share of the phase) and three more."""
    cum = np.concatenate(([0.0], np.cumsum(0.5 * (rate[1:] + rate[:-1]) * np.diff(COARSE_U))))
    n = int(np.ceil(PANELS_PER_WAVE * cum[-1] / (2 * np.pi))) + 3
    # Equal shares of phase, blended with equal lengths so no panel is empty where the rate is 0.
    edges = 0.5 * (np.interp(np.linspace(0.0, cum[-1], n + 1), cum, COARSE_U) + np.linspace(0.0, 1.0, n + 1))
    x, w = np.polynomial.legendre.leggauss(GL_NODES)
    half = 0.5 * np.diff(edges)
    nodes = (edges[:-1, None] + half[:, None] * (x[None, :] + 1.0)).ravel()
    return nodes, (half[:, None] * w[None, :]).ravel()


def _azimuthal(k, t, s, rho, z):
    """The integrand of the t integral: (1/2π) ∫₀^{2π} exp(ik(|P − S| − sag)) (z − sag)/|P − S|² dφ
    for nodes (t, sag) and points (ρ, z) (broadcast: points down, nodes across).

    |P − S| = √(A − B cos φ), A = h² + ρ² + (z − sag)², B = 2ρh, runs monotonically from D₊ = √(A − B)
    (φ = 0) to D₋ = √(A + B) (φ = π). The exact change of variable |P − S| = α − β cos ψ, α and β
    fixed by those two ends, turns the integral into ∫ G(ψ) exp(ik(α − β cos ψ)) dψ with no phase
    error at all (Chester, Friedman & Ursell's uniform mapping); G, the amplitude times dφ/dψ, is
    smooth and known exactly at ψ = 0, π/2 and π, so G ≈ p + q cos ψ + r cos 2ψ through them, and
    each term integrates to a Bessel function: 2π exp(ikα) (p J₀ − i q J₁ − r J₂)(kβ). What is left
    out is G's third and higher harmonics, of relative size (B/A)³ (``radial_error``)."""
    h = np.sqrt(t)
    dz = z - s
    dz2 = dz * dz
    Dp2 = (rho - h) ** 2 + dz2
    Dm2 = (rho + h) ** 2 + dz2
    Dp, Dm = np.sqrt(Dp2), np.sqrt(Dm2)
    A = 0.5 * (Dp2 + Dm2)
    B = 2.0 * rho * h
    alpha = 0.5 * (Dp + Dm)
    beta = B / (Dp + Dm)  # (D₋ − D₊)/2 without the cancellation
    # dφ/dψ at the ends is √(D/α); at ψ = π/2, |P − S| = α and dφ/dψ = 1/(α sin φ), with
    # cos φ = (A − α²)/B = B / (2(A + D₊D₋)).
    g0 = dz / Dp2 * np.sqrt(Dp / alpha)
    gpi = dz / Dm2 * np.sqrt(Dm / alpha)
    cos_h = B / (2.0 * (A + Dp * Dm))
    gh = dz / (alpha * alpha * np.sqrt(1.0 - cos_h * cos_h))
    p = 0.25 * (g0 + gpi + 2.0 * gh)
    q = 0.5 * (g0 - gpi)
    r = 0.25 * (g0 + gpi - 2.0 * gh)
    x = k * beta
    b0, b1 = j0(x), j1(x)
    # J₂ = 2J₁/x − J₀ (the recurrence), by its series x²/8 near 0 where the recurrence cancels.
    small = x < 1e-2
    b2 = np.where(small, x * x / 8.0, 2.0 * b1 / np.where(small, 1.0, x) - b0)
    return (p * b0 - r * b2 - 1j * (q * b1)) * np.exp(1j * (k * (alpha - s)))


def _radial_field(surface, lam, rho, z, budget):
    """∫₀^{a²} (1/2π)∫ exp(ik(|P − S| − sag)) (z − sag)/|P − S|² dφ dt at each (ρ, z): U·iλ/π."""
    k = 2 * np.pi / lam
    a = surface.aperture / 2
    rates = np.empty((len(rho), len(COARSE_U)))
    for i in range(0, len(rho), 4096):  # bounded working memory
        rates[i : i + 4096] = _rates(surface, k, rho[i : i + 4096], z[i : i + 4096])
    cycles = _cycles(rates)
    order = np.argsort(cycles, kind="stable")  # chunks of points needing alike panel counts
    out = np.empty(len(rho), dtype=complex)

    def nodes_of(idx):
        return (int(np.ceil(PANELS_PER_WAVE * cycles[order[idx]])) + 3) * GL_NODES

    i = 0
    while i < len(order):
        # A chunk sized by its first point's node count, shrunk to fit its last (most demanding) one.
        j = min(len(order), i + max(1, budget // nodes_of(i)))
        while j - i > 1 and nodes_of(j - 1) * (j - i) > budget:
            j = i + max(1, budget // nodes_of(j - 1))
        sel = order[i:j]
        u, w = _panels(rates[sel].max(axis=0))
        t = (a * u) ** 2
        out[sel] = _azimuthal(k, t, _sag_t(surface, t), rho[sel, None], z[sel, None]) @ (w * 2 * a * a * u)
        i = j
    return out


def _distinct_rho_z(p, lam):
    """(ρ, z) of the distinct points and, for each point, its index among them. The field depends
    on (ρ, z) alone: points at the same distance from the axis (a grid's mirror-image cells) are
    computed once. Coordinates are matched to λ/1000 (a phase of 2π/1000 at most, far below any
    feature of the field, which changes over λ/2 at the least)."""
    rho = np.hypot(p[:, 0], p[:, 1])
    z = p[:, 2]
    key = np.round(np.stack([rho, z], axis=1) / (1e-3 * lam))
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return rho[first], z[first], np.ravel(inverse)


def _radial_intensity(surface, lam, p, budget):
    rho, z, inverse = _distinct_rho_z(p, lam)
    field = _radial_field(surface, lam, rho, z, budget)
    ref = reference_amplitude(surface.aperture / 2, surface.paraxial_focus, lam) * lam / np.pi
    return (np.abs(field) ** 2 / ref**2)[inverse]


# -- sums over samples: the pupil lattice and the rays ------------------------------------


def _sample_sum(samples, opl, points, k, axis, budget, weights=None):
    """Σ_j w_j exp(ik(OPL_j + L_j)) cos χ_j / L_j at each point (L_j = |P − S_j|)."""
    S = np.asarray(samples, dtype=float)
    n = len(S)
    w = np.ones(n) if weights is None else np.asarray(weights, dtype=float)
    out = np.zeros(len(points), dtype=complex)
    step_s = min(n, max(1, budget // 64))
    step_p = max(1, budget // step_s)
    for i in range(0, len(points), step_p):
        P = points[i : i + step_p]
        for s0 in range(0, n, step_s):
            sl = slice(s0, s0 + step_s)
            dx = P[:, None, 0] - S[None, sl, 0]
            dy = P[:, None, 1] - S[None, sl, 1]
            dz = P[:, None, 2] - S[None, sl, 2]
            L = np.sqrt(dx * dx + dy * dy + dz * dz)
            cos = (dx * axis[0] + dy * axis[1] + dz * axis[2]) / L
            out[i : i + step_p] += (np.exp(1j * k * (opl[None, sl] + L)) * (cos / L)) @ w[sl]
    return out


def _reference_sum(radius2, focal_length, weights=None):
    """Σ_j w_j cos χ_j / |F − S_j| of the aberration-free paraboloid over samples at squared
    distances ``radius2`` from the axis."""
    f = float(focal_length)
    L = f + np.asarray(radius2) / (4 * f)
    term = (2 * f - L) / (L * L)
    return float(np.sum(term if weights is None else term * weights))


def _lattice(surface, spacing):
    """Square-lattice samples (cell centres) of the aperture outline with their area weights:
    cells cut by a disc's rim are weighted by the fraction inside (16 × 16 sub-samples), so the
    lattice's area is the aperture's to a tiny fraction."""
    half_x = surface.aperture / 2
    half_y = surface.trough_length / 2 if surface.shape == "CYLINDRICAL" else half_x
    nx = max(1, int(np.ceil(2 * half_x / spacing)))
    ny = max(1, int(np.ceil(2 * half_y / spacing)))
    dx, dy = 2 * half_x / nx, 2 * half_y / ny
    xs = -half_x + (np.arange(nx) + 0.5) * dx
    ys = -half_y + (np.arange(ny) + 0.5) * dy
    X, Y = (a.ravel() for a in np.meshgrid(xs, ys, indexing="ij"))
    if surface.shape == "CYLINDRICAL":
        return X, Y, np.full(X.size, dx * dy)
    # Cells wholly inside or outside the disc; the rest weighed by sub-samples.
    corner = np.hypot(np.abs(X) + dx / 2, np.abs(Y) + dy / 2)
    near = np.hypot(np.maximum(np.abs(X) - dx / 2, 0), np.maximum(np.abs(Y) - dy / 2, 0))
    frac = np.where(corner <= half_x, 1.0, 0.0)
    cut = np.flatnonzero((corner > half_x) & (near < half_x))
    u = (np.arange(16) + 0.5) / 16 - 0.5
    sx = X[cut, None, None] + u[None, :, None] * dx
    sy = Y[cut, None, None] + u[None, None, :] * dy
    frac[cut] = np.mean(sx**2 + sy**2 <= half_x**2, axis=(1, 2))
    keep = frac > 0
    return X[keep], Y[keep], frac[keep] * dx * dy


def _pupil_spacing(surface, k, points):
    """Lattice spacing so the phase k(OPL + |P − S|) steps at most π/4 between neighbours, for the
    points given: its gradient over the pupil, −∇sag + ∇|P − S|, bounded at 24 × 24 samples."""
    half = surface.aperture / 2
    half_y = surface.trough_length / 2 if surface.shape == "CYLINDRICAL" else half
    g = np.linspace(-1, 1, 24)
    X, Y = (a.ravel() for a in np.meshgrid(g * half, g * half_y, indexing="ij"))
    inside = surface.inside_aperture(X, Y)
    X, Y = X[inside], Y[inside]
    s = surface.sag(X, Y)
    sx, sy = surface.gradient(X, Y)
    worst = 0.0
    for i in range(0, len(points), 2048):
        P = points[i : i + 2048]
        dx, dy, dz = X - P[:, 0, None], Y - P[:, 1, None], s - P[:, 2, None]
        L = np.sqrt(dx * dx + dy * dy + dz * dz)
        gx = -sx + (dx + dz * sx) / L
        gy = -sy + (dy + dz * sy) / L
        worst = max(worst, float(np.sqrt(gx * gx + gy * gy).max()))
    # Sample spacing such that k·|∇|·spacing ≤ π/4, and never coarser than 1/8 of the aperture.
    return min((np.pi / 4) / (k * max(worst, 1e-300)), surface.aperture / 8)


MAX_PUPIL_SAMPLES = 4_000_000


def _pupil_intensity(surface, lam, p, budget):
    k = 2 * np.pi / lam
    axis = np.array([0.0, 0.0, 1.0])
    out = np.empty(len(p))
    # Points are taken in blocks, each with the lattice its own phase needs.
    for i in range(0, len(p), 4096):
        P = p[i : i + 4096]
        spacing = _pupil_spacing(surface, k, P)
        X, Y, W = _lattice(surface, spacing)
        if len(X) > MAX_PUPIL_SAMPLES:
            raise OpticsError(
                f"The pupil would need {len(X):,} samples to resolve the phase at these points "
                f"(more than {MAX_PUPIL_SAMPLES:,}): take points nearer the focus or a longer wavelength"
            )
        S = np.stack([X, Y, surface.sag(X, Y)], axis=1)
        field = _sample_sum(S, -S[:, 2], P, k, axis, budget, W)
        ref = _reference_sum(X * X + Y * Y, surface.paraxial_focus, W)
        out[i : i + 4096] = np.abs(field) ** 2 / ref**2
    return out


def _method(surface, method: str) -> str:
    if method not in METHODS:
        raise OpticsError(f"Unknown method {method!r}; expected one of {', '.join(METHODS)}")
    if method == "RADIAL" and surface.shape not in REVOLUTION:
        raise OpticsError(f"The radial method needs a surface of revolution, not {surface.shape.lower()}")
    if method == "AUTO":
        return "RADIAL" if surface.shape in REVOLUTION else "PUPIL"
    return method


def work_estimate(surface, wavelength: float, points, method: str = "AUTO") -> float:
    """Point × sample evaluations ``intensity`` would make (each costs some tens of nanoseconds):
    for the radial integral its nodes over the distinct (ρ, z), for the pupil lattice its samples
    over the points (the lattice of 2048 points spread through them)."""
    lam, p = _check(wavelength, points, 1.0)
    if len(p) == 0:
        return 0.0
    k = 2 * np.pi / lam
    if _method(surface, method) == "RADIAL":
        rho, z, _ = _distinct_rho_z(p, lam)
        cycles = np.concatenate(
            [_cycles(_rates(surface, k, rho[i : i + 4096], z[i : i + 4096])) for i in range(0, len(rho), 4096)]
        )
        return float(np.sum(np.ceil(PANELS_PER_WAVE * cycles) + 3) * GL_NODES)
    pick = p[np.linspace(0, len(p) - 1, min(len(p), 2048)).astype(int)]
    spacing = _pupil_spacing(surface, k, pick)
    return float(len(p)) * surface.aperture * max(surface.aperture, surface.trough_length) / spacing**2


def intensity(
    surface,
    wavelength: float,
    points,
    method: str = "AUTO",
    max_memory_mb: float = 256.0,
    max_work: float | None = None,
) -> np.ndarray:
    """Normalised intensity (an aberration-free mirror of the same aperture and focal length peaks
    at 1) of the on-axis collimated beam reflected by ``surface`` (a MirrorSurface, in its own
    frame), at ``points`` (N×3, the mirror's frame; wavelength in the same units). ``method``
    AUTO takes the radial integral for surfaces of revolution and the pupil lattice for the
    trough; RADIAL or PUPIL force one (see the module notes for what each approximates).
    ``max_work`` refuses, before computing, more evaluations than that (``work_estimate``)."""
    lam, p = _check(wavelength, points, max_memory_mb)
    surface.validate()
    if surface.aperture < MIN_APERTURE_WAVES * lam:
        raise OpticsError(
            f"The mirror is {surface.aperture / lam:.3g} wavelengths across: scalar diffraction from its "
            f"surface needs at least {MIN_APERTURE_WAVES}"
        )
    method = _method(surface, method)
    if len(p) == 0:
        return np.zeros(0)
    if max_work is not None:
        work = work_estimate(surface, lam, p, method)
        if work > max_work:
            raise OpticsError(
                f"The diffraction integral would need {work:.2g} evaluations, about "
                f"{_duration(work * SECONDS_PER_EVALUATION)} (more than {max_work:.2g} are refused): a mirror with "
                "many waves of aberration needs many; use fewer points (a lower grid resolution), a box nearer the "
                "focus, or a longer wavelength"
            )
    budget = _budget(max_memory_mb)
    check_memory(budget * BYTES_PER_ELEMENT, "The diffraction integral's working arrays", max_memory_mb * 1.01)
    if method == "PUPIL":
        return _pupil_intensity(surface, lam, p, budget)
    return _radial_intensity(surface, lam, p, budget)


# -- the rays' own sum -------------------------------------------------------------------


def ray_paths(records):
    """(last hit, optical path to it) of every valid ray: the incoming plane wave's phase at the
    first hit (d · hit₁, the same wavefront for every ray of a source) plus the path between hits."""
    v = np.asarray(records.valid, dtype=bool)
    path = records.path if records.path is not None else records.hit[:, None, :]
    first = path[v, 0]
    d_in = first - records.origin[v]
    d_in /= np.linalg.norm(d_in, axis=1, keepdims=True)
    opl = np.einsum("ij,ij->i", d_in, first)
    bounces = records.bounces[v] if records.bounces is not None else np.ones(int(v.sum()), int)
    for b in range(1, path.shape[1]):
        more = bounces > b
        seg = path[v, b] - path[v, b - 1]
        opl = opl + np.where(more, np.linalg.norm(np.nan_to_num(seg), axis=1), 0.0)
    return records.hit[v], opl, np.asarray(records.source)[v]


def ray_intensity(
    records,
    wavelength: float,
    points,
    focal_length: float,
    axis_origin=(0.0, 0.0, 0.0),
    axis_direction=(0.0, 0.0, 1.0),
    max_memory_mb: float = 256.0,
) -> np.ndarray:
    """Normalised intensity at ``points`` summed over the traced rays (RayRecords; points, the
    wavelength and ``focal_length`` in the records' units). Each source's rays are summed
    coherently and normalised by the aberration-free paraboloid of focal length ``focal_length``
    about the axis through ``axis_origin`` along ``axis_direction`` (the mirror's vertex and
    optical axis) over the same rays; sources add incoherently."""
    lam, p = _check(wavelength, points, max_memory_mb)
    f = float(focal_length)
    if not np.isfinite(f) or f <= 0:
        raise OpticsError(f"The focal length must be positive, got {focal_length}")
    axis = np.asarray(axis_direction, dtype=float)
    if not np.all(np.isfinite(axis)) or np.linalg.norm(axis) == 0:
        raise OpticsError("The mirror's axis must be a nonzero direction")
    axis = axis / np.linalg.norm(axis)
    if not np.any(records.valid):
        raise OpticsError("No ray hit the mirror: there is no reflected light to sum")
    hit, opl, source = ray_paths(records)
    k = 2 * np.pi / lam
    budget = _budget(max_memory_mb)
    out = np.zeros(len(p))
    rel = hit - np.asarray(axis_origin, dtype=float)
    radius2 = np.einsum("ij,ij->i", rel, rel) - (rel @ axis) ** 2
    for s in np.unique(source):
        m = source == s
        # Subtracting the smallest path keeps the phases small (the same field up to a constant).
        field = _sample_sum(hit[m], opl[m] - opl[m].min(), p, k, axis, budget)
        ref = _reference_sum(radius2[m], f)
        out += np.abs(field) ** 2 / ref**2
    return out


def ray_phase_step(records, wavelength: float, points) -> float:
    """The largest phase step (radians) between neighbouring rays as seen from the points: the
    angle between each ray and the direction to a point, times k, times the rays' mean spacing
    over the pupil. Below about π/2 a lattice sampling resolves the field there."""
    lam, p = _check(wavelength, points, 1.0)
    hit, _, _ = ray_paths(records)
    if len(hit) < 3:
        return float("inf")
    v = np.asarray(records.valid, dtype=bool)
    d = records.direction[v]
    # The beam's cross-section per ray, from the hits' spread across the mean direction (taken as a
    # uniformly lit disc, <r²> = a²/2: for other outlines the spacing is an estimate).
    c = d.mean(axis=0)
    c /= np.linalg.norm(c)
    q = hit - hit.mean(axis=0)
    q -= np.outer(q @ c, c)
    area = np.pi * np.mean(np.einsum("ij,ij->i", q, q)) * 2.0
    spacing = np.sqrt(area / len(hit))
    pick = np.linspace(0, len(hit) - 1, min(len(hit), 512)).astype(int)
    worst = 0.0
    for P in p[np.linspace(0, len(p) - 1, min(len(p), 256)).astype(int)]:
        u = P - hit[pick]
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        worst = max(worst, float(np.linalg.norm(u - d[pick], axis=1).max()))
    return 2 * np.pi / lam * worst * spacing


# -- where to look --------------------------------------------------------------------------


def airy_radius(surface, wavelength: float) -> float:
    """1.22 λ N, the Airy disc's first zero, N = f / D."""
    return 1.22 * float(wavelength) * surface.paraxial_focus / surface.aperture


def diffraction_box(surface, wavelength: float, airy_radii: float = 6.0, depths: float = 2.0):
    """(lo, hi) in the mirror's frame around its focus: along the axis from the marginal rays'
    crossing to the paraxial focus, widened by ``depths`` × 4λN² (the axial zeros of a perfect
    focus) on each side; across, ``airy_radii`` Airy radii beyond the rays' blur at those ends."""
    from .analytic import axial_crossing

    lam = float(wavelength)
    a, f = surface.aperture / 2, surface.paraxial_focus
    N = f / surface.aperture
    z_marginal = float(axial_crossing(surface, a))  # the trough's section is the sphere's
    depth = depths * 4 * lam * N * N
    z0, z1 = min(z_marginal, f) - depth, max(z_marginal, f) + depth
    # The marginal ray's distance from the axis at the far end of the box bounds the blur.
    slope = float(np.tan(2 * np.arctan(surface.gradient(a, 0.0)[0])))
    blur = abs(f - z_marginal) * abs(slope) / 2
    half = blur + airy_radii * airy_radius(surface, lam)
    half_y = half
    if surface.shape == "CYLINDRICAL":  # a line focus: the whole trough's length
        half_y = surface.trough_length / 2 + half
    return np.array([-half, -half_y, z0]), np.array([half, half_y, z1])
