"""The benchmark clouds: seeded, each a function ``(n, seed) -> (P×3 float array)``.

Every cloud is a volume sample (points fill the solid, as a focal body's dense cells do) of a
shape chosen to stress one thing a wrap can get wrong:

* ``focal_body``: the focal body of a spherical mirror (R = 2, D = 1.5), a mushroom: the caustic's
  hollow cone as the cap (r up to ≈ R sin³θ ≈ 0.1, toward the mirror) and a thin filled stem along
  the axis through the paraxial focus. Built with the
  project's own optics pipeline (exact tracing, 3D DDA density grid, cells above a density floor)
  when ``ffmg_addon.optics.cast`` is importable; otherwise from the closed-form reflected rays;
* ``star``: six long thin arms from a small core (the DESIGN.md case: a foil slips between arms);
* ``cup``: a cup with a deep cavity (a thick-walled cylinder closed at the bottom);
* ``dumbbell``: two balls joined by a thin neck;
* ``torus``: a hole through the middle, which a genus-0 foil cannot follow;
* ``disc``: a nearly flat disc (thickness 1% of its diameter);
* ``blob``: a lumpy ball with surface noise and a few outliers;
* ``bowl``: a hemispherical shell, open at the top (a shallow cavity no ball fits deep into);
* ``helix``: a thin tube wound three times round an axis (open space between its turns);
* ``shell``: a thin-walled hollow sphere with a round hole in its top (a cavity behind a mouth);
* ``scan``: points only on a surface, as a scanner gives them (the lumpy ball's skin, with noise),
  the one cloud here that is not a volume sample.
"""

from __future__ import annotations

import numpy as np

R_MIRROR = 2.0
D_MIRROR = 1.5
# The grid box of the focal body: the whole caustic (its cone reaches r = R sin³θ_max ≈ 0.105 near
# z ≈ 0.8) and the axial stem past the paraxial focus (z = R/2 = 1). The optics pipeline's own
# convergence box would clip the cone.
FOCAL_BOX = ((-0.12, -0.12, 0.78), (0.12, 0.12, 1.06))


def _ball(rng, n, radius=1.0):
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    return d * radius * rng.random(n)[:, None] ** (1 / 3)


