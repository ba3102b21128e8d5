"""Which reflected rays can never meet a mesh mirror again (so re-bounce tracing can skip them).

A concave mirror mesh usually lies on the boundary of its own convex hull: the hull is
the mirror plus a "free" face across its rim (the plane of the rim for a bowl). Take a
ray leaving the mirror at p (a point of the hull) that crosses the plane of a free face
at q, strictly inside that face and strictly beyond p. The segment from p to q joins two
points of the hull, so it lies in the hull; it cannot run along the hull's boundary
(q is inside a face whose plane does not hold p), so its open part is interior, where
the mesh (all on the boundary) is not. Past q the ray is outside the hull, which is
convex, for good. So the ray meets the mesh again nowhere: no test needed.

``MirrorBound.build`` checks the premise (every triangle in the plane of a hull facet,
i.e. in a supporting plane) and returns None when it fails (a closed or wavy mesh, a
thick mirror, a flat one): then every reflected ray is traced again, as before.
"""

from __future__ import annotations

import hashlib

import numpy as np

_CACHE: dict = {}  # the last few meshes' bounds (building one costs a 3-D convex hull)


class MirrorBound:
    """``bound(p, d)`` is True for rays that provably do not meet the mesh again."""

    def __init__(self, planes, polygons, scale):
        self.planes = planes  # [(n, b)]: outward unit normal and offset, n·x + b = 0
        self.polygons = polygons  # [(origin, u, v, centre, angles, corners)] in plane coordinates
        self.scale = scale

    @classmethod
    def build(cls, vertices, faces, rtol: float = 1e-9):
        """The bound of a mesh, or None when its premise fails (cached for the last few meshes)."""
        v = np.ascontiguousarray(vertices, dtype=float)
        f = np.ascontiguousarray(faces, dtype=np.int64)
        h = hashlib.blake2b(v.tobytes(), digest_size=16)
        h.update(f.tobytes())
        key = (h.hexdigest(), v.shape, f.shape, rtol)
        if key not in _CACHE:
            if len(_CACHE) >= 4:
                _CACHE.pop(next(iter(_CACHE)))
            _CACHE[key] = cls._build(v, f, rtol)
        return _CACHE[key]

    @classmethod
    def _build(cls, v, f, rtol):
        from scipy.spatial import ConvexHull, QhullError, cKDTree

        if len(f) == 0:
            return None
        scale = float(np.linalg.norm(np.ptp(v, axis=0)))
        if scale <= 0:
            return None
        tol = rtol * scale
        vu = np.unique(v, axis=0)  # meshes read from Blender repeat each corner's vertex
        try:
            hull = ConvexHull(vu)
        except (QhullError, ValueError):
            return None  # flat or degenerate: nothing to bound
        eq = hull.equations  # n·x + b ≤ 0 inside, |n| = 1
        # Each triangle must lie in the plane of a hull facet (a supporting plane).
        a, b_, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        n = np.cross(b_ - a, c - a)
        ln = np.linalg.norm(n, axis=1)
        good = ln > 1e-300
        n = n[good] / ln[good, None]
        tree = cKDTree(eq[:, :3])
        matched = np.zeros(len(eq), dtype=bool)
        ok = np.zeros(len(n), dtype=bool)
        for sgn in (1.0, -1.0):
            dist, j = tree.query(sgn * n)
            on = dist < 1e-6
            for p in (a[good], b_[good], c[good]):
                on &= np.abs(np.einsum("ij,ij->i", eq[j, :3], p) + eq[j, 3]) < tol
            matched[j[on]] = True
            ok |= on
        if not ok.all():
            return None
        # Group the hull's facets by plane; a plane is free when no triangle lies in it.
        key = np.round(eq / np.array([1e-7, 1e-7, 1e-7, 1e-7 * scale]))
        _, group = np.unique(key, axis=0, return_inverse=True)
        group = group.ravel()
        mesh_groups = set(np.unique(group[matched]).tolist())
        planes, polygons = [], []
        free = [int(g) for g in np.unique(group) if int(g) not in mesh_groups]
        if len(free) > 16:
            return None  # not a bowl with a rim: not worth it
        for g in free:
            row = eq[np.flatnonzero(group == g)[0]]
            nn, off = row[:3], row[3]
            # Free means no triangle lies in this plane (checked directly, not by rounding).
            dist = np.abs(v[f] @ nn + off)  # F × 3
            if np.any(np.all(dist < tol, axis=1)):
                continue
            on_plane = vu[hull.vertices[np.abs(vu[hull.vertices] @ nn + off) < tol]]
            if len(on_plane) < 3:
                continue
            u = np.cross(nn, [1.0, 0.0, 0.0] if abs(nn[0]) < 0.9 else [0.0, 1.0, 0.0])
            u /= np.linalg.norm(u)
            w = np.cross(nn, u)
            o = on_plane[0]
            xy = np.stack([(on_plane - o) @ u, (on_plane - o) @ w], axis=1)
            try:
                h2 = ConvexHull(xy)
            except (QhullError, ValueError):
                continue
            corners = xy[h2.vertices]  # counter-clockwise
            centre = corners.mean(axis=0)
            ang = np.arctan2(corners[:, 1] - centre[1], corners[:, 0] - centre[0])
            order = np.argsort(ang)
            planes.append((nn, off))
            polygons.append((o, u, w, centre, ang[order], corners[order]))
        if not planes:
            return None
        return cls(planes, polygons, scale)

    def __call__(self, p, d):
        p = np.asarray(p, dtype=float)
        d = np.asarray(d, dtype=float)
        safe = np.zeros(len(p), dtype=bool)
        tol = 1e-9 * self.scale
        for (nn, off), (o, u, w, centre, ang, corners) in zip(self.planes, self.polygons):
            dn = d @ nn
            s = -(p @ nn + off)  # distance of p inside the plane
            cand = (dn > 1e-9) & (s > tol) & ~safe
            if not cand.any():
                continue
            idx = np.flatnonzero(cand)
            q = p[idx] + (s[idx] / dn[idx])[:, None] * d[idx]
            x = (q - o) @ u - centre[0]
            y = (q - o) @ w - centre[1]
            # The sector of the polygon (around its centre) that q falls in, and its edge.
            k = np.searchsorted(ang, np.arctan2(y, x)) % len(ang)
            c0, c1 = corners[k - 1] - centre, corners[k] - centre
            ex, ey = c1[:, 0] - c0[:, 0], c1[:, 1] - c0[:, 1]
            # Strictly inside the edge (counter-clockwise polygon: q on its left), by a margin.
            cross = ex * (y - c0[:, 1]) - ey * (x - c0[:, 0])
            inside = cross > tol * np.hypot(ex, ey)
            safe[idx[inside]] = True
        return safe
