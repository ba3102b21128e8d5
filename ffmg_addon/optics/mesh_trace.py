"""Ray–triangle tracing in numpy: Möller–Trumbore behind a uniform-grid broad phase.

The broad phase bins every triangle into the cells of a uniform grid its bounding box
overlaps; rays walk that grid exactly (traversal.traverse) and test only the triangles
of the cells they cross. All candidates of a ray are tested, so the nearest hit is
exact without any early exit. Normals at the hit are the barycentric interpolation of
the vertex normals (smooth shading), or the flat face normal on request.
"""

from __future__ import annotations

import numpy as np

from .errors import OpticsError
from .traversal import GridSpec, check_memory, traverse


def barycentric(vertices, faces, face_index, points):
    """Barycentric weights (N×3) of ``points`` in triangles ``faces[face_index]``."""
    tri = np.asarray(faces)[np.asarray(face_index)]
    v = np.asarray(vertices, dtype=float)
    a, b, c = v[tri[:, 0]], v[tri[:, 1]], v[tri[:, 2]]
    e0, e1, ep = b - a, c - a, np.asarray(points, dtype=float) - a
    d00 = np.einsum("ij,ij->i", e0, e0)
    d01 = np.einsum("ij,ij->i", e0, e1)
    d11 = np.einsum("ij,ij->i", e1, e1)
    d20 = np.einsum("ij,ij->i", ep, e0)
    d21 = np.einsum("ij,ij->i", ep, e1)
    den = d00 * d11 - d01 * d01
    w1 = (d11 * d20 - d01 * d21) / den
    w2 = (d00 * d21 - d01 * d20) / den
    return np.stack([1.0 - w1 - w2, w1, w2], axis=1)


def interpolated_normals(vertices, vertex_normals, faces, face_index, hit_points):
    """Unit normals at hit points: vertex normals of each hit triangle, weighted barycentrically."""
    w = barycentric(vertices, faces, face_index, hit_points)
    tri = np.asarray(faces)[np.asarray(face_index)]
    vn = np.asarray(vertex_normals, dtype=float)
    n = w[:, 0, None] * vn[tri[:, 0]] + w[:, 1, None] * vn[tri[:, 1]] + w[:, 2, None] * vn[tri[:, 2]]
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def face_normals(vertices, faces):
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces)
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def vertex_normals_area_weighted(vertices, faces):
    """Area-weighted average of the face normals around each vertex (for meshes without normals)."""
    v = np.asarray(vertices, dtype=float)
    f = np.asarray(faces)
    fn = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])  # length = 2 × area
    vn = np.zeros_like(v)
    for k in range(3):
        np.add.at(vn, f[:, k], fn)
    return vn / np.maximum(np.linalg.norm(vn, axis=1, keepdims=True), 1e-300)


