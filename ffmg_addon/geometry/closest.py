"""Closest points on primitives, vectorized: a point to segments, a point to triangles
(Ericson's Voronoi-region method)."""

from __future__ import annotations

import numpy as np


def _dot(u, v):
    return np.einsum("...i,...i->...", u, v)


def point_segment_distance(points, a, b):
    """Distance (N,) and closest point (N×3) from points to segments ab (arrays broadcast)."""
    p, a, b = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (points, a, b)))
    ab = b - a
    denom = _dot(ab, ab)
    t = np.divide(_dot(p - a, ab), denom, out=np.zeros(denom.shape), where=denom > 0)
    t = np.clip(t, 0.0, 1.0)
    q = a + t[..., None] * ab
    return np.linalg.norm(p - q, axis=-1), q


def point_triangle_distance(points, a, b, c):
    """Distance (N,) and closest point (N×3) from each point to triangle (a, b, c).

    All arguments are (N×3) or broadcast to it. Ericson, *Real-Time Collision Detection*
    §5.1.5: the Voronoi region of the point (a vertex, an edge or the face) picks the
    closest feature. Degenerate triangles (zero area) fall back to their longest edges.
    """
    p, a, b, c = np.broadcast_arrays(*(np.asarray(x, dtype=float) for x in (points, a, b, c)))
    shape = p.shape[:-1]
    p, a, b, c = (x.reshape(-1, 3) for x in (p, a, b, c))
    ab, ac, ap = b - a, c - a, p - a
    d1, d2 = _dot(ab, ap), _dot(ac, ap)
    bp = p - b
    d3, d4 = _dot(ab, bp), _dot(ac, bp)
    cp = p - c
    d5, d6 = _dot(ab, cp), _dot(ac, cp)
    vc = d1 * d4 - d3 * d2
    vb = d5 * d2 - d1 * d6
    va = d3 * d6 - d5 * d4

    # Barycentric (v, w) of the closest point: q = a + v ab + w ac. Regions in Ericson's order.
    with np.errstate(divide="ignore", invalid="ignore"):
        denom = va + vb + vc
        v = vb / denom
        w = vc / denom
        # Edge BC.
        r = (va <= 0) & (d4 - d3 >= 0) & (d5 - d6 >= 0)
        t = (d4 - d3) / ((d4 - d3) + (d5 - d6))
        v = np.where(r, 1 - t, v)
        w = np.where(r, t, w)
        # Edge AC.
        r = (vb <= 0) & (d2 >= 0) & (d6 <= 0)
        t = d2 / (d2 - d6)
        v = np.where(r, 0.0, v)
        w = np.where(r, t, w)
        # Vertex C.
        r = (d6 >= 0) & (d5 <= d6)
        v = np.where(r, 0.0, v)
        w = np.where(r, 1.0, w)
        # Edge AB.
        r = (vc <= 0) & (d1 >= 0) & (d3 <= 0)
        t = d1 / (d1 - d3)
        v = np.where(r, t, v)
        w = np.where(r, 0.0, w)
        # Vertex B.
        r = (d3 >= 0) & (d4 <= d3)
        v = np.where(r, 1.0, v)
        w = np.where(r, 0.0, w)
        # Vertex A.
        r = (d1 <= 0) & (d2 <= 0)
        v = np.where(r, 0.0, v)
        w = np.where(r, 0.0, w)
    q = a + v[:, None] * ab + w[:, None] * ac
    dist = np.linalg.norm(p - q, axis=1)

    bad = ~np.isfinite(dist)
    cr = np.cross(ab, ac)
    scale = np.maximum(_dot(ab, ab), _dot(ac, ac))
    bad |= _dot(cr, cr) <= 1e-24 * scale**2
    if np.any(bad):
        pb, ab_, bb, cb = p[bad], a[bad], b[bad], c[bad]
        cand = [point_segment_distance(pb, x, y) for x, y in ((ab_, bb), (bb, cb), (cb, ab_))]
        ds = np.stack([d for d, _ in cand], axis=1)
        k = np.argmin(ds, axis=1)
        qs = np.stack([q_ for _, q_ in cand], axis=1)
        dist[bad] = ds[np.arange(len(k)), k]
        q[bad] = qs[np.arange(len(k)), k]
    return dist.reshape(shape), q.reshape(shape + (3,))
