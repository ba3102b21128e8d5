"""Measures of a wrap (DESIGN.md, "Measuring a wrap"), on ``ffmg_addon.geometry``.

``measure(vertices, faces, points)`` returns one flat dict: enclosed fraction (generalized winding
number > 0.5 or on the surface), closed 2-manifold, self-intersecting face pairs sharing no
vertex, folds (adjacent faces that meet away from their shared vertices), volume and area over
the convex hull's, the one-sided surface→cloud distance over the bounding-box diagonal, and the
smallest triangle angle. Each measure is timed and guarded: one that raises is reported as an
error string, not a crash.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.spatial import ConvexHull

from ffmg_addon import geometry


def bbox_diagonal(points) -> float:
    p = np.asarray(points, float)
    return float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))


def convex_hull(points) -> tuple[np.ndarray, np.ndarray]:
    """The convex hull as (vertices, outward faces), vertices compacted to the hull's own."""
    p = np.asarray(points, float)
    h = ConvexHull(p)
    f = h.simplices.copy()
    # Qhull's simplices are not consistently oriented: flip those whose normal points inward.
    n = np.cross(p[f[:, 1]] - p[f[:, 0]], p[f[:, 2]] - p[f[:, 0]])
    outward = np.einsum("ij,ij->i", n, h.equations[:, :3]) > 0
    f[~outward] = f[~outward][:, ::-1]
    used, inv = np.unique(f, return_inverse=True)
    return p[used], inv.reshape(f.shape).astype(np.int64)


def hull_measures(points) -> dict:
    h = ConvexHull(np.asarray(points, float))
    return {"volume": float(h.volume), "area": float(h.area)}


def min_triangle_angle(vertices, faces) -> float:
    """Smallest interior angle over all faces, in degrees (0 for a degenerate face)."""
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    if len(f) == 0:
        return float("nan")
    return float(np.degrees(geometry.corner_angles(vertices, f).min()))


def triangle_angle_stats(vertices, faces) -> dict:
    """Smallest angle, and the fraction of faces with a corner below 10° (slivers)."""
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    if len(f) == 0:
        return {"min_angle": float("nan"), "sliver_fraction": float("nan")}
    a = np.degrees(geometry.corner_angles(vertices, f).min(axis=1))
    return {
        "min_angle": float(a.min()),
        "angle_p01": float(np.quantile(a, 0.01)),
        "sliver_fraction": float((a < 10.0).mean()),
    }


def shape_stats(vertices, faces) -> dict:
    """Pleats and holes: the fraction of edges whose two faces' normals differ by more than 150°
    (a fold nearly flat onto itself), and the genus of the closed surface."""
    from ffmg_addon.geometry.topology import Topology

    v = np.asarray(vertices, float)
    t = Topology(faces, len(v))
    if not t.manifold:
        return {"pleat_fraction": float("nan"), "genus": None}
    f = t.faces
    n = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
    cos = np.einsum("ij,ij->i", n[t.edge_faces[:, 0]], n[t.edge_faces[:, 1]])
    return {"pleat_fraction": float((cos < np.cos(np.radians(150.0))).mean()), "genus": int(t.genus())}


def _timed(out: dict, key: str, fn):
    t = time.perf_counter()
    try:
        out.update(fn())
    except Exception as exc:  # a measure that fails is reported, the others still run
        out[f"{key}_error"] = f"{type(exc).__name__}: {exc}"
    out[f"{key}_seconds"] = time.perf_counter() - t


def measure(vertices, faces, points, hull: dict | None = None, intersections: bool = True) -> dict:
    """All measures of a surface (vertices, faces) wrapping ``points``; see the module notes.

    ``hull`` is ``hull_measures(points)`` if already known. ``intersections=False`` skips the
    self-intersection and fold counts (for very large meshes in the scaling runs).
    """
    v = np.asarray(vertices, float)
    f = np.asarray(faces, np.int64).reshape(-1, 3)
    p = np.asarray(points, float)
    hull = hull or hull_measures(p)
    diag = bbox_diagonal(p)
    out: dict = {"vertices": int(len(np.unique(f))) if len(f) else 0, "faces": int(len(f))}
    if len(f) == 0:
        out["error"] = "empty surface"
        return out

    def topology():
        return {
            "closed_manifold": bool(geometry.is_closed_manifold(f)),
            "oriented": bool(geometry.is_consistently_oriented(f)),
        }

    def enclosure():
        inside = geometry.enclosed(v, f, p)
        return {"enclosed_fraction": float(inside.mean()), "n_outside": int((~inside).sum())}

    def size():
        return {
            "volume_over_hull": float(geometry.volume(v, f)) / hull["volume"],
            "area_over_hull": float(geometry.area(v, f)) / hull["area"],
        }

    def distance():
        d = geometry.surface_to_cloud_distance(v, f, p)
        return {"dist_mean": d["mean"] / diag, "dist_max": d["max"] / diag, "dist_area_mean": d["area_mean"] / diag}

    def inter():
        # every pair that meets where it should not (sharing a vertex or not); folds are the
        # share of them whose faces have a vertex or an edge in common
        folds = int(len(geometry.adjacent_intersections(v, f)))
        n = int(len(geometry.self_intersections(v, f))) + folds
        d = {"self_intersections": n, "folds": folds}
        if n:
            # The default test counts near-zero signed volumes (relative 1e-12) as zero, so sliver
            # faces can read as touching; the count with exact signs tells real crossings apart.
            d["self_intersections_eps0"] = int(len(geometry.self_intersections(v, f, eps=0.0)))
        return d

    _timed(out, "topology", topology)
    _timed(out, "enclosure", enclosure)
    _timed(out, "size", size)
    _timed(out, "distance", distance)
    _timed(out, "angles", lambda: triangle_angle_stats(v, f))
    _timed(out, "shape", lambda: shape_stats(v, f))
    if intersections:
        _timed(out, "intersections", inter)
    return out
