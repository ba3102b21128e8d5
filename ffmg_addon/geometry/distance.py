"""Distances between points and meshes: the closest point on a mesh (a face tree, branch and
bound), points within a tolerance of a surface (a cKDTree broad phase over face bounding
spheres), and the one-sided distance from a surface to a cloud.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from .closest import point_triangle_distance  # also importable from here (foil.collision does)
from .mesh import _faces, edges_of, face_areas, face_centroids, face_edge_indices
from .tree import FaceTree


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


def closest_points_on_mesh(vertices, faces, points, max_distance: float = np.inf, tree: FaceTree | None = None):
    """Distance (P,), face index (P,) and closest point (P×3) on the mesh for each point.

    Uses a ``FaceTree`` (built here unless a prebuilt ``tree`` of the same mesh is passed).
    Points farther than ``max_distance``, or any point of an empty mesh, get inf, −1 and NaN;
    a finite bound makes points far from the surface cheap.
    """
    tree = tree or FaceTree.build(vertices, faces)
    return tree.closest(points, max_distance=max_distance)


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
    face centroids and edge midpoints. Returns ``{"mean": …, "max": …, "area_mean": …}``: the
    plain mean and the maximum over the samples, and the area-weighted mean (each face
    contributes the mean over its own seven samples, weighted by its area). Zero when the
    surface lies on the points; large where the surface spans empty space."""
    v = np.asarray(vertices, dtype=float)
    f = _faces(faces)
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(points) == 0 or len(f) == 0:
        return {"mean": float("inf"), "max": float("inf"), "area_mean": float("inf")}
    edges, fe = face_edge_indices(f)
    used = np.unique(f)
    tree = cKDTree(points)
    dv = np.zeros(len(v))
    dv[used] = tree.query(v[used])[0]
    dc = tree.query(face_centroids(v, f))[0]
    de = tree.query(0.5 * (v[edges[:, 0]] + v[edges[:, 1]]))[0]
    samples = np.concatenate([dv[used], dc, de])
    per_face = (dv[f].sum(axis=1) + de[fe].sum(axis=1) + dc) / 7.0
    w = face_areas(v, f)
    area_mean = float((per_face * w).sum() / w.sum()) if w.sum() > 0 else float(per_face.mean())
    return {"mean": float(samples.mean()), "max": float(samples.max()), "area_mean": area_mean}


def median_spacing(points) -> float:
    """The median distance from each point to its nearest other point (0 for fewer than two
    points; a hundredth of the bounding-box diagonal when the points all coincide pairwise)."""
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    if len(p) < 2:
        return 0.0
    d, _ = cKDTree(p).query(p, k=2)
    spacing = float(np.median(d[:, 1]))
    if spacing <= 0:
        spacing = 0.01 * float(np.linalg.norm(p.max(0) - p.min(0)))
    return spacing
