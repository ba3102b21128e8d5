"""Exact ray tracing off mirrors: analytic surfaces and triangle meshes, with re-bounces.

Analytic surfaces (MirrorSurface, local frame: vertex at the origin, axis +Z)
---------------------------------------------------------------------------
Every shape is a quadric. Writing κ = 1 + k (k the conic constant; sphere 0,
paraboloid −1), the conic z = c r² / (1 + √(1 − κ c² r²)), c = 1/R, is the vertex
branch of

    F(p) = x² + y² − 2 R z + κ z² = 0,

and the cylindrical trough is F = x² − 2 R z + z² = 0 (no y). On the quadric,
(R − κ z)² = R² − κ r², and the sag formula takes the + root, so the mirror's sheet is
exactly the part where R − κ z ≥ 0; its unit normal towards the concave (+Z) side is
∝ (−x, −y, R − κ z) (trough: (−x, 0, R − z)) — the same as MirrorSurface.normal.

For a ray p = o + t d, F = A t² + 2 B t + C with
    A = dx² + dy² + κ dz²,  B = ox dx + oy dy + (κ oz − R) dz,  C = F(o),
solved without cancellation: q = −(B + sign(B) √(B² − A C)), roots q / A and C / q
(A = 0, a ray parallel to a paraboloid's axis, is then just t = −C / (2B)). A ray
leaving the surface has C = 0 exactly (we set it), so its roots are 0 and −2B/A. The
hit is the nearest root t > t_min whose point lies on the mirror's sheet and inside its
aperture.

Reflection: d' = d − 2 (d·n) n (independent of the sign of n). A reflected ray is traced
again; rays stop when they miss or after ``max_bounces`` reflections.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import OpticsError


def row_norms(v: np.ndarray) -> np.ndarray:
    """Euclidean norms of the rows of an N×3 array: np.linalg.norm(v, axis=1), bit for bit, faster."""
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    out = x * x
    out += y * y
    out += z * z
    return np.sqrt(out, out=out)


def reflect(d: np.ndarray, n: np.ndarray) -> np.ndarray:
    """d − 2 (d·n) n, row by row. The normals are unit, so a unit d stays unit to rounding."""
    twice_dn = d[:, 0] * n[:, 0]
    twice_dn += d[:, 1] * n[:, 1]
    twice_dn += d[:, 2] * n[:, 2]
    twice_dn *= 2.0
    r = n * twice_dn[:, None]
    np.subtract(d, r, out=r)
    return r


def _kappa(surface) -> float:
    return 1.0 + surface.k


def intersect_surface(surface, origins, dirs, on_surface=None, t_min=0.0):
    """Nearest hit of each ray with the mirror patch: (t, hit, unit normal); t = inf on a miss.

    ``on_surface`` (bool per ray) marks rays that start on the mirror (re-bounces): their
    root t = 0 is removed exactly.

    The coefficients are formed in place, a column at a time. A ray whose quadratic has no
    real root gets NaN roots (the square root of a negative discriminant), and every test of a
    root is false for NaN, so such rays need no mask of their own; nor do the infinite roots of
    A = 0 or q = 0. Each ray's point is formed once, at its nearer admissible root, and only the
    rays whose nearer root lies off the mirror try the farther one.
    """
    o = np.asarray(origins, dtype=float)
    d = np.asarray(dirs, dtype=float)
    R = float(surface.radius_of_curvature)
    trough = surface.shape == "CYLINDRICAL"
    kap = 1.0 if trough else _kappa(surface)
    ox, oy, oz = o[:, 0], o[:, 1], o[:, 2]
    dx, dy, dz = d[:, 0], d[:, 1], d[:, 2]
    n_rays = len(o)
    tmp = np.empty(n_rays)
    # A = dx² + dy² + κ dz², B = ox dx + oy dy + (κ oz − R) dz, C = ox² + oy² − 2R oz + κ oz²
    # (the trough has no y terms, and κ = 1).
    A = dx * dx
    B = ox * dx
    C = ox * ox
    if not trough:
        A += np.multiply(dy, dy, out=tmp)
        B += np.multiply(oy, dy, out=tmp)
        C += np.multiply(oy, oy, out=tmp)
    np.multiply(dz, dz, out=tmp)
    if kap != 1.0:
        tmp *= kap
    A += tmp
    np.multiply(oz, kap, out=tmp)
    tmp -= R
    tmp *= dz
    B += tmp
    C -= np.multiply(oz, 2.0 * R, out=tmp)
    np.multiply(oz, oz, out=tmp)
    if kap != 1.0:
        tmp *= kap
    C += tmp
    if on_surface is not None and not on_surface.any():
        on_surface = None  # incoming rays: nothing starts on the mirror
    if on_surface is not None:
        C[on_surface] = 0.0
    # q = −(B + sign(B) √(B² − A C)), roots q / A and C / q: no cancellation.
    with np.errstate(invalid="ignore", divide="ignore"):
        q = np.multiply(B, B)
        q -= np.multiply(A, C, out=tmp)
        np.sqrt(q, out=q)
        np.copysign(q, B, out=q)
        q += B
        np.negative(q, out=q)
        roots = (np.divide(q, A, out=A), np.divide(C, q, out=C))
    # The lowest admissible t: above t_min and, for rays on the surface, clear of their start.
    lowest = np.broadcast_to(np.asarray(t_min, dtype=float), (n_rays,))
    if on_surface is not None:
        lowest = np.where(on_surface, np.maximum(lowest, 1e-12 * R), lowest)

    def on_mirror(p):  # the points p (rows) on the mirror's sheet, where R − κ z ≥ 0, and in its outline
        inside = surface.inside_aperture(p[:, 0], p[:, 1])
        if kap != 0.0:  # (a paraboloid has one sheet)
            z_term = np.multiply(p[:, 2], -kap)
            z_term += R
            inside &= z_term >= -1e-12 * R
        return inside

    # The nearer root above ``lowest`` is tried first; only rays whose nearer root is off the
    # mirror try the farther one. (fmin and fmax pass over a NaN root to the other.)
    with np.errstate(invalid="ignore"):  # a NaN or infinite root makes NaN points: rejected
        near, far = np.fmin(*roots), np.fmax(*roots)
        near_ok = near > lowest
        first = np.where(near_ok, near, far)
        hit = d * first[:, None]
        hit += o
        hits = on_mirror(hit)
        hits &= first > lowest  # (an infinite root's point is off the mirror)
        near_ok &= ~hits
        near_ok &= far < np.inf
        if near_ok.any():
            retry = np.flatnonzero(near_ok)
            t_far = far[retry]
            p = d[retry] * t_far[:, None]
            p += o[retry]
            again = on_mirror(p)
            again &= t_far > near[retry]
            first[retry[again]] = t_far[again]
            hit[retry[again]] = p[again]
            hits[retry[again]] = True
    best = np.where(hits, first, np.inf)
    if not hits.all():
        miss = np.flatnonzero(~hits)
        hit[miss] = o[miss]
    n = np.empty_like(hit)
    np.negative(hit[:, 0], out=n[:, 0])
    if trough:
        n[:, 1] = 0.0
    else:
        np.negative(hit[:, 1], out=n[:, 1])
    np.multiply(hit[:, 2], -kap, out=n[:, 2])
    n[:, 2] += R
    if kap == 1.0:  # a sphere or a circular trough: (−x, −y, R − z) is the radius, of length R
        n *= 1.0 / R
    else:
        n /= row_norms(n)[:, None]
    return best, hit, n


@dataclass
class TraceResult:
    """Per incoming ray: the first and last hits, final direction, bounce count, segment, path."""

    valid: np.ndarray  # (N,) bool: hit the mirror at least once
    hit: np.ndarray  # (N, 3) last hit point (NaN if none)
    direction: np.ndarray  # (N, 3) unit direction after the last reflection (incoming d if none)
    bounces: np.ndarray  # (N,) int: reflections
    segment: np.ndarray  # (N,) int: segment of the first hit (−1 if none)
    path: np.ndarray  # (N, 1 or max_bounces, 3): hit points in order, NaN past the last (one wide
    # when no ray bounced twice)
    first_normal: np.ndarray  # (N, 3) unit normal at the first hit (NaN if none)
    truncated: np.ndarray  # (N,) bool: still meets the mirror after max_bounces

    @property
    def first_hit(self) -> np.ndarray:
        return self.path[:, 0]


def trace(intersector, origins, dirs, max_bounces: int = 4, cannot_return=None) -> TraceResult:
    """Trace rays with ``intersector(o, d, on_surface, last) → (t, hit, normal, segment, face)``.

    ``last`` is the face each re-bouncing ray left (−1 for incoming rays), so a mesh
    intersector can skip it; analytic ones ignore it. ``cannot_return(p, d)``, if given,
    marks reflected rays proven never to meet the mirror again: they are not traced again.
    """
    if max_bounces < 1:
        raise OpticsError(f"max_bounces must be at least 1, got {max_bounces}")
    o = np.asarray(origins, dtype=float)  # only read
    d = np.asarray(dirs, dtype=float)
    d = d / row_norms(d)[:, None]  # a new array: the caller's is left alone
    n_rays = len(o)
    # ``path`` is one hit wide until some ray meets the mirror again (then max_bounces wide), and
    # the per-ray fields are filled in only where they are not simply the first bounce's arrays.
    path = np.full((n_rays, 1, 3), np.nan)
    bounces = np.zeros(n_rays, dtype=np.int64)
    segment = first_normal = None
    truncated = np.zeros(n_rays, dtype=bool)
    active = np.arange(n_rays)
    cur_o, cur_d = o, d  # read only: every step replaces them
    on_surface = np.zeros(n_rays, dtype=bool)
    last = np.full(n_rays, -1, dtype=np.int64)
    final_d = d  # misses keep their incoming direction; every write comes after its ray was read
    for b in range(max_bounces + 1):
        if len(active) == 0:
            break
        if b > 0 and cannot_return is not None:
            test = np.flatnonzero(~cannot_return(cur_o, cur_d))
            t = np.full(len(active), np.inf)
            hit, nrm = cur_o.copy(), np.full((len(active), 3), np.nan)
            seg, face = np.full(len(active), -1, dtype=np.int64), np.full(len(active), -1, dtype=np.int64)
            if len(test):
                res = intersector(cur_o[test], cur_d[test], on_surface[test], last[test])
                t[test], hit[test], nrm[test], seg[test], face[test] = res
        else:
            t, hit, nrm, seg, face = intersector(cur_o, cur_d, on_surface, last)
        got = np.isfinite(t)
        if b == max_bounces:
            truncated[active[got]] = True
            break
        if b == 0 and got.all():  # every ray hits: whole arrays, no gathers or scatters
            path = hit.reshape(n_rays, 1, 3)  # hit is not written to again
            bounces += 1
            new_d = reflect(cur_d, nrm)
            final_d = new_d
            segment = seg
            first_normal = nrm
            cur_o, cur_d = hit, new_d
            on_surface = np.ones(n_rays, dtype=bool)
            last = face
            continue
        idx = active[got]
        if len(idx) == 0:
            break
        if b >= path.shape[1]:
            wider = np.full((n_rays, max_bounces, 3), np.nan)
            wider[:, : path.shape[1]] = path
            path = wider
        path[idx, b] = hit[got]
        bounces[idx] += 1
        new_d = reflect(cur_d[got], nrm[got])
        final_d[idx] = new_d
        if b == 0:
            segment = np.full(n_rays, -1, dtype=np.int64)
            first_normal = np.full((n_rays, 3), np.nan)
            segment[idx] = seg[got]
            first_normal[idx] = nrm[got]
        active = idx
        cur_o, cur_d = hit[got], new_d
        on_surface = np.ones(len(idx), dtype=bool)
        last = face[got]
    if segment is None:  # no ray was traced
        segment = np.full(n_rays, -1, dtype=np.int64)
        first_normal = np.full((n_rays, 3), np.nan)
    valid = bounces > 0
    if n_rays and bounces.min() == bounces.max() == 1:
        last_hit = path[:, 0].copy()
    else:
        last_hit = np.full((n_rays, 3), np.nan)
        if valid.any():
            last_hit[valid] = path[valid, bounces[valid] - 1]
    return TraceResult(valid, last_hit, final_d, bounces, segment, path, first_normal, truncated)


def cannot_return(surface, p, d):
    """True for rays leaving the mirror at ``p`` along ``d`` that provably never meet it again.

    The mirror is the height field z = sag(ρ) over its aperture, with ρ = √(x² + y²) (|x|
    for the trough) and sag non-decreasing in ρ, so it lies below z_top = sag at the rim.
    A ray rising from p (d_z > 0) is above z_top after t_top = (z_top − p_z) / d_z. ρ² along
    the ray is a convex quadratic in t, so if ρ(t_top) ≤ ρ(p) then ρ(t) ≤ ρ(p) on the whole
    of [0, t_top], hence sag(ρ(t)) ≤ sag(ρ(p)) = p_z < p_z + t d_z: the ray stays above
    the mirror until it is above all of it. (Margins keep round-off on the safe side.)
    """
    half = surface.aperture / 2
    trough = surface.shape == "CYLINDRICAL"
    z_top = float(surface.sag(half, 0.0))
    scale = surface.radius_of_curvature + surface.aperture
    dz = d[:, 2]
    rising = dz > 1e-6
    t_top = np.subtract(z_top + 1e-9 * scale, p[:, 2])
    np.maximum(t_top, 0.0, out=t_top)
    t_top /= np.where(rising, dz, 1.0)
    rho_p, rho_q = np.zeros(len(p)), np.zeros(len(p))  # ρ² at p and at q = p + t_top d
    for k in (0,) if trough else (0, 1):
        pk = p[:, k]
        qk = t_top * d[:, k]
        qk += pk
        rho_p += pk * pk
        qk *= qk
        rho_q += qk
    rho_p -= 1e-9 * half**2
    rising &= rho_q <= rho_p
    return rising


def surface_intersector(surface, segment_of=None):
    """An intersector for trace() on an exact MirrorSurface (local frame).

    Rays leaving the surface that provably cannot meet it again (cannot_return) skip the
    intersection test: a collimated beam on a shallow mirror is then traced once.
    """
    scale = surface.radius_of_curvature + surface.aperture

    def run(o, d, on_surface, last):
        n_rays = len(o)
        test = np.arange(n_rays)
        if on_surface.any():
            test = np.flatnonzero(~(on_surface & cannot_return(surface, o, d)))
            if len(test) == 0:  # every ray leaves for good: no hits, nothing to compute (read-only views)
                nothing = np.broadcast_to(np.int64(0), (n_rays,))
                return np.broadcast_to(np.inf, (n_rays,)), o, np.broadcast_to(np.nan, (n_rays, 3)), nothing, nothing
        if len(test) == n_rays:
            t, hit, n = intersect_surface(surface, o, d, on_surface, t_min=1e-12 * scale * on_surface)
        else:
            t = np.full(n_rays, np.inf)
            hit = np.array(o, dtype=float)
            n = np.full((n_rays, 3), np.nan)
            os_ = on_surface[test]
            t[test], hit[test], n[test] = intersect_surface(surface, o[test], d[test], os_, t_min=1e-12 * scale * os_)
        seg = np.zeros(n_rays, dtype=np.int64) if segment_of is None else segment_of(hit)
        return t, hit, n, seg, np.zeros(n_rays, dtype=np.int64)

    return run


# Rays that trace_surface traces at a time. Its numpy passes (a few dozen over 8 bytes a ray)
# then run over arrays that stay in a core's cache rather than over millions of rays in main
# memory, which is several times slower per ray; rays are independent, so the result is the
# same bit for bit.
TRACE_BLOCK = 1 << 14

# The per-ray fields of a TraceResult besides ``path``: (dtype, trailing shape).
RESULT_FIELDS = {
    "valid": (bool, ()),
    "hit": (float, (3,)),
    "direction": (float, (3,)),
    "bounces": (np.int64, ()),
    "segment": (np.int64, ()),
    "first_normal": (float, (3,)),
    "truncated": (bool, ()),
}


# Fields that are zero for most rays (one mirror, or every ray within its bounces): their joined
# arrays start as zeros (pages the system hands out only when written), and a span writes them
# only where it has a nonzero value.
_MOSTLY_ZERO = ("segment", "truncated")


class JoinedTrace:
    """The TraceResult of ``n`` rays, put together from traces of consecutive spans of them
    (spans may be filled from several threads: each writes its own rows).

    A path one hit wide is the last hit itself, so it is not stored twice: the joined path is
    then a view of ``hit`` (as RayRecords reads a missing path)."""

    def __init__(self, n: int):
        self.n = n
        self.fields = {
            k: (np.zeros if k in _MOSTLY_ZERO else np.empty)((n, *tail), dtype=dt)
            for k, (dt, tail) in RESULT_FIELDS.items()
        }
        self.wider = {}  # first row → path of a span where some ray bounced again

    def put(self, start: int, res: TraceResult) -> None:
        rows = slice(start, start + len(res.valid))
        for k, arr in self.fields.items():
            v = getattr(res, k)
            if k not in _MOSTLY_ZERO or v.any():
                arr[rows] = v
        if res.path.shape[1] > 1:
            self.wider[start] = res.path

    def result(self) -> TraceResult:
        hit = self.fields["hit"]
        path = hit[:, None, :]
        if self.wider:  # as wide as the widest span, NaN past each span's own width
            width = max(p.shape[1] for p in self.wider.values())
            path = np.full((self.n, width, 3), np.nan)
            path[:, 0] = hit
            for start, p in self.wider.items():
                path[start : start + len(p), : p.shape[1]] = p
        return TraceResult(path=path, **self.fields)


def trace_surface_into(joined: JoinedTrace, surface, origins, dirs, max_bounces: int, rows: range) -> None:
    """Trace the rays ``rows`` (a range stepped by the block size) into ``joined``, block by block."""
    intersector = surface_intersector(surface)
    for start in rows:
        stop = min(start + rows.step, rows.stop)
        joined.put(start, trace(intersector, origins[start:stop], dirs[start:stop], max_bounces))


def trace_surface(surface, origins, dirs, max_bounces: int = 4, block: int = TRACE_BLOCK) -> TraceResult:
    """Trace rays (local frame) off an exact MirrorSurface, ``block`` rays at a time."""
    surface.validate()
    o = np.asarray(origins, dtype=float)
    d = np.asarray(dirs, dtype=float)
    if len(o) <= block:
        return trace(surface_intersector(surface), o, d, max_bounces)
    joined = JoinedTrace(len(o))
    trace_surface_into(joined, surface, o, d, max_bounces, range(0, len(o), block))
    return joined.result()


# -- frames ---------------------------------------------------------------------------


def similarity_scale(matrix, rtol: float = 1e-5) -> float | None:
    """The uniform scale of a 4×4 similarity transform, or None if it scales unevenly or shears.

    The tolerance admits Blender's float32 object matrices (about 1e-7 relative).
    """
    m = np.asarray(matrix, dtype=float)[:3, :3]
    g = m.T @ m
    s2 = np.trace(g) / 3
    if s2 <= 0 or not np.allclose(g, s2 * np.eye(3), rtol=0, atol=rtol * s2):
        return None
    return float(np.sqrt(s2))


def exact_similarity(matrix) -> np.ndarray:
    """The nearest exact similarity (rotation × uniform scale, same translation) to a near-similar matrix."""
    m = np.array(matrix, dtype=float)
    u, sv, vt = np.linalg.svd(m[:3, :3])
    m[:3, :3] = (u @ vt) * sv.mean()
    return m


def transform_points(matrix, p):
    m = np.asarray(matrix, dtype=float)
    return np.asarray(p, dtype=float) @ m[:3, :3].T + m[:3, 3]


def transform_directions(matrix, d):
    """Directions mapped by the linear part and renormalised (exact for similarities)."""
    v = np.asarray(d, dtype=float) @ np.asarray(matrix, dtype=float)[:3, :3].T
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def result_to_world(result: TraceResult, matrix) -> TraceResult:
    """The same trace with every point and direction mapped by a 4×4 similarity ``matrix``."""
    if similarity_scale(matrix) is None:
        raise OpticsError("The mirror's transform scales unevenly or shears: apply its scale first")
    matrix = exact_similarity(matrix)
    shape = result.path.shape
    return TraceResult(
        result.valid,
        transform_points(matrix, result.hit),
        transform_directions(matrix, result.direction),
        result.bounces,
        result.segment,
        transform_points(matrix, result.path.reshape(-1, 3)).reshape(shape),
        transform_directions(matrix, result.first_normal),
        result.truncated,
    )
