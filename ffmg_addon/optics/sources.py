"""Collimated light sources and pupil sampling, in the mirror's local frame.

A source is a collimated beam arriving from field angle α (from the mirror's +Z axis)
and azimuth φ; its rays travel along d = −(sin α cos φ, sin α sin φ, cos α), so the
default source (α = 0) travels along local −Z. Pupil points are sampled over the
mirror's aperture in the *rim plane* z = z_rim (the aperture stop); each ray is then
moved back along −d to the start plane z = z_start above the mirror. Every ray that
crosses a disc aperture's rim plane inside the rim travels down into the bowl bounded
by the surface and the rim disc, so it must hit the mirror: tilted beams still fill
the aperture.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np

from .errors import OpticsError
from .threads import on_threads

SAMPLING_IDS = ("RANDOM", "HEXAPOLAR", "SQUARE")
THREAD_MIN_POINTS = 100_000  # random pupil points are made on two threads from this many (same values)


def _halves(fn, n: int) -> None:
    """fn(slice) over [0, n): in two halves on two threads for THREAD_MIN_POINTS or more (numpy
    releases the GIL in its loops), else in one piece."""
    if n < THREAD_MIN_POINTS:
        fn(slice(0, n))
        return
    on_threads([partial(fn, slice(0, n // 2)), partial(fn, slice(n // 2, n))], name="ffmg-pupil")


@dataclass(frozen=True)
class Source:
    """A collimated beam: field angle and azimuth in degrees, and its own ray count.

    ``world_direction`` (a unit 3-vector, or None) fixes the beam in the world instead: a Sun
    lamp's. ``local_sources`` turns it into the mirror's field angle and azimuth before the
    rays are made. ``angular_diameter`` (degrees, 0: a point at infinity) spreads each ray's
    direction uniformly over a disc of that angular size about the beam's, as the real sun
    (0.53°). ``replaces_axis`` puts this beam in place of the default on-axis one."""

    ray_count: int
    field_angle: float = 0.0  # degrees from the mirror axis
    azimuth: float = 0.0  # degrees, counter-clockwise from local +X
    angular_diameter: float = 0.0  # degrees
    world_direction: tuple | None = None
    replaces_axis: bool = False

    @property
    def direction(self) -> np.ndarray:
        a, p = np.radians(self.field_angle), np.radians(self.azimuth)
        return -np.array([np.sin(a) * np.cos(p), np.sin(a) * np.sin(p), np.cos(a)])


def source_along(direction, ray_count: int, angular_diameter: float = 0.0, **kw) -> Source:
    """The Source travelling along ``direction`` in the mirror's local frame."""
    d = np.asarray(direction, dtype=float)
    n = float(np.linalg.norm(d))
    if not np.isfinite(n) or n == 0:
        raise OpticsError("A source's direction must be a finite, non-zero vector")
    d = d / n
    alpha = float(np.degrees(np.arccos(np.clip(-d[2], -1.0, 1.0))))
    phi = float(np.degrees(np.arctan2(-d[1], -d[0]))) if alpha > 0 else 0.0
    return Source(int(ray_count), alpha, phi, float(angular_diameter), **kw)


def local_sources(sources, matrix=None) -> list[Source]:
    """Every source in the mirror's local frame: a world-fixed beam (``world_direction``) is
    turned by the inverse of the mirror's rotation (``matrix``, local to world; None: identity)."""
    m = np.eye(4) if matrix is None else np.asarray(matrix, dtype=float)
    inv = None
    out = []
    for s in sources:
        if s.world_direction is None:
            out.append(s)
            continue
        if inv is None:
            inv = np.linalg.inv(m[:3, :3])
        d = inv @ np.asarray(s.world_direction, dtype=float)  # directions map by the linear part
        out.append(source_along(d, s.ray_count, s.angular_diameter, replaces_axis=s.replaces_axis))
    return out