def _rejection(rng, n, inside, lo, hi, batch=None):
    """n uniform points of the box [lo, hi] that satisfy ``inside`` (vectorized rejection)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    out, have = [], 0
    batch = batch or max(4 * n, 1024)
    while have < n:
        p = lo + (hi - lo) * rng.random((batch, 3))
        p = p[inside(p)]
        out.append(p)
        have += len(p)
    return np.concatenate(out)[:n]


def star(n: int = 4000, seed: int = 0, arms: int = 6, length: float = 1.0, radius: float = 0.08) -> np.ndarray:
    """A core ball (radius 2.5×arm radius) and ``arms`` cylinders of the given length along ±x, ±y, ±z."""
    rng = np.random.default_rng(seed)
    dirs = np.concatenate([np.eye(3), -np.eye(3)])[:arms]
    core_r = 2.5 * radius
    v_core = 4 / 3 * np.pi * core_r**3
    v_arm = np.pi * radius**2 * length
    n_core = max(1, int(round(n * v_core / (v_core + arms * v_arm))))
    parts = [_ball(rng, n_core, core_r)]
    per = np.diff(np.linspace(0, n - n_core, arms + 1).round().astype(int))
    for d, m in zip(dirs, per):
        t = rng.random(m) * length
        disc = _ball(rng, m, 1.0)[:, :2]
        disc /= np.maximum(np.linalg.norm(disc, axis=1, keepdims=True), 1e-12)
        rr = radius * np.sqrt(rng.random(m))
        u = np.cross(d, [0.3, 0.5, 0.8])
        u /= np.linalg.norm(u)
        w = np.cross(d, u)
        parts.append(t[:, None] * d + rr[:, None] * (disc[:, :1] * u + disc[:, 1:] * w))
    return np.concatenate(parts)[:n]


def cup(n: int = 4000, seed: int = 0, radius: float = 0.6, height: float = 1.5, wall: float = 0.08) -> np.ndarray:
    """A thick-walled cup: outer radius ``radius``, depth ≈ ``height``, open at the top."""
    rng = np.random.default_rng(seed)

    def inside(p):
        r = np.hypot(p[:, 0], p[:, 1])
        wall_part = (r <= radius) & (r >= radius - wall) & (p[:, 2] >= 0) & (p[:, 2] <= height)
        bottom = (r <= radius) & (p[:, 2] >= 0) & (p[:, 2] <= wall)
        return wall_part | bottom

    return _rejection(rng, n, inside, [-radius, -radius, 0.0], [radius, radius, height])


def dumbbell(n: int = 4000, seed: int = 0, ball: float = 0.5, gap: float = 1.2, neck: float = 0.06) -> np.ndarray:
    """Two balls of radius ``ball`` centred ±(ball + gap/2) on x, joined by a neck of radius ``neck``."""
    rng = np.random.default_rng(seed)
    c = ball + gap / 2

    def inside(p):
        b1 = np.linalg.norm(p - [c, 0, 0], axis=1) <= ball
        b2 = np.linalg.norm(p + [c, 0, 0], axis=1) <= ball
        nk = (np.abs(p[:, 0]) <= c) & (np.hypot(p[:, 1], p[:, 2]) <= neck)
        return b1 | b2 | nk

    # The neck would get ~1% of a uniform sample: give it 8% so it is a real, connected bridge.
    n_neck = max(1, int(0.08 * n))
    a = _rejection(rng, n - n_neck, inside, [-c - ball, -ball, -ball], [c + ball, ball, ball])
    nk = _rejection(
        rng,
        n_neck,
        lambda p: np.hypot(p[:, 1], p[:, 2]) <= neck,
        [-c + ball * 0.9, -neck, -neck],
        [c - ball * 0.9, neck, neck],
    )
    return np.concatenate([a, nk])


def torus(n: int = 4000, seed: int = 0, major: float = 1.0, minor: float = 0.3) -> np.ndarray:
    rng = np.random.default_rng(seed)

    def inside(p):
        q = np.hypot(p[:, 0], p[:, 1]) - major
        return q * q + p[:, 2] ** 2 <= minor**2

    e = major + minor
    return _rejection(rng, n, inside, [-e, -e, -minor], [e, e, minor])


def mug(n: int = 4000, seed: int = 0, radius: float = 0.6, height: float = 1.5, wall: float = 0.08) -> np.ndarray:
    """The cup with a handle: half a ring (centre radius 0.45, tube radius 0.08) on its side, in
    the xz-plane at mid-height. The handle's hole (radius 0.37) is open space a wrap should
    open (genus 1), the cup's cavity one it should line."""
    rng = np.random.default_rng(seed)
    ring, tube, z0 = 0.45, 0.08, 0.5 * height

    def in_cup(p):
        r = np.hypot(p[:, 0], p[:, 1])
        wall_part = (r <= radius) & (r >= radius - wall) & (p[:, 2] >= 0) & (p[:, 2] <= height)
        bottom = (r <= radius) & (p[:, 2] >= 0) & (p[:, 2] <= wall)
        return wall_part | bottom

    def in_handle(p):
        # the ring's centre line: x = radius - wall/2 + ring cos t, z = z0 + ring sin t, t in ±90°
        u, w = p[:, 0] - (radius - 0.5 * wall), p[:, 2] - z0
        q = np.hypot(u, w) - ring
        return (u >= 0) & (q * q + p[:, 1] ** 2 <= tube**2)

    n_handle = max(1, int(0.15 * n))
    body = _rejection(rng, n - n_handle, in_cup, [-radius, -radius, 0.0], [radius, radius, height])
    reach = radius + ring + tube
    handle = _rejection(
        rng, n_handle, in_handle, [radius - wall, -tube, z0 - ring - tube], [reach, tube, z0 + ring + tube]
    )
    return np.concatenate([body, handle])


def disc(n: int = 4000, seed: int = 0, radius: float = 1.0, thickness: float = 0.02) -> np.ndarray:
    """A nearly flat disc: thickness 1% of the diameter."""
    rng = np.random.default_rng(seed)
    r = radius * np.sqrt(rng.random(n))
    a = 2 * np.pi * rng.random(n)
    z = thickness * (rng.random(n) - 0.5)
    return np.column_stack([r * np.cos(a), r * np.sin(a), z])


