"""A planar detector (the paper's "planar surface analogous to a CCD"): spots and best focus.

A ray h + t d (t ≥ 0, h its last hit) meets the plane through p with unit normal n at
t = (p − h)·n / (d·n). In the plane's basis (u, v) its spot is q = ((x − p)·u, (x − p)·v);
the RMS radius is √(mean |q − q̄|²) about the centroid q̄ and the geometric radius is
max |q − q̄|.

Best focus. Moving the plane by s along n moves every ray's spot linearly:
q(s) = q₀ + s w with w = (d·u, d·v) / (d·n). Hence
    RMS²(s) = Var(q₀) + 2 s Cov(q₀, w) + s² Var(w)
(Var and Cov summed over both plane axes): a quadratic, whose minimum over a bounded
interval is exact — s* = −Cov/Var(w) clamped to the bounds. The ray set is the rays that
cross the plane forward (t ≥ 0) at the starting position; the quadratic treats them as
lines, which is exact as long as the bounds keep the plane ahead of their hits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import OpticsError


def plane_basis(normal):
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(n, a)
    u /= np.linalg.norm(u)
    return u, np.cross(n, u), n


def intersect_plane(starts, dirs, point, normal):
    """(t, points, forward) for rays meeting the plane; forward = crosses at t ≥ 0 (not parallel)."""
    n = np.asarray(normal, dtype=float)
    n = n / np.linalg.norm(n)
    h = np.asarray(starts, dtype=float)
    d = np.asarray(dirs, dtype=float)
    dn = d @ n
    with np.errstate(divide="ignore", invalid="ignore"):
        t = ((np.asarray(point, dtype=float) - h) @ n) / dn
    forward = np.isfinite(t) & (t >= 0) & (np.abs(dn) > 1e-15)
    return t, h + np.where(forward, t, 0.0)[:, None] * d, forward


@dataclass
class Spot:
    points: np.ndarray  # (M, 3) world points on the plane
    local: np.ndarray  # (M, 2) plane coordinates (u, v) about the plane point
    centroid: np.ndarray  # (3,) world
    rms_radius: float
    max_radius: float
    count: int


def spot(records, point, normal, mask=None) -> Spot:
    """The spot of the valid rays (optionally ``mask``-ed) on a plane."""
    v = np.asarray(records.valid, dtype=bool)
    if mask is not None:
        v = v & mask
    _, x, fwd = intersect_plane(records.hit[v], records.direction[v], point, normal)
    x = x[fwd]
    if len(x) == 0:
        raise OpticsError("No reflected ray reaches the detector plane")
    u, w, _ = plane_basis(normal)
    rel = x - np.asarray(point, dtype=float)
    q = np.stack([rel @ u, rel @ w], axis=1)
    c = q.mean(axis=0)
    r = np.linalg.norm(q - c, axis=1)
    centroid = np.asarray(point, dtype=float) + c[0] * u + c[1] * w
    return Spot(x, q, centroid, float(np.sqrt(np.mean(r**2))), float(r.max()), len(x))


def rms_quadratic(records, point, normal, mask=None):
    """Coefficients (a, b, c) with RMS²(s) = a + 2 b s + c s² for the plane moved by s along n."""
    v = np.asarray(records.valid, dtype=bool)
    if mask is not None:
        v = v & mask
    h, d = records.hit[v], records.direction[v]
    _, x, fwd = intersect_plane(h, d, point, normal)
    if not fwd.any():
        raise OpticsError("No reflected ray reaches the detector plane")
    x, d = x[fwd], d[fwd]
    u, w, n = plane_basis(normal)
    rel = x - np.asarray(point, dtype=float)
    q0 = np.stack([rel @ u, rel @ w], axis=1)
    slope = np.stack([d @ u, d @ w], axis=1) / (d @ n)[:, None]
    q0c, sc = q0 - q0.mean(axis=0), slope - slope.mean(axis=0)
    return float((q0c**2).sum(1).mean()), float((q0c * sc).sum(1).mean()), float((sc**2).sum(1).mean())


@dataclass
class FocusResult:
    offset: float  # best plane shift along the normal
    point: np.ndarray  # the plane point at best focus
    rms_radius: float
    spot: Spot


def optimize_focus(records, point, normal, bounds, mask=None) -> FocusResult:
    """The plane position along ``normal`` within ``bounds`` = (s_lo, s_hi) with the least RMS radius."""
    lo, hi = float(bounds[0]), float(bounds[1])
    if not (np.isfinite(lo) and np.isfinite(hi)) or hi < lo:
        raise OpticsError(f"The focus search needs finite bounds lo ≤ hi, got ({lo}, {hi})")
    a, b, c = rms_quadratic(records, point, normal, mask)
    s = -b / c if c > 0 else 0.0
    s = float(np.clip(s, lo, hi))
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    p = np.asarray(point, dtype=float) + s * n
    sp = spot(records, p, n, mask)
    return FocusResult(s, p, sp.rms_radius, sp)


def through_focus(records, point, normal, offsets, mask=None):
    """Rows (offset, rms_radius, max_radius, centroid x, y, z, rays) for each plane offset."""
    n = np.asarray(normal, dtype=float) / np.linalg.norm(normal)
    rows = []
    for s in np.asarray(offsets, dtype=float):
        sp = spot(records, np.asarray(point, dtype=float) + s * n, n, mask)
        rows.append((s, sp.rms_radius, sp.max_radius, *sp.centroid, sp.count))
    return np.array(rows)


def save_through_focus_csv(path, table) -> None:
    header = "offset,rms_radius,max_radius,centroid_x,centroid_y,centroid_z,rays"
    np.savetxt(path, np.asarray(table), delimiter=",", header=header, comments="", fmt="%.17g")


def paraxial_focus(mirror, matrix=None):
    """(world focus point, world unit axis, half the mirror's width) of a mirror whose axis is its
    local +Z: a MirrorSurface (exact: its paraxial focus, mapped by ``matrix``) or a world-space
    MeshMirror (a ring of near-axis rays along local −Z is traced, and the focus is the median
    closest approach of the reflected rays to the axis)."""
    from .cast import MeshMirror
    from .mesh_trace import MeshTracer
    from .trace import reflect, transform_directions, transform_points

    m = np.eye(4) if matrix is None else np.asarray(matrix, dtype=float)
    if isinstance(mirror, MeshMirror):
        m = np.eye(4) if mirror.matrix is None else np.asarray(mirror.matrix, dtype=float)
    axis = transform_directions(m, np.array([[0.0, 0.0, 1.0]]))[0]
    axis = axis / np.linalg.norm(axis)
    if not isinstance(mirror, MeshMirror):
        focus = transform_points(m, np.array([[0.0, 0.0, mirror.paraxial_focus]]))[0]
        scale = float(np.cbrt(abs(np.linalg.det(m[:3, :3]))))
        return focus, axis, 0.5 * mirror.aperture * scale
    mirror.check()
    local = mirror.local()
    lo, hi = local.min(axis=0), local.max(axis=0)
    c = (lo + hi) / 2
    half = 0.5 * float(max(hi[0] - lo[0], hi[1] - lo[1]))
    ang = np.linspace(0, 2 * np.pi, 16, endpoint=False)
    h = 0.02 * half
    o_loc = np.stack([c[0] + h * np.cos(ang), c[1] + h * np.sin(ang), np.full(16, hi[2] + half)], axis=1)
    o = transform_points(m, o_loc)
    d = transform_directions(m, np.tile([0.0, 0.0, -1.0], (16, 1)))
    tracer = MeshTracer(mirror.vertices, mirror.faces, mirror.normals)
    t, face, hit = tracer.intersect(o, d)
    ok = face >= 0
    if ok.sum() < 3:
        raise OpticsError(f"Rays along {mirror.name}'s axis (local −Z) do not hit it: it has no focus to find")
    r = reflect(d[ok], tracer.normals_at(face[ok], hit[ok]))
    p0 = transform_points(m, np.array([[c[0], c[1], 0.0]]))[0]
    # Closest approach of each reflected ray to the axis line p0 + s·axis.
    w0 = hit[ok] - p0
    b = r @ axis
    denom = 1 - b**2
    s_axis = (w0 @ axis - b * np.einsum("ij,ij->i", r, w0)) / np.maximum(denom, 1e-300)
    good = denom > 1e-12
    if not good.any():
        raise OpticsError(f"{mirror.name} sends light straight back along its axis: it has no focus")
    focus = p0 + float(np.median(s_axis[good])) * axis
    return focus, axis, half * float(np.linalg.norm(m[:3, 0]))