def disc_directions(d, n: int, angular_diameter: float, seed: int = 0, stream: int = 0) -> np.ndarray:
    """n unit directions spread uniformly (in solid angle) over the cone of ``angular_diameter``
    degrees about the unit direction d: cos θ uniform on [cos(β/2), 1], azimuth uniform."""
    d = np.asarray(d, dtype=float)
    d = d / np.linalg.norm(d)
    half = np.radians(angular_diameter) / 2
    rng = np.random.default_rng([int(seed), int(stream), 1])  # apart from the pupil's stream
    u = rng.random((n, 2))
    cos_t = 1.0 - u[:, 0] * (1.0 - np.cos(half))
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - cos_t**2))
    psi = 2 * np.pi * u[:, 1]
    helper = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(d, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    return cos_t[:, None] * d + (sin_t * np.cos(psi))[:, None] * e1 + (sin_t * np.sin(psi))[:, None] * e2


@dataclass(frozen=True)
class Aperture:
    """Where the beam enters: a disc (radius half_x) or a rectangle (half_x × half_y) about centre."""

    kind: str  # 'DISC' or 'RECT'
    half_x: float
    half_y: float
    z_rim: float
    z_start: float
    center: tuple[float, float] = (0.0, 0.0)
    hull: tuple | None = None  # convex polygon (x, y) in local coordinates that rays must enter
    hull_area: float = 0.0


@dataclass
class RaySet:
    origins: np.ndarray  # (N, 3)
    directions: np.ndarray  # (N, 3), unit
    source: np.ndarray  # (N,), int32 index into the source list

    def __len__(self) -> int:
        return len(self.source)


def aperture_for_surface(surface, margin: float | None = None) -> Aperture:
    """The aperture of an exact MirrorSurface: its rim, with the start plane above its top."""
    half = surface.aperture / 2
    if surface.shape == "CYLINDRICAL":
        z_rim = float(surface.sag(half, 0.0))
        kind, hy = "RECT", surface.trough_length / 2
    else:
        z_rim = float(surface.sag(half, 0.0))
        kind, hy = "DISC", half
    margin = 0.1 * surface.aperture if margin is None else margin
    return Aperture(kind, half, hy, z_rim, z_rim + margin)


def aperture_for_points(points: np.ndarray, margin: float | None = None) -> Aperture:
    """The aperture of any mesh seen along local −Z: the convex hull of its XY footprint.

    Rays are spread over the hull (an even lattice or uniform random points in its
    bounding rectangle, kept inside the hull), so a round mirror is not lit in its corners.
    """
    from scipy.spatial import ConvexHull, QhullError

    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) == 0:
        raise OpticsError("The mirror has no vertices: there is nothing for the light to hit")
    lo, hi = p.min(axis=0), p.max(axis=0)
    half = (hi - lo) / 2
    if half[0] <= 0 or half[1] <= 0:
        raise OpticsError("The mirror has no extent across its axis (local X and Y): rays along −Z cannot hit it")
    margin = 0.1 * float(max(half[0], half[1], hi[2] - lo[2])) if margin is None else margin
    c = (lo + hi) / 2
    try:
        hull = ConvexHull(p[:, :2])
        poly = hull.points[hull.vertices]
        area = float(hull.volume)
    except QhullError:
        poly, area = None, 4 * half[0] * half[1]
    return Aperture(
        "RECT",
        float(half[0]),
        float(half[1]),
        float(hi[2]),
        float(hi[2] + margin),
        (c[0], c[1]),
        hull=None if poly is None else tuple(map(tuple, poly)),
        hull_area=area,
    )


def _inside_polygon(pts, poly):
    """True for points inside the convex polygon ``poly`` (counter-clockwise, as Qhull gives it in 2D).

    A point is inside when it is on the left of every edge. Points well inside the
    polygon's inscribed circle (about its vertex mean) or well outside its circumscribed
    one are settled at once; only the thin ring between is tested edge by edge, so the
    answer is the edge-by-edge one for every point.
    """
    poly = np.asarray(poly, dtype=float)
    pts = np.asarray(pts, dtype=float)
    nxt = np.roll(poly, -1, axis=0)
    c = poly.mean(axis=0)
    e = nxt - poly
    le = np.hypot(e[:, 0], e[:, 1])
    ok = le > 0
    r_in = float(np.min((e[ok, 0] * (c[1] - poly[ok, 1]) - e[ok, 1] * (c[0] - poly[ok, 0])) / le[ok]))
    r_out = float(np.max(np.hypot(poly[:, 0] - c[0], poly[:, 1] - c[1])))
    margin = 1e-9 * (r_out + float(np.abs(c).max()))
    r2 = (pts[:, 0] - c[0]) ** 2 + (pts[:, 1] - c[1]) ** 2
    inside = r2 <= max(r_in - margin, 0.0) ** 2
    ring = np.flatnonzero(~inside & (r2 <= (r_out + margin) ** 2))
    if len(ring):
        q = pts[ring]
        keep = np.ones(len(ring), dtype=bool)
        for a, b in zip(poly, nxt):
            keep &= (b[0] - a[0]) * (q[:, 1] - a[1]) - (b[1] - a[1]) * (q[:, 0] - a[0]) >= 0
        inside[ring] = keep
    return inside