def blob(n: int = 4000, seed: int = 0, outliers: float = 0.005) -> np.ndarray:
    """A lumpy ball r(θ, φ) = 1 + bumps, filled, with Gaussian jitter and a few far outliers."""
    rng = np.random.default_rng(seed)
    k = rng.normal(size=(6, 3))
    k /= np.linalg.norm(k, axis=1, keepdims=True)
    amp = 0.25 * rng.random(6)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    bumps = (amp * np.exp(4.0 * (d @ k.T - 1.0))).sum(axis=1) - 0.1 * (d[:, 2] ** 2)
    r = (1.0 + bumps) * rng.random(n) ** (1 / 3)
    p = d * r[:, None] + 0.02 * rng.normal(size=(n, 3))
    m = max(1, int(outliers * n))
    p[:m] = d[:m] * (1.3 + 0.2 * rng.random((m, 1)))
    return p


def bowl(n: int = 4000, seed: int = 0, radius: float = 1.0, wall: float = 0.08) -> np.ndarray:
    """The lower half of a spherical shell (outer radius 1, wall 0.08), open at the top."""
    rng = np.random.default_rng(seed)

    def inside(p):
        r = np.linalg.norm(p, axis=1)
        return (r <= radius) & (r >= radius - wall) & (p[:, 2] <= 0.0)

    return _rejection(rng, n, inside, [-radius, -radius, -radius], [radius, radius, 0.0])


def helix(
    n: int = 4000, seed: int = 0, radius: float = 0.6, pitch: float = 0.5, turns: float = 3.0, tube: float = 0.08
):
    """A tube (radius 0.08) along a helix of radius 0.6 and pitch 0.5, three turns: 0.34 of open
    space between its turns."""
    rng = np.random.default_rng(seed)
    t = turns * 2 * np.pi * rng.random(n)
    centre = np.column_stack([radius * np.cos(t), radius * np.sin(t), pitch * t / (2 * np.pi)])
    offset = _ball(rng, n, tube)
    return centre + offset


def shell(n: int = 4000, seed: int = 0, radius: float = 1.0, wall: float = 0.05, mouth: float = 0.5) -> np.ndarray:
    """A hollow sphere (radius 1, wall 0.05) with a round hole of radius 0.5 in its top."""
    rng = np.random.default_rng(seed)
    top = np.sqrt(radius**2 - mouth**2)

    def inside(p):
        r = np.linalg.norm(p, axis=1)
        return (
            (r <= radius) & (r >= radius - wall) & ~((p[:, 2] > 0) & (np.hypot(p[:, 0], p[:, 1]) < mouth * r / radius))
        )

    return _rejection(rng, n, inside, [-radius, -radius, -radius], [radius, radius, top + 1e-9])


def scan(n: int = 4000, seed: int = 0, noise: float = 0.005) -> np.ndarray:
    """Points on the skin of a lumpy ball only (r(θ, φ) = 1 + bumps), with Gaussian noise: what a
    scanner gives, no point inside."""
    rng = np.random.default_rng(seed)
    k = rng.normal(size=(6, 3))
    k /= np.linalg.norm(k, axis=1, keepdims=True)
    amp = 0.3 * rng.random(6)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    r = 1.0 + (amp * np.exp(4.0 * (d @ k.T - 1.0))).sum(axis=1) - 0.15 * d[:, 2] ** 2
    return d * r[:, None] + noise * rng.normal(size=(n, 3))


# --------------------------------------------------------------------------- focal body


def _focal_body_optics(ray_count: int, resolution: int, min_density: float, seed: int):
    from ffmg_addon.mirrors import MirrorSurface
    from ffmg_addon.optics.cast import cast_surface
    from ffmg_addon.optics.params import RayParams

    params = RayParams(ray_count=ray_count, grid_resolution=resolution, min_density=min_density, seed=seed)
    box = tuple(np.array(b, float) for b in FOCAL_BOX)
    res = cast_surface(MirrorSurface("SPHERICAL", R_MIRROR, D_MIRROR), params=params, box=box)
    return np.asarray(res.body.centers, float)


