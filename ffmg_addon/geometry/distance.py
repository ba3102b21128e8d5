"""Distances between points and triangles: the closest point on a triangle (Ericson's region
method, vectorized), the closest point on a mesh (a cKDTree broad phase), and the one-sided
distance from a surface to a cloud.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .mesh import _faces, edges_of, face_centroids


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


def _near_pairs(tree: cKDTree, points: np.ndarray, radius: np.ndarray, k0: int = 8):
    """All (point, item) pairs with ``|point − item| ≤ radius[point]``: repeated k-nearest
    queries, doubling k only for points whose k-th neighbour still lies inside the radius."""
    n_items = tree.n
    todo = np.arange(len(points))
    k = min(k0, n_items)
    out_p, out_i = [], []
    while len(todo):
        r = radius[todo]
        d, i = tree.query(points[todo], k=k, distance_upper_bound=float(r.max()) * (1 + 1e-12))
        d = d.reshape(len(todo), -1)
        i = i.reshape(len(todo), -1)
        inside = d <= r[:, None]
        full = inside[:, -1] & (k < n_items)
        keep = ~full
        m = inside[keep]
        out_p.append(np.broadcast_to(todo[keep][:, None], m.shape)[m])
        out_i.append(i[keep][m])
        todo = todo[full]
        k = min(2 * k, n_items)
    if not out_p:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return np.concatenate(out_p).astype(np.int64), np.concatenate(out_i).astype(np.int64)


def _size_buckets(radii: np.ndarray, max_buckets: int = 6):
    """Split items into groups of similar bounding radius (powers of two), at most ``max_buckets``."""
    r = np.maximum(radii, radii.max() * 1e-12 + 1e-300)
    level = np.floor(np.log2(r.max() / r)).astype(np.int64)
    level = np.minimum(level, max_buckets - 1)
    return [np.flatnonzero(level == lv) for lv in np.unique(level)]


class FaceIndex:
    """A broad phase over a mesh's faces: bounding spheres (centroid, radius) grouped by size,
    one cKDTree per group, so meshes with faces of very different sizes stay fast."""

    def __init__(self, vertices, faces):
        self.vertices = np.asarray(vertices, dtype=float)
        self.faces = _faces(faces)
        v, f = self.vertices, self.faces
        self.centroids = face_centroids(v, f)
        corners = v[f]  # F×3×3
        self.radii = np.linalg.norm(corners - self.centroids[:, None, :], axis=2).max(axis=1)
        self.lo = corners.min(axis=1)
        self.hi = corners.max(axis=1)
        self.groups = []
        if len(f):
            for idx in _size_buckets(self.radii):
                self.groups.append((idx, cKDTree(self.centroids[idx]), float(self.radii[idx].max())))

    def faces_near(self, points, radius):
        """Pairs (point, face) whose face may come within ``radius`` (per point) of the point:
        a superset of every face at distance ≤ radius."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        radius = np.broadcast_to(np.asarray(radius, dtype=float), (len(points),))
        ps, fs = [], []
        for idx, tree, rmax in self.groups:
            p, i = _near_pairs(tree, points, radius + rmax * (1 + 1e-9))
            ps.append(p)
            fs.append(idx[i])
        if not ps:
            return np.zeros(0, np.int64), np.zeros(0, np.int64)
        return np.concatenate(ps), np.concatenate(fs)


def _min_per_point(p_idx, d, n):
    """Per point: the minimum of d over its pairs and which pair attains it (−1 if none)."""
    best = np.full(n, np.inf)
    arg = np.full(n, -1, np.int64)
    if len(d) == 0:
        return best, arg
    order = np.lexsort((d, p_idx))
    first = np.ones(len(order), bool)
    first[1:] = p_idx[order][1:] != p_idx[order][:-1]
    sel = order[first]
    best[p_idx[sel]] = d[sel]
    arg[p_idx[sel]] = sel
    return best, arg


def closest_points_on_mesh(vertices, faces, points, index: FaceIndex | None = None, chunk: int = 1_000_000):
    """Distance (P,), face index (P,) and closest point (P×3) on the mesh for each point.

    Broad phase: an upper bound from the faces of the nearest centroids, then every face whose
    bounding sphere comes within that bound (``FaceIndex``). Pass a prebuilt ``index`` to reuse it.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    index = index or FaceIndex(vertices, faces)
    v, f = index.vertices, index.faces
    P = len(points)
    if P == 0 or len(f) == 0:
        return np.full(P, np.inf), np.full(P, -1, np.int64), np.full((P, 3), np.nan)
    # Upper bound: exact distance to the faces of the few nearest centroids in each size group.
    ub = np.full(P, np.inf)
    for idx, tree, _ in index.groups:
        k = min(4, len(idx))
        _, nn = tree.query(points, k=k)
        nn = idx[nn.reshape(P, k)]
        d, _ = point_triangle_distance(points[:, None, :], v[f[nn, 0]], v[f[nn, 1]], v[f[nn, 2]])
        ub = np.minimum(ub, d.min(axis=1))
    pp, ff = index.faces_near(points, ub * (1 + 1e-9) + 1e-300)
    dist = np.empty(len(pp))
    q = np.empty((len(pp), 3))
    for s in range(0, len(pp), chunk):
        e = s + chunk
        fc = f[ff[s:e]]
        dist[s:e], q[s:e] = point_triangle_distance(points[pp[s:e]], v[fc[:, 0]], v[fc[:, 1]], v[fc[:, 2]])
    best, arg = _min_per_point(pp, dist, P)
    return best, ff[arg], q[arg]


def points_near_surface(vertices, faces, points, tol: float, index: FaceIndex | None = None) -> np.ndarray:
    """Bool (P,): the point lies within ``tol`` of some face (cheaper than the full closest point)."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    index = index or FaceIndex(vertices, faces)
    v, f = index.vertices, index.faces
    out = np.zeros(len(points), bool)
    if len(points) == 0 or len(f) == 0:
        return out
    pp, ff = index.faces_near(points, tol)
    if len(pp) == 0:
        return out
    # Cheap bounding-box rejection first.
    lo, hi = index.lo[ff] - tol, index.hi[ff] + tol
    q = points[pp]
    m = np.all((q >= lo) & (q <= hi), axis=1)
    pp, ff = pp[m], ff[m]
    fc = f[ff]
    d, _ = point_triangle_distance(points[pp], v[fc[:, 0]], v[fc[:, 1]], v[fc[:, 2]])
    out[pp[d <= tol]] = True
    return out


def surface_samples(vertices, faces) -> np.ndarray:
    """Points that sample a surface: its vertices, face centroids and edge midpoints."""
    v = np.asarray(vertices, dtype=float)
    f = _faces(faces)
    used = np.unique(f)
    e = edges_of(f)
    return np.concatenate([v[used], face_centroids(v, f), 0.5 * (v[e[:, 0]] + v[e[:, 1]])])


def surface_to_cloud_distance(vertices, faces, points) -> dict:
    """One-sided distance from the surface to the cloud, sampled at the surface's vertices,
    face centroids and edge midpoints: ``{"mean": …, "max": …}``. Zero when the surface lies on
    the points; large where the surface spans empty space."""
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    s = surface_samples(vertices, faces)
    if len(points) == 0 or len(s) == 0:
        return {"mean": float("inf"), "max": float("inf")}
    d, _ = cKDTree(points).query(s)
    return {"mean": float(d.mean()), "max": float(d.max())}