# -- pupil sampling on the unit disc / unit square --------------------------------------


def _hexapolar_disc(n: int) -> np.ndarray:
    """About n points: ring i (0..m) holds 6i points at radius i/(m + ½), so each has equal area."""
    m = max(0, int(np.ceil((-3 + np.sqrt(9 + 12 * (max(n, 1) - 1))) / 6)))  # 1 + 3m(m+1) ≥ n
    rings = np.arange(1, m + 1)
    counts = 6 * rings
    ring_of = np.repeat(rings, counts)
    k = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    ang = 2 * np.pi * k / np.repeat(counts, counts) + np.repeat(rings, counts) * 0.5 * np.pi / np.maximum(m, 1)
    r = ring_of / (m + 0.5)
    pts = np.stack([r * np.cos(ang), r * np.sin(ang)], axis=1)
    return np.concatenate([np.zeros((1, 2)), pts])


def _square_disc(n: int) -> np.ndarray:
    """A square grid of spacing √(π/n) through the centre, clipped to the unit disc (≈ n points)."""
    s = np.sqrt(np.pi / max(n, 1))
    k = np.arange(-int(np.floor(1 / s)), int(np.floor(1 / s)) + 1) * s
    X, Y = np.meshgrid(k, k, indexing="ij")
    pts = np.stack([X.ravel(), Y.ravel()], axis=1)
    return pts[(pts**2).sum(axis=1) < 1.0]


def _grid_rect(n: int, ax: float, ay: float, hexagonal: bool) -> np.ndarray:
    """A square (or hexagonal) lattice of about n cell-centred points in [−1, 1]² scaled to ax × ay."""
    area = 4 * ax * ay
    s = np.sqrt(area / max(n, 1) / (np.sqrt(3) / 2 if hexagonal else 1.0))
    dy = s * (np.sqrt(3) / 2 if hexagonal else 1.0)
    nx, ny = max(1, int(round(2 * ax / s))), max(1, int(round(2 * ay / dy)))
    xs = (np.arange(nx) + 0.5) / nx * 2 - 1
    ys = (np.arange(ny) + 0.5) / ny * 2 - 1
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    if hexagonal:
        X = X + (np.arange(ny)[None, :] % 2) * (0.5 / nx)
        X = np.where(X > 1, X - 2, X)
    return np.stack([X.ravel(), Y.ravel()], axis=1)


def pupil_points(n: int, sampling: str, kind: str = "DISC", seed: int = 0, stream: int = 0, aspect: float = 1.0):
    """Points spread evenly over the unit disc (kind 'DISC') or the square [−1, 1]² ('RECT').

    RANDOM draws exactly n points from a generator seeded by (seed, stream); HEXAPOLAR and
    SQUARE are deterministic and give approximately n points. ``aspect`` (= half_y/half_x)
    keeps a rectangle's lattice square.
    """
    n = int(n)
    if n < 1:
        raise OpticsError(f"A source needs at least one ray, got {n}")
    if sampling not in SAMPLING_IDS:
        raise OpticsError(f"Unknown sampling {sampling!r}; expected one of {', '.join(SAMPLING_IDS)}")
    if sampling == "RANDOM":
        rng = np.random.default_rng([int(seed), int(stream)])
        u = rng.random((n, 2))
        if kind == "DISC":
            out = np.empty((n, 2))

            def polar(sl):  # r (cos a, sin a) of the rows sl: libm's sin and cos are most of the time
                r, a = np.sqrt(u[sl, 0]), 2 * np.pi * u[sl, 1]
                np.multiply(r, np.cos(a), out=out[sl, 0])
                np.multiply(r, np.sin(a), out=out[sl, 1])

            _halves(polar, n)
            return out
        return u * 2 - 1
    if kind == "DISC":
        return _hexapolar_disc(n) if sampling == "HEXAPOLAR" else _square_disc(n)
    return _grid_rect(n, 1.0, aspect, sampling == "HEXAPOLAR")