def _focal_body_closed_form(ray_count: int, resolution: int, min_density: float, seed: int):
    """The same idea without the optics package: rays at height h (sin θ = h/R) hit the sphere at
    (h, R − sqrt(R² − h²)) and cross the axis at z = R − R/(2 cos θ); count rays per grid cell
    (sampled densely along each reflected ray, each ray counted once per cell) and keep the cells
    at or above ``min_density`` × rays."""
    rng = np.random.default_rng(seed)
    R, half = R_MIRROR, D_MIRROR / 2
    rho = half * np.sqrt(rng.random(ray_count))
    phi = 2 * np.pi * rng.random(ray_count)
    cos_t = np.sqrt(1 - (rho / R) ** 2)
    z_hit = R - R * cos_t
    z_cross = R - R / (2 * cos_t)
    lo, hi = (np.array(b, float) for b in FOCAL_BOX)
    z_lo, z_hi = lo[2], hi[2]
    cell = (hi - lo).max() / resolution
    shape = np.ceil((hi - lo) / cell).astype(int)
    counts = np.zeros(shape.prod(), np.int64)
    t = np.linspace(0, 1, 4 * resolution)
    for s in range(0, ray_count, 4096):
        sl = slice(s, s + 4096)
        # The reflected ray in the meridional plane runs from (rho, z_hit) to (0, z_cross) and on.
        zz = np.broadcast_to(z_lo + (z_hi - z_lo) * t[None, :], (len(rho[sl]), len(t)))
        frac = (zz - z_hit[sl, None]) / (z_cross[sl, None] - z_hit[sl, None])
        rr = rho[sl, None] * (1 - frac)
        pts = np.stack([rr * np.cos(phi[sl, None]), rr * np.sin(phi[sl, None]), zz], axis=-1)
        ijk = np.floor((pts - lo) / cell).astype(int)
        ok = np.all((ijk >= 0) & (ijk < shape), axis=-1)
        flat = np.ravel_multi_index(tuple(np.moveaxis(np.clip(ijk, 0, shape - 1), -1, 0)), shape)
        ray = np.broadcast_to(np.arange(flat.shape[0])[:, None], flat.shape)
        key = np.unique(ray[ok].astype(np.int64) * counts.size + flat[ok])
        counts += np.bincount(key % counts.size, minlength=counts.size)
    idx = np.flatnonzero(counts >= max(1, int(np.ceil(min_density * ray_count))))
    ijk = np.column_stack(np.unravel_index(idx, shape))
    return lo + (ijk + 0.5) * cell


def focal_body(
    n: int | None = None, seed: int = 0, ray_count: int = 100_000, resolution: int = 64, min_density: float = 0.002
) -> np.ndarray:
    """The focal-body cloud (cell centres). ``n`` is ignored (the density floor sets the size)."""
    try:
        return _focal_body_optics(ray_count, resolution, min_density, seed)
    except ImportError:
        return _focal_body_closed_form(ray_count, resolution, min_density, seed)


def focal_body_source() -> str:
    try:
        import ffmg_addon.optics.cast  # noqa: F401
    except ImportError:
        return "closed-form reflected rays (ffmg_addon.optics not importable)"
    return "ffmg_addon.optics.cast.cast_surface (exact trace → 3D DDA density grid → cells ≥ floor)"


CLOUDS = {
    "focal_body": focal_body,
    "star": star,
    "cup": cup,
    "dumbbell": dumbbell,
    "torus": torus,
    "mug": mug,
    "disc": disc,
    "blob": blob,
    "bowl": bowl,
    "helix": helix,
    "shell": shell,
    "scan": scan,
}

DESCRIPTIONS = {
    "focal_body": "spherical mirror R=2, D=1.5: 100k rays, 64-cell grid, cells ≥ 0.2% of rays (a mushroom)",
    "star": "6 arms, length 1, radius 0.08, core radius 0.2",
    "cup": "cup radius 0.6, depth 1.5, wall 0.08 (deep cavity)",
    "dumbbell": "balls r=0.5, 1.2 apart, neck radius 0.06",
    "torus": "R=1, r=0.3 (genus 1)",
    "mug": "the cup with a half-ring handle (ring radius 0.45, tube 0.08): a cavity and a hole (genus 1)",
    "disc": "radius 1, thickness 0.02",
    "blob": "lumpy ball, jitter 0.02, 0.5% outliers",
    "bowl": "hemispherical shell radius 1, wall 0.08, open at the top",
    "helix": "tube radius 0.08 on a helix radius 0.6, pitch 0.5, 3 turns",
    "shell": "hollow sphere radius 1, wall 0.05, a hole of radius 0.5 in its top",
    "scan": "points on the skin of a lumpy ball only, noise 0.005",
}


def make(name: str, n: int = 4000, seed: int = 0) -> np.ndarray:
    return np.ascontiguousarray(CLOUDS[name](n, seed), dtype=np.float64)