class MeshTracer:
    """Nearest-hit queries against a triangle mesh; usable as an intersector for trace.trace()."""

    def __init__(
        self,
        vertices,
        faces,
        vertex_normals=None,
        segment=None,
        smooth=True,
        cells_per_side=None,
        max_memory_mb: float = 2048.0,
    ):
        v = np.ascontiguousarray(vertices, dtype=float)
        f = np.ascontiguousarray(faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) == 0 or f.ndim != 2 or f.shape[1] != 3 or len(f) == 0:
            raise OpticsError("The mirror mesh has no triangles: there is nothing for the light to hit")
        if f.min() < 0 or f.max() >= len(v):
            raise OpticsError("The mirror mesh has faces that refer to missing vertices")
        self.vertices, self.faces = v, f
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        area2 = np.linalg.norm(np.cross(b - a, c - a), axis=1)
        self.degenerate = area2 <= 1e-14 * max(np.ptp(v, axis=0).max(), 1e-300) ** 2
        self.smooth = smooth and vertex_normals is not None
        self.vertex_normals = None if vertex_normals is None else np.asarray(vertex_normals, dtype=float)
        self.segment = np.zeros(len(f), dtype=np.int64) if segment is None else np.asarray(segment, np.int64)
        self.flat_normals = np.zeros((len(f), 3))
        good = ~self.degenerate
        self.flat_normals[good] = face_normals(v, f[good])
        self.e1, self.e2, self.v0 = b - a, c - a, a
        self._e1, self._e2, self._v0 = (np.ascontiguousarray(x.T) for x in (b - a, c - a, a))
        lo, hi = v.min(axis=0), v.max(axis=0)
        self.diagonal = float(np.linalg.norm(hi - lo))
        pad = 1e-6 * self.diagonal + 1e-12
        lo, hi = lo - pad, hi + pad
        n = cells_per_side or int(np.clip(1.5 * np.sqrt(len(f)), 4, 256))
        cell = float((hi - lo).max() / n)
        shape = tuple(int(s) for s in np.maximum(1, np.ceil((hi - lo) / cell)))
        self.grid = GridSpec(lo, cell, shape)
        # Bin triangles by their bounding boxes, grown a little so that a triangle lying in a
        # cell wall is found from the cells on both sides.
        grow = 1e-9 * cell
        tlo = np.floor((np.minimum(np.minimum(a, b), c) - grow - lo) / cell).astype(np.int64)
        thi = np.floor((np.maximum(np.maximum(a, b), c) + grow - lo) / cell).astype(np.int64)
        tlo = np.clip(tlo, 0, np.array(shape) - 1)
        thi = np.clip(thi, 0, np.array(shape) - 1)
        ext = thi - tlo + 1
        per = np.where(good, ext.prod(axis=1), 0)
        total = int(per.sum())
        check_memory(total * 16.0 + self.grid.size * 8.0, "The mesh tracer's broad phase", max_memory_mb)
        tri = np.repeat(np.arange(len(f)), per)
        k = np.arange(total) - np.repeat(np.cumsum(per) - per, per)
        ex = ext[tri]
        ii = tlo[tri, 0] + k // (ex[:, 1] * ex[:, 2])
        jj = tlo[tri, 1] + (k // ex[:, 2]) % ex[:, 1]
        kk = tlo[tri, 2] + k % ex[:, 2]
        cell_id = (ii * shape[1] + jj) * shape[2] + kk
        order = np.argsort(cell_id, kind="stable")
        self.cell_tris = tri[order]
        counts = np.bincount(cell_id, minlength=self.grid.size)
        self.cell_start = np.concatenate(([0], np.cumsum(counts)))
        self.occupied = counts > 0

    def intersect(self, origins, dirs, t_min=0.0, skip_face=None, chunk: int = 16384):
        """Nearest hit per ray: (t, face, hit point); t = inf and face = −1 on a miss."""
        o = np.asarray(origins, dtype=float)
        d = np.asarray(dirs, dtype=float)
        n = len(o)
        best_t = np.full(n, np.inf)
        best_f = np.full(n, -1, dtype=np.int64)
        t_min = np.broadcast_to(np.asarray(t_min, dtype=float), (n,))
        oT, dT = np.ascontiguousarray(o.T), np.ascontiguousarray(d.T)
        for r, c, _ in traverse(o, d, 0.0, np.inf, self.grid, chunk=chunk):
            occ = self.occupied[c]
            r, c = r[occ], c[occ]
            cnt = self.cell_start[c + 1] - self.cell_start[c]
            rr = np.repeat(r, cnt)
            k = np.arange(len(rr)) - np.repeat(np.cumsum(cnt) - cnt, cnt)
            ff = self.cell_tris[np.repeat(self.cell_start[c], cnt) + k]
            if skip_face is not None:
                keep = ff != skip_face[rr]
                rr, ff = rr[keep], ff[keep]
            t = self._moller_trumbore(oT[:, rr], dT[:, rr], ff)
            ok = np.isfinite(t) & (t > t_min[rr])
            rr, ff, t = rr[ok], ff[ok], t[ok]
            better = t < best_t[rr]
            rr, ff, t = rr[better], ff[better], t[better]
            # Per ray the smallest t: sort by (ray, t) and keep the first of each ray.
            order = np.lexsort((t, rr))
            rr, ff, t = rr[order], ff[order], t[order]
            first = np.ones(len(rr), dtype=bool)
            first[1:] = rr[1:] != rr[:-1]
            best_t[rr[first]] = t[first]
            best_f[rr[first]] = ff[first]
        hit = o + np.where(np.isfinite(best_t), best_t, 0.0)[:, None] * d
        return best_t, best_f, hit

    def _moller_trumbore(self, o, d, f, tol: float = 1e-10):
        """t of each (ray, triangle) pair, inf where it misses; o, d are (3, M) component rows."""
        ox, oy, oz = o
        dx, dy, dz = d
        e1x, e1y, e1z = (c[f] for c in self._e1)
        e2x, e2y, e2z = (c[f] for c in self._e2)
        tx, ty, tz = ox - self._v0[0][f], oy - self._v0[1][f], oz - self._v0[2][f]
        px, py, pz = dy * e2z - dz * e2y, dz * e2x - dx * e2z, dx * e2y - dy * e2x  # d × e2
        det = e1x * px + e1y * py + e1z * pz
        qx, qy, qz = ty * e1z - tz * e1y, tz * e1x - tx * e1z, tx * e1y - ty * e1x  # t × e1
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            u = (tx * px + ty * py + tz * pz) * inv
            v = (dx * qx + dy * qy + dz * qz) * inv
            t = (e2x * qx + e2y * qy + e2z * qz) * inv
        ok = (np.abs(det) > 1e-300) & (u >= -tol) & (v >= -tol) & (u + v <= 1 + tol)
        return np.where(ok, t, np.inf)

    def normals_at(self, face, hit):
        if self.smooth:
            return interpolated_normals(self.vertices, self.vertex_normals, self.faces, face, hit)
        return self.flat_normals[face]

    def intersector(self):
        """An intersector for trace.trace(): leaving rays skip the face they left."""
        eps = 1e-9 * self.diagonal

        def run(o, d, on_surface, last):
            t, face, hit = self.intersect(
                o, d, t_min=np.where(on_surface, eps, 0.0), skip_face=np.where(on_surface, last, -1)
            )
            got = face >= 0
            n = np.full((len(o), 3), np.nan)
            seg = np.full(len(o), -1, dtype=np.int64)
            if got.any():
                n[got] = self.normals_at(face[got], hit[got])
                seg[got] = self.segment[face[got]]
            return t, hit, n, seg, face

        return run


def trace_mesh(vertices, faces, origins, dirs, vertex_normals=None, segment=None, smooth=True, max_bounces=4):
    """Trace rays off a triangle mesh (all in one frame, e.g. world space)."""
    from .trace import trace

    tracer = MeshTracer(vertices, faces, vertex_normals, segment, smooth)
    return trace(tracer.intersector(), origins, dirs, max_bounces)


def faceted_fraction(corner_vertex, corner_normals, tol_deg: float = 0.01) -> float:
    """The fraction of triangles shaded flat on a curved surface: their three corner normals
    agree, yet at one of their vertices another triangle's corner normal points elsewhere.

    ``corner_vertex`` (3F,) holds each corner's vertex index and ``corner_normals`` (3F × 3)
    its normal, three corners per triangle in order. A flat plate shaded flat is not faceted
    (its normals agree everywhere); a sphere left with Blender's default flat shading is, whole.
    """
    vid = np.asarray(corner_vertex, dtype=np.int64).ravel()
    n = np.asarray(corner_normals, dtype=float).reshape(-1, 3)
    if len(vid) == 0 or len(vid) % 3:
        return 0.0
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    cos_tol = np.cos(np.radians(tol_deg))
    tri = n.reshape(-1, 3, 3)
    flat = (np.einsum("ij,ij->i", tri[:, 0], tri[:, 1]) >= cos_tol) & (
        np.einsum("ij,ij->i", tri[:, 0], tri[:, 2]) >= cos_tol
    )
    # A vertex is a crease when its corners' normals differ: the least cosine to their mean.
    nv = int(vid.max()) + 1
    mean = np.stack([np.bincount(vid, weights=n[:, k], minlength=nv) for k in range(3)], axis=1)
    mean /= np.maximum(np.linalg.norm(mean, axis=1, keepdims=True), 1e-300)
    least = np.ones(nv)
    np.minimum.at(least, vid, np.einsum("ij,ij->i", n, mean[vid]))
    crease = least < np.cos(np.radians(tol_deg / 2))
    return float(np.mean(flat & crease[vid].reshape(-1, 3).any(axis=1)))