def _hull_points(aperture: Aperture, n: int, sampling: str, seed: int, stream: int) -> np.ndarray:
    """About n points spread evenly over the aperture's hull (exactly n for RANDOM)."""
    rect = 4 * aperture.half_x * aperture.half_y
    frac = min(1.0, max(aperture.hull_area / rect, 1e-6))
    aspect = aperture.half_y / aperture.half_x
    scale = np.array([aperture.half_x, aperture.half_y])
    if sampling != "RANDOM":
        uv = pupil_points(int(np.ceil(n / frac)), sampling, "RECT", seed, stream, aspect)
        xy = np.asarray(aperture.center) + uv * scale
        return xy[_inside_polygon(xy, aperture.hull)]
    rng = np.random.default_rng([int(seed), int(stream)])
    out, have = [], 0
    while have < n:
        xy = np.asarray(aperture.center) + (rng.random((int((n - have) / frac * 1.1) + 16, 2)) * 2 - 1) * scale
        xy = xy[_inside_polygon(xy, aperture.hull)]
        out.append(xy)
        have += len(xy)
    return np.concatenate(out)[:n]


def make_rays(aperture: Aperture, sources, sampling: str = "RANDOM", seed: int = 0) -> RaySet:
    """Rays of every source, in the mirror's local frame, starting on the plane z = z_start."""
    sources = list(sources)
    if not sources:
        raise OpticsError("There is no light source: add at least one")
    origins, dirs, ids = [], [], []
    for i, s in enumerate(sources):
        d = s.direction
        if s.world_direction is not None:
            raise OpticsError("A world-fixed source must be turned into the mirror's frame first (local_sources)")
        if not np.isfinite(s.angular_diameter) or not 0 <= s.angular_diameter < 10:
            raise OpticsError(f"Source {i}'s angular diameter must be between 0° and 10°, got {s.angular_diameter:g}°")
        if d[2] >= -1e-9 or s.field_angle + s.angular_diameter / 2 >= 90:
            raise OpticsError(
                f"Source {i} arrives {s.field_angle:g}° off the mirror's axis: it must be below 90° to reach the "
                "mirror's reflecting side"
            )
        aspect = aperture.half_y / aperture.half_x
        if aperture.hull is None:
            uv = pupil_points(s.ray_count, sampling, aperture.kind, seed, i, aspect)
            xy = np.asarray(aperture.center) + uv * [aperture.half_x, aperture.half_y]
        else:
            xy = _hull_points(aperture, s.ray_count, sampling, seed, i)
        p = np.empty((len(xy), 3))
        p[:, :2] = xy
        p[:, 2] = aperture.z_rim
        if s.angular_diameter > 0:  # each ray its own direction within the source's disc
            d = disc_directions(d, len(p), s.angular_diameter, seed, i)
            t = ((aperture.z_start - aperture.z_rim) / (-d[:, 2]))[:, None]
        else:
            t = (aperture.z_start - aperture.z_rim) / (-d[2])
        # Back along −d from the rim plane up to the start plane.
        origins.append(p - t * d)
        dirs.append(np.broadcast_to(d, p.shape))
        ids.append(np.full(len(p), i, dtype=np.int32))
    if len(sources) == 1:  # nothing to join: no copies
        return RaySet(origins[0], np.ascontiguousarray(dirs[0]), ids[0])
    return RaySet(np.concatenate(origins), np.ascontiguousarray(np.concatenate(dirs)), np.concatenate(ids))


def default_sources(ray_count: int, extra=(), matrix=None) -> list[Source]:
    """The on-axis beam of ``ray_count`` rays followed by any extra (off-axis) sources, in the
    mirror's local frame (``matrix``: local to world, for world-fixed sources). A first extra
    source that ``replaces_axis`` (a Sun lamp) takes the on-axis beam's place."""
    extra = list(extra)
    if extra and extra[0].replaces_axis:
        return local_sources(extra, matrix)
    return [Source(int(ray_count))] + local_sources(extra, matrix)
